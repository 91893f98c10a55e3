//! # wary-sim
//!
//! The simulated world: procedural terrain with non-traversable obstacles, region-wise observation
//! noise, height scans, and (later) the ANYmal-D locomotion task on rapier.
//!
//! Dependency arrows: none to the other wary crates. `wary-sim` speaks plain `&[f32]` slices and its own
//! structs, so it is usable without our nn, and the nn/rl crates are usable without rapier.
//!
//! ## Quick start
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
//!   guards it), and [`terrain::next_level`], legged_gym's level-up/down rule.
//! - [`noise`]: per-point z noise, xy jitter, a constant offset per region, outliers, missing points (with
//!   a mask; the fill value is [`noise::MISSING_FILL`]), drift over the episode; presets `nominal`,
//!   `offset`, `noisy`, `missing` scaled by an intensity `i ∈ [0, 1]`; random rectangle or Voronoi
//!   regions resampled per episode; fixed override regions for evaluation scenarios.
//! - [`scan`]: the paper's 4 × 52 foot rings and legged_gym's 17 × 11 base grid, true + noisy + mask into
//!   caller buffers, serial or over rayon with identical results.
//! - [`config`]: TOML loading with `deny_unknown_fields` and validation naming the field; the defaults
//!   are shipped as `configs/sim/terrain.toml` and `configs/sim/noise_regions.toml`.
//!
//! ## Cost
//! `cargo bench --bench scan -- --noplot` on this machine kind (2 shared vCPUs, busy; criterion
//! medians): see the report of issue 5 and `benches/scan.rs`. The true + noisy scan of 208 points costs
//! roughly 4–5× the true scan alone: per point it draws two 64-bit ChaCha8 words, three normals, and
//! re-reads the grid at the jittered position.
//!
//! ## Limitations
//! - No physics here yet: the rapier robot and the heightfield collider come with the task (issue 6).
//! - Traversability is a flag per sample (nearest-sample lookup), set by the generators; it does not
//!   look at slopes.
//! - Rectangle regions are one grid per episode (random phase and side lengths, the same sizes
//!   everywhere), not a random rectangle packing; Voronoi regions are ~2.5× slower to look up.
//! - Region configurations depend on the region's cell index and the episode key only, so two robots
//!   with the same field seed and stream see the same regions; give every environment its own stream.
//! - Gaussian noise uses a table sampler (exact bin masses, exact tails beyond 3.1 σ, piecewise
//!   constant density in between), not `rand_distr`'s ziggurat; probabilities are resolved to 2⁻³².
//! - The frozen fingerprints hold on x86-64 Linux; `tan`/`cos` come from the platform's libm, so
//!   another platform may need its own values.
//! - Drift is in z only; the xy jitter is independent per point (no correlated map deformation).

pub mod config;
mod error;
mod gauss;
pub mod noise;
pub mod scan;
pub mod terrain;

pub use error::SimError;
