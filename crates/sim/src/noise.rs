//! The paper's region noise (§2.1): the world is divided into random sub-regions, each with its own noise
//! configuration, resampled every episode; every height-scan point is corrupted by the configuration of
//! the region its (true) world position falls in.
//!
//! - [`NoiseConfig`]: what happens to one point (z noise, xy jitter, the region's constant offset,
//!   outliers, missing points, drift over the episode), with the named presets of [`NoisePreset`] and
//!   [`NoiseConfig::scaled`] for an intensity `i ∈ [0, 1]`.
//! - [`RegionNoiseConfig`]: the partition (rectangles or Voronoi cells) and the distribution over presets
//!   and intensities the regions draw from.
//! - [`NoiseField`]: one environment's noise for one episode (its partition, its region configurations,
//!   its clock and its per-point random stream), plus optional fixed [`NoiseRegion`]s that override the
//!   random partition (the evaluation scenarios: a noisy band, a covered camera, an occluded box edge).
//!
//! Region configurations are not stored: a region's configuration is a pure function of the episode key
//! and the region's cell index (a SplitMix64 hash), so a partition of any extent costs nothing to
//! resample. The episode key comes from the field's own `ChaCha8Rng` stream `(seed, env)`.
//!
//! Per-point noise is counter-based: the `i`-th point corrupted in an episode (counting every point of
//! every scan and every [`NoiseField::corrupt`] call, in order) takes four 32-bit words,
//! word `j ∈ 0..4` being `mix32((4i + j)·m + a)` in wrapping 32-bit arithmetic, where `mix32` is the
//! `lowbias32` integer finaliser and `m` (odd) and `a` come from the episode's point key. Any point's
//! words are computed directly from its index, so the batched scan path needs no sequential generator
//! and a batch of points gives bit for bit what the same points corrupted one by one give. Words 0 and 1
//! decide missing and outliers, words 2 and 3 hold the bits of the three normals. Only 32-bit
//! multiplies are involved, which vectorize on every SIMD instruction set. The index is taken modulo
//! 2³² (the words repeat after 2³² points in one episode: 4.8 days of 208-point scans at 50 Hz).
//!
//! Persistent noise ([`RegionNoiseConfig::persistence_cell`] `> 0`) replaces the point's counter by a
//! hash of the world cell its true position falls in: every read of that cell in the episode gets the
//! same words, hence the same offset, jitter, outlier and missing flag, as in a fused elevation map
//! whose errors do not go away by looking again.

use glam::Vec2;
use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::SimError;
use crate::config::{Validate, finite, non_negative, positive, probability};
use crate::gauss::splitmix;
use crate::terrain::HeightGrid;

/// The value a missing point takes in the noisy scan: `0.0`, i.e. terrain at the anchor's (foot's)
/// height, which reads as flat ground. The scan's mask holds `1.0` for a missing point and `0.0`
/// otherwise, so a task can tell a missing point from a real zero.
pub const MISSING_FILL: f32 = 0.0;

/// How one scan point is corrupted. Lengths in metres, rates in m/s, probabilities in `[0, 1]`.
///
/// For a point at true world position `p` at episode time `t`:
/// 1. with probability `missing_prob` the point is missing ([`MISSING_FILL`], mask 1) and nothing else
///    happens;
/// 2. otherwise the height is read at `p + δ`, `δ ~ N(0, xy_sigma²)` per axis, and
///    `z_offset + drift_rate·t + N(0, z_sigma²)` is added;
/// 3. with probability `outlier_prob` a further `U(−outlier_magnitude, outlier_magnitude)` is added.
///
/// `Default` is the [`NoisePreset::Nominal`] preset at full intensity.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NoiseConfig {
    /// Standard deviation of the per-point Gaussian z noise (m).
    pub z_sigma: f32,
    /// Standard deviation of the per-point Gaussian jitter of the sampled position, per axis (m).
    pub xy_sigma: f32,
    /// Constant z offset of the whole region (m, signed; region sampling draws the sign).
    pub z_offset: f32,
    /// Probability that a point is an outlier.
    pub outlier_prob: f32,
    /// Half-width of the uniform outlier displacement (m).
    pub outlier_magnitude: f32,
    /// Probability that a point is missing.
    pub missing_prob: f32,
    /// Growth of the offset with episode time (m/s, signed; region sampling draws the sign).
    pub drift_rate: f32,
}

impl Default for NoiseConfig {
    fn default() -> Self {
        NoiseConfig::preset(NoisePreset::Nominal)
    }
}

/// The named noise presets; [`NoiseConfig::preset`] gives their full-intensity (`i = 1`) values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NoisePreset {
    /// A good elevation map: small z noise and jitter, rare outliers and holes.
    Nominal,
    /// A mis-registered map: the region sits higher or lower, and drifts.
    Offset,
    /// A bad map: large z noise and jitter, frequent outliers.
    Noisy,
    /// An occluded map: most points missing.
    Missing,
}

impl NoisePreset {
    /// All presets, in declaration order.
    pub const ALL: [NoisePreset; 4] = [
        NoisePreset::Nominal,
        NoisePreset::Offset,
        NoisePreset::Noisy,
        NoisePreset::Missing,
    ];

    /// The snake_case name.
    pub fn name(self) -> &'static str {
        match self {
            NoisePreset::Nominal => "nominal",
            NoisePreset::Offset => "offset",
            NoisePreset::Noisy => "noisy",
            NoisePreset::Missing => "missing",
        }
    }
}

impl NoiseConfig {
    /// No noise at all.
    pub const NONE: NoiseConfig = NoiseConfig {
        z_sigma: 0.0,
        xy_sigma: 0.0,
        z_offset: 0.0,
        outlier_prob: 0.0,
        outlier_magnitude: 0.0,
        missing_prob: 0.0,
        drift_rate: 0.0,
    };

    /// The full-intensity values of a preset (ours; the paper gives none). `i = 1` is the strongest
    /// noise used in training.
    ///
    /// | preset  | z σ  | xy σ | offset | outliers (p, ±m) | missing | drift |
    /// |---------|------|------|--------|------------------|---------|-------|
    /// | nominal | 0.02 | 0.02 | 0      | 0.01, 0.3        | 0.02    | 0     |
    /// | offset  | 0.02 | 0.02 | 0.2    | 0.01, 0.3        | 0.02    | 0.01  |
    /// | noisy   | 0.15 | 0.10 | 0      | 0.10, 1.0        | 0.05    | 0     |
    /// | missing | 0.02 | 0.02 | 0      | 0.01, 0.3        | 0.90    | 0     |
    pub fn preset(preset: NoisePreset) -> Self {
        let nominal = NoiseConfig {
            z_sigma: 0.02,
            xy_sigma: 0.02,
            z_offset: 0.0,
            outlier_prob: 0.01,
            outlier_magnitude: 0.3,
            missing_prob: 0.02,
            drift_rate: 0.0,
        };
        match preset {
            NoisePreset::Nominal => nominal,
            NoisePreset::Offset => NoiseConfig {
                z_offset: 0.2,
                drift_rate: 0.01,
                ..nominal
            },
            NoisePreset::Noisy => NoiseConfig {
                z_sigma: 0.15,
                xy_sigma: 0.1,
                outlier_prob: 0.1,
                outlier_magnitude: 1.0,
                missing_prob: 0.05,
                ..nominal
            },
            NoisePreset::Missing => NoiseConfig {
                missing_prob: 0.9,
                ..nominal
            },
        }
    }

    /// This configuration at intensity `i`: every field (σ's, offset, drift, magnitudes and
    /// probabilities) multiplied by `i`, so `i = 0` is [`NoiseConfig::NONE`] and `i = 1` is `self`.
    ///
    /// # Panics
    /// If `i` is not in `[0, 1]`.
    #[track_caller]
    pub fn scaled(&self, i: f32) -> Self {
        assert!(
            (0.0..=1.0).contains(&i),
            "NoiseConfig::scaled: intensity must be in [0, 1], got {i}"
        );
        NoiseConfig {
            z_sigma: self.z_sigma * i,
            xy_sigma: self.xy_sigma * i,
            z_offset: self.z_offset * i,
            outlier_prob: self.outlier_prob * i,
            outlier_magnitude: self.outlier_magnitude * i,
            missing_prob: self.missing_prob * i,
            drift_rate: self.drift_rate * i,
        }
    }

    /// Whether every point comes out exactly as the truth.
    pub fn is_none(&self) -> bool {
        self.z_sigma == 0.0
            && self.xy_sigma == 0.0
            && self.z_offset == 0.0
            && self.outlier_prob == 0.0
            && self.missing_prob == 0.0
            && self.drift_rate == 0.0
    }

    /// Validate with field names prefixed by `prefix` (e.g. `presets.noisy`).
    pub fn validate_at(&self, prefix: &str) -> Result<(), SimError> {
        let f = |name: &str| {
            if prefix.is_empty() {
                name.to_owned()
            } else {
                format!("{prefix}.{name}")
            }
        };
        non_negative(&f("z_sigma"), self.z_sigma)?;
        non_negative(&f("xy_sigma"), self.xy_sigma)?;
        finite(&f("z_offset"), self.z_offset)?;
        probability(&f("outlier_prob"), self.outlier_prob)?;
        non_negative(&f("outlier_magnitude"), self.outlier_magnitude)?;
        probability(&f("missing_prob"), self.missing_prob)?;
        finite(&f("drift_rate"), self.drift_rate)
    }
}

impl Validate for NoiseConfig {
    fn validate(&self) -> Result<(), SimError> {
        self.validate_at("")
    }
}

/// The full-intensity configuration of each preset (defaults: [`NoiseConfig::preset`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NoisePresets {
    /// [`NoisePreset::Nominal`].
    pub nominal: NoiseConfig,
    /// [`NoisePreset::Offset`].
    pub offset: NoiseConfig,
    /// [`NoisePreset::Noisy`].
    pub noisy: NoiseConfig,
    /// [`NoisePreset::Missing`].
    pub missing: NoiseConfig,
}

