//! URDF loading: scan the text, parse it with `urdf-rs` (re-exported by `rapier3d-urdf`), validate, and
//! collapse every fixed joint into its parent so that one rigid body remains per moving joint.
//!
//! The result, [`UrdfModel`], is plain data (f64, glam): bodies with composed mass, centre of mass and
//! inertia, primitive collision shapes, revolute joints with their limits, and the pose of every
//! original link frame inside its body (e.g. `LF_FOOT`). Visual elements and mesh collisions are skipped
//! (`package://` meshes are not resolved); only box, cylinder, capsule and sphere collisions are kept.
//! The rapier bodies are built from the collapsed model by `rapier3d-urdf` (see [`crate::robot`]).
//!
//! ## Stages
//!
//! 1. **Scan** (`text`, [`UrdfModel::from_str`] only): the text is read once with `xml-rs` (the XML
//!    parser `urdf-rs` itself runs on): root element, every number `urdf-rs` will read (it silently
//!    drops tokens it cannot parse in vectors: `xyz="0.304 0.1O9 0 0"` would become `(0.304, 0, 0)`),
//!    which attributes a `<limit>` writes, and the line of every `<link>` and `<joint>`.
//! 2. **Parse**: `urdf_rs::read_from_string`.
//! 3. **Validate** (`validate`): names, the link tree, the load options, then every kept link and joint;
//!    one function per check. Links removed by [`LoadOptions::exclude_links`] (and their subtrees) are
//!    not validated, so excluding a broken link makes a file loadable.
//! 4. **Collapse** (`collapse`): fixed joints merged into their parents (mass, centre of mass and
//!    inertia composed, collisions and frames moved), one [`Body`] per moving joint.
//!
//! [`UrdfModel::from_robot`] starts at stage 3 and so skips the checks that need the text (marked
//! "text" below).
//!
//! ## What the loader rejects
//!
//! Every error names the file (`{file}` below) and the offending element. No input panics.
//!
//! | malformed input | error | message |
//! |---|---|---|
//! | not well-formed XML, or a required URDF attribute missing (e.g. `<limit>` without `velocity`) | [`SimError::UrdfXml`] | `{file}: malformed URDF: {parser message}` |
//! | root element other than `<robot>` (text) | [`SimError::WrongRoot`] | `{file}: the root element is <robt>, expected <robot>` |
//! | a number `urdf-rs` reads that is not one (or not finite), or a vector (`<origin xyz rpy>`, `<axis xyz>`, `<box size>`, `<mesh scale>`) that is not exactly three finite numbers (text) | [`SimError::BadNumber`] | ``{file}:12: <origin xyz="0.304 0.1O9 0 0"> in joint `RF_HAA`: `0.1O9` is not a number`` |
//! | no `<link>` at all | [`SimError::UrdfXml`] | `{file}: malformed URDF: no <link> elements` |
//! | two links with one name | [`SimError::DuplicateLink`] | ``{file}: link `a` is defined twice (<link> #1 at line 3 and <link> #4 at line 9)`` |
//! | two joints with one name | [`SimError::DuplicateJoint`] | ``{file}: joint `RF_HAA` is defined twice (<joint> #2 at line 40, base -> RF_HIP and <joint> #4 at line 52, base -> LH_HIP)`` |
//! | a joint naming a link that does not exist | [`SimError::UnknownLink`] | ``{file}: joint `j` names unknown link `zz` `` |
//! | a link with two parent joints, a joint from a link to itself, a cycle | [`SimError::Cycle`] | ``{file}: the joints form a cycle or give link `a` two parents`` |
//! | more than one parentless link | [`SimError::MultipleRoots`] | `{file}: the URDF has 2 roots (a, b), expected one` |
//! | `exclude_links` naming the root (nothing would remain), or a name in `exclude_links` / `accept_inertia_triangle` that is not a link of the file | [`SimError::BadExclusion`] | ``{file}: LoadOptions::exclude_links: `base` is the root link: excluding it would leave no bodies``, ``{file}: LoadOptions::accept_inertia_triangle: `LF_SHNK` is not a link of this file`` |
//! | joint type prismatic, floating or planar | [`SimError::UnsupportedJoint`] | ``{file}: joint `slide` has unsupported type prismatic`` |
//! | revolute joint without `<limit>` (from a parsed robot: an all-zero limit) | [`SimError::RevoluteWithoutLimits`] | ``{file}: revolute joint `knee` has no <limit lower upper effort velocity>`` |
//! | revolute `<limit>` that writes neither `lower` nor `upper`: URDF defaults both to 0, a locked joint (text) | [`SimError::RevoluteLimitsOmitted`] | ``{file}: revolute joint `knee` has a <limit> without lower and upper; URDF defaults both to 0, which locks the joint: ...`` |
//! | revolute limit with `lower > upper`, or a non-finite one | [`SimError::InvalidLimits`] | ``{file}: revolute joint `knee` has invalid limits lower = 1, upper = -1: lower is above upper`` |
//! | moving joint with a zero or non-finite axis | [`SimError::InvalidAxis`] | ``{file}: joint `knee` has an invalid axis [0.0, 0.0, 0.0]`` |
//! | negative or non-finite mass, zero mass with a non-zero inertia, or a body (rigid group) without mass | [`SimError::NonPositiveMass`] | ``{file}: link `a` has non-positive mass -1`` |
//! | inertia with a non-finite entry, a negative diagonal, or not positive semi-definite | [`SimError::InvalidInertia`] | ``{file}: link `a` has an invalid inertia: not positive semi-definite: principal moments (...) kg·m²; fix its <inertia>, or drop the link and its subtree with LoadOptions { exclude_links: vec!["a".into()], .. }`` |
//! | inertia that is singular or near-singular for the link's mass: smallest principal moment `I1 < max(`[`INERTIA_MIN_RATIO`]` · I3, m · `[`INERTIA_MIN_GYRATION`]`²)` = `max(1e-4 · I3, m · (1 mm)²)` (zero tensors included; ANYmal C's `hatch`) | [`SimError::InvalidInertia`] | ``... invalid inertia: singular or near-singular for its mass 0.142 kg: principal moments (≈0, ≈0, 3.0e-3) kg·m², the smallest is below 3.000e-7 (...); fix its <inertia>, or drop the link ... exclude_links ...`` |
//! | principal moments violating the triangle inequality `I1 + I2 ≥ I3` by more than [`INERTIA_TRIANGLE_TOL`]` · I3` (unless the link is in [`LoadOptions::accept_inertia_triangle`]; ANYmal C's `depth_camera_*_camera`) | [`SimError::InvalidInertia`] | ``... invalid inertia: principal moments (...) violate the triangle inequality I1 + I2 ≥ I3 ...; to keep the link ..., list it in LoadOptions::accept_inertia_triangle; fix its <inertia>, or drop the link ...`` |
//! | collision sphere, cylinder or capsule radius ≤ 0, length < 0, box side < 0, or a non-finite dimension | [`SimError::InvalidGeometry`] | ``{file}: link `a` has an invalid <sphere> collision: radius -0.1 must be > 0`` |
//! | a non-finite `<origin>` (from a parsed robot only; text fails at the scan) | [`SimError::NonFinite`] | ``{file}: non-finite value in joint origin of `j` `` |
//!
//! Accepted on purpose: a revolute `<limit>` writing only one of `lower`/`upper` (URDF's default 0 for
//! the other); an explicit `lower="0" upper="0"` (a joint locked on purpose); massless links with a
//! zero inertia (frames); zero-size boxes (dropped). Models that load but are not ANYmal-like fail
//! later in [`crate::robot::RobotModel::from_urdf`] ([`SimError::MissingElement`],
//! [`SimError::LegGeometry`]).
//!
//! ## The real ANYbotics files
//!
//! B and D load with the default options (D's inspection payload is usually excluded:
//! `exclude_links: ["inspection_payload_mount"]`). C needs
//! `exclude_links: ["hatch"]` (every entry of its inertia is 0.001: rank one, principal moments
//! (0, 0, 0.003)) and `accept_inertia_triangle` with its four `depth_camera_{front,rear,left,right}_camera`
//! links (principal moments (8.7e-6, 6.7e-4, 1.37e-3): I1 + I2 is 49 % of I3).

