//! The simulated vehicle: a Surveyor-class autonomous surface vessel in
//! three degrees of freedom (surge, sway, yaw), with the onboard autopilot
//! that turns the paper's action `a_t = (λ_t, α_t, η_t)` into thrust and a
//! yaw moment (DESIGN §4).
//!
//! The hull is a small twin-thruster catamaran: about 1.8 m long and 0.9 m in
//! beam, 60 kg with its water-quality sonde, yaw inertia
//! `m (L² + B²) / 12 ≈ 20 kg·m²`. The model is Fossen's manoeuvring model
//! with a diagonal mass matrix (rigid body plus added mass), the Coriolis and
//! centripetal terms that follow from it (including the Munk moment), and
//! linear plus quadratic damping in each axis:
//!
//! ```text
//! m11 u̇ = X + m22 v r − (Xu + Xuu |u|) u
//! m22 v̇ =   − m11 u r − (Yv + Yvv |v|) v
//! m33 ṙ = N − (m22 − m11) u v − (Nr + Nrr |r|) r
//! ```
//!
//! `(u, v, r)` are velocities relative to the water; the position moves with
//! the water: `ṗ = R(ψ) (u, v) + w(p, t)` where `w` is the water velocity
//! (current, fountain out-flow, turbulence; see
//! [`disturbance`](super::disturbance)). The surge damping is calibrated so
//! that full throttle (λ = 85) gives exactly 2 m/s in still water.
//!
//! Integration is semi-implicit: the damping is taken at the new velocity
//! (linearised about the old one), which is unconditionally stable and has
//! the exact steady state, then the pose moves with the new velocity.
//!
//! The autopilot is a cascade that acts as a PD on the heading error wrapped
//! to (−π, π]: the outer loop asks for a yaw rate `K_ψ · e`, limited to
//! `±max_yaw_rate`; the inner loop drives the moment `K_r (r_cmd − r)` plus a
//! damping feed-forward, limited to `±max_yaw_moment`. The two thrusters
//! can turn the boat in place, so steering works at zero throttle.

use crate::map::geometry::Vec2;
use serde::Serialize;
use std::f64::consts::{PI, TAU};

/// Largest throttle setpoint λ (the paper's unit, N·m).
pub const THROTTLE_MAX: f64 = 85.0;

/// Wraps an angle into (−π, π]. Non-finite input gives 0.
pub fn wrap_pi(a: f64) -> f64 {
    if !a.is_finite() {
        return 0.0;
    }
    if a > -PI && a <= PI {
        return a;
    }
    let w = (a + PI).rem_euclid(TAU) - PI;
    if w <= -PI { w + TAU } else { w }
}

/// Wraps an angle into [0, 2π). Non-finite input gives 0.
pub fn wrap_2pi(a: f64) -> f64 {
    if !a.is_finite() {
        return 0.0;
    }
    if (0.0..TAU).contains(&a) {
        return a;
    }
    let w = a.rem_euclid(TAU);
    // `rem_euclid` can round up to exactly 2π for tiny negative inputs.
    if w >= TAU { 0.0 } else { w }
}

/// One decision-step command, exactly the paper's `a_t = (λ_t, α_t, η_t)`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Action {
    /// Throttle setpoint λ ∈ [0, 85] (N·m in the paper's units); values
    /// outside are clamped, NaN means 0.
    pub throttle: f64,
    /// Heading setpoint α in radians counter-clockwise from east, taken
    /// modulo 2π; a non-finite value keeps the previous setpoint.
    pub heading: f64,
    /// Localization mode η: `true` asks for an exact (GPS) fix at the end of
    /// the step, `false` is the noisy dead-reckoning mode.
    pub exact_fix: bool,
}

impl Action {
    /// An action from its three parts (not yet sanitised).
    pub const fn new(throttle: f64, heading: f64, exact_fix: bool) -> Action {
        Action {
            throttle,
            heading,
            exact_fix,
        }
    }

    /// The action made safe to execute: throttle clamped into [0, 85] (NaN
    /// gives 0), heading wrapped into [0, 2π) (a non-finite heading gives
    /// `fallback_heading`, normally the previous setpoint).
    pub fn sanitized(self, fallback_heading: f64) -> Action {
        let throttle = if self.throttle.is_nan() {
            0.0
        } else {
            self.throttle.clamp(0.0, THROTTLE_MAX)
        };
        let heading = if self.heading.is_finite() {
            wrap_2pi(self.heading)
        } else {
            wrap_2pi(fallback_heading)
        };
        Action {
            throttle,
            heading,
            exact_fix: self.exact_fix,
        }
    }
}