impl Default for NoisePresets {
    fn default() -> Self {
        NoisePresets {
            nominal: NoiseConfig::preset(NoisePreset::Nominal),
            offset: NoiseConfig::preset(NoisePreset::Offset),
            noisy: NoiseConfig::preset(NoisePreset::Noisy),
            missing: NoiseConfig::preset(NoisePreset::Missing),
        }
    }
}

impl NoisePresets {
    /// The configuration of `preset`.
    pub fn get(&self, preset: NoisePreset) -> &NoiseConfig {
        match preset {
            NoisePreset::Nominal => &self.nominal,
            NoisePreset::Offset => &self.offset,
            NoisePreset::Noisy => &self.noisy,
            NoisePreset::Missing => &self.missing,
        }
    }
}

/// Relative weight of each preset when a region draws its configuration (need not sum to 1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PresetWeights {
    /// Weight of [`NoisePreset::Nominal`].
    pub nominal: f32,
    /// Weight of [`NoisePreset::Offset`].
    pub offset: f32,
    /// Weight of [`NoisePreset::Noisy`].
    pub noisy: f32,
    /// Weight of [`NoisePreset::Missing`].
    pub missing: f32,
}

impl Default for PresetWeights {
    /// Ours: half the regions nominal, the rest split evenly.
    fn default() -> Self {
        PresetWeights {
            nominal: 0.5,
            offset: 0.5 / 3.0,
            noisy: 0.5 / 3.0,
            missing: 0.5 / 3.0,
        }
    }
}

impl PresetWeights {
    /// Every weight non-negative and, with `some`, not all zero; errors name `{prefix}.{preset}` or
    /// `prefix`.
    fn validate_at(&self, prefix: &str, some: bool) -> Result<(), SimError> {
        for p in NoisePreset::ALL {
            non_negative(&format!("{prefix}.{}", p.name()), self.get(p))?;
        }
        if some && NoisePreset::ALL.iter().map(|&p| self.get(p)).sum::<f32>() <= 0.0 {
            return Err(SimError::invalid(prefix, "must not all be zero"));
        }
        Ok(())
    }

    /// The weight of `preset`.
    pub fn get(&self, preset: NoisePreset) -> f32 {
        match preset {
            NoisePreset::Nominal => self.nominal,
            NoisePreset::Offset => self.offset,
            NoisePreset::Noisy => self.noisy,
            NoisePreset::Missing => self.missing,
        }
    }

    /// The preset whose cumulative-weight interval contains `u · total`, for `u ∈ [0, 1)`.
    fn pick(&self, u: f32) -> NoisePreset {
        let total: f32 = NoisePreset::ALL.iter().map(|&p| self.get(p)).sum();
        let x = u * total;
        let mut acc = 0.0;
        let mut last = NoisePreset::Nominal;
        for p in NoisePreset::ALL {
            let w = self.get(p);
            if w <= 0.0 {
                continue;
            }
            acc += w;
            last = p;
            if x < acc {
                return p;
            }
        }
        last
    }
}

/// The shape of the random regions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PartitionShape {
    /// Axis-aligned rectangles of a grid with a random phase; the two side lengths are drawn per episode.
    Rectangles,
    /// Voronoi cells of jittered sites, one per square cell of a grid with a random phase.
    Voronoi,
}

/// One more region per episode, laid over a hazard near the robot's spawn (ours): with the random
/// partition alone, a noisy or missing region covers a pit or a wall only where the two happen to
/// meet, too rarely for caution under noise to pay in reinforcement learning. Drawn by
/// [`NoiseField::draw_cover`] (the task calls it at every reset).
///
/// With probability `probability` an episode gets a square cover of side uniform in
/// `[size_min, size_max]`, a preset drawn by `weights` at an intensity uniform in
/// `[intensity_min, intensity_max]`. Its centre is the first of `SAMPLES` points drawn uniformly in
/// the disc of radius `radius` around the spawn that is not traversable, or the first point if none
/// is (so on a traversable tile the cover lies over safe ground, and caution is not free).
/// `probability = 0` (default) draws nothing and leaves the field's random stream as without it.
///
/// A cover laid over a hazard *hides* it with probability `hide`: inside the cover the scan reads a
/// flat phantom floor at the spawn's ground height, with the cover's noise on top, instead of the pit
/// or the wall (as a map that fills a hole with spurious returns, or smears the ground over an edge it
/// cannot see). The true heights are unchanged. A hidden hazard cannot be seen through the noise, so
/// only caution in front of noisy or missing ground avoids it. `hide = 0` (default): every cover is
/// honest, and the random stream is as without the setting.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HazardCover {
    /// Chance per episode of a cover.
    pub probability: f32,
    /// Radius around the spawn searched for a hazard (m).
    pub radius: f32,
    /// Smallest side of the cover (m).
    pub size_min: f32,
    /// Largest side of the cover (m).
    pub size_max: f32,
    /// How often each preset is drawn for the cover.
    pub weights: PresetWeights,
    /// Lowest intensity of the cover.
    pub intensity_min: f32,
    /// Highest intensity of the cover.
    pub intensity_max: f32,
    /// Chance that a cover laid over a hazard hides it under a phantom floor (see the type's docs).
    pub hide: f32,
    /// Chance that the cover looks for safe ground instead of a hazard: its centre is then the first
    /// traversable sample (so that a tile with hazards also gets covers a robot may cross, and the
    /// kind of tile does not tell whether the cover hides one). 0 (default) draws nothing.
    pub safe: f32,
    /// Lay a cover found over a hazard so that, on the line from the spawn through the hazard
    /// sample, the cover begins 0 to [`HazardCover::EDGE_MARGIN`] before the hazard's near edge, as
    /// the shadow of an occlusion begins at the edge that casts it. `false` (default): the cover is
    /// centred on the hazard sample, so a robot may walk up to a metre and a half into it before the
    /// hazard, and the random stream is as without the setting.
    pub at_edge: bool,
}

impl Default for HazardCover {
    /// Off; when turned on: covers of 1.5–3 m within 3 m of the spawn, missing or noisy (even odds)
    /// at intensity 0.5–1, honest (`hide = 0`).
    fn default() -> Self {
        HazardCover {
            probability: 0.0,
            radius: 3.0,
            size_min: 1.5,
            size_max: 3.0,
            weights: PresetWeights {
                nominal: 0.0,
                offset: 0.0,
                noisy: 0.5,
                missing: 0.5,
            },
            intensity_min: 0.5,
            intensity_max: 1.0,
            hide: 0.0,
            safe: 0.0,
            at_edge: false,
        }
    }
}

impl HazardCover {
    /// Points drawn around the spawn when looking for a hazard.
    pub const SAMPLES: usize = 64;

    /// Largest distance between the near side of a cover laid [`HazardCover::at_edge`] and the
    /// hazard's edge behind it (m); the distance is uniform in `[0, EDGE_MARGIN]`.
    pub const EDGE_MARGIN: f32 = 0.3;

    /// Step of the march from the spawn to the hazard sample that finds the hazard's near edge (m).
    const EDGE_STEP: f32 = 0.02;

    fn validate(&self) -> Result<(), SimError> {
        probability("cover.probability", self.probability)?;
        non_negative("cover.radius", self.radius)?;
        positive("cover.size_min", self.size_min)?;
        ordered(
            ("cover.size_min", self.size_min),
            ("cover.size_max", self.size_max),
        )?;
        self.weights
            .validate_at("cover.weights", self.probability > 0.0)?;
        probability("cover.intensity_min", self.intensity_min)?;
        probability("cover.intensity_max", self.intensity_max)?;
        ordered(
            ("cover.intensity_min", self.intensity_min),
            ("cover.intensity_max", self.intensity_max),
        )?;
        probability("cover.hide", self.hide)?;
        probability("cover.safe", self.safe)
    }
}

/// The region partition and the distribution the regions draw their configurations from.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RegionNoiseConfig {
    /// Rectangles (default) or Voronoi cells.
    pub partition: PartitionShape,
    /// Smallest region side (m); per episode the side is drawn uniformly in `[min, max]`.
    pub region_size_min: f32,
    /// Largest region side (m).
    pub region_size_max: f32,
    /// How often each preset is drawn.
    pub weights: PresetWeights,
    /// Lowest intensity a region draws (uniform in `[min, max]`).
    pub intensity_min: f32,
    /// Highest intensity a region draws; 1 = the strongest used in training.
    pub intensity_max: f32,
    /// The presets' full-intensity values.
    pub presets: NoisePresets,
    /// `0` (default): every read of a point draws new noise, so a policy that looks at the same
    /// ground again sees fresh noise and averages it away over time. `c > 0`: the noise is tied to the
    /// world cell of side `c` m the point's true position falls in, and stays the same for the whole
    /// episode (a mis-mapped patch stays mis-mapped, an occluded cell stays missing), as in a real
    /// elevation map; looking again reveals nothing more. See [`NoiseField::set_persistence_cell`].
    pub persistence_cell: f32,
    /// The per-episode cover over a hazard near the spawn (off by default).
    pub cover: HazardCover,
}

impl Default for RegionNoiseConfig {
    /// Ours: rectangles of 1–4 m (an ANYmal is ~1 m long, so a scan often straddles two regions),
    /// intensities uniform in `[0, 1]`, [`PresetWeights::default`].
    fn default() -> Self {
        RegionNoiseConfig {
            partition: PartitionShape::Rectangles,
            region_size_min: 1.0,
            region_size_max: 4.0,
            weights: PresetWeights::default(),
            intensity_min: 0.0,
            intensity_max: 1.0,
            presets: NoisePresets::default(),
            persistence_cell: 0.0,
            cover: HazardCover::default(),
        }
    }
}

