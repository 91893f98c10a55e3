//! Every differentiable op and layer agrees with central finite differences (the shared checker of
//! `wary_nn::gradcheck`), including a composite Linear → ELU → GRU (3 steps) → Gaussian log-prob graph.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use wary_nn::gradcheck::{GradCheck, assert_gradients};
use wary_nn::*;

fn rng() -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(7)
}

/// Values in ±[lo, hi], away from zero (so kinks of abs/relu/clamp are not probed).
fn away_from_zero(shape: &[usize], lo: f32, hi: f32, seed: u64) -> Tensor {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    let t = Tensor::uniform(shape, lo, hi, &mut r);
    let signs = Tensor::uniform(shape, -1.0, 1.0, &mut r);
    let d = t
        .data()
        .iter()
        .zip(signs.data())
        .map(|(x, s)| if *s < 0.0 { -x } else { *x })
        .collect();
    Tensor::from_vec(d, shape)
}

/// A weighted sum that makes every output element matter differently.
fn weighted_sum(g: &mut Graph, y: Var) -> Var {
    let s = g.shape(y);
    let w = g.constant_with(s, |w| {
        for (i, v) in w.iter_mut().enumerate() {
            *v = ((i as f32) * 0.73).cos() + 0.1;
        }
    });
    let p = g.mul(y, w);
    g.sum(p)
}

fn check_unary(f: impl Fn(&mut Graph, Var) -> Var, x: Tensor) {
    let mut store = ParamStore::new();
    assert_gradients(&mut store, &[x], GradCheck::default(), |g, v| {
        let y = f(g, v[0]);
        weighted_sum(g, y)
    });
}

#[test]
fn unary_ops() {
    let x = away_from_zero(&[3, 4], 0.2, 1.5, 1);
    let pos = Tensor::uniform([3, 4], 0.3, 2.0, &mut rng());
    check_unary(|g, v| g.exp(v), x.clone());
    check_unary(|g, v| g.log(v), pos.clone());
    check_unary(|g, v| g.sqrt(v), pos.clone());
    check_unary(|g, v| g.square(v), x.clone());
    check_unary(|g, v| g.pow(v, 2.5), pos.clone());
    check_unary(|g, v| g.abs(v), x.clone());
    check_unary(|g, v| g.neg(v), x.clone());
    check_unary(|g, v| g.tanh(v), x.clone());
    check_unary(|g, v| g.sigmoid(v), x.clone());
    check_unary(|g, v| g.relu(v), x.clone());
    check_unary(|g, v| g.elu(v), x.clone());
    check_unary(|g, v| g.leaky_relu(v, 0.1), x.clone());
    check_unary(|g, v| g.softplus(v), x.clone());
    check_unary(|g, v| g.add_scalar(v, 0.3), x.clone());
    check_unary(|g, v| g.mul_scalar(v, -1.7), x.clone());
    check_unary(|g, v| g.rsub_scalar(1.0, v), x.clone());
    // x values are in ±[0.2, 1.5]; the clamp bounds ±0.9 are never hit exactly.
    check_unary(|g, v| g.clamp(v, -0.9, 0.9), x.clone());
    check_unary(|g, v| g.sum(v), x.clone());
    check_unary(|g, v| g.mean(v), x.clone());
    check_unary(|g, v| g.sum_axis(v, 0), x.clone());
    check_unary(|g, v| g.sum_axis(v, 1), x.clone());
    check_unary(|g, v| g.mean_axis(v, 0), x.clone());
    check_unary(|g, v| g.mean_axis(v, 1), x.clone());
    check_unary(|g, v| g.slice(v, 1, 2), x.clone());
    check_unary(|g, v| g.slice_rows(v, 1, 2), x.clone());
    check_unary(|g, v| g.reshape(v, [2, 6]), x.clone());
    check_unary(|g, v| g.gather_rows(v, &[2, 0, 2]), x.clone());
    // a repeated row: its gradient is the sum over both gathered copies, each through its mask
    check_unary(
        |g, v| {
            let m = g.constant_with([4, 4], |m| {
                for (i, v) in m.iter_mut().enumerate() {
                    *v = if i % 3 == 0 {
                        0.0
                    } else {
                        1.25 + 0.1 * i as f32
                    };
                }
            });
            g.gather_rows_mul(v, &[2, 0, 2, 1], m)
        },
        x.clone(),
    );
    check_unary(
        |g, v| {
            let a = g.slice(v, 0, 1);
            let b = g.slice(v, 1, 3);
            g.concat(&[b, a, b])
        },
        x.clone(),
    );
    check_unary(
        |g, v| {
            let a = g.slice_rows(v, 0, 1);
            let b = g.slice_rows(v, 1, 2);
            g.concat_rows(&[b, a, b])
        },
        x.clone(),
    );
}

