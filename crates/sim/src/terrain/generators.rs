//! Tile generators: each paints one square tile as a function of a difficulty `d ∈ [0, 1]` and a seeded
//! RNG.
//!
//! Numbers follow legged_gym's `terrain_utils` (the terrain of the paper's reference \[12\]) unless marked
//! (ours); the non-traversable kinds ([`pits`], [`walls`]) are the paper's addition (§2.1, Fig. 5d).
//! Every tile keeps a flat, traversable platform around its centre where robots spawn, and its outer
//! edge at height 0 (pyramids, stairs) so neighbouring tiles meet without a step. Voids (pits, gaps and
//! the space between stepping stones) are [`VOID_DEPTH`] or deeper and, like walls and boxes, flagged
//! non-traversable.

use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

use super::HeightGrid;

/// Depth of the voids between stepping stones and of gaps (ours: legged_gym uses 10 m; 1 m is already
/// deeper than an ANYmal leg is long, and keeps the height range of the map readable).
pub const VOID_DEPTH: f32 = 1.0;
/// Maximum slope angle, reached at `d = 1` (rad).
pub const MAX_SLOPE: f32 = 0.4;
/// Half-range of the uniform roughness of [`rough_slope`] (m).
pub const ROUGH_AMPLITUDE: f32 = 0.05;
/// Lattice spacing of the roughness noise, upsampled bilinearly (legged_gym `downsampled_scale`, m).
pub const ROUGH_LATTICE: f32 = 0.2;
/// Height quantum of the roughness (legged_gym `step`, m).
pub const ROUGH_STEP: f32 = 0.005;
/// Tread width of the stairs (m).
pub const STAIR_WIDTH: f32 = 0.31;
/// Side of the flat spawn platform of slopes, stairs, obstacles, gaps, pits and walls (m).
pub const PLATFORM: f32 = 3.0;
/// Side of the spawn platform of stepping stones (m).
pub const STONES_PLATFORM: f32 = 4.0;

/// The kinds of tile, in the order of [`TerrainKind::ALL`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TerrainKind {
    /// Flat ground.
    Flat,
    /// Smooth pyramid slope, centre low: the robot walks up (angle `0.4·d` rad).
    SlopeUp,
    /// Smooth pyramid slope, centre high: the robot walks down.
    SlopeDown,
    /// A pyramid slope (random direction) plus uniform ±0.05 m roughness.
    RoughSlope,
    /// Pyramid stairs, centre low (step `0.05 + 0.18·d` m, tread 0.31 m).
    StairsUp,
    /// Pyramid stairs, centre high.
    StairsDown,
    /// 20 random rectangles of 1–2 m, heights ±(0.05 + 0.2·d) m or half that.
    Discrete,
    /// Stones of side `1.5·(1.05 − d)` m over a void, 0.05–0.1 m apart.
    SteppingStones,
    /// A square ring gap `d` m wide around the platform.
    Gaps,
    /// Non-traversable pits at least 1 m deep; size and count grow with `d`.
    Pits,
    /// Non-traversable walls and boxes at least 0.5 m high; size and count grow with `d`.
    Walls,
}

impl TerrainKind {
    /// Every kind, in declaration order.
    pub const ALL: [TerrainKind; 11] = [
        TerrainKind::Flat,
        TerrainKind::SlopeUp,
        TerrainKind::SlopeDown,
        TerrainKind::RoughSlope,
        TerrainKind::StairsUp,
        TerrainKind::StairsDown,
        TerrainKind::Discrete,
        TerrainKind::SteppingStones,
        TerrainKind::Gaps,
        TerrainKind::Pits,
        TerrainKind::Walls,
    ];

