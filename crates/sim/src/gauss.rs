//! Fast standard-normal samples for the per-point scan noise.
//!
//! Three normals come from one 64-bit word: each uses 21 bits (1 sign bit, 9 bits choosing one of 512
//! equal-probability bins of |x|, 11 bits placing it inside the bin). Inside the 511 body bins the
//! inverse CDF is linear between exact quantiles `q_j = Φ⁻¹(0.5 + j/1024)`, i.e. the density is
//! piecewise constant with exactly the right mass per bin; the last bin, `|x| > q_511 ≈ 3.097`
//! (probability 1/512), is sampled exactly with Marsaglia's tail method from further SplitMix64 words
//! derived from the point's word. It replaced `rand_distr`'s (f64) ziggurat in the scan's per-point
//! loop, where three normals per point dominated the cost; its distribution error (a
//! piecewise-constant density within bins of probability 1/1024) is far below anything a height map
//! would show. The tests check quantiles, moments, kurtosis and tails.
//!
//! The body is split from the tail so that the scanner's per-point pass stays branch-free (and
//! vectorizes): [`body`] returns the in-bin value (the bin's lower quantile for the tail bin) and
//! whether the tail bin was hit; the caller patches the rare tail samples with [`tail`].

use std::sync::OnceLock;

/// Number of |x| bins.
pub(crate) const BINS: usize = 512;

/// The sampler's table: `(q_j, q_{j+1} − q_j)` for the body bins `j < 511`, `(q_511, 0)` for the tail bin,
/// packed as the bits of `q` (low half) and of the difference (high half) so that one 64-bit load (or
/// vector gather) fetches an entry; [`unpack`] splits it.
pub(crate) type Table = [u64; BINS];

/// An entry of [`Table`] as `(q_j, q_{j+1} − q_j)`.
#[inline(always)]
pub(crate) fn unpack(e: u64) -> (f32, f32) {
    (f32::from_bits(e as u32), f32::from_bits((e >> 32) as u32))
}

/// `q_j = Φ⁻¹(0.5 + j / 1024)` for `j = 0..512`, built once by Simpson integration of the density.
pub(crate) fn quantiles() -> &'static [f32; BINS] {
    static Q: OnceLock<[f32; BINS]> = OnceLock::new();
    Q.get_or_init(|| {
        let pdf = |t: f64| (-0.5 * t * t).exp() / (2.0 * std::f64::consts::PI).sqrt();
        let h = 1e-4;
        let mut q = [0.0f32; BINS];
        let (mut x, mut cdf) = (0.0f64, 0.0f64);
        for (j, slot) in q.iter_mut().enumerate().skip(1) {
            let target = j as f64 / 1024.0;
            loop {
                let step = h / 6.0 * (pdf(x) + 4.0 * pdf(x + 0.5 * h) + pdf(x + h));
                if cdf + step >= target {
                    // Linear within the 1e-4 step: error ~1e-9.
                    *slot = (x + h * (target - cdf) / step) as f32;
                    break;
                }
                cdf += step;
                x += h;
            }
        }
        q
    })
}

/// The [`Table`] of [`quantiles`], built once.
pub(crate) fn table() -> &'static Table {
    static T: OnceLock<Table> = OnceLock::new();
    T.get_or_init(|| {
        let q = quantiles();
        let mut t = [0u64; BINS];
        for j in 0..BINS {
            let d = if j + 1 < BINS { q[j + 1] - q[j] } else { 0.0 };
            t[j] = q[j].to_bits() as u64 | (d.to_bits() as u64) << 32;
        }
        t
    })
}

/// [`Table`] split into its two halves, for vectorized gathers of 32-bit lanes: `q[j]` and
/// `d[j] = q_{j+1} − q_j` (bit-identical to [`unpack`] of the packed entry).
pub(crate) struct SplitTable {
    pub(crate) q: [f32; BINS],
    pub(crate) d: [f32; BINS],
}

/// The [`SplitTable`] of [`table`], built once.
pub(crate) fn split_table() -> &'static SplitTable {
    static T: OnceLock<SplitTable> = OnceLock::new();
    T.get_or_init(|| {
        let mut s = SplitTable {
            q: [0.0; BINS],
            d: [0.0; BINS],
        };
        for (j, &e) in table().iter().enumerate() {
            (s.q[j], s.d[j]) = unpack(e);
        }
        s
    })
}

/// The body part of one standard normal from the 21 low bits of `bits`: the signed in-bin value, and
/// whether the bin is the tail bin (then the value is `±q_511` and must be replaced by [`tail`] with the
/// same sign).
#[inline(always)]
pub(crate) fn body(t: &Table, bits: u64) -> (f32, bool) {
    let j = ((bits >> 1) & (BINS as u64 - 1)) as usize;
    // `as i32 as f32` is one instruction; `u64 as f32` is not.
    let f = ((((bits >> 10) & 0x7ff) as i32) as f32 + 0.5) * (1.0 / 2048.0);
    let (q, d) = unpack(t[j]);
    let magnitude = q + f * d;
    // The sign from bit 0, without a (50 % mispredicted) branch.
    let x = f32::from_bits(magnitude.to_bits() ^ (((bits & 1) as u32) << 31));
    (x, j == BINS - 1)
}

/// The SplitMix64 finaliser (Steele, Lea and Flood 2014): one 64-bit word from a counter or key.
#[inline(always)]
pub(crate) fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Marsaglia (1964): a sample of |X| conditioned on |X| > q_511, with the sign of `signed`, from the
/// SplitMix64 stream seeded by `seed`.
#[cold]
#[inline(never)]
pub(crate) fn tail(signed: f32, seed: u64) -> f32 {
    let a = quantiles()[BINS - 1] as f64;
    let mut s = seed;
    loop {
        let (w1, w2) = (splitmix(s), splitmix(s ^ 0x6a09_e667_f3bc_c909));
        s = w2;
        let u1 = ((w1 >> 11) as f64 + 1.0) * (1.0 / (1u64 << 53) as f64);
        let u2 = ((w2 >> 11) as f64 + 1.0) * (1.0 / (1u64 << 53) as f64);
        let x = (a * a - 2.0 * u1.ln()).sqrt();
        if u2 * x < a {
            return (x as f32).copysign(signed);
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
            tail(x, tail_seed(bits, i as u64))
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
        let q = quantiles();
        assert_eq!(q[0], 0.0);
        // Python: `from statistics import NormalDist; NormalDist().inv_cdf(0.5 + j / 1024)`.
        for (j, want) in [
            (100, 0.247_285_22),
            (256, 0.674_489_75),
            (500, 2.266_226_8),
            (511, 3.097_269),
        ] {
            assert!((q[j] - want).abs() < 2e-6, "q[{j}] = {}, want {want}", q[j]);
        }
        assert!(q.windows(2).all(|w| w[0] < w[1]));
    }

    #[test]
    fn moments_and_tails_are_gaussian() {
        let q = quantiles();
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
                beyond_q += (x.abs() > q[BINS - 1] as f64) as usize;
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
        // P(|X| > q_511) = 1/512, P(|X| > 4) = 6.334e-5.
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
