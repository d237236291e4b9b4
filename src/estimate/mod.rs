//! The onboard state estimator (DESIGN §4): an extended Kalman filter over
//! `(x, y, ψ, v, ω)` — position (local ENU metres), heading, through-water
//! surge speed and yaw rate — whose covariance gives the paper's scalar
//! uncertainty `u(s_t) = r95 = √(χ²₂,₀.₉₅ · λmax(P_xy))`.
//!
//! **Model.** Between samples the filter assumes a constant turn rate and
//! speed (midpoint kinematics `ẋ = v cos ψ`, `ẏ = v sin ψ`, `ψ̇ = ω`) and
//! random walks on `v` and `ω`. It measures heading, yaw rate and water speed
//! at every IMU sample, and position when a GPS fix comes.
//!
//! **What it does not know.** The simulator moves the vessel with the water
//! (a per-episode current, fountain out-flow, turbulence), lets it slip
//! sideways in turns, and gives its sensors a heading bias that drifts and a
//! water-speed scale error. None of this is in the model, and none of its
//! values reach the filter. Two process-noise terms account for it, tuned
//! against the simulator's statistics (see [`EkfConfig::DEFAULT`]):
//!
//! - a white position noise (`position_noise`, m/√s per axis) for what
//!   decorrelates within seconds: turbulence, sway, out-flow bursts;
//! - a *drift* term for what stays put over an episode — the current, the
//!   heading bias and the speed scale error. Each of them adds a velocity
//!   error that is constant, not white, so the position error it causes grows
//!   in proportion to time, and its variance with time squared; a white
//!   noise would be either far too pessimistic early or inconsistent later.
//!   The filter therefore carries a drift standard deviation `ℓ` per axis
//!   that grows at `σ_d(v) = √(drift_velocity² + (drift_speed_fraction · v)²)`
//!   and adds `ℓ(t + dt)² − ℓ(t)²` to the position variance each prediction:
//!   exactly the variance an unknown constant drift velocity of standard
//!   deviation `σ_d` gives (a Schmidt "consider" term rather than a state).
//!   A GPS fix removes the drift accumulated so far in proportion to its
//!   gain, `ℓ ← ℓ · R / (P + R)`.
//!
//! **Speed.** Every matrix is a fixed-size `nalgebra` matrix on the stack;
//! predict and the updates never allocate. Scalar measurements are applied
//! one at a time as symmetric rank-one downdates; the 2-D GPS update is two
//! scalar updates (its noise is diagonal).
//!
//! **Bad input.** Non-finite measurements and non-positive or non-finite time
//! steps are ignored; if an update would make the covariance non-finite it is
//! rejected and the previous state kept.

#![warn(missing_docs)]

pub mod consistency;

use crate::map::geometry::Vec2;
use crate::world::sensors::{ImuSample, SensorReadings};
use crate::world::vessel::{Pose, wrap_pi};
use nalgebra::{SMatrix, SVector};
use serde::Serialize;

/// χ²₂ at 0.95: the squared Mahalanobis radius of the 95 % ellipse in 2-D.
pub const CHI2_2_95: f64 = 5.991;

/// Dimension of the filter state.
pub const N: usize = 5;

/// The state vector `(x, y, ψ, v, ω)`.
pub type State = SVector<f64, N>;

/// The state covariance.
pub type Covariance = SMatrix<f64, N, N>;

/// Index of `x` in the state.
pub const IX: usize = 0;
/// Index of `y` in the state.
pub const IY: usize = 1;
/// Index of `ψ` in the state.
pub const IPSI: usize = 2;
/// Index of `v` in the state.
pub const IV: usize = 3;
/// Index of `ω` in the state.
pub const IOMEGA: usize = 4;

