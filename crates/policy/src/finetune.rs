//! Fine-tuning the distilled student with PPO (paper eq. 4, Fig. 7 stage 3; ARCHITECTURE.md §5).
//!
//! The belief encoder/decoder is frozen (ours: so that the uncertainty estimate stays calibrated), so
//! the belief and its variance are computed during the rollout, by a [`BeliefObserver`], and stored as
//! observations: PPO then trains a feed-forward policy and needs no BPTT.
//!
//! ```text
//! raw env: actor [o_p | h~] (341), critic [o_p | h* | s] (391)
//!   └─ BeliefEnv: frozen student encoder + GRU states [K, N, H] ─► actor [o_p | b̄ | Var(ĥ)] (581)
//! FinetunePolicy: actor = the distilled action net (581→256→160→128→16), log-std (small, config)
//!                 critic = MLP on the privileged observation (391→256→160→128→1)
//! ```
//!
//! For the baseline student the actor observation is `[o_p | b̄]` (373).
//!
//! [`FinetuneConfig::train_action_net`] = `false` freezes the action net too (critic warm-up).
//!
//! Unfreezing: [`UnfrozenPolicy`] is the same stage with the belief encoder/decoder trainable. It is a
//! recurrent [`Policy`] on the raw observation `[o_p | h~]` (use the raw env directly, no
//! [`BeliefEnv`]) whose state is the K member GRU states (`hidden_dim = K·H`), so PPO runs truncated
//! BPTT over the rollout window. Its passes run with dropout off (`M = K`): the log-probabilities of the
//! update must reproduce the rollout's, which fresh dropout masks would not. The variance input is
//! detached, as in distillation, so the decoders get no gradient and stay as distilled while the
//! encoder they read moves: the variance is no longer held to eq. 1 (the reason the frozen variant is
//! the default). Use a smaller learning rate than for the frozen variant: the GRUs move the whole
//! belief at once.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use wary_nn::{Activation, Checkpoint, Graph, Init, Mlp, ParamId, ParamStore, Tensor, Var};
use wary_rl::actor_critic::{ActorOut, CriticOut, Memory, Policy};
use wary_rl::env::{ACTOR, CRITIC, Observations, StepResult, VecEnv};
use wary_rl::rng::RngState;

use crate::error::{Result, bad};
use crate::inference::{InferenceMode, StudentInference, StudentState};
use crate::obs::{ACTION_DIM, HEIGHTS_DIM, PROPRIO_DIM, TEACHER_OBS_DIM};
use crate::student::{Dropout, Student};
use crate::teacher::{check_log_std, check_widths};

/// The raw actor observation the [`BeliefEnv`] reads from its inner env: `[o_p | noisy heights]`
/// (a student with `missing_input` reads `[o_p | h~ | mask]`, [`raw_actor_dim`]).
pub const RAW_ACTOR_DIM: usize = PROPRIO_DIM + HEIGHTS_DIM;

/// The raw actor width `student` reads: `133 + 208`, or `133 + 416` with `missing_input`.
pub fn raw_actor_dim(student: &Student) -> usize {
    PROPRIO_DIM + student.config().height_input()
}

fn critic_input(noisy_heights: bool) -> usize {
    TEACHER_OBS_DIM + if noisy_heights { HEIGHTS_DIM } else { 0 }
}

/// How a [`BeliefEnv`] builds its critic rows from the inner env's: the critic row as it is, or
/// followed by the noisy heights of the raw actor row (`raw_dim` wide).
#[derive(Clone, Copy, Debug)]
struct CriticRows {
    heights: bool,
    raw_dim: usize,
}

impl CriticRows {
    /// Fill the critic rows `out` from the inner env's critic rows and raw actor rows.
    fn compose(self, critic: &[f32], raw: &[f32], out: &mut [f32]) {
        if !self.heights {
            out.copy_from_slice(critic);
            return;
        }
        let rows = out
            .chunks_exact_mut(critic_input(true))
            .zip(critic.chunks_exact(TEACHER_OBS_DIM))
            .zip(raw.chunks_exact(self.raw_dim));
        for ((o, c), r) in rows {
            o[..TEACHER_OBS_DIM].copy_from_slice(c);
            o[TEACHER_OBS_DIM..].copy_from_slice(&r[PROPRIO_DIM..PROPRIO_DIM + HEIGHTS_DIM]);
        }
    }
}

