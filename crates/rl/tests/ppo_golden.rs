//! Contract: the PPO loss (clipped surrogate, clipped value loss, entropy bonus), its gradients, the
//! KL estimate and the adaptive-KL learning-rate steps equal rsl_rl's PyTorch computation; the loss
//! passes the shared finite-difference check.
//!
//! Golden numbers from PyTorch 2.15 (float32), made by this script (rsl_rl's `PPO.update` body):
//! ```python
//! import torch, math
//! def make():
//!     shapes=[("actor.0.weight",(5,3)),("actor.0.bias",(5,)),("actor.2.weight",(2,5)),("actor.2.bias",(2,)),
//!             ("critic.0.weight",(5,4)),("critic.0.bias",(5,)),("critic.2.weight",(1,5)),("critic.2.bias",(1,)),("log_std",(1,2))]
//!     ps={}; c=0
//!     for n,s in shapes:
//!         k=math.prod(s)
//!         ps[n]=torch.tensor([0.5*math.cos(0.7*(c+j)) for j in range(k)]).reshape(s).requires_grad_(True); c+=k
//!     with torch.no_grad(): ps["log_std"].copy_(torch.tensor([[-0.2,0.1]]))
//!     return shapes, ps
//! R=6
//! f=lambda fn,n,d: torch.tensor([[fn(i*d+j) for j in range(d)] for i in range(n)])
//! ao=f(lambda k: math.sin(0.3*k+0.1),R,3); co=f(lambda k: math.cos(0.2*k),R,4)
//! act=f(lambda k: 0.5*math.sin(1.3*k),R,2)
//! old_lp=torch.tensor([-2.5+0.3*math.sin(i) for i in range(R)])
//! old_mu=f(lambda k: 0.1*math.cos(k),R,2); old_sigma=f(lambda k: 0.8+0.1*math.sin(k),R,2)
//! tv=torch.tensor([0.2*math.cos(0.5*i) for i in range(R)]); ret=torch.tensor([math.sin(0.9*i) for i in range(R)])
//! adv=torch.tensor([math.cos(1.1*i) for i in range(R)])
//! clip=0.2; vcoef=1.0; ecoef=0.01
//! def fwd(ps):
//!     h=torch.nn.functional.elu(ao@ps["actor.0.weight"].T+ps["actor.0.bias"]); mu=h@ps["actor.2.weight"].T+ps["actor.2.bias"]
//!     hc=torch.nn.functional.elu(co@ps["critic.0.weight"].T+ps["critic.0.bias"]); v=(hc@ps["critic.2.weight"].T+ps["critic.2.bias"]).squeeze(-1)
//!     std=ps["log_std"].clamp(-5.0,2.0).exp().expand_as(mu)
//!     return mu,std,v,torch.distributions.Normal(mu,std)
//! def loss_of(ps):
//!     mu,std,v,d=fwd(ps)
//!     lp=d.log_prob(act).sum(-1); ent=d.entropy().sum(-1)
//!     with torch.no_grad():
//!         kl=torch.sum(torch.log(std/old_sigma+1.e-5)+(torch.square(old_sigma)+torch.square(old_mu-mu))/(2.0*torch.square(std))-0.5,axis=-1).mean()
//!     ratio=torch.exp(lp-old_lp)
//!     surr=torch.max(-adv*ratio,-adv*torch.clamp(ratio,1-clip,1+clip)).mean()
//!     vc=tv+(v-tv).clamp(-clip,clip); vl=torch.max((v-ret).pow(2),(vc-ret).pow(2)).mean()
//!     return surr+vcoef*vl-ecoef*ent.mean(),surr,vl,ent.mean(),kl
//! shapes,ps=make(); loss,*_=loss_of(ps); loss.backward()   # -> loss terms and every .grad
//! for desired,steps in [(0.01,4),(10.0,7)]:                # adaptive KL: lr before each step
//!     shapes,ps=make(); params=[ps[n] for n,_ in shapes]
//!     opt=torch.optim.Adam(params,lr=1e-3); lr=1e-3
//!     for _ in range(steps):
//!         loss,surr,vl,ent,kl=loss_of(ps)
//!         if kl>desired*2.0: lr=max(1e-5,lr/1.5)
//!         elif kl<desired/2.0 and kl>0.0: lr=min(1e-2,lr*1.5)
//!         for g in opt.param_groups: g["lr"]=lr
//!         opt.zero_grad(); loss.backward(); torch.nn.utils.clip_grad_norm_(params,1.0); opt.step()
//! ```

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use wary_nn::gradcheck::{GradCheck, assert_gradients};
use wary_nn::{Activation, Grads, Tape};
use wary_rl::actor_critic::{ActorCritic, ActorCriticConfig, Policy};
use wary_rl::ppo::{Minibatch, Ppo, PpoConfig, ppo_loss};

