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
//! - Filled in by the uncertainty issue; this crate currently only fixes its place in the workspace.
