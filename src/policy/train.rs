//! Training of the SAC family (`guidec train`): episodes of the seven
//! Table I task types in turn, over the lake and generated lakes (seeds
//! 0..10 000, the training range; `guidec eval --map generated` uses
//! lakes from 1 000 000), each compiled as `guidec compile` does and run
//! through [`crate::exec::Session`] — the executor's own loop, with its
//! estimator, observation builder, shield, monitor and reward — on the one
//! simulator, with random disturbances and start poses.
//!
//! Transitions: collisions end an episode (terminal), as does finishing
//! every leg; running out of the time budget truncates it (bootstrapped).
//! One random generator, seeded, draws everything the trainer decides
//! (warm-up actions, exploration noise, minibatches, reparameterisation),
//! and episodes come from their own seeds, so a run is reproducible and a
//! resumed run continues exactly where the checkpoint stopped.
//!
//! Every `eval_every` steps the greedy actor is scored on a few episodes
//! per task type with the evaluation harness (episode seed 1000, a
//! validation set apart from the seed `guidec eval` uses by default); the
//! best-scoring actor is the one shipped, the last one is kept in the
//! checkpoint, and every scored one in the run's `evals/` folder
//! ([`SNAPSHOT_DIR`]). SAC's greedy TCR swings by ±7 points between checkpoints 5000
//! steps apart (measured on G-SAC), so the default scores every 2500 steps
//! on 10 episodes per task type.

use super::episode::Episode;
use super::eval::{EvalConfig, EvalMaps, episodes, evaluate, evaluate_on, mix};
use super::learned::{FixMask, LearnedPolicy};
use super::nn::FastMlp;
use super::replay::{NStep, Replay};
use super::sac::{Agent, AgentState, Algo, SacConfig, action_of};
use super::{Policy, PolicyError};
use crate::exec::sim::SimTarget;
use crate::exec::{RunOptions, Session, default_time_budget};
use crate::map::Map;
use crate::mission::generate::TaskType;
use crate::world::WorldConfig;
use candle_core::Tensor;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

/// Generated lakes used for training: seeds `0..TRAIN_LAKES`.
pub const TRAIN_LAKES: u64 = 10_000;

/// Everything a training run is given.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainConfig {
    pub algo: Algo,
    /// Environment steps (decisions) in all.
    pub steps: u64,
    pub seed: u64,
    pub sac: SacConfig,
    /// Fraction of episodes on generated lakes rather than the lake.
    pub generated_fraction: f64,
    /// Task types, taken in turn.
    pub tasks: Vec<TaskType>,
    /// Steps between evaluations of the greedy actor (0: never).
    pub eval_every: u64,
    /// Episodes per task type in each evaluation.
    pub eval_trials: usize,
    /// Steps between checkpoints (0: only at the end).
    pub checkpoint_every: u64,
    /// G-PPO's settings (its networks take `sac.hidden`).
    #[serde(default)]
    pub ppo: super::ppo::PpoConfig,
    /// When a goal leg ends, in training and in its periodic evaluations
    /// ([`super::observation::GOAL_AIM`]; a checkpoint without the field
    /// was made before it existed, at 0.5).
    #[serde(default = "aim_before_session_10")]
    pub goal_aim: f64,
    /// The TSUM floor of the η mask in training and its periodic
    /// evaluations ([`FixMask::with_floor`]), and then the shipped actor's
    /// too. None by default: every shipped actor was trained without one
    /// and runs under its method's [`Algo::fix_floor`]. A checkpoint
    /// without the field had none.
    #[serde(default)]
    pub fix_floor: Option<f64>,
    /// Whether the periodic evaluations that choose the kept actor run it
    /// under the floor it will ship with ([`TrainConfig::run_floor`])
    /// instead of the training's own (`fix_floor`, none by default). False
    /// by default and in every shipped model. Tried in session 16 for
    /// G-SAC (seeds 0, 1, 2, the protocol otherwise): the same rollouts,
    /// but it kept the actors of steps 20096, 30169 and 50000 instead of
    /// 10216, 5587 and 50000, and they scored 93.0, 81.8 and 89.3 % on the
    /// validation episodes under the floor, against 96.3, 86.0 and 89.3
    /// for the actors chosen without it. A checkpoint without the field
    /// chose under the training's floor, as one with it set false does.
    #[serde(default)]
    pub select_under_run_floor: bool,
}

/// The goal aim of every run before the field existed.
fn aim_before_session_10() -> f64 {
    0.5
}

impl TrainConfig {
    pub fn new(algo: Algo, steps: u64, seed: u64) -> TrainConfig {
        TrainConfig {
            algo,
            steps,
            seed,
            sac: SacConfig::default(),
            generated_fraction: 0.5,
            tasks: TaskType::ALL.to_vec(),
            eval_every: 2_500,
            eval_trials: 10,
            checkpoint_every: 5_000,
            ppo: super::ppo::PpoConfig::default(),
            goal_aim: super::observation::GOAL_AIM,
            fix_floor: None,
            select_under_run_floor: false,
        }
    }

    /// The floor the trained actor runs under: the training's, or else the
    /// method's run-time floor ([`Algo::fix_floor`]).
    pub fn run_floor(&self) -> Option<f64> {
        self.fix_floor.or(self.algo.fix_floor())
    }

    /// The floor of the periodic evaluations that choose the kept actor.
    pub fn select_floor(&self) -> Option<f64> {
        if self.select_under_run_floor {
            self.run_floor()
        } else {
            self.fix_floor
        }
    }
}

/// One point of the training curve.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CurvePoint {
    pub step: u64,
    pub episodes: u64,
    /// Mean return of the last 20 training episodes.
    pub train_return: f64,
    /// Mean TCR and return of the actor as it ships (greedy, G-PPO's η
    /// sampled), when evaluated here.
    pub eval_tcr: Option<f64>,
    pub eval_return: Option<f64>,
    /// Mean GPS fixes per episode of the same evaluation (absent from
    /// curves recorded before session 12).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eval_fixes: Option<f64>,
    pub alpha_c: f64,
    pub alpha_d: f64,
    pub critic_loss: f64,
}

/// What a run did.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainReport {
    pub steps: u64,
    pub episodes: u64,
    pub updates: u64,
    /// Wall time of this invocation and of every invocation (resumes).
    pub wall_s: f64,
    pub total_wall_s: f64,
    pub env_steps_per_s: f64,
    pub curve: Vec<CurvePoint>,
    /// Step and TCR of the actor that was kept.
    pub best_step: u64,
    pub best_tcr: f64,
    /// The `--steps` of every invocation that made the model (a resume
    /// adds one), so the card can list the exact commands.
    pub segments: Vec<u64>,
}

