//! The replay buffer of the off-policy learners: a ring of transitions
//! (s, a_c, η, r, s', d, k) in flat `f32` arrays, sampled uniformly with
//! the learner's seeded generator, saved whole in checkpoints so a resumed
//! run continues from the same data.
//!
//! A stored transition may span k ≥ 1 environment steps ([`NStep`]): r is
//! then Σ_{i<k} γ^i r_{t+i}, s' is s_{t+k}, d says the episode ended
//! (terminally) inside the k steps, and the critic bootstraps with γ^k.

use candle_core::{Device, Result, Tensor};
use rand::Rng;
use std::collections::{HashMap, VecDeque};

/// Tensors with their checkpoint names.
pub type NamedTensors = Vec<(String, Tensor)>;

/// A minibatch as tensors.
pub struct Batch {
    pub size: usize,
    /// `[n, obs_len]`
    pub obs: Tensor,
    /// `[n, 2]`, the squashed continuous action in (−1, 1)
    pub action: Tensor,
    /// `[n]` u32: 1 when η was exact
    pub exact: Tensor,
    /// `[n]`
    pub reward: Tensor,
    /// `[n, obs_len]`
    pub next_obs: Tensor,
    /// `[n]`: 1 for a terminal transition (no bootstrap)
    pub done: Tensor,
    /// `[n, 8]`: bit j of each transition's bootstrap mask (B-SAC's head j
    /// trains on it when 1)
    pub mask: Tensor,
    /// `[n]`: the environment steps k each transition spans (its target
    /// bootstraps with γ^k)
    pub steps: Tensor,
    /// Which stored transitions were drawn (for ensembles' masks).
    pub indices: Vec<usize>,
}

/// The ring buffer.
#[derive(Clone, Debug)]
pub struct Replay {
    obs_len: usize,
    capacity: usize,
    obs: Vec<f32>,
    action: Vec<f32>,
    exact: Vec<u32>,
    reward: Vec<f32>,
    next_obs: Vec<f32>,
    done: Vec<f32>,
    mask: Vec<u8>,
    steps: Vec<u8>,
    /// Next slot to write.
    head: usize,
    len: usize,
}

