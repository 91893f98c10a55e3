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
            ObsSpec::student(),
            0,
        )
        .unwrap();
        env.set_group_norm(false, labels.actor_norm());
        env.set_group_norm(true, labels.critic_norm());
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
