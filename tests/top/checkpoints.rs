//! The shipped checkpoints load and act (issue 14: the teacher walks a short episode on flat ground).

use std::path::{Path, PathBuf};

use wary::env::{ObsSpec, TaskEnv};
use wary::eval::{Command, TeacherController, eval_task, kind_map, run_trials};
use wary::stages::teacher::TeacherStage;
use wary_sim::glam::Vec2;
use wary_sim::terrain::TerrainKind;

fn shipped(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)
}

#[test]
fn shipped_teacher_walks_on_flat_ground() {
    let dir = shipped("checkpoints/teacher");
    let stage = TeacherStage::load(&dir.join("teacher.toml")).unwrap();
    let mut ctrl =
        TeacherController::load(&dir.join("teacher.safetensors"), &stage.teacher).unwrap();
    let n = 4;
    let map = kind_map(TerrainKind::Flat, 1, 1, 8.0, 10.0, 0).unwrap();
    let c = map.tile_centre(0, 0) - Vec2::new(4.0, 0.0);
    let mut env =
        TaskEnv::with_terrain(eval_task(&stage.task, n), Some(map), ObsSpec::teacher(), 0).unwrap();
    let starts: Vec<(Vec2, f32)> = (0..n)
        .map(|i| (c + Vec2::new(0.0, i as f32 - 1.5), 0.0))
        .collect();
    // 5 s at 0.6 m/s.
    let recs = run_trials(
        &mut env,
        &mut ctrl,
        &starts,
        &vec![Command::Velocity([0.6, 0.0, 0.0]); n],
        250,
        |_, _, _| {},
    );
    for (r, (s, _)) in recs.iter().zip(&starts) {
        assert!(!r.terminated(), "env {} ended: {}", r.env, r.end_cause);
        let end = r.path.last().unwrap();
        assert!(
            end[0] - s.x > 1.5,
            "env {}: walked only {:.2} m forward in 5 s",
            r.env,
            end[0] - s.x
        );
    }
}

/// `tests/data/teacher_run_snapshot_head.bin`: the first 2,048 bytes of the env snapshot in the
/// teacher's run checkpoint (`checkpoints/teacher/run/model_003550.safetensors` at commit `b43e8f2`,
/// task snapshot format 2, written by the code of `a857b89`). Its header must read as that run's
/// config (`checkpoints/teacher/part1/teacher.toml`), or `train_teacher --resume` refuses the checkpoint (formats 1-3 were once read
/// with format 4's command layout and their header did not decode).
#[test]
fn the_teacher_runs_env_snapshot_reads_as_its_shipped_config() {
    let head = std::fs::read(shipped("tests/data/teacher_run_snapshot_head.bin")).unwrap();
    let (config, seed) = wary_sim::task::snapshot::snapshot_config(&head).unwrap();
    let stage = TeacherStage::load(&shipped("checkpoints/teacher/part1/teacher.toml")).unwrap();
    assert_eq!(seed, stage.runner.seed);
    assert_eq!(config, stage.task);
    // The tag alone is not a header.
    let err = wary_sim::task::snapshot::snapshot_config(&head[..25]).unwrap_err();
    assert!(err.to_string().contains("header"), "{err}");
}

#[test]
fn a_missing_checkpoint_names_the_file_and_the_command() {
    let stage = TeacherStage::default();
    let err = TeacherController::load(Path::new("no/such/teacher.safetensors"), &stage.teacher)
        .err()
        .expect("no file, no teacher")
        .to_string();
    assert!(
        err.contains("no/such/teacher.safetensors") && err.contains("train_teacher"),
        "{err}"
    );
}

#[test]
fn the_demo_names_a_missing_checkpoint_and_its_command() {
    let err = wary::cli::require_file(
        Path::new("no/such/finetune_uncertainty/student.safetensors"),
        "cargo run --release --example finetune_student -- --variant uncertainty",
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("no/such/finetune_uncertainty/student.safetensors")
            && err.contains("--example finetune_student -- --variant uncertainty"),
        "{err}"
    );
    let here = shipped("checkpoints/teacher/teacher.toml");
    assert_eq!(wary::cli::require_file(&here, "x").unwrap(), here);
}

