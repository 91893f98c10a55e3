//! [`HeightGrid`]: a regular grid of height samples with a traversability flag per sample.

use glam::Vec2;

/// A height map: `nx × ny` samples spaced `resolution` metres apart, starting at `origin`.
///
/// # Layout
/// Sample `(ix, iy)` lies at world `(origin.x + ix·resolution, origin.y + iy·resolution)` and is stored at
/// `heights[iy * nx + ix]` (row-major with **x fastest**: one row is one line of constant y). The
/// traversability flags use the same index; the flag of a sample stands for the `resolution`-sized
/// square centred on it ([`HeightGrid::is_traversable`] looks up the nearest sample).
///
/// This layout is, unchanged, the column-major `Array2` that parry's `HeightField` expects with
/// `nrows = nx` (parry's local z = world x) and `ncols = ny` (parry's local x = world y); see
/// [`HeightGrid::parry_layout`] for the scale and pose that place it in a z-up world.
///
/// # Lookups
/// - [`HeightGrid::height`] interpolates on the two triangles parry uses per cell, so observations agree
///   with the physics surface to float precision. In cell coordinates `(u, v) ∈ [0, 1]²` (u along x) the
///   split is the anti-diagonal from `(1, 0)` to `(0, 1)`: triangles `(p00, p10, p01)` and
///   `(p10, p11, p01)` where `p10` is the `+x` neighbour.
/// - [`HeightGrid::height_bilinear`] is the smooth bilinear alternative.
///
/// Points outside the grid are clamped to the nearest edge sample (the map's border is flat). A NaN
/// coordinate gives a NaN height; it never panics.
#[derive(Debug, Clone, PartialEq)]
pub struct HeightGrid {
    origin: Vec2,
    resolution: f32,
    inv_resolution: f32,
    nx: usize,
    ny: usize,
    heights: Vec<f32>,
    traversable: Vec<bool>,
}

/// Where and how to build a parry/rapier `HeightField` from a [`HeightGrid`], as plain numbers.
///
/// ```text
/// let l = grid.parry_layout();
/// let heights = Array2::new(l.nrows, l.ncols, grid.heights().to_vec());   // no reordering
/// let shape = HeightField::new(heights, Vec3::from(l.scale));
/// let pose = Pose3::from_parts(Vec3::from(l.translation), Quat::from_xyzw(l.rotation_xyzw...));
/// ```
/// The rotation is 120° about `(1, 1, 1)`: parry's local x → world y, local y (up) → world z,
/// local z → world x.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParryLayout {
    /// Rows of parry's `Array2` (= `nx`, along world x).
    pub nrows: usize,
    /// Columns of parry's `Array2` (= `ny`, along world y).
    pub ncols: usize,
    /// parry's scale: (extent along world y, 1, extent along world x).
    pub scale: [f32; 3],
    /// World position of the heightfield's local origin (the grid's centre at height 0).
    pub translation: [f32; 3],
    /// The collider rotation as a quaternion `[x, y, z, w]`.
    pub rotation_xyzw: [f32; 4],
}

/// `v` truncated, as a float and as an integer, for `0 <= v < 2²²` (not NaN): `(v as i32) as f32` and
/// `v as i32`, with plain float and integer operations that vectorize (Rust's saturating `as` does not).
#[inline(always)]
fn trunc_small(v: f32) -> (f32, u32) {
    // Adding 2²³ rounds to an integer in the low mantissa bits; step down where that rounded up.
    const MAGIC: f32 = 8_388_608.0;
    let r = v + MAGIC;
    let down = (r - MAGIC > v) as u32;
    let i = (r.to_bits() - MAGIC.to_bits()) - down;
    (r - MAGIC - down as f32, i)
}

