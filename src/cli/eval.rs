//! `guidec eval`: the paper's Table I reproduced in our simulator — every
//! method on the seven task types, the same episodes for each — printed in
//! the paper's layout and written to `DIR/table.md`, `DIR/table.json`,
//! `DIR/chart.png` (TCR per task type) and `DIR/fixes.png` (each method's
//! mean TCR against its GPS fixes).

use crate::map::Map;
use crate::mission::generate::TaskType;
use crate::policy::eval::{EvalConfig, EvalMaps, Trial, evaluate_trials, run_episode, trial_episode};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;

/// Which maps to evaluate on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum EvalMapKind {
    /// The paper's lake (`maps/lake`).
    Lake,
    /// Procedural lakes (see `--lakes`, `--lake-seed`).
    Generated,
}

#[derive(clap::Args, Debug)]
pub struct EvalArgs {
    /// Methods, comma-separated (default: every shipped method).
    #[arg(long, value_delimiter = ',', value_parser = method_name)]
    pub methods: Option<Vec<String>>,
    /// Trials per task type.
    #[arg(long, default_value_t = 50, value_parser = at_least_one)]
    pub trials: usize,
    #[arg(long, value_enum, default_value = "lake")]
    pub map: EvalMapKind,
    /// Number of generated lakes (with `--map generated`).
    #[arg(long, default_value_t = 20, value_parser = at_least_one)]
    pub lakes: usize,
    /// Seed of the first generated lake; lakes 0..10000 are the training range.
    #[arg(long, default_value_t = 1_000_000)]
    pub lake_seed: u64,
    /// Seed of the episodes.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output folder.
    #[arg(long, default_value = "eval")]
    pub out: PathBuf,
    /// Worker threads (default: the machine's cores).
    #[arg(long, value_parser = at_least_one)]
    pub threads: Option<usize>,
    /// A goal leg ends when the estimate is within this fraction of the
    /// goal's tolerance (an experiment's knob; the default is the
    /// executor's).
    #[arg(long, default_value_t = crate::policy::observation::GOAL_AIM, value_parser = parse_goal_aim)]
    pub goal_aim: f64,
    /// The shield does not fence the missions' keep-outs (`avoid A`, `keep
    /// D m from A`) or keep-ins (`stay within R`), only the shore, as `guidec
    /// run --no-fence-keep-outs`.
    /// An experiment's switch: the shipped models were trained, selected
    /// and scored with the keep-outs fenced.
    #[arg(long)]
    pub no_fence_keep_outs: bool,
    /// Run one trial of the evaluation again, TASK/TRIAL (e.g.
    /// `explore/21`, as `trials.jsonl` numbers them), with one method, and
    /// write the run's outputs into --out: `log.jsonl`, `summary.json`, the
    /// trajectory plots and `report.html`. The same episode for the same
    /// --seed, --map, --lakes and --lake-seed.
    #[arg(long, value_parser = parse_replay)]
    pub replay: Option<Replay>,
}

/// `--replay TASK/TRIAL`.
#[derive(Clone, Debug, PartialEq)]
pub struct Replay {
    /// Index into [`TaskType::ALL`].
    pub task: usize,
    pub trial: usize,
}

/// Parses `--replay`: a task type of Table I, a slash, a trial number.
pub fn parse_replay(s: &str) -> Result<Replay, String> {
    let names: Vec<&str> = TaskType::ALL.iter().map(|t| t.as_str()).collect();
    let Some((task, trial)) = s.trim().split_once('/') else {
        return Err(format!("`{s}` is not TASK/TRIAL, e.g. explore/21"));
    };
    let Some(task) = names.iter().position(|n| *n == task.trim()) else {
        return Err(format!("`{task}` is not a task type (one of: {})", names.join(", ")));
    };
    let trial = trial
        .trim()
        .parse()
        .map_err(|_| format!("`{trial}` is not a trial number (0, 1, 2, …)"))?;
    Ok(Replay { task, trial })
}

/// A count that must be at least 1 (`--trials`, `--lakes`, `--threads`):
/// 0 is a usage error rather than a count quietly raised to 1, so a table
/// never claims what the command line did not ask for.
pub fn at_least_one(s: &str) -> Result<usize, String> {
    match s.trim().parse::<usize>() {
        Ok(0) => Err("must be at least 1".to_string()),
        Ok(n) => Ok(n),
        Err(_) => Err(format!("`{s}` is not a whole number")),
    }
}

