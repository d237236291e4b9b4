//! The reward R_τ (DESIGN §6), one function for training, evaluation and
//! the run log: progress along the current leg, leg and task completion
//! bonuses, a collision penalty (terminal in training), a time cost, the
//! mission's GPS cost per exact fix, and penalties for breaking
//! constraints, a cost per second spent near the edge of a path's 3.5 m
//! corridor and a penalty when that corridor is left (the path's criterion
//! fails there), and a bonus per objective the monitor judges met (0 until
//! the models are retrained with it) — all measured on the true state
//! where there is one.

use serde::Serialize;

/// Every weight of the reward.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct RewardConfig {
    /// Per metre of progress along the current leg's route.
    pub progress_per_m: f64,
    /// Per leg completed.
    pub leg_bonus: f64,
    /// When the last leg completes.
    pub task_bonus: f64,
    /// Per collision that begins.
    pub collision_penalty: f64,
    /// Per second.
    pub time_cost: f64,
    /// Per constraint newly broken.
    pub violation_penalty: f64,
    /// Per second spent, on a path or sweep leg, more than
    /// `corridor_slack_m` from the route: the 3.5 m corridor of the
    /// perimeter and explore criteria, felt before it is left.
    pub corridor_penalty: f64,
    pub corridor_slack_m: f64,
    /// Once per path leg (circle, perimeter) whose 3.5 m corridor the
    /// truth leaves: the criterion of that objective is then failed, so it
    /// costs what a met path earns at the end of a mission, the leg bonus
    /// and the task bonus (60; 20 until session 48,
    /// `docs/rules/s48-corridor-exit-priced.md`).
    pub corridor_exit_penalty: f64,
    /// Per objective the monitor judges met (the Table I criterion, on the
    /// truth: a goal within its tolerance, a path followed inside its
    /// corridor, an area covered): the reward pays what TCR counts. 0 in
    /// every shipped model: at 20 it trades G-SAC's TCR for fixes (see
    /// ARCHITECTURE.md, sessions 12 and 14).
    pub objective_bonus: f64,
}

impl Default for RewardConfig {
    fn default() -> Self {
        RewardConfig {
            progress_per_m: 1.0,
            leg_bonus: 10.0,
            task_bonus: 50.0,
            collision_penalty: 100.0,
            time_cost: 0.1,
            violation_penalty: 20.0,
            corridor_penalty: 1.0,
            corridor_slack_m: 2.5,
            corridor_exit_penalty: 60.0,
            objective_bonus: 0.0,
        }
    }
}

/// What happened in one decision step, as the reward needs it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepFacts {
    /// Metres of route progress (negative when going back).
    pub progress_m: f64,
    /// Legs completed in the step.
    pub legs_completed: usize,
    /// The whole task completed in the step.
    pub task_completed: bool,
    /// Collisions that began.
    pub collisions: usize,
    /// Length of the step (s).
    pub dt: f64,
    /// An exact fix was taken.
    pub fix: bool,
    /// Constraints newly broken.
    pub violations: usize,
    /// Objectives newly judged met by the monitor.
    pub objectives_met: usize,
    /// Distance of the true position from the route of a path or sweep
    /// leg (m), when on one.
    pub cross_track_m: Option<f64>,
    /// Path legs whose corridor the truth left in this step (0 or 1).
    pub corridors_left: usize,
}

impl RewardConfig {
    /// R_τ for one step; `gps_cost` is the mission's cost per exact fix.
    pub fn reward(&self, f: &StepFacts, gps_cost: f64) -> f64 {
        self.progress_per_m * f.progress_m
            + self.leg_bonus * f.legs_completed as f64
            + if f.task_completed { self.task_bonus } else { 0.0 }
            - self.collision_penalty * f.collisions as f64
            - self.time_cost * f.dt
            - if f.fix { gps_cost } else { 0.0 }
            - self.violation_penalty * f.violations as f64
            + self.objective_bonus * f.objectives_met as f64
            - self.corridor_exit_penalty * f.corridors_left as f64
            - match f.cross_track_m {
                Some(d) if d > self.corridor_slack_m => self.corridor_penalty * f.dt,
                _ => 0.0,
            }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_term_has_its_sign() {
        let r = RewardConfig::default();
        let base = StepFacts {
            dt: 1.0,
            ..StepFacts::default()
        };
        let b = r.reward(&base, 2.0);
        assert!((b + 0.1).abs() < 1e-12);
        assert!(
            r.reward(
                &StepFacts {
                    progress_m: 2.0,
                    ..base
                },
                2.0
            ) > b
        );
        assert!(r.reward(&StepFacts { fix: true, ..base }, 2.0) < b);
        assert!((r.reward(&StepFacts { fix: true, ..base }, 2.0) - (b - 2.0)).abs() < 1e-12);
        assert!(r.reward(&StepFacts { collisions: 1, ..base }, 2.0) < b - 99.0);
        assert!(r.reward(&StepFacts { violations: 1, ..base }, 2.0) < b);
        // no objective bonus by default; paid per objective when set
        let met = StepFacts {
            objectives_met: 2,
            ..base
        };
        assert!((r.reward(&met, 2.0) - b).abs() < 1e-12);
        let paying = RewardConfig {
            objective_bonus: 15.0,
            ..r
        };
        assert!((paying.reward(&met, 2.0) - (b + 30.0)).abs() < 1e-12);
        let left = r.reward(
            &StepFacts {
                corridors_left: 1,
                ..base
            },
            2.0,
        );
        assert!((left - (b - 60.0)).abs() < 1e-12);
        assert_eq!(
            r.corridor_exit_penalty,
            r.leg_bonus + r.task_bonus,
            "priced as a met path's bonuses"
        );
        let inside = StepFacts {
            cross_track_m: Some(2.0),
            ..base
        };
        let outside = StepFacts {
            cross_track_m: Some(3.0),
            ..base
        };
        assert!((r.reward(&inside, 2.0) - b).abs() < 1e-12);
        assert!((r.reward(&outside, 2.0) - (b - 1.0)).abs() < 1e-12);
        assert!(
            r.reward(
                &StepFacts {
                    legs_completed: 1,
                    task_completed: true,
                    ..base
                },
                2.0
            ) > b + 59.0
        );
    }
}
