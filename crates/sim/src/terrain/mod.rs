//! Procedural terrain: the [`HeightGrid`], the tile [`generators`] and the curriculum [`TerrainMap`].
//!
//! The map is a grid of square tiles (8 m by default) surrounded by a flat border. Tile `(level, column)`
//! covers world `x ∈ [level·T, (level+1)·T)`, `y ∈ [column·T, (column+1)·T)`: rows along x are
//! difficulty levels (`d = level / (levels − 1)`), columns along y are terrain kinds in the configured
//! proportions. Robots spawn at [`TerrainMap::tile_centre`]; [`next_level`] is legged_gym's curriculum
//! rule for the traversable kinds, [`next_level_by_survival`] ours for pits and walls (where stopping is
//! the right behaviour and the distance rule would demote it).
//!
//! # Default resolution: 0.05 m
//! legged_gym uses 0.1 m. We halve it, measured by `examples/terrain_gallery.rs` (it writes
//! `resolution.json`): the mean |surface − reference| against the same tiles generated at 0.01 m, at
//! d = 0.5, is
//!
//! | kind | 0.1 m | 0.05 m |
//! |---|---|---|
//! | stairs | 11.5 mm | 5.7 mm |
//! | discrete obstacles | 5.4 mm | 2.7 mm |
//! | stepping stones | 91.8 mm | 47.1 mm |
//! | pits | 16.9 mm | 9.4 mm |
//! | walls | 5.7 mm | 3.1 mm |
//!
//! At 0.1 m the 0.1 m gaps between stepping stones are a single sample wide, so the triangulated
//! surface turns them into V-shaped notches; a sample-to-sample ramp covers a third of a 0.31 m stair
//! tread instead of a sixth; and the 0.0315 m foot sphere is much smaller than either cell. The cost is
//! 4× the samples: the default 10 × 20-tile map with its 8 m border has 1920 × 3520 samples (27 MB of
//! heights, 6.8 MB of flags), generated in 0.12 s in release (0.03 s at 0.1 m); scan time does not
//! depend on the resolution.

mod curriculum;
pub mod generators;
mod grid;

use glam::Vec2;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::SimError;
use crate::config::{Validate, non_negative, positive};

pub use curriculum::{difficulty, next_level, next_level_by_survival};
pub use generators::TerrainKind;
pub use grid::{HeightGrid, ParryLayout};

/// Default sample spacing of the map (m); see the module docs for the measured choice.
pub const DEFAULT_RESOLUTION: f32 = 0.05;

/// Relative share of each [`TerrainKind`] among the map's columns (a field per kind; need not sum to 1).
///
/// Defaults (ours): legged_gym's rough-terrain mix (smooth slopes 0.1, rough slopes 0.1, stairs up 0.35,
/// stairs down 0.25, discrete 0.2) rescaled to 0.6 of the columns, plus the paper's non-traversable
/// pits and walls and legged_gym's stones and gaps for the other 0.4.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TerrainProportions {
    /// Share of [`TerrainKind::Flat`].
    pub flat: f32,
    /// Share of [`TerrainKind::SlopeUp`].
    pub slope_up: f32,
    /// Share of [`TerrainKind::SlopeDown`].
    pub slope_down: f32,
    /// Share of [`TerrainKind::RoughSlope`].
    pub rough_slope: f32,
    /// Share of [`TerrainKind::StairsUp`].
    pub stairs_up: f32,
    /// Share of [`TerrainKind::StairsDown`].
    pub stairs_down: f32,
    /// Share of [`TerrainKind::Discrete`].
    pub discrete: f32,
    /// Share of [`TerrainKind::SteppingStones`].
    pub stepping_stones: f32,
    /// Share of [`TerrainKind::Gaps`].
    pub gaps: f32,
    /// Share of [`TerrainKind::Pits`].
    pub pits: f32,
    /// Share of [`TerrainKind::Walls`].
    pub walls: f32,
}

impl Default for TerrainProportions {
    fn default() -> Self {
        TerrainProportions {
            flat: 0.0,
            slope_up: 0.05,
            slope_down: 0.05,
            rough_slope: 0.1,
            stairs_up: 0.15,
            stairs_down: 0.15,
            discrete: 0.1,
            stepping_stones: 0.05,
            gaps: 0.05,
            pits: 0.15,
            walls: 0.15,
        }
    }
}

impl TerrainProportions {
    /// Only one kind.
    pub fn only(kind: TerrainKind) -> Self {
        let mut p = TerrainProportions {
            flat: 0.0,
            slope_up: 0.0,
            slope_down: 0.0,
            rough_slope: 0.0,
            stairs_up: 0.0,
            stairs_down: 0.0,
            discrete: 0.0,
            stepping_stones: 0.0,
            gaps: 0.0,
            pits: 0.0,
            walls: 0.0,
        };
        *p.get_mut(kind) = 1.0;
        p
    }

