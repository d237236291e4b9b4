//! The evaluation of Table I (DESIGN §6): every method on the seven task
//! types, the same episodes (missions, start poses, world seeds) for every
//! method, through the one executor on the one simulator. Deterministic
//! for a seed, whatever the number of threads: each trial's episode and
//! world come from its own seed and results are put back in trial order.

use super::episode::{Episode, episode};
use super::{Policy, PolicyError};
use crate::exec::sim::SimTarget;
use crate::exec::{self, RunOptions};
use crate::map::Map;
use crate::map::geometry::Vec2;
use crate::mission::generate::TaskType;
use crate::report::log::LogLine;
use crate::world::WorldConfig;
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Which maps the episodes use.
#[derive(Clone, Debug)]
pub enum EvalMaps {
    /// The lake of the paper.
    Lake(Arc<Map>),
    /// Procedural lakes `first_seed .. first_seed + count`, trial `k` on lake `k % count`.
    Generated { count: usize, first_seed: u64 },
}

/// What to evaluate.
#[derive(Clone, Debug)]
pub struct EvalConfig {
    pub methods: Vec<String>,
    pub trials: usize,
    pub seed: u64,
    pub maps: EvalMaps,
    pub threads: usize,
    /// When a goal leg ends ([`super::observation::GOAL_AIM`] unless an
    /// experiment says otherwise).
    pub goal_aim: f64,
    /// Whether the shield fences the missions' keep-outs
    /// ([`crate::exec::shield::ShieldConfig::fence_keep_outs`], on by
    /// default; every figure the cards and the README report has it on).
    pub fence_keep_outs: bool,
}

/// One cell group of the table: a method on a task type.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Row {
    pub method: String,
    pub task_type: String,
    /// Task completion rate, a fraction.
    pub tcr: f64,
    /// Mean reward per episode.
    pub reward: f64,
    /// Mean exact fixes per episode.
    pub gps_fixes: f64,
    /// Mean collisions per episode.
    pub collisions: f64,
    pub trials: usize,
}

/// The table (`table.json` is exactly this).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Table {
    pub rows: Vec<Row>,
}

/// The result of one trial (`trials.jsonl` has one per line).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Trial {
    pub method: String,
    pub task_type: String,
    pub trial: usize,
    /// The mission text of the episode.
    pub mission: String,
    pub tcr: f64,
    pub reward: f64,
    pub fixes: f64,
    pub collisions: f64,
    /// Of the collisions, the impacts: contacts at
    /// [`TOUCH_SPEED_M_S`](crate::world::collision::TOUCH_SPEED_M_S) or
    /// faster (the rest were touches). 0 in files written before session
    /// 32.
    #[serde(default)]
    pub impacts: f64,
    /// Share of the decisions at which u, the estimate's r95, exceeded
    /// U^τ at the true position: where the task's tolerance was not kept
    /// on the filter's own account ([`TsumKept`]). 0 in files written
    /// before session 31.
    #[serde(default)]
    pub u_over_tsum: f64,
    /// Share of the decisions at which the estimate's true error exceeded
    /// U^τ at the true position.
    #[serde(default)]
    pub error_over_tsum: f64,
    /// The criteria not met, with why, when and where.
    pub unmet: Vec<String>,
}

/// Whether a run kept the task's tolerance (the paper's u(s_t) ≤ U^τ(s_t),
/// its "spatially heterogeneous tolerance"), counted decision by decision
/// from the run's log lines with U^τ read at the true position: how often
/// u, and how often the estimate's true error, were above what the task
/// accepts where the vessel was. A method that spends its fixes where the
/// TSUM asks keeps both low with few fixes; one that fixes by the clock
/// does not. Lines without the truth (a boat) are not counted.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TsumKept {
    decisions: usize,
    u_over: usize,
    error_over: usize,
}

impl TsumKept {
    /// Counts one decision's log line against `tsum`.
    pub fn add(&mut self, line: &LogLine, tsum: &crate::tsum::TsumGrid) {
        let Some(truth) = &line.truth else { return };
        let at = Vec2::new(truth.x, truth.y);
        let tolerance = tsum.at(at);
        let error = Vec2::new(line.estimate.x, line.estimate.y).dist(at);
        self.decisions += 1;
        self.u_over += usize::from(line.u > tolerance);
        self.error_over += usize::from(error > tolerance);
    }

