//! Special values and numerically delicate gradients: every elementwise op on NaN and ±inf (forward
//! and backward, as PyTorch), ELU's gradient far below zero, clamp's gradient at its bounds and Adam's
//! bias corrections.

use wary_nn::*;

const NAN: f32 = f32::NAN;
const INF: f32 = f32::INFINITY;

/// `a` and `b` are the same value, NaN included (and the same sign for infinities and zeros aside).
fn same(a: f32, b: f32) -> bool {
    (a.is_nan() && b.is_nan()) || a == b
}

fn check(what: &str, got: &[f32], want: &[f32], input: &[f32]) {
    for ((&g, &w), &x) in got.iter().zip(want).zip(input) {
        assert!(same(g, w), "{what} at {x}: got {g}, want {w}");
    }
}

/// `f` on the leaf `xs`: its values and `d sum(f(x)) / dx`.
fn run_unary(xs: &[f32], f: &dyn Fn(&mut Graph, Var) -> Var) -> (Vec<f32>, Vec<f32>) {
    let store = ParamStore::new();
    let mut tape = Tape::new();
    let mut grads = Grads::zeros_like(&store);
    let mut g = tape.graph(&store);
    let x = g.leaf(&Tensor::from_vec(xs.to_vec(), [xs.len(), 1]));
    let y = f(&mut g, x);
    let l = g.sum(y);
    g.backward(l, &mut grads);
    (g.value(y).to_vec(), g.grad(x).to_vec())
}

/// `f` through the fused `linear_act` node (weight 1, no bias): values and input gradient.
fn run_fused(xs: &[f32], f: Unary) -> (Vec<f32>, Vec<f32>) {
    let mut store = ParamStore::new();
    let w = store.add("w", Tensor::from_vec(vec![1.0], [1, 1]));
    let mut tape = Tape::new();
    let mut grads = Grads::zeros_like(&store);
    let mut g = tape.graph(&store);
    let x = g.leaf(&Tensor::from_vec(xs.to_vec(), [xs.len(), 1]));
    let wv = g.param(w);
    let y = g.linear_act(x, wv, None, f);
    let l = g.sum(y);
    g.backward(l, &mut grads);
    (g.value(y).to_vec(), g.grad(x).to_vec())
}

type UnaryCase = (
    &'static str,
    Option<Unary>,
    fn(&mut Graph, Var) -> Var,
    [f32; 3],
    [f32; 3],
);

