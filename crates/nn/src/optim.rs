//! Optimizers with PyTorch semantics: [`Adam`] (and AdamW) and [`Sgd`].

use serde::{Deserialize, Serialize};

use crate::checkpoint::Checkpoint;
use crate::params::{Grads, ParamId, ParamStore};
use crate::{Error, Result, Tensor};

/// Adam hyper-parameters (`torch.optim.Adam` / `AdamW`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AdamConfig {
    /// Learning rate.
    pub lr: f32,
    /// β₁.
    pub beta1: f32,
    /// β₂.
    pub beta2: f32,
    /// ε, added to `√v̂` (outside the square root, as PyTorch).
    pub eps: f32,
    /// Weight decay: L2 added to the gradient (Adam) or decoupled `p ← p(1 − lr·wd)` (AdamW).
    pub weight_decay: f32,
    /// Decoupled weight decay (AdamW).
    pub decoupled: bool,
}

impl Default for AdamConfig {
    fn default() -> Self {
        Self {
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 0.0,
            decoupled: false,
        }
    }
}

/// Adam with bias correction, as `torch.optim.Adam(foreach=False)` computes it: moments and
/// parameters in f32, the step's scalars (bias corrections `1 − βᵗ`, step size, `1 − β`) in f64 and
/// rounded to f32 where they meet the tensors ([`Adam::bias_correction`]).
#[derive(Clone, Debug)]
pub struct Adam {
    /// Hyper-parameters; `lr` may be changed between steps (schedules).
    pub cfg: AdamConfig,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    step: u64,
    frozen: Vec<bool>,
}

impl Adam {
    /// State for every parameter of `store`.
    pub fn new(cfg: AdamConfig, store: &ParamStore) -> Self {
        Self {
            cfg,
            m: store
                .iter()
                .map(|(_, _, t)| Tensor::zeros(t.shape()))
                .collect(),
            v: store
                .iter()
                .map(|(_, _, t)| Tensor::zeros(t.shape()))
                .collect(),
            step: 0,
            frozen: vec![false; store.len()],
        }
    }

    /// Exclude parameters from updates (they keep their values and their moments stay zero).
    pub fn freeze(&mut self, ids: &[ParamId]) {
        for id in ids {
            self.frozen[id.index()] = true;
        }
    }

    /// Number of steps taken.
    pub fn steps(&self) -> u64 {
        self.step
    }

    /// The current learning rate.
    pub fn lr(&self) -> f32 {
        self.cfg.lr
    }

    /// Set the learning rate (for schedules such as PPO's adaptive KL).
    pub fn set_lr(&mut self, lr: f32) {
        self.cfg.lr = lr;
    }

    /// One update of every (non-frozen) parameter from `grads`.
    ///
    /// # Panics
    /// If `store` or `grads` do not match the store the optimizer was made for.
    #[track_caller]
    pub fn step(&mut self, store: &mut ParamStore, grads: &Grads) {
        assert_eq!(
            store.len(),
            self.m.len(),
            "Adam::step: store has {} parameters, optimizer {}",
            store.len(),
            self.m.len()
        );
        assert_eq!(
            grads.len(),
            self.m.len(),
            "Adam::step: grads do not match the optimizer"
        );
        self.step += 1;
        let c = self.cfg;
        // PyTorch computes every scalar of the update from the Python floats of the hyper-parameters
        // (f64 of the decimal the user wrote) and rounds it to f32 only where it meets the tensors.
        let (lr, beta1, beta2) = (
            decimal_f64(c.lr),
            decimal_f64(c.beta1),
            decimal_f64(c.beta2),
        );
        let bc1 = Self::bias_correction(c.beta1, self.step);
        let bc2_sqrt = Self::bias_correction(c.beta2, self.step).sqrt() as f32;
        let step_size = (lr / bc1) as f32;
        let w1 = (1.0 - beta1) as f32;
        let w2 = (1.0 - beta2) as f32;
        let decay = (1.0 - lr * decimal_f64(c.weight_decay)) as f32;
        for id in store.ids() {
            let i = id.index();
            if self.frozen[i] {
                continue;
            }
            let p = store.get_mut(id).data_mut();
            let gr = grads.get(id).data();
            let (m, v) = (self.m[i].data_mut(), self.v[i].data_mut());
            for j in 0..p.len() {
                let mut gj = gr[j];
                if c.weight_decay != 0.0 {
                    if c.decoupled {
                        p[j] *= decay;
                    } else {
                        gj += c.weight_decay * p[j];
                    }
                }
                m[j] += (gj - m[j]) * w1;
                v[j] = v[j] * c.beta2 + w2 * gj * gj;
                let denom = v[j].sqrt() / bc2_sqrt + c.eps;
                p[j] -= step_size * m[j] / denom;
            }
        }
    }

