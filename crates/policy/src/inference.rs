//! One student control step: the recurrent state of every env and member, the inference modes, the
//! batched `M`-pass forward without allocation after warm-up, and the naive loop of `M` forwards it is
//! checked and benchmarked against.

use rand::Rng;
use wary_nn::kernels::gemm;
use wary_nn::layers::fill_mask;
use wary_nn::{Par, Tape, Tensor};
use wary_uncertainty::{PassLayout, Prediction, combine_into};

use crate::error::{Error, Result};
use crate::obs::{ACTION_DIM, FEET, HEIGHTS_DIM, PROPRIO_DIM};
use crate::student::{Dropout, PassMasks, Student, tile_indices};

/// How many stochastic passes a control step runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InferenceMode {
    /// Dropout off, one pass per member: `M = K` (the variance input is then the ensemble's
    /// disagreement plus the mean data variance of the K members).
    Deterministic,
    /// `D` MC-dropout passes per member: `M = K·D`.
    Stochastic {
        /// Passes per member D.
        passes: usize,
    },
}

impl InferenceMode {
    /// `Stochastic` with the config's `dropout_passes` (the default mode of a control step).
    pub fn configured(student: &Student) -> Self {
        InferenceMode::Stochastic {
            passes: student.config().dropout_passes,
        }
    }

    /// Passes per member D (1 when deterministic).
    pub fn passes(self) -> usize {
        match self {
            InferenceMode::Deterministic => 1,
            InferenceMode::Stochastic { passes } => passes.max(1),
        }
    }
}

/// The GRU states of every member for every env, `[K, N, H]`, zero at the start of an episode.
#[derive(Clone, Debug, PartialEq)]
pub struct StudentState {
    h: Tensor,
}

impl StudentState {
    /// Zero states for `num_envs` envs of `student`.
    pub fn new(student: &Student, num_envs: usize) -> Self {
        Self {
            h: Tensor::zeros([student.members(), num_envs, student.hidden()]),
        }
    }

    /// Number of envs N.
    pub fn num_envs(&self) -> usize {
        self.h.dims()[1]
    }

    /// The states `[K, N, H]`.
    pub fn hidden(&self) -> &Tensor {
        &self.h
    }

    /// The states, mutable.
    pub fn hidden_mut(&mut self) -> &mut Tensor {
        &mut self.h
    }

    /// Zero the states of the envs whose `env_mask` entry is true (their episode ended).
    ///
    /// # Panics
    /// If `env_mask.len()` is not N.
    #[track_caller]
    pub fn reset(&mut self, env_mask: &[bool]) {
        let [k, n, h] = [self.h.dims()[0], self.h.dims()[1], self.h.dims()[2]];
        assert_eq!(
            env_mask.len(),
            n,
            "StudentState::reset: {} flags for {n} envs",
            env_mask.len()
        );
        let d = self.h.data_mut();
        for m in 0..k {
            for (e, _) in env_mask.iter().enumerate().filter(|(_, r)| **r) {
                d[(m * n + e) * h..(m * n + e + 1) * h].fill(0.0);
            }
        }
    }

    /// Zero every state.
    pub fn reset_all(&mut self) {
        self.h.data_mut().fill(0.0);
    }
}

/// What a control step produces, per env (row-major, `N` rows).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StepOutput {
    /// Actions `[N, 16]`.
    pub actions: Vec<f32>,
    /// Mean belief `[N, 4·extero_out]`.
    pub belief_mean: Vec<f32>,
    /// Mean height reconstruction `[N, 208]`.
    pub heights_mean: Vec<f32>,
    /// Per-point total variance of the height reconstruction (eq. 3), `[N, 208]`.
    pub total_variance: Vec<f32>,
}

/// Dropout masks of one control step in reused buffers, `[K, D, N, width]` each.
#[derive(Clone, Debug, Default)]
pub struct MaskBuffers {
    /// The belief head's.
    pub belief: Vec<f32>,
    /// The height decoder's.
    pub heights: Vec<f32>,
}

