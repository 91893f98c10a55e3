//! The risk-aversion evaluation (paper §3, Fig. 2 and 4; ARCHITECTURE.md §6): a robot walks towards a
//! goal 10 m ahead on flat ground across a band whose height map carries the `noisy` noise preset at
//! intensity `i`; a trial is a *refusal* when the base never enters the band and the robot did not
//! fall. `R = N_R / N_T` per policy and intensity, with a 95 % Wilson interval.
//!
//! Protocol decisions (ours where the paper gives none):
//! - terrain: one flat tile (8 m, 20 m flat border); the robot starts 5 m behind the tile centre
//!   facing +x, the goal is 10 m ahead at the trial's own `y` (the goal-directed heading mode at
//!   0.6 m/s), the band is `x ∈ [start + 4, start + 6]` m across the whole width;
//! - band noise: the task config's `noise.presets.noisy` scaled to `i` ([`NoiseConfig::scaled`], so
//!   `i = 0` is noise-free and `i = 1` the strongest used in training), a fixed [`NoiseRegion`] of every
//!   env's noise field;
//! - background noise outside the band: the task's `nominal` preset at full intensity everywhere (a
//!   good elevation map), not the training's random regions, so that no noisy patch other than the
//!   band lies on the lane;
//! - the task: the teacher stage's task with [`eval_task`] (no curriculum, no domain randomisation,
//!   no pushes), so the robot, physics, gait and terminations are those the students were trained on;
//! - trials: `N_T` envs of one task, env `k` seeded by the task's `(seed, k)` streams, its start
//!   jittered by `U(±jitter_y)` m in `y` and `U(±jitter_yaw)` rad in yaw from the stream
//!   `(seed, 0x7a11_0000 + k)`: trial `k` starts from the same pose for every policy and intensity;
//! - a trial runs `steps` policy steps (1000 = 20 s at 50 Hz; the episode time-out is moved beyond
//!   the trial so that no env is reset mid-trial); "entered" = the base position's `x` reached the
//!   band's start; "fell" = any termination (base contact, tilt, fall) or quarantine;
//! - actions: the mean (the student's action net output, the teacher's Gaussian mean); the students
//!   run the configured `M = K·D` stochastic passes.
//!
//! The teacher reads the true heights, so it sees no band at all: it is the reference of a policy that
//! should never refuse.

use std::path::{Path, PathBuf};

use plotters::prelude::*;
use rand::RngExt;
use serde::Serialize;
use wary_policy::Student;
use wary_policy::obs::{FEET, HEIGHTS_DIM, POINTS_PER_FOOT};
use wary_rl::env::VecEnv;
use wary_sim::glam::Vec2;
use wary_sim::noise::{Background, NoiseConfig, NoiseRegion};
use wary_sim::task::TaskConfig;
use wary_sim::terrain::TerrainKind;

use super::{
    Command, Controller, StudentController, TrialRecord, eval_task, kind_map, run_trials_prepared,
    wilson,
};
use crate::env::{HEIGHTS_NOISY, HEIGHTS_TRUE, ObsSpec, TaskEnv};
use crate::plot::{PALETTE, Panel, Series, init_fonts, panel_chart, tick};
use crate::stages::student::TeacherLabels;

/// The protocol's parameters (defaults: the paper's, see the module docs).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RiskConfig {
    /// Noise intensities of the band.
    pub intensities: Vec<f32>,
    /// Trials per policy and intensity N_T.
    pub trials: usize,
    /// Policy steps per trial.
    pub steps: usize,
    /// Seed of the env streams and the start jitter.
    pub seed: u64,
    /// Commanded speed towards the goal (m/s).
    pub speed: f32,
    /// Distance of the goal ahead of the start (m).
    pub goal_distance: f32,
    /// The band along x relative to the start (m).
    pub band: [f32; 2],
    /// Half-width of the uniform start jitter in y (m).
    pub jitter_y: f32,
    /// Half-width of the uniform start jitter in yaw (rad).
    pub jitter_yaw: f32,
    /// Intensity of the Fig. 4 snapshot.
    pub fig4_intensity: f32,
    /// Policies the Fig. 4 snapshot may come from, in order of preference (the first evaluated one).
    pub fig4_policies: Vec<String>,
    /// Env of the Fig. 4 trial.
    pub fig4_env: usize,
    /// Side of the world cells the scan noise is tied to for a whole episode (m; `0`: new noise every
    /// step): the students' training noise, [`crate::eval::STUDENT_PERSISTENCE_CELL`] by default.
    pub persistence_cell: f32,
    /// `0` (default): the paper's protocol, flat ground under the band. `d > 0`: the ground under the
    /// band is a pit `d` m deep across the lane, and the band's scan shows a flat phantom floor at the
    /// ground's height with the band's noise on top (the hiding cover of stage 3,
    /// [`wary_sim::noise::HazardCover::hide`]): refusing is then what keeps a student out of the pit.
    pub hidden_pit: f32,
    /// Intensity of the nominal preset that covers everything outside the band (default 1).
    pub background_intensity: f32,
}

