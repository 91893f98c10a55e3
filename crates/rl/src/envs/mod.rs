//! Reference environments and [`Batched`], which turns one [`Env`] into a [`VecEnv`].
//!
//! - [`Pendulum`]: Gymnasium's `Pendulum-v1`, exactly.
//! - [`PointMass`]: a 2-D point mass that must reach a goal without entering a forbidden disc
//!   (terminal success and failure, plus a time limit: exercises terminated vs truncated).

mod pendulum;
mod point_mass;

pub use pendulum::Pendulum;
pub use point_mass::PointMass;

use rand_chacha::ChaCha8Rng;
use wary_nn::Checkpoint;

use crate::env::{ACTOR, CRITIC, Observations, StepResult, VecEnv};
use crate::rng::{RngState, f64s_to_hex, hex_to_f64s, stream, streams};
use crate::{Error, Result};

/// One environment, to be batched by [`Batched`].
pub trait Env {
    /// Actor observation size.
    fn actor_dim(&self) -> usize;
    /// Critic observation size (the actor's unless the env has privileged state).
    fn critic_dim(&self) -> usize {
        self.actor_dim()
    }
    /// Action size.
    fn action_dim(&self) -> usize;
    /// Steps after which an episode is truncated.
    fn max_episode_steps(&self) -> usize;
    /// Start a new episode, drawing from `rng`.
    fn reset(&mut self, rng: &mut ChaCha8Rng);
    /// Apply `action: [A]`; returns `(reward, terminated)`.
    fn step(&mut self, action: &[f32], rng: &mut ChaCha8Rng) -> (f32, bool);
    /// Write the current observations: `actor: [actor_dim]`, `critic: [critic_dim]`.
    fn observe(&self, actor: &mut [f32], critic: &mut [f32]);
    /// The full internal state, for checkpoints.
    fn state(&self) -> Vec<f64>;
    /// Restore [`Env::state`]; false if `state` has the wrong length.
    fn set_state(&mut self, state: &[f64]) -> bool;
}

/// `N` copies of an [`Env`], each with its own stream `(seed, ENV_BASE + index)`, time limits and
/// automatic reset.
#[derive(Clone, Debug)]
pub struct Batched<E> {
    envs: Vec<E>,
    rngs: Vec<ChaCha8Rng>,
    steps: Vec<usize>,
    seed: u64,
    result: StepResult,
}

impl<E: Env> Batched<E> {
    /// `num_envs` environments made by `make(index)`, seeded with `seed` and reset.
    ///
    /// # Panics
    /// If `num_envs` is zero or the envs disagree on their sizes.
    #[track_caller]
    pub fn new(num_envs: usize, seed: u64, make: impl Fn(usize) -> E) -> Self {
        assert!(num_envs > 0, "Batched::new: need at least one env");
        let envs: Vec<E> = (0..num_envs).map(make).collect();
        let (da, dc) = (envs[0].actor_dim(), envs[0].critic_dim());
        assert!(
            envs.iter()
                .all(|e| e.actor_dim() == da && e.critic_dim() == dc),
            "Batched::new: envs have different observation sizes"
        );
        let groups = [(ACTOR, da), (CRITIC, dc)];
        let mut b = Self {
            rngs: Vec::new(),
            steps: vec![0; num_envs],
            seed,
            result: StepResult::new(num_envs, &groups),
            envs,
        };
        b.seed(seed);
        b.reset();
        b
    }

    /// The environments.
    pub fn envs(&self) -> &[E] {
        &self.envs
    }

    /// Steps taken in each env's current episode.
    pub fn episode_steps(&self) -> &[usize] {
        &self.steps
    }

    fn observe_into(&mut self, i: usize, final_obs: bool) {
        let obs = if final_obs {
            &mut self.result.final_obs
        } else {
            &mut self.result.obs
        };
        let (a, c) = obs.rows_mut_pair(ACTOR, CRITIC, i);
        self.envs[i].observe(a, c);
    }
}

