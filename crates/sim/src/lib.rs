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
//! Terrain, noise and scans on their own:
//!
//! ```
//! use wary_sim::noise::{Background, NoiseField, RegionNoiseConfig};
//! use wary_sim::scan::{ScanInput, ScanOutput, ScanPattern, Scanner};
//! use wary_sim::terrain::{TerrainConfig, TerrainKind, TerrainMap, TerrainProportions};
//!
//! // A small curriculum map: 2 levels × 3 columns of 8 m tiles with pits, at 0.05 m.
//! let cfg = TerrainConfig {
//!     levels: 2,
//!     columns: 3,
//!     proportions: TerrainProportions::only(TerrainKind::Pits),
//!     ..TerrainConfig::default()
//! };
//! let map = TerrainMap::generate(&cfg, 0)?;
//! let grid = map.grid();
//!
//! // Two robots at tile centres; feet LF, RF, LH, RH at foot height.
//! let mut anchors = Vec::new();
//! for tile in [(0, 0), (1, 2)] {
//!     let c = map.tile_centre(tile.0, tile.1);
//!     for (dx, dy) in [(0.35, 0.2), (0.35, -0.2), (-0.35, 0.2), (-0.35, -0.2)] {
//!         let (x, y) = (c.x + dx, c.y + dy);
//!         anchors.push([x, y, grid.height(x, y)]);
//!     }
//! }
//! let yaw = [0.0, 1.2];
//!
//! // One noise field per robot (its own stream), resampled at every episode reset.
//! let mut fields: Vec<NoiseField> = (0..2)
//!     .map(|env| NoiseField::new(Background::Regions(RegionNoiseConfig::default()), 7, env))
//!     .collect();
//!
//! let scanner = Scanner::new(ScanPattern::foot_rings()); // 4 × 52 = 208 points per robot
//! let n = 2 * scanner.pattern().points_per_robot();
//! let (mut truth, mut noisy, mut missing) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
//! scanner.scan(
//!     grid,
//!     ScanInput { anchors: &anchors, yaw: &yaw },
//!     &mut fields,
//!     ScanOutput { truth: &mut truth, noisy: &mut noisy, missing: &mut missing },
//! );
//! // Spawn platforms are flat: every true point of both robots is at foot height ...
//! assert!(truth.iter().all(|h| h.abs() < 1e-6));
//! // ... while the noisy scan is not, and missing points are flagged in the mask.
//! assert!(noisy.iter().zip(&truth).any(|(z, t)| z != t));
//! assert!(missing.iter().all(|&m| m == 0.0 || m == 1.0));
//! # Ok::<(), wary_sim::SimError>(())
//! ```
//!
//! ## Features
//! - [`urdf`]: URDF loading in stages (a scan of the text with `xml-rs`, parsing with `rapier3d-urdf`'s
//!   `urdf-rs`, validation, collapsing of fixed joints with mass, centre of mass and inertia composed),
//!   with errors naming the file, line, link and joint; the [`urdf`] module docs tabulate every
//!   malformed input it rejects and the message. Loads the real ANYbotics B/C/D descriptions (meshes
//!   skipped, primitive collisions kept; C needs two options, see there).
//! - [`robot`]: the joint table ([`robot::JOINT_NAMES`]: LF, RF, LH, RH × HAA, HFE, KFE), the bundled
//!   ANYmal D (`assets/anymal_d/anymal_d.urdf`, 51.54 kg), forward kinematics, analytic leg IK, the PD
//!   actuator (kp 80, kd 2, |τ| ≤ 80 N·m, 8.5 rad/s).
//! - [`gait`]: Lee et al. 2020's foot trajectory generator, the 16-dim FTG action and the 12-dim joint
//!   action.
//! - [`world`]: rapier worlds with impulse joints and explicit PD torques (dt 0.005 s, decimation 4),
//!   several robots per world, contact classification (feet, shanks, thighs, base), solver and contact
//!   settings in [`world::PhysicsConfig`].
//! - [`task`]: the batched locomotion task (observations into caller buffers, legged_gym rewards,
//!   terminations vs. time-outs, velocity/heading/goal commands, domain randomisation, the terrain
//!   curriculum, per-env RNG streams, bitwise thread-count independence, non-finite env quarantine).
//! - [`terrain`], [`noise`], [`scan`]: the terrain map, region noise and height scans of part 1.
//! - [`terrain::HeightGrid`]: heights and a traversability flag per sample, with a lookup on parry's
//!   triangulation (observations agree with the physics surface to float precision; tested against
//!   parry3d's `HeightField`), a bilinear lookup, a batched lookup, and [`terrain::ParryLayout`], the
//!   numbers that build the identical rapier heightfield without reordering the samples.
//! - [`terrain::generators`]: flat, slopes up/down (up to 0.4 rad), rough slope (±0.05 m), stairs up/down
//!   (0.05 + 0.18·d m steps, 0.31 m treads), discrete obstacles, stepping stones, gaps, and the paper's
//!   non-traversable pits (≥ 1 m deep) and walls/boxes (≥ 0.5 m high), each a function of `d ∈ [0, 1]`
//!   and a seeded RNG.
//! - [`terrain::TerrainMap`]: the curriculum map (rows = levels, columns = kinds in configurable
//!   proportions, flat border), bit-identical for a seed on any thread count (a frozen fingerprint test
//!   guards it), [`terrain::next_level`], legged_gym's level-up/down rule, and
//!   [`terrain::next_level_by_survival`], ours for the non-traversable pits and walls.
//! - [`noise`]: per-point z noise, xy jitter, a constant offset per region, outliers, missing points (with
//!   a mask; the fill value is [`noise::MISSING_FILL`]), drift over the episode; presets `nominal`,
//!   `offset`, `noisy`, `missing` scaled by an intensity `i ∈ [0, 1]`; random rectangle or Voronoi
//!   regions resampled per episode; fixed override regions for evaluation scenarios.
//! - [`scan`]: the paper's 4 × 52 foot rings and legged_gym's 17 × 11 base grid, true + noisy + mask into
//!   caller buffers, serial or over rayon with identical results.
//! - [`config`]: TOML loading with `deny_unknown_fields` and validation naming the field; the defaults
//!   are shipped as `configs/sim/terrain.toml` and `configs/sim/noise_regions.toml`.
//!
//! ## Speed (measured; see `benches/sim.rs`, `examples/sim_speed.rs`, `crates/sim/examples/world_layout.rs`)
//! On this 2-core machine kind under load from other jobs (load average 4–7), so per-CPU-second and
//! instruction figures are the ones to compare:
//! - instructions per env step (callgrind on `sim_speed --envs 16 --threads 1 --steps 40 --small`: random
//!   actions, mixed terrain, observations included; program total / 640): 2.74 M before the speed
//!   work, 1.50 M after the first round, **1.13 M** now (1.45 M → 1.08 M counting only
//!   `LocomotionTask::step` + `observe`) with [`contact::GroundContacts`]: the robot–terrain
//!   contacts computed directly on the grid instead of through parry's generic heightfield path
//!   (rapier's narrow phase: 299 M of the run's 961 M instructions before, 150 M of 725 M now, of
//!   which the ball contacts are 48 M and parry's path for capsules and boxes near the ground 21 M;
//!   per-triangle manifolds, their clustering and bookkeeping are gone). The first round:
//!   capsules and balls instead of cylinders (2.32 M), a 5 mm contact prediction distance instead of
//!   rapier's 20 mm (1.78 M), no constraint rows for the ±3π HFE/KFE limits that can never bind
//!   (1.69 M), 2 solver iterations × 4 PGS iterations instead of 4 × 1 at the same joint accuracy
//!   (1.50 M; see [`world::PhysicsConfig::pgs_iterations`]). Measured alternatives: 3 × 2 1.58 M,
//!   4 × 1 without the stabilisation pass 1.55 M, 8 × 1 2.46 M, a 0.1 m terrain grid (at 4 × 1) 1.44 M —
//!   the scans would then see another surface than the 0.05 m one they are specified on, so it is
//!   not used;
//! - 16 robots in one world are ~1.9× faster per robot than one world each (rapier batches the
//!   independent robots' joints and contacts in its SIMD lanes; a single robot's joints all share bodies
//!   and run scalar);
//! - policy-rate env steps per CPU-second, random actions, mixed terrain, observations included, in
//!   back-to-back runs at load 5–7 (CPU time itself varies ~20% with the other jobs' load): 64 envs on one
//!   thread 4,600–5,500 (`sim_speed --envs 64 --threads 1 --steps 300`; the code before the speed work:
//!   2,000–2,100 in the same sitting) and 5,900 in the criterion CPU-time group; two threads keep
//!   93–100% of the per-CPU-second rate; one env 4,500–5,200. The 5,000 per core target is met in the
//!   quieter runs, not reliably. Where the time goes (`perf record`, 64 envs, one
//!   thread): parry's heightfield contacts ~27% (a foot sphere meets ~9 triangles of the 0.05 m grid
//!   per step) and rapier's per-pair narrow-phase bookkeeping ~11%, impulse-joint constraints ~20% (12
//!   joints per robot rebuilt every substep, a sixth of them on rapier's scalar path), the rest of the
//!   solver ~12%, contact constraints ~6%, memset/memcpy/malloc inside rapier ~8%, scans and noise ~5%,
//!   the broad phase ~3%, this crate's task and world code ~1.6%.
//!   A later sitting on the otherwise idle machine (10:35 UTC, load ~1, but in one of the machine's slow
//!   phases: the PyTorch nn anchor took 144–166 ms there against 86 ms at 09:52) gave, from
//!   `cargo bench -p wary --bench sim -- policy_step`: 2,490 per CPU-second with 64 envs on one
//!   thread, 2,430 per core on two, 2,480 with one env; wall 2,250 (64 envs, 1 thread) and 4,370
//!   (2 threads, 1.94×).

