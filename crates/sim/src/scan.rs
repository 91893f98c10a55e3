//! Height scans: the terrain sampled around each robot, true and noisy, batched over robots.
//!
//! A [`ScanPattern`] is a set of xy offsets around each of a robot's anchors: the paper's
//! [`ScanPattern::foot_rings`] (4 feet × 52 points on rings, ARCHITECTURE.md §3) or legged_gym's
//! [`ScanPattern::base_grid`] (17 × 11 points over 1.6 m × 1.0 m around the base). Offsets are rotated by
//! the robot's yaw and added to the anchor's xy; each value is **terrain height minus the anchor's z**.
//!
//! # Layout
//! For `n` robots with `A` anchors each and `K` offsets per anchor, every output buffer is
//! `[n][A][K]` row-major (`P = A·K` values per robot): robot-major, then anchor (in the order the caller
//! gives the anchors, e.g. LF, RF, LH, RH), then offset (for rings: inner ring first, counter-clockwise
//! from the heading; for the grid: legged_gym's order, x outer, y inner).
//!
//! # Cost
//! `benches/scan.rs` measures the true + noisy scan of the 208 foot points; see the crate docs for the
//! figures.

use glam::Vec2;
use rayon::prelude::*;

use crate::noise::{MISSING_FILL, NoiseField, NoiseScratch};
use crate::simd::with_pairs;
use crate::terrain::HeightGrid;

/// Ring radii of the foot scan (m), inner first.
pub const FOOT_RING_RADII: [f32; 5] = [0.08, 0.16, 0.26, 0.36, 0.48];
/// Points per ring of the foot scan.
pub const FOOT_RING_COUNTS: [usize; 5] = [6, 8, 10, 12, 16];
/// Points per foot (52).
pub const POINTS_PER_FOOT: usize = 52;

/// Where a scan samples, relative to each anchor of a robot.
#[derive(Debug, Clone, PartialEq)]
pub struct ScanPattern {
    offsets: Vec<Vec2>,
    anchors: usize,
}

impl ScanPattern {
    /// The paper's foot scan: 4 anchors (feet) × 52 points on rings of radius 0.08/0.16/0.26/0.36/0.48 m
    /// with 6/8/10/12/16 points, the first point of each ring straight ahead (208 per robot).
    pub fn foot_rings() -> Self {
        ScanPattern::rings(&FOOT_RING_RADII, &FOOT_RING_COUNTS, 4)
    }

    /// Rings around each of `anchors` anchors: ring `k` has `counts[k]` points at radius `radii[k]`,
    /// evenly spaced counter-clockwise starting at the heading (+x of the yaw frame).
    ///
    /// # Panics
    /// If `radii` and `counts` differ in length, or the pattern is empty.
    #[track_caller]
    pub fn rings(radii: &[f32], counts: &[usize], anchors: usize) -> Self {
        assert_eq!(
            radii.len(),
            counts.len(),
            "ScanPattern::rings: {} radii but {} counts",
            radii.len(),
            counts.len()
        );
        let mut offsets = Vec::new();
        for (&r, &n) in radii.iter().zip(counts) {
            for j in 0..n {
                let a = std::f32::consts::TAU * j as f32 / n as f32;
                offsets.push(Vec2::new(r * a.cos(), r * a.sin()));
            }
        }
        ScanPattern::from_offsets(offsets, anchors)
    }

    /// legged_gym's base scan: one anchor (the base), 17 × 11 points on `x ∈ [−0.8, 0.8]`,
    /// `y ∈ [−0.5, 0.5]` every 0.1 m (187 per robot).
    pub fn base_grid() -> Self {
        ScanPattern::grid(17, 11, 1.6, 1.0, 1)
    }

    /// A centred `nx × ny` grid spanning `length_x × length_y` metres, x outer, y inner.
    ///
    /// # Panics
    /// If `nx` or `ny` is 0.
    #[track_caller]
    pub fn grid(nx: usize, ny: usize, length_x: f32, length_y: f32, anchors: usize) -> Self {
        assert!(nx > 0 && ny > 0, "ScanPattern::grid: {nx} × {ny} points");
        let step = |n: usize, l: f32, i: usize| {
            if n == 1 {
                0.0
            } else {
                -0.5 * l + l * i as f32 / (n - 1) as f32
            }
        };
        let mut offsets = Vec::with_capacity(nx * ny);
        for ix in 0..nx {
            for iy in 0..ny {
                offsets.push(Vec2::new(step(nx, length_x, ix), step(ny, length_y, iy)));
            }
        }
        ScanPattern::from_offsets(offsets, anchors)
    }

