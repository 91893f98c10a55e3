//! Layers: [`Linear`], [`Mlp`], [`GruCell`] with a sequence runner, [`Dropout`], [`EnsembleLinear`] and
//! [`EnsembleMlp`].
//!
//! A layer holds [`ParamId`]s into a [`ParamStore`]; its `forward` takes the [`Graph`] of the pass.
//! Parameter names follow PyTorch (`{name}.weight`, `{name}.bias`; an MLP's linear layers are
//! `{name}.0`, `{name}.2`, ... as in `nn.Sequential` with activations in between), so checkpoints load
//! into the equivalent PyTorch module with `load_state_dict`.

use rand::Rng;

use crate::graph::{Graph, Unary, Var};
use crate::init::Init;
use crate::params::{ParamId, ParamStore, join};
use crate::{Shape, Tensor};

/// An affine layer `y = x · Wᵀ + b` with `W: [out, in]`.
#[derive(Clone, Debug)]
pub struct Linear {
    /// The weight, `[out, in]`.
    pub weight: ParamId,
    /// The bias, `[out]`.
    pub bias: Option<ParamId>,
    /// Input features.
    pub inp: usize,
    /// Output features.
    pub out: usize,
}

impl Linear {
    /// A new layer with parameters `{name}.weight` and `{name}.bias`.
    pub fn new(
        store: &mut ParamStore,
        name: &str,
        inp: usize,
        out: usize,
        init: Init,
        rng: &mut (impl Rng + ?Sized),
    ) -> Self {
        let (w, b) = init.weight_and_bias(out, inp, rng);
        let weight = store.add(join(name, "weight"), w);
        let bias = Some(store.add(join(name, "bias"), b));
        Self {
            weight,
            bias,
            inp,
            out,
        }
    }

    /// `x: [..., in] → [..., out]`.
    ///
    /// # Panics
    /// If `x`'s last axis is not `in`.
    #[track_caller]
    pub fn forward(&self, g: &mut Graph, x: Var) -> Var {
        let w = g.param(self.weight);
        let b = self.bias.map(|b| g.param(b));
        g.linear(x, w, b)
    }

    /// As [`Linear::forward`], with the parameters frozen (no gradient flows into them).
    pub fn forward_frozen(&self, g: &mut Graph, x: Var) -> Var {
        let w = g.param_frozen(self.weight);
        let b = self.bias.map(|b| g.param_frozen(b));
        g.linear(x, w, b)
    }

    /// `activation(x · wᵀ + b)` as one fused node ([`Graph::linear_act`]); the same values and
    /// gradients as [`Linear::forward`] followed by [`Activation::apply`].
    pub fn forward_act(&self, g: &mut Graph, x: Var, activation: Activation) -> Var {
        let w = g.param(self.weight);
        let b = self.bias.map(|b| g.param(b));
        match activation.unary() {
            Some(f) => g.linear_act(x, w, b, f),
            None => g.linear(x, w, b),
        }
    }

    /// As [`Linear::forward_act`], with the parameters frozen.
    pub fn forward_act_frozen(&self, g: &mut Graph, x: Var, activation: Activation) -> Var {
        let w = g.param_frozen(self.weight);
        let b = self.bias.map(|b| g.param_frozen(b));
        match activation.unary() {
            Some(f) => g.linear_act(x, w, b, f),
            None => g.linear(x, w, b),
        }
    }
}

/// Activation functions of an [`Mlp`].
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    /// ELU (α = 1), the rsl_rl default.
    Elu,
    /// ReLU.
    Relu,
    /// tanh.
    Tanh,
    /// Leaky ReLU with slope 0.01.
    LeakyRelu,
    /// The logistic sigmoid.
    Sigmoid,
    /// No activation.
    Identity,
}

impl Activation {
    /// Apply the activation.
    pub fn apply(self, g: &mut Graph, x: Var) -> Var {
        match self.unary() {
            Some(f) => g.unary(x, f),
            None => x,
        }
    }

    /// The elementwise function of the activation (`None` for the identity).
    pub fn unary(self) -> Option<Unary> {
        match self {
            Activation::Elu => Some(Unary::Elu(1.0)),
            Activation::Relu => Some(Unary::Relu),
            Activation::Tanh => Some(Unary::Tanh),
            Activation::LeakyRelu => Some(Unary::LeakyRelu(0.01)),
            Activation::Sigmoid => Some(Unary::Sigmoid),
            Activation::Identity => None,
        }
    }
}

