//! The executor: runs a compiled plan on a target (DESIGN §7). Each
//! decision (1 Hz of vehicle time):
//!
//! ```text
//! sensed ─▶ estimator (EKF) ─▶ observation builder ─▶ policy ─▶ shield ─▶ target
//!                   └──────────────▶ monitor (criteria, events with spans)
//! ```
//!
//! The executor owns the loop; the shield is called on every action and
//! nothing else reaches the target ([`Shield::filter`] is the only way
//! from a policy's [`Action`] to a [`Command`]). The same loop drives
//! `sim` and `asv`: only the [`Target`] differs.

pub mod link;
pub mod mavlink;
pub mod monitor;
pub mod shield;
pub mod sim;
pub mod target;
pub mod vehicle;

use crate::estimate::{Ekf, EkfConfig};
use crate::map::Map;
use crate::map::geometry::Vec2;
use crate::mission::ir::ConstraintKind;
use crate::plan::Plan;
use crate::policy::reward::{RewardConfig, StepFacts};
use crate::policy::{ObservationBuilder, Policy};
use crate::report::log::{ActionRec, EstimateRec, Event, EventKind, LogLine, Summary, TruthRec};
use crate::world::completion::{Completion, Sample};
use crate::world::{DECISION_DT, Pose, VesselState};
use monitor::Monitor;
use shield::{Shield, ShieldConfig};
use std::time::Instant;
use target::{Command, LinkState, Target, TargetError, VehicleMode};

/// Exit codes of `guidec run` (issue #7).
pub const EXIT_MET: u8 = 0;
pub const EXIT_UNMET: u8 = 1;
pub const EXIT_BAD_INPUT: u8 = 2;
pub const EXIT_ABORTED: u8 = 3;

/// Settings of one run.
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// Seed of the run (the simulator's; recorded in the summary).
    pub seed: u64,
    /// Where the vessel starts when the target does not report it
    /// (default: [`Plan::start_pose`]). The simulator must be started at
    /// the same pose.
    pub start: Option<Pose>,
    /// Stop after this much vehicle time (default: from the mission's time
    /// limit, else from the plan's route length, see [`default_time_budget`]).
    pub max_time_s: Option<f64>,
    pub reward: RewardConfig,
    pub shield: ShieldConfig,
    pub ekf: EkfConfig,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions {
            seed: 0,
            start: None,
            max_time_s: None,
            reward: RewardConfig::default(),
            shield: ShieldConfig::default(),
            ekf: EkfConfig::DEFAULT,
        }
    }
}

