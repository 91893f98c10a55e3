//! Fast standard-normal samples for the per-point scan noise.
//!
//! Three normals come from one 64-bit word: each uses 21 bits, 1 sign bit and 20 bits `r` giving
//! `p = (2r + 1) / 2²¹`, the probability `P(|X| > |x|)` of the sample's magnitude (inverse-CDF
//! sampling: `|x| = Q⁻¹(p / 2)` with `Q` the standard normal upper tail). `2r + 1` as an `f32` is
//! exact; its exponent and first mantissa bit pick one of [`BINS`] bins, two per octave of `p` over
//! the 16 octaves `p ∈ [2⁻¹⁶, 1)`, and the remaining 22 mantissa bits place the point inside the bin
//! (`f ∈ [0, 1)`, linear in `p`). On each bin `|x|` is a cubic in `f` interpolating the exact
//! quantile at the four Chebyshev nodes (max error 2.6e-5 σ, see the tests), evaluated by Horner's rule
//! with separately rounded operations, so every instruction set gives the same bits. The 16 values of
//! `r` with `p < 2⁻¹⁶` (`|x| > 4.325`, probability 2⁻¹⁶ per normal) are the tail: sampled exactly
//! with Marsaglia's tail method from further SplitMix64 words derived from the point's word.
//!
//! The table is 4 coefficients × 32 bins, small enough to stay in registers: on AVX-512 each
//! coefficient of 16 lanes is one two-register permute (`vpermt2ps`) instead of a memory gather, on
//! AVX2 four 8-entry permutes and three blends per 8 lanes, elsewhere an indexed load of the same
//! values (`simd::lookup32`). It replaced a 512-bin piecewise-linear table (gathered from memory) and, before that,
//! `rand_distr`'s (f64) ziggurat in the scan's per-point loop, where three normals per point
//! dominated the cost. The tests check the fit against exact quantiles, moments, kurtosis and tails.
//!
//! The body is split from the tail so that the scanner's per-point pass stays branch-free (and
//! vectorizes): [`body`] returns the in-bin value (garbage for the tail) and whether the tail was hit;
//! the caller patches the rare tail samples with [`tail`].

use std::sync::OnceLock;

/// Number of bins of the body (two per octave of `p`, 16 octaves).
pub(crate) const BINS: usize = 32;

/// Random bits of a normal's magnitude.
const RBITS: u32 = 20;

/// Values of `r` below this are the tail (`2r + 1 < 32`, i.e. `p < 2⁻¹⁶`).
pub(crate) const TAIL_R: u32 = 16;

/// `f32` bits of `2r + 1` shifted right by 22 (exponent and first mantissa bit), minus this, is the
/// bin: `2r + 1 ∈ [2⁵, 2⁶)` is bin 0 and 1.
const BIN_BASE: u32 = (127 + 5) << 1;

/// The body table: `c[j][b]` is the coefficient of `f^j` of bin `b`.
#[derive(Debug, Clone)]
pub(crate) struct Table {
    pub(crate) c: [[f32; BINS]; 4],
}

/// Bin and in-bin coordinate of the 20-bit magnitude `r`: `(bin, f)` with `bin ∈ 0..32` (meaningless
/// for the tail, `r < TAIL_R`, but in range) and `f ∈ [0, 1)`. Integer and exact float operations
/// only, which vectorize.
#[inline(always)]
pub(crate) fn locate(r: u32) -> (u32, f32) {
    let v = ((2 * r + 1) as i32 as f32).to_bits();
    let bin = (v >> 22).wrapping_sub(BIN_BASE) & (BINS as u32 - 1);
    let f = ((v & 0x3f_ffff) as i32) as f32 * (1.0 / 4_194_304.0);
    (bin, f)
}

/// The cubic of one bin at `f`, by Horner's rule (no fused multiply-adds).
#[inline(always)]
pub(crate) fn horner(c0: f32, c1: f32, c2: f32, c3: f32, f: f32) -> f32 {
    c0 + f * (c1 + f * (c2 + f * c3))
}

/// The probability `p = P(|X| > |x|)` at in-bin coordinate `f` of bin `bin` (the inverse of
/// [`locate`], in `f64`).
fn bin_p(bin: usize, f: f64) -> f64 {
    let octave = 5 + (bin / 2) as i32;
    let half = (bin % 2) as f64;
    2f64.powi(octave - (RBITS as i32 + 1)) * (1.0 + 0.5 * half + 0.5 * f)
}