/// Settings of [`FinetunePolicy`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FinetuneConfig {
    /// Hidden sizes of the critic (on `[o_p | h* | s]`).
    pub critic_hidden: Vec<usize>,
    /// Initial action standard deviation: small, so the first updates do not destroy the distilled
    /// behaviour.
    pub init_noise_std: f32,
    /// Lower clamp of the learned log-std.
    pub log_std_min: f32,
    /// Upper clamp of the learned log-std.
    pub log_std_max: f32,
    /// Let PPO change the action net (`false`: only the critic and log-std learn).
    pub train_action_net: bool,
    /// Give the critic the noisy heights the actor's belief is made from, after the privileged
    /// observation: `[o_p | h* | s | h~]` (599). Without them (the default, 391) the critic cannot
    /// tell a pit the actor sees from one its map hides, so the value of walking towards a pit is
    /// the same in both and the fall's penalty reaches the actions before it only through GAE's
    /// `(γλ)^k`. Use it with [`BeliefEnv::with_critic_heights`].
    pub critic_noisy_heights: bool,
    /// A training-time reparametrisation of the action net's variance inputs: the actor observation
    /// carries `gain ×` the encoded variance and the first layer's weights on those inputs start
    /// divided by `gain`, so the initial policy is the distilled one, but each Adam step (about
    /// `learning_rate` per weight whatever the input's size) moves the output's dependence on the
    /// variance `gain` times as far: a per-input learning rate. [`FinetunePolicy::write_action_net`]
    /// folds it back (the weights times `gain`), so the student it writes reads the variance as
    /// before. 1: none.
    pub variance_input_gain: f32,
    /// The encoded variance the gain pivots about: the actor reads `gain · (x − center) + center`
    /// for an encoded variance `x`, and the first layer's bias absorbs the shift, so only the
    /// deviations from `center` are amplified (with `center` = 0 and the log encoding, the
    /// ordinary level of a clean map, about −0.6, is amplified too and acts as an amplified bias).
    /// Set it to the clean map's level. Folded back with the gain.
    pub variance_input_center: f32,
}

impl Default for FinetuneConfig {
    fn default() -> Self {
        Self {
            critic_hidden: vec![256, 160, 128],
            init_noise_std: 0.2,
            log_std_min: -5.0,
            log_std_max: 2.0,
            train_action_net: true,
            critic_noisy_heights: false,
            variance_input_gain: 1.0,
            variance_input_center: 0.0,
        }
    }
}

impl FinetuneConfig {
    /// The critic's input width: 391, or 599 with [`FinetuneConfig::critic_noisy_heights`].
    pub fn critic_input(&self) -> usize {
        critic_input(self.critic_noisy_heights)
    }

    /// Check every field; the error names the first bad one (`finetune.<field>`).
    pub fn validate(&self) -> Result<()> {
        check_widths("finetune.critic_hidden", &self.critic_hidden)?;
        let g = self.variance_input_gain;
        if !self.variance_input_center.is_finite() {
            return Err(bad(
                "finetune.variance_input_center",
                "must be a finite number",
            ));
        }
        if !(g.is_finite() && g > 0.0) {
            return Err(bad(
                "finetune.variance_input_gain",
                format!("{g} must be a finite number > 0"),
            ));
        }
        check_log_std(
            "finetune",
            self.init_noise_std,
            self.log_std_min,
            self.log_std_max,
        )
    }
}

/// The stage-3 policy: the distilled action net on `[o_p | b̄ | Var]`, a privileged critic and a
/// log-std. Parameter names: `actor.*` (the student's `action.*`), `critic.*`, `log_std`.
#[derive(Clone, Debug)]
pub struct FinetunePolicy {
    store: ParamStore,
    actor: Mlp,
    critic: Mlp,
    log_std: ParamId,
    actor_dim: usize,
    cfg: FinetuneConfig,
}

