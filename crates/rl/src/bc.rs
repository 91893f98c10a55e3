//! Behaviour cloning and DAgger for distillation: a student imitates a teacher's actions on the
//! student's own rollouts, with a hook for extra losses (e.g. the student's reconstruction loss).

use rand::Rng;
use serde::{Deserialize, Serialize};
use wary_nn::{Adam, AdamConfig, Grads, Graph, Tape, Var, mse};

use crate::actor_critic::Policy;
use crate::env::{ACTOR, Observations, VecEnv};
use crate::normalizer::Normalizer;
use crate::storage::{gather_rows, permutation};
use crate::{Error, Result};

/// Behaviour-cloning hyper-parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BcConfig {
    /// Adam learning rate.
    pub learning_rate: f32,
    /// Passes over the dataset per [`Bc::update`].
    pub num_epochs: usize,
    /// Minibatches per epoch (a fresh permutation per epoch).
    pub num_mini_batches: usize,
    /// Global gradient-norm clip.
    pub max_grad_norm: f32,
}

impl Default for BcConfig {
    fn default() -> Self {
        Self {
            learning_rate: 1e-3,
            num_epochs: 5,
            num_mini_batches: 4,
            max_grad_norm: 1.0,
        }
    }
}

impl BcConfig {
    /// Check every field; the error names the first bad one (`bc.<field>`).
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &str, reason: &str| {
            Err(Error::Config {
                field: format!("bc.{field}"),
                reason: reason.into(),
            })
        };
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return bad("learning_rate", "must be > 0");
        }
        if self.num_epochs == 0 {
            return bad("num_epochs", "must be ≥ 1");
        }
        if self.num_mini_batches == 0 {
            return bad("num_mini_batches", "must be ≥ 1");
        }
        if !(self.max_grad_norm.is_finite() && self.max_grad_norm > 0.0) {
            return bad("max_grad_norm", "must be > 0");
        }
        Ok(())
    }
}

/// One minibatch as seen by the extra-loss hook.
#[derive(Clone, Copy, Debug)]
pub struct BcBatch<'a> {
    /// Dataset rows of this minibatch.
    pub rows: &'a [usize],
    /// The student's (normalised) observations as a graph input, `[R, actor_dim]`.
    pub obs: Var,
    /// The student's action mean, `[R, A]`.
    pub mean: Var,
}

/// Statistics of one [`Bc::update`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BcStats {
    /// Mean action MSE.
    pub action_loss: f32,
    /// Mean extra loss (0 without a hook).
    pub extra_loss: f32,
    /// Steps applied.
    pub applied: usize,
    /// Steps skipped for non-finite losses or gradients.
    pub skipped: usize,
    /// Why the first skip happened.
    pub skip_reason: Option<String>,
}

/// Behaviour cloning: `loss = mse(student mean, teacher action) + extra`.
pub struct Bc {
    /// Hyper-parameters.
    pub cfg: BcConfig,
    /// The student's optimizer.
    pub optimizer: Adam,
    tape: Tape,
    grads: Grads,
    obs: Vec<f32>,
    act: Vec<f32>,
}

impl Bc {
    /// Behaviour cloning for `student`.
    ///
    /// # Errors
    /// If the config is invalid.
    pub fn new<P: Policy + ?Sized>(cfg: BcConfig, student: &P) -> Result<Self> {
        cfg.validate()?;
        Ok(Self {
            optimizer: Adam::new(
                AdamConfig {
                    lr: cfg.learning_rate,
                    ..AdamConfig::default()
                },
                student.params(),
            ),
            grads: Grads::zeros_like(student.params()),
            tape: Tape::new(),
            obs: Vec::new(),
            act: Vec::new(),
            cfg,
        })
    }

