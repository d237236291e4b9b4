//! The monitor: judges every objective and constraint while the run goes
//! and at its end, with the one completion evaluator
//! ([`crate::world::completion::evaluate`]) — there is no second copy of
//! the criteria. Every few decisions it re-judges the trajectory so far and
//! turns changes into events that cite the IR span: an objective met for
//! the first time, a constraint broken for the first time. At the end every
//! verdict is final; unmet objectives become events too.
//!
//! In the simulator it judges the true trajectory; on a boat, where there
//! is no truth, the estimated one (the log says which).

use crate::map::Map;
use crate::mission::ir::Mission;
use crate::plan::legs::{Leg, references};
use crate::report::log::{Event, EventKind};
use crate::world::completion::{Completion, Judge, Sample, Verdict};

/// Re-judging after every decision would be O(n²) over a run (each
/// re-judging scans the run so far, though the judge measures each sample
/// only once), so the monitor re-judges every [`MIN_STRIDE`] decisions,
/// and every n / [`REJUDGE_COUNT`] on long runs. The stride is part of the
/// reward's timing (an event counts on the step it is reported), so it is
/// kept as the shipped models were trained with. Events are late by at
/// most the stride but carry the exact time and place of the verdict.
const MIN_STRIDE: usize = 5;
const REJUDGE_COUNT: usize = 80;

/// The monitor of one run.
pub struct Monitor<'a> {
    /// The mission's judge, against the plan's reference path of each
    /// objective to follow (the plan's legs); it keeps what it measured
    /// for the next re-judging, since the trajectory only grows.
    judge: Judge<'a>,
    samples: Vec<Sample>,
    /// Reported already (met objective / broken constraint), per verdict.
    reported: Vec<bool>,
    since: usize,
}

impl<'a> Monitor<'a> {
    /// The monitor of `mission`, judging paths against the plan's `legs`.
    pub fn new(mission: &'a Mission, map: &'a Map, legs: &[Leg]) -> Monitor<'a> {
        let n = mission.objectives.len() + mission.constraints.len();
        let paths = references(legs, mission.objectives.len());
        Monitor {
            judge: Judge::new(mission, map, std::borrow::Cow::Owned(paths)),
            samples: Vec::new(),
            reported: vec![false; n],
            since: 0,
        }
    }

    /// The trajectory so far.
    pub fn samples(&self) -> &[Sample] {
        &self.samples
    }

    /// Adds a sample; returns the events it caused.
    pub fn observe(&mut self, sample: Sample) -> Vec<Event> {
        self.samples.push(sample);
        self.since += 1;
        let stride = (self.samples.len() / REJUDGE_COUNT).max(MIN_STRIDE);
        if self.since < stride {
            return Vec::new();
        }
        self.rejudge(false)
    }

    /// Re-judges the trajectory so far now, whatever the stride; returns
    /// the events of verdicts not reported before. The executor calls it
    /// with `last` on the decision that completes the plan's last leg, so a
    /// verdict reached there, an "end at" included (judged on the last
    /// sample), is an event of that step (and in its reward) and not only
    /// of the final report. A run cut off by its time budget is not
    /// re-judged: verdicts of its last few decisions are the report's.
    pub fn rejudge(&mut self, last: bool) -> Vec<Event> {
        self.since = 0;
        let c = self.judge.judge(&self.samples);
        let mut events = Vec::new();
        for (i, v) in c.verdicts.iter().enumerate() {
            let Some(done) = self.reported.get_mut(i) else { continue };
            if *done {
                continue;
            }
            let news = match v.role {
                "objective" => v.met && (last || v.kind != "end"),
                _ => !v.met,
            };
            if news {
                *done = true;
                events.push(verdict_event(self.judge.mission(), v, false));
            }
        }
        events
    }

    /// The final verdicts, and events for objectives still unmet and
    /// constraints broken but not yet reported.
    pub fn finish(&mut self) -> (Completion, Vec<Event>) {
        let c = self.judge.judge(&self.samples);
        let mut events = Vec::new();
        for (i, v) in c.verdicts.iter().enumerate() {
            let reported = self.reported.get(i).copied().unwrap_or(false);
            let report = match v.role {
                "objective" => !v.met || (v.kind == "end" && !reported),
                _ => !v.met && !reported,
            };
            if report {
                events.push(verdict_event(self.judge.mission(), v, true));
            }
        }
        (c, events)
    }
}

/// An event for a verdict, citing its text: "`avoid the top-right
/// quadrant` violated at t = 41 s, (85.2, 90.1): …".
pub fn verdict_event(mission: &Mission, v: &Verdict, at_end: bool) -> Event {
    let text = mission.text_of(v.span).trim();
    let (kind, what) = match (v.role, v.met) {
        ("objective", true) => (EventKind::ObjectiveMet, "met"),
        ("objective", false) => (EventKind::ObjectiveMissed, if at_end { "not met" } else { "missed" }),
        (_, false) => (EventKind::ConstraintViolated, "violated"),
        (_, true) => (EventKind::ObjectiveMet, "kept"),
    };
    let place =
        v.at.map(|(t, p)| format!(" at t = {t:.0} s, ({:.1}, {:.1})", p.x, p.y))
            .unwrap_or_default();
    Event {
        kind,
        message: format!("`{text}` {what}{place}: {}", v.detail),
        span: Some(v.span),
        at: v.at.map(|(_, p)| [p.x, p.y]),
    }
}
