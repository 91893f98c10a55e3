//! Running observation normalisation (rsl_rl's `EmpiricalNormalization`), saved in checkpoints.

use wary_nn::Checkpoint;

use crate::rng::{f64s_to_hex, hex_to_f64s};
use crate::{Error, Result};

/// Running mean and variance of each feature, updated from batches (parallel/Chan merge in f64), and
/// `normalize(x) = (x − mean) / (std + eps)` with `eps = 1e-2` (rsl_rl's default).
#[derive(Clone, Debug, PartialEq)]
pub struct Normalizer {
    mean: Vec<f64>,
    var: Vec<f64>,
    count: u64,
    /// Added to the standard deviation.
    pub eps: f64,
    /// Normalised values are clipped to `±clip` (infinite by default: no clip). Not stored in
    /// checkpoints: it is a setting ([`crate::config::RunnerConfig::obs_clip`]).
    pub clip: f32,
    /// Whether [`Normalizer::update`] changes the statistics (false: identity pass-through until the
    /// first update is also skipped, i.e. a disabled normaliser is the identity).
    pub enabled: bool,
}

impl Normalizer {
    /// Statistics for `dim` features (mean 0, variance 1, count 0). A disabled normaliser is the
    /// identity.
    pub fn new(dim: usize, enabled: bool) -> Self {
        Self {
            mean: vec![0.0; dim],
            var: vec![1.0; dim],
            count: 0,
            eps: 1e-2,
            clip: f32::INFINITY,
            enabled,
        }
    }

    /// Feature count.
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Samples seen.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Running mean.
    pub fn mean(&self) -> &[f64] {
        &self.mean
    }

    /// Running (population) variance.
    pub fn var(&self) -> &[f64] {
        &self.var
    }

    /// Merge a batch `x: [rows, dim]` into the statistics (no-op when disabled).
    ///
    /// # Panics
    /// If `x.len()` is not a multiple of `dim`.
    #[track_caller]
    pub fn update(&mut self, x: &[f32]) {
        let d = self.dim();
        assert!(
            d > 0 && x.len().is_multiple_of(d),
            "Normalizer::update: {} values for dim {d}",
            x.len()
        );
        if !self.enabled || x.is_empty() {
            return;
        }
        let rows = x.len() / d;
        self.count += rows as u64;
        let rate = rows as f64 / self.count as f64;
        for j in 0..d {
            let bm = x.iter().skip(j).step_by(d).map(|&v| v as f64).sum::<f64>() / rows as f64;
            let bv = x
                .iter()
                .skip(j)
                .step_by(d)
                .map(|&v| (v as f64 - bm).powi(2))
                .sum::<f64>()
                / rows as f64;
            let delta = bm - self.mean[j];
            self.mean[j] += rate * delta;
            self.var[j] += rate * (bv - self.var[j] + delta * (bm - self.mean[j]));
        }
    }

    /// Normalise `x: [rows, dim]` in place (identity when disabled).
    pub fn normalize(&self, x: &mut [f32]) {
        if !self.enabled {
            return;
        }
        let d = self.dim();
        let scale: Vec<f64> = self
            .var
            .iter()
            .map(|v| 1.0 / (v.sqrt() + self.eps))
            .collect();
        for row in x.chunks_exact_mut(d) {
            for j in 0..d {
                let z = ((row[j] as f64 - self.mean[j]) * scale[j]) as f32;
                // `clamp` keeps NaN as NaN, so the guards downstream still see it.
                row[j] = z.clamp(-self.clip, self.clip);
            }
        }
    }

    /// Store the exact statistics as metadata `{prefix}.mean`, `.var`, `.count`, `.enabled`.
    pub fn save_into(&self, ckpt: &mut Checkpoint, prefix: &str) {
        ckpt.set_meta(format!("{prefix}.mean"), f64s_to_hex(&self.mean));
        ckpt.set_meta(format!("{prefix}.var"), f64s_to_hex(&self.var));
        ckpt.set_meta(format!("{prefix}.count"), self.count.to_string());
        ckpt.set_meta(format!("{prefix}.enabled"), self.enabled.to_string());
    }

    /// Read what [`Normalizer::save_into`] stored (dimension checked) without changing `self`.
    pub fn read_from(&self, ckpt: &Checkpoint, prefix: &str) -> Result<Self> {
        let get = |k: &str| -> Result<Vec<f64>> {
            let key = format!("{prefix}.{k}");
            let raw = ckpt.meta(&key).ok_or_else(|| Error::Checkpoint {
                path: ckpt.path().into(),
                reason: format!("metadata `{key}` is missing"),
            })?;
            let v = hex_to_f64s(raw).ok_or_else(|| Error::Checkpoint {
                path: ckpt.path().into(),
                reason: format!("metadata `{key}` is malformed"),
            })?;
            if v.len() != self.dim() {
                return Err(Error::Checkpoint {
                    path: ckpt.path().into(),
                    reason: format!("`{key}` has {} features, expected {}", v.len(), self.dim()),
                });
            }
            Ok(v)
        };
        Ok(Self {
            mean: get("mean")?,
            var: get("var")?,
            count: ckpt.meta_parse(&format!("{prefix}.count"))?,
            eps: self.eps,
            clip: self.clip,
            enabled: ckpt.meta_parse(&format!("{prefix}.enabled"))?,
        })
    }
}