impl MaskBuffers {
    /// Sample masks for `(K, D, N)` from `rng` (resizing only when the size grows).
    pub fn sample(
        &mut self,
        student: &Student,
        passes: usize,
        batch: usize,
        rng: &mut (impl Rng + ?Sized),
    ) {
        let c = student.config();
        let n = c.members * passes * batch;
        let p = c.dropout;
        self.belief.resize(n * c.belief_hidden, 0.0);
        self.heights.resize(n * c.decoder_hidden, 0.0);
        fill_mask(&mut self.belief, p, rng);
        fill_mask(&mut self.heights, p, rng);
    }

    /// The masks as [`PassMasks`].
    pub fn as_masks(&self) -> PassMasks<'_> {
        PassMasks {
            belief: &self.belief,
            heights: &self.heights,
            privileged: None,
        }
    }
}

/// The batched control step: all `M = K·D` passes as one computation (one product per layer over the
/// stacked member weights, the extero encoder once, each member's GRU once, masks applied as
/// multiplies), with every buffer reused: after the first step at a given `(N, mode)` it allocates
/// nothing (`tests/alloc.rs`).
#[derive(Default)]
pub struct StudentInference {
    tape: Tape,
    masks: MaskBuffers,
    tile: Vec<usize>,
    pred: Option<Prediction>,
    out: StepOutput,
    threads: usize,
}

fn check_inputs(student: &Student, proprio: &[f32], heights: &[f32], n: usize) -> Result<()> {
    let hi = student.config().height_input();
    assert!(
        proprio.len() == n * PROPRIO_DIM && heights.len() == n * hi,
        "student step: proprio of {} and heights of {} values for {n} envs × ({PROPRIO_DIM}, {hi})",
        proprio.len(),
        heights.len()
    );
    for (what, data, dim) in [("proprio", proprio, PROPRIO_DIM), ("heights", heights, hi)] {
        if let Some(i) = data.iter().position(|v| !v.is_finite()) {
            return Err(Error::NonFinite {
                what: what.into(),
                env: i / dim,
            });
        }
    }
    Ok(())
}

impl StudentInference {
    /// An empty workspace (buffers grow on the first step).
    pub fn new() -> Self {
        Self::default()
    }

    /// Run the step's matrix products on `threads` threads (rayon; `0` or `1`: this thread only, the
    /// default). Results agree with one thread to rounding, not bit for bit.
    pub fn set_threads(&mut self, threads: usize) {
        self.threads = threads;
    }

    /// One control step for the `N` envs of `state`: `proprio: [N, 133]`, `heights: [N, 208]` (noisy;
    /// `[N, 416]` = `[h~ | mask]` for a student with `missing_input`);
    /// masks for `mode` are sampled from `rng` into reused buffers. Updates `state`.
    ///
    /// # Errors
    /// [`Error::NonFinite`] naming the group and env of a NaN/Inf observation (nothing is updated).
    ///
    /// # Panics
    /// If the slices do not have `N` rows.
    #[track_caller]
    pub fn step(
        &mut self,
        student: &Student,
        state: &mut StudentState,
        proprio: &[f32],
        heights: &[f32],
        mode: InferenceMode,
        rng: &mut (impl Rng + ?Sized),
    ) -> Result<&StepOutput> {
        let n = state.num_envs();
        check_inputs(student, proprio, heights, n)?;
        let d = mode.passes();
        let mut masks = std::mem::take(&mut self.masks);
        match mode {
            InferenceMode::Deterministic => {
                self.run(student, state, proprio, heights, 1, Dropout::Off)
            }
            InferenceMode::Stochastic { .. } => {
                masks.sample(student, d, n, rng);
                self.run(
                    student,
                    state,
                    proprio,
                    heights,
                    d,
                    Dropout::Given(masks.as_masks()),
                )
            }
        }
        self.masks = masks;
        Ok(&self.out)
    }