use std::path::Path;

use glam::{DMat3, DQuat, DVec3, EulerRot};
use rapier3d_urdf::urdf_rs;

use crate::error::SimError;

mod collapse;
mod export;
mod text;
mod validate;

pub use validate::{INERTIA_MIN_GYRATION, INERTIA_MIN_RATIO, INERTIA_TRIANGLE_TOL};

/// A rigid transform in f64: `p_parent = rot * p_child + pos`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Iso {
    /// Rotation.
    pub rot: DQuat,
    /// Translation.
    pub pos: DVec3,
}

impl Iso {
    /// The identity.
    pub const IDENTITY: Iso = Iso {
        rot: DQuat::IDENTITY,
        pos: DVec3::ZERO,
    };

    /// From a URDF `<origin xyz rpy>`: `R = Rz(yaw) Ry(pitch) Rx(roll)` (fixed axes).
    pub fn from_xyz_rpy(xyz: [f64; 3], rpy: [f64; 3]) -> Iso {
        Iso {
            rot: DQuat::from_euler(EulerRot::ZYX, rpy[2], rpy[1], rpy[0]),
            pos: DVec3::from_array(xyz),
        }
    }

    /// Back to URDF `(xyz, rpy)`.
    pub fn to_xyz_rpy(&self) -> ([f64; 3], [f64; 3]) {
        let (yaw, pitch, roll) = self.rot.to_euler(EulerRot::ZYX);
        (self.pos.to_array(), [roll, pitch, yaw])
    }

