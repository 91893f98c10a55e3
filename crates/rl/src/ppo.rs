//! PPO with rsl_rl's defaults and semantics (`rsl_rl.algorithms.PPO`).

use rand::Rng;
use serde::{Deserialize, Serialize};
use wary_nn::{Adam, AdamConfig, Grads, Graph, Tape, Var, gaussian_entropy, gaussian_log_prob};

use crate::actor_critic::{Memory, Policy};
use crate::storage::{RolloutStorage, SequenceBatch, gather_rows};
use crate::{Error, Result};

/// Learning-rate schedule.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Schedule {
    /// rsl_rl's adaptive KL: `lr ÷ factor` when KL > 2·target, `× factor` when 0 < KL < target/2,
    /// bounded to `[lr_min, lr_max]`; checked before every minibatch step.
    Adaptive,
    /// Constant learning rate.
    Fixed,
}

/// PPO hyper-parameters. `Default` = rsl_rl / legged_gym's `LeggedRobotCfgPPO`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PpoConfig {
    /// Ratio clip ε (also the value-clip range).
    pub clip_param: f32,
    /// Use the clipped value loss `max((V−R)², (V_old + clip(V−V_old, ±ε) − R)²)`.
    pub use_clipped_value_loss: bool,
    /// Value loss coefficient.
    pub value_loss_coef: f32,
    /// Entropy bonus coefficient.
    pub entropy_coef: f32,
    /// Discount γ.
    pub gamma: f32,
    /// GAE λ.
    pub lam: f32,
    /// Epochs per update.
    pub num_learning_epochs: usize,
    /// Minibatches per epoch.
    pub num_mini_batches: usize,
    /// Initial Adam learning rate.
    pub learning_rate: f32,
    /// Learning-rate schedule.
    pub schedule: Schedule,
    /// Target KL of the adaptive schedule.
    pub desired_kl: f32,
    /// Adaptive schedule factor.
    pub lr_factor: f32,
    /// Lower bound of the adaptive learning rate.
    pub lr_min: f32,
    /// Upper bound of the adaptive learning rate.
    pub lr_max: f32,
    /// Global gradient-norm clip.
    pub max_grad_norm: f32,
    /// Normalise advantages over the whole rollout.
    pub normalize_advantage: bool,
    /// Threads for the matrix products of the update (1: sequential; more: faer over rayon's pool).
    /// Results depend on it (summation order), not on the machine.
    pub num_threads: usize,
}

impl Default for PpoConfig {
    fn default() -> Self {
        Self {
            clip_param: 0.2,
            use_clipped_value_loss: true,
            value_loss_coef: 1.0,
            entropy_coef: 0.01,
            gamma: 0.99,
            lam: 0.95,
            num_learning_epochs: 5,
            num_mini_batches: 4,
            learning_rate: 1e-3,
            schedule: Schedule::Adaptive,
            desired_kl: 0.01,
            lr_factor: 1.5,
            lr_min: 1e-5,
            lr_max: 1e-2,
            max_grad_norm: 1.0,
            normalize_advantage: true,
            num_threads: 1,
        }
    }
}

