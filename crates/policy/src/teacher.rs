//! The privileged teacher (paper §2.1, Fig. 7 stage 1; ARCHITECTURE.md §3).
//!
//! ```text
//! obs [B, 391] = [ o_p (133) | h* (4 × 52) | s (50) ]
//!                    │          │ per foot       │
//!                    │          ▼ (shared)       ▼
//!                    │     extero 52→80→60   priv 50→64→32
//!                    │          │ 4 × 60         │
//!                    └──────────┴───────┬────────┘
//!                              x [B, 133 + 240 + 32]
//!                        ┌──────────────┴──────────────┐
//!                 actor 405→256→160→128→16     critic 405→256→160→128→1
//!                        + learned log-std
//! ```
//!
//! The encoders run once per batch and feed both trunks ([`Policy::evaluate`] is overridden): the
//! teacher's critic reads the same observation as its actor.

use rand::Rng;
use serde::{Deserialize, Serialize};
use wary_nn::{Activation, Graph, Init, Mlp, ParamId, ParamStore, Tensor, Var};
use wary_rl::actor_critic::{ActorOut, CriticOut, Memory, Policy};

use crate::error::{Result, bad};
use crate::obs::{
    ACTION_DIM, POINTS_PER_FOOT, PRIVILEGED_DIM, PROPRIO_DIM, TEACHER_OBS_DIM, teacher,
};

/// Sizes and settings of the [`Teacher`]. Defaults: ARCHITECTURE.md §3.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TeacherConfig {
    /// Hidden sizes of the per-foot exteroceptive encoder (shared over the 4 feet).
    pub extero_hidden: Vec<usize>,
    /// Output size of the per-foot encoder (× 4 feet).
    pub extero_out: usize,
    /// Hidden sizes of the privileged-state encoder.
    pub privileged_hidden: Vec<usize>,
    /// Output size of the privileged-state encoder.
    pub privileged_out: usize,
    /// Hidden sizes of the actor trunk.
    pub actor_hidden: Vec<usize>,
    /// Hidden sizes of the critic trunk.
    pub critic_hidden: Vec<usize>,
    /// Activation of every hidden layer (encoder outputs are linear).
    pub activation: Activation,
    /// Initial action standard deviation.
    pub init_noise_std: f32,
    /// Lower clamp of the learned log-std.
    pub log_std_min: f32,
    /// Upper clamp of the learned log-std.
    pub log_std_max: f32,
    /// One pair of encoders feeding both trunks (the `student_ref` anchor design, and the `ppo`
    /// bench), instead of separate encoders for the critic. Shared encoders let the value loss move
    /// the actor's features, which shows as KL between the rollout policy and the updated one that
    /// no policy-gradient step asked for: with shared encoders the first PPO iteration of the
    /// teacher drove the adaptive learning rate to its floor. Default `false` (rsl_rl keeps actor and
    /// critic apart).
    pub share_encoders: bool,
}

impl Default for TeacherConfig {
    fn default() -> Self {
        Self {
            extero_hidden: vec![80],
            extero_out: 60,
            privileged_hidden: vec![64],
            privileged_out: 32,
            actor_hidden: vec![256, 160, 128],
            critic_hidden: vec![256, 160, 128],
            activation: Activation::Elu,
            init_noise_std: 1.0,
            log_std_min: -5.0,
            log_std_max: 2.0,
            share_encoders: false,
        }
    }
}

pub(crate) fn check_widths(field: &str, v: &[usize]) -> Result<()> {
    if v.contains(&0) {
        return Err(bad(field, format!("{v:?} has a zero-width layer")));
    }
    Ok(())
}

