//! `guidec train --algo g-sac|sac|sac-p|b-sac|cvar|g-ppo`: trains a policy on random
//! missions of the seven Table I task types (see [`crate::policy::train`]),
//! with a progress bar, periodic evaluation, a training curve, checkpoints
//! and `--resume`; then scores the kept actor with the Table I harness and
//! writes the table into the model card.

use crate::map::Map;
use crate::policy::eval::{EvalConfig, EvalMaps, evaluate};
use crate::policy::sac::Algo;
use crate::policy::train::{TrainConfig, train};
use crate::policy::{Policy, PolicyError};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

#[derive(clap::Args, Debug)]
pub struct TrainArgs {
    /// The method: g-sac, sac, sac-p, b-sac, cvar or g-ppo (HEU uses the SAC model).
    #[arg(long)]
    pub algo: String,
    /// Environment steps.
    #[arg(long, default_value_t = 60_000, value_parser = clap::value_parser!(u64).range(1..))]
    pub steps: u64,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output folder (the model, its card, curve and checkpoint).
    #[arg(long)]
    pub out: PathBuf,
    /// Continue the checkpoint in `--out` (same algorithm, seed and settings).
    #[arg(long)]
    pub resume: bool,
    /// Steps between evaluations of the greedy actor (0: never).
    #[arg(long, default_value_t = 2_500)]
    pub eval_every: u64,
    /// Episodes per task type in each periodic evaluation (turn the
    /// evaluations off with `--eval-every 0`).
    #[arg(long, default_value_t = 10, value_parser = super::eval::at_least_one)]
    pub eval_trials: usize,
    /// Steps between checkpoints (0: one, at the end; a run always ends with one).
    #[arg(long, default_value_t = 5_000)]
    pub checkpoint_every: u64,
    /// Hidden layer widths, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "128,128")]
    pub hidden: Vec<usize>,
    /// Environment steps with random actions before learning starts.
    #[arg(long, default_value_t = 2_000)]
    pub warmup: u64,
    /// Gradient updates per environment step.
    #[arg(long, default_value_t = 1, value_parser = super::eval::at_least_one)]
    pub updates_per_step: usize,
    /// Environment steps per stored transition of the SAC family (n-step
    /// returns; 1 is one-step SAC).
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u64).range(1..=32))]
    pub n_step: u64,
    /// Episodes per task type of the final Table I evaluation written into the card (0: none).
    #[arg(long, default_value_t = 50)]
    pub final_trials: usize,
    /// Only these task types (comma-separated; default all seven).
    #[arg(long, value_delimiter = ',')]
    pub tasks: Option<Vec<String>>,
    /// A goal leg ends when the estimate is within this fraction of the
    /// goal's tolerance, in training and its periodic evaluations (the
    /// final evaluation always uses the executor's, the default).
    #[arg(long, default_value_t = crate::policy::observation::GOAL_AIM, value_parser = super::eval::parse_goal_aim)]
    pub goal_aim: f64,
    /// Train under a TSUM floor on η: no fix while u is below this
    /// fraction of the smallest U^τ at the estimate and one crop step
    /// ahead, in training, its evaluations and the trained actor's runs.
    /// Without it training has none (as every shipped model) and the card
    /// gets the method's run-time floor (G-SAC and G-PPO 0.5).
    #[arg(long, value_parser = parse_fix_floor)]
    pub fix_floor: Option<f64>,
    /// Choose the kept actor by evaluations under the floor it will run
    /// with (the method's run-time floor: G-SAC and G-PPO 0.5) instead of
    /// the training's (none without --fix-floor). Off in every shipped
    /// model; tried for G-SAC in session 16 and not kept (docs/experiments.md).
    #[arg(long)]
    pub select_under_floor: bool,
    /// Threads for candle's matrix products [default: 1, or
    /// RAYON_NUM_THREADS when set]. The trained weights are the same for
    /// any number; on 2 cores one thread trains fastest (a 128-128 G-SAC
    /// 146 → 170 env steps/s, 256-256 65 → 88; ARCHITECTURE.md), since
    /// candle's split of these small products costs more than it gains.
    #[arg(long, value_parser = clap::value_parser!(u16).range(1..=1024))]
    pub threads: Option<u16>,
}

/// Why `--steps` and `--warmup` train nothing, if they don't: the SAC
/// family acts at random for its warm-up and makes its first update after
/// it, once the replay holds a batch, so a run that ends before then would
/// write an untrained actor under a trained one's card. PPO has neither.
fn warmup_error(algo: Algo, steps: u64, warmup: u64, batch: usize) -> Option<String> {
    let first_update = warmup.max(batch as u64);
    (algo != Algo::GPpo && steps <= first_update).then(|| {
        let or = if warmup >= batch as u64 {
            " or a smaller --warmup"
        } else {
            ""
        };
        format!(
            "--steps {steps} ends before the first gradient update, which comes after the --warmup of \
             {warmup} random-action steps and once the replay holds a batch of {batch}; give more than \
             {first_update} --steps{or}"
        )
    })
}

/// `--fix-floor`: a fraction from 0 to 1.
fn parse_fix_floor(s: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|_| format!("`{s}` is not a number"))?;
    if (0.0..=1.0).contains(&v) {
        Ok(v)
    } else {
        Err(format!("{v} is not a fraction between 0 and 1"))
    }
}

