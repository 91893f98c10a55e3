//! Stage 3: collapse every fixed joint into its parent, so that one rigid body remains per moving
//! joint: masses add, centres of mass average, inertias move to the body origin (parallel axes) and
//! back to the composed centre of mass; collisions and link frames are re-expressed in the body frame.

use glam::{DMat3, DVec3};
use rapier3d_urdf::urdf_rs;

use super::validate::{self, Validated};
use super::{Body, Collision, Frame, Iso, Joint, UrdfModel};
use crate::error::SimError;

/// Skew-free parallel-axis term `m (|d|² E − d dᵀ)`.
fn parallel_axis(m: f64, d: DVec3) -> DMat3 {
    DMat3::from_diagonal(DVec3::splat(m * d.length_squared()))
        - m * DMat3::from_cols(d * d.x, d * d.y, d * d.z)
}

/// The collapsed model of a validated robot.
pub(super) fn collapse(
    robot: &urdf_rs::Robot,
    v: &Validated,
    file: &str,
) -> Result<UrdfModel, SimError> {
    let mut model = UrdfModel {
        name: robot.name.clone(),
        source: file.into(),
        bodies: Vec::new(),
        joints: Vec::new(),
        frames: Vec::new(),
        skipped_meshes: 0,
    };
    let new_body = |name: &str| Body {
        name: name.into(),
        mass: 0.0,
        com: DVec3::ZERO,
        inertia: DMat3::ZERO,
        collisions: Vec::new(),
    };
    // Per link: its body and its pose in that body (parents come before children in `order`).
    let mut placed: Vec<Option<(usize, Iso)>> = vec![None; robot.links.len()];
    // Per body: mass, first moment, inertia about the body origin.
    let mut acc: Vec<(f64, DVec3, DMat3)> = Vec::new();
    for &(l, via) in &v.order {
        let link = &robot.links[l];
        let (body, pose) = match via {
            None => {
                model.bodies.push(new_body(&link.name));
                acc.push((0.0, DVec3::ZERO, DMat3::ZERO));
                (0, Iso::IDENTITY)
            }
            Some(j) => {
                let jd = v.joints[j].as_ref().expect("validated joint");
                let (parent_body, parent_pose) =
                    placed[v.joint_parent[j]].expect("parent placed first");
                let pose_in_parent = parent_pose.mul(&jd.origin);
                match jd.limits {
                    None => (parent_body, pose_in_parent),
                    Some((lower, upper)) => {
                        let b = model.bodies.len();
                        model.joints.push(Joint {
                            name: robot.joints[j].name.clone(),
                            parent: parent_body,
                            child: b,
                            origin: pose_in_parent,
                            axis: jd.axis,
                            lower,
                            upper,
                            effort: jd.effort,
                            velocity: jd.velocity,
                        });
                        model.bodies.push(new_body(&link.name));
                        acc.push((0.0, DVec3::ZERO, DMat3::ZERO));
                        (b, Iso::IDENTITY)
                    }
                }
            }
        };
        placed[l] = Some((body, pose));
        let frame = model.frames.len();
        model.frames.push(Frame {
            name: link.name.clone(),
            body,
            pose,
        });
        let data = v.links[l].as_ref().expect("validated link");
        if let Some(inertial) = &data.inertial {
            let ipose = pose.mul(&inertial.origin);
            let r = DMat3::from_quat(ipose.rot);
            let c = ipose.pos;
            let a = &mut acc[body];
            a.0 += inertial.mass;
            a.1 += inertial.mass * c;
            a.2 += r * inertial.inertia * r.transpose() + parallel_axis(inertial.mass, c);
        }
        model.skipped_meshes += data.skipped_meshes;
        for &(shape, local) in &data.collisions {
            model.bodies[body].collisions.push(Collision {
                shape,
                pose: pose.mul(&local),
                frame,
            });
        }
    }
    for (body, (m, first, i_origin)) in model.bodies.iter_mut().zip(acc) {
        validate::check_body_mass(file, &body.name, m)?;
        body.mass = m;
        body.com = first / m;
        body.inertia = i_origin - parallel_axis(m, body.com);
    }
    Ok(model)
}
