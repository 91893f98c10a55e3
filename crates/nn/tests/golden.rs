//! Golden values from PyTorch 2.15 for the GRU cell, three Adam/AdamW steps and the diagonal Gaussian.
//!
//! Regenerate with this snippet (CI has no PyTorch; the numbers below are its output):
//!
//! ```python
//! import torch
//! def det(shape, scale, phase):
//!     n = 1
//!     for s in shape: n *= s
//!     return (torch.cos(torch.arange(n, dtype=torch.float32) * scale + phase) * 0.5).reshape(shape)
//! cell = torch.nn.GRUCell(3, 4)
//! with torch.no_grad():
//!     cell.weight_ih.copy_(det((12, 3), 0.37, 0.0)); cell.weight_hh.copy_(det((12, 4), 0.23, 1.0))
//!     cell.bias_ih.copy_(det((12,), 0.51, 2.0));     cell.bias_hh.copy_(det((12,), 0.19, 3.0))
//! print(cell(det((2, 3), 0.7, 0.5), det((2, 4), 0.3, 1.5)).flatten().tolist())
//! c = det((5,), 1.3, 0.7)
//! for Opt, kw in [(torch.optim.Adam, dict(lr=0.1, weight_decay=0.01)), (torch.optim.AdamW, dict(lr=0.1, weight_decay=0.1))]:
//!     p = torch.nn.Parameter(det((5,), 0.9, 0.2)); opt = Opt([p], **kw)
//!     for _ in range(3):
//!         opt.zero_grad(); (p ** 3 * c).sum().backward(); opt.step()
//!     print(p.detach().tolist())
//! mean = det((2, 3), 0.4, 0.1); log_std = det((1, 3), 0.8, 0.3); a = det((2, 3), 0.6, 1.1)
//! d = torch.distributions.Normal(mean, log_std.exp())
//! print(d.log_prob(a).sum(-1).tolist(), d.entropy().sum(-1).tolist())
//! ```

#![allow(clippy::excessive_precision)] // expected values are kept exactly as PyTorch printed them

use approx::assert_relative_eq;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use wary_nn::*;

fn det(shape: &[usize], scale: f32, phase: f32) -> Tensor {
    let n: usize = shape.iter().product();
    Tensor::from_vec(
        (0..n)
            .map(|i| (i as f32 * scale + phase).cos() * 0.5)
            .collect(),
        shape,
    )
}

fn assert_close(got: &[f32], want: &[f32], eps: f32) {
    assert_eq!(got.len(), want.len());
    for (g, w) in got.iter().zip(want) {
        assert_relative_eq!(*g, *w, epsilon = eps, max_relative = eps);
    }
}

#[test]
fn gru_cell_matches_pytorch() {
    let mut store = ParamStore::new();
    let cell = GruCell::new(&mut store, "gru", 3, 4, &mut ChaCha8Rng::seed_from_u64(0));
    *store.get_mut(cell.weight_ih) = det(&[12, 3], 0.37, 0.0);
    *store.get_mut(cell.weight_hh) = det(&[12, 4], 0.23, 1.0);
    *store.get_mut(cell.bias_ih) = det(&[12], 0.51, 2.0);
    *store.get_mut(cell.bias_hh) = det(&[12], 0.19, 3.0);
    let mut tape = Tape::new();
    let mut g = tape.no_grad(&store);
    let x = g.input(&det(&[2, 3], 0.7, 0.5));
    let h = g.input(&det(&[2, 4], 0.3, 1.5));
    let y = cell.forward(&mut g, x, h);
    let want = [
        0.2691822052001953,
        0.19322627782821655,
        0.08070313930511475,
        -0.07307571172714233,
        0.4947543740272522,
        0.6540911197662354,
        0.18415002524852753,
        -0.4865051209926605,
    ];
    assert_close(g.value(y), &want, 1e-6);
    assert_eq!(store.name(cell.weight_ih), "gru.weight_ih");
}

fn three_steps(cfg: AdamConfig) -> Vec<f32> {
    let mut store = ParamStore::new();
    let p = store.add("p", det(&[5], 0.9, 0.2));
    let c = det(&[5], 1.3, 0.7);
    let mut adam = Adam::new(cfg, &store);
    let mut tape = Tape::new();
    let mut grads = Grads::zeros_like(&store);
    for _ in 0..3 {
        grads.zero();
        let mut g = tape.graph(&store);
        let pv = g.param(p);
        let cv = g.input(&c);
        let p3 = g.pow(pv, 3.0);
        let t = g.mul(p3, cv);
        let l = g.sum(t);
        g.backward(l, &mut grads);
        adam.step(&mut store, &grads);
    }
    store.get(p).data().to_vec()
}

#[test]
fn three_adam_steps_match_pytorch() {
    let got = three_steps(AdamConfig {
        lr: 0.1,
        weight_decay: 0.01,
        ..Default::default()
    });
    let want = [
        0.20351442694664001,
        0.5166527628898621,
        0.042683325707912445,
        -0.19812627136707306,
        -0.6920149326324463,
    ];
    assert_close(&got, &want, 1e-5);
}

#[test]
fn three_adamw_steps_match_pytorch() {
    let got = three_steps(AdamConfig {
        lr: 0.1,
        weight_decay: 0.1,
        decoupled: true,
        ..Default::default()
    });
    let want = [
        0.19321951270103455,
        0.5078986287117004,
        0.04407420754432678,
        -0.18902738392353058,
        -0.6777001023292542,
    ];
    assert_close(&got, &want, 1e-5);
}

#[test]
fn gaussian_log_prob_and_entropy_match_pytorch() {
    let store = ParamStore::new();
    let mut tape = Tape::new();
    let mut g = tape.no_grad(&store);
    let mean = g.input(&det(&[2, 3], 0.4, 0.1));
    let log_std = g.input(&det(&[1, 3], 0.8, 0.3));
    let a = g.input(&det(&[2, 3], 0.6, 1.1));
    let lp = gaussian_log_prob(&mut g, mean, log_std, a);
    assert_close(
        g.value(lp),
        &[-3.680635929107666, -3.4260337352752686],
        1e-5,
    );
    let e = gaussian_entropy(&mut g, log_std);
    // PyTorch's entropy is per row of the [2, 3] batch; the std is shared, so both rows are equal.
    assert_close(g.value(e), &[4.7996368408203125], 1e-5);
}
