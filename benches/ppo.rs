//! One PPO minibatch update (forward, loss, backward, clip, Adam) of the teacher-ref actor-critic
//! (ARCHITECTURE.md §3) at 4096 samples, one thread: the network and loss terms of the PyTorch anchor
//! (`Teacher` and `ppo_loss` in ../shared/anchors/nn/student_ref.py, timed by
//! `bench_torch.py --threads 1 --only teacher`).
//!
//! Teacher-ref: per-foot extero encoder 52→80→60 shared over the 4 feet (240 out), privileged encoder
//! 50→64→32 (both with linear outputs, as the anchor), and on their features concatenated with the
//! proprioception, the actor trunk (133+240+32)→256→160→128→16 and the critic trunk →256→160→128→1
//! (ELU on hidden layers), learned log-std: `wary_policy::Teacher` with `share_encoders = true`, so the
//! encoders run once per update and feed both trunks (the actor and critic groups are the same).
//! Loss: clipped surrogate + unclipped MSE value loss (coefficient 1) − entropy bonus (our
//! coefficient 0.01; the anchor's is 0.005), global-norm clip 1.0, Adam.
//!
//! `cargo bench -p wary --bench ppo -- --noplot` (wall time, and `ppo_minibatch_update_cpu` in CPU
//! time of the benchmarking thread, see `benches/common`; the PyTorch peer of both clocks is
//! `benches/anchors/teacher_gemms.py`).

use std::hint::black_box;

use criterion::measurement::Measurement;
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use wary_nn::Tensor;
use wary_policy::obs::{ACTION_DIM as ACT, TEACHER_OBS_DIM as OBS};
use wary_policy::{Teacher, TeacherConfig};
use wary_rl::ppo::{Minibatch, Ppo, PpoConfig, Schedule};

mod common;
use common::ThreadCpu;

fn batch(n: usize, rng: &mut ChaCha8Rng) -> Minibatch {
    let r = |len: usize, rng: &mut ChaCha8Rng| Tensor::randn([len], rng).into_vec();
    let obs = r(n * OBS, rng);
    Minibatch {
        critic_obs: obs.clone(),
        actor_obs: obs,
        actions: r(n * ACT, rng),
        old_log_probs: r(n, rng).iter().map(|x| x - 15.0).collect(),
        old_mu: r(n * ACT, rng),
        old_sigma: vec![1.0; n * ACT],
        target_values: r(n, rng),
        returns: r(n, rng),
        advantages: r(n, rng),
        seq: None,
    }
}

fn bench<M: Measurement>(c: &mut Criterion<M>, name: &str) {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    // The anchor's design: one pair of encoders feeding both trunks.
    let cfg = TeacherConfig {
        share_encoders: true,
        ..TeacherConfig::default()
    };
    let mut teacher = Teacher::new(&cfg, &mut rng).expect("valid config");
    let mut group = c.benchmark_group(name);
    group.sample_size(20);
    common::flat(&mut group);
    let n = 4096usize;
    {
        let b = batch(n, &mut rng);
        let cfg = PpoConfig {
            schedule: Schedule::Fixed,
            use_clipped_value_loss: false,
            ..PpoConfig::default()
        };
        let mut ppo = Ppo::new(cfg, &teacher).expect("valid config");
        group.throughput(Throughput::Elements(n as u64));
        group.bench_with_input(BenchmarkId::new("teacher_ref", n), &b, |bench, b| {
            bench.iter(|| {
                black_box(
                    ppo.step_minibatch(&mut teacher, black_box(b))
                        .expect("finite"),
                )
            });
        });
    }
    group.finish();
}

fn wall(c: &mut Criterion) {
    bench(c, "ppo_minibatch_update");
}

/// The same update in CPU time of the benchmarking thread (`benches/common`).
fn cpu(c: &mut Criterion<ThreadCpu>) {
    if common::cpu_clock_available("ppo_minibatch_update_cpu") {
        bench(c, "ppo_minibatch_update_cpu");
    }
}

criterion_group!(benches, wall);
criterion_group! {
    name = cpu_group;
    config = common::cpu_criterion();
    targets = cpu
}
criterion_main!(benches, cpu_group);
