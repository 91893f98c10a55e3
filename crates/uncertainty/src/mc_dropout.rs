//! Monte Carlo dropout (Gal & Ghahramani 2016) as one batched pass.
//!
//! `D` stochastic passes over a batch `x: [B, in]` are run as a single forward over the tiled batch
//! `[D·B, in]` ([`tile_passes`]: row `d·B + j` is sample `j` of pass `d`), with an independent dropout
//! mask for every row, so a pass costs one matrix product per layer instead of `D`. The output rows
//! keep that pass-major layout, which is what [`crate::moments::combine`] reads.
//!
//! Dropout is applied by the model through a [`PassDropout`] handed to its forward:
//!
//! - [`PassDropout::off`]: the deterministic pass (training without dropout, or a single pass);
//! - [`PassDropout::sample`]: a fresh seeded mask per row and call (MC dropout over i.i.d. inputs,
//!   and dropout during training; what PyTorch's `nn.Dropout` does to a batch);
//! - [`PassDropout::per_pass`]: one mask per pass, shared by the `B` samples of that pass, so each pass
//!   is one sub-network evaluated on the whole batch (a function-space sample: smooth curves over a
//!   1-D grid; the per-sample marginals are the same as with [`PassDropout::sample`]);
//! - [`PassDropout::variational`]: one mask per row (= per trajectory and pass) kept in
//!   [`VariationalMasks`] and reused at every call until reset, so a recurrent network sees the same
//!   sub-network along a trajectory (Gal & Ghahramani 2016, "variational" RNN dropout).

use rand::Rng;
use serde::{Deserialize, Serialize};
use wary_nn::layers::fill_mask;
use wary_nn::{Graph, Tensor, Var};

/// Tile `x: [B, in]` into `[D·B, in]`, pass-major: row `d·B + j` is row `j` of `x`.
/// Gradients flow back into `x` (summed over passes). `D = 1` returns `x` itself.
///
/// # Panics
/// If `passes` is zero.
#[track_caller]
pub fn tile_passes(g: &mut Graph, x: Var, passes: usize) -> Var {
    assert!(passes > 0, "tile_passes: passes must be ≥ 1");
    if passes == 1 {
        return x;
    }
    let b = g.shape(x).rows();
    let idx: Vec<usize> = (0..passes).flat_map(|_| 0..b).collect();
    g.gather_rows(x, &idx)
}

/// Per-trajectory dropout masks for variational (recurrent) MC dropout: one mask per hooked layer,
/// each `[R, width]` for the `R` rows of the model's batch (e.g. `R = K·D·B`, laid out
/// `((k·D + d)·B + j)`), sampled on first use and then reused until [`VariationalMasks::reset`] or
/// [`VariationalMasks::reset_trajectory`].
#[derive(Clone, Debug)]
pub struct VariationalMasks {
    p: f32,
    masks: Vec<Option<Tensor>>,
}

impl VariationalMasks {
    /// Empty masks with drop probability `p`.
    ///
    /// # Panics
    /// If `p` is not in `[0, 1)`.
    #[track_caller]
    pub fn new(p: f32) -> Self {
        assert!(
            (0.0..1.0).contains(&p),
            "VariationalMasks::new: p = {p} not in [0, 1)"
        );
        Self {
            p,
            masks: Vec::new(),
        }
    }

    /// The drop probability.
    pub fn p(&self) -> f32 {
        self.p
    }

    /// The mask of hooked layer `layer`, if sampled.
    pub fn mask(&self, layer: usize) -> Option<&Tensor> {
        self.masks.get(layer).and_then(Option::as_ref)
    }

    /// Forget every mask: the next pass samples new ones (start of new trajectories for all rows).
    pub fn reset(&mut self) {
        self.masks.iter_mut().for_each(|m| *m = None);
    }

    /// Resample, in every layer's mask, the rows of trajectory `j` out of `trajectories` (rows
    /// `r` with `r % trajectories == j`, i.e. that trajectory in every member and pass): call when
    /// episode `j` of a vectorised rollout restarts.
    ///
    /// # Panics
    /// If `j ≥ trajectories` or a mask's row count is not a multiple of `trajectories`.
    #[track_caller]
    pub fn reset_trajectory(
        &mut self,
        j: usize,
        trajectories: usize,
        rng: &mut (impl Rng + ?Sized),
    ) {
        assert!(
            j < trajectories,
            "reset_trajectory: trajectory {j} of {trajectories}"
        );
        let p = self.p;
        for m in self.masks.iter_mut().flatten() {
            let (r, c) = (m.rows(), m.cols());
            assert!(
                r % trajectories == 0,
                "reset_trajectory: mask {:?} has {r} rows, not a multiple of {trajectories} trajectories",
                m.dims()
            );
            let data = m.data_mut();
            for row in (j..r).step_by(trajectories) {
                fill_mask(&mut data[row * c..(row + 1) * c], p, rng);
            }
        }
    }
}

/// How the masks of the batched MC-dropout pass are shared (see the [module docs](self)).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MaskSharing {
    /// A mask per sample and pass ([`PassDropout::sample`]).
    #[default]
    PerSample,
    /// A mask per pass, shared by the samples of the batch ([`PassDropout::per_pass`]).
    PerPass,
}