//! ## Cost
//! 208 foot points per robot on the default map under the default region noise. Instructions per
//! robot from callgrind (`examples/scan_cost.rs`, recipe in its docs; valgrind has no AVX-512, so these
//! count the AVX2 path). On this shared machine, whose speed swings ~3× with the other tenants, the
//! speed criterion is a same-sitting ratio: the issue measured "direct interpolation of 208 points"
//! at ~4.4 µs and asks for ≤ 3 µs including the noise, i.e. true + noisy ≤ 0.68 × `direct_208` (the
//! plain per-point `HeightGrid::height` loop, bit-equal to the true scan) in the same run of
//! `cargo bench -p wary --bench scan -- --noplot 'scan_cpu/(direct_208|feet_208_true_noisy)/'`
//! (criterion medians of the benchmarking thread's CPU time; this CPU takes the AVX-512 path).
//!
//! | case | instructions (AVX2), before → now | noisy / direct, 3 runs (16:30 UTC, load 2.2–2.8) |
//! |---|---|---|
//! | true + noisy, 1 robot | 27.0 k → **26.6 k** | **0.675, 0.663, 0.622** (1.73–2.13 µs vs 2.57–3.43 µs) |
//! | true + noisy, 256 robots | 26.2 k → **25.9 k** | **0.605, 0.523, 0.642** (1.95–2.37 µs vs 3.38–3.73 µs) |
//! | true only, 1 robot | 6.6 k → 6.1 k | |
//! | true only, 256 robots | 6.4 k → 5.9 k | |
//!
//! "Before" is the fused 32-bit kernel with the 512-bin piecewise-linear normal table, which in the
//! same kind of run gave ratios 0.81–0.91 (1 robot) and 0.75–0.83 (256). Two more runs of the final
//! code at 16:52 UTC (load 3.3–3.9, a slower phase: direct 5.5 µs / 7.3–7.8 µs) gave 0.551, 0.619
//! (1 robot) and 0.510, 0.508 (256). The lead's sitting on the merged code at 17:16–17:19 UTC (load
//! 1.0, nothing else running, a slow phase: probe 33–49 GFLOP/s, direct 5.96–6.30 µs / 7.7–8.0 µs)
//! gave 0.568, 0.582, 0.600 (1 robot, 3.47–3.58 µs) and 0.547, 0.680, 0.525 (256, 4.19–5.24 µs).
//! The target ratio is met in every run but that 0.680 (its noisy interval was 1.16–1.56 ms), narrowly
//! for one robot in the quicker phase. The AVX2 instruction count barely moved: the gains are in what
//! AVX-512 does with the same work.
//!
//! Per point the noise takes four 32-bit `mix32` words (only 32-bit multiplies, which AVX2 has),
//! three normals and a second grid read where the region jitters, fused into one kernel per 16
//! points (`noise::corrupt_many`); region configurations are blended into the lanes by bit masks, one
//! region at a time. The normals are a 32-bin cubic inverse CDF whose coefficients (4 × 32 `f32`)
//! stay in registers: one `vpermt2ps` per coefficient and 16 lanes on AVX-512, four 8-entry permutes
//! and three blends per 8 lanes on AVX2, where the old table needed a memory gather (AVX-512) or 96
//! scalar loads (AVX2) per 16 points. Grid reads clamp the cell index (a no-op: it is in range by
//! construction) so the compiler sees them in bounds and gathers them (`vgatherdps`, or on AVX-512
//! `vpgatherdq` of each cell row's two samples as one 8-byte word); the AVX2 path still loads the
//! samples one by one (the compiler does not use AVX2 gathers, and writing them needs `unsafe`).
//! What is left on AVX-512 (`perf`): the eight grid gathers per 16 points (the truth read and the
//! jittered re-read, ~25% of the cycles, most of it waiting for the map's cache lines), the
//! region configurations (`region_config`, ~3.5%, recomputed per scan) and the vector arithmetic of
//! the words, normals and triangles.

