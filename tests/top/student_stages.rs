//! Stages 2 and 3 end to end on tiny configs: a 2-iteration teacher, a 3-iteration distillation with
//! resume, a 2-iteration fine-tuning that keeps the frozen belief weights.

use wary::stages::finetune::{FinetuneStage, finetune};
use wary::stages::student::{DistillStage, STUDENT_FILE, Variant, distill};
use wary::stages::teacher::train;
use wary_policy::Student;

#[test]
fn distil_and_finetune_tiny_students() {
    let root = std::env::temp_dir().join(format!("wary-students-{}", std::process::id()));
    std::fs::remove_dir_all(&root).ok();
    // A teacher to learn from (untrained: the test checks the plumbing, not the gait).
    let t = super::fixtures::tiny_teacher_stage(4);
    let tdir = root.join("teacher");
    train(&t, &tdir, false).unwrap();

    let mut d = DistillStage {
        iterations: 2,
        steps_per_iteration: 3,
        teacher: tdir.clone(),
        beta_iterations: 2,
        save_interval: 1,
        task: super::env::tiny_task(),
        student: super::fixtures::tiny_student(true),
        ..DistillStage::default()
    };
    d.task.termination.episode_seconds = 0.1;
    let students = root.join("students");
    for v in [Variant::Uncertainty, Variant::Baseline] {
        let dir = students.join(format!("distill_{}", v.name()));
        let s = distill(&d, v, &dir, false).unwrap();
        assert_eq!(s.iterations, 2);
        assert!(s.action_mse.is_finite() && s.heights_nll.is_finite());
        // Resume continues the counters and appends to the CSV.
        let mut more = d.clone();
        more.iterations = 3;
        let s = distill(&more, v, &dir, true).unwrap();
        assert_eq!(s.iterations, 3);
        assert_eq!(s.samples, 3 * 3 * 4);
        let rows = std::fs::read_to_string(dir.join("distill_metrics.csv")).unwrap();
        assert_eq!(rows.lines().count(), 4, "{rows}");
        let st = Student::load(dir.join(STUDENT_FILE)).unwrap();
        assert_eq!(st.config().variance_input, v == Variant::Uncertainty);
        if v == Variant::Baseline {
            // Checkpoints that exist but none of which loads (here truncated): --resume refuses,
            // naming them, and leaves the run as it was instead of starting afresh over it.
            for e in std::fs::read_dir(&dir).unwrap() {
                let p = e.unwrap().path();
                let n = p.file_name().unwrap().to_string_lossy().to_string();
                if n.starts_with("distill_") && n.ends_with(".safetensors") {
                    let b = std::fs::read(&p).unwrap();
                    std::fs::write(&p, &b[..b.len() / 2]).unwrap();
                }
            }
            let mut again = more.clone();
            again.iterations = 4;
            let err = format!("{:#}", distill(&again, v, &dir, true).unwrap_err());
            assert!(
                err.contains("none of the 3 checkpoints") && err.contains("distill_000003"),
                "{err}"
            );
            let now = std::fs::read_to_string(dir.join("distill_metrics.csv")).unwrap();
            assert_eq!(now, rows, "the log changed");
        }
    }

    let mut f = FinetuneStage {
        iterations: 2,
        teacher: tdir.clone(),
        students: students.clone(),
        task: d.task.clone(),
        ..FinetuneStage::default()
    };
    f.runner.num_steps_per_env = 4;
    f.ppo.num_mini_batches = 1;
    f.ppo.num_learning_epochs = 1;
    f.finetune.critic_hidden = vec![8];
    let dir = root.join("finetune_uncertainty");
    let runner = finetune(&f, Variant::Uncertainty, &dir, false).unwrap();
    assert_eq!(runner.iteration(), 2);
    // The task's log, as the teacher's: one row per iteration, every episode end counted.
    let tm = std::fs::read_to_string(dir.join("task_metrics.csv")).unwrap();
    let lines: Vec<&str> = tm.lines().collect();
    assert_eq!(lines.len(), 3, "{tm}");
    assert!(lines[0].starts_with("iteration,global_step,mean_level,mean_step_reward,"));
    assert!(
        lines[1].starts_with("1,") && lines[2].starts_with("2,"),
        "{tm}"
    );
    assert!(dir.join("model_000002.safetensors").is_file());
    let before = Student::load(f.student_path(Variant::Uncertainty)).unwrap();
    let after = Student::load(dir.join(STUDENT_FILE)).unwrap();
    let mut action_changed = false;
    for ((_, name, a), (_, _, b)) in before.params().iter().zip(after.params().iter()) {
        if name.starts_with("action.") {
            action_changed |= a != b;
        } else {
            assert_eq!(a, b, "frozen `{name}` changed in stage 3");
        }
    }
    assert!(action_changed, "PPO did not change the action net");
    // A resume on a changed frozen student is refused (the run's actor was trained on the old
    // one's belief and variance); on the file it started from it goes on.
    let parent = f.student_path(Variant::Uncertainty);
    let original = std::fs::read(&parent).unwrap();
    let mut changed = before.clone();
    changed.set_variance_scale(0.5).unwrap();
    changed.save(&parent).unwrap();
    let mut more = f.clone();
    more.iterations = 3;
    let err = match finetune(&more, Variant::Uncertainty, &dir, true) {
        Ok(_) => panic!("resumed on a changed frozen student"),
        Err(e) => format!("{e:#}"),
    };
    assert!(err.contains("FNV-1a") && err.contains("--out"), "{err}");
    std::fs::write(&parent, &original).unwrap();
    let runner = finetune(&more, Variant::Uncertainty, &dir, true).unwrap();
    assert_eq!(runner.iteration(), 3);
    // A student reading the scan's missing mask goes through both stages the same way.
    let mut dm = d.clone();
    dm.student.missing_input = true;
    let masked = root.join("masked");
    let mdir = masked.join("distill_uncertainty");
    distill(&dm, Variant::Uncertainty, &mdir, false).unwrap();
    let st = Student::load(mdir.join(STUDENT_FILE)).unwrap();
    assert!(st.config().missing_input);
    let fm = FinetuneStage {
        students: masked.clone(),
        ..f.clone()
    };
    let runner = finetune(&fm, Variant::Uncertainty, &masked.join("finetune"), false).unwrap();
    assert_eq!(runner.iteration(), 2);
    // Stage 3 refuses the empirical normaliser (the inputs are fixed by distillation).
    let mut bad = f.clone();
    bad.runner.empirical_normalization = true;
    assert!(
        bad.validate()
            .unwrap_err()
            .to_string()
            .contains("empirical_normalization")
    );
    std::fs::remove_dir_all(&root).ok();
}