/// Run `layers` in order with `activation` and then `hook(g, i, h)` after every hidden layer `i`
/// (none after the last): the body shared by [`Mlp`] and [`EnsembleMlp`].
/// `layer(l, g, h, Some(activation))` must apply the activation after the layer (fused or not).
/// `out` is applied after the last layer (usually `None`).
fn chain<L>(
    g: &mut Graph,
    x: Var,
    layers: &[L],
    activation: Activation,
    out: Option<Activation>,
    layer: impl Fn(&L, &mut Graph, Var, Option<Activation>) -> Var,
    mut hook: impl FnMut(&mut Graph, usize, Var) -> Var,
) -> Var {
    let mut h = x;
    for (i, l) in layers.iter().enumerate() {
        if i + 1 < layers.len() {
            h = layer(l, g, h, Some(activation));
            h = hook(g, i, h);
        } else {
            h = layer(l, g, h, out);
        }
    }
    h
}

/// A multi-layer perceptron: linear layers with an activation after every hidden layer (none after the
/// last), named like a PyTorch `nn.Sequential` (`{name}.0`, `{name}.2`, ...).
#[derive(Clone, Debug)]
pub struct Mlp {
    /// The linear layers, first to last.
    pub layers: Vec<Linear>,
    /// Activation after each hidden layer.
    pub activation: Activation,
}

impl Mlp {
    /// An MLP with layer sizes `dims = [in, hidden..., out]`. `last_init` initialises the output layer
    /// (e.g. `Init::Orthogonal(0.01)` for a policy head).
    ///
    /// # Panics
    /// If `dims` has fewer than two entries.
    #[track_caller]
    pub fn new(
        store: &mut ParamStore,
        name: &str,
        dims: &[usize],
        activation: Activation,
        init: Init,
        last_init: Init,
        rng: &mut (impl Rng + ?Sized),
    ) -> Self {
        assert!(
            dims.len() >= 2,
            "Mlp::new: need at least [in, out], got {dims:?}"
        );
        let n = dims.len() - 1;
        let layers = (0..n)
            .map(|i| {
                let init = if i + 1 == n { last_init } else { init };
                Linear::new(
                    store,
                    &join(name, &(2 * i).to_string()),
                    dims[i],
                    dims[i + 1],
                    init,
                    rng,
                )
            })
            .collect();
        Self { layers, activation }
    }

    /// Input features.
    pub fn inp(&self) -> usize {
        self.layers[0].inp
    }

    /// Output features.
    pub fn out(&self) -> usize {
        self.layers[self.layers.len() - 1].out
    }

    /// `x: [..., in] → [..., out]`.
    pub fn forward(&self, g: &mut Graph, x: Var) -> Var {
        self.forward_with(g, x, |_, _, h| h)
    }

    /// `out(mlp(x))`: [`Mlp::forward`] followed by an output activation, fused into the last layer
    /// (the same values and gradients as applying [`Activation::apply`] to the output).
    pub fn forward_out(&self, g: &mut Graph, x: Var, out: Activation) -> Var {
        chain(
            g,
            x,
            &self.layers,
            self.activation,
            Some(out),
            |l, g, h, act| match act {
                Some(a) => l.forward_act(g, h, a),
                None => l.forward(g, h),
            },
            |_, _, h| h,
        )
    }

    /// As [`Mlp::forward`], with `hook(g, i, h)` applied to the output of hidden layer `i` after its
    /// activation (e.g. dropout).
    pub fn forward_with(
        &self,
        g: &mut Graph,
        x: Var,
        hook: impl FnMut(&mut Graph, usize, Var) -> Var,
    ) -> Var {
        chain(
            g,
            x,
            &self.layers,
            self.activation,
            None,
            |l, g, h, act| match act {
                Some(a) => l.forward_act(g, h, a),
                None => l.forward(g, h),
            },
            hook,
        )
    }

    /// As [`Mlp::forward`] with all parameters frozen.
    pub fn forward_frozen(&self, g: &mut Graph, x: Var) -> Var {
        chain(
            g,
            x,
            &self.layers,
            self.activation,
            None,
            |l, g, h, act| match act {
                Some(a) => l.forward_act_frozen(g, h, a),
                None => l.forward_frozen(g, h),
            },
            |_, _, h| h,
        )
    }
}

