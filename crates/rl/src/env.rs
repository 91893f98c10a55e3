//! The batched environment interface every trainer in this crate speaks.
//!
//! A [`VecEnv`] steps `N` environments together. Observations come as named groups ([`Observations`]):
//! at least [`ACTOR`] (what the policy sees) and [`CRITIC`] (what the value function sees, possibly
//! privileged state). Finished environments reset automatically inside [`VecEnv::step`]; the observation
//! they ended in is kept in [`StepResult::final_obs`] so that time-outs can be bootstrapped.

use wary_nn::Checkpoint;

use crate::Result;

/// Name of the observation group the actor reads.
pub const ACTOR: &str = "actor";
/// Name of the observation group the critic reads.
pub const CRITIC: &str = "critic";

/// Observations of a batch of environments, as named groups of `[N, dim]` row-major matrices.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Observations {
    num_envs: usize,
    names: Vec<String>,
    dims: Vec<usize>,
    data: Vec<Vec<f32>>,
}

impl Observations {
    /// Zeroed groups `(name, dim)` for `num_envs` environments.
    ///
    /// # Panics
    /// If a name repeats.
    #[track_caller]
    pub fn new(num_envs: usize, groups: &[(&str, usize)]) -> Self {
        let mut o = Self {
            num_envs,
            ..Self::default()
        };
        for &(name, dim) in groups {
            assert!(
                !o.names.iter().any(|n| n == name),
                "Observations::new: group `{name}` given twice"
            );
            o.names.push(name.into());
            o.dims.push(dim);
            o.data.push(vec![0.0; num_envs * dim]);
        }
        o
    }

    /// Number of environments (rows of every group).
    pub fn num_envs(&self) -> usize {
        self.num_envs
    }

    /// `(name, dim)` of every group, in order.
    pub fn groups(&self) -> impl Iterator<Item = (&str, usize)> {
        self.names
            .iter()
            .map(String::as_str)
            .zip(self.dims.iter().copied())
    }

    fn index(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }

    /// Feature count of a group, if present.
    pub fn dim(&self, name: &str) -> Option<usize> {
        self.index(name).map(|i| self.dims[i])
    }

    /// A group's `[N, dim]` data.
    ///
    /// # Panics
    /// If there is no such group.
    #[track_caller]
    pub fn get(&self, name: &str) -> &[f32] {
        match self.index(name) {
            Some(i) => &self.data[i],
            None => panic!(
                "Observations::get: no group `{name}` (have {:?})",
                self.names
            ),
        }
    }

    /// A group's `[N, dim]` data, mutable.
    ///
    /// # Panics
    /// If there is no such group.
    #[track_caller]
    pub fn get_mut(&mut self, name: &str) -> &mut [f32] {
        match self.index(name) {
            Some(i) => &mut self.data[i],
            None => panic!(
                "Observations::get_mut: no group `{name}` (have {:?})",
                self.names
            ),
        }
    }

    /// Row `env` of a group.
    pub fn row(&self, name: &str, env: usize) -> &[f32] {
        let d = self.dim(name).unwrap_or(0);
        &self.get(name)[env * d..(env + 1) * d]
    }

    /// Row `env` of a group, mutable.
    pub fn row_mut(&mut self, name: &str, env: usize) -> &mut [f32] {
        let d = self.dim(name).unwrap_or(0);
        &mut self.get_mut(name)[env * d..(env + 1) * d]
    }

    /// Row `env` of two different groups, both mutable (e.g. to let an env write its actor and critic
    /// observations at once).
    ///
    /// # Panics
    /// If a group is missing or `a == b`.
    #[track_caller]
    pub fn rows_mut_pair(&mut self, a: &str, b: &str, env: usize) -> (&mut [f32], &mut [f32]) {
        let (ia, ib) = match (self.index(a), self.index(b)) {
            (Some(ia), Some(ib)) if ia != ib => (ia, ib),
            _ => panic!("Observations::rows_mut_pair: need two distinct groups, got `{a}`, `{b}`"),
        };
        let (da, db) = (self.dims[ia], self.dims[ib]);
        let (lo, hi) = self.data.split_at_mut(ia.max(ib));
        let (first, second) = (&mut lo[ia.min(ib)], &mut hi[0]);
        let (xa, xb) = if ia < ib {
            (first, second)
        } else {
            (second, first)
        };
        (
            &mut xa[env * da..(env + 1) * da],
            &mut xb[env * db..(env + 1) * db],
        )
    }

