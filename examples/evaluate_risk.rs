//! The risk-aversion evaluation (paper §3, Fig. 2 and 4; ARCHITECTURE.md §6; issue 15): flat ground, a
//! goal 10 m ahead, a band 4–6 m ahead whose height map carries the `noisy` preset at intensity
//! i ∈ {0, 0.2, …, 1}; a refusal is a trial whose base never enters the band within 20 s and that
//! did not fall; `R = N_R / N_T` with a 95 % Wilson interval. Mean actions throughout.
//!
//! ```sh
//! cargo run --release --example evaluate_risk                                   # every policy found
//! cargo run --release --example evaluate_risk -- --trials 4 --steps 300 --skip teacher
//! cargo run --release --example evaluate_risk -- --hidden-pit 1 --out runs/hidden_pit  # beyond the paper
//! ```
//!
//! `--hidden-pit D` (ours, beyond the paper): the ground under the band is a pit D m deep across the
//! lane and the band's scan shows a flat phantom floor with the band's noise on top, as stage 3's
//! hiding covers do (`configs/finetune.toml`). There a refusal is what keeps a student out of the pit,
//! and a "fall" is a fall into it; the teacher, on true heights, sees the pit.
//!
//! Policies (each skipped with a message when its file is missing, or on `--skip NAME`):
//! - `bc_uncertainty`: the distilled (BC-only) uncertainty-aware student, `--bc-uncertainty`;
//! - `finetune_baseline`: the fine-tuned student without the variance input, `--finetune-baseline`;
//! - `finetune_uncertainty`: the fine-tuned uncertainty-aware student, `--finetune-uncertainty`;
//! - `teacher`: the teacher on true heights (it sees no band), the reference.
//!
//! `--teacher DIR` (default `checkpoints/teacher`) is needed by all of them: its `teacher.toml` gives
//! the task and its normaliser the students' input statistics.
//!
//! Protocol decisions (the details are in `wary::eval::risk`):
//! - the task is the teacher stage's, without curriculum, domain randomisation or pushes;
//! - outside the band the height map carries the task's `nominal` preset everywhere (a good map), not
//!   the training's random noise regions, so that the band is the only bad region on the lane;
//! - the band is the task's `noisy` preset scaled by i (i = 0: noise-free, i = 1: the strongest used
//!   in training), across the whole width;
//! - the goal is 10 m ahead at the trial's own y, walked to at 0.6 m/s in the goal-directed heading
//!   mode; trial k starts jittered by U(±0.25) m in y and U(±0.05) rad in yaw from a stream of
//!   `--seed`, the same start for every policy and intensity (paired trials);
//! - "fell" is any termination or quarantine; a fallen trial is never a refusal; the episode time-out
//!   is moved past the trial's end (no env is reset mid-trial);
//! - "entered" is the base position's x reaching the band's start;
//! - Fig. 4 shows trial 0 of `finetune_uncertainty` (else `bc_uncertainty`) at the highest intensity
//!   given (1 by default), at the step its base is closest to the band's start without having
//!   entered: the step before it enters, or its closest approach when it refuses.
//!
//! Writes into `--out` (default `runs/evaluate_risk`): `risk.json` (every trial, R with its Wilson
//! interval per policy and intensity, the protocol, the Fig. 4 snapshot), `refusal_rate.png` (Fig. 2a:
//! BC-only vs fine-tuned uncertainty-aware; Fig. 2b: fine-tuned baseline vs uncertainty-aware; the
//! teacher in both as the reference), `fig4.png` (one uncertainty-aware trial at i = 1 at the band's
//! edge: per foot the true heights, the noisy input, the reconstruction and ± σ = sqrt(total
//! variance)), `refusal.gif` (that trial animated: side and top view, scan points coloured by the
//! student's total variance), and prints one summary line.

use std::path::PathBuf;

use clap::Parser;
use wary::cli::{RunArgs, write_json};
use wary::eval::risk::{PolicyKind, PolicySpec, RiskConfig, evaluate, plot_fig4, plot_refusal};