    /// Any offsets (yaw frame, m) around each of `anchors` anchors.
    ///
    /// # Panics
    /// If `offsets` is empty or `anchors` is 0.
    #[track_caller]
    pub fn from_offsets(offsets: Vec<Vec2>, anchors: usize) -> Self {
        assert!(
            !offsets.is_empty() && anchors > 0,
            "ScanPattern: need offsets and anchors, got {} offsets and {anchors} anchors",
            offsets.len()
        );
        ScanPattern { offsets, anchors }
    }

    /// Offsets around one anchor, in the yaw frame (m).
    pub fn offsets(&self) -> &[Vec2] {
        &self.offsets
    }

    /// Anchors per robot.
    pub fn anchors(&self) -> usize {
        self.anchors
    }

    /// Values per robot (`anchors × offsets`).
    pub fn points_per_robot(&self) -> usize {
        self.anchors * self.offsets.len()
    }
}

/// How the scanner interpolates the grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Interpolation {
    /// parry's triangles ([`HeightGrid::height`]): agrees with the physics surface.
    #[default]
    Triangles,
    /// Bilinear ([`HeightGrid::height_bilinear`]) for the true scan; the noisy scan's re-read at the
    /// jittered position still uses the triangles (points in regions without jitter start from the
    /// bilinear truth).
    Bilinear,
}

/// The robots to scan: per-robot yaw and anchor positions (feet or base), as plain slices.
#[derive(Debug, Clone, Copy)]
pub struct ScanInput<'a> {
    /// World positions of the anchors, `[n][anchors]` (m).
    pub anchors: &'a [[f32; 3]],
    /// Base yaw of each robot, `[n]` (rad, about +z, 0 = +x).
    pub yaw: &'a [f32],
}

/// Caller-owned output buffers, each `[n][points_per_robot]`.
#[derive(Debug)]
pub struct ScanOutput<'a> {
    /// True heights relative to the anchor (the teacher's `h*`).
    pub truth: &'a mut [f32],
    /// Noisy heights relative to the anchor (the student's `h~`); [`MISSING_FILL`] where missing.
    pub noisy: &'a mut [f32],
    /// `1.0` where the noisy point is missing, `0.0` elsewhere.
    pub missing: &'a mut [f32],
}

thread_local! {
    /// This thread's scanner buffers, reused by every scan on the thread: scanning allocates nothing
    /// after the first call and the buffers stay in cache. They never carry anything from one robot to
    /// the next, so results do not depend on which thread scans which robot.
    static SCRATCH: std::cell::RefCell<Scratch> = std::cell::RefCell::new(Scratch::default());
}

/// Per-worker buffers of the scanner (struct-of-arrays over one robot's points).
#[derive(Debug, Clone, Default)]
struct Scratch {
    rot: Vec<Vec2>,
    x: Vec<f32>,
    y: Vec<f32>,
    h: Vec<f32>,
    missing: Vec<bool>,
    noise: NoiseScratch,
}

/// Samples a [`ScanPattern`] on a [`HeightGrid`].
#[derive(Debug, Clone, PartialEq)]
pub struct Scanner {
    pattern: ScanPattern,
    interpolation: Interpolation,
}

impl Scanner {
    /// A scanner for `pattern` with [`Interpolation::Triangles`].
    pub fn new(pattern: ScanPattern) -> Self {
        Scanner {
            pattern,
            interpolation: Interpolation::Triangles,
        }
    }

    /// The same scanner with another interpolation.
    pub fn with_interpolation(mut self, interpolation: Interpolation) -> Self {
        self.interpolation = interpolation;
        self
    }

    /// The pattern.
    pub fn pattern(&self) -> &ScanPattern {
        &self.pattern
    }

