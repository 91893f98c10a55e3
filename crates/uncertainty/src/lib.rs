//! # wary-uncertainty
//!
//! Uncertainty estimation for any regression network built on `wary-nn`: the paper's §2.2 made
//! reusable. Heteroscedastic heads trained with the Gaussian negative log-likelihood (eq. 1), Monte Carlo
//! dropout and deep ensembles run as one batched computation, the combination of their `M` passes into
//! mean, model (epistemic) and data (aleatoric) variance (eq. 2–3), and calibration metrics.
//!
//! Dependency arrows: `wary-uncertainty -> wary-nn` only.
//!
//! ## Limitations
//! - Filled in below.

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
    Estimator, EstimatorConfig, Method, PassModel, RegressionNet, TrainConfig, predict,
    predict_into,
};
pub use mc_dropout::{PassDropout, VariationalMasks, tile_passes};
pub use moments::{PassLayout, Prediction, Welford, combine, combine_into};
pub use nll::{ClampKind, LogVarRange, gaussian_nll, split_head};
