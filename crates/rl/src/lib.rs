//! # wary-rl
//!
//! Reinforcement learning that knows nothing of robots: the batched [`VecEnv`](env::VecEnv) trait,
//! rollout storage, GAE, PPO with rsl_rl's defaults and semantics, behaviour cloning / DAgger for
//! distillation, and a runner that logs, checkpoints and resumes exactly.
//!
//! Dependency arrows: `wary-rl -> wary-nn` only.
//!
//! ## Quick start
//!
//! ```
//! use wary_rl::actor_critic::{ActorCritic, ActorCriticConfig};
//! use wary_rl::config::RunnerConfig;
//! use wary_rl::envs::{Batched, Pendulum};
//! use wary_rl::ppo::PpoConfig;
//! use wary_rl::rng::{stream, streams};
//! use wary_rl::runner::Runner;
//!
//! let seed = 0;
//! let env = Batched::new(4, seed, |_| Pendulum::new());
//! let pc = ActorCriticConfig { actor_hidden: vec![32], critic_hidden: vec![32], ..Default::default() };
//! let policy = ActorCritic::new(3, 3, 1, &pc, &mut stream(seed, streams::INIT))?;
//! let rc = RunnerConfig { num_steps_per_env: 16, seed, ..Default::default() };
//! let mut runner = Runner::new(env, policy, rc, PpoConfig::default())?;
//! let dir = std::env::temp_dir().join("wary-rl-doc-quickstart");
//! runner.log_to(&dir)?; // config.toml, metrics.csv, TensorBoard events, checkpoints
//! runner.learn(2, |it| println!("it {} return {:.1}", it.log.iteration, it.log.mean_return))?;
//! assert_eq!(runner.global_step(), 2 * 4 * 16);
//! // Later, or after a crash: continue exactly where the last checkpoint left off.
//! let env = Batched::new(4, seed, |_| Pendulum::new());
//! let policy = ActorCritic::new(3, 3, 1, &pc, &mut stream(seed, streams::INIT))?;
//! let mut again = Runner::new(env, policy, RunnerConfig { num_steps_per_env: 16, seed, ..Default::default() }, PpoConfig::default())?;
//! assert_eq!(again.resume(&dir)?.iteration, 2);
//! # std::fs::remove_dir_all(&dir).ok();
//! # Ok::<(), wary_rl::Error>(())
//! ```
//!
//! ## Features
//! - [`env::VecEnv`]: `N` environments stepped together, named observation groups (at least
//!   [`env::ACTOR`] and [`env::CRITIC`]), rewards, separate `terminated` / `truncated` flags, automatic
//!   reset keeping the final observation for bootstrapping, per-env seeded streams, and a state hook for
//!   checkpoints. [`envs::Batched`] turns any single [`envs::Env`] into one.
//! - [`envs::Pendulum`] (Gymnasium `Pendulum-v1`, exactly) and [`envs::PointMass`] (reach a goal,
//!   avoid a forbidden disc: terminal success/failure and a time limit).
//! - [`storage::RolloutStorage`] and [`gae::gae`]: GAE(γ, λ) that bootstraps on truncation from the
//!   value of the final observation and not on termination; advantage normalisation; feed-forward
//!   minibatches as rsl_rl makes them and recurrent minibatches (whole-window sequences with the
//!   hidden state at the window start and episode-start reset flags, for truncated BPTT).
//! - [`actor_critic::Policy`]: the interface PPO, the runner and BC train;
//!   [`actor_critic::ActorCritic`] is rsl_rl's `ActorCritic` (and, with a GRU, `ActorCriticRecurrent`)
//!   with a learned, clamped log-std and a separate critic.
//! - [`normalizer::Normalizer`]: rsl_rl's empirical observation normalisation, exact in checkpoints.
//! - [`ppo`]: rsl_rl's PPO (clip 0.2, clipped value loss, value coef 1, entropy 0.01, γ 0.99, λ 0.95,
//!   5 epochs × 4 minibatches, Adam 1e-3 with the adaptive-KL schedule, grad norm 1.0), checked
//!   against PyTorch; [`ppo::PpoConfig`] is serde with `deny_unknown_fields` and `validate()`.
//! - [`bc`]: behaviour cloning with an extra-loss hook, and DAgger collection (student drives,
//!   teacher labels).
//! - [`runner::Runner`]: collect → GAE → update → log → checkpoint every `save_interval`; exact
//!   resume ([`runner::Runner::resume`], falling back past unreadable checkpoints); read-only loading
//!   for evaluation ([`runner::load_for_eval`]); [`runner::evaluate`].
//! - Guards: a non-finite observation or reward terminates that env without bootstrap, resets it and
//!   is counted; a minibatch with a non-finite loss or gradient is skipped and reported; an update
//!   where every minibatch was skipped, non-finite parameters or policy outputs stop the run with
//!   [`Error::NonFinite`].
//! - Logging ([`log`]): `config.toml`, `metrics.csv`, TensorBoard event files from an own
//!   [`tensorboard`] writer (TFRecord framing, masked CRC32C, hand-encoded `Event` protos); with the
//!   `progress` feature an indicatif progress bar (return, steps/s), with the `plot` feature a
//!   `learning_curve.png` (training episodes' mean return in the training reward;
//!   `plot::learning_curve_scaled` redraws it in other units).
//!
//! ## Limitations
//! - Single process, CPU; the envs of a [`envs::Batched`] are stepped serially.
//! - Recurrent minibatches are whole rollout windows split over envs (no trajectory padding as
//!   rsl_rl does); the window length is `num_steps_per_env`.
//! - [`bc::Bc`] trains feed-forward students on single steps; sequence (BPTT) distillation is left to
//!   the caller through [`storage::SequenceBatch`] and [`actor_critic::Memory`].
//! - Only scalar TensorBoard summaries; no histograms or images.
//! - Env state restore is the env's responsibility ([`env::VecEnv::load_state`]); the runner restores
//!   it last, after every other part of a checkpoint has been checked.
//! - rsl_rl's feed-forward minibatch order is reproduced: one permutation per update, replayed for
//!   every epoch.

pub mod actor_critic;
pub mod bc;
pub mod config;
pub mod env;
pub mod envs;
mod error;
pub mod gae;
pub mod log;
pub mod normalizer;
#[cfg(feature = "plot")]
pub mod plot;
pub mod ppo;
pub mod rng;
pub mod runner;
pub mod storage;
pub mod tensorboard;

pub use error::{Error, Result};
