//! One estimator API over the three methods and their combination.
//!
//! A model that can run its `M = K·D` passes as one batched forward implements [`PassModel`];
//! [`predict`] tiles the input batch for the `D` dropout passes, runs the model once (no-grad) and
//! combines the `[K, D·B, W]` output into a [`Prediction`] (eq. 2–3). [`RegressionNet`] is such a model
//! (an ensemble of MLPs with optional heteroscedastic heads and dropout), and [`Estimator`] bundles it
//! with its parameters, optimizer and training loop, configured by one [`EstimatorConfig`]:
//!
//! | method | `members` K | `passes` D | `dropout` p |
//! |---|---|---|---|
//! | heteroscedastic only ([`Method::Single`]) | 1 | 1 | 0 |
//! | MC dropout ([`Method::McDropout`]) | 1 | > 1 | > 0 |
//! | deep ensemble ([`Method::Ensemble`]) | > 1 | 1 | any (dropout only in training) |
//! | ensemble × MC dropout ([`Method::EnsembleMcDropout`]) | > 1 | > 1 | > 0 |
//!
//! `heteroscedastic = true` adds the variance head (aleatoric term) to any of them.

use rand::{Rng, RngExt, SeedableRng};
use serde::{Deserialize, Serialize};
use wary_nn::{
    Activation, Adam, AdamConfig, EnsembleMlp, Grads, Graph, Init, ParamStore, Tape, Tensor, Var,
};

use crate::ensemble::{bootstrap_indices, member_loss_scale, member_rows};
use crate::error::{Error, Result, config_err};
use crate::mc_dropout::{MaskSharing, McDropout, PassDropout, tile_passes};
use crate::moments::{PassLayout, Prediction, combine_into};
use crate::nll::{LogVarRange, gaussian_nll, split_head};

/// Which uncertainty method a configuration amounts to (derived from K, D and the head).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// One network, one pass: only the heteroscedastic (aleatoric) variance, if any.
    Single,
    /// One network, D > 1 dropout passes.
    McDropout,
    /// K > 1 members, one pass each.
    Ensemble,
    /// K > 1 members × D > 1 dropout passes.
    EnsembleMcDropout,
}

/// Configuration of an [`Estimator`]. `Default` is the paper's setting for the student's decoder
/// (K = 5 members × D = 8 dropout passes with p = 0.1, heteroscedastic heads), on a 1 → 100 → 100 → 1
/// ReLU MLP.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EstimatorConfig {
    /// Input features.
    pub inputs: usize,
    /// Outputs O (the head has 2·O units when heteroscedastic).
    pub outputs: usize,
    /// Hidden layer widths.
    pub hidden: Vec<usize>,
    /// Activation after each hidden layer.
    pub activation: Activation,
    /// Ensemble members K.
    pub members: usize,
    /// MC-dropout passes D per member at prediction time.
    pub passes: usize,
    /// Dropout probability after each hidden activation, in training and in the D passes.
    pub dropout: f32,
    /// Predict `s = log σ²` per output and train with the Gaussian NLL (eq. 1); otherwise MSE.
    pub heteroscedastic: bool,
    /// Train each member on its own bootstrap resample of the data.
    pub bootstrap: bool,
    /// Range and clamp of `s`.
    pub log_var: LogVarRange,
    /// Whether the D prediction passes draw a mask per sample or one per pass.
    pub mask_sharing: MaskSharing,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        Self {
            inputs: 1,
            outputs: 1,
            hidden: vec![100, 100],
            activation: Activation::Relu,
            members: 5,
            passes: 8,
            dropout: 0.1,
            heteroscedastic: true,
            bootstrap: false,
            log_var: LogVarRange::default(),
            mask_sharing: MaskSharing::PerSample,
        }
    }
}

impl EstimatorConfig {
    /// Heteroscedastic head only (K = 1, D = 1, no dropout).
    pub fn heteroscedastic() -> Self {
        Self {
            members: 1,
            passes: 1,
            dropout: 0.0,
            ..Self::default()
        }
    }

    /// MC dropout with `passes` passes of drop probability `p`, heteroscedastic head.
    pub fn mc_dropout(p: f32, passes: usize) -> Self {
        Self {
            members: 1,
            passes,
            dropout: p,
            ..Self::default()
        }
    }