#[test]
fn every_shipped_student_loads_and_runs_a_short_episode() {
    // Whatever `checkpoints/students/*/student.safetensors` holds (nothing before stage 2 ships).
    let dir = shipped("checkpoints/students");
    let Ok(entries) = std::fs::read_dir(&dir) else {
        return;
    };
    let teacher = shipped("checkpoints/teacher");
    let labels = wary::stages::student::TeacherLabels::load(&teacher).unwrap();
    for e in entries.flatten() {
        let file = e.path().join("student.safetensors");
        if !file.is_file() {
            continue;
        }
        let n = 2;
        let mut ctrl = wary::eval::StudentController::load(&file, n, 0).unwrap();
        let map = kind_map(TerrainKind::Flat, 1, 1, 8.0, 10.0, 0).unwrap();
        let c = map.tile_centre(0, 0) - Vec2::new(3.0, 0.0);
        let mut env = TaskEnv::with_terrain(
            eval_task(&labels.stage.task, n),
            Some(map),
            ObsSpec::for_student(&ctrl.student),
            0,
        )
        .unwrap();
        labels.normalize_student_env(&mut env);
        env.refresh();
        let starts = vec![(c, 0.0), (c + Vec2::new(0.0, 1.0), 0.0)];
        let recs = run_trials(
            &mut env,
            &mut ctrl,
            &starts,
            &vec![Command::Velocity([0.5, 0.0, 0.0]); n],
            100,
            |_, _, _| {},
        );
        for r in &recs {
            assert_eq!(
                r.path.len(),
                100,
                "{}: env {} ended: {}",
                file.display(),
                r.env,
                r.end_cause
            );
        }
        assert!(
            ctrl.non_finite_steps().iter().all(|&k| k == 0),
            "{}",
            file.display()
        );
    }
}