pub(crate) fn check_log_std(prefix: &str, init_std: f32, lo: f32, hi: f32) -> Result<()> {
    if !(init_std.is_finite() && init_std > 0.0) {
        return Err(bad(
            &format!("{prefix}.init_noise_std"),
            format!("{init_std} must be > 0"),
        ));
    }
    if !(lo.is_finite() && hi.is_finite() && lo < hi) {
        return Err(bad(
            &format!("{prefix}.log_std_min"),
            format!("[{lo}, {hi}] is not a range"),
        ));
    }
    let l = init_std.ln();
    if l < lo || l > hi {
        return Err(bad(
            &format!("{prefix}.init_noise_std"),
            format!("ln {init_std} = {l} lies outside [log_std_min, log_std_max] = [{lo}, {hi}]"),
        ));
    }
    Ok(())
}

impl TeacherConfig {
    /// Check every field; the error names the first bad one (`teacher.<field>`).
    pub fn validate(&self) -> Result<()> {
        check_widths("teacher.extero_hidden", &self.extero_hidden)?;
        check_widths("teacher.privileged_hidden", &self.privileged_hidden)?;
        check_widths("teacher.actor_hidden", &self.actor_hidden)?;
        check_widths("teacher.critic_hidden", &self.critic_hidden)?;
        if self.extero_out == 0 {
            return Err(bad("teacher.extero_out", "must be ≥ 1"));
        }
        if self.privileged_out == 0 {
            return Err(bad("teacher.privileged_out", "must be ≥ 1"));
        }
        check_log_std(
            "teacher",
            self.init_noise_std,
            self.log_std_min,
            self.log_std_max,
        )
    }

    /// Width of the trunks' input: `133 + 4·extero_out + privileged_out`.
    pub fn trunk_input(&self) -> usize {
        PROPRIO_DIM + 4 * self.extero_out + self.privileged_out
    }
}

fn layers(inp: usize, hidden: &[usize], out: usize) -> Vec<usize> {
    let mut d = vec![inp];
    d.extend_from_slice(hidden);
    d.push(out);
    d
}

/// The privileged teacher: see the module docs.
///
/// Parameter names (PyTorch `state_dict` style): `extero.{0,2,..}.{weight,bias}`, `priv.*`,
/// `actor.*`, `critic.*`, `log_std`.
#[derive(Clone, Debug)]
pub struct Teacher {
    store: ParamStore,
    extero: Mlp,
    privileged: Mlp,
    /// The critic's own encoders (absent when shared).
    critic_enc: Option<(Mlp, Mlp)>,
    actor: Mlp,
    critic: Mlp,
    log_std: ParamId,
    cfg: TeacherConfig,
}

impl Teacher {
    /// A freshly initialised teacher (PyTorch's `nn.Linear` initialisation, as rsl_rl).
    ///
    /// # Errors
    /// If the config is invalid.
    pub fn new(cfg: &TeacherConfig, rng: &mut (impl Rng + ?Sized)) -> Result<Self> {
        cfg.validate()?;
        let mut store = ParamStore::new();
        let (a, i) = (cfg.activation, Init::TorchDefault);
        let x = cfg.trunk_input();
        let extero = Mlp::new(
            &mut store,
            "extero",
            &layers(POINTS_PER_FOOT, &cfg.extero_hidden, cfg.extero_out),
            a,
            i,
            i,
            rng,
        );
        let privileged = Mlp::new(
            &mut store,
            "priv",
            &layers(PRIVILEGED_DIM, &cfg.privileged_hidden, cfg.privileged_out),
            a,
            i,
            i,
            rng,
        );
        let critic_enc = (!cfg.share_encoders).then(|| {
            let e = Mlp::new(
                &mut store,
                "critic_extero",
                &layers(POINTS_PER_FOOT, &cfg.extero_hidden, cfg.extero_out),
                a,
                i,
                i,
                rng,
            );
            let p = Mlp::new(
                &mut store,
                "critic_priv",
                &layers(PRIVILEGED_DIM, &cfg.privileged_hidden, cfg.privileged_out),
                a,
                i,
                i,
                rng,
            );
            (e, p)
        });
        let actor = Mlp::new(
            &mut store,
            "actor",
            &layers(x, &cfg.actor_hidden, ACTION_DIM),
            a,
            i,
            i,
            rng,
        );
        let critic = Mlp::new(
            &mut store,
            "critic",
            &layers(x, &cfg.critic_hidden, 1),
            a,
            i,
            i,
            rng,
        );
        let log_std = store.add(
            "log_std",
            Tensor::full([1, ACTION_DIM], cfg.init_noise_std.ln()),
        );
        Ok(Self {
            store,
            extero,
            privileged,
            critic_enc,
            actor,
            critic,
            log_std,
            cfg: cfg.clone(),
        })
    }