#[test]
fn every_elementwise_op_on_nan_and_infinities() {
    let xs = [NAN, -INF, INF];
    // (name, fused variant, op, forward at [NaN, −inf, inf], gradient there)
    let cases: [UnaryCase; 16] = [
        (
            "exp",
            Some(Unary::Exp),
            |g, v| g.exp(v),
            [NAN, 0.0, INF],
            [NAN, 0.0, INF],
        ),
        (
            "log",
            None,
            |g, v| g.log(v),
            [NAN, NAN, INF],
            [NAN, -0.0, 0.0],
        ),
        (
            "sqrt",
            None,
            |g, v| g.sqrt(v),
            [NAN, NAN, INF],
            [NAN, NAN, 0.0],
        ),
        (
            "square",
            None,
            |g, v| g.square(v),
            [NAN, INF, INF],
            [NAN, -INF, INF],
        ),
        (
            "abs",
            None,
            |g, v| g.abs(v),
            [NAN, INF, INF],
            [NAN, -1.0, 1.0],
        ),
        (
            "neg",
            None,
            |g, v| g.neg(v),
            [NAN, INF, -INF],
            [-1.0, -1.0, -1.0],
        ),
        (
            "tanh",
            Some(Unary::Tanh),
            |g, v| g.tanh(v),
            [NAN, -1.0, 1.0],
            [NAN, 0.0, 0.0],
        ),
        (
            "sigmoid",
            Some(Unary::Sigmoid),
            |g, v| g.sigmoid(v),
            [NAN, 0.0, 1.0],
            [NAN, 0.0, 0.0],
        ),
        // PyTorch's threshold_backward: the gradient passes where the output is > 0
        (
            "relu",
            Some(Unary::Relu),
            |g, v| g.relu(v),
            [NAN, 0.0, INF],
            [0.0, 0.0, 1.0],
        ),
        (
            "elu",
            Some(Unary::Elu(1.0)),
            |g, v| g.elu(v),
            [NAN, -1.0, INF],
            [NAN, 0.0, 1.0],
        ),
        (
            "elu(α = 0.5)",
            Some(Unary::Elu(0.5)),
            |g, v| g.unary(v, Unary::Elu(0.5)),
            [NAN, -0.5, INF],
            [NAN, 0.0, 1.0],
        ),
        // PyTorch's leaky_relu_backward: `x > 0 ? g : g · slope`
        (
            "leaky_relu",
            Some(Unary::LeakyRelu(0.1)),
            |g, v| g.leaky_relu(v, 0.1),
            [NAN, -INF, INF],
            [0.1, 0.1, 1.0],
        ),
        (
            "softplus",
            None,
            |g, v| g.softplus(v),
            [NAN, 0.0, INF],
            [NAN, 0.0, 1.0],
        ),
        (
            "clamp",
            None,
            |g, v| g.clamp(v, -1.0, 1.0),
            [NAN, -1.0, 1.0],
            [0.0, 0.0, 0.0],
        ),
        (
            "add_scalar",
            None,
            |g, v| g.add_scalar(v, 1.0),
            [NAN, -INF, INF],
            [1.0, 1.0, 1.0],
        ),
        (
            "mul_scalar",
            None,
            |g, v| g.mul_scalar(v, 2.0),
            [NAN, -INF, INF],
            [2.0, 2.0, 2.0],
        ),
    ];
    for (name, fused, op, fwd, grad) in cases {
        let (y, gx) = run_unary(&xs, &op);
        check(&format!("{name} forward"), &y, &fwd, &xs);
        check(&format!("{name} backward"), &gx, &grad, &xs);
        if let Some(f) = fused {
            let (y, gx) = run_fused(&xs, f);
            check(&format!("fused linear_act {name} forward"), &y, &fwd, &xs);
            check(
                &format!("fused linear_act {name} backward"),
                &gx,
                &grad,
                &xs,
            );
        }
        // the value-only pass takes the same kernels
        let store = ParamStore::new();
        let mut tape = Tape::new();
        let mut g = tape.no_grad(&store);
        let x = g.input(&Tensor::from_vec(xs.to_vec(), [3, 1]));
        let y = op(&mut g, x);
        check(&format!("{name} forward (no_grad)"), g.value(y), &fwd, &xs);
    }
    // pow: NaN stays NaN in both directions
    let (y, gx) = run_unary(&[NAN], &|g, v| g.pow(v, 2.5));
    assert!(
        y[0].is_nan() && gx[0].is_nan(),
        "pow(NaN): {y:?}, gradient {gx:?}"
    );
    // many lanes: the vectorised body and the remainder both keep NaN
    let long: Vec<f32> = (0..37)
        .map(|i| if i % 3 == 0 { NAN } else { i as f32 - 18.0 })
        .collect();
    for (name, op) in [
        ("exp", Unary::Exp),
        ("tanh", Unary::Tanh),
        ("sigmoid", Unary::Sigmoid),
        ("relu", Unary::Relu),
        ("elu", Unary::Elu(1.0)),
        ("softplus", Unary::Softplus),
    ] {
        let (y, _) = run_unary(&long, &|g, v| g.unary(v, op));
        for (i, (v, x)) in y.iter().zip(&long).enumerate() {
            assert_eq!(v.is_nan(), x.is_nan(), "{name} lane {i}: {name}({x}) = {v}");
        }
    }
}

/// `op(a, b)` elementwise: values and the gradients of `sum(op(a, b))` with respect to `a` and `b`.
fn run_binary(
    a: &[f32],
    b: &[f32],
    op: fn(&mut Graph, Var, Var) -> Var,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let store = ParamStore::new();
    let mut tape = Tape::new();
    let mut grads = Grads::zeros_like(&store);
    let mut g = tape.graph(&store);
    let av = g.leaf(&Tensor::from_vec(a.to_vec(), [a.len(), 1]));
    let bv = g.leaf(&Tensor::from_vec(b.to_vec(), [b.len(), 1]));
    let y = op(&mut g, av, bv);
    let l = g.sum(y);
    g.backward(l, &mut grads);
    (
        g.value(y).to_vec(),
        g.grad(av).to_vec(),
        g.grad(bv).to_vec(),
    )
}

