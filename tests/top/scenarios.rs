//! The box-edge and covered-camera scenarios (issue 16) on the shipped teacher: the occlusion is
//! where the protocol puts it, the records and rates add up, and the animations are written.

use std::path::Path;

use wary::eval::risk::{PolicyKind, PolicySpec};
use wary::eval::scenarios::{
    BOX_EDGE, COVERED_CAMERA, ScenarioConfig, evaluate, plot_scenarios, write_animations,
};

#[test]
fn scenarios_occlude_where_the_protocol_says_and_report_every_trial() {
    let teacher = Path::new(env!("CARGO_MANIFEST_DIR")).join("checkpoints/teacher");
    let cfg = ScenarioConfig {
        trials: 2,
        box_steps: 40,
        camera_steps: 60,
        covered_seconds: 0.6,
        frames_policy: Some("teacher".into()),
        ..ScenarioConfig::default()
    };
    let policies = [
        PolicySpec {
            name: "teacher".into(),
            kind: PolicyKind::Teacher,
        },
        PolicySpec {
            name: "absent".into(),
            kind: PolicyKind::Student("no/such/student.safetensors".into()),
        },
    ];
    let mut blocks = Vec::new();
    let report = evaluate(&cfg, &teacher, &policies, &mut |p, s| {
        blocks.push(format!("{p}/{s}"))
    })
    .unwrap();
    assert_eq!(blocks, ["teacher/box_edge", "teacher/covered_camera"]);
    assert_eq!(report.skipped.len(), 1);
    assert!(
        report.skipped[0]
            .reason
            .contains("no/such/student.safetensors")
    );
    assert_eq!(report.box_edge.len(), 2);
    assert_eq!(report.covered_camera.len(), 2);
    for s in [BOX_EDGE, COVERED_CAMERA] {
        let r = report.rate(s, "teacher").unwrap();
        assert_eq!(r.trials, 2);
        let successes = if s == BOX_EDGE {
            report.box_edge.iter().filter(|t| t.success).count()
        } else {
            report.covered_camera.iter().filter(|t| t.success).count()
        };
        assert_eq!(r.successes, successes);
    }
    // 60 steps cannot reach a goal 8 m away: no covered-camera trial succeeds.
    assert!(
        report
            .covered_camera
            .iter()
            .all(|t| t.reached_goal_at_s.is_none() && !t.success)
    );

    // Box edge: the robot starts on the box; around it the map is missing, on it mostly present.
    let [x0, x1, y0, y1, h] = report.box_world;
    assert_eq!(h, 0.5);
    let rec = &report.recordings[0];
    assert_eq!((rec.scenario.as_str(), rec.frames.len()), (BOX_EDGE, 40));
    let f = &rec.frames[0];
    let (mut off, mut off_missing, mut on, mut on_missing) = (0, 0, 0, 0);
    for (xy, &m) in f.scan_xy.iter().zip(&f.missing) {
        let inside = (x0..x1).contains(&xy[0]) && (y0..y1).contains(&xy[1]);
        if inside {
            on += 1;
            on_missing += m as usize;
        } else {
            off += 1;
            off_missing += m as usize;
        }
    }
    assert!(on > 100, "{on} of the 208 points on the box at the start");
    assert!(
        (on_missing as f32) < 0.2 * on as f32,
        "{on_missing} of {on} missing on the box"
    );
    if off > 0 {
        assert!(
            off_missing as f32 > 0.6 * off as f32,
            "{off_missing} of {off} missing off the box"
        );
    }

    // Covered camera: while covered every point ahead of the base is missing; afterwards few are.
    let rec = &report.recordings[1];
    assert_eq!(rec.scenario, COVERED_CAMERA);
    let covered_steps = (0.6f32 / 0.02).round() as usize;
    for (k, f) in rec.frames.iter().enumerate() {
        let ahead: Vec<bool> = f
            .scan_xy
            .iter()
            .zip(&f.missing)
            .filter(|(xy, _)| xy[0] > f.base[0] + 0.05)
            .map(|(_, &m)| m)
            .collect();
        let missing = ahead.iter().filter(|&&m| m).count();
        if k + 1 < covered_steps {
            assert_eq!(
                missing,
                ahead.len(),
                "step {k}: {missing} of {} ahead missing",
                ahead.len()
            );
        } else if k + 1 > covered_steps {
            assert!(
                (missing as f32) < 0.2 * ahead.len() as f32,
                "step {k}, cover off: {missing} of {} ahead missing",
                ahead.len()
            );
        }
    }
    let dir = std::env::temp_dir().join(format!("wary-scenarios-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    plot_scenarios(&dir.join("scenarios.png"), &report).unwrap();
    let files = write_animations(&report, &dir).unwrap();
    assert_eq!(files.len(), 4, "{files:?}");
    for f in &files {
        assert!(
            std::fs::metadata(f).unwrap().len() > 1000,
            "{}",
            f.display()
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}