/// Noise parameters of the filter. Process noises are intensities (per √s),
/// measurement noises standard deviations; all are in SI units.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct EkfConfig {
    /// White position process noise per axis (m/√s).
    pub position_noise: f64,
    /// Heading process noise beyond the yaw-rate state (rad/√s).
    pub heading_noise: f64,
    /// Random walk of the surge speed (m/s/√s).
    pub speed_noise: f64,
    /// Random walk of the yaw rate (rad/s/√s).
    pub yaw_rate_noise: f64,
    /// Standard deviation per axis of the unknown constant drift velocity
    /// (current) the drift term accounts for (m/s).
    pub drift_velocity: f64,
    /// Unknown drift per unit of speed (heading bias and speed scale error,
    /// per axis, dimensionless).
    pub drift_speed_fraction: f64,
    /// Heading measurement noise (rad).
    pub r_heading: f64,
    /// Yaw-rate measurement noise (rad/s).
    pub r_yaw_rate: f64,
    /// Water-speed measurement noise (m/s).
    pub r_speed: f64,
    /// GPS noise per axis (m).
    pub r_gps: f64,
    /// Initial standard deviations of `(x, y, ψ, v, ω)` for a known start.
    pub initial_sigma: [f64; N],
}

impl EkfConfig {
    /// Tuned for the default simulator ([`crate::world::WorldConfig`]).
    ///
    /// The measurement noises are the sensors' stated white noise (heading
    /// 0.01 rad, gyro 0.01 rad/s, water speed 0.03 m/s, GPS 0.5 m). The
    /// process noises were tuned on seeded noisy-mode runs of the
    /// [`consistency`] driver, against the simulator as truth:
    ///
    /// - `position_noise` 0.2 m/√s (0.04 m²/s): turbulence, sway in turns,
    ///   out-flow;
    /// - `drift_velocity` 0.053 m/s per axis: the current (uniform direction,
    ///   speed uniform in [0, 0.15] m/s, i.e. 0.061 m/s rms per axis; the
    ///   Gaussian's 95 % circle at 0.053 m/s covers 0.13 m/s);
    /// - `drift_speed_fraction` 0.015: heading bias (0.015 rad) and speed
    ///   scale error (3 %), which partly cancel as the heading changes;
    /// - `heading_noise` 0.003 rad/√s, `speed_noise` 0.7 m/s/√s and
    ///   `yaw_rate_noise` 1 rad/s/√s let `ψ`, `v` and `ω` follow the
    ///   manoeuvres (the autopilot turns at up to 0.5 rad/s).
    ///
    /// Result, 300 s runs from a known pose: 94.5–95 % of decision steps with
    /// the truth inside r95 in pure noisy mode (1000-run sets), mean position
    /// NEES 2.2, flat over the run; 94.8–95.2 % with a fix every 30 or
    /// 120 s (NEES 2.05).
    pub const DEFAULT: EkfConfig = EkfConfig {
        position_noise: 0.2,
        heading_noise: 0.003,
        speed_noise: 0.7,
        yaw_rate_noise: 1.0,
        drift_velocity: 0.053,
        drift_speed_fraction: 0.015,
        r_heading: 0.01,
        r_yaw_rate: 0.01,
        r_speed: 0.03,
        r_gps: 0.5,
        initial_sigma: [0.05, 0.05, 0.02, 0.05, 0.02],
    };
}

impl Default for EkfConfig {
    fn default() -> Self {
        EkfConfig::DEFAULT
    }
}

/// What the filter believes, in the form the policy and the logs use.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Estimate {
    /// Estimated pose.
    pub pose: Pose,
    /// Estimated through-water surge speed (m/s).
    pub speed: f64,
    /// Estimated yaw rate (rad/s).
    pub yaw_rate: f64,
    /// The 95 % position confidence radius (m).
    pub r95: f64,
}