/// Why training failed.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error("{0}")]
    Candle(#[from] candle_core::Error),
    #[error("{path}: {why}")]
    Io { path: PathBuf, why: String },
    #[error("cannot resume: {0}")]
    Resume(String),
    #[error(transparent)]
    Policy(#[from] PolicyError),
    #[error("{0}")]
    Episode(String),
}

/// Training episode `k` ready to run: the episode, its simulator, its time
/// budget and the run options. The trainer truncates at the budget itself
/// (the session's own limit is off), so the last observation still exists
/// to bootstrap from.
fn start_episode(
    cfg: &TrainConfig,
    lake: &Arc<Map>,
    k: u64,
) -> Result<(Episode, SimTarget, f64, RunOptions), TrainError> {
    let ep = training_episode(cfg, lake, k)?;
    let target = SimTarget::new(&ep.map, ep.start, ep.world_seed, WorldConfig::default(), false)
        .map_err(|e| TrainError::Episode(e.to_string()))?;
    let budget = default_time_budget(&ep.plan, ep.start.position);
    let opts = RunOptions {
        seed: ep.world_seed,
        start: Some(ep.start),
        max_time_s: Some(f64::INFINITY),
        goal_aim: cfg.goal_aim,
        ..RunOptions::default()
    };
    Ok((ep, target, budget, opts))
}

/// The JSON half of the checkpoint in `dir`.
fn read_state<T: serde::de::DeserializeOwned>(dir: &Path) -> Result<T, TrainError> {
    let text = std::fs::read_to_string(dir.join("state.json")).map_err(|e| io(dir, e))?;
    serde_json::from_str(&text).map_err(|e| TrainError::Resume(format!("state.json: {e}")))
}

/// The tensor half of the checkpoint in `dir`.
fn read_tensors(dir: &Path) -> Result<HashMap<String, Tensor>, TrainError> {
    candle_core::safetensors::load(dir.join("state.safetensors"), &candle_core::Device::Cpu)
        .map_err(|e| TrainError::Resume(format!("state.safetensors: {e}")))
}

/// Refuses a checkpoint made by another algorithm, seed or settings
/// (`same_settings`: the method's own config compared by the caller).
fn same_run(dir: &Path, made: &TrainConfig, cfg: &TrainConfig, same_settings: bool) -> Result<(), TrainError> {
    if made.algo != cfg.algo || made.seed != cfg.seed || !same_settings {
        return Err(TrainError::Resume(format!(
            "the checkpoint in {} was made by {} seed {} with other settings",
            dir.display(),
            made.algo.as_str(),
            made.seed
        )));
    }
    Ok(())
}

/// JSON has no −∞: "no evaluation yet" is stored as −1.
fn best_to_json(tcr: f64) -> f64 {
    if tcr.is_finite() { tcr } else { -1.0 }
}

fn best_from_json(tcr: f64) -> f64 {
    if tcr < 0.0 { f64::NEG_INFINITY } else { tcr }
}

/// Mean return of the last 20 training episodes.
fn recent_return(returns: &[f64]) -> f64 {
    let recent = &returns[returns.len().saturating_sub(20)..];
    recent.iter().sum::<f64>() / recent.len().max(1) as f64
}

/// The best actor so far, by the periodic quick evaluation, the folder
/// every scored actor is written to ([`SNAPSHOT_DIR`] of the run), and the
/// episodes the evaluations score on (built at the first, kept for the
/// run: [`quick_episodes`]).
struct Best {
    step: u64,
    tcr: f64,
    actor: Option<super::nn::Mlp>,
    snapshots: PathBuf,
    episodes: Option<Vec<Episode>>,
}

/// One point of the training curve: the mean return of the last 20
/// training episodes and, when evaluations are on, the quick-evaluation
/// TCR and return of the actor as it ships; an actor better than `best`
/// replaces it. `stats` are (α_c, α_d, critic or value loss).
fn curve_point(
    cfg: &TrainConfig,
    lake: &Arc<Map>,
    actor: &super::nn::Mlp,
    (step, episodes): (u64, u64),
    returns: &[f64],
    (alpha_c, alpha_d, loss): (f64, f64, f64),
    best: &mut Best,
) -> Result<CurvePoint, TrainError> {
    let train_return = recent_return(returns);
    let (eval_tcr, eval_return, eval_fixes) = if cfg.eval_every > 0 && cfg.eval_trials > 0 {
        if best.episodes.is_none() {
            best.episodes = Some(quick_episodes(lake, cfg.eval_trials)?);
        }
        let q = quick_eval(
            cfg.algo,
            &actor.to_fast()?,
            lake,
            cfg.eval_trials,
            2,
            cfg.goal_aim,
            cfg.select_floor(),
            best.episodes.as_deref(),
        )?;
        if q.tcr > best.tcr {
            best.tcr = q.tcr;
            best.step = step;
            best.actor = Some(actor.deep_clone()?);
        }
        // every scored actor is kept beside the run, so the choice of the
        // kept actor can be revisited (e.g. re-scored on more episodes)
        // without training again; the card's curve has their quick-eval
        // figures by step
        std::fs::create_dir_all(&best.snapshots).map_err(|e| io(&best.snapshots, e))?;
        save_actor(actor, &best.snapshots.join(format!("step-{step:06}.safetensors")))?;
        (Some(q.tcr), Some(q.reward), Some(q.fixes))
    } else {
        (None, None, None)
    };
    Ok(CurvePoint {
        step,
        episodes,
        train_return,
        eval_tcr,
        eval_return,
        eval_fixes,
        alpha_c,
        alpha_d,
        critic_loss: loss,
    })
}

/// The first multiple of `every` after `step` (never, for 0).
fn next_multiple(step: u64, every: u64) -> u64 {
    step.checked_div(every)
        .map_or(u64::MAX, |q| (q + 1).saturating_mul(every))
}

/// The JSON half of a checkpoint.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct CheckpointState {
    config: TrainConfig,
    step: u64,
    episodes: u64,
    rng_word_pos: u128,
    agent: AgentState,
    ring: [usize; 3],
    curve: Vec<CurvePoint>,
    returns: Vec<f64>,
    best_step: u64,
    best_tcr: f64,
    total_wall_s: f64,
    #[serde(default)]
    segments: Vec<u64>,
}

/// Progress callback: (step, total steps, a short status line).
pub type Progress<'a> = dyn FnMut(u64, u64, &str) + 'a;

fn io(path: &Path, e: impl std::fmt::Display) -> TrainError {
    TrainError::Io {
        path: path.to_path_buf(),
        why: e.to_string(),
    }
}

/// The episode for training episode number `k`.
pub fn training_episode(cfg: &TrainConfig, lake: &Arc<Map>, k: u64) -> Result<Episode, TrainError> {
    let tasks = if cfg.tasks.is_empty() {
        TaskType::ALL.to_vec()
    } else {
        cfg.tasks.clone()
    };
    let task = tasks[(k % tasks.len() as u64) as usize];
    for attempt in 0..20u64 {
        let s = mix(mix(cfg.seed ^ 0x0074_7261_696e, k + 1), attempt);
        let generated = (s >> 11) as f64 / (1u64 << 53) as f64 <= cfg.generated_fraction;
        let map = if generated && cfg.generated_fraction > 0.0 {
            Arc::new(crate::map::generate::lake(s % TRAIN_LAKES))
        } else {
            lake.clone()
        };
        if let Some(e) = super::episode::episode(&map, task, s) {
            return Ok(e);
        }
    }
    Err(TrainError::Episode(format!(
        "no {} mission could be generated for training episode {k}",
        task.as_str()
    )))
}

/// A quick evaluation's means over the task types.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QuickEval {
    pub tcr: f64,
    pub reward: f64,
    /// GPS fixes per episode.
    pub fixes: f64,
}

