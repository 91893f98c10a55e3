//! Elementwise math that vectorises: runtime SIMD dispatch through `pulp` (AVX2/FMA where available,
//! without `target-cpu` flags) and branch-free polynomial `exp`/`expm1`/`tanh`/`sigmoid`.
//!
//! The polynomial `exp` is Cephes' single-precision `expf` (range reduction by ln 2, degree-5
//! minimax polynomial): within 2 ulp of the correctly rounded result wherever that result is a normal
//! float, with libm's overflow to `inf`, gradual underflow to 0 and NaN propagation (the inputs are
//! clamped with `max`/`min`, which vectorise, and NaN is blended back in afterwards). `expm1` switches to its Taylor series for |x| < 0.35 to keep relative accuracy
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

/// `e^x`, branch-free (vectorises), within 2 ulp where the result is a normal float. Like libm it
/// overflows to `inf` above ln(f32::MAX) ≈ 88.72, goes through the subnormals below −87.33 and reaches
/// 0 below −103.97 (so `exp(−inf) = 0`, `exp(inf) = inf`); `exp(NaN)` is NaN.
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    #[allow(clippy::manual_clamp)]
    // `clamp`'s NaN handling compiles to scalar code; max/min vectorise (NaN is put back below).
    // The bounds: e^−104 rounds to 0, e^89 overflows, and k = round(x·log2 e) stays in [−150, 129].
    let xc = x.max(-104.0).min(89.0);
    // round(x·log2 e) with the 1.5·2^23 trick: the sum's low mantissa bits hold k as an integer, so
    // neither a `round` instruction nor a (lane-by-lane, saturating) float-to-int cast is needed.
    let t = xc * LOG2E + 12_582_912.0;
    let k = t - 12_582_912.0;
    let r = xc - k * LN2_HI - k * LN2_LO;
    let p = ((((1.987_569_1e-4 * r + 1.398_199_9e-3) * r + 8.333_452e-3) * r + 4.166_579_6e-2) * r
        + 1.666_666_5e-1)
        * r
        + 0.5;
    let y = p * r * r + r + 1.0;
    // 2^k as 2^k1 · 2^k2 with k1 = ⌊k/2⌋: both factors are normal floats for every k in range, and the
    // second product rounds into the subnormals (or overflows to inf) exactly where e^x does.
    let ki = t.to_bits().wrapping_sub(0x4B40_0000) as i32;
    let k1 = ki >> 1;
    let k2 = ki - k1;
    let s1 = f32::from_bits(((k1 + 127) as u32) << 23);
    let s2 = f32::from_bits(((k2 + 127) as u32) << 23);
    let e = y * s1 * s2;
    if x.is_nan() { x } else { e }
}

/// `e^x − 1` with relative accuracy near zero (Taylor series for |x| < 0.35), branch-free;
/// `expm1(−inf) = −1`, `expm1(inf) = inf`, `expm1(NaN)` is NaN.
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

/// `tanh x = −expm1(−2|x|) / (2 + expm1(−2|x|))` with the sign of x, branch-free; `tanh(±inf) = ±1`,
/// `tanh(NaN)` is NaN.
#[inline(always)]
pub fn tanh(x: f32) -> f32 {
    let e = expm1(-2.0 * x.abs());
    let t = -e / (2.0 + e);
    t.copysign(x)
}

/// The logistic function `1 / (1 + e^−x)`, branch-free: `e^−|x|` never overflows, and for `x < 0` the
/// result is `e^x / (1 + e^x)` (relative accuracy down to the subnormals). `sigmoid(−inf) = 0`,
/// `sigmoid(inf) = 1`, `sigmoid(NaN)` is NaN.
#[inline(always)]
pub fn sigmoid(x: f32) -> f32 {
    let e = exp(-x.abs());
    let s = 1.0 / (1.0 + e);
    if x < 0.0 { e * s } else { s }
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
        assert_eq!(exp(-200.0), 0.0);
        assert_eq!(exp(200.0), f32::INFINITY);
        assert_eq!(tanh(50.0), 1.0);
        assert_eq!(tanh(-50.0), -1.0);
    }

    /// Near the ends of the range `exp` follows libm: subnormal results within a few subnormal ulps,
    /// overflow to inf where e^x exceeds f32::MAX, and sigmoid keeps relative accuracy far below zero.
    #[test]
    fn exp_overflows_and_underflows_like_libm() {
        let tiny = f32::from_bits(1) as f64; // the smallest subnormal
        for i in 0..=40_000 {
            let x = -110.0 + 200.0 * i as f32 / 40_000.0;
            let (got, want) = (exp(x) as f64, x.exp() as f64);
            if want.is_infinite() {
                assert!(got.is_infinite(), "exp({x}) = {got}, libm overflows");
            } else if want < f32::MIN_POSITIVE as f64 {
                assert!(
                    (got - want).abs() <= 2.0 * tiny,
                    "exp({x}) = {got:e}, libm {want:e}"
                );
            } else if want < 0.999 * f32::MAX as f64 {
                assert!(
                    (got - want).abs() <= 3e-7 * want,
                    "exp({x}) = {got:e}, libm {want:e}"
                );
            }
            let s = sigmoid(x) as f64;
            let sw = 1.0 / (1.0 + (-(x as f64)).exp());
            if sw > 1e-37 {
                assert!(
                    (s - sw).abs() <= 1e-6 * sw,
                    "sigmoid({x}) = {s:e}, want {sw:e}"
                );
            }
        }
        assert!(exp(-100.0) > 0.0 && exp(-100.0) < f32::MIN_POSITIVE);
        assert_eq!(exp(f32::NEG_INFINITY), 0.0);
        assert_eq!(exp(f32::INFINITY), f32::INFINITY);
        assert!(exp(f32::NAN).is_nan() && expm1(f32::NAN).is_nan());
        assert!(tanh(f32::NAN).is_nan() && sigmoid(f32::NAN).is_nan());
        assert_eq!(expm1(f32::NEG_INFINITY), -1.0);
        assert_eq!(sigmoid(f32::NEG_INFINITY), 0.0);
        assert_eq!(sigmoid(f32::INFINITY), 1.0);
    }
}