/// `--goal-aim`: a fraction of the goal's tolerance, 0.05 to 1.
pub fn parse_goal_aim(s: &str) -> Result<f64, String> {
    let v: f64 = s.trim().parse().map_err(|_| format!("`{s}` is not a number"))?;
    if (0.05..=1.0).contains(&v) {
        Ok(v)
    } else {
        Err(format!("{v} is outside 0.05 to 1 (a fraction of the goal's tolerance)"))
    }
}

/// The paper's lake (`maps/lake`), which evaluation and training use.
pub fn lake_map() -> Result<Arc<Map>, String> {
    match crate::map::locate("lake", None, &crate::map::default_search_path()).map(|p| Map::load(&p)) {
        Some(Ok(m)) => Ok(Arc::new(m)),
        Some(Err(e)) => Err(e.to_string()),
        None => Err("the lake map was not found (maps/lake)".into()),
    }
}

/// One name of `--methods`: not empty (`a,,b` or a trailing comma).
fn method_name(s: &str) -> Result<String, String> {
    let name = s.trim();
    if name.is_empty() {
        return Err("an empty method name (two commas in a row, or one at an end)".into());
    }
    Ok(name.to_string())
}

pub fn run(args: &EvalArgs) -> ExitCode {
    let methods = args
        .methods
        .clone()
        .unwrap_or_else(|| crate::policy::POLICY_NAMES.iter().map(|s| s.to_string()).collect());
    if let Some((_, m)) = methods.iter().enumerate().find(|(i, m)| methods[..*i].contains(m)) {
        eprintln!("error: --methods names `{m}` twice: each method is one column of the table");
        return ExitCode::from(2);
    }
    let maps = match args.map {
        EvalMapKind::Lake => match lake_map() {
            Ok(m) => EvalMaps::Lake(m),
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::from(2);
            }
        },
        EvalMapKind::Generated => EvalMaps::Generated {
            count: args.lakes,
            first_seed: args.lake_seed,
        },
    };
    if let Some(r) = &args.replay {
        let [method] = methods.as_slice() else {
            eprintln!("error: --replay runs one method: name it with --methods");
            return ExitCode::from(2);
        };
        return replay(args, method, maps, r);
    }
    let cfg = EvalConfig {
        methods,
        trials: args.trials,
        seed: args.seed,
        maps,
        threads: args
            .threads
            .unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)),
        goal_aim: args.goal_aim,
        fence_keep_outs: !args.no_fence_keep_outs,
    };
    let bar = if std::io::stderr().is_terminal() {
        let b = ProgressBar::new(0);
        b.set_style(
            ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} episodes ({eta})")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        b.set_message("eval");
        b
    } else {
        ProgressBar::with_draw_target(None, ProgressDrawTarget::hidden())
    };
    let progress = |done: usize, total: usize| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    };
    let (table, trials) = match evaluate_trials(&cfg, &|m| crate::policy::by_name(m), &progress) {
        Ok(t) => t,
        Err(e) => {
            bar.finish_and_clear();
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    bar.finish_and_clear();
    let mut md = table.markdown();
    md.push('\n');
    md.push_str(&crate::policy::eval::success_markdown(&trials));
    md.push('\n');
    md.push_str(&crate::policy::eval::tsum_kept_markdown(&trials));
    md.push('\n');
    md.push_str(&crate::policy::eval::collisions_markdown(&trials));
    // G-SAC (else the first method) against each other method, paired by episode
    let reference = cfg
        .methods
        .iter()
        .find(|m| m.as_str() == "g-sac")
        .or(cfg.methods.first())
        .cloned()
        .unwrap_or_default();
    let pairs = crate::policy::eval::paired_markdown(&crate::policy::eval::paired(&trials, &reference), &reference);
    if !pairs.is_empty() {
        md.push('\n');
        md.push_str(&pairs);
    }
    println!("{md}");
    let record = record(&cfg);
    match write(&args.out, &table, &md, &trials, &record) {
        Ok(()) => {
            println!(
                "wrote {0}/table.md, {0}/table.json, {0}/chart.png, {0}/fixes.png, {0}/trials.jsonl, {0}/eval.json",
                args.out.display()
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}

/// `--replay`: one trial of the evaluation through the executor, with the
/// outputs and the verdicts of `guidec run`.
fn replay(args: &EvalArgs, method: &str, maps: EvalMaps, r: &Replay) -> ExitCode {
    let cfg = EvalConfig {
        methods: vec![method.to_string()],
        trials: r.trial + 1,
        seed: args.seed,
        maps,
        threads: 1,
        goal_aim: args.goal_aim,
        fence_keep_outs: !args.no_fence_keep_outs,
    };
    let ep = match trial_episode(&cfg, r.task, r.trial) {
        Ok(e) => e,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let mut policy = match crate::policy::by_name(method) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let dir = &args.out;
    let mut log = match super::run::open_log(dir) {
        Ok(l) => l,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    eprintln!(
        "{} trial {} (episode seed {}): {:?} from ({:.1}, {:.1}), world seed {}",
        TaskType::ALL[r.task].as_str(),
        r.trial,
        args.seed,
        ep.plan.mission.task.value,
        ep.start.position.x,
        ep.start.position.y,
        ep.world_seed
    );
    let out = match run_episode(
        &ep,
        policy.as_mut(),
        args.goal_aim,
        !args.no_fence_keep_outs,
        &mut |l| log.write(l),
    ) {
        Ok(o) => o,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(crate::exec::EXIT_ABORTED);
        }
    };
    let report = super::run::mission_report(&ep.plan);
    super::run::finish(dir, &ep.plan, &ep.map, &report, &out, false)
}

/// `eval.json`: what the table was made with, the episodes' settings and
/// each method's model (folder, SHA-256 of card and actor, training facts,
/// masks; null for a method without weights), so an evaluation folder
/// says which weights its columns are.
fn record(cfg: &EvalConfig) -> serde_json::Value {
    let models: serde_json::Map<String, serde_json::Value> = cfg
        .methods
        .iter()
        .map(|m| {
            let model = crate::policy::by_name(m)
                .ok()
                .and_then(|p| p.model())
                .map_or(serde_json::Value::Null, |id| {
                    serde_json::to_value(id).unwrap_or_default()
                });
            (m.clone(), model)
        })
        .collect();
    let map = match &cfg.maps {
        EvalMaps::Lake(_) => serde_json::json!({"kind": "lake"}),
        EvalMaps::Generated { count, first_seed } => {
            serde_json::json!({"kind": "generated", "lakes": count, "first_lake_seed": first_seed})
        }
    };
    serde_json::json!({
        "methods": cfg.methods,
        "trials": cfg.trials,
        "seed": cfg.seed,
        "map": map,
        "goal_aim": cfg.goal_aim,
        "fence_keep_outs": cfg.fence_keep_outs,
        "guidec_version": env!("CARGO_PKG_VERSION"),
        "models": models,
        "command": std::env::args().collect::<Vec<_>>(),
    })
}

fn write(
    dir: &Path,
    table: &crate::policy::eval::Table,
    md: &str,
    trials: &[Trial],
    record: &serde_json::Value,
) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    let json = serde_json::to_vec_pretty(record).map_err(|e| e.to_string())?;
    std::fs::write(dir.join("eval.json"), json).map_err(|e| format!("cannot write eval.json: {e}"))?;
    let mut lines = String::new();
    for t in trials {
        lines.push_str(&serde_json::to_string(t).map_err(|e| e.to_string())?);
        lines.push('\n');
    }
    std::fs::write(dir.join("trials.jsonl"), lines).map_err(|e| format!("cannot write trials.jsonl: {e}"))?;
    std::fs::write(dir.join("table.md"), md).map_err(|e| format!("cannot write table.md: {e}"))?;
    let json = serde_json::to_vec_pretty(table).map_err(|e| e.to_string())?;
    std::fs::write(dir.join("table.json"), json).map_err(|e| format!("cannot write table.json: {e}"))?;
    crate::report::chart::tcr_chart(table)
        .save(dir.join("chart.png"))
        .map_err(|e| format!("cannot write chart.png: {e}"))?;
    crate::report::chart::fixes_chart(table)
        .save(dir.join("fixes.png"))
        .map_err(|e| format!("cannot write fixes.png: {e}"))
}