    /// Train `student` (feed-forward) on `obs: [M, actor_dim]` (already normalised) labelled with
    /// `teacher_actions: [M, A]`. `extra(g, batch)` may add a loss term built on the same graph (it
    /// must only use the student's parameters); return `None` for none.
    ///
    /// # Panics
    /// If the arrays do not fit the student's sizes.
    #[track_caller]
    pub fn update<P: Policy + ?Sized>(
        &mut self,
        student: &mut P,
        obs: &[f32],
        teacher_actions: &[f32],
        rng: &mut (impl Rng + ?Sized),
        mut extra: impl FnMut(&mut Graph, &BcBatch<'_>) -> Option<Var>,
    ) -> BcStats {
        let (da, na) = (student.actor_dim(), student.action_dim());
        let m = obs.len() / da;
        assert_eq!(
            obs.len(),
            m * da,
            "Bc::update: {} observations for dim {da}",
            obs.len()
        );
        assert_eq!(
            teacher_actions.len(),
            m * na,
            "Bc::update: {} labels for {m} rows × {na}",
            teacher_actions.len()
        );
        let mb = m / self.cfg.num_mini_batches;
        let mut st = BcStats::default();
        let (mut sa, mut se) = (0.0f64, 0.0f64);
        for _ in 0..self.cfg.num_epochs {
            let perm = permutation(m, rng);
            for b in 0..self.cfg.num_mini_batches {
                let rows = &perm[b * mb..(b + 1) * mb];
                if rows.is_empty() {
                    continue;
                }
                gather_rows(obs, da, rows, &mut self.obs);
                gather_rows(teacher_actions, na, rows, &mut self.act);
                self.grads.zero();
                let r = rows.len();
                let outcome = {
                    let mut g = self.tape.graph(student.params());
                    let x = g.input_slice(&self.obs, [r, da]);
                    let y = g.input_slice(&self.act, [r, na]);
                    let out = student.actor(&mut g, x, None);
                    let la = mse(&mut g, out.mean, y);
                    let batch = BcBatch {
                        rows,
                        obs: x,
                        mean: out.mean,
                    };
                    let ex = extra(&mut g, &batch);
                    let loss = match ex {
                        Some(e) => g.add(la, e),
                        None => la,
                    };
                    let (va, ve) = (g.scalar(la), ex.map_or(0.0, |e| g.scalar(e)));
                    if g.scalar(loss).is_finite() {
                        g.backward(loss, &mut self.grads);
                        Ok((va, ve))
                    } else {
                        Err(format!("non-finite loss (action {va}, extra {ve})"))
                    }
                };
                let outcome = outcome.and_then(|v| {
                    self.grads
                        .check_finite(student.params())
                        .map(|()| v)
                        .map_err(|e| e.to_string())
                });
                match outcome {
                    Ok((va, ve)) => {
                        self.grads.clip_global_norm(self.cfg.max_grad_norm);
                        self.optimizer.step(student.params_mut(), &self.grads);
                        st.applied += 1;
                        sa += va as f64;
                        se += ve as f64;
                    }
                    Err(e) => {
                        st.skipped += 1;
                        st.skip_reason.get_or_insert(e);
                    }
                }
            }
        }
        let k = st.applied.max(1) as f64;
        st.action_loss = (sa / k) as f32;
        st.extra_loss = (se / k) as f32;
        st
    }
}

/// A DAgger dataset: the student's normalised observations and the teacher's labels.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Dataset {
    /// `[M, actor_dim]`
    pub obs: Vec<f32>,
    /// `[M, A]`
    pub labels: Vec<f32>,
}

/// DAgger collection: the **student** drives (its mean action) for `steps` steps of `env`; at every
/// step `teacher(observations, labels: [N, A])` writes the teacher's actions for the same states.
/// The student's actor observations are normalised by `norm` (updated as it goes). Non-finite rows
/// are dropped and the env reset.
pub fn dagger_collect<E: VecEnv + ?Sized, P: Policy + ?Sized>(
    env: &mut E,
    student: &P,
    norm: &mut Normalizer,
    steps: usize,
    mut teacher: impl FnMut(&Observations, &mut [f32]),
) -> Dataset {
    let n = env.num_envs();
    let (da, na) = (student.actor_dim(), student.action_dim());
    let mut data = Dataset::default();
    let mut tape = Tape::new();
    let mut obs = Vec::new();
    let mut labels = vec![0.0f32; n * na];
    let mut actions = vec![0.0f32; n * na];
    for _ in 0..steps {
        let o = env.observations();
        teacher(o, &mut labels);
        obs.clear();
        obs.extend_from_slice(o.get(ACTOR));
        norm.update(&obs);
        norm.normalize(&mut obs);
        {
            let mut g = tape.no_grad(student.params());
            let x = g.input_slice(&obs, [n, da]);
            let out = student.actor(&mut g, x, None);
            actions.copy_from_slice(g.value(out.mean));
        }
        for i in 0..n {
            let (ro, rl) = (&obs[i * da..(i + 1) * da], &labels[i * na..(i + 1) * na]);
            if ro.iter().chain(rl).all(|x| x.is_finite()) {
                data.obs.extend_from_slice(ro);
                data.labels.extend_from_slice(rl);
            }
        }
        let res = env.step(&actions);
        let bad: Vec<usize> = (0..n)
            .filter(|&i| !res.rewards[i].is_finite() || !res.obs.row_is_finite(i))
            .collect();
        for i in bad {
            env.reset_env(i);
        }
    }
    data
}