fn policy() -> ActorCritic {
    let cfg = ActorCriticConfig {
        actor_hidden: vec![5],
        critic_hidden: vec![5],
        activation: Activation::Elu,
        ..ActorCriticConfig::default()
    };
    let mut p = ActorCritic::new(3, 4, 2, &cfg, &mut ChaCha8Rng::seed_from_u64(0)).unwrap();
    let names: Vec<String> = p.params().iter().map(|(_, n, _)| n.to_string()).collect();
    assert_eq!(
        names,
        [
            "actor.0.weight",
            "actor.0.bias",
            "actor.2.weight",
            "actor.2.bias",
            "critic.0.weight",
            "critic.0.bias",
            "critic.2.weight",
            "critic.2.bias",
            "log_std"
        ]
    );
    let mut c = 0usize;
    let ids: Vec<_> = p.params().ids().collect();
    for id in ids {
        let t = p.params_mut().get_mut(id);
        for x in t.data_mut() {
            *x = (0.5 * (0.7 * c as f64).cos()) as f32;
            c += 1;
        }
    }
    let ls = p.log_std_param();
    p.params_mut()
        .get_mut(ls)
        .data_mut()
        .copy_from_slice(&[-0.2, 0.1]);
    p
}

fn batch() -> Minibatch {
    let r = 6;
    let f = |g: &dyn Fn(f64) -> f64, d: usize| -> Vec<f32> {
        (0..r * d).map(|k| g(k as f64) as f32).collect()
    };
    Minibatch {
        actor_obs: f(&|k| (0.3 * k + 0.1).sin(), 3),
        critic_obs: f(&|k| (0.2 * k).cos(), 4),
        actions: f(&|k| 0.5 * (1.3 * k).sin(), 2),
        old_log_probs: f(&|i| -2.5 + 0.3 * i.sin(), 1),
        old_mu: f(&|k| 0.1 * k.cos(), 2),
        old_sigma: f(&|k| 0.8 + 0.1 * k.sin(), 2),
        target_values: f(&|i| 0.2 * (0.5 * i).cos(), 1),
        returns: f(&|i| (0.9 * i).sin(), 1),
        advantages: f(&|i| (1.1 * i).cos(), 1),
        seq: None,
    }
}

fn close(a: f32, b: f64, rtol: f64, what: &str) {
    let tol = 1e-6 + rtol * b.abs();
    assert!(((a as f64) - b).abs() <= tol, "{what}: {a} vs PyTorch {b}");
}

