//! `guidec run MISSION|PLAN --target sim|asv`: compile (or load) a plan,
//! drive it on a target through the executor, write the run's outputs and
//! end with a report on the mission text. Exit codes: 0 every criterion
//! met, 1 the run finished with any unmet, 2 it could not start (bad
//! input), 3 a failsafe aborted it.

use crate::diagnostic::render::{self, FileReport};
use crate::diagnostic::{Code, Diagnostic};
use crate::estimate::EkfConfig;
use crate::exec::link::{FixMessage, LinkAddress, read_key};
use crate::exec::mavlink::{AsvOptions, AsvTarget, FIX_MARGIN_M};
use crate::exec::sim::SimTarget;
use crate::exec::target::Target;
use crate::exec::{self, EXIT_ABORTED, EXIT_BAD_INPUT, RunOptions, RunOutput};
use crate::map::Map;
use crate::mission::{self, CheckOptions, MapCache};
use crate::plan::{Plan, TsumSource};
use crate::report::log::{EventKind, JsonlWriter};
use crate::world::WorldConfig;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;

/// Where the run goes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum TargetKind {
    /// The simulator, in-process.
    Sim,
    /// A boat (or `guidec vehicle`) over MAVLink 2.
    Asv,
}

/// What a boat's exact fix is asked for as.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum FixMessageArg {
    /// GPS_RAW_INT: the receiver's fix, with its fix type and accuracy.
    GpsRawInt,
    /// GLOBAL_POSITION_INT: the autopilot's fused position (no fix type,
    /// no stated accuracy), for a vehicle that offers no raw GPS.
    GlobalPositionInt,
}

#[derive(clap::Args, Debug)]
pub struct RunArgs {
    /// A mission (.yaml / .mission, compiled on the fly) or a plan (.guide).
    pub input: PathBuf,
    /// Where to run it.
    #[arg(long, value_enum, default_value = "sim")]
    pub target: TargetKind,
    /// The policy (a shipped name); default: the mission's `policy:`.
    #[arg(long)]
    pub policy: Option<String>,
    /// Seed of the simulator.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output folder (default: runs/NAME-TIMESTAMP).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Map to use when the mission names none.
    #[arg(long)]
    pub map: Option<String>,
    /// Pace the simulator to real time.
    #[arg(long)]
    pub realtime: bool,
    /// Stop after this many seconds of vehicle time (default: the mission's
    /// time limit, else from the route length).
    #[arg(long, value_parser = positive_seconds)]
    pub max_time: Option<f64>,
    /// Calm water: no current, out-flow or turbulence (simulator only).
    #[arg(long)]
    pub calm: bool,
    /// MAVLink link for `--target asv`: udpin:HOST:PORT, udpout:HOST:PORT,
    /// tcpout:HOST:PORT or serial:DEVICE:BAUD.
    #[arg(long)]
    pub link: Option<String>,
    /// MAVLink 2 signing key file (signing is on by default for asv).
    #[arg(long)]
    pub signing_key: Option<PathBuf>,
    /// Turn MAVLink signing off (explicitly insecure).
    #[arg(long)]
    pub insecure: bool,
    /// Abort (exit 3) after this many seconds without a message from the
    /// vehicle (wall time; default 10).
    #[arg(long, value_parser = positive_seconds)]
    pub abort_after: Option<f64>,
    /// Innovation gate on exact fixes, as a NIS: a fix that disagrees with
    /// the estimate beyond it is not applied unless the next one agrees
    /// with it (default: 27.63 for `--target asv`, off in the simulator).
    #[arg(long, value_parser = positive_nis, conflicts_with = "no_fix_gate")]
    pub fix_gate: Option<f64>,
    /// Apply every fix the vehicle gives, however far from the estimate.
    #[arg(long)]
    pub no_fix_gate: bool,
    /// The best accuracy a fix is believed to have, in metres per axis
    /// (default 0.5, the simulator's receiver): a receiver that states a
    /// better one (an RTK fix's 2 cm) is weighed at this. Lower it for a
    /// receiver whose stated accuracy you trust.
    #[arg(long, value_parser = sigma_floor, value_name = "M")]
    pub gps_sigma_floor: Option<f64>,
    /// The message an exact fix is asked for as, on `--target asv`
    /// [default: gps-raw-int].
    #[arg(long, value_enum)]
    pub fix_message: Option<FixMessageArg>,
    /// Start pose X,Y[,HEADING_DEG] for the simulator (default: the
    /// mission's start, else the most open water).
    #[arg(long)]
    pub start: Option<String>,
    /// By default the shield keeps the mission's keep-outs (`avoid A`, `keep
    /// D m from A`) as it keeps the shore: the estimate stays u + 0.5 m beyond the
    /// distance, whatever the policy, and a fix is forced where the r95
    /// disc reaches that band or the fence turns the boat from its way;
    /// and it keeps a `stay within R` region from inside the same way.
    /// This flag turns both off (the shore is fenced still): the shipped
    /// models were trained and scored with it on.
    #[arg(long)]
    pub no_fence_keep_outs: bool,
    /// No progress bar and no report on stdout.
    #[arg(long, short)]
    pub quiet: bool,
}

