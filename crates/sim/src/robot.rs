//! The quadruped model: the joint table, the collapsed URDF, its rapier template, the PD actuator, and the
//! geometry the analytic leg inverse kinematics needs.
//!
//! Joint order everywhere (targets, observations, actions) is [`JOINT_NAMES`]: legs LF, RF, LH, RH, and
//! per leg HAA, HFE, KFE; index = `3 * leg + joint`.

use std::sync::Arc;

use glam::{DVec3, Vec3};
use rapier3d::prelude::{
    ColliderBuilder, Group, InteractionGroups, InteractionTestMode, JointAxesMask, JointAxis,
    RigidBodyBuilder, SharedShape,
};
use rapier3d_urdf::{UrdfLoaderOptions, UrdfRobot};

use crate::error::SimError;
use crate::urdf::{LoadOptions, Shape, UrdfModel};

/// Number of actuated joints.
pub const NUM_JOINTS: usize = 12;
/// Number of legs.
pub const NUM_LEGS: usize = 4;
/// Leg names, in leg order.
pub const LEG_NAMES: [&str; NUM_LEGS] = ["LF", "RF", "LH", "RH"];
/// The joint table: the one place that fixes the joint order.
pub const JOINT_NAMES: [&str; NUM_JOINTS] = [
    "LF_HAA", "LF_HFE", "LF_KFE", "RF_HAA", "RF_HFE", "RF_KFE", "LH_HAA", "LH_HFE", "LH_KFE",
    "RH_HAA", "RH_HFE", "RH_KFE",
];
/// Foot frame names, in leg order.
pub const FOOT_NAMES: [&str; NUM_LEGS] = ["LF_FOOT", "RF_FOOT", "LH_FOOT", "RH_FOOT"];

/// The project's ANYmal-D description (collapsed, primitive collisions, no inspection payload).
pub const ANYMAL_D_URDF: &str = include_str!("../../../assets/anymal_d/anymal_d.urdf");

/// Collision group of robot colliders (they collide only with the ground, not with each other).
pub(crate) const ROBOT_GROUP: Group = Group::GROUP_1;
/// Collision group of the ground.
pub(crate) const GROUND_GROUP: Group = Group::GROUP_2;

/// Actuator and initial-state settings.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotConfig {
    /// Proportional gain (N·m/rad).
    pub kp: f32,
    /// Derivative gain (N·m·s/rad).
    pub kd: f32,
    /// Torque clamp |τ| (N·m).
    pub effort_limit: f32,
    /// Joint speed limit (rad/s): beyond it the motor gives no torque that would speed it up further.
    pub velocity_limit: f32,
    /// Standing pose, joint-table order (rad).
    pub default_pose: [f32; NUM_JOINTS],
    /// Base height at reset above the terrain (m).
    pub base_height: f32,
    /// Ground/foot friction coefficient before randomisation.
    pub friction: f32,
}

impl Default for RobotConfig {
    fn default() -> Self {
        RobotConfig {
            kp: 80.0,
            kd: 2.0,
            effort_limit: 80.0,
            velocity_limit: 8.5,
            default_pose: [
                0.0, 0.4, -0.8, 0.0, 0.4, -0.8, 0.0, -0.4, 0.8, 0.0, -0.4, 0.8,
            ],
            base_height: 0.6,
            friction: 1.0,
        }
    }
}

