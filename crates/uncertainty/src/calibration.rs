//! Calibration metrics of a Gaussian predictive distribution on held-out data.
//!
//! Each prediction is read as `N(mean, total)` per sample and output (the total variance of eq. 3).
//! All statistics are accumulated in f64.
//!
//! - NLL: the full Gaussian negative log-likelihood `½ ln(2π σ²) + (y − μ)² / 2σ²`, mean over all
//!   elements (eq. 1 plus the constant `½ ln 2π`, so it is comparable with published numbers);
//! - RMSE of the mean;
//! - coverage: the fraction of targets inside the central 50 / 90 / 95 % intervals `μ ± z σ`;
//! - the regression calibration curve (Kuleshov et al. 2018): for expected levels
//!   `p = 0.05, 0.10, …, 0.95`, the observed frequency of `y ≤ μ + σ Φ⁻¹(p)`; its expected calibration
//!   error (ECE) is the mean `|observed − p|` over the levels;
//! - sharpness: the mean predicted standard deviation `mean(σ)` (smaller is sharper; only meaningful
//!   together with calibration).

use serde::{Deserialize, Serialize};
use wary_nn::Tensor;

use crate::moments::Prediction;

/// The variance floor of the NLL (a zero predicted variance would give an infinite NLL).
pub const VAR_FLOOR: f64 = 1e-12;

/// The expected levels of the calibration curve: 0.05, 0.10, ..., 0.95.
pub fn curve_levels() -> Vec<f64> {
    (1..20).map(|i| i as f64 * 0.05).collect()
}

/// One point of the calibration curve.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    /// Expected quantile level p.
    pub expected: f64,
    /// Observed frequency of `y ≤ μ + σ Φ⁻¹(p)`.
    pub observed: f64,
}

/// The calibration metrics (see the [module docs](self)).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// Mean full Gaussian NLL.
    pub nll: f64,
    /// Root mean squared error of the mean.
    pub rmse: f64,
    /// Fraction inside the central 50 % interval.
    pub coverage_50: f64,
    /// Fraction inside the central 90 % interval.
    pub coverage_90: f64,
    /// Fraction inside the central 95 % interval.
    pub coverage_95: f64,
    /// The calibration curve.
    pub curve: Vec<CurvePoint>,
    /// Expected calibration error: mean `|observed − expected|` over the curve.
    pub ece: f64,
    /// Mean predicted standard deviation.
    pub sharpness: f64,
}

/// Metrics of `N(pred.mean, pred.total)` against targets `y: [B, O]`.
///
/// # Panics
/// If `y` is not the prediction's `[B, O]`.
#[track_caller]
pub fn calibration(pred: &Prediction, y: &Tensor) -> Calibration {
    assert_eq!(
        pred.mean.dims(),
        y.dims(),
        "calibration: prediction {:?} and targets {:?} differ in shape",
        pred.mean.dims(),
        y.dims()
    );
    calibration_of(pred.mean.data(), pred.total.data(), y.data())
}

/// Metrics of per-element Gaussians `N(mean[i], var[i])` against `y[i]`.
///
/// # Panics
/// If the slices differ in length or are empty.
#[track_caller]
pub fn calibration_of(mean: &[f32], var: &[f32], y: &[f32]) -> Calibration {
    assert!(
        mean.len() == var.len() && mean.len() == y.len() && !y.is_empty(),
        "calibration: {} means, {} variances, {} targets",
        mean.len(),
        var.len(),
        y.len()
    );
    let n = y.len() as f64;
    let levels = curve_levels();
    let zs: Vec<f64> = levels.iter().map(|&p| normal_quantile(p)).collect();
    let central = |c: f64| normal_quantile(0.5 + c / 2.0);
    let (z50, z90, z95) = (central(0.5), central(0.9), central(0.95));
    let mut below = vec![0usize; levels.len()];
    let (mut nll, mut se, mut sd) = (0.0, 0.0, 0.0);
    let (mut c50, mut c90, mut c95) = (0usize, 0usize, 0usize);
    for ((&m, &v), &t) in mean.iter().zip(var).zip(y) {
        let v = (v as f64).max(VAR_FLOOR);
        let s = v.sqrt();
        let d = t as f64 - m as f64;
        nll += 0.5 * (2.0 * std::f64::consts::PI * v).ln() + 0.5 * d * d / v;
        se += d * d;
        sd += s;
        let z = d / s;
        c50 += (z.abs() <= z50) as usize;
        c90 += (z.abs() <= z90) as usize;
        c95 += (z.abs() <= z95) as usize;
        for (b, &zq) in below.iter_mut().zip(&zs) {
            *b += (z <= zq) as usize;
        }
    }
    let curve: Vec<CurvePoint> = levels
        .iter()
        .zip(&below)
        .map(|(&p, &b)| CurvePoint {
            expected: p,
            observed: b as f64 / n,
        })
        .collect();
    let ece = curve
        .iter()
        .map(|c| (c.observed - c.expected).abs())
        .sum::<f64>()
        / curve.len() as f64;
    Calibration {
        nll: nll / n,
        rmse: (se / n).sqrt(),
        coverage_50: c50 as f64 / n,
        coverage_90: c90 as f64 / n,
        coverage_95: c95 as f64 / n,
        curve,
        ece,
        sharpness: sd / n,
    }
}

