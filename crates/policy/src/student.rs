//! The student network (paper §2.2, Fig. 1 and Fig. 6; ARCHITECTURE.md §3): a per-foot exteroceptive
//! encoder on the noisy heights, an ensemble of `K` GRU belief encoders with gated belief heads, MC
//! dropout height and privileged-state decoders, and the action network on the mean belief and the
//! per-point total variance of the height reconstruction (eq. 4).
//!
//! ```text
//! o_p [B,133]   h~ [B, 4 × 52]
//!    │            │ per foot (shared) extero 52→80→60
//!    │            ▼
//!    │        l_e [B,240] ─────────────────────────────────────────┐
//!    └──────┬─────┘                                                 │
//!           ▼ x = [o_p | l_e] [B,373]                               │
//!   K members (stacked weights, one product per layer):             │
//!     h'_k = GRU_k(x, h_k)                        [K,B,256]         │
//!     gate_k = σ(W_k h'_k)                        [K,B,240]         │
//!     u_k = elu(B1_k h'_k), t_k = elu(H1_k h'_k)  [K,B,256]  (once per member)
//!     D dropout masks per member ⊙ t_k            [K,D·B,256]  (tile and mask in one sweep)
//!     b̄_k = B2_k(u_k ⊙ mean_d mask_kd) + gate_k ⊙ l_e  [K,B,240] ◄──┘  (= mean_d b_kd, exact)
//!     (ĥ_m, s_m) = H2_k(t_k ⊙ mask'_m)            [K,D·B,208+208]  eq. 2
//!     (ŝ_m, s'_m) = P2_k(elu(P1_k h'_k) ⊙ mask'') [K,D·B,50+50]    (training only)
//!   moments over M = K·D passes (wary-uncertainty, eq. 3):
//!     b̄ = mean_m b_m, Var(ĥ) = Var_m(ĥ_m) + mean_m e^{s_m}
//!   action net [o_p | b̄ | ln(Var(ĥ)/σ_ref²)] 581→256→160→128→16       eq. 4 (VarianceEncoding)
//!   (baseline: [o_p | b̄] 373→256→160→128→16: the variance input is removed, not zeroed)
//! ```
//!
//! Pass `m = k·D + d` (member-major); dropout masks are laid out `[K, D, B, width]` (the layout of the
//! PyTorch anchor's `make_masks`). The GRU and the first layer of each head run once per member: dropout
//! comes after the first layer's activation, so this is exact. Only the mean of the belief over the
//! passes is used (the action net reads `b̄`), and the belief head's second layer is affine, so
//! `mean_d B2(u ⊙ mask_d) = B2(u ⊙ mean_d mask_d)`: the belief runs one row per member and env instead
//! of `D` (at `(K, D) = (5, 8)` and 256 envs this removes 1.2 of the step's 5.3 GFLOP). The height
//! decoder needs every pass (eq. 3 is not linear in the passes).
//!
//! Parameter names (PyTorch `state_dict` style; stacked ensemble tensors carry the member first, so
//! `belief.gru.weight_ih[k]` is member `k`'s `nn.GRUCell.weight_ih`):
//!
//! | name | shape |
//! |---|---|
//! | `extero.{0,2}.{weight,bias}` | `[80, 52]`, `[60, 80]` |
//! | `belief.gru.weight_ih`, `belief.gru.bias_ih` | `[K, 768, 373]`, `[K, 768]` |
//! | `belief.gru.weight_hh`, `belief.gru.bias_hh` | `[K, 768, 256]`, `[K, 768]` |
//! | `belief.gate.{weight,bias}` | `[K, 240, 256]`, `[K, 240]` |
//! | `belief.head.{0,2}.{weight,bias}` | `[K, 256, 256]`, `[K, 240, 256]` |
//! | `decoder.heights.{0,2}.{weight,bias}` | `[K, 256, 256]`, `[K, 416, 256]` |
//! | `decoder.privileged.{0,2}.{weight,bias}` | `[K, 256, 256]`, `[K, 100, 256]` |
//! | `action.{0,2,4,6}.{weight,bias}` | `[256, 581]`, ..., `[16, 128]` |

use std::path::Path;

use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};
use wary_nn::layers::fill_mask;
use wary_nn::{
    Activation, Checkpoint, EnsembleLinear, Graph, Init, Mlp, ParamStore, Tensor, Unary, Var,
};
use wary_uncertainty::{LogVarRange, PassLayout, Prediction, combine_into};

use crate::error::{Error, Result, bad};
use crate::obs::{ACTION_DIM, FEET, HEIGHTS_DIM, POINTS_PER_FOOT, PRIVILEGED_DIM, PROPRIO_DIM};
use crate::teacher::check_widths;

/// The checkpoint format tag stored under `format`.
pub const STUDENT_FORMAT: &str = "wary-student/1";

