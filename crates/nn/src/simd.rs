//! Elementwise math that vectorises: runtime SIMD dispatch through `pulp` (AVX2/FMA where available,
//! without `target-cpu` flags) and branch-free polynomial `exp`/`expm1`/`tanh`/`sigmoid`.
//!
//! The polynomial `exp` is Cephes' single-precision `expf` (range reduction by ln 2, degree-5
//! minimax polynomial): within 2 ulp of the correctly rounded result on the clamped range
//! [−87.33, 88.37]. `expm1` switches to its Taylor series for |x| < 0.35 to keep relative accuracy
//! near zero.

use std::sync::OnceLock;

/// Run `f` compiled for the best instruction set of this CPU (auto-vectorised loops inside `f` use it
/// when they are inlined, which the generic helpers here are).
#[inline(always)]
pub(crate) fn dispatch<R>(f: impl FnOnce() -> R) -> R {
    static ARCH: OnceLock<pulp::Arch> = OnceLock::new();
    ARCH.get_or_init(pulp::Arch::new).dispatch(f)
}

const LOG2E: f32 = std::f32::consts::LOG2_E;
const LN2_HI: f32 = 0.693_359_4;
const LN2_LO: f32 = -2.121_944_4e-4;

/// `e^x`, branch-free (vectorises), within 2 ulp; saturates below −87.33 and above 88.37 (so 2^k stays a normal float).
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    #[allow(clippy::manual_clamp)]
    // `clamp`'s NaN handling compiles to scalar code; max/min vectorise
    let x = x.max(-87.33).min(88.37);
    // round(x·log2 e) with the 1.5·2^23 trick: the sum's low mantissa bits hold k as an integer, so
    // neither a `round` instruction nor a (lane-by-lane, saturating) float-to-int cast is needed.
    let t = x * LOG2E + 12_582_912.0;
    let k = t - 12_582_912.0;
    let r = x - k * LN2_HI - k * LN2_LO;
    let p = ((((1.987_569_1e-4 * r + 1.398_199_9e-3) * r + 8.333_452e-3) * r + 4.166_579_6e-2) * r
        + 1.666_666_5e-1)
        * r
        + 0.5;
    let y = p * r * r + r + 1.0;
    let two_k = t.to_bits().wrapping_sub(0x4B40_0000).wrapping_add(127) << 23;
    y * f32::from_bits(two_k)
}

/// `e^x − 1` with relative accuracy near zero (Taylor series for |x| < 0.35), branch-free.
#[inline(always)]
pub fn expm1(x: f32) -> f32 {
    let t = ((((((1.0 / 5040.0) * x + 1.0 / 720.0) * x + 1.0 / 120.0) * x + 1.0 / 24.0) * x
        + 1.0 / 6.0)
        * x
        + 0.5)
        * x
        * x
        + x;
    let e = exp(x) - 1.0;
    if x.abs() < 0.35 { t } else { e }
}

/// `tanh x = −expm1(−2|x|) / (2 + expm1(−2|x|))` with the sign of x, branch-free.
#[inline(always)]
pub fn tanh(x: f32) -> f32 {
    let e = expm1(-2.0 * x.abs());
    let t = -e / (2.0 + e);
    t.copysign(x)
}

/// The logistic function `1 / (1 + e^−x)`.
#[inline(always)]
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + exp(-x))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn polynomial_functions_match_libm() {
        let mut worst = [0.0f64; 4];
        for i in 0..200_001 {
            let x = -20.0 + 40.0 * i as f32 / 200_000.0;
            let rel = |a: f32, b: f32| (a as f64 - b as f64).abs() / (b.abs() as f64).max(1e-30);
            worst[0] = worst[0].max(rel(exp(x), x.exp()));
            worst[1] = worst[1].max(rel(expm1(x), x.exp_m1()));
            worst[2] = worst[2].max(rel(tanh(x), x.tanh()));
            worst[3] = worst[3].max(rel(sigmoid(x), 1.0 / (1.0 + (-x).exp())));
        }
        assert!(
            worst.iter().all(|&w| w < 1e-6),
            "worst relative errors {worst:?}"
        );
        assert_eq!(exp(0.0), 1.0);
        assert_eq!(tanh(0.0), 0.0);
        assert!(exp(-200.0) < 1e-37 && exp(200.0).is_finite());
        assert_eq!(tanh(50.0), 1.0);
        assert_eq!(tanh(-50.0), -1.0);
    }
}