#[test]
fn stop_gradient_blocks_only_the_detached_branch() {
    // Finite differences see through a detach, so this one is checked against the closed form:
    // d/dx [sum(detach(x) · x + x)] = detach(x) + 1.
    let x = away_from_zero(&[2, 3], 0.2, 1.0, 4);
    let store = ParamStore::new();
    let mut tape = Tape::new();
    let mut grads = Grads::zeros_like(&store);
    let mut g = tape.graph(&store);
    let v = g.leaf(&x);
    let d = g.stop_gradient(v);
    let dd = g.mul(d, v);
    let y = g.add(dd, v);
    let l = g.sum(y);
    g.backward(l, &mut grads);
    for (gr, xv) in g.grad(v).iter().zip(x.data()) {
        assert!((gr - (xv + 1.0)).abs() < 1e-6, "{gr} vs {}", xv + 1.0);
    }
}

#[test]
fn binary_ops_with_every_broadcast() {
    let a = away_from_zero(&[3, 4], 0.3, 1.5, 2);
    let shapes: [&[usize]; 5] = [&[3, 4], &[1, 4], &[4], &[3, 1], &[1]];
    for (k, bs) in shapes.iter().enumerate() {
        let b = away_from_zero(bs, 0.5, 1.5, 10 + k as u64);
        let mut store = ParamStore::new();
        let ops: [fn(&mut Graph, Var, Var) -> Var; 6] = [
            |g, a, b| g.add(a, b),
            |g, a, b| g.sub(a, b),
            |g, a, b| g.mul(a, b),
            |g, a, b| g.div(a, b),
            |g, a, b| g.minimum(a, b),
            |g, a, b| g.maximum(a, b),
        ];
        for (oi, op) in ops.iter().enumerate() {
            let bad = wary_nn::gradcheck::check_gradients(
                &mut store,
                &[a.clone(), b.clone()],
                GradCheck::default(),
                |g, v| {
                    let y = op(g, v[0], v[1]);
                    weighted_sum(g, y)
                },
            );
            // min/max have kinks where a == b; the random values never tie.
            assert!(bad.is_empty(), "op {oi} with b shape {bs:?}: {:?}", bad);
        }
    }
    // the same node on both sides
    check_unary(|g, v| g.mul(v, v), away_from_zero(&[2, 3], 0.2, 1.0, 3));
}

#[test]
fn matmul_with_every_transpose() {
    for (ta, tb) in [(false, false), (true, false), (false, true), (true, true)] {
        let a = if ta { [4, 3] } else { [3, 4] };
        let b = if tb { [5, 4] } else { [4, 5] };
        let a = Tensor::uniform(a, -1.0, 1.0, &mut rng());
        let b = Tensor::uniform(b, -1.0, 1.0, &mut ChaCha8Rng::seed_from_u64(9));
        let mut store = ParamStore::new();
        assert_gradients(&mut store, &[a, b], GradCheck::default(), |g, v| {
            let y = g.matmul_t(v[0], v[1], ta, tb);
            weighted_sum(g, y)
        });
    }
    // one-row left operand (the hand-written kernel)
    let a = Tensor::uniform([1, 6], -1.0, 1.0, &mut rng());
    let b = Tensor::uniform([6, 3], -1.0, 1.0, &mut rng());
    let mut store = ParamStore::new();
    assert_gradients(&mut store, &[a, b], GradCheck::default(), |g, v| {
        let y = g.matmul(v[0], v[1]);
        weighted_sum(g, y)
    });
}