impl FinetunePolicy {
    /// A policy whose actor starts from `student`'s action net and whose critic is new.
    ///
    /// # Errors
    /// If the config is invalid.
    pub fn new(
        student: &Student,
        cfg: &FinetuneConfig,
        rng: &mut (impl Rng + ?Sized),
    ) -> Result<Self> {
        cfg.validate()?;
        let sc = student.config();
        let mut store = ParamStore::new();
        let mut dims = vec![sc.action_input()];
        dims.extend_from_slice(&sc.action_hidden);
        dims.push(ACTION_DIM);
        let i = Init::TorchDefault;
        let actor = Mlp::new(&mut store, "actor", &dims, sc.activation, i, i, rng);
        for (_, name, t) in student.params().iter() {
            if let Some(rest) = name.strip_prefix("action.") {
                let id = store
                    .id(&format!("actor.{rest}"))
                    .ok_or_else(|| bad("finetune.actor", format!("no actor.{rest}")))?;
                store.get_mut(id).data_mut().copy_from_slice(t.data());
            }
        }
        let mut cd = vec![cfg.critic_input()];
        reparametrize(&mut store, &actor.layers[0], sc, cfg, true);
        cd.extend_from_slice(&cfg.critic_hidden);
        cd.push(1);
        let critic = Mlp::new(&mut store, "critic", &cd, Activation::Elu, i, i, rng);
        let log_std = store.add(
            "log_std",
            Tensor::full([1, ACTION_DIM], cfg.init_noise_std.ln()),
        );
        Ok(Self {
            store,
            actor,
            critic,
            log_std,
            actor_dim: sc.action_input(),
            cfg: cfg.clone(),
        })
    }

    /// The config.
    pub fn config(&self) -> &FinetuneConfig {
        &self.cfg
    }

    /// Copy the fine-tuned action net back into `student`'s `action.*` (for deployment with the
    /// student's own control step).
    ///
    /// # Errors
    /// If the student's action net has another shape.
    pub fn write_action_net(&self, student: &mut Student) -> Result<()> {
        let mut ckpt = Checkpoint::new();
        for (_, name, t) in self.store.iter() {
            if let Some(rest) = name.strip_prefix("actor.") {
                ckpt.insert(format!("action.{rest}"), t.clone());
            }
        }
        let names: Vec<String> = student
            .params()
            .iter()
            .filter(|(_, n, _)| n.starts_with("action."))
            .map(|(_, n, _)| n.to_string())
            .collect();
        for n in names {
            let id = student.params().id(&n).expect("own name");
            let dims = student.params().get(id).dims().to_vec();
            let src = ckpt.tensor_shaped(&n, &dims)?.clone();
            student
                .params_mut()
                .get_mut(id)
                .data_mut()
                .copy_from_slice(src.data());
        }
        let sc = student.config().clone();
        let first = student.action_net().layers[0].clone();
        reparametrize(student.params_mut(), &first, &sc, &self.cfg, false);
        Ok(())
    }
}

/// The training-time reparametrisation of [`FinetuneConfig::variance_input_gain`] on the action
/// net's first layer `first` (weight `[out, in]`, the variance in the last 208 inputs): the actor
/// reads `x' = g x + (1 − g) c`, so `into_training` sets `W' = W / g` on those columns and
/// `b' = b − (1 − g) c Σ W'`, and the way back restores `W = g W'`, `b = b' + (1 − g) c Σ W'`.
fn reparametrize(
    store: &mut ParamStore,
    first: &wary_nn::layers::Linear,
    sc: &crate::StudentConfig,
    cfg: &FinetuneConfig,
    into_training: bool,
) {
    let (g, c) = (cfg.variance_input_gain, cfg.variance_input_center);
    if !sc.variance_input || g == 1.0 {
        return;
    }
    let inp = first.inp;
    let cols = inp - HEIGHTS_DIM..inp;
    let w = store.get_mut(first.weight).data_mut();
    let mut sums = Vec::with_capacity(first.out);
    for row in w.chunks_mut(inp) {
        let v = &mut row[cols.clone()];
        if into_training {
            v.iter_mut().for_each(|x| *x /= g);
        }
        sums.push(v.iter().map(|&x| x as f64).sum::<f64>());
        if !into_training {
            v.iter_mut().for_each(|x| *x *= g);
        }
    }
    if let Some(b) = first.bias {
        let shift = ((1.0 - g) * c) as f64;
        for (bo, sum) in store.get_mut(b).data_mut().iter_mut().zip(sums) {
            let d = (shift * sum) as f32;
            *bo = if into_training { *bo - d } else { *bo + d };
        }
    }
}