/// The MC-dropout part of a prediction: `passes` (D) passes with drop probability `p`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct McDropout {
    /// Passes D per member (1 = the deterministic pass).
    pub passes: usize,
    /// Drop probability.
    pub p: f32,
    /// Mask sharing across the batch.
    pub sharing: MaskSharing,
}

impl McDropout {
    /// One deterministic pass.
    pub fn off() -> Self {
        Self {
            passes: 1,
            p: 0.0,
            sharing: MaskSharing::PerSample,
        }
    }
}

enum Kind<'a> {
    Off,
    Sample(&'a mut dyn Rng),
    PerPass(&'a mut dyn Rng, usize),
    Variational(&'a mut VariationalMasks, &'a mut dyn Rng),
}

/// The dropout a model applies after each hidden activation during one forward (see the
/// [module docs](self)). Pass it to the model and call [`PassDropout::apply`] in its hooks.
pub struct PassDropout<'a> {
    p: f32,
    kind: Kind<'a>,
}

impl<'a> PassDropout<'a> {
    /// No dropout: the deterministic pass.
    pub fn off() -> Self {
        Self {
            p: 0.0,
            kind: Kind::Off,
        }
    }

    /// Fresh inverted-dropout masks (0 with probability `p`, else `1/(1−p)`) for every element, drawn
    /// from `rng`. `p = 0` is the deterministic pass.
    ///
    /// # Panics
    /// If `p` is not in `[0, 1)`.
    #[track_caller]
    pub fn sample(p: f32, rng: &'a mut dyn Rng) -> Self {
        assert!(
            (0.0..1.0).contains(&p),
            "PassDropout::sample: p = {p} not in [0, 1)"
        );
        let kind = if p == 0.0 {
            Kind::Off
        } else {
            Kind::Sample(rng)
        };
        Self { p, kind }
    }

    /// One fresh mask per block of `batch` consecutive rows (one pass of a `[K, D·B, ·]` activation laid
    /// out pass-major), shared by the samples of that block.
    ///
    /// # Panics
    /// If `p` is not in `[0, 1)` or `batch` is zero.
    #[track_caller]
    pub fn per_pass(p: f32, batch: usize, rng: &'a mut dyn Rng) -> Self {
        assert!(
            (0.0..1.0).contains(&p) && batch > 0,
            "PassDropout::per_pass: p = {p} not in [0, 1) or batch = {batch} is zero"
        );
        let kind = if p == 0.0 {
            Kind::Off
        } else {
            Kind::PerPass(rng, batch)
        };
        Self { p, kind }
    }

    /// Per-trajectory masks kept in `masks` (sampled from `rng` where missing).
    pub fn variational(masks: &'a mut VariationalMasks, rng: &'a mut dyn Rng) -> Self {
        let p = masks.p;
        let kind = if p == 0.0 {
            Kind::Off
        } else {
            Kind::Variational(masks, rng)
        };
        Self { p, kind }
    }

    /// The drop probability (0 when off).
    pub fn p(&self) -> f32 {
        self.p
    }

    /// Whether this dropout changes anything.
    pub fn is_active(&self) -> bool {
        !matches!(self.kind, Kind::Off)
    }

    /// Apply dropout to hidden activation `h` of hooked layer `layer` (any shape; the mask has `h`'s
    /// 2-D view `[rows, width]`).
    ///
    /// # Panics
    /// In per-pass mode, if the rows are not a multiple of the batch; in variational mode, if the stored mask of `layer` does not have `h`'s shape (the batch changed
    /// without a [`VariationalMasks::reset`]).
    #[track_caller]
    pub fn apply(&mut self, g: &mut Graph, layer: usize, h: Var) -> Var {
        let p = self.p;
        match &mut self.kind {
            Kind::Off => h,
            Kind::Sample(rng) => {
                let shape = g.shape(h);
                let mask = g.constant_with(shape, |m| fill_mask(m, p, &mut **rng));
                g.mul(h, mask)
            }
            Kind::PerPass(rng, batch) => {
                let shape = g.shape(h);
                let (r, c, b) = (shape.rows(), shape.cols(), *batch);
                assert!(
                    r % b == 0,
                    "PassDropout::apply: activation {shape:?} has {r} rows, not a multiple of the batch {b}"
                );
                let mask = g.constant_with(shape, |m| {
                    for block in m.chunks_exact_mut(b * c) {
                        let (first, rest) = block.split_at_mut(c);
                        fill_mask(first, p, &mut **rng);
                        for row in rest.chunks_exact_mut(c) {
                            row.copy_from_slice(first);
                        }
                    }
                });
                g.mul(h, mask)
            }
            Kind::Variational(masks, rng) => {
                let sh = g.shape(h);
                let (r, c) = (sh.rows(), sh.cols());
                if masks.masks.len() <= layer {
                    masks.masks.resize(layer + 1, None);
                }
                let slot = &mut masks.masks[layer];
                let mask = slot.get_or_insert_with(|| {
                    let mut t = Tensor::zeros([r, c]);
                    fill_mask(t.data_mut(), p, &mut **rng);
                    t
                });
                assert!(
                    mask.rows() == r && mask.cols() == c,
                    "PassDropout::apply: variational mask of layer {layer} is {:?} but the activation is {sh:?} (reset the masks when the batch changes)",
                    mask.dims()
                );
                let m = g.input_slice(mask.data(), sh);
                g.mul(h, m)
            }
        }
    }
}
