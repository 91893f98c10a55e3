//! The policy interface PPO trains, and the feed-forward and recurrent actor-critics.

use rand::Rng;
use serde::{Deserialize, Serialize};
use wary_nn::{Activation, Graph, GruCell, Init, Mlp, ParamId, ParamStore, Tensor, Var};

use crate::{Error, Result};

/// Recurrent context of a forward pass: the hidden state at the window start and the episode starts
/// inside it.
#[derive(Clone, Copy, Debug)]
pub struct Memory<'a> {
    /// `[B, H]` hidden state before the first step (a constant: gradients stop at the window start).
    pub h0: Var,
    /// `[T·B]` (time-major): 1 where the hidden state is reset before the step.
    pub resets: Option<&'a [f32]>,
    /// Window length `T`; the observations are `[T·B, dim]`.
    pub steps: usize,
}

/// What the actor produces.
#[derive(Clone, Copy, Debug)]
pub struct ActorOut {
    /// Mean of the Gaussian, `[R, A]`.
    pub mean: Var,
    /// Log standard deviation, `[1, A]` (state-independent) or `[R, A]`.
    pub log_std: Var,
    /// Hidden state after the last step, `[B, H]` (recurrent policies).
    pub hidden: Option<Var>,
}

/// What the critic produces.
#[derive(Clone, Copy, Debug)]
pub struct CriticOut {
    /// State value, `[R, 1]`.
    pub value: Var,
    /// Hidden state after the last step, `[B, H]` (recurrent critics).
    pub hidden: Option<Var>,
}

/// A diagonal-Gaussian actor and a critic whose parameters live in one [`ParamStore`].
///
/// Implement this for any network (the teacher's encoders, the student's action net); PPO, the runner
/// and behaviour cloning only use this trait. A recurrent policy returns `hidden_dim() > 0` and reads a
/// [`Memory`]; its actor and critic each keep their own `[N, hidden_dim]` state.
pub trait Policy {
    /// The parameters (actor and critic).
    fn params(&self) -> &ParamStore;
    /// The parameters, mutable.
    fn params_mut(&mut self) -> &mut ParamStore;
    /// Actor observation size.
    fn actor_dim(&self) -> usize;
    /// Critic observation size.
    fn critic_dim(&self) -> usize;
    /// Action size `A`.
    fn action_dim(&self) -> usize;
    /// Recurrent state size per env for the actor and for the critic (0: feed-forward).
    fn hidden_dim(&self) -> usize {
        0
    }
    /// `obs: [R, actor_dim]` → the action distribution.
    fn actor(&self, g: &mut Graph, obs: Var, mem: Option<Memory<'_>>) -> ActorOut;
    /// `obs: [R, critic_dim]` → the value.
    fn critic(&self, g: &mut Graph, obs: Var, mem: Option<Memory<'_>>) -> CriticOut;
    /// Both heads on the same batch: the actor on `actor_obs` (`[R, actor_dim]`) and the critic on
    /// `critic_obs` (`[R, critic_dim]`). PPO's loss and the runner's rollout call this.
    ///
    /// The default is [`evaluate_separately`] ([`Policy::actor`], then [`Policy::critic`]). A network
    /// whose critic reads features the actor computes anyway (e.g. shared observation encoders)
    /// overrides it to compute them once; the override must give the values and gradients of the
    /// default for the observations it is used with, and document what it assumes about the two
    /// groups.
    fn evaluate(
        &self,
        g: &mut Graph,
        actor_obs: Var,
        critic_obs: Var,
        actor_mem: Option<Memory<'_>>,
        critic_mem: Option<Memory<'_>>,
    ) -> (ActorOut, CriticOut) {
        evaluate_separately(self, g, actor_obs, critic_obs, actor_mem, critic_mem)
    }
}

/// [`Policy::actor`] on `actor_obs`, then [`Policy::critic`] on `critic_obs`: the default of
/// [`Policy::evaluate`], callable on any policy (e.g. to check an override against it).
pub fn evaluate_separately<P: Policy + ?Sized>(
    policy: &P,
    g: &mut Graph,
    actor_obs: Var,
    critic_obs: Var,
    actor_mem: Option<Memory<'_>>,
    critic_mem: Option<Memory<'_>>,
) -> (ActorOut, CriticOut) {
    let a = policy.actor(g, actor_obs, actor_mem);
    let c = policy.critic(g, critic_obs, critic_mem);
    (a, c)
}

/// How hidden layers are initialised.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InitScheme {
    /// PyTorch's `nn.Linear` default (what rsl_rl's `ActorCritic` uses).
    Torch,
    /// Orthogonal with gain √2 for hidden layers, 0.01 for the actor head and 1 for the value head
    /// (SB3 / CleanRL).
    Orthogonal,
}

/// Sizes and settings of [`ActorCritic`]; defaults are rsl_rl's `ActorCritic`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ActorCriticConfig {
    /// Hidden sizes of the actor MLP.
    pub actor_hidden: Vec<usize>,
    /// Hidden sizes of the critic MLP.
    pub critic_hidden: Vec<usize>,
    /// Activation after each hidden layer.
    pub activation: Activation,
    /// Initial standard deviation of the policy.
    pub init_noise_std: f32,
    /// Lower clamp of the learned log-std (the gradient is zero outside the range).
    pub log_std_min: f32,
    /// Upper clamp of the learned log-std.
    pub log_std_max: f32,
    /// Weight initialisation.
    pub init: InitScheme,
    /// GRU hidden size before the actor and critic MLPs: 0 for feed-forward (rsl_rl's
    /// `ActorCritic`), otherwise rsl_rl's `ActorCriticRecurrent` with a GRU.
    pub rnn_hidden: usize,
}

