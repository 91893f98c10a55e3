//! Rollout storage and the minibatch iterators of PPO and behaviour cloning.

use rand::Rng;

use crate::gae::{gae, normalize_advantages};

/// One rollout of `T` steps × `N` envs, step-major (`t·N + i`), as rsl_rl's `RolloutStorage`.
///
/// Observations are stored already normalised (as the policy saw them).
#[derive(Clone, Debug)]
pub struct RolloutStorage {
    /// Environments `N`.
    pub num_envs: usize,
    /// Steps per env `T`.
    pub num_steps: usize,
    /// Actor observation size.
    pub actor_dim: usize,
    /// Critic observation size.
    pub critic_dim: usize,
    /// Action size.
    pub action_dim: usize,
    /// Recurrent state size (0: feed-forward).
    pub hidden_dim: usize,
    /// `[T·N, actor_dim]`
    pub actor_obs: Vec<f32>,
    /// `[T·N, critic_dim]`
    pub critic_obs: Vec<f32>,
    /// `[T·N, A]`
    pub actions: Vec<f32>,
    /// `[T·N]`
    pub rewards: Vec<f32>,
    /// `[T·N]`
    pub terminated: Vec<bool>,
    /// `[T·N]`
    pub truncated: Vec<bool>,
    /// `[T·N]`: V(final observation) for truncated steps, 0 elsewhere.
    pub bootstrap: Vec<f32>,
    /// `[T·N]`: V(s_t) at collection time.
    pub values: Vec<f32>,
    /// `[T·N]`: log π_old(a_t | s_t).
    pub log_probs: Vec<f32>,
    /// `[T·N, A]`: mean of π_old.
    pub mu: Vec<f32>,
    /// `[T·N, A]`: standard deviation of π_old.
    pub sigma: Vec<f32>,
    /// `[T·N]`: set by [`RolloutStorage::compute_returns`].
    pub returns: Vec<f32>,
    /// `[T·N]`: set by [`RolloutStorage::compute_returns`].
    pub advantages: Vec<f32>,
    /// `[T·N]`: 1 where step `t` starts a new episode for env `i` (its hidden state was reset before
    /// the step).
    pub episode_starts: Vec<f32>,
    /// `[N, H]`: actor hidden state before the first step of the rollout.
    pub actor_h0: Vec<f32>,
    /// `[N, H]`: critic hidden state before the first step of the rollout.
    pub critic_h0: Vec<f32>,
    step: usize,
}

impl RolloutStorage {
    /// Zeroed storage.
    pub fn new(
        num_envs: usize,
        num_steps: usize,
        actor_dim: usize,
        critic_dim: usize,
        action_dim: usize,
        hidden_dim: usize,
    ) -> Self {
        let m = num_envs * num_steps;
        Self {
            num_envs,
            num_steps,
            actor_dim,
            critic_dim,
            action_dim,
            hidden_dim,
            actor_obs: vec![0.0; m * actor_dim],
            critic_obs: vec![0.0; m * critic_dim],
            actions: vec![0.0; m * action_dim],
            rewards: vec![0.0; m],
            terminated: vec![false; m],
            truncated: vec![false; m],
            bootstrap: vec![0.0; m],
            values: vec![0.0; m],
            log_probs: vec![0.0; m],
            mu: vec![0.0; m * action_dim],
            sigma: vec![0.0; m * action_dim],
            returns: vec![0.0; m],
            advantages: vec![0.0; m],
            episode_starts: vec![0.0; m],
            actor_h0: vec![0.0; num_envs * hidden_dim],
            critic_h0: vec![0.0; num_envs * hidden_dim],
            step: 0,
        }
    }

    /// Transitions `T·N`.
    pub fn len(&self) -> usize {
        self.num_envs * self.num_steps
    }

    /// True when `T·N = 0`.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Steps written since the last [`RolloutStorage::clear`].
    pub fn step(&self) -> usize {
        self.step
    }

    /// Whether all `T` steps have been written.
    pub fn is_full(&self) -> bool {
        self.step == self.num_steps
    }

    /// Start a new rollout.
    pub fn clear(&mut self) {
        self.step = 0;
    }

    /// Row range `[t·N, (t+1)·N)` of the step being written; call [`RolloutStorage::advance`] after
    /// filling it.
    ///
    /// # Panics
    /// If the storage is full.
    #[track_caller]
    pub fn current_rows(&self) -> std::ops::Range<usize> {
        assert!(
            self.step < self.num_steps,
            "RolloutStorage: rollout already full ({} steps)",
            self.num_steps
        );
        self.step * self.num_envs..(self.step + 1) * self.num_envs
    }

    /// Finish the current step.
    pub fn advance(&mut self) {
        self.step += 1;
    }