/// Pass 3 of the batched lookups (vectorized): interpolate on parry's triangles, as
/// [`HeightGrid::height`] does.
#[inline(always)]
fn triangles<const B: usize>(
    h00: &[f32; B],
    h10: &[f32; B],
    h01: &[f32; B],
    h11: &[f32; B],
    us: &[f32; B],
    vs: &[f32; B],
    out: &mut [f32; B],
) {
    for k in 0..B {
        let (h00, h10, h01, h11) = (h00[k], h10[k], h01[k], h11[k]);
        let (u, v) = (us[k], vs[k]);
        let lower = h00 + u * (h10 - h00) + v * (h01 - h00);
        let upper = h11 + (1.0 - u) * (h01 - h11) + (1.0 - v) * (h10 - h11);
        out[k] = if u + v <= 1.0 { lower } else { upper };
    }
}

impl HeightGrid {
    /// A flat, traversable grid of `nx × ny` samples at height 0.
    ///
    /// # Panics
    /// If `nx < 2` or `ny < 2` (a grid needs at least one cell), or `resolution` is not finite and
    /// positive. Configs are validated before they get here (`TerrainConfig::validate`, see [`crate::config::Validate`]).
    #[track_caller]
    pub fn flat(origin: Vec2, resolution: f32, nx: usize, ny: usize) -> Self {
        assert!(
            nx >= 2 && ny >= 2,
            "HeightGrid::flat: need at least 2 × 2 samples, got nx = {nx}, ny = {ny}"
        );
        assert!(
            resolution.is_finite() && resolution > 0.0,
            "HeightGrid::flat: resolution must be finite and > 0, got {resolution}"
        );
        HeightGrid {
            origin,
            resolution,
            inv_resolution: 1.0 / resolution,
            nx,
            ny,
            heights: vec![0.0; nx * ny],
            traversable: vec![true; nx * ny],
        }
    }

    /// Build a grid from existing samples (layout as in the type docs).
    ///
    /// # Panics
    /// If `heights.len()` or `traversable.len()` is not `nx * ny`, or as [`HeightGrid::flat`].
    #[track_caller]
    pub fn from_parts(
        origin: Vec2,
        resolution: f32,
        nx: usize,
        ny: usize,
        heights: Vec<f32>,
        traversable: Vec<bool>,
    ) -> Self {
        assert!(
            heights.len() == nx * ny && traversable.len() == nx * ny,
            "HeightGrid::from_parts: nx × ny = {nx} × {ny} = {} samples, got {} heights and {} flags",
            nx * ny,
            heights.len(),
            traversable.len()
        );
        let mut g = HeightGrid::flat(origin, resolution, nx, ny);
        g.heights = heights;
        g.traversable = traversable;
        g
    }

    /// World position of sample `(0, 0)`.
    pub fn origin(&self) -> Vec2 {
        self.origin
    }

    /// Move the grid so that sample `(0, 0)` lies at `origin`.
    pub fn set_origin(&mut self, origin: Vec2) {
        self.origin = origin;
    }

    /// Distance between neighbouring samples, in metres.
    pub fn resolution(&self) -> f32 {
        self.resolution
    }

    /// Number of samples along x.
    pub fn nx(&self) -> usize {
        self.nx
    }

    /// Number of samples along y.
    pub fn ny(&self) -> usize {
        self.ny
    }

    /// World position of the last sample `(nx - 1, ny - 1)`.
    pub fn max_corner(&self) -> Vec2 {
        self.origin + self.resolution * Vec2::new((self.nx - 1) as f32, (self.ny - 1) as f32)
    }

    /// All heights, `[ny][nx]` row-major (index `iy * nx + ix`).
    pub fn heights(&self) -> &[f32] {
        &self.heights
    }

    /// All heights, mutable (same layout).
    pub fn heights_mut(&mut self) -> &mut [f32] {
        &mut self.heights
    }

    /// All traversability flags (same layout as the heights).
    pub fn traversable(&self) -> &[bool] {
        &self.traversable
    }

    /// All traversability flags, mutable.
    pub fn traversable_mut(&mut self) -> &mut [bool] {
        &mut self.traversable
    }