    /// As [`StudentInference::step`] with the caller's masks (`[K, D, N, width]`, e.g. shared with
    /// [`naive_step`]).
    ///
    /// # Errors
    /// As [`StudentInference::step`].
    ///
    /// # Panics
    /// If the slices or masks do not have the sizes of `(K, passes, N)`.
    #[track_caller]
    pub fn step_with_masks(
        &mut self,
        student: &Student,
        state: &mut StudentState,
        proprio: &[f32],
        heights: &[f32],
        passes: usize,
        masks: PassMasks<'_>,
    ) -> Result<&StepOutput> {
        check_inputs(student, proprio, heights, state.num_envs())?;
        self.run(
            student,
            state,
            proprio,
            heights,
            passes,
            Dropout::Given(masks),
        );
        Ok(&self.out)
    }

    /// The masks of the last [`StudentInference::step`].
    pub fn last_masks(&self) -> &MaskBuffers {
        &self.masks
    }

    /// The output of the last step.
    pub fn output(&self) -> &StepOutput {
        &self.out
    }

    /// The eq. 3 combination of the last step (mean, epistemic, aleatoric and total, `[N, 208]`).
    pub fn prediction(&self) -> Option<&Prediction> {
        self.pred.as_ref()
    }

    /// How many times the tape had to grow a buffer (constant once warm).
    pub fn grow_count(&self) -> u64 {
        self.tape.grow_count()
    }

    fn run(
        &mut self,
        student: &Student,
        state: &mut StudentState,
        proprio: &[f32],
        heights: &[f32],
        passes: usize,
        mut dropout: Dropout<'_>,
    ) {
        let n = state.num_envs();
        let (k, h, bd) = (
            student.members(),
            student.hidden(),
            student.config().belief_dim(),
        );
        if passes > 1 && self.tile.len() != k * passes * n {
            tile_indices(k, passes, n, &mut self.tile);
        }
        if self.pred.as_ref().map(Prediction::batch) != Some(n) {
            self.pred = Some(Prediction::zeros(n, HEIGHTS_DIM));
        }
        let Some(pred) = self.pred.as_mut() else {
            unreachable!("set above")
        };
        let out = &mut self.out;
        out.actions.resize(n * ACTION_DIM, 0.0);
        out.belief_mean.resize(n * bd, 0.0);
        out.heights_mean.resize(n * HEIGHTS_DIM, 0.0);
        out.total_variance.resize(n * HEIGHTS_DIM, 0.0);
        let mut g = self.tape.no_grad(student.params());
        g.set_par(crate::par(self.threads));
        let op = g.input_slice(proprio, [n, PROPRIO_DIM]);
        let ht = g.input_slice(heights, [n, student.config().height_input()]);
        let h0 = g.input_slice(state.h.data(), [k, n, h]);
        let bv = student.belief_step(&mut g, op, ht, h0, passes, &mut dropout, &self.tile, false);
        let var = student.variance_input(&mut g, &bv, pred);
        let a = student.act(&mut g, op, bv.belief_mean, var);
        out.actions.copy_from_slice(g.value(a));
        out.belief_mean.copy_from_slice(g.value(bv.belief_mean));
        out.heights_mean.copy_from_slice(pred.mean.data());
        out.total_variance.copy_from_slice(pred.total.data());
        state.h.data_mut().copy_from_slice(g.value(bv.hidden));
    }
}

// ----- the naive loop ---------------------------------------------------------------------------

/// `y[rows, out] = x[rows, in] · w[out, in]ᵀ + b` on slices.
fn linear(x: &[f32], rows: usize, w: &[f32], b: &[f32], inp: usize, out: usize) -> Vec<f32> {
    let mut y = vec![0.0; rows * out];
    gemm(&mut y, x, w, rows, inp, out, false, true, false, Par::Seq);
    for r in y.chunks_exact_mut(out) {
        r.iter_mut().zip(b).for_each(|(v, b)| *v += b);
    }
    y
}

