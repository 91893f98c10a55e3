//! # wary-policy
//!
//! The ANYmal networks of the paper: the privileged teacher, the student with per-foot exteroceptive
//! encoders, an ensemble of GRU belief encoders with MC-dropout belief and height decoders, and the
//! action network that reads the belief mean and its total variance (eq. 4); distillation and
//! fine-tuning losses.
//!
//! Dependency arrows: `wary-policy -> wary-nn, wary-uncertainty, wary-rl`.
//!
//! ## Contents
//! - [`obs`]: the observation sizes and offsets the networks read.
//! - [`teacher::Teacher`]: the privileged teacher (stage 1), a [`wary_rl::actor_critic::Policy`].
//!
//! ## Limitations
//! - The student networks, distillation and fine-tuning are not written yet.

pub mod error;
pub mod obs;
pub mod teacher;

pub use error::{Error, Result};
pub use teacher::{Teacher, TeacherConfig};