#[test]
fn ppo_loss_terms_and_gradients_match_pytorch() {
    let p = policy();
    let cfg = PpoConfig::default();
    let b = batch();
    let mut tape = Tape::new();
    let mut grads = Grads::zeros_like(p.params());
    let mut g = tape.graph(p.params());
    let t = ppo_loss(&mut g, &p, &cfg, &b);
    close(g.scalar(t.loss), 5.477131009e-01, 1e-5, "loss");
    close(g.scalar(t.surrogate), 3.004955314e-02, 1e-4, "surrogate");
    close(g.scalar(t.value), 5.450423360e-01, 1e-5, "value loss");
    close(g.scalar(t.entropy), 2.737877131e+00, 1e-6, "entropy");
    close(t.kl, 6.487004161e-01, 1e-5, "kl");
    g.backward(t.loss, &mut grads);
    let want: &[(&str, &[f64])] = &[
        (
            "actor.0.weight",
            &[
                5.881947000e-03,
                -2.918831073e-03,
                -1.145887747e-02,
                -1.453515049e-02,
                1.704640570e-03,
                1.779216342e-02,
                -3.240256757e-02,
                1.179668400e-02,
                5.494216457e-02,
                -1.720649749e-02,
                2.602613531e-02,
                6.693392992e-02,
                -3.066821024e-02,
                -1.056244783e-02,
                1.048682258e-02,
            ],
        ),
        (
            "actor.0.bias",
            &[
                -2.705897950e-02,
                2.248997986e-02,
                9.897764027e-02,
                9.141066670e-02,
                6.397743523e-02,
            ],
        ),
        (
            "actor.2.weight",
            &[
                8.944202214e-02,
                -7.988158613e-02,
                -1.994339675e-01,
                -1.097493619e-01,
                -1.592967957e-01,
                6.310949475e-02,
                -7.556597143e-02,
                -5.161624402e-02,
                -9.914835915e-03,
                -1.109826937e-01,
            ],
        ),
        ("actor.2.bias", &[-3.500750959e-01, -1.358225942e-01]),
        (
            "critic.0.weight",
            &[
                1.650388986e-01,
                1.139796972e-01,
                5.837648362e-02,
                4.459822376e-04,
                2.723863125e-01,
                1.836629808e-01,
                8.761761338e-02,
                -1.192079205e-02,
                2.404375225e-01,
                1.595640779e-01,
                7.232934982e-02,
                -1.778894477e-02,
                1.016121283e-01,
                6.854475290e-02,
                3.274471313e-02,
                -4.360754509e-03,
                -6.060170755e-02,
                -3.745356202e-02,
                -1.281226799e-02,
                1.233981084e-02,
            ],
        ),
        (
            "critic.0.bias",
            &[
                8.834841847e-02,
                2.191310823e-01,
                1.385324299e-01,
                1.015902758e-01,
                -2.355620451e-02,
            ],
        ),
        (
            "critic.2.weight",
            &[
                2.861597240e-01,
                -6.238539219e-01,
                3.196985424e-01,
                -6.388642192e-01,
                3.497898877e-01,
            ],
        ),
        ("critic.2.bias", &[-3.954848945e-01]),
        ("log_std", &[-3.429492116e-01, 2.980651893e-02]),
    ];
    for (name, w) in want {
        let id = p.params().id(name).unwrap();
        let got = grads.get(id).data();
        assert_eq!(got.len(), w.len(), "{name}");
        for (k, (&a, &b)) in got.iter().zip(w.iter()).enumerate() {
            assert!(
                ((a as f64) - b).abs() <= 2e-6 + 1e-4 * b.abs(),
                "grad {name}[{k}]: {a} vs PyTorch {b}"
            );
        }
    }
}

fn adaptive_run(desired_kl: f32, steps: usize) -> (Vec<f32>, ActorCritic) {
    let mut p = policy();
    let cfg = PpoConfig {
        desired_kl,
        ..PpoConfig::default()
    };
    let mut ppo = Ppo::new(cfg, &p).unwrap();
    let b = batch();
    let mut lrs = Vec::new();
    for _ in 0..steps {
        ppo.step_minibatch(&mut p, &b).unwrap();
        lrs.push(ppo.learning_rate());
    }
    (lrs, p)
}