    /// Heights and flags at once, mutable (for painting both in one pass).
    pub fn parts_mut(&mut self) -> (&mut [f32], &mut [bool]) {
        (&mut self.heights, &mut self.traversable)
    }

    /// Linear index of sample `(ix, iy)`.
    ///
    /// # Panics
    /// If `ix >= nx` or `iy >= ny`.
    #[track_caller]
    #[inline]
    pub fn index(&self, ix: usize, iy: usize) -> usize {
        assert!(
            ix < self.nx && iy < self.ny,
            "HeightGrid::index: ({ix}, {iy}) outside a {} × {} grid",
            self.nx,
            self.ny
        );
        iy * self.nx + ix
    }

    /// Height of sample `(ix, iy)`.
    ///
    /// # Panics
    /// As [`HeightGrid::index`].
    #[track_caller]
    pub fn sample(&self, ix: usize, iy: usize) -> f32 {
        self.heights[self.index(ix, iy)]
    }

    /// Set the height and flag of sample `(ix, iy)`.
    ///
    /// # Panics
    /// As [`HeightGrid::index`].
    #[track_caller]
    pub fn set(&mut self, ix: usize, iy: usize, height: f32, traversable: bool) {
        let i = self.index(ix, iy);
        self.heights[i] = height;
        self.traversable[i] = traversable;
    }

    /// Cell index and in-cell coordinates of world `(x, y)`, clamped to the grid.
    #[inline(always)]
    fn locate(&self, x: f32, y: f32) -> (usize, f32, f32) {
        let inv = self.inv_resolution;
        // Clamp to the last cell (not the last sample) so `ix + 1` is always valid; `u, v` then reach 1
        // on the far edge. `clamp` keeps NaN, and `NaN as usize` is 0, so a NaN input yields a NaN height.
        let fx = ((x - self.origin.x) * inv).clamp(0.0, (self.nx - 1) as f32);
        let fy = ((y - self.origin.y) * inv).clamp(0.0, (self.ny - 1) as f32);
        let ix = (fx as usize).min(self.nx - 2);
        let iy = (fy as usize).min(self.ny - 2);
        (iy * self.nx + ix, fx - ix as f32, fy - iy as f32)
    }

    /// Height at world `(x, y)` on parry's triangulation (see the type docs).
    #[inline]
    pub fn height(&self, x: f32, y: f32) -> f32 {
        let (i, u, v) = self.locate(x, y);
        // Two 2-sample slices: two bounds checks instead of four.
        let r0 = &self.heights[i..i + 2];
        let r1 = &self.heights[i + self.nx..i + self.nx + 2];
        let (h00, h10, h01, h11) = (r0[0], r0[1], r1[0], r1[1]);
        // Both triangles, then a branch-free select (the split is unpredictable for scan points).
        let lower = h00 + u * (h10 - h00) + v * (h01 - h00);
        let upper = h11 + (1.0 - u) * (h01 - h11) + (1.0 - v) * (h10 - h11);
        if u + v <= 1.0 { lower } else { upper }
    }

    /// [`HeightGrid::height`] at many points: `out[k] = height(xs[k], ys[k])`, bit-identical to the
    /// one-point lookup. Processes blocks of 16 points in passes the compiler vectorizes (cell and
    /// in-cell coordinates, then the four-sample gather, then the triangle select), compiled for the
    /// CPU's best instruction set (runtime dispatch); the scanner uses the same kernel.
    ///
    /// # Panics
    /// If `xs`, `ys` and `out` differ in length.
    #[track_caller]
    pub fn heights_at(&self, xs: &[f32], ys: &[f32], out: &mut [f32]) {
        crate::simd::dispatch(
            #[inline(always)]
            || {
                crate::simd::with_pairs!(crate::simd::pairs(), P => self
                    .heights_block::<P>(xs, ys, out))
            },
        )
    }