    /// GAE and returns (see [`gae`]); then advantages normalised over the whole rollout if
    /// `normalize` (rsl_rl's default).
    pub fn compute_returns(
        &mut self,
        last_values: &[f32],
        gamma: f32,
        lambda: f32,
        normalize: bool,
    ) {
        gae(
            self.num_envs,
            gamma,
            lambda,
            &self.rewards,
            &self.values,
            &self.terminated,
            &self.truncated,
            &self.bootstrap,
            last_values,
            &mut self.advantages,
            &mut self.returns,
        );
        if normalize {
            normalize_advantages(&mut self.advantages);
        }
    }

    /// Feed-forward minibatches as rsl_rl makes them: one random permutation of the `T·N` rows (cut to
    /// `num_mini_batches · ⌊T·N / num_mini_batches⌋`), split into `num_mini_batches` slices, and the same
    /// slices replayed for each of `num_epochs` epochs. Returns row indices, epoch-major.
    pub fn minibatches(
        &self,
        num_mini_batches: usize,
        num_epochs: usize,
        rng: &mut (impl Rng + ?Sized),
    ) -> Vec<Vec<usize>> {
        let mb = self.len() / num_mini_batches.max(1);
        let perm = permutation(num_mini_batches * mb, rng);
        let mut out = Vec::with_capacity(num_epochs * num_mini_batches);
        for _ in 0..num_epochs {
            for b in 0..num_mini_batches {
                out.push(perm[b * mb..(b + 1) * mb].to_vec());
            }
        }
        out
    }

    /// Recurrent minibatches for truncated BPTT over the rollout window: the envs are permuted once and
    /// split into `num_mini_batches` groups of `⌊N / num_mini_batches⌋` (the same groups every epoch);
    /// each minibatch is the whole `T`-step sequence of its envs, with the hidden states at the window
    /// start and the episode-start flags that reset them inside the window. Padding is never needed,
    /// so every mask is 1.
    pub fn recurrent_minibatches(
        &self,
        num_mini_batches: usize,
        num_epochs: usize,
        rng: &mut (impl Rng + ?Sized),
    ) -> Vec<SequenceBatch> {
        let per = self.num_envs / num_mini_batches.max(1);
        let perm = permutation(num_mini_batches * per, rng);
        let (n, h) = (self.num_envs, self.hidden_dim);
        let groups: Vec<SequenceBatch> = (0..num_mini_batches)
            .map(|b| {
                let envs = perm[b * per..(b + 1) * per].to_vec();
                let mut rows = Vec::with_capacity(self.num_steps * per);
                let mut resets = Vec::with_capacity(self.num_steps * per);
                for t in 0..self.num_steps {
                    for &e in &envs {
                        rows.push(t * n + e);
                        resets.push(self.episode_starts[t * n + e]);
                    }
                }
                let gather = |src: &[f32]| -> Vec<f32> {
                    envs.iter()
                        .flat_map(|&e| src[e * h..(e + 1) * h].iter().copied())
                        .collect()
                };
                SequenceBatch {
                    actor_h0: gather(&self.actor_h0),
                    critic_h0: gather(&self.critic_h0),
                    envs,
                    rows,
                    resets,
                    steps: self.num_steps,
                }
            })
            .collect();
        let mut out = Vec::with_capacity(num_epochs * num_mini_batches);
        for _ in 0..num_epochs {
            out.extend(groups.iter().cloned());
        }
        out
    }
}

/// One recurrent minibatch: `B` envs × `T` steps, time-major.
#[derive(Clone, Debug, PartialEq)]
pub struct SequenceBatch {
    /// The `B` envs.
    pub envs: Vec<usize>,
    /// Storage rows `[T·B]`, time-major: entry `t·B + j` is step `t` of `envs[j]`.
    pub rows: Vec<usize>,
    /// `[T·B]`: 1 where the hidden state is reset before the step.
    pub resets: Vec<f32>,
    /// Actor hidden state at the window start, `[B, H]` (detached).
    pub actor_h0: Vec<f32>,
    /// Critic hidden state at the window start, `[B, H]` (detached).
    pub critic_h0: Vec<f32>,
    /// Sequence length `T`.
    pub steps: usize,
}

/// A uniformly random permutation of `0..n` (Fisher–Yates).
pub fn permutation(n: usize, rng: &mut (impl Rng + ?Sized)) -> Vec<usize> {
    use rand::RngExt;
    let mut p: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        let j = rng.random_range(0..=i);
        p.swap(i, j);
    }
    p
}

/// Copy rows `idx` of a `[M, dim]` matrix into `out: [idx.len(), dim]` (resized).
pub fn gather_rows(src: &[f32], dim: usize, idx: &[usize], out: &mut Vec<f32>) {
    out.clear();
    for &i in idx {
        out.extend_from_slice(&src[i * dim..(i + 1) * dim]);
    }
}