type BinaryCase = (
    &'static str,
    fn(&mut Graph, Var, Var) -> Var,
    [f32; 6],
    [f32; 6],
    [f32; 6],
);

#[test]
fn binary_ops_propagate_nan_and_infinities() {
    let a = [NAN, 1.0, NAN, -INF, INF, 2.0];
    let b = [1.0, NAN, NAN, 1.0, 1.0, 2.0];
    // forward, gradient to a, gradient to b: NaN wins either side (PyTorch's maximum/minimum), the
    // gradient goes to the operand returned, ties to the left one
    let cases: [BinaryCase; 6] = [
        (
            "maximum",
            |g, a, b| g.maximum(a, b),
            [NAN, NAN, NAN, 1.0, INF, 2.0],
            [1.0, 0.0, 1.0, 0.0, 1.0, 1.0],
            [0.0, 1.0, 0.0, 1.0, 0.0, 0.0],
        ),
        (
            "minimum",
            |g, a, b| g.minimum(a, b),
            [NAN, NAN, NAN, -INF, 1.0, 2.0],
            [1.0, 0.0, 1.0, 1.0, 0.0, 1.0],
            [0.0, 1.0, 0.0, 0.0, 1.0, 0.0],
        ),
        (
            "add",
            |g, a, b| g.add(a, b),
            [NAN, NAN, NAN, -INF, INF, 4.0],
            [1.0; 6],
            [1.0; 6],
        ),
        (
            "sub",
            |g, a, b| g.sub(a, b),
            [NAN, NAN, NAN, -INF, INF, 0.0],
            [1.0; 6],
            [-1.0; 6],
        ),
        (
            "mul",
            |g, a, b| g.mul(a, b),
            [NAN, NAN, NAN, -INF, INF, 4.0],
            [1.0, NAN, NAN, 1.0, 1.0, 2.0],
            [NAN, 1.0, NAN, -INF, INF, 2.0],
        ),
        (
            "div",
            |g, a, b| g.div(a, b),
            [NAN, NAN, NAN, -INF, INF, 1.0],
            [1.0, NAN, NAN, 1.0, 1.0, 0.5],
            [NAN, NAN, NAN, INF, -INF, -0.5],
        ),
    ];
    for (name, op, fwd, ga, gb) in cases {
        let (y, gav, gbv) = run_binary(&a, &b, op);
        for i in 0..6 {
            let at = format!("{name}({}, {})", a[i], b[i]);
            assert!(
                same(y[i], fwd[i]),
                "{at} forward: got {}, want {}",
                y[i],
                fwd[i]
            );
            assert!(
                same(gav[i], ga[i]),
                "{at} gradient to a: got {}, want {}",
                gav[i],
                ga[i]
            );
            assert!(
                same(gbv[i], gb[i]),
                "{at} gradient to b: got {}, want {}",
                gbv[i],
                gb[i]
            );
        }
    }
}

#[test]
fn elu_gradient_far_below_zero_has_no_cancellation() {
    // x in [−30, 0), through the plain op and through the fused linear_act node
    let xs: Vec<f32> = (0..3000).map(|i| -30.0 + i as f32 * 0.01).collect();
    for alpha in [1.0f32, 0.7] {
        let (_, plain) = run_unary(&xs, &|g, v| g.unary(v, Unary::Elu(alpha)));
        let (_, fused) = run_fused(&xs, Unary::Elu(alpha));
        for (path, grads) in [("elu", &plain), ("fused linear_act elu", &fused)] {
            let mut worst = 0.0f64;
            for (&x, &gr) in xs.iter().zip(grads.iter()) {
                let want = alpha as f64 * (x as f64).exp();
                let rel = (gr as f64 - want).abs() / want;
                assert!(
                    rel < 1e-6,
                    "{path} (α = {alpha}) gradient at {x}: got {gr:e}, want α·eˣ = {want:e} (relative error {rel:e})"
                );
                worst = worst.max(rel);
            }
            assert!(worst < 1e-6, "{path}: worst relative error {worst:e}");
        }
    }
}