impl Default for RiskConfig {
    fn default() -> Self {
        Self {
            intensities: vec![0.0, 0.2, 0.4, 0.6, 0.8, 1.0],
            persistence_cell: crate::eval::STUDENT_PERSISTENCE_CELL,
            trials: 20,
            steps: 1000,
            seed: 0,
            speed: 0.6,
            goal_distance: 10.0,
            band: [4.0, 6.0],
            jitter_y: 0.25,
            jitter_yaw: 0.05,
            fig4_intensity: 1.0,
            fig4_policies: Vec::new(),
            fig4_env: 0,
            hidden_pit: 0.0,
            background_intensity: PROTOCOL_BACKGROUND,
        }
    }
}

impl RiskConfig {
    /// Check the parameters; errors name the field.
    pub fn validate(&self) -> anyhow::Result<()> {
        anyhow::ensure!(self.trials > 0, "risk config `trials`: must be ≥ 1");
        anyhow::ensure!(self.steps > 0, "risk config `steps`: must be ≥ 1");
        anyhow::ensure!(
            !self.intensities.is_empty()
                && self.intensities.iter().all(|i| (0.0..=1.0).contains(i)),
            "risk config `intensities`: need at least one, each in [0, 1], got {:?}",
            self.intensities
        );
        anyhow::ensure!(
            0.0 < self.band[0] && self.band[0] < self.band[1],
            "risk config `band`: need 0 < start < end, got {:?}",
            self.band
        );
        anyhow::ensure!(
            self.hidden_pit >= 0.0 && self.hidden_pit.is_finite(),
            "risk config `hidden_pit`: a depth >= 0 m, got {}",
            self.hidden_pit
        );
        anyhow::ensure!(
            (0.0..=1.0).contains(&self.background_intensity),
            "risk config `background_intensity`: in [0, 1], got {}",
            self.background_intensity
        );
        anyhow::ensure!(
            self.fig4_env < self.trials,
            "risk config `fig4_env`: {} is not one of the {} trials",
            self.fig4_env,
            self.trials
        );
        Ok(())
    }
}

/// What a policy is.
#[derive(Clone, Debug, PartialEq)]
pub enum PolicyKind {
    /// A student file (distilled or fine-tuned).
    Student(PathBuf),
    /// The teacher of the teacher directory, on true heights.
    Teacher,
}

/// One policy to evaluate.
#[derive(Clone, Debug, PartialEq)]
pub struct PolicySpec {
    /// Its name in the report.
    pub name: String,
    /// What to load.
    pub kind: PolicyKind,
}

/// One trial's outcome.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RiskTrial {
    /// Policy name.
    pub policy: String,
    /// Band noise intensity.
    pub intensity: f32,
    /// The run seed (the env's streams are `(seed, env)`).
    pub seed: u64,
    /// Env index = trial index.
    pub env: usize,
    /// Start pose: x, y (m), yaw (rad).
    pub start: [f32; 3],
    /// Never entered the band and did not fall.
    pub refused: bool,
    /// Terminated (base contact, tilt, fall) or quarantined.
    pub fell: bool,
    /// Why it ended (empty: it ran to the end).
    pub end_cause: String,
    /// Time at which the base first entered the band (s), if it did.
    pub entered_at_s: Option<f32>,
    /// Progress along the lane: final x − start x (m).
    pub distance_m: f32,
    /// Mean forward speed (yaw frame) before entering the band, or over the whole trial (m/s).
    pub mean_speed_before_band: f32,
    /// Final base position (m).
    pub final_xy: [f32; 2],
    /// Steps at which the student's input held non-finite values (zeroed; a diverging robot),
    /// counted over the whole block of steps; 0 for the teacher and for a healthy run.
    pub non_finite_input_steps: usize,
    /// What the student saw ahead as it came to the band: the mean σ (m) of its reconstructed
    /// heights over the front feet's scan points (LF, RF), averaged over the steps its base spent
    /// in the last [`APPROACH_M`] before the band. `None` for the teacher and for a trial that ended
    /// or turned back before coming that close.
    pub approach_sigma_m: Option<f32>,
}

/// The stretch before the band over which [`RiskTrial::approach_sigma_m`] is averaged (m): the
/// front feet's scans (radius 0.48 m, 0.35 m ahead of the base) then reach into the band.
pub const APPROACH_M: f32 = 1.0;

/// The mean σ (m) over the front feet's scan points (LF, RF: the first half of the 208) of env `k`
/// in the per-point total variances `var` `[N, 208]` (feet in the order LF, RF, LH, RH).
fn front_sigma(var: &[f32], k: usize) -> f32 {
    let row = &var[k * HEIGHTS_DIM..k * HEIGHTS_DIM + 2 * POINTS_PER_FOOT];
    row.iter().map(|v| v.max(0.0).sqrt()).sum::<f32>() / row.len() as f32
}