/// What a run needs before it starts.
struct Prepared {
    plan: Plan,
    map: Arc<Map>,
    /// The mission file as the report shows it.
    report: FileReport,
}

fn prepare(args: &RunArgs) -> Result<Prepared, String> {
    let is_plan = args.input.extension().is_some_and(|e| e == "guide");
    if is_plan {
        let plan = Plan::load(&args.input).map_err(|e| e.to_string())?;
        let map = Map::load(Path::new(&plan.mission.map.path)).map_err(|e| e.to_string())?;
        plan.check_map(&args.input.display().to_string(), &map)
            .map_err(|e| e.to_string())?;
        if let Some(why) = plan.image_changed(&map) {
            eprintln!(
                "warning: {}: {why}; the run uses the TSUM the plan carries (compile the mission again to use the new image)",
                args.input.display()
            );
        }
        let report = mission_report(&plan);
        return Ok(Prepared {
            plan,
            map: Arc::new(map),
            report,
        });
    }
    let opts = CheckOptions {
        map_override: args.map.clone(),
        ..CheckOptions::default()
    };
    let mut maps = MapCache::default();
    let checked = mission::check_file(&args.input, &opts, &mut maps)
        .map_err(|e| format!("cannot read {}: {e}", args.input.display()))?;
    let mut msgs = Vec::new();
    for r in std::iter::once(&checked.report).chain(&checked.related) {
        for d in &r.diagnostics {
            msgs.push(render::human(r, d, false));
        }
    }
    match (checked.mission, checked.map) {
        (Some(m), Some(map)) => {
            for m in msgs {
                eprintln!("{m}");
            }
            let plan = Plan::compile(m, &map, TsumSource::Reference);
            let report = FileReport {
                path: checked.report.path.clone(),
                text: checked.report.text.clone(),
                diagnostics: Vec::new(),
            };
            Ok(Prepared { plan, map, report })
        }
        _ => Err(msgs.join("\n")),
    }
}

fn default_out(name: &str) -> PathBuf {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    PathBuf::from("runs").join(format!("{name}-{secs}"))
}

/// The simulator's start: `--start`, else the plan's.
fn sim_start(args: &RunArgs, prepared: &Prepared) -> Result<crate::world::Pose, String> {
    match &args.start {
        Some(s) => crate::cli::vehicle::parse_start(s),
        None => Ok(prepared.plan.start_pose(&prepared.map)),
    }
}