impl Default for ActorCriticConfig {
    fn default() -> Self {
        Self {
            actor_hidden: vec![256, 256, 256],
            critic_hidden: vec![256, 256, 256],
            activation: Activation::Elu,
            init_noise_std: 1.0,
            log_std_min: -5.0,
            log_std_max: 2.0,
            init: InitScheme::Torch,
            rnn_hidden: 0,
        }
    }
}

impl ActorCriticConfig {
    /// Check every field; the error names the first bad one.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &str, reason: String| {
            Err(Error::Config {
                field: format!("policy.{field}"),
                reason,
            })
        };
        if self.actor_hidden.contains(&0) {
            return bad(
                "actor_hidden",
                format!("{:?} has a zero-width layer", self.actor_hidden),
            );
        }
        if self.critic_hidden.contains(&0) {
            return bad(
                "critic_hidden",
                format!("{:?} has a zero-width layer", self.critic_hidden),
            );
        }
        if !(self.init_noise_std.is_finite() && self.init_noise_std > 0.0) {
            return bad(
                "init_noise_std",
                format!("{} must be > 0", self.init_noise_std),
            );
        }
        if !(self.log_std_min.is_finite() && self.log_std_max.is_finite())
            || self.log_std_min >= self.log_std_max
        {
            return bad(
                "log_std_min",
                format!(
                    "[{}, {}] is not a range",
                    self.log_std_min, self.log_std_max
                ),
            );
        }
        let l = self.init_noise_std.ln();
        if l < self.log_std_min || l > self.log_std_max {
            return bad(
                "init_noise_std",
                format!(
                    "ln {} = {l} lies outside [log_std_min, log_std_max]",
                    self.init_noise_std
                ),
            );
        }
        Ok(())
    }
}

/// rsl_rl's `ActorCritic` (and, with `rnn_hidden > 0`, `ActorCriticRecurrent`): separate actor and
/// critic MLPs, a learned state-independent log-std clamped to `[log_std_min, log_std_max]`.
///
/// Parameter names: `actor.{0,2,..}.{weight,bias}`, `critic.*`, `log_std`, and for recurrent ones
/// `memory_a.*` / `memory_c.*` (GRU cells).
#[derive(Clone, Debug)]
pub struct ActorCritic {
    store: ParamStore,
    actor: Mlp,
    critic: Mlp,
    memory_a: Option<GruCell>,
    memory_c: Option<GruCell>,
    log_std: ParamId,
    cfg: ActorCriticConfig,
    dims: [usize; 3],
}

