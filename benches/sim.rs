//! Policy-rate env steps per second of the locomotion task: 1 and 64 robots, random actions, on the
//! default mixed curriculum terrain, on 1 and 2 rayon threads.
//!
//! `cargo bench --bench sim -- --noplot`. Throughput is in env steps (one policy step of one robot =
//! 4 physics steps of 5 ms); `step` is physics + rewards + resets, `step+observe` adds the 133 + 2×208 +
//! 208 + 50 observation values per robot (true and noisy foot scans). The task is
//! `TaskConfig::default()` with `num_envs` set: the default layout of 16 robots per rapier world (one
//! world for 1 env, four for 64) and the default physics.
//!
//! - `policy_step`: wall time (criterion's default clock).
//! - `policy_step_cpu`: the same `step+observe` cases timed by the process's CPU time, all threads
//!   ([`wary::cli::process_cpu_seconds`]), so its throughput is env steps per CPU-second — the per-core
//!   figure, which holds on a busy machine; on two threads it also shows any parallel overhead.
//! - `solver`: 64 envs on one thread, `step+observe`, wall time, for solver settings other than the
//!   default (2 solver iterations × 4 PGS, 1 stabilisation iteration, joint warm start): the previous
//!   4 × 1, 3 × 2, 8 × 1, and 2 × 4 without the stabilisation pass.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;
use std::time::Duration;
use wary::cli::process_cpu_seconds;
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

fn task(envs: usize, threads: usize, cfg: TaskConfig) -> (rayon::ThreadPool, LocomotionTask) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    let cfg = TaskConfig {
        num_envs: envs,
        ..cfg
    };
    let task = pool.install(|| LocomotionTask::new(cfg, 0)).unwrap();
    (pool, task)
}

/// A group of few, short samples: one sample steps whole batches of robots.
fn short_group<'a>(
    c: &'a mut Criterion,
    name: &str,
) -> criterion::BenchmarkGroup<'a, criterion::measurement::WallTime> {
    let mut group = c.benchmark_group(name);
    group.sample_size(10);
    group.warm_up_time(Duration::from_secs(1));
    group.measurement_time(Duration::from_secs(4));
    group
}

fn bench(c: &mut Criterion) {
    let mut group = short_group(c, "policy_step");
    for envs in [1usize, 64] {
        for threads in [1usize, 2] {
            let (pool, mut task) = task(envs, threads, TaskConfig::default());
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

    // CPU time instead of wall time: env steps per CPU-second.
    let mut group = short_group(c, "policy_step_cpu");
    for envs in [1usize, 64] {
        for threads in [1usize, 2] {
            let (pool, mut task) = task(envs, threads, TaskConfig::default());
            let mut bufs = Bufs::new(envs, task.action_dim());
            group.throughput(Throughput::Elements(envs as u64));
            group.bench_function(
                BenchmarkId::new("step+observe", format!("{envs}envs_{threads}threads")),
                |b| {
                    b.iter_custom(|iters| {
                        let c0 = process_cpu_seconds();
                        pool.install(|| {
                            for _ in 0..iters {
                                bufs.step(&mut task, true);
                            }
                        });
                        Duration::from_secs_f64(process_cpu_seconds() - c0)
                    })
                },
            );
        }
    }
    group.finish();

    // Solver settings at 64 envs on one thread: iterations × internal PGS iterations, stabilisation.
    let mut group = short_group(c, "solver");
    for (iters, pgs, stab) in [(4, 1, 1), (3, 2, 1), (8, 1, 1), (2, 4, 0)] {
        let mut cfg = TaskConfig::default();
        cfg.physics.solver_iterations = iters;
        cfg.physics.pgs_iterations = pgs;
        cfg.physics.stabilization_iterations = stab;
        let (pool, mut task) = task(64, 1, cfg);
        let mut bufs = Bufs::new(64, task.action_dim());
        group.throughput(Throughput::Elements(64));
        let name = format!("i{iters}_pgs{pgs}_stab{stab}");
        group.bench_function(BenchmarkId::new("step+observe", name), |b| {
            b.iter(|| pool.install(|| bufs.step(&mut task, true)))
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
