//! One student control step (ARCHITECTURE.md §3 "student-ref", `wary_policy::Student` with the
//! default sizes) for (K, D) ∈ {(1,1), (5,1), (5,8)} × batch {1, 256}, one thread: the batched
//! computation of all M = K·D passes (`StudentInference::step_with_masks`: stacked member weights,
//! one product per layer, GRU once per member, masks as multiplies, no allocation when warm) and,
//! beside it, the naive loop of M forwards (`naive_step`, the design of the anchor's `NaiveStudent`).
//! Both get pre-made dropout masks, as the PyTorch / ONNX Runtime peer `benches/anchors/student_infer.py`;
//! `batched_with_masks` is the batched step sampling its own masks every step
//! (`StudentInference::step` in the configured mode: what a deployed policy runs, the issue's
//! "masks included" figure).
//!
//! Wall time (`ensemble_inference`) and CPU time of the benchmarking thread
//! (`ensemble_inference_cpu`, see `benches/common`). Run back to back with the peer:
//!
//! ```sh
//! cargo bench --bench ensemble_inference -- --noplot
//! .venv-anchors/bin/python benches/anchors/student_infer.py --threads 1
//! ```

use std::hint::black_box;

use criterion::measurement::Measurement;
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use wary_nn::Tensor;
use wary_policy::inference::MaskBuffers;
use wary_policy::obs::{HEIGHTS_DIM, PROPRIO_DIM};
use wary_policy::{
    InferenceMode, Student, StudentConfig, StudentInference, StudentState, naive_step,
};

mod common;
use common::ThreadCpu;

const CASES: [(usize, usize); 3] = [(1, 1), (5, 1), (5, 8)];
const BATCHES: [usize; 2] = [1, 256];

fn bench<M: Measurement>(c: &mut Criterion<M>, name: &str) {
    let mut group = c.benchmark_group(name);
    group.sample_size(10);
    common::flat(&mut group);
    for (k, d) in CASES {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let cfg = StudentConfig {
            members: k,
            dropout_passes: d,
            ..StudentConfig::default()
        };
        let student = Student::new(&cfg, &mut rng).expect("valid config");
        for n in BATCHES {
            let p = Tensor::randn([n, PROPRIO_DIM], &mut rng).into_vec();
            let h = Tensor::randn([n, HEIGHTS_DIM], &mut rng).into_vec();
            let mut masks = MaskBuffers::default();
            masks.sample(&student, d, n, &mut rng);
            let id = format!("K{k}_D{d}");
            group.throughput(Throughput::Elements(n as u64));
            let mut state = StudentState::new(&student, n);
            let mut inf = StudentInference::new();
            group.bench_with_input(BenchmarkId::new(format!("batched/{id}"), n), &n, |b, _| {
                b.iter(|| {
                    let o = inf
                        .step_with_masks(&student, &mut state, &p, &h, d, masks.as_masks())
                        .expect("finite");
                    black_box(o.actions[0])
                })
            });
            // the same step sampling its own masks (the configured mode, as a deployed policy runs)
            let mut state = StudentState::new(&student, n);
            let mut inf = StudentInference::new();
            let mode = InferenceMode::configured(&student);
            let mut mask_rng = ChaCha8Rng::seed_from_u64(1);
            group.bench_with_input(
                BenchmarkId::new(format!("batched_with_masks/{id}"), n),
                &n,
                |b, _| {
                    b.iter(|| {
                        let o = inf
                            .step(&student, &mut state, &p, &h, mode, &mut mask_rng)
                            .expect("finite");
                        black_box(o.actions[0])
                    })
                },
            );
            let mut state = StudentState::new(&student, n);
            group.bench_with_input(BenchmarkId::new(format!("naive/{id}"), n), &n, |b, _| {
                b.iter(|| {
                    let o = naive_step(&student, &mut state, &p, &h, d, Some(masks.as_masks()));
                    black_box(o.actions[0])
                })
            });
        }
    }
    group.finish();
}

fn wall(c: &mut Criterion) {
    bench(c, "ensemble_inference");
}

/// The same steps in CPU time of the benchmarking thread (`benches/common`).
fn cpu(c: &mut Criterion<ThreadCpu>) {
    if common::cpu_clock_available("ensemble_inference_cpu") {
        bench(c, "ensemble_inference_cpu");
    }
}

criterion_group!(benches, wall);
criterion_group! {
    name = cpu_group;
    config = common::cpu_criterion();
    targets = cpu
}
criterion_main!(benches, cpu_group);