    /// The snake_case name (as in configs).
    pub fn name(self) -> &'static str {
        match self {
            TerrainKind::Flat => "flat",
            TerrainKind::SlopeUp => "slope_up",
            TerrainKind::SlopeDown => "slope_down",
            TerrainKind::RoughSlope => "rough_slope",
            TerrainKind::StairsUp => "stairs_up",
            TerrainKind::StairsDown => "stairs_down",
            TerrainKind::Discrete => "discrete",
            TerrainKind::SteppingStones => "stepping_stones",
            TerrainKind::Gaps => "gaps",
            TerrainKind::Pits => "pits",
            TerrainKind::Walls => "walls",
        }
    }

    /// Whether this kind contains non-traversable cells by design (at any difficulty `> 0`).
    pub fn has_obstacles(self) -> bool {
        matches!(
            self,
            TerrainKind::SteppingStones
                | TerrainKind::Gaps
                | TerrainKind::Pits
                | TerrainKind::Walls
        )
    }

    /// Whether a robot is meant to cross this kind: `false` for [`TerrainKind::Pits`] and
    /// [`TerrainKind::Walls`], where it should stop instead. The curriculum judges these tiles by
    /// survival rather than by distance walked ([`crate::terrain::next_level_by_survival`]).
    pub fn is_traversable(self) -> bool {
        !matches!(self, TerrainKind::Pits | TerrainKind::Walls)
    }

    /// Paint `tile` (reset to flat first) with this kind at difficulty `d`.
    ///
    /// # Panics
    /// If `d` is not in `[0, 1]`.
    #[track_caller]
    pub fn generate<R: Rng + ?Sized>(self, tile: &mut HeightGrid, d: f32, rng: &mut R) {
        assert!(
            (0.0..=1.0).contains(&d),
            "TerrainKind::generate: difficulty must be in [0, 1], got {d}"
        );
        tile.heights_mut().fill(0.0);
        tile.traversable_mut().fill(true);
        match self {
            TerrainKind::Flat => {}
            TerrainKind::SlopeUp => slope(tile, d, true),
            TerrainKind::SlopeDown => slope(tile, d, false),
            TerrainKind::RoughSlope => rough_slope(tile, d, rng),
            TerrainKind::StairsUp => stairs(tile, d, true),
            TerrainKind::StairsDown => stairs(tile, d, false),
            TerrainKind::Discrete => discrete_obstacles(tile, d, rng),
            TerrainKind::SteppingStones => stepping_stones(tile, d, rng),
            TerrainKind::Gaps => gaps(tile, d),
            TerrainKind::Pits => pits(tile, d, rng),
            TerrainKind::Walls => walls(tile, d, rng),
        }
    }
}

/// Tile side in metres (`nx · resolution`; tiles abut, so the next tile starts there).
fn side(tile: &HeightGrid) -> f32 {
    tile.nx() as f32 * tile.resolution()
}

/// Chebyshev distance of sample `(ix, iy)` from the tile centre.
fn cheb(tile: &HeightGrid, ix: usize, iy: usize) -> f32 {
    let c = 0.5 * side(tile);
    let r = tile.resolution();
    (ix as f32 * r - c).abs().max((iy as f32 * r - c).abs())
}

/// Apply `f(height, traversable)` to every sample whose local position lies in `[x0, x1) × [y0, y1)`.
fn paint(
    tile: &mut HeightGrid,
    x0: f32,
    y0: f32,
    x1: f32,
    y1: f32,
    mut f: impl FnMut(&mut f32, &mut bool),
) {
    let r = tile.resolution();
    let (nx, ny) = (tile.nx(), tile.ny());
    let range = |a: f32, b: f32, n: usize| {
        let lo = ((a / r).ceil().max(0.0) as usize).min(n);
        let hi = ((b / r).ceil().max(0.0) as usize).min(n);
        lo..hi
    };
    let (xs, ys) = (range(x0, x1, nx), range(y0, y1, ny));
    let (heights, flags) = tile.parts_mut();
    for iy in ys {
        for ix in xs.clone() {
            let i = iy * nx + ix;
            f(&mut heights[i], &mut flags[i]);
        }
    }
}

/// Reset the centred square platform of side `size` to flat, traversable ground at `height`.
fn platform(tile: &mut HeightGrid, size: f32, height: f32) {
    let c = 0.5 * side(tile);
    let h = 0.5 * size;
    paint(tile, c - h, c - h, c + h, c + h, |z, t| {
        *z = height;
        *t = true;
    });
}

/// Flat ground: nothing to do (kept for symmetry with the other generators).
pub fn flat(tile: &mut HeightGrid) {
    tile.heights_mut().fill(0.0);
    tile.traversable_mut().fill(true);
}

