//! The URDF loader on broken variants of the bundled ANYmal D (`assets/anymal_d/anymal_d.urdf`): one
//! test per malformed-input class of the table in the `wary_sim::urdf` docs, plus a no-panic sweep.

use wary_sim::SimError;
use wary_sim::robot::{ANYMAL_D_URDF, RobotModel};
use wary_sim::urdf::{LoadOptions, UrdfModel};

fn load_with(text: &str, opts: &LoadOptions) -> Result<UrdfModel, SimError> {
    UrdfModel::from_str(text, "anymal_d.urdf", opts)
}

fn load(text: &str) -> Result<UrdfModel, SimError> {
    load_with(text, &LoadOptions::default())
}

/// The asset with exactly one occurrence of `from` replaced by `to`.
fn variant(from: &str, to: &str) -> String {
    assert_eq!(
        ANYMAL_D_URDF.matches(from).count(),
        1,
        "`{from}` must occur once in the asset"
    );
    ANYMAL_D_URDF.replacen(from, to, 1)
}

/// `LF_SHANK`'s inertia in the asset.
const LF_SHANK_INERTIA: &str = r#"<inertia ixx="0.016664971" ixy="0.000054325" ixz="0.003549035" iyy="0.018910892" iyz="0.000062296" izz="0.002531208"/>"#;

fn shank_inertia(attrs: &str) -> String {
    variant(LF_SHANK_INERTIA, &format!("<inertia {attrs}/>"))
}

/// A leaf link `extra` with this inertia (mass 0.142 kg), fixed to the base.
fn with_extra_link(inertia: &str) -> String {
    let extra = format!(
        r#"<link name="extra"><inertial><origin xyz="0.116 0 0.0758"/><mass value="0.142"/><inertia {inertia}/></inertial></link>
  <joint name="base_to_extra" type="fixed"><parent link="base"/><child link="extra"/></joint>
</robot>"#
    );
    ANYMAL_D_URDF.replacen("</robot>", &extra, 1)
}

fn inertia_error(e: SimError, link: &str) -> String {
    let msg = e.to_string();
    assert!(
        matches!(e, SimError::InvalidInertia { link: ref l, .. } if l == link),
        "{msg}"
    );
    assert!(msg.contains(&format!("`{link}`")), "{msg}");
    assert!(msg.contains("principal moments ("), "{msg}");
    assert!(
        msg.contains(&format!("exclude_links: vec![\"{link}\".into()]")),
        "{msg}"
    );
    msg
}

#[test]
fn the_asset_loads_unchanged() {
    let m = load(ANYMAL_D_URDF).unwrap();
    assert_eq!((m.bodies.len(), m.joints.len()), (13, 12));
    assert!((m.total_mass() - 51.54).abs() < 0.01, "{}", m.total_mass());
    RobotModel::from_urdf(m).unwrap();
}

#[test]
fn zero_inertia_with_positive_mass_is_rejected() {
    let e = load(&shank_inertia(
        r#"ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0""#,
    ))
    .unwrap_err();
    let msg = inertia_error(e, "LF_SHANK");
    assert!(msg.contains("singular"), "{msg}");
    assert!(msg.contains("0.79598 kg"), "{msg}");
}

#[test]
fn near_singular_inertia_is_rejected() {
    // Relative floor: smallest moment 1e-7 of the largest.
    let e = load(&shank_inertia(
        r#"ixx="0.0169" ixy="0" ixz="0" iyy="0.0169" iyz="0" izz="1.69e-9""#,
    ))
    .unwrap_err();
    assert!(inertia_error(e, "LF_SHANK").contains("near-singular"));
    // Absolute floor: a 0.8 kg body with a radius of gyration of 0.1 mm about every axis.
    let e = load(&shank_inertia(
        r#"ixx="8e-9" ixy="0" ixz="0" iyy="8e-9" iyz="0" izz="8e-9""#,
    ))
    .unwrap_err();
    assert!(inertia_error(e, "LF_SHANK").contains("near-singular"));
}