    /// Whether every value of row `env` in every group is finite.
    pub fn row_is_finite(&self, env: usize) -> bool {
        self.dims
            .iter()
            .zip(&self.data)
            .all(|(&d, v)| v[env * d..(env + 1) * d].iter().all(|x| x.is_finite()))
    }

    /// Copy row `env` of every group from `src` (same layout).
    pub fn copy_row_from(&mut self, src: &Observations, env: usize) {
        for ((&d, dst), s) in self.dims.iter().zip(&mut self.data).zip(&src.data) {
            dst[env * d..(env + 1) * d].copy_from_slice(&s[env * d..(env + 1) * d]);
        }
    }
}

/// What one [`VecEnv::step`] produced, per environment.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StepResult {
    /// Observations after the step; for finished environments, the first observation of the new
    /// episode (auto-reset).
    pub obs: Observations,
    /// Reward of the step, `[N]`.
    pub rewards: Vec<f32>,
    /// The episode ended in a terminal state (no bootstrap), `[N]`.
    pub terminated: Vec<bool>,
    /// The episode was cut by a time limit (bootstrap from [`StepResult::final_obs`]), `[N]`.
    pub truncated: Vec<bool>,
    /// For rows with `terminated || truncated`: the observation the episode ended in (before the
    /// reset). Other rows are unspecified.
    pub final_obs: Observations,
}

impl StepResult {
    /// Buffers for `num_envs` environments with the given observation groups.
    pub fn new(num_envs: usize, groups: &[(&str, usize)]) -> Self {
        Self {
            obs: Observations::new(num_envs, groups),
            rewards: vec![0.0; num_envs],
            terminated: vec![false; num_envs],
            truncated: vec![false; num_envs],
            final_obs: Observations::new(num_envs, groups),
        }
    }
}

/// A batch of `N` environments stepped together, seeded, with automatic reset.
///
/// Contract:
/// - [`VecEnv::reset`] (re)starts every environment from the streams of [`VecEnv::seed`]; each env
///   draws from its own stream derived from `(seed, index)`.
/// - [`VecEnv::step`] takes actions `[N, action_dim]` row-major; environments whose episode ended are
///   reset before it returns.
/// - The observation groups include [`ACTOR`] and [`CRITIC`].
/// - [`VecEnv::save_state`] / [`VecEnv::load_state`] capture everything needed to continue exactly
///   (internal state, step counters, RNG streams, current observations): the runner stores them in its
///   checkpoints.
pub trait VecEnv {
    /// Number of environments `N`.
    fn num_envs(&self) -> usize;
    /// Action dimension `A`.
    fn action_dim(&self) -> usize;
    /// Re-seed every environment's stream (takes effect at the next [`VecEnv::reset`]).
    fn seed(&mut self, seed: u64);
    /// Reset every environment and return the first observations.
    fn reset(&mut self) -> &Observations;
    /// The current observations (after the last step or reset).
    fn observations(&self) -> &Observations;
    /// Step every environment with `actions: [N, A]`.
    fn step(&mut self, actions: &[f32]) -> &StepResult;
    /// Reset one environment now (quarantine after a non-finite value); updates
    /// [`VecEnv::observations`].
    fn reset_env(&mut self, env: usize);
    /// Write the full state under `{prefix}.*` keys of `ckpt`.
    fn save_state(&self, ckpt: &mut Checkpoint, prefix: &str);
    /// Restore what [`VecEnv::save_state`] wrote; errors name the missing key.
    fn load_state(&mut self, ckpt: &Checkpoint, prefix: &str) -> Result<()>;
}
