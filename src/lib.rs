//! # wary
//!
//! The top-level glue of the wary workspace: adapters between `wary-sim` and `wary-rl`/`wary-policy`, the
//! three training stages, and helpers the examples share (command-line conventions, plotting).
//!
//! Dependency arrows: `wary -> wary-nn, wary-uncertainty, wary-rl, wary-sim, wary-policy`.

pub mod cli;
pub mod env;
pub mod eval;
pub mod plot;
pub mod render;
pub mod stages;