/// The factor `c` on the predicted variances after which the central `coverage` interval
/// `μ ± z √(c σ²)` (`z = Φ⁻¹((1 + coverage)/2)`) holds exactly that fraction of the targets: the
/// empirical `coverage`-quantile of the squared standardised errors `(y − μ)²/σ²`, divided by `z²`
/// (a one-parameter recalibration of the variance, fitted on held-out data: the regression analogue
/// of temperature scaling, Levi et al. 2019, "Evaluating and calibrating uncertainty prediction in
/// regression tasks"). `c < 1`: the intervals were too wide. Fit on data the reported calibration
/// does not use.
///
/// # Panics
/// If the slices differ in length or are empty, or `coverage` is not in `(0, 1)`.
#[track_caller]
pub fn fit_variance_scale(mean: &[f32], var: &[f32], y: &[f32], coverage: f64) -> f64 {
    assert!(
        mean.len() == var.len() && mean.len() == y.len() && !y.is_empty(),
        "fit_variance_scale: {} means, {} variances, {} targets",
        mean.len(),
        var.len(),
        y.len()
    );
    assert!(
        coverage > 0.0 && coverage < 1.0,
        "fit_variance_scale: coverage {coverage} not in (0, 1)"
    );
    let mut r: Vec<f64> = mean
        .iter()
        .zip(var)
        .zip(y)
        .map(|((&m, &v), &t)| {
            let d = t as f64 - m as f64;
            d * d / (v as f64).max(VAR_FLOOR)
        })
        .collect();
    // The smallest r_k with at least `coverage` of the samples at or below it.
    let k = ((coverage * r.len() as f64).ceil() as usize).clamp(1, r.len()) - 1;
    let (_, q, _) = r.select_nth_unstable_by(k, f64::total_cmp);
    let z = normal_quantile(0.5 + coverage / 2.0);
    (*q / (z * z)).max(VAR_FLOOR)
}

/// The standard normal CDF `Φ(z)`, to about 1e-7 relative accuracy in the tails.
pub fn normal_cdf(z: f64) -> f64 {
    0.5 * erfc(-z / std::f64::consts::SQRT_2)
}

/// The complementary error function (Numerical Recipes' Chebyshev fit, fractional error < 1.2e-7).
fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let r = t
        * (-z * z - 1.265_512_23
            + t * (1.000_023_68
                + t * (0.374_091_96
                    + t * (0.096_784_18
                        + t * (-0.186_288_06
                            + t * (0.278_868_07
                                + t * (-1.135_203_98
                                    + t * (1.488_515_87
                                        + t * (-0.822_152_23 + t * 0.170_872_77)))))))))
            .exp();
    if x >= 0.0 { r } else { 2.0 - r }
}

/// The standard normal quantile `Φ⁻¹(p)` (Acklam's rational approximation, relative error < 1.2e-9).
///
/// # Panics
/// If `p` is not in `(0, 1)`.
#[track_caller]
pub fn normal_quantile(p: f64) -> f64 {
    assert!(p > 0.0 && p < 1.0, "normal_quantile: p = {p} not in (0, 1)");
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    const P_LOW: f64 = 0.02425;
    if p < P_LOW {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - P_LOW {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}