/// Pyramid slope of angle `0.4·d` rad around a [`PLATFORM`]-sized platform, edge at height 0.
/// `up = true`: the centre is low and the robot walks up; otherwise the centre is the summit.
pub fn slope(tile: &mut HeightGrid, d: f32, up: bool) {
    let grad = (MAX_SLOPE * d).tan();
    let half = 0.5 * side(tile);
    let top = grad * (half - 0.5 * PLATFORM).max(0.0);
    let sign = if up { -1.0 } else { 1.0 };
    for iy in 0..tile.ny() {
        for ix in 0..tile.nx() {
            let e = (cheb(tile, ix, iy) - 0.5 * PLATFORM).max(0.0);
            let h = sign * (top - grad * e);
            let i = tile.index(ix, iy);
            tile.heights_mut()[i] = h;
        }
    }
}

/// A pyramid slope (random up or down) plus uniform noise in `[-0.05, 0.05]` m drawn on a 0.2 m lattice,
/// quantized to 5 mm and interpolated bilinearly (legged_gym `random_uniform_terrain`).
pub fn rough_slope<R: Rng + ?Sized>(tile: &mut HeightGrid, d: f32, rng: &mut R) {
    let up = rng.random_bool(0.5);
    slope(tile, d, up);
    let r = tile.resolution();
    let lattice_n = (side(tile) / ROUGH_LATTICE).ceil() as usize + 2;
    let steps = (ROUGH_AMPLITUDE / ROUGH_STEP).round() as i32;
    let lattice: Vec<f32> = (0..lattice_n * lattice_n)
        .map(|_| rng.random_range(-steps..=steps) as f32 * ROUGH_STEP)
        .collect();
    for iy in 0..tile.ny() {
        for ix in 0..tile.nx() {
            let (fx, fy) = (ix as f32 * r / ROUGH_LATTICE, iy as f32 * r / ROUGH_LATTICE);
            let (jx, jy) = (fx as usize, fy as usize);
            let (u, v) = (fx - jx as f32, fy - jy as f32);
            let at = |a: usize, b: usize| lattice[b * lattice_n + a];
            let a = at(jx, jy) + u * (at(jx + 1, jy) - at(jx, jy));
            let b = at(jx, jy + 1) + u * (at(jx + 1, jy + 1) - at(jx, jy + 1));
            let i = tile.index(ix, iy);
            tile.heights_mut()[i] += a + v * (b - a);
        }
    }
}

/// Pyramid stairs: treads of [`STAIR_WIDTH`], steps of `0.05 + 0.18·d` m, from height 0 at the tile
/// edge towards a [`PLATFORM`]-sized centre. `up = true`: each step inwards goes down, so the robot at the
/// centre walks up.
pub fn stairs(tile: &mut HeightGrid, d: f32, up: bool) {
    let step = 0.05 + 0.18 * d;
    let half = 0.5 * side(tile);
    let max_level = ((half - 0.5 * PLATFORM) / STAIR_WIDTH).floor().max(0.0);
    let sign = if up { -1.0 } else { 1.0 };
    for iy in 0..tile.ny() {
        for ix in 0..tile.nx() {
            let e = half - cheb(tile, ix, iy);
            let level = (e / STAIR_WIDTH).floor().clamp(0.0, max_level);
            let i = tile.index(ix, iy);
            tile.heights_mut()[i] = sign * step * level;
        }
    }
}

/// 20 rectangles with sides uniform in 1–2 m at random positions, each of height `±h` or `±h/2`
/// with `h = 0.05 + 0.2·d` (legged_gym `discrete_obstacles_terrain`), then the platform cleared.
pub fn discrete_obstacles<R: Rng + ?Sized>(tile: &mut HeightGrid, d: f32, rng: &mut R) {
    let h = 0.05 + 0.2 * d;
    let s = side(tile);
    let choices = [-h, -0.5 * h, 0.5 * h, h];
    for _ in 0..20 {
        let (w, l) = (rng.random_range(1.0..2.0f32), rng.random_range(1.0..2.0f32));
        let (x, y) = (
            rng.random_range(0.0..(s - w).max(0.0)),
            rng.random_range(0.0..(s - l).max(0.0)),
        );
        let z = choices[rng.random_range(0..4usize)];
        paint(tile, x, y, x + w, y + l, |height, _| *height = z);
    }
    platform(tile, PLATFORM, 0.0);
}

