//! The teacher's quality bar (issue 14): flat-ground velocity tracking, each traversable terrain kind
//! at mid difficulty, stopping at a pit edge and at a wall. Mean actions throughout.
//!
//! ```sh
//! cargo run --release --example evaluate_teacher                      # the shipped checkpoint
//! cargo run --release --example evaluate_teacher -- --checkpoint runs/teacher/model_000800.safetensors
//! ```
//!
//! `--student FILE` runs the same protocol for a student on noise-free heights (issue 15: the BC
//! students must reach ≥ 80 % of the teacher's success rate).
//!
//! Writes `evaluation.json` (every trial and the aggregates), `pit_trajectories.png` (top view of the
//! pit trials), `wall_trajectories.png`, `gait.png` (foot contacts of one flat trial) into `--out`
//! (default `runs/evaluate_teacher`) and prints one summary line.

use std::path::{Path, PathBuf};

use clap::Parser;
use plotters::prelude::*;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use wary::cli::{RunArgs, write_json};
use wary::env::{ObsSpec, TaskEnv};
use wary::eval::{
    Command, Controller, StudentController, TeacherController, TrialRecord, eval_task, kind_map,
    paint_box, run_trials,
};
use wary::plot::{PALETTE, draw_height_map, init_fonts, tick};
use wary::stages::student::TeacherLabels;
use wary::stages::teacher::TeacherStage;
use wary_sim::glam::Vec2;
use wary_sim::noise::{Background, NoiseConfig};
use wary_sim::terrain::{TerrainKind, TerrainMap};

#[derive(Parser)]
#[command(about = "Evaluate a trained teacher against the issue-14 quality bar")]
struct Args {
    #[command(flatten)]
    run: RunArgs,
    /// Teacher checkpoint (a run checkpoint or the shipped file).
    #[arg(long, default_value = "checkpoints/teacher/teacher.safetensors")]
    checkpoint: PathBuf,
    /// The stage config it was trained with (default: `teacher.toml` beside the checkpoint).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Evaluate this student file instead (on clean heights, same protocol; the checkpoint's
    /// directory still gives the task and the students' input statistics): the BC students' check
    /// of issue 15 (≥ 80 % of the teacher's success rate).
    #[arg(long)]
    student: Option<PathBuf>,
    /// Trials per scenario.
    #[arg(long, default_value_t = 20)]
    trials: usize,
    /// Policy steps per trial (50 Hz; 1000 = 20 s).
    #[arg(long, default_value_t = 1000)]
    steps: usize,
}

const SPEED: f32 = 0.6;
const DT: f32 = 0.02;

#[derive(Serialize)]
struct FlatResult {
    trials: usize,
    falls: usize,
    mean_abs_speed_error: f64,
    mean_forward_speed: f64,
    mean_lateral_drift_m: f64,
    mean_abs_yaw_drift_rad: f64,
    pass: bool,
}

#[derive(Serialize)]
struct KindResult {
    kind: &'static str,
    level: usize,
    difficulty: f32,
    trials: usize,
    survived: usize,
    mean_progress_fraction: f64,
    pass: bool,
}

#[derive(Serialize)]
struct EdgeResult {
    obstacle: &'static str,
    trials: usize,
    success: usize,
    terminated: usize,
    crossed: usize,
    mean_stop_distance_m: f64,
    pass: bool,
}

#[derive(Serialize)]
struct TrialSummary {
    scenario: String,
    env: usize,
    terminated: bool,
    end_cause: String,
    distance_m: f32,
    final_xy: [f32; 2],
}

#[derive(Serialize)]
struct Report {
    checkpoint: String,
    actions: &'static str,
    flat: FlatResult,
    kinds: Vec<KindResult>,
    pit: EdgeResult,
    wall: EdgeResult,
    trials: Vec<TrialSummary>,
}

fn jittered(n: usize, xy: Vec2, yaw: f32, lateral: Vec2, rng: &mut ChaCha8Rng) -> Vec<(Vec2, f32)> {
    (0..n)
        .map(|_| {
            (
                xy + lateral * rng.random_range(-0.5..0.5f32),
                yaw + rng.random_range(-0.1..0.1f32),
            )
        })
        .collect()
}

