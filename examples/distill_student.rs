//! Stage 2: distil the shipped teacher into a student (DAgger; action MSE + eq. 1 NLLs).
//!
//! ```sh
//! cargo run --release --example distill_student -- --variant uncertainty
//! cargo run --release --example distill_student -- --variant baseline --resume
//! ```
//!
//! Writes `distill_metrics.csv`, `distill_curves.png`, checkpoints (`distill_*.safetensors`,
//! exact resume), `student.safetensors` + `student_norm.json` and `summary.json` into `--out`
//! (default `runs/distill_<variant>`), then measures the calibration of the height reconstruction
//! on held-out episodes per noise preset (`wary::eval::calibration`; `calibration.json`,
//! `reliability.png`; `--no-calibration` skips it). Before that it fits a post-hoc variance scale on
//! nominal episodes of another seed so that the 90 % interval holds 90 % of the true heights, and
//! stores it in `student.safetensors` (`variance_fit.json`; `--no-variance-fit` keeps the variance
//! as trained; the same as `calibrate_student`). `--calibration-only` measures only the calibration
//! of the finished run in `--out` (its `student.safetensors`), without loading its checkpoints.

use std::path::PathBuf;

use clap::Parser;
use wary::cli::{RunArgs, write_json};
use wary::eval::calibration::{self, CalibrationConfig, Driver};
use wary::stages::student::{DistillStage, Variant, distill};
use wary_sim::noise::NoisePreset;

#[derive(Parser)]
#[command(about = "Distil the teacher into a student (stage 2)")]
struct Args {
    #[command(flatten)]
    run: RunArgs,
    /// The stage config (TOML).
    #[arg(long, default_value = "configs/distill.toml")]
    config: PathBuf,
    /// Which student.
    #[arg(long, value_enum, default_value = "uncertainty")]
    variant: Variant,
    /// Continue the run in --out from its newest loadable checkpoint.
    #[arg(long)]
    resume: bool,
    /// Train until this many iterations (default: the config's).
    #[arg(long)]
    iterations: Option<usize>,
    /// Threads (default: every core).
    #[arg(long)]
    threads: Option<usize>,
    /// Skip the held-out calibration of the height reconstruction after training.
    #[arg(long)]
    no_calibration: bool,
    /// Who acts in the calibration episodes: the teacher (paired rows, the default) or the student.
    #[arg(long, value_enum, default_value = "teacher")]
    calibration_driver: Driver,
    /// Only measure the calibration of the finished run in --out (its student.safetensors, under the
    /// config's noise); no training.
    #[arg(long, conflicts_with_all = ["resume", "no_calibration"])]
    calibration_only: bool,
    /// Keep the variance as trained: do not fit the post-hoc variance scale on held-out nominal
    /// episodes (by default it is fitted after training and stored in `student.safetensors`).
    #[arg(long)]
    no_variance_fit: bool,
}

/// The held-out calibration protocol with this run's driver and the noise the student trained on.
fn calibration_config(args: &Args, cfg: &DistillStage) -> CalibrationConfig {
    CalibrationConfig {
        driver: args.calibration_driver,
        persistence_cell: cfg.task.noise.persistence_cell,
        ..CalibrationConfig::default()
    }
}

/// Fit the post-hoc variance scale (`wary::eval::calibration::recalibrate`) on nominal episodes of
/// the fit seed and store it in `student` (in place); `variance_fit.json` in `out`.
fn fit_variance(
    args: &Args,
    cfg: &DistillStage,
    out: &std::path::Path,
    student: &std::path::Path,
) -> anyhow::Result<String> {
    let c = CalibrationConfig {
        seed: calibration::fit_seed(cfg.seed),
        rows: vec![(NoisePreset::Nominal, 1.0)],
        ..calibration_config(args, cfg)
    };
    let (fit, scale) = calibration::recalibrate(&c, &cfg.teacher, student, student, 0.9)?;
    write_json(&out.join("variance_fit.json"), &fit)?;
    Ok(format!(
        "variance scale {scale} (fit episodes: 90 % coverage {:.3} → {:.3})",
        fit.coverage_before, fit.coverage_after
    ))
}

/// The held-out calibration of `student` (wary::eval::calibration): `calibration.json` and
/// `reliability.png` in `out`; returns its part of the summary line.
fn calibrate(
    args: &Args,
    cfg: &DistillStage,
    out: &std::path::Path,
    student: &std::path::Path,
) -> anyhow::Result<String> {
    let c = calibration_config(args, cfg);
    let bar = indicatif::ProgressBar::new(c.rows.len() as u64);
    let report = calibration::evaluate(&c, &cfg.teacher, student, &mut |p, i| {
        bar.inc(1);
        bar.set_message(format!("calibration: {} i = {i}", p.name()));
    })?;
    bar.finish_and_clear();
    write_json(&out.join("calibration.json"), &report)?;
    calibration::plot_reliability(&out.join("reliability.png"), &report)?;
    let nominal = report.row(NoisePreset::Nominal, 1.0);
    Ok(format!(
        "held out: nominal 90 % coverage {}, noisy variance rising with intensity: {}",
        nominal.map_or("-".into(), |r| format!("{:.3}", r.calibration.coverage_90)),
        report.noisy_variance_monotone
    ))
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let mut cfg = DistillStage::load(&args.config)?;
    if args.run.seed != 0 {
        cfg.seed = args.run.seed;
    }
    if let Some(it) = args.iterations {
        cfg.iterations = it;
    }
    let threads = args
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build_global()?;
    let name = format!("distill_{}", args.variant.name());
    let out = args.run.out_dir(&name)?;
    if args.calibration_only {
        let student = out.join(wary::stages::student::STUDENT_FILE);
        anyhow::ensure!(
            student.exists(),
            "--calibration-only: {} does not exist (no finished run in {})",
            student.display(),
            out.display()
        );
        let cal = calibrate(&args, &cfg, &out, &student)?;
        println!(
            "{} student {}: {cal}",
            args.variant.name(),
            student.display()
        );
        return Ok(());
    }
    let s = distill(&cfg, args.variant, &out, args.resume)?;
    write_json(&out.join("summary.json"), &s)?;
    let mut cal = String::new();
    if !args.no_variance_fit {
        cal += &format!("; {}", fit_variance(&args, &cfg, &out, &s.student)?);
    }
    if !args.no_calibration {
        cal += &format!("; {}", calibrate(&args, &cfg, &out, &s.student)?);
    }
    println!(
        "{} student: {} iterations, {:.2e} samples in {:.0} s (env {:.0} s, inference {:.0} s, update {:.0} s); action MSE {:.4}, height RMSE {:.3} m, NLL {:.3}; {}{}",
        args.variant.name(),
        s.iterations,
        s.samples as f64,
        s.wall_s,
        s.time_split_s[0],
        s.time_split_s[1],
        s.time_split_s[2],
        s.action_mse,
        s.heights_rmse,
        s.heights_nll,
        s.student.display(),
        cal
    );

    Ok(())
}