/// Sizes and settings of the [`Student`]. `Default` = ARCHITECTURE.md §3 (K = 5, D = 8, p = 0.1).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StudentConfig {
    /// Hidden sizes of the per-foot exteroceptive encoder (shared over the 4 feet).
    pub extero_hidden: Vec<usize>,
    /// Output size of the per-foot encoder (× 4 feet = the belief size).
    pub extero_out: usize,
    /// Ensemble members K.
    pub members: usize,
    /// MC-dropout passes D per member at inference ([`crate::inference::InferenceMode::configured`]).
    pub dropout_passes: usize,
    /// Dropout probability p of the belief head and the decoders (after their hidden layer).
    pub dropout: f32,
    /// GRU hidden size of each member.
    pub gru_hidden: usize,
    /// Hidden width of the belief head (`gru_hidden → belief_hidden → 4·extero_out`).
    pub belief_hidden: usize,
    /// Hidden width of the height and privileged-state decoders.
    pub decoder_hidden: usize,
    /// Hidden sizes of the action network.
    pub action_hidden: Vec<usize>,
    /// Activation of every hidden layer (encoder and head outputs are linear).
    pub activation: Activation,
    /// Feed the per-point total variance of the height reconstruction to the action network (the
    /// uncertainty-aware student); `false` is the baseline, whose action network has no such input.
    pub variance_input: bool,
    /// How the action network reads that variance: `"log"` by default. A checkpoint saved without
    /// the field (before it existed) loads as `"raw"`, as it was trained.
    pub variance_encoding: VarianceEncoding,
    /// Range of the decoders' log-variances `s = log σ²` (clamped before use, eq. 1 and 3).
    pub log_var: LogVarRange,
    /// The per-foot encoder also reads the scan's missing mask (1 = missing), so that a missing
    /// point, filled with `wary_sim::noise::MISSING_FILL` = 0 m, is not read as flat ground at the
    /// foot's height (ours, not in the paper). The student's height input is then `[h~ | mask]`,
    /// `2 × 208` values per env, and the encoder `104 → 80 → 60` per foot. `false` (the reference
    /// architecture of the benches): `h~` only.
    pub missing_input: bool,
    /// Factor on the total variance of eq. 3 (and on both its parts) before anything reads it: a
    /// post-hoc recalibration fitted on held-out episodes after training
    /// (`wary_uncertainty::calibration::fit_variance_scale`, set with
    /// [`Student::set_variance_scale`], which keeps the action network's output unchanged). 1: the
    /// variance as trained.
    pub variance_scale: f32,
}

/// The reference variance `σ_ref² = (5 cm)²` of [`VarianceEncoding::Log`]: about the total
/// variance of a clean reconstruction, so that input reads near 0 on a clean map.
pub const VARIANCE_REFERENCE: f32 = 0.05 * 0.05;

/// How the action network reads the per-point total variance `σ²` (m²) of the height
/// reconstruction (eq. 4).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VarianceEncoding {
    /// `σ²` itself, in m². It is some 0.002 m² on a clean map and 0.008 m² under strong noise,
    /// while the action net's other inputs are of order 1: a network initialised and trained on
    /// them moves its pre-activations by about 1 % of their spread when the variance quadruples
    /// (`docs/history/students_session11/PROVENANCE.md`). The students before this field.
    Raw,
    /// `ln(σ² / σ_ref²)` with `σ_ref²` = [`VARIANCE_REFERENCE`]: about 0 on a clean map, +1.4 where
    /// the variance quadruples; of the order of the other inputs.
    Log,
}

impl VarianceEncoding {
    /// The action net's input for a total variance `v` (m², > 0).
    pub fn encode(self, v: f32) -> f32 {
        match self {
            Self::Raw => v,
            Self::Log => (v.max(f32::MIN_POSITIVE) / VARIANCE_REFERENCE).ln(),
        }
    }

    /// [`VarianceEncoding::encode`] on every value.
    pub fn encode_slice(self, v: &mut [f32]) {
        if self != Self::Raw {
            for x in v {
                *x = self.encode(*x);
            }
        }
    }

    /// [`VarianceEncoding::encode`] in the graph.
    pub fn encode_var(self, g: &mut Graph, v: Var) -> Var {
        match self {
            Self::Raw => v,
            Self::Log => {
                let v = g.clamp(v, f32::MIN_POSITIVE, f32::INFINITY);
                let l = g.log(v);
                g.add_scalar(l, -VARIANCE_REFERENCE.ln())
            }
        }
    }
}

impl Default for StudentConfig {
    fn default() -> Self {
        Self {
            extero_hidden: vec![80],
            extero_out: 60,
            members: 5,
            dropout_passes: 8,
            dropout: 0.1,
            gru_hidden: 256,
            belief_hidden: 256,
            decoder_hidden: 256,
            action_hidden: vec![256, 160, 128],
            activation: Activation::Elu,
            variance_input: true,
            variance_encoding: VarianceEncoding::Log,
            log_var: LogVarRange::default(),
            missing_input: false,
            variance_scale: 1.0,
        }
    }
}

impl StudentConfig {
    /// The baseline student: the default without the variance input.
    pub fn baseline() -> Self {
        Self {
            variance_input: false,
            ..Self::default()
        }
    }