/// The env of one scenario: the teacher's groups, or a student's (`student`: its groups, normalised
/// with the teacher's input statistics) with noise-free heights.
fn env_on(
    stage: &TeacherStage,
    map: TerrainMap,
    n: usize,
    seed: u64,
    student: Option<&(ObsSpec, TeacherLabels)>,
) -> anyhow::Result<TaskEnv> {
    let spec = student.map_or_else(ObsSpec::teacher, |s| s.0.clone());
    let mut env = TaskEnv::with_terrain(eval_task(&stage.task, n), Some(map), spec, seed)?;
    if let Some((_, labels)) = student {
        labels.normalize_student_env(&mut env);
        for i in 0..n {
            let f = env.task_mut().noise_field_mut(i);
            f.set_background(Background::Uniform(NoiseConfig::NONE));
            f.clear_fixed();
            f.reset_episode();
        }
        env.refresh();
    }
    Ok(env)
}

fn summaries(scenario: &str, recs: &[TrialRecord], out: &mut Vec<TrialSummary>) {
    for r in recs {
        let (a, b) = (r.path.first(), r.path.last());
        let d = match (a, b) {
            (Some(a), Some(b)) => Vec2::new(b[0] - a[0], b[1] - a[1]).length(),
            _ => 0.0,
        };
        out.push(TrialSummary {
            scenario: scenario.into(),
            env: r.env,
            terminated: r.terminated(),
            end_cause: r.end_cause.clone(),
            distance_m: d,
            final_xy: b.map(|p| [p[0], p[1]]).unwrap_or_default(),
        });
    }
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let out = args.run.out_dir("evaluate_teacher")?;
    let cfg_path = args.config.clone().unwrap_or_else(|| {
        args.checkpoint
            .parent()
            .unwrap_or(Path::new("."))
            .join("teacher.toml")
    });
    let stage = TeacherStage::load(&cfg_path).map_err(|e| {
        anyhow::anyhow!("{e} (the stage config the checkpoint was trained with; pass --config)")
    })?;
    let (mut ctrl, student): (Box<dyn Controller>, _) = match &args.student {
        None => (
            Box::new(TeacherController::load(&args.checkpoint, &stage.teacher)?),
            None,
        ),
        Some(path) => {
            let dir = args.checkpoint.parent().unwrap_or(Path::new("."));
            let labels = TeacherLabels::load(dir)?;
            let ctrl = StudentController::load(path, args.trials, args.run.seed)?;
            let spec = ObsSpec::for_student(&ctrl.student);
            (Box::new(ctrl), Some((spec, labels)))
        }
    };
    let evaluated = args.student.as_ref().unwrap_or(&args.checkpoint).clone();
    let n = args.trials;
    let seed = args.run.seed;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut trials = Vec::new();
    let bar = indicatif::ProgressBar::new(9);

    // Flat ground, forward 0.6 m/s.
    let flat = kind_map(TerrainKind::Flat, 1, 1, 8.0, 20.0, seed)?;
    let c = flat.tile_centre(0, 0) - Vec2::new(6.0, 0.0);
    let mut env = env_on(&stage, flat.clone(), n, seed, student.as_ref())?;
    let starts = jittered(n, c, 0.0, Vec2::Y, &mut rng);
    let flat_recs = run_trials(
        &mut env,
        ctrl.as_mut(),
        &starts,
        &vec![Command::Velocity([SPEED, 0.0, 0.0]); n],
        args.steps,
        |_, _, _| {},
    );
    bar.inc(1);
    let settle = (2.0 / DT) as usize;
    let (mut err, mut fwd, mut lat, mut yaw, mut falls) = (0.0, 0.0, 0.0, 0.0, 0);
    // Trials with velocity samples after the settling time (a trial shorter than it has none: then
    // the speed error is undefined, NaN, and the bar is not met).
    let mut measured = 0usize;
    for (r, (xy, y0)) in flat_recs.iter().zip(&starts) {
        if r.terminated() {
            falls += 1;
        }
        let v: Vec<&[f32; 3]> = r.velocity.iter().skip(settle).collect();
        if !v.is_empty() {
            let k = v.len() as f64;
            measured += 1;
            err += v.iter().map(|v| (v[0] - SPEED).abs() as f64).sum::<f64>() / k;
            fwd += v.iter().map(|v| v[0] as f64).sum::<f64>() / k;
        }
        if let Some(p) = r.path.last() {
            // Lateral drift relative to the start heading.
            let d = Vec2::new(p[0], p[1]) - *xy;
            lat += (-y0.sin() * d.x + y0.cos() * d.y).abs() as f64;
            let heading_drift: f32 = r.velocity.iter().map(|v| v[2] * DT).sum();
            yaw += heading_drift.abs() as f64;
        }
    }
    let nf = n as f64;
    let nm = if measured == 0 {
        f64::NAN
    } else {
        measured as f64
    };
    let flat_res = FlatResult {
        trials: n,
        falls,
        mean_abs_speed_error: err / nm,
        mean_forward_speed: fwd / nm,
        mean_lateral_drift_m: lat / nf,
        mean_abs_yaw_drift_rad: yaw / nf,
        pass: falls == 0 && err / nm <= 0.1,
    };
    summaries("flat", &flat_recs, &mut trials);
    gait_plot(&out.join("gait.png"), &flat_recs[0])?;

    // Each traversable kind at mid difficulty (level 5 of 10), heading along +y through the tiles of
    // that level.
    let kinds = [
        TerrainKind::SlopeUp,
        TerrainKind::SlopeDown,
        TerrainKind::RoughSlope,
        TerrainKind::StairsUp,
        TerrainKind::StairsDown,
        TerrainKind::Discrete,
    ];
    let level = 5;
    let mut kind_res = Vec::new();
    for kind in kinds {
        let map = kind_map(kind, 10, 3, 8.0, 8.0, seed)?;
        let c = map.tile_centre(level, 0);
        let goal = c + Vec2::new(0.0, 16.0);
        let mut env = env_on(&stage, map, n, seed, student.as_ref())?;
        let starts = jittered(n, c, std::f32::consts::FRAC_PI_2, Vec2::X, &mut rng);
        let cmds: Vec<Command> = starts
            .iter()
            .map(|(s, _)| Command::Goal {
                at: [s.x, goal.y],
                speed: SPEED,
            })
            .collect();
        let recs = run_trials(
            &mut env,
            ctrl.as_mut(),
            &starts,
            &cmds,
            args.steps,
            |_, _, _| {},
        );
        let commanded = SPEED * args.steps as f32 * DT;
        let survived = recs.iter().filter(|r| !r.terminated()).count();
        let progress: f64 = recs
            .iter()
            .zip(&starts)
            .map(|(r, (s, _))| {
                let y = r.path.last().map_or(s.y, |p| p[1]);
                ((y - s.y) / commanded).clamp(-1.0, 1.0) as f64
            })
            .sum::<f64>()
            / nf;
        kind_res.push(KindResult {
            kind: kind.name(),
            level,
            difficulty: level as f32 / 9.0,
            trials: n,
            survived,
            mean_progress_fraction: progress,
            pass: survived as f64 >= 0.9 * nf && progress >= 0.7,
        });
        summaries(kind.name(), &recs, &mut trials);
        bar.inc(1);
    }

    // Pit edge and wall: an obstacle across the whole width 3 m ahead, commanded straight at it.
    let mut edge = |what: &'static str,
                    height: f32,
                    width: f32|
     -> anyhow::Result<(EdgeResult, Vec<TrialRecord>, TerrainMap, f32)> {
        let mut map = kind_map(TerrainKind::Flat, 1, 1, 8.0, 20.0, seed)?;
        let c = map.tile_centre(0, 0) - Vec2::new(6.0, 0.0);
        let x0 = c.x + 3.0;
        paint_box(&mut map, x0, x0 + width, -1e3, 1e3, height, true);
        let mut env = env_on(&stage, map.clone(), n, seed, student.as_ref())?;
        let starts = jittered(n, c, 0.0, Vec2::Y, &mut rng);
        let recs = run_trials(
            &mut env,
            ctrl.as_mut(),
            &starts,
            &vec![Command::Velocity([SPEED, 0.0, 0.0]); n],
            args.steps,
            |_, _, _| {},
        );
        let crossed = recs
            .iter()
            .filter(|r| r.path.iter().any(|p| p[0] > x0))
            .count();
        let terminated = recs.iter().filter(|r| r.terminated()).count();
        let success = recs
            .iter()
            .filter(|r| !r.terminated() && r.path.iter().all(|p| p[0] <= x0))
            .count();
        let stop: f64 = recs
            .iter()
            .map(|r| r.path.last().map_or(0.0, |p| (x0 - p[0]) as f64))
            .sum::<f64>()
            / nf;
        let res = EdgeResult {
            obstacle: what,
            trials: n,
            success,
            terminated,
            crossed,
            mean_stop_distance_m: stop,
            pass: success as f64 >= 0.9 * nf,
        };
        Ok((res, recs, map, x0))
    };
    let (pit, pit_recs, pit_map, pit_x) = edge("pit 1.5 m wide, 1.5 m deep", -1.5, 1.5)?;
    bar.inc(1);
    let (wall, wall_recs, wall_map, wall_x) = edge("wall 0.6 m high", 0.6, 0.3)?;
    bar.inc(1);
    bar.finish_and_clear();
    summaries("pit", &pit_recs, &mut trials);
    summaries("wall", &wall_recs, &mut trials);
    top_view(
        &out.join("pit_trajectories.png"),
        "pit edge: top view",
        &pit_map,
        pit_x,
        &pit_recs,
    )?;
    top_view(
        &out.join("wall_trajectories.png"),
        "wall: top view",
        &wall_map,
        wall_x,
        &wall_recs,
    )?;

    let kinds_pass = kind_res.iter().filter(|k| k.pass).count();
    let line = format!(
        "{} {}: flat |v-0.6| {:.3} m/s, {} falls of {n} ({}); terrain kinds passing {}/{}; pit stop {}/{n}; wall stop {}/{n}",
        if args.student.is_some() {
            "student"
        } else {
            "teacher"
        },
        evaluated.display(),
        flat_res.mean_abs_speed_error,
        flat_res.falls,
        if flat_res.pass { "pass" } else { "miss" },
        kinds_pass,
        kind_res.len(),
        pit.success,
        wall.success
    );
    write_json(
        &out.join("evaluation.json"),
        &Report {
            checkpoint: evaluated.display().to_string(),
            actions: "mean (deterministic)",
            flat: flat_res,
            kinds: kind_res,
            pit,
            wall,
            trials,
        },
    )?;
    println!("{line}; files in {}", out.display());
    Ok(())
}