fn elu(v: &mut [f32]) {
    v.iter_mut()
        .for_each(|x| *x = if *x > 0.0 { *x } else { x.exp_m1() });
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// Member `k`'s slice of a stacked parameter.
fn member<'a>(student: &'a Student, name: &str, k: usize) -> &'a [f32] {
    let t = student.params().get(
        student
            .params()
            .id(name)
            .unwrap_or_else(|| panic!("naive_step: no parameter `{name}`")),
    );
    let per = t.numel() / t.dims()[0];
    &t.data()[k * per..(k + 1) * per]
}

fn mlp(student: &Student, prefix: &str, layers: usize, x: &[f32], rows: usize) -> Vec<f32> {
    let mut h = x.to_vec();
    for l in 0..layers {
        let w = student.params().get(
            student
                .params()
                .id(&format!("{prefix}.{}.weight", 2 * l))
                .expect("layer"),
        );
        let b = student.params().get(
            student
                .params()
                .id(&format!("{prefix}.{}.bias", 2 * l))
                .expect("layer"),
        );
        let (out, inp) = (w.dims()[0], w.dims()[1]);
        h = linear(&h, rows, w.data(), b.data(), inp, out);
        if l + 1 < layers {
            elu(&mut h);
        }
    }
    h
}

/// The naive control step: a loop over the K members (each GRU once) and, per member, D full head
/// and decoder forwards, one pass at a time, written directly on slices (no graph): the design of the
/// PyTorch anchor's `NaiveStudent`. `masks` as for [`StudentInference::step_with_masks`] (`None`:
/// dropout off, `passes` must be 1). The reference of the batched step's equality test and its
/// baseline in the `ensemble_inference` bench. Allocates freely. ELU activations only.
///
/// # Panics
/// If the sizes do not fit, or the student's activation is not ELU.
#[track_caller]
pub fn naive_step(
    student: &Student,
    state: &mut StudentState,
    proprio: &[f32],
    heights: &[f32],
    passes: usize,
    masks: Option<PassMasks<'_>>,
) -> StepOutput {
    let c = student.config();
    assert_eq!(
        c.activation,
        wary_nn::Activation::Elu,
        "naive_step: ELU students only"
    );
    assert!(
        masks.is_some() || passes == 1,
        "naive_step: no masks for D = {passes}"
    );
    let n = state.num_envs();
    let (k, hs, bd) = (c.members, c.gru_hidden, c.belief_dim());
    let (bh, dh) = (c.belief_hidden, c.decoder_hidden);
    let ext_layers = c.extero_hidden.len() + 1;
    // the per-foot rows of the encoder: 52 heights, then their 52 mask values if read
    let per_foot = c.extero_input();
    let ppf = HEIGHTS_DIM / FEET;
    let mut rows = Vec::with_capacity(FEET * n * per_foot);
    for e in 0..n {
        let row = &heights[e * c.height_input()..(e + 1) * c.height_input()];
        for f in 0..FEET {
            rows.extend_from_slice(&row[f * ppf..(f + 1) * ppf]);
            if c.missing_input {
                rows.extend_from_slice(&row[HEIGHTS_DIM + f * ppf..HEIGHTS_DIM + (f + 1) * ppf]);
            }
        }
    }
    let le = mlp(student, "extero", ext_layers, &rows, FEET * n);
    let gin = c.gru_input();
    let mut x = vec![0.0; n * gin];
    for e in 0..n {
        x[e * gin..e * gin + PROPRIO_DIM]
            .copy_from_slice(&proprio[e * PROPRIO_DIM..(e + 1) * PROPRIO_DIM]);
        x[e * gin + PROPRIO_DIM..(e + 1) * gin].copy_from_slice(&le[e * bd..(e + 1) * bd]);
    }
    let m_total = k * passes;
    let mut bsum = vec![0.0f32; n * bd];
    let mut dec_passes = Vec::with_capacity(m_total * n * 2 * HEIGHTS_DIM);
    for m in 0..k {
        let h_old = state.h.data()[m * n * hs..(m + 1) * n * hs].to_vec();
        let gi = linear(
            &x,
            n,
            member(student, "belief.gru.weight_ih", m),
            member(student, "belief.gru.bias_ih", m),
            gin,
            3 * hs,
        );
        let gh = linear(
            &h_old,
            n,
            member(student, "belief.gru.weight_hh", m),
            member(student, "belief.gru.bias_hh", m),
            hs,
            3 * hs,
        );
        let mut hn = vec![0.0; n * hs];
        for e in 0..n {
            for j in 0..hs {
                let (i3, o) = (e * 3 * hs, e * hs + j);
                let r = sigmoid(gi[i3 + j] + gh[i3 + j]);
                let z = sigmoid(gi[i3 + hs + j] + gh[i3 + hs + j]);
                let nn = (gi[i3 + 2 * hs + j] + r * gh[i3 + 2 * hs + j]).tanh();
                hn[o] = nn + z * (h_old[o] - nn);
            }
        }
        let mut gate = linear(
            &hn,
            n,
            member(student, "belief.gate.weight", m),
            member(student, "belief.gate.bias", m),
            hs,
            bd,
        );
        gate.iter_mut().for_each(|v| *v = sigmoid(*v));
        for d in 0..passes {
            // belief head, in full for every pass
            let mut u = linear(
                &hn,
                n,
                member(student, "belief.head.0.weight", m),
                member(student, "belief.head.0.bias", m),
                hs,
                bh,
            );
            elu(&mut u);
            if let Some(mk) = masks {
                let off = (m * passes + d) * n * bh;
                u.iter_mut()
                    .zip(&mk.belief[off..off + n * bh])
                    .for_each(|(v, s)| *v *= s);
            }
            let head = linear(
                &u,
                n,
                member(student, "belief.head.2.weight", m),
                member(student, "belief.head.2.bias", m),
                bh,
                bd,
            );
            for i in 0..n * bd {
                bsum[i] += head[i] + gate[i] * le[i];
            }
            let mut t = linear(
                &hn,
                n,
                member(student, "decoder.heights.0.weight", m),
                member(student, "decoder.heights.0.bias", m),
                hs,
                dh,
            );
            elu(&mut t);
            if let Some(mk) = masks {
                let off = (m * passes + d) * n * dh;
                t.iter_mut()
                    .zip(&mk.heights[off..off + n * dh])
                    .for_each(|(v, s)| *v *= s);
            }
            dec_passes.extend(linear(
                &t,
                n,
                member(student, "decoder.heights.2.weight", m),
                member(student, "decoder.heights.2.bias", m),
                dh,
                2 * HEIGHTS_DIM,
            ));
        }
        state.h.data_mut()[m * n * hs..(m + 1) * n * hs].copy_from_slice(&hn);
    }
    let belief_mean: Vec<f32> = bsum.iter().map(|v| v / m_total as f32).collect();
    let mut pred = Prediction::zeros(n, HEIGHTS_DIM);
    combine_into(
        &dec_passes,
        PassLayout {
            passes: m_total,
            batch: n,
            outputs: HEIGHTS_DIM,
            log_var: Some(c.log_var),
        },
        &mut pred,
    );
    if c.variance_scale != 1.0 {
        pred.scale_variance(c.variance_scale);
    }
    let ain = c.action_input();
    let mut ax = vec![0.0; n * ain];
    for e in 0..n {
        let row = &mut ax[e * ain..(e + 1) * ain];
        row[..PROPRIO_DIM].copy_from_slice(&proprio[e * PROPRIO_DIM..(e + 1) * PROPRIO_DIM]);
        row[PROPRIO_DIM..PROPRIO_DIM + bd].copy_from_slice(&belief_mean[e * bd..(e + 1) * bd]);
        if c.variance_input {
            let var = &mut row[PROPRIO_DIM + bd..];
            var.copy_from_slice(&pred.total.data()[e * HEIGHTS_DIM..(e + 1) * HEIGHTS_DIM]);
            c.variance_encoding.encode_slice(var);
        }
    }
    let actions = mlp(student, "action", c.action_hidden.len() + 1, &ax, n);
    StepOutput {
        actions,
        belief_mean,
        heights_mean: pred.mean.data().to_vec(),
        total_variance: pred.total.data().to_vec(),
    }
}
