//! The Gaussian NLL of eq. 1: gradients agree with finite differences (through wary-nn's shared
//! checker), values and gradients match PyTorch's `GaussianNLLLoss(full=False)`, and the clamp of
//! `s` behaves as documented.

use wary_nn::gradcheck::{GradCheck, assert_gradients};
use wary_nn::{Activation, Grads, Init, Mlp, ParamStore, Tape, Tensor};
use wary_uncertainty::{ClampKind, LogVarRange, gaussian_nll, split_head};

fn cos_tensor(n: usize, scale: f32, freq: f32, phase: f32, dims: [usize; 2]) -> Tensor {
    Tensor::from_vec(
        (0..n)
            .map(|i| scale * (freq * i as f32 + phase).cos())
            .collect(),
        dims,
    )
}

fn sin_tensor(n: usize, scale: f32, freq: f32, dims: [usize; 2]) -> Tensor {
    Tensor::from_vec(
        (0..n).map(|i| scale * (freq * i as f32).sin()).collect(),
        dims,
    )
}

// Generated with PyTorch 2.x:
//
// ```python
// import torch
// n = 12  # [3, 4]
// i = torch.arange(n, dtype=torch.float32)
// mean = (torch.cos(i) * 2.0).reshape(3, 4).requires_grad_()
// s = (torch.sin(1.3 * i) * 1.5).reshape(3, 4).requires_grad_()
// y = (torch.cos(0.7 * i + 0.5) * 3.0).reshape(3, 4)
// loss = torch.nn.GaussianNLLLoss(full=False, reduction="mean")(mean, y, torch.exp(s))
// loss.backward()
// print(loss.item(), mean.grad.flatten().tolist(), s.grad.flatten().tolist())
// # clamped case, our default range [-10, 10]:
// mean2 = (torch.cos(i) * 2.0).reshape(3, 4).requires_grad_()
// s2 = (torch.sin(1.3 * i) * 14.0).reshape(3, 4).requires_grad_()
// var2 = torch.exp(torch.clamp(s2, -10.0, 10.0))
// loss2 = torch.nn.GaussianNLLLoss(full=False, reduction="mean")(mean2, y, var2)
// loss2.backward()
// print(loss2.item(), mean2.grad.flatten().tolist(), s2.grad.flatten().tolist())
// ```
//
// `full=False` drops the constant ½ ln 2π, reduction "mean" averages over all 12 elements, and PyTorch's
// own clamp `var ≥ 1e-6` never binds here (our `s ≥ −10` gives `var ≥ 4.5e-5`).
const LOSS: f32 = 5.052_280_4;
const GRAD_MEAN: [f32; 12] = [
    -0.052_728_973,
    -0.000_127_032_44,
    0.005_291_016_3,
    0.138_105_62,
    0.519_010_3,
    0.152_581_38,
    0.036_477_86,
    -0.020_461_643,
    -0.934_872_3,
    -1.157_857_1,
    -0.120_604_01,
    0.019_465_93,
];
const GRAD_S: [f32; 12] = [
    0.024_984_602,
    0.041_666_258,
    0.041_302_71,
    0.000_878_48,
    -0.387_853_9,
    -0.151_215_67,
    0.005_963_835,
    0.037_612_453,
    -1.473_202_8,
    -2.523_249_1,
    -0.122_237_13,
    0.031_677_578,
];
const LOSS_CLAMPED: f32 = 30_389.625;
const GRAD_MEAN_CLAMPED: [f32; 12] = [
    -0.052_728_973,
    -2.447_213_5e-8,
    8.414_848e-6,
    747.952_5,
    3_038.096_4,
    0.010_367_732,
    7.405_891e-6,
    -0.000_379_013_13,
    -5_948.624,
    -8_132.269,
    -0.000_631_551_67,
    3.882_887_5e-6,
];
const GRAD_S_CLAMPED: [f32; 12] = [
    0.024_984_602,
    0.0,
    0.041_666_09,
    -220.859_02,
    0.0,
    0.028_560_532,
    0.0,
    0.041_591_57,
    0.0,
    0.0,
    0.040_808_372,
    0.0,
];

fn nll_and_grads(
    mean: &Tensor,
    s: &Tensor,
    y: &Tensor,
    range: LogVarRange,
) -> (f32, Vec<f32>, Vec<f32>) {
    let store = ParamStore::new();
    let mut tape = Tape::new();
    let mut grads = Grads::zeros_like(&store);
    let mut g = tape.graph(&store);
    let (m, sv, yv) = (g.leaf(mean), g.leaf(s), g.input(y));
    let l = gaussian_nll(&mut g, m, sv, yv, &range);
    g.backward(l, &mut grads);
    (g.scalar(l), g.grad(m).to_vec(), g.grad(sv).to_vec())
}

fn assert_close(what: &str, got: &[f32], want: &[f32], rtol: f32) {
    for (i, (&a, &b)) in got.iter().zip(want).enumerate() {
        assert!(
            (a - b).abs() <= 1e-6 + rtol * b.abs(),
            "{what}[{i}]: ours {a}, PyTorch {b}"
        );
    }
}