    /// (share of decisions with u > U^τ, share with the true error > U^τ),
    /// each in [0, 1]; (0, 0) for a run without decisions.
    pub fn shares(&self) -> (f64, f64) {
        let n = self.decisions.max(1) as f64;
        (self.u_over as f64 / n, self.error_over as f64 / n)
    }
}

/// Why an evaluation failed.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error(transparent)]
    Policy(#[from] PolicyError),
    #[error("no valid {task} mission could be generated for trial {trial}")]
    NoEpisode { task: &'static str, trial: usize },
    #[error("{got} episodes given for {expected} trials ({trials} per task type)")]
    Episodes { expected: usize, got: usize, trials: usize },
    #[error("episode {index} is of task type {got}, where the evaluation's order puts {expected}")]
    EpisodeOrder {
        index: usize,
        expected: &'static str,
        got: &'static str,
    },
    #[error("trial {trial} of {task} could not run: {why}")]
    Run {
        task: &'static str,
        trial: usize,
        why: String,
    },
}

/// Mixes two seeds into an independent stream's seed (splitmix64).
pub fn mix(a: u64, b: u64) -> u64 {
    // splitmix64 of a combined key: independent streams per (seed, task, trial)
    let mut z = a ^ b.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The episode of trial `trial` of `task` (retrying other seeds when the
/// generator finds no mission of that type on the map).
pub fn trial_episode(cfg: &EvalConfig, task_index: usize, trial: usize) -> Result<Episode, EvalError> {
    let task = TaskType::ALL[task_index];
    let map = match &cfg.maps {
        EvalMaps::Lake(m) => m.clone(),
        EvalMaps::Generated { count, first_seed } => Arc::new(crate::map::generate::lake(
            first_seed + (trial % (*count).max(1)) as u64,
        )),
    };
    for attempt in 0..20u64 {
        let s = mix(mix(cfg.seed, task_index as u64 + 1), (trial as u64) << 8 | attempt);
        if let Some(e) = episode(&map, task, s) {
            return Ok(e);
        }
    }
    Err(EvalError::NoEpisode {
        task: task.as_str(),
        trial,
    })
}

/// Runs episode `ep` with `policy` exactly as the evaluation does (the
/// default world, the episode's start and world seed), handing each
/// decision's log line to `sink`. `guidec eval --replay` runs one trial
/// through it with the run's outputs written.
pub fn run_episode(
    ep: &Episode,
    policy: &mut dyn Policy,
    goal_aim: f64,
    fence_keep_outs: bool,
    sink: &mut dyn FnMut(&LogLine) -> std::io::Result<()>,
) -> Result<exec::RunOutput, String> {
    let mut target =
        SimTarget::new(&ep.map, ep.start, ep.world_seed, WorldConfig::default(), false).map_err(|e| e.to_string())?;
    let opts = RunOptions {
        seed: ep.world_seed,
        start: Some(ep.start),
        goal_aim,
        shield: crate::exec::shield::ShieldConfig {
            fence_keep_outs,
            ..Default::default()
        },
        ..RunOptions::default()
    };
    exec::execute(&ep.plan, &ep.map, &mut target, policy, &opts, sink).map_err(|e| e.to_string())
}

fn run_trial(ep: &Episode, policy: &mut dyn Policy, cfg: &EvalConfig) -> Result<Trial, String> {
    let mut kept = TsumKept::default();
    let out = run_episode(ep, policy, cfg.goal_aim, cfg.fence_keep_outs, &mut |l: &LogLine| {
        kept.add(l, &ep.plan.tsum);
        Ok(())
    })?;
    let (u_over_tsum, error_over_tsum) = kept.shares();
    Ok(Trial {
        method: String::new(),
        task_type: ep.task.as_str().to_string(),
        trial: 0,
        mission: ep.plan.mission.task.value.clone(),
        tcr: out.summary.tcr,
        reward: out.summary.reward,
        fixes: out.summary.fixes as f64,
        collisions: out.summary.collisions as f64,
        impacts: out.summary.impacts as f64,
        u_over_tsum,
        error_over_tsum,
        unmet: out
            .completion
            .verdicts
            .iter()
            .filter(|v| !v.met)
            .map(|v| match v.at {
                Some((t, p)) => format!(
                    "{} {}: {} (t = {:.0} s at ({:.1}, {:.1}))",
                    v.role, v.kind, v.detail, t, p.x, p.y
                ),
                None => format!("{} {}: {}", v.role, v.kind, v.detail),
            })
            .collect(),
    })
}

/// Builds a fresh policy by method name (shared by the worker threads).
pub type MakePolicy<'a> = dyn Fn(&str) -> Result<Box<dyn Policy>, PolicyError> + Sync + 'a;

/// Runs the evaluation. `make` builds a fresh policy by method name;
/// `progress(done, total)` is called after each trial.
pub fn evaluate(
    cfg: &EvalConfig,
    make: &MakePolicy<'_>,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Table, EvalError> {
    evaluate_trials(cfg, make, progress).map(|(t, _)| t)
}

/// [`evaluate`], also returning every trial (in method, task, trial order).
pub fn evaluate_trials(
    cfg: &EvalConfig,
    make: &MakePolicy<'_>,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<(Table, Vec<Trial>), EvalError> {
    evaluate_with(cfg, None, make, progress)
}

/// The episodes [`evaluate`] runs for `cfg` (task type by task type, trial
/// by trial), built once for [`evaluate_on`], which a training run calls
/// on the same episodes at every quick evaluation.
pub fn episodes(cfg: &EvalConfig) -> Result<Vec<Episode>, EvalError> {
    (0..TaskType::ALL.len())
        .flat_map(|t| (0..cfg.trials).map(move |k| (t, k)))
        .map(|(t, k)| trial_episode(cfg, t, k))
        .collect()
}

/// [`evaluate`] on `episodes`, made by [`episodes`] for the same `cfg`:
/// the same table, without building them again.
pub fn evaluate_on(
    cfg: &EvalConfig,
    episodes: &[Episode],
    make: &MakePolicy<'_>,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Table, EvalError> {
    evaluate_with(cfg, Some(episodes), make, progress).map(|(t, _)| t)
}

fn evaluate_with(
    cfg: &EvalConfig,
    built: Option<&[Episode]>,
    make: &MakePolicy<'_>,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<(Table, Vec<Trial>), EvalError> {
    for m in &cfg.methods {
        make(m)?;
    }
    // episodes built for another trial count or in another order would
    // score trials on the wrong missions; refuse them
    if let Some(v) = built {
        let expected = TaskType::ALL.len() * cfg.trials;
        if v.len() != expected {
            return Err(EvalError::Episodes {
                expected,
                got: v.len(),
                trials: cfg.trials,
            });
        }
        let order = TaskType::ALL.iter().flat_map(|t| std::iter::repeat_n(*t, cfg.trials));
        if let Some((index, (ep, want))) = v.iter().zip(order).enumerate().find(|(_, (ep, want))| ep.task != *want) {
            return Err(EvalError::EpisodeOrder {
                index,
                expected: want.as_str(),
                got: ep.task.as_str(),
            });
        }
    }
    // one job per episode, which every method then runs: an episode (its
    // mission, plan, legs and TSUM) is built once, not once per method;
    // each trial depends only on its episode and its method, so the
    // results are the same in any order
    let (n_methods, n_tasks) = (cfg.methods.len(), TaskType::ALL.len());
    let jobs: Vec<(usize, usize)> = (0..n_tasks)
        .flat_map(|t| (0..cfg.trials).map(move |k| (t, k)))
        .collect();
    let total = n_methods * jobs.len();
    let results: Mutex<Vec<Option<Result<Trial, EvalError>>>> = Mutex::new((0..total).map(|_| None).collect());
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    std::thread::scope(|s| {
        for _ in 0..cfg.threads.max(1) {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&(t, k)) = jobs.get(i) else { break };
                    let task = TaskType::ALL[t].as_str();
                    let mut ep = Some(match built {
                        Some(v) => v
                            .get(t * cfg.trials + k)
                            .map(std::borrow::Cow::Borrowed)
                            .ok_or(EvalError::NoEpisode { task, trial: k }),
                        None => trial_episode(cfg, t, k).map(std::borrow::Cow::Owned),
                    });
                    for m in 0..n_methods {
                        let r = if let Some(Ok(ep)) = &ep {
                            make(&cfg.methods[m]).map_err(EvalError::from).and_then(|mut p| {
                                run_trial(ep, p.as_mut(), cfg)
                                    .map(|t| Trial {
                                        method: cfg.methods[m].clone(),
                                        trial: k,
                                        ..t
                                    })
                                    .map_err(|why| EvalError::Run { task, trial: k, why })
                            })
                        } else {
                            // the episode's own error for the first method,
                            // the same one (no mission) for the others
                            Err(match ep.take() {
                                Some(Err(e)) => e,
                                _ => EvalError::NoEpisode { task, trial: k },
                            })
                        };
                        if let Ok(mut v) = results.lock() {
                            v[(m * n_tasks + t) * cfg.trials + k] = Some(r);
                        }
                        progress(done.fetch_add(1, Ordering::Relaxed) + 1, total);
                    }
                }
            });
        }
    });
    let mut results = results.into_inner().unwrap_or_default();
    let mut rows = Vec::new();
    let mut trials = Vec::new();
    for (m, method) in cfg.methods.iter().enumerate() {
        for (t, task) in TaskType::ALL.iter().enumerate() {
            let mut sum = Trial::default();
            for k in 0..cfg.trials {
                let i = (m * TaskType::ALL.len() + t) * cfg.trials + k;
                let r = results.get_mut(i).and_then(Option::take).unwrap_or_else(|| {
                    Err(EvalError::Run {
                        task: task.as_str(),
                        trial: k,
                        why: "not run".into(),
                    })
                })?;
                sum.tcr += r.tcr;
                sum.reward += r.reward;
                sum.fixes += r.fixes;
                sum.collisions += r.collisions;
                trials.push(r);
            }
            let n = cfg.trials.max(1) as f64;
            rows.push(Row {
                method: method.clone(),
                task_type: task.as_str().to_string(),
                tcr: sum.tcr / n,
                reward: sum.reward / n,
                gps_fixes: sum.fixes / n,
                collisions: sum.collisions / n,
                trials: cfg.trials,
            });
        }
    }
    Ok((Table { rows }, trials))
}

