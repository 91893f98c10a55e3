//! Policy-rate env steps per second of the locomotion task: 1 and 64 robots, random actions, on the
//! default mixed curriculum terrain, on 1 and 2 rayon threads.
//!
//! `cargo bench --bench sim -- --noplot`. Throughput is in env steps (one policy step of one robot =
//! 4 physics steps of 5 ms); `step` is physics + rewards + resets, `step+observe` adds the 133 + 2×208 +
//! 208 + 50 observation values per robot (true and noisy foot scans).

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;
use wary_sim::task::obs::{HEIGHTS_DIM, PRIVILEGED_DIM, PROPRIO_DIM};
use wary_sim::task::{LocomotionTask, Observations, StepOutputs, TaskConfig};

struct Bufs {
    actions: Vec<Vec<f32>>,
    reward: Vec<f32>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    proprio: Vec<f32>,
    truth: Vec<f32>,
    noisy: Vec<f32>,
    missing: Vec<f32>,
    privileged: Vec<f32>,
    k: usize,
}

impl Bufs {
    fn new(n: usize, act: usize) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let actions = (0..32)
            .map(|_| {
                (0..n * act)
                    .map(|_| rng.random_range(-1.0f32..1.0))
                    .collect()
            })
            .collect();
        Bufs {
            actions,
            reward: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            proprio: vec![0.0; n * PROPRIO_DIM],
            truth: vec![0.0; n * HEIGHTS_DIM],
            noisy: vec![0.0; n * HEIGHTS_DIM],
            missing: vec![0.0; n * HEIGHTS_DIM],
            privileged: vec![0.0; n * PRIVILEGED_DIM],
            k: 0,
        }
    }

    fn step(&mut self, task: &mut LocomotionTask, observe: bool) {
        self.k = (self.k + 1) % self.actions.len();
        task.step(
            &self.actions[self.k],
            StepOutputs {
                reward: &mut self.reward,
                terminated: &mut self.terminated,
                truncated: &mut self.truncated,
            },
        );
        if observe {
            task.observe(Observations {
                proprio: &mut self.proprio,
                heights_true: &mut self.truth,
                heights_noisy: &mut self.noisy,
                heights_missing: &mut self.missing,
                privileged: &mut self.privileged,
            });
        }
        black_box(&self.reward);
    }
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("policy_step");
    group.sample_size(10);
    group.warm_up_time(std::time::Duration::from_secs(1));
    group.measurement_time(std::time::Duration::from_secs(4));
    for envs in [1usize, 64] {
        for threads in [1usize, 2] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let cfg = TaskConfig {
                num_envs: envs,
                ..TaskConfig::default()
            };
            let mut task = pool.install(|| LocomotionTask::new(cfg, 0)).unwrap();
            let mut bufs = Bufs::new(envs, task.action_dim());
            group.throughput(Throughput::Elements(envs as u64));
            for observe in [false, true] {
                let name = if observe { "step+observe" } else { "step" };
                group.bench_function(
                    BenchmarkId::new(name, format!("{envs}envs_{threads}threads")),
                    |b| b.iter(|| pool.install(|| bufs.step(&mut task, observe))),
                );
            }
        }
    }
    group.finish();

    // Solver settings at 64 envs on one thread: iterations × internal PGS iterations, joint warm start.
    let mut group = c.benchmark_group("solver");
    group.sample_size(10);
    group.warm_up_time(std::time::Duration::from_secs(1));
    group.measurement_time(std::time::Duration::from_secs(4));
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    for (iters, pgs, warm) in [(8, 1, false), (4, 1, false), (4, 1, true), (2, 2, true)] {
        let mut cfg = TaskConfig {
            num_envs: 64,
            ..TaskConfig::default()
        };
        cfg.physics.solver_iterations = iters;
        cfg.physics.pgs_iterations = pgs;
        cfg.physics.warmstart_joints = warm;
        let mut task = pool.install(|| LocomotionTask::new(cfg, 0)).unwrap();
        let mut bufs = Bufs::new(64, task.action_dim());
        group.throughput(Throughput::Elements(64));
        let name = format!("i{iters}_pgs{pgs}{}", if warm { "_warm" } else { "" });
        group.bench_function(BenchmarkId::new("step", name), |b| {
            b.iter(|| pool.install(|| bufs.step(&mut task, false)))
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
