//! GUIDEd Soft Actor-Critic (paper §IV-B, Algorithm 1) and the SAC-family
//! baselines that share its machinery (DESIGN §6): SAC (the original state
//! only), SAC-P (reward − ζ·u), and HEU (SAC's navigation with fixed
//! distance rules for the fixes, see [`super::learned`]).
//!
//! The action is hybrid (hybrid SAC, Delalleau et al. 2019): a continuous
//! part a_c = tanh(z), z ~ N(μ(s), σ(s)) of two dimensions (throttle and
//! heading, see [`action_of`]), and a discrete part η ∈ {noisy, exact}
//! from a categorical head π_d(η | s). The twin critics take (s, a_c) and
//! output Q for both values of η.
//!
//! The paper's equations, as they appear below:
//! - (7)–(8) critic loss J_Q = E[(Q_j(s, a) − y)²] with the soft Bellman
//!   target y = r + γ(1 − d) (Σ_η π_d(η|s') [min_j Q̄_j(s', a_c', η) −
//!   α_d log π_d(η|s')] − α_c log π_c(a_c'|s')) — [`soft_target`];
//! - (9) actor loss J_π = E[Σ_η π_d(η|s) (α_d log π_d(η|s) − min_j Q_j(s,
//!   a_c, η)) + α_c log π_c(a_c|s)], a_c reparameterised —
//!   [`Agent::update`];
//! - (10) the tanh-squashed Gaussian's log-density log π_c(a_c|s) =
//!   Σ_k [log N(z_k; μ_k, σ_k) − log(1 − tanh² z_k)] — [`squashed_log_prob`];
//! - (11) temperatures J(α) = E[−α (log π + H̄)], one per head, descended
//!   in log α — [`temperature_grad`];
//! - target networks by Polyak averaging θ̄ ← τθ + (1 − τ)θ̄.

use super::nn::{Adam, Mlp, both};
use super::observation::ObsVariant;
use super::replay::Batch;
use crate::world::{Action, THROTTLE_MAX, wrap_2pi};
use candle_core::{D, Device, Result, Tensor};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// The learning methods of the SAC family.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Algo {
    /// G-SAC: s̃ = [s, u, U^τ] and the local TSUM crop.
    GSac,
    /// SAC: the original state s only.
    Sac,
    /// SAC-P: s and u, reward penalised by ζ·u.
    SacP,
    /// B-SAC: s and u, bootstrapped critic ensemble.
    BSac,
    /// CVaR: s and u, quantile critics, the actor maximises CVaR_α.
    Cvar,
    /// G-PPO: G-SAC's observation and action, trained by PPO
    /// ([`super::ppo`]).
    GPpo,
}

impl Algo {
    pub const ALL: [Algo; 6] = [Algo::GSac, Algo::Sac, Algo::SacP, Algo::BSac, Algo::Cvar, Algo::GPpo];

    pub fn as_str(self) -> &'static str {
        match self {
            Algo::GSac => "g-sac",
            Algo::Sac => "sac",
            Algo::SacP => "sac-p",
            Algo::BSac => "b-sac",
            Algo::Cvar => "cvar",
            Algo::GPpo => "g-ppo",
        }
    }

    pub fn parse(s: &str) -> Option<Algo> {
        Algo::ALL.into_iter().find(|a| a.as_str() == s)
    }

    /// How the shipped actor decides η (see [`super::learned::EtaMode`]).
    pub fn eta_mode(self) -> super::learned::EtaMode {
        match self {
            Algo::GPpo => super::learned::EtaMode::Sampled,
            _ => super::learned::EtaMode::Greedy,
        }
    }

    /// The TSUM floor on the shipped actor's fixes at run time (see
    /// [`super::learned::FixMask::with_floor`]): the GUIDEd methods', which
    /// see U^τ; none for the rest, which cannot.
    pub fn fix_floor(self) -> Option<f64> {
        match self {
            Algo::GSac => Some(G_SAC_FIX_FLOOR),
            Algo::GPpo => Some(G_PPO_FIX_FLOOR),
            _ => None,
        }
    }

    /// The least r95 at which the shipped actor may take a fix at run time
    /// (see [`super::learned::FixMask::with_min_u`]): the GUIDEd methods';
    /// none for the rest.
    pub fn fix_min_u(self) -> Option<f64> {
        match self {
            Algo::GSac => Some(G_SAC_FIX_MIN_U_M),
            Algo::GPpo => Some(G_PPO_FIX_MIN_U_M),
            _ => None,
        }
    }

    /// What the method may see.
    pub fn variant(self) -> ObsVariant {
        match self {
            Algo::GSac | Algo::GPpo => ObsVariant::Guided,
            Algo::Sac => ObsVariant::StateOnly,
            Algo::SacP | Algo::BSac | Algo::Cvar => ObsVariant::WithUncertainty,
        }
    }

    /// The critics of the method.
    pub fn critics(self, config: &SacConfig) -> CriticKind {
        match self {
            Algo::GSac | Algo::Sac | Algo::SacP | Algo::GPpo => CriticKind::Twin,
            Algo::BSac => CriticKind::Ensemble { k: config.ensemble },
            Algo::Cvar => CriticKind::Quantile { n: config.quantiles },
        }
    }
}

/// G-SAC's TSUM floor on fixes: no fix while u is below this fraction of
/// the acceptable r95 at the estimate and one crop step ahead. First
/// chosen on the validation episodes (`guidec eval --seed 1000 --trials
/// 30`) among 0.2–0.8: 0.5 scored best (figures: docs/experiments.md,
/// "TSUM floor"); 0.75 since session 50, with the least r95 of 2.0 m, the
/// pair of {0.5, 0.75, 1.0} × {1.6, 2.0, 2.4} m with the best pooled
/// validation reward within 0.3 points of the old pair's TCR
/// (`docs/rules/s50-masks-by-reward.md`). Session 53's check by TCR on
/// session 52's set picked 1.0 and 1.6 m (`docs/rules/s53-masks-by-tcr.md`),
/// which fresh episodes did not confirm (seed 3000: 98.37 % against 98.87 %
/// for 0.75 and 2.0 m, `docs/rules/s53-masks-confirmed.md`), so the pair stays.
pub const G_SAC_FIX_FLOOR: f64 = 0.75;

/// G-PPO's TSUM floor on fixes (as [`G_SAC_FIX_FLOOR`]): chosen among
/// 0.3–0.7 on the validation episodes, 0.5, and kept in session 50; 0.75
/// since session 53, with its least r95 of 1.6 m ([`G_PPO_FIX_MIN_U_M`]),
/// by the rule and on the grid of G-SAC's (pooled validation 98.54 % with
/// 13.9 fixes per episode against 97.61 % with 13.4), confirmed on fresh
/// episodes (seed 3000: 98.55 % against 97.93 %).
pub const G_PPO_FIX_FLOOR: f64 = 0.75;

/// G-SAC's least r95 for a fix (m): no fix while u is below
/// it, whatever U^τ asks. A fix alone leaves r95 ≈ 1.22 m (σ 0.5 m), so
/// below 1.6 m a fix shrinks the disc by at most about 0.6 m; where U^τ is
/// 1 m (the outer metre of a corridor) the actors otherwise fixed every
/// second, 297 fixes in one 1083 s multi-goal episode. Chosen on the
/// validation episodes (`guidec eval --seed 1000 --trials 30`) among
/// 1.0–3.0 m as the largest that costs no validation TCR, 1.6 m (figures:
/// docs/experiments.md, "Least r95 for a fix"); 2.0 m since session 50,
/// chosen by pooled validation reward with the TSUM floors
/// (`docs/rules/s50-masks-by-reward.md`), and kept in session 53 (see
/// [`G_SAC_FIX_FLOOR`]).
pub const G_SAC_FIX_MIN_U_M: f64 = 2.0;

/// G-PPO's least r95 for a fix (m), as [`G_SAC_FIX_MIN_U_M`]: one constant
/// with G-SAC's until session 53, 1.6 m since (see [`G_PPO_FIX_FLOOR`]).
pub const G_PPO_FIX_MIN_U_M: f64 = 1.6;