impl PpoConfig {
    /// Check every field; the error names the first bad one (`ppo.<field>`).
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &str, v: &dyn std::fmt::Display, why: &str| {
            Err(Error::Config {
                field: format!("ppo.{field}"),
                reason: format!("{v} {why}"),
            })
        };
        let pos = |x: f32| x.is_finite() && x > 0.0;
        let nonneg = |x: f32| x.is_finite() && x >= 0.0;
        if !pos(self.clip_param) {
            return bad("clip_param", &self.clip_param, "must be > 0");
        }
        if !nonneg(self.value_loss_coef) {
            return bad("value_loss_coef", &self.value_loss_coef, "must be ≥ 0");
        }
        if !nonneg(self.entropy_coef) {
            return bad("entropy_coef", &self.entropy_coef, "must be ≥ 0");
        }
        if !(self.gamma.is_finite() && (0.0..=1.0).contains(&self.gamma)) {
            return bad("gamma", &self.gamma, "must lie in [0, 1]");
        }
        if !(self.lam.is_finite() && (0.0..=1.0).contains(&self.lam)) {
            return bad("lam", &self.lam, "must lie in [0, 1]");
        }
        if self.num_learning_epochs == 0 {
            return bad("num_learning_epochs", &0, "must be ≥ 1");
        }
        if self.num_mini_batches == 0 {
            return bad("num_mini_batches", &0, "must be ≥ 1");
        }
        if !pos(self.learning_rate) {
            return bad("learning_rate", &self.learning_rate, "must be > 0");
        }
        if !pos(self.desired_kl) {
            return bad("desired_kl", &self.desired_kl, "must be > 0");
        }
        if !(self.lr_factor.is_finite() && self.lr_factor > 1.0) {
            return bad("lr_factor", &self.lr_factor, "must be > 1");
        }
        if !pos(self.lr_min) || !pos(self.lr_max) || self.lr_min > self.lr_max {
            return bad(
                "lr_min",
                &self.lr_min,
                &format!(
                    "and lr_max {} must satisfy 0 < lr_min ≤ lr_max",
                    self.lr_max
                ),
            );
        }
        if !pos(self.max_grad_norm) {
            return bad("max_grad_norm", &self.max_grad_norm, "must be > 0");
        }
        if self.num_threads == 0 {
            return bad("num_threads", &0, "must be ≥ 1");
        }
        Ok(())
    }

    /// The [`wary_nn::Par`] of [`PpoConfig::num_threads`].
    pub fn par(&self) -> wary_nn::Par {
        match std::num::NonZeroUsize::new(self.num_threads) {
            Some(n) if n.get() > 1 => wary_nn::Par::Rayon(n),
            _ => wary_nn::Par::Seq,
        }
    }

    /// The adaptive-KL rule applied to `lr` given a minibatch's mean KL.
    pub fn adapt_lr(&self, lr: f32, kl_mean: f32) -> f32 {
        if kl_mean > self.desired_kl * 2.0 {
            (lr / self.lr_factor).max(self.lr_min)
        } else if kl_mean < self.desired_kl / 2.0 && kl_mean > 0.0 {
            (lr * self.lr_factor).min(self.lr_max)
        } else {
            lr
        }
    }
}

/// The inputs of one PPO minibatch, gathered from a [`RolloutStorage`] (`R` rows).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Minibatch {
    /// `[R, actor_dim]`
    pub actor_obs: Vec<f32>,
    /// `[R, critic_dim]`
    pub critic_obs: Vec<f32>,
    /// `[R, A]`
    pub actions: Vec<f32>,
    /// `[R]`
    pub old_log_probs: Vec<f32>,
    /// `[R, A]`
    pub old_mu: Vec<f32>,
    /// `[R, A]`
    pub old_sigma: Vec<f32>,
    /// `[R]`: values at collection time.
    pub target_values: Vec<f32>,
    /// `[R]`
    pub returns: Vec<f32>,
    /// `[R]`
    pub advantages: Vec<f32>,
    /// Recurrent context (time-major rows), if the policy is recurrent.
    pub seq: Option<SequenceBatch>,
}

impl Minibatch {
    /// Rows `rows` of `s` (reusing this batch's buffers).
    pub fn gather(&mut self, s: &RolloutStorage, rows: &[usize]) {
        gather_rows(&s.actor_obs, s.actor_dim, rows, &mut self.actor_obs);
        gather_rows(&s.critic_obs, s.critic_dim, rows, &mut self.critic_obs);
        gather_rows(&s.actions, s.action_dim, rows, &mut self.actions);
        gather_rows(&s.log_probs, 1, rows, &mut self.old_log_probs);
        gather_rows(&s.mu, s.action_dim, rows, &mut self.old_mu);
        gather_rows(&s.sigma, s.action_dim, rows, &mut self.old_sigma);
        gather_rows(&s.values, 1, rows, &mut self.target_values);
        gather_rows(&s.returns, 1, rows, &mut self.returns);
        gather_rows(&s.advantages, 1, rows, &mut self.advantages);
        self.seq = None;
    }