#[test]
fn linear_and_mlp_layers() {
    let mut r = rng();
    let mut store = ParamStore::new();
    let lin = Linear::new(&mut store, "lin", 5, 3, Init::TorchDefault, &mut r);
    let x = Tensor::uniform([4, 5], -1.0, 1.0, &mut r);
    assert_gradients(
        &mut store,
        std::slice::from_ref(&x),
        GradCheck::default(),
        |g, v| {
            let y = lin.forward(g, v[0]);
            weighted_sum(g, y)
        },
    );
    // (Piecewise-linear activations are checked elementwise away from their kink in `unary_ops`: inside
    // an MLP some pre-activation always lies within one finite-difference step of zero.)
    for act in [Activation::Elu, Activation::Tanh, Activation::Sigmoid] {
        let mut store = ParamStore::new();
        let mlp = Mlp::new(
            &mut store,
            "mlp",
            &[5, 8, 6, 2],
            act,
            Init::Orthogonal(1.0),
            Init::Orthogonal(0.5),
            &mut r,
        );
        let bad = wary_nn::gradcheck::check_gradients(
            &mut store,
            std::slice::from_ref(&x),
            GradCheck::default(),
            |g, v| {
                let y = mlp.forward(g, v[0]);
                weighted_sum(g, y)
            },
        );
        assert!(bad.is_empty(), "{act:?}: {bad:?}");
    }
}

#[test]
fn gru_cell_and_sequence_runner_with_resets() {
    let mut r = rng();
    let mut store = ParamStore::new();
    let cell = GruCell::new(&mut store, "gru", 3, 4, &mut r);
    let x = Tensor::uniform([2, 3], -1.0, 1.0, &mut r);
    let h = Tensor::uniform([2, 4], -1.0, 1.0, &mut r);
    assert_gradients(&mut store, &[x, h.clone()], GradCheck::default(), |g, v| {
        let y = cell.forward(g, v[0], v[1]);
        weighted_sum(g, y)
    });
    let xs = Tensor::uniform([3 * 2, 3], -1.0, 1.0, &mut r);
    let resets = [0.0, 0.0, 0.0, 1.0, 1.0, 0.0];
    assert_gradients(&mut store, &[xs, h], GradCheck::default(), |g, v| {
        let (out, last) = cell.run_sequence(g, v[0], v[1], Some(&resets), 3);
        let a = weighted_sum(g, out);
        let b = g.sum(last);
        g.add(a, b)
    });
}

#[test]
fn reset_mask_cuts_the_gradient_to_the_initial_state() {
    let mut r = rng();
    let mut store = ParamStore::new();
    let cell = GruCell::new(&mut store, "gru", 2, 3, &mut r);
    let xs = Tensor::uniform([2, 2], -1.0, 1.0, &mut r);
    let h0 = Tensor::uniform([1, 3], -1.0, 1.0, &mut r);
    let mut tape = Tape::new();
    let mut grads = Grads::zeros_like(&store);
    let mut g = tape.graph(&store);
    let (x, h) = (g.input(&xs), g.leaf(&h0));
    // the episode restarts at step 1: the final state cannot depend on h0
    let (_, last) = cell.run_sequence(&mut g, x, h, Some(&[0.0, 1.0]), 2);
    let l = g.sum(last);
    g.backward(l, &mut grads);
    assert!(g.grad(h).iter().all(|&d| d == 0.0), "{:?}", g.grad(h));
}

#[test]
fn dropout_with_explicit_mask_and_ensemble_layers() {
    let mut r = rng();
    let mut store = ParamStore::new();
    let ens = EnsembleMlp::new(
        &mut store,
        "ens",
        3,
        &[4, 6, 2],
        Activation::Elu,
        Init::TorchDefault,
        &mut r,
    );
    let drop = Dropout::new(0.3);
    let mask = drop.sample_mask([3, 5, 6], &mut r);
    let x = Tensor::uniform([5, 4], -1.0, 1.0, &mut r);
    // shared input [B, in]
    assert_gradients(
        &mut store,
        std::slice::from_ref(&x),
        GradCheck::default(),
        |g, v| {
            let y = ens.forward_with(g, v[0], |g, _, h| drop.forward_mask(g, h, &mask));
            weighted_sum(g, y)
        },
    );
    // per-member input [K, B, in]
    let xk = Tensor::uniform([3, 5, 4], -1.0, 1.0, &mut r);
    assert_gradients(&mut store, &[xk], GradCheck::default(), |g, v| {
        let y = ens.forward(g, v[0]);
        weighted_sum(g, y)
    });
}