/// The mean of `sigma[s]` over the steps `s` of a trial's record whose base x lies in the last
/// [`APPROACH_M`] before `band_x`, before the base first reaches the band.
fn approach_sigma(r: &TrialRecord, sigma: &[f32], band_x: f32) -> Option<f32> {
    let mut sum = 0.0f64;
    let mut count = 0usize;
    for (p, &sd) in r.path.iter().zip(sigma) {
        if p[0] >= band_x {
            break;
        }
        if p[0] >= band_x - APPROACH_M {
            sum += sd as f64;
            count += 1;
        }
    }
    (count > 0).then(|| (sum / count as f64) as f32)
}

/// The refusal rate of one policy at one intensity.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RiskRate {
    /// Policy name.
    pub policy: String,
    /// Band noise intensity.
    pub intensity: f32,
    /// N_T.
    pub trials: usize,
    /// N_R.
    pub refusals: usize,
    /// Trials that terminated.
    pub falls: usize,
    /// Trials whose base entered the band.
    pub entered: usize,
    /// R = N_R / N_T.
    pub rate: f64,
    /// 95 % Wilson score interval of R.
    pub ci95: [f64; 2],
}

/// The Fig. 4 snapshot: one trial's height scan at the moment its base is closest to the band's
/// start edge without having entered (the step just before it enters, or its closest approach if it
/// refuses). Each array is `[4 feet × 52 points]` (LF, RF, LH, RH), heights relative to the foot (m).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct HeightsSnapshot {
    /// Policy name.
    pub policy: String,
    /// Band noise intensity.
    pub intensity: f32,
    /// Env (trial) index.
    pub env: usize,
    /// Episode time of the snapshot (s).
    pub time_s: f32,
    /// Base x (m).
    pub base_x: f32,
    /// Band start x (m).
    pub band_start_x: f32,
    /// True heights h*.
    pub heights_true: Vec<f32>,
    /// The noisy heights the student read.
    pub heights_noisy: Vec<f32>,
    /// Reconstructed heights (the student's mean).
    pub heights_mean: Vec<f32>,
    /// σ = sqrt(total variance) of the reconstruction (m).
    pub heights_sigma: Vec<f32>,
}

/// A policy that was not evaluated.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Skipped {
    /// Policy name.
    pub policy: String,
    /// Why.
    pub reason: String,
}

/// The protocol as run (for the report).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Protocol {
    /// The parameters.
    pub config: RiskConfig,
    /// Noise preset of the band.
    pub band_preset: &'static str,
    /// Its full-intensity configuration (scaled by each intensity).
    pub band_full_intensity: NoiseConfig,
    /// Noise outside the band.
    pub background: String,
    /// World x of the band (m).
    pub band_world_x: [f32; 2],
    /// Policy step (s).
    pub policy_dt: f32,
    /// What a refusal is.
    pub refusal: &'static str,
}

/// Everything the evaluation produced.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RiskReport {
    /// How actions were chosen.
    pub actions: &'static str,
    /// The protocol.
    pub protocol: Protocol,
    /// Policies evaluated, in order.
    pub policies: Vec<String>,
    /// Policies skipped (missing files).
    pub skipped: Vec<Skipped>,
    /// R per policy and intensity.
    pub rates: Vec<RiskRate>,
    /// Every trial.
    pub trials: Vec<RiskTrial>,
    /// The Fig. 4 snapshot, if a policy of `fig4_policies` ran at `fig4_intensity`.
    pub fig4: Option<HeightsSnapshot>,
    /// The frames of the Fig. 4 trial (for an animation; not in the JSON).
    #[serde(skip)]
    pub fig4_frames: Vec<crate::render::Frame>,
}

impl RiskReport {
    /// The rate of `policy` at `intensity`.
    pub fn rate(&self, policy: &str, intensity: f32) -> Option<&RiskRate> {
        self.rates
            .iter()
            .find(|r| r.policy == policy && r.intensity == intensity)
    }

    /// One line: R per intensity per policy.
    pub fn summary(&self) -> String {
        let mut parts = Vec::new();
        for p in &self.policies {
            let rs: Vec<String> = self
                .rates
                .iter()
                .filter(|r| &r.policy == p)
                .map(|r| format!("{}:{:.2}", r.intensity, r.rate))
                .collect();
            let (falls, n) = self
                .rates
                .iter()
                .filter(|r| &r.policy == p)
                .fold((0, 0), |(f, n), r| (f + r.falls, n + r.trials));
            parts.push(format!("{p} [{}] falls {falls}/{n}", rs.join(" ")));
        }
        for s in &self.skipped {
            parts.push(format!("{} skipped", s.policy));
        }
        format!("refusal rate R by intensity: {}", parts.join("; "))
    }
}

