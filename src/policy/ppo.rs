//! G-PPO (DESIGN §6, paper §V-B): PPO (Schulman et al. 2017) with the
//! clipped surrogate objective and generalised advantage estimation, on
//! the same augmented state as G-SAC (s̃ = [s, u, U^τ] + TSUM crop) and the
//! same hybrid action: a Gaussian for (λ, α) — squashed by tanh like
//! G-SAC's, so the shipped actor has G-SAC's output layout and is served
//! by the same [`super::learned::LearnedPolicy`] — and a two-way
//! categorical (a Bernoulli) for η.
//!
//! - GAE: δ_t = r_t + γ(1 − d_t) V(s_{t+1}) − V(s_t),
//!   A_t = δ_t + γλ(1 − e_t) A_{t+1}, with d_t terminal and e_t the end of
//!   an episode (terminal or truncated; a truncated step still bootstraps
//!   from V of its real next state) — [`gae`].
//! - L^CLIP = −E[min(ρ A, clip(ρ, 1 − ε, 1 + ε) A)], ρ = π/π_old over
//!   both parts of the action — [`clipped_surrogate`]; plus
//!   c_v (V − R)² − c_e H.
//!
//! Rollouts are whole episodes from the trainer's episode stream, stepped
//! through `exec::Session` exactly like the off-policy methods.

use super::nn::{Adam, Mlp};
use super::sac::{ACTION_DIM, ACTOR_OUT, squashed_log_prob};
use candle_core::{D, Device, Result, Tensor};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// Every hyperparameter of G-PPO.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PpoConfig {
    pub gamma: f64,
    pub gae_lambda: f64,
    /// Clip range ε.
    pub clip: f64,
    /// Environment steps per rollout (whole episodes, at least this many).
    pub rollout: usize,
    pub epochs: usize,
    pub minibatch: usize,
    pub lr: f64,
    /// Weights of the value loss and of the entropy bonus.
    pub vf_coef: f64,
    pub ent_coef: f64,
    pub log_std_min: f64,
    pub log_std_max: f64,
    pub reward_scale: f64,
}

impl Default for PpoConfig {
    fn default() -> Self {
        PpoConfig {
            gamma: 0.99,
            gae_lambda: 0.95,
            clip: 0.2,
            rollout: 2048,
            epochs: 10,
            minibatch: 256,
            lr: 3e-4,
            vf_coef: 0.5,
            ent_coef: 0.01,
            log_std_min: -5.0,
            log_std_max: 1.0,
            reward_scale: 0.1,
        }
    }
}

/// Advantages and returns by GAE. `values[t]` = V(s_t), `next_values[t]`
/// = V(s_{t+1}); `terminal[t]`: no bootstrap; `end[t]`: the episode ends
/// at t (terminal or truncated), so advantages do not flow across it.
pub fn gae(
    rewards: &[f32],
    values: &[f32],
    next_values: &[f32],
    terminal: &[bool],
    end: &[bool],
    gamma: f64,
    lambda: f64,
) -> (Vec<f32>, Vec<f32>) {
    let n = rewards.len();
    let mut adv = vec![0f32; n];
    let mut running = 0f64;
    for t in (0..n).rev() {
        let nv = if terminal[t] { 0.0 } else { next_values[t] as f64 };
        let delta = rewards[t] as f64 + gamma * nv - values[t] as f64;
        if end[t] {
            running = 0.0;
        }
        running = delta + gamma * lambda * running;
        adv[t] = running as f32;
    }
    let ret = adv.iter().zip(values).map(|(a, v)| a + v).collect();
    (adv, ret)
}

/// −mean(min(ρA, clip(ρ, 1 − ε, 1 + ε)A)) over a batch.
pub fn clipped_surrogate(ratio: &Tensor, adv: &Tensor, eps: f64) -> Result<Tensor> {
    let unclipped = (ratio * adv)?;
    let clipped = (ratio.clamp(1.0 - eps, 1.0 + eps)? * adv)?;
    unclipped.minimum(&clipped)?.mean_all()?.neg()
}