    /// A deep ensemble of `members` heteroscedastic members, no dropout.
    pub fn ensemble(members: usize) -> Self {
        Self {
            members,
            passes: 1,
            dropout: 0.0,
            ..Self::default()
        }
    }

    /// `members` members × `passes` dropout passes of probability `p`, heteroscedastic heads.
    pub fn ensemble_mc_dropout(members: usize, passes: usize, p: f32) -> Self {
        Self {
            members,
            passes,
            dropout: p,
            ..Self::default()
        }
    }

    /// The method this configuration amounts to.
    pub fn method(&self) -> Method {
        match (self.members > 1, self.passes > 1) {
            (false, false) => Method::Single,
            (false, true) => Method::McDropout,
            (true, false) => Method::Ensemble,
            (true, true) => Method::EnsembleMcDropout,
        }
    }

    /// The MC-dropout setting of a prediction.
    pub fn mc(&self) -> McDropout {
        McDropout {
            passes: self.passes,
            p: self.dropout,
            sharing: self.mask_sharing,
        }
    }

    /// Passes M = K·D combined per prediction.
    pub fn total_passes(&self) -> usize {
        self.members * self.passes
    }

    /// Parse a TOML table (unknown fields are errors) and validate it.
    ///
    /// # Errors
    /// [`Error::Parse`] for malformed TOML or unknown fields, [`Error::Config`] from
    /// [`EstimatorConfig::validate`].
    pub fn from_toml_str(text: &str) -> Result<Self> {
        let cfg: Self = toml::from_str(text).map_err(|e| Error::Parse(e.to_string()))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Check every field's range.
    ///
    /// # Errors
    /// [`Error::Config`] naming the first bad field.
    pub fn validate(&self) -> Result<()> {
        if self.inputs == 0 {
            return Err(config_err("inputs", "must be ≥ 1"));
        }
        if self.outputs == 0 {
            return Err(config_err("outputs", "must be ≥ 1"));
        }
        if let Some(i) = self.hidden.iter().position(|&h| h == 0) {
            return Err(config_err(&format!("hidden[{i}]"), "width must be ≥ 1"));
        }
        if self.members == 0 {
            return Err(config_err("members", "must be ≥ 1"));
        }
        if self.passes == 0 {
            return Err(config_err("passes", "must be ≥ 1"));
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return Err(config_err(
                "dropout",
                format!("{} not in [0, 1)", self.dropout),
            ));
        }
        if self.passes > 1 && self.hidden.is_empty() {
            return Err(config_err(
                "passes",
                "MC dropout needs at least one hidden layer to drop",
            ));
        }
        if self.bootstrap && self.members == 1 {
            return Err(config_err(
                "bootstrap",
                "bootstrap resampling needs an ensemble (members ≥ 2)",
            ));
        }
        self.log_var.validate()
    }
}

/// Training schedule of [`Estimator::fit`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// Optimizer steps.
    pub steps: usize,
    /// Rows per member per step; 0 = the whole (bootstrap) data set every step.
    pub batch_size: usize,
    /// Adam learning rate.
    pub lr: f32,
    /// Adam L2 weight decay.
    pub weight_decay: f32,
    /// Global gradient-norm clip; 0 = off.
    pub max_grad_norm: f32,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            steps: 2000,
            batch_size: 0,
            lr: 1e-3,
            weight_decay: 0.0,
            max_grad_norm: 0.0,
        }
    }
}

impl TrainConfig {
    /// Check every field's range.
    ///
    /// # Errors
    /// [`Error::Config`] naming the first bad field.
    pub fn validate(&self) -> Result<()> {
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return Err(config_err(
                "lr",
                format!("{} must be finite and > 0", self.lr),
            ));
        }
        if !(self.weight_decay.is_finite() && self.weight_decay >= 0.0) {
            return Err(config_err(
                "weight_decay",
                format!("{} must be finite and ≥ 0", self.weight_decay),
            ));
        }
        if !(self.max_grad_norm.is_finite() && self.max_grad_norm >= 0.0) {
            return Err(config_err(
                "max_grad_norm",
                format!("{} must be finite and ≥ 0", self.max_grad_norm),
            ));
        }
        Ok(())
    }
}

