//! Calibration of a student's height reconstruction on held-out episodes (issue 15): per noise preset
//! and intensity, the reconstruction `N(mean, total variance)` of eq. 3 against the true heights.
//!
//! Protocol (ours):
//! - the task of the teacher stage with [`eval_task`] (no curriculum: every env spawns on a uniformly
//!   random tile of the trained terrain mix, pits and walls included; no randomisation or pushes), a
//!   seed the training never used (`seed`), `envs` envs;
//! - the whole map carries one noise configuration, `preset.scaled(i)` (a uniform background, no
//!   region partition), so each row measures one (preset, intensity);
//! - [`Driver::Teacher`] (the default since 2026-12-21): the teacher drives (mean actions, on the
//!   true heights of the critic group) and the student only observes, so every row of one config sees
//!   the same trajectories on the same terrain and the rows differ only in the student's input (a
//!   paired comparison). With [`Driver::Student`] the student drives, as it does when deployed; its
//!   reaction to the noise then changes where it walks and falls, and the rows also differ in the
//!   terrain they sample (the protocol of the students shipped before that date);
//! - forward command 0.5 m/s for `warmup + steps` policy steps; the first `warmup` steps are not
//!   counted (the GRU state settles); an env stops counting at its first episode end (the adapter's
//!   reset would start a new episode behind the GRU state);
//! - every one of the 208 points of every counted step is a sample, missing points included (the
//!   decoder reconstructs the true height everywhere; there the variance should be large).

use std::path::Path;

use plotters::prelude::*;
use serde::Serialize;
use wary_policy::obs::HEIGHTS_DIM;
use wary_rl::env::VecEnv;
use wary_sim::glam::Vec2;
use wary_sim::noise::{Background, NoiseConfig, NoisePreset};
use wary_uncertainty::calibration::{Calibration, calibration_of};

use wary_nn::Tape;
use wary_policy::inference::StepOutput;
use wary_rl::env::CRITIC;

use super::{Command, Controller, StudentController, eval_task, run_trials};
use crate::env::{HEIGHTS_MISSING, HEIGHTS_TRUE, ObsSpec, TaskEnv};
use crate::plot::{PALETTE, init_fonts, tick};
use crate::stages::student::TeacherLabels;

/// Who acts in the calibration episodes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Driver {
    /// The teacher acts on the true heights; the student observes (paired rows).
    Teacher,
    /// The student acts on what it reconstructs.
    Student,
}

/// The protocol's parameters.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CalibrationConfig {
    /// Who acts.
    pub driver: Driver,
    /// Envs per (preset, intensity).
    pub envs: usize,
    /// Uncounted policy steps at the start.
    pub warmup: usize,
    /// Counted policy steps.
    pub steps: usize,
    /// Seed of the envs and the masks (held out: not a training seed).
    pub seed: u64,
    /// (preset, intensity) rows.
    pub rows: Vec<(NoisePreset, f32)>,
    /// Side of the world cells the scan noise is tied to for a whole episode (m; `0`: new noise every
    /// step): the students' training noise, [`crate::eval::STUDENT_PERSISTENCE_CELL`] by default.
    pub persistence_cell: f32,
}

impl Default for CalibrationConfig {
    fn default() -> Self {
        let mut rows = vec![
            (NoisePreset::Nominal, 1.0),
            (NoisePreset::Offset, 1.0),
            (NoisePreset::Missing, 1.0),
        ];
        rows.extend([0.0, 0.2, 0.4, 0.6, 0.8, 1.0].map(|i| (NoisePreset::Noisy, i)));
        Self {
            driver: Driver::Teacher,
            envs: 32,
            warmup: 50,
            steps: 200,
            seed: 1_000_003,
            rows,
            persistence_cell: crate::eval::STUDENT_PERSISTENCE_CELL,
        }
    }
}

/// One (preset, intensity) of the report.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CalibrationRow {
    /// The noise preset.
    pub preset: NoisePreset,
    /// Its intensity.
    pub intensity: f32,
    /// Samples (points × counted steps × envs).
    pub samples: usize,
    /// Of which missing in the student's input.
    pub missing_fraction: f64,
    /// Mean per-point total variance (m²).
    pub mean_total_variance: f64,
    /// Mean true height of the samples (m): the terrain the row saw (equal in every row with
    /// [`Driver::Teacher`]).
    pub mean_true_height: f64,
    /// NLL, RMSE, coverage, calibration curve, ECE, sharpness.
    pub calibration: Calibration,
}

