//! One PPO minibatch update (forward, loss, backward, clip, Adam) of the teacher-ref actor-critic
//! (ARCHITECTURE.md §3) at 4096 samples, one thread: the network and loss terms of the PyTorch anchor
//! (`Teacher` and `ppo_loss` in ../shared/anchors/nn/student_ref.py, timed by
//! `bench_torch.py --threads 1 --only teacher`).
//!
//! Teacher-ref: per-foot extero encoder 52→80→60 shared over the 4 feet (240 out), privileged encoder
//! 50→64→32 (both with linear outputs, as the anchor), and on their features concatenated with the
//! proprioception, the actor trunk (133+240+32)→256→160→128→16 and the critic trunk →256→160→128→1
//! (ELU on hidden layers), learned log-std. The encoders run once per update and feed both trunks
//! ([`Policy::evaluate`] is overridden; the actor and critic observation groups are the same).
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
use wary_nn::{Activation, Graph, Init, Mlp, ParamId, ParamStore, Tensor, Var};
use wary_rl::actor_critic::{ActorOut, CriticOut, Memory, Policy};
use wary_rl::ppo::{Minibatch, Ppo, PpoConfig, Schedule};

mod common;
use common::ThreadCpu;

const PROPRIO: usize = 133;
const HEIGHTS: usize = 208;
const PRIV: usize = 50;
const OBS: usize = PROPRIO + HEIGHTS + PRIV;
const ACT: usize = 16;

struct Teacher {
    store: ParamStore,
    extero: Mlp,
    privileged: Mlp,
    actor: Mlp,
    critic: Mlp,
    log_std: ParamId,
}

impl Teacher {
    fn new(rng: &mut ChaCha8Rng) -> Self {
        let mut store = ParamStore::new();
        let (e, i) = (Activation::Elu, Init::TorchDefault);
        let x = PROPRIO + 240 + 32;
        let extero = Mlp::new(&mut store, "extero", &[52, 80, 60], e, i, i, rng);
        let privileged = Mlp::new(&mut store, "priv", &[PRIV, 64, 32], e, i, i, rng);
        let actor = Mlp::new(&mut store, "actor", &[x, 256, 160, 128, ACT], e, i, i, rng);
        let critic = Mlp::new(&mut store, "critic", &[x, 256, 160, 128, 1], e, i, i, rng);
        let log_std = store.add("log_std", Tensor::zeros([1, ACT]));
        Self {
            store,
            extero,
            privileged,
            actor,
            critic,
            log_std,
        }
    }

    /// `obs: [B, 391]` → the trunks' input `[B, 133 + 240 + 32]`.
    fn features(&self, g: &mut Graph, obs: Var) -> Var {
        let b = g.shape(obs).rows();
        let p = g.slice(obs, 0, PROPRIO);
        let h = g.slice(obs, PROPRIO, HEIGHTS);
        let h = g.reshape(h, [4 * b, 52]);
        let e = self.extero.forward(g, h);
        let e = g.reshape(e, [b, 240]);
        let s = g.slice(obs, PROPRIO + HEIGHTS, PRIV);
        let s = self.privileged.forward(g, s);
        g.concat(&[p, e, s])
    }

    fn actor_out(&self, g: &mut Graph, x: Var) -> ActorOut {
        let mean = self.actor.forward(g, x);
        let ls = g.param(self.log_std);
        let log_std = g.clamp(ls, -5.0, 2.0);
        ActorOut {
            mean,
            log_std,
            hidden: None,
        }
    }
}

impl Policy for Teacher {
    fn params(&self) -> &ParamStore {
        &self.store
    }
    fn params_mut(&mut self) -> &mut ParamStore {
        &mut self.store
    }
    fn actor_dim(&self) -> usize {
        OBS
    }
    fn critic_dim(&self) -> usize {
        OBS
    }
    fn action_dim(&self) -> usize {
        ACT
    }
    fn actor(&self, g: &mut Graph, obs: Var, _: Option<Memory<'_>>) -> ActorOut {
        let x = self.features(g, obs);
        self.actor_out(g, x)
    }
    fn critic(&self, g: &mut Graph, obs: Var, _: Option<Memory<'_>>) -> CriticOut {
        let x = self.features(g, obs);
        CriticOut {
            value: self.critic.forward(g, x),
            hidden: None,
        }
    }
    /// The encoders once, on the actor observation: assumes the critic observation is the same
    /// (a teacher whose actor sees the privileged state), so `critic_obs` is not read.
    fn evaluate(
        &self,
        g: &mut Graph,
        actor_obs: Var,
        _critic_obs: Var,
        _: Option<Memory<'_>>,
        _: Option<Memory<'_>>,
    ) -> (ActorOut, CriticOut) {
        let x = self.features(g, actor_obs);
        let a = self.actor_out(g, x);
        let value = self.critic.forward(g, x);
        (
            a,
            CriticOut {
                value,
                hidden: None,
            },
        )
    }
}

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
    let mut teacher = Teacher::new(&mut rng);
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