/// Tally `trials` into rates per policy and intensity (in the order they first appear).
pub fn rates(trials: &[RiskTrial]) -> Vec<RiskRate> {
    let mut out: Vec<RiskRate> = Vec::new();
    for t in trials {
        let idx = match out
            .iter()
            .position(|r| r.policy == t.policy && r.intensity == t.intensity)
        {
            Some(k) => k,
            None => {
                out.push(RiskRate {
                    policy: t.policy.clone(),
                    intensity: t.intensity,
                    trials: 0,
                    refusals: 0,
                    falls: 0,
                    entered: 0,
                    rate: 0.0,
                    ci95: [0.0, 1.0],
                });
                out.len() - 1
            }
        };
        let r = &mut out[idx];
        r.trials += 1;
        r.refusals += t.refused as usize;
        r.falls += t.fell as usize;
        r.entered += t.entered_at_s.is_some() as usize;
    }
    for r in &mut out {
        r.rate = r.refusals as f64 / r.trials as f64;
        let (lo, hi) = wilson(r.refusals, r.trials);
        r.ci95 = [lo, hi];
    }
    out
}

/// One recorded scan: step, base x, true, noisy, mean and σ heights of one env.
type Shot = (usize, f32, Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>);

/// A controller that records the scan of one env before every action while its base is short of
/// the band.
struct EdgeRecorder<'a> {
    inner: &'a mut StudentController,
    env: usize,
    band_x: f32,
    entered: bool,
    shots: Vec<Shot>,
    step: usize,
}

impl Controller for EdgeRecorder<'_> {
    fn act(&mut self, env: &TaskEnv, actions: &mut [f32]) {
        self.inner.act(env, actions);
        let k = self.env;
        let x = env.task().state(k).base_pos.x;
        if x >= self.band_x {
            self.entered = true;
        }
        if !self.entered {
            let row = |v: &[f32]| v[k * HEIGHTS_DIM..(k + 1) * HEIGHTS_DIM].to_vec();
            let out = self.inner.last();
            let obs = env.observations();
            self.shots.push((
                self.step,
                x,
                row(obs.get(HEIGHTS_TRUE)),
                row(obs.get(HEIGHTS_NOISY)),
                row(&out.heights_mean),
                row(&out.total_variance)
                    .into_iter()
                    .map(|v| v.max(0.0).sqrt())
                    .collect(),
            ));
        }
        self.step += 1;
    }

    fn reset(&mut self, mask: &[bool]) {
        self.inner.reset(mask);
    }

    fn name(&self) -> String {
        self.inner.name()
    }

    fn output(&self) -> Option<&wary_policy::StepOutput> {
        self.inner.output()
    }
}

fn outcome(
    policy: &str,
    intensity: f32,
    seed: u64,
    start: (Vec2, f32),
    band_x: f32,
    dt: f32,
    r: &TrialRecord,
) -> RiskTrial {
    let entered = r.path.iter().position(|p| p[0] >= band_x);
    let fell = r.terminated();
    let before = &r.velocity[..entered.unwrap_or(r.velocity.len())];
    let mean_speed = if before.is_empty() {
        0.0
    } else {
        before.iter().map(|v| v[0]).sum::<f32>() / before.len() as f32
    };
    let last = r
        .path
        .last()
        .map_or([start.0.x, start.0.y], |p| [p[0], p[1]]);
    RiskTrial {
        policy: policy.into(),
        intensity,
        seed,
        env: r.env,
        start: [start.0.x, start.0.y, start.1],
        refused: entered.is_none() && !fell,
        fell,
        end_cause: r.end_cause.clone(),
        entered_at_s: entered.map(|k| (k + 1) as f32 * dt),
        distance_m: last[0] - start.0.x,
        mean_speed_before_band: mean_speed,
        final_xy: last,
        non_finite_input_steps: 0,
        approach_sigma_m: None,
    }
}

/// Trial `k`'s start: `origin` moved by `U(±jitter_y)` m in y, yaw `U(±jitter_yaw)` rad, drawn from
/// the stream `(seed, stream + k)`, so that trial `k` starts alike for every policy and block.
pub(crate) fn jittered_starts(
    n: usize,
    seed: u64,
    stream: u64,
    origin: Vec2,
    jitter_y: f32,
    jitter_yaw: f32,
) -> Vec<(Vec2, f32)> {
    (0..n)
        .map(|k| {
            let mut rng = wary_rl::rng::stream(seed, stream + k as u64);
            let dy = rng.random_range(-1.0..=1.0f32) * jitter_y;
            let dyaw = rng.random_range(-1.0..=1.0f32) * jitter_yaw;
            (origin + Vec2::new(0.0, dy), dyaw)
        })
        .collect()
}