    /// Parse TOML and validate.
    ///
    /// # Errors
    /// [`Error::Config`] naming the bad or unknown field.
    pub fn from_toml_str(text: &str) -> Result<Self> {
        let cfg: Self = toml::from_str(text).map_err(|e| bad("student", e.to_string()))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Check every field; the error names the first bad one (`student.<field>`).
    pub fn validate(&self) -> Result<()> {
        check_widths("student.extero_hidden", &self.extero_hidden)?;
        check_widths("student.action_hidden", &self.action_hidden)?;
        let positive = [
            ("student.extero_out", self.extero_out),
            ("student.members", self.members),
            ("student.dropout_passes", self.dropout_passes),
            ("student.gru_hidden", self.gru_hidden),
            ("student.belief_hidden", self.belief_hidden),
            ("student.decoder_hidden", self.decoder_hidden),
        ];
        for (field, v) in positive {
            if v == 0 {
                return Err(bad(field, "must be ≥ 1"));
            }
        }
        if !(self.dropout.is_finite() && (0.0..1.0).contains(&self.dropout)) {
            return Err(bad(
                "student.dropout",
                format!("{} must be in [0, 1)", self.dropout),
            ));
        }
        if !(self.variance_scale.is_finite() && self.variance_scale > 0.0) {
            return Err(bad(
                "student.variance_scale",
                format!("{} must be a finite number > 0", self.variance_scale),
            ));
        }
        self.log_var.validate().map_err(|e| match e {
            wary_uncertainty::Error::Config { field, reason } => {
                bad(&format!("student.{field}"), reason)
            }
            other => bad("student.log_var", other.to_string()),
        })
    }

    /// Values of the height input per env: `208` (`h~`), or `416` (`[h~ | mask]`) with
    /// [`StudentConfig::missing_input`].
    pub fn height_input(&self) -> usize {
        if self.missing_input {
            2 * HEIGHTS_DIM
        } else {
            HEIGHTS_DIM
        }
    }

    /// Inputs of the per-foot encoder: `52`, or `104` with [`StudentConfig::missing_input`].
    pub fn extero_input(&self) -> usize {
        self.height_input() / FEET
    }

    /// The belief (and extero feature) size `4·extero_out`.
    pub fn belief_dim(&self) -> usize {
        FEET * self.extero_out
    }

    /// The GRU input size `133 + 4·extero_out`.
    pub fn gru_input(&self) -> usize {
        PROPRIO_DIM + self.belief_dim()
    }

    /// The action network's input: `133 + belief + 208` (uncertainty-aware) or `133 + belief`
    /// (baseline).
    pub fn action_input(&self) -> usize {
        self.gru_input() + if self.variance_input { HEIGHTS_DIM } else { 0 }
    }
}

fn layers(inp: usize, hidden: &[usize], out: usize) -> Vec<usize> {
    let mut d = vec![inp];
    d.extend_from_slice(hidden);
    d.push(out);
    d
}

/// Dropout masks of one batched forward: each `[K, D, B, width]` row-major (`width` =
/// `belief_hidden` or `decoder_hidden`), values 0 or `1/(1-p)`.
#[derive(Clone, Copy, Debug)]
pub struct PassMasks<'a> {
    /// Mask of the belief head's hidden layer.
    pub belief: &'a [f32],
    /// Mask of the height decoder's hidden layer.
    pub heights: &'a [f32],
    /// Mask of the privileged decoder's hidden layer (only read when it is decoded).
    pub privileged: Option<&'a [f32]>,
}