impl crate::config::Validate for RobotConfig {
    fn validate(&self) -> Result<(), SimError> {
        let bad = |field: &str, reason: &str| {
            Err(SimError::InvalidConfig {
                field: format!("robot.{field}"),
                reason: reason.into(),
            })
        };
        if !(self.kp.is_finite() && self.kp >= 0.0) {
            return bad("kp", "must be finite and >= 0");
        }
        if !(self.kd.is_finite() && self.kd >= 0.0) {
            return bad("kd", "must be finite and >= 0");
        }
        if !(self.effort_limit > 0.0 && self.effort_limit.is_finite()) {
            return bad("effort_limit", "must be finite and > 0");
        }
        if self.velocity_limit.is_nan() || self.velocity_limit <= 0.0 {
            return bad("velocity_limit", "must be > 0");
        }
        if self.default_pose.iter().any(|q| !q.is_finite()) {
            return bad("default_pose", "must be finite");
        }
        if !(self.base_height > 0.0 && self.base_height.is_finite()) {
            return bad("base_height", "must be finite and > 0");
        }
        if !(self.friction >= 0.0 && self.friction.is_finite()) {
            return bad("friction", "must be finite and >= 0");
        }
        Ok(())
    }
}

/// Explicit PD torque with effort clamp and speed limit:
/// `τ = clamp(kp (q* − q) − kd q̇, ±τ_max)`, and no torque that accelerates a joint already faster
/// than `v_max`.
#[inline]
pub fn pd_torque(cfg: &RobotConfig, strength: f32, target: f32, q: f32, qd: f32) -> f32 {
    let tau = strength * (cfg.kp * (target - q) - cfg.kd * qd);
    let mut tau = tau.clamp(-cfg.effort_limit, cfg.effort_limit);
    if (qd > cfg.velocity_limit && tau > 0.0) || (qd < -cfg.velocity_limit && tau < 0.0) {
        tau = 0.0;
    }
    tau
}

/// Which part of the robot a body is (for contact classification).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Part {
    /// The base, or a hip (HAA child): contact here terminates an episode.
    Base,
    /// A thigh (HFE child) of leg `n`.
    Thigh(usize),
    /// A shank (KFE child) of leg `n`, including the foot.
    Shank(usize),
}

/// One table joint resolved in the model (f32, ready for the physics step).
#[derive(Debug, Clone, Copy)]
pub struct JointFrame {
    /// Parent body index.
    pub parent: usize,
    /// Child body index.
    pub child: usize,
    /// Rotation of the joint frame in the parent body frame.
    pub rot: glam::Quat,
    /// Position of the joint (and of the child body frame) in the parent body frame.
    pub pos: Vec3,
    /// Unit axis in the joint frame.
    pub axis: Vec3,
    /// Position limits.
    pub limits: [f32; 2],
}

/// Geometry of one ANYmal-like leg at q = 0, in the base frame, used by the analytic IK.
#[derive(Debug, Clone, Copy)]
pub struct LegGeometry {
    /// HAA joint position.
    pub haa: DVec3,
    /// HFE position minus HAA position.
    pub d1: DVec3,
    /// KFE position minus HFE position.
    pub d2: DVec3,
    /// Foot centre minus KFE position.
    pub d3: DVec3,
    /// Sign of the HAA axis along +x (±1).
    pub s_haa: f64,
    /// Sign of the HFE axis along +y (±1).
    pub s_hfe: f64,
    /// Sign of the KFE axis along +y (±1).
    pub s_kfe: f64,
    /// Knee branch: the sign of the knee's planar angle in the standing pose.
    pub knee_sign: f64,
}

/// A loaded quadruped: the collapsed URDF plus everything needed to instantiate it in a world.
/// Cheap to share (`Arc`) between many worlds.
#[derive(Clone)]
pub struct RobotModel {
    /// The collapsed URDF.
    pub urdf: UrdfModel,
    /// `joint_of[k]`: index into `urdf.joints` of table joint `k`.
    pub joint_of: [usize; NUM_JOINTS],
    /// Resolved table joints.
    pub joints: [JointFrame; NUM_JOINTS],
    /// Part of each body.
    pub parts: Vec<Part>,
    /// Foot: (body, centre in body frame, radius).
    pub feet: [(usize, DVec3, f64); NUM_LEGS],
    /// IK geometry per leg.
    pub legs: [LegGeometry; NUM_LEGS],
    pub(crate) template: UrdfRobot,
}