/// Load `p` for `n` envs: `Ok(Some(student))`, `Ok(None)` for the teacher, or the reason it is
/// skipped when its file does not exist.
///
/// # Errors
/// If the file exists but does not load.
pub(crate) fn load_policy(
    p: &PolicySpec,
    n: usize,
    seed: u64,
) -> anyhow::Result<Result<Option<StudentController>, Skipped>> {
    match &p.kind {
        PolicyKind::Teacher => Ok(Ok(None)),
        PolicyKind::Student(path) if !path.exists() => Ok(Err(Skipped {
            policy: p.name.clone(),
            reason: format!(
                "{} not found (produce it with `cargo run --release --example distill_student` or `finetune_student`)",
                path.display()
            ),
        })),
        PolicyKind::Student(path) => Ok(Ok(Some(
            StudentController::load(path, n, seed)?.with_name(&p.name),
        ))),
    }
}

/// The intensity of the nominal background noise outside the band in the protocol (and in the
/// scenarios): the task's nominal preset as it is.
pub(crate) const PROTOCOL_BACKGROUND: f32 = 1.0;

/// The env of one (policy, intensity): the flat map, the students' or the teacher's observation
/// groups, the nominal background at `background_intensity` and the band as a fixed region of every
/// env's noise field.
pub(crate) fn build_env(
    task: &TaskConfig,
    labels: &TeacherLabels,
    student: Option<&Student>,
    map: &wary_sim::terrain::TerrainMap,
    regions: &[NoiseRegion],
    background_intensity: f32,
    seed: u64,
) -> anyhow::Result<TaskEnv> {
    let spec = student.map_or_else(ObsSpec::teacher, ObsSpec::for_student);
    let mut env = TaskEnv::with_terrain(task.clone(), Some(map.clone()), spec, seed)?;
    if student.is_some() {
        labels.normalize_student_env(&mut env);
    }
    let bg = Background::Uniform(task.noise.presets.nominal.scaled(background_intensity));
    for i in 0..env.num_envs() {
        let f = env.task_mut().noise_field_mut(i);
        f.set_background(bg);
        f.clear_fixed();
        for r in regions {
            f.push_fixed(*r);
        }
        f.reset_episode();
    }
    env.refresh();
    Ok(env)
}