impl Replay {
    pub fn new(obs_len: usize, capacity: usize) -> Replay {
        Replay {
            obs_len,
            capacity: capacity.max(1),
            obs: Vec::new(),
            action: Vec::new(),
            exact: Vec::new(),
            reward: Vec::new(),
            next_obs: Vec::new(),
            done: Vec::new(),
            mask: Vec::new(),
            steps: Vec::new(),
            head: 0,
            len: 0,
        }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn obs_len(&self) -> usize {
        self.obs_len
    }

    /// Stores one transition with every bootstrap bit set.
    pub fn push(&mut self, obs: &[f32], action: [f32; 2], exact: bool, reward: f32, next_obs: &[f32], done: bool) {
        self.push_masked(obs, action, exact, reward, next_obs, done, 0xFF);
    }

    /// Stores one single-step transition, overwriting the oldest when
    /// full, with its bootstrap mask (bit j: ensemble head j trains on it).
    #[allow(clippy::too_many_arguments)]
    pub fn push_masked(
        &mut self,
        obs: &[f32],
        action: [f32; 2],
        exact: bool,
        reward: f32,
        next_obs: &[f32],
        done: bool,
        mask: u8,
    ) {
        self.push_transition(&Transition {
            obs: obs.to_vec(),
            action,
            exact,
            reward,
            next_obs: next_obs.to_vec(),
            done,
            mask,
            steps: 1,
        });
    }

    /// Stores one transition, overwriting the oldest when full. Vectors of
    /// the wrong length are padded or cut to the buffer's width; k is at
    /// least 1.
    pub fn push_transition(&mut self, t: &Transition) {
        let Transition {
            ref obs,
            action,
            exact,
            reward,
            ref next_obs,
            done,
            mask,
            steps,
        } = *t;
        let steps = steps.max(1);
        let fit = |v: &[f32], n: usize| -> Vec<f32> {
            let mut w: Vec<f32> = v.iter().copied().take(n).collect();
            w.resize(n, 0.0);
            w
        };
        let (o, no) = (fit(obs, self.obs_len), fit(next_obs, self.obs_len));
        if self.len < self.capacity {
            self.obs.extend(o);
            self.action.extend(action);
            self.exact.push(exact as u32);
            self.reward.push(reward);
            self.next_obs.extend(no);
            self.done.push(done as u8 as f32);
            self.mask.push(mask);
            self.steps.push(steps);
            self.len += 1;
        } else {
            let i = self.head;
            let l = self.obs_len;
            self.obs[i * l..(i + 1) * l].copy_from_slice(&o);
            self.action[i * 2..i * 2 + 2].copy_from_slice(&action);
            self.exact[i] = exact as u32;
            self.reward[i] = reward;
            self.next_obs[i * l..(i + 1) * l].copy_from_slice(&no);
            self.done[i] = done as u8 as f32;
            self.mask[i] = mask;
            self.steps[i] = steps;
        }
        self.head = (self.head + 1) % self.capacity;
    }

    /// `n` transitions drawn uniformly with replacement; `None` when empty.
    pub fn sample(&self, n: usize, rng: &mut impl Rng) -> Option<Batch> {
        if self.len == 0 || n == 0 {
            return None;
        }
        let indices: Vec<usize> = (0..n).map(|_| rng.random_range(0..self.len)).collect();
        self.batch(&indices).ok()
    }

    /// The transitions at `indices` as a batch.
    pub fn batch(&self, indices: &[usize]) -> Result<Batch> {
        let l = self.obs_len;
        let n = indices.len();
        let mut obs = Vec::with_capacity(n * l);
        let mut next = Vec::with_capacity(n * l);
        let mut act = Vec::with_capacity(n * 2);
        let (mut ex, mut rw, mut dn) = (Vec::with_capacity(n), Vec::with_capacity(n), Vec::with_capacity(n));
        let mut mk: Vec<f32> = Vec::with_capacity(n * 8);
        let mut st: Vec<f32> = Vec::with_capacity(n);
        for &i in indices {
            let i = i.min(self.len.saturating_sub(1));
            obs.extend_from_slice(&self.obs[i * l..(i + 1) * l]);
            next.extend_from_slice(&self.next_obs[i * l..(i + 1) * l]);
            act.extend_from_slice(&self.action[i * 2..i * 2 + 2]);
            ex.push(self.exact[i]);
            rw.push(self.reward[i]);
            dn.push(self.done[i]);
            let m = self.mask.get(i).copied().unwrap_or(0xFF);
            mk.extend((0..8).map(|j| ((m >> j) & 1) as f32));
            st.push(self.steps.get(i).copied().unwrap_or(1) as f32);
        }
        let d = Device::Cpu;
        Ok(Batch {
            size: n,
            obs: Tensor::from_vec(obs, (n, l), &d)?,
            action: Tensor::from_vec(act, (n, 2), &d)?,
            exact: Tensor::from_vec(ex, n, &d)?,
            reward: Tensor::from_vec(rw, n, &d)?,
            next_obs: Tensor::from_vec(next, (n, l), &d)?,
            done: Tensor::from_vec(dn, n, &d)?,
            mask: Tensor::from_vec(mk, (n, 8), &d)?,
            steps: Tensor::from_vec(st, n, &d)?,
            indices: indices.to_vec(),
        })
    }

    /// The buffer as named tensors (for a checkpoint), with its ring state.
    pub fn named(&self) -> Result<(NamedTensors, [usize; 3])> {
        let d = Device::Cpu;
        let n = self.len;
        let l = self.obs_len;
        if n == 0 {
            return Ok((Vec::new(), [self.head, 0, self.capacity]));
        }
        Ok((
            vec![
                ("replay.obs".into(), Tensor::from_slice(&self.obs, (n, l), &d)?),
                ("replay.action".into(), Tensor::from_slice(&self.action, (n, 2), &d)?),
                ("replay.exact".into(), Tensor::from_slice(&self.exact, n, &d)?),
                ("replay.reward".into(), Tensor::from_slice(&self.reward, n, &d)?),
                (
                    "replay.next_obs".into(),
                    Tensor::from_slice(&self.next_obs, (n, l), &d)?,
                ),
                ("replay.done".into(), Tensor::from_slice(&self.done, n, &d)?),
                (
                    "replay.mask".into(),
                    Tensor::from_vec(self.mask.iter().map(|m| *m as u32).collect::<Vec<u32>>(), n, &d)?,
                ),
                (
                    "replay.steps".into(),
                    Tensor::from_vec(self.steps.iter().map(|k| *k as u32).collect::<Vec<u32>>(), n, &d)?,
                ),
            ],
            [self.head, n, self.capacity],
        ))
    }

    /// Restores what [`Replay::named`] wrote.
    pub fn from_named(obs_len: usize, t: &HashMap<String, Tensor>, ring: [usize; 3]) -> Result<Replay> {
        let [head, len, capacity] = ring;
        let mut r = Replay::new(obs_len, capacity);
        if len == 0 {
            return Ok(r);
        }
        let get = |k: &str| {
            t.get(k)
                .ok_or_else(|| candle_core::Error::Msg(format!("checkpoint lacks `{k}`")))
        };
        r.obs = get("replay.obs")?.flatten_all()?.to_vec1()?;
        r.action = get("replay.action")?.flatten_all()?.to_vec1()?;
        r.exact = get("replay.exact")?.to_vec1()?;
        r.reward = get("replay.reward")?.to_vec1()?;
        r.next_obs = get("replay.next_obs")?.flatten_all()?.to_vec1()?;
        r.done = get("replay.done")?.to_vec1()?;
        // checkpoints from before the masks existed: every bit set
        r.mask = match t.get("replay.mask") {
            Some(m) => m.to_vec1::<u32>()?.into_iter().map(|v| v as u8).collect(),
            None => vec![0xFF; len],
        };
        // checkpoints from before n-step transitions: one step each
        r.steps = match t.get("replay.steps") {
            Some(k) => k.to_vec1::<u32>()?.into_iter().map(|v| v.clamp(1, 255) as u8).collect(),
            None => vec![1; len],
        };
        let ok = r.obs.len() == len * obs_len
            && r.next_obs.len() == len * obs_len
            && r.action.len() == len * 2
            && [r.exact.len(), r.reward.len(), r.done.len(), r.mask.len(), r.steps.len()] == [len; 5]
            && len <= capacity
            && head < capacity.max(1);
        if !ok {
            candle_core::bail!("checkpoint replay buffer has inconsistent sizes");
        }
        r.len = len;
        r.head = head;
        Ok(r)
    }
}

/// One transition as stored.
#[derive(Clone, Debug, PartialEq)]
pub struct Transition {
    pub obs: Vec<f32>,
    pub action: [f32; 2],
    pub exact: bool,
    /// Σ_{i<k} γ^i r_{t+i} (already scaled).
    pub reward: f32,
    /// s_{t+k}.
    pub next_obs: Vec<f32>,
    /// The episode ended terminally within the k steps (no bootstrap).
    pub done: bool,
    pub mask: u8,
    /// k.
    pub steps: u8,
}

/// Folds the steps of the running episode into n-step transitions: each
/// step (s_t, a_t, r_t) waits until n rewards follow it, or until the
/// episode ends, and then leaves as one [`Transition`] over the k ≤ n steps
/// it saw. With n = 1 every step leaves at once, as a plain transition.
/// The entropy bonuses of the intermediate steps are left out of the sum
/// (the usual n-step SAC approximation); only the bootstrap at s_{t+k}
/// carries one.
#[derive(Clone, Debug)]
pub struct NStep {
    n: usize,
    gamma: f64,
    pending: VecDeque<Transition>,
}

impl NStep {
    pub fn new(n: usize, gamma: f64) -> NStep {
        NStep {
            n: n.clamp(1, 255),
            gamma,
            pending: VecDeque::new(),
        }
    }