impl Validate for RegionNoiseConfig {
    fn validate(&self) -> Result<(), SimError> {
        positive("region_size_min", self.region_size_min)?;
        positive("region_size_max", self.region_size_max)?;
        ordered(
            ("region_size_min", self.region_size_min),
            ("region_size_max", self.region_size_max),
        )?;
        self.weights.validate_at("weights", true)?;
        for p in NoisePreset::ALL {
            self.presets
                .get(p)
                .validate_at(&format!("presets.{}", p.name()))?;
        }
        non_negative("persistence_cell", self.persistence_cell)?;
        self.cover.validate()?;
        probability("intensity_min", self.intensity_min)?;
        probability("intensity_max", self.intensity_max)?;
        ordered(
            ("intensity_min", self.intensity_min),
            ("intensity_max", self.intensity_max),
        )
    }
}

/// `max >= min`, else an error naming the max field.
fn ordered((min_name, min): (&str, f32), (max_name, max): (&str, f32)) -> Result<(), SimError> {
    if max < min {
        return Err(SimError::invalid(
            max_name,
            format!("must be >= {min_name} {min}, got {max}"),
        ));
    }
    Ok(())
}

/// A fixed axis-aligned region `[min, max)` with its own configuration, overriding the random partition.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NoiseRegion {
    /// Lower corner (world xy, m).
    pub min: [f32; 2],
    /// Upper corner (world xy, m).
    pub max: [f32; 2],
    /// The configuration inside.
    pub config: NoiseConfig,
}

impl NoiseRegion {
    /// Whether world `(x, y)` lies inside.
    #[inline]
    pub fn contains(&self, x: f32, y: f32) -> bool {
        x >= self.min[0] && x < self.max[0] && y >= self.min[1] && y < self.max[1]
    }
}

/// What covers the world outside the fixed regions.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Background {
    /// The random partition of [`RegionNoiseConfig`], resampled every episode.
    Regions(RegionNoiseConfig),
    /// One configuration everywhere (e.g. [`NoiseConfig::NONE`] for the evaluation scenarios).
    Uniform(NoiseConfig),
}

/// Identifies the region a point falls in (stable within an episode).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RegionId {
    /// The `k`-th fixed [`NoiseRegion`].
    Fixed(usize),
    /// A cell of the random partition.
    Cell(i32, i32),
    /// This episode's [`HazardCover`].
    Cover,
    /// The uniform background.
    Uniform,
}

/// One environment's observation noise for one episode: partition, region configurations, clock and
/// per-point random stream.
///
/// Create one per environment with [`NoiseField::new`] (its stream is `(seed, env)`), call
/// [`NoiseField::reset_episode`] when the environment resets and [`NoiseField::advance`] every control
/// step. Same seed and call sequence, same noise, bit for bit.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct NoiseField {
    background: Background,
    fixed: Vec<NoiseRegion>,
    /// This episode's hazard cover (below the fixed regions, above the background).
    #[serde(default)]
    cover: Option<NoiseRegion>,
    /// The phantom floor's height if this episode's cover hides its hazard ([`HazardCover::hide`]).
    #[serde(default)]
    cover_floor: Option<f32>,
    #[serde(with = "crate::snapshot::rng")]
    rng: ChaCha8Rng,
    key: u64,
    /// Seed of this episode's per-point SplitMix64 sequence.
    point_key: u64,
    /// Points corrupted so far this episode (the index of the next point's words).
    draws: u64,
    /// Side of the world cells persistent noise is tied to (m); `0` = new noise on every read.
    #[serde(default)]
    persistence_cell: f32,
    inv_size: Vec2,
    size: Vec2,
    phase: Vec2,
    time: f32,
    #[serde(skip, default = "crate::gauss::table")]
    gauss: &'static crate::gauss::Table,
}

/// A region's configuration turned into per-point thresholds at the current episode time.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Prepared {
    none: bool,
    missing_below: u32,
    outlier_below: u32,
    inv_outlier_below: f32,
    shift: f32,
    z_sigma: f32,
    xy_sigma: f32,
    outlier_magnitude: f32,
}

/// `p · 2³¹` as a threshold on 31 random bits (`p = 1` is always, `p = 0` never).
fn threshold(p: f32) -> u32 {
    ((p.clamp(0.0, 1.0) as f64) * 2_147_483_648.0) as u32
}

/// `floor(v)` as an integer without the libm call `f32::floor` compiles to on baseline x86-64.
#[inline(always)]
fn floor_i32(v: f32) -> i32 {
    let i = v as i32;
    i - ((i as f32) > v) as i32
}

/// [`floor_small`] is exact for `|v| <` this.
const FLOOR_RANGE: f32 = 2_097_152.0;

/// `floor(v)` for `|v| < 2²¹` with plain float and integer operations that vectorize (Rust's saturating
/// `as` does not); meaningless outside that range (the caller checks).
#[inline(always)]
fn floor_small(v: f32) -> i32 {
    // `v + 1.5·2²³` lies in (2²³, 2²⁴), where the float spacing is 1: the sum is `v` rounded to an
    // integer, held in the low mantissa bits. Step down where that rounded up.
    const MAGIC: f32 = 12_582_912.0;
    let t = v + MAGIC;
    let down = (t - MAGIC > v) as i32;
    (t.to_bits() as i32 - MAGIC.to_bits() as i32) - down
}

/// The index of the words of a point whose true world position is `(x, y)`, under persistent noise
/// with cells of side `1 / inv_cell`: a hash of the cell's integer coordinates. Meaningless (but
/// harmless) for `|x · inv_cell| ≥ 2²¹`.
#[inline(always)]
fn cell_index(x: f32, y: f32, inv_cell: f32) -> u32 {
    let (cx, cy) = (
        floor_small(x * inv_cell) as u32,
        floor_small(y * inv_cell) as u32,
    );
    mix32(cx ^ cy.wrapping_mul(0x9e37_79b9).rotate_left(16))
}

/// The 32-bit finaliser of the per-point words (Wellons' `lowbias32`: two multiplies, three
/// xorshifts; a bijection on `u32` with low avalanche bias). Only 32-bit multiplies, which every SIMD
/// instruction set has (AVX2 has no 64-bit multiply).
#[inline(always)]
fn mix32(mut x: u32) -> u32 {
    x ^= x >> 16;
    x = x.wrapping_mul(0x21f0_aaad);
    x ^= x >> 15;
    x = x.wrapping_mul(0x735a_2d97);
    x ^ (x >> 15)
}

/// The episode's keys of the per-point words: word `j ∈ 0..4` of point `i` is
/// `mix32((4i + j)·mul + add)` in wrapping `u32` arithmetic (`mul` odd), see the module docs.
#[derive(Debug, Clone, Copy)]
struct WordKeys {
    mul: u32,
    add: u32,
}

impl WordKeys {
    #[inline(always)]
    fn new(point_key: u64) -> Self {
        WordKeys {
            mul: point_key as u32 | 1,
            add: (point_key >> 32) as u32,
        }
    }

    /// The argument of `mix32` for word 0 of point `i` (word `j` adds `j·mul`).
    #[inline(always)]
    fn base(self, i: u32) -> u32 {
        i.wrapping_mul(self.mul.wrapping_mul(4))
            .wrapping_add(self.add)
    }
}

/// The two 64-bit words of point `index` (see the module docs): `w0 = word₀·2³² + word₁` (missing and
/// outlier bits), `w1 = word₃·2³² + word₂` (the 63 bits of the three normals).
#[inline(always)]
fn point_words(key: u64, index: u64) -> (u64, u64) {
    let k = WordKeys::new(key);
    let b = k.base(index as u32);
    let w = |j: u32| mix32(b.wrapping_add(j.wrapping_mul(k.mul))) as u64;
    (w(0) << 32 | w(1), w(3) << 32 | w(2))
}

/// The largest `f32` below 1.
const BELOW_ONE: f32 = 1.0 - f32::EPSILON / 2.0;

/// The part of one point's outcome that needs no normals: missing, and the z change without the
/// Gaussian term (offset + drift + outlier), from word `w0`. Bits 33..64 decide missing, bits 0..31
/// the outlier; given an outlier, `bits / threshold` is uniform in `[0, 1)` and sets its size.
#[inline(always)]
fn discrete(p: &Prepared, w0: u64) -> (bool, f32) {
    let (m, o) = discrete_bits(w0);
    discrete_from(p, m, o)
}

/// The missing bits and the outlier bits of `w0`.
#[inline(always)]
fn discrete_bits(w0: u64) -> (u32, u32) {
    ((w0 >> 33) as u32, (w0 as u32) & 0x7fff_ffff)
}

/// [`discrete`] from [`discrete_bits`].
#[inline(always)]
fn discrete_from(p: &Prepared, m: u32, o: u32) -> (bool, f32) {
    let u = ((o as i32) as f32 * p.inv_outlier_below).min(BELOW_ONE);
    let outlier = if o < p.outlier_below {
        p.outlier_magnitude * (2.0 * u - 1.0)
    } else {
        0.0
    };
    (m < p.missing_below, p.shift + outlier)
}

/// One point's random outcome: missing, xy displacement and total z change.
struct Outcome {
    missing: bool,
    dx: f32,
    dy: f32,
    dz: f32,
}

/// The per-point noise model on the point's two words: `w0` for missing and outliers ([`discrete`]),
/// `w1` for the three normals (xy jitter, z noise).
#[inline(always)]
fn kernel(p: &Prepared, w0: u64, w1: u64, t: &crate::gauss::Table) -> Outcome {
    let [nx, ny, nz] = crate::gauss::three(t, w1);
    let (missing, shift) = discrete(p, w0);
    Outcome {
        missing,
        dx: p.xy_sigma * nx,
        dy: p.xy_sigma * ny,
        dz: shift + p.z_sigma * nz,
    }
}

