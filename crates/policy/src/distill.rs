//! Distillation of the teacher into the student (paper §2.3, Fig. 7 stage 2; ARCHITECTURE.md §5).
//!
//! Loss of one chunk of `T` steps × `B` envs (truncated BPTT: gradients run through the chunk, the
//! GRU states are carried, detached, from one chunk to the next and zeroed at episode starts):
//!
//! ```text
//! L = mean_{t,b} ‖a(t,b) − a_T(t,b)‖² / 16                      action MSE against the teacher labels
//!   + λ_h · NLL_eq.1(ĥ_m, s_m; h*)                               height reconstruction, every pass m
//!   + λ_s · NLL_eq.1(ŝ_m, s'_m; s)                                privileged reconstruction
//! ```
//!
//! - The action net reads the mean belief (recomputed in the graph) and the per-point total variance
//!   the rollout computed with the configured `M = K·D` passes ([`DistillBatch::variance`]; the same
//!   weights, since the rollout ran just before the update), so it learns on the variance scale it
//!   acts with. Gradients flow from the action loss into the belief encoder through the mean belief;
//!   the variance input is **detached**, so the variance is shaped by eq. 1 alone and the action loss
//!   cannot shrink or inflate it to its own ends. Without a rollout variance the update computes it
//!   from its own `K·D_train` passes (`wary_uncertainty::combine_into` on the values).
//! - Dropout: one mask per sample, member and pass, sampled from the distiller's seeded stream;
//!   `D_train = dropout_passes` (default 1: one mask per sample and member).
//! - Each member has its own initialisation (the [`Student`] draws them independently) and its own data:
//!   every step, each member's reconstruction losses count its own random subset of the env columns
//!   (the first `⌈member_fraction·B⌉` entries of a per-member permutation, a bagging of the columns).
//!   The action loss sees every column through all members (it needs the ensemble mean).

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use wary_nn::{Adam, AdamConfig, Grads, Graph, Tape, Tensor, Var};
use wary_uncertainty::{LogVarRange, Prediction};

use crate::error::{Error, Result, bad};
use crate::obs::{ACTION_DIM, HEIGHTS_DIM, PRIVILEGED_DIM, PROPRIO_DIM};
use crate::student::{Dropout, Student, tile_indices};

/// Settings of the [`Distiller`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DistillConfig {
    /// Adam learning rate.
    pub learning_rate: f32,
    /// Weight λ_h of the height-reconstruction NLL.
    pub height_weight: f32,
    /// Weight λ_s of the privileged-reconstruction NLL.
    pub privileged_weight: f32,
    /// MC-dropout passes per member during training, D_train.
    pub dropout_passes: usize,
    /// Fraction of the env columns each member's reconstruction loss counts, in (0, 1].
    pub member_fraction: f32,
    /// Global gradient-norm clip.
    pub max_grad_norm: f32,
    /// Seed of the dropout-mask and column streams.
    pub seed: u64,
    /// Threads of the update's matrix products (`1`: this thread only).
    pub num_threads: usize,
    /// Adam steps per chunk: the env columns are cut into this many groups, one step each.
    pub num_minibatches: usize,
}

impl Default for DistillConfig {
    fn default() -> Self {
        Self {
            learning_rate: 1e-3,
            height_weight: 1.0,
            privileged_weight: 1.0,
            dropout_passes: 1,
            member_fraction: 0.8,
            max_grad_norm: 1.0,
            seed: 0,
            num_threads: 1,
            num_minibatches: 1,
        }
    }
}

impl DistillConfig {
    /// Check every field; the error names the first bad one (`distill.<field>`).
    pub fn validate(&self) -> Result<()> {
        let pos = |field: &str, v: f32| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(bad(field, format!("{v} must be > 0")))
            }
        };
        pos("distill.learning_rate", self.learning_rate)?;
        pos("distill.max_grad_norm", self.max_grad_norm)?;
        for (f, v) in [
            ("distill.height_weight", self.height_weight),
            ("distill.privileged_weight", self.privileged_weight),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(f, format!("{v} must be ≥ 0")));
            }
        }
        if self.dropout_passes == 0 {
            return Err(bad("distill.dropout_passes", "must be ≥ 1"));
        }
        if self.num_threads == 0 {
            return Err(bad("distill.num_threads", "must be ≥ 1"));
        }
        if self.num_minibatches == 0 {
            return Err(bad("distill.num_minibatches", "must be ≥ 1"));
        }
        if !(self.member_fraction > 0.0 && self.member_fraction <= 1.0) {
            return Err(bad(
                "distill.member_fraction",
                format!("{} must be in (0, 1]", self.member_fraction),
            ));
        }
        Ok(())
    }
}