fn make_target(args: &RunArgs, prepared: &Prepared) -> Result<Box<dyn Target>, String> {
    match args.target {
        TargetKind::Sim => {
            let start = sim_start(args, prepared)?;
            let config = if args.calm {
                WorldConfig::calm()
            } else {
                WorldConfig::default()
            };
            let t =
                SimTarget::new(&prepared.map, start, args.seed, config, args.realtime).map_err(|e| e.to_string())?;
            Ok(Box::new(t))
        }
        TargetKind::Asv => {
            let link = args
                .link
                .as_deref()
                .ok_or("`--target asv` needs `--link ADDR` (e.g. udpout:127.0.0.1:14550)")?;
            let link = LinkAddress::parse(link).map_err(|e| e.to_string())?;
            let key = match (&args.signing_key, args.insecure) {
                (Some(_), true) => return Err("give either `--signing-key FILE` or `--insecure`, not both".into()),
                (Some(path), false) => Some(read_key(path).map_err(|e| e.to_string())?),
                (None, true) => None,
                (None, false) => {
                    return Err(
                        "MAVLink signing is on by default: give `--signing-key FILE`, or `--insecure` to run unsigned"
                            .into(),
                    );
                }
            };
            let mut options = AsvOptions::new(link, key, prepared.map.frame());
            options.fix_area = Some((prepared.map.bounds(), FIX_MARGIN_M));
            options.fix_message = match args.fix_message {
                None | Some(FixMessageArg::GpsRawInt) => FixMessage::GpsRawInt,
                Some(FixMessageArg::GlobalPositionInt) => FixMessage::GlobalPositionInt,
            };
            if let Some(s) = args.abort_after {
                options.abort_timeout = std::time::Duration::from_secs_f64(s.max(0.1));
            }
            Ok(Box::new(AsvTarget::new(options)))
        }
    }
}

/// The end-of-run report: one diagnostic per unmet criterion, on the
/// mission text, labelled where and when it failed.
pub fn run_diagnostics(out: &RunOutput) -> Vec<Diagnostic> {
    let mut v = Vec::new();
    for c in &out.summary.criteria {
        if c.met {
            continue;
        }
        let (code, what, at) = if c.role == "objective" {
            (Code::ObjectiveUnmet, "not met", "missed")
        } else {
            (Code::ConstraintViolated, "violated", "violated")
        };
        let label = match c.at {
            Some((t, p)) => format!("{at} at t = {t:.0} s, ({:.1}, {:.1})", p.x, p.y),
            None => c.detail.clone(),
        };
        v.push(
            Diagnostic::new(code, c.span, format!("{} {what}: {}", c.kind, c.detail))
                .label(label)
                .help(code.summary()),
        );
    }
    if out.summary.exit_code == EXIT_ABORTED {
        let span = out.summary.criteria.first().map(|c| c.span).unwrap_or_default();
        v.push(Diagnostic::new(Code::RunAborted, span, out.summary.ended.clone()).label("the run stopped here"));
    }
    v
}

/// `--max-time`, `--abort-after`: a finite number of seconds above 0. A
/// negative limit would end the run before its first decision, and NaN
/// would compare false with every clock and so be no limit at all.
fn positive_seconds(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        Ok(v) => Err(format!("{v} is not a positive number of seconds")),
        Err(_) => Err(format!("`{s}` is not a number of seconds")),
    }
}

fn sigma_floor(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && (0.001..=100.0).contains(&v) => Ok(v),
        Ok(v) => Err(format!("{v} m is not an accuracy from 0.001 m (1 mm) to 100 m")),
        Err(_) => Err(format!("`{s}` is not a number of metres")),
    }
}

fn positive_nis(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        Ok(v) => Err(format!("{v} is not a positive NIS (27.63 is a one-in-a-million gate)")),
        Err(_) => Err(format!("`{s}` is not a number")),
    }
}

/// The fix gate of a run: the flag's, else the target's default.
fn fix_gate(args: &RunArgs) -> Option<f64> {
    match (args.fix_gate, args.no_fix_gate, args.target) {
        (_, true, _) => None,
        (Some(g), false, _) => Some(g),
        (None, false, TargetKind::Asv) => Some(exec::FIX_GATE_NIS),
        (None, false, TargetKind::Sim) => None,
    }
}