impl Estimate {
    /// How far from the estimated position the vehicle may be, with 95 %
    /// confidence, when a fix asked for now lands a decision later: r95
    /// plus a decision's travel at the estimated speed. What a mission's
    /// no-GPS zone is kept by (`mission::ir::Constraint::forbids_fix`).
    pub fn fix_reach(&self) -> f64 {
        self.r95.max(0.0) + self.speed.max(0.0) * crate::world::DECISION_DT
    }
}

/// Largest eigenvalue of the symmetric 2×2 matrix `[[a, b], [b, c]]`.
#[inline]
pub fn lambda_max_2x2(a: f64, b: f64, c: f64) -> f64 {
    let m = 0.5 * (a + c);
    let d = 0.5 * (a - c);
    m + (d * d + b * b).sqrt()
}

/// Whether every element is finite. A sum is finite exactly when no element
/// is NaN or infinite (barring overflow of the sum itself, which only makes
/// the test stricter), and it vectorises.
#[inline]
fn all_finite<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> bool {
    m.sum().is_finite()
}

/// `F P Fᵀ` for the Jacobian `F = I + G` of the motion model, whose only
/// non-zero off-identity entries are `g = [G02, G03, G04, G12, G13, G14,
/// G24]`: three rows and then three columns change, about 70 multiply-adds
/// instead of 250 for the dense product.
#[inline]
pub fn propagate(p: &Covariance, g: [f64; 7]) -> Covariance {
    let [g02, g03, g04, g12, g13, g14, g24] = g;
    let mut a = *p;
    let (p2, p3, p4) = (p.row(2).into_owned(), p.row(3).into_owned(), p.row(4).into_owned());
    a.set_row(0, &(p.row(0) + p2 * g02 + p3 * g03 + p4 * g04));
    a.set_row(1, &(p.row(1) + p2 * g12 + p3 * g13 + p4 * g14));
    a.set_row(2, &(p2 + p4 * g24));
    let (a2, a3, a4) = (
        a.column(2).into_owned(),
        a.column(3).into_owned(),
        a.column(4).into_owned(),
    );
    let c0 = a.column(0) + a2 * g02 + a3 * g03 + a4 * g04;
    let c1 = a.column(1) + a2 * g12 + a3 * g13 + a4 * g14;
    a.set_column(0, &c0);
    a.set_column(1, &c1);
    a.set_column(2, &(a2 + a4 * g24));
    a
}

/// A GPS fix's innovation: the fix minus the estimated position, and its
/// covariance (the position's plus the fix's noise), from
/// [`Ekf::gps_innovation`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Innovation {
    /// Fix − estimate (m).
    pub nu: Vec2,
    /// Its covariance `[xx, xy, yy]` (m²).
    pub s: [f64; 3],
}

impl Innovation {
    /// The normalised innovation squared νᵀS⁻¹ν: χ²₂-distributed for a
    /// consistent filter and an honest fix. Infinite for a non-finite
    /// innovation or a covariance that is not positive definite.
    pub fn nis(&self) -> f64 {
        let [a, b, c] = self.s;
        let det = a * c - b * b;
        if !self.nu.is_finite() || !det.is_finite() || det <= 0.0 || a <= 0.0 {
            return f64::INFINITY;
        }
        let (x, y) = (self.nu.x, self.nu.y);
        (c * x * x - 2.0 * b * x * y + a * y * y) / det
    }

    /// The difference of two innovations, with the sum of their
    /// covariances: its NIS says whether two fixes that disagree with the
    /// estimate agree with each other (the estimate moved off, rather than
    /// the receiver).
    pub fn minus(&self, other: &Innovation) -> Innovation {
        Innovation {
            nu: self.nu - other.nu,
            s: [self.s[0] + other.s[0], self.s[1] + other.s[1], self.s[2] + other.s[2]],
        }
    }
}

/// The extended Kalman filter.
#[derive(Clone, Debug)]
pub struct Ekf {
    config: EkfConfig,
    x: State,
    p: Covariance,
    drift: f64,
    t: f64,
    // Variances, precomputed from `config`.
    q_pos: f64,
    q_psi: f64,
    q_v: f64,
    q_omega: f64,
    r_psi: f64,
    r_omega: f64,
    r_v: f64,
    r_gps: f64,
}