pub fn run(args: &TrainArgs) -> ExitCode {
    let Some(algo) = Algo::parse(&args.algo) else {
        let names: Vec<&str> = Algo::ALL.iter().map(|a| a.as_str()).collect();
        let hint = crate::diagnostic::did_you_mean(&args.algo, names.iter().copied())
            .first()
            .map(|s| format!(" (did you mean `{s}`?)"))
            .unwrap_or_default();
        eprintln!(
            "error: unknown algorithm `{}`{hint}; this build trains {}",
            args.algo,
            names.join(", ")
        );
        return ExitCode::from(2);
    };
    if args.hidden.is_empty() || args.hidden.iter().any(|h| !(1..=4096).contains(h)) {
        eprintln!("error: --hidden takes 1 to 4096 units per layer");
        return ExitCode::from(2);
    }
    let lake = match super::eval::lake_map() {
        Ok(m) => m,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let mut cfg = TrainConfig::new(algo, args.steps, args.seed);
    cfg.eval_every = args.eval_every;
    cfg.eval_trials = args.eval_trials;
    cfg.checkpoint_every = args.checkpoint_every;
    cfg.sac.hidden = args.hidden.clone();
    cfg.sac.updates_per_step = args.updates_per_step;
    cfg.sac.warmup_steps = args.warmup;
    cfg.sac.n_step = args.n_step as usize;
    if let Some(e) = warmup_error(algo, args.steps, args.warmup, cfg.sac.batch) {
        eprintln!("error: {e}");
        return ExitCode::from(2);
    }
    cfg.goal_aim = args.goal_aim;
    cfg.fix_floor = args.fix_floor;
    cfg.select_under_run_floor = args.select_under_floor;
    if let Some(tasks) = &args.tasks {
        let mut v = Vec::new();
        for t in tasks {
            match crate::mission::generate::TaskType::ALL.iter().find(|k| k.as_str() == t) {
                Some(k) => v.push(*k),
                None => {
                    eprintln!(
                        "error: unknown task type `{t}` (waypoint, context, avoid, perimeter, explore, restricted, multi-goal)"
                    );
                    return ExitCode::from(2);
                }
            }
        }
        cfg.tasks = v;
    }
    let bar = if std::io::stderr().is_terminal() {
        let b = ProgressBar::new(cfg.steps);
        b.set_style(
            ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} steps ({eta}) {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        b.set_prefix(algo.as_str());
        b
    } else {
        ProgressBar::with_draw_target(Some(cfg.steps), ProgressDrawTarget::hidden())
    };
    let quiet = bar.is_hidden();
    let mut last_line = std::time::Instant::now();
    let mut progress = |step: u64, _total: u64, msg: &str| {
        bar.set_position(step);
        bar.set_message(msg.to_string());
        // without a terminal, a line every 30 s so logs show progress
        if quiet && last_line.elapsed().as_secs() >= 30 {
            eprintln!("{}: step {step}/{} · {msg}", algo.as_str(), cfg.steps);
            last_line = std::time::Instant::now();
        }
    };
    let report = match train(&cfg, &lake, &args.out, args.resume, &mut progress) {
        Ok(r) => r,
        Err(e) => {
            bar.finish_and_clear();
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    bar.finish_and_clear();
    // the kept actor's score, or why there is none
    let kept = if report.curve.iter().any(|p| p.eval_tcr.is_some()) {
        format!("quick-eval TCR {:.1} %", report.best_tcr * 100.0)
    } else {
        "no evaluation ran, so the last actor".to_string()
    };
    println!(
        "{}: {} steps, {} episodes, {} updates in {:.0} s ({:.1} env steps/s); kept the actor of step {} ({kept})",
        algo.as_str(),
        report.steps,
        report.episodes,
        report.updates,
        report.wall_s,
        report.env_steps_per_s,
        report.best_step,
    );
    if args.final_trials > 0 {
        match final_eval(algo, &args.out, args.final_trials, &lake) {
            Ok(md) => println!("{md}"),
            Err(e) => {
                eprintln!("error: final evaluation: {e}");
                return ExitCode::from(2);
            }
        }
    }
    println!(
        "wrote {0}/actor.safetensors, {0}/card.json, {0}/curve.png, {0}/checkpoint/",
        args.out.display()
    );
    ExitCode::SUCCESS
}

/// Scores the model in `dir` on the lake (episode seed 0, as `guidec eval`)
/// and writes the rows into its card as `evaluation`.
fn final_eval(algo: Algo, dir: &std::path::Path, trials: usize, lake: &Arc<Map>) -> Result<String, String> {
    let policy = crate::policy::learned::LearnedPolicy::load(dir).map_err(|e| e.to_string())?;
    let cfg = EvalConfig {
        methods: vec![algo.as_str().to_string()],
        trials,
        seed: 0,
        maps: EvalMaps::Lake(lake.clone()),
        threads: std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
        goal_aim: crate::policy::observation::GOAL_AIM,
        fence_keep_outs: crate::exec::shield::ShieldConfig::default().fence_keep_outs,
    };
    let make = |_: &str| -> Result<Box<dyn Policy>, PolicyError> { Ok(Box::new(policy.clone())) };
    let table = evaluate(&cfg, &make, &|_, _| {}).map_err(|e| e.to_string())?;
    let card_path = dir.join("card.json");
    let text = std::fs::read_to_string(&card_path).map_err(|e| e.to_string())?;
    let mut card: serde_json::Value = serde_json::from_str(&text).map_err(|e| e.to_string())?;
    card["evaluation"] = serde_json::json!({
        "command": format!("guidec eval --methods {} --trials {trials} --map lake --seed 0", algo.as_str()),
        "goal_aim": crate::policy::observation::GOAL_AIM,
        "rows": table.rows,
    });
    let mut out = serde_json::to_string_pretty(&card).map_err(|e| e.to_string())?;
    out.push('\n');
    std::fs::write(&card_path, out).map_err(|e| e.to_string())?;
    Ok(table.markdown())
}