//! ## Limitations
//! - Ball–terrain contacts ([`contact::GroundContacts`], on by default,
//!   [`world::PhysicsConfig::ground_contacts`]) keep only the genuine local minima of the distance to
//!   the surface: one contact per foot on open ground, an edge contact only on convex edges. parry's
//!   generic path (the heightfield has no internal-edge fix) also reports the tilted "ghost" contacts
//!   on the internal edges next to the deepest face. That changes how the robot meets terrain edges:
//!   walking blind with the FTG (`examples/walk.rs`, 20 s, forward 0.14), parry's contacts leave it
//!   stuck at the first stair (0.15 m, 0 falls, seeds 0 and 1) and on a rough slope (0.2–0.3 m),
//!   ours climb 9–12 m of stairs (6 and 11 falls) and cross 2–5 m of rough slope (0 and 1 falls);
//!   on discrete obstacles (d 0.3) seeds 1–5 give 0 falls either way (0.6–4.4 m), seed 0 1.6 m /
//!   0 falls with parry and 3.4 m / 5 falls with ours. Flat ground (a cuboid, not the heightfield)
//!   is unchanged. PhysX, which the paper's Isaac Gym runs, filters internal-edge contacts too.
//!   Capsules and boxes near the terrain still go through parry.
//! - Speed is below the 5,000 policy steps/s per core target (see above).
//! - Joints are rapier impulse joints: at the default 2 × 4 solver iterations (joint warm start on) the
//!   largest joint error over 20 s is ~4 mm trotting in place and ~5–7 mm walking on flat ground or
//!   over discrete obstacles; with random actions on mixed terrain it averages 4.4 mm and peaks at
//!   ~16 mm ([`world::RobotWorld::joint_error`], `examples/walk.rs`, `examples/sim_speed.rs
//!   --joint-error`).
//! - Collision cylinders (shanks, knees) are simulated as capsules of the same radius and length, or as
//!   balls where the cylinder is shorter than wide (the knees), as legged_gym does.
//! - The FTG alone trots in place (drifting ~0.7 m in 20 s) and walks forward with a constant HFE offset;
//!   the hind feet sometimes drag through their swing with kp 80.
//! - Contact forces are those of the last physics step of a policy step; contacts count above
//!   [`world::CONTACT_FORCE`].
//! - Pushes are a horizontal force over 0.1 s (so they show in the privileged external wrench) rather
//!   than legged_gym's instantaneous velocity change.
//! - Traversability is a flag per sample (nearest-sample lookup), set by the generators; it does not
//!   look at slopes.
//! - Rectangle regions are one grid per episode (random phase and side lengths, the same sizes
//!   everywhere), not a random rectangle packing; Voronoi regions are ~2.5× slower to look up.
//! - Region configurations depend on the region's cell index and the episode key only, so two robots
//!   with the same field seed and stream see the same regions; give every environment its own stream.
//! - Gaussian noise uses a table sampler (a 32-bin cubic inverse CDF within 2.6e-5 σ of the exact
//!   quantiles, exact tails beyond 4.32 σ; 20 random bits per magnitude, so |x| is quantized, to
//!   ~0.01 σ at 4.3 σ), not `rand_distr`'s ziggurat; probabilities are resolved to 2⁻³¹.
//! - The frozen fingerprints hold on x86-64 Linux; `tan`/`cos` come from the platform's libm, so
//!   another platform may need its own values.
//! - Drift is in z only; the xy jitter is independent per point (no correlated map deformation).

pub mod config;
pub mod contact;
mod error;
pub mod gait;
mod gauss;
pub mod noise;
pub mod robot;
pub mod scan;
mod simd;
mod snapshot;
pub mod task;
pub mod terrain;
pub mod urdf;
pub mod world;

pub use error::SimError;
/// The math types of the public API (`Vec3`, `Quat`, `DVec3`), re-exported so users need not pin glam.
pub use glam;