/// The quick evaluation's episodes: `trials` per task type of the lake,
/// episode seed 1000.
pub fn quick_episodes(lake: &Arc<Map>, trials: usize) -> Result<Vec<Episode>, TrainError> {
    // the episodes depend on neither the method nor the goal aim
    let cfg = quick_config(Algo::GSac, lake, trials, 1, super::observation::GOAL_AIM);
    episodes(&cfg).map_err(|e| TrainError::Episode(e.to_string()))
}

fn quick_config(algo: Algo, lake: &Arc<Map>, trials: usize, threads: usize, goal_aim: f64) -> EvalConfig {
    EvalConfig {
        methods: vec![algo.as_str().to_string()],
        trials,
        seed: 1000,
        maps: EvalMaps::Lake(lake.clone()),
        threads,
        goal_aim,
        fence_keep_outs: crate::exec::shield::ShieldConfig::default().fence_keep_outs,
    }
}

/// The actor's mean TCR, return and fixes on `trials` episodes per task
/// type of the lake (episode seed 1000), acting as it will ship (greedy
/// a_c, η by the algorithm's [`Algo::eta_mode`]).
///
/// `episodes`, when given, are [`quick_episodes`] for the same lake and
/// `trials`, built once for a whole training run (each quick evaluation
/// used to compile the same missions again: most of its time).
#[allow(clippy::too_many_arguments)]
pub fn quick_eval(
    algo: Algo,
    net: &FastMlp,
    lake: &Arc<Map>,
    trials: usize,
    threads: usize,
    goal_aim: f64,
    fix_floor: Option<f64>,
    episodes: Option<&[Episode]>,
) -> Result<QuickEval, TrainError> {
    let cfg = quick_config(algo, lake, trials, threads, goal_aim);
    let make = |_: &str| -> Result<Box<dyn Policy>, PolicyError> {
        Ok(Box::new(
            LearnedPolicy::from_fast(algo.as_str(), algo.variant(), net.clone())
                .with_eta(algo.eta_mode())
                .with_fix_floor(fix_floor),
        ))
    };
    let table = match episodes {
        Some(eps) => evaluate_on(&cfg, eps, &make, &|_, _| {}),
        None => evaluate(&cfg, &make, &|_, _| {}),
    }
    .map_err(|e| TrainError::Episode(e.to_string()))?;
    let n = table.rows.len().max(1) as f64;
    let mean = |f: fn(&super::eval::Row) -> f64| table.rows.iter().map(f).sum::<f64>() / n;
    Ok(QuickEval {
        tcr: mean(|r| r.tcr),
        reward: mean(|r| r.reward),
        fixes: mean(|r| r.gps_fixes),
    })
}

/// Trains `cfg.algo` into `out` (`actor.safetensors`, `card.json`,
/// `curve.png`, `curve.json`, and `checkpoint/`). With `resume`, an
/// existing checkpoint in `out` is continued (its config must match).
pub fn train(
    cfg: &TrainConfig,
    lake: &Arc<Map>,
    out: &Path,
    resume: bool,
    progress: &mut Progress,
) -> Result<TrainReport, TrainError> {
    if cfg.algo == Algo::GPpo {
        return train_ppo(cfg, lake, out, resume, progress);
    }
    let wall = Instant::now();
    std::fs::create_dir_all(out).map_err(|e| io(out, e))?;
    let variant = cfg.algo.variant();
    let obs_len = variant.len();
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut agent = Agent::with_critics(cfg.sac.clone(), cfg.algo.critics(&cfg.sac), obs_len, &mut rng)?;
    let mut replay = Replay::new(obs_len, cfg.sac.buffer);
    let (mut step, mut episodes) = (0u64, 0u64);
    let mut curve: Vec<CurvePoint> = Vec::new();
    let mut returns: Vec<f64> = Vec::new();
    let mut best = Best {
        step: 0,
        tcr: f64::NEG_INFINITY,
        actor: None,
        snapshots: out.join(SNAPSHOT_DIR),
        episodes: None,
    };
    let mut previous_wall = 0.0;
    let mut segments: Vec<u64> = Vec::new();
    let ck_dir = out.join("checkpoint");
    if resume && ck_dir.join("state.json").exists() {
        let st: CheckpointState = read_state(&ck_dir)?;
        same_run(&ck_dir, &st.config, cfg, st.config.sac == cfg.sac)?;
        let tensors = read_tensors(&ck_dir)?;
        agent.load_named(&tensors, &st.agent)?;
        replay = Replay::from_named(obs_len, &tensors, st.ring)?;
        best.actor = super::nn::Mlp::from_named("best", &tensors).ok();
        rng.set_word_pos(st.rng_word_pos);
        step = st.step;
        episodes = st.episodes;
        curve = st.curve;
        returns = st.returns;
        best.step = st.best_step;
        best.tcr = best_from_json(st.best_tcr);
        previous_wall = st.total_wall_s;
        segments = st.segments;
    }
    let mut last_losses = super::sac::Losses::default();
    if segments.last() != Some(&cfg.steps) {
        segments.push(cfg.steps);
    }
    let mut next_eval = next_multiple(step, cfg.eval_every);
    let mut next_ck = next_multiple(step, cfg.checkpoint_every);
    while step < cfg.steps {
        let (ep, mut target, budget, opts) = start_episode(cfg, lake, episodes)?;
        let mut session =
            Session::start(&ep.plan, &ep.map, &mut target, &opts).map_err(|e| TrainError::Episode(e.to_string()))?;
        let mut mask = FixMask::new(&ep.plan).with_floor(cfg.fix_floor);
        let mut ret = 0.0;
        let mut cur = session.observe().cloned();
        // n-step transitions of this episode (one-step with n = 1)
        let mut nstep = NStep::new(cfg.sac.n_step, cfg.sac.gamma);
        while let Some(obs) = cur {
            let f = obs.features(variant);
            let (a, want) = if step < cfg.sac.warmup_steps {
                (
                    [rng.random_range(-1.0..1.0f32), rng.random_range(-1.0..1.0f32)],
                    rng.random::<f64>() < 0.1,
                )
            } else {
                agent.explore(&f, &mut rng)?
            };
            let exact = mask.apply(want, &obs);
            let action = action_of(a, exact, obs.estimate.pose.heading, obs.theta_goal);
            let Some(info) = session.step(action) else {
                // the session ended before this step: what waits bootstraps
                // from the observation it was taken in
                for t in nstep.flush(&f, false) {
                    replay.push_transition(&t);
                }
                break;
            };
            let mut r = info.reward;
            if cfg.algo == Algo::SacP {
                r -= cfg.sac.penalty_zeta * obs.u;
            }
            ret += info.reward;
            let collided = info.facts.collisions > 0;
            let next = session.observe().cloned();
            let terminal = collided || (next.is_none() && session.completed());
            let truncated = !terminal && (next.is_none() || session.time() >= budget);
            let next_f = next.as_ref().map(|o| o.features(variant)).unwrap_or_else(|| f.clone());
            // B-SAC's bootstrap mask: each head sees a transition with
            // probability p (drawn only for B-SAC, so the other methods'
            // random streams do not depend on it)
            let mask = if cfg.algo == Algo::BSac {
                (0..8).fold(0u8, |m, j| {
                    m | (((rng.random::<f64>() < cfg.sac.bootstrap_p) as u8) << j)
                })
            } else {
                0xFF
            };
            step += 1;
            let end = terminal || truncated || step >= cfg.steps;
            // the replay holds the η the vehicle carried out, not the one
            // the policy chose: the shield's and the executor's fixes are
            // priced by the reward like the policy's own, and a withheld
            // one is not (docs/rules/s47-learn-the-fix-taken.md); λ and α
            // stay the policy's
            let taken = info.line.action.exact_fix;
            for t in nstep.push(
                &f,
                a,
                taken,
                (r * cfg.sac.reward_scale) as f32,
                mask,
                &next_f,
                terminal,
                end,
            ) {
                replay.push_transition(&t);
            }
            if step > cfg.sac.warmup_steps && replay.len() >= cfg.sac.batch {
                for _ in 0..cfg.sac.updates_per_step.max(1) {
                    if let Some(b) = replay.sample(cfg.sac.batch, &mut rng) {
                        last_losses = agent.update(&b, &mut rng)?;
                    }
                }
            }
            if step % 200 == 0 {
                let mean = recent_return(&returns);
                progress(
                    step,
                    cfg.steps,
                    &format!(
                        "ep {episodes} · return {mean:.0} · α {:.3}/{:.3} · best TCR {:.0} %",
                        last_losses.alpha_c,
                        last_losses.alpha_d,
                        best.tcr.max(0.0) * 100.0
                    ),
                );
            }
            if terminal || truncated || step >= cfg.steps {
                break;
            }
            cur = next;
        }
        episodes += 1;
        returns.push(ret);
        if step >= next_eval || step >= cfg.steps {
            next_eval = next_eval.saturating_add(cfg.eval_every.max(1));
            let stats = (agent.alpha_c(), agent.alpha_d(), last_losses.critic);
            curve.push(curve_point(
                cfg,
                lake,
                &agent.actor,
                (step, episodes),
                &returns,
                stats,
                &mut best,
            )?);
        }
        if step >= next_ck || step >= cfg.steps {
            next_ck = next_ck.saturating_add(cfg.checkpoint_every.max(1));
            let st = CheckpointState {
                config: cfg.clone(),
                step,
                episodes,
                rng_word_pos: rng.get_word_pos(),
                agent: agent.state(),
                ring: [0; 3],
                curve: curve.clone(),
                returns: returns.clone(),
                best_step: best.step,
                best_tcr: best_to_json(best.tcr),
                total_wall_s: previous_wall + wall.elapsed().as_secs_f64(),
                segments: segments.clone(),
            };
            save_checkpoint(&ck_dir, &agent, &replay, best.actor.as_ref(), st)?;
        }
    }
    // without evaluations the last actor is the one kept
    if cfg.eval_every == 0 || cfg.eval_trials == 0 || best.tcr == f64::NEG_INFINITY {
        best.actor = Some(agent.actor.deep_clone()?);
        best.step = step;
    }
    let elapsed = wall.elapsed().as_secs_f64();
    let report = TrainReport {
        steps: step,
        episodes,
        updates: agent.updates,
        wall_s: elapsed,
        total_wall_s: previous_wall + elapsed,
        // over every invocation, so a resume that only rewrites the model
        // keeps the run's figure
        env_steps_per_s: step as f64 / (previous_wall + elapsed).max(1e-9),
        curve,
        best_step: best.step,
        best_tcr: best.tcr.max(0.0),
        segments,
    };
    write_model(cfg, out, best.actor.as_ref().unwrap_or(&agent.actor), &ck_dir, &report)?;
    Ok(report)
}

