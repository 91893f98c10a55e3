//! Stage 1: train the privileged teacher with PPO on the terrain curriculum.
//!
//! ```sh
//! cargo run --release --example train_teacher -- --config configs/teacher.toml --out runs/teacher
//! cargo run --release --example train_teacher -- --config configs/teacher.toml --out runs/teacher --resume
//! ```
//!
//! Writes `metrics.csv`, `task_metrics.csv`, TensorBoard events, `learning_curve.png`, checkpoints
//! (`model_*.safetensors`, every `runner.save_interval` iterations, atomically) and `summary.json` into
//! `--out`, and at the end `teacher.safetensors` (the network and its observation normaliser only: what
//! `checkpoints/teacher/` ships). `--seed` overrides `runner.seed`; `--iterations` overrides
//! `iterations`; `--init-from CKPT` starts a new run from another run's checkpoint (a warm start,
//! e.g. to continue a teacher under changed rewards); `--export-only` writes `teacher.safetensors`
//! from the newest checkpoint and exits.

use std::path::PathBuf;

use clap::Parser;
use wary::cli::{RunArgs, write_json};
use wary::stages::teacher::{TEACHER_FILE, TeacherStage, export_run, train_from};

#[derive(Parser)]
#[command(about = "Train the privileged teacher (stage 1) with PPO")]
struct Args {
    #[command(flatten)]
    run: RunArgs,
    /// The stage config (TOML).
    #[arg(long, default_value = "configs/teacher.toml")]
    config: PathBuf,
    /// Continue the run in --out from its newest loadable checkpoint.
    #[arg(long)]
    resume: bool,
    /// Start a new run from this run checkpoint (`model_*.safetensors` of an earlier run, which may
    /// have had another config): its weights, optimiser state and normalisers; the run counts its
    /// iterations from 0 (`warm_start.txt` in --out says where it started).
    #[arg(long)]
    init_from: Option<PathBuf>,
    /// Train until this many iterations (default: the config's `iterations`).
    #[arg(long)]
    iterations: Option<usize>,
    /// Threads for the sim and the update (default: every core).
    #[arg(long)]
    threads: Option<usize>,
    /// Do not train: write `teacher.safetensors` (weights + normaliser) from the newest checkpoint
    /// in --out.
    #[arg(long)]
    export_only: bool,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let mut cfg = TeacherStage::load(&args.config)?;
    // An explicit --seed overrides the config's; the default 0 leaves it alone.
    if args.run.seed != 0 {
        cfg.runner.seed = args.run.seed;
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
    cfg.ppo.num_threads = cfg.ppo.num_threads.min(threads).max(1);
    cfg.validate()?;
    let out = args.run.out_dir("train_teacher")?;
    if args.export_only {
        let it = export_run(&cfg, &out)?;
        println!(
            "teacher: exported iteration {it} to {}",
            out.join(TEACHER_FILE).display()
        );
        return Ok(());
    }
    let s = train_from(&cfg, &out, args.resume, args.init_from.as_deref())?;
    write_json(&out.join("summary.json"), &s)?;
    println!(
        "teacher: {} iterations, {:.2e} samples in {:.0} s ({:.0} samples/s: env {:.0} s, inference {:.0} s, update {:.0} s); return {:.2}, episode {:.1} s, terrain level {:.2}; checkpoint {}",
        s.iterations,
        s.samples as f64,
        s.wall_s,
        s.samples_per_s,
        s.time_split_s[0],
        s.time_split_s[1],
        s.time_split_s[2],
        s.mean_return,
        s.mean_episode_s,
        s.mean_level,
        s.checkpoint.display()
    );
    Ok(())
}
