//! The simulated world a plan runs in with `--target sim` (DESIGN §4): a map,
//! a Surveyor-class vessel, the disturbances that push it, its sensors, and
//! a seeded random number generator.
//!
//! Time advances in decision steps of [`DECISION_DT`] = 1 s, each made of
//! [`SUBSTEPS_PER_STEP`] physics substeps of [`PHYSICS_DT`] = 0.05 s (20 Hz).
//! An [`Action`] is held over the whole step. Each step returns a
//! [`StepOutcome`]: the sensor readings the estimator needs (ten IMU samples
//! integrated over the substeps and, when the action asked for it, a GPS fix
//! at the end of the step), the collisions that began in the step, and the
//! true state for evaluation and logging.
//!
//! **Determinism.** All randomness comes from ChaCha8 streams derived from
//! the episode seed: stream 0 draws the disturbances, stream 1 the IMU noise,
//! stream 2 the GPS noise. The same seed and the same actions give a
//! bit-identical trajectory, and asking for GPS fixes never changes the true
//! trajectory or the IMU noise (only which fixes are drawn).
//!
//! **Bad input never panics.** Actions are sanitised ([`Action::sanitized`]);
//! a start pose that is not finite or not in open water is an error from
//! [`World::new`].

#![warn(missing_docs)]

pub mod collision;
pub mod completion;
pub mod disturbance;
pub mod sensors;
pub mod vessel;

pub use collision::{Collision, CollisionModel, SHORE};
pub use disturbance::{Disturbance, DisturbanceConfig};
pub use sensors::{GpsFix, ImuSample, SAMPLES_PER_STEP, SensorConfig, SensorErrors, SensorReadings, Sensors};
pub use vessel::{Action, AutopilotParams, Pose, THROTTLE_MAX, Vessel, VesselParams, VesselState, wrap_2pi, wrap_pi};

use crate::map::Map;
use crate::map::geometry::Vec2;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

/// Length of a decision step (s).
pub const DECISION_DT: f64 = 1.0;

/// Physics substeps per decision step.
pub const SUBSTEPS_PER_STEP: usize = 20;

/// Length of a physics substep (s).
pub const PHYSICS_DT: f64 = DECISION_DT / SUBSTEPS_PER_STEP as f64;

/// Physics substeps per IMU sample.
pub const SUBSTEPS_PER_SAMPLE: usize = SUBSTEPS_PER_STEP / SAMPLES_PER_STEP;

/// Everything that parameterises a world besides the map, start and seed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct WorldConfig {
    /// The hull.
    pub vessel: VesselParams,
    /// The heading autopilot.
    pub autopilot: AutopilotParams,
    /// The statistics of the disturbances.
    pub disturbance: DisturbanceConfig,
    /// The statistics of the sensor errors.
    pub sensors: SensorConfig,
}

impl WorldConfig {
    /// Still water and perfect sensors: for testing the dynamics.
    pub fn calm() -> WorldConfig {
        WorldConfig {
            disturbance: DisturbanceConfig::CALM,
            sensors: SensorConfig::PERFECT,
            ..WorldConfig::default()
        }
    }
}

/// Why a world could not be made.
#[derive(Clone, Debug, PartialEq)]
pub enum WorldError {
    /// The start pose has a NaN or infinite component.
    StartNotFinite(Pose),
    /// The start position is on land or too close to the shore for the hull.
    StartOnShore {
        /// The start position.
        position: Vec2,
    },
    /// The start position is inside, or too close to, an obstacle.
    StartInObstacle {
        /// The start position.
        position: Vec2,
        /// The obstacle's name.
        name: String,
    },
}

impl std::fmt::Display for WorldError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            WorldError::StartNotFinite(p) => {
                write!(
                    f,
                    "start pose ({}, {}, {}) is not finite",
                    p.position.x, p.position.y, p.heading
                )
            }
            WorldError::StartOnShore { position } => write!(
                f,
                "start position ({:.2}, {:.2}) is not in open water (outside the water polygon or closer to the shore than the hull radius)",
                position.x, position.y
            ),
            WorldError::StartInObstacle { position, name } => write!(
                f,
                "start position ({:.2}, {:.2}) is inside or against the obstacle `{name}`",
                position.x, position.y
            ),
        }
    }
}

impl std::error::Error for WorldError {}

