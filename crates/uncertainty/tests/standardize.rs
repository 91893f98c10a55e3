//! Raw-unit data: the estimator standardises inputs and targets by default (statistics of the first
//! fit, kept in its checkpoint) and predicts in the original units; `standardize = false` trains on
//! raw values; MC dropout on the MSE head fits a noise variance after training; bad data and bad
//! combinations are errors that name what is wrong.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use wary_nn::{Tape, Tensor};
use wary_uncertainty::toy::Problem;
use wary_uncertainty::{
    Error, Estimator, EstimatorConfig, McDropout, Prediction, TrainConfig, calibration, predict,
};

fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

fn small(cfg: EstimatorConfig) -> EstimatorConfig {
    EstimatorConfig {
        hidden: vec![50, 50],
        ..cfg
    }
}

/// 500 full-batch Adam steps at 1e-3 (the usual protocol on the cubic's 20 points).
fn protocol() -> TrainConfig {
    TrainConfig {
        steps: 500,
        lr: 1e-3,
        ..TrainConfig::default()
    }
}

/// Held-out RMSE, NLL and 90 % coverage of `cfg` on the cubic (20 training points, the protocol).
fn cubic_metrics(cfg: EstimatorConfig, seed: u64) -> (f64, f64, f64) {
    let (x, y) = Problem::Cubic.sample(20, &mut rng(seed));
    let (tx, ty) = Problem::Cubic.sample(1000, &mut rng(seed + 1));
    let mut est = Estimator::new(cfg, &mut rng(seed + 2)).unwrap();
    est.fit(&x, &y, &protocol(), &mut rng(seed + 3)).unwrap();
    let c = calibration(&est.predict(&tx, &mut rng(seed + 5)), &ty);
    (c.rmse, c.nll, c.coverage_90)
}

/// The cubic's y spans ±64: on raw values the usual protocol (500 steps at 1e-3) leaves the mean far
/// from the data (RMSE above 20 on every seed tried), standardised it fits it (RMSE near σ = 3).
#[test]
fn raw_unit_cubic_is_standardized_by_default_and_then_fits_the_mean() {
    assert!(EstimatorConfig::default().standardize);
    // heteroscedastic heads: the NLL's gradient on the mean is scaled by 1/σ², which keeps raw-unit
    // training slow (an MSE head on raw values gets there faster, RMSE ≈ 6)
    for cfg in [
        EstimatorConfig::ensemble(3),
        EstimatorConfig::heteroscedastic(),
    ] {
        let cfg = small(cfg);
        let (rmse, _, _) = cubic_metrics(cfg.clone(), 10);
        let (raw_rmse, _, _) = cubic_metrics(
            EstimatorConfig {
                standardize: false,
                ..cfg.clone()
            },
            10,
        );
        eprintln!(
            "{:?}: RMSE {rmse:.2} standardised, {raw_rmse:.2} raw",
            cfg.method()
        );
        assert!(
            rmse < 6.0,
            "{:?} standardised cubic RMSE {rmse}",
            cfg.method()
        );
        assert!(
            raw_rmse > 2.0 * rmse,
            "{:?}: raw-unit RMSE {raw_rmse} against standardised {rmse}",
            cfg.method()
        );
    }
}

/// MC dropout on the cubic with either head, the usual protocol: the MSE head with the fitted noise
/// variance is calibrated (NLL near the σ = 3 optimum of 2.52, 90 % coverage near 0.9) on every
/// seed tried; the heteroscedastic head fits its variance to the 20 points, which on some seeds makes
/// it overconfident (the example reports both over seeds), so only its sanity is checked here.
#[test]
fn cubic_mc_dropout_with_the_mse_head_and_fitted_noise_is_calibrated() {
    for seed in [10, 20] {
        let (_, nll, cov) = cubic_metrics(small(EstimatorConfig::mc_dropout_mse(0.1, 20)), seed);
        eprintln!("seed {seed}, MSE head + fitted noise: NLL {nll:.2}, 90 % coverage {cov:.2}");
        assert!(nll < 3.5, "MSE head, seed {seed}: NLL {nll}");
        assert!(
            (0.8..=0.99).contains(&cov),
            "MSE head, seed {seed}: 90 % coverage {cov}"
        );
        let (rmse, het_nll, het_cov) =
            cubic_metrics(small(EstimatorConfig::mc_dropout(0.1, 20)), seed);
        eprintln!(
            "seed {seed}, heteroscedastic head: NLL {het_nll:.2}, 90 % coverage {het_cov:.2}"
        );
        assert!(
            het_nll.is_finite() && rmse < 6.0,
            "heteroscedastic head, seed {seed}: NLL {het_nll}, RMSE {rmse}"
        );
    }
}