/// Points per chunk of the fused noise kernel of [`NoiseField::corrupt_many`] (two AVX2 vectors or one
/// AVX-512 vector of `f32`); 208 foot points are 13 chunks.
const CHUNK: usize = 16;

/// The region configuration of every point of a chunk (struct of arrays of [`Prepared`]).
#[derive(Debug, Clone, Copy)]
struct LaneParams {
    missing_below: [u32; CHUNK],
    outlier_below: [u32; CHUNK],
    inv_outlier_below: [f32; CHUNK],
    shift: [f32; CHUNK],
    z_sigma: [f32; CHUNK],
    xy_sigma: [f32; CHUNK],
    outlier_magnitude: [f32; CHUNK],
}

impl LaneParams {
    /// Every lane with the configuration `p`.
    #[inline(always)]
    fn splat(p: &Prepared) -> Self {
        LaneParams {
            missing_below: [p.missing_below; CHUNK],
            outlier_below: [p.outlier_below; CHUNK],
            inv_outlier_below: [p.inv_outlier_below; CHUNK],
            shift: [p.shift; CHUNK],
            z_sigma: [p.z_sigma; CHUNK],
            xy_sigma: [p.xy_sigma; CHUNK],
            outlier_magnitude: [p.outlier_magnitude; CHUNK],
        }
    }

    /// Lane `k` as a [`Prepared`].
    #[inline(always)]
    fn lane(&self, k: usize) -> Prepared {
        Prepared {
            none: false,
            missing_below: self.missing_below[k],
            outlier_below: self.outlier_below[k],
            inv_outlier_below: self.inv_outlier_below[k],
            shift: self.shift[k],
            z_sigma: self.z_sigma[k],
            xy_sigma: self.xy_sigma[k],
            outlier_magnitude: self.outlier_magnitude[k],
        }
    }

    /// Set the lanes whose slot is `j` to `p` (bit-mask selects, which vectorize).
    #[inline(always)]
    fn blend(&mut self, slots: &[u32; CHUNK], j: u32, p: &Prepared) {
        let mut mask = [0u32; CHUNK];
        for k in 0..CHUNK {
            mask[k] = 0u32.wrapping_sub((slots[k] == j) as u32);
        }
        let pick = |old: u32, new: u32, m: u32| (old & !m) | (new & m);
        let pickf =
            |old: f32, new: f32, m: u32| f32::from_bits(pick(old.to_bits(), new.to_bits(), m));
        for k in 0..CHUNK {
            let m = mask[k];
            self.missing_below[k] = pick(self.missing_below[k], p.missing_below, m);
            self.outlier_below[k] = pick(self.outlier_below[k], p.outlier_below, m);
            self.inv_outlier_below[k] = pickf(self.inv_outlier_below[k], p.inv_outlier_below, m);
            self.shift[k] = pickf(self.shift[k], p.shift, m);
            self.z_sigma[k] = pickf(self.z_sigma[k], p.z_sigma, m);
            self.xy_sigma[k] = pickf(self.xy_sigma[k], p.xy_sigma, m);
            self.outlier_magnitude[k] = pickf(self.outlier_magnitude[k], p.outlier_magnitude, m);
        }
    }
}

/// One chunk of [`NoiseField::corrupt_many`]: `CHUNK` points (padding lanes repeat a real point) with
/// point indices `idx` (`first, first + 1, ...`, or their cells' under persistent noise). Returns the noisy heights and the missing flags. The same
/// operations as [`kernel`] and [`NoiseField::corrupt_prepared`], so bit-identical to them.
#[inline(always)]
fn noise_chunk<const PAIRS: bool>(
    grid: &HeightGrid,
    (t, isa): (&crate::gauss::Table, crate::simd::Isa),
    point_key: u64,
    idx: &[u32; CHUNK],
    (x, y, truth): (&[f32; CHUNK], &[f32; CHUNK], &[f32; CHUNK]),
    p: &LaneParams,
    jitter: bool,
) -> ([f32; CHUNK], [bool; CHUNK]) {
    let keys = WordKeys::new(point_key);
    let mul = keys.mul;
    // Words and their fields (vectorized 32-bit arithmetic).
    let (mut mb, mut ob) = ([0u32; CHUNK], [0u32; CHUNK]);
    let mut nb = [[0u32; CHUNK]; 3];
    for k in 0..CHUNK {
        let b = keys.base(idx[k]);
        let w0 = mix32(b);
        let w1 = mix32(b.wrapping_add(mul));
        let w2 = mix32(b.wrapping_add(mul.wrapping_mul(2)));
        let w3 = mix32(b.wrapping_add(mul.wrapping_mul(3)));
        // As `discrete_bits` and `gauss::three` on the 64-bit words of `point_words`.
        mb[k] = w0 >> 1;
        ob[k] = w1 & 0x7fff_ffff;
        nb[0][k] = w2 & 0x1f_ffff;
        nb[1][k] = ((w2 >> 21) | (w3 << 11)) & 0x1f_ffff;
        nb[2][k] = (w3 >> 10) & 0x1f_ffff;
    }
    // Bin and in-bin coordinate of each normal's magnitude (vectorized), and the lanes with a tail.
    let (mut bin, mut fr) = ([[0u32; CHUNK]; 3], [[0.0f32; CHUNK]; 3]);
    let mut tails = 0u32;
    for k in 0..CHUNK {
        let mut tail = false;
        for i in 0..3 {
            let r = nb[i][k] >> 1;
            (bin[i][k], fr[i][k]) = crate::gauss::locate(r);
            tail |= r < crate::gauss::TAIL_R;
        }
        tails |= (tail as u32) << k;
    }
    // Each bin's cubic: in-register permutes on AVX-512 and AVX2, indexed loads elsewhere (the same
    // values).
    let c = crate::simd::lookup32(isa, &t.c, &bin);
    // Outcomes (vectorized): `gauss::body` on the fetched coefficients, `discrete_from`, the kernel.
    let normal = |i: usize, k: usize| {
        let [c0, c1, c2, c3] = [c[i][0][k], c[i][1][k], c[i][2][k], c[i][3][k]];
        let m = crate::gauss::horner(c0, c1, c2, c3, fr[i][k]);
        f32::from_bits(m.to_bits() ^ ((nb[i][k] & 1) << 31))
    };
    let (mut jx, mut jy, mut dz) = ([0.0f32; CHUNK], [0.0f32; CHUNK], [0.0f32; CHUNK]);
    let mut miss = [false; CHUNK];
    for k in 0..CHUNK {
        let (nx, ny, nz) = (normal(0, k), normal(1, k), normal(2, k));
        let u = ((ob[k] as i32) as f32 * p.inv_outlier_below[k]).min(BELOW_ONE);
        let outlier = if ob[k] < p.outlier_below[k] {
            p.outlier_magnitude[k] * (2.0 * u - 1.0)
        } else {
            0.0
        };
        miss[k] = mb[k] < p.missing_below[k];
        jx[k] = x[k] + p.xy_sigma[k] * nx;
        jy[k] = y[k] + p.xy_sigma[k] * ny;
        dz[k] = (p.shift[k] + outlier) + p.z_sigma[k] * nz;
    }
    // About one point in 22,000 has a normal in the tail (`|x| > 4.32`): redo those exactly.
    while tails != 0 {
        let k = tails.trailing_zeros() as usize;
        tails &= tails - 1;
        let (w0, w1) = point_words(point_key, idx[k] as u64);
        let o = kernel(&p.lane(k), w0, w1, t);
        jx[k] = x[k] + o.dx;
        jy[k] = y[k] + o.dy;
        dz[k] = o.dz;
    }
    let mut out = [0.0f32; CHUNK];
    if jitter {
        let jh = grid.heights_lanes::<CHUNK, PAIRS>(&jx, &jy);
        for k in 0..CHUNK {
            out[k] = if p.xy_sigma[k] > 0.0 { jh[k] } else { truth[k] } + dz[k];
        }
    } else {
        for k in 0..CHUNK {
            out[k] = truth[k] + dz[k];
        }
    }
    (out, miss)
}

/// Reusable buffers of [`NoiseField::corrupt_many`]'s region assignment.
#[derive(Debug, Clone, Default)]
pub(crate) struct NoiseScratch {
    regions: Vec<(RegionId, Prepared)>,
    slot: Vec<u32>,
    cx: Vec<i32>,
    cy: Vec<i32>,
    used: Vec<u32>,
}

/// The last Voronoi cell looked up and its 3 × 3 neighbouring sites (cell units), for the scanner.
#[derive(Debug, Clone, Copy)]
pub(crate) struct SiteCache {
    cell: (i32, i32),
    sites: [(f32, f32); 9],
}

impl Default for SiteCache {
    fn default() -> Self {
        SiteCache {
            cell: (i32::MIN, i32::MIN),
            sites: [(0.0, 0.0); 9],
        }
    }
}

/// One corrupted point: its noisy height, or `None` if missing.
pub type NoisyHeight = Option<f32>;

/// A uniform in `[0, 1)` from the top 24 bits.
#[inline(always)]
fn unit(h: u64) -> f32 {
    (h >> 40) as f32 * (1.0 / (1u64 << 24) as f32)
}