impl std::fmt::Debug for RobotModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RobotModel")
            .field("name", &self.urdf.name)
            .field("bodies", &self.urdf.bodies.len())
            .field("mass", &self.urdf.total_mass())
            .finish()
    }
}

impl RobotModel {
    /// The project's ANYmal D ([`ANYMAL_D_URDF`]).
    pub fn anymal_d() -> Arc<RobotModel> {
        let urdf = UrdfModel::from_str(
            ANYMAL_D_URDF,
            "assets/anymal_d/anymal_d.urdf",
            &LoadOptions::default(),
        )
        .expect("the bundled ANYmal-D URDF is valid");
        Arc::new(RobotModel::from_urdf(urdf).expect("the bundled ANYmal-D URDF is a quadruped"))
    }

    /// Escape hatch: the `rapier3d-urdf` template (bodies, colliders, impulse joints at q = 0, base at
    /// the origin) that every [`RobotWorld`](crate::world::RobotWorld) clones.
    pub fn rapier_template(&self) -> &UrdfRobot {
        &self.template
    }

    /// Load a quadruped URDF file (ANYmal B, C or D layout: joint names as in [`JOINT_NAMES`], feet as
    /// in [`FOOT_NAMES`]).
    pub fn from_file(
        path: impl AsRef<std::path::Path>,
        options: &LoadOptions,
    ) -> Result<RobotModel, SimError> {
        RobotModel::from_urdf(UrdfModel::from_file(path, options)?)
    }

    /// Resolve the joint table, feet and leg geometry in a collapsed URDF and build the rapier template.
    pub fn from_urdf(urdf: UrdfModel) -> Result<RobotModel, SimError> {
        let file = urdf.source.clone();
        let mut joint_of = [0usize; NUM_JOINTS];
        for (k, name) in JOINT_NAMES.iter().enumerate() {
            joint_of[k] = urdf
                .joint_index(name)
                .ok_or_else(|| SimError::MissingElement {
                    file: file.clone(),
                    kind: "joint",
                    name: name.to_string(),
                })?;
        }
        let joints: [JointFrame; NUM_JOINTS] = std::array::from_fn(|k| {
            let j = &urdf.joints[joint_of[k]];
            JointFrame {
                parent: j.parent,
                child: j.child,
                rot: j.origin.rot.as_quat(),
                pos: j.origin.pos.as_vec3(),
                axis: j.axis.as_vec3(),
                limits: [j.lower.max(-1e6) as f32, j.upper.min(1e6) as f32],
            }
        });
        let mut parts = vec![Part::Base; urdf.bodies.len()];
        for leg in 0..NUM_LEGS {
            let thigh = urdf.joints[joint_of[3 * leg + 1]].child;
            let shank = urdf.joints[joint_of[3 * leg + 2]].child;
            // Everything below the HFE is thigh, below the KFE shank (bodies are depth-first).
            for (b, part) in parts.iter_mut().enumerate() {
                if is_descendant(&urdf, b, thigh) {
                    *part = Part::Thigh(leg);
                }
            }
            for (b, part) in parts.iter_mut().enumerate() {
                if is_descendant(&urdf, b, shank) {
                    *part = Part::Shank(leg);
                }
            }
        }
        let mut feet = [(0usize, DVec3::ZERO, 0.0f64); NUM_LEGS];
        for (leg, name) in FOOT_NAMES.iter().enumerate() {
            let frame = urdf.frame(name).ok_or_else(|| SimError::MissingElement {
                file: file.clone(),
                kind: "link",
                name: name.to_string(),
            })?;
            // The foot sphere of that body nearest to the frame, else the frame origin.
            let sphere = urdf.bodies[frame.body]
                .collisions
                .iter()
                .filter_map(|c| match c.shape {
                    Shape::Sphere { radius } => Some((c.pose.pos, radius)),
                    _ => None,
                })
                .min_by(|a, b| {
                    let da = (a.0 - frame.pose.pos).length();
                    let db = (b.0 - frame.pose.pos).length();
                    da.total_cmp(&db)
                })
                .filter(|(c, r)| (*c - frame.pose.pos).length() <= 2.0 * r);
            let (centre, radius) = sphere.unwrap_or((frame.pose.pos, 0.0));
            feet[leg] = (frame.body, centre, radius);
        }
        let mut model = RobotModel {
            urdf,
            joint_of,
            joints,
            parts,
            feet,
            legs: [LegGeometry {
                haa: DVec3::ZERO,
                d1: DVec3::ZERO,
                d2: DVec3::ZERO,
                d3: DVec3::ZERO,
                s_haa: 1.0,
                s_hfe: 1.0,
                s_kfe: 1.0,
                knee_sign: 1.0,
            }; NUM_LEGS],
            template: UrdfRobot {
                links: Vec::new(),
                joints: Vec::new(),
            },
        };
        model.legs = model.leg_geometry(&RobotConfig::default().default_pose)?;
        model.template = model.build_template();
        Ok(model)
    }

