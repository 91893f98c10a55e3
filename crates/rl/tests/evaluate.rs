//! `Policy::evaluate`: a network whose critic shares the actor's encoders overrides it to run them
//! once; on observations where that is valid (the two groups equal) the PPO loss, its terms and every
//! gradient agree with the default (actor, then critic). The borrowed-input loss used by
//! `Ppo::step_minibatch` gives the same numbers as the copying one.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use wary_nn::{Activation, Grads, Graph, Init, Mlp, ParamId, ParamStore, Tape, Tensor, Var};
use wary_rl::actor_critic::{ActorOut, CriticOut, Memory, Policy, evaluate_separately};
use wary_rl::ppo::{Minibatch, PpoConfig, ppo_loss, ppo_loss_borrowed};

const P: usize = 3; // plain features
const CHUNKS: usize = 2; // encoded chunks of CHUNK values, one shared encoder
const CHUNK: usize = 4;
const OBS: usize = P + CHUNKS * CHUNK;
const ACT: usize = 2;

/// Encoder over chunks of the observation, its features concatenated with the plain part, then an
/// actor trunk and a critic trunk on the same features (the teacher-ref shape in miniature).
struct Shared {
    store: ParamStore,
    enc: Mlp,
    actor: Mlp,
    critic: Mlp,
    log_std: ParamId,
    /// Whether `evaluate` is the override (encoders once) or the default.
    share: bool,
}

impl Shared {
    fn new(share: bool) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut store = ParamStore::new();
        let (e, i) = (Activation::Elu, Init::TorchDefault);
        let x = P + CHUNKS * 3;
        let enc = Mlp::new(&mut store, "enc", &[CHUNK, 5, 3], e, i, i, &mut rng);
        let actor = Mlp::new(&mut store, "actor", &[x, 6, ACT], e, i, i, &mut rng);
        let critic = Mlp::new(&mut store, "critic", &[x, 6, 1], e, i, i, &mut rng);
        let log_std = store.add("log_std", Tensor::full([1, ACT], -0.3));
        Self {
            store,
            enc,
            actor,
            critic,
            log_std,
            share,
        }
    }

    fn features(&self, g: &mut Graph, obs: Var) -> Var {
        let b = g.shape(obs).rows();
        let p = g.slice(obs, 0, P);
        let h = g.slice(obs, P, CHUNKS * CHUNK);
        let h = g.reshape(h, [b * CHUNKS, CHUNK]);
        let e = self.enc.forward(g, h);
        let e = g.reshape(e, [b, CHUNKS * 3]);
        g.concat(&[p, e])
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

impl Policy for Shared {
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
    /// With `share`: the encoders once on `actor_obs`, assuming `critic_obs` holds the same values.
    fn evaluate(
        &self,
        g: &mut Graph,
        actor_obs: Var,
        critic_obs: Var,
        am: Option<Memory<'_>>,
        cm: Option<Memory<'_>>,
    ) -> (ActorOut, CriticOut) {
        if !self.share {
            return evaluate_separately(self, g, actor_obs, critic_obs, am, cm);
        }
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

fn batch(r: usize) -> Minibatch {
    let f = |n: usize, s: f32| (0..n).map(|i| (i as f32 * s).sin()).collect::<Vec<_>>();
    let obs = f(r * OBS, 0.37);
    Minibatch {
        critic_obs: obs.clone(),
        actor_obs: obs,
        actions: f(r * ACT, 0.71),
        old_log_probs: f(r, 1.3).iter().map(|x| x - 1.5).collect(),
        old_mu: f(r * ACT, 0.29),
        old_sigma: vec![0.8; r * ACT],
        target_values: f(r, 0.53),
        returns: f(r, 0.91),
        advantages: f(r, 1.1),
        seq: None,
    }
}

/// `(loss, surrogate, value, entropy, kl)` and the gradients, by parameter name.
type Out = ([f32; 5], Vec<(String, Vec<f32>)>);

fn loss_and_grads(p: &Shared, cfg: &PpoConfig, b: &Minibatch, borrowed: bool) -> Out {
    let mut tape = Tape::new();
    let mut grads = Grads::zeros_like(p.params());
    let mut g = tape.graph(p.params());
    let t = if borrowed {
        ppo_loss_borrowed(&mut g, p, cfg, b)
    } else {
        ppo_loss(&mut g, p, cfg, b)
    };
    let vals = [
        g.scalar(t.loss),
        g.scalar(t.surrogate),
        g.scalar(t.value),
        g.scalar(t.entropy),
        t.kl,
    ];
    g.backward(t.loss, &mut grads);
    let gs = p
        .params()
        .ids()
        .map(|id| {
            (
                p.params().name(id).to_string(),
                grads.get(id).data().to_vec(),
            )
        })
        .collect();
    (vals, gs)
}

#[test]
fn shared_encoder_override_matches_the_default_evaluate() {
    for clipped in [true, false] {
        let cfg = PpoConfig {
            use_clipped_value_loss: clipped,
            ..PpoConfig::default()
        };
        let b = batch(9);
        let (shared, separate) = (Shared::new(true), Shared::new(false));
        let (vs, gs) = loss_and_grads(&shared, &cfg, &b, true);
        let (vd, gd) = loss_and_grads(&separate, &cfg, &b, true);
        for (i, (x, y)) in vs.iter().zip(&vd).enumerate() {
            assert!(
                x.is_finite() && (x - y).abs() <= 1e-6 * (1.0 + y.abs()),
                "term {i}: {x} vs {y}"
            );
        }
        let mut nonzero = 0;
        for ((name, a), (_, d)) in gs.iter().zip(&gd) {
            for (x, y) in a.iter().zip(d) {
                // the encoder gradient sums the two heads' shares in another order
                assert!(
                    (x - y).abs() <= 1e-5 * (1.0 + y.abs()),
                    "{name}: {x} vs {y}"
                );
                nonzero += (*y != 0.0) as usize;
            }
        }
        assert!(nonzero > 50, "only {nonzero} non-zero gradient entries");
        // the encoder really gets gradient from both heads
        let enc: f32 = gs
            .iter()
            .filter(|(n, _)| n.starts_with("enc."))
            .flat_map(|(_, g)| g.iter().map(|x| x.abs()))
            .sum();
        assert!(enc > 0.0);
    }
}

#[test]
fn borrowed_and_copied_batches_give_identical_losses_and_gradients() {
    let cfg = PpoConfig::default();
    let b = batch(7);
    for share in [true, false] {
        let p = Shared::new(share);
        let (v1, g1) = loss_and_grads(&p, &cfg, &b, true);
        let (v2, g2) = loss_and_grads(&p, &cfg, &b, false);
        assert_eq!(v1, v2);
        assert_eq!(g1, g2);
    }
}
