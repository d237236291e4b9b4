//! The run log: one JSON line per decision, written and flushed line by
//! line so that a run killed at any moment (even by SIGKILL) leaves a log
//! whose every line parses, and the end-of-run summary. These types are
//! the boundary between the executor (which fills them) and the report
//! (which draws them).

use crate::source::Span;
use serde::{Deserialize, Serialize};
use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::Path;

/// The estimator's belief at a decision.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EstimateRec {
    pub x: f64,
    pub y: f64,
    /// Heading, ENU, radians counter-clockwise from east.
    pub heading: f64,
    /// Through-water surge speed (m/s).
    pub speed: f64,
    pub yaw_rate: f64,
    /// 95 % position confidence radius u(s) (m).
    pub r95: f64,
}

/// The true state (simulator only).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TruthRec {
    pub x: f64,
    pub y: f64,
    pub heading: f64,
    /// Speed over ground (m/s).
    pub speed: f64,
}

/// The action sent to the target (after the shield).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActionRec {
    /// Throttle λ (N·m, 0..=85).
    pub throttle: f64,
    /// Heading setpoint α (rad, ENU).
    pub heading: f64,
    /// η: an exact fix was requested.
    pub exact_fix: bool,
}

/// What kind of thing happened.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EventKind {
    /// An objective's criterion was met.
    ObjectiveMet,
    /// An objective was judged missed (at the end of the run).
    ObjectiveMissed,
    /// A constraint was broken.
    ConstraintViolated,
    /// The hull touched something.
    Collision,
    /// The shield changed the policy's action (geofence, limits).
    Shield,
    /// An exact fix was forced: by the shield, because u made the fence
    /// uncertain, or by the executor, before reaching a goal the estimate
    /// could not back.
    ForcedFix,
    /// The policy asked for a fix where the mission forbids one (its GPS
    /// budget spent, a no-GPS zone): none was taken. (The shield's fence
    /// fix is taken even there, with a `ForcedFix` event that says so.)
    FixWithheld,
    /// A fix was requested but did not arrive.
    FixLost,
    /// A fix arrived but the innovation gate kept it from the estimate.
    FixGated,
    /// Two fixes in a row disagreed with the estimate and agreed with each
    /// other: the position was reset to the second.
    EstimateReset,
    /// The link went quiet / came back.
    LinkLost,
    LinkRestored,
    /// The vehicle left GUIDED (e.g. its own failsafe) / was put back.
    ModeChange,
    /// The run was aborted by a failsafe.
    Abort,
    /// The vehicle gave its start pose from an exact fix (it counts).
    StartFix,
}

/// One event, citing the mission text where it concerns an IR element.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Event {
    pub kind: EventKind,
    /// What happened, in words.
    pub message: String,
    /// The span of the objective or constraint concerned.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub span: Option<Span>,
    /// Where it happened (ENU metres).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub at: Option<[f64; 2]>,
}

/// One decision.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LogLine {
    /// Vehicle time at the decision (s since the start of the run).
    pub t: f64,
    pub estimate: EstimateRec,
    /// The true state (simulator only).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub truth: Option<TruthRec>,
    /// u(s_t): the estimate's r95 (m).
    pub u: f64,
    /// U^τ(x̂): the TSUM at the estimate (m).
    pub u_tau: f64,
    /// The action sent (after the shield).
    pub action: ActionRec,
    /// `guided`, `hold` (vehicle's failsafe) or `other`.
    pub mode: String,
    /// Index of the leg being worked on.
    pub leg: usize,
    /// An exact fix arrived in this step.
    pub fix: bool,
    /// Reward of this step (on the true state in sim; on the estimate on a boat).
    pub reward: f64,
    pub events: Vec<Event>,
}

/// A JSON-lines writer that flushes after every line.
pub struct JsonlWriter {
    out: BufWriter<File>,
}

impl JsonlWriter {
    /// Creates (truncates) `path`.
    pub fn create(path: &Path) -> io::Result<JsonlWriter> {
        Ok(JsonlWriter {
            out: BufWriter::new(File::create(path)?),
        })
    }

    /// Writes one value as one line and flushes it to the OS.
    pub fn write<T: Serialize>(&mut self, value: &T) -> io::Result<()> {
        let mut line = serde_json::to_vec(value).map_err(io::Error::other)?;
        line.push(b'\n');
        // One write of the whole line, then flush: a kill between lines
        // never leaves half a line behind the last complete one.
        self.out.write_all(&line)?;
        self.out.flush()
    }
}

/// Reads a log back; a trailing partial line (a run killed mid-write) is
/// ignored, any other bad line is an error naming its number.
pub fn read_log(path: &Path) -> io::Result<Vec<LogLine>> {
    let text = std::fs::read_to_string(path)?;
    let mut lines = Vec::new();
    let all: Vec<&str> = text.split_inclusive('\n').collect();
    for (i, l) in all.iter().enumerate() {
        let complete = l.ends_with('\n');
        match serde_json::from_str::<LogLine>(l.trim_end()) {
            Ok(v) => lines.push(v),
            Err(_) if !complete && i + 1 == all.len() => break,
            Err(e) => return Err(io::Error::other(format!("{}: line {}: {e}", path.display(), i + 1))),
        }
    }
    Ok(lines)
}

/// The end-of-run summary (`summary.json`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    /// The mission's name.
    pub mission: String,
    /// `sim` or `asv`.
    pub target: String,
    /// The policy that drove (a method name or a model path).
    pub policy: String,
    pub seed: u64,
    /// Every objective and constraint met.
    pub success: bool,
    /// Task completion rate: the fraction of criteria met.
    pub tcr: f64,
    /// Sum of the per-step rewards.
    pub reward: f64,
    /// Exact fixes that arrived.
    pub fixes: u64,
    /// Of those, the fixes the innovation gate kept from the estimate
    /// (omitted when none).
    #[serde(skip_serializing_if = "is_zero")]
    pub fixes_gated: u64,
    /// Collisions that began.
    pub collisions: u64,
    /// Of those, the impacts: contacts at
    /// [`TOUCH_SPEED_M_S`](crate::world::collision::TOUCH_SPEED_M_S) or
    /// faster; the rest were touches.
    pub impacts: u64,
    /// Decisions taken.
    pub decisions: u64,
    /// Vehicle time the run lasted (s).
    pub duration_s: f64,
    /// Wall-clock time it took (s).
    pub wall_s: f64,
    /// Why it stopped: `completed`, `time_limit`, `collision`, `aborted: ...`.
    pub ended: String,
    /// The process exit code this run maps to (0 met, 1 unmet, 3 aborted).
    pub exit_code: u8,
    /// One verdict per objective and constraint, objectives first.
    pub criteria: Vec<crate::world::completion::Verdict>,
    /// The settings the run was made with (`exec::RunOptions`: seed,
    /// start, time limit, reward, shield and estimator configurations,
    /// goal aim, fix gate) and its time budget (`time_budget_s`), so a run
    /// folder says what made it. Null where a summary was not made by a
    /// run.
    pub options: serde_json::Value,
    /// The model the policy acted from (folder, SHA-256 of its card and
    /// actor, training seed, steps and source commit, masks); omitted
    /// for a policy without weights.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub model: Option<crate::policy::learned::ModelIdentity>,
}

fn is_zero(n: &u64) -> bool {
    *n == 0
}
