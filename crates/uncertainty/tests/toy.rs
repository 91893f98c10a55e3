//! The toy problems of the issue at a small size with fixed seeds: the epistemic std outside the
//! training range is at least twice the one inside it (both problems), the aleatoric σ recovers the
//! sine's σ(x) within 25 % on the training range, and the held-out 90 % coverage of the sine is in
//! [0.85, 0.97].

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use wary_uncertainty::toy::{Problem, ToyMetrics, toy_metrics};
use wary_uncertainty::{Estimator, EstimatorConfig, TrainConfig};

fn run(problem: Problem, cfg: EstimatorConfig, n: usize, train: TrainConfig) -> ToyMetrics {
    let s = |i: u64| ChaCha8Rng::seed_from_u64(100 + i);
    let (x, y) = problem.sample(n, &mut s(1));
    let (tx, ty) = problem.sample(1000, &mut s(2));
    let mut est = Estimator::new(cfg, &mut s(3)).unwrap();
    est.fit(&x, &y, &train, &mut s(4)).unwrap();
    let grid = problem.grid(121);
    let gp = est.predict(&grid, &mut s(5));
    let tp = est.predict(&tx, &mut s(6));
    toy_metrics(problem, &grid, &gp, &ty, &tp)
}

fn small(cfg: EstimatorConfig) -> EstimatorConfig {
    EstimatorConfig {
        hidden: vec![50, 50],
        ..cfg
    }
}

#[test]
fn cubic_ensemble_is_more_uncertain_outside_the_data() {
    let m = run(
        Problem::Cubic,
        small(EstimatorConfig::ensemble(5)),
        20,
        TrainConfig {
            steps: 1500,
            lr: 3e-3,
            ..TrainConfig::default()
        },
    );
    eprintln!("{m:#?}");
    assert!(
        m.epistemic_out_in >= 2.0,
        "epistemic std out/in {}",
        m.epistemic_out_in
    );
}

#[test]
fn sine_ensemble_recovers_sigma_covers_and_knows_where_data_ends() {
    let m = run(
        Problem::Sine,
        small(EstimatorConfig::ensemble(5)),
        300,
        TrainConfig {
            steps: 1500,
            lr: 3e-3,
            ..TrainConfig::default()
        },
    );
    eprintln!("{m:#?}");
    assert!(
        m.epistemic_out_in >= 2.0,
        "epistemic std out/in {}",
        m.epistemic_out_in
    );
    assert!(
        m.aleatoric_rel_error <= 0.25,
        "aleatoric σ relative error {}",
        m.aleatoric_rel_error
    );
    let c = m.held_out.coverage_90;
    assert!((0.85..=0.97).contains(&c), "90 % coverage {c}");
}