#[test]
fn calibration_rows_count_every_point_of_the_counted_steps() {
    use wary::eval::calibration::{CalibrationConfig, Driver, evaluate, plot_reliability};
    use wary_sim::noise::NoisePreset;
    let teacher = shipped("checkpoints/teacher");
    let dir = std::env::temp_dir().join(format!("wary-calibration-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("student.safetensors");
    let cfg = wary_policy::StudentConfig {
        members: 2,
        dropout_passes: 2,
        ..wary_policy::StudentConfig::default()
    };
    wary_policy::Student::new(&cfg, &mut wary_rl::rng::stream(0, 3))
        .unwrap()
        .save(&file)
        .unwrap();
    let c = CalibrationConfig {
        envs: 3,
        warmup: 4,
        steps: 10,
        rows: vec![
            (NoisePreset::Nominal, 1.0),
            (NoisePreset::Noisy, 0.0),
            (NoisePreset::Noisy, 1.0),
            (NoisePreset::Missing, 1.0),
        ],
        ..CalibrationConfig::default()
    };
    let mut seen = 0;
    let r = evaluate(&c, &teacher, &file, &mut |_, _| seen += 1).unwrap();
    assert_eq!(seen, 4);
    for row in &r.rows {
        // at most 3 envs × 10 counted steps × 208 points, fewer only if an env ended
        assert!(
            row.samples <= 3 * 10 * 208 && row.samples % 208 == 0,
            "{row:?}"
        );
        assert!(row.samples >= 208, "{row:?}");
        assert!(row.calibration.coverage_90 >= 0.0 && row.calibration.coverage_90 <= 1.0);
    }
    let missing = r.row(NoisePreset::Missing, 1.0).unwrap();
    let clean = r.row(NoisePreset::Noisy, 0.0).unwrap();
    assert!(
        missing.missing_fraction > 0.8,
        "{}",
        missing.missing_fraction
    );
    assert_eq!(clean.missing_fraction, 0.0);
    // The teacher drives by default: every row walks the same trajectories, only the student's
    // input differs. When the (untrained) student drives, its noisy input changes where it goes.
    assert_eq!(c.driver, Driver::Teacher);
    for row in &r.rows {
        assert_eq!(row.samples, clean.samples, "{row:?}");
        assert_eq!(row.mean_true_height, clean.mean_true_height, "{row:?}");
    }
    let s = evaluate(
        &CalibrationConfig {
            driver: Driver::Student,
            ..c.clone()
        },
        &teacher,
        &file,
        &mut |_, _| {},
    )
    .unwrap();
    assert!(
        s.rows
            .iter()
            .any(|row| row.mean_true_height != s.rows[0].mean_true_height),
        "{:?}",
        s.rows
    );
    plot_reliability(&dir.join("reliability.png"), &r).unwrap();
    assert!(
        std::fs::metadata(dir.join("reliability.png"))
            .unwrap()
            .len()
            > 1000
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_students_heights_carry_the_teachers_true_height_statistics() {
    use wary_policy::obs::{HEIGHTS_DIM, PROPRIO_DIM, teacher as toff};
    let labels =
        wary::stages::student::TeacherLabels::load(&shipped("checkpoints/teacher")).unwrap();
    let g = labels.actor_norm();
    let t = &labels.ctrl.norm;
    assert_eq!(g.mean.len(), PROPRIO_DIM + HEIGHTS_DIM);
    for k in 0..HEIGHTS_DIM {
        let j = toff::HEIGHTS[0] + k;
        assert_eq!(g.mean[PROPRIO_DIM + k], t.mean()[j]);
        assert!(
            g.scale[PROPRIO_DIM + k] != 1.0,
            "height column {k} left raw"
        );
    }
    for k in 0..PROPRIO_DIM {
        assert_eq!(g.mean[k], t.mean()[toff::PROPRIO[0] + k]);
    }
}

/// `fit_variance_scale` finds the factor that brings the fit episodes' 90 % interval to 90 %, and a
/// student given that factor (`set_variance_scale`) is measured at that coverage on the same
/// episodes by `evaluate`, and keeps its actions.
#[test]
fn a_fitted_variance_scale_calibrates_the_fit_episodes() {
    use wary::eval::calibration::{CalibrationConfig, evaluate, fit_variance_scale};
    use wary_sim::noise::NoisePreset;
    let teacher = shipped("checkpoints/teacher");
    let dir = std::env::temp_dir().join(format!("wary-vscale-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (raw, scaled) = (dir.join("raw.safetensors"), dir.join("scaled.safetensors"));
    let cfg = wary_policy::StudentConfig {
        members: 2,
        dropout_passes: 2,
        ..wary_policy::StudentConfig::default()
    };
    let mut s = wary_policy::Student::new(&cfg, &mut wary_rl::rng::stream(0, 4)).unwrap();
    s.save(&raw).unwrap();
    let c = CalibrationConfig {
        envs: 3,
        warmup: 4,
        steps: 10,
        seed: 2_000_003,
        rows: vec![(NoisePreset::Nominal, 1.0)],
        ..CalibrationConfig::default()
    };
    let fit = fit_variance_scale(&c, &teacher, &raw, 0.9).unwrap();
    let n = fit.samples as f64;
    assert!(fit.samples >= 208 && fit.scale > 0.0, "{fit:?}");
    assert!(
        fit.coverage_after >= 0.9 && fit.coverage_after <= 0.9 + 2.0 / n,
        "{fit:?}"
    );
    let before = evaluate(&c, &teacher, &raw, &mut |_, _| {}).unwrap();
    assert!((before.rows[0].calibration.coverage_90 - fit.coverage_before).abs() <= 2.0 / n);
    s.set_variance_scale(fit.scale as f32).unwrap();
    s.save(&scaled).unwrap();
    let after = evaluate(&c, &teacher, &scaled, &mut |_, _| {}).unwrap();
    let got = after.rows[0].calibration.coverage_90;
    assert!(
        (got - fit.coverage_after).abs() <= 2.0 / n,
        "{got} vs {fit:?}"
    );
    let ratio = after.rows[0].mean_total_variance / before.rows[0].mean_total_variance;
    assert!(
        (ratio / fit.scale - 1.0).abs() < 1e-4,
        "{ratio} vs {}",
        fit.scale
    );
    std::fs::remove_dir_all(&dir).ok();
}