#[test]
fn statistics_come_from_the_first_fit_and_stay() {
    let x = Tensor::from_vec(vec![1.0, 10.0, 3.0, 10.0, 5.0, 10.0], [3, 2]);
    let y = Tensor::from_vec(vec![100.0, 200.0, 300.0], [3, 1]);
    let cfg = EstimatorConfig {
        inputs: 2,
        hidden: vec![8],
        ..EstimatorConfig::heteroscedastic()
    };
    let mut est = Estimator::new(cfg, &mut rng(0)).unwrap();
    assert!(est.standardization().is_none());
    let train = TrainConfig {
        steps: 2,
        ..TrainConfig::default()
    };
    est.fit(&x, &y, &train, &mut rng(1)).unwrap();
    let s = est.standardization().unwrap().clone();
    assert_eq!(s.x_mean, vec![3.0, 10.0]);
    // population std of 1, 3, 5; the constant column is only centred (std 1)
    assert!(
        (s.x_std[0] - (8.0f32 / 3.0).sqrt()).abs() < 1e-6,
        "{:?}",
        s.x_std
    );
    assert_eq!(s.x_std[1], 1.0);
    assert_eq!(s.y_mean, vec![200.0]);
    assert!((s.y_std[0] - (20_000.0f32 / 3.0).sqrt()).abs() < 1e-3);
    // a second fit on other data keeps the statistics the network was trained with
    let y2 = Tensor::from_vec(vec![0.0, 1.0, 2.0], [3, 1]);
    est.fit(&x, &y2, &train, &mut rng(2)).unwrap();
    assert_eq!(est.standardization(), Some(&s));
}

/// `Estimator::predict` against the network run by hand on standardised inputs, mapped back.
#[test]
fn standardized_predictions_are_the_network_outputs_in_original_units() {
    for cfg in [
        EstimatorConfig::ensemble_mc_dropout(3, 4, 0.1),
        EstimatorConfig::mc_dropout_mse(0.1, 4),
    ] {
        let cfg = small(cfg);
        let (x, y) = Problem::Cubic.sample(40, &mut rng(1));
        let mut est = Estimator::new(cfg.clone(), &mut rng(2)).unwrap();
        est.fit(&x, &y, &protocol(), &mut rng(3)).unwrap();
        let s = est.standardization().unwrap().clone();
        let noise = est.noise_variance().unwrap_or(vec![0.0]);
        let grid = Problem::Cubic.grid(31);
        let got = est.predict(&grid, &mut rng(4));
        let raw: Prediction = predict(
            &est.net,
            &est.store,
            &mut Tape::new(),
            &s.inputs(&grid),
            McDropout {
                passes: cfg.passes,
                p: cfg.dropout,
                sharing: cfg.mask_sharing,
            },
            &mut rng(4),
        );
        let (ym, ys) = (s.y_mean[0], s.y_std[0]);
        for i in 0..31 {
            let close = |a: f32, b: f32| (a - b).abs() <= 1e-5 * b.abs().max(1.0);
            let m = raw.mean.data()[i] * ys + ym;
            let e = raw.epistemic.data()[i] * ys * ys;
            let a = raw.aleatoric.data()[i] * ys * ys + noise[0];
            assert!(close(got.mean.data()[i], m), "{:?} mean {i}", cfg.method());
            assert!(close(got.epistemic.data()[i], e), "epistemic {i}");
            assert!(close(got.aleatoric.data()[i], a), "aleatoric {i}");
            assert_eq!(
                got.total.data()[i],
                got.epistemic.data()[i] + got.aleatoric.data()[i],
                "eq. 3 in original units"
            );
        }
    }
}

#[test]
fn standardize_off_trains_and_predicts_on_raw_values() {
    let cfg = small(EstimatorConfig {
        standardize: false,
        ..EstimatorConfig::ensemble(2)
    });
    let (x, y) = Problem::Sine.sample(50, &mut rng(1));
    let mut est = Estimator::new(cfg.clone(), &mut rng(2)).unwrap();
    est.fit(&x, &y, &protocol(), &mut rng(3)).unwrap();
    assert!(est.standardization().is_none());
    let got = est.predict(&x, &mut rng(4));
    let raw = predict(
        &est.net,
        &est.store,
        &mut Tape::new(),
        &x,
        cfg.mc(),
        &mut rng(4),
    );
    assert_eq!(got, raw);
}

