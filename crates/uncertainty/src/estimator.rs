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
//! `heteroscedastic = true` adds the variance head (aleatoric term) to any of them. Without it the
//! network is trained with the MSE, and `fit_noise = true` (the usual MC-dropout recipe,
//! [`EstimatorConfig::mc_dropout_mse`]) fits one noise variance per output after training, from the
//! residuals of the predictive mean on the training data; it becomes the aleatoric term.
//!
//! ## Units: standardisation
//!
//! [`Estimator`] works in the caller's units throughout, and by default (`standardize = true`) trains
//! the network on standardised data: [`Estimator::fit`] computes each input and target column's mean
//! and standard deviation ([`Standardization`]) on its first call, the network sees `(x − mean) / std`
//! and learns `(y − mean) / std`, and [`Estimator::predict`] maps the results back (means
//! `μ · std + mean`, every variance `· std²`). The statistics are stored with the model and in its
//! checkpoint ([`Estimator::save`]). This matters for raw-unit data: on the cubic toy problem
//! (`y` up to ±64) an unstandardised network needs large weights, Adam's step size is too small for
//! them, and the `log σ²` floor of [`LogVarRange`] (−10 by default) sits at σ ≥ 0.0067 in the units
//! of `y` instead of 0.0067 standard deviations. `standardize = false` trains on the data as given.