fn sq(x: f64) -> f64 {
    if x.is_finite() { x * x } else { 0.0 }
}

impl Ekf {
    /// A filter that starts at a known `pose`, at rest, with the initial
    /// standard deviations of `config`.
    pub fn new(pose: Pose, config: EkfConfig) -> Ekf {
        let mut p = Covariance::zeros();
        for (i, s) in config.initial_sigma.iter().enumerate() {
            p[(i, i)] = sq(*s).max(1e-12);
        }
        let pos = if pose.position.is_finite() {
            pose.position
        } else {
            Vec2::default()
        };
        let x = State::new(pos.x, pos.y, wrap_pi(pose.heading), 0.0, 0.0);
        Ekf::with_prior(x, p, config)
    }

    /// A filter with an explicit prior mean and covariance. A non-finite
    /// prior is replaced by zeros and the configured initial covariance.
    pub fn with_prior(mean: State, covariance: Covariance, config: EkfConfig) -> Ekf {
        let mut x = mean;
        let mut p = 0.5 * (covariance + covariance.transpose());
        if !x.iter().all(|v| v.is_finite()) {
            x = State::zeros();
        }
        if !p.iter().all(|v| v.is_finite()) {
            p = Covariance::zeros();
            for (i, s) in config.initial_sigma.iter().enumerate() {
                p[(i, i)] = sq(*s).max(1e-12);
            }
        }
        x[IPSI] = wrap_pi(x[IPSI]);
        Ekf {
            config,
            x,
            p,
            drift: 0.0,
            t: 0.0,
            q_pos: sq(config.position_noise),
            q_psi: sq(config.heading_noise),
            q_v: sq(config.speed_noise),
            q_omega: sq(config.yaw_rate_noise),
            r_psi: sq(config.r_heading).max(1e-12),
            r_omega: sq(config.r_yaw_rate).max(1e-12),
            r_v: sq(config.r_speed).max(1e-12),
            r_gps: sq(config.r_gps).max(1e-12),
        }
    }

    /// The noise parameters.
    pub fn config(&self) -> &EkfConfig {
        &self.config
    }

    /// The state mean `(x, y, ψ, v, ω)`.
    pub fn mean(&self) -> &State {
        &self.x
    }

    /// The state covariance.
    pub fn covariance(&self) -> &Covariance {
        &self.p
    }

    /// Time the filter has been predicted over (s).
    pub fn time(&self) -> f64 {
        self.t
    }

    /// The current drift standard deviation `ℓ` per axis (m).
    pub fn drift(&self) -> f64 {
        self.drift
    }

    /// Estimated position.
    pub fn position(&self) -> Vec2 {
        Vec2::new(self.x[IX], self.x[IY])
    }

    /// Estimated pose.
    pub fn pose(&self) -> Pose {
        Pose {
            position: self.position(),
            heading: self.x[IPSI],
        }
    }

    /// Everything at once.
    pub fn estimate(&self) -> Estimate {
        Estimate {
            pose: self.pose(),
            speed: self.x[IV],
            yaw_rate: self.x[IOMEGA],
            r95: self.r95(),
        }
    }

    /// Largest eigenvalue of the position covariance (m²).
    pub fn lambda_max_xy(&self) -> f64 {
        lambda_max_2x2(self.p[(IX, IX)], self.p[(IX, IY)], self.p[(IY, IY)])
    }

    /// The 95 % confidence radius of the position, `√(5.991 · λmax(P_xy))` (m).
    pub fn r95(&self) -> f64 {
        (CHI2_2_95 * self.lambda_max_xy().max(0.0)).sqrt()
    }