#[test]
fn gaussian_log_prob_entropy_and_mse() {
    let mut r = rng();
    let mean = Tensor::uniform([4, 3], -1.0, 1.0, &mut r);
    let log_std = Tensor::uniform([1, 3], -1.0, 0.5, &mut r);
    let act = Tensor::uniform([4, 3], -1.0, 1.0, &mut r);
    let mut store = ParamStore::new();
    assert_gradients(
        &mut store,
        &[mean.clone(), log_std.clone(), act.clone()],
        GradCheck::default(),
        |g, v| {
            let lp = gaussian_log_prob(g, v[0], v[1], v[2]);
            let e = gaussian_entropy(g, v[1]);
            let a = weighted_sum(g, lp);
            let b = g.sum(e);
            g.add(a, b)
        },
    );
    assert_gradients(&mut store, &[mean, act], GradCheck::default(), |g, v| {
        mse(g, v[0], v[1])
    });
}

#[test]
fn composite_linear_elu_gru_gaussian() {
    let mut r = rng();
    let mut store = ParamStore::new();
    let enc = Linear::new(&mut store, "enc", 5, 4, Init::Orthogonal(1.0), &mut r);
    let cell = GruCell::new(&mut store, "gru", 4, 3, &mut r);
    let head = Linear::new(&mut store, "head", 3, 2, Init::Orthogonal(1.0), &mut r);
    let log_std = store.add("log_std", Tensor::from_vec(vec![-0.3, 0.2], [1, 2]));
    let obs = Tensor::uniform([3 * 2, 5], -1.0, 1.0, &mut r);
    let actions = Tensor::uniform([3 * 2, 2], -1.0, 1.0, &mut r);
    assert_gradients(&mut store, &[obs, actions], GradCheck::default(), |g, v| {
        let e = enc.forward(g, v[0]);
        let e = g.elu(e);
        let h0 = g.constant_with([2, 3], |b| b.fill(0.1));
        let (hs, _) = cell.run_sequence(g, e, h0, None, 3);
        let mu = head.forward(g, hs);
        let ls = g.param(log_std);
        let lp = gaussian_log_prob(g, mu, ls, v[1]);
        let m = g.mean(lp);
        g.neg(m)
    });
}

#[test]
fn frozen_parameters_receive_no_gradient() {
    let mut r = rng();
    let mut store = ParamStore::new();
    let a = Linear::new(&mut store, "a", 3, 3, Init::TorchDefault, &mut r);
    let b = Linear::new(&mut store, "b", 3, 1, Init::TorchDefault, &mut r);
    let x = Tensor::uniform([2, 3], -1.0, 1.0, &mut r);
    let mut tape = Tape::new();
    let mut grads = Grads::zeros_like(&store);
    let mut g = tape.graph(&store);
    let xv = g.input(&x);
    let h = a.forward_frozen(&mut g, xv);
    let y = b.forward(&mut g, h);
    let l = g.sum(y);
    g.backward(l, &mut grads);
    assert!(grads.get(a.weight).data().iter().all(|&d| d == 0.0));
    assert!(grads.get(b.weight).data().iter().any(|&d| d != 0.0));
}

/// Gradients of `f` with respect to its input and the store, from one recorded pass on `tape`.
fn grads_of(
    tape: &mut Tape,
    store: &ParamStore,
    x: &Tensor,
    f: impl Fn(&mut Graph, Var) -> Var,
) -> (f32, Vec<f32>, Grads) {
    let mut grads = Grads::zeros_like(store);
    let mut g = tape.graph(store);
    let v = g.leaf(x);
    let loss = f(&mut g, v);
    g.backward(loss, &mut grads);
    (g.scalar(loss), g.grad(v).to_vec(), grads)
}

