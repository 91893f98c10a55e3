//! Benches of wary-uncertainty (run with `cargo bench --bench uncertainty -- --noplot`):
//!
//! - `combine`: the eq. 2–3 reduction of M = 40 passes × 208 heteroscedastic outputs (the student's
//!   height decoder, K = 5 × D = 8) at batch 1 and 256, into a reused prediction;
//! - `mc_dropout`: D = 8 dropout passes of an MLP 256→256→416 at B = 1 and 256, as one batched
//!   forward over `[D·B]` rows versus a loop of D forwards over `[B]` rows (both no-grad with reused
//!   tapes, both producing all `D·B` output rows).

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use wary_nn::{Activation, Init, Mlp, ParamStore, Tape, Tensor};
use wary_uncertainty::{
    LogVarRange, PassDropout, PassLayout, Prediction, combine_into, tile_passes,
};

fn bench_combine(c: &mut Criterion) {
    let mut group = c.benchmark_group("combine");
    let (m, o) = (40, 208);
    for b in [1usize, 256] {
        let layout = PassLayout {
            passes: m,
            batch: b,
            outputs: o,
            log_var: Some(LogVarRange::default()),
        };
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let values: Vec<f32> = (0..layout.len())
            .map(|_| rng.random_range(-2.0f32..2.0))
            .collect();
        let mut out = Prediction::zeros(b, o);
        group.throughput(Throughput::Elements((m * b * o) as u64));
        group.bench_with_input(BenchmarkId::new("M40_O208", b), &b, |bch, _| {
            bch.iter(|| {
                combine_into(black_box(&values), layout, &mut out);
                black_box(&out);
            })
        });
    }
    group.finish();
}

fn bench_mc_dropout(c: &mut Criterion) {
    let mut group = c.benchmark_group("mc_dropout");
    let d = 8;
    let p = 0.1;
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut store = ParamStore::new();
    let mlp = Mlp::new(
        &mut store,
        "decoder",
        &[256, 256, 416],
        Activation::Elu,
        Init::TorchDefault,
        Init::TorchDefault,
        &mut rng,
    );
    for b in [1usize, 256] {
        let x = Tensor::uniform([b, 256], -1.0, 1.0, &mut rng);
        group.throughput(Throughput::Elements((d * b) as u64));
        let mut tape = Tape::new();
        let mut mask_rng = ChaCha8Rng::seed_from_u64(2);
        group.bench_with_input(BenchmarkId::new("batched_D8", b), &b, |bch, _| {
            bch.iter(|| {
                let mut g = tape.no_grad(&store);
                let xv = g.input(black_box(&x));
                let xt = tile_passes(&mut g, xv, d);
                let mut drop = PassDropout::sample(p, &mut mask_rng);
                let y = mlp.forward_with(&mut g, xt, |g, i, h| drop.apply(g, i, h));
                black_box(g.value(y)[0]);
            })
        });
        let mut out = vec![0.0f32; d * b * 416];
        group.bench_with_input(BenchmarkId::new("loop_D8", b), &b, |bch, _| {
            bch.iter(|| {
                for pass in 0..d {
                    let mut g = tape.no_grad(&store);
                    let xv = g.input(black_box(&x));
                    let mut drop = PassDropout::sample(p, &mut mask_rng);
                    let y = mlp.forward_with(&mut g, xv, |g, i, h| drop.apply(g, i, h));
                    out[pass * b * 416..(pass + 1) * b * 416].copy_from_slice(g.value(y));
                }
                black_box(out[0]);
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench_combine, bench_mc_dropout);
criterion_main!(benches);