    /// Steps waiting for their later rewards.
    pub fn pending(&self) -> usize {
        self.pending.len()
    }

    /// Adds step t — its observation, action, reward (scaled) and bootstrap
    /// mask, the next observation and whether the step ended the episode
    /// terminally — and returns the transitions it completes. When the
    /// episode ends here (`end`, terminal or truncated), every waiting
    /// step leaves.
    #[allow(clippy::too_many_arguments)]
    pub fn push(
        &mut self,
        obs: &[f32],
        action: [f32; 2],
        exact: bool,
        reward: f32,
        mask: u8,
        next_obs: &[f32],
        terminal: bool,
        end: bool,
    ) -> Vec<Transition> {
        // every waiting step gains this reward, discounted by its distance
        let k0 = self.pending.len();
        for (i, t) in self.pending.iter_mut().enumerate() {
            let age = (k0 - i) as i32;
            t.reward += (self.gamma.powi(age) * reward as f64) as f32;
            t.steps += 1;
        }
        self.pending.push_back(Transition {
            obs: obs.to_vec(),
            action,
            exact,
            reward,
            next_obs: Vec::new(),
            done: false,
            mask,
            steps: 1,
        });
        if end || terminal {
            return self.flush(next_obs, terminal);
        }
        let mut out = Vec::new();
        if self.pending.len() >= self.n
            && let Some(mut t) = self.pending.pop_front()
        {
            t.next_obs = next_obs.to_vec();
            out.push(t);
        }
        out
    }

