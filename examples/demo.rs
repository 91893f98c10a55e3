//! The demo (issue 16): from the shipped checkpoints, a reduced risk-aversion evaluation (all six
//! noise intensities, fewer trials than `evaluate_risk`, the same protocol) of the fine-tuned
//! uncertainty-aware and baseline students, and the box-edge and covered-camera scenarios with a few
//! trials, with pictures.
//!
//! ```sh
//! cargo run --release --example demo
//! ```
//!
//! Needs `checkpoints/teacher/` (the task and the students' input statistics) and
//! `checkpoints/students/finetune_{uncertainty,baseline}/student.safetensors`; a missing or corrupt
//! file is an error naming it and the command that produces it.
//!
//! Writes into `--out` (default `runs/demo`): `risk.json`, `refusal_rate.png` (Fig. 2b: baseline vs
//! uncertainty-aware), `fig4.png` and `refusal.gif` (one uncertainty-aware trial at i = 1),
//! `scenarios.json`, `scenarios.png`, `box_edge.{gif,png}`, `covered_camera.{gif,png}` and
//! `demo.json` (the summary), then one line with R per intensity for both students and the scenario
//! success rates.

use std::path::PathBuf;

use clap::Parser;
use wary::cli::{RunArgs, require_file as require, write_json};
use wary::eval::risk::{
    PolicyKind, PolicySpec, RiskConfig, evaluate as evaluate_risk, plot_fig4, plot_refusal,
    write_refusal_gif,
};
use wary::eval::scenarios::{
    BOX_EDGE, COVERED_CAMERA, ScenarioConfig, evaluate as evaluate_scenarios, plot_scenarios,
    write_animations,
};

#[derive(Parser)]
#[command(about = "Risk-aversion and the paper's two scenarios from the shipped checkpoints")]
struct Args {
    #[command(flatten)]
    run: RunArgs,
    /// The teacher directory.
    #[arg(long, default_value = "checkpoints/teacher")]
    teacher: PathBuf,
    /// The students' directory.
    #[arg(long, default_value = "checkpoints/students")]
    students: PathBuf,
    /// Trials per policy and noise intensity (evaluate_risk uses 20).
    #[arg(long, default_value_t = 10)]
    trials: usize,
    /// Trials per policy and scenario (the scenarios example uses 20).
    #[arg(long, default_value_t = 5)]
    scenario_trials: usize,
}

const FT_U: &str = "finetune_uncertainty";
const FT_B: &str = "finetune_baseline";

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let out = args.run.out_dir("demo")?;
    let t0 = std::time::Instant::now();
    require(
        &args.teacher.join("teacher.safetensors"),
        "cargo run --release --example train_teacher",
    )?;
    require(
        &args.teacher.join("teacher.toml"),
        "cargo run --release --example train_teacher",
    )?;
    let ft_u = require(
        &args
            .students
            .join("finetune_uncertainty/student.safetensors"),
        "cargo run --release --example finetune_student -- --variant uncertainty",
    )?;
    let ft_b = require(
        &args.students.join("finetune_baseline/student.safetensors"),
        "cargo run --release --example finetune_student -- --variant baseline",
    )?;
    let policies = vec![
        PolicySpec {
            name: FT_U.into(),
            kind: PolicyKind::Student(ft_u),
        },
        PolicySpec {
            name: FT_B.into(),
            kind: PolicyKind::Student(ft_b),
        },
    ];
    let risk_cfg = RiskConfig {
        trials: args.trials,
        seed: args.run.seed,
        fig4_policies: vec![FT_U.into()],
        ..RiskConfig::default()
    };
    let scen_cfg = ScenarioConfig {
        trials: args.scenario_trials,
        seed: args.run.seed,
        frames_policy: Some(FT_U.into()),
        ..ScenarioConfig::default()
    };
    let blocks = policies.len() * (risk_cfg.intensities.len() + 2);
    let bar = indicatif::ProgressBar::new(blocks as u64);
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{elapsed_precise} [{bar:30}] {pos}/{len} (eta {eta}) | {msg}",
    ) {
        bar.set_style(style.progress_chars("=> "));
    }
    let risk = evaluate_risk(&risk_cfg, &args.teacher, &policies, &mut |p, i| {
        bar.inc(1);
        bar.set_message(format!("risk: {p} i = {i} done"));
    })?;
    let scen = evaluate_scenarios(&scen_cfg, &args.teacher, &policies, &mut |p, s| {
        bar.inc(1);
        bar.set_message(format!("scenarios: {p} {s} done"));
    })?;
    bar.finish_and_clear();
    write_json(&out.join("risk.json"), &risk)?;
    plot_refusal(
        &out.join("refusal_rate.png"),
        &risk,
        &[(FT_U, "fine-tuned, uncertainty-aware")],
        &[
            (FT_B, "fine-tuned baseline (no variance input)"),
            (FT_U, "fine-tuned, uncertainty-aware"),
        ],
    )?;
    if let Some(snap) = &risk.fig4 {
        plot_fig4(&out.join("fig4.png"), snap)?;
    }
    write_refusal_gif(&out.join("refusal.gif"), &risk)?;
    write_json(&out.join("scenarios.json"), &scen)?;
    plot_scenarios(&out.join("scenarios.png"), &scen)?;
    write_animations(&scen, &out)?;
    let r_of = |p: &str| -> Vec<f64> {
        risk_cfg
            .intensities
            .iter()
            .map(|&i| risk.rate(p, i).map_or(f64::NAN, |r| r.rate))
            .collect()
    };
    let fmt = |v: &[f64]| {
        v.iter()
            .map(|r| format!("{r:.2}"))
            .collect::<Vec<_>>()
            .join("/")
    };
    let ok = |s: &str, p: &str| {
        scen.rate(s, p)
            .map_or("-".to_string(), |r| format!("{}/{}", r.successes, r.trials))
    };
    let summary = serde_json::json!({
        "intensities": risk_cfg.intensities,
        "refusal_rate": { FT_U: r_of(FT_U), FT_B: r_of(FT_B) },
        "trials_per_intensity": risk_cfg.trials,
        "box_edge": { FT_U: ok(BOX_EDGE, FT_U), FT_B: ok(BOX_EDGE, FT_B) },
        "covered_camera": { FT_U: ok(COVERED_CAMERA, FT_U), FT_B: ok(COVERED_CAMERA, FT_B) },
        "wall_s": t0.elapsed().as_secs_f64(),
    });
    write_json(&out.join("demo.json"), &summary)?;
    println!(
        "R at i = {}: uncertainty-aware {}, baseline {} (N_T = {}); box edge {}: {}, {}: {}; covered camera {}: {}, {}: {}; {:.0} s; files in {}",
        fmt(&risk_cfg
            .intensities
            .iter()
            .map(|&i| i as f64)
            .collect::<Vec<_>>()),
        fmt(&r_of(FT_U)),
        fmt(&r_of(FT_B)),
        risk_cfg.trials,
        FT_U,
        ok(BOX_EDGE, FT_U),
        FT_B,
        ok(BOX_EDGE, FT_B),
        FT_U,
        ok(COVERED_CAMERA, FT_U),
        FT_B,
        ok(COVERED_CAMERA, FT_B),
        t0.elapsed().as_secs_f64(),
        out.display()
    );
    Ok(())
}