/// Everything [`evaluate`] measured.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CalibrationReport {
    /// The student file.
    pub student: String,
    /// The parameters.
    pub config: CalibrationConfig,
    /// One row per (preset, intensity).
    pub rows: Vec<CalibrationRow>,
    /// Whether the mean total variance of the `noisy` rows rises with intensity at every step.
    pub noisy_variance_monotone: bool,
}

impl CalibrationReport {
    /// The row of `(preset, intensity)`.
    pub fn row(&self, preset: NoisePreset, intensity: f32) -> Option<&CalibrationRow> {
        self.rows
            .iter()
            .find(|r| r.preset == preset && r.intensity == intensity)
    }
}

/// The student's reconstruction of one (preset, intensity): every counted point of every counted step.
struct Samples {
    mean: Vec<f32>,
    var: Vec<f32>,
    truth: Vec<f32>,
    missing: usize,
}

/// The task, teacher and student of a calibration run, loaded once for all rows.
struct Setup {
    labels: TeacherLabels,
    student: wary_policy::Student,
    task: wary_sim::task::TaskConfig,
}

impl Setup {
    fn load(cfg: &CalibrationConfig, teacher_dir: &Path, student: &Path) -> anyhow::Result<Self> {
        anyhow::ensure!(
            cfg.envs > 0 && cfg.steps > 0 && !cfg.rows.is_empty(),
            "calibration config: envs, steps and rows must be non-empty"
        );
        let labels = TeacherLabels::load(teacher_dir)?;
        let loaded = StudentController::load(student, cfg.envs, cfg.seed)?;
        let mut task = eval_task(&labels.stage.task, cfg.envs);
        task.noise.persistence_cell = cfg.persistence_cell;
        let dt = task.physics.dt * task.physics.decimation as f32;
        let total = cfg.warmup + cfg.steps;
        task.termination.episode_seconds = task
            .termination
            .episode_seconds
            .max(total as f32 * dt + 10.0);
        Ok(Self {
            labels,
            student: loaded.student,
            task,
        })
    }

    /// Run the row's episodes and keep the student's reconstruction of every counted point.
    fn collect(
        &self,
        cfg: &CalibrationConfig,
        preset: NoisePreset,
        intensity: f32,
    ) -> anyhow::Result<Samples> {
        anyhow::ensure!(
            (0.0..=1.0).contains(&intensity),
            "calibration config: intensity {intensity} of {} not in [0, 1]",
            preset.name()
        );
        let (n, labels) = (cfg.envs, &self.labels);
        let total = cfg.warmup + cfg.steps;
        let noise: NoiseConfig = self.task.noise.presets.get(preset).scaled(intensity);
        let spec = ObsSpec::for_student(&self.student);
        let mut env = TaskEnv::new(self.task.clone(), spec, cfg.seed)?;
        labels.normalize_student_env(&mut env);
        for i in 0..n {
            let f = env.task_mut().noise_field_mut(i);
            f.set_background(Background::Uniform(noise));
            f.clear_fixed();
            f.reset_episode();
        }
        let starts: Vec<(Vec2, f32)> = (0..n)
            .map(|i| {
                let p = env.task().state(i).base_pos;
                (Vec2::new(p.x, p.y), 0.0)
            })
            .collect();
        let student = StudentController::new(self.student.clone(), n, cfg.seed, "student");
        let mut driven;
        let mut observed;
        let ctrl: &mut dyn Controller = match cfg.driver {
            Driver::Student => {
                driven = student;
                &mut driven
            }
            Driver::Teacher => {
                observed = TeacherDriven {
                    labels,
                    student,
                    tape: Tape::new(),
                    scratch: Vec::new(),
                };
                &mut observed
            }
        };
        let (mut mean, mut var, mut truth) = (Vec::new(), Vec::new(), Vec::new());
        let mut missing = 0usize;
        let mut alive = vec![true; n];
        // The act at step s + 1 reads the observation after step s: collect the output of that act
        // against the observation it saw, i.e. before stepping. `run_trials` calls back after each
        // step, so keep the previous observation's truth and pair it with the next act's output.
        let mut prev_truth: Vec<f32> = Vec::new();
        let mut prev_missing: Vec<f32> = Vec::new();
        let commands = vec![Command::Velocity([0.5, 0.0, 0.0]); n];
        run_trials(&mut env, ctrl, &starts, &commands, total, |step, env, c| {
            // `c.output()` is the act of this step, on the observation after step − 1 (kept below).
            if let Some(out) = c
                .output()
                .filter(|_| step >= cfg.warmup && !prev_truth.is_empty())
            {
                for i in (0..n).filter(|&i| alive[i]) {
                    let r = i * HEIGHTS_DIM..(i + 1) * HEIGHTS_DIM;
                    mean.extend_from_slice(&out.heights_mean[r.clone()]);
                    var.extend_from_slice(&out.total_variance[r.clone()]);
                    truth.extend_from_slice(&prev_truth[r.clone()]);
                    missing += prev_missing[r].iter().filter(|&&m| m > 0.5).count();
                }
            }
            for (i, a) in alive.iter_mut().enumerate() {
                let f = env.task().done_flags(i);
                if f.terminated() || f.truncated() {
                    *a = false;
                }
            }
            let obs = env.observations();
            prev_truth.clear();
            prev_truth.extend_from_slice(obs.get(HEIGHTS_TRUE));
            prev_missing.clear();
            prev_missing.extend_from_slice(obs.get(HEIGHTS_MISSING));
        });
        anyhow::ensure!(
            !truth.is_empty(),
            "calibration {} at {intensity}: every env ended before the warm-up was over",
            preset.name()
        );
        Ok(Samples {
            mean,
            var,
            truth,
            missing,
        })
    }
}