    /// Every waiting step, bootstrapping from `next_obs` (or not, when
    /// `terminal`): the episode ended there.
    pub fn flush(&mut self, next_obs: &[f32], terminal: bool) -> Vec<Transition> {
        self.pending
            .drain(..)
            .map(|mut t| {
                t.next_obs = next_obs.to_vec();
                t.done = terminal;
                t
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn n_step_transitions_sum_discounted_rewards_and_bootstrap_k_steps_ahead() {
        let mut ns = NStep::new(3, 0.5);
        // steps 0, 1: nothing leaves yet
        assert!(
            ns.push(&[0.0], [0.0, 0.0], false, 1.0, 0xFF, &[1.0], false, false)
                .is_empty()
        );
        assert!(
            ns.push(&[1.0], [0.0, 0.0], true, 2.0, 0x01, &[2.0], false, false)
                .is_empty()
        );
        // step 2: step 0 leaves with r0 + γ r1 + γ² r2 = 1 + 1 + 1 and s' = s3
        let out = ns.push(&[2.0], [0.0, 0.0], false, 4.0, 0xFF, &[3.0], false, false);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].obs, vec![0.0]);
        assert!((out[0].reward - 3.0).abs() < 1e-6);
        assert_eq!(
            (out[0].next_obs.clone(), out[0].steps, out[0].done),
            (vec![3.0], 3, false)
        );
        // step 3 ends the episode terminally: steps 1, 2, 3 all leave, done
        let out = ns.push(&[3.0], [0.0, 0.0], false, 8.0, 0xFF, &[4.0], true, true);
        assert_eq!(out.len(), 3);
        // step 1: 2 + 0.5·4 + 0.25·8 = 6 over 3 steps, its own mask and η
        assert!((out[0].reward - 6.0).abs() < 1e-6);
        assert_eq!(
            (out[0].steps, out[0].mask, out[0].exact, out[0].done),
            (3, 0x01, true, true)
        );
        // step 2: 4 + 0.5·8 = 8 over 2 steps; step 3: 8 over 1
        assert!((out[1].reward - 8.0).abs() < 1e-6);
        assert_eq!(out[1].steps, 2);
        assert!((out[2].reward - 8.0).abs() < 1e-6);
        assert_eq!(out[2].steps, 1);
        assert!(out.iter().all(|t| t.next_obs == vec![4.0] && t.done));
        assert_eq!(ns.pending(), 0);
    }

    #[test]
    fn a_truncated_episode_flushes_without_the_done_flag() {
        let mut ns = NStep::new(5, 0.9);
        ns.push(&[0.0], [0.0, 0.0], false, 1.0, 0xFF, &[1.0], false, false);
        let out = ns.push(&[1.0], [0.0, 0.0], false, 1.0, 0xFF, &[2.0], false, true);
        assert_eq!(out.len(), 2);
        assert!(out.iter().all(|t| !t.done && t.next_obs == vec![2.0]));
        assert!((out[0].reward - 1.9).abs() < 1e-6);
        assert_eq!((out[0].steps, out[1].steps), (2, 1));
    }

    #[test]
    fn one_step_is_the_plain_transition() {
        let mut ns = NStep::new(1, 0.99);
        let out = ns.push(&[0.5], [0.1, -0.1], true, 2.5, 0x03, &[0.6], false, false);
        assert_eq!(
            out,
            vec![Transition {
                obs: vec![0.5],
                action: [0.1, -0.1],
                exact: true,
                reward: 2.5,
                next_obs: vec![0.6],
                done: false,
                mask: 0x03,
                steps: 1,
            }]
        );
    }

    #[test]
    fn ring_overwrites_the_oldest() {
        let mut r = Replay::new(1, 3);
        for i in 0..5 {
            r.push(&[i as f32], [0.0, 0.0], false, i as f32, &[0.0], false);
        }
        assert_eq!(r.len(), 3);
        let b = r.batch(&[0, 1, 2]).unwrap();
        let mut rewards = b.reward.to_vec1::<f32>().unwrap();
        rewards.sort_by(f32::total_cmp);
        assert_eq!(rewards, vec![2.0, 3.0, 4.0]);
    }

    #[test]
    fn checkpoint_round_trip() {
        let mut r = Replay::new(2, 10);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        for i in 0..4 {
            r.push(&[i as f32, 1.0], [0.5, -0.5], i % 2 == 0, 1.0, &[0.0, 0.0], i == 3);
        }
        r.push_transition(&Transition {
            obs: vec![9.0, 9.0],
            action: [0.0, 0.0],
            exact: false,
            reward: 2.0,
            next_obs: vec![1.0, 1.0],
            done: false,
            mask: 0xFF,
            steps: 3,
        });
        let (named, ring) = r.named().unwrap();
        let map: HashMap<String, Tensor> = named.into_iter().collect();
        let back = Replay::from_named(2, &map, ring).unwrap();
        assert_eq!(back.len(), 5);
        assert_eq!(back.batch(&[4]).unwrap().steps.to_vec1::<f32>().unwrap(), vec![3.0]);
        let a = r.sample(8, &mut ChaCha8Rng::seed_from_u64(1)).unwrap();
        let b = back.sample(8, &mut ChaCha8Rng::seed_from_u64(1)).unwrap();
        assert_eq!(a.obs.to_vec2::<f32>().unwrap(), b.obs.to_vec2::<f32>().unwrap());
        assert_eq!(a.done.to_vec1::<f32>().unwrap(), b.done.to_vec1::<f32>().unwrap());
        assert_eq!(a.steps.to_vec1::<f32>().unwrap(), b.steps.to_vec1::<f32>().unwrap());
        assert!(Replay::from_named(3, &map, ring).is_err());
        let _ = r.sample(1, &mut rng);
    }
}
