//! wary-nn speed: the teacher-ref update and single layers at batch 1 and large batch. All single-threaded (`Par::Seq`), buffers reused across iterations.
//!
//! `cargo bench --bench nn -- --noplot`. Throughput is reported in FLOP (multiply-add = 2) so that
//! criterion's "elem/s" reads as FLOP/s; compare with the ~142 GFLOP/s single-core SGEMM peak. The
//! teacher groups also run in CPU time of the benchmarking thread (`teacher_update_cpu`,
//! `teacher_gemms_cpu`; see `benches/common`).

use std::hint::black_box;

use criterion::measurement::Measurement;
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use wary_nn::*;

mod common;
use common::ThreadCpu;

/// The teacher-ref actor-critic of ARCHITECTURE.md §3.
struct Teacher {
    extero: Mlp,
    privileged: Mlp,
    actor: Mlp,
    critic: Mlp,
}

impl Teacher {
    fn new(store: &mut ParamStore, rng: &mut ChaCha8Rng) -> Self {
        let e = Activation::Elu;
        let i = Init::TorchDefault;
        Self {
            extero: Mlp::new(store, "extero", &[52, 80, 60], e, i, i, rng),
            privileged: Mlp::new(store, "priv", &[50, 64, 32], e, i, i, rng),
            actor: Mlp::new(store, "actor", &[405, 256, 160, 128, 16], e, i, i, rng),
            critic: Mlp::new(store, "critic", &[405, 256, 160, 128, 1], e, i, i, rng),
        }
    }

    /// Forward of both heads; returns (actions [B, 16], values [B, 1]).
    fn forward(
        &self,
        g: &mut Graph,
        prop: Var,
        heights: Var,
        privileged: Var,
        b: usize,
    ) -> (Var, Var) {
        let h = g.reshape(heights, [b * 4, 52]);
        let le = self.extero.forward(g, h);
        let le = g.reshape(le, [b, 240]);
        let lp = self.privileged.forward(g, privileged);
        let x = g.concat(&[prop, le, lp]);
        (self.actor.forward(g, x), self.critic.forward(g, x))
    }
}

fn teacher_flops(b: usize) -> u64 {
    let ex = 4 * (52 * 80 + 80 * 60);
    let pr = 50 * 64 + 64 * 32;
    let trunk = 405 * 256 + 256 * 160 + 160 * 128;
    let fwd = 2 * (ex + pr + trunk + 128 * 16 + trunk + 128);
    3 * fwd as u64 * b as u64
}

fn bench_teacher<M: Measurement>(c: &mut Criterion<M>, name: &str) {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let b = 4096;
    let mut store = ParamStore::new();
    let net = Teacher::new(&mut store, &mut rng);
    let mut adam = Adam::new(AdamConfig::default(), &store);
    let prop = Tensor::randn([b, 133], &mut rng);
    let heights = Tensor::randn([b, 208], &mut rng);
    let privileged = Tensor::randn([b, 50], &mut rng);
    let act_t = Tensor::randn([b, 16], &mut rng);
    let val_t = Tensor::randn([b, 1], &mut rng);
    let mut tape = Tape::new();
    let mut grads = Grads::zeros_like(&store);
    let mut group = c.benchmark_group(name);
    group.sample_size(20);
    common::flat(&mut group);
    group.throughput(Throughput::Elements(teacher_flops(b)));
    group.bench_function(BenchmarkId::new("mse_both_heads_adam", b), |bench| {
        bench.iter(|| {
            grads.zero();
            let mut g = tape.graph(&store);
            let (p, h, s) = (g.input(&prop), g.input(&heights), g.input(&privileged));
            let (a, v) = net.forward(&mut g, p, h, s, b);
            let (at, vt) = (g.input(&act_t), g.input(&val_t));
            let la = mse(&mut g, a, at);
            let lv = mse(&mut g, v, vt);
            let loss = g.add(la, lv);
            g.backward(loss, &mut grads);
            black_box(g.scalar(loss));
            grads.clip_global_norm(1.0);
            adam.step(&mut store, &grads);
        })
    });
    group.finish();
}

/// One layer of the teacher update as the graph multiplies it: `rows × input → out`, and the column
/// blocks `(first, count)` of the input whose gradient is needed (none for observations).
struct GemmLayer {
    rows: usize,
    input: usize,
    out: usize,
    dx: &'static [(usize, usize)],
}

/// The teacher-ref update's products at batch 4096 (extero encoder over 4 × 4096 feet), in the order
/// the graph issues them. The first trunk layers' input gradients cover only the encoder outputs
/// (columns 133..373 and 373..405): the proprioceptive part is an observation.
fn teacher_gemm_layers() -> Vec<GemmLayer> {
    const B: usize = 4096;
    let layer = |rows, input, out, dx| GemmLayer {
        rows,
        input,
        out,
        dx,
    };
    let trunk = |head| {
        [
            layer(B, 405, 256, &[(133, 240), (373, 32)][..]),
            layer(B, 256, 160, &[(0, 256)]),
            layer(B, 160, 128, &[(0, 160)]),
            layer(B, 128, head, &[(0, 128)]),
        ]
    };
    let mut layers = vec![
        layer(4 * B, 52, 80, &[]),
        layer(4 * B, 80, 60, &[(0, 80)]),
        layer(B, 50, 64, &[]),
        layer(B, 64, 32, &[(0, 64)]),
    ];
    layers.extend(trunk(16));
    layers.extend(trunk(1));
    layers
}

