//! # wary-sim
//!
//! The simulated world: procedural terrain with non-traversable obstacles, region-wise observation
//! noise, height scans, and the ANYmal-D locomotion task on rapier.
//!
//! Dependency arrows: none to the other wary crates. `wary-sim` speaks plain `&[f32]` slices and its own
//! structs, so it is usable without our nn, and the nn/rl crates are usable without rapier.
//!
//! ## Quick start
//!
//! ```no_run
//! use wary_sim::task::obs::{HEIGHTS_DIM, PRIVILEGED_DIM, PROPRIO_DIM};
//! use wary_sim::task::{LocomotionTask, Observations, StepOutputs, TaskConfig};
//!
//! let n = 4;
//! let mut task = LocomotionTask::new(TaskConfig { num_envs: n, ..TaskConfig::default() }, 0).unwrap();
//! let actions = vec![0.0f32; n * task.action_dim()]; // zero action = the foot trajectory generator
//! let (mut reward, mut terminated, mut truncated) = (vec![0.0; n], vec![false; n], vec![false; n]);
//! task.step(&actions, StepOutputs { reward: &mut reward, terminated: &mut terminated, truncated: &mut truncated });
//! let mut proprio = vec![0.0; n * PROPRIO_DIM];
//! let (mut h_true, mut h_noisy, mut h_missing) =
//!     (vec![0.0; n * HEIGHTS_DIM], vec![0.0; n * HEIGHTS_DIM], vec![0.0; n * HEIGHTS_DIM]);
//! let mut privileged = vec![0.0; n * PRIVILEGED_DIM];
//! task.observe(Observations {
//!     proprio: &mut proprio,
//!     heights_true: &mut h_true,
//!     heights_noisy: &mut h_noisy,
//!     heights_missing: &mut h_missing,
//!     privileged: &mut privileged,
//! });
//! ```
//!
//! ## Features
//! - [`urdf`]: URDF parsing through `rapier3d-urdf`'s `urdf-rs`, validation with errors naming the file,
//!   link and joint, and collapsing of fixed joints (mass, centre of mass and inertia composed). Loads the
//!   real ANYbotics B/C/D descriptions (meshes skipped, primitive collisions kept).
//! - [`robot`]: the joint table ([`robot::JOINT_NAMES`]: LF, RF, LH, RH × HAA, HFE, KFE), the bundled
//!   ANYmal D (`assets/anymal_d/anymal_d.urdf`, 51.54 kg), forward kinematics, analytic leg IK, the PD
//!   actuator (kp 80, kd 2, |τ| ≤ 80 N·m, 8.5 rad/s).
//! - [`gait`]: Lee et al. 2020's foot trajectory generator, the 16-dim FTG action and the 12-dim joint
//!   action.
//! - [`world`]: rapier worlds with impulse joints and explicit PD torques (dt 0.005 s, decimation 4),
//!   several robots per world, contact classification (feet, shanks, thighs, base).
//! - [`task`]: the batched locomotion task (observations into caller buffers, legged_gym rewards,
//!   terminations vs. time-outs, velocity/heading/goal commands, domain randomisation, the terrain
//!   curriculum, per-env RNG streams, bitwise thread-count independence, non-finite env quarantine).
//! - [`terrain`], [`noise`], [`scan`]: the terrain map, region noise and height scans of part 1.
//!
//! ## Speed (measured; see `benches/sim.rs`, `examples/sim_speed.rs`, `crates/sim/examples/world_layout.rs`)
//! On this 2-core machine kind under heavy load from other jobs, so wall-clock figures are pessimistic:
//! - instructions per env step (callgrind, 16 envs, random actions, mixed terrain, observations
//!   included): 3.67 M with one world per robot, 2.62 M with 16 robots per world (the default),
//!   2.39 M with 2 solver iterations × 2 PGS, 3.41 M with 8 iterations;
//! - 16 robots in one world are ~1.9× faster per robot than one world each (rapier batches the
//!   independent robots' joints and contacts in its SIMD lanes; a single robot's joints all share bodies
//!   and run scalar);
//! - about 1,200–1,900 policy-rate env steps per CPU-second on mixed terrain with random actions
//!   (target 5,000: not reached). The time goes to rapier's solver (joint and contact constraints,
//!   ~45%) and narrow phase on the heightfield (~40%: a 0.05 m grid puts many triangles under each
//!   shape); scans are ~2%.
//!
//! ## Limitations
//! - Speed is below the 5,000 policy steps/s per core target (see above).
//! - Joints are rapier impulse joints: at the default 4 solver iterations (joint warm start on) they
//!   drift by < 2 mm standing and < 4 mm trotting ([`world::RobotWorld::joint_error`]).
//! - The FTG alone trots in place (drifting ~0.7 m in 20 s) and walks forward with a constant HFE offset;
//!   the hind feet sometimes drag through their swing with kp 80.
//! - Contact forces are those of the last physics step of a policy step; contacts count above
//!   [`world::CONTACT_FORCE`].
//! - Pushes are a horizontal force over 0.1 s (so they show in the privileged external wrench) rather
//!   than legged_gym's instantaneous velocity change.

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