/// The first flag given that the run's target does not use, as an error:
/// the boat's link flags on the simulator (a `--link` without `--target
/// asv` would otherwise run the simulator while its user meant the boat),
/// and the simulator's water and start on a boat.
pub fn flags_for_other_target(args: &RunArgs) -> Result<(), String> {
    let (given, needs) = match args.target {
        TargetKind::Sim => (
            [
                ("--link", args.link.is_some()),
                ("--signing-key", args.signing_key.is_some()),
                ("--insecure", args.insecure),
                ("--abort-after", args.abort_after.is_some()),
                ("--fix-message", args.fix_message.is_some()),
            ]
            .into_iter()
            .find(|(_, given)| *given),
            "is for `--target asv`, and this run is on the simulator (`--target sim`, the default)",
        ),
        TargetKind::Asv => (
            [
                ("--calm", args.calm),
                ("--start", args.start.is_some()),
                ("--realtime", args.realtime),
            ]
            .into_iter()
            .find(|(_, given)| *given),
            "is for the simulator (`--target sim`): a boat starts where it is, in the water it is in, in real time",
        ),
    };
    match given {
        Some((flag, _)) => Err(format!("`{flag}` {needs}")),
        None => Ok(()),
    }
}

pub fn run(args: &RunArgs) -> ExitCode {
    if let Err(e) = flags_for_other_target(args) {
        eprintln!("error: {e}");
        return ExitCode::from(EXIT_BAD_INPUT);
    }
    let prepared = match prepare(args) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(EXIT_BAD_INPUT);
        }
    };
    let policy_name = args
        .policy
        .clone()
        .unwrap_or_else(|| prepared.plan.mission.policy.value.clone());
    let mut policy = match crate::policy::by_name(&policy_name) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(EXIT_BAD_INPUT);
        }
    };
    let dir = args
        .out
        .clone()
        .unwrap_or_else(|| default_out(&prepared.plan.mission.name));
    let mut log = match open_log(&dir) {
        Ok(l) => l,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(EXIT_BAD_INPUT);
        }
    };
    let mut target = match make_target(args, &prepared) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(EXIT_BAD_INPUT);
        }
    };
    let start = match (args.target, sim_start(args, &prepared)) {
        (TargetKind::Sim, Ok(p)) => Some(p),
        (TargetKind::Sim, Err(e)) => {
            eprintln!("error: --start: {e}");
            return ExitCode::from(EXIT_BAD_INPUT);
        }
        // a boat reports where it is (its first fix)
        (TargetKind::Asv, _) => None,
    };
    let opts = RunOptions {
        seed: args.seed,
        start,
        max_time_s: args.max_time,
        fix_gate: fix_gate(args),
        ekf: EkfConfig {
            r_gps: args.gps_sigma_floor.unwrap_or(EkfConfig::DEFAULT.r_gps),
            ..EkfConfig::DEFAULT
        },
        shield: crate::exec::shield::ShieldConfig {
            fence_keep_outs: !args.no_fence_keep_outs,
            ..Default::default()
        },
        ..RunOptions::default()
    };
    let budget = opts
        .max_time_s
        .unwrap_or_else(|| exec::default_time_budget(&prepared.plan, prepared.plan.start_pose(&prepared.map).position));
    let bar = if args.quiet || !std::io::stderr().is_terminal() {
        ProgressBar::with_draw_target(Some(budget.ceil() as u64), ProgressDrawTarget::hidden())
    } else {
        let b = ProgressBar::new(budget.ceil() as u64);
        b.set_style(
            ProgressStyle::with_template("{spinner} {msg} [{bar:30}] {pos}/{len} s vehicle time")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        b.set_message(format!("{} on {}", prepared.plan.mission.name, target.name()));
        b
    };
    let mut sink = |line: &crate::report::log::LogLine| {
        bar.set_position(line.t.max(0.0) as u64);
        for e in &line.events {
            if matches!(
                e.kind,
                EventKind::ObjectiveMet
                    | EventKind::ConstraintViolated
                    | EventKind::Collision
                    | EventKind::LinkLost
                    | EventKind::LinkRestored
                    | EventKind::Abort
            ) {
                bar.println(format!("t = {:>5.0} s  {}", line.t, e.message));
            }
        }
        log.write(line)
    };
    let out = exec::execute(
        &prepared.plan,
        &prepared.map,
        target.as_mut(),
        policy.as_mut(),
        &opts,
        &mut sink,
    );
    bar.finish_and_clear();
    let out = match out {
        Ok(o) => o,
        Err(exec::ExecError::Target(e)) => {
            eprintln!("error: {e}");
            return ExitCode::from(EXIT_BAD_INPUT);
        }
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(EXIT_ABORTED);
        }
    };
    finish(&dir, &prepared.plan, &prepared.map, &prepared.report, &out, args.quiet)
}