/// A model whose `M = K·D` stochastic passes run as one batched forward.
pub trait PassModel {
    /// Ensemble members K (1 for a single network).
    fn members(&self) -> usize;
    /// Outputs O.
    fn outputs(&self) -> usize;
    /// The clamp of the `s = log σ²` columns when the model has a heteroscedastic head (output width
    /// `2·O`, means first), `None` otherwise (width `O`).
    fn log_var(&self) -> Option<LogVarRange>;
    /// `x: [R, in]` (shared by all members) → `[K, R, W]`, applying `dropout` after every hidden
    /// activation (hooked layers numbered from 0).
    fn forward(&self, g: &mut Graph, x: Var, dropout: &mut PassDropout<'_>) -> Var;
}

/// Run `model`'s `M = K·D` passes over `x: [B, in]` as one batched no-grad forward over `[D·B, in]`
/// (fresh dropout masks of probability `mc.p`, per row or per pass as `mc.sharing` says, when
/// `mc.passes > 1`; the deterministic pass otherwise), and combine them (eq. 2–3) into `out: [B, O]`.
///
/// # Panics
/// If the model's output is not `[K, D·B, W]`, or `out` is not `[B, O]`.
#[track_caller]
pub fn predict_into<M: PassModel + ?Sized>(
    model: &M,
    store: &ParamStore,
    tape: &mut Tape,
    x: &Tensor,
    mc: McDropout,
    rng: &mut dyn Rng,
    out: &mut Prediction,
) {
    let b = x.rows();
    let passes = mc.passes;
    let mut g = tape.no_grad(store);
    let xv = g.input(x);
    let xt = tile_passes(&mut g, xv, passes);
    let mut drop = match (passes > 1, mc.sharing) {
        (false, _) => PassDropout::off(),
        (true, MaskSharing::PerSample) => PassDropout::sample(mc.p, rng),
        (true, MaskSharing::PerPass) => PassDropout::per_pass(mc.p, b, rng),
    };
    let y = model.forward(&mut g, xt, &mut drop);
    let layout = PassLayout {
        passes: model.members() * passes,
        batch: b,
        outputs: model.outputs(),
        log_var: model.log_var(),
    };
    let sy = g.shape(y);
    assert!(
        sy.numel() == layout.len() && sy.cols() == layout.width(),
        "predict: model output {sy:?} is not [K={}, D·B={}, W={}]",
        model.members(),
        passes * b,
        layout.width()
    );
    combine_into(g.value(y), layout, out);
}

/// [`predict_into`] into a new [`Prediction`].
///
/// # Panics
/// As [`predict_into`].
#[track_caller]
pub fn predict<M: PassModel + ?Sized>(
    model: &M,
    store: &ParamStore,
    tape: &mut Tape,
    x: &Tensor,
    mc: McDropout,
    rng: &mut dyn Rng,
) -> Prediction {
    let mut out = Prediction::zeros(x.rows(), model.outputs());
    predict_into(model, store, tape, x, mc, rng, &mut out);
    out
}

/// An ensemble of K MLPs (K = 1 for a single network) with stacked weights, dropout after every
/// hidden activation and an optional heteroscedastic head (`2·O` outputs: means, then `s = log σ²`).
#[derive(Clone, Debug)]
pub struct RegressionNet {
    /// The stacked member MLPs, parameters `{name}.0.weight [K, h1, in]`, ...
    pub mlp: EnsembleMlp,
    /// Outputs O.
    pub outputs: usize,
    /// The clamp of `s`, when heteroscedastic.
    pub log_var: Option<LogVarRange>,
}

impl RegressionNet {
    /// A network for `cfg` with parameters under `name` in `store`, each member initialised
    /// independently (PyTorch's default `nn.Linear` init) from `rng`.
    pub fn new(
        store: &mut ParamStore,
        name: &str,
        cfg: &EstimatorConfig,
        rng: &mut (impl Rng + ?Sized),
    ) -> Self {
        let width = if cfg.heteroscedastic {
            2 * cfg.outputs
        } else {
            cfg.outputs
        };
        let mut dims = vec![cfg.inputs];
        dims.extend_from_slice(&cfg.hidden);
        dims.push(width);
        let mlp = EnsembleMlp::new(
            store,
            name,
            cfg.members,
            &dims,
            cfg.activation,
            Init::TorchDefault,
            rng,
        );
        Self {
            mlp,
            outputs: cfg.outputs,
            log_var: cfg.heteroscedastic.then_some(cfg.log_var),
        }
    }

