//! Recalibrate a student's height variance after training: fit one factor on its total variance
//! (eq. 3) so that the central 90 % interval holds 90 % of the true heights on held-out nominal
//! episodes, and write the student with that factor (`wary_policy::Student::set_variance_scale`,
//! which keeps its actions unchanged).
//!
//! ```sh
//! cargo run --release --example calibrate_student -- \
//!   --student checkpoints/students/distill_uncertainty/student.safetensors --out runs/calibrate_student
//! ```
//!
//! The fit runs the calibration protocol of `wary::eval::calibration` (the teacher drives, the
//! student observes) on the nominal preset with its own seed (`2_000_003 + --seed`,
//! `wary::eval::calibration::fit_seed`), never the
//! seed the calibration is reported on (`1_000_003`); the fitted factor is the 90 %-quantile of the
//! squared standardised errors over `1.645²` (`wary_uncertainty::calibration::fit_variance_scale`).
//! Then it measures the held-out calibration of every preset before and after the factor.
//!
//! Writes into `--out`: `student.safetensors` (f32, the factor in its config), `variance_fit.json`,
//! `calibration_before.json`, `calibration.json`, `reliability.png`; prints one line. A fine-tuned
//! student of the same parent takes the same factor with
//! `convert_student --variance-scale C --parent NEW_PARENT`.

use std::path::PathBuf;

use clap::Parser;
use wary::cli::{RunArgs, write_json};
use wary::eval::calibration::{self, CalibrationConfig, CalibrationReport};
use wary_sim::noise::NoisePreset;

#[derive(Parser)]
#[command(about = "Fit a post-hoc variance scale on held-out nominal episodes")]
struct Args {
    #[command(flatten)]
    run: RunArgs,
    /// The student file to recalibrate.
    #[arg(long)]
    student: PathBuf,
    /// The teacher directory (task, input statistics; it drives the episodes).
    #[arg(long, default_value = "checkpoints/teacher")]
    teacher: PathBuf,
    /// The central interval to calibrate.
    #[arg(long, default_value_t = 0.9)]
    coverage: f64,
    /// Envs of the fit (each counts 200 steps × 208 points).
    #[arg(long, default_value_t = 32)]
    fit_envs: usize,
}

fn report(
    cfg: &CalibrationConfig,
    teacher: &std::path::Path,
    student: &std::path::Path,
    what: &str,
) -> anyhow::Result<CalibrationReport> {
    let bar = indicatif::ProgressBar::new(cfg.rows.len() as u64);
    let r = calibration::evaluate(cfg, teacher, student, &mut |p, i| {
        bar.inc(1);
        bar.set_message(format!("{what}: {} i = {i}", p.name()));
    })?;
    bar.finish_and_clear();
    Ok(r)
}

fn nominal_90(r: &CalibrationReport) -> f64 {
    r.row(NoisePreset::Nominal, 1.0)
        .map_or(f64::NAN, |r| r.calibration.coverage_90)
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let out = args.run.out_dir("calibrate_student")?;
    let held_out = CalibrationConfig::default();
    let fit_cfg = CalibrationConfig {
        envs: args.fit_envs,
        seed: calibration::fit_seed(args.run.seed),
        rows: vec![(NoisePreset::Nominal, 1.0)],
        ..CalibrationConfig::default()
    };
    anyhow::ensure!(
        fit_cfg.seed != held_out.seed,
        "--seed {} makes the fit's episodes those of the held-out report (seed {})",
        args.run.seed,
        held_out.seed
    );
    let path = out.join("student.safetensors");
    let (fit, scale) =
        calibration::recalibrate(&fit_cfg, &args.teacher, &args.student, &path, args.coverage)?;
    write_json(&out.join("variance_fit.json"), &fit)?;
    let before = report(&held_out, &args.teacher, &args.student, "before")?;
    write_json(&out.join("calibration_before.json"), &before)?;
    let after = report(&held_out, &args.teacher, &path, "after")?;
    write_json(&out.join("calibration.json"), &after)?;
    calibration::plot_reliability(&out.join("reliability.png"), &after)?;
    println!(
        "variance scale {} (fitted on {} nominal points, seed {}: {:.0} % coverage {:.3} → {:.3}); held out (seed {}): nominal {:.0} % coverage {:.3} → {:.3}, noisy variance rising: {} → {}; {}",
        scale,
        fit.samples,
        fit_cfg.seed,
        args.coverage * 100.0,
        fit.coverage_before,
        fit.coverage_after,
        held_out.seed,
        args.coverage * 100.0,
        nominal_90(&before),
        nominal_90(&after),
        before.noisy_variance_monotone,
        after.noisy_variance_monotone,
        path.display()
    );
    Ok(())
}