    fn build_template(&self) -> UrdfRobot {
        let options = UrdfLoaderOptions {
            create_colliders_from_collision_shapes: true,
            create_colliders_from_visual_shapes: false,
            apply_imported_mass_props: true,
            enable_joint_collisions: false,
            make_roots_fixed: false,
            squeeze_empty_fixed_links: false,
            collider_blueprint: ColliderBuilder::default()
                .density(0.0)
                .friction(1.0)
                .collision_groups(InteractionGroups::new(
                    ROBOT_GROUP,
                    GROUND_GROUP,
                    InteractionTestMode::And,
                )),
            rigid_body_blueprint: RigidBodyBuilder::dynamic().can_sleep(false),
            ..UrdfLoaderOptions::default()
        };
        let mut robot = UrdfRobot::from_robot(
            &self.urdf.to_urdf_robot(),
            options,
            std::path::Path::new("."),
        );
        // Cylinders become capsules of the same radius and overall length (a ball where the cylinder is
        // shorter than it is wide), as legged_gym's `replace_cylinder_with_capsule`: parry's ball and
        // capsule contacts with heightfield triangles are far cheaper than the cylinder's support-map
        // (GJK) path; with cylinders an env step costs ~18% more instructions (callgrind).
        for link in &mut robot.links {
            for co in &mut link.colliders {
                let c = &mut co.collider;
                if let Some(cyl) = c.shape().as_cylinder() {
                    let (h, r) = (cyl.half_height, cyl.radius);
                    let shape = if h > r {
                        SharedShape::capsule_y(h - r, r)
                    } else {
                        SharedShape::ball(r)
                    };
                    c.set_shape(shape);
                }
            }
        }
        // A revolute limit at or beyond ±π can never bind (rapier measures the angle in (−π, π]), but its
        // constraint row would still be built and solved every substep: drop it (ANYmal's HFE and KFE
        // limits are ±3π).
        for j in &mut robot.joints {
            let unbounded = j
                .joint
                .limits(JointAxis::AngX)
                .is_some_and(|l| l.min <= -std::f32::consts::PI && l.max >= std::f32::consts::PI);
            if unbounded && j.joint.limit_axes.contains(JointAxesMask::ANG_X) {
                j.joint.limit_axes.remove(JointAxesMask::ANG_X);
            }
        }
        robot
    }

    /// Joint positions in URDF joint order from table order.
    fn urdf_q(&self, q: &[f32; NUM_JOINTS]) -> Vec<f64> {
        let mut out = vec![0.0; self.urdf.joints.len()];
        for k in 0..NUM_JOINTS {
            out[self.joint_of[k]] = q[k] as f64;
        }
        out
    }

    /// Body poses in the base frame for table-order joint positions.
    pub fn body_poses(&self, q: &[f32; NUM_JOINTS]) -> Vec<crate::urdf::Iso> {
        self.urdf.body_poses(&self.urdf_q(q))
    }