/// One stored decision of a rollout.
#[derive(Clone, Debug)]
pub struct Step {
    pub obs: Vec<f32>,
    /// Pre-tanh Gaussian sample (the log-probability is exact on it).
    pub z: [f32; 2],
    pub exact: bool,
    pub logp: f32,
    pub reward: f32,
    pub next_obs: Vec<f32>,
    pub terminal: bool,
    pub end: bool,
}

/// What one PPO update measured.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize)]
pub struct PpoLosses {
    pub policy: f64,
    pub value: f64,
    pub entropy: f64,
    pub clip_fraction: f64,
}

/// The G-PPO learner.
pub struct Ppo {
    pub config: PpoConfig,
    pub actor: Mlp,
    pub critic: Mlp,
    pub opt_actor: Adam,
    pub opt_critic: Adam,
}

impl Ppo {
    pub fn new(config: PpoConfig, obs_len: usize, hidden: &[usize], rng: &mut impl Rng) -> Result<Ppo> {
        let mut sa = vec![obs_len];
        sa.extend(hidden);
        sa.push(ACTOR_OUT);
        let mut sv = vec![obs_len];
        sv.extend(hidden);
        sv.push(1);
        let actor = Mlp::new(&sa, rng)?;
        let critic = Mlp::new(&sv, rng)?;
        Ok(Ppo {
            opt_actor: Adam::for_mlp(&actor, config.lr)?,
            opt_critic: Adam::for_mlp(&critic, config.lr)?,
            actor,
            critic,
            config,
        })
    }

    /// (μ, log σ, log π_d) of a batch.
    fn heads(&self, obs: &Tensor, detached: bool) -> Result<(Tensor, Tensor, Tensor)> {
        let out = if detached {
            self.actor.forward_detached(obs)?
        } else {
            self.actor.forward(obs)?
        };
        let mu = out.narrow(1, 0, 2)?;
        let (lo, hi) = (self.config.log_std_min, self.config.log_std_max);
        let log_std = out.narrow(1, 2, 2)?.tanh()?.affine((hi - lo) / 2.0, (hi + lo) / 2.0)?;
        let logp_d = candle_nn::ops::log_softmax(&out.narrow(1, 4, 2)?, D::Minus1)?;
        Ok((mu, log_std, logp_d))
    }

    /// Samples an action for one observation: (z, a = tanh z, η, log π).
    pub fn act(&self, obs: &[f32], rng: &mut impl Rng) -> Result<([f32; 2], [f32; 2], bool, f32)> {
        let x = Tensor::from_slice(obs, (1, obs.len()), &Device::Cpu)?;
        let (mu, ls, lpd) = self.heads(&x, true)?;
        let (mu, ls, lpd) = (
            mu.flatten_all()?.to_vec1::<f32>()?,
            ls.flatten_all()?.to_vec1::<f32>()?,
            lpd.flatten_all()?.to_vec1::<f32>()?,
        );
        let mut z = [0f32; 2];
        for k in 0..ACTION_DIM {
            let e: f32 = StandardNormal.sample(rng);
            z[k] = mu[k] + ls[k].exp() * e;
        }
        let exact = rng.random::<f32>() < lpd[1].exp();
        let zt = Tensor::from_slice(&z, (1, 2), &Device::Cpu)?;
        let mt = Tensor::from_slice(&mu[..2], (1, 2), &Device::Cpu)?;
        let lt = Tensor::from_slice(&ls[..2], (1, 2), &Device::Cpu)?;
        let lpc = squashed_log_prob(&mt, &lt, &zt)?.to_vec1::<f32>()?[0];
        Ok((z, [z[0].tanh(), z[1].tanh()], exact, lpc + lpd[exact as usize]))
    }

    /// V(s) for a batch of observations (rows of `obs_len`).
    pub fn values(&self, obs: &[f32], obs_len: usize) -> Result<Vec<f32>> {
        let n = obs.len() / obs_len.max(1);
        if n == 0 {
            return Ok(Vec::new());
        }
        let x = Tensor::from_slice(obs, (n, obs_len), &Device::Cpu)?;
        self.critic.forward_detached(&x)?.flatten_all()?.to_vec1::<f32>()
    }

