//! The paper's two real-robot scenarios (§3.1, Fig. 3) in simulation, 20 trials each (issue 16):
//!
//! - box edge: the robot stands on a 0.5 m box whose surroundings are missing from the height map
//!   (occlusion), commanded forward at 0.6 m/s for 20 s; success = it stays on the box, no fall;
//! - covered front camera: every scan point ahead of the base is missing for the first 10 s, then the
//!   map is visible again; goal 8 m ahead; success = it advances < 0.5 m while covered, then reaches
//!   the goal within 30 s.
//!
//! ```sh
//! cargo run --release --example scenarios
//! cargo run --release --example scenarios -- --trials 4 --skip finetune_baseline
//! ```
//!
//! Policies (skipped with a message when the file is missing, or on `--skip NAME`): the fine-tuned
//! uncertainty-aware student, the fine-tuned baseline, the BC-only uncertainty-aware student and the
//! teacher on true heights (which sees the drop at the box's edge). Mean actions. The details of the
//! protocol are in `wary::eval::scenarios`.
//!
//! Writes into `--out` (default `runs/scenarios`): `scenarios.json` (every trial, success rates with
//! 95 % Wilson intervals), `scenarios.png` (forward progress of every trial over time), and
//! `box_edge.gif` / `covered_camera.gif` (trial 0 of the first available of `--gif-policy`: side and
//! top view, scan points coloured by the student's total variance), then one summary line.

use std::path::PathBuf;

use clap::Parser;
use wary::cli::{RunArgs, write_json};
use wary::eval::risk::{PolicyKind, PolicySpec};
use wary::eval::scenarios::{ScenarioConfig, evaluate, plot_scenarios, write_animations};

#[derive(Parser)]
#[command(about = "The box-edge and covered-camera scenarios of the paper (Fig. 3) in simulation")]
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
    /// The students' directory (`{finetune,distill}_{uncertainty,baseline}/student.safetensors`).
    #[arg(long, default_value = "checkpoints/students")]
    students: PathBuf,
    /// Policies not to evaluate (finetune_uncertainty, finetune_baseline, bc_uncertainty, teacher).
    #[arg(long, value_delimiter = ',')]
    skip: Vec<String>,
    /// Trials per policy and scenario.
    #[arg(long, default_value_t = 20)]
    trials: usize,
    /// Policies whose trial 0 is animated, first available first.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "finetune_uncertainty,bc_uncertainty,teacher"
    )]
    gif_policy: Vec<String>,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let out = args.run.out_dir("scenarios")?;
    let names = [
        ("finetune_uncertainty", "finetune_uncertainty"),
        ("finetune_baseline", "finetune_baseline"),
        ("bc_uncertainty", "distill_uncertainty"),
    ];
    let all: Vec<&str> = names.iter().map(|n| n.0).chain(["teacher"]).collect();
    for s in &args.skip {
        anyhow::ensure!(
            all.contains(&s.as_str()),
            "--skip {s}: not one of {}",
            all.join(", ")
        );
    }
    let mut policies: Vec<PolicySpec> = names
        .iter()
        .map(|(name, dir)| PolicySpec {
            name: (*name).into(),
            kind: PolicyKind::Student(args.students.join(dir).join("student.safetensors")),
        })
        .collect();
    policies.push(PolicySpec {
        name: "teacher".into(),
        kind: PolicyKind::Teacher,
    });
    policies.retain(|p| !args.skip.contains(&p.name));
    let available = |p: &PolicySpec| match &p.kind {
        PolicyKind::Student(path) => path.is_file(),
        PolicyKind::Teacher => true,
    };
    let frames_policy = args
        .gif_policy
        .iter()
        .find(|g| policies.iter().any(|p| &p.name == *g && available(p)))
        .cloned();
    let cfg = ScenarioConfig {
        trials: args.trials,
        seed: args.run.seed,
        frames_policy,
        persistence_cell: args.persistence_cell,
        ..ScenarioConfig::default()
    };
    let bar = indicatif::ProgressBar::new((policies.len() * 2) as u64);
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{elapsed_precise} [{bar:30}] {pos}/{len} (eta {eta}) | {msg}",
    ) {
        bar.set_style(style.progress_chars("=> "));
    }
    let report = evaluate(&cfg, &args.teacher, &policies, &mut |p, s| {
        bar.inc(1);
        bar.set_message(format!("{p}: {s} done"));
    })?;
    bar.finish_and_clear();
    for s in &report.skipped {
        eprintln!("skipped {}: {}", s.policy, s.reason);
    }
    write_json(&out.join("scenarios.json"), &report)?;
    plot_scenarios(&out.join("scenarios.png"), &report)?;
    let files = write_animations(&report, &out)?;
    println!(
        "{}; {} animations; files in {}",
        report.summary(),
        files.len(),
        out.display()
    );
    Ok(())
}