/// Every hyperparameter of the SAC family, in one place.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SacConfig {
    /// Hidden layer widths of the actor and of each critic.
    pub hidden: Vec<usize>,
    /// Discount γ.
    pub gamma: f64,
    /// Steps per stored transition (n-step returns, [`super::replay::NStep`]);
    /// 1 is plain one-step SAC. Cards and checkpoints without it are 1.
    #[serde(default = "default_n_step")]
    pub n_step: usize,
    /// Polyak rate τ of the target critics.
    pub tau: f64,
    /// Adam learning rates (no weight decay: SAC uses none).
    pub lr_actor: f64,
    pub lr_critic: f64,
    pub lr_alpha: f64,
    /// Minibatch size.
    pub batch: usize,
    /// Replay capacity (transitions).
    pub buffer: usize,
    /// Environment steps with uniformly random actions before learning.
    pub warmup_steps: u64,
    /// Gradient updates per environment step.
    pub updates_per_step: usize,
    /// Initial temperatures α_c (continuous) and α_d (discrete).
    pub init_alpha_c: f64,
    pub init_alpha_d: f64,
    /// Target entropies: −dim(a_c) for the Gaussian; a small value (nats)
    /// for η, so exploration of fixes stays rare once learned.
    pub target_entropy_c: f64,
    pub target_entropy_d: f64,
    /// Bounds on the Gaussian's log σ.
    pub log_std_min: f64,
    pub log_std_max: f64,
    /// Rewards are multiplied by this before they reach the critics.
    pub reward_scale: f64,
    /// SAC-P's ζ: reward − ζ·u(s) per step, u in metres.
    pub penalty_zeta: f64,
    /// B-SAC: bootstrapped critic heads, probability a transition trains
    /// a head, candidate actions scored by UCB and its β.
    #[serde(default = "default_ensemble")]
    pub ensemble: usize,
    #[serde(default = "default_bootstrap_p")]
    pub bootstrap_p: f64,
    #[serde(default = "default_ucb_candidates")]
    pub ucb_candidates: usize,
    #[serde(default = "default_ucb_beta")]
    pub ucb_beta: f64,
    /// CVaR: quantiles per η, the CVaR level α, the Huber threshold κ.
    #[serde(default = "default_quantiles")]
    pub quantiles: usize,
    #[serde(default = "default_cvar_alpha")]
    pub cvar_alpha: f64,
    #[serde(default = "default_huber_kappa")]
    pub huber_kappa: f64,
}

fn default_n_step() -> usize {
    1
}
fn default_ensemble() -> usize {
    5
}
fn default_bootstrap_p() -> f64 {
    0.5
}
fn default_ucb_candidates() -> usize {
    4
}
fn default_ucb_beta() -> f64 {
    1.0
}
fn default_quantiles() -> usize {
    16
}
fn default_cvar_alpha() -> f64 {
    0.1
}
fn default_huber_kappa() -> f64 {
    1.0
}

impl Default for SacConfig {
    fn default() -> Self {
        SacConfig {
            hidden: vec![256, 256],
            gamma: 0.99,
            n_step: 3,
            tau: 0.005,
            lr_actor: 3e-4,
            lr_critic: 3e-4,
            lr_alpha: 3e-4,
            batch: 256,
            buffer: 200_000,
            warmup_steps: 2_000,
            updates_per_step: 1,
            init_alpha_c: 0.1,
            init_alpha_d: 0.1,
            target_entropy_c: -2.0,
            target_entropy_d: 0.15,
            log_std_min: -5.0,
            log_std_max: 1.0,
            reward_scale: 0.1,
            penalty_zeta: 0.2,
            ensemble: default_ensemble(),
            bootstrap_p: default_bootstrap_p(),
            ucb_candidates: default_ucb_candidates(),
            ucb_beta: default_ucb_beta(),
            quantiles: default_quantiles(),
            cvar_alpha: default_cvar_alpha(),
            huber_kappa: default_huber_kappa(),
        }
    }
}

/// Width of the continuous action.
pub const ACTION_DIM: usize = 2;
/// Actor outputs: μ (2), log σ (2), η logits (2).
pub const ACTOR_OUT: usize = 6;

/// The continuous action (in (−1, 1)², as the critics see it) and η, made
/// into the vehicle's action: throttle λ = 85·(a₀ + 1)/2; heading
/// α = ψ̂ + θ_goal + (π/2)·a₁ — relative to the bearing of the leg
/// tracker's steering goal, so the network's heading output is a
/// correction around the route (the issue allows a relative heading).
pub fn action_of(a: [f32; 2], exact: bool, heading: f64, theta_goal: f64) -> Action {
    let a0 = (a[0] as f64).clamp(-1.0, 1.0);
    let a1 = (a[1] as f64).clamp(-1.0, 1.0);
    Action::new(
        THROTTLE_MAX * (a0 + 1.0) / 2.0,
        wrap_2pi(heading + theta_goal + std::f64::consts::FRAC_PI_2 * a1),
        exact,
    )
}

/// log(1 − tanh²z) computed stably as 2(ln 2 − z − softplus(−2z)).
fn log1m_tanh_sq(z: &Tensor) -> Result<Tensor> {
    let m2z = z.affine(-2.0, 0.0)?;
    // softplus(x) = max(x, 0) + log(1 + e^{−|x|})
    let sp = (m2z.relu()? + (m2z.abs()?.neg()?.exp()? + 1.0)?.log()?)?;
    ((z.neg()? - sp)? + std::f64::consts::LN_2)?.affine(2.0, 0.0)
}

/// Eq. (10): log π_c(tanh z) for z = μ + σ ε, summed over the action's
/// dimensions; `[batch, dim]` → `[batch]`.
pub fn squashed_log_prob(mu: &Tensor, log_std: &Tensor, z: &Tensor) -> Result<Tensor> {
    let std = log_std.exp()?;
    let eps = ((z - mu)? / std)?;
    let log_normal = ((eps.sqr()? * -0.5)? - log_std)? - 0.5 * (2.0 * std::f64::consts::PI).ln();
    (log_normal? - log1m_tanh_sq(z)?)?.sum(D::Minus1)
}

/// The discount of each transition's bootstrap: γ^k for the k steps it
/// spans (`steps`, `[batch]`), or γ itself when every transition is one
/// step (`n_step` = 1).
pub enum Discount<'a> {
    OneStep(f64),
    Steps { gamma: f64, steps: &'a Tensor },
}

impl Discount<'_> {
    /// `not_done · γ^k · v` for `[batch]` tensors.
    fn bootstrap(&self, not_done: &Tensor, v: &Tensor) -> Result<Tensor> {
        match self {
            Discount::OneStep(gamma) => (not_done * v)?.affine(*gamma, 0.0),
            Discount::Steps { .. } => self.factor(not_done)? * v,
        }
    }

    /// The per-transition factor `not_done · γ^k` (`[batch]`).
    fn factor(&self, not_done: &Tensor) -> Result<Tensor> {
        match self {
            Discount::OneStep(gamma) => not_done * *gamma,
            Discount::Steps { gamma, steps } => not_done * steps.affine(gamma.ln(), 0.0)?.exp()?,
        }
    }
}

/// Eq. (7)–(8): the soft Bellman target for a batch. `p_next` and
/// `logp_d_next` are `[batch, 2]` (π_d at s'), `q_next_min` is
/// min_j Q̄_j(s', a_c', ·) `[batch, 2]`, `logp_c_next` is `[batch]`,
/// `reward` and `done` are `[batch]`; the bootstrap is discounted by
/// `discount` (γ, or γ^k for n-step transitions).
#[allow(clippy::too_many_arguments)]
pub fn soft_target(
    reward: &Tensor,
    done: &Tensor,
    discount: &Discount,
    p_next: &Tensor,
    q_next_min: &Tensor,
    logp_d_next: &Tensor,
    logp_c_next: &Tensor,
    alpha_c: f64,
    alpha_d: f64,
) -> Result<Tensor> {
    let inner = (q_next_min - (logp_d_next * alpha_d)?)?;
    let v_next = ((p_next * inner)?.sum(D::Minus1)? - (logp_c_next * alpha_c)?)?;
    let not_done = (done.neg()? + 1.0)?;
    reward + discount.bootstrap(&not_done, &v_next)?
}

