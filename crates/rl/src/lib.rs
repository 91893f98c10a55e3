//! # wary-rl
//!
//! Reinforcement learning that knows nothing of robots: the batched `VecEnv` trait, rollout storage, GAE,
//! PPO with rsl_rl's defaults and semantics, behaviour cloning / DAgger for distillation, and a runner that
//! logs, checkpoints and resumes exactly.
//!
//! Dependency arrows: `wary-rl -> wary-nn` only.
//!
//! ## Limitations
//! - Filled in by the RL issue; this crate currently only fixes its place in the workspace.
