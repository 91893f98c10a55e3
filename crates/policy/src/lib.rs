//! # wary-policy
//!
//! The ANYmal networks of the paper: the privileged teacher, the student with per-foot exteroceptive
//! encoders, an ensemble of GRU belief encoders with MC-dropout belief and height decoders, and the
//! action network that reads the belief mean and its total variance (eq. 4); distillation and
//! fine-tuning losses.
//!
//! Dependency arrows: `wary-policy -> wary-nn, wary-uncertainty, wary-rl`.
//!
//! ## Limitations
//! - Filled in by the policy issues; this crate currently only fixes its place in the workspace.