#[derive(Parser)]
#[command(about = "Refusal rate of the students in front of a noisy band (paper Fig. 2 and 4)")]
struct Args {
    #[command(flatten)]
    run: RunArgs,
    /// Side of the world cells the scan noise stays fixed in for a trial (m; 0 = new noise every step).
    /// Default: the students' training noise (`configs/distill.toml`).
    #[arg(long, default_value_t = wary::eval::STUDENT_PERSISTENCE_CELL)]
    persistence_cell: f32,
    /// The teacher directory (`teacher.safetensors`, `teacher.toml`).
    #[arg(long, default_value = "checkpoints/teacher")]
    teacher: PathBuf,
    /// The distilled (BC-only) uncertainty-aware student.
    #[arg(
        long,
        default_value = "checkpoints/students/distill_uncertainty/student.safetensors"
    )]
    bc_uncertainty: PathBuf,
    /// The fine-tuned baseline student.
    #[arg(
        long,
        default_value = "checkpoints/students/finetune_baseline/student.safetensors"
    )]
    finetune_baseline: PathBuf,
    /// The fine-tuned uncertainty-aware student.
    #[arg(
        long,
        default_value = "checkpoints/students/finetune_uncertainty/student.safetensors"
    )]
    finetune_uncertainty: PathBuf,
    /// Policies not to evaluate (bc_uncertainty, finetune_baseline, finetune_uncertainty, teacher).
    #[arg(long, value_delimiter = ',')]
    skip: Vec<String>,
    /// Trials per policy and intensity N_T.
    #[arg(long, default_value_t = 20)]
    trials: usize,
    /// Policy steps per trial (50 Hz; 1000 = 20 s).
    #[arg(long, default_value_t = 1000)]
    steps: usize,
    /// Band noise intensities.
    #[arg(long, value_delimiter = ',', default_value = "0,0.2,0.4,0.6,0.8,1")]
    intensities: Vec<f32>,
    /// Depth of a pit hidden under the band (m; 0 = the paper's protocol, flat ground).
    #[arg(long, default_value_t = 0.0)]
    hidden_pit: f32,
    /// Intensity of the nominal noise everywhere outside the band (the protocol: 1).
    #[arg(long, default_value_t = 1.0)]
    background_intensity: f32,
}

const BC_U: &str = "bc_uncertainty";
const FT_B: &str = "finetune_baseline";
const FT_U: &str = "finetune_uncertainty";
const TEACHER: &str = "teacher";

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let out = args.run.out_dir("evaluate_risk")?;
    for s in &args.skip {
        anyhow::ensure!(
            [BC_U, FT_B, FT_U, TEACHER].contains(&s.as_str()),
            "--skip {s}: not one of {BC_U}, {FT_B}, {FT_U}, {TEACHER}"
        );
    }
    let fig4_intensity = args.intensities.iter().copied().fold(0.0f32, f32::max);
    let cfg = RiskConfig {
        intensities: args.intensities.clone(),
        trials: args.trials,
        steps: args.steps,
        seed: args.run.seed,
        fig4_intensity,
        fig4_policies: vec![FT_U.into(), BC_U.into()],
        persistence_cell: args.persistence_cell,
        hidden_pit: args.hidden_pit,
        background_intensity: args.background_intensity,
        ..RiskConfig::default()
    };
    let policies: Vec<PolicySpec> = [
        (BC_U, PolicyKind::Student(args.bc_uncertainty.clone())),
        (FT_B, PolicyKind::Student(args.finetune_baseline.clone())),
        (FT_U, PolicyKind::Student(args.finetune_uncertainty.clone())),
        (TEACHER, PolicyKind::Teacher),
    ]
    .into_iter()
    .filter(|(n, _)| !args.skip.iter().any(|s| s == n))
    .map(|(n, kind)| PolicySpec {
        name: n.into(),
        kind,
    })
    .collect();
    let bar = indicatif::ProgressBar::new((policies.len() * cfg.intensities.len()) as u64);
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{elapsed_precise} [{bar:30}] {pos}/{len} (eta {eta}) | {msg}",
    ) {
        bar.set_style(style.progress_chars("=> "));
    }
    let report = evaluate(&cfg, &args.teacher, &policies, &mut |p, i| {
        bar.inc(1);
        bar.set_message(format!("{p} i = {i} done"));
    })?;
    bar.finish_and_clear();
    for s in &report.skipped {
        eprintln!("skipped {}: {}", s.policy, s.reason);
    }
    write_json(&out.join("risk.json"), &report)?;
    plot_refusal(
        &out.join("refusal_rate.png"),
        &report,
        &[
            (BC_U, "BC only, uncertainty-aware"),
            (FT_U, "fine-tuned, uncertainty-aware"),
            (TEACHER, "teacher (true heights)"),
        ],
        &[
            (FT_B, "fine-tuned baseline (no variance input)"),
            (FT_U, "fine-tuned, uncertainty-aware"),
            (TEACHER, "teacher (true heights)"),
        ],
    )?;
    match &report.fig4 {
        Some(snap) => plot_fig4(&out.join("fig4.png"), snap)?,
        None => eprintln!(
            "no fig4.png: neither {FT_U} nor {BC_U} ran at i = {fig4_intensity} (or the trial never was short of the band)"
        ),
    }
    wary::eval::risk::write_refusal_gif(&out.join("refusal.gif"), &report)?;
    println!("{}; files in {}", report.summary(), out.display());
    Ok(())
}
