//! The heteroscedastic head and the Gaussian negative log-likelihood of eq. 1.
//!
//! A heteroscedastic network predicts, per output, a mean `ŷ` and `s = log σ²` (the paper's footnote 4:
//! predicting the log-variance is more stable than predicting `σ²`). Its head is simply the last linear
//! layer with `2·O` outputs laid out as `[means (O) | log-variances (O)]`, the layout of the student's
//! height decoder (208 means + 208 log-variances); [`split_head`] cuts it in two.
//!
//! # The clamp on `s`
//! Before use, `s` is clamped to `[LogVarRange::min, LogVarRange::max]` (default `[-10, 10]`, i.e.
//! `σ ∈ [6.7e-3, 148]`). Without it a single well-fitted point drives `s → -∞` and `e^{-s}` overflows,
//! or an outlier drives `s → +∞`. The clamp changes the gradients:
//!
//! - [`ClampKind::Hard`] (default, PyTorch's `clamp`): inside the range the loss and its gradients are
//!   exactly eq. 1; outside it `∂L/∂s = 0`, so a head pushed past a bound receives no gradient through
//!   `s` at all (it can only come back through shared weights), while the mean keeps the gradient
//!   `e^{-s_c}(ŷ − y)` of the clamped variance — the loss behaves as if `σ²` were pinned at the bound.
//! - [`ClampKind::Soft`] (PETS, Chua et al. 2018): `s_c = max − softplus(max − s)`, then
//!   `s_c = min + softplus(s_c − min)`. Smooth, always a non-zero gradient (scaled by the sigmoid of
//!   the distance to the bound), but it slightly biases `s` near the bounds (by at most `ln 2` at the
//!   bound itself, below `0.01` three units inside it).

use serde::{Deserialize, Serialize};
use wary_nn::{Graph, Var};

use crate::error::{Result, config_err};

/// How `s = log σ²` is kept inside its range.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClampKind {
    /// `clamp(s, min, max)`: exact inside, zero gradient outside.
    #[default]
    Hard,
    /// Softplus bounds: smooth, non-zero gradient everywhere, slightly biased near the bounds.
    Soft,
}

/// The documented range of `s = log σ²` and how it is enforced (see the [module docs](self)). The
/// bounds apply in the network's units: an [`crate::Estimator`] standardises its targets by default,
/// so there the default range means `6.7e-3 ≤ σ / std(y) ≤ 148`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LogVarRange {
    /// Lower bound of `s` (default −10: `σ ≥ 6.7e-3`).
    pub min: f32,
    /// Upper bound of `s` (default 10: `σ ≤ 148`).
    pub max: f32,
    /// Hard or soft clamp.
    pub kind: ClampKind,
}

impl Default for LogVarRange {
    fn default() -> Self {
        Self {
            min: -10.0,
            max: 10.0,
            kind: ClampKind::Hard,
        }
    }
}

impl LogVarRange {
    /// Check that the bounds are finite, ordered and small enough for `e^{±s}` in f32.
    ///
    /// # Errors
    /// [`crate::Error::Config`] naming `log_var.min` or `log_var.max`.
    pub fn validate(&self) -> Result<()> {
        if !self.min.is_finite() || self.min < -80.0 {
            return Err(config_err(
                "log_var.min",
                format!("{} must be finite and ≥ -80 (e^-s overflows f32)", self.min),
            ));
        }
        if !self.max.is_finite() || self.max > 80.0 {
            return Err(config_err(
                "log_var.max",
                format!("{} must be finite and ≤ 80 (e^s overflows f32)", self.max),
            ));
        }
        if self.min >= self.max {
            return Err(config_err(
                "log_var.max",
                format!(
                    "{} must be greater than log_var.min = {}",
                    self.max, self.min
                ),
            ));
        }
        Ok(())
    }

    /// The clamped `s` as a graph op (same shape as `s`).
    pub fn apply(&self, g: &mut Graph, s: Var) -> Var {
        match self.kind {
            ClampKind::Hard => g.clamp(s, self.min, self.max),
            ClampKind::Soft => {
                // s_c = max − softplus(max − s); s_c = min + softplus(s_c − min)
                let d = g.rsub_scalar(self.max, s);
                let sp = g.softplus(d);
                let hi = g.rsub_scalar(self.max, sp);
                let e = g.add_scalar(hi, -self.min);
                let sp = g.softplus(e);
                g.add_scalar(sp, self.min)
            }
        }
    }

    /// The clamped value of one `s`, exactly as [`LogVarRange::apply`] computes it.
    #[inline]
    pub fn clamp_value(&self, s: f32) -> f32 {
        match self.kind {
            ClampKind::Hard => s.clamp(self.min, self.max),
            ClampKind::Soft => {
                let hi = self.max - softplus(self.max - s);
                self.min + softplus(hi - self.min)
            }
        }
    }

    /// `σ² = e^{s_c}` of one raw head output `s`.
    #[inline]
    pub fn variance(&self, s: f32) -> f32 {
        self.clamp_value(s).exp()
    }
}

/// PyTorch's softplus (linear above 20), as wary-nn computes it.
#[inline]
fn softplus(x: f32) -> f32 {
    if x > 20.0 {
        x
    } else {
        x.max(0.0) + (-x.abs()).exp().ln_1p()
    }
}

/// Split a heteroscedastic head output `[..., 2·O]` into `(mean, s)`, each `[..., O]` (means first).
///
/// # Panics
/// If the last axis of `head` is not `2·outputs`.
#[track_caller]
pub fn split_head(g: &mut Graph, head: Var, outputs: usize) -> (Var, Var) {
    let sh = g.shape(head);
    assert_eq!(
        sh.cols(),
        2 * outputs,
        "split_head: head output {sh:?} does not end in 2·O = {} for O = {outputs} outputs",
        2 * outputs
    );
    (g.slice(head, 0, outputs), g.slice(head, outputs, outputs))
}

/// The Gaussian negative log-likelihood of eq. 1, as a differentiable graph computation:
///
/// `L = mean_i( ½ e^{-s_i} (ŷ_i − y_i)² + ½ s_i )`, with `s_i` clamped by `range` (see the
/// [module docs](self) for the clamp's effect on the gradients).
///
/// `mean`, `log_var` and `target` all have the same shape (any rank); the mean runs over every element
/// (batch and outputs), which is PyTorch's `GaussianNLLLoss(full=False, reduction="mean")` with
/// `var = e^s` (that loss clamps `var` below at `eps = 1e-6`, i.e. `s ≥ −13.8`; ours clamps `s`). The
/// constant `½ ln 2π` is left out, as in eq. 1; [`crate::calibration()`] reports the full NLL.
///
/// # Panics
/// If the three shapes differ.
#[track_caller]
pub fn gaussian_nll(
    g: &mut Graph,
    mean: Var,
    log_var: Var,
    target: Var,
    range: &LogVarRange,
) -> Var {
    let (sm, ss, st) = (g.shape(mean), g.shape(log_var), g.shape(target));
    assert!(
        sm == ss && sm == st,
        "gaussian_nll: mean {sm:?}, log_var {ss:?} and target {st:?} must have the same shape"
    );
    // eq. 1: L = mean(½ e^{-s} (ŷ − y)² + ½ s)
    let s = range.apply(g, log_var);
    let d = g.sub(mean, target);
    let d2 = g.square(d);
    let ns = g.neg(s);
    let inv_var = g.exp(ns);
    let t = g.mul(d2, inv_var);
    let t = g.add(t, s);
    let l = g.mean(t);
    g.mul_scalar(l, 0.5)
}