/// A GRU cell with PyTorch's `nn.GRUCell` equations, gate order (r, z, n) and parameter names
/// (`weight_ih [3H, in]`, `weight_hh [3H, H]`, `bias_ih [3H]`, `bias_hh [3H]`):
///
/// ```text
/// r = σ(W_ir x + b_ir + W_hr h + b_hr)
/// z = σ(W_iz x + b_iz + W_hz h + b_hz)
/// n = tanh(W_in x + b_in + r ⊙ (W_hn h + b_hn))
/// h' = (1 - z) ⊙ n + z ⊙ h
/// ```
#[derive(Clone, Debug)]
pub struct GruCell {
    /// `[3H, in]`
    pub weight_ih: ParamId,
    /// `[3H, H]`
    pub weight_hh: ParamId,
    /// `[3H]`
    pub bias_ih: ParamId,
    /// `[3H]`
    pub bias_hh: ParamId,
    /// Input features.
    pub inp: usize,
    /// Hidden size H.
    pub hidden: usize,
}

impl GruCell {
    /// A new cell initialised as PyTorch does: every parameter `U(±1/√H)`.
    pub fn new(
        store: &mut ParamStore,
        name: &str,
        inp: usize,
        hidden: usize,
        rng: &mut (impl Rng + ?Sized),
    ) -> Self {
        let k = 1.0 / (hidden as f32).sqrt();
        let h3 = 3 * hidden;
        Self {
            weight_ih: store.add(
                join(name, "weight_ih"),
                Tensor::uniform([h3, inp], -k, k, rng),
            ),
            weight_hh: store.add(
                join(name, "weight_hh"),
                Tensor::uniform([h3, hidden], -k, k, rng),
            ),
            bias_ih: store.add(join(name, "bias_ih"), Tensor::uniform([h3], -k, k, rng)),
            bias_hh: store.add(join(name, "bias_hh"), Tensor::uniform([h3], -k, k, rng)),
            inp,
            hidden,
        }
    }

    /// One step: `x: [B, in]`, `h: [B, H]` → `h': [B, H]`.
    ///
    /// # Panics
    /// If the shapes do not fit.
    #[track_caller]
    pub fn forward(&self, g: &mut Graph, x: Var, h: Var) -> Var {
        let (wi, wh) = (g.param(self.weight_ih), g.param(self.weight_hh));
        let (bi, bh) = (g.param(self.bias_ih), g.param(self.bias_hh));
        self.step(g, x, h, [wi, wh, bi, bh])
    }

    /// As [`GruCell::forward`] with frozen parameters.
    pub fn forward_frozen(&self, g: &mut Graph, x: Var, h: Var) -> Var {
        let (wi, wh) = (
            g.param_frozen(self.weight_ih),
            g.param_frozen(self.weight_hh),
        );
        let (bi, bh) = (g.param_frozen(self.bias_ih), g.param_frozen(self.bias_hh));
        self.step(g, x, h, [wi, wh, bi, bh])
    }

    fn step(&self, g: &mut Graph, x: Var, h: Var, [wi, wh, bi, bh]: [Var; 4]) -> Var {
        let gi = g.linear(x, wi, Some(bi));
        let gh = g.linear(h, wh, Some(bh));
        gru_gates(g, gi, gh, h, self.hidden)
    }

    /// Run a sequence with per-step episode resets (truncated BPTT over one window).
    ///
    /// `xs: [T·B, in]` (step-major: rows `t·B .. (t+1)·B` are step `t`), `h0: [B, H]` (a constant or a
    /// detached state: gradients stop at the window start), `resets: [T·B]` with 1 where an episode
    /// starts at that step (the hidden state is zeroed before the step) → (`outputs: [T·B, H]`,
    /// `h_last: [B, H]`).
    ///
    /// # Panics
    /// If the shapes do not fit.
    #[track_caller]
    pub fn run_sequence(
        &self,
        g: &mut Graph,
        xs: Var,
        h0: Var,
        resets: Option<&[f32]>,
        steps: usize,
    ) -> (Var, Var) {
        let sx = g.shape(xs);
        let b = g.shape(h0).rows();
        assert_eq!(
            sx.rows(),
            steps * b,
            "run_sequence: inputs {sx:?} are not [T·B, in] with T={steps}, B={b}"
        );
        if let Some(r) = resets {
            assert_eq!(
                r.len(),
                steps * b,
                "run_sequence: {} reset flags for T·B = {}",
                r.len(),
                steps * b
            );
        }
        let (wi, wh) = (g.param(self.weight_ih), g.param(self.weight_hh));
        let (bi, bh) = (g.param(self.bias_ih), g.param(self.bias_hh));
        let mut h = h0;
        let mut outs = Vec::with_capacity(steps);
        for t in 0..steps {
            if let Some(r) = resets {
                let flags = &r[t * b..(t + 1) * b];
                if flags.iter().any(|&f| f != 0.0) {
                    let keep = g.constant_with([b, 1], |m| {
                        for (k, &f) in m.iter_mut().zip(flags) {
                            *k = 1.0 - f;
                        }
                    });
                    h = g.mul(h, keep);
                }
            }
            let x = g.slice_rows(xs, t * b, b);
            h = self.step(g, x, h, [wi, wh, bi, bh]);
            outs.push(h);
        }
        let out = g.concat_rows(&outs);
        (out, h)
    }
}