#[test]
fn golden_matches_pytorch_gaussian_nll_loss() {
    let mean = cos_tensor(12, 2.0, 1.0, 0.0, [3, 4]);
    let s = sin_tensor(12, 1.5, 1.3, [3, 4]);
    let y = cos_tensor(12, 3.0, 0.7, 0.5, [3, 4]);
    let (l, gm, gs) = nll_and_grads(&mean, &s, &y, LogVarRange::default());
    assert!(
        (l - LOSS).abs() <= 1e-5 * LOSS,
        "loss {l} vs PyTorch {LOSS}"
    );
    assert_close("d/d mean", &gm, &GRAD_MEAN, 1e-4);
    assert_close("d/d s", &gs, &GRAD_S, 1e-4);
}

#[test]
fn golden_matches_pytorch_with_the_hard_clamp_binding() {
    let mean = cos_tensor(12, 2.0, 1.0, 0.0, [3, 4]);
    let s = sin_tensor(12, 14.0, 1.3, [3, 4]);
    let y = cos_tensor(12, 3.0, 0.7, 0.5, [3, 4]);
    let (l, gm, gs) = nll_and_grads(&mean, &s, &y, LogVarRange::default());
    assert!(
        (l - LOSS_CLAMPED).abs() <= 1e-4 * LOSS_CLAMPED,
        "loss {l} vs PyTorch {LOSS_CLAMPED}"
    );
    assert_close("d/d mean", &gm, &GRAD_MEAN_CLAMPED, 1e-3);
    assert_close("d/d s", &gs, &GRAD_S_CLAMPED, 1e-3);
    // outside the range the gradient through s is exactly zero (the documented effect)
    for (i, (&sv, &g)) in s.data().iter().zip(&gs).enumerate() {
        if !(-10.0..=10.0).contains(&sv) {
            assert_eq!(
                g, 0.0,
                "s[{i}] = {sv} outside the range still gets gradient {g}"
            );
        }
    }
}

#[test]
fn soft_clamp_keeps_a_gradient_outside_the_range_and_stays_inside_it() {
    let range = LogVarRange {
        kind: ClampKind::Soft,
        ..LogVarRange::default()
    };
    let mean = cos_tensor(12, 2.0, 1.0, 0.0, [3, 4]);
    let s = sin_tensor(12, 14.0, 1.3, [3, 4]);
    let y = cos_tensor(12, 3.0, 0.7, 0.5, [3, 4]);
    let (l, _, gs) = nll_and_grads(&mean, &s, &y, range);
    assert!(l.is_finite());
    for (i, (&sv, &g)) in s.data().iter().zip(&gs).enumerate() {
        if sv.abs() > 10.0 {
            assert!(g != 0.0, "soft clamp: s[{i}] = {sv} got no gradient");
        }
        let c = range.clamp_value(sv);
        assert!(
            (-10.0..=10.0).contains(&c),
            "soft clamp of {sv} = {c} left the range"
        );
    }
    // far inside the range the soft clamp is (nearly) the identity
    assert!((range.clamp_value(0.0) - 0.0).abs() < 1e-3);
    assert!((range.clamp_value(5.0) - 5.0).abs() < 0.01);
}

#[test]
fn nll_gradients_match_finite_differences() {
    let mean = cos_tensor(12, 2.0, 1.0, 0.0, [3, 4]);
    let s = sin_tensor(12, 1.5, 1.3, [3, 4]);
    let y = cos_tensor(12, 3.0, 0.7, 0.5, [3, 4]);
    for kind in [ClampKind::Hard, ClampKind::Soft] {
        let range = LogVarRange {
            kind,
            ..LogVarRange::default()
        };
        let mut store = ParamStore::new();
        assert_gradients(
            &mut store,
            &[mean.clone(), s.clone(), y.clone()],
            GradCheck::default(),
            |g, v| gaussian_nll(g, v[0], v[1], v[2], &range),
        );
    }
}

#[test]
fn nll_through_a_heteroscedastic_mlp_head_matches_finite_differences() {
    use rand::SeedableRng;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let mut store = ParamStore::new();
    let mlp = Mlp::new(
        &mut store,
        "net",
        &[2, 8, 6],
        Activation::Tanh,
        Init::TorchDefault,
        Init::TorchDefault,
        &mut rng,
    );
    let x = Tensor::uniform([5, 2], -1.0, 1.0, &mut rng);
    let y = Tensor::uniform([5, 3], -1.0, 1.0, &mut rng);
    let range = LogVarRange::default();
    assert_gradients(&mut store, &[x, y], GradCheck::default(), |g, v| {
        let h = mlp.forward(g, v[0]);
        let (m, s) = split_head(g, h, 3);
        gaussian_nll(g, m, s, v[1], &range)
    });
}

#[test]
#[should_panic(expected = "must have the same shape")]
fn shape_mismatch_names_both_shapes() {
    let store = ParamStore::new();
    let mut tape = Tape::new();
    let mut g = tape.no_grad(&store);
    let a = g.input(&Tensor::zeros([3, 4]));
    let b = g.input(&Tensor::zeros([3, 2]));
    gaussian_nll(&mut g, a, b, a, &LogVarRange::default());
}

#[test]
fn range_validation_names_the_field() {
    let bad = LogVarRange {
        min: 5.0,
        max: 1.0,
        kind: ClampKind::Hard,
    };
    let e = bad.validate().unwrap_err().to_string();
    assert!(e.contains("log_var.max"), "{e}");
    let bad = LogVarRange {
        min: f32::NAN,
        ..LogVarRange::default()
    };
    assert!(
        bad.validate()
            .unwrap_err()
            .to_string()
            .contains("log_var.min")
    );
}