/// What one decision step produced.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StepOutcome {
    /// Time at the end of the step (s since the episode start).
    pub t: f64,
    /// The action as executed (sanitised).
    pub action: Action,
    /// What the estimator gets.
    pub readings: SensorReadings,
    /// Collisions that began during the step.
    pub collisions: Vec<Collision>,
    /// The true state at the end of the step (for evaluation only).
    pub truth: VesselState,
}

/// One episode of the simulated world.
#[derive(Clone, Debug)]
pub struct World {
    config: WorldConfig,
    seed: u64,
    t: f64,
    substeps: u64,
    steps: u64,
    vessel: Vessel,
    setpoint: f64,
    disturbance: Disturbance,
    sensors: Sensors,
    collision: CollisionModel,
    collisions: Vec<Collision>,
    rng_world: ChaCha8Rng,
    rng_imu: ChaCha8Rng,
    rng_gps: ChaCha8Rng,
}

fn rng(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(stream);
    r
}

impl World {
    /// A world on `map` with the vessel at rest at `start`, default
    /// statistics, and randomness from `seed`.
    pub fn new(map: &Map, start: Pose, seed: u64) -> Result<World, WorldError> {
        World::with_config(map, start, seed, WorldConfig::default())
    }

    /// A world with explicit statistics.
    pub fn with_config(map: &Map, start: Pose, seed: u64, config: WorldConfig) -> Result<World, WorldError> {
        if !start.is_finite() {
            return Err(WorldError::StartNotFinite(start));
        }
        let collision = CollisionModel::new(map, config.vessel.hull_radius);
        let p = start.position;
        let hull = collision.hull_radius();
        for i in 0..collision.len() {
            if let Some(prox) = collision.proximity(i, p)
                && prox.clearance < hull
            {
                return Err(if i == 0 {
                    WorldError::StartOnShore { position: p }
                } else {
                    WorldError::StartInObstacle {
                        position: p,
                        name: collision.name(i).to_string(),
                    }
                });
            }
        }
        let mut rng_world = rng(seed, 0);
        let mut rng_imu = rng(seed, 1);
        let rng_gps = rng(seed, 2);
        let disturbance = Disturbance::new(map, config.disturbance, PHYSICS_DT, &mut rng_world);
        let sensors = Sensors::new(config.sensors, &mut rng_imu);
        let vessel = Vessel::new(config.vessel, config.autopilot, start);
        let setpoint = wrap_2pi(vessel.state().pose.heading);
        Ok(World {
            config,
            seed,
            t: 0.0,
            substeps: 0,
            steps: 0,
            vessel,
            setpoint,
            disturbance,
            sensors,
            collision,
            collisions: Vec::new(),
            rng_world,
            rng_imu,
            rng_gps,
        })
    }

    /// The statistics this world was made with.
    pub fn config(&self) -> &WorldConfig {
        &self.config
    }

    /// The episode seed.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// Time since the episode start (s).
    pub fn time(&self) -> f64 {
        self.t
    }

    /// Decision steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// The true vessel state (for evaluation and logging only).
    pub fn truth(&self) -> &VesselState {
        self.vessel.state()
    }

    /// The true pose (for evaluation and logging only).
    pub fn true_pose(&self) -> Pose {
        self.vessel.state().pose
    }

    /// The vessel model.
    pub fn vessel(&self) -> &Vessel {
        &self.vessel
    }

    /// The heading setpoint the autopilot is tracking (rad, [0, 2π)).
    pub fn setpoint(&self) -> f64 {
        self.setpoint
    }

    /// This episode's disturbances (for evaluation and logging only).
    pub fn disturbance(&self) -> &Disturbance {
        &self.disturbance
    }

    /// The sensor suite, with its hidden errors (for evaluation only).
    pub fn sensors(&self) -> &Sensors {
        &self.sensors
    }

    /// The collision geometry.
    pub fn collision_model(&self) -> &CollisionModel {
        &self.collision
    }

    /// Every collision so far, in order.
    pub fn collisions(&self) -> &[Collision] {
        &self.collisions
    }

    /// GPS fixes taken so far.
    pub fn gps_fixes(&self) -> u64 {
        self.sensors.fixes()
    }

