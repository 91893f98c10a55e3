//! # wary-rl
//!
//! Reinforcement learning that knows nothing of robots.
//!
//! Dependency arrows: `wary-rl -> wary-nn` only.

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