/// Eq. (11) for one head, in log α: J = −log α · (log π + H̄), so
/// ∂J/∂log α = H − H̄ with H = −E[log π] the measured entropy. Descending
/// it raises α when the policy's entropy is below its target.
pub fn temperature_grad(entropy: f64, target: f64) -> f64 {
    entropy - target
}

/// A scalar Adam for a log-temperature.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ScalarAdam {
    pub value: f64,
    pub m: f64,
    pub v: f64,
    pub step: u64,
    pub lr: f64,
}

impl ScalarAdam {
    pub fn new(value: f64, lr: f64) -> ScalarAdam {
        ScalarAdam {
            value,
            m: 0.0,
            v: 0.0,
            step: 0,
            lr,
        }
    }

    pub fn descend(&mut self, grad: f64) {
        self.step += 1;
        self.m = 0.9 * self.m + 0.1 * grad;
        self.v = 0.999 * self.v + 0.001 * grad * grad;
        let mh = self.m / (1.0 - 0.9f64.powi(self.step as i32));
        let vh = self.v / (1.0 - 0.999f64.powi(self.step as i32));
        self.value -= self.lr * mh / (vh.sqrt() + 1e-8);
        self.value = self.value.clamp(-12.0, 4.0);
    }
}

/// What one update measured.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize)]
pub struct Losses {
    pub critic: f64,
    pub actor: f64,
    pub alpha_c: f64,
    pub alpha_d: f64,
    pub entropy_c: f64,
    pub entropy_d: f64,
    pub q_mean: f64,
}

/// The actor's outputs for a batch.
struct Head {
    mu: Tensor,
    log_std: Tensor,
    /// log π_d(η | s), `[batch, 2]`.
    logp_d: Tensor,
}

/// What the critics are.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CriticKind {
    /// G-SAC, SAC, SAC-P: twin Q networks, the minimum of their targets.
    Twin,
    /// B-SAC: `k` bootstrapped heads, each trained on its own masked half of
    /// the replay data against its own target; their disagreement picks
    /// exploratory actions (UCB over sampled candidates).
    Ensemble { k: usize },
    /// CVaR: twin quantile critics with `n` quantiles per η (QR-DQN's
    /// Huber loss); the actor maximises the CVaR at `alpha`.
    Quantile { n: usize },
}

impl CriticKind {
    /// Number of critic networks and outputs of each.
    fn shape(self) -> (usize, usize) {
        match self {
            CriticKind::Twin => (2, 2),
            CriticKind::Ensemble { k } => (k.max(2), 2),
            CriticKind::Quantile { n } => (2, 2 * n.max(2)),
        }
    }
}

/// QR-DQN's quantile Huber loss: `pred` `[b, n]` are the quantiles at
/// τ_i = (2i + 1)/2n, `target` `[b, m]` samples of the target
/// distribution; ρ_τ(u) = |τ − 1{u < 0}| · Huber_κ(u)/κ for every pair
/// u = target_j − pred_i, averaged over j, summed over i, averaged over b.
pub fn quantile_huber_loss(pred: &Tensor, target: &Tensor, kappa: f64) -> Result<Tensor> {
    let (_, n) = pred.dims2()?;
    let taus: Vec<f32> = (0..n).map(|i| (2 * i + 1) as f32 / (2 * n) as f32).collect();
    let tau = Tensor::from_vec(taus, (1, n, 1), pred.device())?;
    let u = target.unsqueeze(1)?.broadcast_sub(&pred.unsqueeze(2)?)?; // [b, n, m]
    let abs = u.abs()?;
    let quad = (abs.clamp(0.0, kappa)?.sqr()? * 0.5)?;
    let lin = ((&abs - abs.clamp(0.0, kappa)?)? * kappa)?;
    let huber = (quad + lin)?;
    let below = u.lt(0.0)?.to_dtype(pred.dtype())?;
    let weight = tau.broadcast_sub(&below)?.abs()?;
    let per = ((weight * huber)? / kappa)?;
    per.mean(2)?.sum(1)?.mean_all()
}

/// CVaR at level `alpha` of a distribution given by `n` sorted quantiles
/// (at τ_i = (2i + 1)/2n): the mean of the lowest ⌈αn⌉.
pub fn cvar_of_quantiles(q: &[f32], alpha: f64) -> f32 {
    let k = cvar_count(q.len(), alpha);
    q.iter().take(k).sum::<f32>() / k.max(1) as f32
}

fn cvar_count(n: usize, alpha: f64) -> usize {
    ((alpha * n as f64).ceil() as usize).clamp(1, n.max(1))
}

/// Mean and standard deviation over ensemble heads, each `[b, 2]`.
pub fn ensemble_stats(heads: &[Tensor]) -> Result<(Tensor, Tensor)> {
    let stacked = Tensor::stack(heads, 0)?; // [k, b, 2]
    let mean = stacked.mean(0)?;
    let var = stacked.broadcast_sub(&mean.unsqueeze(0)?)?.sqr()?.mean(0)?;
    Ok((mean, (var + 1e-12)?.sqrt()?))
}

/// The SAC-family learner: actor, critics and their targets, temperatures.
pub struct Agent {
    pub config: SacConfig,
    pub kind: CriticKind,
    pub obs_len: usize,
    pub actor: Mlp,
    pub critics: Vec<Mlp>,
    pub targets: Vec<Mlp>,
    pub opt_actor: Adam,
    pub opt_critics: Vec<Adam>,
    pub log_alpha_c: ScalarAdam,
    pub log_alpha_d: ScalarAdam,
    pub updates: u64,
}

impl Agent {
    /// A G-SAC/SAC/SAC-P learner (twin critics).
    pub fn new(config: SacConfig, obs_len: usize, rng: &mut impl Rng) -> Result<Agent> {
        Agent::with_critics(config, CriticKind::Twin, obs_len, rng)
    }

    pub fn with_critics(config: SacConfig, kind: CriticKind, obs_len: usize, rng: &mut impl Rng) -> Result<Agent> {
        let (count, outs) = kind.shape();
        let mut sizes_a = vec![obs_len];
        sizes_a.extend(&config.hidden);
        sizes_a.push(ACTOR_OUT);
        let mut sizes_q = vec![obs_len + ACTION_DIM];
        sizes_q.extend(&config.hidden);
        sizes_q.push(outs);
        let actor = Mlp::new(&sizes_a, rng)?;
        let critics = (0..count)
            .map(|_| Mlp::new(&sizes_q, rng))
            .collect::<Result<Vec<_>>>()?;
        let targets = (0..count)
            .map(|_| Mlp::new(&sizes_q, rng))
            .collect::<Result<Vec<_>>>()?;
        for (t, c) in targets.iter().zip(&critics) {
            t.copy_from(c)?;
        }
        Ok(Agent {
            opt_actor: Adam::for_mlp(&actor, config.lr_actor)?,
            opt_critics: critics
                .iter()
                .map(|c| Adam::for_mlp(c, config.lr_critic))
                .collect::<Result<Vec<_>>>()?,
            log_alpha_c: ScalarAdam::new(config.init_alpha_c.ln(), config.lr_alpha),
            log_alpha_d: ScalarAdam::new(config.init_alpha_d.ln(), config.lr_alpha),
            actor,
            critics,
            targets,
            kind,
            obs_len,
            config,
            updates: 0,
        })
    }

    pub fn alpha_c(&self) -> f64 {
        self.log_alpha_c.value.exp()
    }

    pub fn alpha_d(&self) -> f64 {
        self.log_alpha_d.value.exp()
    }

