//! Stage 4 (optional): the collapsed model back to URDF, as a `urdf_rs::Robot` for `rapier3d-urdf` or
//! as text for the bundled asset.

use glam::DQuat;
use rapier3d_urdf::urdf_rs;

use super::{Iso, Shape, UrdfModel};

impl UrdfModel {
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
