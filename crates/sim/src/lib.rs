//! # wary-sim
//!
//! The simulated world: procedural terrain with non-traversable obstacles, region-wise observation
//! noise, height scans, and the ANYmal-D locomotion task on rapier.
//!
//! Dependency arrows: none to the other wary crates. `wary-sim` speaks plain `&[f32]` slices and its own
//! structs, so it is usable without our nn, and the nn/rl crates are usable without rapier.

pub mod config;
mod error;
pub mod gait;
pub mod noise;
pub mod robot;
pub mod scan;
pub mod task;
pub mod terrain;
pub mod urdf;
pub mod world;

pub use error::SimError;
/// The math types of the public API (`Vec3`, `Quat`, `DVec3`), re-exported so users need not pin glam.
pub use glam;