/// A position and heading in the local ENU frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Pose {
    /// Metres east and north of the map's south-west corner.
    pub position: Vec2,
    /// Heading ψ in radians counter-clockwise from east, in (−π, π].
    pub heading: f64,
}

impl Pose {
    /// A pose at `(x, y)` with heading `heading` (wrapped into (−π, π]).
    pub fn new(x: f64, y: f64, heading: f64) -> Pose {
        Pose {
            position: Vec2::new(x, y),
            heading: wrap_pi(heading),
        }
    }

    /// Whether every component is finite.
    pub fn is_finite(&self) -> bool {
        self.position.is_finite() && self.heading.is_finite()
    }
}

/// Rigid-body, added-mass, damping and actuator constants of the hull.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct VesselParams {
    /// Mass with payload (kg).
    pub mass: f64,
    /// Yaw moment of inertia about the centre of gravity (kg·m²).
    pub yaw_inertia: f64,
    /// Added mass in surge (kg).
    pub added_mass_surge: f64,
    /// Added mass in sway (kg).
    pub added_mass_sway: f64,
    /// Added inertia in yaw (kg·m²).
    pub added_inertia_yaw: f64,
    /// Linear surge damping Xu (N·s/m).
    pub surge_drag_linear: f64,
    /// Quadratic surge damping Xuu (N·s²/m²).
    pub surge_drag_quadratic: f64,
    /// Linear sway damping Yv (N·s/m).
    pub sway_drag_linear: f64,
    /// Quadratic sway damping Yvv (N·s²/m²).
    pub sway_drag_quadratic: f64,
    /// Linear yaw damping Nr (N·m·s).
    pub yaw_drag_linear: f64,
    /// Quadratic yaw damping Nrr (N·m·s²).
    pub yaw_drag_quadratic: f64,
    /// Surge thrust per unit of throttle (N per N·m of λ).
    pub thrust_gain: f64,
    /// Time constant of the thrusters' response to a throttle change (s).
    pub thrust_time_constant: f64,
    /// Largest yaw moment the differential thrust can make (N·m).
    pub max_yaw_moment: f64,
    /// Radius of the disc that stands for the hull in collision checks (m).
    pub hull_radius: f64,
}

impl VesselParams {
    /// The Surveyor-class hull, calibrated to 2 m/s at full throttle.
    pub const SURVEYOR: VesselParams = VesselParams {
        mass: 60.0,
        yaw_inertia: 20.0,
        added_mass_surge: 6.0,
        added_mass_sway: 30.0,
        added_inertia_yaw: 6.0,
        // 12.5 · 2 + 15 · 2² = 85 N = full thrust: top speed exactly 2 m/s.
        surge_drag_linear: 12.5,
        surge_drag_quadratic: 15.0,
        sway_drag_linear: 120.0,
        sway_drag_quadratic: 150.0,
        yaw_drag_linear: 10.0,
        yaw_drag_quadratic: 8.0,
        thrust_gain: 1.0,
        thrust_time_constant: 0.25,
        max_yaw_moment: 40.0,
        hull_radius: 0.5,
    };

    /// Steady surge speed through still water at throttle λ (m/s).
    pub fn steady_speed(&self, throttle: f64) -> f64 {
        let t = self.thrust_gain * throttle.clamp(0.0, THROTTLE_MAX);
        let (a, b) = (self.surge_drag_quadratic, self.surge_drag_linear);
        if a <= 0.0 {
            return if b > 0.0 { t / b } else { 0.0 };
        }
        (-b + (b * b + 4.0 * a * t).sqrt()) / (2.0 * a)
    }

    /// The throttle λ (N·m) whose steady surge speed through still water is
    /// `speed` (m/s): the inverse of [`VesselParams::steady_speed`], clamped
    /// to `[0, THROTTLE_MAX]`.
    pub fn throttle_for(&self, speed: f64) -> f64 {
        let v = speed.max(0.0);
        let thrust = self.surge_drag_linear * v + self.surge_drag_quadratic * v * v;
        if self.thrust_gain <= 0.0 {
            return 0.0;
        }
        (thrust / self.thrust_gain).clamp(0.0, THROTTLE_MAX)
    }
}