    /// Rows `R`.
    pub fn len(&self) -> usize {
        self.returns.len()
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.returns.is_empty()
    }
}

/// The terms of the PPO loss as graph nodes (scalars), plus the KL of the batch (a value).
#[derive(Clone, Copy, Debug)]
pub struct LossTerms {
    /// `surrogate + value_loss_coef · value − entropy_coef · entropy`.
    pub loss: Var,
    /// Clipped surrogate loss `mean(max(−A·r, −A·clip(r, 1±ε)))`.
    pub surrogate: Var,
    /// (Clipped) value loss.
    pub value: Var,
    /// Mean entropy.
    pub entropy: Var,
    /// Mean KL(π_old ‖ π) of the batch, rsl_rl's formula (with its `+1e-5` inside the log).
    pub kl: f32,
}

/// Build the PPO loss of `batch` on graph `g` (rsl_rl's `PPO.update` body), copying the batch into
/// the graph. Both heads come from one [`Policy::evaluate`] call.
///
/// # Panics
/// If the batch does not fit the policy's sizes.
#[track_caller]
pub fn ppo_loss<P: Policy + ?Sized>(
    g: &mut Graph,
    policy: &P,
    cfg: &PpoConfig,
    batch: &Minibatch,
) -> LossTerms {
    loss_with(g, policy, cfg, batch, &mut |g, data, shape| {
        g.input_slice(data, shape)
    })
}

/// [`ppo_loss`] with the observations and actions read in place from `batch`
/// ([`Graph::input_ref`]), which must then outlive the pass: the same values and gradients without
/// the copies. [`Ppo::step_minibatch`] uses it.
///
/// # Panics
/// If the batch does not fit the policy's sizes.
#[track_caller]
pub fn ppo_loss_borrowed<'t, P: Policy + ?Sized>(
    g: &mut Graph<'t>,
    policy: &P,
    cfg: &PpoConfig,
    batch: &'t Minibatch,
) -> LossTerms {
    loss_with(g, policy, cfg, batch, &mut |g, data, shape| {
        g.input_ref(data, shape)
    })
}

/// How [`loss_with`] puts a batch field into the graph (copied or borrowed).
type InputFn<'a, 't, 'd> = dyn FnMut(&mut Graph<'t>, &'d [f32], [usize; 2]) -> Var + 'a;