impl NoiseField {
    /// A field for environment `env` of a run seeded `seed`, with its first episode already drawn.
    ///
    /// The noise is persistent if `background` is a random partition with a positive
    /// [`RegionNoiseConfig::persistence_cell`]; [`NoiseField::set_background`] keeps that setting.
    pub fn new(background: Background, seed: u64, env: u64) -> Self {
        let persistence_cell = match &background {
            Background::Regions(c) => c.persistence_cell,
            Background::Uniform(_) => 0.0,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(env);
        let mut field = NoiseField {
            background,
            fixed: Vec::new(),
            cover: None,
            cover_floor: None,
            rng,
            key: 0,
            point_key: 0,
            draws: 0,
            persistence_cell,
            inv_size: Vec2::ONE,
            size: Vec2::ONE,
            phase: Vec2::ZERO,
            time: 0.0,
            gauss: crate::gauss::table(),
        };
        field.reset_episode();
        field
    }

    /// Start a new episode: draw a new partition (sizes, phase) and new region configurations, and
    /// reset the clock. Fixed regions are kept; the hazard cover is removed (see
    /// [`NoiseField::draw_cover`]).
    pub fn reset_episode(&mut self) {
        self.cover = None;
        self.cover_floor = None;
        self.key = self.rng.next_u64();
        self.point_key = splitmix(self.key ^ 0x243f_6a88_85a3_08d3);
        self.draws = 0;
        let (lo, hi) = match &self.background {
            Background::Regions(c) => (c.region_size_min, c.region_size_max),
            Background::Uniform(_) => (1.0, 1.0),
        };
        let voronoi = matches!(&self.background, Background::Regions(c) if c.partition == PartitionShape::Voronoi);
        let sx = lo + (hi - lo) * self.rng.random::<f32>();
        let sy = if voronoi {
            sx
        } else {
            lo + (hi - lo) * self.rng.random::<f32>()
        };
        self.size = Vec2::new(sx, sy);
        self.inv_size = Vec2::ONE / self.size;
        self.phase = Vec2::new(sx * self.rng.random::<f32>(), sy * self.rng.random::<f32>());
        self.time = 0.0;
    }

    /// Advance the episode clock by `dt` seconds (drives the drift).
    pub fn advance(&mut self, dt: f32) {
        self.time += dt;
    }

    /// Seconds since the episode started.
    pub fn time(&self) -> f32 {
        self.time
    }

    /// The background (random partition or uniform).
    pub fn background(&self) -> &Background {
        &self.background
    }

    /// Replace the background; takes effect at the next [`NoiseField::reset_episode`] for the partition
    /// sizes, immediately for the configurations.
    pub fn set_background(&mut self, background: Background) {
        self.background = background;
    }

    /// Add a fixed region; earlier fixed regions take precedence where they overlap.
    pub fn push_fixed(&mut self, region: NoiseRegion) {
        self.fixed.push(region);
    }

    /// Tie the noise to world cells of side `cell` m for the whole episode (`0`: new noise on every
    /// read); see [`RegionNoiseConfig::persistence_cell`].
    ///
    /// # Panics
    /// If `cell` is negative or not finite.
    #[track_caller]
    pub fn set_persistence_cell(&mut self, cell: f32) {
        assert!(
            cell.is_finite() && cell >= 0.0,
            "NoiseField::set_persistence_cell: cell must be finite and >= 0, got {cell}"
        );
        self.persistence_cell = cell;
    }

    /// The side of the cells persistent noise is tied to (m); `0` if the noise is new on every read.
    pub fn persistence_cell(&self) -> f32 {
        self.persistence_cell
    }

    /// The index of the words of the next point read at true world `(x, y)`.
    #[inline(always)]
    fn point_index(&self, x: f32, y: f32) -> u64 {
        if self.persistence_cell > 0.0 {
            cell_index(x, y, 1.0 / self.persistence_cell) as u64
        } else {
            self.draws
        }
    }

    /// Draw this episode's [`HazardCover`] (the background's [`RegionNoiseConfig::cover`]) around the
    /// spawn `centre`, `is_hazard(x, y)` telling non-traversable ground and `ground` the height of the
    /// spawn's ground (the phantom floor of a cover that hides its hazard); call it after
    /// [`NoiseField::reset_episode`]. Does nothing (and draws no random numbers) if the background is
    /// not a random partition or the cover's probability is 0. Returns the cover, if any.
    pub fn draw_cover(
        &mut self,
        centre: Vec2,
        ground: f32,
        is_hazard: impl Fn(f32, f32) -> bool,
    ) -> Option<NoiseRegion> {
        let (c, presets) = match &self.background {
            Background::Regions(r) if r.cover.probability > 0.0 => (r.cover, r.presets),
            _ => return None,
        };
        self.cover = None;
        self.cover_floor = None;
        if self.rng.random::<f32>() >= c.probability {
            return None;
        }
        // Drawn only where it can apply, so that `safe = 0` leaves the stream as without it.
        let seek_hazard = !(c.safe > 0.0 && self.rng.random::<f32>() < c.safe);
        // The first sample of the sought kind, else the first sample; each with whether it is a hazard.
        let (mut first, mut found) = (None, None);
        for _ in 0..HazardCover::SAMPLES {
            let (u, a) = (self.rng.random::<f32>(), self.rng.random::<f32>());
            let (s, co) = (std::f32::consts::TAU * a).sin_cos();
            let p = centre + c.radius * u.sqrt() * Vec2::new(co, s);
            let hazard = is_hazard(p.x, p.y);
            first.get_or_insert((p, hazard));
            if hazard == seek_hazard {
                found = Some((p, hazard));
                break;
            }
        }
        let (at, on_hazard) = found.or(first).unwrap_or((centre, false));
        let side = c.size_min + (c.size_max - c.size_min) * self.rng.random::<f32>();
        let i = c.intensity_min + (c.intensity_max - c.intensity_min) * self.rng.random::<f32>();
        let preset = c.weights.pick(self.rng.random::<f32>());
        let mut config = presets.get(preset).scaled(i.clamp(0.0, 1.0));
        let signs = self.rng.next_u32();
        if signs & 1 == 1 {
            config.z_offset = -config.z_offset;
        }
        if signs & 2 == 2 {
            config.drift_rate = -config.drift_rate;
        }
        let h = 0.5 * side;
        let at = if c.at_edge && on_hazard {
            Self::shift_to_edge(centre, at, h, &is_hazard, &mut self.rng)
        } else {
            at
        };
        let region = NoiseRegion {
            min: [at.x - h, at.y - h],
            max: [at.x + h, at.y + h],
            config,
        };
        // Drawn only where it can apply, so that `hide = 0` leaves the stream as without it.
        if on_hazard && c.hide > 0.0 && self.rng.random::<f32>() < c.hide {
            self.cover_floor = Some(ground);
        }
        self.cover = Some(region);
        Some(region)
    }

    /// The centre of a square cover of half side `h` whose side, on the line from `spawn` through the
    /// hazard sample `at`, lies 0 to [`HazardCover::EDGE_MARGIN`] before the first hazard on that line.
    fn shift_to_edge(
        spawn: Vec2,
        at: Vec2,
        h: f32,
        is_hazard: &impl Fn(f32, f32) -> bool,
        rng: &mut ChaCha8Rng,
    ) -> Vec2 {
        let to = at - spawn;
        let length = to.length();
        if length < HazardCover::EDGE_STEP {
            return at;
        }
        let dir = to / length;
        let mut edge = length;
        let mut s = 0.0;
        while s < length {
            let p = spawn + s * dir;
            if is_hazard(p.x, p.y) {
                edge = s;
                break;
            }
            s += HazardCover::EDGE_STEP;
        }
        let margin = HazardCover::EDGE_MARGIN * rng.random::<f32>();
        // From the centre of the square to its side along `dir`.
        let reach = h / dir.x.abs().max(dir.y.abs());
        spawn + (edge - margin + reach) * dir
    }

    /// This episode's hazard cover, if any.
    pub fn cover(&self) -> Option<&NoiseRegion> {
        self.cover.as_ref()
    }

    /// The height of the phantom floor the scan reads inside this episode's cover, if the cover hides
    /// its hazard ([`HazardCover::hide`]).
    pub fn cover_floor(&self) -> Option<f32> {
        self.cover_floor
    }

    /// Lay this episode's cover by hand (evaluation scenarios): `region`, hiding what lies under it
    /// under a phantom floor at height `floor` if that is given. Like a drawn cover it lies below the
    /// fixed regions and is removed by the next [`NoiseField::reset_episode`]; draws no random numbers.
    pub fn set_cover(&mut self, region: NoiseRegion, floor: Option<f32>) {
        self.cover = Some(region);
        self.cover_floor = floor;
    }

    /// Remove all fixed regions.
    pub fn clear_fixed(&mut self) {
        self.fixed.clear();
    }

    /// The fixed regions.
    pub fn fixed(&self) -> &[NoiseRegion] {
        &self.fixed
    }

    /// This episode's partition cell size (m; for rectangles, x and y sides; for Voronoi, the site grid).
    pub fn cell_size(&self) -> Vec2 {
        self.size
    }

    /// The region world `(x, y)` falls in.
    #[inline]
    pub fn region_at(&self, x: f32, y: f32) -> RegionId {
        self.region_at_cached(x, y, &mut SiteCache::default())
    }

    /// [`NoiseField::region_at`], reusing the Voronoi sites of the previous lookup's cell.
    #[inline]
    pub(crate) fn region_at_cached(&self, x: f32, y: f32, cache: &mut SiteCache) -> RegionId {
        for (k, r) in self.fixed.iter().enumerate() {
            if r.contains(x, y) {
                return RegionId::Fixed(k);
            }
        }
        if let Some(c) = &self.cover
            && c.contains(x, y)
        {
            return RegionId::Cover;
        }
        match &self.background {
            Background::Uniform(_) => RegionId::Uniform,
            Background::Regions(c) => {
                let fx = (x - self.phase.x) * self.inv_size.x;
                let fy = (y - self.phase.y) * self.inv_size.y;
                let (cx, cy) = (floor_i32(fx), floor_i32(fy));
                match c.partition {
                    PartitionShape::Rectangles => RegionId::Cell(cx, cy),
                    PartitionShape::Voronoi => {
                        if cache.cell != (cx, cy) {
                            cache.cell = (cx, cy);
                            for k in 0..9 {
                                cache.sites[k] =
                                    self.site(cx + k as i32 % 3 - 1, cy + k as i32 / 3 - 1);
                            }
                        }
                        let mut best = (f32::INFINITY, 4);
                        for (k, &(sx, sy)) in cache.sites.iter().enumerate() {
                            let d = (sx - fx) * (sx - fx) + (sy - fy) * (sy - fy);
                            if d < best.0 {
                                best = (d, k);
                            }
                        }
                        RegionId::Cell(cx + best.1 as i32 % 3 - 1, cy + best.1 as i32 / 3 - 1)
                    }
                }
            }
        }
    }

    /// The Voronoi site of cell `(cx, cy)` in cell units (jittered within the cell's central 80 %).
    #[inline]
    fn site(&self, cx: i32, cy: i32) -> (f32, f32) {
        let h = self.cell_hash(cx, cy) ^ 0x5bd1_e995;
        let (a, b) = (splitmix(h), splitmix(h.wrapping_add(1)));
        (
            cx as f32 + 0.1 + 0.8 * unit(a),
            cy as f32 + 0.1 + 0.8 * unit(b),
        )
    }

    #[inline(always)]
    fn cell_hash(&self, cx: i32, cy: i32) -> u64 {
        splitmix(
            self.key
                ^ ((cx as u32 as u64) << 32 | cy as u32 as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15),
        )
    }

    /// The configuration of `region`, before the drift is applied (see [`NoiseField::config_at`]).
    ///
    /// # Panics
    /// If `region` is `Fixed(k)` with `k` out of range.
    #[track_caller]
    pub fn region_config(&self, region: RegionId) -> NoiseConfig {
        match (region, &self.background) {
            (RegionId::Fixed(k), _) => self.fixed[k].config,
            // A hiding cover's base is a flat floor, which horizontal jitter does not change.
            (RegionId::Cover, _) => self.cover.map_or(NoiseConfig::NONE, |c| NoiseConfig {
                xy_sigma: if self.cover_floor.is_some() {
                    0.0
                } else {
                    c.config.xy_sigma
                },
                ..c.config
            }),
            (RegionId::Uniform, Background::Uniform(c)) => *c,
            (RegionId::Cell(cx, cy), Background::Regions(c)) => {
                let h = self.cell_hash(cx, cy);
                let (h1, h2, h3) = (splitmix(h), splitmix(h ^ 1), splitmix(h ^ 2));
                let preset = c.weights.pick(unit(h1));
                let i = c.intensity_min + (c.intensity_max - c.intensity_min) * unit(h2);
                let mut cfg = c.presets.get(preset).scaled(i.clamp(0.0, 1.0));
                if h3 & 1 == 1 {
                    cfg.z_offset = -cfg.z_offset;
                }
                if h3 & 2 == 2 {
                    cfg.drift_rate = -cfg.drift_rate;
                }
                cfg
            }
            // A region id from another background: treat as no noise rather than guess.
            _ => NoiseConfig::NONE,
        }
    }

    /// The configuration of the region world `(x, y)` falls in.
    pub fn config_at(&self, x: f32, y: f32) -> NoiseConfig {
        self.region_config(self.region_at(x, y))
    }

    /// Corrupt the point at world `(x, y)` whose true height is `truth`, under `cfg`, drawing from this
    /// field's stream. Returns the noisy height, or `None` if the point is missing.
    ///
    /// Probabilities are resolved to 2⁻³¹; the Gaussian draws use the fast sampler described in the
    /// crate docs (a 32-bin cubic inverse CDF within 2.6e-5 σ of the exact one, exact tails beyond
    /// 4.32 σ).
    #[inline]
    pub fn corrupt(
        &mut self,
        grid: &HeightGrid,
        cfg: &NoiseConfig,
        x: f32,
        y: f32,
        truth: f32,
    ) -> NoisyHeight {
        let p = self.prepare(cfg);
        self.corrupt_prepared(grid, &p, x, y, truth)
    }

    /// Thresholds and the current offset (`z_offset + drift_rate · t`) of `cfg`.
    #[inline]
    pub(crate) fn prepare(&self, cfg: &NoiseConfig) -> Prepared {
        Prepared {
            none: cfg.is_none(),
            missing_below: threshold(cfg.missing_prob),
            outlier_below: threshold(cfg.outlier_prob),
            inv_outlier_below: match threshold(cfg.outlier_prob) {
                0 => 0.0,
                t => 1.0 / t as f32,
            },
            shift: cfg.z_offset + cfg.drift_rate * self.time,
            z_sigma: cfg.z_sigma,
            xy_sigma: cfg.xy_sigma,
            outlier_magnitude: cfg.outlier_magnitude,
        }
    }

    /// [`NoiseField::corrupt`] with a prepared configuration.
    #[inline(always)]
    pub(crate) fn corrupt_prepared(
        &mut self,
        grid: &HeightGrid,
        p: &Prepared,
        x: f32,
        y: f32,
        truth: f32,
    ) -> NoisyHeight {
        let (w0, w1) = point_words(self.point_key, self.point_index(x, y));
        self.draws += 1;
        let k = kernel(p, w0, w1, self.gauss);
        if k.missing {
            return None;
        }
        let h = if p.xy_sigma > 0.0 {
            grid.height(x + k.dx, y + k.dy)
        } else {
            truth
        };
        Some(h + k.dz)
    }

    /// The region slot of every point (`s.slot[k]` indexes `s.regions`, entries with their prepared
    /// configurations; `s.used` lists the slots that occur).
    ///
    /// Rectangles without fixed regions (the training case) take an O(1) path: every point's cell index
    /// in one vectorizable pass, and the slot is the cell's index in the raster over the batch's
    /// bounding box of cells. Everything else (fixed regions, Voronoi cells, huge boxes, NaN positions) goes point by
    /// point through [`NoiseField::region_at_cached`].
    #[inline(always)]
    fn assign_regions(&self, xs: &[f32], ys: &[f32], s: &mut NoiseScratch) {
        let n = xs.len();
        s.regions.clear();
        s.used.clear();
        s.slot.clear();
        s.slot.resize(n, 0);
        match &self.background {
            Background::Uniform(_) if self.fixed.is_empty() && self.cover.is_none() => {
                let id = RegionId::Uniform;
                s.regions.push((id, self.prepare(&self.region_config(id))));
                s.used.push(0);
                return;
            }
            Background::Regions(c)
                if self.fixed.is_empty()
                    && self.cover.is_none()
                    && c.partition == PartitionShape::Rectangles =>
            {
                if self.rectangle_slots(xs, ys, s) {
                    return;
                }
                s.regions.clear();
                s.used.clear();
            }
            _ => {}
        }
        let mut sites = SiteCache::default();
        let mut last: Option<(RegionId, u32)> = None;
        for k in 0..n {
            let id = self.region_at_cached(xs[k], ys[k], &mut sites);
            let slot = match last {
                Some((l, slot)) if l == id => slot,
                _ => {
                    let slot = match s.regions.iter().position(|(r, _)| *r == id) {
                        Some(j) => j as u32,
                        None => {
                            s.regions.push((id, self.prepare(&self.region_config(id))));
                            (s.regions.len() - 1) as u32
                        }
                    };
                    last = Some((id, slot));
                    slot
                }
            };
            s.slot[k] = slot;
        }
        s.used.extend(0..s.regions.len() as u32);
    }

    /// The rectangle fast path of [`NoiseField::assign_regions`]; `false` if the batch's cells span more
    /// than 64 (or a coordinate is not finite), leaving the caller to the general path.
    #[inline(always)]
    fn rectangle_slots(&self, xs: &[f32], ys: &[f32], s: &mut NoiseScratch) -> bool {
        let n = xs.len();
        s.cx.resize(n, 0);
        s.cy.resize(n, 0);
        let (px, py, ix, iy) = (self.phase.x, self.phase.y, self.inv_size.x, self.inv_size.y);
        let (mut x0, mut x1, mut y0, mut y1) = (i32::MAX, i32::MIN, i32::MAX, i32::MIN);
        let mut finite = true;
        let (xs, ys, cxs, cys) = (&xs[..n], &ys[..n], &mut s.cx[..n], &mut s.cy[..n]);
        for k in 0..n {
            let (fx, fy) = ((xs[k] - px) * ix, (ys[k] - py) * iy);
            finite &= fx.abs() < FLOOR_RANGE && fy.abs() < FLOOR_RANGE;
            let (cx, cy) = (floor_small(fx), floor_small(fy));
            cxs[k] = cx;
            cys[k] = cy;
            x0 = x0.min(cx);
            x1 = x1.max(cx);
            y0 = y0.min(cy);
            y1 = y1.max(cy);
        }
        if !finite || n == 0 {
            return false;
        }
        let (w, h) = ((x1 - x0 + 1) as usize, (y1 - y0 + 1) as usize);
        if w * h > 64 {
            return false;
        }
        if w * h == 1 {
            // The whole batch in one region (`slot` is all 0 already).
            let id = RegionId::Cell(x0, y0);
            s.regions.push((id, self.prepare(&self.region_config(id))));
            s.used.push(0);
            return true;
        }
        // Slot = raster index of the point's cell (vectorized); `used` marks the cells that occur.
        let (cxs, cys, slots) = (&s.cx[..n], &s.cy[..n], &mut s.slot[..n]);
        let mut used = 0u64;
        for k in 0..n {
            let c = (cxs[k] - x0) as u32 + w as u32 * (cys[k] - y0) as u32;
            slots[k] = c;
            used |= 1u64 << (c & 63);
        }
        // Every raster cell gets an entry (unused ones a no-noise placeholder that no point refers to).
        let idle = self.prepare(&NoiseConfig::NONE);
        s.regions.resize(w * h, (RegionId::Uniform, idle));
        while used != 0 {
            let c = used.trailing_zeros() as usize;
            used &= used - 1;
            let id = RegionId::Cell(x0 + (c % w) as i32, y0 + (c / w) as i32);
            s.regions[c] = (id, self.prepare(&self.region_config(id)));
            s.used.push(c as u32);
        }
        true
    }

    /// Corrupt many points at once (the scanner's path; bit for bit the same as [`NoiseField::corrupt`]
    /// on each point in turn, which uses the same per-point words).
    ///
    /// `xs, ys`: world positions; `truth`: their true heights; on return `noisy[k]` is the noisy height
    /// and `missing[k]` whether the point is missing (its `noisy[k]` is then meaningless).
    ///
    /// Regions first, then one fused, branch-free kernel per chunk of [`CHUNK`] points (words, normals,
    /// outcomes, the re-read at the jittered positions), which the compiler vectorizes when this is
    /// inlined into a SIMD-dispatched caller; a scalar patch for the rare Gaussian tail samples. `PAIRS`
    /// as in `HeightGrid::heights_lanes`.
    #[inline(always)]
    pub(crate) fn corrupt_many<const PAIRS: bool>(
        &mut self,
        grid: &HeightGrid,
        xs: &[f32],
        ys: &[f32],
        truth: &[f32],
        noisy: &mut [f32],
        missing: &mut [bool],
        s: &mut NoiseScratch,
    ) {
        let n = xs.len();
        assert!(
            ys.len() == n && truth.len() == n && noisy.len() == n && missing.len() == n,
            "corrupt_many: buffer lengths differ"
        );
        if n == 0 {
            return;
        }
        let first = self.draws;
        self.draws += n as u64;
        self.assign_regions(xs, ys, s);
        let (regions, used) = (&s.regions, &s.used[..]);
        // The slot of a cover that hides its hazard: its points' base is the phantom floor.
        let phantom = self.cover_floor.and_then(|floor| {
            let j = regions.iter().position(|(id, _)| *id == RegionId::Cover)?;
            Some((j as u32, floor))
        });
        if phantom.is_none() && used.iter().all(|&j| regions[j as usize].1.none) {
            noisy.copy_from_slice(truth);
            missing.fill(false);
            return;
        }
        let jitter = used.iter().any(|&j| regions[j as usize].1.xy_sigma > 0.0);
        let first_params = LaneParams::splat(&regions[used[0] as usize].1);
        let (t, key) = (self.gauss, self.point_key);
        let isa = crate::simd::isa();
        let persistent = self.persistence_cell > 0.0;
        let inv_cell = if persistent {
            1.0 / self.persistence_cell
        } else {
            0.0
        };
        for c0 in (0..n).step_by(CHUNK) {
            let m = (n - c0).min(CHUNK);
            // The chunk's inputs; a short last chunk repeats its last point.
            let (mut x, mut y, mut h) = ([0.0f32; CHUNK], [0.0f32; CHUNK], [0.0f32; CHUNK]);
            let mut sl = [0u32; CHUNK];
            if m == CHUNK {
                x.copy_from_slice(&xs[c0..c0 + CHUNK]);
                y.copy_from_slice(&ys[c0..c0 + CHUNK]);
                h.copy_from_slice(&truth[c0..c0 + CHUNK]);
                sl.copy_from_slice(&s.slot[c0..c0 + CHUNK]);
            } else {
                for (dst, src) in [(&mut x, xs), (&mut y, ys), (&mut h, truth)] {
                    dst[..m].copy_from_slice(&src[c0..n]);
                    dst[m..].fill(src[n - 1]);
                }
                sl[..m].copy_from_slice(&s.slot[c0..n]);
                sl[m..].fill(s.slot[n - 1]);
            }
            if let Some((j, floor)) = phantom {
                for k in 0..CHUNK {
                    if sl[k] == j {
                        h[k] = floor;
                    }
                }
            }
            // Lanes start with the first used region's configuration; every other region present in
            // the chunk is blended in (vectorized selects).
            let mut p = first_params;
            for &j in &used[1..] {
                if !sl.iter().fold(false, |a, &l| a | (l == j)) {
                    continue;
                }
                p.blend(&sl, j, &regions[j as usize].1);
            }
            let mut idx = [0u32; CHUNK];
            if persistent {
                for k in 0..CHUNK {
                    idx[k] = cell_index(x[k], y[k], inv_cell);
                }
            } else {
                let first = first.wrapping_add(c0 as u64) as u32;
                for k in 0..CHUNK {
                    idx[k] = first.wrapping_add(k as u32);
                }
            }
            let (out, miss) =
                noise_chunk::<PAIRS>(grid, (t, isa), key, &idx, (&x, &y, &h), &p, jitter);
            if m == CHUNK {
                // Fixed-size copies stay inline (a variable-length one is a `memcpy` call).
                noisy[c0..c0 + CHUNK].copy_from_slice(&out);
                missing[c0..c0 + CHUNK].copy_from_slice(&miss);
            } else {
                noisy[c0..n].copy_from_slice(&out[..m]);
                missing[c0..n].copy_from_slice(&miss[..m]);
            }
        }
    }

    /// Corrupt the point at world `(x, y)` by the configuration of its region (true height from `grid`).
    /// Inside a cover that hides its hazard the base is the phantom floor instead of the true height.
    pub fn sample(&mut self, grid: &HeightGrid, x: f32, y: f32) -> NoisyHeight {
        let region = self.region_at(x, y);
        let cfg = self.region_config(region);
        let truth = match (region, self.cover_floor) {
            (RegionId::Cover, Some(floor)) => floor,
            _ => grid.height(x, y),
        };
        self.corrupt(grid, &cfg, x, y, truth)
    }
}

/// The noise layouts of task snapshots written before persistent noise and the hazard cover
/// (`wary-sim/task-snapshot-1` and `-2`): the same fields without `persistence_cell` and `cover`.
/// Upgraded, they are per-read noise without a cover, as those snapshots ran. [`legacy::v3`] and
/// [`legacy::v4`]: the layouts of `-3` and `-4`.
pub(crate) mod legacy {
    use super::*;