    /// Composition `self * rhs`.
    pub fn mul(&self, rhs: &Iso) -> Iso {
        Iso {
            rot: (self.rot * rhs.rot).normalize(),
            pos: self.rot * rhs.pos + self.pos,
        }
    }

    /// The inverse transform.
    pub fn inverse(&self) -> Iso {
        let inv = self.rot.inverse();
        Iso {
            rot: inv,
            pos: -(inv * self.pos),
        }
    }

    /// Apply to a point.
    pub fn point(&self, p: DVec3) -> DVec3 {
        self.rot * p + self.pos
    }
}

/// A primitive collision shape (URDF conventions: cylinders and capsules along local z).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    /// Box with half extents.
    Box {
        /// Half extents (x, y, z).
        half: DVec3,
    },
    /// Cylinder along z.
    Cylinder {
        /// Radius.
        radius: f64,
        /// Full length.
        length: f64,
    },
    /// Capsule along z (length of the cylindrical part).
    Capsule {
        /// Radius.
        radius: f64,
        /// Length between the two sphere centres.
        length: f64,
    },
    /// Sphere.
    Sphere {
        /// Radius.
        radius: f64,
    },
}

/// A collision shape placed in its body frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Collision {
    /// The shape.
    pub shape: Shape,
    /// Pose of the shape in the body frame.
    pub pose: Iso,
    /// The URDF link the shape came from, as an index into [`UrdfModel::frames`].
    pub frame: usize,
}

/// One rigid body after collapsing fixed joints.
#[derive(Debug, Clone, PartialEq)]
pub struct Body {
    /// Name of the URDF link at the root of this rigid group (the body frame is that link's frame).
    pub name: String,
    /// Total mass (kg).
    pub mass: f64,
    /// Centre of mass in the body frame.
    pub com: DVec3,
    /// Inertia about the centre of mass, body axes (kg·m²).
    pub inertia: DMat3,
    /// Collision shapes.
    pub collisions: Vec<Collision>,
}

/// A revolute joint between two bodies.
#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    /// URDF joint name.
    pub name: String,
    /// Parent body index.
    pub parent: usize,
    /// Child body index.
    pub child: usize,
    /// Joint frame in the parent body frame (the child body frame coincides with it at q = 0).
    pub origin: Iso,
    /// Unit rotation axis in the joint frame.
    pub axis: DVec3,
    /// Lower position limit (rad); `-inf` for continuous joints.
    pub lower: f64,
    /// Upper position limit (rad); `+inf` for continuous joints.
    pub upper: f64,
    /// Effort limit (N·m) as written (0 if absent).
    pub effort: f64,
    /// Velocity limit (rad/s) as written (0 if absent).
    pub velocity: f64,
}

/// Where an original URDF link ended up.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Link name.
    pub name: String,
    /// Body index it belongs to.
    pub body: usize,
    /// Its pose in the body frame.
    pub pose: Iso,
}

/// Options of [`UrdfModel::from_str`], [`UrdfModel::from_file`] and [`UrdfModel::from_robot`].
#[derive(Debug, Clone, Default)]
pub struct LoadOptions {
    /// Links to drop together with their whole subtree (e.g. `inspection_payload_mount`, or ANYmal C's
    /// `hatch`, whose inertia is singular). Every name must be a link of the file, and not the root.
    /// Excluded links are not validated.
    pub exclude_links: Vec<String>,
    /// Links whose inertia is kept although its principal moments violate the triangle inequality
    /// `I1 + I2 ≥ I3` (no physical body does; ANYmal C's four `depth_camera_*_camera` links do by 51 %).
    /// Every other inertia check still applies. Every name must be a link of the file.
    pub accept_inertia_triangle: Vec<String>,
}