    /// The actor's outputs at `obs`; a tracked pass unless `detached`,
    /// whose backward pass splits its products over two threads when
    /// `split` ([`Mlp::forward_split`]).
    fn head(&self, obs: &Tensor, detached: bool, split: bool) -> Result<Head> {
        let out = if detached {
            self.actor.forward_detached(obs)?
        } else {
            self.actor.forward_split(obs, split)?
        };
        let mu = out.narrow(1, 0, 2)?;
        let raw = out.narrow(1, 2, 2)?;
        // log σ squashed into [min, max] smoothly (as in CleanRL)
        let (lo, hi) = (self.config.log_std_min, self.config.log_std_max);
        let log_std = raw.tanh()?.affine((hi - lo) / 2.0, (hi + lo) / 2.0)?;
        let logits = out.narrow(1, 4, 2)?;
        let logp_d = candle_nn::ops::log_softmax(&logits, D::Minus1)?;
        Ok(Head { mu, log_std, logp_d })
    }

    /// Samples a_c = tanh(μ + σε) with ε from `noise` (`[batch, 2]`);
    /// returns (a_c, log π_c(a_c), log π_d, π_d).
    fn sample(
        &self,
        obs: &Tensor,
        noise: &Tensor,
        detached: bool,
        split: bool,
    ) -> Result<(Tensor, Tensor, Tensor, Tensor)> {
        let h = self.head(obs, detached, split)?;
        let z = (&h.mu + (h.log_std.exp()? * noise)?)?;
        let logp_c = squashed_log_prob(&h.mu, &h.log_std, &z)?;
        let p_d = h.logp_d.exp()?;
        Ok((z.tanh()?, logp_c, h.logp_d, p_d))
    }

    /// Quantiles `[b, 2, n]` of critic `net` at (s, a).
    /// `pass` is the forward pass: [`Mlp::forward`] to train `net`,
    /// [`Mlp::forward_detached`] for a target (the actor's loss takes both
    /// critics' frozen passes at once, [`Mlp::frozen_pair`]).
    fn quantiles(net: &Mlp, sa: &Tensor, n: usize, pass: fn(&Mlp, &Tensor) -> Result<Tensor>) -> Result<Tensor> {
        let out = pass(net, sa)?;
        let b = out.dim(0)?;
        out.reshape((b, 2, n))
    }

    /// One gradient step of the critics, the actor and both temperatures
    /// on `batch` (Algorithm 1, lines 12–16); `rng` draws the
    /// reparameterisation noise, so updates are seeded too.
    pub fn update(&mut self, batch: &Batch, rng: &mut impl Rng) -> Result<Losses> {
        let split = parallel_update(&self.critics);
        self.update_split(batch, rng, split)
    }

    /// [`Agent::update`] with its independent passes on two threads when
    /// `split` (the critics' steps, the actor's two passes, the targets'
    /// and the frozen critics' passes, the Polyak step), else in order.
    /// The arithmetic of every tensor is the same either way.
    fn update_split(&mut self, batch: &Batch, rng: &mut impl Rng, split: bool) -> Result<Losses> {
        let n = batch.size;
        let dev = Device::Cpu;
        let noise = |rng: &mut dyn rand::RngCore| -> Result<Tensor> {
            let v: Vec<f32> = (0..n * ACTION_DIM).map(|_| StandardNormal.sample(rng)).collect();
            Tensor::from_vec(v, (n, ACTION_DIM), &dev)
        };
        // Every random draw of the update, up front and in the order the
        // update has always made them: ε for a' ~ π(·|s'), the η' draws of
        // the quantile critics' targets, ε for the actor's loss.
        let noise_next = noise(rng)?;
        let eta_draws: Vec<f32> = match self.kind {
            CriticKind::Quantile { .. } => (0..n).map(|_| rng.random::<f32>()).collect(),
            _ => Vec::new(),
        };
        let noise_actor = noise(rng)?;
        let (ac, ad) = (self.alpha_c(), self.alpha_d());
        let discount = if self.config.n_step > 1 {
            Discount::Steps {
                gamma: self.config.gamma,
                steps: &batch.steps,
            }
        } else {
            Discount::OneStep(self.config.gamma)
        };
        let sa = Tensor::cat(&[&batch.obs, &batch.action], 1)?;
        let idx = batch.exact.unsqueeze(1)?;
        // The actor's two passes: at s' for the critics' targets, and at s
        // for its own loss (eq. (9)); the critics' steps do not change the
        // actor, so its loss's pass may come first.
        let this = &*self;
        let (next, new) = both(
            split,
            || this.sample(&batch.next_obs, &noise_next, true, false),
            || this.sample(&batch.obs, &noise_actor, false, split),
        )?;
        let (a_next, logp_c_next, logp_d_next, p_next) = next?;
        let (a_new, logp_c, logp_d, p_d) = new?;
        let sa_next = Tensor::cat(&[&batch.next_obs, &a_next], 1)?;
        let mut critic_loss = 0.0;
        let mut q_mean = 0.0;
        // ---- critics, eq. (7)–(8)
        match self.kind {
            CriticKind::Twin => {
                let targets = &self.targets;
                let (q1, q2) = both(
                    split,
                    || targets[0].forward_detached(&sa_next),
                    || targets[1].forward_detached(&sa_next),
                )?;
                let y = soft_target(
                    &batch.reward,
                    &batch.done,
                    &discount,
                    &p_next,
                    &q1?.minimum(&q2?)?,
                    &logp_d_next,
                    &logp_c_next,
                    ac,
                    ad,
                )?
                .detach();
                for (loss, q) in critic_steps_split(&self.critics, &mut self.opt_critics, split, |_, critic| {
                    let q = critic.forward(&sa)?.gather(&idx, 1)?.squeeze(1)?;
                    let loss = (q.clone() - &y)?.sqr()?.mean_all()?;
                    Ok((loss, q))
                })? {
                    critic_loss += loss;
                    q_mean += q / 2.0;
                }
            }
            CriticKind::Ensemble { .. } => {
                // each head bootstraps from its own target on its own half
                // of the data (mask bit j of each transition)
                let k = self.critics.len();
                let targets = &self.targets;
                for (loss, q) in critic_steps_split(&self.critics, &mut self.opt_critics, split, |j, critic| {
                    let qt = targets[j].forward_detached(&sa_next)?;
                    let y = soft_target(
                        &batch.reward,
                        &batch.done,
                        &discount,
                        &p_next,
                        &qt,
                        &logp_d_next,
                        &logp_c_next,
                        ac,
                        ad,
                    )?
                    .detach();
                    let m = batch.mask.narrow(1, j % 8, 1)?.squeeze(1)?;
                    let q = critic.forward(&sa)?.gather(&idx, 1)?.squeeze(1)?;
                    Ok((masked_mse(&q, &y, &m)?, q))
                })? {
                    critic_loss += loss / k as f64;
                    q_mean += q / k as f64;
                }
            }
            CriticKind::Quantile { n: nq } => {
                // η' drawn from π_d(·|s'), the target quantiles of both
                // target critics at (s', a', η'), elementwise minimum, and
                // both entropy terms subtracted from every quantile
                let p1 = p_next.narrow(1, 1, 1)?.squeeze(1)?.to_vec1::<f32>()?;
                let eta: Vec<u32> = eta_draws.iter().zip(&p1).map(|(u, p)| (*u < *p) as u32).collect();
                let eta_idx = Tensor::from_vec(eta, (n, 1), &dev)?;
                let pick = |z: Tensor| -> Result<Tensor> {
                    // [b, 2, n] → [b, n] at η
                    let gi = eta_idx.unsqueeze(2)?.broadcast_as((n, 1, nq))?.contiguous()?;
                    z.gather(&gi, 1)?.squeeze(1)
                };
                let targets = &self.targets;
                let (z1, z2) = both(
                    split,
                    || Agent::quantiles(&targets[0], &sa_next, nq, Mlp::forward_detached),
                    || Agent::quantiles(&targets[1], &sa_next, nq, Mlp::forward_detached),
                )?;
                let zmin = pick(z1?)?.minimum(&pick(z2?)?)?;
                let lp_eta = logp_d_next.gather(&eta_idx, 1)?.squeeze(1)?;
                let entropy = ((lp_eta * ad)? + (&logp_c_next * ac)?)?;
                let not_done = (batch.done.neg()? + 1.0)?;
                let next = zmin.broadcast_sub(&entropy.unsqueeze(1)?)?;
                let y = batch
                    .reward
                    .unsqueeze(1)?
                    .broadcast_add(&next.broadcast_mul(&discount.factor(&not_done)?.unsqueeze(1)?)?)?
                    .detach();
                let gi = idx.unsqueeze(2)?.broadcast_as((n, 1, nq))?.contiguous()?;
                let kappa = self.config.huber_kappa;
                for (loss, q) in critic_steps_split(&self.critics, &mut self.opt_critics, split, |_, critic| {
                    let z = Agent::quantiles(critic, &sa, nq, Mlp::forward)?
                        .gather(&gi, 1)?
                        .squeeze(1)?;
                    Ok((quantile_huber_loss(&z, &y, kappa)?, z))
                })? {
                    critic_loss += loss;
                    q_mean += q / 2.0;
                }
            }
        }
        // ---- actor, eq. (9), through critics held constant
        let sa_new = Tensor::cat(&[&batch.obs, &a_new], 1)?;
        let critics = &self.critics;
        let value = match self.kind {
            CriticKind::Twin => {
                let (v1, v2) = Mlp::frozen_pair(&critics[0], &critics[1], &sa_new, split)?;
                v1.minimum(&v2)?
            }
            CriticKind::Ensemble { .. } => {
                let heads = map_split(critics.len(), split, |j| critics[j].forward_frozen(&sa_new))?;
                ensemble_stats(&heads)?.0
            }
            CriticKind::Quantile { n: nq } => {
                // CVaR_α: the mean of the lowest ⌈αn⌉ quantiles (output i
                // is trained to be the τ_i quantile), of the two critics' mean
                let k = cvar_count(nq, self.config.cvar_alpha);
                let (z1, z2) = Mlp::frozen_pair(&critics[0], &critics[1], &sa_new, split)?;
                let b = z1.dim(0)?;
                let z = ((z1.reshape((b, 2, nq))? + z2.reshape((b, 2, nq))?)? * 0.5)?;
                z.narrow(2, 0, k)?.mean(2)?
            }
        };
        let per = ((&p_d * ((&logp_d * ad)? - value)?)?.sum(D::Minus1)? + (&logp_c * ac)?)?;
        let actor_loss = per.mean_all()?;
        // ---- the actor's step, and the targets' Polyak step (Algorithm
        // 1, line 16), which reads only the critics, already stepped
        let (opt_actor, targets, tau) = (&mut self.opt_actor, &self.targets, self.config.tau);
        let (stepped, averaged) = both(
            split,
            || opt_actor.backward_step(&actor_loss),
            || -> Result<()> {
                for (t, c) in targets.iter().zip(critics) {
                    t.polyak_from(c, tau)?;
                }
                Ok(())
            },
        )?;
        stepped?;
        averaged?;
        // ---- temperatures, eq. (11)
        let entropy_c = -(logp_c.mean_all()?.to_scalar::<f32>()? as f64);
        let entropy_d = -((p_d * logp_d)?.sum(D::Minus1)?.mean_all()?.to_scalar::<f32>()? as f64);
        self.log_alpha_c
            .descend(temperature_grad(entropy_c, self.config.target_entropy_c));
        self.log_alpha_d
            .descend(temperature_grad(entropy_d, self.config.target_entropy_d));
        self.updates += 1;
        Ok(Losses {
            critic: critic_loss,
            actor: actor_loss.to_scalar::<f32>()? as f64,
            alpha_c: self.alpha_c(),
            alpha_d: self.alpha_d(),
            entropy_c,
            entropy_d,
            q_mean,
        })
    }