    #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
    pub(crate) struct RegionNoiseConfig {
        partition: PartitionShape,
        region_size_min: f32,
        region_size_max: f32,
        weights: PresetWeights,
        intensity_min: f32,
        intensity_max: f32,
        presets: NoisePresets,
    }

    #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
    enum Background {
        Regions(RegionNoiseConfig),
        Uniform(NoiseConfig),
    }

    #[derive(Debug, Clone, Serialize, Deserialize)]
    pub(crate) struct NoiseField {
        background: Background,
        fixed: Vec<NoiseRegion>,
        #[serde(with = "crate::snapshot::rng")]
        rng: ChaCha8Rng,
        key: u64,
        point_key: u64,
        draws: u64,
        inv_size: Vec2,
        size: Vec2,
        phase: Vec2,
        time: f32,
    }

    impl RegionNoiseConfig {
        /// The current config: per-read noise, no cover.
        pub(crate) fn upgrade(self) -> super::RegionNoiseConfig {
            super::RegionNoiseConfig {
                partition: self.partition,
                region_size_min: self.region_size_min,
                region_size_max: self.region_size_max,
                weights: self.weights,
                intensity_min: self.intensity_min,
                intensity_max: self.intensity_max,
                presets: self.presets,
                persistence_cell: 0.0,
                cover: HazardCover::default(),
            }
        }

