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

use crate::estimate::{Ekf, EkfConfig, Innovation};
use crate::map::Map;
use crate::map::geometry::Vec2;
use crate::mission::ir::{CORRIDOR_HALF_WIDTH_M, ConstraintKind};
use crate::plan::Plan;
use crate::plan::legs::LegKind;
use crate::policy::observation::PATH_END_SLACK_M;
use crate::policy::reward::{RewardConfig, StepFacts};
use crate::policy::{Observation, ObservationBuilder, Policy};
use crate::report::log::{ActionRec, EstimateRec, Event, EventKind, LogLine, Summary, TruthRec};
use crate::world::completion::{Completion, Sample};
use crate::world::{Action, DECISION_DT, Pose, VesselParams, VesselState};
use monitor::Monitor;
use shield::{Shield, ShieldConfig};
use std::time::Instant;
use target::{Command, LinkState, Target, TargetError, VehicleMode};

/// Exit codes of `guidec run` (issue #7).
pub const EXIT_MET: u8 = 0;
pub const EXIT_UNMET: u8 = 1;
pub const EXIT_BAD_INPUT: u8 = 2;
pub const EXIT_ABORTED: u8 = 3;

/// The fix gate `guidec run --target asv` uses: a fix whose normalised
/// innovation squared exceeds it disagrees with the estimate more than an
/// honest fix does once in a million times (χ²₂). In the full Table I
/// evaluation (every method, 50 trials, the lake and 20 generated lakes:
/// 149 909 fixes) the largest was 24.5.
pub const FIX_GATE_NIS: f64 = 27.63;

/// The most exact fixes the executor forces for one goal leg's arrival
/// (`Session::arrival_unconfirmed`). A fix that corrects the estimate by
/// metres moves the arrival seconds away, and the estimate can be past the
/// tolerance again by then (session 47, `docs/rules/s47-arrival-rearmed.md`);
/// the cap bounds a boat held off its goal by the shield, an obstacle or a
/// biased sensor.
pub const ARRIVAL_FIXES: usize = 3;

/// Headway on a goal leg (m/s through still water): the executor lifts the
/// throttle a policy proposes on a goal leg to at least the Surveyor hull's
/// throttle for this steady speed (5.1 N·m), before the shield, which may
/// still lower it. A hull creeping at a few N·m near its goal is held off
/// it by the lake's water (0.15 m/s of current and a fountain's out-flow),
/// which the estimator does not know, so the estimate closes on the goal
/// while the truth does not: G-SAC's waypoint/32 on the evaluation crept
/// 1.7–3.3 m from its goal for 140 s and 17 fixes (session 49,
/// `docs/rules/s49-approach-headway.md`). It is no faster than the speed
/// from which a collision counts as an impact.
pub const GOAL_HEADWAY: f64 = 0.3;

/// What the fix gate does with a fix.
enum Gate {
    /// Apply it (within the gate, or no gate).
    Apply,
    /// Put the position at it: it and the gated fix before it agree with
    /// each other and not with the estimate (the message says so).
    Reset(String),
    /// Keep it from the estimate (the message says why).
    Keep(String),
}

/// Settings of one run, recorded in its `summary.json` (`options`).
#[derive(Clone, Debug, serde::Serialize)]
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
    /// A goal leg ends when the estimate is within this fraction of the
    /// goal's tolerance ([`crate::policy::observation::GOAL_AIM`]).
    pub goal_aim: f64,
    /// Innovation gate on exact fixes (a NIS; `None`: every fix is
    /// applied). A fix beyond it is taken, and paid for, but not applied,
    /// unless the fix before it was gated too and the two agree with each
    /// other: then the estimate is what moved off, and its position is
    /// reset to the second ([`Ekf::reset_position`]). Off in the
    /// simulator, whose receiver has no outliers; [`FIX_GATE_NIS`] on a
    /// boat, where multipath and glitches do.
    pub fix_gate: Option<f64>,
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
            goal_aim: crate::policy::observation::GOAL_AIM,
            fix_gate: None,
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