/// One chunk of `T` steps × `B` envs, time-major (row `t·B + j` is step `t` of env column `j`).
#[derive(Clone, Copy, Debug)]
pub struct DistillBatch<'a> {
    /// Steps T.
    pub steps: usize,
    /// Env columns B (the distiller's `num_envs`).
    pub envs: usize,
    /// Proprioception `[T·B, 133]`.
    pub proprio: &'a [f32],
    /// Noisy heights the student sees `[T·B, 208]` (`[T·B, 416]` = `[h~ | mask]` for a student with
    /// `missing_input`).
    pub heights: &'a [f32],
    /// True heights `[T·B, 208]` (reconstruction target).
    pub true_heights: &'a [f32],
    /// Privileged state `[T·B, 50]` (reconstruction target).
    pub privileged: &'a [f32],
    /// Teacher actions `[T·B, 16]`.
    pub teacher_actions: &'a [f32],
    /// `[T·B]`: 1 where an episode starts at that step (the GRU states are zeroed before it).
    pub resets: &'a [f32],
    /// The per-point total variance `[T·B, 208]` the rollout computed with the configured `M = K·D`
    /// passes, fed to the action net as its (detached) variance input. `None`: computed from the
    /// update's own `K·D_train` passes, whose epistemic part is noisier and smaller in expectation
    /// (the population variance of fewer passes), i.e. another scale than the policy sees in use.
    pub variance: Option<&'a [f32]>,
}

impl DistillBatch<'_> {
    fn check(&self, height_input: usize) -> Result<()> {
        let r = self.steps * self.envs;
        for (name, data, dim) in [
            ("proprio", self.proprio, PROPRIO_DIM),
            ("heights", self.heights, height_input),
            ("true_heights", self.true_heights, HEIGHTS_DIM),
            ("privileged", self.privileged, PRIVILEGED_DIM),
            ("teacher_actions", self.teacher_actions, ACTION_DIM),
            ("resets", self.resets, 1),
            (
                "variance",
                self.variance.unwrap_or(self.true_heights),
                HEIGHTS_DIM,
            ),
        ] {
            if data.len() != r * dim {
                return Err(bad(
                    &format!("batch.{name}"),
                    format!(
                        "{} values, expected T·B·{dim} = {}·{}·{dim}",
                        data.len(),
                        self.steps,
                        self.envs
                    ),
                ));
            }
            if let Some(i) = data.iter().position(|v| !v.is_finite()) {
                return Err(Error::NonFinite {
                    what: format!("batch.{name}"),
                    env: (i / dim) % self.envs.max(1),
                });
            }
        }
        Ok(())
    }
}

/// The losses of one [`Distiller::step`] (before the update).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DistillLosses {
    /// Action MSE against the teacher.
    pub action: f32,
    /// Height-reconstruction NLL (eq. 1, without the ½ ln 2π constant).
    pub heights_nll: f32,
    /// Privileged-reconstruction NLL.
    pub privileged_nll: f32,
    /// The weighted total.
    pub total: f32,
    /// Gradient norm before clipping.
    pub grad_norm: f32,
}

/// Trains a [`Student`] on teacher labels: Adam over all of its parameters, GRU states of the
/// `num_envs` env columns carried between chunks.
pub struct Distiller {
    /// Settings.
    pub cfg: DistillConfig,
    /// The optimizer.
    pub optimizer: Adam,
    tape: Tape,
    grads: Grads,
    rng: ChaCha8Rng,
    hidden: Tensor,
    tile: Vec<usize>,
    pred: Prediction,
}

/// `0.5 · Σ_rows w_row · Σ_cols (e^{-s}(ŷ − y)² + s)` with `s` clamped (eq. 1, weighted by row).
fn weighted_nll(
    g: &mut Graph,
    out: Var,
    dim: usize,
    target: Var,
    weights: Var,
    range: &LogVarRange,
) -> Var {
    let mean = g.slice(out, 0, dim);
    let s = g.slice(out, dim, dim);
    let s = range.apply(g, s);
    let d = g.sub(mean, target);
    let d2 = g.square(d);
    let ns = g.neg(s);
    let iv = g.exp(ns);
    let t = g.mul(d2, iv);
    let t = g.add(t, s);
    let rows = g.sum_axis(t, 1);
    let rows = g.mul(rows, weights);
    let l = g.sum(rows);
    g.mul_scalar(l, 0.5)
}

