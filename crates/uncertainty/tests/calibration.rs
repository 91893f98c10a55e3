//! Calibration metrics: the normal quantile and CDF are accurate and inverse to each other; targets
//! drawn from the predicted Gaussians give nominal coverage, a near-diagonal calibration curve and the
//! analytic NLL; an overconfident prediction is caught by low coverage and a large ECE.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use wary_uncertainty::calibration::{
    calibration_of, fit_variance_scale, normal_cdf, normal_quantile,
};

#[test]
fn quantile_and_cdf_match_known_values_and_invert() {
    for (p, z) in [
        (0.5, 0.0),
        (0.975, 1.959_963_984_540_054),
        (0.95, 1.644_853_626_951_472_2),
        (0.75, 0.674_489_750_196_081_7),
        (0.001, -3.090_232_306_167_813_6),
    ] {
        assert!(
            (normal_quantile(p) - z).abs() < 1e-8,
            "Φ⁻¹({p}) = {}",
            normal_quantile(p)
        );
        assert!(
            (normal_cdf(z) - p).abs() < 2e-7,
            "Φ({z}) = {}",
            normal_cdf(z)
        );
    }
    for i in 1..100 {
        let p = i as f64 / 100.0;
        assert!((normal_cdf(normal_quantile(p)) - p).abs() < 2e-7);
    }
}

fn gaussian_targets(n: usize, sigma_scale: f32) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut mean = Vec::with_capacity(n);
    let mut var = Vec::with_capacity(n);
    let mut y = Vec::with_capacity(n);
    for i in 0..n {
        let m = (i as f32 * 0.01).sin() * 3.0;
        let s = 0.1 + (i % 7) as f32 * 0.2;
        let e: f32 = StandardNormal.sample(&mut rng);
        mean.push(m);
        var.push((s * sigma_scale).powi(2));
        y.push(m + s * e);
    }
    (mean, var, y)
}

#[test]
fn calibrated_predictions_get_nominal_coverage_and_small_ece() {
    let n = 20_000;
    let (mean, var, y) = gaussian_targets(n, 1.0);
    let c = calibration_of(&mean, &var, &y);
    // binomial std at n = 20000 is ≤ 0.0036
    assert!((c.coverage_50 - 0.50).abs() < 0.015, "{}", c.coverage_50);
    assert!((c.coverage_90 - 0.90).abs() < 0.01, "{}", c.coverage_90);
    assert!((c.coverage_95 - 0.95).abs() < 0.01, "{}", c.coverage_95);
    assert!(c.ece < 0.01, "ece {}", c.ece);
    assert_eq!(c.curve.len(), 19);
    // analytic NLL: ½ ln 2π + E[ln σ] + ½
    let expect: f64 = var
        .iter()
        .map(|&v| 0.5 * (2.0 * std::f64::consts::PI * v as f64).ln() + 0.5)
        .sum::<f64>()
        / n as f64;
    assert!((c.nll - expect).abs() < 0.03, "nll {} vs {expect}", c.nll);
    let sharp: f64 = var.iter().map(|&v| (v as f64).sqrt()).sum::<f64>() / n as f64;
    assert!((c.sharpness - sharp).abs() < 1e-9);
    let rmse_expect = (var.iter().map(|&v| v as f64).sum::<f64>() / n as f64).sqrt();
    assert!((c.rmse - rmse_expect).abs() < 0.02 * rmse_expect);
}

#[test]
fn overconfidence_is_caught() {
    let (mean, var, y) = gaussian_targets(5000, 0.4);
    let c = calibration_of(&mean, &var, &y);
    // P(|z| ≤ 1.645 · 0.4) ≈ 0.49 instead of 0.90
    assert!(c.coverage_90 < 0.6, "{}", c.coverage_90);
    assert!(c.ece > 0.1, "ece {}", c.ece);
    let (m2, v2, y2) = gaussian_targets(5000, 1.0);
    assert!(c.nll > calibration_of(&m2, &v2, &y2).nll);
}

#[test]
fn a_fitted_variance_scale_undoes_a_wrong_width_and_reaches_the_coverage_on_fresh_data() {
    // Intervals twice too wide (σ² × 4) and 40 % too narrow: the fit on one draw finds 1/4 and
    // 1/0.36 (its sampling error at n = 20 000 is about 2 %), and scaled that way a second draw
    // (another seed) covers 90 %.
    for (width, want) in [(2.0f32, 0.25f64), (0.6, 1.0 / 0.36)] {
        let (mean, var, y) = gaussian_targets(20_000, width);
        let c = fit_variance_scale(&mean, &var, &y, 0.9);
        assert!(
            (c / want - 1.0).abs() < 0.05,
            "width {width}: c = {c}, want {want}"
        );
        let mut rng = ChaCha8Rng::seed_from_u64(99);
        let fresh: Vec<f32> = mean
            .iter()
            .zip(&var)
            .map(|(&m, &v)| {
                let e: f32 = StandardNormal.sample(&mut rng);
                m + (v.sqrt() / width) * e
            })
            .collect();
        let scaled: Vec<f32> = var.iter().map(|&v| v * c as f32).collect();
        let before = calibration_of(&mean, &var, &fresh).coverage_90;
        let after = calibration_of(&mean, &scaled, &fresh).coverage_90;
        assert!(
            (after - 0.9).abs() < 0.01,
            "width {width}: {before} -> {after}"
        );
        assert!((before - 0.9).abs() > 0.05, "width {width}: {before}");
    }
    // Exact on a small set: the 9th of ten squared z-values over 1.645².
    let z: Vec<f32> = (1..=10).map(|k| k as f32).collect();
    let c = fit_variance_scale(&[0.0; 10], &[1.0; 10], &z, 0.9);
    let z90 = normal_quantile(0.95);
    assert!((c - 81.0 / (z90 * z90)).abs() < 1e-9, "{c}");
}
