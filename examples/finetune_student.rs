//! Stage 3: PPO fine-tuning of a distilled student (eq. 4), belief encoder/decoder frozen.
//!
//! ```sh
//! cargo run --release --example finetune_student -- --variant uncertainty
//! cargo run --release --example finetune_student -- --variant baseline
//! ```
//!
//! Writes the runner's `metrics.csv`, TensorBoard events, `learning_curve.png`, checkpoints and the
//! fine-tuned `student.safetensors` into `--out` (default `runs/finetune_<variant>`), and
//! `finetune_curves.png` with the return of both variants when the other run is beside it (or at
//! `--compare-with DIR`).

use std::path::{Path, PathBuf};

use clap::Parser;
use wary::cli::RunArgs;
use wary::plot::{PALETTE, Series, line_chart};
use wary::stages::finetune::{FinetuneStage, finetune};
use wary::stages::student::Variant;

#[derive(Parser)]
#[command(about = "Fine-tune a distilled student with PPO (stage 3)")]
struct Args {
    #[command(flatten)]
    run: RunArgs,
    /// The stage config (TOML).
    #[arg(long, default_value = "configs/finetune.toml")]
    config: PathBuf,
    /// Which student.
    #[arg(long, value_enum, default_value = "uncertainty")]
    variant: Variant,
    /// Continue the run in --out.
    #[arg(long)]
    resume: bool,
    /// Train until this many iterations (default: the config's).
    #[arg(long)]
    iterations: Option<usize>,
    /// Where the distilled students are (overrides `students`).
    #[arg(long)]
    students: Option<PathBuf>,
    /// The other variant's run directory, drawn beside this one in `finetune_curves.png` (default:
    /// `finetune_<other variant>` beside `--out`).
    #[arg(long)]
    compare_with: Option<PathBuf>,
    /// Threads (default: every core).
    #[arg(long)]
    threads: Option<usize>,
}

fn returns(dir: &Path) -> Vec<(f64, f64)> {
    let Ok(text) = std::fs::read_to_string(dir.join("metrics.csv")) else {
        return Vec::new();
    };
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let (Some(x), Some(y)) = (
        head.iter().position(|h| *h == "global_step"),
        head.iter().position(|h| *h == "mean_return"),
    ) else {
        return Vec::new();
    };
    lines
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            Some((f.get(x)?.parse().ok()?, f.get(y)?.parse().ok()?))
        })
        .collect()
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let mut cfg = FinetuneStage::load(&args.config)?;
    if args.run.seed != 0 {
        cfg.runner.seed = args.run.seed;
    }
    if let Some(it) = args.iterations {
        cfg.iterations = it;
    }
    if let Some(s) = &args.students {
        cfg.students = s.clone();
    }
    let threads = args
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build_global()?;
    cfg.ppo.num_threads = cfg.ppo.num_threads.min(threads).max(1);
    let name = format!("finetune_{}", args.variant.name());
    let out = args.run.out_dir(&name)?;
    let t0 = std::time::Instant::now();
    let runner = finetune(&cfg, args.variant, &out, args.resume)?;
    let wall = t0.elapsed().as_secs_f64();
    // Both variants' returns in one picture, when the other run sits beside this one.
    let other = match args.variant {
        Variant::Uncertainty => Variant::Baseline,
        Variant::Baseline => Variant::Uncertainty,
    };
    let other_dir = args.compare_with.clone().unwrap_or_else(|| {
        out.parent()
            .unwrap_or(Path::new("."))
            .join(format!("finetune_{}", other.name()))
    });
    let (mine, theirs) = (returns(&out), returns(&other_dir));
    if !theirs.is_empty() {
        eprintln!(
            "finetune_curves.png: the {} curve is {}",
            other.name(),
            other_dir.join("metrics.csv").display()
        );
    }
    let mut series = vec![Series {
        label: args.variant.name(),
        points: &mine,
        color: PALETTE[0],
    }];
    if !theirs.is_empty() {
        series.push(Series {
            label: other.name(),
            points: &theirs,
            color: PALETTE[1],
        });
    }
    if let Err(e) = line_chart(
        &out.join("finetune_curves.png"),
        "stage 3: PPO fine-tuning of the students",
        "env steps (samples)",
        "mean episode return (last 100 episodes)",
        &series,
        false,
    ) {
        eprintln!("finetune_curves.png not drawn: {e}");
    }
    let last = runner.history().last().cloned().unwrap_or_default();
    println!(
        "{} student fine-tuned: {} iterations, {:.2e} samples in {:.0} s; return {:.2}, episode {:.1} s; {}",
        args.variant.name(),
        runner.iteration(),
        runner.global_step() as f64,
        wall,
        last.mean_return,
        last.mean_episode_length * 0.02,
        out.join(wary::stages::student::STUDENT_FILE).display()
    );
    Ok(())
}