/// Rows `t·b .. (t+1)·b` of a `[T·B, dim]` matrix.
fn step_rows(x: &[f32], t: usize, b: usize, dim: usize) -> &[f32] {
    &x[t * b * dim..(t + 1) * b * dim]
}

impl Distiller {
    /// A distiller for `student` over `num_envs` env columns.
    ///
    /// # Errors
    /// If the config is invalid or `num_envs` is zero.
    pub fn new(cfg: DistillConfig, student: &Student, num_envs: usize) -> Result<Self> {
        cfg.validate()?;
        if num_envs == 0 {
            return Err(bad("distill.num_envs", "must be ≥ 1"));
        }
        let optimizer = Adam::new(
            AdamConfig {
                lr: cfg.learning_rate,
                ..AdamConfig::default()
            },
            student.params(),
        );
        Ok(Self {
            rng: wary_rl::rng::stream(cfg.seed, 0x5d15),
            optimizer,
            tape: Tape::new(),
            grads: Grads::zeros_like(student.params()),
            hidden: Tensor::zeros([student.members(), num_envs, student.hidden()]),
            tile: Vec::new(),
            pred: Prediction::zeros(num_envs, HEIGHTS_DIM),
            cfg,
        })
    }

    /// The carried GRU states `[K, B, H]`.
    pub fn hidden(&self) -> &Tensor {
        &self.hidden
    }

    /// Replace the carried GRU states (restoring a checkpoint).
    ///
    /// # Errors
    /// If `hidden` is not `[K, B, H]` of this distiller.
    pub fn set_hidden(&mut self, hidden: Tensor) -> Result<()> {
        if hidden.dims() != self.hidden.dims() {
            return Err(bad(
                "distiller.hidden",
                format!(
                    "shape {:?}, expected {:?}",
                    hidden.dims(),
                    self.hidden.dims()
                ),
            ));
        }
        self.hidden = hidden;
        Ok(())
    }

    /// Zero every carried state (e.g. a new set of episodes).
    pub fn reset_hidden(&mut self) {
        self.hidden.data_mut().fill(0.0);
    }