#[track_caller]
fn loss_with<'t, 'd, P: Policy + ?Sized>(
    g: &mut Graph<'t>,
    policy: &P,
    cfg: &PpoConfig,
    batch: &'d Minibatch,
    input: &mut InputFn<'_, 't, 'd>,
) -> LossTerms {
    let r = batch.len();
    let (da, dc, na) = (policy.actor_dim(), policy.critic_dim(), policy.action_dim());
    let ao = input(g, &batch.actor_obs, [r, da]);
    let co = input(g, &batch.critic_obs, [r, dc]);
    let (am, cm) = match &batch.seq {
        Some(s) => {
            let b = s.envs.len();
            let h = policy.hidden_dim();
            let ha = g.input_slice(&s.actor_h0, [b, h]);
            let hc = g.input_slice(&s.critic_h0, [b, h]);
            (
                Some(Memory {
                    h0: ha,
                    resets: Some(&s.resets),
                    steps: s.steps,
                }),
                Some(Memory {
                    h0: hc,
                    resets: Some(&s.resets),
                    steps: s.steps,
                }),
            )
        }
        None => (None, None),
    };
    let (act, crit) = policy.evaluate(g, ao, co, am, cm);
    let value = crit.value;
    // KL between the old and the current policy (values only).
    let kl = {
        let mu = g.value(act.mean);
        let ls = g.value(act.log_std);
        let per_row = ls.len() != na;
        let mut total = 0.0f64;
        for i in 0..r {
            let mut s = 0.0f32;
            for j in 0..na {
                let l = if per_row { ls[i * na + j] } else { ls[j] };
                let sigma = l.exp();
                let (om, os) = (batch.old_mu[i * na + j], batch.old_sigma[i * na + j]);
                s += (sigma / os + 1e-5).ln()
                    + (os * os + (om - mu[i * na + j]).powi(2)) / (2.0 * sigma * sigma)
                    - 0.5;
            }
            total += s as f64;
        }
        (total / r.max(1) as f64) as f32
    };
    let actions = input(g, &batch.actions, [r, na]);
    let logp = gaussian_log_prob(g, act.mean, act.log_std, actions);
    let ent = gaussian_entropy(g, act.log_std);
    let entropy = g.mean(ent);
    let old_logp = input(g, &batch.old_log_probs, [r, 1]);
    let d = g.sub(logp, old_logp);
    let ratio = g.exp(d);
    let adv = input(g, &batch.advantages, [r, 1]);
    let neg_adv = g.neg(adv);
    let s1 = g.mul(ratio, neg_adv);
    let clipped = g.clamp(ratio, 1.0 - cfg.clip_param, 1.0 + cfg.clip_param);
    let s2 = g.mul(clipped, neg_adv);
    let smax = g.maximum(s1, s2);
    let surrogate = g.mean(smax);
    let ret = input(g, &batch.returns, [r, 1]);
    let vl = if cfg.use_clipped_value_loss {
        let tv = input(g, &batch.target_values, [r, 1]);
        let dv = g.sub(value, tv);
        let dv = g.clamp(dv, -cfg.clip_param, cfg.clip_param);
        let vc = g.add(dv, tv);
        let e1 = g.sub(value, ret);
        let e1 = g.square(e1);
        let e2 = g.sub(vc, ret);
        let e2 = g.square(e2);
        let m = g.maximum(e1, e2);
        g.mean(m)
    } else {
        let e = g.sub(ret, value);
        let e = g.square(e);
        g.mean(e)
    };
    let v = g.mul_scalar(vl, cfg.value_loss_coef);
    let loss = g.add(surrogate, v);
    let e = g.mul_scalar(entropy, cfg.entropy_coef);
    let loss = g.sub(loss, e);
    LossTerms {
        loss,
        surrogate,
        value: vl,
        entropy,
        kl,
    }
}

/// Statistics of one [`Ppo::update`] (means over the minibatches that were applied).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct UpdateStats {
    /// Mean value loss.
    pub value_loss: f32,
    /// Mean surrogate loss.
    pub surrogate_loss: f32,
    /// Mean entropy.
    pub entropy: f32,
    /// Mean KL.
    pub kl: f32,
    /// KL of the update's first minibatch, measured before any step: the policy then equals the one
    /// that collected the rollout, so anything but ~0 means the stored and the recomputed
    /// distributions differ (a diagnostic).
    pub kl_first: f32,
    /// Mean gradient norm before clipping.
    pub grad_norm: f32,
    /// Learning rate after the update.
    pub learning_rate: f32,
    /// Minibatch steps applied.
    pub applied: usize,
    /// Minibatch steps skipped because the loss or a gradient was non-finite.
    pub skipped: usize,
    /// Why the first skipped step was skipped.
    pub skip_reason: Option<String>,
}

/// PPO: an Adam optimizer over the policy's parameters, with reused tape and gradient buffers.
pub struct Ppo {
    /// Hyper-parameters.
    pub cfg: PpoConfig,
    /// The optimizer (its `lr` is the current, possibly adapted, learning rate).
    pub optimizer: Adam,
    tape: Tape,
    grads: Grads,
    batch: Minibatch,
}

impl Ppo {
    /// PPO for `policy`.
    ///
    /// # Errors
    /// If the config is invalid.
    pub fn new<P: Policy + ?Sized>(cfg: PpoConfig, policy: &P) -> Result<Self> {
        cfg.validate()?;
        let optimizer = Adam::new(
            AdamConfig {
                lr: cfg.learning_rate,
                ..AdamConfig::default()
            },
            policy.params(),
        );
        Ok(Self {
            grads: Grads::zeros_like(policy.params()),
            optimizer,
            tape: Tape::new(),
            batch: Minibatch::default(),
            cfg,
        })
    }