/// A URDF collapsed to one rigid body per moving joint.
///
/// Invariants: `bodies[0]` is the root; `joints[k].child == k + 1` and `joints[k].parent <= k`
/// (bodies in depth-first order from the root).
#[derive(Debug, Clone, PartialEq)]
pub struct UrdfModel {
    /// Robot name.
    pub name: String,
    /// Source (file name or `"<string>"`) for error messages.
    pub source: String,
    /// Rigid bodies.
    pub bodies: Vec<Body>,
    /// Revolute joints.
    pub joints: Vec<Joint>,
    /// Every kept URDF link and where it went.
    pub frames: Vec<Frame>,
    /// Mesh collision elements that were skipped.
    pub skipped_meshes: usize,
}

impl UrdfModel {
    /// Read and load a URDF file (see [`UrdfModel::from_str`]).
    pub fn from_file(path: impl AsRef<Path>, options: &LoadOptions) -> Result<UrdfModel, SimError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| SimError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        UrdfModel::from_str(&text, &path.display().to_string(), options)
    }

    /// Load URDF text; `source` names it in errors. The stages: scan the text, parse it with
    /// `urdf-rs`, validate, collapse fixed joints (see the module docs).
    pub fn from_str(
        text: &str,
        source: &str,
        options: &LoadOptions,
    ) -> Result<UrdfModel, SimError> {
        let facts = text::scan(text, source)?;
        let robot = urdf_rs::read_from_string(text).map_err(|e| SimError::UrdfXml {
            file: source.into(),
            message: e.to_string(),
        })?;
        Self::load(&robot, Some(&facts), source, options)
    }

    /// Validate and collapse an already parsed `urdf_rs::Robot`. Without the text, the checks that
    /// need it (the root element's name, the exact numbers of `xyz`/`rpy`/... attributes, whether a
    /// revolute `<limit>` wrote `lower` and `upper`, line numbers) are not made; an all-zero `<limit>`
    /// still counts as missing.
    pub fn from_robot(
        robot: &urdf_rs::Robot,
        source: &str,
        options: &LoadOptions,
    ) -> Result<UrdfModel, SimError> {
        Self::load(robot, None, source, options)
    }

    fn load(
        robot: &urdf_rs::Robot,
        facts: Option<&text::TextFacts>,
        source: &str,
        options: &LoadOptions,
    ) -> Result<UrdfModel, SimError> {
        let validated = validate::validate(robot, facts, source, options)?;
        collapse::collapse(robot, &validated, source)
    }

    /// Re-express every body in a frame parallel to the root frame at q = 0 (same origin, rotation
    /// removed): joint origins lose their rotation, axes, inertias, collisions and frames are rotated
    /// accordingly. The kinematics and dynamics are unchanged; the numbers become readable in base axes.
    pub fn align_frames(&mut self) {
        let q0 = vec![0.0; self.joints.len()];
        let poses = self.body_poses(&q0);
        let rots: Vec<DQuat> = poses.iter().map(|p| p.rot).collect();
        let re = |b: usize, iso: &Iso| Iso {
            rot: (rots[b] * iso.rot).normalize(),
            pos: rots[b] * iso.pos,
        };
        for j in &mut self.joints {
            // Joint frame in the new parent frame: rotation R_parent * origin.rot; the child frame at q = 0
            // is the joint frame, its new frame has no rotation, so express the axis in base axes.
            let joint_rot = rots[j.parent] * j.origin.rot;
            j.axis = (joint_rot * j.axis).normalize();
            j.origin = Iso {
                rot: DQuat::IDENTITY,
                pos: rots[j.parent] * j.origin.pos,
            };
        }
        for (b, body) in self.bodies.iter_mut().enumerate() {
            let r = DMat3::from_quat(rots[b]);
            body.com = rots[b] * body.com;
            body.inertia = r * body.inertia * r.transpose();
            for c in &mut body.collisions {
                c.pose = re(b, &c.pose);
            }
        }
        for f in &mut self.frames {
            f.pose = re(f.body, &f.pose);
        }
    }

    /// Index of the joint with this name.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// The kept link frame with this name.
    pub fn frame(&self, name: &str) -> Option<&Frame> {
        self.frames.iter().find(|f| f.name == name)
    }

    /// Total mass (kg).
    pub fn total_mass(&self) -> f64 {
        self.bodies.iter().map(|b| b.mass).sum()
    }

    /// Pose of every body in the root frame for joint positions `q` (one per joint, in
    /// [`UrdfModel::joints`] order).
    ///
    /// # Panics
    /// If `q.len() != self.joints.len()`.
    #[track_caller]
    pub fn body_poses(&self, q: &[f64]) -> Vec<Iso> {
        assert_eq!(
            q.len(),
            self.joints.len(),
            "body_poses: q has {} entries",
            q.len()
        );
        let mut poses = vec![Iso::IDENTITY; self.bodies.len()];
        for (k, j) in self.joints.iter().enumerate() {
            let rot = Iso {
                rot: DQuat::from_axis_angle(j.axis, q[k]),
                pos: DVec3::ZERO,
            };
            poses[j.child] = poses[j.parent].mul(&j.origin).mul(&rot);
        }
        poses
    }

    /// Position of a named link frame in the root frame for joint positions `q`.
    pub fn frame_position(&self, name: &str, q: &[f64]) -> Option<DVec3> {
        let f = self.frame(name)?;
        Some(self.body_poses(q)[f.body].point(f.pose.pos))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn load(text: &str) -> Result<UrdfModel, SimError> {
        UrdfModel::from_str(text, "test.urdf", &LoadOptions::default())
    }

    const INERTIAL: &str = r#"<inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>"#;

    fn two_links(joint: &str) -> String {
        format!(
            r#"<robot name="r"><link name="a">{INERTIAL}</link><link name="b">{INERTIAL}</link>{joint}</robot>"#
        )
    }

    #[test]
    fn bad_xml_is_reported_with_the_file() {
        let e = load("<robot name=\"r\"><link name=\"a\"></robot>").unwrap_err();
        assert!(matches!(e, SimError::UrdfXml { .. }), "{e}");
        assert!(e.to_string().contains("test.urdf"));
    }

    #[test]
    fn unknown_link_names_joint_and_link() {
        let e = load(&two_links(
            r#"<joint name="j" type="fixed"><parent link="a"/><child link="zz"/></joint>"#,
        ))
        .unwrap_err();
        let msg = e.to_string();
        assert!(matches!(e, SimError::UnknownLink { .. }), "{msg}");
        assert!(msg.contains("`j`") && msg.contains("`zz`"), "{msg}");
    }

    #[test]
    fn two_roots_are_rejected() {
        let e = load(&two_links("")).unwrap_err();
        assert!(
            matches!(e, SimError::MultipleRoots { ref roots, .. } if roots.len() == 2),
            "{e}"
        );
    }

    #[test]
    fn cycle_is_rejected() {
        let e = load(&two_links(
            r#"<joint name="j1" type="fixed"><parent link="a"/><child link="b"/></joint>
               <joint name="j2" type="fixed"><parent link="b"/><child link="a"/></joint>"#,
        ))
        .unwrap_err();
        assert!(matches!(e, SimError::Cycle { .. }), "{e}");
    }

    #[test]
    fn revolute_without_limits_is_rejected() {
        let e = load(&two_links(
            r#"<joint name="knee" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 1 0"/></joint>"#,
        ))
        .unwrap_err();
        assert!(
            matches!(e, SimError::RevoluteWithoutLimits { ref joint, .. } if joint == "knee"),
            "{e}"
        );
    }

    #[test]
    fn non_positive_mass_is_rejected() {
        let text = r#"<robot name="r"><link name="a"><inertial><mass value="-1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link></robot>"#;
        let e = load(text).unwrap_err();
        assert!(
            matches!(e, SimError::NonPositiveMass { ref link, .. } if link == "a"),
            "{e}"
        );
        // A body made only of massless frames has zero mass.
        let e = load(r#"<robot name="r"><link name="a"/></robot>"#).unwrap_err();
        assert!(matches!(e, SimError::NonPositiveMass { .. }), "{e}");
    }

    #[test]
    fn invalid_inertia_is_rejected() {
        for inertia in [
            r#"ixx="-0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01""#,
            r#"ixx="0.01" ixy="0.05" ixz="0" iyy="0.01" iyz="0" izz="0.01""#,
            r#"ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.05""#,
        ] {
            let text = format!(
                r#"<robot name="r"><link name="a"><inertial><mass value="1"/><inertia {inertia}/></inertial></link></robot>"#
            );
            let e = load(&text).unwrap_err();
            assert!(
                matches!(e, SimError::InvalidInertia { ref link, .. } if link == "a"),
                "{e}"
            );
        }
    }

    #[test]
    fn unsupported_joint_type_is_rejected() {
        let e = load(&two_links(
            r#"<joint name="slide" type="prismatic"><parent link="a"/><child link="b"/><limit lower="0" upper="1" effort="1" velocity="1"/></joint>"#,
        ))
        .unwrap_err();
        assert!(matches!(e, SimError::UnsupportedJoint { .. }), "{e}");
    }

    /// Two unit point masses at x = ±1 in two links joined by a fixed joint compose into one body with
    /// the centre of mass in the middle and the parallel-axis inertia.
    #[test]
    fn fixed_joints_compose_mass_com_and_inertia() {
        let pm = |x: f64| {
            format!(
                r#"<inertial><origin xyz="{x} 0 0"/><mass value="1"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.2" iyz="0" izz="0.3"/></inertial>"#
            )
        };
        let text = format!(
            r#"<robot name="r"><link name="a">{}</link><link name="b">{}<collision><origin xyz="0 0 0.5"/><geometry><sphere radius="0.1"/></geometry></collision></link>
               <joint name="f" type="fixed"><parent link="a"/><child link="b"/><origin xyz="1 0 0" rpy="0 0 1.5707963267948966"/></joint></robot>"#,
            pm(-1.0),
            pm(1.0)
        );
        let m = load(&text).unwrap();
        assert_eq!(m.bodies.len(), 1);
        let b = &m.bodies[0];
        assert!((b.mass - 2.0).abs() < 1e-12);
        // b's mass sits at a-frame (1, 1, 0) (child x axis is a's y axis); a's at (-1, 0, 0).
        assert!(
            (b.com - DVec3::new(0.0, 0.5, 0.0)).length() < 1e-12,
            "{:?}",
            b.com
        );
        // Rotated child inertia: diag(0.2, 0.1, 0.3); plus parallel axis with d = (±1, ±0.5, 0).
        let expect_xx = 0.1 + 0.2 + 2.0 * 0.25;
        let expect_yy = 0.2 + 0.1 + 2.0 * 1.0;
        let expect_zz = 0.3 + 0.3 + 2.0 * 1.25;
        // −Σ m dx dy with (dx, dy) = (−1, −0.5) and (1, 0.5), unit masses.
        let expect_xy = -((-1.0f64) * (-0.5) + 1.0 * 0.5);
        let i = b.inertia;
        assert!((i.x_axis.x - expect_xx).abs() < 1e-12, "{i:?}");
        assert!((i.y_axis.y - expect_yy).abs() < 1e-12, "{i:?}");
        assert!((i.z_axis.z - expect_zz).abs() < 1e-12, "{i:?}");
        assert!((i.y_axis.x - expect_xy).abs() < 1e-12, "{i:?}");
        let c = b.collisions[0].pose.pos;
        assert!((c - DVec3::new(1.0, 0.0, 0.5)).length() < 1e-12, "{c:?}");
    }

    #[test]
    fn exclude_drops_a_subtree() {
        let text = two_links(
            r#"<joint name="f" type="fixed"><parent link="a"/><child link="b"/></joint>"#,
        );
        let opts = LoadOptions {
            exclude_links: vec!["b".into()],
            ..LoadOptions::default()
        };
        let m = UrdfModel::from_str(&text, "t", &opts).unwrap();
        assert!((m.total_mass() - 1.0).abs() < 1e-12);
        assert!(m.frame("b").is_none());
    }

    #[test]
    fn xyz_rpy_round_trip() {
        let iso = Iso::from_xyz_rpy([0.1, -0.2, 0.3], [0.3, -0.4, 1.2]);
        let (xyz, rpy) = iso.to_xyz_rpy();
        let back = Iso::from_xyz_rpy(xyz, rpy);
        assert!((back.rot.dot(iso.rot).abs() - 1.0).abs() < 1e-12);
        // rpy is roll about x first, then pitch about y, then yaw about z (fixed axes).
        let r = Iso::from_xyz_rpy(
            [0.0; 3],
            [
                std::f64::consts::FRAC_PI_2,
                0.0,
                std::f64::consts::FRAC_PI_2,
            ],
        );
        let p = r.point(DVec3::Y);
        assert!((p - DVec3::new(0.0, 0.0, 1.0)).length() < 1e-12, "{p:?}");
    }
}