    /// Every tensor of the learner (weights, targets, Adam moments), for a
    /// checkpoint.
    pub fn named(&self) -> Vec<(String, Tensor)> {
        let mut v = self.actor.named("actor");
        for (j, (c, t)) in self.critics.iter().zip(&self.targets).enumerate() {
            v.extend(c.named(&format!("q{}", j + 1)));
            v.extend(t.named(&format!("q{}_target", j + 1)));
        }
        v.extend(self.opt_actor.named("adam_actor"));
        for (j, o) in self.opt_critics.iter().enumerate() {
            v.extend(o.named(&format!("adam_q{}", j + 1)));
        }
        v
    }

    /// Restores what [`Agent::named`] wrote (the optimisers' step counts
    /// and temperatures come from the checkpoint's JSON).
    pub fn load_named(&mut self, t: &HashMap<String, Tensor>, state: &AgentState) -> Result<()> {
        let mut nets: Vec<(String, &Mlp)> = vec![("actor".into(), &self.actor)];
        for (j, (c, tg)) in self.critics.iter().zip(&self.targets).enumerate() {
            nets.push((format!("q{}", j + 1), c));
            nets.push((format!("q{}_target", j + 1), tg));
        }
        for (name, mlp) in nets {
            let loaded = Mlp::from_named(&name, t)?;
            if loaded.vars().len() != mlp.vars().len()
                || loaded.vars().iter().zip(mlp.vars()).any(|(a, b)| a.dims() != b.dims())
            {
                candle_core::bail!("checkpoint network `{name}` has another architecture");
            }
            mlp.copy_from(&loaded)?;
        }
        self.opt_actor.load_named("adam_actor", t, state.adam_step)?;
        for (j, o) in self.opt_critics.iter_mut().enumerate() {
            o.load_named(&format!("adam_q{}", j + 1), t, state.adam_step)?;
        }
        self.log_alpha_c = state.log_alpha_c.clone();
        self.log_alpha_d = state.log_alpha_d.clone();
        self.updates = state.updates;
        Ok(())
    }

    /// The scalars of a checkpoint.
    pub fn state(&self) -> AgentState {
        AgentState {
            adam_step: self.opt_actor.step,
            log_alpha_c: self.log_alpha_c.clone(),
            log_alpha_d: self.log_alpha_d.clone(),
            updates: self.updates,
        }
    }

    /// A stochastic action for one observation (training): (a_c, η). With
    /// an ensemble, `ucb_candidates` actions are drawn and the one with the
    /// highest mean + β·std of the heads' Q at its η is taken (SUNRISE's
    /// UCB exploration: the heads' disagreement guides exploration).
    pub fn explore(&self, obs: &[f32], rng: &mut impl Rng) -> Result<([f32; 2], bool)> {
        let x = Tensor::from_slice(obs, (1, obs.len()), &Device::Cpu)?;
        let h = self.head(&x, true, false)?;
        let mu = h.mu.flatten_all()?.to_vec1::<f32>()?;
        let ls = h.log_std.flatten_all()?.to_vec1::<f32>()?;
        let pd = h.logp_d.exp()?.flatten_all()?.to_vec1::<f32>()?;
        let draw = |rng: &mut dyn rand::RngCore| {
            let mut a = [0f32; 2];
            for k in 0..2 {
                let e: f32 = StandardNormal.sample(rng);
                a[k] = (mu[k] + ls[k].exp() * e).tanh();
            }
            let exact = rng.random::<f32>() < pd.get(1).copied().unwrap_or(0.0);
            (a, exact)
        };
        let CriticKind::Ensemble { .. } = self.kind else {
            return Ok(draw(rng));
        };
        let m = self.config.ucb_candidates.max(1);
        let cands: Vec<([f32; 2], bool)> = (0..m).map(|_| draw(rng)).collect();
        let mut sa = Vec::with_capacity(m * (obs.len() + 2));
        for (a, _) in &cands {
            sa.extend_from_slice(obs);
            sa.extend_from_slice(a);
        }
        let sa = Tensor::from_vec(sa, (m, obs.len() + 2), &Device::Cpu)?;
        let heads = self
            .critics
            .iter()
            .map(|c| c.forward_detached(&sa))
            .collect::<Result<Vec<_>>>()?;
        let (mean, std) = ensemble_stats(&heads)?;
        let ucb = (mean + (std * self.config.ucb_beta)?)?.to_vec2::<f32>()?;
        let mut best = 0;
        let mut best_v = f32::NEG_INFINITY;
        for (i, (_, exact)) in cands.iter().enumerate() {
            let v = ucb[i][*exact as usize];
            if v > best_v {
                best_v = v;
                best = i;
            }
        }
        Ok(cands[best])
    }
}

