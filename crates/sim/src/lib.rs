//! # wary-sim
//!
//! The simulated world: procedural terrain with non-traversable obstacles, region-wise observation
//! noise, height scans, and (later) the ANYmal-D locomotion task on rapier.
//!
//! Dependency arrows: none to the other wary crates. `wary-sim` speaks plain `&[f32]` slices and its own
//! structs, so it is usable without our nn, and the nn/rl crates are usable without rapier.

pub mod config;
mod error;
mod gauss;
pub mod noise;
pub mod scan;
pub mod terrain;

pub use error::SimError;
