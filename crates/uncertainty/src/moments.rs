//! The combination of `M` stochastic passes into one prediction (eq. 2–3).
//!
//! For passes `m = 1..M` with means `ŷ_m` and data variances `σ²_m = e^{s_m}` (eq. 2):
//!
//! ```text
//! mean       = 1/M Σ_m ŷ_m
//! epistemic  = 1/M Σ_m (ŷ_m − mean)²     model uncertainty, Var_m(ŷ_m)
//! aleatoric  = 1/M Σ_m σ²_m               data uncertainty
//! total      = epistemic + aleatoric       eq. 3
//! ```
//!
//! Eq. 3 writes the model term as `1/M Σ ŷ_m² − (1/M Σ ŷ_m)²`; evaluated like that in f32 it cancels
//! catastrophically when the mean is large against the spread (a height of 10 m with a spread of 1 cm
//! gives garbage or a negative variance). [`combine`] uses the two-pass form above (the same number in
//! exact arithmetic) and [`Welford`] the streaming update, both stable. The variance is the population
//! (1/M) variance, as in eq. 3.

use wary_nn::Tensor;

use crate::nll::{ClampKind, LogVarRange};

/// A prediction with its uncertainty, per sample and output: every field is `[B, O]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Prediction {
    /// Mean over the passes.
    pub mean: Tensor,
    /// Model (epistemic) variance `Var_m(ŷ_m)`.
    pub epistemic: Tensor,
    /// Data (aleatoric) variance `mean_m(σ²_m)` (zero for a model without a variance head).
    pub aleatoric: Tensor,
    /// Total variance, `epistemic + aleatoric` (eq. 3).
    pub total: Tensor,
}

impl Prediction {
    /// An all-zero prediction of `[batch, outputs]`, to be filled by [`combine_into`].
    pub fn zeros(batch: usize, outputs: usize) -> Self {
        let z = Tensor::zeros([batch, outputs]);
        Self {
            mean: z.clone(),
            epistemic: z.clone(),
            aleatoric: z.clone(),
            total: z,
        }
    }

    /// Batch size B.
    pub fn batch(&self) -> usize {
        self.mean.rows()
    }

    /// Outputs O.
    pub fn outputs(&self) -> usize {
        self.mean.cols()
    }

    /// Multiply the variances (epistemic, aleatoric and total) by `c`: a post-hoc variance scale
    /// such as [`crate::calibration::fit_variance_scale`] finds. The mean is unchanged.
    pub fn scale_variance(&mut self, c: f32) {
        for t in [&mut self.epistemic, &mut self.aleatoric, &mut self.total] {
            t.data_mut().iter_mut().for_each(|v| *v *= c);
        }
    }

    /// `√total` per element.
    pub fn total_std(&self) -> Vec<f32> {
        self.total.data().iter().map(|v| v.sqrt()).collect()
    }

    /// `√epistemic` per element.
    pub fn epistemic_std(&self) -> Vec<f32> {
        self.epistemic.data().iter().map(|v| v.sqrt()).collect()
    }

    /// `√aleatoric` per element.
    pub fn aleatoric_std(&self) -> Vec<f32> {
        self.aleatoric.data().iter().map(|v| v.sqrt()).collect()
    }
}

/// Where the passes' values are in a buffer: `M` passes, each `[B, W]` row-major, with the means in
/// columns `0..O` and, for a heteroscedastic model, `s = log σ²` in columns `O..2·O` (`W = 2·O`);
/// otherwise `W = O`. This is the layout of an ensemble forward `[K, D·B, W]` over the pass-major
/// tiled batch of [`crate::mc_dropout::tile_passes`]: pass `m = k·D + d`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PassLayout {
    /// Passes M = K·D.
    pub passes: usize,
    /// Batch B.
    pub batch: usize,
    /// Outputs O.
    pub outputs: usize,
    /// The clamp of the log-variance columns, or `None` when there are none (`W = O`).
    pub log_var: Option<LogVarRange>,
}

impl PassLayout {
    /// Row width W.
    pub fn width(&self) -> usize {
        if self.log_var.is_some() {
            2 * self.outputs
        } else {
            self.outputs
        }
    }

    /// Number of values `M·B·W`.
    pub fn len(&self) -> usize {
        self.passes * self.batch * self.width()
    }