    /// Forward kinematics: foot centres in the base frame for table-order joint positions.
    pub fn foot_positions_fk(&self, q: &[f32; NUM_JOINTS]) -> [DVec3; NUM_LEGS] {
        let poses = self.body_poses(q);
        std::array::from_fn(|leg| {
            let (b, c, _) = self.feet[leg];
            poses[b].point(c)
        })
    }

    /// Foot sphere radius of leg `leg` (0 if the foot has no sphere).
    pub fn foot_radius(&self, leg: usize) -> f64 {
        self.feet[leg].2
    }

    fn leg_geometry(&self, stand: &[f32; NUM_JOINTS]) -> Result<[LegGeometry; NUM_LEGS], SimError> {
        let poses = self.body_poses(&[0.0; NUM_JOINTS]);
        let mut out = [self.legs[0]; NUM_LEGS];
        let feet = self.foot_positions_fk(&[0.0; NUM_JOINTS]);
        for leg in 0..NUM_LEGS {
            let bad = |reason: String| SimError::LegGeometry {
                file: self.urdf.source.clone(),
                leg: LEG_NAMES[leg],
                reason,
            };
            let mut pos = [DVec3::ZERO; 3];
            let mut axis = [DVec3::ZERO; 3];
            for i in 0..3 {
                let j = &self.urdf.joints[self.joint_of[3 * leg + i]];
                let frame = poses[j.parent].mul(&j.origin);
                pos[i] = frame.pos;
                axis[i] = frame.rot * j.axis;
            }
            let sign = |a: DVec3, along: DVec3, name: &str| {
                let d = a.dot(along);
                if (d.abs() - 1.0).abs() > 1e-6 {
                    Err(bad(format!(
                        "{name} axis {a:?} is not along {along:?} at q = 0"
                    )))
                } else {
                    Ok(d.signum())
                }
            };
            let s_haa = sign(axis[0], DVec3::X, "HAA")?;
            let s_hfe = sign(axis[1], DVec3::Y, "HFE")?;
            let s_kfe = sign(axis[2], DVec3::Y, "KFE")?;
            let mut g = LegGeometry {
                haa: pos[0],
                d1: pos[1] - pos[0],
                d2: pos[2] - pos[1],
                d3: feet[leg] - pos[2],
                s_haa,
                s_hfe,
                s_kfe,
                knee_sign: 1.0,
            };
            // Knee branch from the standing pose.
            let gamma = s_kfe * stand[3 * leg + 2] as f64;
            // Planar angle between the thigh and shank vectors, in w = z + i x convention.
            let w2 = (g.d2.z, g.d2.x);
            let w3 = (g.d3.z, g.d3.x);
            let rel = wrap(gamma + w3.1.atan2(w3.0) - w2.1.atan2(w2.0));
            g.knee_sign = if rel >= 0.0 { 1.0 } else { -1.0 };
            out[leg] = g;
        }
        Ok(out)
    }

