//! The one finite-difference gradient checker every crate uses.
//!
//! It compares the tape's gradients with central differences `(L(θ+h) − L(θ−h)) / 2h` (evaluated in
//! f32, differenced and compared in f64) for every differentiable input and every parameter.

use crate::Tensor;
use crate::graph::{Graph, Tape, Var};
use crate::params::{Grads, ParamStore};

/// Tolerances of [`check_gradients`].
#[derive(Clone, Copy, Debug)]
pub struct GradCheck {
    /// Finite-difference step.
    pub step: f64,
    /// Relative tolerance.
    pub rtol: f64,
    /// Absolute tolerance.
    pub atol: f64,
    /// At most this many elements are checked per tensor (evenly spaced), to keep big layers cheap.
    pub max_per_tensor: usize,
}

impl Default for GradCheck {
    fn default() -> Self {
        Self {
            step: 1e-2,
            rtol: 2e-2,
            atol: 2e-3,
            max_per_tensor: 64,
        }
    }
}

/// A gradient that disagrees with its finite difference.
#[derive(Clone, Debug, PartialEq)]
pub struct GradMismatch {
    /// `input {i}` or the parameter name.
    pub what: String,
    /// Flat element index.
    pub index: usize,
    /// The tape's gradient.
    pub analytic: f64,
    /// The central difference.
    pub numeric: f64,
}

impl std::fmt::Display for GradMismatch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "gradient of {}[{}]: analytic {:.6e}, finite difference {:.6e}",
            self.what, self.index, self.analytic, self.numeric
        )
    }
}

fn close(a: f64, n: f64, c: &GradCheck) -> bool {
    (a - n).abs() <= c.atol + c.rtol * a.abs().max(n.abs())
}

fn indices(n: usize, max: usize) -> impl Iterator<Item = usize> {
    let stride = n.div_ceil(max.max(1)).max(1);
    (0..n).step_by(stride)
}

/// Check the gradients of the scalar `f(g, inputs)` with respect to each input tensor and each
/// parameter of `store`. `f` must be deterministic (use explicit dropout masks).
///
/// Returns every mismatch (empty when all gradients agree).
///
/// # Panics
/// If `f` does not return a single-element node.
pub fn check_gradients(
    store: &mut ParamStore,
    inputs: &[Tensor],
    cfg: GradCheck,
    f: impl Fn(&mut Graph, &[Var]) -> Var,
) -> Vec<GradMismatch> {
    let mut tape = Tape::new();
    let mut grads = Grads::zeros_like(store);
    let (input_grads, param_grads) = {
        let mut g = tape.graph(store);
        let vars: Vec<Var> = inputs.iter().map(|t| g.leaf(t)).collect();
        let loss = f(&mut g, &vars);
        g.backward(loss, &mut grads);
        let ig: Vec<Vec<f32>> = vars.iter().map(|&v| g.grad(v).to_vec()).collect();
        (ig, grads.clone())
    };
    let eval = |tape: &mut Tape, store: &ParamStore, inputs: &[Tensor]| -> f64 {
        let mut g = tape.no_grad(store);
        let vars: Vec<Var> = inputs.iter().map(|t| g.input(t)).collect();
        let loss = f(&mut g, &vars);
        g.scalar(loss) as f64
    };
    let mut bad = Vec::new();
    let mut xs = inputs.to_vec();
    for i in 0..xs.len() {
        for j in indices(xs[i].numel(), cfg.max_per_tensor) {
            let x0 = xs[i].data()[j];
            xs[i].data_mut()[j] = (x0 as f64 + cfg.step) as f32;
            let lp = eval(&mut tape, store, &xs);
            xs[i].data_mut()[j] = (x0 as f64 - cfg.step) as f32;
            let lm = eval(&mut tape, store, &xs);
            xs[i].data_mut()[j] = x0;
            let numeric = (lp - lm) / (2.0 * cfg.step);
            let analytic = input_grads[i][j] as f64;
            if !close(analytic, numeric, &cfg) {
                bad.push(GradMismatch {
                    what: format!("input {i}"),
                    index: j,
                    analytic,
                    numeric,
                });
            }
        }
    }
    let ids: Vec<_> = store.ids().collect();
    for id in ids {
        let name = store.name(id).to_string();
        for j in indices(store.get(id).numel(), cfg.max_per_tensor) {
            let p0 = store.get(id).data()[j];
            store.get_mut(id).data_mut()[j] = (p0 as f64 + cfg.step) as f32;
            let lp = eval(&mut tape, store, &xs);
            store.get_mut(id).data_mut()[j] = (p0 as f64 - cfg.step) as f32;
            let lm = eval(&mut tape, store, &xs);
            store.get_mut(id).data_mut()[j] = p0;
            let numeric = (lp - lm) / (2.0 * cfg.step);
            let analytic = param_grads.get(id).data()[j] as f64;
            if !close(analytic, numeric, &cfg) {
                bad.push(GradMismatch {
                    what: name.clone(),
                    index: j,
                    analytic,
                    numeric,
                });
            }
        }
    }
    bad
}

/// [`check_gradients`] that panics with the mismatches, for tests.
///
/// # Panics
/// If any gradient disagrees with its finite difference.
#[track_caller]
pub fn assert_gradients(
    store: &mut ParamStore,
    inputs: &[Tensor],
    cfg: GradCheck,
    f: impl Fn(&mut Graph, &[Var]) -> Var,
) {
    let bad = check_gradients(store, inputs, cfg, f);
    if !bad.is_empty() {
        let lines: Vec<String> = bad.iter().take(10).map(|m| m.to_string()).collect();
        panic!("{} gradient mismatches:\n{}", bad.len(), lines.join("\n"));
    }
}