    /// `epochs` passes of minibatch updates over one rollout.
    pub fn update(&mut self, steps: &[Step], obs_len: usize, rng: &mut impl Rng) -> Result<PpoLosses> {
        let n = steps.len();
        if n == 0 {
            return Ok(PpoLosses::default());
        }
        let obs: Vec<f32> = steps.iter().flat_map(|s| s.obs.iter().copied()).collect();
        let next: Vec<f32> = steps.iter().flat_map(|s| s.next_obs.iter().copied()).collect();
        let v = self.values(&obs, obs_len)?;
        let nv = self.values(&next, obs_len)?;
        let rewards: Vec<f32> = steps.iter().map(|s| s.reward).collect();
        let term: Vec<bool> = steps.iter().map(|s| s.terminal).collect();
        let end: Vec<bool> = steps.iter().map(|s| s.end).collect();
        let (adv, ret) = gae(
            &rewards,
            &v,
            &nv,
            &term,
            &end,
            self.config.gamma,
            self.config.gae_lambda,
        );
        let mean = adv.iter().sum::<f32>() / n as f32;
        let sd = (adv.iter().map(|a| (a - mean) * (a - mean)).sum::<f32>() / n as f32).sqrt() + 1e-8;
        let adv: Vec<f32> = adv.iter().map(|a| (a - mean) / sd).collect();
        let mut order: Vec<usize> = (0..n).collect();
        let mut acc = PpoLosses::default();
        let mut batches = 0.0;
        for _ in 0..self.config.epochs {
            // Fisher–Yates with the trainer's generator
            for i in (1..n).rev() {
                order.swap(i, rng.random_range(0..=i));
            }
            for chunk in order.chunks(self.config.minibatch.max(1)) {
                let m = chunk.len();
                let d = Device::Cpu;
                let ob: Vec<f32> = chunk.iter().flat_map(|&i| steps[i].obs.iter().copied()).collect();
                let x = Tensor::from_vec(ob, (m, obs_len), &d)?;
                let z = Tensor::from_vec(chunk.iter().flat_map(|&i| steps[i].z).collect::<Vec<f32>>(), (m, 2), &d)?;
                let eta = Tensor::from_vec(
                    chunk.iter().map(|&i| steps[i].exact as u32).collect::<Vec<u32>>(),
                    (m, 1),
                    &d,
                )?;
                let old = Tensor::from_vec(chunk.iter().map(|&i| steps[i].logp).collect::<Vec<f32>>(), m, &d)?;
                let a = Tensor::from_vec(chunk.iter().map(|&i| adv[i]).collect::<Vec<f32>>(), m, &d)?;
                let r = Tensor::from_vec(chunk.iter().map(|&i| ret[i]).collect::<Vec<f32>>(), m, &d)?;
                let (mu, ls, lpd) = self.heads(&x, false)?;
                let logp = (squashed_log_prob(&mu, &ls, &z)? + lpd.gather(&eta, 1)?.squeeze(1)?)?;
                let ratio = (logp - &old)?.exp()?;
                let pl = clipped_surrogate(&ratio, &a, self.config.clip)?;
                // entropy: the Gaussian's (pre-squash) plus the categorical's
                let ent_c = (ls.sum(D::Minus1)? + (1.0 + (2.0 * std::f64::consts::PI).ln()))?;
                let ent_d = (lpd.exp()? * &lpd)?.sum(D::Minus1)?.neg()?;
                let ent = (ent_c + ent_d)?.mean_all()?;
                let actor_loss = (&pl - (&ent * self.config.ent_coef)?)?;
                self.opt_actor.backward_step(&actor_loss)?;
                let vpred = self.critic.forward(&x)?.squeeze(1)?;
                let vl = ((vpred - r)?.sqr()?.mean_all()? * self.config.vf_coef)?;
                self.opt_critic.backward_step(&vl)?;
                let rv = ratio.to_vec1::<f32>()?;
                let clipped = rv
                    .iter()
                    .filter(|q| (**q as f64 - 1.0).abs() > self.config.clip)
                    .count();
                acc.policy += pl.to_scalar::<f32>()? as f64;
                acc.value += vl.to_scalar::<f32>()? as f64;
                acc.entropy += ent.to_scalar::<f32>()? as f64;
                acc.clip_fraction += clipped as f64 / m as f64;
                batches += 1.0;
            }
        }
        let b = f64::max(batches, 1.0);
        Ok(PpoLosses {
            policy: acc.policy / b,
            value: acc.value / b,
            entropy: acc.entropy / b,
            clip_fraction: acc.clip_fraction / b,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gae_by_hand() {
        // three steps, the last terminal; γ = 0.5, λ = 0.5
        let r = [1.0, 0.0, 2.0];
        let v = [0.5, 1.0, 1.0];
        let nv = [1.0, 1.0, 9.0];
        let term = [false, false, true];
        let end = [false, false, true];
        let (adv, ret) = gae(&r, &v, &nv, &term, &end, 0.5, 0.5);
        let d2 = 2.0 - 1.0; // no bootstrap at the terminal step
        let d1 = 0.0 + 0.5 * 1.0 - 1.0;
        let d0 = 1.0 + 0.5 * 1.0 - 0.5;
        let a2 = d2;
        let a1 = d1 + 0.25 * a2;
        let a0 = d0 + 0.25 * a1;
        for (got, want) in adv.iter().zip([a0, a1, a2]) {
            assert!((*got as f64 - want).abs() < 1e-6, "{adv:?}");
        }
        assert!((ret[0] - (a0 as f32 + 0.5)).abs() < 1e-6);
        // an episode boundary (truncation) stops the advantage flowing back
        // but still bootstraps from the next state's value
        let (adv, _) = gae(
            &[0.0, 0.0],
            &[0.0, 0.0],
            &[1.0, 1.0],
            &[false, false],
            &[true, false],
            1.0,
            1.0,
        );
        assert!((adv[0] - 1.0).abs() < 1e-6 && (adv[1] - 1.0).abs() < 1e-6, "{adv:?}");
    }

    #[test]
    fn clipped_surrogate_by_hand() {
        let d = Device::Cpu;
        let ratio = Tensor::new(&[1.5f32, 0.5, 1.1, 0.7], &d).unwrap();
        let adv = Tensor::new(&[1.0f32, 1.0, -1.0, -2.0], &d).unwrap();
        // min(1.5, 1.2)=1.2; min(0.5, 0.8)=0.5; min(−1.1, −1.1)=−1.1;
        // min(−1.4, −1.6)=−1.6 → mean −0.25, loss 0.25
        let l = clipped_surrogate(&ratio, &adv, 0.2)
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!((l - 0.25).abs() < 1e-6, "{l}");
    }

    #[test]
    fn ppo_learns_a_one_step_bandit() {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let cfg = PpoConfig {
            lr: 3e-3,
            minibatch: 64,
            epochs: 4,
            ..PpoConfig::default()
        };
        let mut ppo = Ppo::new(cfg, 1, &[32, 32], &mut rng).unwrap();
        for _ in 0..15 {
            let mut steps = Vec::new();
            for _ in 0..128 {
                let (z, _, exact, logp) = ppo.act(&[1.0], &mut rng).unwrap();
                steps.push(Step {
                    obs: vec![1.0],
                    z,
                    exact,
                    logp,
                    reward: if exact { 1.0 } else { 0.0 },
                    next_obs: vec![1.0],
                    terminal: true,
                    end: true,
                });
            }
            ppo.update(&steps, 1, &mut rng).unwrap();
        }
        let out = ppo.actor.to_fast().unwrap().forward(&[1.0]);
        assert!(super::super::sac::greedy(&out).1, "{out:?}");
    }
}
