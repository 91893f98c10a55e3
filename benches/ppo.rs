//! One PPO minibatch update (forward, loss, backward, clip, Adam) of the teacher-ref actor-critic
//! (ARCHITECTURE.md §3) at 4096 samples, one thread.
//!
//! Teacher-ref: per-foot extero encoder 52→80→60 shared over the 4 feet (240 out), privileged encoder
//! 50→64→32, actor (133+240+32)→256→160→128→16, critic with its own encoders and the same trunk → 1,
//! ELU everywhere, learned log-std. `cargo bench --bench ppo -- --noplot`

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use wary_nn::{Activation, Graph, Init, Mlp, ParamId, ParamStore, Tensor, Var};
use wary_rl::actor_critic::{ActorOut, CriticOut, Memory, Policy};
use wary_rl::ppo::{Minibatch, Ppo, PpoConfig, Schedule};

const PROPRIO: usize = 133;
const HEIGHTS: usize = 208;
const PRIV: usize = 50;
const OBS: usize = PROPRIO + HEIGHTS + PRIV;
const ACT: usize = 16;

struct Branch {
    extero: Mlp,
    privileged: Mlp,
    trunk: Mlp,
}

impl Branch {
    fn new(store: &mut ParamStore, name: &str, out: usize, rng: &mut ChaCha8Rng) -> Self {
        let i = Init::TorchDefault;
        Self {
            extero: Mlp::new(
                store,
                &format!("{name}.extero"),
                &[52, 80, 60],
                Activation::Elu,
                i,
                i,
                rng,
            ),
            privileged: Mlp::new(
                store,
                &format!("{name}.priv"),
                &[PRIV, 64, 32],
                Activation::Elu,
                i,
                i,
                rng,
            ),
            trunk: Mlp::new(
                store,
                &format!("{name}.trunk"),
                &[PROPRIO + 240 + 32, 256, 160, 128, out],
                Activation::Elu,
                i,
                i,
                rng,
            ),
        }
    }

    /// `obs: [B, 391]` → `[B, out]`.
    fn forward(&self, g: &mut Graph, obs: Var) -> Var {
        let b = g.shape(obs).rows();
        let p = g.slice(obs, 0, PROPRIO);
        let h = g.slice(obs, PROPRIO, HEIGHTS);
        let h = g.reshape(h, [4 * b, 52]);
        let e = self.extero.forward_out(g, h, Activation::Elu);
        let e = g.reshape(e, [b, 240]);
        let s = g.slice(obs, PROPRIO + HEIGHTS, PRIV);
        let s = self.privileged.forward_out(g, s, Activation::Elu);
        let x = g.concat(&[p, e, s]);
        self.trunk.forward(g, x)
    }
}

struct Teacher {
    store: ParamStore,
    actor: Branch,
    critic: Branch,
    log_std: ParamId,
}

impl Teacher {
    fn new(rng: &mut ChaCha8Rng) -> Self {
        let mut store = ParamStore::new();
        let actor = Branch::new(&mut store, "actor", ACT, rng);
        let critic = Branch::new(&mut store, "critic", 1, rng);
        let log_std = store.add("log_std", Tensor::zeros([1, ACT]));
        Self {
            store,
            actor,
            critic,
            log_std,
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
        let mean = self.actor.forward(g, obs);
        let ls = g.param(self.log_std);
        let log_std = g.clamp(ls, -5.0, 2.0);
        ActorOut {
            mean,
            log_std,
            hidden: None,
        }
    }
    fn critic(&self, g: &mut Graph, obs: Var, _: Option<Memory<'_>>) -> CriticOut {
        CriticOut {
            value: self.critic.forward(g, obs),
            hidden: None,
        }
    }
}

fn batch(n: usize, rng: &mut ChaCha8Rng) -> Minibatch {
    let r = |len: usize, rng: &mut ChaCha8Rng| Tensor::randn([len], rng).into_vec();
    Minibatch {
        actor_obs: r(n * OBS, rng),
        critic_obs: r(n * OBS, rng),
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

fn bench(c: &mut Criterion) {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut teacher = Teacher::new(&mut rng);
    let mut group = c.benchmark_group("ppo_minibatch_update");
    group.sample_size(20);
    let n = 4096usize;
    {
        let b = batch(n, &mut rng);
        let cfg = PpoConfig {
            schedule: Schedule::Fixed,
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

criterion_group!(benches, bench);
criterion_main!(benches);