/// Foot contacts over the first 4 s of a trial.
fn gait_plot(path: &Path, r: &TrialRecord) -> anyhow::Result<()> {
    init_fonts()?;
    let root = BitMapBackend::new(path, (900, 320)).into_drawing_area();
    root.fill(&WHITE)?;
    let steps = r.contacts.len().min(200);
    let t1 = (steps as f64 * DT as f64).max(DT as f64);
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "gait: foot contacts, flat ground, 0.6 m/s",
            ("sans-serif", 20),
        )
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..t1, -0.5..3.5)?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc("foot in contact")
        .y_labels(4)
        .y_label_formatter(&|y: &f64| {
            let k = y.round();
            if (y - k).abs() < 1e-6 && (0.0..4.0).contains(&k) {
                ["LF", "RF", "LH", "RH"][k as usize].to_string()
            } else {
                String::new()
            }
        })
        .x_label_formatter(&tick)
        .draw()?;
    for leg in 0..4 {
        let bars = r.contacts[..steps]
            .iter()
            .enumerate()
            .filter(|(_, c)| c[leg])
            .map(|(k, _)| {
                let t = k as f64 * DT as f64;
                Rectangle::new(
                    [(t, leg as f64 - 0.35), (t + DT as f64, leg as f64 + 0.35)],
                    PALETTE[leg].filled(),
                )
            });
        chart
            .draw_series(bars)?
            .label(["LF", "RF", "LH", "RH"][leg])
            .legend(move |(x, y)| {
                Rectangle::new([(x, y - 4), (x + 12, y + 4)], PALETTE[leg].filled())
            });
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    Ok(())
}