fn assert_param(p: &ActorCritic, name: &str, want: &[f64]) {
    let got = p.params().get(p.params().id(name).unwrap()).data();
    for (k, (&a, &b)) in got.iter().zip(want).enumerate() {
        assert!(
            ((a as f64) - b).abs() <= 2e-6 + 2e-5 * b.abs(),
            "{name}[{k}]: {a} vs PyTorch {b}"
        );
    }
}

#[test]
fn adaptive_kl_decreases_lr_and_steps_match_pytorch() {
    let (lrs, p) = adaptive_run(0.01, 4);
    let want = [
        6.666666667e-04,
        4.444444444e-04,
        2.962962963e-04,
        1.975308642e-04,
    ];
    for (a, b) in lrs.iter().zip(want) {
        close(*a, b, 1e-6, "lr");
    }
    assert_param(
        &p,
        "actor.0.weight",
        &[
            4.983949959e-01,
            3.840256631e-01,
            8.658835292e-02,
            -2.508180141e-01,
            -4.727156162e-01,
            -4.698332846e-01,
            -2.435253561e-01,
            9.165119380e-02,
            3.861778975e-01,
            5.015342236e-01,
            3.753459454e-01,
            7.508184016e-02,
            -2.580390573e-01,
            -4.722550809e-01,
            -4.668173492e-01,
        ],
    );
    assert_param(&p, "log_std", &[-1.983949542e-01, 9.839301556e-02]);
    assert_param(
        &p,
        "critic.2.weight",
        &[
            -2.962146997e-01,
            -4.839802384e-01,
            -4.497873783e-01,
            -1.983879209e-01,
            1.406523585e-01,
        ],
    );
}

#[test]
fn adaptive_kl_increases_lr_up_to_its_bound_and_steps_match_pytorch() {
    let (lrs, p) = adaptive_run(10.0, 7);
    let want = [1.5e-3, 2.25e-3, 3.375e-3, 5.0625e-3, 7.59375e-3, 1e-2, 1e-2];
    for (a, b) in lrs.iter().zip(want) {
        close(*a, b, 1e-6, "lr");
    }
    assert_param(
        &p,
        "actor.0.weight",
        &[
            4.615884423e-01,
            3.652922213e-01,
            9.175194055e-02,
            -2.270611972e-01,
            -4.738537967e-01,
            -5.018692017e-01,
            -2.174760103e-01,
            8.693691343e-02,
            3.560097516e-01,
            5.261237621e-01,
            3.539446592e-01,
            4.309082776e-02,
            -2.252140492e-01,
            -4.442319572e-01,
            -4.616071880e-01,
        ],
    );
    assert_param(&p, "log_std", &[-1.601082981e-01, 1.226259917e-01]);
    assert_param(
        &p,
        "critic.2.weight",
        &[
            -3.347351849e-01,
            -4.457788765e-01,
            -4.878522754e-01,
            -1.604292542e-01,
            1.032624692e-01,
        ],
    );
}

#[test]
fn adaptive_rule_bounds() {
    let c = PpoConfig::default();
    assert_eq!(c.adapt_lr(1e-5, 1.0), 1e-5);
    assert_eq!(c.adapt_lr(1e-2, 1e-4), 1e-2);
    assert_eq!(
        c.adapt_lr(1e-3, 0.0),
        1e-3,
        "KL = 0 keeps the rate (rsl_rl: kl_mean > 0)"
    );
    assert_eq!(c.adapt_lr(1e-3, 0.01), 1e-3);
}

#[test]
fn ppo_loss_passes_the_finite_difference_check() {
    let p = policy();
    let mut store = p.params().clone();
    let cfg = PpoConfig::default();
    let b = batch();
    assert_gradients(
        &mut store,
        &[],
        GradCheck {
            step: 1e-3,
            rtol: 3e-2,
            atol: 3e-3,
            ..GradCheck::default()
        },
        |g, _| ppo_loss(g, &p, &cfg, &b).loss,
    );
}
