//! The two 1-D toy problems of the uncertainty example and tests, and their uncertainty metrics.
//!
//! 1. [`Problem::Cubic`], the deep-ensembles toy problem (Hernández-Lobato & Adams 2015,
//!    Lakshminarayanan et al. 2017): `x ~ U[−4, 4]`, `y = x³ + ε`, `ε ~ N(0, 3²)`, evaluated on
//!    `[−6, 6]`.
//! 2. [`Problem::Sine`], a heteroscedastic sine with a gap: `y = sin x + ε`, `σ(x) = 0.05 + 0.2 |x|`,
//!    `x` uniform on `[−3, 3]` without `[0.5, 1.5]`, evaluated on `[−5, 5]`.

use rand::{Rng, RngExt};
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use wary_nn::Tensor;

use crate::calibration::{Calibration, calibration};
use crate::moments::Prediction;

/// A 1-D regression problem with known mean and noise.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Problem {
    /// `y = x³ + N(0, 3²)`, `x ~ U[−4, 4]`.
    Cubic,
    /// `y = sin x + N(0, (0.05 + 0.2|x|)²)`, `x ~ U([−3, 3] \ [0.5, 1.5])`.
    Sine,
}

impl Problem {
    /// A short name (`cubic`, `sine`).
    pub fn name(self) -> &'static str {
        match self {
            Problem::Cubic => "cubic",
            Problem::Sine => "sine",
        }
    }

    /// The range the training inputs are drawn from.
    pub fn train_range(self) -> (f32, f32) {
        match self {
            Problem::Cubic => (-4.0, 4.0),
            Problem::Sine => (-3.0, 3.0),
        }
    }

    /// The gap without training data inside the training range, if any.
    pub fn gap(self) -> Option<(f32, f32)> {
        match self {
            Problem::Cubic => None,
            Problem::Sine => Some((0.5, 1.5)),
        }
    }

    /// The evaluation range.
    pub fn eval_range(self) -> (f32, f32) {
        match self {
            Problem::Cubic => (-6.0, 6.0),
            Problem::Sine => (-5.0, 5.0),
        }
    }

    /// The noise-free function `E[y | x]`.
    pub fn true_mean(self, x: f32) -> f32 {
        match self {
            Problem::Cubic => x * x * x,
            Problem::Sine => x.sin(),
        }
    }

    /// The noise standard deviation `σ(x)`.
    pub fn true_sigma(self, x: f32) -> f32 {
        match self {
            Problem::Cubic => 3.0,
            Problem::Sine => 0.05 + 0.2 * x.abs(),
        }
    }

    /// Whether `x` is where training data is drawn (inside the range, outside the gap).
    pub fn in_support(self, x: f32) -> bool {
        let (lo, hi) = self.train_range();
        let in_gap = self.gap().is_some_and(|(a, b)| x >= a && x <= b);
        x >= lo && x <= hi && !in_gap
    }

    /// Whether `x` is outside the training range.
    pub fn outside(self, x: f32) -> bool {
        let (lo, hi) = self.train_range();
        x < lo || x > hi
    }

    /// Whether `x` is in the gap.
    pub fn in_gap(self, x: f32) -> bool {
        self.gap().is_some_and(|(a, b)| x >= a && x <= b)
    }

    /// The training-set size of the reference setting (20 for the cubic, 500 for the sine).
    pub fn default_train_size(self) -> usize {
        match self {
            Problem::Cubic => 20,
            Problem::Sine => 500,
        }
    }

    /// `n` samples `(x: [n, 1], y: [n, 1])` with `x` uniform over the support.
    pub fn sample(self, n: usize, rng: &mut (impl Rng + ?Sized)) -> (Tensor, Tensor) {
        let (lo, hi) = self.train_range();
        let mut xs = Vec::with_capacity(n);
        let mut ys = Vec::with_capacity(n);
        while xs.len() < n {
            let x = lo + (hi - lo) * rng.random::<f32>();
            if !self.in_support(x) {
                continue;
            }
            let e: f32 = rng.sample(StandardNormal);
            xs.push(x);
            ys.push(self.true_mean(x) + self.true_sigma(x) * e);
        }
        (Tensor::from_vec(xs, [n, 1]), Tensor::from_vec(ys, [n, 1]))
    }

    /// `n` evenly spaced inputs over the evaluation range, `[n, 1]`.
    pub fn grid(self, n: usize) -> Tensor {
        let (lo, hi) = self.eval_range();
        let step = (hi - lo) / (n.max(2) - 1) as f32;
        Tensor::from_vec((0..n).map(|i| lo + step * i as f32).collect(), [n, 1])
    }
}

/// The metrics of an estimator on a toy problem.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ToyMetrics {
    /// Calibration on held-out data drawn like the training data (in range, outside the gap).
    pub held_out: Calibration,
    /// Mean epistemic std on the grid inside the support.
    pub epistemic_std_in: f64,
    /// Mean epistemic std on the grid outside the training range.
    pub epistemic_std_out: f64,
    /// Mean epistemic std on the grid inside the gap (NaN without a gap).
    pub epistemic_std_gap: f64,
    /// `epistemic_std_out / epistemic_std_in` (NaN when the inside std is zero).
    pub epistemic_out_in: f64,
    /// Mean over the grid inside the support of `|σ_aleatoric(x) − σ(x)| / σ(x)`.
    pub aleatoric_rel_error: f64,
}

/// Metrics of a prediction `grid_pred` on `grid: [G, 1]` (epistemic and aleatoric std against the
/// truth) and `test_pred` on held-out `(test_x, test_y)` (calibration).
///
/// # Panics
/// If the shapes do not fit.
#[track_caller]
pub fn toy_metrics(
    problem: Problem,
    grid: &Tensor,
    grid_pred: &Prediction,
    test_y: &Tensor,
    test_pred: &Prediction,
) -> ToyMetrics {
    assert!(
        grid.cols() == 1 && grid_pred.mean.dims() == [grid.rows(), 1],
        "toy_metrics: grid {:?} and prediction {:?} must be [G, 1]",
        grid.dims(),
        grid_pred.mean.dims()
    );
    let epi = grid_pred.epistemic_std();
    let ale = grid_pred.aleatoric_std();
    let mean_where = |f: &dyn Fn(f32) -> bool, v: &[f32]| {
        let (mut s, mut n) = (0.0f64, 0usize);
        for (&x, &e) in grid.data().iter().zip(v) {
            if f(x) {
                s += e as f64;
                n += 1;
            }
        }
        if n == 0 { f64::NAN } else { s / n as f64 }
    };
    let epi_in = mean_where(&|x| problem.in_support(x), &epi);
    let epi_out = mean_where(&|x| problem.outside(x), &epi);
    let epi_gap = mean_where(&|x| problem.in_gap(x), &epi);
    let rel: Vec<f32> = grid
        .data()
        .iter()
        .zip(&ale)
        .map(|(&x, &a)| (a - problem.true_sigma(x)).abs() / problem.true_sigma(x))
        .collect();
    let aleatoric_rel_error = mean_where(&|x| problem.in_support(x), &rel);
    ToyMetrics {
        held_out: calibration(test_pred, test_y),
        epistemic_std_in: epi_in,
        epistemic_std_out: epi_out,
        epistemic_std_gap: epi_gap,
        epistemic_out_in: if epi_in > 0.0 {
            epi_out / epi_in
        } else {
            f64::NAN
        },
        aleatoric_rel_error,
    }
}