/// The matrix products alone of `teacher_update` (forward, input and weight gradients, 36 calls,
/// 8.46 GFLOP): the floor that the rest of the update adds to. `benches/anchors/teacher_gemms.py`
/// times the same list through PyTorch's one-thread BLAS.
fn bench_teacher_gemms<M: Measurement>(c: &mut Criterion<M>, name: &str) {
    struct Bufs {
        x: Vec<f32>,
        w: Vec<f32>,
        y: Vec<f32>,
        gx: Vec<Vec<f32>>,
        gw: Vec<f32>,
    }
    let fill = |len: usize, s: f32| {
        (0..len)
            .map(|i| ((i % 97) as f32 * s).sin())
            .collect::<Vec<_>>()
    };
    let layers = teacher_gemm_layers();
    let flops: u64 = layers
        .iter()
        .map(|l| {
            let dx: usize = l.dx.iter().map(|&(_, c)| c).sum();
            (2 * l.rows * l.out * (2 * l.input + dx)) as u64
        })
        .sum();
    let mut group = c.benchmark_group(name);
    group.sample_size(20);
    common::flat(&mut group);
    group.throughput(Throughput::Elements(flops));
    group.bench_function(BenchmarkId::new("faer_36_products", 4096), |bench| {
        // built here, so that a run filtering this group out does not allocate and fill them
        let mut bufs: Vec<Bufs> = layers
            .iter()
            .map(|l| Bufs {
                x: fill(l.rows * l.input, 0.01),
                w: fill(l.out * l.input, 0.02),
                y: fill(l.rows * l.out, 0.03),
                gx: l.dx.iter().map(|&(_, c)| vec![0.0; l.rows * c]).collect(),
                gw: vec![0.0; l.out * l.input],
            })
            .collect();
        bench.iter(|| {
            for (l, b) in layers.iter().zip(&mut bufs) {
                let (r, k, n) = (l.rows, l.input, l.out);
                // forward y = x·wᵀ; input gradient blocks gy·w; weight gradient gyᵀ·x (y stands in for gy)
                kernels::gemm(&mut b.y, &b.x, &b.w, r, k, n, false, true, false, Par::Seq);
                for (&(c0, cols), gx) in l.dx.iter().zip(&mut b.gx) {
                    kernels::gemm_cols(gx, &b.y, &b.w, r, n, k, c0, cols, false, Par::Seq);
                }
                kernels::gemm(&mut b.gw, &b.y, &b.x, n, r, k, true, false, false, Par::Seq);
            }
            black_box(bufs[0].gw[0]);
        })
    });
    group.finish();
}

fn bench_layers(c: &mut Criterion) {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut group = c.benchmark_group("layer_forward");
    for &(inp, out, b) in &[(256usize, 256usize, 1usize), (405, 256, 4096)] {
        let mut store = ParamStore::new();
        let lin = Linear::new(&mut store, "l", inp, out, Init::TorchDefault, &mut rng);
        let x = Tensor::randn([b, inp], &mut rng);
        let mut tape = Tape::new();
        group.throughput(Throughput::Elements((2 * inp * out * b) as u64));
        group.bench_function(
            BenchmarkId::new(format!("linear_{inp}x{out}"), b),
            |bench| {
                bench.iter(|| {
                    let mut g = tape.no_grad(&store);
                    let xv = g.input(&x);
                    let y = lin.forward(&mut g, xv);
                    black_box(g.value(y)[0]);
                })
            },
        );
    }
    for &b in &[1usize, 256] {
        let mut store = ParamStore::new();
        let cell = GruCell::new(&mut store, "gru", 373, 256, &mut rng);
        let x = Tensor::randn([b, 373], &mut rng);
        let h = Tensor::randn([b, 256], &mut rng);
        let mut tape = Tape::new();
        group.throughput(Throughput::Elements((2 * (373 + 256) * 768 * b) as u64));
        group.bench_function(BenchmarkId::new("gru_373x256", b), |bench| {
            bench.iter(|| {
                let mut g = tape.no_grad(&store);
                let (xv, hv) = (g.input(&x), g.input(&h));
                let y = cell.forward(&mut g, xv, hv);
                black_box(g.value(y)[0]);
            })
        });
    }
    for &b in &[1usize, 256] {
        let mut store = ParamStore::new();
        let ens = EnsembleLinear::new(&mut store, "e", 5, 256, 256, Init::TorchDefault, &mut rng);
        let x = Tensor::randn([5, b, 256], &mut rng);
        let mut tape = Tape::new();
        group.throughput(Throughput::Elements((2 * 5 * 256 * 256 * b) as u64));
        group.bench_function(BenchmarkId::new("ensemble_linear_k5_256x256", b), |bench| {
            bench.iter(|| {
                let mut g = tape.no_grad(&store);
                let xv = g.input(&x);
                let y = ens.forward(&mut g, xv);
                black_box(g.value(y)[0]);
            })
        });
    }
    group.finish();
}

fn teacher_wall(c: &mut Criterion) {
    bench_teacher(c, "teacher_update");
    bench_teacher_gemms(c, "teacher_gemms");
}

/// The same two groups in CPU time of the benchmarking thread (`benches/common`).
fn teacher_cpu(c: &mut Criterion<ThreadCpu>) {
    if common::cpu_clock_available("teacher_*_cpu") {
        bench_teacher(c, "teacher_update_cpu");
        bench_teacher_gemms(c, "teacher_gemms_cpu");
    }
}

criterion_group!(benches, teacher_wall, bench_layers);
criterion_group! {
    name = cpu;
    config = common::cpu_criterion();
    targets = teacher_cpu
}
criterion_main!(benches, cpu);