/// Where the dropout masks of a forward come from.
pub enum Dropout<'a> {
    /// No dropout (the deterministic pass; requires one pass per member).
    Off,
    /// Masks given by the caller (e.g. sampled into reused buffers, or shared with the naive loop).
    Given(PassMasks<'a>),
    /// Masks sampled from this RNG into the tape's buffers (training: one mask per sample, member
    /// and pass).
    Sample(&'a mut dyn Rng),
}

/// The graph nodes of one batched belief step.
#[derive(Clone, Copy, Debug)]
pub struct BeliefVars {
    /// New GRU states `[K, B, H]`.
    pub hidden: Var,
    /// The extero features `l_e`, `[B, belief]`.
    pub extero: Var,
    /// The mean belief over the `M` passes, `[B, belief]`.
    pub belief_mean: Var,
    /// The height decoder's raw output per pass, `[K, D·B, 208 + 208]` (means | unclamped `s`).
    pub heights: Var,
    /// The privileged decoder's raw output per pass, `[K, D·B, 50 + 50]`, when decoded.
    pub privileged: Option<Var>,
    /// Passes per member D.
    pub passes: usize,
}

/// The student: see the module docs.
#[derive(Clone, Debug)]
pub struct Student {
    store: ParamStore,
    extero: Mlp,
    gru_ih: EnsembleLinear,
    gru_hh: EnsembleLinear,
    gate: EnsembleLinear,
    belief: [EnsembleLinear; 2],
    heights: [EnsembleLinear; 2],
    privileged: [EnsembleLinear; 2],
    action: Mlp,
    cfg: StudentConfig,
}

/// Stacked GRU parameters `U(±1/√H)` as PyTorch's `nn.GRUCell`, one independent draw per member.
fn gru_linear(
    store: &mut ParamStore,
    which: &str,
    members: usize,
    inp: usize,
    hidden: usize,
    rng: &mut (impl Rng + ?Sized),
) -> EnsembleLinear {
    let k = 1.0 / (hidden as f32).sqrt();
    let h3 = 3 * hidden;
    let weight = store.add(
        format!("belief.gru.weight_{which}"),
        Tensor::uniform([members, h3, inp], -k, k, rng),
    );
    let bias = store.add(
        format!("belief.gru.bias_{which}"),
        Tensor::uniform([members, h3], -k, k, rng),
    );
    EnsembleLinear {
        weight,
        bias,
        members,
        inp,
        out: h3,
    }
}

impl Student {
    /// A freshly initialised student (PyTorch defaults; every member drawn independently).
    ///
    /// # Errors
    /// If the config is invalid.
    pub fn new(cfg: &StudentConfig, rng: &mut (impl Rng + ?Sized)) -> Result<Self> {
        cfg.validate()?;
        let mut store = ParamStore::new();
        let (a, i) = (cfg.activation, Init::TorchDefault);
        let (k, h) = (cfg.members, cfg.gru_hidden);
        let extero = Mlp::new(
            &mut store,
            "extero",
            &layers(cfg.extero_input(), &cfg.extero_hidden, cfg.extero_out),
            a,
            i,
            i,
            rng,
        );
        let gru_ih = gru_linear(&mut store, "ih", k, cfg.gru_input(), h, rng);
        let gru_hh = gru_linear(&mut store, "hh", k, h, h, rng);
        let mut ens = |store: &mut ParamStore, name: &str, inp, out| {
            EnsembleLinear::new(store, name, k, inp, out, i, &mut *rng)
        };
        let gate = ens(&mut store, "belief.gate", h, cfg.belief_dim());
        let belief = [
            ens(&mut store, "belief.head.0", h, cfg.belief_hidden),
            ens(
                &mut store,
                "belief.head.2",
                cfg.belief_hidden,
                cfg.belief_dim(),
            ),
        ];
        let heights = [
            ens(&mut store, "decoder.heights.0", h, cfg.decoder_hidden),
            ens(
                &mut store,
                "decoder.heights.2",
                cfg.decoder_hidden,
                2 * HEIGHTS_DIM,
            ),
        ];
        let privileged = [
            ens(&mut store, "decoder.privileged.0", h, cfg.decoder_hidden),
            ens(
                &mut store,
                "decoder.privileged.2",
                cfg.decoder_hidden,
                2 * PRIVILEGED_DIM,
            ),
        ];
        let action = Mlp::new(
            &mut store,
            "action",
            &layers(cfg.action_input(), &cfg.action_hidden, ACTION_DIM),
            a,
            i,
            i,
            rng,
        );
        Ok(Self {
            store,
            extero,
            gru_ih,
            gru_hh,
            gate,
            belief,
            heights,
            privileged,
            action,
            cfg: cfg.clone(),
        })
    }

    /// The config it was built from.
    pub fn config(&self) -> &StudentConfig {
        &self.cfg
    }

    /// The parameters.
    pub fn params(&self) -> &ParamStore {
        &self.store
    }

    /// The parameters, mutable.
    pub fn params_mut(&mut self) -> &mut ParamStore {
        &mut self.store
    }

    /// The action network (its parameters are `action.*`).
    pub fn action_net(&self) -> &Mlp {
        &self.action
    }

    /// Members K.
    pub fn members(&self) -> usize {
        self.cfg.members
    }

    /// GRU hidden size H.
    pub fn hidden(&self) -> usize {
        self.cfg.gru_hidden
    }

    /// Names of the belief encoder/decoder parameters (everything but `action.*`): what fine-tuning
    /// freezes.
    pub fn belief_param_names(&self) -> Vec<String> {
        self.store
            .iter()
            .filter(|(_, n, _)| !n.starts_with("action."))
            .map(|(_, n, _)| n.to_string())
            .collect()
    }

    /// The per-foot extero encoder: `heights: [B, 208]` (or `[B, 416]` = `[h~ | mask]` with
    /// [`StudentConfig::missing_input`]) → `l_e: [B, 4·extero_out]`. Foot `f` reads its 52 points
    /// (and their 52 mask values).
    pub fn extero_features(&self, g: &mut Graph, heights: Var) -> Var {
        let b = g.shape(heights).rows();
        let x = if self.cfg.missing_input {
            let h = g.slice(heights, 0, HEIGHTS_DIM);
            let h = g.reshape(h, [FEET * b, POINTS_PER_FOOT]);
            let m = g.slice(heights, HEIGHTS_DIM, HEIGHTS_DIM);
            let m = g.reshape(m, [FEET * b, POINTS_PER_FOOT]);
            g.concat(&[h, m])
        } else {
            g.reshape(heights, [FEET * b, POINTS_PER_FOOT])
        };
        let e = self.extero.forward(g, x);
        g.reshape(e, [b, self.cfg.belief_dim()])
    }

    /// One step of the K member GRUs (PyTorch's `nn.GRUCell` equations, gate order r, z, n) as
    /// batched products: `x: [B, in]` (shared), `h: [K, B, H]` → `[K, B, H]`.
    ///
    /// # Panics
    /// If the shapes do not fit.
    #[track_caller]
    pub fn gru_step(&self, g: &mut Graph, x: Var, h: Var) -> Var {
        let gi = self.gru_ih.forward(g, x);
        let gh = self.gru_hh.forward(g, h);
        wary_nn::layers::gru_gates(g, gi, gh, h, self.cfg.gru_hidden)
    }

    /// A two-layer head with dropout after its hidden activation, its first layer computed once per
    /// member and tiled to the D passes: `h: [K, B, H]` → `[K, D·B, out]`.
    fn head(
        &self,
        g: &mut Graph,
        layers: &[EnsembleLinear; 2],
        h: Var,
        passes: usize,
        tile: &[usize],
        mask: MaskSource<'_, '_>,
    ) -> Var {
        let (k, b) = (self.cfg.members, g.shape(h).dims()[1]);
        let act = self.cfg.activation;
        let u = layers[0].forward(g, h);
        let u = act.apply(g, u);
        let width = layers[0].out;
        let rows = [k, passes * b, width];
        let mv = match mask {
            MaskSource::Off => None,
            MaskSource::Given(m) => Some(g.input_slice(m, rows)),
            MaskSource::Sample(rng) => {
                let p = self.cfg.dropout;
                Some(g.constant_with(rows, |m| fill_mask(m, p, rng)))
            }
        };
        // tile the member rows to the D passes and apply the masks in one sweep
        let u = match (passes > 1, mv) {
            (true, Some(mv)) => {
                let mv = g.reshape(mv, [k * passes * b, width]);
                let t = g.gather_rows_mul(u, tile, mv);
                g.reshape(t, rows)
            }
            (true, None) => {
                let t = g.gather_rows(u, tile);
                g.reshape(t, rows)
            }
            (false, Some(mv)) => g.mul(u, mv),
            (false, None) => u,
        };
        layers[1].forward(g, u)
    }

    /// The mean over each member's D passes of a two-layer head, `[K, B, out]`, without running the
    /// passes: the second layer is affine, so `mean_d L2(u ⊙ mask_d) = L2(u ⊙ mean_d mask_d)` exactly.
    /// Used for the belief, of which only the mean over passes is needed (the action net reads `b̄`);
    /// it saves `(D − 1)·K·B` rows of the head's second product. Sampled masks draw the D masks of
    /// each element in another order than [`Student::head`] would (same distribution).
    fn head_pass_mean(
        &self,
        g: &mut Graph,
        layers: &[EnsembleLinear; 2],
        h: Var,
        passes: usize,
        mask: MaskSource<'_, '_>,
    ) -> Var {
        let (k, b) = (self.cfg.members, g.shape(h).dims()[1]);
        let u = layers[0].forward(g, h);
        let u = self.cfg.activation.apply(g, u);
        let width = layers[0].out;
        let plane = b * width;
        let inv = 1.0 / passes as f32;
        let mv = match mask {
            MaskSource::Off => return layers[1].forward(g, u),
            MaskSource::Given(m) if passes == 1 => g.input_slice(m, [k, b, width]),
            // `m`: [K, D, B, W] → mean over D: [K, B, W]
            MaskSource::Given(m) => g.constant_with([k, b, width], |out| {
                for (km, o) in m
                    .chunks_exact(passes * plane)
                    .zip(out.chunks_exact_mut(plane))
                {
                    o.copy_from_slice(&km[..plane]);
                    for d in 1..passes {
                        let src = &km[d * plane..(d + 1) * plane];
                        o.iter_mut().zip(src).for_each(|(o, s)| *o += s);
                    }
                    o.iter_mut().for_each(|o| *o *= inv);
                }
            }),
            MaskSource::Sample(rng) => {
                let p = self.cfg.dropout;
                g.constant_with([k, b, width], |out| {
                    let mut tmp = [0.0f32; 512];
                    for o in out.chunks_mut(tmp.len()) {
                        let t = &mut tmp[..o.len()];
                        o.fill(0.0);
                        for _ in 0..passes {
                            fill_mask(t, p, rng);
                            o.iter_mut().zip(t.iter()).for_each(|(o, t)| *o += t);
                        }
                        o.iter_mut().for_each(|o| *o *= inv);
                    }
                })
            }
        };
        let u = g.mul(u, mv);
        layers[1].forward(g, u)
    }

    /// One batched belief step of all `M = K·D` passes (see the module docs).
    ///
    /// `proprio: [B, 133]`, `heights: [B, 208]` (noisy; `[B, 416]` = `[h~ | mask]` with
    /// [`StudentConfig::missing_input`]), `h: [K, B, H]`; `tile` the row indices of
    /// [`tile_indices`] for `(K, passes, B)` (unused when `passes == 1`); `decode_privileged` adds the
    /// privileged decoder (needed by the distillation loss only).
    ///
    /// # Panics
    /// If the shapes do not fit, `passes` is zero, dropout is off with `passes > 1`, or given masks
    /// have the wrong length.
    #[track_caller]
    pub fn belief_step(
        &self,
        g: &mut Graph,
        proprio: Var,
        heights: Var,
        h: Var,
        passes: usize,
        dropout: &mut Dropout<'_>,
        tile: &[usize],
        decode_privileged: bool,
    ) -> BeliefVars {
        let (k, hs, bd) = (self.cfg.members, self.cfg.gru_hidden, self.cfg.belief_dim());
        let b = g.shape(proprio).rows();
        let hi = self.cfg.height_input();
        assert!(passes >= 1, "Student::belief_step: passes must be ≥ 1");
        assert!(
            g.shape(proprio).cols() == PROPRIO_DIM
                && g.shape(heights).dims() == [b, hi]
                && g.shape(h).dims() == [k, b, hs],
            "Student::belief_step: proprio {:?}, heights {:?}, hidden {:?} do not fit [B, {PROPRIO_DIM}], [B, {hi}], [{k}, B, {hs}]",
            g.shape(proprio),
            g.shape(heights),
            g.shape(h)
        );
        assert!(
            passes == 1 || tile.len() == k * passes * b,
            "Student::belief_step: {} tile indices for K·D·B = {}",
            tile.len(),
            k * passes * b
        );
        if let Dropout::Off = dropout {
            assert!(
                passes == 1,
                "Student::belief_step: dropout off needs one pass per member, got D = {passes}"
            );
        }
        if let Dropout::Given(m) = dropout {
            let n = k * passes * b;
            assert!(
                m.belief.len() == n * self.cfg.belief_hidden
                    && m.heights.len() == n * self.cfg.decoder_hidden
                    && (!decode_privileged
                        || m.privileged.map(|p| p.len()) == Some(n * self.cfg.decoder_hidden)),
                "Student::belief_step: masks of {} / {} / {:?} values, expected [K={k}, D={passes}, B={b}] × widths {} / {}",
                m.belief.len(),
                m.heights.len(),
                m.privileged.map(|p| p.len()),
                self.cfg.belief_hidden,
                self.cfg.decoder_hidden
            );
        }
        let le = self.extero_features(g, heights);
        let x = g.concat(&[proprio, le]);
        let hn = self.gru_step(g, x, h);
        // gate σ(W·h) ⊙ l_e: the same for the D passes of a member
        let gw = g.param(self.gate.weight);
        let gb = g.param(self.gate.bias);
        let gate = g.ensemble_linear(hn, gw, Some(gb));
        let gate = g.unary(gate, Unary::Sigmoid);
        let belief_out =
            self.head_pass_mean(g, &self.belief, hn, passes, dropout.source(Which::Belief));
        let heights_out = self.head(
            g,
            &self.heights,
            hn,
            passes,
            tile,
            dropout.source(Which::Heights),
        );
        let privileged = decode_privileged.then(|| {
            self.head(
                g,
                &self.privileged,
                hn,
                passes,
                tile,
                dropout.source(Which::Privileged),
            )
        });
        // mean_m b_m = mean_k [mean_d B2(u ⊙ mask_kd)] + mean_k(gate_k) ⊙ l_e (D passes per member)
        let bo = g.reshape(belief_out, [k, b * bd]);
        let bo = g.mean_axis(bo, 0);
        let bo = g.reshape(bo, [b, bd]);
        let ga = g.reshape(gate, [k, b * bd]);
        let ga = g.mean_axis(ga, 0);
        let ga = g.reshape(ga, [b, bd]);
        let gl = g.mul(ga, le);
        let belief_mean = g.add(bo, gl);
        BeliefVars {
            hidden: hn,
            extero: le,
            belief_mean,
            heights: heights_out,
            privileged,
            passes,
        }
    }

    /// The action network (eq. 4): `[o_p | b̄ | Var]` (or `[o_p | b̄]` for the baseline) → `[B, 16]`.
    /// `variance` is the total variance in m²; the net reads it through
    /// [`StudentConfig::variance_encoding`].
    ///
    /// # Panics
    /// If `variance` is given to a baseline student or missing for an uncertainty-aware one.
    #[track_caller]
    pub fn act(&self, g: &mut Graph, proprio: Var, belief_mean: Var, variance: Option<Var>) -> Var {
        let x = match (self.cfg.variance_input, variance) {
            (true, Some(v)) => {
                let v = self.cfg.variance_encoding.encode_var(g, v);
                g.concat(&[proprio, belief_mean, v])
            }
            (false, None) => g.concat(&[proprio, belief_mean]),
            (want, got) => panic!(
                "Student::act: variance_input = {want} but a variance was {}given",
                if got.is_some() { "" } else { "not " }
            ),
        };
        self.action.forward(g, x)
    }

    /// Eq. 3 over the passes of `bv.heights` (values only: a detached input for the action network),
    /// into `pred` (`[B, 208]`, no allocation); returns the total variance as a graph input, or `None`
    /// for the baseline (whose action network has no variance input).
    pub fn variance_input(
        &self,
        g: &mut Graph,
        bv: &BeliefVars,
        pred: &mut Prediction,
    ) -> Option<Var> {
        let b = g.shape(bv.belief_mean).rows();
        let layout = PassLayout {
            passes: self.cfg.members * bv.passes,
            batch: b,
            outputs: HEIGHTS_DIM,
            log_var: Some(self.cfg.log_var),
        };
        // eq. 3: total = Var_m(ĥ_m) + mean_m σ²_m (two-pass, wary-uncertainty)
        combine_into(g.value(bv.heights), layout, pred);
        if self.cfg.variance_scale != 1.0 {
            pred.scale_variance(self.cfg.variance_scale);
        }
        self.cfg
            .variance_input
            .then(|| g.input_slice(pred.total.data(), [b, HEIGHTS_DIM]))
    }

    /// Set [`StudentConfig::variance_scale`] to `c` and change the action network's first layer so
    /// that its output stays what it was: the network then reads `c/c_old` times the variance it read
    /// before, and this undoes that exactly in its first affine map (with the `log` encoding the
    /// input moves by `ln(c/c_old)`, which the bias absorbs; with `raw` the variance columns of the
    /// weight are divided by `c/c_old`). A baseline only changes the variance it reports.
    ///
    /// # Errors
    /// If `c` is not a finite number > 0.
    pub fn set_variance_scale(&mut self, c: f32) -> Result<()> {
        if !(c.is_finite() && c > 0.0) {
            return Err(bad(
                "student.variance_scale",
                format!("{c} must be a finite number > 0"),
            ));
        }
        let ratio = c / self.cfg.variance_scale;
        if self.cfg.variance_input {
            let first = &self.action.layers[0];
            let (inp, out) = (first.inp, first.out);
            let var_cols = inp - HEIGHTS_DIM..inp;
            let w = self.store.get(first.weight).data().to_vec();
            match self.cfg.variance_encoding {
                VarianceEncoding::Log => {
                    let shift = ratio.ln();
                    let bias = first
                        .bias
                        .ok_or_else(|| bad("student.variance_scale", "action net has no bias"))?;
                    let b = self.store.get_mut(bias).data_mut();
                    for (o, bo) in b.iter_mut().enumerate().take(out) {
                        let row = &w[o * inp..(o + 1) * inp];
                        let sum: f64 = row[var_cols.clone()].iter().map(|&x| x as f64).sum();
                        *bo -= (shift as f64 * sum) as f32;
                    }
                }
                VarianceEncoding::Raw => {
                    let wm = self.store.get_mut(first.weight).data_mut();
                    for o in 0..out {
                        for x in &mut wm[o * inp + var_cols.start..o * inp + var_cols.end] {
                            *x /= ratio;
                        }
                    }
                }
            }
        }
        self.cfg.variance_scale = c;
        Ok(())
    }

    /// Save the weights and the config (as JSON under the `config` metadata key) to a safetensors
    /// file, atomically.
    ///
    /// # Errors
    /// If the file cannot be written.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        self.save_as(path, wary_nn::Storage::F32)
    }

    /// As [`Student::save`], the tensors stored as `storage` (f16, bf16 or per-row int8 for
    /// shipping; [`Student::load`] reads every storage back as f32).
    ///
    /// # Errors
    /// If the file cannot be written.
    pub fn save_as(&self, path: impl AsRef<Path>, storage: wary_nn::Storage) -> Result<()> {
        let mut ckpt = Checkpoint::new();
        ckpt.set_storage(storage);
        ckpt.insert_params("", &self.store);
        ckpt.set_meta("format", STUDENT_FORMAT);
        let cfg = serde_json::to_string(&self.cfg).map_err(|e| Error::File {
            path: path.as_ref().into(),
            reason: format!("config: {e}"),
        })?;
        ckpt.set_meta("config", cfg);
        ckpt.save(path)?;
        Ok(())
    }

    /// Load a student saved by [`Student::save`], with the config stored beside the weights. Reads
    /// only.
    ///
    /// # Errors
    /// If the file is unreadable, not a student checkpoint, its config is invalid, or a tensor is
    /// missing or has the wrong shape (the error names it and both shapes).
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| wary_nn::Error::Io {
            path: path.into(),
            source,
        })?;
        Self::from_file_bytes(path, &bytes)
    }

    /// [`Student::load`] on the bytes of `path`, already read.
    fn from_file_bytes(path: &Path, bytes: &[u8]) -> Result<Self> {
        let ckpt = Checkpoint::from_bytes(bytes, path)?;
        let file_err = |reason: String| Error::File {
            path: path.into(),
            reason,
        };
        if ckpt.meta("format") != Some(STUDENT_FORMAT) {
            return Err(file_err(format!(
                "format {:?} is not {STUDENT_FORMAT}",
                ckpt.meta("format")
            )));
        }
        let text = ckpt
            .meta("config")
            .ok_or_else(|| file_err("no `config` metadata".into()))?;
        let mut json: serde_json::Value =
            serde_json::from_str(text).map_err(|e| file_err(format!("config: {e}")))?;
        // a student saved before `variance_encoding` existed read its variance raw
        if let Some(obj) = json.as_object_mut() {
            obj.entry("variance_encoding")
                .or_insert_with(|| serde_json::Value::from("raw"));
        }
        let cfg: StudentConfig =
            serde_json::from_value(json).map_err(|e| file_err(format!("config: {e}")))?;
        // the weights are overwritten below: any seed will do
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let Some(rel) = ckpt.meta("parent") else {
            let mut s = Self::new(&cfg, &mut rng)?;
            ckpt.load_params("", &mut s.store)?;
            return Ok(s);
        };
        // An overlay (`save_overlay`): the parent holds the tensors this file does not.
        let parent = path.parent().unwrap_or(Path::new("")).join(rel);
        let want = ckpt
            .meta("parent_fnv64")
            .ok_or_else(|| file_err("overlay without `parent_fnv64` metadata".into()))?;
        let bytes = std::fs::read(&parent).map_err(|e| {
            file_err(format!(
                "its parent {} (metadata `parent` = {rel:?}) cannot be read: {e}",
                parent.display()
            ))
        })?;
        let got = format!("{:016x}", fnv64(&bytes));
        if got != want {
            return Err(file_err(format!(
                "its parent {} has changed since the overlay was written (FNV-1a {got}, recorded {want})",
                parent.display()
            )));
        }
        let mut s = Self::from_file_bytes(&parent, &bytes)?;
        if s.cfg != cfg {
            return Err(file_err(format!(
                "its config differs from its parent {}'s",
                parent.display()
            )));
        }
        ckpt.overlay_params(&mut s.store)?;
        Ok(s)
    }

    /// As [`Student::save_as`], but only the tensors whose names start with one of `keep` (stage 3
    /// trains `action.` alone) are written; the others are taken from `parent`, an existing student
    /// file, when the overlay is loaded. The file records `parent` relative to its own directory and
    /// the parent's FNV-1a checksum, so [`Student::load`] finds the parent and refuses a changed one.
    /// Every omitted tensor must equal the parent's up to its storage error (≤ 1/127 of the tensor's
    /// largest |w|, per-row int8's rounding), or this is an error naming the tensor: an overlay of a
    /// network that does not share those weights with `parent` is refused.
    ///
    /// # Errors
    /// If `parent` cannot be loaded or has another config, an omitted tensor differs from it, or a
    /// file cannot be written.
    pub fn save_overlay(
        &self,
        path: impl AsRef<Path>,
        storage: wary_nn::Storage,
        parent: impl AsRef<Path>,
        keep: &[&str],
    ) -> Result<()> {
        let (path, parent) = (path.as_ref(), parent.as_ref());
        let err = |reason: String| Error::File {
            path: path.into(),
            reason,
        };
        let bytes = std::fs::read(parent).map_err(|e| err(format!("{}: {e}", parent.display())))?;
        let base = Self::from_file_bytes(parent, &bytes)?;
        if base.cfg != self.cfg {
            return Err(err(format!(
                "its config differs from the parent {}'s",
                parent.display()
            )));
        }
        let mut ckpt = Checkpoint::new();
        ckpt.set_storage(storage);
        for ((_, name, t), (_, _, b)) in self.store.iter().zip(base.store.iter()) {
            if keep.iter().any(|k| name.starts_with(k)) {
                ckpt.insert(name, t.clone());
                continue;
            }
            let max = t.data().iter().fold(0.0f32, |m, x| m.max(x.abs()));
            let diff = t
                .data()
                .iter()
                .zip(b.data())
                .fold(0.0f32, |m, (x, y)| m.max((x - y).abs()));
            if diff > max / 127.0 + 1e-7 {
                return Err(err(format!(
                    "tensor `{name}` differs from the parent {}'s by {diff:.3e} (its max |w| is {max:.3e}): \
                     this network does not share it with that parent",
                    parent.display()
                )));
            }
        }
        let dir = path.parent().unwrap_or(Path::new(""));
        let rel = relative_path(dir, parent).map_err(err)?;
        ckpt.set_meta("format", STUDENT_FORMAT);
        let cfg = serde_json::to_string(&self.cfg).map_err(|e| err(format!("config: {e}")))?;
        ckpt.set_meta("config", cfg);
        ckpt.set_meta("parent", rel);
        ckpt.set_meta("parent_fnv64", format!("{:016x}", fnv64(&bytes)));
        ckpt.save(path)?;
        Ok(())
    }

    /// Load the weights of a checkpoint into this network (its own config is kept). All names and
    /// shapes are checked before anything is copied. Reads only.
    ///
    /// # Errors
    /// If a tensor is missing, unexpected or of another shape (named, with both shapes).
    pub fn load_weights(&mut self, path: impl AsRef<Path>) -> Result<()> {
        let ckpt = Checkpoint::load(path)?;
        ckpt.load_params("", &mut self.store)?;
        Ok(())
    }
}