/// Measure the calibration of the student at `student` (the teacher directory gives the task and the
/// input statistics).
///
/// # Errors
/// If a file does not load or the config is empty.
pub fn evaluate(
    cfg: &CalibrationConfig,
    teacher_dir: &Path,
    student: &Path,
    progress: &mut dyn FnMut(NoisePreset, f32),
) -> anyhow::Result<CalibrationReport> {
    let setup = Setup::load(cfg, teacher_dir, student)?;
    let mut rows = Vec::new();
    for &(preset, intensity) in &cfg.rows {
        let Samples {
            mean,
            var,
            truth,
            missing,
        } = setup.collect(cfg, preset, intensity)?;
        let cal = calibration_of(&mean, &var, &truth);
        rows.push(CalibrationRow {
            preset,
            intensity,
            samples: truth.len(),
            missing_fraction: missing as f64 / truth.len() as f64,
            mean_total_variance: var.iter().map(|&v| v as f64).sum::<f64>() / var.len() as f64,
            mean_true_height: truth.iter().map(|&v| v as f64).sum::<f64>() / truth.len() as f64,
            calibration: cal,
        });
        progress(preset, intensity);
    }
    let mut noisy: Vec<&CalibrationRow> = rows
        .iter()
        .filter(|r| r.preset == NoisePreset::Noisy)
        .collect();
    noisy.sort_by(|a, b| a.intensity.total_cmp(&b.intensity));
    let noisy_variance_monotone = noisy
        .windows(2)
        .all(|w| w[1].mean_total_variance > w[0].mean_total_variance);
    Ok(CalibrationReport {
        student: student.display().to_string(),
        config: cfg.clone(),
        rows,
        noisy_variance_monotone,
    })
}

/// A variance scale fitted by [`fit_variance_scale`].
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct VarianceFit {
    /// The factor on the student's total variance (relative to the variance it reports now).
    pub scale: f64,
    /// The central interval it calibrates (0.9: the 90 % interval).
    pub coverage: f64,
    /// Points the fit used (all rows of the config pooled).
    pub samples: usize,
    /// The interval's coverage on those points before and after the scale.
    pub coverage_before: f64,
    /// After.
    pub coverage_after: f64,
    /// The episodes' seed and rows.
    pub config: CalibrationConfig,
}