impl Default for VesselParams {
    fn default() -> Self {
        VesselParams::SURVEYOR
    }
}

/// Gains and limits of the onboard heading autopilot.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct AutopilotParams {
    /// Outer-loop gain: commanded yaw rate per radian of heading error (1/s).
    pub heading_gain: f64,
    /// Inner-loop gain: yaw moment per rad/s of yaw-rate error (N·m·s).
    pub rate_gain: f64,
    /// The rate limit: largest commanded yaw rate (rad/s).
    pub max_yaw_rate: f64,
}

impl AutopilotParams {
    /// The default tuning: 1 rad/s per rad, 80 N·m·s, 0.5 rad/s; nearly
    /// critically damped with the Surveyor hull (ζ ≈ 0.93).
    pub const DEFAULT: AutopilotParams = AutopilotParams {
        heading_gain: 1.0,
        rate_gain: 80.0,
        max_yaw_rate: 0.5,
    };
}

impl Default for AutopilotParams {
    fn default() -> Self {
        AutopilotParams::DEFAULT
    }
}

/// The vessel's true dynamic state.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct VesselState {
    /// Position and heading.
    pub pose: Pose,
    /// Surge speed through the water u (m/s, forward positive).
    pub surge: f64,
    /// Sway speed through the water v (m/s, to port positive).
    pub sway: f64,
    /// Yaw rate r = ψ̇ (rad/s, counter-clockwise positive).
    pub yaw_rate: f64,
    /// Thrust the thrusters deliver now (N), lagging the throttle.
    pub thrust: f64,
    /// Velocity over ground in the last substep (m/s, ENU), water included.
    pub ground_velocity: Vec2,
}

/// The hull, its autopilot and its state, advanced one physics substep at a
/// time by [`Vessel::substep`].
#[derive(Clone, Debug)]
pub struct Vessel {
    params: VesselParams,
    autopilot: AutopilotParams,
    state: VesselState,
    m11: f64,
    m22: f64,
    m33: f64,
}

impl Vessel {
    /// A vessel at rest at `pose`.
    pub fn new(params: VesselParams, autopilot: AutopilotParams, pose: Pose) -> Vessel {
        let m11 = (params.mass + params.added_mass_surge).max(1e-3);
        let m22 = (params.mass + params.added_mass_sway).max(1e-3);
        let m33 = (params.yaw_inertia + params.added_inertia_yaw).max(1e-3);
        let pose = Pose {
            position: pose.position,
            heading: wrap_pi(pose.heading),
        };
        Vessel {
            params,
            autopilot,
            state: VesselState {
                pose,
                ..VesselState::default()
            },
            m11,
            m22,
            m33,
        }
    }

    /// The hull constants.
    pub fn params(&self) -> &VesselParams {
        &self.params
    }

    /// The autopilot gains.
    pub fn autopilot(&self) -> &AutopilotParams {
        &self.autopilot
    }

    /// The true state.
    pub fn state(&self) -> &VesselState {
        &self.state
    }

    /// Mutable access to the state, for the collision response.
    pub fn state_mut(&mut self) -> &mut VesselState {
        &mut self.state
    }

    /// The yaw moment the autopilot asks for to track heading `alpha`.
    pub fn autopilot_moment(&self, alpha: f64) -> f64 {
        let ap = &self.autopilot;
        let p = &self.params;
        let e = wrap_pi(alpha - self.state.pose.heading);
        let r_cmd = (ap.heading_gain * e).clamp(-ap.max_yaw_rate, ap.max_yaw_rate);
        let r = self.state.yaw_rate;
        // Feed-forward of the damping at the commanded rate and of the Munk
        // moment (the autopilot knows its hull and its speed through the
        // water), so that steady turns reach the commanded rate exactly.
        let munk = (self.m22 - self.m11) * self.state.surge * self.state.sway;
        let ff = (p.yaw_drag_linear + p.yaw_drag_quadratic * r_cmd.abs()) * r_cmd + munk;
        (ap.rate_gain * (r_cmd - r) + ff).clamp(-p.max_yaw_moment, p.max_yaw_moment)
    }