    /// Every kind equally.
    pub fn uniform() -> Self {
        let mut p = TerrainProportions::only(TerrainKind::Flat);
        for k in TerrainKind::ALL {
            *p.get_mut(k) = 1.0;
        }
        p
    }

    /// The share of `kind`.
    pub fn get(&self, kind: TerrainKind) -> f32 {
        let mut copy = *self;
        *copy.get_mut(kind)
    }

    fn get_mut(&mut self, kind: TerrainKind) -> &mut f32 {
        match kind {
            TerrainKind::Flat => &mut self.flat,
            TerrainKind::SlopeUp => &mut self.slope_up,
            TerrainKind::SlopeDown => &mut self.slope_down,
            TerrainKind::RoughSlope => &mut self.rough_slope,
            TerrainKind::StairsUp => &mut self.stairs_up,
            TerrainKind::StairsDown => &mut self.stairs_down,
            TerrainKind::Discrete => &mut self.discrete,
            TerrainKind::SteppingStones => &mut self.stepping_stones,
            TerrainKind::Gaps => &mut self.gaps,
            TerrainKind::Pits => &mut self.pits,
            TerrainKind::Walls => &mut self.walls,
        }
    }

    /// The kind of column `column` of `columns`: the column's centre `(column + 0.5) / columns` falls
    /// into one kind's interval of the cumulative normalized proportions (kinds in [`TerrainKind::ALL`]
    /// order), as legged_gym's curriculum does.
    ///
    /// # Panics
    /// If `column >= columns`, or the proportions do not validate (all zero, negative, NaN).
    #[track_caller]
    pub fn kind_for_column(&self, column: usize, columns: usize) -> TerrainKind {
        assert!(
            column < columns,
            "kind_for_column: column {column} of {columns}"
        );
        let total: f32 = TerrainKind::ALL.iter().map(|&k| self.get(k)).sum();
        assert!(
            total.is_finite() && total > 0.0,
            "kind_for_column: proportions sum to {total}"
        );
        let choice = (column as f32 + 0.5) / columns as f32 * total;
        let mut acc = 0.0;
        let mut last = TerrainKind::Flat;
        for k in TerrainKind::ALL {
            let p = self.get(k);
            if p <= 0.0 {
                continue;
            }
            acc += p;
            last = k;
            if choice < acc {
                return k;
            }
        }
        last
    }
}

impl Validate for TerrainProportions {
    fn validate(&self) -> Result<(), SimError> {
        for k in TerrainKind::ALL {
            non_negative(&format!("proportions.{}", k.name()), self.get(k))?;
        }
        let total: f32 = TerrainKind::ALL.iter().map(|&k| self.get(k)).sum();
        if total <= 0.0 {
            return Err(SimError::invalid("proportions", "must not all be zero"));
        }
        Ok(())
    }
}

/// The curriculum map's configuration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TerrainConfig {
    /// Sample spacing (m); [`DEFAULT_RESOLUTION`].
    pub resolution: f32,
    /// Side of one square tile (m); legged_gym's 8 m. Must be a multiple of `resolution`.
    pub tile_size: f32,
    /// Number of difficulty levels (rows along x); legged_gym's 10.
    pub levels: usize,
    /// Number of columns (along y), divided among the kinds by `proportions`; legged_gym's 20.
    pub columns: usize,
    /// Flat border around the tiles (m) (ours: 8 m, one tile; legged_gym uses 25 m).
    pub border: f32,
    /// Share of each kind among the columns.
    pub proportions: TerrainProportions,
}

impl Default for TerrainConfig {
    fn default() -> Self {
        TerrainConfig {
            resolution: DEFAULT_RESOLUTION,
            tile_size: 8.0,
            levels: 10,
            columns: 20,
            border: 8.0,
            proportions: TerrainProportions::default(),
        }
    }
}

impl TerrainConfig {
    /// Samples per tile side.
    pub fn tile_samples(&self) -> usize {
        (self.tile_size / self.resolution).round() as usize
    }

    /// Samples of border on each side.
    pub fn border_samples(&self) -> usize {
        (self.border / self.resolution).round() as usize
    }
}

impl Validate for TerrainConfig {
    fn validate(&self) -> Result<(), SimError> {
        positive("resolution", self.resolution)?;
        positive("tile_size", self.tile_size)?;
        non_negative("border", self.border)?;
        if self.levels == 0 {
            return Err(SimError::invalid(
                "levels",
                "must be at least 1 (zero-sized map)",
            ));
        }
        if self.columns == 0 {
            return Err(SimError::invalid(
                "columns",
                "must be at least 1 (zero-sized map)",
            ));
        }
        let n = self.tile_size / self.resolution;
        if n < 8.0 || (n - n.round()).abs() > 1e-3 {
            return Err(SimError::invalid(
                "tile_size",
                format!(
                    "must be a multiple of resolution {} and at least 8 samples, got {} ({n} samples)",
                    self.resolution, self.tile_size
                ),
            ));
        }
        let b = self.border / self.resolution;
        if (b - b.round()).abs() > 1e-3 {
            return Err(SimError::invalid(
                "border",
                format!(
                    "must be a multiple of resolution {}, got {}",
                    self.resolution, self.border
                ),
            ));
        }
        let samples = (2 * self.border_samples() + self.levels * self.tile_samples()) as f64
            * (2 * self.border_samples() + self.columns * self.tile_samples()) as f64;
        if samples > 2e9 {
            return Err(SimError::invalid(
                "resolution",
                format!("gives {samples:e} samples, too many"),
            ));
        }
        self.proportions.validate()
    }
}

