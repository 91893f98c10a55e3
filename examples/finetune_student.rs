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
use wary::plot::{PALETTE, Panel, Series, panel_chart};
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

/// A run's variant, its returns and its share of falls against env steps.
type Curves = (Variant, Vec<(f64, f64)>, Vec<(f64, f64)>);

/// `(global_step, column)` of every row of `dir/metrics.csv` for each of `names`, read by the
/// columns' names (empty where the file or a column is missing).
fn columns<const N: usize>(dir: &Path, names: [&str; N]) -> [Vec<(f64, f64)>; N] {
    let mut out = std::array::from_fn(|_| Vec::new());
    let Ok(text) = std::fs::read_to_string(dir.join("metrics.csv")) else {
        return out;
    };
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let at = |name: &str| head.iter().position(|h| *h == name);
    let Some(x) = at("global_step") else {
        return out;
    };
    let ys = names.map(at);
    for l in lines {
        let f: Vec<&str> = l.split(',').collect();
        let Some(step) = f.get(x).and_then(|v| v.parse().ok()) else {
            continue;
        };
        for (points, y) in out.iter_mut().zip(ys) {
            if let Some(v) = y.and_then(|y| f.get(y)?.parse().ok()) {
                points.push((step, v));
            }
        }
    }
    out
}

/// The mean of the finite values among the last `window` points, at each point (a rollout ends only
/// about ten episodes, so one iteration's share of falls is noisy).
fn trailing_mean(points: &[(f64, f64)], window: usize) -> Vec<(f64, f64)> {
    (0..points.len())
        .map(|k| {
            let w: Vec<f64> = points[k.saturating_sub(window - 1)..=k]
                .iter()
                .map(|p| p.1)
                .filter(|v| v.is_finite())
                .collect();
            let mean = if w.is_empty() {
                f64::NAN
            } else {
                w.iter().sum::<f64>() / w.len() as f64
            };
            (points[k].0, mean)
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
    let runs = [(args.variant, out.as_path()), (other, other_dir.as_path())];
    let curves: Vec<_> = runs
        .iter()
        .map(|&(v, dir)| {
            let [ret, falls] = columns(dir, ["mean_return", "termination_share"]);
            (v, ret, trailing_mean(&falls, 20))
        })
        .filter(|c| !c.1.is_empty())
        .collect();
    if curves.len() > 1 {
        eprintln!(
            "finetune_curves.png: the {} curves are {}",
            other.name(),
            other_dir.join("metrics.csv").display()
        );
    }
    let series = |pick: fn(&Curves) -> &Vec<(f64, f64)>| {
        curves
            .iter()
            .zip(PALETTE)
            .map(|(c, color)| Series {
                label: c.0.name(),
                points: pick(c),
                color,
            })
            .collect::<Vec<_>>()
    };
    let panels = [
        Panel {
            title: "stage 3: PPO fine-tuning of the students",
            x_label: "env steps (samples)",
            y_label: "mean episode return (last 100 episodes)",
            series: series(|c| &c.1),
            log_y: false,
        },
        Panel {
            title: "episodes ending in a fall (not a time-out)",
            x_label: "env steps (samples)",
            y_label: "share of the rollout's ended episodes, mean of 20 iterations",
            series: series(|c| &c.2),
            log_y: false,
        },
    ];
    if let Err(e) = panel_chart(&out.join("finetune_curves.png"), (1400, 560), 2, &panels) {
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
