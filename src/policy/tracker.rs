//! The TSUM-guided route tracker: the rule-based policy behind the
//! [`Policy`](super::Policy) interface that `guidec run` uses until trained
//! G-SAC weights ship.
//!
//! - Heading α: the bearing to the observation's steering goal (pure
//!   pursuit, [`LOOKAHEAD_M`](super::observation::LOOKAHEAD_M) ahead on the
//!   leg's route).
//! - Throttle λ: cruise, eased off in sharp turns and on a goal leg's last
//!   metres so the boat stops inside the tolerance instead of overshooting.
//! - η: an exact fix when the uncertainty u(s) has grown past
//!   `fix_fraction` × U^τ(x̂) — the TSUM says how much uncertainty the task
//!   tolerates here — unless the mission's GPS budget is spent or the
//!   estimate is inside a no-GPS zone.

use super::learned::FixMask;
use super::{Observation, Policy};
use crate::plan::Plan;
use crate::world::{Action, THROTTLE_MAX, wrap_2pi};

/// Every tunable of the tracker.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackerConfig {
    /// Throttle on straight stretches (N·m).
    pub cruise_throttle: f64,
    /// Throttle floor while turning or arriving (N·m).
    pub min_throttle: f64,
    /// Heading error (rad) beyond which the throttle drops to the floor.
    pub turn_slowdown_rad: f64,
    /// Distance to a goal (m) inside which the throttle ramps down.
    pub arrive_m: f64,
    /// A fix is taken when u > fix_fraction × U^τ.
    pub fix_fraction: f64,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        TrackerConfig {
            cruise_throttle: THROTTLE_MAX,
            min_throttle: 20.0,
            turn_slowdown_rad: 1.2,
            arrive_m: 6.0,
            fix_fraction: 0.6,
        }
    }
}

/// The tracker's state for one run.
#[derive(Clone, Debug)]
pub struct Tracker {
    config: TrackerConfig,
    mask: FixMask,
}

impl Tracker {
    pub fn new(config: TrackerConfig) -> Tracker {
        Tracker {
            config,
            mask: FixMask::default(),
        }
    }
}

impl Policy for Tracker {
    fn name(&self) -> &str {
        "tracker"
    }

    fn reset(&mut self, plan: &Plan, _map: &crate::map::Map, _seed: u64) {
        self.mask = FixMask::new(plan);
    }

    fn act(&mut self, obs: &Observation) -> Action {
        let c = &self.config;
        let heading = wrap_2pi(obs.estimate.pose.heading + obs.theta_goal);
        let turn = (obs.theta_goal.abs() / c.turn_slowdown_rad).min(1.0);
        let mut throttle = c.cruise_throttle - (c.cruise_throttle - c.min_throttle) * turn;
        if obs.goal_leg && obs.d_goal < c.arrive_m {
            let f = (obs.d_goal / c.arrive_m).clamp(0.0, 1.0);
            throttle = throttle.min(c.min_throttle + (c.cruise_throttle - c.min_throttle) * f);
        }
        let exact_fix = self
            .mask
            .apply(obs.u > c.fix_fraction * obs.u_tau, obs.estimate.pose.position);
        Action::new(throttle, heading, exact_fix)
    }
}
