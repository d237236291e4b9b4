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

use super::nn::{Adam, Mlp};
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
}

impl Algo {
    pub const ALL: [Algo; 3] = [Algo::GSac, Algo::Sac, Algo::SacP];

    pub fn as_str(self) -> &'static str {
        match self {
            Algo::GSac => "g-sac",
            Algo::Sac => "sac",
            Algo::SacP => "sac-p",
        }
    }

    pub fn parse(s: &str) -> Option<Algo> {
        Algo::ALL.into_iter().find(|a| a.as_str() == s)
    }

    /// What the method may see.
    pub fn variant(self) -> ObsVariant {
        match self {
            Algo::GSac => ObsVariant::Guided,
            Algo::Sac => ObsVariant::StateOnly,
            Algo::SacP => ObsVariant::WithUncertainty,
        }
    }
}

/// Every hyperparameter of the SAC family, in one place.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SacConfig {
    /// Hidden layer widths of the actor and of each critic.
    pub hidden: Vec<usize>,
    /// Discount γ.
    pub gamma: f64,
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
}

impl Default for SacConfig {
    fn default() -> Self {
        SacConfig {
            hidden: vec![256, 256],
            gamma: 0.99,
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

/// Eq. (7)–(8): the soft Bellman target for a batch. `p_next` and
/// `logp_d_next` are `[batch, 2]` (π_d at s'), `q_next_min` is
/// min_j Q̄_j(s', a_c', ·) `[batch, 2]`, `logp_c_next` is `[batch]`,
/// `reward` and `done` are `[batch]`.
#[allow(clippy::too_many_arguments)]
pub fn soft_target(
    reward: &Tensor,
    done: &Tensor,
    gamma: f64,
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
    reward + (not_done * v_next)?.affine(gamma, 0.0)?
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

/// The G-SAC learner: actor, twin critics, their targets, temperatures.
pub struct Agent {
    pub config: SacConfig,
    pub obs_len: usize,
    pub actor: Mlp,
    pub critics: [Mlp; 2],
    pub targets: [Mlp; 2],
    pub opt_actor: Adam,
    pub opt_critics: [Adam; 2],
    pub log_alpha_c: ScalarAdam,
    pub log_alpha_d: ScalarAdam,
    pub updates: u64,
}

impl Agent {
    pub fn new(config: SacConfig, obs_len: usize, rng: &mut impl Rng) -> Result<Agent> {
        let mut sizes_a = vec![obs_len];
        sizes_a.extend(&config.hidden);
        sizes_a.push(ACTOR_OUT);
        let mut sizes_q = vec![obs_len + ACTION_DIM];
        sizes_q.extend(&config.hidden);
        sizes_q.push(2);
        let actor = Mlp::new(&sizes_a, rng)?;
        let critics = [Mlp::new(&sizes_q, rng)?, Mlp::new(&sizes_q, rng)?];
        let targets = [Mlp::new(&sizes_q, rng)?, Mlp::new(&sizes_q, rng)?];
        targets[0].copy_from(&critics[0])?;
        targets[1].copy_from(&critics[1])?;
        Ok(Agent {
            opt_actor: Adam::new(actor.vars(), config.lr_actor)?,
            opt_critics: [
                Adam::new(critics[0].vars(), config.lr_critic)?,
                Adam::new(critics[1].vars(), config.lr_critic)?,
            ],
            log_alpha_c: ScalarAdam::new(config.init_alpha_c.ln(), config.lr_alpha),
            log_alpha_d: ScalarAdam::new(config.init_alpha_d.ln(), config.lr_alpha),
            actor,
            critics,
            targets,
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

    fn head(&self, obs: &Tensor, detached: bool) -> Result<Head> {
        let out = if detached {
            self.actor.forward_detached(obs)?
        } else {
            self.actor.forward(obs)?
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
    fn sample(&self, obs: &Tensor, noise: &Tensor, detached: bool) -> Result<(Tensor, Tensor, Tensor, Tensor)> {
        let h = self.head(obs, detached)?;
        let z = (&h.mu + (h.log_std.exp()? * noise)?)?;
        let logp_c = squashed_log_prob(&h.mu, &h.log_std, &z)?;
        let p_d = h.logp_d.exp()?;
        Ok((z.tanh()?, logp_c, h.logp_d, p_d))
    }

    /// One gradient step of the critics, the actor and both temperatures
    /// on `batch` (Algorithm 1, lines 12–16); `rng` draws the
    /// reparameterisation noise, so updates are seeded too.
    pub fn update(&mut self, batch: &Batch, rng: &mut impl Rng) -> Result<Losses> {
        let n = batch.size;
        let dev = Device::Cpu;
        let noise = |rng: &mut dyn rand::RngCore| -> Result<Tensor> {
            let v: Vec<f32> = (0..n * ACTION_DIM).map(|_| StandardNormal.sample(rng)).collect();
            Tensor::from_vec(v, (n, ACTION_DIM), &dev)
        };
        let (ac, ad) = (self.alpha_c(), self.alpha_d());
        // ---- critics, eq. (7)–(8)
        let y = {
            let (a_next, logp_c_next, logp_d_next, p_next) =
                self.sample(&batch.next_obs, &noise(rng)?, true)?;
            let sa = Tensor::cat(&[&batch.next_obs, &a_next], 1)?;
            let q1 = self.targets[0].forward_detached(&sa)?;
            let q2 = self.targets[1].forward_detached(&sa)?;
            let qmin = q1.minimum(&q2)?;
            soft_target(
                &batch.reward,
                &batch.done,
                self.config.gamma,
                &p_next,
                &qmin,
                &logp_d_next,
                &logp_c_next,
                ac,
                ad,
            )?
            .detach()
        };
        let sa = Tensor::cat(&[&batch.obs, &batch.action], 1)?;
        let idx = batch.exact.unsqueeze(1)?;
        let mut critic_loss = 0.0;
        let mut q_mean = 0.0;
        for j in 0..2 {
            let q = self.critics[j].forward(&sa)?.gather(&idx, 1)?.squeeze(1)?;
            let loss = (q.clone() - &y)?.sqr()?.mean_all()?;
            critic_loss += loss.to_scalar::<f32>()? as f64;
            q_mean += q.mean_all()?.to_scalar::<f32>()? as f64 / 2.0;
            self.opt_critics[j].backward_step(&loss)?;
        }
        // ---- actor, eq. (9), through critics held constant
        let (a_new, logp_c, logp_d, p_d) = self.sample(&batch.obs, &noise(rng)?, false)?;
        let sa_new = Tensor::cat(&[&batch.obs, &a_new], 1)?;
        let qn = self.critics[0]
            .forward_detached(&sa_new)?
            .minimum(&self.critics[1].forward_detached(&sa_new)?)?;
        let per = ((&p_d * ((&logp_d * ad)? - qn)?)?.sum(D::Minus1)? + (&logp_c * ac)?)?;
        let actor_loss = per.mean_all()?;
        self.opt_actor.backward_step(&actor_loss)?;
        // ---- temperatures, eq. (11)
        let entropy_c = -(logp_c.mean_all()?.to_scalar::<f32>()? as f64);
        let entropy_d = -((p_d * logp_d)?.sum(D::Minus1)?.mean_all()?.to_scalar::<f32>()? as f64);
        self.log_alpha_c
            .descend(temperature_grad(entropy_c, self.config.target_entropy_c));
        self.log_alpha_d
            .descend(temperature_grad(entropy_d, self.config.target_entropy_d));
        // ---- targets
        self.targets[0].polyak_from(&self.critics[0], self.config.tau)?;
        self.targets[1].polyak_from(&self.critics[1], self.config.tau)?;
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
        v.extend(self.critics[0].named("q1"));
        v.extend(self.critics[1].named("q2"));
        v.extend(self.targets[0].named("q1_target"));
        v.extend(self.targets[1].named("q2_target"));
        v.extend(self.opt_actor.named("adam_actor"));
        v.extend(self.opt_critics[0].named("adam_q1"));
        v.extend(self.opt_critics[1].named("adam_q2"));
        v
    }

    /// Restores what [`Agent::named`] wrote (the optimisers' step counts
    /// and temperatures come from the checkpoint's JSON).
    pub fn load_named(&mut self, t: &HashMap<String, Tensor>, state: &AgentState) -> Result<()> {
        for (name, mlp) in [
            ("actor", &self.actor),
            ("q1", &self.critics[0]),
            ("q2", &self.critics[1]),
            ("q1_target", &self.targets[0]),
            ("q2_target", &self.targets[1]),
        ] {
            let loaded = Mlp::from_named(name, t)?;
            if loaded.vars().len() != mlp.vars().len()
                || loaded.vars().iter().zip(mlp.vars()).any(|(a, b)| a.dims() != b.dims())
            {
                candle_core::bail!("checkpoint network `{name}` has another architecture");
            }
            mlp.copy_from(&loaded)?;
        }
        self.opt_actor.load_named("adam_actor", t, state.adam_step)?;
        self.opt_critics[0].load_named("adam_q1", t, state.adam_step)?;
        self.opt_critics[1].load_named("adam_q2", t, state.adam_step)?;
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

    /// A stochastic action for one observation (training): (a_c, η).
    pub fn explore(&self, obs: &[f32], rng: &mut impl Rng) -> Result<([f32; 2], bool)> {
        let x = Tensor::from_slice(obs, (1, obs.len()), &Device::Cpu)?;
        let h = self.head(&x, true)?;
        let mu = h.mu.flatten_all()?.to_vec1::<f32>()?;
        let ls = h.log_std.flatten_all()?.to_vec1::<f32>()?;
        let pd = h.logp_d.exp()?.flatten_all()?.to_vec1::<f32>()?;
        let mut a = [0f32; 2];
        for k in 0..2 {
            let e: f32 = StandardNormal.sample(rng);
            a[k] = (mu[k] + ls[k].exp() * e).tanh();
        }
        let exact = rng.random::<f32>() < pd.get(1).copied().unwrap_or(0.0);
        Ok((a, exact))
    }
}

/// The scalar part of a learner's checkpoint.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct AgentState {
    pub adam_step: u64,
    pub log_alpha_c: ScalarAdam,
    pub log_alpha_d: ScalarAdam,
    pub updates: u64,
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
        let y = soft_target(&reward, &done, gamma, &p, &q, &lpd, &lpc, ac, ad)
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        let v0 = 0.25 * (10.0 - 0.1 * 0.25f64.ln()) + 0.75 * (4.0 - 0.1 * 0.75f64.ln()) - 0.2 * -1.5;
        let want0 = 1.0 + 0.9 * v0;
        assert!((y[0] as f64 - want0).abs() < 1e-4, "{} vs {want0}", y[0]);
        // done: no bootstrap, whatever the next values are
        assert!((y[1] - -2.0).abs() < 1e-6);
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
            let lp = squashed_log_prob(
                &t2(&[mu as f32], 1),
                &t2(&[ls as f32], 1),
                &t2(&[z as f32], 1),
            )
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
        assert_eq!(greedy(&[0.0, 0.0, 0.0, 0.0, 1.0, 2.0]).1, true);
        assert_eq!(greedy(&[0.0, 0.0, 0.0, 0.0, 2.0, 1.0]).1, false);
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
        let q = agent.critics[0].forward(&sa).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
        assert!((q[1] - 1.0).abs() < 0.2 && q[0].abs() < 0.2, "{q:?}");
        let out = agent.actor.to_fast().unwrap().forward(&[1.0]);
        assert!(greedy(&out).1, "actor should prefer the rewarded η: {out:?}");
    }
}