/// The JSON half of a G-PPO checkpoint.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct PpoCheckpoint {
    config: TrainConfig,
    step: u64,
    episodes: u64,
    rng_word_pos: u128,
    adam_step: u64,
    curve: Vec<CurvePoint>,
    returns: Vec<f64>,
    best_step: u64,
    best_tcr: f64,
    total_wall_s: f64,
    updates: u64,
    #[serde(default)]
    segments: Vec<u64>,
}

/// G-PPO's trainer: rollouts of whole episodes (at least `ppo.rollout`
/// steps) through `exec::Session`, then `ppo.epochs` passes of clipped
/// updates; the same episode stream, masks, evaluation, curve, card and
/// checkpoint/resume as the off-policy trainer — but it ships its *final*
/// actor, not the best evaluated one. With η sampled (as G-PPO acts), the
/// first evaluations are of a head that still fixes about half the time:
/// they score the highest TCR of the run (0.95–0.97 at 2 500–7 500 steps,
/// at half the return of the end), so keeping the best would ship that.
fn train_ppo(
    cfg: &TrainConfig,
    lake: &Arc<Map>,
    out: &Path,
    resume: bool,
    progress: &mut Progress,
) -> Result<TrainReport, TrainError> {
    use super::ppo::{Ppo, Step};
    let wall = Instant::now();
    std::fs::create_dir_all(out).map_err(|e| io(out, e))?;
    let variant = cfg.algo.variant();
    let obs_len = variant.len();
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut ppo = Ppo::new(cfg.ppo.clone(), obs_len, &cfg.sac.hidden, &mut rng)?;
    let (mut step, mut episodes, mut updates) = (0u64, 0u64, 0u64);
    let mut curve: Vec<CurvePoint> = Vec::new();
    let mut returns: Vec<f64> = Vec::new();
    let mut best = Best {
        step: 0,
        tcr: f64::NEG_INFINITY,
        actor: None,
        snapshots: out.join(SNAPSHOT_DIR),
        episodes: None,
    };
    let mut previous_wall = 0.0;
    let mut segments: Vec<u64> = Vec::new();
    let ck_dir = out.join("checkpoint");
    if resume && ck_dir.join("state.json").exists() {
        let st: PpoCheckpoint = read_state(&ck_dir)?;
        same_run(&ck_dir, &st.config, cfg, st.config.ppo == cfg.ppo)?;
        let t = read_tensors(&ck_dir)?;
        ppo.actor.copy_from(&super::nn::Mlp::from_named("actor", &t)?)?;
        ppo.critic.copy_from(&super::nn::Mlp::from_named("value", &t)?)?;
        ppo.opt_actor.load_named("adam_actor", &t, st.adam_step)?;
        ppo.opt_critic.load_named("adam_value", &t, st.adam_step)?;
        rng.set_word_pos(st.rng_word_pos);
        (step, episodes, updates) = (st.step, st.episodes, st.updates);
        curve = st.curve;
        returns = st.returns;
        (best.step, best.tcr) = (st.best_step, best_from_json(st.best_tcr));
        previous_wall = st.total_wall_s;
        segments = st.segments;
    }
    if segments.last() != Some(&cfg.steps) {
        segments.push(cfg.steps);
    }
    let mut next_eval = next_multiple(step, cfg.eval_every);
    let mut next_ck = next_multiple(step, cfg.checkpoint_every);
    let mut last = super::ppo::PpoLosses::default();
    while step < cfg.steps {
        let mut rollout: Vec<Step> = Vec::new();
        while rollout.len() < cfg.ppo.rollout.max(1) && step < cfg.steps {
            let (ep, mut target, budget, opts) = start_episode(cfg, lake, episodes)?;
            let mut session = Session::start(&ep.plan, &ep.map, &mut target, &opts)
                .map_err(|e| TrainError::Episode(e.to_string()))?;
            let mut mask = FixMask::new(&ep.plan).with_floor(cfg.fix_floor);
            let mut ret = 0.0;
            let mut cur = session.observe().cloned();
            while let Some(obs) = cur {
                let f = obs.features(variant);
                let (z, a, want, logp_want) = ppo.act(&f, &mut rng)?;
                let exact = mask.apply(want, &obs);
                // a masked η is what was done: log-probability of the η taken
                let logp = if exact == want {
                    logp_want
                } else {
                    let x = Tensor::from_slice(&f, (1, obs_len), &candle_core::Device::Cpu)?;
                    let o = ppo.actor.forward_detached(&x)?.flatten_all()?.to_vec1::<f32>()?;
                    let top = o[4].max(o[5]);
                    let lse = top + ((o[4] - top).exp() + (o[5] - top).exp()).ln();
                    logp_want - (o[4 + want as usize] - lse) + (o[4 + exact as usize] - lse)
                };
                let action = action_of(a, exact, obs.estimate.pose.heading, obs.theta_goal);
                let Some(info) = session.step(action) else { break };
                ret += info.reward;
                let collided = info.facts.collisions > 0;
                let next = session.observe().cloned();
                let terminal = collided || (next.is_none() && session.completed());
                let truncated = !terminal && (next.is_none() || session.time() >= budget);
                step += 1;
                let end = terminal || truncated || step >= cfg.steps;
                rollout.push(Step {
                    next_obs: next.as_ref().map(|o| o.features(variant)).unwrap_or_else(|| f.clone()),
                    obs: f,
                    z,
                    exact,
                    logp,
                    reward: (info.reward * cfg.ppo.reward_scale) as f32,
                    terminal,
                    end,
                });
                if step % 200 == 0 {
                    let mean = recent_return(&returns);
                    progress(
                        step,
                        cfg.steps,
                        &format!(
                            "ep {episodes} · return {mean:.0} · clip {:.2} · best TCR {:.0} %",
                            last.clip_fraction,
                            best.tcr.max(0.0) * 100.0
                        ),
                    );
                }
                if end {
                    break;
                }
                cur = next;
            }
            episodes += 1;
            returns.push(ret);
        }
        last = ppo.update(&rollout, obs_len, &mut rng)?;
        updates += 1;
        if step >= next_eval || step >= cfg.steps {
            next_eval = next_eval.saturating_add(cfg.eval_every.max(1));
            let stats = (0.0, 0.0, last.value);
            curve.push(curve_point(
                cfg,
                lake,
                &ppo.actor,
                (step, episodes),
                &returns,
                stats,
                &mut best,
            )?);
        }
        if step >= next_ck || step >= cfg.steps {
            next_ck = next_ck.saturating_add(cfg.checkpoint_every.max(1));
            let mut named = ppo.actor.named("actor");
            named.extend(ppo.critic.named("value"));
            named.extend(ppo.opt_actor.named("adam_actor"));
            named.extend(ppo.opt_critic.named("adam_value"));
            let st = PpoCheckpoint {
                config: cfg.clone(),
                step,
                episodes,
                rng_word_pos: rng.get_word_pos(),
                adam_step: ppo.opt_actor.step,
                curve: curve.clone(),
                returns: returns.clone(),
                best_step: best.step,
                best_tcr: best_to_json(best.tcr),
                total_wall_s: previous_wall + wall.elapsed().as_secs_f64(),
                segments: segments.clone(),
                updates,
            };
            write_checkpoint(&ck_dir, named, &st)?;
        }
    }
    // the final actor (see above); its TCR is the last evaluation's
    best.actor = Some(ppo.actor.deep_clone()?);
    best.step = step;
    best.tcr = curve
        .last()
        .filter(|c| c.step == step)
        .and_then(|c| c.eval_tcr)
        .unwrap_or(f64::NEG_INFINITY);
    let elapsed = wall.elapsed().as_secs_f64();
    let report = TrainReport {
        steps: step,
        episodes,
        updates,
        wall_s: elapsed,
        total_wall_s: previous_wall + elapsed,
        env_steps_per_s: step as f64 / (previous_wall + elapsed).max(1e-9),
        curve,
        best_step: best.step,
        best_tcr: best.tcr.max(0.0),
        segments,
    };
    write_model(cfg, out, best.actor.as_ref().unwrap_or(&ppo.actor), &ck_dir, &report)?;
    Ok(report)
}