    /// One physics substep: disturbances, dynamics, contact. Appends new
    /// collisions to `out`.
    #[inline]
    fn substep(&mut self, throttle: f64, alpha: f64, out: &mut Vec<Collision>) {
        let p = self.vessel.state().pose.position;
        let water = self.disturbance.water_velocity(p);
        let yaw = self.disturbance.yaw_moment();
        self.vessel.substep(throttle, alpha, water, yaw, PHYSICS_DT);
        self.disturbance.advance(&mut self.rng_world);
        // Time from a counter, so it does not drift by rounding.
        self.substeps += 1;
        self.t = self.substeps as f64 / SUBSTEPS_PER_STEP as f64 * DECISION_DT;
        let s = self.vessel.state_mut();
        // Contact stops the motion into what was hit and keeps the rest:
        // the hull slides along a shore and can still thrust away from it.
        // Why (session 17): stopping it dead on every touching substep
        // pinned a boat to the shore for the rest of a run wherever the
        // current set onto the shore, since it never got the speed to beat
        // the current (an evaluation run sat there 400 s, fixing each
        // second, at full throttle pointed away).
        let ground = s.ground_velocity;
        for n in self.collision.resolve(self.t, &mut s.pose.position, ground, out) {
            let (sn, cs) = s.pose.heading.sin_cos();
            let through = Vec2::new(cs * s.surge - sn * s.sway, sn * s.surge + cs * s.sway);
            let into = through.dot(n).min(0.0);
            let kept = through - n * into;
            s.surge = cs * kept.x + sn * kept.y;
            s.sway = -sn * kept.x + cs * kept.y;
            let g = s.ground_velocity;
            s.ground_velocity = g - n * g.dot(n).min(0.0);
        }
    }

    fn sanitize(&mut self, action: Action) -> Action {
        let a = action.sanitized(self.setpoint);
        self.setpoint = a.heading;
        a
    }

    /// Advances the true dynamics by `substeps` physics substeps under
    /// `action`, without sensing (fast-forward, benchmarks). Collisions are
    /// recorded as usual; a GPS request is ignored.
    pub fn advance_physics(&mut self, action: Action, substeps: usize) {
        let a = self.sanitize(action);
        let mut new = Vec::new();
        for _ in 0..substeps {
            self.substep(a.throttle, a.heading, &mut new);
        }
        self.collisions.extend(new);
    }

    /// Advances one IMU sample window ([`SUBSTEPS_PER_SAMPLE`] substeps,
    /// 0.1 s) under the sanitised action `a`, appending new collisions to
    /// `out`. The one code path of [`World::step`] and [`World::sense`].
    fn sample_window(&mut self, a: Action, out: &mut Vec<Collision>) -> ImuSample {
        for _ in 0..SUBSTEPS_PER_SAMPLE {
            self.substep(a.throttle, a.heading, out);
            self.sensors.accumulate(self.vessel.state(), PHYSICS_DT);
        }
        self.sensors.sample(self.t, self.vessel.state(), &mut self.rng_imu)
    }

    /// Advances one IMU sample window (0.1 s) under `action` and returns its
    /// sample: the sub-step a vehicle served over MAVLink runs on, so a new
    /// setpoint takes effect within 0.1 s. Ten calls with the same action
    /// advance the world exactly as one [`World::step`] (same trajectory, same
    /// samples); collisions are recorded as usual and a GPS request is
    /// ignored (ask [`World::gps_fix`]). It does not count as a decision step.
    pub fn sense(&mut self, action: Action) -> ImuSample {
        let a = self.sanitize(action);
        let mut new = Vec::new();
        let s = self.sample_window(a, &mut new);
        self.collisions.extend(new);
        s
    }

    /// Takes (and counts) a GPS fix of the true position now.
    pub fn gps_fix(&mut self) -> GpsFix {
        let p = self.vessel.state().pose.position;
        self.sensors.gps_fix(self.t, p, &mut self.rng_gps)
    }

    /// Advances one decision step under `action` and reports what happened.
    pub fn step(&mut self, action: Action) -> StepOutcome {
        let a = self.sanitize(action);
        let mut new = Vec::new();
        let mut readings = SensorReadings::default();
        for sample in readings.samples.iter_mut() {
            *sample = self.sample_window(a, &mut new);
        }
        if a.exact_fix {
            readings.gps = Some(self.gps_fix());
        }
        self.steps += 1;
        if !new.is_empty() {
            self.collisions.extend(new.iter().cloned());
        }
        StepOutcome {
            t: self.t,
            action: a,
            readings,
            collisions: new,
            truth: *self.vessel.state(),
        }
    }
}

#[cfg(test)]
mod tests;