    /// One update on a chunk: forward over the `T` steps (BPTT inside the chunk), the loss of the
    /// module docs, backward, global-norm clip, Adam; then the carried states move to the chunk's end.
    /// With `num_minibatches = n > 1` the env columns are cut into `n` contiguous groups, each one
    /// Adam step on its own columns' `T` steps (their GRU states are carried as usual): `n` times the
    /// optimizer steps for the same samples and about the same compute. The returned losses are the
    /// groups' means.
    ///
    /// # Errors
    /// If the batch has the wrong sizes or non-finite values, or the loss or gradients are not
    /// finite (the student then keeps the groups' updates made before the failing one).
    pub fn step<'a>(
        &mut self,
        student: &mut Student,
        batch: &DistillBatch<'a>,
    ) -> Result<DistillLosses> {
        batch.check(student.config().height_input())?;
        let b = batch.envs;
        if self.hidden.dims()[1] != b {
            return Err(bad(
                "batch.envs",
                format!(
                    "{b} env columns, the distiller has {}",
                    self.hidden.dims()[1]
                ),
            ));
        }
        let groups = self.cfg.num_minibatches.min(b);
        if groups <= 1 {
            let hidden = self.hidden.clone();
            let (losses, h_last) = self.step_columns(student, batch, &hidden)?;
            self.hidden.data_mut().copy_from_slice(&h_last);
            return Ok(losses);
        }
        let (k, hs, t_len) = (student.members(), student.hidden(), batch.steps);
        let mut sum = DistillLosses::default();
        for gi in 0..groups {
            let cols = gi * b / groups..(gi + 1) * b / groups;
            let w = cols.len();
            let take = |x: &[f32], dim: usize| -> Vec<f32> {
                let mut v = Vec::with_capacity(t_len * w * dim);
                for t in 0..t_len {
                    v.extend_from_slice(&x[(t * b + cols.start) * dim..(t * b + cols.end) * dim]);
                }
                v
            };
            let (p, h, th) = (
                take(batch.proprio, PROPRIO_DIM),
                take(batch.heights, student.config().height_input()),
                take(batch.true_heights, HEIGHTS_DIM),
            );
            let (s, a, r) = (
                take(batch.privileged, PRIVILEGED_DIM),
                take(batch.teacher_actions, ACTION_DIM),
                take(batch.resets, 1),
            );
            let var = batch.variance.map(|v| take(v, HEIGHTS_DIM));
            let sub = DistillBatch {
                steps: t_len,
                envs: w,
                proprio: &p,
                heights: &h,
                true_heights: &th,
                privileged: &s,
                teacher_actions: &a,
                resets: &r,
                variance: var.as_deref(),
            };
            let mut hidden = Tensor::zeros([k, w, hs]);
            for km in 0..k {
                hidden.data_mut()[km * w * hs..(km + 1) * w * hs].copy_from_slice(
                    &self.hidden.data()[(km * b + cols.start) * hs..(km * b + cols.end) * hs],
                );
            }
            let (l, h_last) = self.step_columns(student, &sub, &hidden)?;
            for km in 0..k {
                self.hidden.data_mut()[(km * b + cols.start) * hs..(km * b + cols.end) * hs]
                    .copy_from_slice(&h_last[km * w * hs..(km + 1) * w * hs]);
            }
            sum.action += l.action;
            sum.heights_nll += l.heights_nll;
            sum.privileged_nll += l.privileged_nll;
            sum.total += l.total;
            sum.grad_norm += l.grad_norm;
        }
        let n = groups as f32;
        Ok(DistillLosses {
            action: sum.action / n,
            heights_nll: sum.heights_nll / n,
            privileged_nll: sum.privileged_nll / n,
            total: sum.total / n,
            grad_norm: sum.grad_norm / n,
        })
    }

    /// One Adam step on `batch` (every column), from the GRU states `hidden` `[K, B, H]`; returns
    /// the losses and the states at the chunk's end.
    fn step_columns<'a>(
        &mut self,
        student: &mut Student,
        batch: &DistillBatch<'a>,
        hidden: &Tensor,
    ) -> Result<(DistillLosses, Vec<f32>)> {
        let (t_len, b) = (batch.steps, batch.envs);
        let (k, hs) = (student.members(), student.hidden());
        if self.pred.mean.dims()[0] != b {
            self.pred = Prediction::zeros(b, HEIGHTS_DIM);
        }
        let d = self.cfg.dropout_passes;
        let m = k * d;
        if d > 1 && self.tile.len() != k * d * b {
            tile_indices(k, d, b, &mut self.tile);
        }
        // per-member column subsets (bagging): row weight of pass (k, d, j)
        let take = ((self.cfg.member_fraction * b as f32).ceil() as usize).clamp(1, b);
        let mut member_w = vec![0.0f32; k * b];
        for km in 0..k {
            let perm = wary_rl::storage::permutation(b, &mut self.rng);
            for &j in &perm[..take] {
                member_w[km * b + j] = 1.0;
            }
        }
        let norm = (k * d * take * t_len) as f32;
        let row_w = |dim: usize| -> Vec<f32> {
            let mut w = Vec::with_capacity(m * b);
            for km in 0..k {
                for _ in 0..d {
                    w.extend(
                        member_w[km * b..(km + 1) * b]
                            .iter()
                            .map(|v| v / (norm * dim as f32)),
                    );
                }
            }
            w
        };
        let (wh, ws) = (row_w(HEIGHTS_DIM), row_w(PRIVILEGED_DIM));
        let range = student.config().log_var;
        self.grads.zero();
        let cfg = self.cfg.clone();
        let (losses, h_last) = {
            let mut g = self.tape.graph(student.params());
            g.set_par(crate::par(cfg.num_threads));
            let mut h = g.input_slice(hidden.data(), [k, b, hs]);
            let whv = g.input_slice(&wh, [m * b, 1]);
            let wsv = g.input_slice(&ws, [m * b, 1]);
            let mut act_terms = Vec::with_capacity(t_len);
            let mut h_terms = Vec::with_capacity(t_len);
            let mut s_terms = Vec::with_capacity(t_len);
            for t in 0..t_len {
                let rows = t * b..(t + 1) * b;
                let flags = &batch.resets[rows.clone()];
                if flags.iter().any(|&f| f != 0.0) {
                    let keep = g.constant_with([k * b, 1], |kv| {
                        for (i, v) in kv.iter_mut().enumerate() {
                            *v = 1.0 - flags[i % b];
                        }
                    });
                    h = g.mul(h, keep);
                }
                let sl = |x: &'a [f32], dim: usize| step_rows(x, t, b, dim);
                let op = g.input_slice(sl(batch.proprio, PROPRIO_DIM), [b, PROPRIO_DIM]);
                let hi = student.config().height_input();
                let ht = g.input_slice(sl(batch.heights, hi), [b, hi]);
                let bv = student.belief_step(
                    &mut g,
                    op,
                    ht,
                    h,
                    d,
                    &mut Dropout::Sample(&mut self.rng),
                    &self.tile,
                    true,
                );
                h = bv.hidden;
                let var = match batch.variance {
                    Some(v) if student.config().variance_input => {
                        Some(g.input_slice(sl(v, HEIGHTS_DIM), [b, HEIGHTS_DIM]))
                    }
                    _ => student.variance_input(&mut g, &bv, &mut self.pred),
                };
                let a = student.act(&mut g, op, bv.belief_mean, var);
                let at = g.input_slice(sl(batch.teacher_actions, ACTION_DIM), [b, ACTION_DIM]);
                act_terms.push(wary_nn::mse(&mut g, a, at));
                // the targets tiled to every pass (k, d, j) ← j
                let tile_target = |g: &mut Graph, src: &[f32], dim: usize| {
                    g.constant_with([m * b, dim], |buf| {
                        for (r, row) in buf.chunks_exact_mut(dim).enumerate() {
                            let j = r % b;
                            row.copy_from_slice(&src[j * dim..(j + 1) * dim]);
                        }
                    })
                };
                let th = tile_target(&mut g, sl(batch.true_heights, HEIGHTS_DIM), HEIGHTS_DIM);
                let hh = g.reshape(bv.heights, [m * b, 2 * HEIGHTS_DIM]);
                // eq. 1 on the height reconstruction
                h_terms.push(weighted_nll(&mut g, hh, HEIGHTS_DIM, th, whv, &range));
                let ts = tile_target(&mut g, sl(batch.privileged, PRIVILEGED_DIM), PRIVILEGED_DIM);
                let ps = bv.privileged.expect("privileged decoded");
                let ps = g.reshape(ps, [m * b, 2 * PRIVILEGED_DIM]);
                s_terms.push(weighted_nll(&mut g, ps, PRIVILEGED_DIM, ts, wsv, &range));
            }
            let sum = |g: &mut Graph, v: &[Var]| {
                let mut acc = v[0];
                for &x in &v[1..] {
                    acc = g.add(acc, x);
                }
                acc
            };
            let la = sum(&mut g, &act_terms);
            let la = g.mul_scalar(la, 1.0 / t_len as f32);
            let lh = sum(&mut g, &h_terms);
            let ls = sum(&mut g, &s_terms);
            let wlh = g.mul_scalar(lh, cfg.height_weight);
            let wls = g.mul_scalar(ls, cfg.privileged_weight);
            let tot = g.add(la, wlh);
            let tot = g.add(tot, wls);
            let losses = DistillLosses {
                action: g.scalar(la),
                heights_nll: g.scalar(lh),
                privileged_nll: g.scalar(ls),
                total: g.scalar(tot),
                grad_norm: 0.0,
            };
            if !losses.total.is_finite() {
                return Err(Error::NonFinite {
                    what: format!("distillation loss ({losses:?})"),
                    env: 0,
                });
            }
            g.backward(tot, &mut self.grads);
            (losses, g.value(h).to_vec())
        };
        self.grads.check_finite(student.params())?;
        let grad_norm = self.grads.clip_global_norm(cfg.max_grad_norm);
        self.optimizer.step(student.params_mut(), &self.grads);
        Ok((
            DistillLosses {
                grad_norm,
                ..losses
            },
            h_last,
        ))
    }

    /// The seeded stream of masks and column subsets (for checkpointing its position).
    pub fn rng(&self) -> &ChaCha8Rng {
        &self.rng
    }

    /// Replace the stream (e.g. restored from a checkpoint).
    pub fn set_rng(&mut self, rng: ChaCha8Rng) {
        self.rng = rng;
    }
}