/// One paired comparison: `method`'s TCR minus the reference method's on
/// the same episodes of one task type.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Paired {
    pub method: String,
    pub task_type: String,
    /// Mean of the per-episode TCR differences (reference − method), a
    /// fraction.
    pub diff: f64,
    /// Half-width of its 95 % confidence interval (normal approximation,
    /// 1.96 · sd / √n of the differences).
    pub half_width: f64,
    /// Episodes paired.
    pub n: usize,
}

impl Paired {
    /// Whether the interval excludes zero.
    pub fn significant(&self) -> bool {
        self.diff.abs() > self.half_width
    }
}

/// The reference method against every other method, per task type, on
/// the episodes both ran (trial `k` of a task type is the same episode
/// for every method, so the differences are paired). A method with no
/// trial of a task type gets no entry for it.
pub fn paired(trials: &[Trial], reference: &str) -> Vec<Paired> {
    let mut methods: Vec<&str> = Vec::new();
    for t in trials {
        if t.method != reference && !methods.contains(&t.method.as_str()) {
            methods.push(&t.method);
        }
    }
    let by_key: std::collections::HashMap<(&str, &str, usize), f64> = trials
        .iter()
        .map(|t| ((t.method.as_str(), t.task_type.as_str(), t.trial), t.tcr))
        .collect();
    let mut out = Vec::new();
    for m in methods {
        for task in TaskType::ALL {
            let d: Vec<f64> = trials
                .iter()
                .filter(|t| t.method == reference && t.task_type == task.as_str())
                .filter_map(|r| by_key.get(&(m, task.as_str(), r.trial)).map(|o| r.tcr - o))
                .collect();
            if d.is_empty() {
                continue;
            }
            let n = d.len() as f64;
            let mean = d.iter().sum::<f64>() / n;
            let var = if d.len() > 1 {
                d.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (n - 1.0)
            } else {
                0.0
            };
            out.push(Paired {
                method: m.to_string(),
                task_type: task.as_str().to_string(),
                diff: mean,
                half_width: 1.96 * (var / n).sqrt(),
                n: d.len(),
            });
        }
    }
    out
}