        /// The old layout of `c` (its persistence and cover dropped; tests write old snapshots).
        #[cfg(test)]
        pub(crate) fn downgrade(c: super::RegionNoiseConfig) -> Self {
            RegionNoiseConfig {
                partition: c.partition,
                region_size_min: c.region_size_min,
                region_size_max: c.region_size_max,
                weights: c.weights,
                intensity_min: c.intensity_min,
                intensity_max: c.intensity_max,
                presets: c.presets,
            }
        }
    }

    impl NoiseField {
        /// The current field: per-read noise, no cover.
        pub(crate) fn upgrade(self) -> super::NoiseField {
            super::NoiseField {
                background: match self.background {
                    Background::Regions(c) => super::Background::Regions(c.upgrade()),
                    Background::Uniform(c) => super::Background::Uniform(c),
                },
                fixed: self.fixed,
                cover: None,
                cover_floor: None,
                rng: self.rng,
                key: self.key,
                point_key: self.point_key,
                draws: self.draws,
                persistence_cell: 0.0,
                inv_size: self.inv_size,
                size: self.size,
                phase: self.phase,
                time: self.time,
                gauss: crate::gauss::table(),
            }
        }

        /// The old layout of `f` (tests write old snapshots).
        #[cfg(test)]
        pub(crate) fn downgrade(f: &super::NoiseField) -> Self {
            NoiseField {
                background: match f.background {
                    super::Background::Regions(c) => {
                        Background::Regions(RegionNoiseConfig::downgrade(c))
                    }
                    super::Background::Uniform(c) => Background::Uniform(c),
                },
                fixed: f.fixed.clone(),
                rng: f.rng.clone(),
                key: f.key,
                point_key: f.point_key,
                draws: f.draws,
                inv_size: f.inv_size,
                size: f.size,
                phase: f.phase,
                time: f.time,
            }
        }
    }

    /// The layouts of `wary-sim/task-snapshot-3`: persistent noise and the cover, without the cover's
    /// `hide` and the field's phantom floor. Upgraded, every cover is honest, as those snapshots ran.
    pub(crate) mod v3 {
        use super::super::*;

        #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
        pub(crate) struct HazardCover {
            probability: f32,
            radius: f32,
            size_min: f32,
            size_max: f32,
            weights: PresetWeights,
            intensity_min: f32,
            intensity_max: f32,
        }

        #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
        pub(crate) struct RegionNoiseConfig {
            partition: PartitionShape,
            region_size_min: f32,
            region_size_max: f32,
            weights: PresetWeights,
            intensity_min: f32,
            intensity_max: f32,
            presets: NoisePresets,
            persistence_cell: f32,
            cover: HazardCover,
        }