    /// Analytic inverse kinematics of one leg: joint angles (HAA, HFE, KFE) that put the foot centre at
    /// `foot` (base frame). Unreachable targets are projected onto the workspace boundary.
    pub fn leg_ik(&self, leg: usize, foot: DVec3) -> [f64; 3] {
        let g = &self.legs[leg];
        let r = foot - g.haa;
        let ly = g.d1.y + g.d2.y + g.d3.y;
        // HAA: rotate about x so that the lateral offset matches, leg below the hip.
        let rho = (r.y * r.y + r.z * r.z).sqrt().max(ly.abs() + 1e-9);
        let phi = r.z.atan2(r.y);
        let theta = phi + (ly / rho).clamp(-1.0, 1.0).acos();
        let (s, c) = theta.sin_cos();
        let vx = r.x;
        let vz = -r.y * s + r.z * c;
        // Sagittal plane, w = z + i x; rotation about +y by β multiplies by e^{iβ}.
        let wz = vz - g.d1.z;
        let wx = vx - g.d1.x;
        let l2 = (g.d2.x * g.d2.x + g.d2.z * g.d2.z).sqrt();
        let l3 = (g.d3.x * g.d3.x + g.d3.z * g.d3.z).sqrt();
        let a2 = g.d2.x.atan2(g.d2.z);
        let a3 = g.d3.x.atan2(g.d3.z);
        let dist2 = wz * wz + wx * wx;
        let cos_k = ((dist2 - l2 * l2 - l3 * l3) / (2.0 * l2 * l3)).clamp(-1.0, 1.0);
        let rel = g.knee_sign * cos_k.acos();
        let gamma = rel - a3 + a2;
        // w2 + e^{iγ} w3, then β = arg(w) − arg(that).
        let (w3z, w3x) = (g.d3.z, g.d3.x);
        let (cg, sg) = (gamma.cos(), gamma.sin());
        let tz = g.d2.z + (w3z * cg - w3x * sg);
        let tx = g.d2.x + (w3z * sg + w3x * cg);
        let beta = wrap(wx.atan2(wz) - tx.atan2(tz));
        [wrap(theta) * g.s_haa, beta * g.s_hfe, wrap(gamma) * g.s_kfe]
    }
}

fn wrap(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut a = a % two_pi;
    if a > std::f64::consts::PI {
        a -= two_pi;
    } else if a < -std::f64::consts::PI {
        a += two_pi;
    }
    a
}