/// Names in the order they first appear (the tables' column order).
fn first_seen<'a>(names: impl Iterator<Item = &'a str>) -> Vec<&'a str> {
    let mut out: Vec<&str> = Vec::new();
    for n in names {
        if !out.contains(&n) {
            out.push(n);
        }
    }
    out
}

/// A markdown table's header: task types down, `methods` across.
fn md_header(methods: &[&str]) -> String {
    let mut s = String::from("| task type |");
    for m in methods {
        s.push_str(&format!(" {m} |"));
    }
    s.push_str("\n|---|");
    for _ in methods {
        s.push_str("---|");
    }
    s.push('\n');
    s
}

/// [`paired`] as a markdown table: TCR points, reference minus method,
/// ± the 95 % half-width; `*` where the interval excludes zero.
pub fn paired_markdown(pairs: &[Paired], reference: &str) -> String {
    let methods = first_seen(pairs.iter().map(|p| p.method.as_str()));
    if methods.is_empty() {
        return String::new();
    }
    let mut s = format!(
        "TCR points, {reference} minus each method on the same episodes, ± 95 % confidence half-width \
         (paired; * where the interval excludes 0)\n\n"
    );
    s.push_str(&md_header(&methods));
    for t in TaskType::ALL {
        s.push_str(&format!("| {} |", t.as_str()));
        for m in &methods {
            match pairs.iter().find(|p| p.method == *m && p.task_type == t.as_str()) {
                Some(p) => s.push_str(&format!(
                    " {:+.1} ± {:.1}{} |",
                    p.diff * 100.0,
                    p.half_width * 100.0,
                    if p.significant() { " *" } else { "" }
                )),
                None => s.push_str(" – |"),
            }
        }
        s.push('\n');
    }
    s
}