#[test]
fn clamp_gradient_passes_at_both_bounds_as_pytorch() {
    // PyTorch's clamp_backward: where(x >= lo & x <= hi, grad, 0), bounds included
    let (lo, hi) = (-0.5f32, 0.25f32);
    let below = f32::from_bits(lo.to_bits() + 1); // next float below lo (lo is negative)
    let above = f32::from_bits(hi.to_bits() + 1); // next float above hi
    let xs = [below, lo, 0.0, hi, above, NAN, -INF, INF];
    let (y, gx) = run_unary(&xs, &|g, v| g.clamp(v, lo, hi));
    check(
        "clamp forward",
        &y,
        &[lo, lo, 0.0, hi, hi, NAN, lo, hi],
        &xs,
    );
    check(
        "clamp backward",
        &gx,
        &[0.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0],
        &xs,
    );
    // lo > hi: everything becomes hi (PyTorch), no gradient anywhere, and no panic
    let (y, gx) = run_unary(&[-1.0, 0.5, 2.0], &|g, v| g.clamp(v, 1.0, 0.0));
    check(
        "clamp(lo > hi) forward",
        &y,
        &[0.0, 0.0, 0.0],
        &[-1.0, 0.5, 2.0],
    );
    check(
        "clamp(lo > hi) backward",
        &gx,
        &[0.0, 0.0, 0.0],
        &[-1.0, 0.5, 2.0],
    );
    // a NaN bound gives NaN
    let (y, _) = run_unary(&[0.0, 1.0], &|g, v| g.clamp(v, NAN, 1.0));
    assert!(
        y.iter().all(|v| v.is_nan()),
        "clamp with a NaN bound: {y:?}"
    );
}

#[test]
fn adam_bias_corrections_match_f64() {
    // PyTorch's 1 − βᵗ from Python floats
    for (beta, exact) in [(0.9f32, 0.9f64), (0.999, 0.999), (0.95, 0.95), (0.99, 0.99)] {
        let mut worst_f32 = 0.0f64;
        for t in 1..=5000u64 {
            let want = 1.0 - exact.powi(t as i32);
            let got = Adam::bias_correction(beta, t);
            assert!(
                (got - want).abs() <= 1e-12 * want,
                "1 − {beta}^{t}: got {got:e}, want {want:e}"
            );
            // the f32 computation this replaces
            let old = (1.0 - beta.powi(t as i32)) as f64;
            worst_f32 = worst_f32.max((old - want).abs() / want);
        }
        // ...which is measurably off, so the check above is not vacuous
        if beta == 0.999 {
            assert!(
                worst_f32 > 1e-6,
                "f32 correction for β = {beta}: {worst_f32:e}"
            );
        }
    }
    assert_eq!(Adam::bias_correction(0.9, u64::MAX), 1.0);
}

#[test]
fn adam_tracks_its_f64_corrected_update_for_thousands_of_steps() {
    // One parameter, gradient p − 1 + a slow wiggle, 3000 steps: the f32 state evolves as PyTorch's
    // update written out here with f64 scalars (the parameters agree to float rounding).
    let cfg = AdamConfig::default();
    let mut store = ParamStore::new();
    let id = store.add("p", Tensor::from_vec(vec![0.3, -2.0], [2]));
    let mut opt = Adam::new(cfg, &store);
    let mut grads = Grads::zeros_like(&store);
    let (mut p, mut m, mut v) = ([0.3f32, -2.0], [0.0f32; 2], [0.0f32; 2]);
    for t in 1..=3000u64 {
        let gr: Vec<f32> = store
            .get(id)
            .data()
            .iter()
            .map(|&x| x - 1.0 + 0.1 * (t as f32 * 0.01).sin())
            .collect();
        grads.get_mut(id).data_mut().copy_from_slice(&gr);
        opt.step(&mut store, &grads);
        let bc1 = 1.0 - 0.9f64.powi(t as i32);
        let bc2 = 1.0 - 0.999f64.powi(t as i32);
        for j in 0..2 {
            let gj = p[j] - 1.0 + 0.1 * (t as f32 * 0.01).sin();
            m[j] += (gj - m[j]) * (1.0 - 0.9f64) as f32;
            v[j] = v[j] * 0.999f32 + (1.0 - 0.999f64) as f32 * gj * gj;
            let denom = v[j].sqrt() / bc2.sqrt() as f32 + 1e-8;
            p[j] -= (1e-3 / bc1) as f32 * m[j] / denom;
        }
        assert_eq!(store.get(id).data(), &p[..], "step {t}");
    }
}