/// Fit a post-hoc variance scale for the student at `student`
/// (`wary_uncertainty::calibration::fit_variance_scale`): run the episodes of `cfg` (its rows
/// pooled; use a seed that the reported calibration does not use), and find the factor on the total
/// variance after which the central `coverage` interval holds that fraction of the points.
///
/// # Errors
/// As [`evaluate`].
pub fn fit_variance_scale(
    cfg: &CalibrationConfig,
    teacher_dir: &Path,
    student: &Path,
    coverage: f64,
) -> anyhow::Result<VarianceFit> {
    fit_on(&Setup::load(cfg, teacher_dir, student)?, cfg, coverage)
}

/// [`fit_variance_scale`] on a loaded setup.
fn fit_on(setup: &Setup, cfg: &CalibrationConfig, coverage: f64) -> anyhow::Result<VarianceFit> {
    anyhow::ensure!(
        coverage > 0.0 && coverage < 1.0,
        "variance scale: coverage {coverage} not in (0, 1)"
    );
    let (mut mean, mut var, mut truth) = (Vec::new(), Vec::new(), Vec::new());
    for &(preset, intensity) in &cfg.rows {
        let s = setup.collect(cfg, preset, intensity)?;
        mean.extend(s.mean);
        var.extend(s.var);
        truth.extend(s.truth);
    }
    let scale = wary_uncertainty::calibration::fit_variance_scale(&mean, &var, &truth, coverage);
    let z = wary_uncertainty::calibration::normal_quantile(0.5 + coverage / 2.0);
    let inside = |c: f64| {
        mean.iter()
            .zip(&var)
            .zip(&truth)
            .filter(|((m, v), t)| ((**t - **m) as f64).abs() <= z * (c * **v as f64).sqrt())
            .count() as f64
            / truth.len() as f64
    };
    Ok(VarianceFit {
        scale,
        coverage,
        samples: truth.len(),
        coverage_before: inside(1.0),
        coverage_after: inside(scale),
        config: cfg.clone(),
    })
}

/// Fit a variance scale for the student at `input` ([`fit_variance_scale`] on the episodes of
/// `cfg`) and write it, with the scale applied through `wary_policy::Student::set_variance_scale`
/// (its actions unchanged), to `output` (f32, atomically; `output` may be `input`). Returns the fit
/// and the student's new [`wary_policy::StudentConfig::variance_scale`] (the fit's factor times the
/// one the file had).
///
/// # Errors
/// As [`fit_variance_scale`], or if `output` cannot be written.
pub fn recalibrate(
    cfg: &CalibrationConfig,
    teacher_dir: &Path,
    input: &Path,
    output: &Path,
    coverage: f64,
) -> anyhow::Result<(VarianceFit, f32)> {
    let setup = Setup::load(cfg, teacher_dir, input)?;
    let fit = fit_on(&setup, cfg, coverage)?;
    let mut student = setup.student;
    let scale = student.config().variance_scale * fit.scale as f32;
    student.set_variance_scale(scale)?;
    student.save(output)?;
    Ok((fit, scale))
}

/// The seed of the episodes a variance scale is fitted on for a run of seed `seed`: never the
/// reported calibration's ([`CalibrationConfig::default`]'s 1 000 003).
pub fn fit_seed(seed: u64) -> u64 {
    2_000_003u64.wrapping_add(seed)
}

/// The teacher acts (mean actions on the env's critic group, the teacher's own normalised
/// observation); the student runs its step on the same observation and its actions are dropped.
struct TeacherDriven<'a> {
    labels: &'a TeacherLabels,
    student: StudentController,
    tape: Tape,
    scratch: Vec<f32>,
}

impl Controller for TeacherDriven<'_> {
    fn act(&mut self, env: &TaskEnv, actions: &mut [f32]) {
        self.scratch.resize(actions.len(), 0.0);
        self.student.act(env, &mut self.scratch);
        self.labels
            .act(&mut self.tape, env.observations().get(CRITIC), actions);
    }

    fn reset(&mut self, mask: &[bool]) {
        self.student.reset(mask);
    }

    fn name(&self) -> String {
        "teacher driving, student observing".into()
    }

    fn output(&self) -> Option<&StepOutput> {
        self.student.output()
    }
}

