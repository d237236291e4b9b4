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
//!   `fix_fraction` × the smallest U^τ at x̂ and `fix_ahead_steps` crop
//!   steps (4 m each) ahead toward the steering goal — the TSUM says how
//!   much uncertainty the task tolerates here and just ahead, so the fix
//!   comes before a tight corridor is entered, not inside it — unless the
//!   mission's GPS budget is spent or the estimate is inside a no-GPS zone.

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
    /// A fix is taken when u > fix_fraction × U^τ (the smallest nearby).
    pub fix_fraction: f64,
    /// How far ahead the TSUM counts, in crop steps (4 m) along the bearing
    /// to the steering goal (0: U^τ(x̂) alone). 1 since session 10: on the
    /// validation episodes (`guidec eval --methods tracker --seed 1000
    /// --trials 30`) 0, 1, 2 steps gave mean TCR 95.9, 96.8, 97.3 % with
    /// 14.4, 17.0, 22.0 fixes per episode; with 0 it entered the central
    /// fountain's circle of `missions/paper/fig3-fountains.yaml` with u at
    /// 3.7 m and left the corridor.
    pub fix_ahead_steps: usize,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        TrackerConfig {
            cruise_throttle: THROTTLE_MAX,
            min_throttle: 20.0,
            turn_slowdown_rad: 1.2,
            arrive_m: 6.0,
            fix_fraction: 0.6,
            fix_ahead_steps: 1,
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
            .apply(obs.u > c.fix_fraction * obs.nearby_tolerance(c.fix_ahead_steps), obs);
        Action::new(throttle, heading, exact_fix)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::geometry::Vec2;

    /// An observation at (50, 50) with U^τ 10 m everywhere but one crop
    /// sample, 4 m east of the estimate, at 2 m.
    fn obs_steering_to(goal: Vec2) -> Observation {
        Observation::test_at_50_50(goal, 3.0, 10.0, 2.0)
    }

    #[test]
    fn the_fix_rule_sees_a_tight_tolerance_ahead_but_not_behind() {
        // steering east: the 2 m sample is one crop step ahead
        let east = obs_steering_to(Vec2::new(53.0, 50.0));
        assert!((east.nearby_tolerance(1) - 2.0).abs() < 1e-9);
        assert!((east.nearby_tolerance(0) - 10.0).abs() < 1e-9, "0 steps: U^τ(x̂) alone");
        // steering west: it is behind
        let west = obs_steering_to(Vec2::new(47.0, 50.0));
        assert!((west.nearby_tolerance(1) - 10.0).abs() < 1e-9);
        // north-east: halfway between samples, bilinear
        let ne = obs_steering_to(Vec2::new(52.0, 52.0));
        let v = ne.nearby_tolerance(1);
        assert!(v > 2.0 && v < 10.0, "{v}");
        // and the rule: u 3 m > 0.6 × 2 m ahead, a fix; not for the west
        let mut t = Tracker::new(TrackerConfig::default());
        assert!(t.act(&east).exact_fix);
        assert!(!t.act(&west).exact_fix);
    }
}