/// Strict success (DESIGN §6: "report strict success too"): the percentage
/// of trials in which every criterion of the episode was met, per method
/// and task type, as a markdown table — TCR gives partial credit, this
/// does not. Methods in their order of first appearance; empty without
/// trials. `table.json` keeps the issue's exact row shape, so this is in
/// `table.md` (and derivable from `trials.jsonl`).
pub fn success_markdown(trials: &[Trial]) -> String {
    per_cell_markdown(trials, "Strict success % (trials with every criterion met)", |of| {
        let met = of.iter().filter(|t| t.tcr >= 1.0 - 1e-9).count();
        format!("{:.1}", 100.0 * met as f64 / of.len() as f64)
    })
}

/// A markdown table of `trials`, task types down and methods across (in
/// their order of first appearance), under `title`; each cell is `cell` of
/// that method's trials of that task type, "–" where there are none.
/// Empty without trials.
fn per_cell_markdown(trials: &[Trial], title: &str, cell: impl Fn(&[&Trial]) -> String) -> String {
    let methods = first_seen(trials.iter().map(|t| t.method.as_str()));
    if methods.is_empty() {
        return String::new();
    }
    let mut s = format!("{title}\n\n");
    s.push_str(&md_header(&methods));
    for task in TaskType::ALL {
        s.push_str(&format!("| {} |", task.as_str()));
        for m in &methods {
            let of: Vec<&Trial> = trials
                .iter()
                .filter(|t| t.method == *m && t.task_type == task.as_str())
                .collect();
            if of.is_empty() {
                s.push_str(" – |");
            } else {
                s.push_str(&format!(" {} |", cell(&of)));
            }
        }
        s.push('\n');
    }
    s
}

/// How well each method kept the task's tolerance ([`TsumKept`]), per
/// method and task type, as a markdown table: in each cell the percentage
/// of decisions with u above U^τ at the true position, then with the
/// estimate's true error above it, over all trials. In `table.md` (and
/// derivable from `trials.jsonl`), like strict success.
pub fn tsum_kept_markdown(trials: &[Trial]) -> String {
    per_cell_markdown(
        trials,
        "Decisions over the TSUM, % (u > U^τ / true error > U^τ, U^τ at the true position; mean over trials)",
        |of| {
            let mean = |share: fn(&Trial) -> f64| 100.0 * of.iter().map(|t| share(t)).sum::<f64>() / of.len() as f64;
            format!("{:.1} / {:.1}", mean(|t| t.u_over_tsum), mean(|t| t.error_over_tsum))
        },
    )
}