/// The reliability diagram (observed against expected quantile level per row, with the diagonal) and,
/// beside it, the mean total variance and the RMSE² of the `noisy` rows against intensity.
///
/// # Errors
/// If the file cannot be drawn.
pub fn plot_reliability(path: &Path, report: &CalibrationReport) -> anyhow::Result<()> {
    init_fonts()?;
    let e = |x: &dyn std::fmt::Display| anyhow::anyhow!("{}: {x}", path.display());
    let root = BitMapBackend::new(path, (1200, 520)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let (left, right) = root.split_horizontally(600);
    let mut chart = ChartBuilder::on(&left)
        .caption(
            "reliability of the height reconstruction",
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(0.0..1.0, 0.0..1.0)
        .map_err(|x| e(&x))?;
    chart
        .configure_mesh()
        .x_desc("expected quantile level p")
        .y_desc("observed frequency of y ≤ μ + σ Φ⁻¹(p)")
        .x_label_formatter(&tick)
        .y_label_formatter(&tick)
        .draw()
        .map_err(|x| e(&x))?;
    chart
        .draw_series(std::iter::once(PathElement::new(
            vec![(0.0, 0.0), (1.0, 1.0)],
            BLACK.stroke_width(1),
        )))
        .map_err(|x| e(&x))?
        .label("perfectly calibrated")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], BLACK));
    let shown: Vec<&CalibrationRow> = report
        .rows
        .iter()
        .filter(|r| r.preset != NoisePreset::Noisy || r.intensity == 1.0 || r.intensity == 0.0)
        .collect();
    for (k, r) in shown.iter().enumerate() {
        let col = PALETTE[k % PALETTE.len()];
        let pts: Vec<(f64, f64)> = r
            .calibration
            .curve
            .iter()
            .map(|c| (c.expected, c.observed))
            .collect();
        chart
            .draw_series(LineSeries::new(pts.clone(), col.stroke_width(2)))
            .map_err(|x| e(&x))?
            .label(format!(
                "{} i = {}: 90 % coverage {:.2}, ECE {:.3}",
                r.preset.name(),
                r.intensity,
                r.calibration.coverage_90,
                r.calibration.ece
            ))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], col.stroke_width(2)));
        chart
            .draw_series(pts.iter().map(|&p| Circle::new(p, 3, col.filled())))
            .map_err(|x| e(&x))?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|x| e(&x))?;
    let noisy: Vec<&CalibrationRow> = report
        .rows
        .iter()
        .filter(|r| r.preset == NoisePreset::Noisy)
        .collect();
    let ymax = noisy
        .iter()
        .map(|r| r.mean_total_variance.max(r.calibration.rmse.powi(2)))
        .fold(1e-6, f64::max)
        * 1.15;
    let mut chart = ChartBuilder::on(&right)
        .caption(
            "noisy preset: predicted vs actual error",
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(65)
        .build_cartesian_2d(-0.05..1.05, 0.0..ymax)
        .map_err(|x| e(&x))?;
    chart
        .configure_mesh()
        .x_desc("noise intensity i")
        .y_desc("m²")
        .x_label_formatter(&tick)
        .y_label_formatter(&tick)
        .draw()
        .map_err(|x| e(&x))?;
    for (k, (label, f)) in [
        (
            "mean total variance (eq. 3)",
            (&|r: &CalibrationRow| r.mean_total_variance) as &dyn Fn(&CalibrationRow) -> f64,
        ),
        (
            "mean squared error of the mean (RMSE²)",
            &|r: &CalibrationRow| r.calibration.rmse.powi(2),
        ),
    ]
    .into_iter()
    .enumerate()
    {
        let col = PALETTE[k % PALETTE.len()];
        let pts: Vec<(f64, f64)> = noisy.iter().map(|r| (r.intensity as f64, f(r))).collect();
        chart
            .draw_series(LineSeries::new(pts.clone(), col.stroke_width(2)))
            .map_err(|x| e(&x))?
            .label(label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], col.stroke_width(2)));
        chart
            .draw_series(pts.iter().map(|&p| Circle::new(p, 3, col.filled())))
            .map_err(|x| e(&x))?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|x| e(&x))?;
    root.present().map_err(|x| e(&x))?;
    Ok(())
}
