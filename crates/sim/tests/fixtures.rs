//! The loader accepts the real ANYbotics B, C and D descriptions (meshes skipped, primitives kept).
//!
//! These files live outside the repository (`../shared/fixtures/urdf/`, BSD-3), so the test is ignored by
//! default; run it with `WARY_URDF_FIXTURES=/path/to/fixtures/urdf cargo test -p wary-sim --test fixtures
//! -- --ignored --nocapture`.

use wary_sim::urdf::{LoadOptions, UrdfModel};

#[test]
#[ignore = "needs the ANYbotics URDFs outside the repository"]
fn loads_the_anybotics_b_c_d_files() {
    let dir = std::env::var("WARY_URDF_FIXTURES")
        .unwrap_or_else(|_| "../../../shared/fixtures/urdf".to_string());
    for robot in ["anymal_b", "anymal_c", "anymal_d"] {
        let path = format!("{dir}/{robot}/anymal.urdf");
        // The D file carries the inspection payload (pan/tilt joints); drop it as the project does.
        // The C file's `hatch` has a singular inertia, and its depth cameras' principal moments violate
        // the triangle inequality (see the wary_sim::urdf docs).
        let opts = match robot {
            "anymal_d" => LoadOptions {
                exclude_links: vec!["inspection_payload_mount".into()],
                ..LoadOptions::default()
            },
            "anymal_c" => LoadOptions {
                exclude_links: vec!["hatch".into()],
                accept_inertia_triangle: ["front", "rear", "left", "right"]
                    .map(|s| format!("depth_camera_{s}_camera"))
                    .into(),
            },
            _ => LoadOptions::default(),
        };
        let model = UrdfModel::from_file(&path, &opts).unwrap_or_else(|e| panic!("{e}"));
        let nocol = model
            .bodies
            .iter()
            .filter(|b| b.collisions.is_empty())
            .count();
        println!(
            "{robot}: {} bodies, {} joints, {:.3} kg, {} mesh collisions skipped, {} bodies without collision",
            model.bodies.len(),
            model.joints.len(),
            model.total_mass(),
            model.skipped_meshes,
            nocol
        );
        assert_eq!(model.joints.len(), 12, "{robot}");
        let robot = wary_sim::robot::RobotModel::from_urdf(model).unwrap_or_else(|e| panic!("{e}"));
        let q0 = [0.0f32; 12];
        for (leg, p) in robot.foot_positions_fk(&q0).iter().enumerate() {
            println!("  foot {leg} at q=0: {p:?}");
        }
    }
}

/// Regenerate the body of `assets/anymal_d/anymal_d.urdf` from the ANYbotics D file: fixed joints
/// collapsed, inspection payload dropped. (The committed asset then keeps a reduced set of the primitive
/// collisions; see the comment at its top.)
#[test]
#[ignore = "needs the ANYbotics URDFs outside the repository"]
fn write_collapsed_anymal_d() {
    let dir = std::env::var("WARY_URDF_FIXTURES")
        .unwrap_or_else(|_| "../../../shared/fixtures/urdf".to_string());
    let opts = LoadOptions {
        exclude_links: vec!["inspection_payload_mount".into()],
        ..LoadOptions::default()
    };
    let mut model = UrdfModel::from_file(format!("{dir}/anymal_d/anymal.urdf"), &opts).unwrap();
    let before = wary_sim::robot::RobotModel::from_urdf(model.clone()).unwrap();
    model.align_frames();
    let after = wary_sim::robot::RobotModel::from_urdf(model.clone()).unwrap();
    for q in [
        [0.0f32; 12],
        [
            0.3, 0.5, -0.9, -0.2, 0.4, -0.8, 0.1, -0.4, 0.8, 0.0, -0.6, 1.1,
        ],
    ] {
        let (a, b) = (before.foot_positions_fk(&q), after.foot_positions_fk(&q));
        for leg in 0..4 {
            assert!(
                (a[leg] - b[leg]).length() < 1e-9,
                "align_frames changed FK: {a:?} vs {b:?}"
            );
        }
    }
    let text = model.to_urdf_string(&wary_sim::robot::FOOT_NAMES);
    let out =
        std::env::var("WARY_WRITE_ASSET").unwrap_or_else(|_| "/tmp/anymal_d_collapsed.urdf".into());
    std::fs::write(&out, text).unwrap();
    println!("{:.4} kg -> {out}", model.total_mass());
}