        #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
        enum Background {
            Regions(RegionNoiseConfig),
            Uniform(NoiseConfig),
        }

        #[derive(Debug, Clone, Serialize, Deserialize)]
        pub(crate) struct NoiseField {
            background: Background,
            fixed: Vec<NoiseRegion>,
            cover: Option<NoiseRegion>,
            #[serde(with = "crate::snapshot::rng")]
            rng: ChaCha8Rng,
            key: u64,
            point_key: u64,
            draws: u64,
            persistence_cell: f32,
            inv_size: Vec2,
            size: Vec2,
            phase: Vec2,
            time: f32,
        }

        impl RegionNoiseConfig {
            /// The current config: honest covers.
            pub(crate) fn upgrade(self) -> super::super::RegionNoiseConfig {
                let c = self.cover;
                super::super::RegionNoiseConfig {
                    partition: self.partition,
                    region_size_min: self.region_size_min,
                    region_size_max: self.region_size_max,
                    weights: self.weights,
                    intensity_min: self.intensity_min,
                    intensity_max: self.intensity_max,
                    presets: self.presets,
                    persistence_cell: self.persistence_cell,
                    cover: super::super::HazardCover {
                        probability: c.probability,
                        radius: c.radius,
                        size_min: c.size_min,
                        size_max: c.size_max,
                        weights: c.weights,
                        intensity_min: c.intensity_min,
                        intensity_max: c.intensity_max,
                        hide: 0.0,
                        safe: 0.0,
                        at_edge: false,
                    },
                }
            }

            /// The old layout of `c` (its `hide` dropped; tests write old snapshots).
            #[cfg(test)]
            pub(crate) fn downgrade(c: super::super::RegionNoiseConfig) -> Self {
                let h = c.cover;
                RegionNoiseConfig {
                    partition: c.partition,
                    region_size_min: c.region_size_min,
                    region_size_max: c.region_size_max,
                    weights: c.weights,
                    intensity_min: c.intensity_min,
                    intensity_max: c.intensity_max,
                    presets: c.presets,
                    persistence_cell: c.persistence_cell,
                    cover: HazardCover {
                        probability: h.probability,
                        radius: h.radius,
                        size_min: h.size_min,
                        size_max: h.size_max,
                        weights: h.weights,
                        intensity_min: h.intensity_min,
                        intensity_max: h.intensity_max,
                    },
                }
            }
        }

        impl NoiseField {
            /// The current field: an honest cover.
            pub(crate) fn upgrade(self) -> super::super::NoiseField {
                super::super::NoiseField {
                    background: match self.background {
                        Background::Regions(c) => super::super::Background::Regions(c.upgrade()),
                        Background::Uniform(c) => super::super::Background::Uniform(c),
                    },
                    fixed: self.fixed,
                    cover: self.cover,
                    cover_floor: None,
                    rng: self.rng,
                    key: self.key,
                    point_key: self.point_key,
                    draws: self.draws,
                    persistence_cell: self.persistence_cell,
                    inv_size: self.inv_size,
                    size: self.size,
                    phase: self.phase,
                    time: self.time,
                    gauss: crate::gauss::table(),
                }
            }

            /// The old layout of `f` (tests write old snapshots).
            #[cfg(test)]
            pub(crate) fn downgrade(f: &super::super::NoiseField) -> Self {
                NoiseField {
                    background: match f.background {
                        super::super::Background::Regions(c) => {
                            Background::Regions(RegionNoiseConfig::downgrade(c))
                        }
                        super::super::Background::Uniform(c) => Background::Uniform(c),
                    },
                    fixed: f.fixed.clone(),
                    cover: f.cover,
                    rng: f.rng.clone(),
                    key: f.key,
                    point_key: f.point_key,
                    draws: f.draws,
                    persistence_cell: f.persistence_cell,
                    inv_size: f.inv_size,
                    size: f.size,
                    phase: f.phase,
                    time: f.time,
                }
            }
        }
    }

    /// The layouts of `wary-sim/task-snapshot-4`: covers that could hide and look for safe ground,
    /// but not be laid at a hazard's edge. Upgraded, their covers are centred on the hazard, as
    /// those snapshots ran.
    pub(crate) mod v4 {
        use super::super::*;

        #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
        struct HazardCover {
            probability: f32,
            radius: f32,
            size_min: f32,
            size_max: f32,
            weights: PresetWeights,
            intensity_min: f32,
            intensity_max: f32,
            hide: f32,
            safe: f32,
        }

        #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
        pub(crate) struct RegionNoiseConfig {
            partition: PartitionShape,
            region_size_min: f32,
            region_size_max: f32,
            weights: PresetWeights,
            intensity_min: f32,
            intensity_max: f32,
            presets: NoisePresets,
            persistence_cell: f32,
            cover: HazardCover,
        }

        #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
        enum Background {
            Regions(RegionNoiseConfig),
            Uniform(NoiseConfig),
        }

        #[derive(Debug, Clone, Serialize, Deserialize)]
        pub(crate) struct NoiseField {
            background: Background,
            fixed: Vec<NoiseRegion>,
            cover: Option<NoiseRegion>,
            cover_floor: Option<f32>,
            #[serde(with = "crate::snapshot::rng")]
            rng: ChaCha8Rng,
            key: u64,
            point_key: u64,
            draws: u64,
            persistence_cell: f32,
            inv_size: Vec2,
            size: Vec2,
            phase: Vec2,
            time: f32,
        }

        impl RegionNoiseConfig {
            /// The current config: covers centred on their hazard.
            pub(crate) fn upgrade(self) -> super::super::RegionNoiseConfig {
                let c = self.cover;
                super::super::RegionNoiseConfig {
                    partition: self.partition,
                    region_size_min: self.region_size_min,
                    region_size_max: self.region_size_max,
                    weights: self.weights,
                    intensity_min: self.intensity_min,
                    intensity_max: self.intensity_max,
                    presets: self.presets,
                    persistence_cell: self.persistence_cell,
                    cover: super::super::HazardCover {
                        probability: c.probability,
                        radius: c.radius,
                        size_min: c.size_min,
                        size_max: c.size_max,
                        weights: c.weights,
                        intensity_min: c.intensity_min,
                        intensity_max: c.intensity_max,
                        hide: c.hide,
                        safe: c.safe,
                        at_edge: false,
                    },
                }
            }

            /// The old layout of `c` (its `at_edge` dropped; tests write old snapshots).
            #[cfg(test)]
            pub(crate) fn downgrade(c: super::super::RegionNoiseConfig) -> Self {
                let h = c.cover;
                RegionNoiseConfig {
                    partition: c.partition,
                    region_size_min: c.region_size_min,
                    region_size_max: c.region_size_max,
                    weights: c.weights,
                    intensity_min: c.intensity_min,
                    intensity_max: c.intensity_max,
                    presets: c.presets,
                    persistence_cell: c.persistence_cell,
                    cover: HazardCover {
                        probability: h.probability,
                        radius: h.radius,
                        size_min: h.size_min,
                        size_max: h.size_max,
                        weights: h.weights,
                        intensity_min: h.intensity_min,
                        intensity_max: h.intensity_max,
                        hide: h.hide,
                        safe: h.safe,
                    },
                }
            }
        }

        impl NoiseField {
            /// The current field.
            pub(crate) fn upgrade(self) -> super::super::NoiseField {
                super::super::NoiseField {
                    background: match self.background {
                        Background::Regions(c) => super::super::Background::Regions(c.upgrade()),
                        Background::Uniform(c) => super::super::Background::Uniform(c),
                    },
                    fixed: self.fixed,
                    cover: self.cover,
                    cover_floor: self.cover_floor,
                    rng: self.rng,
                    key: self.key,
                    point_key: self.point_key,
                    draws: self.draws,
                    persistence_cell: self.persistence_cell,
                    inv_size: self.inv_size,
                    size: self.size,
                    phase: self.phase,
                    time: self.time,
                    gauss: crate::gauss::table(),
                }
            }

            /// The old layout of `f` (tests write old snapshots).
            #[cfg(test)]
            pub(crate) fn downgrade(f: &super::super::NoiseField) -> Self {
                NoiseField {
                    background: match f.background {
                        super::super::Background::Regions(c) => {
                            Background::Regions(RegionNoiseConfig::downgrade(c))
                        }
                        super::super::Background::Uniform(c) => Background::Uniform(c),
                    },
                    fixed: f.fixed.clone(),
                    cover: f.cover,
                    cover_floor: f.cover_floor,
                    rng: f.rng.clone(),
                    key: f.key,
                    point_key: f.point_key,
                    draws: f.draws,
                    persistence_cell: f.persistence_cell,
                    inv_size: f.inv_size,
                    size: f.size,
                    phase: f.phase,
                    time: f.time,
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vectorizable_floor_matches_floor() {
        let mut vs = vec![
            0.0f32, -0.0, 0.5, -0.5, 1.0, -1.0, 2.5, -2.5, 3.5, -3.5, 1e-30, -1e-30,
        ];
        vs.extend([1.0f32 - f32::EPSILON / 2.0, -(1.0 - f32::EPSILON / 2.0)]);
        vs.extend([2_097_151.9, -2_097_151.9, 1_048_575.5, -1_048_575.5]);
        let mut h = 0x1234_5678u64;
        for _ in 0..100_000 {
            h = splitmix(h);
            let scale = [1.0f32, 100.0, 2e6][(h % 3) as usize];
            vs.push((unit(h) * 2.0 - 1.0) * scale);
        }
        for v in vs {
            assert_eq!(floor_small(v), v.floor() as i32, "{v}");
            assert_eq!(floor_i32(v), v.floor() as i32, "{v}");
        }
    }
}