/// Collisions per episode by how hard they were, per method and task
/// type, as a markdown table: in each cell the touches (contacts under
/// [`TOUCH_SPEED_M_S`](crate::world::collision::TOUCH_SPEED_M_S): a drift
/// or a glide against the shore or a dock), then the impacts. The table's
/// collisions column counts both. In `table.md` (and derivable from
/// `trials.jsonl`), like strict success.
pub fn collisions_markdown(trials: &[Trial]) -> String {
    per_cell_markdown(
        trials,
        &format!(
            "Collisions per episode: touches / impacts (under / at {} m/s or more into the object)",
            crate::world::collision::TOUCH_SPEED_M_S
        ),
        |of| {
            let n = of.len() as f64;
            let impacts = of.iter().map(|t| t.impacts).sum::<f64>();
            let all = of.iter().map(|t| t.collisions).sum::<f64>();
            format!("{:.2} / {:.2}", (all - impacts) / n, impacts / n)
        },
    )
}

/// The paper's Table I for reference (TCR %, DESIGN §6), by method and
/// task type.
pub const PAPER_TCR: &[(&str, [f64; 7])] = &[
    ("sac", [67.2, 68.9, 71.3, 44.3, 88.6, 70.8, 31.3]),
    ("sac-p", [82.1, 84.3, 83.2, 51.6, 92.4, 82.1, 42.9]),
    ("b-sac", [75.9, 74.2, 79.6, 56.3, 87.6, 78.4, 37.7]),
    ("cvar", [68.8, 66.8, 78.4, 41.6, 84.9, 71.2, 30.9]),
    ("raa", [35.3, 32.7, 51.3, 39.8, 71.3, 51.1, 19.5]),
    ("heu", [71.3, 73.5, 62.4, 49.6, 88.7, 63.9, 42.1]),
    ("g-ppo", [83.8, 81.7, 89.6, 74.9, 93.8, 90.0, 72.8]),
    ("g-sac", [95.7, 91.5, 87.4, 85.6, 97.3, 88.6, 81.7]),
];