    /// The bias correction `1 − βᵗ` of step `t`, in f64 as PyTorch computes it (from the Python float
    /// of β, i.e. the f64 of β's shortest decimal: `0.999_f32` counts as 0.999, not as
    /// 0.99900001287…). An f32 `powi` is off by up to 10⁻⁵ relative after a thousand steps.
    pub fn bias_correction(beta: f32, t: u64) -> f64 {
        let t = i32::try_from(t).unwrap_or(i32::MAX);
        1.0 - decimal_f64(beta).powi(t)
    }

    /// Store the moments under `{prefix}.exp_avg.{param}` / `{prefix}.exp_avg_sq.{param}` and the step
    /// count and learning rate as metadata `{prefix}.step` / `{prefix}.lr`.
    pub fn save_into(&self, ckpt: &mut Checkpoint, prefix: &str, store: &ParamStore) {
        for (id, name, _) in store.iter() {
            ckpt.insert(
                format!("{prefix}.exp_avg.{name}"),
                self.m[id.index()].clone(),
            );
            ckpt.insert(
                format!("{prefix}.exp_avg_sq.{name}"),
                self.v[id.index()].clone(),
            );
        }
        ckpt.set_meta(format!("{prefix}.step"), self.step.to_string());
        ckpt.set_meta(format!("{prefix}.lr"), format!("{:?}", self.cfg.lr));
    }

    /// Restore what [`Adam::save_into`] stored; errors name the missing or mismatched tensor.
    pub fn load_from(&mut self, ckpt: &Checkpoint, prefix: &str, store: &ParamStore) -> Result<()> {
        let mut m = Vec::with_capacity(store.len());
        let mut v = Vec::with_capacity(store.len());
        for (_, name, t) in store.iter() {
            m.push(
                ckpt.tensor_shaped(&format!("{prefix}.exp_avg.{name}"), t.dims())?
                    .clone(),
            );
            v.push(
                ckpt.tensor_shaped(&format!("{prefix}.exp_avg_sq.{name}"), t.dims())?
                    .clone(),
            );
        }
        let step = ckpt.meta_parse::<u64>(&format!("{prefix}.step"))?;
        let lr = ckpt.meta_parse::<f32>(&format!("{prefix}.lr"))?;
        if !lr.is_finite() || lr < 0.0 {
            return Err(Error::Metadata {
                path: ckpt.path().into(),
                key: format!("{prefix}.lr"),
                reason: format!("learning rate {lr} is not a finite non-negative number"),
            });
        }
        self.m = m;
        self.v = v;
        self.step = step;
        self.cfg.lr = lr;
        Ok(())
    }
}

/// The f64 of the shortest decimal that reads back as `x` (`0.9_f32` → `0.9_f64`): the Python float a
/// PyTorch user would have written for this hyper-parameter.
fn decimal_f64(x: f32) -> f64 {
    x.to_string().parse().unwrap_or(x as f64)
}

/// Stochastic gradient descent with optional momentum and L2 weight decay (`torch.optim.SGD`,
/// dampening 0, no Nesterov).
#[derive(Clone, Debug)]
pub struct Sgd {
    /// Learning rate.
    pub lr: f32,
    /// Momentum factor (0 = plain SGD).
    pub momentum: f32,
    /// L2 weight decay added to the gradient.
    pub weight_decay: f32,
    buf: Vec<Tensor>,
    started: bool,
}

impl Sgd {
    /// SGD for every parameter of `store`.
    pub fn new(lr: f32, momentum: f32, weight_decay: f32, store: &ParamStore) -> Self {
        Self {
            lr,
            momentum,
            weight_decay,
            buf: store
                .iter()
                .map(|(_, _, t)| Tensor::zeros(t.shape()))
                .collect(),
            started: false,
        }
    }

    /// One update.
    ///
    /// # Panics
    /// If `store` or `grads` do not match.
    #[track_caller]
    pub fn step(&mut self, store: &mut ParamStore, grads: &Grads) {
        assert_eq!(
            store.len(),
            self.buf.len(),
            "Sgd::step: store does not match the optimizer"
        );
        for id in store.ids() {
            let p = store.get_mut(id).data_mut();
            let g = grads.get(id).data();
            let b = self.buf[id.index()].data_mut();
            for j in 0..p.len() {
                let gj = g[j] + self.weight_decay * p[j];
                let d = if self.momentum != 0.0 {
                    b[j] = if self.started {
                        self.momentum * b[j] + gj
                    } else {
                        gj
                    };
                    b[j]
                } else {
                    gj
                };
                p[j] -= self.lr * d;
            }
        }
        self.started = true;
    }
}