/// The monitor's sample of a step: the truth where there is one, else the
/// estimate; `objective` is the one the executor was carrying out.
fn sample_of(
    t: f64,
    truth: Option<&VesselState>,
    est: &crate::estimate::Estimate,
    fix: bool,
    objective: Option<usize>,
) -> Sample {
    match truth {
        Some(s) => Sample {
            t,
            pos: s.pose.position,
            speed: s.ground_velocity.norm(),
            fix,
            objective,
        },
        None => Sample {
            t,
            pos: est.pose.position,
            speed: est.speed.abs(),
            fix,
            objective,
        },
    }
}

/// What one decision step did, for the caller's log and for training.
#[derive(Clone, Debug)]
pub struct StepInfo {
    /// R_τ of the step.
    pub reward: f64,
    /// The facts the reward was computed from.
    pub facts: StepFacts,
    /// The step's log line (events included).
    pub line: LogLine,
}

/// One run in progress: the decision loop of [`execute`] opened up, so a
/// trainer can drive it one action at a time. `execute` is nothing but
/// `while let Some(obs) = s.observe() { s.step(policy.act(obs)) }`, so
/// training, evaluation and execution step the same estimator, observation
/// builder, shield, monitor and reward.
pub struct Session<'a> {
    plan: &'a Plan,
    target: &'a mut dyn Target,
    opts: RunOptions,
    wall: Instant,
    max_time: f64,
    ekf: Ekf,
    builder: ObservationBuilder,
    /// Progress for the reward, measured on the truth where there is one,
    /// always on the leg the observation's tracker is on (the leg the
    /// policy steers for): it never moves on by itself.
    truth_tracker: crate::policy::LegTracker,
    /// Whether the truth met the current leg (within the goal's own
    /// tolerance, or at the end of the path) since the leg began.
    leg_met: bool,
    /// Legs completed with the truth meeting them.
    legs_met: usize,
    shield: Shield<'a>,
    monitor: Monitor<'a>,
    /// The last decision asked for a fix and none arrived.
    fix_missed: bool,
    /// A fix reached the estimate at the last decision (applied or reset,
    /// not one the gate kept out): the arrival check does not ask for a
    /// second at once (`docs/rules/s48-arrival-backed-b.md`).
    fix_landed: bool,
    /// The goal leg whose arrival the executor last took fixes for, and
    /// how many it took (at most [`ARRIVAL_FIXES`]).
    arrival_fixed: Option<(usize, usize)>,
    /// The constraint that refused the policy's fix at the last decision,
    /// if one did (a run of refusals by one constraint is logged once).
    withheld: Option<crate::source::Span>,
    gps_cost: f64,
    fixes: u64,
    /// Fixes the gate kept from the estimate.
    fixes_gated: u64,
    /// The last fix's innovation, when the gate kept it from the estimate.
    gated: Option<Innovation>,
    collisions: u64,
    impacts: u64,
    reward_sum: f64,
    pending_events: Vec<Event>,
    t: f64,
    link_lost: bool,
    mode: VehicleMode,
    /// The reward's once-per-leg charge for a path corridor left.
    corridor: CorridorWatch,
    ended: Option<String>,
    aborted: bool,
    decisions: u64,
    /// The observation for the next decision, once [`Session::observe`] made it.
    obs: Option<Observation>,
}

/// The reward's view of a path leg's corridor, as the judge has it
/// ([`crate::world::completion`]): the truth reaches a path leg on entering
/// its corridor, or, for a leg it begins inside the corridor, on moving
/// along it ([`crate::world::completion::moving_along`], the route's own
/// way round: the executor runs an open loop the way the plan oriented it,
/// where the judge accepts either); a corridor left after that is charged
/// once per leg.
#[derive(Clone, Debug, Default)]
struct CorridorWatch {
    /// The path leg being watched and whether the truth began it inside
    /// its corridor.
    leg: Option<(usize, bool)>,
    reached: bool,
    charged: bool,
    /// The true position at the previous decision (the step's direction).
    last: Option<Vec2>,
}