#[test]
fn fused_linear_activation_matches_linear_then_unary() {
    let mut r = rng();
    let mut store = ParamStore::new();
    let lin = Linear::new(&mut store, "lin", 6, 5, Init::TorchDefault, &mut r);
    let x = Tensor::uniform([7, 6], -2.0, 2.0, &mut r);
    let fs = [
        Unary::Elu(1.0),
        Unary::Elu(0.5),
        Unary::Relu,
        Unary::LeakyRelu(0.1),
        Unary::Tanh,
        Unary::Sigmoid,
        Unary::Exp,
        Unary::Softplus, // not fusable: falls back to linear + unary
    ];
    for f in fs {
        let (w, b) = (lin.weight, lin.bias.unwrap());
        // the input is used twice (its gradient accumulates) and a side branch gets no gradient
        let fused = |g: &mut Graph, v: Var| {
            let (wv, bv) = (g.param(w), g.param(b));
            let y = g.linear_act(v, wv, Some(bv), f);
            let _unused = g.linear_act(v, wv, None, f);
            let s = weighted_sum(g, y);
            let t = g.sum(v);
            g.add(s, t)
        };
        let plain = |g: &mut Graph, v: Var| {
            let (wv, bv) = (g.param(w), g.param(b));
            let z = g.linear(v, wv, Some(bv));
            let y = g.unary(z, f);
            let s = weighted_sum(g, y);
            let t = g.sum(v);
            g.add(s, t)
        };
        let mut tape = Tape::new();
        let want = grads_of(&mut tape, &store, &x, plain);
        // twice on the same tape: the second pass reuses (stale) gradient buffers
        for pass in 0..2 {
            let got = grads_of(&mut tape, &store, &x, fused);
            let close = |a: &[f32], b: &[f32]| {
                a.iter()
                    .zip(b)
                    .all(|(p, q)| (p - q).abs() <= 1e-5 * (1.0 + q.abs()))
            };
            assert!(
                (got.0 - want.0).abs() <= 1e-5 * (1.0 + want.0.abs()),
                "{f:?} loss"
            );
            assert!(
                close(&got.1, &want.1),
                "{f:?} pass {pass}: input grad {:?} vs {:?}",
                got.1,
                want.1
            );
            for id in store.ids() {
                assert!(
                    close(got.2.get(id).data(), want.2.get(id).data()),
                    "{f:?} pass {pass}: grad of {}",
                    store.name(id)
                );
            }
        }
        // finite differences only for the smooth ones (a pre-activation may sit on a kink)
        if !matches!(f, Unary::Relu | Unary::LeakyRelu(_)) {
            assert_gradients(
                &mut store.clone(),
                std::slice::from_ref(&x),
                GradCheck::default(),
                |g, v| fused(g, v[0]),
            );
        }
    }
}

#[test]
fn mlp_output_activation_is_fused_with_the_same_gradients() {
    let mut r = rng();
    let mut store = ParamStore::new();
    let mlp = Mlp::new(
        &mut store,
        "mlp",
        &[5, 8, 3],
        Activation::Elu,
        Init::TorchDefault,
        Init::TorchDefault,
        &mut r,
    );
    let x = Tensor::uniform([4, 5], -1.0, 1.0, &mut r);
    let mut tape = Tape::new();
    let plain = grads_of(&mut tape, &store, &x, |g, v| {
        let y = mlp.forward(g, v);
        let y = g.elu(y);
        weighted_sum(g, y)
    });
    let fused = grads_of(&mut tape, &store, &x, |g, v| {
        let y = mlp.forward_out(g, v, Activation::Elu);
        weighted_sum(g, y)
    });
    assert!((plain.0 - fused.0).abs() < 1e-6);
    for (a, b) in plain.1.iter().zip(&fused.1) {
        assert!((a - b).abs() < 1e-6, "input grad {a} vs {b}");
    }
    for id in store.ids() {
        let (a, b) = (plain.2.get(id).data(), fused.2.get(id).data());
        assert!(
            a.iter().zip(b).all(|(p, q)| (p - q).abs() < 1e-6),
            "grad of {}",
            store.name(id)
        );
    }
}