    /// Number of robots in `input`, after checking every size.
    #[track_caller]
    fn robots(
        &self,
        input: &ScanInput<'_>,
        outputs: &[(&str, usize)],
        fields: Option<usize>,
    ) -> usize {
        let n = input.yaw.len();
        let a = self.pattern.anchors;
        let p = self.pattern.points_per_robot();
        assert!(
            input.anchors.len() == n * a,
            "scan: {n} yaws need {n} × {a} = {} anchors, got {}",
            n * a,
            input.anchors.len()
        );
        for &(name, len) in outputs {
            assert!(
                len == n * p,
                "scan: `{name}` must hold {n} robots × {p} points = {}, got {len}",
                n * p
            );
        }
        if let Some(f) = fields {
            assert!(f == n, "scan: {n} robots need {n} noise fields, got {f}");
        }
        n
    }

    /// World xy of every offset for one robot (rotated by yaw, not yet translated).
    #[inline]
    fn rotated(&self, yaw: f32, buf: &mut Vec<Vec2>) {
        let (s, c) = yaw.sin_cos();
        buf.clear();
        buf.extend(
            self.pattern
                .offsets
                .iter()
                .map(|o| Vec2::new(c * o.x - s * o.y, s * o.x + c * o.y)),
        );
    }

    /// True heights only (no noise), `truth: [n][points_per_robot]`.
    ///
    /// # Panics
    /// If `input.anchors.len() != n × anchors` or `truth.len() != n × points_per_robot` (`n = yaw.len()`).
    #[track_caller]
    pub fn scan_true(&self, grid: &HeightGrid, input: ScanInput<'_>, truth: &mut [f32]) {
        let n = self.robots(&input, &[("truth", truth.len())], None);
        let p = self.pattern.points_per_robot();
        SCRATCH.with_borrow_mut(|scratch| {
            crate::simd::dispatch(
                #[inline(always)]
                || {
                    let pairs = crate::simd::pairs();
                    for r in 0..n {
                        let out = &mut truth[r * p..(r + 1) * p];
                        with_pairs!(pairs, P => self.robot_true::<P>(grid, &input, r, scratch, out));
                    }
                },
            )
        });
    }

    #[inline(always)]
    fn robot_true<const PAIRS: bool>(
        &self,
        grid: &HeightGrid,
        input: &ScanInput<'_>,
        r: usize,
        s: &mut Scratch,
        out: &mut [f32],
    ) {
        let a = self.pattern.anchors;
        let k = self.pattern.offsets.len();
        self.positions(input, r, s);
        self.heights::<PAIRS>(grid, s);
        for j in 0..a {
            let az = input.anchors[r * a + j][2];
            for i in j * k..(j + 1) * k {
                out[i] = s.h[i] - az;
            }
        }
    }

    /// World xy of every point of robot `r` into `s.x, s.y`.
    #[inline(always)]
    fn positions(&self, input: &ScanInput<'_>, r: usize, s: &mut Scratch) {
        let a = self.pattern.anchors;
        let k = self.pattern.offsets.len();
        self.rotated(input.yaw[r], &mut s.rot);
        s.x.resize(a * k, 0.0);
        s.y.resize(a * k, 0.0);
        for (j, (xs, ys)) in
            s.x.chunks_exact_mut(k)
                .zip(s.y.chunks_exact_mut(k))
                .enumerate()
        {
            let [ax, ay, _] = input.anchors[r * a + j];
            for ((x, y), o) in xs.iter_mut().zip(ys.iter_mut()).zip(&s.rot) {
                *x = ax + o.x;
                *y = ay + o.y;
            }
        }
    }

    /// True heights at `s.x, s.y` into `s.h` (`PAIRS` as in `HeightGrid::heights_lanes`: true where
    /// AVX-512 gathers).
    #[inline(always)]
    fn heights<const PAIRS: bool>(&self, grid: &HeightGrid, s: &mut Scratch) {
        s.h.resize(s.x.len(), 0.0);
        match self.interpolation {
            Interpolation::Triangles => grid.heights_block::<PAIRS>(&s.x, &s.y, &mut s.h),
            Interpolation::Bilinear => {
                for i in 0..s.x.len() {
                    s.h[i] = grid.height_bilinear(s.x[i], s.y[i]);
                }
            }
        }
    }