/// ANYmal C's `hatch`: every entry 0.001, so positive semi-definite with a diagonal that satisfies the
/// triangle inequality, but of rank one.
#[test]
fn rank_one_inertia_is_rejected_and_exclude_links_drops_it() {
    let text = with_extra_link(
        r#"ixx="0.001" ixy="0.001" ixz="0.001" iyy="0.001" iyz="0.001" izz="0.001""#,
    );
    let msg = inertia_error(load(&text).unwrap_err(), "extra");
    assert!(msg.contains("singular"), "{msg}");
    let opts = LoadOptions {
        exclude_links: vec!["extra".into()],
        ..LoadOptions::default()
    };
    let m = load_with(&text, &opts).unwrap();
    assert_eq!(m, load(ANYMAL_D_URDF).unwrap());
}

/// ANYmal C's depth cameras: positive definite with a plausible smallest moment, a diagonal that
/// satisfies the triangle inequality, but principal moments that violate it.
#[test]
fn principal_moments_violating_the_triangle_inequality_are_rejected() {
    let camera = r#"ixx="0.000637051" ixy="0.000484569" ixz="0.000424211" iyy="0.000929402" iyz="5.138e-06" izz="0.000484569""#;
    let text = with_extra_link(camera);
    let msg = inertia_error(load(&text).unwrap_err(), "extra");
    assert!(msg.contains("triangle inequality"), "{msg}");
    assert!(msg.contains("accept_inertia_triangle"), "{msg}");
    let opts = LoadOptions {
        accept_inertia_triangle: vec!["extra".into()],
        ..LoadOptions::default()
    };
    let m = load_with(&text, &opts).unwrap();
    assert!((m.total_mass() - load(ANYMAL_D_URDF).unwrap().total_mass() - 0.142).abs() < 1e-9);
    // On the diagonal too (the check the loader already had).
    let e = load(&shank_inertia(
        r#"ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.05""#,
    ))
    .unwrap_err();
    assert!(inertia_error(e, "LF_SHANK").contains("triangle inequality"));
}