/// The generated curriculum map: one [`HeightGrid`] and what each tile is.
#[derive(Debug, Clone)]
pub struct TerrainMap {
    config: TerrainConfig,
    grid: HeightGrid,
    kinds: Vec<TerrainKind>,
}

impl TerrainMap {
    /// Generate the map for `seed`. Each tile draws from its own stream
    /// (`ChaCha8Rng::seed_from_u64(seed)`, stream `level · columns + column`), so the result is
    /// bit-identical for any rayon pool size.
    pub fn generate(config: &TerrainConfig, seed: u64) -> Result<Self, SimError> {
        config.validate()?;
        let n = config.tile_samples();
        let nb = config.border_samples();
        let r = config.resolution;
        let (nx, ny) = (2 * nb + config.levels * n, 2 * nb + config.columns * n);
        let origin = Vec2::splat(-(nb as f32) * r);
        let kinds: Vec<TerrainKind> = (0..config.columns)
            .map(|c| config.proportions.kind_for_column(c, config.columns))
            .collect();
        let tiles: Vec<HeightGrid> = (0..config.levels * config.columns)
            .into_par_iter()
            .map(|t| {
                let (level, column) = (t / config.columns, t % config.columns);
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                rng.set_stream(t as u64);
                let mut tile = HeightGrid::flat(Vec2::ZERO, r, n, n);
                kinds[column].generate(&mut tile, difficulty(level, config.levels), &mut rng);
                tile
            })
            .collect();
        let mut grid = HeightGrid::flat(origin, r, nx, ny);
        for (t, tile) in tiles.iter().enumerate() {
            let (level, column) = (t / config.columns, t % config.columns);
            grid.blit(tile, nb + level * n, nb + column * n);
        }
        Ok(TerrainMap {
            config: *config,
            grid,
            kinds,
        })
    }

    /// The configuration it was generated from.
    pub fn config(&self) -> &TerrainConfig {
        &self.config
    }

    /// The height grid (hand it to the physics and the scanner).
    pub fn grid(&self) -> &HeightGrid {
        &self.grid
    }

    /// Mutable access to the grid (e.g. to carve evaluation scenarios).
    pub fn grid_mut(&mut self) -> &mut HeightGrid {
        &mut self.grid
    }

    /// The kind of each column.
    pub fn column_kinds(&self) -> &[TerrainKind] {
        &self.kinds
    }

    /// Number of levels (rows).
    pub fn levels(&self) -> usize {
        self.config.levels
    }

    /// Number of columns.
    pub fn columns(&self) -> usize {
        self.config.columns
    }

    /// World xy of the centre of tile `(level, column)`, the spawn point: always on the tile's flat,
    /// traversable platform (at height 0, or at the summit/bottom of slopes and stairs; read it with
    /// [`HeightGrid::height`]).
    ///
    /// # Panics
    /// If `level >= levels` or `column >= columns`.
    #[track_caller]
    pub fn tile_centre(&self, level: usize, column: usize) -> Vec2 {
        assert!(
            level < self.config.levels && column < self.config.columns,
            "TerrainMap::tile_centre: tile ({level}, {column}) outside {} levels × {} columns",
            self.config.levels,
            self.config.columns
        );
        let t = self.config.tile_size;
        Vec2::new((level as f32 + 0.5) * t, (column as f32 + 0.5) * t)
    }

    /// The tile `(level, column)` containing world `(x, y)`, or `None` on the border.
    pub fn tile_at(&self, x: f32, y: f32) -> Option<(usize, usize)> {
        let t = self.config.tile_size;
        let (fl, fc) = ((x / t).floor(), (y / t).floor());
        let ok = fl >= 0.0
            && fc >= 0.0
            && fl < self.config.levels as f32
            && fc < self.config.columns as f32;
        ok.then_some((fl as usize, fc as usize))
    }
}

/// FNV-1a hash over the bits of every height and flag: a cheap fingerprint for value-stability tests.
pub fn fingerprint(grid: &HeightGrid) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |b: u8| {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    };
    for &(n, r) in &[
        (grid.nx(), grid.resolution()),
        (grid.ny(), grid.resolution()),
    ] {
        (n as u64).to_le_bytes().into_iter().for_each(&mut eat);
        r.to_bits().to_le_bytes().into_iter().for_each(&mut eat);
    }
    for &z in grid.heights() {
        z.to_bits().to_le_bytes().into_iter().for_each(&mut eat);
    }
    for &t in grid.traversable() {
        eat(t as u8);
    }
    h
}