/// Writes `state.safetensors` and `state.json` through temporary files.
fn write_checkpoint(dir: &Path, named: Vec<(String, Tensor)>, st: &impl Serialize) -> Result<(), TrainError> {
    std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
    let map: HashMap<String, Tensor> = named.into_iter().collect();
    let tmp_t = dir.join("state.safetensors.tmp");
    candle_core::safetensors::save(&map, &tmp_t).map_err(|e| io(&tmp_t, e))?;
    let tmp_j = dir.join("state.json.tmp");
    let json = serde_json::to_string(st).map_err(|e| io(&tmp_j, e))?;
    std::fs::write(&tmp_j, json).map_err(|e| io(&tmp_j, e))?;
    std::fs::rename(&tmp_t, dir.join("state.safetensors")).map_err(|e| io(dir, e))?;
    std::fs::rename(&tmp_j, dir.join("state.json")).map_err(|e| io(dir, e))?;
    Ok(())
}

fn save_checkpoint(
    dir: &Path,
    agent: &Agent,
    replay: &Replay,
    best: Option<&super::nn::Mlp>,
    mut st: CheckpointState,
) -> Result<(), TrainError> {
    let mut named = agent.named();
    let (rn, ring) = replay.named()?;
    named.extend(rn);
    if let Some(b) = best {
        named.extend(b.named("best"));
    }
    st.ring = ring;
    // temporary names, then renames: a checkpoint is never half new
    write_checkpoint(dir, named, &st)
}