impl ActorCritic {
    /// A new network for `actor_dim`/`critic_dim` observations and `action_dim` actions.
    ///
    /// # Errors
    /// If the config is invalid ([`ActorCriticConfig::validate`]).
    pub fn new(
        actor_dim: usize,
        critic_dim: usize,
        action_dim: usize,
        cfg: &ActorCriticConfig,
        rng: &mut (impl Rng + ?Sized),
    ) -> Result<Self> {
        cfg.validate()?;
        let mut store = ParamStore::new();
        let (hid, head_a, head_c) = match cfg.init {
            InitScheme::Torch => (Init::TorchDefault, Init::TorchDefault, Init::TorchDefault),
            InitScheme::Orthogonal => (
                Init::Orthogonal(std::f32::consts::SQRT_2),
                Init::Orthogonal(0.01),
                Init::Orthogonal(1.0),
            ),
        };
        let h = cfg.rnn_hidden;
        let memory_a = (h > 0).then(|| GruCell::new(&mut store, "memory_a", actor_dim, h, rng));
        let memory_c = (h > 0).then(|| GruCell::new(&mut store, "memory_c", critic_dim, h, rng));
        let (ain, cin) = if h > 0 {
            (h, h)
        } else {
            (actor_dim, critic_dim)
        };
        let dims = |inp: usize, hidden: &[usize], out: usize| {
            let mut d = vec![inp];
            d.extend_from_slice(hidden);
            d.push(out);
            d
        };
        let actor = Mlp::new(
            &mut store,
            "actor",
            &dims(ain, &cfg.actor_hidden, action_dim),
            cfg.activation,
            hid,
            head_a,
            rng,
        );
        let critic = Mlp::new(
            &mut store,
            "critic",
            &dims(cin, &cfg.critic_hidden, 1),
            cfg.activation,
            hid,
            head_c,
            rng,
        );
        let log_std = store.add(
            "log_std",
            Tensor::full([1, action_dim], cfg.init_noise_std.ln()),
        );
        Ok(Self {
            store,
            actor,
            critic,
            memory_a,
            memory_c,
            log_std,
            cfg: cfg.clone(),
            dims: [actor_dim, critic_dim, action_dim],
        })
    }

    /// The config it was built from.
    pub fn config(&self) -> &ActorCriticConfig {
        &self.cfg
    }

    /// The (unclamped) log-std parameter.
    pub fn log_std_param(&self) -> ParamId {
        self.log_std
    }
}

fn run_memory(
    cell: &Option<GruCell>,
    g: &mut Graph,
    obs: Var,
    mem: Option<Memory<'_>>,
) -> (Var, Option<Var>) {
    match (cell, mem) {
        (Some(cell), Some(m)) => {
            let (out, h) = cell.run_sequence(g, obs, m.h0, m.resets, m.steps);
            (out, Some(h))
        }
        (Some(_), None) => panic!("ActorCritic: a recurrent policy needs a Memory"),
        (None, _) => (obs, None),
    }
}

impl Policy for ActorCritic {
    fn params(&self) -> &ParamStore {
        &self.store
    }

    fn params_mut(&mut self) -> &mut ParamStore {
        &mut self.store
    }

    fn actor_dim(&self) -> usize {
        self.dims[0]
    }

    fn critic_dim(&self) -> usize {
        self.dims[1]
    }

    fn action_dim(&self) -> usize {
        self.dims[2]
    }

    fn hidden_dim(&self) -> usize {
        self.cfg.rnn_hidden
    }

    fn actor(&self, g: &mut Graph, obs: Var, mem: Option<Memory<'_>>) -> ActorOut {
        let (x, hidden) = run_memory(&self.memory_a, g, obs, mem);
        let mean = self.actor.forward(g, x);
        let ls = g.param(self.log_std);
        let log_std = g.clamp(ls, self.cfg.log_std_min, self.cfg.log_std_max);
        ActorOut {
            mean,
            log_std,
            hidden,
        }
    }

    fn critic(&self, g: &mut Graph, obs: Var, mem: Option<Memory<'_>>) -> CriticOut {
        let (x, hidden) = run_memory(&self.memory_c, g, obs, mem);
        CriticOut {
            value: self.critic.forward(g, x),
            hidden,
        }
    }
}