    /// Advances one physics substep of `dt` seconds with throttle `throttle`
    /// and heading setpoint `alpha` (both already sanitised, see
    /// [`Action::sanitized`]), in water moving at `water` (m/s, ENU) with an
    /// extra disturbance yaw moment `yaw_moment` (N·m).
    #[inline]
    pub fn substep(&mut self, throttle: f64, alpha: f64, water: Vec2, yaw_moment: f64, dt: f64) {
        let p = self.params;
        let n_ap = self.autopilot_moment(alpha);
        let s = &mut self.state;
        // Thruster lag (implicit Euler).
        let target = p.thrust_gain * throttle;
        let tau = p.thrust_time_constant.max(0.0);
        s.thrust += (target - s.thrust) * (dt / (tau + dt));
        let (u, v, r) = (s.surge, s.sway, s.yaw_rate);
        let (m11, m22, m33) = (self.m11, self.m22, self.m33);
        // Forces other than damping, at the old state.
        let fx = s.thrust + m22 * v * r;
        let fy = -m11 * u * r;
        let fn_ = n_ap + yaw_moment - (m22 - m11) * u * v;
        // Semi-implicit damping.
        let du = p.surge_drag_linear + p.surge_drag_quadratic * u.abs();
        let dv = p.sway_drag_linear + p.sway_drag_quadratic * v.abs();
        let dr = p.yaw_drag_linear + p.yaw_drag_quadratic * r.abs();
        let u1 = (m11 * u + dt * fx) / (m11 + dt * du);
        let v1 = (m22 * v + dt * fy) / (m22 + dt * dv);
        let r1 = (m33 * r + dt * fn_) / (m33 + dt * dr);
        let psi = wrap_pi(s.pose.heading + r1 * dt);
        let (sn, cs) = psi.sin_cos();
        let ground = Vec2::new(cs * u1 - sn * v1 + water.x, sn * u1 + cs * v1 + water.y);
        s.surge = u1;
        s.sway = v1;
        s.yaw_rate = r1;
        s.pose.heading = psi;
        s.pose.position = Vec2::new(s.pose.position.x + ground.x * dt, s.pose.position.y + ground.y * dt);
        s.ground_velocity = ground;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wraps() {
        assert_eq!(wrap_pi(PI), PI);
        assert!((wrap_pi(-PI) - PI).abs() < 1e-12);
        assert!((wrap_pi(3.0 * PI) - PI).abs() < 1e-9);
        assert!((wrap_pi(0.5 + 4.0 * TAU) - 0.5).abs() < 1e-9);
        assert_eq!(wrap_pi(f64::NAN), 0.0);
        assert!((0.0..TAU).contains(&wrap_2pi(-1e-300)));
        assert!((0.0..TAU).contains(&wrap_2pi(1e300)));
        assert!((wrap_2pi(-0.5) - (TAU - 0.5)).abs() < 1e-12);
    }

    #[test]
    fn sanitize_clamps_and_replaces_nan() {
        let a = Action::new(f64::NAN, f64::NAN, true).sanitized(1.0);
        assert_eq!((a.throttle, a.heading, a.exact_fix), (0.0, 1.0, true));
        let b = Action::new(f64::INFINITY, f64::NEG_INFINITY, false).sanitized(f64::NAN);
        assert_eq!((b.throttle, b.heading), (THROTTLE_MAX, 0.0));
        let c = Action::new(-5.0, -0.5, false).sanitized(0.0);
        assert_eq!(c.throttle, 0.0);
        assert!((c.heading - (TAU - 0.5)).abs() < 1e-12);
    }

    #[test]
    fn calibrated_top_speed() {
        assert!((VesselParams::SURVEYOR.steady_speed(THROTTLE_MAX) - 2.0).abs() < 1e-12);
    }

    #[test]
    fn throttle_for_inverts_steady_speed() {
        let hull = VesselParams::SURVEYOR;
        // 12.5 · 0.3 + 15 · 0.3² = 5.1 N·m
        assert!((hull.throttle_for(0.3) - 5.1).abs() < 1e-12);
        for v in [0.0, 0.05, 0.3, 1.0, 1.7, 2.0] {
            assert!((hull.steady_speed(hull.throttle_for(v)) - v).abs() < 1e-9, "{v}");
        }
        assert_eq!(hull.throttle_for(-1.0), 0.0);
        assert_eq!(hull.throttle_for(3.0), THROTTLE_MAX);
    }
}