    /// Normalised estimation error squared of the position against the
    /// true position `truth` (χ²₂-distributed when the filter is consistent).
    pub fn nees_position(&self, truth: Vec2) -> f64 {
        let (a, b, c) = (self.p[(IX, IX)], self.p[(IX, IY)], self.p[(IY, IY)]);
        let det = a * c - b * b;
        if det.is_nan() || det <= 0.0 {
            return f64::INFINITY;
        }
        let ex = truth.x - self.x[IX];
        let ey = truth.y - self.x[IY];
        (c * ex * ex - 2.0 * b * ex * ey + a * ey * ey) / det
    }

    /// The innovation of a GPS fix at `z` whose stated accuracy is `sigma`
    /// (m, one axis): the fix minus the estimate, with the position's
    /// covariance plus the fix noise, the larger of the filter's `r_gps` and
    /// `sigma`² per axis. Reading it changes nothing.
    pub fn gps_innovation(&self, z: Vec2, sigma: f64) -> Innovation {
        let r = self.fix_noise(sigma);
        Innovation {
            nu: Vec2::new(z.x - self.x[IX], z.y - self.x[IY]),
            s: [self.p[(IX, IX)] + r, self.p[(IX, IY)], self.p[(IY, IY)] + r],
        }
    }

    /// Propagates the state and covariance by `dt` seconds.
    pub fn predict(&mut self, dt: f64) {
        if dt.is_nan() || dt <= 0.0 || dt.is_infinite() {
            return;
        }
        let (psi, v, w) = (self.x[IPSI], self.x[IV], self.x[IOMEGA]);
        let half = 0.5 * w * dt;
        let (s, c) = (psi + half).sin_cos();
        let vdt = v * dt;
        // State.
        self.x[IX] += vdt * c;
        self.x[IY] += vdt * s;
        self.x[IPSI] = wrap_pi(psi + w * dt);
        // Jacobian F = I + G; only five entries of G are non-zero.
        let g02 = -vdt * s;
        let g03 = dt * c;
        let g04 = g02 * 0.5 * dt;
        let g12 = vdt * c;
        let g13 = dt * s;
        let g14 = g12 * 0.5 * dt;
        let g24 = dt;
        let mut p = propagate(&self.p, [g02, g03, g04, g12, g13, g14, g24]);
        // Process noise: white terms plus the drift term.
        let sigma_d = (sq(self.config.drift_velocity) + sq(self.config.drift_speed_fraction * v)).sqrt();
        let l0 = self.drift;
        let l1 = l0 + sigma_d * dt;
        let q_xy = self.q_pos * dt + (l1 * l1 - l0 * l0);
        p[(IX, IX)] += q_xy;
        p[(IY, IY)] += q_xy;
        p[(IPSI, IPSI)] += self.q_psi * dt;
        p[(IV, IV)] += self.q_v * dt;
        p[(IOMEGA, IOMEGA)] += self.q_omega * dt;
        if all_finite(&p) {
            self.p = 0.5 * (p + p.transpose());
            self.drift = l1;
        }
        self.t += dt;
    }

    /// A scalar update of state component `i` with innovation `nu` and
    /// measurement variance `r`. Returns whether it was applied.
    #[inline]
    fn update_component(&mut self, i: usize, nu: f64, r: f64) -> bool {
        let s = self.p[(i, i)] + r;
        if s.is_nan() || s <= 0.0 || s.is_infinite() || !nu.is_finite() {
            return false;
        }
        let ph: State = self.p.column(i).into_owned();
        let k = ph / s;
        let x = self.x + k * nu;
        let p = self.p - k * ph.transpose();
        if !all_finite(&x) || !all_finite(&p) {
            return false;
        }
        self.x = x;
        self.x[IPSI] = wrap_pi(self.x[IPSI]);
        self.p = 0.5 * (p + p.transpose());
        true
    }