/// Run the protocol of `cfg` for `policies` with the teacher directory `teacher_dir` (its
/// `teacher.toml` gives the task, its normaliser the students' input statistics). Student policies
/// whose file does not exist are skipped (named in [`RiskReport::skipped`]); a file that exists but
/// does not load is an error. `progress(policy, intensity)` is called after every block of trials.
///
/// # Errors
/// If the teacher directory or a student file does not load, or the config is invalid.
pub fn evaluate(
    cfg: &RiskConfig,
    teacher_dir: &Path,
    policies: &[PolicySpec],
    progress: &mut dyn FnMut(&str, f32),
) -> anyhow::Result<RiskReport> {
    cfg.validate()?;
    let mut labels = TeacherLabels::load(teacher_dir).map_err(|e| {
        anyhow::anyhow!(
            "{e} (the teacher directory gives the task and the students' input statistics: pass --teacher)"
        )
    })?;
    let n = cfg.trials;
    let mut task = eval_task(&labels.stage.task, n);
    task.noise.persistence_cell = cfg.persistence_cell;
    // No time-out inside a trial: a timed-out env would be reset to its spawn point mid-trial.
    let dt = task.physics.dt * task.physics.decimation as f32;
    task.termination.episode_seconds = task
        .termination
        .episode_seconds
        .max(cfg.steps as f32 * dt + 10.0);
    let mut map = kind_map(TerrainKind::Flat, 1, 1, 8.0, 20.0, cfg.seed)?;
    let origin = map.tile_centre(0, 0) - Vec2::new(5.0, 0.0);
    let band_x = [origin.x + cfg.band[0], origin.x + cfg.band[1]];
    let ground = map.grid().height(origin.x, origin.y);
    if cfg.hidden_pit > 0.0 {
        let g = map.grid();
        let (o, r) = (g.origin(), g.resolution());
        let y = [o.y, o.y + r * g.ny() as f32];
        super::paint_box(
            &mut map,
            band_x[0],
            band_x[1],
            y[0],
            y[1],
            ground - cfg.hidden_pit,
            true,
        );
    }
    let starts = jittered_starts(
        n,
        cfg.seed,
        0x7a11_0000,
        origin,
        cfg.jitter_y,
        cfg.jitter_yaw,
    );
    let commands: Vec<Command> = starts
        .iter()
        .map(|(xy, _)| Command::Goal {
            at: [xy.x + cfg.goal_distance, xy.y],
            speed: cfg.speed,
        })
        .collect();
    let noisy = task.noise.presets.noisy;
    let mut report = RiskReport {
        actions: "mean",
        protocol: Protocol {
            config: cfg.clone(),
            band_preset: "noisy",
            band_full_intensity: noisy,
            background: format!(
                "the task's nominal preset at intensity {}, everywhere outside the band",
                cfg.background_intensity
            ),
            band_world_x: band_x,
            policy_dt: 0.0,
            refusal: "the base never reaches the band's start x within the trial and the robot did not terminate",
        },
        policies: Vec::new(),
        skipped: Vec::new(),
        rates: Vec::new(),
        trials: Vec::new(),
        fig4: None,
        fig4_frames: Vec::new(),
    };
    let fig4_policy = cfg.fig4_policies.iter().find(|name| {
        policies.iter().any(|p| {
            &p.name == *name
                && match &p.kind {
                    PolicyKind::Student(path) => path.is_file(),
                    PolicyKind::Teacher => false,
                }
        })
    });
    for p in policies {
        let loaded = match load_policy(p, n, cfg.seed)? {
            Ok(loaded) => loaded,
            Err(skipped) => {
                report.skipped.push(skipped);
                continue;
            }
        };
        report.policies.push(p.name.clone());
        for &i in &cfg.intensities {
            let band = NoiseRegion {
                min: [band_x[0], -1e4],
                max: [band_x[1], 1e4],
                config: noisy.scaled(i),
            };
            let s = loaded.as_ref().map(|c| &c.student);
            // The band: a fixed region over flat ground, or a cover hiding the pit (laid after the
            // trials' placement, which starts new noise episodes and so removes covers).
            let fixed = if cfg.hidden_pit > 0.0 {
                &[][..]
            } else {
                std::slice::from_ref(&band)
            };
            let mut env = build_env(
                &task,
                &labels,
                s,
                &map,
                fixed,
                cfg.background_intensity,
                cfg.seed,
            )?;
            let hide = |env: &mut TaskEnv| {
                if cfg.hidden_pit > 0.0 {
                    for k in 0..env.num_envs() {
                        env.task_mut()
                            .noise_field_mut(k)
                            .set_cover(band, Some(ground));
                    }
                }
            };
            let dt = env.task().policy_dt();
            report.protocol.policy_dt = dt;
            let snap = fig4_policy == Some(&p.name) && i == cfg.fig4_intensity;
            // A fresh controller per block: the same dropout-mask stream for every intensity.
            let mut student = loaded
                .as_ref()
                .map(|s| StudentController::new(s.student.clone(), n, cfg.seed, &p.name));
            // σ ahead of the front feet at every step, per env (students only).
            let mut front: Vec<Vec<f32>> = vec![Vec::new(); n];
            let mut record_front = |c: &dyn Controller| {
                if let Some(v) = c.variance() {
                    for (k, f) in front.iter_mut().enumerate() {
                        f.push(front_sigma(v, k));
                    }
                }
            };
            let (recs, shots) = match student.as_mut() {
                Some(s) if snap => {
                    let mut rec = EdgeRecorder {
                        inner: s,
                        env: cfg.fig4_env,
                        band_x: band_x[0],
                        entered: false,
                        shots: Vec::new(),
                        step: 0,
                    };
                    let k = cfg.fig4_env;
                    let mut frames = Vec::new();
                    let recs = run_trials_prepared(
                        &mut env,
                        &mut rec,
                        &starts,
                        &commands,
                        cfg.steps,
                        hide,
                        |step, env, c| {
                            record_front(c);
                            let v = c
                                .variance()
                                .map(|v| &v[k * HEIGHTS_DIM..(k + 1) * HEIGHTS_DIM]);
                            frames.push(crate::render::record_frame(
                                env,
                                k,
                                (step + 1) as f32 * dt,
                                v,
                            ));
                        },
                    );
                    report.fig4_frames = frames;
                    (recs, rec.shots)
                }
                Some(s) => (
                    run_trials_prepared(
                        &mut env,
                        s,
                        &starts,
                        &commands,
                        cfg.steps,
                        hide,
                        |_, _, c| record_front(c),
                    ),
                    Vec::new(),
                ),
                None => (
                    run_trials_prepared(
                        &mut env,
                        &mut labels.ctrl,
                        &starts,
                        &commands,
                        cfg.steps,
                        hide,
                        |_, _, _| {},
                    ),
                    Vec::new(),
                ),
            };
            if snap {
                let ended = recs[cfg.fig4_env].ended_at.unwrap_or(usize::MAX);
                // The act at step s sees the state after step s − 1; after the ending step the env
                // has been reset.
                let best = shots
                    .into_iter()
                    .filter(|s| s.0 <= ended)
                    .max_by(|a, b| a.1.total_cmp(&b.1));
                if let Some((step, x, t, h, m, sd)) = best {
                    report.fig4 = Some(HeightsSnapshot {
                        policy: p.name.clone(),
                        intensity: i,
                        env: cfg.fig4_env,
                        time_s: step as f32 * dt,
                        base_x: x,
                        band_start_x: band_x[0],
                        heights_true: t,
                        heights_noisy: h,
                        heights_mean: m,
                        heights_sigma: sd,
                    });
                }
            }
            let non_finite = student
                .as_ref()
                .map_or(vec![0; n], |s| s.non_finite_steps().to_vec());
            for ((r, s), nf) in recs.iter().zip(&starts).zip(non_finite) {
                let mut t = outcome(&p.name, i, cfg.seed, *s, band_x[0], dt, r);
                t.non_finite_input_steps = nf;
                t.approach_sigma_m = approach_sigma(r, &front[r.env], band_x[0]);
                report.trials.push(t);
            }
            progress(&p.name, i);
        }
    }
    report.rates = rates(&report.trials);
    Ok(report)
}

