//! # wary-uncertainty
//!
//! Uncertainty estimation for any regression network built on `wary-nn`: the paper's §2.2 made
//! reusable. Heteroscedastic heads trained with the Gaussian negative log-likelihood (eq. 1), Monte Carlo
//! dropout and deep ensembles run as one batched computation, the combination of their `M` passes into
//! mean, model (epistemic) and data (aleatoric) variance (eq. 2–3), and calibration metrics.
//!
//! Dependency arrows: `wary-uncertainty -> wary-nn` only.
//!
//! ## Quick start
//!
//! ```
//! use rand::SeedableRng;
//! use rand_chacha::ChaCha8Rng;
//! use wary_uncertainty::toy::Problem;
//! use wary_uncertainty::{Estimator, EstimatorConfig, TrainConfig, calibration};
//!
//! let mut rng = ChaCha8Rng::seed_from_u64(0);
//! let (x, y) = Problem::Sine.sample(200, &mut rng);
//! // 3 members × 4 MC-dropout passes with heteroscedastic heads, on a small MLP
//! let cfg = EstimatorConfig { hidden: vec![32, 32], ..EstimatorConfig::ensemble_mc_dropout(3, 4, 0.1) };
//! cfg.validate()?;
//! let mut est = Estimator::new(cfg, &mut rng)?;
//! let train = TrainConfig { steps: 300, lr: 3e-3, ..TrainConfig::default() };
//! let losses = est.fit(&x, &y, &train, &mut rng)?;
//! assert!(losses[losses.len() - 1] < losses[0]);
//!
//! let pred = est.predict(&x, &mut rng); // every field [200, 1]
//! for i in 0..pred.total.numel() {
//!     // eq. 3: total = epistemic + aleatoric
//!     assert_eq!(pred.total.data()[i], pred.epistemic.data()[i] + pred.aleatoric.data()[i]);
//! }
//! let cal = calibration(&pred, &y);
//! assert!(cal.rmse < 1.0 && cal.nll.is_finite());
//! # Ok::<(), wary_uncertainty::Error>(())
//! ```
//!
//! ## Features
//! - [`nll`]: the heteroscedastic head layout (`[means | log σ²]`, [`split_head`]) and the Gaussian NLL
//!   of eq. 1 ([`gaussian_nll`]) as a differentiable graph computation, with `s = log σ²` clamped to a
//!   documented range ([`LogVarRange`], hard or soft clamp, gradient effect documented); golden-tested
//!   against PyTorch's `GaussianNLLLoss(full=False)` and gradient-checked.
//! - [`mc_dropout`]: `D` dropout passes as one forward over the pass-major tiled batch `[D·B]`
//!   ([`tile_passes`]) with seeded masks ([`PassDropout::sample`]), or variational masks fixed per
//!   trajectory for recurrent use ([`VariationalMasks`], [`PassDropout::variational`]).
//! - [`ensemble`]: `K` members as stacked weights (`wary_nn::EnsembleMlp`, one batched product per
//!   layer), independent initialisation, bootstrap resampling, every member trained in one step on its
//!   own rows ([`ensemble::member_rows`]).
//! - [`moments`]: eq. 2–3 over `M = K·D` passes ([`combine`], [`combine_into`] without allocation,
//!   [`Welford`] for streaming passes) with a stable two-pass reduction, never `E[y²] − E[y]²`.
//! - [`estimator`]: one API ([`PassModel`], [`predict`], [`Estimator`] with [`EstimatorConfig`])
//!   returning a [`Prediction`] (mean, epistemic, aleatoric, total per output) for heteroscedastic only,
//!   MC dropout (on a heteroscedastic head, or on the MSE head with a noise variance fitted after
//!   training: [`EstimatorConfig::mc_dropout_mse`]), ensembles or ensemble × MC dropout; serde configs
//!   with `deny_unknown_fields` and a `validate()` that names the bad field.
//! - Raw-unit data: [`Estimator`] standardises inputs and targets by default ([`Standardization`],
//!   computed on the first `fit`, stored with the model and in its checkpoint, [`Estimator::save`] /
//!   [`Estimator::load`]) and predicts in the original units; `standardize = false` turns it off.
//! - [`calibration`](mod@calibration): Gaussian NLL, RMSE, coverage of the central 50/90/95 %
//!   intervals, the regression calibration curve with its ECE, and sharpness.
//! - [`toy`]: the cubic and heteroscedastic-sine toy problems and their uncertainty metrics
//!   (`cargo run --release --example uncertainty_toy`).
//!
//! ## Limitations
//! - Gaussian, diagonal predictive distributions only: no correlations between outputs, no
//!   mixture for multi-modal targets. The ensemble's predictive distribution is moment-matched to one
//!   Gaussian (eq. 3), not a mixture, so intervals of multi-modal ensembles are approximate.
//! - MC dropout samples masks per element in the batched pass; per-trajectory masks
//!   ([`VariationalMasks`]) are the caller's to reset at episode boundaries. Dropout is applied after
//!   hidden activations only (not on inputs or recurrent weights).
//! - [`RegressionNet`] is an MLP ensemble; other architectures (the student's GRU) implement
//!   [`PassModel`] themselves and reuse [`predict`], [`combine`] and [`gaussian_nll`].
//! - The epistemic variance of MC dropout depends on `p` and is not calibrated by itself; the
//!   calibration metrics measure the total. Epistemic estimates from small ensembles (K = 5) are noisy.
//! - The variance is the population (1/M) variance of eq. 3, biased low by `(M − 1)/M` for small M.
//! - f32 throughout (metrics in f64); CPU only.

pub mod calibration;
pub mod ensemble;
mod error;
pub mod estimator;
pub mod mc_dropout;
pub mod moments;
pub mod nll;
pub mod toy;

pub use calibration::{Calibration, calibration};
pub use error::{Error, Result};
pub use estimator::{
    Estimator, EstimatorConfig, Method, PassModel, RegressionNet, Standardization, TrainConfig,
    predict, predict_into,
};
pub use mc_dropout::{MaskSharing, McDropout, PassDropout, VariationalMasks, tile_passes};
pub use moments::{PassLayout, Prediction, Welford, combine, combine_into};
pub use nll::{ClampKind, LogVarRange, gaussian_nll, split_head};