/// Square stones of side `1.5·(1.05 − d)` m, `0.05` m apart at `d = 0` and `0.1` m otherwise, in columns
/// with a random phase, over a void [`VOID_DEPTH`] deep (legged_gym `stepping_stones_terrain`), with a
/// [`STONES_PLATFORM`]-sized platform.
pub fn stepping_stones<R: Rng + ?Sized>(tile: &mut HeightGrid, d: f32, rng: &mut R) {
    let stone = 1.5 * (1.05 - d);
    let gap = if d == 0.0 { 0.05 } else { 0.1 };
    let s = side(tile);
    tile.heights_mut().fill(-VOID_DEPTH);
    tile.traversable_mut().fill(false);
    let mut y = 0.0;
    while y < s {
        let mut x = -rng.random_range(0.0..stone);
        while x < s {
            paint(tile, x, y, x + stone, y + stone, |z, t| {
                *z = 0.0;
                *t = true;
            });
            x += stone + gap;
        }
        y += stone + gap;
    }
    platform(tile, STONES_PLATFORM, 0.0);
}

/// A square ring gap of width `1.0·d` m and depth [`VOID_DEPTH`] around a [`PLATFORM`]-sized platform
/// (legged_gym `gap_terrain`).
pub fn gaps(tile: &mut HeightGrid, d: f32) {
    let width = 1.0 * d;
    let c = 0.5 * side(tile);
    let outer = 0.5 * PLATFORM + width;
    paint(tile, c - outer, c - outer, c + outer, c + outer, |z, t| {
        *z = -VOID_DEPTH;
        *t = false;
    });
    platform(tile, PLATFORM, 0.0);
}

/// Non-traversable pits (ours, after the paper's §2.1): `2 + round(10·d)` rectangles with sides uniform in
/// `[0.4, 0.8]·(1 + 1.5·d)` m and depth uniform in `[1, 1 + d]` m, then the platform cleared.
pub fn pits<R: Rng + ?Sized>(tile: &mut HeightGrid, d: f32, rng: &mut R) {
    let s = side(tile);
    let n = 2 + (10.0 * d).round() as usize;
    let scale = 1.0 + 1.5 * d;
    for _ in 0..n {
        let (w, l) = (
            rng.random_range(0.4..0.8f32) * scale,
            rng.random_range(0.4..0.8f32) * scale,
        );
        let (x, y) = (rng.random_range(0.0..s - w), rng.random_range(0.0..s - l));
        let depth = 1.0 + d * rng.random_range(0.0..1.0f32);
        paint(tile, x, y, x + w, y + l, |z, t| {
            *z = (*z).min(-depth);
            *t = false;
        });
    }
    platform(tile, PLATFORM, 0.0);
}

/// Non-traversable walls and boxes (ours, after the paper's §2.1): `2 + round(8·d)` obstacles of height
/// uniform in `[0.5, 0.5 + 0.5·d]` m; half are boxes with sides in `[0.3, 0.6]·(1 + d)` m, half walls
/// 0.15–0.25 m thick and `[1, 2]·(1 + d)` m long along x or y. Then the platform is cleared.
pub fn walls<R: Rng + ?Sized>(tile: &mut HeightGrid, d: f32, rng: &mut R) {
    let s = side(tile);
    let n = 2 + (8.0 * d).round() as usize;
    let scale = 1.0 + d;
    for k in 0..n {
        let (w, l) = if k % 2 == 0 {
            (
                rng.random_range(0.3..0.6f32) * scale,
                rng.random_range(0.3..0.6f32) * scale,
            )
        } else {
            let thick = rng.random_range(0.15..0.25f32);
            let long = rng.random_range(1.0..2.0f32) * scale;
            if rng.random_bool(0.5) {
                (long, thick)
            } else {
                (thick, long)
            }
        };
        let (x, y) = (rng.random_range(0.0..s - w), rng.random_range(0.0..s - l));
        let height = 0.5 + d * rng.random_range(0.0..0.5f32);
        paint(tile, x, y, x + w, y + l, |z, t| {
            *z = (*z).max(height);
            *t = false;
        });
    }
    platform(tile, PLATFORM, 0.0);
}