/// `Φ(x) − 1/2` for `x ≥ 0` by Marsaglia's (2004) Taylor series `φ(x)·(x + x³/3 + x⁵/15 + …)`, accurate
/// to ~1e-16 absolute for `x ≤ 8`.
fn phi_minus_half(x: f64) -> f64 {
    let (mut term, mut sum, x2) = (x, x, x * x);
    let mut k = 1.0;
    while term.abs() > 1e-18 * sum.abs() {
        k += 2.0;
        term *= x2 / k;
        sum += term;
    }
    sum * (-0.5 * x2).exp() / (2.0 * std::f64::consts::PI).sqrt()
}

/// The exact magnitude quantile: `x ≥ 0` with `P(|X| > x) = p`, by bisection (to f64 precision).
pub(crate) fn abs_quantile(p: f64) -> f64 {
    // P(|X| > x) = 1 − 2(Φ(x) − 1/2), decreasing in x.
    let (mut lo, mut hi) = (0.0f64, 9.0f64);
    for _ in 0..80 {
        let mid = 0.5 * (lo + hi);
        if 1.0 - 2.0 * phi_minus_half(mid) > p {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// The body [`Table`], built once: per bin, the cubic in `f` through the exact quantiles at the four
/// Chebyshev nodes of `[0, 1]`.
pub(crate) fn table() -> &'static Table {
    static T: OnceLock<Table> = OnceLock::new();
    T.get_or_init(|| {
        let mut t = Table {
            c: [[0.0; BINS]; 4],
        };
        for b in 0..BINS {
            let nodes: [f64; 4] = std::array::from_fn(|j| {
                0.5 - 0.5 * ((2 * j + 1) as f64 * std::f64::consts::PI / 8.0).cos()
            });
            let ys = nodes.map(|f| abs_quantile(bin_p(b, f)));
            // Newton's divided differences, then expanded to monomials in f.
            let mut dd = ys;
            for level in 1..4 {
                for j in (level..4).rev() {
                    dd[j] = (dd[j] - dd[j - 1]) / (nodes[j] - nodes[j - level]);
                }
            }
            // p(f) = dd0 + (f−n0)(dd1 + (f−n1)(dd2 + (f−n2)dd3)), expanded from the inside out.
            let mut poly = [dd[3], 0.0, 0.0, 0.0];
            for j in (0..3).rev() {
                // poly ← poly·(f − n_j) + dd_j
                let mut next = [0.0f64; 4];
                for (d, &a) in poly.iter().enumerate().take(3) {
                    next[d + 1] += a;
                    next[d] -= a * nodes[j];
                }
                next[0] += dd[j];
                poly = next;
            }
            for j in 0..4 {
                t.c[j][b] = poly[j] as f32;
            }
        }
        t
    })
}

/// The body part of one standard normal from the 21 low bits of `bits`: the signed in-bin value, and
/// whether the magnitude is in the tail (then the value is meaningless and must be replaced by [`tail`]
/// with the same sign).
#[inline(always)]
pub(crate) fn body(t: &Table, bits: u64) -> (f32, bool) {
    let r = ((bits >> 1) & ((1 << RBITS) - 1)) as u32;
    let (bin, f) = locate(r);
    let b = bin as usize;
    let magnitude = horner(t.c[0][b], t.c[1][b], t.c[2][b], t.c[3][b], f);
    // The sign from bit 0, without a (50 % mispredicted) branch.
    let x = f32::from_bits(magnitude.to_bits() ^ (((bits & 1) as u32) << 31));
    (x, r < TAIL_R)
}

/// The SplitMix64 finaliser (Steele, Lea and Flood 2014): one 64-bit word from a counter or key.
#[inline(always)]
pub(crate) fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Where the tail starts: `P(|X| > a) = 2⁻¹⁶` (`a ≈ 4.325`).
fn tail_start() -> f64 {
    static A: OnceLock<f64> = OnceLock::new();
    *A.get_or_init(|| abs_quantile(2f64.powi(-16)))
}

/// Marsaglia (1964): a sample of |X| conditioned on |X| > [`tail_start`], negated if `negative`, from
/// the SplitMix64 stream seeded by `seed`.
#[cold]
#[inline(never)]
pub(crate) fn tail(negative: bool, seed: u64) -> f32 {
    let a = tail_start();
    let mut s = seed;
    loop {
        let (w1, w2) = (splitmix(s), splitmix(s ^ 0x6a09_e667_f3bc_c909));
        s = w2;
        let u1 = ((w1 >> 11) as f64 + 1.0) * (1.0 / (1u64 << 53) as f64);
        let u2 = ((w2 >> 11) as f64 + 1.0) * (1.0 / (1u64 << 53) as f64);
        let x = (a * a - 2.0 * u1.ln()).sqrt();
        if u2 * x < a {
            return if negative { -(x as f32) } else { x as f32 };
        }
    }
}

/// The tail seed of normal `i ∈ 0..3` of the point whose normals come from `bits`.
#[inline(always)]
pub(crate) fn tail_seed(bits: u64, i: u64) -> u64 {
    bits ^ (i + 1).wrapping_mul(0xd1b5_4a32_d192_ed03)
}

/// Three independent standard normals from one 64-bit word (the tails from words derived from it).
#[inline(always)]
pub(crate) fn three(t: &Table, bits: u64) -> [f32; 3] {
    let mut out = [0.0; 3];
    for i in 0..3 {
        let (x, in_tail) = body(t, bits >> (21 * i));
        out[i] = if in_tail {
            tail((bits >> (21 * i)) & 1 == 1, tail_seed(bits, i as u64))
        } else {
            x
        };
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn quantiles_match_known_values() {
        // Python: `from statistics import NormalDist; NormalDist().inv_cdf(1 - p / 2)`.
        for (p, want) in [
            (1.0, 0.0),
            (0.5, 0.674_489_750_196_081_7),
            (0.05, 1.959_963_984_540_054),
            (1.0 / 512.0, 3.097_269_078_198_785),
            (1e-4, 3.890_591_886_413_094),
            (2f64.powi(-16), 4.324_919_040_826_044),
        ] {
            let x = abs_quantile(p);
            assert!(
                (x - want).abs() < 1e-10,
                "quantile of {p}: {x}, want {want}"
            );
        }
        assert!((tail_start() - 4.324_919_040_826_044).abs() < 1e-9);
    }

    #[test]
    fn body_matches_the_exact_quantiles() {
        let t = table();
        let (mut worst, mut last) = (0.0f64, f32::INFINITY);
        // Every 7th magnitude (all bins, both ends of each), in increasing p, so decreasing |x|.
        for r in (TAIL_R..1 << RBITS).step_by(7).chain([(1 << RBITS) - 1]) {
            let (x, in_tail) = body(t, (r as u64) << 1);
            assert!(!in_tail);
            let want = abs_quantile((2 * r + 1) as f64 / (1u64 << (RBITS + 1)) as f64);
            worst = worst.max((x as f64 - want).abs());
            // Monotone up to the fit error (adjacent bins' cubics meet to within it).
            assert!(
                x <= last + 1e-5,
                "not monotone at r = {r}: {x} after {last}"
            );
            last = x;
        }
        // At most 2.6e-5 σ (at ~4 σ in the last octaves, ~6e-6 relative): far below anything a
        // height map shows.
        assert!(worst < 3e-5, "largest error {worst}");
        assert!(body(t, ((TAIL_R as u64 - 1) << 1) | 1).1);
        let [x, _, _] = three(t, 1);
        assert!(x < -tail_start() as f32, "a negative tail sample: {x}");
    }

    #[test]
    fn moments_and_tails_are_gaussian() {
        let q = abs_quantile(1.0 / 512.0);
        let t = table();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let n = 600_000;
        let (mut s1, mut s2, mut s4, mut beyond_q, mut beyond_4) = (0.0f64, 0.0f64, 0.0f64, 0, 0);
        for _ in 0..n / 3 {
            let bits = rng.next_u64();
            for x in three(t, bits) {
                let x = x as f64;
                s1 += x;
                s2 += x * x;
                s4 += x * x * x * x;
                beyond_q += (x.abs() > q) as usize;
                beyond_4 += (x.abs() > 4.0) as usize;
            }
        }
        let nf = n as f64;
        let (mean, var) = (s1 / nf, s2 / nf);
        assert!(mean.abs() < 4.0 / nf.sqrt(), "mean {mean}");
        assert!(
            (var - 1.0).abs() < 4.0 * (2.0 / nf).sqrt(),
            "variance {var}"
        );
        // Kurtosis 3 (its standard error is √(96/n) ≈ 0.013).
        assert!((s4 / nf - 3.0).abs() < 0.06, "kurtosis {}", s4 / nf);
        // P(|X| > 3.097) = 1/512, P(|X| > 4) = 6.334e-5.
        let p = beyond_q as f64 / nf;
        assert!(
            (p - 1.0 / 512.0).abs() < 4.0 * (p / nf).sqrt(),
            "tail mass {p}"
        );
        let p4 = beyond_4 as f64 / nf;
        assert!(
            (p4 - 6.334e-5).abs() < 4.0 * (6.334e-5 / nf).sqrt(),
            "P(|x|>4) = {p4}"
        );
    }
}
