//! The training config: runner settings, PPO and the policy, as one TOML document.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::actor_critic::ActorCriticConfig;
use crate::ppo::PpoConfig;
use crate::{Error, Result};

/// Runner settings. `Default` = rsl_rl's `OnPolicyRunner` / legged_gym's defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RunnerConfig {
    /// Steps collected per env per iteration `T`.
    pub num_steps_per_env: usize,
    /// Iterations of [`crate::runner::Runner::learn`] when no count is given.
    pub max_iterations: usize,
    /// Save a checkpoint every this many iterations (and after the last one).
    pub save_interval: usize,
    /// Keep only the newest this many checkpoints (0: keep all).
    pub keep_checkpoints: usize,
    /// Seed of every stream (env `i`: `(seed, ENV_BASE + i)`, actions, shuffling, initialisation).
    pub seed: u64,
    /// Running normalisation of the actor and critic observations.
    pub empirical_normalization: bool,
    /// Completed episodes averaged in the mean-return metric (rsl_rl: 100).
    pub episode_window: usize,
    /// Clip normalised observations to `±obs_clip` (legged_gym clips observations at 100; none by
    /// default). Only applies with `empirical_normalization`.
    pub obs_clip: Option<f32>,
    /// Correlation `ρ` of the exploration noise from one step to the next within an episode:
    /// `z_t = ρ z_{t−1} + √(1 − ρ²) ξ_t` with `ξ_t ~ N(0, 1)`, an AR(1) (discretised
    /// Ornstein–Uhlenbeck) process whose every step is still `N(0, 1)`, so the sampled action keeps
    /// the policy's marginal `N(μ, σ²)` and PPO's ratios are computed as usual (as with gSDE). A
    /// new episode starts from a fresh draw. 0 (the default): independent draws, as rsl_rl. With
    /// `ρ > 0` a sustained change (walking slower for a second) is explored with a standard
    /// deviation `√((1 + ρ)/(1 − ρ))` times larger over long windows than with independent noise,
    /// whose steps the body's dynamics average away; the per-step spread is unchanged.
    pub action_noise_correlation: f32,
}

impl Default for RunnerConfig {
    fn default() -> Self {
        Self {
            num_steps_per_env: 24,
            max_iterations: 1500,
            save_interval: 50,
            keep_checkpoints: 0,
            seed: 0,
            empirical_normalization: false,
            episode_window: 100,
            obs_clip: None,
            action_noise_correlation: 0.0,
        }
    }
}

impl RunnerConfig {
    /// Check every field; the error names the first bad one (`runner.<field>`).
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &str, reason: &str| {
            Err(Error::Config {
                field: format!("runner.{field}"),
                reason: reason.into(),
            })
        };
        if self.num_steps_per_env == 0 {
            return bad("num_steps_per_env", "must be ≥ 1");
        }
        if self.save_interval == 0 {
            return bad("save_interval", "must be ≥ 1");
        }
        if self.episode_window == 0 {
            return bad("episode_window", "must be ≥ 1");
        }
        if let Some(c) = self.obs_clip
            && !(c.is_finite() && c > 0.0)
        {
            return bad("obs_clip", "must be a finite number > 0");
        }
        let rho = self.action_noise_correlation;
        if !(rho.is_finite() && (0.0..1.0).contains(&rho)) {
            return bad("action_noise_correlation", "must be in [0, 1)");
        }
        Ok(())
    }
}

/// Everything a PPO run is configured by.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// Runner settings.
    pub runner: RunnerConfig,
    /// PPO hyper-parameters.
    pub ppo: PpoConfig,
    /// Actor-critic sizes.
    pub policy: ActorCriticConfig,
}

impl TrainConfig {
    /// Check every section.
    pub fn validate(&self) -> Result<()> {
        self.runner.validate()?;
        self.ppo.validate()?;
        self.policy.validate()
    }

    /// Parse TOML (unknown fields are errors) and validate; `path` names the source in errors.
    pub fn from_toml(text: &str, path: &Path) -> Result<Self> {
        let cfg: Self = toml::from_str(text).map_err(|e| Error::ConfigParse {
            path: path.into(),
            reason: e.to_string(),
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Read and validate a TOML file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(crate::error::io(path))?;
        Self::from_toml(&text, path)
    }

    /// The config as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_else(|e| format!("# cannot serialise config: {e}\n"))
    }
}