/// The feature names of each observation layout, for the card.
pub fn feature_names(variant: super::ObsVariant) -> Vec<String> {
    let mut v: Vec<String> = [
        "x/extent_x",
        "y/extent_y",
        "cos psi",
        "sin psi",
        "v/2",
        "omega/0.5",
        "min(d_goal/20, 5)",
        "cos theta_goal",
        "sin theta_goal",
        "leg fraction",
        "goal leg (0/1)",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    match variant {
        super::ObsVariant::Guided => {
            v.push("u/15".into());
            v.push("U_tau/15".into());
            v.push("min(u/max(U_tau, 0.1), 4)".into());
            for r in 0..super::observation::CROP_N {
                for c in 0..super::observation::CROP_N {
                    v.push(format!("crop[{r},{c}]/15"));
                }
            }
        }
        super::ObsVariant::WithUncertainty => v.push("u/15".into()),
        super::ObsVariant::StateOnly => {}
    }
    v
}

/// The folder of a run (beside `actor.safetensors`) that holds every actor
/// a periodic evaluation scored, as `step-NNNNNN.safetensors` (the step of
/// the card's curve point; about 80 KB each, 20 a run at the defaults).
pub const SNAPSHOT_DIR: &str = "evals";

/// Writes an actor's weights (the names a model folder's loader reads).
fn save_actor(actor: &super::nn::Mlp, path: &Path) -> Result<(), TrainError> {
    let map: HashMap<String, Tensor> = actor.named("actor").into_iter().collect();
    candle_core::safetensors::save(&map, path).map_err(|e| io(path, e))
}

fn write_model(
    cfg: &TrainConfig,
    out: &Path,
    actor: &super::nn::Mlp,
    ck_dir: &Path,
    report: &TrainReport,
) -> Result<(), TrainError> {
    save_actor(actor, &out.join("actor.safetensors"))?;
    let variant = cfg.algo.variant();
    let run_floor = cfg.run_floor();
    let card = serde_json::json!({
        "name": cfg.algo.as_str(),
        "algorithm": cfg.algo.as_str(),
        "what": format!(
            "{} actor for guidec: maps the observation to (throttle, heading correction, exact-fix logits)",
            cfg.algo.as_str()
        ),
        "observation": {
            "variant": variant,
            "length": variant.len(),
            "features": feature_names(variant),
            "normalisation": "see src/policy/observation.rs: positions by the map extent, speed by 2 m/s, yaw rate by 0.5 rad/s, distances by 20 m (cap 5), u and U_tau and the 5x5 TSUM crop (4 m spacing, row 0 north) by 15 m (cap 2), the margin u/U_tau capped at 4",
            // when a goal leg ended in training (d_goal moves on to the next leg)
            "goal_aim": cfg.goal_aim,
        },
        "action": format!(
            "outputs [mu_throttle, mu_heading, log_std x2, logit_noisy, logit_exact]; throttle = 85 (tanh mu0 + 1)/2 N m; heading = psi_hat + theta_goal + (pi/2) tanh mu1; {} (masked by the mission's GPS budget and no-GPS zones{})",
            match cfg.algo.eta_mode() {
                super::learned::EtaMode::Greedy => "exact fix when logit_exact > logit_noisy",
                super::learned::EtaMode::Sampled =>
                    "exact fix drawn with probability softmax(logits)[exact] from a generator seeded by the run's seed",
            },
            match run_floor {
                Some(f) => format!(
                    ", and refused while u < {f} x the smallest U_tau at the estimate and one 4 m crop step toward the steering goal"
                ),
                None => String::new(),
            } + &match cfg.algo.fix_min_u() {
                Some(m) => format!(" or while u < {m} m"),
                None => String::new(),
            }
        ),
        "eta": cfg.algo.eta_mode(),
        "fix_floor": run_floor,
        // a run-time mask only: the periodic evaluations that chose the
        // kept actor ran without it
        "fix_min_u": cfg.algo.fix_min_u(),
        "network": {"hidden": cfg.sac.hidden, "activation": "relu", "outputs": super::sac::ACTOR_OUT},
        "training": {
            "commands": report
                .segments
                .iter()
                .enumerate()
                .map(|(i, steps)| format!(
                    "guidec train --algo {a} --steps {steps} --seed {} --hidden {}{} --out models/{a}",
                    cfg.seed,
                    cfg.sac.hidden.iter().map(|h| h.to_string()).collect::<Vec<_>>().join(","),
                    if i > 0 { " --resume" } else { "" },
                    a = cfg.algo.as_str(),
                ))
                .collect::<Vec<_>>(),
            "config": cfg,
            "reward": crate::policy::reward::RewardConfig::default(),
            "steps": report.steps,
            "episodes": report.episodes,
            "updates": report.updates,
            "seed": cfg.seed,
            "wall_time_s": report.total_wall_s,
            "env_steps_per_s": report.env_steps_per_s,
            "kept_actor_step": report.best_step,
            "kept_actor_quick_eval_tcr": report.best_tcr,
            // the floor of the evaluations that chose it
            "kept_actor_chosen_under_fix_floor": cfg.select_floor(),
        },
        "curve": report.curve,
        "checkpoint": format!(
            "{} beside this card: weights, targets, Adam moments, replay, generator state for --resume (not in the repository)",
            ck_dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default()
        ),
    });
    let card_path = out.join("card.json");
    let mut text = serde_json::to_string_pretty(&card).map_err(|e| io(&card_path, e))?;
    text.push('\n');
    std::fs::write(&card_path, text).map_err(|e| io(&card_path, e))?;
    let png = out.join("curve.png");
    crate::report::chart::curve_chart(cfg.algo.as_str(), &report.curve)
        .save(&png)
        .map_err(|e| io(&png, e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::exec::execute;

    fn lake() -> Arc<Map> {
        let p = crate::map::locate("lake", None, &crate::map::default_search_path()).unwrap();
        Arc::new(Map::load(&p).unwrap())
    }

    fn tiny(steps: u64, seed: u64) -> TrainConfig {
        let mut c = TrainConfig::new(Algo::GSac, steps, seed);
        c.sac.hidden = vec![32, 32];
        c.sac.batch = 64;
        c.sac.warmup_steps = 300;
        c.sac.lr_actor = 1e-3;
        c.sac.lr_critic = 1e-3;
        c.generated_fraction = 0.0;
        c.tasks = vec![TaskType::Waypoint];
        c.eval_every = 0;
        c.checkpoint_every = 0;
        c
    }

    /// Mean return of the greedy `actor` on five fixed waypoint episodes
    /// of the lake.
    fn mean_return(actor: &super::super::nn::Mlp, lake: &Arc<Map>) -> f64 {
        let mut total = 0.0;
        for k in 0..5 {
            let ep = super::super::episode::episode(lake, TaskType::Waypoint, 9000 + k).unwrap();
            let mut target = SimTarget::new(&ep.map, ep.start, ep.world_seed, WorldConfig::default(), false).unwrap();
            let mut p = LearnedPolicy::from_actor("g-sac", super::super::ObsVariant::Guided, actor).unwrap();
            let opts = RunOptions {
                seed: ep.world_seed,
                start: Some(ep.start),
                ..RunOptions::default()
            };
            let out = execute(&ep.plan, &ep.map, &mut target, &mut p, &opts, &mut |_| Ok(())).unwrap();
            total += out.summary.reward;
        }
        total / 5.0
    }

    fn actor_of(dir: &Path) -> super::super::nn::Mlp {
        let t = candle_core::safetensors::load(dir.join("actor.safetensors"), &candle_core::Device::Cpu).unwrap();
        super::super::nn::Mlp::from_named("actor", &t).unwrap()
    }

    #[test]
    fn smoke_training_improves_return_on_goal_tasks() {
        let lake = lake();
        let dir = std::env::temp_dir().join(format!("guidec-smoke-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let cfg = tiny(3000, 5);
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        let untrained = Agent::new(cfg.sac.clone(), Algo::GSac.variant().len(), &mut rng).unwrap();
        let before = mean_return(&untrained.actor, &lake);
        let report = train(&cfg, &lake, &dir, false, &mut |_, _, _| {}).unwrap();
        assert_eq!(report.steps, 3000);
        assert!(report.updates >= 2600, "{}", report.updates);
        let after = mean_return(&actor_of(&dir), &lake);
        assert!(after > before + 5.0, "return before {before:.1}, after {after:.1}");
        // the card loads as a policy
        let p = LearnedPolicy::load(&dir).unwrap();
        assert_eq!(p.name(), "g-sac");
        assert!(dir.join("curve.png").is_file());
        let _ = std::fs::remove_dir_all(&dir);
    }

    fn copy_dir(from: &Path, to: &Path) {
        std::fs::create_dir_all(to).unwrap();
        for e in std::fs::read_dir(from).unwrap() {
            let e = e.unwrap();
            std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
        }
    }

    #[test]
    fn resumed_training_equals_uninterrupted_training() {
        // run A to the end, snapshotting its checkpoint folder mid-run as a
        // killed run would leave it; resuming the snapshot must end with
        // A's weights bit for bit
        let lake = lake();
        let base = std::env::temp_dir().join(format!("guidec-resume-{}", std::process::id()));
        let (a, b) = (base.join("a"), base.join("b"));
        let _ = std::fs::remove_dir_all(&base);
        let mut cfg = tiny(700, 3);
        cfg.sac.warmup_steps = 200;
        cfg.sac.hidden = vec![16];
        cfg.checkpoint_every = 300;
        let snapshot = b.join("checkpoint");
        let mut snapped = false;
        train(&cfg, &lake, &a, false, &mut |step, _, _| {
            if step == 600 && a.join("checkpoint/state.json").exists() {
                copy_dir(&a.join("checkpoint"), &snapshot);
                snapped = true;
            }
        })
        .unwrap();
        assert!(snapped, "no checkpoint by step 600");
        let st: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(snapshot.join("state.json")).unwrap()).unwrap();
        let at = st["step"].as_u64().unwrap();
        assert!((300..700).contains(&at), "snapshot at step {at}");
        // a checkpoint made by other settings is refused
        let mut other = cfg.clone();
        other.sac.gamma = 0.5;
        assert!(matches!(
            train(&other, &lake, &b, true, &mut |_, _, _| {}),
            Err(TrainError::Resume(_))
        ));
        let r = train(&cfg, &lake, &b, true, &mut |_, _, _| {}).unwrap();
        assert_eq!(r.steps, 700);
        let (wa, wb) = (actor_of(&a), actor_of(&b));
        for (x, y) in wa.vars().iter().zip(wb.vars()) {
            let (x, y) = (
                x.as_tensor().flatten_all().unwrap().to_vec1::<f32>().unwrap(),
                y.as_tensor().flatten_all().unwrap().to_vec1::<f32>().unwrap(),
            );
            assert_eq!(x, y, "resumed weights differ");
        }
        let _ = std::fs::remove_dir_all(&base);
    }

    #[test]
    fn smoke_runs_of_every_learning_method() {
        let lake = lake();
        for algo in [Algo::Sac, Algo::SacP, Algo::BSac, Algo::Cvar, Algo::GPpo] {
            let dir = std::env::temp_dir().join(format!("guidec-smoke-{}-{}", algo.as_str(), std::process::id()));
            let _ = std::fs::remove_dir_all(&dir);
            let mut cfg = tiny(500, 1);
            cfg.algo = algo;
            cfg.sac.hidden = vec![16, 16];
            cfg.sac.warmup_steps = 100;
            cfg.ppo.rollout = 200;
            cfg.ppo.minibatch = 64;
            cfg.ppo.epochs = 2;
            let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
            let init = super::super::nn::Mlp::new(&[algo.variant().len(), 16, 16, 6], &mut rng).unwrap();
            let r = train(&cfg, &lake, &dir, false, &mut |_, _, _| {}).unwrap();
            assert_eq!(r.steps, 500, "{algo:?}");
            assert!(r.updates > 0, "{algo:?}");
            let p = LearnedPolicy::load(&dir).unwrap();
            assert_eq!(p.name(), algo.as_str());
            assert_eq!(p.eta(), algo.eta_mode(), "{algo:?}: the card's η mode");
            if algo == Algo::GPpo {
                assert_eq!(r.best_step, r.steps, "G-PPO ships its final actor");
            }
            // the weights moved away from their initial values
            let trained = actor_of(&dir);
            let (x, y) = (
                init.layers[0]
                    .w
                    .as_tensor()
                    .flatten_all()
                    .unwrap()
                    .to_vec1::<f32>()
                    .unwrap(),
                trained.layers[0]
                    .w
                    .as_tensor()
                    .flatten_all()
                    .unwrap()
                    .to_vec1::<f32>()
                    .unwrap(),
            );
            assert_ne!(x, y, "{algo:?}");
            let _ = std::fs::remove_dir_all(&dir);
        }
    }

    /// Every actor a periodic evaluation scored is kept beside the run
    /// (`evals/step-NNNNNN.safetensors`, one per scored curve point), and
    /// the model folder's actor is the snapshot of the kept step.
    #[test]
    fn every_scored_actor_is_kept_and_the_shipped_one_is_the_best_scored() {
        let lake = lake();
        let dir = std::env::temp_dir().join(format!("guidec-snapshots-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut cfg = tiny(400, 3);
        cfg.algo = Algo::Sac;
        cfg.sac.hidden = vec![16, 16];
        cfg.sac.warmup_steps = 100;
        cfg.eval_every = 150;
        cfg.eval_trials = 1;
        let r = train(&cfg, &lake, &dir, false, &mut |_, _, _| {}).unwrap();
        let scored: Vec<String> = r
            .curve
            .iter()
            .filter(|p| p.eval_tcr.is_some())
            .map(|p| format!("step-{:06}.safetensors", p.step))
            .collect();
        assert!(scored.len() >= 2, "{scored:?}");
        let mut files: Vec<String> = std::fs::read_dir(dir.join(SNAPSHOT_DIR))
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        files.sort();
        assert_eq!(files, scored);
        let load = |p: std::path::PathBuf| {
            let mut t: Vec<(String, Vec<f32>)> = candle_core::safetensors::load(p, &candle_core::Device::Cpu)
                .unwrap()
                .into_iter()
                .map(|(k, v)| (k, v.flatten_all().unwrap().to_vec1::<f32>().unwrap()))
                .collect();
            t.sort_by(|a, b| a.0.cmp(&b.0));
            t
        };
        let kept = load(
            dir.join(SNAPSHOT_DIR)
                .join(format!("step-{:06}.safetensors", r.best_step)),
        );
        assert_eq!(load(dir.join("actor.safetensors")), kept);
        assert!(!kept.is_empty());
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// Every shipped learned model's card, with its path.
    fn shipped_cards() -> Vec<(std::path::PathBuf, serde_json::Value)> {
        [Algo::GSac, Algo::Sac, Algo::SacP, Algo::BSac, Algo::Cvar, Algo::GPpo]
            .iter()
            .map(|algo| {
                let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                    .join("models")
                    .join(algo.as_str())
                    .join("card.json");
                let card = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
                (path, card)
            })
            .collect()
    }

    /// A tidy check: the TSUM floor and the least r95 on a shipped actor's
    /// fixes are the code's for its method, so the card's figures are what
    /// `guidec run` does.
    #[test]
    fn shipped_models_run_under_their_methods_fix_floor() {
        for (path, card) in shipped_cards() {
            let algo = Algo::parse(card["algorithm"].as_str().unwrap()).unwrap();
            let got = card.get("fix_floor").and_then(|f| f.as_f64());
            assert_eq!(
                got,
                algo.fix_floor(),
                "{}: fix_floor is not Algo::fix_floor()'s",
                path.display()
            );
            let got = card.get("fix_min_u").and_then(|f| f.as_f64());
            assert_eq!(
                got,
                algo.fix_min_u(),
                "{}: fix_min_u is not Algo::fix_min_u()'s",
                path.display()
            );
        }
    }

    /// The kept actor is chosen under the training's floor by default
    /// (none), under the floor it will run with on request; a checkpoint
    /// from before the field existed chose the default way.
    #[test]
    fn the_kept_actor_is_chosen_under_the_training_floor_or_on_request_the_run_floor() {
        let g = TrainConfig::new(Algo::GSac, 10, 0);
        assert_eq!(g.fix_floor, None, "training itself has no floor by default");
        assert_eq!(g.run_floor(), Some(crate::policy::sac::G_SAC_FIX_FLOOR));
        assert_eq!(g.select_floor(), None);
        let mut run = g.clone();
        run.select_under_run_floor = true;
        assert_eq!(run.select_floor(), Some(crate::policy::sac::G_SAC_FIX_FLOOR));
        let mut own = g.clone();
        own.fix_floor = Some(0.8);
        assert_eq!((own.run_floor(), own.select_floor()), (Some(0.8), Some(0.8)));
        own.select_under_run_floor = true;
        assert_eq!(own.select_floor(), Some(0.8));
        let mut sac = TrainConfig::new(Algo::Sac, 10, 0);
        sac.select_under_run_floor = true;
        assert_eq!((sac.run_floor(), sac.select_floor()), (None, None));
        // a checkpoint's config from before session 16
        let mut json = serde_json::to_value(&run).unwrap();
        json.as_object_mut().unwrap().remove("select_under_run_floor");
        let back: TrainConfig = serde_json::from_value(json).unwrap();
        assert_eq!(back.select_floor(), None);
    }

    /// A tidy check: the reward is part of what a model learned, so a
    /// change to its weights must come with retrained models.
    #[test]
    fn shipped_models_were_trained_with_the_current_reward() {
        let want = serde_json::to_value(crate::policy::reward::RewardConfig::default()).unwrap();
        let want = want.as_object().unwrap();
        for (path, card) in shipped_cards() {
            let got = card.pointer("/training/reward").and_then(|r| r.as_object());
            let got = got.unwrap_or_else(|| panic!("{}: no training.reward", path.display()));
            assert_eq!(got.len(), want.len(), "{}: the reward's terms", path.display());
            for (k, v) in want {
                assert_eq!(
                    got.get(k).and_then(|g| g.as_f64()),
                    v.as_f64(),
                    "{}: trained with {k} other than RewardConfig::default()'s",
                    path.display()
                );
            }
        }
    }

    /// A tidy check: a shipped model names the commit it was trained with
    /// (`training.source`, written by `scripts/select-seeds.sh` from the
    /// run's `source`), so "retrain it" has an answer to "with what code",
    /// and that commit had no uncommitted changes.
    #[test]
    fn shipped_cards_name_the_clean_commit_they_were_trained_with() {
        for (path, card) in shipped_cards() {
            let src = card.pointer("/training/source").and_then(|s| s.as_str());
            let src = src.unwrap_or_else(|| panic!("{}: no training.source", path.display()));
            assert!(
                src.len() == 40 && src.bytes().all(|b| b.is_ascii_hexdigit()),
                "{}: training.source `{src}` is not a full commit hash (a -dirty tree is not shippable)",
                path.display()
            );
        }
    }

    /// A tidy check: when a goal leg ends is part of what a policy saw in
    /// training (d_goal and the goal-leg flag move on to the next leg
    /// there) and it moves every method's TCR, so a card says which aim its
    /// model was trained with, and its figures must be at the aim the code
    /// runs.
    #[test]
    fn shipped_cards_record_their_goal_aim_and_figures_at_the_current_one() {
        let aim = super::super::observation::GOAL_AIM;
        for (path, card) in shipped_cards() {
            let trained = card.pointer("/observation/goal_aim").and_then(|a| a.as_f64());
            assert!(
                trained.is_some_and(|a| a > 0.0 && a <= 1.0),
                "{}: no observation.goal_aim in (0, 1]",
                path.display()
            );
            for section in ["evaluation", "evaluation_generated_lakes"] {
                let Some(figures) = card.get(section) else {
                    assert_ne!(section, "evaluation", "{}: no evaluation", path.display());
                    continue;
                };
                assert_eq!(
                    figures.get("goal_aim").and_then(|a| a.as_f64()),
                    Some(aim),
                    "{}: {section}.goal_aim is not observation::GOAL_AIM; rerun the card's evaluation",
                    path.display()
                );
            }
        }
    }

    #[test]
    fn broken_model_folders_are_errors_not_panics() {
        let dir = std::env::temp_dir().join(format!("guidec-badmodel-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        assert!(LearnedPolicy::load(&dir).is_err(), "no card");
        std::fs::write(dir.join("card.json"), "{ not json").unwrap();
        assert!(LearnedPolicy::load(&dir).is_err(), "bad JSON");
        std::fs::write(
            dir.join("card.json"),
            r#"{"name":"x","algorithm":"g-sac","observation":{"variant":"guided","length":12}}"#,
        )
        .unwrap();
        let e = LearnedPolicy::load(&dir).unwrap_err().to_string();
        assert!(e.contains("observation length"), "{e}");
        std::fs::write(
            dir.join("card.json"),
            r#"{"name":"x","algorithm":"g-sac","observation":{"variant":"state_only","length":11}}"#,
        )
        .unwrap();
        assert!(LearnedPolicy::load(&dir).is_err(), "no weights");
        std::fs::write(dir.join("actor.safetensors"), b"\x10\x00\x00\x00\x00\x00\x00\x00{}").unwrap();
        assert!(LearnedPolicy::load(&dir).is_err(), "truncated weights");
        // weights of the wrong width
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let wrong = super::super::nn::Mlp::new(&[12, 8, 6], &mut rng).unwrap();
        let named: HashMap<String, Tensor> = wrong.named("actor").into_iter().collect();
        candle_core::safetensors::save(&named, dir.join("actor.safetensors")).unwrap();
        let e = LearnedPolicy::load(&dir).unwrap_err().to_string();
        assert!(e.contains("inputs"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn evaluation_of_a_learned_policy_is_deterministic() {
        let lake = lake();
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let mlp = super::super::nn::Mlp::new(&[Algo::Sac.variant().len(), 16, 6], &mut rng).unwrap();
        let net = mlp.to_fast().unwrap();
        let quick = |algo: Algo, net: &FastMlp, threads: usize| {
            quick_eval(
                algo,
                net,
                &lake,
                1,
                threads,
                crate::policy::observation::GOAL_AIM,
                None,
                None,
            )
            .unwrap()
        };
        assert_eq!(quick(Algo::Sac, &net, 2), quick(Algo::Sac, &net, 1));
        // G-PPO draws η: still the same for a seed, whatever the threads
        let mlp = super::super::nn::Mlp::new(&[Algo::GPpo.variant().len(), 16, 6], &mut rng).unwrap();
        let net = mlp.to_fast().unwrap();
        let (a, b) = (quick(Algo::GPpo, &net, 2), quick(Algo::GPpo, &net, 1));
        assert_eq!(a, b);
        // on episodes built once for the run: the same figures
        let eps = quick_episodes(&lake, 1).unwrap();
        let on = quick_eval(
            Algo::GPpo,
            &net,
            &lake,
            1,
            2,
            crate::policy::observation::GOAL_AIM,
            None,
            Some(&eps),
        );
        assert_eq!(on.unwrap(), a);
    }
}