    /// True when there are no values.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Combine `M` passes (eq. 2–3) into a new [`Prediction`]; see [`combine_into`].
///
/// # Panics
/// As [`combine_into`].
#[track_caller]
pub fn combine(values: &[f32], layout: PassLayout) -> Prediction {
    let mut p = Prediction::zeros(layout.batch, layout.outputs);
    combine_into(values, layout, &mut p);
    p
}

/// Combine `M` passes laid out as `layout` into `out` (no allocation): two-pass mean and population
/// variance of the means (epistemic; exactly zero when all passes agree), mean of `e^{clamp(s)}` (aleatoric), and their sum (eq. 3).
///
/// # Panics
/// If `values.len()` is not `M·B·W`, `M` is zero, or `out` is not `[B, O]`.
#[track_caller]
pub fn combine_into(values: &[f32], layout: PassLayout, out: &mut Prediction) {
    let PassLayout {
        passes: m,
        batch: b,
        outputs: o,
        log_var,
    } = layout;
    let w = layout.width();
    assert!(m > 0, "combine: need at least one pass");
    assert_eq!(
        values.len(),
        layout.len(),
        "combine: {} values for M={m} passes × B={b} × W={w}",
        values.len()
    );
    assert!(
        out.mean.dims() == [b, o],
        "combine: output prediction is {:?}, expected [{b}, {o}]",
        out.mean.dims()
    );
    let inv_m = 1.0 / m as f32;
    let bw = b * w;
    // Row by row: the M passes of one batch row (M·W values) stay in cache across the three
    // sweeps below, so the buffer is read from memory once, not three times. Per element the sums
    // run over the passes in order, as a pass-by-pass sweep would.
    let pass_rows = |i: usize| values.chunks_exact(bw).map(move |p| &p[i * w..(i + 1) * w]);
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
        .zip(total.data_mut().chunks_exact_mut(o))
        .enumerate();
    for (i, (((mean, epi), ale), tot)) in rows {
        // mean, accumulated as offsets from the first pass (mean = ŷ_1 + 1/M Σ (ŷ_m − ŷ_1)), so that
        // identical passes give exactly their value and, below, exactly zero variance
        let first = &values[i * w..i * w + o];
        mean.fill(0.0);
        for row in pass_rows(i).skip(1) {
            for ((a, &y), &y0) in mean.iter_mut().zip(&row[..o]).zip(first) {
                *a += y - y0;
            }
        }
        for (a, &y0) in mean.iter_mut().zip(first) {
            *a = y0 + *a * inv_m;
        }
        // epistemic = mean of squared deviations from the mean (never E[y²] − E[y]²)
        epi.fill(0.0);
        if m > 1 {
            for row in pass_rows(i) {
                for ((a, &y), &mu) in epi.iter_mut().zip(&row[..o]).zip(&*mean) {
                    let d = y - mu;
                    *a += d * d;
                }
            }
            epi.iter_mut().for_each(|v| *v *= inv_m);
        }
        // aleatoric = mean_m σ²_m
        ale.fill(0.0);
        if let Some(range) = log_var {
            // the clamp kind is decided once, outside the loops, so the hard-clamp loop vectorises
            match range.kind {
                ClampKind::Hard => {
                    let (lo, hi) = (range.min, range.max);
                    accumulate_variance(pass_rows(i), o, ale, |s| s.clamp(lo, hi).exp());
                }
                ClampKind::Soft => {
                    accumulate_variance(pass_rows(i), o, ale, |s| range.variance(s));
                }
            }
            ale.iter_mut().for_each(|v| *v *= inv_m);
        }
        // eq. 3: total = epistemic + aleatoric
        for ((t, &e), &a) in tot.iter_mut().zip(&*epi).zip(&*ale) {
            *t = e + a;
        }
    }
}

/// `ale[o] += var(s[m, o])` over the passes' rows of one batch row.
#[inline(always)]
fn accumulate_variance<'a>(
    rows: impl Iterator<Item = &'a [f32]>,
    o: usize,
    ale: &mut [f32],
    var: impl Fn(f32) -> f32,
) {
    for row in rows {
        for (a, &s) in ale.iter_mut().zip(&row[o..]) {
            *a += var(s);
        }
    }
}

/// Streaming mean and population variance of vectors arriving one pass at a time (Welford 1962), for
/// when the passes cannot be held together (e.g. a loop over members with a recurrent state).
#[derive(Clone, Debug, PartialEq)]
pub struct Welford {
    n: usize,
    mean: Vec<f32>,
    m2: Vec<f32>,
}

impl Welford {
    /// An empty accumulator for vectors of `len` values.
    pub fn new(len: usize) -> Self {
        Self {
            n: 0,
            mean: vec![0.0; len],
            m2: vec![0.0; len],
        }
    }

    /// Forget all passes (keeps the buffers).
    pub fn clear(&mut self) {
        self.n = 0;
        self.mean.fill(0.0);
        self.m2.fill(0.0);
    }

    /// Add one pass.
    ///
    /// # Panics
    /// If `x` does not have the accumulator's length.
    #[track_caller]
    pub fn push(&mut self, x: &[f32]) {
        assert_eq!(
            x.len(),
            self.mean.len(),
            "Welford::push: {} values into an accumulator of {}",
            x.len(),
            self.mean.len()
        );
        self.n += 1;
        let inv_n = 1.0 / self.n as f32;
        for ((mu, m2), &v) in self.mean.iter_mut().zip(&mut self.m2).zip(x) {
            let d = v - *mu;
            *mu += d * inv_n;
            *m2 += d * (v - *mu);
        }
    }

    /// Passes seen.
    pub fn count(&self) -> usize {
        self.n
    }

    /// The running mean.
    pub fn mean(&self) -> &[f32] {
        &self.mean
    }

    /// The population variance (1/n), written into `out`; zeros before any pass.
    ///
    /// # Panics
    /// If `out` does not have the accumulator's length.
    #[track_caller]
    pub fn variance_into(&self, out: &mut [f32]) {
        assert_eq!(
            out.len(),
            self.m2.len(),
            "Welford::variance_into: output of {} for {} values",
            out.len(),
            self.m2.len()
        );
        let inv = if self.n == 0 {
            0.0
        } else {
            1.0 / self.n as f32
        };
        for (o, &m2) in out.iter_mut().zip(&self.m2) {
            *o = m2 * inv;
        }
    }

    /// The population variance (1/n).
    pub fn variance(&self) -> Vec<f32> {
        let mut v = vec![0.0; self.m2.len()];
        self.variance_into(&mut v);
        v
    }
}