    /// The kernel of [`HeightGrid::heights_at`], to be inlined into a SIMD-dispatched caller. `PAIRS`:
    /// read each cell row's two samples as one 8-byte word (see [`HeightGrid::heights_lanes`]).
    #[track_caller]
    #[inline(always)]
    pub(crate) fn heights_block<const PAIRS: bool>(&self, xs: &[f32], ys: &[f32], out: &mut [f32]) {
        assert!(
            xs.len() == ys.len() && xs.len() == out.len(),
            "HeightGrid::heights_at: {} xs, {} ys and {} outputs",
            xs.len(),
            ys.len(),
            out.len()
        );
        const B: usize = 16;
        let n = xs.len();
        let full = n / B * B;
        for ((bx, by), bo) in xs[..full]
            .chunks_exact(B)
            .zip(ys[..full].chunks_exact(B))
            .zip(out[..full].chunks_exact_mut(B))
        {
            let h = self.heights_lanes::<B, PAIRS>(bx.try_into().unwrap(), by.try_into().unwrap());
            bo.copy_from_slice(&h);
        }
        let m = n - full;
        if m > 0 {
            // The tail, padded with its last point, through the same fixed-size passes.
            let (mut bx, mut by) = ([xs[n - 1]; B], [ys[n - 1]; B]);
            bx[..m].copy_from_slice(&xs[full..]);
            by[..m].copy_from_slice(&ys[full..]);
            let h = self.heights_lanes::<B, PAIRS>(&bx, &by);
            out[full..].copy_from_slice(&h[..m]);
        }
    }

    /// [`HeightGrid::height`] at `B` points held in arrays (the noise kernel's jittered re-read), with
    /// the same operations as the batched lookup, so bit-identical to it. Every lane is read, so padding
    /// lanes must hold real coordinates (e.g. copies of the last point).
    ///
    /// `PAIRS` reads each cell row's two samples as one 8-byte word, which halves the elements AVX-512
    /// gathers (use it there; on AVX2, which the compiler does not gather with, splitting the words
    /// costs more than it saves). The values are the same either way.
    #[inline(always)]
    pub(crate) fn heights_lanes<const B: usize, const PAIRS: bool>(
        &self,
        bx: &[f32; B],
        by: &[f32; B],
    ) -> [f32; B] {
        let (mut idx, mut us, mut vs) = ([0u32; B], [0.0f32; B], [0.0f32; B]);
        self.cells(bx, by, &mut idx, &mut us, &mut vs);
        // The four samples of each point's cell, read through the clamped index below.
        let (mut h00, mut h10, mut h01, mut h11) = ([0.0f32; B], [0.0; B], [0.0; B], [0.0; B]);
        let (rows0, rows1) = self.row_pairs();
        // Every index is below `rows0.len() - 1` by construction; clamping to that (and to 2³¹, which
        // grids never reach) costs one vector min and lets the compiler see every read in bounds and
        // gather the lanes with 32-bit indices.
        let lim = (rows0.len() - 2).min(i32::MAX as usize) as u32;
        if PAIRS {
            let (b0, b1) = (
                pulp::bytemuck::cast_slice::<f32, u8>(rows0),
                pulp::bytemuck::cast_slice::<f32, u8>(rows1),
            );
            let pair = |bytes: &[u8], i: usize| {
                let w = u64::from_ne_bytes(bytes[4 * i..4 * i + 8].try_into().expect("8 bytes"));
                let (first, second) = if cfg!(target_endian = "little") {
                    (w as u32, (w >> 32) as u32)
                } else {
                    ((w >> 32) as u32, w as u32)
                };
                (f32::from_bits(first), f32::from_bits(second))
            };
            for k in 0..B {
                let i = idx[k].min(lim) as usize;
                (h00[k], h10[k]) = pair(b0, i);
                (h01[k], h11[k]) = pair(b1, i);
            }
        } else {
            for k in 0..B {
                let i = idx[k].min(lim) as usize;
                (h00[k], h10[k]) = (rows0[i], rows0[i + 1]);
                (h01[k], h11[k]) = (rows1[i], rows1[i + 1]);
            }
        }
        let mut out = [0.0f32; B];
        triangles(&h00, &h10, &h01, &h11, &us, &vs, &mut out);
        out
    }