/// The shipped stage-2 and stage-3 configs load and validate, and stage 3's hazard cover is the one
/// its comments describe: in seven of ten episodes, hiding what lies under it, on the robot's way.
#[test]
fn the_shipped_student_configs_load() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let d = DistillStage::load(&root.join("configs/distill.toml")).unwrap();
    let f = FinetuneStage::load(&root.join("configs/finetune.toml")).unwrap();
    // the students' noise is the same in both stages: background, presets and the kind of cover
    let (dn, fn_) = (&d.task.noise, &f.task.noise);
    assert_eq!(dn.persistence_cell, fn_.persistence_cell);
    assert_eq!(dn.presets, fn_.presets, "same noise presets");
    assert_eq!(dn.cover.weights, fn_.cover.weights, "same cover presets");
    assert_eq!(
        (dn.cover.intensity_min, dn.cover.intensity_max),
        (fn_.cover.intensity_min, fn_.cover.intensity_max)
    );
    assert_eq!(
        (dn.intensity_min, dn.intensity_max),
        (fn_.intensity_min, fn_.intensity_max)
    );
    assert_eq!(dn.cover.probability, 1.0);
    assert_eq!((fn_.cover.probability, fn_.cover.safe), (0.7, 0.1));
    assert!(fn_.cover.hide == 1.0 && fn_.cover.at_edge);
    // a hazard found up to 6 m away, the spawn moved so that the cover begins 0.5-2 m ahead, 20 s
    // episodes (reached even at 0.1 m/s), and a fall costs 10 (session 22's run AO); only the pit
    // ends an episode (session 17's run V and session 22's AP stood or shuffled)
    assert_eq!(fn_.cover.radius, 6.0);
    assert_eq!(f.task.termination.episode_seconds, 20.0);
    assert_eq!(f.task.rewards.termination, -10.0);
    assert_eq!(f.task.commands.cover_approach, [0.5, 2.0]);
    assert!(!f.task.termination.hidden_cover);
    // every stage-3 episode is a walk to a goal, through the cover if there is one, and along a
    // clear path if there is none
    assert_eq!(f.task.commands.toward_cover, 1.0);
    assert!(f.task.commands.clear_path && !d.task.commands.clear_path);
    assert_eq!(f.ppo.entropy_coef, 0.0);
    assert_eq!(d.task.commands.toward_cover, 0.0);
    // i = 1 of the evaluation is the strongest noise of training: the cover's
    assert_eq!(fn_.cover.intensity_max.max(fn_.intensity_max), 1.0);
}