    /// The training loss for member batches `x: [K, N, in]`, `y: [K, N, O]`: the sum over members of
    /// each member's mean Gaussian NLL (eq. 1), or of its MSE without a variance head.
    ///
    /// # Panics
    /// If the shapes do not fit.
    #[track_caller]
    pub fn loss(&self, g: &mut Graph, x: Var, y: Var, dropout: &mut PassDropout<'_>) -> Var {
        let out = self
            .mlp
            .forward_with(g, x, |g, i, h| dropout.apply(g, i, h));
        let k = self.mlp.members();
        let l = match self.log_var {
            Some(range) => {
                let (mu, s) = split_head(g, out, self.outputs);
                gaussian_nll(g, mu, s, y, &range)
            }
            None => wary_nn::mse(g, out, y),
        };
        g.mul_scalar(l, member_loss_scale(k))
    }
}

impl PassModel for RegressionNet {
    fn members(&self) -> usize {
        self.mlp.members()
    }

    fn outputs(&self) -> usize {
        self.outputs
    }

    fn log_var(&self) -> Option<LogVarRange> {
        self.log_var
    }

    fn forward(&self, g: &mut Graph, x: Var, dropout: &mut PassDropout<'_>) -> Var {
        self.mlp
            .forward_with(g, x, |g, i, h| dropout.apply(g, i, h))
    }
}

/// A [`RegressionNet`] with its parameters, optimizer and tape: train with [`Estimator::fit`], predict
/// with [`Estimator::predict`].
pub struct Estimator {
    cfg: EstimatorConfig,
    /// The parameters (names `net.0.weight`, ...).
    pub store: ParamStore,
    /// The network.
    pub net: RegressionNet,
    adam: Option<Adam>,
    tape: Tape,
    grads: Grads,
}

impl Estimator {
    /// Validate `cfg` and build the network, initialised from `rng`.
    ///
    /// # Errors
    /// [`Error::Config`] from [`EstimatorConfig::validate`].
    pub fn new(cfg: EstimatorConfig, rng: &mut (impl Rng + ?Sized)) -> Result<Self> {
        cfg.validate()?;
        let mut store = ParamStore::new();
        let net = RegressionNet::new(&mut store, "net", &cfg, rng);
        let grads = Grads::zeros_like(&store);
        Ok(Self {
            cfg,
            store,
            net,
            adam: None,
            tape: Tape::new(),
            grads,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &EstimatorConfig {
        &self.cfg
    }

    /// Predict `x: [B, in]` with the configured `D` passes per member → `[B, O]` (see [`predict`]).
    ///
    /// # Panics
    /// If `x` is not `[B, inputs]`.
    #[track_caller]
    pub fn predict(&mut self, x: &Tensor, rng: &mut dyn Rng) -> Prediction {
        let mut out = Prediction::zeros(x.rows(), self.cfg.outputs);
        self.predict_into(x, rng, &mut out);
        out
    }

    /// As [`Estimator::predict`], into a reused prediction `[B, O]`.
    ///
    /// # Panics
    /// If `x` is not `[B, inputs]` or `out` is not `[B, O]`.
    #[track_caller]
    pub fn predict_into(&mut self, x: &Tensor, rng: &mut dyn Rng, out: &mut Prediction) {
        assert_eq!(
            x.cols(),
            self.cfg.inputs,
            "Estimator::predict: input {:?} is not [B, {}]",
            x.dims(),
            self.cfg.inputs
        );
        predict_into(
            &self.net,
            &self.store,
            &mut self.tape,
            x,
            self.cfg.mc(),
            rng,
            out,
        );
    }

    /// One optimizer step on all members at once: member `k` trains on rows `rows[k]` of
    /// `x: [N, in]`, `y: [N, O]` (with fresh dropout masks when `dropout > 0`). Returns the loss
    /// (the sum of the members' mean losses).
    ///
    /// # Errors
    /// [`Error::NonFinite`] if the loss or a gradient is NaN or infinite (the step is not applied).
    ///
    /// # Panics
    /// If the shapes do not fit or `rows.len() ≠ K`.
    #[track_caller]
    pub fn train_step(
        &mut self,
        x: &Tensor,
        y: &Tensor,
        rows: &[Vec<usize>],
        train: &TrainConfig,
        rng: &mut dyn Rng,
    ) -> Result<f32> {
        assert_eq!(
            rows.len(),
            self.cfg.members,
            "train_step: {} row lists for K = {} members",
            rows.len(),
            self.cfg.members
        );
        assert!(
            x.cols() == self.cfg.inputs && y.cols() == self.cfg.outputs && x.rows() == y.rows(),
            "train_step: x {:?} and y {:?} are not [N, {}] and [N, {}]",
            x.dims(),
            y.dims(),
            self.cfg.inputs,
            self.cfg.outputs
        );
        let adam_cfg = AdamConfig {
            lr: train.lr,
            weight_decay: train.weight_decay,
            ..AdamConfig::default()
        };
        let adam = self
            .adam
            .get_or_insert_with(|| Adam::new(adam_cfg, &self.store));
        adam.set_lr(train.lr);
        self.grads.zero();
        let mut g = self.tape.graph(&self.store);
        let (xv, yv) = (g.input(x), g.input(y));
        let xk = member_rows(&mut g, xv, rows);
        let yk = member_rows(&mut g, yv, rows);
        let mut drop = PassDropout::sample(self.cfg.dropout, rng);
        let loss = self.net.loss(&mut g, xk, yk, &mut drop);
        let l = g.scalar(loss);
        if !l.is_finite() {
            return Err(Error::NonFinite(format!("training loss is {l}")));
        }
        g.backward(loss, &mut self.grads);
        self.grads
            .check_finite(&self.store)
            .map_err(|e| Error::NonFinite(e.to_string()))?;
        if train.max_grad_norm > 0.0 {
            self.grads.clip_global_norm(train.max_grad_norm);
        }
        adam.step(&mut self.store, &self.grads);
        Ok(l)
    }

    /// Train on `x: [N, in]`, `y: [N, O]` for `train.steps` steps. Each member draws its own data
    /// order (and, with `bootstrap`, its own bootstrap resample, fixed for the run) from `rng`; with
    /// `batch_size = 0` every step uses the member's whole data set. Returns the loss of every step.
    ///
    /// # Errors
    /// [`Error::Config`] from [`TrainConfig::validate`], [`Error::NonFinite`] from a step.
    ///
    /// # Panics
    /// If the shapes do not fit.
    #[track_caller]
    pub fn fit(
        &mut self,
        x: &Tensor,
        y: &Tensor,
        train: &TrainConfig,
        rng: &mut (impl Rng + ?Sized),
    ) -> Result<Vec<f32>> {
        train.validate()?;
        let n = x.rows();
        let k = self.cfg.members;
        let data: Vec<Vec<usize>> = if self.cfg.bootstrap {
            bootstrap_indices(n, k, rng)
        } else {
            vec![(0..n).collect(); k]
        };
        let bs = if train.batch_size == 0 || train.batch_size >= n {
            n
        } else {
            train.batch_size
        };
        let mut orders = data.clone();
        let mut cursor = n; // forces a shuffle before the first minibatch
        let mut rows = vec![Vec::with_capacity(bs); k];
        let mut losses = Vec::with_capacity(train.steps);
        let mut step_rng = rand_chacha::ChaCha8Rng::from_rng(rng);
        for _ in 0..train.steps {
            if bs == n {
                for (r, d) in rows.iter_mut().zip(&data) {
                    r.clone_from(d);
                }
            } else {
                if cursor + bs > n {
                    for o in orders.iter_mut() {
                        shuffle(o, &mut step_rng);
                    }
                    cursor = 0;
                }
                for (r, o) in rows.iter_mut().zip(&orders) {
                    r.clear();
                    r.extend_from_slice(&o[cursor..cursor + bs]);
                }
                cursor += bs;
            }
            losses.push(self.train_step(x, y, &rows, train, &mut step_rng)?);
        }
        Ok(losses)
    }
}

fn shuffle(v: &mut [usize], rng: &mut (impl Rng + ?Sized)) {
    for i in (1..v.len()).rev() {
        let j = rng.random_range(0..=i);
        v.swap(i, j);
    }
}