    /// Puts the position at a fix `z` (stated accuracy `sigma`, m per axis),
    /// forgetting what the filter believed about it: the position's
    /// variance becomes the fix noise (the larger of `r_gps` and `sigma`²),
    /// its correlations with the rest of the state zero, and the drift term
    /// zero. For when the estimate, not the fix, is known to be wrong; a
    /// non-finite fix changes nothing.
    pub fn reset_position(&mut self, z: Vec2, sigma: f64) -> bool {
        if !z.is_finite() {
            return false;
        }
        let r = self.fix_noise(sigma);
        self.x[IX] = z.x;
        self.x[IY] = z.y;
        for i in [IX, IY] {
            for j in 0..self.p.ncols() {
                self.p[(i, j)] = 0.0;
                self.p[(j, i)] = 0.0;
            }
            self.p[(i, i)] = r;
        }
        self.drift = 0.0;
        true
    }

    /// Updates with a measured heading (rad); the innovation is wrapped.
    pub fn update_heading(&mut self, z: f64) -> bool {
        if !z.is_finite() {
            return false;
        }
        let nu = wrap_pi(z - self.x[IPSI]);
        self.update_component(IPSI, nu, self.r_psi)
    }

    /// Updates with a measured yaw rate (rad/s).
    pub fn update_yaw_rate(&mut self, z: f64) -> bool {
        if !z.is_finite() {
            return false;
        }
        self.update_component(IOMEGA, z - self.x[IOMEGA], self.r_omega)
    }

    /// Updates with a measured through-water surge speed (m/s).
    pub fn update_water_speed(&mut self, z: f64) -> bool {
        if !z.is_finite() {
            return false;
        }
        self.update_component(IV, z - self.x[IV], self.r_v)
    }

    /// Updates with a GPS position fix (noise `r_gps` per axis) and removes
    /// the drift it observes.
    pub fn update_gps(&mut self, z: Vec2) -> bool {
        self.update_gps_with(z, self.r_gps)
    }

    /// Updates with a GPS fix whose receiver states `sigma` (m per axis):
    /// its noise is the larger of `r_gps` and `sigma`², so a receiver that
    /// says it is worse than the filter assumes is believed, and one that
    /// says it is better is not. The simulator's fixes state `r_gps`'s own
    /// 0.5 m, so for them this is [`Ekf::update_gps`] to the bit.
    pub fn update_gps_fix(&mut self, z: Vec2, sigma: f64) -> bool {
        self.update_gps_with(z, self.fix_noise(sigma))
    }

    /// The noise variance per axis of a fix that states `sigma`.
    fn fix_noise(&self, sigma: f64) -> f64 {
        let stated = if sigma.is_finite() && sigma > 0.0 {
            sigma * sigma
        } else {
            0.0
        };
        self.r_gps.max(stated)
    }

    fn update_gps_with(&mut self, z: Vec2, r: f64) -> bool {
        if !z.is_finite() {
            return false;
        }
        let prior = 0.5 * (self.p[(IX, IX)] + self.p[(IY, IY)]);
        let okx = self.update_component(IX, z.x - self.x[IX], r);
        let oky = self.update_component(IY, z.y - self.x[IY], r);
        if okx || oky {
            let k = if prior > 0.0 { prior / (prior + r) } else { 0.0 };
            self.drift *= 1.0 - k;
        }
        okx && oky
    }

    /// One IMU sample: predict over its window, then the three updates.
    #[inline]
    pub fn process_sample(&mut self, s: &ImuSample) {
        self.predict(s.dt);
        self.update_heading(s.heading);
        self.update_yaw_rate(s.yaw_rate);
        self.update_water_speed(s.water_speed);
    }

    /// A decision step's readings: every IMU sample, then the GPS fix if any.
    pub fn process(&mut self, readings: &SensorReadings) {
        for s in &readings.samples {
            self.process_sample(s);
        }
        if let Some(fix) = readings.gps {
            self.update_gps(fix.position);
        }
    }
}

#[cfg(test)]
mod tests;
