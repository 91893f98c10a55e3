//! Fast standard-normal samples for the per-point scan noise.
//!
//! Three normals come from one 64-bit draw: each uses 21 bits (1 sign bit, 9 bits choosing one of 512
//! equal-probability bins of |x|, 11 bits placing it inside the bin). Inside the 511 body bins the
//! inverse CDF is linear between exact quantiles `q_j = Φ⁻¹(0.5 + j/1024)`, i.e. the density is
//! piecewise constant with exactly the right mass per bin; the last bin, `|x| > q_511 ≈ 3.097`
//! (probability 1/512), is sampled exactly with Marsaglia's tail method from extra draws. It replaced
//! `rand_distr`'s (f64) ziggurat in the scan's per-point loop, where three normals per point dominated
//! the cost; its distribution error (a piecewise-constant density within bins of probability 1/1024) is
//! far below anything a height map would show. The tests check quantiles, moments, kurtosis and tails.

use std::sync::OnceLock;

use rand::Rng;

/// Number of |x| bins.
const BINS: usize = 512;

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

/// One standard normal from 21 random bits (low bits of `bits`), drawing tail samples from `rng`.
#[inline(always)]
fn from_bits<R: Rng + ?Sized>(q: &[f32; BINS], bits: u64, rng: &mut R) -> f32 {
    let j = ((bits >> 1) & (BINS as u64 - 1)) as usize;
    let magnitude = if j < BINS - 1 {
        // `as i32 as f32` is one instruction; `u64 as f32` is not.
        let f = ((((bits >> 10) & 0x7ff) as i32) as f32 + 0.5) * (1.0 / 2048.0);
        q[j] + f * (q[j + 1] - q[j])
    } else {
        tail(q[BINS - 1], rng)
    };
    // The sign from bit 0, without a (50 % mispredicted) branch.
    f32::from_bits(magnitude.to_bits() ^ (((bits & 1) as u32) << 31))
}

/// Marsaglia (1964): a sample of |X| conditioned on |X| > a.
#[cold]
fn tail<R: Rng + ?Sized>(a: f32, rng: &mut R) -> f32 {
    let a = a as f64;
    loop {
        let u1 = ((rng.next_u64() >> 11) as f64 + 1.0) * (1.0 / (1u64 << 53) as f64);
        let u2 = ((rng.next_u64() >> 11) as f64 + 1.0) * (1.0 / (1u64 << 53) as f64);
        let x = (a * a - 2.0 * u1.ln()).sqrt();
        if u2 * x < a {
            return x as f32;
        }
    }
}

/// Three independent standard normals from one 64-bit draw (plus rare tail draws).
#[inline(always)]
pub(crate) fn three<R: Rng + ?Sized>(q: &[f32; BINS], bits: u64, rng: &mut R) -> [f32; 3] {
    [
        from_bits(q, bits, rng),
        from_bits(q, bits >> 21, rng),
        from_bits(q, bits >> 42, rng),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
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
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let n = 600_000;
        let (mut s1, mut s2, mut s4, mut beyond_q, mut beyond_4) = (0.0f64, 0.0f64, 0.0f64, 0, 0);
        for _ in 0..n / 3 {
            let bits = rng.next_u64();
            for x in three(q, bits, &mut rng) {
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