    /// The config it was built from.
    pub fn config(&self) -> &TeacherConfig {
        &self.cfg
    }

    /// The (unclamped) log-std parameter.
    pub fn log_std_param(&self) -> ParamId {
        self.log_std
    }

    /// `obs: [B, 391]` → the actor trunk's input `[B, 133 + 4·extero_out + privileged_out]`.
    pub fn features(&self, g: &mut Graph, obs: Var) -> Var {
        self.encode(g, obs, &self.extero, &self.privileged)
    }

    /// The critic trunk's input (the actor's when the encoders are shared).
    pub fn critic_features(&self, g: &mut Graph, obs: Var) -> Var {
        match &self.critic_enc {
            Some((e, p)) => self.encode(g, obs, e, p),
            None => self.features(g, obs),
        }
    }

    fn encode(&self, g: &mut Graph, obs: Var, extero: &Mlp, privileged: &Mlp) -> Var {
        let b = g.shape(obs).rows();
        let e_out = self.cfg.extero_out;
        let p = g.slice(obs, teacher::PROPRIO[0], teacher::PROPRIO[1]);
        let h = g.slice(obs, teacher::HEIGHTS[0], teacher::HEIGHTS[1]);
        let h = g.reshape(h, [4 * b, POINTS_PER_FOOT]);
        let e = extero.forward(g, h);
        let e = g.reshape(e, [b, 4 * e_out]);
        let s = g.slice(obs, teacher::PRIVILEGED[0], teacher::PRIVILEGED[1]);
        let s = privileged.forward(g, s);
        g.concat(&[p, e, s])
    }

    fn actor_out(&self, g: &mut Graph, x: Var) -> ActorOut {
        let mean = self.actor.forward(g, x);
        let ls = g.param(self.log_std);
        let log_std = g.clamp(ls, self.cfg.log_std_min, self.cfg.log_std_max);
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
        TEACHER_OBS_DIM
    }
    fn critic_dim(&self) -> usize {
        TEACHER_OBS_DIM
    }
    fn action_dim(&self) -> usize {
        ACTION_DIM
    }
    fn actor(&self, g: &mut Graph, obs: Var, _: Option<Memory<'_>>) -> ActorOut {
        let x = self.features(g, obs);
        self.actor_out(g, x)
    }
    fn critic(&self, g: &mut Graph, obs: Var, _: Option<Memory<'_>>) -> CriticOut {
        let x = self.critic_features(g, obs);
        CriticOut {
            value: self.critic.forward(g, x),
            hidden: None,
        }
    }
    /// With shared encoders, they run once, on the actor observation: this assumes the critic
    /// observation equals the actor observation (the teacher's critic and actor both see
    /// `[o_p | h* | s]`), and `critic_obs` is not read. Otherwise each head encodes its own.
    fn evaluate(
        &self,
        g: &mut Graph,
        actor_obs: Var,
        critic_obs: Var,
        _: Option<Memory<'_>>,
        _: Option<Memory<'_>>,
    ) -> (ActorOut, CriticOut) {
        let x = self.features(g, actor_obs);
        let a = self.actor_out(g, x);
        let xc = match &self.critic_enc {
            Some(_) => self.critic_features(g, critic_obs),
            None => x,
        };
        let value = self.critic.forward(g, xc);
        (
            a,
            CriticOut {
                value,
                hidden: None,
            },
        )
    }
}