    /// The current learning rate.
    pub fn learning_rate(&self) -> f32 {
        self.optimizer.lr()
    }

    /// One minibatch step: adaptive KL (before the step, as rsl_rl), loss, backward, finiteness
    /// check, global-norm clip, Adam. Returns `(surrogate, value, entropy, kl, grad_norm)` or the
    /// reason the step was skipped.
    pub fn step_minibatch<P: Policy + ?Sized>(
        &mut self,
        policy: &mut P,
        batch: &Minibatch,
    ) -> std::result::Result<[f32; 5], String> {
        self.grads.zero();
        let (terms, vals) = {
            let mut g = self.tape.graph(policy.params());
            g.set_par(self.cfg.par());
            let t = ppo_loss_borrowed(&mut g, policy, &self.cfg, batch);
            let vals = [
                g.scalar(t.surrogate),
                g.scalar(t.value),
                g.scalar(t.entropy),
                t.kl,
                g.scalar(t.loss),
            ];
            if self.cfg.schedule == Schedule::Adaptive && t.kl.is_finite() {
                let lr = self.cfg.adapt_lr(self.optimizer.lr(), t.kl);
                self.optimizer.set_lr(lr);
            }
            if !vals[4].is_finite() {
                return Err(format!(
                    "non-finite loss {} (surrogate {}, value {}, entropy {})",
                    vals[4], vals[0], vals[1], vals[2]
                ));
            }
            g.backward(t.loss, &mut self.grads);
            (t, vals)
        };
        let _ = terms;
        if let Err(e) = self.grads.check_finite(policy.params()) {
            return Err(e.to_string());
        }
        let norm = self.grads.clip_global_norm(self.cfg.max_grad_norm);
        self.optimizer.step(policy.params_mut(), &self.grads);
        Ok([vals[0], vals[1], vals[2], vals[3], norm])
    }

    /// `num_learning_epochs × num_mini_batches` minibatch steps over `storage` (whose returns must have
    /// been computed). Recurrent policies get [`RolloutStorage::recurrent_minibatches`], others
    /// [`RolloutStorage::minibatches`]; `rng` shuffles.
    pub fn update<P: Policy + ?Sized>(
        &mut self,
        policy: &mut P,
        storage: &RolloutStorage,
        rng: &mut (impl Rng + ?Sized),
    ) -> UpdateStats {
        let (e, m) = (self.cfg.num_learning_epochs, self.cfg.num_mini_batches);
        let mut stats = UpdateStats::default();
        let mut sums = [0.0f64; 5];
        let mut batch = std::mem::take(&mut self.batch);
        let mut run = |this: &mut Self, batch: &Minibatch, stats: &mut UpdateStats| match this
            .step_minibatch(policy, batch)
        {
            Ok(v) => {
                if stats.applied + stats.skipped == 0 {
                    stats.kl_first = v[3];
                }
                stats.applied += 1;
                for (s, x) in sums.iter_mut().zip(v) {
                    *s += x as f64;
                }
            }
            Err(reason) => {
                stats.skipped += 1;
                stats.skip_reason.get_or_insert(reason);
            }
        };
        if storage.hidden_dim > 0 {
            for sb in storage.recurrent_minibatches(m, e, rng) {
                batch.gather(storage, &sb.rows);
                batch.seq = Some(sb);
                run(self, &batch, &mut stats);
            }
        } else {
            for rows in storage.minibatches(m, e, rng) {
                batch.gather(storage, &rows);
                run(self, &batch, &mut stats);
            }
        }
        self.batch = batch;
        let k = stats.applied.max(1) as f64;
        stats.surrogate_loss = (sums[0] / k) as f32;
        stats.value_loss = (sums[1] / k) as f32;
        stats.entropy = (sums[2] / k) as f32;
        stats.kl = (sums[3] / k) as f32;
        stats.grad_norm = (sums[4] / k) as f32;
        stats.learning_rate = self.optimizer.lr();
        stats
    }
}