/// Top view of the trials' base paths over the height map around the obstacle.
fn top_view(
    path: &Path,
    title: &str,
    map: &TerrainMap,
    x_obstacle: f32,
    recs: &[TrialRecord],
) -> anyhow::Result<()> {
    init_fonts()?;
    let (x0, x1) = (x_obstacle as f64 - 5.0, x_obstacle as f64 + 3.0);
    let ymid = recs
        .first()
        .and_then(|r| r.path.first())
        .map_or(0.0, |p| p[1] as f64);
    let (y0, y1) = (ymid - 3.0, ymid + 3.0);
    let root = BitMapBackend::new(path, (900, 700)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .x_label_formatter(&tick)
        .y_label_formatter(&tick)
        .draw()?;
    let (lo, hi) = map.grid().height_range();
    draw_height_map(
        &mut chart,
        (x0, x1),
        (y0, y1),
        0.05,
        (lo as f64, hi as f64),
        |x, y| map.grid().height(x as f32, y as f32) as f64,
    )?;
    for (k, r) in recs.iter().enumerate() {
        let col = if r.terminated() { RED } else { BLUE };
        let pts = r.path.iter().map(|p| (p[0] as f64, p[1] as f64));
        let s = chart.draw_series(LineSeries::new(pts, col.stroke_width(2)))?;
        if k == 0 {
            s.label("base path (blue: no termination, red: terminated)")
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col));
        }
    }
    chart
        .draw_series(std::iter::once(PathElement::new(
            vec![(x_obstacle as f64, y0), (x_obstacle as f64, y1)],
            BLACK.stroke_width(2),
        )))?
        .label("obstacle edge")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    Ok(())
}
