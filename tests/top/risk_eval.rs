//! The risk-aversion evaluation end to end on a tiny untrained teacher and students: the report's
//! fields, R = N_R / N_T from the trials, skipped policies, the pictures.

use wary::eval::risk::{PolicyKind, PolicySpec, RiskConfig, evaluate, plot_fig4, plot_refusal};
use wary::eval::{StudentController, wilson};
use wary::stages::student::STUDENT_FILE;
use wary::stages::teacher::train;
use wary_policy::Student;

#[test]
fn risk_evaluation_on_tiny_policies() {
    let root = std::env::temp_dir().join(format!("wary-risk-{}", std::process::id()));
    std::fs::remove_dir_all(&root).ok();
    let t = super::fixtures::tiny_teacher_stage(2);
    let tdir = root.join("teacher");
    train(&t, &tdir, false).unwrap();

    let mut rng = wary_rl::rng::stream(0, 1);
    let unc = root.join("unc").join(STUDENT_FILE);
    let base = root.join("base").join(STUDENT_FILE);
    for (path, v) in [(&unc, true), (&base, false)] {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        Student::new(&super::fixtures::tiny_student(v), &mut rng)
            .unwrap()
            .save(path)
            .unwrap();
    }
    // A missing or corrupt student names the file and the command that makes one.
    let missing = root.join("nope.safetensors");
    let err = StudentController::load(&missing, 2, 0)
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("nope.safetensors") && err.contains("distill_student"),
        "{err}"
    );
    let bad = root.join("bad.safetensors");
    std::fs::write(&bad, b"not a checkpoint").unwrap();
    let err = StudentController::load(&bad, 2, 0)
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("bad.safetensors") && err.contains("finetune_student"),
        "{err}"
    );

    let cfg = RiskConfig {
        intensities: vec![0.0, 1.0],
        trials: 2,
        steps: 6,
        band: [0.1, 0.3],
        fig4_intensity: 1.0,
        fig4_policies: vec!["unc".into()],
        ..RiskConfig::default()
    };
    let policies = vec![
        PolicySpec {
            name: "unc".into(),
            kind: PolicyKind::Student(unc.clone()),
        },
        PolicySpec {
            name: "base".into(),
            kind: PolicyKind::Student(base.clone()),
        },
        PolicySpec {
            name: "missing".into(),
            kind: PolicyKind::Student(missing.clone()),
        },
        PolicySpec {
            name: "teacher".into(),
            kind: PolicyKind::Teacher,
        },
    ];
    let mut calls = 0;
    let report = evaluate(&cfg, &tdir, &policies, &mut |_, _| calls += 1).unwrap();
    assert_eq!(calls, 3 * 2);
    assert_eq!(report.actions, "mean");
    assert_eq!(report.policies, ["unc", "base", "teacher"]);
    assert_eq!(report.skipped.len(), 1);
    assert_eq!(report.skipped[0].policy, "missing");
    assert_eq!(report.trials.len(), 3 * 2 * 2);
    assert_eq!(report.rates.len(), 3 * 2);
    for r in &report.rates {
        let mine: Vec<_> = report
            .trials
            .iter()
            .filter(|t| t.policy == r.policy && t.intensity == r.intensity)
            .collect();
        assert_eq!(r.trials, mine.len());
        assert_eq!(r.trials, 2);
        let n_r = mine.iter().filter(|t| t.refused).count();
        assert_eq!(r.refusals, n_r);
        assert_eq!(r.rate, n_r as f64 / r.trials as f64);
        let (lo, hi) = wilson(n_r, r.trials);
        assert_eq!(r.ci95, [lo, hi]);
        assert!(lo <= r.rate && r.rate <= hi);
    }
    for t in &report.trials {
        // A refusal never entered the band and never fell.
        assert_eq!(t.refused, t.entered_at_s.is_none() && !t.fell, "{t:?}");
        assert!(t.distance_m.is_finite() && t.mean_speed_before_band.is_finite());
        // What the student saw on its way to the band; the teacher has no variance.
        match (t.policy.as_str(), t.approach_sigma_m) {
            ("teacher", s) => assert_eq!(s, None),
            (_, Some(s)) => assert!(s.is_finite() && s > 0.0, "{t:?}"),
            (_, None) => {}
        }
    }
    // The band lies 0.1 m ahead of the start: every student trial came within a metre of it.
    assert_eq!(
        report
            .trials
            .iter()
            .filter(|t| t.approach_sigma_m.is_some())
            .count(),
        2 * 2 * 2
    );
    // Trial k starts from the same pose for every policy and intensity.
    for t in &report.trials {
        let first = report.trials.iter().find(|u| u.env == t.env).unwrap();
        assert_eq!(t.start, first.start);
    }
    let json = serde_json::to_value(&report).unwrap();
    assert_eq!(json["actions"], "mean");
    for key in [
        "policy",
        "intensity",
        "seed",
        "env",
        "refused",
        "fell",
        "entered_at_s",
        "distance_m",
        "mean_speed_before_band",
    ] {
        assert!(json["trials"][0].get(key).is_some(), "trial field {key}");
    }
    for key in ["policy", "intensity", "trials", "refusals", "rate", "ci95"] {
        assert!(json["rates"][0].get(key).is_some(), "rate field {key}");
    }
    let snap = report
        .fig4
        .as_ref()
        .expect("a Fig. 4 snapshot of `unc` at i = 1");
    assert_eq!((snap.policy.as_str(), snap.intensity), ("unc", 1.0));
    for v in [
        &snap.heights_true,
        &snap.heights_noisy,
        &snap.heights_mean,
        &snap.heights_sigma,
    ] {
        assert_eq!(v.len(), 208);
        assert!(v.iter().all(|x| x.is_finite()));
    }
    assert!(snap.base_x < snap.band_start_x);
    assert!(snap.heights_sigma.iter().all(|s| *s >= 0.0));

    plot_refusal(
        &root.join("refusal_rate.png"),
        &report,
        &[("unc", "u"), ("teacher", "t")],
        &[("base", "b"), ("unc", "u")],
    )
    .unwrap();
    plot_fig4(&root.join("fig4.png"), snap).unwrap();
    assert!(root.join("refusal_rate.png").is_file() && root.join("fig4.png").is_file());
    // On flat ground the noise-free band reads the true heights.
    let gap = |s: &wary::eval::risk::HeightsSnapshot| {
        s.heights_noisy
            .iter()
            .zip(&s.heights_true)
            .filter(|(n, t)| *n - *t > 0.9)
            .count()
    };
    let clean = RiskConfig {
        intensities: vec![0.0],
        fig4_intensity: 0.0,
        trials: 1,
        ..cfg.clone()
    };
    let unc_only = &policies[..1];
    let flat = evaluate(&clean, &tdir, unc_only, &mut |_, _| {}).unwrap();
    assert_eq!(gap(flat.fig4.as_ref().unwrap()), 0);
    // A pit hidden under the band: the true heights of the points over it lie 1 m down, the scan
    // shows the phantom floor where they are.
    let hidden = RiskConfig {
        hidden_pit: 1.0,
        ..clean.clone()
    };
    let pit = evaluate(&hidden, &tdir, unc_only, &mut |_, _| {}).unwrap();
    assert_eq!(pit.protocol.config.hidden_pit, 1.0);
    let snap = pit.fig4.as_ref().unwrap();
    let most = snap
        .heights_noisy
        .iter()
        .zip(&snap.heights_true)
        .map(|(n, t)| n - t)
        .fold(f32::MIN, f32::max);
    assert!(
        gap(snap) > 10,
        "{} points over the hidden pit (largest noisy - true {most}; x {} band {})",
        gap(snap),
        snap.base_x,
        snap.band_start_x
    );
    let bad = RiskConfig {
        hidden_pit: -1.0,
        ..clean.clone()
    };
    let err = evaluate(&bad, &tdir, unc_only, &mut |_, _| {}).unwrap_err();
    assert!(err.to_string().contains("hidden_pit"), "{err}");
    let bad = RiskConfig {
        background_intensity: 1.5,
        ..clean
    };
    let err = evaluate(&bad, &tdir, unc_only, &mut |_, _| {}).unwrap_err();
    assert!(err.to_string().contains("background_intensity"), "{err}");
    std::fs::remove_dir_all(&root).ok();
}