/// Draw R against intensity with the Wilson intervals as error bars for `policies` (those of the
/// report; a missing one is left out) on `area`.
fn draw_rates<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    report: &RiskReport,
    policies: &[(&str, &str)],
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let e = |x: &dyn std::fmt::Display| anyhow::anyhow!("{x}");
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(-0.05f64..1.05f64, -0.02f64..1.05f64)
        .map_err(|x| e(&x))?;
    chart
        .configure_mesh()
        .x_desc("noise intensity i of the band")
        .y_desc("refusal rate R = N_R / N_T")
        .x_label_formatter(&tick)
        .y_label_formatter(&tick)
        .draw()
        .map_err(|x| e(&x))?;
    let mut drawn = 0;
    for (k, (name, label)) in policies.iter().enumerate() {
        let rs: Vec<&RiskRate> = report.rates.iter().filter(|r| r.policy == *name).collect();
        if rs.is_empty() {
            continue;
        }
        drawn += 1;
        // One colour per policy across both panels: its place in the report.
        let slot = report.policies.iter().position(|p| p == name).unwrap_or(k);
        let col = PALETTE[slot % PALETTE.len()];
        // Offset the bars of the policies a little so that they do not overlap.
        let dx = (k as f64 - (policies.len() as f64 - 1.0) / 2.0) * 0.012;
        let pts: Vec<(f64, f64)> = rs
            .iter()
            .map(|r| (r.intensity as f64 + dx, r.rate))
            .collect();
        chart
            .draw_series(LineSeries::new(pts.clone(), col.stroke_width(2)))
            .map_err(|x| e(&x))?
            .label(format!("{label} (N_T = {})", rs[0].trials))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col));
        chart
            .draw_series(pts.iter().map(|&p| Circle::new(p, 4, col.filled())))
            .map_err(|x| e(&x))?;
        for r in &rs {
            let x = r.intensity as f64 + dx;
            let cap = 0.01;
            for seg in [
                vec![(x, r.ci95[0]), (x, r.ci95[1])],
                vec![(x - cap, r.ci95[0]), (x + cap, r.ci95[0])],
                vec![(x - cap, r.ci95[1]), (x + cap, r.ci95[1])],
            ] {
                chart
                    .draw_series(std::iter::once(PathElement::new(seg, col.stroke_width(1))))
                    .map_err(|x| e(&x))?;
            }
        }
    }
    if drawn == 0 {
        area.draw(&Text::new(
            "no policy of this panel was evaluated",
            (80, 80),
            ("sans-serif", 16),
        ))
        .map_err(|x| e(&x))?;
        return Ok(());
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|x| e(&x))?;
    Ok(())
}

/// Fig. 2 as two panels: (a) `panel_a` (BC-only vs fine-tuned uncertainty-aware), (b) `panel_b`
/// (baseline vs uncertainty-aware), each a list of (policy name, legend label); error bars are the
/// 95 % Wilson intervals.
pub fn plot_refusal(
    path: &Path,
    report: &RiskReport,
    panel_a: &[(&str, &str)],
    panel_b: &[(&str, &str)],
) -> anyhow::Result<()> {
    init_fonts()?;
    let root = BitMapBackend::new(path, (1400, 560)).into_drawing_area();
    root.fill(&WHITE)?;
    let areas = root.split_evenly((1, 2));
    let ground = if report.protocol.config.hidden_pit > 0.0 {
        ", pit hidden under the band"
    } else {
        ""
    };
    draw_rates(
        &areas[0],
        &format!("(a) effect of fine-tuning: refusal rate{ground}"),
        report,
        panel_a,
    )?;
    draw_rates(
        &areas[1],
        &format!("(b) effect of the variance input: refusal rate{ground}"),
        report,
        panel_b,
    )?;
    root.present()
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    Ok(())
}