    /// The heights without the last row and without the first row (the lower and the upper samples of
    /// every cell at the same index), equally long and at least 2 long.
    #[inline(always)]
    fn row_pairs(&self) -> (&[f32], &[f32]) {
        let h = &self.heights[..];
        let n = h.len() - self.nx;
        // Holds for every grid (`ny >= 2` and `nx >= 2`); stated so the compiler knows it.
        assert!(n >= 2 && n <= h.len());
        (&h[..n], &h[h.len() - n..])
    }

    /// Pass 1 of the batched lookups (vectorized): cell index and in-cell coordinates. As in `locate`,
    /// a NaN coordinate keeps NaN in `u`/`v` (so the height is NaN) while the cell index stays valid.
    #[inline(always)]
    fn cells<const B: usize>(
        &self,
        bx: &[f32; B],
        by: &[f32; B],
        idx: &mut [u32; B],
        us: &mut [f32; B],
        vs: &mut [f32; B],
    ) {
        let (ox, oy, inv) = (self.origin.x, self.origin.y, self.inv_resolution);
        let (max_x, max_y) = ((self.nx - 1) as f32, (self.ny - 1) as f32);
        let (lim_x, lim_y) = ((self.nx - 2) as f32, (self.ny - 2) as f32);
        let nx = self.nx;
        for k in 0..B {
            let fx = ((bx[k] - ox) * inv).clamp(0.0, max_x);
            let fy = ((by[k] - oy) * inv).clamp(0.0, max_y);
            let (cx, ix) = trunc_small(fx.min(lim_x));
            let (cy, iy) = trunc_small(fy.min(lim_y));
            idx[k] = iy.wrapping_mul(nx as u32).wrapping_add(ix);
            us[k] = fx - cx;
            vs[k] = fy - cy;
        }
    }

    /// Bilinear height at world `(x, y)`.
    #[inline]
    pub fn height_bilinear(&self, x: f32, y: f32) -> f32 {
        let (i, u, v) = self.locate(x, y);
        let r0 = &self.heights[i..i + 2];
        let r1 = &self.heights[i + self.nx..i + self.nx + 2];
        let a = r0[0] + u * (r0[1] - r0[0]);
        let b = r1[0] + u * (r1[1] - r1[0]);
        a + v * (b - a)
    }

    /// Index of the sample nearest to world `(x, y)`, clamped to the grid (NaN maps to sample 0).
    #[inline]
    pub fn nearest_index(&self, x: f32, y: f32) -> usize {
        let inv = self.inv_resolution;
        let ix = (((x - self.origin.x) * inv).round().max(0.0) as usize).min(self.nx - 1);
        let iy = (((y - self.origin.y) * inv).round().max(0.0) as usize).min(self.ny - 1);
        iy * self.nx + ix
    }

    /// Whether the terrain at world `(x, y)` is walkable (nearest sample's flag). `false` marks pits,
    /// walls, boxes and the voids between stepping stones, so a task can tell "fell into a pit" from
    /// "walked".
    #[inline]
    pub fn is_traversable(&self, x: f32, y: f32) -> bool {
        self.traversable[self.nearest_index(x, y)]
    }