    #[inline(always)]
    fn robot_with<const PAIRS: bool>(
        &self,
        grid: &HeightGrid,
        input: &ScanInput<'_>,
        r: usize,
        field: &mut NoiseField,
        s: &mut Scratch,
        truth: &mut [f32],
        noisy: &mut [f32],
        missing: &mut [f32],
    ) {
        let a = self.pattern.anchors;
        let k = self.pattern.offsets.len();
        self.positions(input, r, s);
        self.heights::<PAIRS>(grid, s);
        s.missing.resize(a * k, false);
        field.corrupt_many::<PAIRS>(grid, &s.x, &s.y, &s.h, noisy, &mut s.missing, &mut s.noise);
        for j in 0..a {
            let az = input.anchors[r * a + j][2];
            let span = j * k..(j + 1) * k;
            let (t, nz, ms) = (
                &mut truth[span.clone()],
                &mut noisy[span.clone()],
                &mut missing[span.clone()],
            );
            let (h, m) = (&s.h[span.clone()], &s.missing[span]);
            for i in 0..k {
                t[i] = h[i] - az;
                nz[i] = if m[i] { MISSING_FILL } else { nz[i] - az };
                ms[i] = if m[i] { 1.0 } else { 0.0 };
            }
        }
    }

    /// True and noisy scans of `n = yaw.len()` robots, serially; robot `r` is corrupted by `fields[r]`.
    ///
    /// Each robot draws only from its own field's stream, so the result does not depend on the batch
    /// split and equals [`Scanner::scan_par`] bit for bit.
    ///
    /// # Panics
    /// If `input.anchors.len() != n × anchors`, `fields.len() != n`, or an output buffer is not
    /// `n × points_per_robot` long.
    #[track_caller]
    pub fn scan(
        &self,
        grid: &HeightGrid,
        input: ScanInput<'_>,
        fields: &mut [NoiseField],
        out: ScanOutput<'_>,
    ) {
        let n = self.robots(
            &input,
            &[
                ("truth", out.truth.len()),
                ("noisy", out.noisy.len()),
                ("missing", out.missing.len()),
            ],
            Some(fields.len()),
        );
        let p = self.pattern.points_per_robot();
        SCRATCH.with_borrow_mut(|scratch| {
            crate::simd::dispatch(
                #[inline(always)]
                || {
                    let pairs = crate::simd::pairs();
                    for r in 0..n {
                        let s = r * p..(r + 1) * p;
                        let (field, t) = (&mut fields[r], &mut out.truth[s.clone()]);
                        let (nz, m) = (&mut out.noisy[s.clone()], &mut out.missing[s]);
                        with_pairs!(pairs, P => self
                            .robot_with::<P>(grid, &input, r, field, scratch, t, nz, m));
                    }
                },
            )
        });
    }

    /// As [`Scanner::scan`], robots spread over the rayon pool (same result for any pool size).
    ///
    /// # Panics
    /// As [`Scanner::scan`].
    #[track_caller]
    pub fn scan_par(
        &self,
        grid: &HeightGrid,
        input: ScanInput<'_>,
        fields: &mut [NoiseField],
        out: ScanOutput<'_>,
    ) {
        self.robots(
            &input,
            &[
                ("truth", out.truth.len()),
                ("noisy", out.noisy.len()),
                ("missing", out.missing.len()),
            ],
            Some(fields.len()),
        );
        let p = self.pattern.points_per_robot();
        out.truth
            .par_chunks_mut(p)
            .zip(out.noisy.par_chunks_mut(p))
            .zip(out.missing.par_chunks_mut(p))
            .zip(fields.par_iter_mut())
            .enumerate()
            .for_each(|(r, (((t, nz), m), f))| {
                SCRATCH.with_borrow_mut(|s| {
                    crate::simd::dispatch(
                        #[inline(always)]
                        || {
                            with_pairs!(crate::simd::pairs(), P => self
                                .robot_with::<P>(grid, &input, r, f, s, t, nz, m))
                        },
                    )
                })
            });
    }
}