/// Mean of (q − y)² over the transitions whose mask is 1.
pub fn masked_mse(q: &Tensor, y: &Tensor, mask: &Tensor) -> Result<Tensor> {
    let count = (mask.sum_all()? + 1e-6)?;
    ((q - y)?.sqr()? * mask)?.sum_all()?.broadcast_div(&count)
}

/// The scalar part of a learner's checkpoint.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct AgentState {
    pub adam_step: u64,
    pub log_alpha_c: ScalarAdam,
    pub log_alpha_d: ScalarAdam,
    pub updates: u64,
}

/// The least critic size (weights) at which an update runs its
/// independent parts on two threads ([`parallel_update`]). Measured on two
/// cores (`cargo bench --bench sac -- update`, `RAYON_NUM_THREADS=1`): in
/// session 34, with only the critics' steps split, a 128-128 critic (22 k
/// weights) updated in 5.9 ms split against 5.6 in one thread; in session
/// 35, with the actor's passes, the targets' and the frozen critics' passes
/// and the Polyak step split too (and the in-place optimiser), 3.18 ms
/// against 3.51, and 7.5 ms at 256-256 (77 k). A 64-64 critic (7 k) stays
/// on one thread.
const PARALLEL_CRITIC_WEIGHTS: usize = 10_000;

/// Whether an update of these critics runs its independent parts on two
/// threads: a machine with two or more cores, and critics of at least
/// [`PARALLEL_CRITIC_WEIGHTS`] weights.
fn parallel_update(critics: &[Mlp]) -> bool {
    // asked once: `available_parallelism` reads the cgroup quota files on
    // every call, which was 1.7 % of a training run's time when asked per
    // update (perf, session 35)
    static TWO_CORES: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let two_cores = *TWO_CORES.get_or_init(|| std::thread::available_parallelism().is_ok_and(|n| n.get() >= 2));
    let weights: usize = critics
        .first()
        .map_or(0, |c| c.vars().iter().map(|v| v.elem_count()).sum());
    two_cores && weights >= PARALLEL_CRITIC_WEIGHTS
}

/// `f(0), …, f(n − 1)` in index order, the odd indices on a second thread
/// when `split` (as [`both`]).
fn map_split<T: Send>(n: usize, split: bool, f: impl Fn(usize) -> Result<T> + Sync) -> Result<Vec<T>> {
    let part = |parity: usize| -> Result<Vec<T>> { (parity..n).step_by(2).map(&f).collect() };
    let (even, odd) = both(split, || part(0), || part(1))?;
    let (mut even, mut odd) = (even?.into_iter(), odd?.into_iter());
    let mut out = Vec::with_capacity(n);
    for j in 0..n {
        let next = if j % 2 == 0 { even.next() } else { odd.next() };
        out.extend(next);
    }
    Ok(out)
}

/// One gradient step of each critic: `step(j, critic)` builds critic j's
/// loss and the values it judges, then its backward pass and Adam step run
/// (eq. (8)). Returns (loss, mean value) per critic, in index order.
///
/// The critics' steps share no tensor that any of them writes (each loss
/// reaches only its own critic's weights, and each critic has its own
/// optimiser), so when `split` the odd-numbered critics step on a second
/// thread while the even-numbered ones step on this one. Each critic's
/// arithmetic is the same either way, so the weights are bit for bit
/// those of the one-thread order; only the wall time changes.
fn critic_steps_split<F>(critics: &[Mlp], opts: &mut [Adam], split: bool, step: F) -> Result<Vec<(f64, f64)>>
where
    F: Fn(usize, &Mlp) -> Result<(Tensor, Tensor)> + Sync,
{
    let one = |j: usize, opt: &mut Adam| -> Result<(f64, f64)> {
        let (loss, q) = step(j, &critics[j])?;
        let out = (
            loss.to_scalar::<f32>()? as f64,
            q.mean_all()?.to_scalar::<f32>()? as f64,
        );
        opt.backward_step(&loss)?;
        Ok(out)
    };
    if !split || critics.len() < 2 {
        return opts.iter_mut().enumerate().map(|(j, o)| one(j, o)).collect();
    }
    let (mut even, mut odd): (Vec<_>, Vec<_>) = opts.iter_mut().enumerate().partition(|(j, _)| j % 2 == 0);
    let run = |part: &mut Vec<(usize, &mut Adam)>| -> Result<Vec<(usize, (f64, f64))>> {
        part.iter_mut().map(|(j, o)| Ok((*j, one(*j, o)?))).collect()
    };
    let (a, b) = both(true, || run(&mut even), || run(&mut odd))?;
    let mut all = a?;
    all.extend(b?);
    all.sort_by_key(|(j, _)| *j);
    Ok(all.into_iter().map(|(_, v)| v).collect())
}

/// The probability of an exact fix in actor outputs: softmax of the two
/// η logits.
pub fn p_exact(out: &[f32]) -> f64 {
    let g = |i: usize| out.get(i).copied().unwrap_or(0.0) as f64;
    let d = g(4) - g(5);
    // ±∞ give 0 and 1; a NaN logit never asks for a fix
    if d.is_nan() { 0.0 } else { 1.0 / (1.0 + d.exp()) }
}