    /// Minimum and maximum height.
    pub fn height_range(&self) -> (f32, f32) {
        self.heights
            .iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &h| {
                (lo.min(h), hi.max(h))
            })
    }

    /// Copy `tile` into this grid with its sample `(0, 0)` at sample `(ix0, iy0)` of this grid.
    ///
    /// # Panics
    /// If the tile does not fit.
    #[track_caller]
    pub fn blit(&mut self, tile: &HeightGrid, ix0: usize, iy0: usize) {
        assert!(
            ix0 + tile.nx <= self.nx && iy0 + tile.ny <= self.ny,
            "HeightGrid::blit: a {} × {} tile at ({ix0}, {iy0}) does not fit a {} × {} grid",
            tile.nx,
            tile.ny,
            self.nx,
            self.ny
        );
        for ty in 0..tile.ny {
            let dst = (iy0 + ty) * self.nx + ix0;
            let src = ty * tile.nx;
            self.heights[dst..dst + tile.nx].copy_from_slice(&tile.heights[src..src + tile.nx]);
            self.traversable[dst..dst + tile.nx]
                .copy_from_slice(&tile.traversable[src..src + tile.nx]);
        }
    }

    /// The numbers that build a parry `HeightField` (and rapier collider) identical to this grid.
    pub fn parry_layout(&self) -> ParryLayout {
        let ext_x = (self.nx - 1) as f32 * self.resolution;
        let ext_y = (self.ny - 1) as f32 * self.resolution;
        ParryLayout {
            nrows: self.nx,
            ncols: self.ny,
            scale: [ext_y, 1.0, ext_x],
            translation: [
                self.origin.x + 0.5 * ext_x,
                self.origin.y + 0.5 * ext_y,
                0.0,
            ],
            rotation_xyzw: [0.5, 0.5, 0.5, 0.5],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp() -> HeightGrid {
        // h = 2x + 3y on a 0.5 m grid starting at (1, -1).
        let mut g = HeightGrid::flat(Vec2::new(1.0, -1.0), 0.5, 5, 4);
        for iy in 0..4 {
            for ix in 0..5 {
                let (x, y) = (1.0 + 0.5 * ix as f32, -1.0 + 0.5 * iy as f32);
                g.set(ix, iy, 2.0 * x + 3.0 * y, true);
            }
        }
        g
    }

    #[test]
    fn both_lookups_reproduce_a_plane_and_the_samples() {
        let g = ramp();
        for &(x, y) in &[
            (1.0, -1.0),
            (1.3, -0.8),
            (2.74, 0.2),
            (2.0, 0.5),
            (1.49, -0.01),
        ] {
            let want = 2.0 * x + 3.0 * y;
            assert!((g.height(x, y) - want).abs() < 1e-5, "tri at ({x}, {y})");
            assert!(
                (g.height_bilinear(x, y) - want).abs() < 1e-5,
                "bilinear at ({x}, {y})"
            );
        }
        assert_eq!(g.sample(2, 1), g.heights()[g.index(2, 1)]);
        assert_eq!(g.height(2.0, -0.5), 2.0 * 2.0 + 3.0 * -0.5);
    }

    #[test]
    fn vectorizable_truncation_matches_as() {
        let mut vs = vec![0.0f32, 0.5, 1.0, 1.5, 2.5, 3.5, 4_194_303.5, 1e-30];
        vs.extend((0..100_000).map(|k| (k as f32 * 0.618_034).fract() * 10f32.powi(k % 7)));
        vs.push(1.0 - f32::EPSILON / 2.0);
        for v in vs {
            let (f, i) = trunc_small(v);
            assert_eq!((f, i), ((v as i32) as f32, v as u32), "{v}");
        }
    }

    #[test]
    fn batched_lookup_is_bit_identical_to_single_lookups() {
        let mut g = HeightGrid::flat(Vec2::new(-0.7, 0.3), 0.05, 40, 30);
        for (k, h) in g.heights_mut().iter_mut().enumerate() {
            *h = ((k * 7919) % 1000) as f32 * 1e-3 - 0.5;
        }
        // Inside, on sample lines, outside on every side, and NaN; 150 points = 2 full blocks + a tail.
        let xs: Vec<f32> = (0..150).map(|k| -1.5 + 0.0237 * k as f32).collect();
        let mut ys: Vec<f32> = (0..150)
            .map(|k| -0.5 + 0.0191 * ((k * 31) % 150) as f32)
            .collect();
        ys[7] = f32::NAN;
        ys[8] = 0.3 + 0.05 * 3.0;
        // The dispatched lookup, and both ways of reading the samples (one per instruction set).
        let (mut out, mut plain, mut pairs) = (vec![0.0; 150], vec![0.0; 150], vec![0.0; 150]);
        g.heights_at(&xs, &ys, &mut out);
        g.heights_block::<false>(&xs, &ys, &mut plain);
        g.heights_block::<true>(&xs, &ys, &mut pairs);
        for k in 0..150 {
            let want = g.height(xs[k], ys[k]);
            for got in [out[k], plain[k], pairs[k]] {
                assert!(
                    want.to_bits() == got.to_bits() || (want.is_nan() && got.is_nan()),
                    "point {k}"
                );
            }
        }
        assert!(out[7].is_nan());
    }

    #[test]
    fn triangle_split_is_parrys_anti_diagonal() {
        // One cell with only p11 raised: on the (p00, p10, p01) half the height is 0, on the other half
        // it rises linearly towards p11; bilinear would give u·v instead.
        let mut g = HeightGrid::flat(Vec2::ZERO, 1.0, 2, 2);
        g.set(1, 1, 1.0, true);
        assert_eq!(g.height(0.4, 0.5), 0.0);
        assert!((g.height(0.75, 0.75) - 0.5).abs() < 1e-6);
        assert!((g.height_bilinear(0.75, 0.75) - 0.5625).abs() < 1e-6);
        // Only p00 raised: the first triangle slopes, the second is flat.
        let mut g = HeightGrid::flat(Vec2::ZERO, 1.0, 2, 2);
        g.set(0, 0, 1.0, true);
        assert!((g.height(0.25, 0.25) - 0.5).abs() < 1e-6);
        assert_eq!(g.height(0.8, 0.8), 0.0);
    }

    #[test]
    fn outside_points_clamp_and_nan_propagates() {
        let g = ramp();
        let corner = g.max_corner();
        assert_eq!(g.height(100.0, 100.0), g.height(corner.x, corner.y));
        assert_eq!(g.height(-100.0, -100.0), g.sample(0, 0));
        assert!(g.height(f32::NAN, 0.0).is_nan());
        assert!(g.height_bilinear(0.0, f32::NAN).is_nan());
        assert!(g.is_traversable(f32::NAN, f32::NAN));
    }

    #[test]
    fn traversable_uses_the_nearest_sample() {
        let mut g = HeightGrid::flat(Vec2::ZERO, 0.1, 10, 10);
        g.set(3, 4, -1.0, false);
        assert!(!g.is_traversable(0.3, 0.4));
        assert!(!g.is_traversable(0.34, 0.36));
        assert!(g.is_traversable(0.36, 0.4));
        assert!(g.is_traversable(0.3, 0.46));
    }

    #[test]
    fn blit_copies_rows_into_place() {
        let mut big = HeightGrid::flat(Vec2::ZERO, 1.0, 6, 5);
        let tile = ramp();
        big.blit(&tile, 1, 1);
        assert_eq!(big.sample(1, 1), tile.sample(0, 0));
        assert_eq!(big.sample(5, 4), tile.sample(4, 3));
        assert_eq!(big.sample(0, 0), 0.0);
    }

    #[test]
    #[should_panic(expected = "does not fit a 6 × 5 grid")]
    fn blit_names_the_sizes() {
        let mut big = HeightGrid::flat(Vec2::ZERO, 1.0, 6, 5);
        big.blit(&ramp(), 2, 2);
    }

    #[test]
    #[should_panic(expected = "nx × ny = 3 × 3 = 9 samples, got 8 heights")]
    fn from_parts_names_the_sizes() {
        HeightGrid::from_parts(Vec2::ZERO, 1.0, 3, 3, vec![0.0; 8], vec![true; 9]);
    }

    #[test]
    fn parry_layout_places_the_grid() {
        let g = ramp();
        let l = g.parry_layout();
        assert_eq!((l.nrows, l.ncols), (5, 4));
        assert_eq!(l.scale, [1.5, 1.0, 2.0]);
        assert_eq!(l.translation, [2.0, -0.25, 0.0]);
    }
}