#[test]
fn duplicate_joint_names_are_rejected_with_both_occurrences() {
    let text = variant(
        r#"<joint name="LH_HAA" type="revolute">"#,
        r#"<joint name="RF_HAA" type="revolute">"#,
    );
    let e = load(&text).unwrap_err();
    let msg = e.to_string();
    assert!(
        matches!(e, SimError::DuplicateJoint { ref joint, .. } if joint == "RF_HAA"),
        "{msg}"
    );
    let line = |needle: &str| text.lines().position(|l| l.contains(needle)).unwrap() + 1;
    let first = line(r#"<joint name="RF_HAA""#);
    let second = text
        .lines()
        .enumerate()
        .filter(|(_, l)| l.contains(r#"<joint name="RF_HAA""#))
        .nth(1)
        .unwrap()
        .0
        + 1;
    assert!(
        msg.contains(&format!("line {first}, base -> RF_HIP")),
        "{msg}"
    );
    assert!(
        msg.contains(&format!("line {second}, base -> LH_HIP")),
        "{msg}"
    );
}

#[test]
fn duplicate_link_names_name_both_occurrences() {
    let text = ANYMAL_D_URDF.replacen("</robot>", r#"<link name="LF_HIP"/></robot>"#, 1);
    let e = load(&text).unwrap_err();
    assert!(
        matches!(e, SimError::DuplicateLink { ref link, .. } if link == "LF_HIP"),
        "{e}"
    );
    // 13 bodies and 4 foot frames, then the duplicate on the last line.
    let last = text.lines().count();
    let msg = e.to_string();
    assert!(msg.contains("<link> #2 at line 27"), "{msg}");
    assert!(msg.contains(&format!("<link> #18 at line {last}")), "{msg}");
}

#[test]
fn revolute_lower_above_upper_is_rejected_as_such() {
    let e = load(&variant(
        r#"<limit lower="-0.7853985" upper="0.6108655" effort="80" velocity="8.5"/>
  </joint>
  <joint name="LF_HFE""#,
        r#"<limit lower="0.6108655" upper="-0.7853985" effort="80" velocity="8.5"/>
  </joint>
  <joint name="LF_HFE""#,
    ))
    .unwrap_err();
    let msg = e.to_string();
    assert!(
        matches!(e, SimError::InvalidLimits { ref joint, .. } if joint == "LF_HAA"),
        "{msg}"
    );
    assert!(msg.contains("lower is above upper"), "{msg}");
    assert!(!msg.contains("has no <limit"), "{msg}");
}

#[test]
fn revolute_limit_without_lower_and_upper_is_rejected() {
    let e = load(&variant(
        r#"<limit lower="-0.7853985" upper="0.6108655" effort="80" velocity="8.5"/>
  </joint>
  <joint name="LF_HFE""#,
        r#"<limit effort="80" velocity="8.5"/>
  </joint>
  <joint name="LF_HFE""#,
    ))
    .unwrap_err();
    let msg = e.to_string();
    assert!(
        matches!(e, SimError::RevoluteLimitsOmitted { ref joint, .. } if joint == "LF_HAA"),
        "{msg}"
    );
    assert!(msg.contains("locks the joint"), "{msg}");
    // Only one of them: URDF's default 0 for the other, accepted.
    let m = load(&variant(
        r#"<limit lower="-0.7853985" upper="0.6108655" effort="80" velocity="8.5"/>
  </joint>
  <joint name="LF_HFE""#,
        r#"<limit lower="-0.7853985" effort="80" velocity="8.5"/>
  </joint>
  <joint name="LF_HFE""#,
    ))
    .unwrap();
    let j = &m.joints[m.joint_index("LF_HAA").unwrap()];
    assert_eq!((j.lower, j.upper), (-0.7853985, 0.0));
}

#[test]
fn negative_sphere_radius_is_rejected_as_such() {
    let text = ANYMAL_D_URDF.replacen(
        r#"<sphere radius="0.031455"/>"#,
        r#"<sphere radius="-0.031455"/>"#,
        1,
    );
    let e = load(&text).unwrap_err();
    let msg = e.to_string();
    assert!(
        matches!(e, SimError::InvalidGeometry { ref link, shape: "sphere", .. } if link == "LF_SHANK"),
        "{msg}"
    );
    assert!(msg.contains("radius -0.031455 must be > 0"), "{msg}");
    assert!(!msg.contains("non-finite"), "{msg}");
}

#[test]
fn wrong_root_element_is_rejected_as_such() {
    let text = variant(r#"<robot name="anymal_d">"#, r#"<robt name="anymal_d">"#)
        .replacen("</robot>", "</robt>", 1);
    let e = load(&text).unwrap_err();
    let msg = e.to_string();
    assert!(
        matches!(e, SimError::WrongRoot { ref found, .. } if found == "robt"),
        "{msg}"
    );
    assert!(msg.contains("expected <robot>"), "{msg}");
}

#[test]
fn excluding_the_root_is_rejected() {
    let opts = LoadOptions {
        exclude_links: vec!["base".into()],
        ..LoadOptions::default()
    };
    let e = load_with(ANYMAL_D_URDF, &opts).unwrap_err();
    assert!(matches!(e, SimError::BadExclusion { .. }), "{e}");
    assert!(e.to_string().contains("`base` is the root link"), "{e}");
    // A name that is not a link of the file (a typo would otherwise keep the link silently).
    let opts = LoadOptions {
        exclude_links: vec!["inspection_payload_mount".into()],
        ..LoadOptions::default()
    };
    let e = load_with(ANYMAL_D_URDF, &opts).unwrap_err();
    assert!(
        e.to_string()
            .contains("exclude_links: `inspection_payload_mount` is not a link"),
        "{e}"
    );
    let opts = LoadOptions {
        accept_inertia_triangle: vec!["LF_SHNK".into()],
        ..LoadOptions::default()
    };
    let e = load_with(ANYMAL_D_URDF, &opts).unwrap_err();
    assert!(
        e.to_string()
            .contains("accept_inertia_triangle: `LF_SHNK` is not a link"),
        "{e}"
    );
}

#[test]
fn garbled_vector_attributes_are_rejected_naming_element_and_attribute() {
    let haa_origin = r#"<origin xyz="0.304 0.109 0" rpy="0 0 0"/>"#;
    let line = ANYMAL_D_URDF
        .lines()
        .position(|l| l.contains(haa_origin))
        .unwrap()
        + 1;
    for (garbled, reason) in [
        (
            r#"xyz="0.304 0.1O9 0 0" rpy="0 0 0""#,
            "`0.1O9` is not a number",
        ),
        (
            r#"xyz="0.304 0.109" rpy="0 0 0""#,
            "expected exactly 3 numbers, found 2",
        ),
        (
            r#"xyz="0.304 0.109 0" rpy="0 0 0 0""#,
            "expected exactly 3 numbers, found 4",
        ),
        (r#"xyz="0.304 nan 0" rpy="0 0 0""#, "`nan` is not finite"),
        (r#"xyz="0.304 0.109 0" rpy="0 O 0""#, "`O` is not a number"),
    ] {
        let text = variant(haa_origin, &format!("<origin {garbled}/>"));
        let e = load(&text).unwrap_err();
        let msg = e.to_string();
        assert!(matches!(e, SimError::BadNumber { .. }), "{msg}");
        assert!(
            msg.starts_with(&format!("anymal_d.urdf:{line}: <origin ")),
            "{msg}"
        );
        assert!(msg.contains("in joint `LF_HAA`"), "{msg}");
        assert!(msg.contains(reason), "{msg}");
    }
    // The axis.
    let text = ANYMAL_D_URDF.replacen(r#"<axis xyz="1 0 0"/>"#, r#"<axis xyz="1 0 0,"/>"#, 1);
    let msg = load(&text).unwrap_err().to_string();
    assert!(
        msg.contains(r#"<axis xyz="1 0 0,"> in joint `LF_HAA`: `0,` is not a number"#),
        "{msg}"
    );
    // A scalar.
    let msg = load(&shank_inertia(
        r#"ixx="0.0167" ixy="0" ixz="0" iyy="0.0189" iyz="0" izz="0.0O25""#,
    ))
    .unwrap_err()
    .to_string();
    assert!(
        msg.contains(r#"<inertia izz="0.0O25"> in link `LF_SHANK`: `0.0O25` is not a number"#),
        "{msg}"
    );
}

/// Truncations and character substitutions of the asset all end in `Ok` or `Err`, never a panic.
#[test]
fn no_panic_on_mangled_inputs() {
    let text = ANYMAL_D_URDF;
    let body_start = text.find("<robot").unwrap();
    let mut cases: Vec<String> = Vec::new();
    for cut in (body_start..text.len()).step_by(211) {
        cases.push(text[..cut].to_string());
    }
    let subs = [
        ("0", "-"),
        ("\"", ""),
        ("<", ">"),
        ("1", "1e400"),
        (" ", ""),
        ("link", "lnk"),
        ("e", "E"),
        ("/>", ">"),
    ];
    for (k, (from, to)) in subs.iter().enumerate() {
        let positions: Vec<usize> = text.match_indices(from).map(|(i, _)| i).collect();
        for &i in positions.iter().skip(k).step_by(37) {
            let mut t = text.to_string();
            t.replace_range(i..i + from.len(), to);
            cases.push(t);
        }
    }
    let mut errors = 0;
    for (k, t) in cases.iter().enumerate() {
        let r = std::panic::catch_unwind(|| load(t).map(RobotModel::from_urdf));
        match r {
            Err(_) => panic!("case {k} panicked"),
            Ok(Err(_)) | Ok(Ok(Err(_))) => errors += 1,
            Ok(Ok(Ok(_))) => {}
        }
    }
    assert!(errors > cases.len() / 2, "{errors} of {}", cases.len());
}