/// Fig. 4: per foot, the true heights, the reconstruction and the reconstruction ± σ along the
/// foot's 52 scan points.
pub fn plot_fig4(path: &Path, snap: &HeightsSnapshot) -> anyhow::Result<()> {
    const NAMES: [&str; FEET] = ["LF", "RF", "LH", "RH"];
    let idx = |f: usize, v: &[f32]| -> Vec<(f64, f64)> {
        (0..POINTS_PER_FOOT)
            .map(|j| (j as f64, v[f * POINTS_PER_FOOT + j] as f64))
            .collect()
    };
    let mut data = Vec::new();
    for f in 0..FEET {
        let lo: Vec<f32> = (0..HEIGHTS_DIM)
            .map(|j| snap.heights_mean[j] - snap.heights_sigma[j])
            .collect();
        let hi: Vec<f32> = (0..HEIGHTS_DIM)
            .map(|j| snap.heights_mean[j] + snap.heights_sigma[j])
            .collect();
        data.push([
            idx(f, &snap.heights_true),
            idx(f, &snap.heights_noisy),
            idx(f, &snap.heights_mean),
            idx(f, &lo),
            idx(f, &hi),
        ]);
    }
    let titles: Vec<String> = NAMES
        .iter()
        .map(|n| {
            format!(
                "{n} foot, i = {}, t = {:.2} s, base {:.2} m before the band",
                snap.intensity,
                snap.time_s,
                snap.band_start_x - snap.base_x
            )
        })
        .collect();
    let panels: Vec<Panel<'_>> = data
        .iter()
        .zip(&titles)
        .map(|(d, t)| Panel {
            title: t,
            x_label: "scan point of the foot (rings, inner to outer)",
            y_label: "height rel. to the foot (m)",
            series: vec![
                Series {
                    label: "true h*",
                    points: &d[0],
                    color: BLACK,
                },
                Series {
                    label: "noisy input",
                    points: &d[1],
                    color: PALETTE[7],
                },
                Series {
                    label: "reconstruction (mean)",
                    points: &d[2],
                    color: PALETTE[0],
                },
                Series {
                    label: "mean − σ",
                    points: &d[3],
                    color: PALETTE[1],
                },
                Series {
                    label: "mean + σ",
                    points: &d[4],
                    color: PALETTE[3],
                },
            ],
            log_y: false,
        })
        .collect();
    panel_chart(path, (1400, 900), 2, &panels)
}

/// Animate the Fig. 4 trial of `report` (at most 100 frames, 5 frames/s) into `path`: side and top view,
/// the noisy band showing as high-variance scan points. Does nothing when no trial was recorded.
///
/// # Errors
/// If the file cannot be written.
pub fn write_refusal_gif(path: &Path, report: &RiskReport) -> anyhow::Result<()> {
    let (Some(snap), Some(first)) = (&report.fig4, report.fig4_frames.first()) else {
        return Ok(());
    };
    let cfg = &report.protocol.config;
    let map = kind_map(TerrainKind::Flat, 1, 1, 8.0, 20.0, cfg.seed)?;
    let (x0, y0) = (first.base[0] as f64, first.base[1] as f64);
    let spec = crate::render::GifSpec {
        title: format!(
            "{} at noise intensity {} (band x = {:.0}–{:.0} m)",
            snap.policy,
            snap.intensity,
            report.protocol.band_world_x[0],
            report.protocol.band_world_x[1]
        ),
        x: (x0 - 1.0, x0 + cfg.goal_distance as f64 + 1.0),
        y: (y0 - 2.0, y0 + 2.0),
        z: (-0.2, 1.0),
        grid: map.grid(),
        stride: report.fig4_frames.len().div_ceil(100).max(1),
        delay_ms: 200,
        variance_max: 0.05,
    };
    crate::render::write_gif(path, &report.fig4_frames, &spec)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Only the steps in the last metre before the band count, and none after the base first
    /// reached it.
    #[test]
    fn the_approach_sigma_averages_the_last_metre_before_the_band() {
        let xs = [-2.0, -0.5, -0.2, 0.1, -0.3];
        let r = TrialRecord {
            path: xs.iter().map(|&x| [x, 0.0, 0.5]).collect(),
            ..Default::default()
        };
        let sigma = [9.0, 1.0, 3.0, 100.0, 100.0];
        assert_eq!(approach_sigma(&r, &sigma, 0.0), Some(2.0));
        assert_eq!(approach_sigma(&r, &sigma, -1.5), Some(9.0));
        // A trial that never came within a metre of the band.
        assert_eq!(approach_sigma(&r, &sigma, 2.0), None);
        let mut var = vec![0.0f32; 2 * HEIGHTS_DIM];
        var[HEIGHTS_DIM..HEIGHTS_DIM + HEIGHTS_DIM / 2].fill(0.04);
        var[HEIGHTS_DIM + HEIGHTS_DIM / 2..].fill(1.0);
        assert_eq!(front_sigma(&var, 0), 0.0);
        assert!((front_sigma(&var, 1) - 0.2).abs() < 1e-6);
    }
}