/// Why a run could not start.
#[derive(Debug, thiserror::Error)]
pub enum ExecError {
    #[error("{0}")]
    Target(#[from] TargetError),
    #[error("cannot write the run log: {0}")]
    Log(String),
}

/// What a run produced.
#[derive(Clone, Debug)]
pub struct RunOutput {
    pub summary: Summary,
    pub lines: Vec<LogLine>,
    pub completion: Completion,
}

/// The default time budget: the mission's time limit when it has one
/// (the run ends there), else the route length at 0.8 m/s plus two
/// minutes.
pub fn default_time_budget(plan: &Plan, start: Vec2) -> f64 {
    if let Some(limit) = plan
        .mission
        .constraints
        .iter()
        .filter_map(|c| match c.kind {
            ConstraintKind::TimeLimit { seconds } => Some(seconds),
            _ => None,
        })
        .reduce(f64::min)
    {
        return limit;
    }
    let mut at = start;
    let mut len = 0.0;
    for p in plan.legs.iter().flat_map(|l| l.route_points()) {
        len += at.dist(p);
        at = p;
    }
    len / 0.8 + 120.0
}

fn sample_of(t: f64, truth: Option<&VesselState>, est: &crate::estimate::Estimate, fix: bool) -> Sample {
    match truth {
        Some(s) => Sample {
            t,
            pos: s.pose.position,
            speed: s.ground_velocity.norm(),
            fix,
        },
        None => Sample {
            t,
            pos: est.pose.position,
            speed: est.speed.abs(),
            fix,
        },
    }
}

/// Runs `plan` on `target` with `policy`. Every decision's log line goes
/// to `sink` as soon as it exists (the CLI writes and flushes it); a sink
/// error ends the run. A target that fails to start is an error; a link
/// lost mid-run aborts the run (exit code 3 in the summary).
pub fn execute(
    plan: &Plan,
    map: &Map,
    target: &mut dyn Target,
    policy: &mut dyn Policy,
    opts: &RunOptions,
    sink: &mut dyn FnMut(&LogLine) -> std::io::Result<()>,
) -> Result<RunOutput, ExecError> {
    let wall = Instant::now();
    let planned = opts.start.unwrap_or_else(|| plan.start_pose(map));
    let reported = target.start()?;
    let start = reported.unwrap_or(planned);
    let max_time = opts
        .max_time_s
        .unwrap_or_else(|| default_time_budget(plan, start.position));
    let mut ekf = Ekf::new(start, opts.ekf);
    let mut builder = ObservationBuilder::new(plan, map.extent());
    // progress for the reward is measured on the truth where there is one
    let mut truth_tracker = crate::policy::LegTracker::new(plan);
    let mut shield = Shield::new(map, opts.shield, start.heading);
    let mut monitor = Monitor::new(&plan.mission, map);
    policy.reset(plan, map);
    let gps_cost = plan.mission.localization.gps_cost;
    let mut lines = Vec::new();
    let (mut fixes, mut collisions, mut reward_sum) = (0u64, 0u64, 0.0);
    // a start pose reported by the vehicle came from an exact fix: it
    // costs like any other, and the first line says so
    let mut pending_events: Vec<Event> = Vec::new();
    if let Some(p) = reported {
        fixes += 1;
        reward_sum -= gps_cost;
        pending_events.push(Event {
            kind: EventKind::StartFix,
            message: format!(
                "start pose from the vehicle's fix: ({:.1}, {:.1}), heading {:.0}°",
                p.position.x,
                p.position.y,
                p.heading.to_degrees()
            ),
            span: None,
            at: Some([p.position.x, p.position.y]),
        });
    }
    let mut t = 0.0;
    let mut link_lost = false;
    let mut mode = VehicleMode::Guided;
    let mut along = 0.0;
    let mut ended = String::from("time_limit");
    let mut aborted = false;
    monitor.observe(sample_of(0.0, None, &ekf.estimate(), false));
    while t < max_time {
        let est = ekf.estimate();
        let (_, obs) = builder.observe(&est);
        if builder.tracker().done() {
            ended = "completed".into();
            break;
        }
        let proposed = policy.act(&obs);
        let shielded = shield.filter(&est, proposed, link_lost);
        let cmd = Command {
            action: shielded.action,
            hold: shielded.hold,
        };
        let mut events: Vec<Event> = std::mem::take(&mut pending_events);
        events.extend(shielded.events);
        let sensed = match target.step(&cmd) {
            Ok(s) => s,
            Err(e) => {
                events.push(Event {
                    kind: EventKind::Abort,
                    message: format!("run aborted: {e}"),
                    span: None,
                    at: Some([est.pose.position.x, est.pose.position.y]),
                });
                ended = format!("aborted: {e}");
                aborted = true;
                let line = log_line(
                    t,
                    &est,
                    None,
                    &obs,
                    &cmd,
                    "aborted",
                    builder.tracker().current(),
                    false,
                    0.0,
                    events,
                );
                sink(&line).map_err(|e| ExecError::Log(e.to_string()))?;
                lines.push(line);
                break;
            }
        };
        t = sensed.t;
        for s in &sensed.samples {
            ekf.process_sample(s);
        }
        let fix = sensed.gps.is_some();
        if let Some(g) = sensed.gps {
            ekf.update_gps(g.position);
            fixes += 1;
        } else if cmd.action.exact_fix && !matches!(sensed.link, LinkState::Lost { .. }) {
            events.push(Event {
                kind: EventKind::FixLost,
                message: "an exact fix was requested but none arrived".into(),
                span: None,
                at: None,
            });
        }
        match (link_lost, sensed.link) {
            (false, LinkState::Lost { silence_s }) => {
                link_lost = true;
                events.push(Event {
                    kind: EventKind::LinkLost,
                    message: format!("nothing heard from the vehicle for {silence_s:.1} s; holding"),
                    span: None,
                    at: None,
                });
            }
            (true, LinkState::Ok | LinkState::Degraded { .. }) => {
                link_lost = false;
                events.push(Event {
                    kind: EventKind::LinkRestored,
                    message: "link restored".into(),
                    span: None,
                    at: None,
                });
            }
            _ => {}
        }
        if sensed.mode != mode {
            events.push(Event {
                kind: EventKind::ModeChange,
                message: format!("vehicle mode {mode:?} → {:?}", sensed.mode),
                span: None,
                at: None,
            });
            mode = sensed.mode;
        }
        for c in &sensed.collisions {
            collisions += 1;
            events.push(Event {
                kind: EventKind::Collision,
                message: format!("collision with {} at t = {:.1} s", c.what, c.t),
                span: None,
                at: Some([c.point.x, c.point.y]),
            });
        }
        let est_after = ekf.estimate();
        let judged = sample_of(t, sensed.truth.as_ref(), &est_after, fix);
        let verdict_events = monitor.observe(judged);
        let violations = verdict_events
            .iter()
            .filter(|e| e.kind == EventKind::ConstraintViolated)
            .count();
        events.extend(verdict_events);
        let legs_before = truth_tracker.current();
        truth_tracker.update(judged.pos);
        let now_along = truth_tracker.distance_along();
        let facts = StepFacts {
            progress_m: now_along - along,
            legs_completed: truth_tracker.current() - legs_before,
            task_completed: truth_tracker.done() && legs_before < truth_tracker.len(),
            collisions: sensed.collisions.len(),
            dt: DECISION_DT,
            fix,
            violations,
        };
        along = now_along;
        let r = opts.reward.reward(&facts, gps_cost);
        reward_sum += r;
        let mode_name = match sensed.mode {
            VehicleMode::Guided => "guided",
            VehicleMode::Hold => "hold",
            VehicleMode::Other => "other",
        };
        let line = log_line(
            t,
            &est_after,
            sensed.truth.as_ref(),
            &obs,
            &cmd,
            mode_name,
            builder.tracker().current(),
            fix,
            r,
            events,
        );
        sink(&line).map_err(|e| ExecError::Log(e.to_string()))?;
        lines.push(line);
    }
    // the last decision: leg progress may have completed on the last step
    if !aborted && ended != "completed" {
        builder.observe(&ekf.estimate());
        if builder.tracker().done() {
            ended = "completed".into();
        }
    }
    let stop = target.stop();
    let (completion, final_events) = monitor.finish();
    if let Some(last) = lines.last_mut() {
        last.events.extend(final_events);
        if let Err(e) = stop {
            last.events.push(Event {
                kind: EventKind::Abort,
                message: format!("could not stop the vehicle cleanly: {e}"),
                span: None,
                at: None,
            });
        }
    }
    let exit_code = if aborted {
        EXIT_ABORTED
    } else if completion.success {
        EXIT_MET
    } else {
        EXIT_UNMET
    };
    let summary = Summary {
        mission: plan.mission.name.clone(),
        target: target.name().to_string(),
        policy: policy.name().to_string(),
        seed: opts.seed,
        success: completion.success && !aborted,
        tcr: completion.tcr,
        reward: reward_sum,
        fixes,
        collisions,
        decisions: lines.len() as u64,
        duration_s: t,
        wall_s: wall.elapsed().as_secs_f64(),
        ended,
        exit_code,
        criteria: completion.verdicts.clone(),
    };
    Ok(RunOutput {
        summary,
        lines,
        completion,
    })
}

#[allow(clippy::too_many_arguments)]
fn log_line(
    t: f64,
    est: &crate::estimate::Estimate,
    truth: Option<&VesselState>,
    obs: &crate::policy::Observation,
    cmd: &Command,
    mode: &str,
    leg: usize,
    fix: bool,
    reward: f64,
    events: Vec<Event>,
) -> LogLine {
    LogLine {
        t,
        estimate: EstimateRec {
            x: est.pose.position.x,
            y: est.pose.position.y,
            heading: est.pose.heading,
            speed: est.speed,
            yaw_rate: est.yaw_rate,
            r95: est.r95,
        },
        truth: truth.map(|s| TruthRec {
            x: s.pose.position.x,
            y: s.pose.position.y,
            heading: s.pose.heading,
            speed: s.ground_velocity.norm(),
        }),
        u: est.r95,
        u_tau: obs.u_tau,
        action: ActionRec {
            throttle: cmd.action.throttle,
            heading: cmd.action.heading,
            exact_fix: cmd.action.exact_fix,
        },
        mode: if cmd.hold && mode == "guided" {
            "hold".into()
        } else {
            mode.into()
        },
        leg,
        fix,
        reward,
        events,
    }
}