impl<E: Env> VecEnv for Batched<E> {
    fn num_envs(&self) -> usize {
        self.envs.len()
    }

    fn action_dim(&self) -> usize {
        self.envs[0].action_dim()
    }

    fn seed(&mut self, seed: u64) {
        self.seed = seed;
        self.rngs = (0..self.envs.len() as u64)
            .map(|i| stream(seed, streams::ENV_BASE + i))
            .collect();
    }

    fn reset(&mut self) -> &Observations {
        for i in 0..self.envs.len() {
            self.reset_env(i);
        }
        &self.result.obs
    }

    fn observations(&self) -> &Observations {
        &self.result.obs
    }

    #[track_caller]
    fn step(&mut self, actions: &[f32]) -> &StepResult {
        let (n, a) = (self.envs.len(), self.action_dim());
        assert_eq!(
            actions.len(),
            n * a,
            "Batched::step: {} actions for {n} envs × {a}",
            actions.len()
        );
        for i in 0..n {
            let (r, term) = self.envs[i].step(&actions[i * a..(i + 1) * a], &mut self.rngs[i]);
            self.steps[i] += 1;
            let trunc = !term && self.steps[i] >= self.envs[i].max_episode_steps();
            self.result.rewards[i] = r;
            self.result.terminated[i] = term;
            self.result.truncated[i] = trunc;
            if term || trunc {
                self.observe_into(i, true);
                self.envs[i].reset(&mut self.rngs[i]);
                self.steps[i] = 0;
            }
            self.observe_into(i, false);
        }
        &self.result
    }

    fn reset_env(&mut self, env: usize) {
        self.envs[env].reset(&mut self.rngs[env]);
        self.steps[env] = 0;
        self.observe_into(env, false);
    }

    fn save_state(&self, ckpt: &mut Checkpoint, prefix: &str) {
        ckpt.set_meta(format!("{prefix}.seed"), self.seed.to_string());
        for (i, e) in self.envs.iter().enumerate() {
            ckpt.set_meta(format!("{prefix}.{i}.state"), f64s_to_hex(&e.state()));
            ckpt.set_meta(format!("{prefix}.{i}.steps"), self.steps[i].to_string());
            let rng = serde_json::to_string(&RngState::of(&self.rngs[i])).unwrap_or_default();
            ckpt.set_meta(format!("{prefix}.{i}.rng"), rng);
        }
    }

    fn load_state(&mut self, ckpt: &Checkpoint, prefix: &str) -> Result<()> {
        let bad = |key: String, reason: &str| Error::Checkpoint {
            path: ckpt.path().into(),
            reason: format!("env state `{key}`: {reason}"),
        };
        let seed = ckpt.meta_parse::<u64>(&format!("{prefix}.seed"))?;
        let n = self.envs.len();
        let mut states = Vec::with_capacity(n);
        let mut rngs = Vec::with_capacity(n);
        let mut steps = Vec::with_capacity(n);
        for i in 0..n {
            let key = format!("{prefix}.{i}.state");
            let raw = ckpt.meta(&key).ok_or_else(|| bad(key.clone(), "missing"))?;
            states.push(hex_to_f64s(raw).ok_or_else(|| bad(key.clone(), "malformed"))?);
            steps.push(ckpt.meta_parse::<usize>(&format!("{prefix}.{i}.steps"))?);
            let key = format!("{prefix}.{i}.rng");
            let raw = ckpt.meta(&key).ok_or_else(|| bad(key.clone(), "missing"))?;
            let st: RngState =
                serde_json::from_str(raw).map_err(|e| bad(key.clone(), &e.to_string()))?;
            rngs.push(st.restore().ok_or_else(|| bad(key.clone(), "malformed"))?);
        }
        for (i, s) in states.iter().enumerate() {
            if !self.envs[i].set_state(s) {
                return Err(bad(format!("{prefix}.{i}.state"), "wrong length"));
            }
        }
        self.seed = seed;
        self.rngs = rngs;
        self.steps = steps;
        for i in 0..n {
            self.observe_into(i, false);
        }
        Ok(())
    }
}