#[test]
fn concat_feeding_linear_layers_passes_gradients_to_its_parts() {
    // x = [constant | leaf | tanh layer] feeds two linear layers and an elementwise consumer: the
    // linear layers write their input gradient straight into the parts that need one.
    let mut r = rng();
    let mut store = ParamStore::new();
    let enc = Linear::new(&mut store, "enc", 3, 4, Init::TorchDefault, &mut r);
    let a = Linear::new(&mut store, "a", 2 + 3 + 4, 5, Init::TorchDefault, &mut r);
    let b = Linear::new(&mut store, "b", 2 + 3 + 4, 2, Init::TorchDefault, &mut r);
    let obs = Tensor::uniform([6, 2], -1.0, 1.0, &mut r);
    let leaf = Tensor::uniform([6, 3], -1.0, 1.0, &mut r);
    for with_elementwise in [false, true] {
        assert_gradients(
            &mut store,
            std::slice::from_ref(&leaf),
            GradCheck::default(),
            |g, v| {
                let o = g.input(&obs);
                let e = enc.forward_act(g, v[0], Activation::Tanh);
                let x = g.concat(&[o, v[0], e]);
                let ya = a.forward_act(g, x, Activation::Tanh);
                let yb = b.forward(g, x);
                let sa = weighted_sum(g, ya);
                let sb = weighted_sum(g, yb);
                let s = g.add(sa, sb);
                if with_elementwise {
                    let sx = weighted_sum(g, x);
                    g.add(s, sx)
                } else {
                    s
                }
            },
        );
    }
}

#[test]
fn reshape_passes_its_gradient_whether_its_operand_has_one_yet_or_not() {
    // Backward reaches the later consumer of `h` first. A reshape created after the other consumer
    // makes the first contribution (it hands its gradient buffer over); one created before it adds.
    let x = away_from_zero(&[4, 6], 0.2, 1.5, 3);
    let mut r = rng();
    let mut store = ParamStore::new();
    let lin = Linear::new(&mut store, "l", 3, 2, Init::TorchDefault, &mut r);
    for reshape_first in [false, true] {
        assert_gradients(
            &mut store,
            std::slice::from_ref(&x),
            GradCheck::default(),
            |g, v| {
                let h = g.tanh(v[0]);
                let (y, z) = if reshape_first {
                    let rr = g.reshape(h, [8, 3]);
                    let y = lin.forward_act(g, rr, Activation::Tanh);
                    (y, g.square(h))
                } else {
                    let z = g.square(h);
                    // a reshape of a reshape: the buffer is handed on twice
                    let r1 = g.reshape(h, [2, 12]);
                    let rr = g.reshape(r1, [8, 3]);
                    (lin.forward_act(g, rr, Activation::Tanh), z)
                };
                let sy = weighted_sum(g, y);
                let sz = weighted_sum(g, z);
                g.add(sy, sz)
            },
        );
    }
}

#[test]
fn borrowed_inputs_read_in_place_and_match_copied_ones() {
    // More inputs than are borrowed per pass: the later ones are copied; values and gradients are
    // those of copied inputs either way.
    let mut r = rng();
    let mut store = ParamStore::new();
    let lin = Linear::new(&mut store, "l", 3, 2, Init::TorchDefault, &mut r);
    let n = MAX_BORROWED_INPUTS + 2;
    let data: Vec<Tensor> = (0..n)
        .map(|_| Tensor::uniform([4, 3], -1.0, 1.0, &mut r))
        .collect();
    let run = |borrow: bool| {
        let mut tape = Tape::new();
        let mut grads = Grads::zeros_like(&store);
        let mut g = tape.graph(&store);
        let mut total = None;
        for t in &data {
            let x = if borrow {
                g.input_ref(t.data(), t.shape())
            } else {
                g.input(t)
            };
            assert_eq!(g.value(x), t.data());
            let y = lin.forward_act(&mut g, x, Activation::Elu);
            let s = weighted_sum(&mut g, y);
            total = Some(match total {
                Some(a) => g.add(a, s),
                None => s,
            });
        }
        let loss = total.expect("inputs");
        g.backward(loss, &mut grads);
        let l = g.scalar(loss);
        (l, grads.get(lin.weight).data().to_vec())
    };
    let (a, b) = (run(true), run(false));
    assert_eq!(a.0, b.0);
    assert_eq!(a.1, b.1);
}
