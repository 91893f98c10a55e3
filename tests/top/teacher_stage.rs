//! Stage 1 on a tiny config: two iterations, the run directory, resume, a warm start, and config
//! errors.

use wary::stages::teacher::{TeacherStage, WARM_START_FILE, train, train_from};

fn tiny() -> TeacherStage {
    let mut cfg = TeacherStage {
        iterations: 2,
        task: super::env::tiny_task(),
        ..TeacherStage::default()
    };
    cfg.runner.num_steps_per_env = 4;
    cfg.runner.save_interval = 1;
    cfg.runner.empirical_normalization = true;
    cfg.runner.obs_clip = Some(10.0);
    cfg.ppo.num_mini_batches = 2;
    cfg.ppo.num_learning_epochs = 1;
    cfg.teacher.actor_hidden = vec![16];
    cfg.teacher.critic_hidden = vec![16];
    cfg.teacher.init_noise_std = 0.5;
    cfg
}

#[test]
fn two_iterations_then_resume() {
    let dir = std::env::temp_dir().join(format!("wary-teacher-smoke-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    let cfg = tiny();
    let s = train(&cfg, &dir, false).unwrap();
    assert_eq!(s.iterations, 2);
    assert_eq!(s.samples, 2 * 4 * 4);
    for f in [
        "metrics.csv",
        "task_metrics.csv",
        "config.toml",
        "teacher.toml",
    ] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    assert!(dir.join("model_000002.safetensors").is_file());
    let rows = |f: &str| {
        std::fs::read_to_string(dir.join(f))
            .unwrap()
            .lines()
            .count()
            - 1
    };
    assert_eq!(rows("metrics.csv"), 2);
    assert_eq!(rows("task_metrics.csv"), 2);
    // Without --resume an existing run is not overwritten.
    let err = train(&cfg, &dir, false).unwrap_err().to_string();
    assert!(err.contains("--resume"), "{err}");
    // A `task_metrics.csv` of a run from before the health check (its four `ends_implausible_*`
    // columns missing) still resumes: its rows read back with zeros there.
    let tm = dir.join("task_metrics.csv");
    let text = std::fs::read_to_string(&tm).unwrap();
    let old: Vec<String> = text
        .lines()
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            f[..f.len() - 4].join(",")
        })
        .collect();
    assert!(old[0].ends_with("ends_non_finite"), "{}", old[0]);
    std::fs::write(&tm, old.join("\n") + "\n").unwrap();
    // Resume to iteration 3: one more row, the counters continue.
    let mut more = cfg.clone();
    more.iterations = 3;
    let s = train(&more, &dir, true).unwrap();
    assert_eq!(s.iterations, 3);
    assert_eq!(s.samples, 3 * 4 * 4);
    assert_eq!(rows("metrics.csv"), 3);
    assert_eq!(rows("task_metrics.csv"), 3);
    let text = std::fs::read_to_string(&tm).unwrap();
    let header = text.lines().next().unwrap();
    assert!(header.ends_with("ends_implausible_base_height"), "{header}");
    let width = header.split(',').count();
    for line in text.lines().skip(1) {
        assert_eq!(line.split(',').count(), width, "{line}");
    }
    for line in text.lines().skip(1).take(2) {
        assert!(line.ends_with(",0,0,0,0"), "{line}");
    }
    // The shipped teacher's evaluation loader reads a run checkpoint.
    let c =
        wary::eval::TeacherController::load(&dir.join("model_000003.safetensors"), &cfg.teacher);
    assert!(c.is_ok(), "{:?}", c.err());
    // ... and the slim export written at the end of training; both act identically.
    let slim = dir.join(wary::stages::teacher::TEACHER_FILE);
    let d = wary::eval::TeacherController::load(&slim, &cfg.teacher);
    assert!(d.is_ok(), "{:?}", d.err());
    let (c, d) = (c.unwrap(), d.unwrap());
    assert_eq!(c.norm, d.norm);
    use wary_rl::actor_critic::Policy;
    for ((_, name, a), (_, _, b)) in c.policy.params().iter().zip(d.policy.params().iter()) {
        assert_eq!(a, b, "{name}");
    }
    // A warm start: a new run (other rewards) from this run's checkpoint counts from 0 and says
    // where it started; the slim export is refused (it has no optimiser state).
    let warm = dir.join("warm");
    let mut other = cfg.clone();
    other.iterations = 1;
    other.task.rewards.tracking_sigma = 0.1;
    let from = dir.join("model_000003.safetensors");
    let s = train_from(&other, &warm, false, Some(&from)).unwrap();
    assert_eq!((s.iterations, s.samples), (1, 4 * 4));
    let note = std::fs::read_to_string(warm.join(WARM_START_FILE)).unwrap();
    assert!(
        note.contains("model_000003.safetensors") && note.contains("iteration 3"),
        "{note}"
    );
    let err = train_from(&other, &dir.join("warm_slim"), false, Some(&slim))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains(wary::stages::teacher::TEACHER_FILE) && err.contains("run checkpoint"),
        "{err}"
    );
    // A truncated file is an error naming the file and the command that makes one.
    let bytes = std::fs::read(&slim).unwrap();
    let cut = dir.join("cut.safetensors");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let err = wary::eval::TeacherController::load(&cut, &cfg.teacher)
        .err()
        .expect("a truncated checkpoint must not load")
        .to_string();
    assert!(
        err.contains("cut.safetensors") && err.contains("train_teacher"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_shipped_config_loads_and_unknown_fields_are_named() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/teacher.toml");
    let cfg = TeacherStage::load(&path).unwrap();
    assert!(cfg.iterations > 0);
    let dir = std::env::temp_dir().join(format!("wary-teacher-cfg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "iterations = 3\n[ppo]\nclip_parm = 0.2\n").unwrap();
    let err = TeacherStage::load(&bad).unwrap_err().to_string();
    assert!(
        err.contains("bad.toml") && err.contains("clip_parm"),
        "{err}"
    );
    std::fs::write(&bad, "iterations = 3\n[ppo]\nnum_threads = 0\n").unwrap();
    let err = TeacherStage::load(&bad).unwrap_err().to_string();
    assert!(err.contains("num_threads"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}