#[test]
fn checkpoint_keeps_statistics_noise_variance_and_predictions() {
    let dir = std::env::temp_dir().join(format!("wary-unc-ckpt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("est.safetensors");
    let cfg = small(EstimatorConfig::mc_dropout_mse(0.1, 8));
    let (x, y) = Problem::Cubic.sample(30, &mut rng(1));
    let mut est = Estimator::new(cfg, &mut rng(2)).unwrap();
    est.fit(&x, &y, &protocol(), &mut rng(3)).unwrap();
    est.save(&path).unwrap();
    let mut back = Estimator::load(&path).unwrap();
    assert_eq!(back.config(), est.config());
    assert_eq!(back.standardization(), est.standardization());
    assert_eq!(back.noise_variance(), est.noise_variance());
    let grid = Problem::Cubic.grid(21);
    assert_eq!(
        back.predict(&grid, &mut rng(5)),
        est.predict(&grid, &mut rng(5))
    );
    // training continues from the stored optimizer state exactly as it would have
    let train = TrainConfig {
        steps: 3,
        ..protocol()
    };
    est.fit(&x, &y, &train, &mut rng(6)).unwrap();
    back.fit(&x, &y, &train, &mut rng(6)).unwrap();
    assert_eq!(
        back.predict(&grid, &mut rng(7)),
        est.predict(&grid, &mut rng(7))
    );
    // a damaged statistic is an error naming it
    let mut ck = est.to_checkpoint().unwrap();
    ck.insert(
        "standardization.y_std",
        Tensor::from_vec(vec![1.0, 2.0], [2]),
    );
    let e = Estimator::from_checkpoint(&ck)
        .err()
        .expect("bad shape accepted");
    assert!(e.to_string().contains("standardization.y_std"), "{e}");
    ck.insert("standardization.y_std", Tensor::from_vec(vec![0.0], [1]));
    let e = Estimator::from_checkpoint(&ck)
        .err()
        .expect("zero std accepted");
    assert!(e.to_string().contains("standardization.y_std"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn mc_dropout_mse_head_fits_the_noise_variance_after_training() {
    // σ = 3 on the cubic: with 200 points the fitted variance is near 9
    let cfg = small(EstimatorConfig::mc_dropout_mse(0.1, 20));
    assert!(!cfg.heteroscedastic && cfg.fit_noise);
    let (x, y) = Problem::Cubic.sample(200, &mut rng(1));
    let mut est = Estimator::new(cfg, &mut rng(2)).unwrap();
    let train = TrainConfig {
        steps: 1500,
        lr: 3e-3,
        ..TrainConfig::default()
    };
    est.fit(&x, &y, &train, &mut rng(3)).unwrap();
    let noise = est
        .noise_variance()
        .expect("fit_noise fits a noise variance")[0];
    assert!(
        (5.0..=14.0).contains(&noise),
        "noise variance {noise}, true 9"
    );
    let (tx, ty) = Problem::Cubic.sample(1000, &mut rng(4));
    let p = est.predict(&tx, &mut rng(5));
    assert!(
        p.aleatoric
            .data()
            .iter()
            .all(|&a| (a - noise).abs() <= 1e-4 * noise)
    );
    let cal = calibration(&p, &ty);
    assert!(
        (0.8..=0.98).contains(&cal.coverage_90),
        "90 % coverage {}",
        cal.coverage_90
    );
    // refitting on held-out data replaces it
    let held = est.fit_noise_variance(&tx, &ty, &mut rng(6)).unwrap()[0];
    assert!(
        (5.0..=14.0).contains(&held),
        "held-out noise variance {held}"
    );
    assert_eq!(est.noise_variance(), Some(vec![held]));
    // the heteroscedastic MC-dropout head predicts its own and fits none
    let het = EstimatorConfig::mc_dropout(0.1, 20);
    assert!(het.heteroscedastic && !het.fit_noise);
    let mut est = Estimator::new(small(het), &mut rng(2)).unwrap();
    est.fit(&x, &y, &protocol(), &mut rng(3)).unwrap();
    assert_eq!(est.noise_variance(), None);
    match est.fit_noise_variance(&x, &y, &mut rng(4)) {
        Err(Error::Config { field, .. }) => assert_eq!(field, "heteroscedastic"),
        other => panic!("fit_noise_variance on a heteroscedastic head: {other:?}"),
    }
}

#[test]
fn bad_data_and_bad_combinations_are_errors_naming_them() {
    let bad = EstimatorConfig {
        fit_noise: true,
        ..EstimatorConfig::mc_dropout(0.1, 4)
    };
    match bad.validate() {
        Err(Error::Config { field, .. }) => assert_eq!(field, "fit_noise"),
        other => panic!("fit_noise with a variance head: {other:?}"),
    }
    let cfg = EstimatorConfig::from_toml_str(
        "standardize = false\nheteroscedastic = false\nfit_noise = true\nmembers = 1\npasses = 4\n",
    )
    .unwrap();
    assert!(!cfg.standardize && cfg.fit_noise);
    let mut est = Estimator::new(small(EstimatorConfig::heteroscedastic()), &mut rng(0)).unwrap();
    let x = Tensor::from_vec(vec![0.0, 1.0, 2.0, 3.0, 4.0], [5, 1]);
    let mut y = Tensor::from_vec(vec![0.0, 1.0, 2.0, f32::NAN, 4.0], [5, 1]);
    let train = TrainConfig {
        steps: 2,
        ..TrainConfig::default()
    };
    match est.fit(&x, &y, &train, &mut rng(1)) {
        Err(Error::Data(m)) => assert!(m.contains("y[3, 0]"), "{m}"),
        other => panic!("NaN target: {other:?}"),
    }
    y.data_mut()[3] = f32::INFINITY;
    assert!(matches!(
        est.fit(&x, &y, &train, &mut rng(1)),
        Err(Error::Data(_))
    ));
    let empty = Tensor::zeros([0, 1]);
    assert!(matches!(
        est.fit(&empty, &empty, &train, &mut rng(1)),
        Err(Error::Data(_))
    ));
    // nothing was fitted from the bad data
    assert!(est.standardization().is_none());
}
