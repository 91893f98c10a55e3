//! URDF loading: parse with `urdf-rs` (re-exported by `rapier3d-urdf`), validate, and collapse every
//! fixed joint into its parent so that one rigid body remains per moving joint.
//!
//! The result, [`UrdfModel`], is plain data (f64, glam): bodies with composed mass, centre of mass and
//! inertia, primitive collision shapes, revolute joints with their limits, and the pose of every
//! original link frame inside its body (e.g. `LF_FOOT`). Visual elements and mesh collisions are skipped
//! (`package://` meshes are not resolved); only box, cylinder, capsule and sphere collisions are kept.
//! The rapier bodies are built from the collapsed model by `rapier3d-urdf` (see [`crate::robot`]).

use std::collections::HashMap;
use std::path::Path;

use glam::{DMat3, DQuat, DVec3, EulerRot};
use rapier3d_urdf::urdf_rs;

use crate::error::SimError;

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

/// Options of [`UrdfModel::from_str`].
#[derive(Debug, Clone, Default)]
pub struct LoadOptions {
    /// Links to drop together with their whole subtree (e.g. `inspection_payload_mount`).
    pub exclude_links: Vec<String>,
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

fn finite3(v: &[f64; 3]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// The pose of a URDF `<origin>`, or the error naming the element and field when it is not finite.
fn origin_pose(
    file: &str,
    element: &str,
    field: &'static str,
    o: &urdf_rs::Pose,
) -> Result<Iso, SimError> {
    if !finite3(&o.xyz.0) || !finite3(&o.rpy.0) {
        return Err(SimError::NonFinite {
            file: file.into(),
            element: element.into(),
            field,
        });
    }
    Ok(Iso::from_xyz_rpy(o.xyz.0, o.rpy.0))
}

fn check_inertia(file: &str, link: &str, i: &urdf_rs::Inertia) -> Result<DMat3, SimError> {
    let vals = [i.ixx, i.ixy, i.ixz, i.iyy, i.iyz, i.izz];
    let bad = |reason: String| SimError::InvalidInertia {
        file: file.into(),
        link: link.into(),
        reason,
    };
    if vals.iter().any(|v| !v.is_finite()) {
        return Err(bad(format!("non-finite entry in {vals:?}")));
    }
    let m = DMat3::from_cols_array(&[
        i.ixx, i.ixy, i.ixz, i.ixy, i.iyy, i.iyz, i.ixz, i.iyz, i.izz,
    ]);
    let scale = i.ixx.abs().max(i.iyy.abs()).max(i.izz.abs()).max(1e-30);
    let tol = 1e-9 * scale;
    if i.ixx < -tol || i.iyy < -tol || i.izz < -tol {
        return Err(bad(format!(
            "negative diagonal ({}, {}, {})",
            i.ixx, i.iyy, i.izz
        )));
    }
    let minors = [
        i.ixx * i.iyy - i.ixy * i.ixy,
        i.iyy * i.izz - i.iyz * i.iyz,
        i.ixx * i.izz - i.ixz * i.ixz,
    ];
    if minors.iter().any(|&d| d < -tol * scale) || m.determinant() < -tol * scale * scale {
        return Err(bad("not positive semi-definite".into()));
    }
    let (a, b, c) = (i.ixx, i.iyy, i.izz);
    if a + b < c - tol || b + c < a - tol || a + c < b - tol {
        return Err(bad(format!(
            "violates the triangle inequality ({a}, {b}, {c})"
        )));
    }
    Ok(m)
}

/// Skew-free parallel-axis term `m (|d|² E − d dᵀ)`.
fn parallel_axis(m: f64, d: DVec3) -> DMat3 {
    DMat3::from_diagonal(DVec3::splat(m * d.length_squared()))
        - m * DMat3::from_cols(d * d.x, d * d.y, d * d.z)
}

impl UrdfModel {
    /// Read and collapse a URDF file.
    pub fn from_file(path: impl AsRef<Path>, options: &LoadOptions) -> Result<UrdfModel, SimError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| SimError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        UrdfModel::from_str(&text, &path.display().to_string(), options)
    }

    /// Parse and collapse URDF text; `source` names it in errors.
    pub fn from_str(
        text: &str,
        source: &str,
        options: &LoadOptions,
    ) -> Result<UrdfModel, SimError> {
        let file = source.to_string();
        let robot = urdf_rs::read_from_string(text).map_err(|e| SimError::UrdfXml {
            file: file.clone(),
            message: e.to_string(),
        })?;
        Self::from_robot(&robot, source, options)
    }

    /// Collapse an already parsed `urdf_rs::Robot`.
    pub fn from_robot(
        robot: &urdf_rs::Robot,
        source: &str,
        options: &LoadOptions,
    ) -> Result<UrdfModel, SimError> {
        let file = source.to_string();
        let mut index = HashMap::new();
        for (i, l) in robot.links.iter().enumerate() {
            if index.insert(l.name.as_str(), i).is_some() {
                return Err(SimError::DuplicateLink {
                    file,
                    link: l.name.clone(),
                });
            }
        }
        let n = robot.links.len();
        if n == 0 {
            return Err(SimError::UrdfXml {
                file,
                message: "no <link> elements".into(),
            });
        }
        let mut parent_joint: Vec<Option<usize>> = vec![None; n];
        let mut children: Vec<Vec<usize>> = vec![Vec::new(); n];
        for (j, joint) in robot.joints.iter().enumerate() {
            let lookup = |name: &str| {
                index
                    .get(name)
                    .copied()
                    .ok_or_else(|| SimError::UnknownLink {
                        file: file.clone(),
                        joint: joint.name.clone(),
                        link: name.to_string(),
                    })
            };
            let p = lookup(&joint.parent.link)?;
            let c = lookup(&joint.child.link)?;
            if parent_joint[c].is_some() || p == c {
                return Err(SimError::Cycle {
                    file,
                    link: joint.child.link.clone(),
                });
            }
            parent_joint[c] = Some(j);
            children[p].push(j);
        }
        let roots: Vec<usize> = (0..n).filter(|&i| parent_joint[i].is_none()).collect();
        match roots.len() {
            0 => {
                return Err(SimError::Cycle {
                    file,
                    link: robot.links[0].name.clone(),
                });
            }
            1 => {}
            _ => {
                return Err(SimError::MultipleRoots {
                    file,
                    roots: roots.iter().map(|&i| robot.links[i].name.clone()).collect(),
                });
            }
        }
        let root = roots[0];
        // Every link must be reachable from the root; unreachable ones sit on a cycle.
        let mut reach = vec![false; n];
        let mut stack = vec![root];
        while let Some(l) = stack.pop() {
            reach[l] = true;
            for &j in &children[l] {
                stack.push(index[robot.joints[j].child.link.as_str()]);
            }
        }
        if let Some(l) = (0..n).find(|&l| !reach[l]) {
            return Err(SimError::Cycle {
                file,
                link: robot.links[l].name.clone(),
            });
        }

        let mut model = UrdfModel {
            name: robot.name.clone(),
            source: file.clone(),
            bodies: Vec::new(),
            joints: Vec::new(),
            frames: Vec::new(),
            skipped_meshes: 0,
        };
        // Accumulators per body: mass, first moment, inertia about the body origin.
        let mut acc: Vec<(f64, DVec3, DMat3)> = Vec::new();
        // Depth-first: (link, body, pose of link in body).
        let mut stack = vec![(root, usize::MAX, Iso::IDENTITY, None::<usize>)];
        while let Some((l, parent_body, pose_in_parent, via)) = stack.pop() {
            let link = &robot.links[l];
            if options.exclude_links.iter().any(|e| e == &link.name) {
                continue;
            }
            let (body, pose) = match via {
                Some(j) if robot.joints[j].joint_type != urdf_rs::JointType::Fixed => {
                    let joint = &robot.joints[j];
                    let b = model.bodies.len();
                    let (lower, upper) = match joint.joint_type {
                        urdf_rs::JointType::Revolute => {
                            let lim = &joint.limit;
                            if lim.lower == 0.0
                                && lim.upper == 0.0
                                && lim.effort == 0.0
                                && lim.velocity == 0.0
                            {
                                return Err(SimError::RevoluteWithoutLimits {
                                    file,
                                    joint: joint.name.clone(),
                                });
                            }
                            if !(lim.lower.is_finite() && lim.upper.is_finite())
                                || lim.lower > lim.upper
                            {
                                return Err(SimError::RevoluteWithoutLimits {
                                    file,
                                    joint: joint.name.clone(),
                                });
                            }
                            (lim.lower, lim.upper)
                        }
                        urdf_rs::JointType::Continuous => (f64::NEG_INFINITY, f64::INFINITY),
                        ref other => {
                            return Err(SimError::UnsupportedJoint {
                                file,
                                joint: joint.name.clone(),
                                kind: format!("{other:?}").to_lowercase(),
                            });
                        }
                    };
                    let axis = DVec3::from_array(joint.axis.xyz.0);
                    if !axis.is_finite() || axis.length() < 1e-9 {
                        return Err(SimError::InvalidAxis {
                            file,
                            joint: joint.name.clone(),
                            axis: joint.axis.xyz.0,
                        });
                    }
                    model.joints.push(Joint {
                        name: joint.name.clone(),
                        parent: parent_body,
                        child: b,
                        origin: pose_in_parent,
                        axis: axis.normalize(),
                        lower,
                        upper,
                        effort: joint.limit.effort,
                        velocity: joint.limit.velocity,
                    });
                    model.bodies.push(Body {
                        name: link.name.clone(),
                        mass: 0.0,
                        com: DVec3::ZERO,
                        inertia: DMat3::ZERO,
                        collisions: Vec::new(),
                    });
                    acc.push((0.0, DVec3::ZERO, DMat3::ZERO));
                    (b, Iso::IDENTITY)
                }
                Some(_) => (parent_body, pose_in_parent),
                None => {
                    model.bodies.push(Body {
                        name: link.name.clone(),
                        mass: 0.0,
                        com: DVec3::ZERO,
                        inertia: DMat3::ZERO,
                        collisions: Vec::new(),
                    });
                    acc.push((0.0, DVec3::ZERO, DMat3::ZERO));
                    (0, Iso::IDENTITY)
                }
            };
            let frame = model.frames.len();
            model.frames.push(Frame {
                name: link.name.clone(),
                body,
                pose,
            });

            // Inertial.
            let inertial = &link.inertial;
            let mass = inertial.mass.value;
            let i = &inertial.inertia;
            let zero_inertia = [i.ixx, i.ixy, i.ixz, i.iyy, i.iyz, i.izz]
                .iter()
                .all(|v| *v == 0.0);
            if !mass.is_finite() || mass < 0.0 || (mass == 0.0 && !zero_inertia) {
                return Err(SimError::NonPositiveMass {
                    file,
                    link: link.name.clone(),
                    mass,
                });
            }
            if mass > 0.0 {
                let local = check_inertia(&file, &link.name, i)?;
                let ipose = pose.mul(&origin_pose(
                    &file,
                    &link.name,
                    "inertial origin",
                    &inertial.origin,
                )?);
                let r = DMat3::from_quat(ipose.rot);
                let c = ipose.pos;
                let a = &mut acc[body];
                a.0 += mass;
                a.1 += mass * c;
                a.2 += r * local * r.transpose() + parallel_axis(mass, c);
            }
            // Collisions.
            for co in &link.collision {
                let local_pose = origin_pose(&file, &link.name, "collision origin", &co.origin)?;
                let shape = match &co.geometry {
                    urdf_rs::Geometry::Box { size } => Shape::Box {
                        half: DVec3::from_array(size.0) * 0.5,
                    },
                    urdf_rs::Geometry::Cylinder { radius, length } => Shape::Cylinder {
                        radius: *radius,
                        length: *length,
                    },
                    urdf_rs::Geometry::Capsule { radius, length } => Shape::Capsule {
                        radius: *radius,
                        length: *length,
                    },
                    urdf_rs::Geometry::Sphere { radius } => Shape::Sphere { radius: *radius },
                    urdf_rs::Geometry::Mesh { .. } => {
                        model.skipped_meshes += 1;
                        continue;
                    }
                };
                let dims_ok = match shape {
                    Shape::Box { half } => half.is_finite() && half.min_element() >= 0.0,
                    Shape::Cylinder { radius, length } | Shape::Capsule { radius, length } => {
                        radius.is_finite() && length.is_finite() && radius > 0.0 && length >= 0.0
                    }
                    Shape::Sphere { radius } => radius.is_finite() && radius > 0.0,
                };
                if !dims_ok {
                    return Err(SimError::NonFinite {
                        file,
                        element: link.name.clone(),
                        field: "collision geometry size",
                    });
                }
                if matches!(shape, Shape::Box { half } if half == DVec3::ZERO) {
                    continue;
                }
                let pose = pose.mul(&local_pose);
                model.bodies[body]
                    .collisions
                    .push(Collision { shape, pose, frame });
            }
            // Children, pushed in reverse so that they are visited in file order.
            for &j in children[l].iter().rev() {
                let joint = &robot.joints[j];
                let child_pose = pose.mul(&origin_pose(
                    &file,
                    &joint.name,
                    "joint origin",
                    &joint.origin,
                )?);
                stack.push((index[joint.child.link.as_str()], body, child_pose, Some(j)));
            }
        }
        for (b, (m, first, i_origin)) in acc.into_iter().enumerate() {
            let body = &mut model.bodies[b];
            if m <= 0.0 {
                return Err(SimError::NonPositiveMass {
                    file,
                    link: body.name.clone(),
                    mass: m,
                });
            }
            body.mass = m;
            body.com = first / m;
            body.inertia = i_origin - parallel_axis(m, body.com);
        }
        Ok(model)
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

    /// The collapsed model as a `urdf_rs::Robot` (one link per body, one joint per revolute joint), the
    /// input of `rapier3d-urdf`.
    pub fn to_urdf_robot(&self) -> urdf_rs::Robot {
        let pose = |iso: &Iso| {
            let (xyz, rpy) = iso.to_xyz_rpy();
            urdf_rs::Pose {
                xyz: urdf_rs::Vec3(xyz),
                rpy: urdf_rs::Vec3(rpy),
            }
        };
        let links = self
            .bodies
            .iter()
            .map(|b| {
                let c = b.inertia;
                urdf_rs::Link {
                    name: b.name.clone(),
                    inertial: urdf_rs::Inertial {
                        origin: pose(&Iso {
                            rot: DQuat::IDENTITY,
                            pos: b.com,
                        }),
                        mass: urdf_rs::Mass { value: b.mass },
                        inertia: urdf_rs::Inertia {
                            ixx: c.x_axis.x,
                            ixy: c.y_axis.x,
                            ixz: c.z_axis.x,
                            iyy: c.y_axis.y,
                            iyz: c.z_axis.y,
                            izz: c.z_axis.z,
                        },
                    },
                    visual: Vec::new(),
                    collision: b
                        .collisions
                        .iter()
                        .map(|co| urdf_rs::Collision {
                            name: None,
                            origin: pose(&co.pose),
                            geometry: match co.shape {
                                Shape::Box { half } => urdf_rs::Geometry::Box {
                                    size: urdf_rs::Vec3((half * 2.0).to_array()),
                                },
                                Shape::Cylinder { radius, length } => {
                                    urdf_rs::Geometry::Cylinder { radius, length }
                                }
                                Shape::Capsule { radius, length } => {
                                    urdf_rs::Geometry::Capsule { radius, length }
                                }
                                Shape::Sphere { radius } => urdf_rs::Geometry::Sphere { radius },
                            },
                        })
                        .collect(),
                }
            })
            .collect();
        let joints = self
            .joints
            .iter()
            .map(|j| urdf_rs::Joint {
                name: j.name.clone(),
                joint_type: if j.lower.is_finite() {
                    urdf_rs::JointType::Revolute
                } else {
                    urdf_rs::JointType::Continuous
                },
                origin: pose(&j.origin),
                parent: urdf_rs::LinkName {
                    link: self.bodies[j.parent].name.clone(),
                },
                child: urdf_rs::LinkName {
                    link: self.bodies[j.child].name.clone(),
                },
                axis: urdf_rs::Axis {
                    xyz: urdf_rs::Vec3(j.axis.to_array()),
                },
                limit: urdf_rs::JointLimit {
                    lower: if j.lower.is_finite() { j.lower } else { 0.0 },
                    upper: if j.upper.is_finite() { j.upper } else { 0.0 },
                    effort: j.effort,
                    velocity: j.velocity,
                },
                calibration: None,
                dynamics: None,
                mimic: None,
                safety_controller: None,
            })
            .collect();
        urdf_rs::Robot {
            name: self.name.clone(),
            links,
            joints,
            materials: Vec::new(),
        }
    }

    /// Write the collapsed model as URDF text, keeping the named massless frames (e.g. feet) as
    /// empty links on fixed joints.
    pub fn to_urdf_string(&self, keep_frames: &[&str]) -> String {
        use std::fmt::Write;
        let f = |x: f64| {
            let s = format!("{x:.9}");
            let s = s.trim_end_matches('0').trim_end_matches('.').to_string();
            if s == "-0" { "0".to_string() } else { s }
        };
        let v3 = |v: [f64; 3]| format!("{} {} {}", f(v[0]), f(v[1]), f(v[2]));
        let origin = |iso: &Iso| {
            let (xyz, rpy) = iso.to_xyz_rpy();
            format!("<origin xyz=\"{}\" rpy=\"{}\"/>", v3(xyz), v3(rpy))
        };
        let mut s = String::new();
        let _ = writeln!(s, "<?xml version=\"1.0\"?>\n<robot name=\"{}\">", self.name);
        for b in &self.bodies {
            let i = b.inertia;
            let _ = writeln!(s, "  <link name=\"{}\">", b.name);
            let _ = writeln!(
                s,
                "    <inertial>\n      {}\n      <mass value=\"{}\"/>\n      <inertia ixx=\"{}\" ixy=\"{}\" ixz=\"{}\" iyy=\"{}\" iyz=\"{}\" izz=\"{}\"/>\n    </inertial>",
                origin(&Iso {
                    rot: DQuat::IDENTITY,
                    pos: b.com
                }),
                f(b.mass),
                f(i.x_axis.x),
                f(i.y_axis.x),
                f(i.z_axis.x),
                f(i.y_axis.y),
                f(i.z_axis.y),
                f(i.z_axis.z)
            );
            for co in &b.collisions {
                let g = match co.shape {
                    Shape::Box { half } => {
                        format!("<box size=\"{}\"/>", v3((half * 2.0).to_array()))
                    }
                    Shape::Cylinder { radius, length } => {
                        format!(
                            "<cylinder radius=\"{}\" length=\"{}\"/>",
                            f(radius),
                            f(length)
                        )
                    }
                    Shape::Capsule { radius, length } => {
                        format!(
                            "<capsule radius=\"{}\" length=\"{}\"/>",
                            f(radius),
                            f(length)
                        )
                    }
                    Shape::Sphere { radius } => format!("<sphere radius=\"{}\"/>", f(radius)),
                };
                let _ = writeln!(
                    s,
                    "    <collision>\n      {}\n      <geometry>{g}</geometry>\n    </collision>",
                    origin(&co.pose)
                );
            }
            let _ = writeln!(s, "  </link>");
        }
        for j in &self.joints {
            let kind = if j.lower.is_finite() {
                "revolute"
            } else {
                "continuous"
            };
            let _ = writeln!(
                s,
                "  <joint name=\"{}\" type=\"{kind}\">\n    <parent link=\"{}\"/>\n    <child link=\"{}\"/>\n    {}\n    <axis xyz=\"{}\"/>\n    <limit lower=\"{}\" upper=\"{}\" effort=\"{}\" velocity=\"{}\"/>\n  </joint>",
                j.name,
                self.bodies[j.parent].name,
                self.bodies[j.child].name,
                origin(&j.origin),
                v3(j.axis.to_array()),
                f(if j.lower.is_finite() { j.lower } else { 0.0 }),
                f(if j.upper.is_finite() { j.upper } else { 0.0 }),
                f(j.effort),
                f(j.velocity)
            );
        }
        for name in keep_frames {
            if let Some(fr) = self.frame(name) {
                let _ = writeln!(
                    s,
                    "  <link name=\"{name}\"/>\n  <joint name=\"{}_{name}\" type=\"fixed\">\n    <parent link=\"{}\"/>\n    <child link=\"{name}\"/>\n    {}\n  </joint>",
                    self.bodies[fr.body].name,
                    self.bodies[fr.body].name,
                    origin(&fr.pose)
                );
            }
        }
        s.push_str("</robot>\n");
        s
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