/// The deterministic decision of a trained actor's outputs (`[μ, log σ,
/// logits]`): a_c = tanh(μ), η = the likelier value.
pub fn greedy(out: &[f32]) -> ([f32; 2], bool) {
    let g = |i: usize| out.get(i).copied().unwrap_or(0.0);
    ([g(0).tanh(), g(1).tanh()], g(5) > g(4))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::replay::Replay;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn t1(v: &[f32]) -> Tensor {
        Tensor::from_slice(v, v.len(), &Device::Cpu).unwrap()
    }
    fn t2(v: &[f32], r: usize) -> Tensor {
        Tensor::from_slice(v, (r, v.len() / r), &Device::Cpu).unwrap()
    }

    #[test]
    fn bellman_target_by_hand() {
        // two transitions; the second is terminal
        let reward = t1(&[1.0, -2.0]);
        let done = t1(&[0.0, 1.0]);
        let p = t2(&[0.25, 0.75, 0.5, 0.5], 2);
        let q = t2(&[10.0, 4.0, 7.0, 9.0], 2);
        let lpd = t2(&[0.25f32.ln(), 0.75f32.ln(), 0.5f32.ln(), 0.5f32.ln()], 2);
        let lpc = t1(&[-1.5, 0.3]);
        let (gamma, ac, ad) = (0.9, 0.2, 0.1);
        let y = soft_target(&reward, &done, &Discount::OneStep(gamma), &p, &q, &lpd, &lpc, ac, ad)
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        let v0 = 0.25 * (10.0 - 0.1 * 0.25f64.ln()) + 0.75 * (4.0 - 0.1 * 0.75f64.ln()) - 0.2 * -1.5;
        let want0 = 1.0 + 0.9 * v0;
        assert!((y[0] as f64 - want0).abs() < 1e-4, "{} vs {want0}", y[0]);
        // done: no bootstrap, whatever the next values are
        assert!((y[1] - -2.0).abs() < 1e-6);
        // an n-step transition over k = 3 steps bootstraps with γ³; k = 1
        // gives the one-step target again
        let with_steps = |k: &[f32]| {
            let steps = t1(k);
            soft_target(
                &reward,
                &done,
                &Discount::Steps { gamma, steps: &steps },
                &p,
                &q,
                &lpd,
                &lpc,
                ac,
                ad,
            )
            .unwrap()
            .to_vec1::<f32>()
            .unwrap()
        };
        let y3 = with_steps(&[3.0, 1.0]);
        let want3 = 1.0 + 0.9f64.powi(3) * v0;
        assert!((y3[0] as f64 - want3).abs() < 1e-4, "{} vs {want3}", y3[0]);
        assert!((y3[1] - -2.0).abs() < 1e-6);
        let y1 = with_steps(&[1.0, 1.0]);
        assert!((y1[0] - y[0]).abs() < 1e-4);
    }

    #[test]
    fn tanh_log_prob_matches_a_sampled_density() {
        // 1-D: the density of a = tanh(μ + σε) at a few points, counted
        // from samples, against exp of the analytic log-probability
        let (mu, ls) = (0.4f64, -0.3f64);
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let n = 400_000;
        let samples: Vec<f64> = (0..n)
            .map(|_| {
                let e: f64 = StandardNormal.sample(&mut rng);
                (mu + ls.exp() * e).tanh()
            })
            .collect();
        for a0 in [-0.5f64, 0.0, 0.3, 0.8, 0.95] {
            let h = 0.01;
            let count = samples.iter().filter(|a| (**a - a0).abs() < h).count();
            let empirical = count as f64 / n as f64 / (2.0 * h);
            let z = a0.atanh();
            let lp = squashed_log_prob(&t2(&[mu as f32], 1), &t2(&[ls as f32], 1), &t2(&[z as f32], 1))
                .unwrap()
                .to_vec1::<f32>()
                .unwrap()[0] as f64;
            let analytic = lp.exp();
            assert!(
                (empirical - analytic).abs() < 0.05 * analytic.max(0.2),
                "a = {a0}: sampled {empirical:.4} vs analytic {analytic:.4}"
            );
        }
        // the correction itself is stable far out in the tail
        let lp = squashed_log_prob(&t2(&[0.0], 1), &t2(&[0.0], 1), &t2(&[30.0], 1))
            .unwrap()
            .to_vec1::<f32>()
            .unwrap()[0];
        assert!(lp.is_finite());
    }

    #[test]
    fn temperature_rises_when_entropy_is_below_target() {
        // entropy below target: the gradient in log α is negative, so a
        // descent step raises α
        assert!(temperature_grad(-3.0, -2.0) < 0.0);
        let mut a = ScalarAdam::new(0.1f64.ln(), 0.01);
        for _ in 0..10 {
            a.descend(temperature_grad(-3.0, -2.0));
        }
        assert!(a.value.exp() > 0.1);
        let mut b = ScalarAdam::new(0.1f64.ln(), 0.01);
        for _ in 0..10 {
            b.descend(temperature_grad(0.5, 0.15));
        }
        assert!(b.value.exp() < 0.1);
    }

    #[test]
    fn action_mapping() {
        let a = action_of([-1.0, 0.0], false, 1.0, 0.5);
        assert!(a.throttle.abs() < 1e-9);
        assert!((a.heading - 1.5).abs() < 1e-9);
        let b = action_of([1.0, 1.0], true, 0.0, 0.0);
        assert!((b.throttle - THROTTLE_MAX).abs() < 1e-9);
        assert!((b.heading - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
        assert!(b.exact_fix);
        assert!(greedy(&[0.0, 0.0, 0.0, 0.0, 1.0, 2.0]).1);
        assert!(!greedy(&[0.0, 0.0, 0.0, 0.0, 2.0, 1.0]).1);
    }

    #[test]
    fn quantile_huber_loss_by_hand() {
        // one quantile (τ = 0.5), target 1 above it: u = 1 ≤ κ, Huber 0.5,
        // weight |0.5 − 0| → 0.25
        let l = quantile_huber_loss(&t2(&[0.0], 1), &t2(&[1.0], 1), 1.0)
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!((l - 0.25).abs() < 1e-6, "{l}");
        // two quantiles (τ = 0.25, 0.75) at 0, target 3 below (u = −3 > κ):
        // Huber = κ(|u| − κ/2) = 2.5; weights |0.25 − 1| and |0.75 − 1|
        let l = quantile_huber_loss(&t2(&[0.0, 0.0], 1), &t2(&[-3.0], 1), 1.0)
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!((l - (0.75 * 2.5 + 0.25 * 2.5)).abs() < 1e-5, "{l}");
        // the loss is smallest when each output sits at its quantile of the
        // target samples: for samples 0..100, τ = 0.25/0.75 → 25/75
        let samples: Vec<f32> = (0..100).map(|v| v as f32).collect();
        let at = |a: f32, b: f32| {
            quantile_huber_loss(&t2(&[a, b], 1), &t2(&samples, 1), 1.0)
                .unwrap()
                .to_scalar::<f32>()
                .unwrap()
        };
        let best = at(24.5, 74.5);
        for (a, b) in [(20.0, 74.5), (30.0, 74.5), (24.5, 60.0), (24.5, 90.0), (50.0, 50.0)] {
            assert!(at(a, b) > best, "({a}, {b})");
        }
    }

    #[test]
    fn cvar_of_known_distributions() {
        // U[0, 1]: CVaR_0.1 = 0.05
        let n = 1000;
        let u: Vec<f32> = (0..n).map(|i| (2 * i + 1) as f32 / (2 * n) as f32).collect();
        assert!((cvar_of_quantiles(&u, 0.1) - 0.05).abs() < 1e-3);
        // N(0, 1): CVaR_0.1 = −φ(Φ⁻¹(0.1))/0.1 = −1.7550
        let normal: Vec<f32> = u.iter().map(|t| inverse_normal(*t as f64) as f32).collect();
        assert!((cvar_of_quantiles(&normal, 0.1) + 1.755).abs() < 0.01);
        // α = 1 is the mean
        assert!(cvar_of_quantiles(&normal, 1.0).abs() < 1e-3);
    }

    /// Φ⁻¹ by bisection on erf (test helper).
    fn inverse_normal(p: f64) -> f64 {
        let cdf = |x: f64| 0.5 * (1.0 + erf(x / std::f64::consts::SQRT_2));
        let (mut lo, mut hi) = (-10.0, 10.0);
        for _ in 0..100 {
            let mid = 0.5 * (lo + hi);
            if cdf(mid) < p { lo = mid } else { hi = mid }
        }
        0.5 * (lo + hi)
    }

    fn erf(x: f64) -> f64 {
        // Abramowitz–Stegun 7.1.26 is too coarse here; integrate instead
        let n = 2000;
        let h = x / n as f64;
        let mut s = 0.0;
        for i in 0..n {
            let t = (i as f64 + 0.5) * h;
            s += (-t * t).exp();
        }
        s * h * 2.0 / std::f64::consts::PI.sqrt()
    }

    #[test]
    fn bootstrap_masks_and_ensemble_disagreement() {
        // equal heads disagree by 0; different heads by their spread
        let a = t2(&[1.0, 2.0], 1);
        let (mean, std) = ensemble_stats(&[a.clone(), a.clone(), a.clone()]).unwrap();
        assert_eq!(mean.to_vec2::<f32>().unwrap(), vec![vec![1.0, 2.0]]);
        assert!(std.to_vec2::<f32>().unwrap()[0].iter().all(|s| *s < 1e-5));
        let (mean, std) = ensemble_stats(&[t2(&[0.0, 0.0], 1), t2(&[2.0, 4.0], 1)]).unwrap();
        assert_eq!(mean.to_vec2::<f32>().unwrap(), vec![vec![1.0, 2.0]]);
        let sd = std.to_vec2::<f32>().unwrap();
        assert!((sd[0][0] - 1.0).abs() < 1e-4 && (sd[0][1] - 2.0).abs() < 1e-4);
        // a masked-out transition does not move a head: only the masked-in
        // squared errors count
        let q = t1(&[1.0, 5.0, 2.0]);
        let y = t1(&[0.0, 0.0, 0.0]);
        let m = t1(&[1.0, 0.0, 1.0]);
        let l = masked_mse(&q, &y, &m).unwrap().to_scalar::<f32>().unwrap();
        assert!((l - 2.5).abs() < 1e-4, "{l}");
        // the replay's masks come back bit by bit
        let mut r = Replay::new(1, 4);
        r.push_masked(&[0.0], [0.0, 0.0], false, 0.0, &[0.0], false, 0b0000_0101);
        let b = r.batch(&[0]).unwrap();
        assert_eq!(
            b.mask.to_vec2::<f32>().unwrap()[0],
            vec![1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        );
    }

    #[test]
    fn ensemble_and_quantile_learners_fit_the_bandit() {
        for algo in [Algo::BSac, Algo::Cvar] {
            let mut rng = ChaCha8Rng::seed_from_u64(12);
            let cfg = SacConfig {
                hidden: vec![32, 32],
                batch: 64,
                lr_actor: 3e-3,
                lr_critic: 3e-3,
                ..SacConfig::default()
            };
            let kind = algo.critics(&cfg);
            let mut agent = Agent::with_critics(cfg, kind, 1, &mut rng).unwrap();
            let mut replay = Replay::new(1, 2000);
            for i in 0..1000 {
                let exact = i % 2 == 0;
                let a = [rng.random_range(-1.0..1.0f32), rng.random_range(-1.0..1.0f32)];
                let mask = rng.random::<u8>();
                replay.push_masked(&[1.0], a, exact, if exact { 1.0 } else { 0.0 }, &[1.0], true, mask);
            }
            for _ in 0..300 {
                let b = replay.sample(64, &mut rng).unwrap();
                agent.update(&b, &mut rng).unwrap();
            }
            let out = agent.actor.to_fast().unwrap().forward(&[1.0]);
            assert!(greedy(&out).1, "{algo:?} should prefer the rewarded η: {out:?}");
            let (a, _) = agent.explore(&[1.0], &mut rng).unwrap();
            assert!(a.iter().all(|v| v.abs() <= 1.0));
        }
    }

    /// The critics' steps on two threads train the same weights, bit for
    /// bit, as in index order, and report the same losses.
    #[test]
    fn critic_steps_on_two_threads_equal_the_serial_order() {
        let make = || {
            let mut rng = ChaCha8Rng::seed_from_u64(7);
            let critics: Vec<Mlp> = (0..4).map(|_| Mlp::new(&[5, 16, 16, 2], &mut rng).unwrap()).collect();
            let opts: Vec<Adam> = critics.iter().map(|c| Adam::for_mlp(c, 1e-2).unwrap()).collect();
            (critics, opts)
        };
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let x: Vec<f32> = (0..40).map(|_| rng.random::<f32>()).collect();
        let x = Tensor::from_vec(x, (8, 5), &Device::Cpu).unwrap();
        let y: Vec<f32> = (0..8).map(|_| rng.random::<f32>()).collect();
        let y = Tensor::from_vec(y, 8, &Device::Cpu).unwrap();
        let step = |j: usize, c: &Mlp| -> Result<(Tensor, Tensor)> {
            let q = c.forward(&x)?.narrow(1, j % 2, 1)?.squeeze(1)?;
            Ok(((q.clone() - &y)?.sqr()?.mean_all()?, q))
        };
        let (ca, mut oa) = make();
        let (cb, mut ob) = make();
        for _ in 0..3 {
            let a = critic_steps_split(&ca, &mut oa, false, step).unwrap();
            let b = critic_steps_split(&cb, &mut ob, true, step).unwrap();
            assert_eq!(a.len(), 4);
            assert_eq!(a, b);
        }
        let bits = |m: &Mlp| -> Vec<u32> { m.vars().iter().flat_map(|v| crate::policy::nn::bits(v)).collect() };
        for (a, b) in ca.iter().zip(&cb) {
            assert_eq!(bits(a), bits(b));
        }
        // and they trained: each critic moved from its start
        let (start, _) = make();
        for (a, s0) in ca.iter().zip(&start) {
            assert_ne!(bits(a), bits(s0));
        }
    }

    /// A whole update with its passes on two threads leaves every weight,
    /// target, moment and temperature bit for bit where the one-thread
    /// order leaves it, for each critic kind (twin, ensemble, quantile).
    #[test]
    fn updates_on_two_threads_equal_the_one_thread_order() {
        for kind in [
            CriticKind::Twin,
            CriticKind::Ensemble { k: 3 },
            CriticKind::Quantile { n: 8 },
        ] {
            let cfg = SacConfig {
                hidden: vec![16, 16],
                batch: 32,
                ..SacConfig::default()
            };
            let make = || Agent::with_critics(cfg.clone(), kind, 4, &mut ChaCha8Rng::seed_from_u64(21)).unwrap();
            let mut data_rng = ChaCha8Rng::seed_from_u64(22);
            let mut replay = Replay::new(4, 500);
            for _ in 0..300 {
                let mut o = [0f32; 4];
                o.iter_mut().for_each(|v| *v = data_rng.random_range(-1.0..1.0));
                let a = [data_rng.random_range(-1.0..1.0f32), data_rng.random_range(-1.0..1.0f32)];
                let exact = data_rng.random::<bool>();
                replay.push(
                    &o,
                    a,
                    exact,
                    data_rng.random_range(-1.0..1.0),
                    &o,
                    data_rng.random::<f32>() < 0.1,
                );
            }
            let (mut one, mut two) = (make(), make());
            let (mut r1, mut r2) = (ChaCha8Rng::seed_from_u64(23), ChaCha8Rng::seed_from_u64(23));
            for _ in 0..4 {
                let b = replay.sample(32, &mut data_rng).unwrap();
                let l1 = one.update_split(&b, &mut r1, false).unwrap();
                let l2 = two.update_split(&b, &mut r2, true).unwrap();
                assert_eq!(format!("{l1:?}"), format!("{l2:?}"), "{kind:?}");
            }
            let state = |a: &Agent| -> Vec<(String, Vec<u32>)> {
                a.named()
                    .iter()
                    .map(|(k, t)| (k.clone(), crate::policy::nn::bits(t)))
                    .collect()
            };
            assert_eq!(state(&one), state(&two), "{kind:?}");
            assert_eq!(one.log_alpha_c.value.to_bits(), two.log_alpha_c.value.to_bits());
            // and the update did something
            assert_ne!(state(&one), state(&make()), "{kind:?}");
        }
    }

    #[test]
    fn updates_fit_a_one_step_bandit() {
        // s is one constant feature; every transition is terminal with
        // reward 1 when η = exact, else 0. The critic must learn
        // Q(·, exact) ≈ 1 > Q(·, noisy) ≈ 0 and the actor must prefer exact.
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let cfg = SacConfig {
            hidden: vec![32, 32],
            batch: 64,
            lr_actor: 3e-3,
            lr_critic: 3e-3,
            ..SacConfig::default()
        };
        let mut agent = Agent::new(cfg, 1, &mut rng).unwrap();
        let mut replay = Replay::new(1, 2000);
        for i in 0..1000 {
            let exact = i % 2 == 0;
            let a = [rng.random_range(-1.0..1.0f32), rng.random_range(-1.0..1.0f32)];
            replay.push(&[1.0], a, exact, if exact { 1.0 } else { 0.0 }, &[1.0], true);
        }
        for _ in 0..300 {
            let b = replay.sample(64, &mut rng).unwrap();
            agent.update(&b, &mut rng).unwrap();
        }
        let sa = Tensor::from_slice(&[1.0f32, 0.0, 0.0], (1, 3), &Device::Cpu).unwrap();
        let q = agent.critics[0]
            .forward(&sa)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        assert!((q[1] - 1.0).abs() < 0.2 && q[0].abs() < 0.2, "{q:?}");
        let out = agent.actor.to_fast().unwrap().forward(&[1.0]);
        assert!(greedy(&out).1, "actor should prefer the rewarded η: {out:?}");
    }
}