impl CorridorWatch {
    /// One decision on leg `leg`, the truth at `pos`, `track` its distance
    /// from the leg's route and the route's direction there when it is a
    /// path leg (`None` otherwise); true when the corridor is newly left.
    fn step(&mut self, leg: usize, track: Option<(f64, Vec2)>, pos: Vec2) -> bool {
        let last = self.last.replace(pos);
        let Some((d, dir)) = track else {
            return false;
        };
        let inside = d <= CORRIDOR_HALF_WIDTH_M;
        if self.leg.is_none_or(|(l, _)| l != leg) {
            *self = CorridorWatch {
                leg: Some((leg, inside)),
                last: Some(pos),
                ..CorridorWatch::default()
            };
        }
        let begun_inside = self.leg.is_some_and(|(_, b)| b);
        let along = || last.is_some_and(|prev| crate::world::completion::moving_along(pos - prev, dir, false));
        if inside && !self.reached && (!begun_inside || along()) {
            self.reached = true;
        }
        if !inside && self.reached && !self.charged {
            self.charged = true;
            return true;
        }
        false
    }
}

impl<'a> Session<'a> {
    /// Starts a run of `plan` on `target` (the target reports its start
    /// pose or the planned one is used).
    pub fn start(
        plan: &'a Plan,
        map: &'a Map,
        target: &'a mut dyn Target,
        opts: &RunOptions,
    ) -> Result<Session<'a>, ExecError> {
        let wall = Instant::now();
        let planned = opts.start.unwrap_or_else(|| plan.start_pose(map));
        let reported = target.start()?;
        let start = reported.unwrap_or(planned);
        let max_time = opts
            .max_time_s
            .unwrap_or_else(|| default_time_budget(plan, start.position));
        let ekf = Ekf::new(start, opts.ekf);
        let gps_cost = plan.mission.localization.gps_cost;
        let mut builder = ObservationBuilder::with_aim(plan, map.extent(), opts.goal_aim);
        let mut truth_tracker = crate::policy::LegTracker::with_aim(plan, 1.0);
        // a first leg the plan could not know the start of begins where the
        // run does (a loop where it is cheapest to join); a run that
        // does not begin where the plan does reaches it by a water route,
        // not a straight line over whatever is between
        if let Some(first) = plan.legs.first()
            && first.approach.is_empty()
        {
            let (first, approach) =
                crate::plan::legs::begin_run(map, &plan.mission, first, start.position, start.heading);
            builder.replace_first(&first);
            truth_tracker.replace_first(&first);
            if !approach.is_empty() {
                builder.prepend_approach(&approach);
                truth_tracker.prepend_approach(&approach);
            }
        }
        let mut s = Session {
            plan,
            target,
            opts: opts.clone(),
            wall,
            max_time,
            ekf,
            builder,
            truth_tracker,
            shield: match Shield::new(map, opts.shield, start.heading) {
                s if opts.shield.fence_keep_outs => s.with_keep_outs(&plan.mission),
                s => s,
            },
            monitor: Monitor::new(&plan.mission, map, &plan.legs),
            fix_missed: false,
            fix_landed: false,
            arrival_fixed: None,
            withheld: None,
            corridor: CorridorWatch::default(),
            leg_met: false,
            legs_met: 0,
            gps_cost,
            fixes: 0,
            fixes_gated: 0,
            gated: None,
            collisions: 0,
            impacts: 0,
            reward_sum: 0.0,
            pending_events: Vec::new(),
            t: 0.0,
            link_lost: false,
            mode: VehicleMode::Guided,
            ended: None,
            aborted: false,
            decisions: 0,
            obs: None,
        };
        // a start pose reported by the vehicle came from an exact fix: it
        // costs like any other, and the first line says so
        if let Some(p) = reported {
            s.fixes += 1;
            s.reward_sum -= gps_cost;
            s.pending_events.push(Event {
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
        let first = s.plan.legs.first().map(|l| l.objective);
        s.monitor.observe(sample_of(0.0, None, &s.ekf.estimate(), false, first));
        Ok(s)
    }

    /// The observation for the next decision, or `None` once the run is
    /// over (every leg done, the time budget spent, or aborted).
    pub fn observe(&mut self) -> Option<&Observation> {
        if self.ended.is_some() {
            return None;
        }
        if self.obs.is_none() {
            // the first decision; later ones were built by `step`. Legs
            // done where the run starts are done for the reward too: met
            // (the run begins on them, so the task bonus can still be paid)
            // but with no bonus of their own (nothing was done for them)
            let est = self.ekf.estimate();
            let (completed, obs) = self.builder.observe(&est);
            self.legs_met += completed.len();
            if !completed.is_empty() {
                self.truth_tracker
                    .enter(self.builder.tracker().current(), est.pose.position);
            }
            self.obs = Some(obs);
        }
        if self.builder.tracker().done() {
            self.ended = Some("completed".into());
            self.obs = None;
            return None;
        }
        if self.t >= self.max_time {
            self.ended = Some("time_limit".into());
            self.obs = None;
            return None;
        }
        self.obs.as_ref()
    }

    /// Vehicle time so far (s).
    pub fn time(&self) -> f64 {
        self.t
    }

    /// The time budget of the run (s).
    pub fn time_budget(&self) -> f64 {
        self.max_time
    }

    /// Whether the run ended because every leg was done.
    pub fn completed(&self) -> bool {
        self.ended.as_deref() == Some("completed")
    }

    /// Exact fixes so far (the start fix included).
    pub fn fixes(&self) -> u64 {
        self.fixes
    }

    /// Of those, the fixes the gate kept from the estimate.
    pub fn fixes_gated(&self) -> u64 {
        self.fixes_gated
    }

    /// The innovation gate ([`RunOptions::fix_gate`]) on a fix at `z`
    /// (stated accuracy `sigma`).
    fn gate(&mut self, z: Vec2, sigma: f64) -> Gate {
        let Some(gate) = self.opts.fix_gate else {
            return Gate::Apply;
        };
        let inn = self.ekf.gps_innovation(z, sigma);
        let nis = inn.nis();
        let before = self.gated.take();
        if nis <= gate {
            return Gate::Apply;
        }
        let off = inn.nu.x.hypot(inn.nu.y);
        if let Some(prev) = before
            && inn.minus(&prev).nis() <= gate
        {
            return Gate::Reset(format!(
                "the position was reset to a fix {off:.1} m from the estimate: it and the fix before it disagree \
                 with the estimate (NIS {nis:.0}, gate {gate:.1}) and agree with each other"
            ));
        }
        self.gated = Some(inn);
        self.fixes_gated += 1;
        Gate::Keep(format!(
            "a fix {off:.1} m from the estimate was not applied: its innovation (NIS {nis:.0}) is beyond the gate \
             ({gate:.1}); the next fix is applied if it agrees with the estimate, and resets it if it agrees with \
             this one"
        ))
    }

    /// One decision: `proposed` goes through the shield to the target, the
    /// estimator takes what it sensed, the monitor judges, the reward is
    /// computed. Call [`Session::observe`] first; stepping a finished run
    /// is an error-free no-op that returns `None`.
    pub fn step(&mut self, proposed: Action) -> Option<StepInfo> {
        self.observe()?;
        let obs = self.obs.take()?;
        let est = self.ekf.estimate();
        let mut events: Vec<Event> = std::mem::take(&mut self.pending_events);
        // no fix the mission forbids is taken because a policy asked for it
        // (a learned policy's own mask counts only its own fixes); the
        // first of a run of refusals by one constraint is logged
        let mut proposed = proposed;
        let forbidden = self.fix_forbidden(&est);
        if proposed.exact_fix
            && let Some((why, span)) = &forbidden
        {
            proposed.exact_fix = false;
            if self.withheld != Some(*span) {
                events.push(Event {
                    kind: EventKind::FixWithheld,
                    message: format!("exact fix not taken: {why}"),
                    span: Some(*span),
                    at: Some([est.pose.position.x, est.pose.position.y]),
                });
            }
            self.withheld = Some(*span);
        } else {
            self.withheld = None;
        }
        // headway on a goal leg: a creeping hull does not beat the water
        if self.builder.tracker().on_goal_leg() {
            let floor = VesselParams::SURVEYOR.throttle_for(GOAL_HEADWAY);
            if proposed.throttle.is_finite() && proposed.throttle < floor {
                proposed.throttle = floor;
            }
        }
        let shielded = self.shield.filter(&est, proposed, self.link_lost);
        let mut cmd = Command {
            action: shielded.action,
            hold: shielded.hold,
        };
        events.extend(shielded.events);
        // a fix could be had now: the mission allows one, the link is up,
        // and the last fix asked for did not go missing
        let fix_available = forbidden.is_none() && !self.link_lost && !self.fix_missed;
        // the shield's fix is for the fence and goes ahead even so: a boat
        // kept from every fix in a no-GPS zone would see its fence close in
        // as u grows until it can only hold; the judge reports the breach
        if cmd.action.exact_fix
            && !proposed.exact_fix
            && let Some((why, span)) = forbidden
        {
            events.push(Event {
                kind: EventKind::ForcedFix,
                message: format!("the shield's fix is taken although {why}: the fence comes first"),
                span: Some(span),
                at: Some([est.pose.position.x, est.pose.position.y]),
            });
        }
        // about to reach a goal with an estimate that cannot back it (u
        // beyond what the tolerance leaves past the aim disc): the
        // executor takes an exact fix first,
        // whatever the policy chose, up to ARRIVAL_FIXES times per goal
        // leg, where the mission allows one
        if !cmd.action.exact_fix
            && let Some((tol, backed)) = self.arrival_unconfirmed(&est, fix_available)
        {
            cmd.action.exact_fix = true;
            let leg = self.builder.tracker().current();
            self.arrival_fixed = Some((leg, self.arrival_fixes_taken() + 1));
            // the event cites the objective whose goal it is
            let span = self
                .plan
                .legs
                .get(leg)
                .and_then(|l| self.plan.mission.objectives.get(l.objective))
                .map(|o| o.span);
            events.push(Event {
                kind: EventKind::ForcedFix,
                message: format!(
                    "arrival unconfirmed: the estimate reaches the goal next but u = {:.2} m is beyond the \
                     {backed:.2} m its {tol:.1} m tolerance leaves past the aim disc; exact fix forced",
                    est.r95
                ),
                span,
                at: Some([est.pose.position.x, est.pose.position.y]),
            });
        }
        self.decisions += 1;
        let sensed = match self.target.step(&cmd) {
            Ok(s) => s,
            Err(e) => {
                events.push(Event {
                    kind: EventKind::Abort,
                    message: format!("run aborted: {e}"),
                    span: None,
                    at: Some([est.pose.position.x, est.pose.position.y]),
                });
                self.ended = Some(format!("aborted: {e}"));
                self.aborted = true;
                let line = log_line(self.t, &est, None, &obs, &cmd, "aborted", obs.leg, false, 0.0, events);
                return Some(StepInfo {
                    reward: 0.0,
                    facts: StepFacts::default(),
                    line,
                });
            }
        };
        self.t = sensed.t;
        for s in &sensed.samples {
            self.ekf.process_sample(s);
        }
        let fix = sensed.gps.is_some();
        self.fix_landed = false;
        if let Some(g) = sensed.gps {
            self.fixes += 1;
            match self.gate(g.position, g.sigma) {
                Gate::Apply => {
                    self.ekf.update_gps_fix(g.position, g.sigma);
                    self.fix_landed = true;
                }
                Gate::Reset(message) => {
                    self.ekf.reset_position(g.position, g.sigma);
                    self.fix_landed = true;
                    events.push(Event {
                        kind: EventKind::EstimateReset,
                        message,
                        span: None,
                        at: Some([g.position.x, g.position.y]),
                    });
                }
                Gate::Keep(message) => events.push(Event {
                    kind: EventKind::FixGated,
                    message,
                    span: None,
                    at: Some([g.position.x, g.position.y]),
                }),
            }
        } else if cmd.action.exact_fix && !matches!(sensed.link, LinkState::Lost { .. }) {
            let message = match sensed.fix_refused.last() {
                Some(why) => format!(
                    "an exact fix was requested but no answer was usable: {} refused, the last because {why}",
                    sensed.fix_refused.total()
                ),
                None => "an exact fix was requested but none arrived".into(),
            };
            events.push(Event {
                kind: EventKind::FixLost,
                message,
                span: None,
                at: None,
            });
        }
        match (self.link_lost, sensed.link) {
            (false, LinkState::Lost { silence_s }) => {
                self.link_lost = true;
                events.push(Event {
                    kind: EventKind::LinkLost,
                    message: format!("nothing heard from the vehicle for {silence_s:.1} s; holding"),
                    span: None,
                    at: None,
                });
            }
            (true, LinkState::Ok | LinkState::Degraded { .. }) => {
                self.link_lost = false;
                events.push(Event {
                    kind: EventKind::LinkRestored,
                    message: "link restored".into(),
                    span: None,
                    at: None,
                });
            }
            _ => {}
        }
        if sensed.mode != self.mode {
            events.push(Event {
                kind: EventKind::ModeChange,
                message: format!("vehicle mode {:?} → {:?}", self.mode, sensed.mode),
                span: None,
                at: None,
            });
            self.mode = sensed.mode;
        }
        for c in &sensed.collisions {
            self.collisions += 1;
            let impact = c.speed >= crate::world::collision::TOUCH_SPEED_M_S;
            self.impacts += u64::from(impact);
            events.push(Event {
                kind: EventKind::Collision,
                message: format!(
                    "collision with {} at t = {:.1} s, {:.2} m/s ({})",
                    c.what,
                    c.t,
                    c.speed,
                    if impact { "an impact" } else { "a touch" }
                ),
                span: None,
                at: Some([c.point.x, c.point.y]),
            });
        }
        // a fix asked for that did not come (refused, lost): the arrival
        // check does not count on one at the next decision
        self.fix_missed = cmd.action.exact_fix && !fix;
        let est_after = self.ekf.estimate();
        // the leg this step's action was chosen for (before the estimate
        // below may complete it)
        let objective = self
            .plan
            .legs
            .get(self.builder.tracker().current())
            .map(|l| l.objective);
        let judged = sample_of(self.t, sensed.truth.as_ref(), &est_after, fix, objective);
        let mut verdict_events = self.monitor.observe(judged);
        // the reward's progress: the truth along the leg the policy steers for
        let progress_before = self.truth_tracker.progress();
        if self.truth_tracker.advance(judged.pos) {
            self.leg_met = true;
        }
        let progress_m = self.truth_tracker.progress() - progress_before;
        let track = self.truth_tracker.cross_track(judged.pos);
        let cross_track_m = track.map(|(d, _)| d);
        // leaving a path's 3.5 m corridor once the truth has reached the path
        // fails its criterion for good: the reward charges it once per leg,
        // like a broken constraint
        let leg = self.truth_tracker.current();
        let on_path = matches!(self.plan.legs.get(leg).map(|l| &l.kind), Some(LegKind::Follow { .. }));
        let corridors_left = usize::from(self.corridor.step(leg, track.filter(|_| on_path), judged.pos));
        // the next observation: the estimate decides when a leg is done (the
        // policy then steers for the next one); its bonus is paid if the
        // truth met the leg, so a goal reached only in belief earns nothing
        // and one reached in truth earns its bonus once the estimate agrees
        let (completed, next) = self.builder.observe(&est_after);
        let mut legs_completed = 0;
        for &k in &completed {
            if self.truth_tracker.current() != k {
                // several legs done in one step: judge each on the truth now
                self.truth_tracker.enter(k, judged.pos);
                self.leg_met = self.truth_tracker.advance(judged.pos);
            }
            let path_end_near = !matches!(self.plan.legs.get(k).map(|l| &l.kind), Some(LegKind::Goal { .. }))
                && self.truth_tracker.remaining() <= PATH_END_SLACK_M + CORRIDOR_HALF_WIDTH_M;
            if self.leg_met || path_end_near {
                legs_completed += 1;
                self.legs_met += 1;
            }
            self.leg_met = false;
        }
        if !completed.is_empty() {
            self.truth_tracker.enter(self.builder.tracker().current(), judged.pos);
        }
        let task_done = self.builder.tracker().done() && !completed.is_empty();
        if task_done {
            // the run's last decision: judge now, so a verdict reached here
            // is this step's (and in its reward), not only the final report's
            verdict_events.extend(self.monitor.rejudge(true));
        }
        let count = |k: EventKind| verdict_events.iter().filter(|e| e.kind == k).count();
        let (violations, objectives_met) = (count(EventKind::ConstraintViolated), count(EventKind::ObjectiveMet));
        events.extend(verdict_events);
        self.obs = Some(next);
        let facts = StepFacts {
            progress_m,
            legs_completed,
            task_completed: task_done && self.legs_met == self.truth_tracker.len(),
            collisions: sensed.collisions.len(),
            dt: DECISION_DT,
            fix,
            violations,
            objectives_met,
            cross_track_m,
            corridors_left,
        };
        let r = self.opts.reward.reward(&facts, self.gps_cost);
        self.reward_sum += r;
        let mode_name = match sensed.mode {
            VehicleMode::Guided => "guided",
            VehicleMode::Hold => "hold",
            VehicleMode::Other => "other",
        };
        let line = log_line(
            self.t,
            &est_after,
            sensed.truth.as_ref(),
            &obs,
            &cmd,
            mode_name,
            obs.leg,
            fix,
            r,
            events,
        );
        Some(StepInfo { reward: r, facts, line })
    }

    /// The goal's tolerance and the u that backs an arrival, (1 − aim) ×
    /// that tolerance, when the estimate `est` would reach the current
    /// goal's aim within one decision at its present speed while its r95 is
    /// beyond that u, a fix can be had (`fix_available`), none landed at the
    /// last decision, and the executor has taken fewer than
    /// [`ARRIVAL_FIXES`] for this leg's arrival; `None` otherwise. Reached on such
    /// an estimate, a goal is often met only in belief (the truth up to u
    /// away): G-SAC's avoid/1 on the evaluation ended the run with u =
    /// 3.65 m against 1.5 m, the truth 3.2 m from the goal.
    fn arrival_unconfirmed(&self, est: &crate::estimate::Estimate, fix_available: bool) -> Option<(f64, f64)> {
        let tracker = self.builder.tracker();
        let (goal, tol) = tracker.current_goal()?;
        let p = est.pose.position;
        let reach = tol * tracker.aim() + est.speed.max(0.0) * DECISION_DT;
        // the leg ends with the estimate anywhere on the aim disc, so the
        // truth's 95 % disc reaches u + aim × tolerance from the goal
        // (session 48, `docs/rules/s48-arrival-backed.md`)
        let backed = (1.0 - tracker.aim()) * tol;
        (fix_available
            && !self.fix_landed
            && self.arrival_fixes_taken() < ARRIVAL_FIXES
            && est.r95 > backed
            && p.dist(goal) <= reach)
            .then_some((tol, backed))
    }

    /// The run's settings as `summary.json` records them: the options it
    /// was started with and the time budget they came to.
    fn record(&self) -> serde_json::Value {
        let mut v = serde_json::to_value(&self.opts).unwrap_or_default();
        if let Some(o) = v.as_object_mut() {
            o.insert("time_budget_s".into(), self.max_time.into());
        }
        v
    }

    /// How many fixes the executor has forced for the current leg's arrival.
    fn arrival_fixes_taken(&self) -> usize {
        match self.arrival_fixed {
            Some((leg, n)) if leg == self.builder.tracker().current() => n,
            _ => 0,
        }
    }

    /// Why the mission forbids a fix at the estimate `p` now, with the span
    /// of the constraint that does: its GPS budget spent by the run's fixes
    /// (the start fix, the policy's, the shield's and the executor's alike),
    /// or one of its no-GPS zones within the estimate's reach
    /// ([`crate::estimate::Estimate::fix_reach`]: the vehicle may be inside
    /// it when the fix lands). `None` when a fix is allowed.
    fn fix_forbidden(&self, est: &crate::estimate::Estimate) -> Option<(String, crate::source::Span)> {
        let mission = &self.plan.mission;
        let (p, reach) = (est.pose.position, est.fix_reach());
        let c = mission
            .constraints
            .iter()
            .find(|c| c.forbids_fix(p, reach, self.fixes))?;
        let why = match &c.kind {
            ConstraintKind::GpsBudget { max_fixes } => format!("the mission's budget of {max_fixes} fix(es) is spent"),
            ConstraintKind::NoGpsIn { region } => {
                let d = region.shape.signed_distance(p);
                if d <= 0.0 {
                    format!("the estimate is inside {}, where the mission takes no GPS", region.name)
                } else {
                    format!(
                        "{} is {d:.1} m from the estimate, within the {reach:.1} m the vehicle may be off when the \
                         fix lands, and the mission takes no GPS there",
                        region.name
                    )
                }
            }
            _ => format!("`{}` forbids it", mission.text_of(c.span)),
        };
        Some((why, c.span))
    }

    /// Ends the run: stops the target, lets the monitor give its final
    /// verdicts (appended to the last of `lines`) and sums up; `policy`
    /// and `model` name what drove ([`Policy::name`], [`Policy::model`]).
    pub fn finish(
        mut self,
        policy: &str,
        model: Option<&crate::policy::learned::ModelIdentity>,
        lines: &mut [LogLine],
    ) -> (Summary, Completion) {
        // `step` already moved the legs on from the last estimate; a caller
        // that stopped before the next `observe` still ends "completed"
        if !self.aborted && !self.completed() && self.builder.tracker().done() {
            self.ended = Some("completed".into());
        }
        let stop = self.target.stop();
        let (completion, final_events) = self.monitor.finish();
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
        let exit_code = if self.aborted {
            EXIT_ABORTED
        } else if completion.success {
            EXIT_MET
        } else {
            EXIT_UNMET
        };
        let options = self.record();
        let summary = Summary {
            mission: self.plan.mission.name.clone(),
            target: self.target.name().to_string(),
            policy: policy.to_string(),
            seed: self.opts.seed,
            success: completion.success && !self.aborted,
            tcr: completion.tcr,
            reward: self.reward_sum,
            fixes: self.fixes,
            fixes_gated: self.fixes_gated,
            collisions: self.collisions,
            impacts: self.impacts,
            decisions: self.decisions,
            duration_s: self.t,
            wall_s: self.wall.elapsed().as_secs_f64(),
            ended: self.ended.unwrap_or_else(|| "time_limit".into()),
            exit_code,
            criteria: completion.verdicts.clone(),
            options,
            model: model.cloned(),
        };
        (summary, completion)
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
    let mut session = Session::start(plan, map, target, opts)?;
    policy.reset(plan, map, opts.seed);
    let mut lines = Vec::new();
    while let Some(obs) = session.observe() {
        let proposed = policy.act(obs);
        let Some(info) = session.step(proposed) else { break };
        sink(&info.line).map_err(|e| ExecError::Log(e.to_string()))?;
        lines.push(info.line);
    }
    let (summary, completion) = session.finish(policy.name(), policy.model().as_ref(), &mut lines);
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

#[cfg(test)]
mod tests {
    use super::CorridorWatch;
    use crate::map::geometry::Vec2;

    /// Steps a watch along `track` on leg `leg` of a path running east
    /// along y = 0; the decisions at which it charges.
    fn charges(w: &mut CorridorWatch, leg: usize, track: &[(f64, f64)]) -> Vec<usize> {
        track
            .iter()
            .enumerate()
            .filter_map(|(i, &(x, y))| {
                w.step(leg, Some((y.abs(), Vec2::new(1.0, 0.0))), Vec2::new(x, y))
                    .then_some(i)
            })
            .collect()
    }

    #[test]
    fn a_leg_begun_outside_is_charged_once_after_it_enters() {
        let mut w = CorridorWatch::default();
        // from 6 m out, into the corridor heading across it, out again twice
        let track = [
            (0.0, 6.0),
            (0.0, 3.0),
            (0.0, -1.0),
            (0.0, -4.0),
            (1.0, -1.0),
            (2.0, -5.0),
        ];
        assert_eq!(charges(&mut w, 0, &track), vec![3]);
    }

    #[test]
    fn a_leg_begun_inside_is_charged_only_after_the_truth_moves_along_it() {
        let mut w = CorridorWatch::default();
        // begun on the path heading west (a reversal): a U-turn swings out
        // 5 m, comes back heading east, and only a later exit is charged
        let track = [
            (0.0, 0.0),
            (-1.0, 0.0),
            (-2.0, 2.0),
            (-1.0, 5.0),
            (0.0, 2.0),
            (2.0, 1.0),
            (4.0, 1.0),
            (5.0, 4.0),
        ];
        assert_eq!(charges(&mut w, 1, &track), vec![7]);
        // a new leg starts a new watch
        assert_eq!(charges(&mut w, 2, &[(6.0, 0.5), (7.0, 0.5), (8.0, 4.0)]), vec![2]);
    }

    #[test]
    fn goal_legs_are_not_watched() {
        let mut w = CorridorWatch::default();
        assert!(!w.step(0, None, Vec2::new(0.0, 9.0)));
    }
}