impl Table {
    /// The table in the paper's layout: task types down, methods across,
    /// each cell "TCR % / mean reward"; then fixes and collisions.
    pub fn markdown(&self) -> String {
        let methods = first_seen(self.rows.iter().map(|r| r.method.as_str()));
        let cell = |m: &str, t: &str| self.rows.iter().find(|r| r.method == m && r.task_type == t);
        let mut s = String::new();
        let trials = self.rows.first().map(|r| r.trials).unwrap_or(0);
        s.push_str(&format!("TCR % / mean reward ({trials} trials per task type)\n\n"));
        s.push_str(&md_header(&methods));
        for t in TaskType::ALL {
            s.push_str(&format!("| {} |", t.as_str()));
            for m in &methods {
                match cell(m, t.as_str()) {
                    Some(r) => s.push_str(&format!(" {:.1} / {:.1} |", r.tcr * 100.0, r.reward)),
                    None => s.push_str(" – |"),
                }
            }
            s.push('\n');
        }
        s.push_str("\nMean GPS fixes / collisions per episode\n\n");
        s.push_str(&md_header(&methods));
        for t in TaskType::ALL {
            s.push_str(&format!("| {} |", t.as_str()));
            for m in &methods {
                match cell(m, t.as_str()) {
                    Some(r) => s.push_str(&format!(" {:.1} / {:.2} |", r.gps_fixes, r.collisions)),
                    None => s.push_str(" – |"),
                }
            }
            s.push('\n');
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every method runs on one shared build of each episode: the table's
    /// trials are, one by one, what each (method, task, trial) gives on an
    /// episode built for it alone, in the table's order.
    #[test]
    fn a_shared_episode_gives_each_method_the_trial_it_gives_alone() {
        let p = crate::map::locate("lake", None, &crate::map::default_search_path()).unwrap();
        let cfg = EvalConfig {
            methods: vec!["tracker".into(), "raa".into()],
            trials: 2,
            seed: 5,
            maps: EvalMaps::Lake(Arc::new(Map::load(&p).unwrap())),
            threads: 2,
            goal_aim: crate::policy::observation::GOAL_AIM,
            fence_keep_outs: crate::exec::shield::ShieldConfig::default().fence_keep_outs,
        };
        let (table, trials) = evaluate_trials(&cfg, &|m| crate::policy::by_name(m), &|_, _| {}).unwrap();
        assert_eq!(table.rows.len(), 2 * TaskType::ALL.len());
        let mut alone = Vec::new();
        for m in &cfg.methods {
            for t in 0..TaskType::ALL.len() {
                for k in 0..cfg.trials {
                    let ep = trial_episode(&cfg, t, k).unwrap();
                    let mut policy = crate::policy::by_name(m).unwrap();
                    let r = run_trial(&ep, policy.as_mut(), &cfg).unwrap();
                    alone.push(Trial {
                        method: m.clone(),
                        trial: k,
                        ..r
                    });
                }
            }
        }
        assert_eq!(trials, alone);
    }

    /// Episodes built for another trial count, or out of the table's
    /// order, are refused rather than scored as the wrong trials.
    #[test]
    fn episodes_of_another_evaluation_are_refused() {
        let p = crate::map::locate("lake", None, &crate::map::default_search_path()).unwrap();
        let cfg = EvalConfig {
            methods: vec!["tracker".into()],
            trials: 1,
            seed: 5,
            maps: EvalMaps::Lake(Arc::new(Map::load(&p).unwrap())),
            threads: 2,
            goal_aim: crate::policy::observation::GOAL_AIM,
            fence_keep_outs: crate::exec::shield::ShieldConfig::default().fence_keep_outs,
        };
        let make = |m: &str| crate::policy::by_name(m);
        let built = episodes(&cfg).unwrap();
        let table = evaluate_on(&cfg, &built, &make, &|_, _| {}).unwrap();
        assert_eq!(table, evaluate(&cfg, &make, &|_, _| {}).unwrap());
        let two = EvalConfig {
            trials: 2,
            ..cfg.clone()
        };
        match evaluate_on(&two, &built, &make, &|_, _| {}) {
            Err(EvalError::Episodes {
                expected: 14,
                got: 7,
                trials: 2,
            }) => {}
            other => panic!("{other:?}"),
        }
        let mut swapped = built.clone();
        swapped.swap(1, 2);
        let err = evaluate_on(&cfg, &swapped, &make, &|_, _| {}).unwrap_err();
        assert_eq!(
            err.to_string(),
            "episode 1 is of task type avoid, where the evaluation's order puts context"
        );
    }

    /// A decision's log line: the estimate at (`ex`, 5) with r95 `u`, the
    /// truth at (`tx`, 5) when given.
    fn line(ex: f64, tx: Option<f64>, u: f64) -> LogLine {
        let truth = tx.map_or(String::new(), |x| {
            format!(r#""truth":{{"x":{x},"y":5,"heading":0,"speed":1}},"#)
        });
        serde_json::from_str(&format!(
            r#"{{"t":1,"estimate":{{"x":{ex},"y":5,"heading":0,"speed":1,"yaw_rate":0,"r95":{u}}},{truth}"u":{u},"u_tau":0,
            "action":{{"throttle":0,"heading":0,"exact_fix":false}},"mode":"guided","leg":0,"fix":false,"reward":0,"events":[]}}"#
        ))
        .unwrap()
    }

    #[test]
    fn the_collision_table_splits_touches_from_impacts() {
        let trial = |method: &str, task: &str, collisions: f64, impacts: f64| Trial {
            method: method.into(),
            task_type: task.into(),
            collisions,
            impacts,
            ..Trial::default()
        };
        let trials = [
            trial("g-sac", "waypoint", 2.0, 1.0),
            trial("g-sac", "waypoint", 1.0, 0.0),
            trial("sac", "waypoint", 0.0, 0.0),
            trial("sac", "explore", 3.0, 3.0),
        ];
        let md = collisions_markdown(&trials);
        assert!(md.starts_with("Collisions per episode: touches / impacts"), "{md}");
        assert!(md.contains("| waypoint | 1.00 / 0.50 | 0.00 / 0.00 |"), "{md}");
        assert!(md.contains("| explore | – | 0.00 / 3.00 |"), "{md}");
        assert!(collisions_markdown(&[]).is_empty());
    }

    #[test]
    fn tsum_kept_counts_u_and_the_true_error_against_the_tsum_at_the_truth() {
        // U^τ 1 m in the west half of a 10 m square, 4 m in the east half
        let tsum = crate::tsum::TsumGrid::from_fn(10, 10, 1.0, |p| if p.x < 5.0 { 1.0 } else { 4.0 });
        let mut k = TsumKept::default();
        assert_eq!(k.shares(), (0.0, 0.0), "no decisions: nothing over");
        // truth in the west (U^τ 1 m): u 2 m is over, the error 0.5 m is not
        k.add(&line(2.0, Some(2.5), 2.0), &tsum);
        // the estimate in the west but the truth in the east (U^τ 4 m): neither
        k.add(&line(4.0, Some(7.5), 3.0), &tsum);
        // truth in the west, 1.5 m off: the error is over, u 0.8 m is not
        k.add(&line(1.0, Some(2.5), 0.8), &tsum);
        // truth in the east, error 4.5 m and u 5 m: both over
        k.add(&line(3.0, Some(7.5), 5.0), &tsum);
        // a line without the truth (a boat) is not counted
        k.add(&line(2.0, None, 9.0), &tsum);
        assert_eq!(k.shares(), (0.5, 0.5));
    }

    fn trial(method: &str, task: &str, k: usize, tcr: f64) -> Trial {
        Trial {
            method: method.into(),
            task_type: task.into(),
            trial: k,
            tcr,
            ..Trial::default()
        }
    }

    #[test]
    fn paired_differences_by_hand() {
        // waypoint: g-sac 1, 1, 0, 1 against sac 1, 0, 0, 0 → d = 0, 1, 0, 1
        let mut t = Vec::new();
        for (k, (a, b)) in [(1.0, 1.0), (1.0, 0.0), (0.0, 0.0), (1.0, 0.0)].into_iter().enumerate() {
            t.push(trial("g-sac", "waypoint", k, a));
            t.push(trial("sac", "waypoint", k, b));
        }
        // avoid: identical results → no difference, zero width
        t.push(trial("g-sac", "avoid", 0, 0.5));
        t.push(trial("sac", "avoid", 0, 0.5));
        // a trial the other method lacks is not paired
        t.push(trial("g-sac", "explore", 3, 1.0));
        let p = paired(&t, "g-sac");
        assert_eq!(p.len(), 2, "{p:?}");
        let w = &p[0];
        assert_eq!((w.method.as_str(), w.task_type.as_str(), w.n), ("sac", "waypoint", 4));
        assert!((w.diff - 0.5).abs() < 1e-12);
        // sample variance of 0, 1, 0, 1 is 1/3; half-width 1.96 √(1/12)
        assert!((w.half_width - 1.96 * (1.0f64 / 12.0).sqrt()).abs() < 1e-12);
        assert!(!w.significant(), "0.5 ± 0.566 straddles zero");
        let a = &p[1];
        assert_eq!(a.task_type, "avoid");
        assert_eq!((a.diff, a.half_width, a.n), (0.0, 0.0, 1));
        assert!(!a.significant());
        let md = paired_markdown(&p, "g-sac");
        assert!(md.contains("| waypoint | +50.0 ± 56.6 |"), "{md}");
        assert!(md.contains("| avoid | +0.0 ± 0.0 |"), "{md}");
        assert!(md.contains("| explore | – |"), "{md}");
        assert_eq!(paired_markdown(&[], "g-sac"), "");
        assert_eq!(success_markdown(&[]), "");
    }

    #[test]
    fn strict_success_counts_only_trials_with_every_criterion_met() {
        // waypoint: 1, 0.5, 1, 0 → 2 of 4 succeed (TCR would say 62.5)
        let t: Vec<Trial> = [1.0, 0.5, 1.0, 0.0]
            .into_iter()
            .enumerate()
            .map(|(k, x)| trial("g-sac", "waypoint", k, x))
            .chain([trial("sac", "avoid", 0, 0.999)])
            .collect();
        let md = success_markdown(&t);
        assert!(md.contains("| task type | g-sac | sac |"), "{md}");
        assert!(md.contains("| waypoint | 50.0 | – |"), "{md}");
        assert!(md.contains("| avoid | – | 0.0 |"), "{md}");
        assert!(md.contains("| explore | – | – |"), "{md}");
    }

    #[test]
    fn a_clear_difference_is_significant() {
        let mut t = Vec::new();
        for k in 0..50 {
            t.push(trial("g-sac", "perimeter", k, 1.0));
            t.push(trial("raa", "perimeter", k, if k % 5 == 0 { 1.0 } else { 0.0 }));
        }
        let p = paired(&t, "g-sac");
        assert_eq!(p.len(), 1);
        assert!((p[0].diff - 0.8).abs() < 1e-12);
        assert!(p[0].significant());
        assert!(paired_markdown(&p, "g-sac").contains("+80.0 ± 11.2 *"));
    }
}