/// The mission text a plan was compiled from, as the run's diagnostics
/// show it.
pub(crate) fn mission_report(plan: &Plan) -> FileReport {
    FileReport {
        path: plan.mission.source.path.clone(),
        text: plan.mission.source.text.clone(),
        diagnostics: Vec::new(),
    }
}

/// Creates the run folder `dir` and its `log.jsonl`, written line by line
/// as the run goes.
pub(crate) fn open_log(dir: &Path) -> Result<JsonlWriter, String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    let path = dir.join("log.jsonl");
    JsonlWriter::create(&path).map_err(|e| format!("cannot write {}: {e}", path.display()))
}

/// Writes a finished run's outputs into `dir` (`summary.json`, the
/// trajectory plots, `report.html`; the log was written as it ran), prints
/// a diagnostic on the mission text for each criterion missed and the
/// one-line summary (unless `quiet`), and returns the run's exit code.
/// Shared by `guidec run` and `guidec eval --replay`.
pub(crate) fn finish(
    dir: &Path,
    plan: &Plan,
    map: &Map,
    report: &FileReport,
    out: &RunOutput,
    quiet: bool,
) -> ExitCode {
    if let Err(e) = write_outputs(dir, plan, map, out) {
        eprintln!("error: {e}");
    }
    if !quiet {
        let diags = run_diagnostics(out);
        for d in &diags {
            eprintln!("{}", render::human(report, d, std::io::stderr().is_terminal()));
        }
        let s = &out.summary;
        println!(
            "{}: {} on {} with {} — TCR {:.0} %, {} fix(es){}, {} collision(s) ({} at {} m/s or more), reward {:.1}, {:.0} s ({:.2} s wall); outputs in {}",
            s.mission,
            if s.success {
                "met"
            } else if s.exit_code == EXIT_ABORTED {
                "aborted"
            } else {
                "not met"
            },
            s.target,
            s.policy,
            s.tcr * 100.0,
            s.fixes,
            if s.fixes_gated > 0 {
                format!(" ({} gated)", s.fixes_gated)
            } else {
                String::new()
            },
            s.collisions,
            s.impacts,
            crate::world::collision::TOUCH_SPEED_M_S,
            s.reward,
            s.duration_s,
            s.wall_s,
            dir.display()
        );
    }
    ExitCode::from(out.summary.exit_code)
}

fn write_outputs(dir: &Path, plan: &Plan, map: &Map, out: &RunOutput) -> Result<(), String> {
    let summary = serde_json::to_vec_pretty(&out.summary).map_err(|e| e.to_string())?;
    std::fs::write(dir.join("summary.json"), summary)
        .map_err(|e| format!("cannot write {}: {e}", dir.join("summary.json").display()))?;
    crate::report::write_outputs(dir, plan, map, &out.summary, &out.lines)
        .map_err(|e| format!("cannot write the report into {}: {e}", dir.display()))
}