/// Whether a [`Dropout`] layer drops.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DropoutMode {
    /// Identity: the deterministic pass.
    Off,
    /// Drop with probability p and scale survivors by 1/(1-p), with masks from the caller's RNG.
    Sample,
}

/// Inverted dropout with an explicit mode and a caller-supplied RNG (or explicit masks): it never
/// switches itself off, so MC dropout at inference is just `DropoutMode::Sample`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Dropout {
    /// Drop probability in [0, 1).
    pub p: f32,
}

impl Dropout {
    /// A dropout layer.
    ///
    /// # Panics
    /// If `p` is not in `[0, 1)`.
    #[track_caller]
    pub fn new(p: f32) -> Self {
        assert!(
            (0.0..1.0).contains(&p),
            "Dropout::new: p = {p} not in [0, 1)"
        );
        Self { p }
    }

    /// Apply dropout to `x` (any shape).
    pub fn forward(
        &self,
        g: &mut Graph,
        x: Var,
        mode: DropoutMode,
        rng: &mut (impl Rng + ?Sized),
    ) -> Var {
        if mode == DropoutMode::Off || self.p == 0.0 {
            return x;
        }
        let shape = g.shape(x);
        let p = self.p;
        let mask = g.constant_with(shape, |m| fill_mask(m, p, rng));
        g.mul(x, mask)
    }

    /// Apply an explicit mask (values 0 or 1/(1-p), e.g. from [`Dropout::sample_mask`]), which must have
    /// `x`'s shape or broadcast to it as in [`Graph::mul`].
    pub fn forward_mask(&self, g: &mut Graph, x: Var, mask: &Tensor) -> Var {
        let m = g.input(mask);
        g.mul(x, m)
    }

    /// A mask of the given shape: each element 0 with probability p, else 1/(1-p).
    pub fn sample_mask(&self, shape: impl Into<Shape>, rng: &mut (impl Rng + ?Sized)) -> Tensor {
        let mut t = Tensor::zeros(shape);
        fill_mask(t.data_mut(), self.p, rng);
        t
    }
}

/// Fill `m` with an inverted-dropout mask: 0 with probability `p`, else `1/(1-p)`.
///
/// Each element reads a 16-bit lane of the generator's 64-bit words (four elements per draw), so
/// the drop probability is `p` rounded to a multiple of 2⁻¹⁶ (for `p = 0.1`: 0.100006) and the kept
/// value is `1/(1 − that)`, keeping the mask's mean at exactly 1. At `(K, D) = (5, 8)` and 256 envs a
/// control step draws 5.2 M mask elements: one `f32` draw per element cost more than a third of the
/// step.
pub fn fill_mask(m: &mut [f32], p: f32, rng: &mut (impl Rng + ?Sized)) {
    const LANES: f32 = 65536.0;
    let threshold = (p * LANES).round().clamp(0.0, LANES) as u32;
    let keep = if threshold as f32 >= LANES {
        0.0
    } else {
        LANES / (LANES - threshold as f32)
    };
    let value = |lane: u64| {
        if ((lane & 0xffff) as u32) < threshold {
            0.0
        } else {
            keep
        }
    };
    let mut chunks = m.chunks_exact_mut(4);
    for c in &mut chunks {
        let w = rng.next_u64();
        c[0] = value(w);
        c[1] = value(w >> 16);
        c[2] = value(w >> 32);
        c[3] = value(w >> 48);
    }
    let rest = chunks.into_remainder();
    if !rest.is_empty() {
        let w = rng.next_u64();
        for (i, v) in rest.iter_mut().enumerate() {
            *v = value(w >> (16 * i));
        }
    }
}

/// K linear layers with stacked weights `[K, out, in]` and biases `[K, out]`: all members run in one op.
#[derive(Clone, Debug)]
pub struct EnsembleLinear {
    /// `[K, out, in]`
    pub weight: ParamId,
    /// `[K, out]`
    pub bias: ParamId,
    /// Members K.
    pub members: usize,
    /// Input features.
    pub inp: usize,
    /// Output features.
    pub out: usize,
}

