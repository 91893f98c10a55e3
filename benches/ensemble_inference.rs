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
//! ```
//!
//! At the end it runs the peer itself (when `.venv-anchors` exists; `WARY_PEER=0` skips it) and
//! prints the issue's table: wary's CPU-time medians beside ORT's and PyTorch's, and their ratios.

use std::hint::black_box;

use criterion::measurement::Measurement;
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group};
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

/// criterion's median (ns) of `group/id/batch`, from its estimates file.
fn median_ns(root: &std::path::Path, group: &str, id: &str, batch: usize) -> Option<f64> {
    let path = root
        .join(group)
        .join(id.replace('/', "_"))
        .join(batch.to_string())
        .join("new/estimates.json");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()?;
    v["median"]["point_estimate"].as_f64()
}

/// After the benches: the table of the issue, wary's CPU-time medians beside the in-repo peer's
/// (`benches/anchors/student_infer.py`, run now, back to back, when `.venv-anchors` exists; set
/// `WARY_PEER=0` to skip it).
fn summary() {
    let target = std::env::var_os("CARGO_TARGET_DIR").map_or_else(
        || std::path::PathBuf::from("target"),
        std::path::PathBuf::from,
    );
    let root = target.join("criterion");
    let py = std::path::Path::new(".venv-anchors/bin/python");
    let mut peer: Vec<serde_json::Value> = Vec::new();
    if std::env::var("WARY_PEER").as_deref() == Ok("0") {
        println!("peer skipped (WARY_PEER=0)");
    } else if py.exists() {
        match std::process::Command::new(py)
            .args([
                "-W",
                "ignore",
                "benches/anchors/student_infer.py",
                "--threads",
                "1",
                "--ort",
            ])
            .stderr(std::process::Stdio::null())
            .output()
        {
            Ok(o) => {
                peer = String::from_utf8_lossy(&o.stdout)
                    .lines()
                    .filter_map(|l| serde_json::from_str(l).ok())
                    .collect()
            }
            Err(e) => eprintln!("peer not run: {e}"),
        }
    } else {
        println!(
            "peer not run (python3 -m venv .venv-anchors && .venv-anchors/bin/pip install -r benches/anchors/requirements.txt)"
        );
    }
    println!(
        "\nCPU time of one control step, one thread, medians (wary: criterion above; peer: {}):",
        if peer.is_empty() {
            "not run"
        } else {
            "run just now"
        }
    );
    println!(
        "| (K, D), batch | wary batched | wary, own masks | wary naive | ORT | ORT, mean-mask belief | PyTorch batched | wary / ORT | wary own masks / ORT |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    let us = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.1} µs"));
    for (k, d) in CASES {
        for n in BATCHES {
            let id = format!("K{k}_D{d}");
            let g = "ensemble_inference_cpu";
            let w = median_ns(&root, g, &format!("batched_{id}"), n).map(|v| v / 1e3);
            let wm = median_ns(&root, g, &format!("batched_with_masks_{id}"), n).map(|v| v / 1e3);
            let wn = median_ns(&root, g, &format!("naive_{id}"), n).map(|v| v / 1e3);
            let row = peer.iter().find(|r| {
                r["k"].as_u64() == Some(k as u64)
                    && r["d"].as_u64() == Some(d as u64)
                    && r["batch"].as_u64() == Some(n as u64)
            });
            let f = |key: &str| row.and_then(|r| r[key].as_f64());
            let ort = f("cpu_ort_batched_us");
            let ratio = |a: Option<f64>| match (a, ort) {
                (Some(a), Some(b)) => format!("{:.2}", a / b),
                _ => "-".into(),
            };
            println!(
                "| ({k},{d}), {n} | {} | {} | {} | {} | {} | {} | {} | {} |",
                us(w),
                us(wm),
                us(wn),
                us(ort),
                us(f("cpu_ort_mean_belief_us")),
                us(f("cpu_torch_batched_us")),
                ratio(w),
                ratio(wm)
            );
        }
    }
}

fn main() {
    benches();
    cpu_group();
    Criterion::default().configure_from_args().final_summary();
    summary();
}
