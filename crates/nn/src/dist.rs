//! Diagonal Gaussian distributions and simple losses as graph computations.

use crate::graph::{Graph, Var};

/// `½ ln(2π)`.
pub const HALF_LN_2PI: f32 = 0.918_938_5;

/// Log-density of a diagonal Gaussian, summed over the action axis.
///
/// `mean: [B, A]`, `log_std: [1, A]` (state-independent) or `[B, A]`, `x: [B, A]` → `[B, 1]`:
/// `Σ_a −½((x−μ)/σ)² − ln σ − ½ ln 2π`.
///
/// # Panics
/// If the shapes do not fit.
#[track_caller]
pub fn gaussian_log_prob(g: &mut Graph, mean: Var, log_std: Var, x: Var) -> Var {
    let a = g.shape(mean).cols();
    let d = g.sub(x, mean);
    let nls = g.neg(log_std);
    let inv_std = g.exp(nls);
    let z = g.mul(d, inv_std);
    let z2 = g.square(z);
    let t = g.mul_scalar(z2, -0.5);
    let t = g.sub(t, log_std);
    let s = g.sum_axis(t, 1);
    g.add_scalar(s, -HALF_LN_2PI * a as f32)
}

/// Entropy of a diagonal Gaussian: `Σ_a ln σ + ½ + ½ ln 2π`.
///
/// `log_std: [R, A]` → `[R, 1]` (R = 1 for a state-independent std).
pub fn gaussian_entropy(g: &mut Graph, log_std: Var) -> Var {
    let a = g.shape(log_std).cols();
    let s = g.sum_axis(log_std, 1);
    g.add_scalar(s, (0.5 + HALF_LN_2PI) * a as f32)
}

/// Mean squared error over all elements: `mean((a − b)²)` → scalar. `b` broadcasts as in
/// [`Graph::sub`].
///
/// # Panics
/// If the shapes do not broadcast.
#[track_caller]
pub fn mse(g: &mut Graph, a: Var, b: Var) -> Var {
    let d = g.sub(a, b);
    let d2 = g.square(d);
    g.mean(d2)
}