fn is_descendant(urdf: &UrdfModel, body: usize, ancestor: usize) -> bool {
    let mut b = body;
    loop {
        if b == ancestor {
            return true;
        }
        if b == 0 {
            return false;
        }
        b = urdf.joints[b - 1].parent;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Foot centres of the bundled ANYmal D, computed by hand from the joint origins in
    /// `assets/anymal_d/anymal_d.urdf` (all link frames parallel to the base at q = 0):
    /// `foot = HAA (±0.304, ±0.109, 0) + HFE offset (±0.069, ±0.006, 0) + Ry(q_hfe) (0, ±0.1805, −0.285) +
    /// Ry(q_hfe + q_kfe) (±0.1, ±0.014108847, −0.362076803)`, where
    /// `Ry(θ)(x, z) = (x cos θ + z sin θ, −x sin θ + z cos θ)`.
    #[test]
    fn forward_kinematics_golden() {
        let m = RobotModel::anymal_d();
        let q0 = m.foot_positions_fk(&[0.0; NUM_JOINTS]);
        let sx = [1.0, 1.0, -1.0, -1.0];
        let sy = [1.0, -1.0, 1.0, -1.0];
        for leg in 0..4 {
            // q = 0: 0.304 + 0.069 + 0.1 = 0.473; 0.109 + 0.006 + 0.1805 + 0.014108847 = 0.309608847;
            // −0.285 − 0.362076803 = −0.647076803.
            let e = DVec3::new(0.473 * sx[leg], 0.309608847 * sy[leg], -0.647076803);
            assert!(
                (q0[leg] - e).length() < 1e-6,
                "leg {leg}: {:?} vs {e:?}",
                q0[leg]
            );
        }
        // Standing pose: HFE ±0.4, KFE ∓0.8: x = 0.373 − 0.285 sin 0.4 + 0.1 cos 0.4 + 0.362076803 sin 0.4
        // = 0.495121220; z = −0.285 cos 0.4 + 0.1 sin 0.4 − 0.362076803 cos 0.4 = −0.557055369.
        let stand = m.foot_positions_fk(&RobotConfig::default().default_pose);
        for leg in 0..4 {
            let e = DVec3::new(0.495121220 * sx[leg], 0.309608847 * sy[leg], -0.557055369);
            assert!(
                (stand[leg] - e).length() < 1e-6,
                "leg {leg}: {:?} vs {e:?}",
                stand[leg]
            );
        }
        assert!(
            (m.urdf.total_mass() - 51.539).abs() < 0.01,
            "{}",
            m.urdf.total_mass()
        );
        assert!((m.foot_radius(0) - 0.031455).abs() < 1e-9);
    }

    #[test]
    fn leg_ik_inverts_forward_kinematics() {
        let m = RobotModel::anymal_d();
        let base = RobotConfig::default().default_pose;
        for t in 0..50 {
            let mut q = base;
            for k in 0..NUM_JOINTS {
                // Deterministic spread of ±0.3 rad around the standing pose.
                q[k] += 0.3 * ((t * 13 + k * 7) as f32 * 0.37).sin();
            }
            let feet = m.foot_positions_fk(&q);
            for leg in 0..4 {
                let sol = m.leg_ik(leg, feet[leg]);
                for j in 0..3 {
                    let err = (sol[j] - q[3 * leg + j] as f64).abs();
                    assert!(
                        err < 1e-4,
                        "t {t} leg {leg} joint {j}: {sol:?} vs {:?}",
                        &q[3 * leg..3 * leg + 3]
                    );
                }
            }
        }
    }

    #[test]
    fn missing_joint_is_reported() {
        let text = r#"<robot name="r"><link name="base"><inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link></robot>"#;
        let urdf = UrdfModel::from_str(text, "tiny.urdf", &LoadOptions::default()).unwrap();
        let e = RobotModel::from_urdf(urdf).unwrap_err();
        assert!(
            e.to_string().contains("LF_HAA") && e.to_string().contains("tiny.urdf"),
            "{e}"
        );
    }

    #[test]
    fn pd_clamps_effort_and_speed() {
        let c = RobotConfig::default();
        assert_eq!(pd_torque(&c, 1.0, 0.1, 0.0, 0.0), 8.0);
        assert_eq!(pd_torque(&c, 1.0, 10.0, 0.0, 0.0), 80.0);
        assert_eq!(pd_torque(&c, 1.0, 1.0, 0.0, 9.0), 0.0);
        assert!(pd_torque(&c, 1.0, -1.0, 0.0, 9.0) < 0.0);
        assert_eq!(pd_torque(&c, 0.5, 0.1, 0.0, 0.0), 4.0);
    }

    /// The rapier template: cylinders became capsules (shank, same length and radius) or balls (knee,
    /// shorter than wide), the other shapes are untouched, and only the limits that can bind (HAA,
    /// within ±π) are kept.
    #[test]
    fn template_uses_cheap_shapes_and_binding_limits() {
        let m = RobotModel::anymal_d();
        let t = m.rapier_template();
        let shapes: Vec<_> = t
            .links
            .iter()
            .flat_map(|l| l.colliders.iter().map(|c| c.collider.shape()))
            .collect();
        assert_eq!(shapes.len(), 17);
        assert!(shapes.iter().all(|s| s.as_cylinder().is_none()));
        let capsules: Vec<_> = shapes.iter().filter_map(|s| s.as_capsule()).collect();
        assert_eq!(capsules.len(), 4);
        for c in capsules {
            assert!((c.radius - 0.0175).abs() < 1e-6);
            assert!((c.height() + 2.0 * c.radius - 0.33572).abs() < 1e-5);
        }
        let balls = shapes.iter().filter_map(|s| s.as_ball()).count();
        assert_eq!(balls, 8, "4 feet + 4 knees");
        assert_eq!(shapes.iter().filter(|s| s.as_cuboid().is_some()).count(), 5);
        let limited: Vec<usize> = t
            .joints
            .iter()
            .filter(|j| j.joint.limit_axes.contains(JointAxesMask::ANG_X))
            .map(|j| j.link2)
            .collect();
        let haa: Vec<usize> = (0..NUM_LEGS).map(|l| m.joints[3 * l].child).collect();
        assert_eq!(limited, haa);
    }
}