impl Policy for FinetunePolicy {
    fn params(&self) -> &ParamStore {
        &self.store
    }
    fn params_mut(&mut self) -> &mut ParamStore {
        &mut self.store
    }
    fn actor_dim(&self) -> usize {
        self.actor_dim
    }
    fn critic_dim(&self) -> usize {
        self.cfg.critic_input()
    }
    fn action_dim(&self) -> usize {
        ACTION_DIM
    }
    fn actor(&self, g: &mut Graph, obs: Var, _: Option<Memory<'_>>) -> ActorOut {
        let mean = if self.cfg.train_action_net {
            self.actor.forward(g, obs)
        } else {
            self.actor.forward_frozen(g, obs)
        };
        let ls = g.param(self.log_std);
        let log_std = g.clamp(ls, self.cfg.log_std_min, self.cfg.log_std_max);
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

/// The frozen belief encoder/decoder of the rollout: turns raw observations `(o_p, noisy heights)`
/// and the GRU states into the fine-tuning actor observation `[o_p | b̄ | Var]` (`[o_p | b̄]` for the
/// baseline), `Var` as the action net reads it ([`crate::StudentConfig::variance_encoding`]).
pub struct BeliefObserver {
    student: Student,
    state: StudentState,
    infer: StudentInference,
    mode: InferenceMode,
    rng: ChaCha8Rng,
    gain: f32,
    center: f32,
}

impl BeliefObserver {
    /// An observer for `num_envs` envs running `student` (a frozen copy) in `mode`, masks from
    /// `rng`.
    pub fn new(student: Student, num_envs: usize, mode: InferenceMode, rng: ChaCha8Rng) -> Self {
        Self {
            state: StudentState::new(&student, num_envs),
            infer: StudentInference::new(),
            student,
            mode,
            rng,
            gain: 1.0,
            center: 0.0,
        }
    }

    /// Give the actor rows `gain · (x − center) + center` for each encoded variance `x`
    /// ([`FinetuneConfig::variance_input_gain`] and `variance_input_center`; 1 and 0 by default).
    pub fn set_variance_gain(&mut self, gain: f32, center: f32) {
        self.gain = gain;
        self.center = center;
    }

    /// Run the observer's matrix products on `threads` threads ([`StudentInference::set_threads`]).
    pub fn set_threads(&mut self, threads: usize) {
        self.infer.set_threads(threads);
    }

    /// The frozen student.
    pub fn student(&self) -> &Student {
        &self.student
    }

    /// The GRU states `[K, N, H]`.
    pub fn state(&self) -> &StudentState {
        &self.state
    }

    /// The GRU states, mutable (checkpoint restore).
    pub fn state_mut(&mut self) -> &mut StudentState {
        &mut self.state
    }

    /// The actor observation size.
    pub fn obs_dim(&self) -> usize {
        self.student.config().action_input()
    }

    /// One step: `proprio: [N, 133]`, `heights: [N, 208]` (`[N, 416]` = `[h~ | mask]` with
    /// `missing_input`) → `out: [N, obs_dim]`; advances the GRU states.
    ///
    /// # Errors
    /// If an observation is not finite (nothing is updated).
    ///
    /// # Panics
    /// If the slices do not have N rows.
    #[track_caller]
    pub fn observe(&mut self, proprio: &[f32], heights: &[f32], out: &mut [f32]) -> Result<()> {
        let n = self.state.num_envs();
        let (bd, dim) = (self.student.config().belief_dim(), self.obs_dim());
        assert_eq!(
            out.len(),
            n * dim,
            "BeliefObserver::observe: output of {} values for {n} envs × {dim}",
            out.len()
        );
        let o = self.infer.step(
            &self.student,
            &mut self.state,
            proprio,
            heights,
            self.mode,
            &mut self.rng,
        )?;
        let enc = self.student.config().variance_encoding;
        for e in 0..n {
            let row = &mut out[e * dim..(e + 1) * dim];
            row[..PROPRIO_DIM].copy_from_slice(&proprio[e * PROPRIO_DIM..(e + 1) * PROPRIO_DIM]);
            row[PROPRIO_DIM..PROPRIO_DIM + bd]
                .copy_from_slice(&o.belief_mean[e * bd..(e + 1) * bd]);
            if dim > PROPRIO_DIM + bd {
                let var = &mut row[PROPRIO_DIM + bd..];
                var.copy_from_slice(&o.total_variance[e * HEIGHTS_DIM..(e + 1) * HEIGHTS_DIM]);
                enc.encode_slice(var);
                if self.gain != 1.0 {
                    let shift = (1.0 - self.gain) * self.center;
                    var.iter_mut().for_each(|x| *x = self.gain * *x + shift);
                }
            }
        }
        Ok(())
    }

    /// [`BeliefObserver::observe`] on raw rows `[N, 133 + 208]` = `[o_p | noisy heights]` (`[N, 133 +
    /// 416]` with `missing_input`).
    ///
    /// # Errors
    /// As [`BeliefObserver::observe`].
    pub fn observe_raw(&mut self, raw: &[f32], out: &mut [f32]) -> Result<()> {
        let n = self.state.num_envs();
        let hi = self.student.config().height_input();
        let mut p = Vec::with_capacity(n * PROPRIO_DIM);
        let mut h = Vec::with_capacity(n * hi);
        for row in raw.chunks_exact(PROPRIO_DIM + hi) {
            p.extend_from_slice(&row[..PROPRIO_DIM]);
            h.extend_from_slice(&row[PROPRIO_DIM..]);
        }
        self.observe(&p, &h, out)
    }
}

/// A [`VecEnv`] over a raw env (actor `[o_p | h~]`, critic `[o_p | h* | s]`) whose actor observation
/// is the [`BeliefObserver`]'s `[o_p | b̄ | Var]`. GRU states are zeroed for envs whose episode ended
/// before the first observation of the next one is encoded. The actor rows of `final_obs` are left
/// zero (the runner bootstraps from the critic rows only). With
/// [`BeliefEnv::with_critic_heights`] the critic rows end with the raw noisy heights
/// `[o_p | h* | s | h~]`.
pub struct BeliefEnv<E> {
    /// The raw env.
    pub inner: E,
    /// The frozen encoder and its states.
    pub observer: BeliefObserver,
    critic_rows: CriticRows,
    obs: Observations,
    result: StepResult,
    done: Vec<bool>,
}

impl<E: VecEnv> BeliefEnv<E> {
    /// Wrap `inner`.
    ///
    /// # Errors
    /// If the inner env's groups are not `actor` 341 and `critic` 391, or the observer has another
    /// number of envs.
    pub fn new(inner: E, observer: BeliefObserver) -> Result<Self> {
        Self::with_critic_heights(inner, observer, false)
    }

    /// Wrap `inner`; with `critic_heights` the critic group is `[o_p | h* | s | h~]` (599), for a
    /// [`FinetunePolicy`] whose config has [`FinetuneConfig::critic_noisy_heights`].
    ///
    /// # Errors
    /// As [`BeliefEnv::new`].
    pub fn with_critic_heights(
        inner: E,
        observer: BeliefObserver,
        critic_heights: bool,
    ) -> Result<Self> {
        let n = inner.num_envs();
        let o = inner.observations();
        let raw = raw_actor_dim(observer.student());
        if o.dim(ACTOR) != Some(raw) {
            return Err(bad(
                "env.actor",
                format!(
                    "{:?} features, the student reads {}= {raw}",
                    o.dim(ACTOR),
                    if observer.student().config().missing_input {
                        "[o_p | h~ | mask] "
                    } else {
                        "[o_p | h~] "
                    }
                ),
            ));
        }
        if o.dim(CRITIC) != Some(TEACHER_OBS_DIM) {
            return Err(bad(
                "env.critic",
                format!("{:?} features, expected {TEACHER_OBS_DIM}", o.dim(CRITIC)),
            ));
        }
        if observer.state().num_envs() != n {
            return Err(bad(
                "env.num_envs",
                format!("{n} envs, the observer has {}", observer.state().num_envs()),
            ));
        }
        let groups = [
            (ACTOR, observer.obs_dim()),
            (CRITIC, critic_input(critic_heights)),
        ];
        Ok(Self {
            obs: Observations::new(n, &groups),
            result: StepResult::new(n, &groups),
            done: vec![false; n],
            critic_rows: CriticRows {
                heights: critic_heights,
                raw_dim: raw,
            },
            inner,
            observer,
        })
    }

    /// The wrapped env.
    pub fn inner(&self) -> &E {
        &self.inner
    }

    /// The wrapped env, mutable (commands, scenarios); call [`BeliefEnv::refresh`] after changing
    /// its observations from outside.
    pub fn inner_mut(&mut self) -> &mut E {
        &mut self.inner
    }

    /// The observer (the frozen student and its GRU states).
    pub fn observer(&self) -> &BeliefObserver {
        &self.observer
    }

    /// Re-encode the current observations of the inner env (advances the GRU states one step).
    pub fn refresh(&mut self) {
        self.encode(false);
    }

    fn encode(&mut self, into_result: bool) {
        let src = self.inner.observations();
        let raw = src.get(ACTOR).to_vec();
        let critic = src.get(CRITIC).to_vec();
        let dst = if into_result {
            &mut self.result.obs
        } else {
            &mut self.obs
        };
        if self.observer.observe_raw(&raw, dst.get_mut(ACTOR)).is_err() {
            // a non-finite raw observation: pass NaN on so that the runner quarantines the env
            dst.get_mut(ACTOR).fill(f32::NAN);
        }
        self.critic_rows.compose(&critic, &raw, dst.get_mut(CRITIC));
    }
}

impl<E: VecEnv> VecEnv for BeliefEnv<E> {
    fn num_envs(&self) -> usize {
        self.inner.num_envs()
    }
    fn action_dim(&self) -> usize {
        self.inner.action_dim()
    }
    fn seed(&mut self, seed: u64) {
        self.inner.seed(seed);
    }
    fn reset(&mut self) -> &Observations {
        self.inner.reset();
        self.observer.state_mut().reset_all();
        self.encode(false);
        &self.obs
    }
    fn observations(&self) -> &Observations {
        &self.obs
    }
    fn step(&mut self, actions: &[f32]) -> &StepResult {
        let r = self.inner.step(actions);
        for (i, d) in self.done.iter_mut().enumerate() {
            *d = r.terminated[i] || r.truncated[i];
        }
        self.result.rewards.copy_from_slice(&r.rewards);
        self.result.terminated.copy_from_slice(&r.terminated);
        self.result.truncated.copy_from_slice(&r.truncated);
        self.critic_rows.compose(
            r.final_obs.get(CRITIC),
            r.final_obs.get(ACTOR),
            self.result.final_obs.get_mut(CRITIC),
        );
        self.observer.state_mut().reset(&self.done);
        self.encode(true);
        self.obs = self.result.obs.clone();
        &self.result
    }
    fn reset_env(&mut self, env: usize) {
        self.inner.reset_env(env);
        let mut mask = vec![false; self.num_envs()];
        mask[env] = true;
        self.observer.state_mut().reset(&mask);
        // re-encode every env would advance all GRUs: only this env's row is refreshed, with its
        // state zeroed, from a copy of the observer
        let raw = self.inner.observations().get(ACTOR).to_vec();
        let mut tmp = vec![0.0; self.obs.get(ACTOR).len()];
        let saved = self.observer.state().clone();
        if self.observer.observe_raw(&raw, &mut tmp).is_ok() {
            let dim = self.observer.obs_dim();
            self.obs
                .row_mut(ACTOR, env)
                .copy_from_slice(&tmp[env * dim..(env + 1) * dim]);
            let mut st = saved;
            // keep the other envs' states as they were; take this env's new state
            let (k, n, h) = {
                let d = st.hidden().dims();
                (d[0], d[1], d[2])
            };
            let newh = self.observer.state().hidden().data().to_vec();
            for m in 0..k {
                let r = (m * n + env) * h..(m * n + env + 1) * h;
                st.hidden_mut().data_mut()[r.clone()].copy_from_slice(&newh[r]);
            }
            *self.observer.state_mut() = st;
        }
        let o = self.inner.observations();
        self.critic_rows.compose(
            o.row(CRITIC, env),
            o.row(ACTOR, env),
            self.obs.row_mut(CRITIC, env),
        );
    }
    fn save_state(&self, ckpt: &mut Checkpoint, prefix: &str) {
        self.inner.save_state(ckpt, &format!("{prefix}.inner"));
        ckpt.insert(
            format!("{prefix}.belief_hidden"),
            self.observer.state().hidden().clone(),
        );
        let n = self.num_envs();
        let a = self.obs.get(ACTOR);
        ckpt.insert(
            format!("{prefix}.actor_obs"),
            Tensor::from_slice(a, [n, a.len() / n]),
        );
        let rng = serde_json::to_string(&RngState::of(&self.observer.rng)).unwrap_or_default();
        ckpt.set_meta(format!("{prefix}.mask_rng"), rng);
    }
    fn load_state(&mut self, ckpt: &Checkpoint, prefix: &str) -> wary_rl::Result<()> {
        let key = format!("{prefix}.mask_rng");
        let bad_key = |reason: &str| wary_rl::Error::Checkpoint {
            path: ckpt.path().into(),
            reason: format!("`{key}`: {reason}"),
        };
        let raw = ckpt.meta(&key).ok_or_else(|| bad_key("missing"))?;
        let st: RngState = serde_json::from_str(raw).map_err(|e| bad_key(&e.to_string()))?;
        let rng = st.restore().ok_or_else(|| bad_key("malformed"))?;
        let dims = self.observer.state().hidden().dims().to_vec();
        let h = ckpt
            .tensor_shaped(&format!("{prefix}.belief_hidden"), &dims)?
            .clone();
        let n = self.num_envs();
        let obs_dims = [n, self.observer.obs_dim()];
        let a = ckpt
            .tensor_shaped(&format!("{prefix}.actor_obs"), &obs_dims)?
            .clone();
        self.inner.load_state(ckpt, &format!("{prefix}.inner"))?;
        self.observer
            .state_mut()
            .hidden_mut()
            .data_mut()
            .copy_from_slice(h.data());
        self.observer.rng = rng;
        self.obs.get_mut(ACTOR).copy_from_slice(a.data());
        let o = self.inner.observations();
        self.critic_rows
            .compose(o.get(CRITIC), o.get(ACTOR), self.obs.get_mut(CRITIC));
        Ok(())
    }
}

/// Fine-tuning with the belief encoder/decoder trainable (see the [module docs](self)): a recurrent
/// policy on `[o_p | h~]` (341) with state `[B, K·H]` (member-major inside a row), actor = the
/// student's belief step (dropout off) and action net, critic on `[o_p | h* | s]` (391).
///
/// Parameter names: the student's (`extero.*`, `belief.*`, `decoder.*`, `action.*`), `critic.*`,
/// `log_std`.
#[derive(Clone, Debug)]
pub struct UnfrozenPolicy {
    store: ParamStore,
    /// Layer handles; its parameter ids index `store` (the student's own store is not used).
    student: Student,
    critic: Mlp,
    log_std: ParamId,
    cfg: FinetuneConfig,
}

impl UnfrozenPolicy {
    /// A policy starting from `student` (all of its weights) with a new critic.
    ///
    /// # Errors
    /// If the config is invalid.
    pub fn new(
        student: &Student,
        cfg: &FinetuneConfig,
        rng: &mut (impl Rng + ?Sized),
    ) -> Result<Self> {
        cfg.validate()?;
        if cfg.variance_input_gain != 1.0 {
            return Err(bad(
                "finetune.variance_input_gain",
                "is a reparametrisation of the frozen stage's actor; the unfrozen policy has none",
            ));
        }
        // the student's parameters keep their ids: they come first, in the same order
        let mut store = student.params().clone();
        let mut cd = vec![TEACHER_OBS_DIM];
        cd.extend_from_slice(&cfg.critic_hidden);
        cd.push(1);
        let i = Init::TorchDefault;
        let critic = Mlp::new(&mut store, "critic", &cd, Activation::Elu, i, i, rng);
        let log_std = store.add(
            "log_std",
            Tensor::full([1, ACTION_DIM], cfg.init_noise_std.ln()),
        );
        Ok(Self {
            store,
            student: student.clone(),
            critic,
            log_std,
            cfg: cfg.clone(),
        })
    }

    /// The student with the fine-tuned weights (all of them).
    pub fn student(&self) -> Student {
        let mut s = self.student.clone();
        let ids: Vec<ParamId> = self.student.params().ids().collect();
        for id in ids {
            s.params_mut()
                .get_mut(id)
                .data_mut()
                .copy_from_slice(self.store.get(id).data());
        }
        s
    }
}

/// `[B, K·H]` ↔ `[K, B, H]` row orders for `gather_rows` on the `[B·K, H]` / `[K·B, H]` views.
fn member_major(k: usize, b: usize) -> Vec<usize> {
    (0..k)
        .flat_map(|m| (0..b).map(move |j| j * k + m))
        .collect()
}

fn env_major(k: usize, b: usize) -> Vec<usize> {
    (0..b)
        .flat_map(|j| (0..k).map(move |m| m * b + j))
        .collect()
}

impl Policy for UnfrozenPolicy {
    fn params(&self) -> &ParamStore {
        &self.store
    }
    fn params_mut(&mut self) -> &mut ParamStore {
        &mut self.store
    }
    fn actor_dim(&self) -> usize {
        raw_actor_dim(&self.student)
    }
    fn critic_dim(&self) -> usize {
        TEACHER_OBS_DIM
    }
    fn action_dim(&self) -> usize {
        ACTION_DIM
    }
    fn hidden_dim(&self) -> usize {
        self.student.members() * self.student.hidden()
    }
    /// `obs: [T·B, 341]` (`[T·B, 549]` with `missing_input`) time-major with `mem` (required: this
    /// policy is recurrent).
    ///
    /// # Panics
    /// Without a [`Memory`].
    fn actor(&self, g: &mut Graph, obs: Var, mem: Option<Memory<'_>>) -> ActorOut {
        let mem = mem.expect("UnfrozenPolicy::actor: recurrent policy called without a Memory");
        let s = &self.student;
        let (k, hs) = (s.members(), s.hidden());
        let b = g.shape(mem.h0).rows();
        let h0 = g.reshape(mem.h0, [b * k, hs]);
        let h0 = g.gather_rows(h0, &member_major(k, b));
        let mut h = g.reshape(h0, [k, b, hs]);
        let mut means = Vec::with_capacity(mem.steps);
        for t in 0..mem.steps {
            if let Some(r) = mem.resets {
                let flags = &r[t * b..(t + 1) * b];
                if flags.iter().any(|&f| f != 0.0) {
                    let keep = g.constant_with([k * b, 1], |kv| {
                        for (i, v) in kv.iter_mut().enumerate() {
                            *v = 1.0 - flags[i % b];
                        }
                    });
                    h = g.mul(h, keep);
                }
            }
            let x = g.slice_rows(obs, t * b, b);
            let op = g.slice(x, 0, PROPRIO_DIM);
            let ht = g.slice(x, PROPRIO_DIM, s.config().height_input());
            let bv = s.belief_step(g, op, ht, h, 1, &mut Dropout::Off, &[], false);
            h = bv.hidden;
            let var = s.config().variance_input.then(|| {
                // eq. 3 over the K passes, in the graph, detached
                let mu = g.slice(bv.heights, 0, HEIGHTS_DIM);
                let mu = g.reshape(mu, [k, b * HEIGHTS_DIM]);
                let mean = g.mean_axis(mu, 0);
                let dev = g.sub(mu, mean);
                let dev = g.square(dev);
                let epi = g.mean_axis(dev, 0);
                let ls = g.slice(bv.heights, HEIGHTS_DIM, HEIGHTS_DIM);
                let ls = s.config().log_var.apply(g, ls);
                let v = g.exp(ls);
                let v = g.reshape(v, [k, b * HEIGHTS_DIM]);
                let ale = g.mean_axis(v, 0);
                let tot = g.add(epi, ale);
                let tot = g.reshape(tot, [b, HEIGHTS_DIM]);
                g.stop_gradient(tot)
            });
            means.push(s.act(g, op, bv.belief_mean, var));
        }
        let mean = if means.len() == 1 {
            means[0]
        } else {
            g.concat_rows(&means)
        };
        let hk = g.reshape(h, [k * b, hs]);
        let hb = g.gather_rows(hk, &env_major(k, b));
        let hidden = g.reshape(hb, [b, k * hs]);
        let ls = g.param(self.log_std);
        let log_std = g.clamp(ls, self.cfg.log_std_min, self.cfg.log_std_max);
        ActorOut {
            mean,
            log_std,
            hidden: Some(hidden),
        }
    }
    /// Feed-forward on the privileged observation; a given [`Memory`]'s state is passed through
    /// unchanged (the runner keeps a critic state of `hidden_dim` for every recurrent policy).
    fn critic(&self, g: &mut Graph, obs: Var, mem: Option<Memory<'_>>) -> CriticOut {
        CriticOut {
            value: self.critic.forward(g, obs),
            hidden: mem.map(|m| m.h0),
        }
    }
}