impl EnsembleLinear {
    /// K independently initialised members under `{name}.weight` / `{name}.bias`.
    pub fn new(
        store: &mut ParamStore,
        name: &str,
        members: usize,
        inp: usize,
        out: usize,
        init: Init,
        rng: &mut (impl Rng + ?Sized),
    ) -> Self {
        let mut w = Vec::with_capacity(members * out * inp);
        let mut b = Vec::with_capacity(members * out);
        for _ in 0..members {
            let (wk, bk) = init.weight_and_bias(out, inp, rng);
            w.extend_from_slice(wk.data());
            b.extend_from_slice(bk.data());
        }
        let weight = store.add(
            join(name, "weight"),
            Tensor::from_vec(w, [members, out, inp]),
        );
        let bias = store.add(join(name, "bias"), Tensor::from_vec(b, [members, out]));
        Self {
            weight,
            bias,
            members,
            inp,
            out,
        }
    }

    /// `x: [K, B, in]` (or `[B, in]` shared by all members) → `[K, B, out]`.
    ///
    /// # Panics
    /// If the shapes do not fit.
    #[track_caller]
    pub fn forward(&self, g: &mut Graph, x: Var) -> Var {
        let w = g.param(self.weight);
        let b = g.param(self.bias);
        g.ensemble_linear(x, w, Some(b))
    }
}

/// K MLPs with stacked weights: every layer is one [`EnsembleLinear`] op.
#[derive(Clone, Debug)]
pub struct EnsembleMlp {
    /// The layers, first to last.
    pub layers: Vec<EnsembleLinear>,
    /// Activation after each hidden layer.
    pub activation: Activation,
}

impl EnsembleMlp {
    /// K MLPs with layer sizes `dims = [in, hidden..., out]`, named `{name}.0`, `{name}.2`, ...
    ///
    /// # Panics
    /// If `dims` has fewer than two entries.
    #[track_caller]
    pub fn new(
        store: &mut ParamStore,
        name: &str,
        members: usize,
        dims: &[usize],
        activation: Activation,
        init: Init,
        rng: &mut (impl Rng + ?Sized),
    ) -> Self {
        assert!(
            dims.len() >= 2,
            "EnsembleMlp::new: need at least [in, out], got {dims:?}"
        );
        let layers = (0..dims.len() - 1)
            .map(|i| {
                EnsembleLinear::new(
                    store,
                    &join(name, &(2 * i).to_string()),
                    members,
                    dims[i],
                    dims[i + 1],
                    init,
                    rng,
                )
            })
            .collect();
        Self { layers, activation }
    }

    /// Members K.
    pub fn members(&self) -> usize {
        self.layers[0].members
    }

    /// `x: [K, B, in]` or `[B, in]` → `[K, B, out]`, with `hook(g, i, h)` after each hidden activation
    /// (e.g. dropout).
    pub fn forward_with(
        &self,
        g: &mut Graph,
        x: Var,
        hook: impl FnMut(&mut Graph, usize, Var) -> Var,
    ) -> Var {
        chain(
            g,
            x,
            &self.layers,
            self.activation,
            None,
            |l, g, h, act| {
                let y = l.forward(g, h);
                act.map_or(y, |a| a.apply(g, y))
            },
            hook,
        )
    }

    /// `x: [K, B, in]` or `[B, in]` → `[K, B, out]`.
    pub fn forward(&self, g: &mut Graph, x: Var) -> Var {
        self.forward_with(g, x, |_, _, h| h)
    }
}

/// The GRU gates of one step (PyTorch's `nn.GRUCell` order r, z, n) on the input and hidden
/// projections `gi = W_ih x + b_ih`, `gh = W_hh h + b_hh` (both `[B, 3H]`): `h' = n + z ⊙ (h − n)`
/// with `r = σ(gi_r + gh_r)`, `z = σ(gi_z + gh_z)`, `n = tanh(gi_n + r ⊙ gh_n)`. [`GruCell`] and
/// ensembles that compute the projections their own way (stacked member weights) share it.
pub fn gru_gates(g: &mut Graph, gi: Var, gh: Var, h: Var, hidden: usize) -> Var {
    let hs = hidden;
    let (ir, iz, inn) = (
        g.slice(gi, 0, hs),
        g.slice(gi, hs, hs),
        g.slice(gi, 2 * hs, hs),
    );
    let (hr, hz, hn) = (
        g.slice(gh, 0, hs),
        g.slice(gh, hs, hs),
        g.slice(gh, 2 * hs, hs),
    );
    let r = g.add(ir, hr);
    let r = g.sigmoid(r);
    let z = g.add(iz, hz);
    let z = g.sigmoid(z);
    let rn = g.mul(r, hn);
    let n = g.add(inn, rn);
    let n = g.tanh(n);
    let d = g.sub(h, n);
    let zd = g.mul(z, d);
    g.add(n, zd)
}