use rand::{Rng, RngExt, SeedableRng};
use serde::{Deserialize, Serialize};
use wary_nn::{
    Activation, Adam, AdamConfig, Checkpoint, EnsembleMlp, Grads, Graph, Init, ParamStore, Tape,
    Tensor, Var,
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
    /// Standardise inputs and targets per column with statistics of the first [`Estimator::fit`]
    /// data (see the module docs); predictions are in the original units either way.
    pub standardize: bool,
    /// Without a variance head: after [`Estimator::fit`], fit one noise variance per output, the mean
    /// squared residual of the predictive mean on the training data, and report it as the aleatoric
    /// variance (otherwise the aleatoric variance is zero). Needs `heteroscedastic = false`.
    pub fit_noise: bool,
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
            standardize: true,
            fit_noise: false,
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

    /// MC dropout on the common MSE head: `passes` passes of drop probability `p` give the epistemic
    /// variance, and a noise variance fitted after training (`fit_noise`) the aleatoric one.
    pub fn mc_dropout_mse(p: f32, passes: usize) -> Self {
        Self {
            heteroscedastic: false,
            fit_noise: true,
            ..Self::mc_dropout(p, passes)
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
        if self.fit_noise && self.heteroscedastic {
            return Err(config_err(
                "fit_noise",
                "a fitted noise variance replaces the variance head: needs heteroscedastic = false",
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

/// Per-column standardisation of inputs and targets, `z = (v − mean) / std` (see the module docs).
/// Standard deviations are the population (1/N) ones; a constant column gets std 1 (only centred).
#[derive(Clone, Debug, PartialEq)]
pub struct Standardization {
    /// Mean of each input column.
    pub x_mean: Vec<f32>,
    /// Standard deviation of each input column.
    pub x_std: Vec<f32>,
    /// Mean of each target column.
    pub y_mean: Vec<f32>,
    /// Standard deviation of each target column.
    pub y_std: Vec<f32>,
}

/// Column means and standard deviations of `t: [N, C]` in f64; a constant column gets std 1.
fn column_stats(t: &Tensor) -> (Vec<f32>, Vec<f32>) {
    let (n, c) = (t.rows(), t.cols());
    let mut mean = vec![0.0f64; c];
    for row in t.data().chunks_exact(c) {
        for (m, &v) in mean.iter_mut().zip(row) {
            *m += v as f64;
        }
    }
    mean.iter_mut().for_each(|m| *m /= n as f64);
    let mut var = vec![0.0f64; c];
    for row in t.data().chunks_exact(c) {
        for ((s, &v), m) in var.iter_mut().zip(row).zip(&mean) {
            *s += (v as f64 - m).powi(2);
        }
    }
    let std = var
        .iter()
        .zip(&mean)
        .map(|(&s, m)| {
            let sd = (s / n as f64).sqrt();
            // a column constant up to rounding is only centred
            if sd > 1e-6 * m.abs().max(1e-30) && sd > 0.0 {
                sd as f32
            } else {
                1.0
            }
        })
        .collect();
    (mean.iter().map(|&m| m as f32).collect(), std)
}

/// `(v − mean) / std` per column.
fn scale_columns(t: &Tensor, mean: &[f32], std: &[f32]) -> Tensor {
    let c = t.cols();
    let mut out = t.clone();
    for row in out.data_mut().chunks_exact_mut(c) {
        for ((v, m), s) in row.iter_mut().zip(mean).zip(std) {
            *v = (*v - m) / s;
        }
    }
    out
}

/// The first non-finite value of `t`, as an error naming `what`, its row and column.
fn check_finite(t: &Tensor, what: &str) -> Result<()> {
    let c = t.cols().max(1);
    match t.data().iter().position(|v| !v.is_finite()) {
        Some(i) => Err(Error::Data(format!(
            "{what}[{}, {}] is {}",
            i / c,
            i % c,
            t.data()[i]
        ))),
        None => Ok(()),
    }
}

impl Standardization {
    /// Column statistics of `x: [N, in]` and `y: [N, O]`.
    ///
    /// # Errors
    /// [`Error::Data`] for no rows or a non-finite value (naming where).
    pub fn fit(x: &Tensor, y: &Tensor) -> Result<Self> {
        if x.rows() == 0 || y.rows() == 0 {
            return Err(Error::Data("no training rows".into()));
        }
        check_finite(x, "x")?;
        check_finite(y, "y")?;
        let (x_mean, x_std) = column_stats(x);
        let (y_mean, y_std) = column_stats(y);
        Ok(Self {
            x_mean,
            x_std,
            y_mean,
            y_std,
        })
    }

    /// Standardised inputs.
    pub fn inputs(&self, x: &Tensor) -> Tensor {
        scale_columns(x, &self.x_mean, &self.x_std)
    }

    /// Standardised targets.
    pub fn targets(&self, y: &Tensor) -> Tensor {
        scale_columns(y, &self.y_mean, &self.y_std)
    }
}

/// A [`RegressionNet`] with its parameters, optimizer and tape: train with [`Estimator::fit`], predict
/// with [`Estimator::predict`], both in the caller's units (standardised inside by default; see the
/// module docs), save and load with [`Estimator::save`] / [`Estimator::load`].
pub struct Estimator {
    cfg: EstimatorConfig,
    /// The parameters (names `net.0.weight`, ...).
    pub store: ParamStore,
    /// The network (it sees standardised data when `standardize` is on).
    pub net: RegressionNet,
    scaling: Option<Standardization>,
    /// The fitted noise variance per output, in the network's (standardised) units.
    noise: Option<Vec<f32>>,
    adam: Option<Adam>,
    tape: Tape,
    grads: Grads,
}

/// Checkpoint names: parameters under `model.`, the statistics and the noise variance.
const CKPT_MODEL: &str = "model";
const CKPT_CONFIG: &str = "estimator.config";
const CKPT_ADAM: &str = "adam";
const CKPT_NOISE: &str = "noise_variance";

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
            scaling: None,
            noise: None,
            adam: None,
            tape: Tape::new(),
            grads,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &EstimatorConfig {
        &self.cfg
    }

    /// The standardisation statistics in use (`None` before the first fit or with `standardize`
    /// off).
    pub fn standardization(&self) -> Option<&Standardization> {
        self.scaling.as_ref()
    }

    /// Use these statistics from now on (e.g. ones computed on a larger data set before the first
    /// [`Estimator::fit`], which then keeps them); `None` trains and predicts on raw values.
    ///
    /// # Errors
    /// [`Error::Config`] if the widths do not match the configuration or a statistic is non-finite or
    /// a std is not positive.
    pub fn set_standardization(&mut self, s: Option<Standardization>) -> Result<()> {
        if let Some(s) = &s {
            validate_scaling(s, &self.cfg)?;
        }
        self.scaling = s;
        Ok(())
    }

    /// The fitted noise variance per output in the original units (`fit_noise`, or after
    /// [`Estimator::fit_noise_variance`]).
    pub fn noise_variance(&self) -> Option<Vec<f32>> {
        let n = self.noise.as_ref()?;
        Some(match &self.scaling {
            Some(s) => n.iter().zip(&s.y_std).map(|(v, sd)| v * sd * sd).collect(),
            None => n.clone(),
        })
    }

    /// Predict `x: [B, in]` with the configured `D` passes per member → `[B, O]` (see [`predict`]), in
    /// the original units.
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
        match &self.scaling {
            Some(s) => {
                let xs = s.inputs(x);
                self.predict_scaled(&xs, rng, out);
            }
            None => self.predict_scaled(x, rng, out),
        }
        self.unscale(out);
    }

    /// The network's prediction of already standardised `x`, with the noise variance added, in
    /// standardised units.
    fn predict_scaled(&mut self, x: &Tensor, rng: &mut dyn Rng, out: &mut Prediction) {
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

    /// Add the noise variance and map a standardised prediction back to the original units (eq. 3
    /// kept exactly: total = epistemic + aleatoric after scaling).
    fn unscale(&self, out: &mut Prediction) {
        let o = self.cfg.outputs;
        let (ym, ys): (Vec<f32>, Vec<f32>) = match &self.scaling {
            Some(s) => (s.y_mean.clone(), s.y_std.clone()),
            None => (vec![0.0; o], vec![1.0; o]),
        };
        let noise = self.noise.clone().unwrap_or_else(|| vec![0.0; o]);
        let Prediction {
            mean,
            epistemic,
            aleatoric,
            total,
        } = out;
        let rows = mean
            .data_mut()
            .chunks_exact_mut(o)
            .zip(epistemic.data_mut().chunks_exact_mut(o))
            .zip(aleatoric.data_mut().chunks_exact_mut(o))
            .zip(total.data_mut().chunks_exact_mut(o));
        for (((m, e), a), t) in rows {
            for j in 0..o {
                let v = ys[j] * ys[j];
                m[j] = m[j] * ys[j] + ym[j];
                e[j] *= v;
                a[j] = (a[j] + noise[j]) * v;
                t[j] = e[j] + a[j];
            }
        }
    }

    /// One optimizer step on all members at once: member `k` trains on rows `rows[k]` of
    /// `x: [N, in]`, `y: [N, O]` in the original units (with fresh dropout masks when `dropout > 0`).
    /// With `standardize` on and no statistics yet, they are computed from this `x` and `y` first
    /// (standardising the whole data set once, as [`Estimator::fit`] does, is cheaper than per step).
    /// Returns the loss (the sum of the members' mean losses, in standardised units).
    ///
    /// # Errors
    /// [`Error::NonFinite`] if the loss or a gradient is NaN or infinite (the step is not applied),
    /// [`Error::Data`] for non-finite statistics' input.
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
        self.check_shapes(x, y, "train_step");
        self.ensure_scaling(x, y)?;
        match self.scaling.clone() {
            Some(s) => self.step_scaled(&s.inputs(x), &s.targets(y), rows, train, rng),
            None => self.step_scaled(x, y, rows, train, rng),
        }
    }

    #[track_caller]
    fn check_shapes(&self, x: &Tensor, y: &Tensor, what: &str) {
        assert!(
            x.cols() == self.cfg.inputs && y.cols() == self.cfg.outputs && x.rows() == y.rows(),
            "{what}: x {:?} and y {:?} are not [N, {}] and [N, {}]",
            x.dims(),
            y.dims(),
            self.cfg.inputs,
            self.cfg.outputs
        );
    }

    /// With `standardize` on and no statistics yet: compute them from `x`, `y`.
    fn ensure_scaling(&mut self, x: &Tensor, y: &Tensor) -> Result<()> {
        if self.cfg.standardize && self.scaling.is_none() {
            self.scaling = Some(Standardization::fit(x, y)?);
        }
        Ok(())
    }

    /// [`Estimator::train_step`] on data already in the network's units.
    #[track_caller]
    fn step_scaled(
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
        let adam_cfg = AdamConfig {
            lr: train.lr,
            weight_decay: train.weight_decay,
            ..AdamConfig::default()
        };
        let adam = self
            .adam
            .get_or_insert_with(|| Adam::new(adam_cfg, &self.store));
        adam.set_lr(train.lr);
        adam.cfg.weight_decay = train.weight_decay;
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

    /// Train on `x: [N, in]`, `y: [N, O]` (original units) for `train.steps` steps. With `standardize`
    /// on, the first call computes the [`Standardization`] from this data and later calls keep it.
    /// Each member draws its own data order (and, with `bootstrap`, its own bootstrap resample, fixed
    /// for the run) from `rng`; with `batch_size = 0` every step uses the member's whole data set.
    /// With `fit_noise`, the noise variance is then fitted on this data
    /// ([`Estimator::fit_noise_variance`]). Returns the loss of every step (standardised units).
    ///
    /// # Errors
    /// [`Error::Config`] from [`TrainConfig::validate`], [`Error::Data`] for no rows or a non-finite
    /// value in `x` or `y`, [`Error::NonFinite`] from a step.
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
        self.check_shapes(x, y, "fit");
        if x.rows() == 0 {
            return Err(Error::Data("no training rows".into()));
        }
        check_finite(x, "x")?;
        check_finite(y, "y")?;
        self.ensure_scaling(x, y)?;
        let scaled = self.scaling.as_ref().map(|s| (s.inputs(x), s.targets(y)));
        let (x, y) = match &scaled {
            Some((xs, ys)) => (xs, ys),
            None => (x, y),
        };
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
            losses.push(self.step_scaled(x, y, &rows, train, &mut step_rng)?);
        }
        if self.cfg.fit_noise {
            self.noise = Some(self.residual_variance(x, y, &mut step_rng));
        }
        Ok(losses)
    }

    /// Fit the noise variance of a model without a variance head on `x: [N, in]`, `y: [N, O]`
    /// (original units): per output, the mean squared residual of the predictive mean (the configured
    /// passes). From then on predictions add it as the aleatoric variance. `fit` does this on the
    /// training data when `fit_noise` is set; held-out data avoids the training residuals' optimism.
    /// Returns the variance per output in the original units.
    ///
    /// # Errors
    /// [`Error::Config`] for a heteroscedastic model, [`Error::Data`] for no rows or non-finite values.
    ///
    /// # Panics
    /// If the shapes do not fit.
    #[track_caller]
    pub fn fit_noise_variance(
        &mut self,
        x: &Tensor,
        y: &Tensor,
        rng: &mut dyn Rng,
    ) -> Result<Vec<f32>> {
        if self.cfg.heteroscedastic {
            return Err(config_err(
                "heteroscedastic",
                "a heteroscedastic model predicts its own noise variance",
            ));
        }
        self.check_shapes(x, y, "fit_noise_variance");
        if x.rows() == 0 {
            return Err(Error::Data("no rows to fit the noise variance on".into()));
        }
        check_finite(x, "x")?;
        check_finite(y, "y")?;
        let noise = match self.scaling.clone() {
            Some(s) => self.residual_variance(&s.inputs(x), &s.targets(y), rng),
            None => self.residual_variance(x, y, rng),
        };
        self.noise = Some(noise);
        Ok(self.noise_variance().unwrap_or_default())
    }

    /// Per output, the mean squared residual of the predictive mean on network-unit data.
    fn residual_variance(&mut self, x: &Tensor, y: &Tensor, rng: &mut dyn Rng) -> Vec<f32> {
        let o = self.cfg.outputs;
        let mut pred = Prediction::zeros(x.rows(), o);
        self.predict_scaled(x, rng, &mut pred);
        let mut acc = vec![0.0f64; o];
        for (m, t) in pred
            .mean
            .data()
            .chunks_exact(o)
            .zip(y.data().chunks_exact(o))
        {
            for j in 0..o {
                acc[j] += ((t[j] - m[j]) as f64).powi(2);
            }
        }
        acc.iter().map(|s| (s / x.rows() as f64) as f32).collect()
    }

    /// Everything needed to predict (and to continue training): the parameters under `model.`, the
    /// configuration (TOML metadata `estimator.config`), the [`Standardization`] under
    /// `standardization.{x_mean, x_std, y_mean, y_std}`, the noise variance `noise_variance`
    /// (network units) and Adam's state under `adam.`.
    pub fn to_checkpoint(&self) -> Result<Checkpoint> {
        let mut ck = Checkpoint::new();
        ck.insert_params(CKPT_MODEL, &self.store);
        let toml = toml::to_string(&self.cfg).map_err(|e| Error::Parse(e.to_string()))?;
        ck.set_meta(CKPT_CONFIG, toml);
        if let Some(s) = &self.scaling {
            for (name, v) in [
                ("x_mean", &s.x_mean),
                ("x_std", &s.x_std),
                ("y_mean", &s.y_mean),
                ("y_std", &s.y_std),
            ] {
                ck.insert(
                    format!("standardization.{name}"),
                    Tensor::from_slice(v, [v.len()]),
                );
            }
        }
        if let Some(n) = &self.noise {
            ck.insert(CKPT_NOISE, Tensor::from_slice(n, [n.len()]));
        }
        if let Some(a) = &self.adam {
            a.save_into(&mut ck, CKPT_ADAM, &self.store);
        }
        Ok(ck)
    }

    /// Rebuild an estimator from [`Estimator::to_checkpoint`]'s contents.
    ///
    /// # Errors
    /// [`Error::Checkpoint`] for a missing or mis-shaped tensor or metadata entry (named),
    /// [`Error::Parse`] / [`Error::Config`] for a bad stored configuration, [`Error::Config`] for bad
    /// statistics.
    pub fn from_checkpoint(ck: &Checkpoint) -> Result<Self> {
        let text = ck.meta(CKPT_CONFIG).ok_or_else(|| {
            Error::Checkpoint(wary_nn::Error::Metadata {
                path: ck.path().into(),
                key: CKPT_CONFIG.into(),
                reason: "missing".into(),
            })
        })?;
        let cfg = EstimatorConfig::from_toml_str(text)?;
        // the initialisation is overwritten by the stored parameters
        let mut est = Self::new(cfg, &mut rand_chacha::ChaCha8Rng::seed_from_u64(0))?;
        ck.load_params(CKPT_MODEL, &mut est.store)?;
        let (i, o) = (est.cfg.inputs, est.cfg.outputs);
        if ck.get("standardization.x_mean").is_some() {
            let get = |name: &str, len: usize| -> Result<Vec<f32>> {
                Ok(ck
                    .tensor_shaped(&format!("standardization.{name}"), &[len])?
                    .data()
                    .to_vec())
            };
            let s = Standardization {
                x_mean: get("x_mean", i)?,
                x_std: get("x_std", i)?,
                y_mean: get("y_mean", o)?,
                y_std: get("y_std", o)?,
            };
            est.set_standardization(Some(s))?;
        }
        if ck.get(CKPT_NOISE).is_some() {
            let n = ck.tensor_shaped(CKPT_NOISE, &[o])?.data().to_vec();
            if n.iter().any(|v| !(v.is_finite() && *v >= 0.0)) {
                return Err(config_err(
                    CKPT_NOISE,
                    format!("{n:?} is not a finite non-negative variance"),
                ));
            }
            est.noise = Some(n);
        }
        if ck.meta(&format!("{CKPT_ADAM}.step")).is_some() {
            let mut adam = Adam::new(AdamConfig::default(), &est.store);
            adam.load_from(ck, CKPT_ADAM, &est.store)?;
            est.adam = Some(adam);
        }
        Ok(est)
    }

    /// Write [`Estimator::to_checkpoint`] to `path` (safetensors, atomically).
    ///
    /// # Errors
    /// [`Error::Checkpoint`] on a write failure (naming the file).
    pub fn save(&self, path: impl AsRef<std::path::Path>) -> Result<()> {
        self.to_checkpoint()?.save(path)?;
        Ok(())
    }

    /// Read an estimator written by [`Estimator::save`].
    ///
    /// # Errors
    /// As [`Checkpoint::load`] and [`Estimator::from_checkpoint`].
    pub fn load(path: impl AsRef<std::path::Path>) -> Result<Self> {
        Self::from_checkpoint(&Checkpoint::load(path)?)
    }
}

/// Widths fit the configuration, statistics finite, stds positive.
fn validate_scaling(s: &Standardization, cfg: &EstimatorConfig) -> Result<()> {
    for (name, v, len) in [
        ("x_mean", &s.x_mean, cfg.inputs),
        ("x_std", &s.x_std, cfg.inputs),
        ("y_mean", &s.y_mean, cfg.outputs),
        ("y_std", &s.y_std, cfg.outputs),
    ] {
        let field = format!("standardization.{name}");
        if v.len() != len {
            return Err(config_err(
                &field,
                format!("has {} values, the model {len}", v.len()),
            ));
        }
        let std = name.ends_with("std");
        if let Some(bad) = v.iter().find(|x| !x.is_finite() || (std && **x <= 0.0)) {
            return Err(config_err(
                &field,
                format!(
                    "{bad} is not {}",
                    if std {
                        "a finite positive std"
                    } else {
                        "finite"
                    }
                ),
            ));
        }
    }
    Ok(())
}

fn shuffle(v: &mut [usize], rng: &mut (impl Rng + ?Sized)) {
    for i in (1..v.len()).rev() {
        let j = rng.random_range(0..=i);
        v.swap(i, j);
    }
}