/// FNV-1a, 64 bit: the integrity check of an overlay's parent and of a stage-3 run's frozen student
/// (not a cryptographic hash).
pub fn fnv64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// `target` relative to the directory `from` (both made absolute first), with `/` separators.
fn relative_path(from: &Path, target: &Path) -> std::result::Result<String, String> {
    let abs = |p: &Path| {
        let p = if p.as_os_str().is_empty() {
            Path::new(".")
        } else {
            p
        };
        std::fs::canonicalize(p).map_err(|e| format!("{}: {e}", p.display()))
    };
    let (from, target) = (abs(from)?, abs(target)?);
    let a: Vec<_> = from.components().collect();
    let b: Vec<_> = target.components().collect();
    let common = a.iter().zip(&b).take_while(|(x, y)| x == y).count();
    let mut parts: Vec<String> = vec!["..".into(); a.len() - common];
    parts.extend(
        b[common..]
            .iter()
            .map(|c| c.as_os_str().to_string_lossy().into_owned()),
    );
    Ok(parts.join("/"))
}

#[derive(Clone, Copy)]
enum Which {
    Belief,
    Heights,
    Privileged,
}

enum MaskSource<'a, 'r> {
    Off,
    Given(&'a [f32]),
    Sample(&'a mut (dyn Rng + 'r)),
}

impl<'r> Dropout<'r> {
    fn source(&mut self, which: Which) -> MaskSource<'_, 'r> {
        match self {
            Dropout::Off => MaskSource::Off,
            Dropout::Given(m) => MaskSource::Given(match which {
                Which::Belief => m.belief,
                Which::Heights => m.heights,
                Which::Privileged => m.privileged.unwrap_or(&[]),
            }),
            Dropout::Sample(rng) => MaskSource::Sample(&mut **rng),
        }
    }
}

/// The row indices that tile `[K, B, ·]` into `[K, D·B, ·]` (row `(k·D + d)·B + j` ← `k·B + j`),
/// written into `out` (reused).
pub fn tile_indices(members: usize, passes: usize, batch: usize, out: &mut Vec<usize>) {
    out.clear();
    for k in 0..members {
        for _ in 0..passes {
            out.extend((0..batch).map(|j| k * batch + j));
        }
    }
}
