//! Stage 2: every check on the parsed robot, one function per check, producing plain validated data
//! for the collapse stage. Only links and joints that survive `LoadOptions::exclude_links` are checked,
//! so excluding a broken link (and its subtree) makes a file loadable.
//!
//! The thresholds are the constants below; the table in the [`crate::urdf`] module docs lists every
//! rejection and its message.

use std::collections::HashMap;

use glam::{DMat3, DVec3};
use rapier3d_urdf::urdf_rs;

use super::text::{ElementText, TextFacts};
use super::{Iso, LoadOptions, Shape};
use crate::error::SimError;

/// The smallest principal moment of a link's inertia must be at least this fraction of the largest
/// (a solid rod goes below it only when longer than 245 times its radius).
pub const INERTIA_MIN_RATIO: f64 = 1e-4;

/// ... and at least `mass × INERTIA_MIN_GYRATION²`: a radius of gyration of 1 mm about every axis
/// (a solid cylinder goes below it only when thinner than 1.41 mm in radius).
pub const INERTIA_MIN_GYRATION: f64 = 1e-3;

/// Principal moments `I1 ≤ I2 ≤ I3` must satisfy `I1 + I2 ≥ I3 − INERTIA_TRIANGLE_TOL × I3` (every
/// physical body satisfies `I1 + I2 ≥ I3`; the tolerance absorbs rounding in the file).
pub const INERTIA_TRIANGLE_TOL: f64 = 1e-6;

/// A link's validated `<inertial>`.
#[derive(Debug, Clone, Copy)]
pub(super) struct Inertial {
    pub mass: f64,
    /// Pose of the inertial frame in the link frame.
    pub origin: Iso,
    /// Inertia about the centre of mass, inertial-frame axes.
    pub inertia: DMat3,
}

/// A kept link, validated.
#[derive(Debug, Clone)]
pub(super) struct LinkData {
    /// `None` for a massless frame.
    pub inertial: Option<Inertial>,
    /// Primitive collisions in the link frame.
    pub collisions: Vec<(Shape, Iso)>,
    /// Mesh collisions skipped.
    pub skipped_meshes: usize,
}

/// A kept joint, validated.
#[derive(Debug, Clone, Copy)]
pub(super) struct JointData {
    /// Joint origin in the parent link frame.
    pub origin: Iso,
    /// `None` for a fixed joint; `Some((lower, upper))` for a revolute (finite) or continuous
    /// (infinite) one.
    pub limits: Option<(f64, f64)>,
    /// Unit axis (moving joints).
    pub axis: DVec3,
    pub effort: f64,
    pub velocity: f64,
}

/// The validated robot: the kept links in depth-first order (children in file order).
#[derive(Debug)]
pub(super) struct Validated {
    /// `(link, joint from its parent)` in depth-first order; the root first, with no joint.
    pub order: Vec<(usize, Option<usize>)>,
    /// Per link index; `None` for excluded ones.
    pub links: Vec<Option<LinkData>>,
    /// Per joint index; `None` for excluded ones.
    pub joints: Vec<Option<JointData>>,
    /// Parent link of every joint.
    pub joint_parent: Vec<usize>,
}

/// All checks, in order: names, tree, exclusions, then each kept link and joint.
pub(super) fn validate(
    robot: &urdf_rs::Robot,
    facts: Option<&TextFacts>,
    file: &str,
    options: &LoadOptions,
) -> Result<Validated, SimError> {
    check_names(robot, facts, file)?;
    let tree = link_tree(robot, file)?;
    check_exclusions(robot, &tree, file, options)?;
    let n = robot.links.len();
    let mut out = Validated {
        order: Vec::new(),
        links: vec![None; n],
        joints: vec![None; robot.joints.len()],
        joint_parent: tree.joint_parent.clone(),
    };
    let joint_text = |j: usize| {
        facts
            .filter(|f| f.joints.len() == robot.joints.len())
            .map(|f| &f.joints[j])
    };
    let mut stack = vec![(tree.root, None::<usize>)];
    while let Some((l, via)) = stack.pop() {
        let link = &robot.links[l];
        if options.exclude_links.contains(&link.name) {
            continue;
        }
        if let Some(j) = via {
            out.joints[j] = Some(check_joint(&robot.joints[j], joint_text(j), file)?);
        }
        out.links[l] = Some(check_link(link, file, options)?);
        out.order.push((l, via));
        for &j in tree.children[l].iter().rev() {
            stack.push((tree.joint_child[j], Some(j)));
        }
    }
    Ok(out)
}

/// "`<joint>` #3 (line 40)" or "`<joint>` #3".
fn occurrence(tag: &str, i: usize, text: Option<&ElementText>) -> String {
    match text {
        Some(t) => format!("<{tag}> #{} at line {}", i + 1, t.line),
        None => format!("<{tag}> #{}", i + 1),
    }
}

/// At least one link; link names unique; joint names unique.
fn check_names(
    robot: &urdf_rs::Robot,
    facts: Option<&TextFacts>,
    file: &str,
) -> Result<(), SimError> {
    if robot.links.is_empty() {
        return Err(SimError::UrdfXml {
            file: file.into(),
            message: "no <link> elements".into(),
        });
    }
    let link_text = |i: usize| {
        facts
            .filter(|f| f.links.len() == robot.links.len())
            .map(|f| &f.links[i])
    };
    let joint_text = |i: usize| {
        facts
            .filter(|f| f.joints.len() == robot.joints.len())
            .map(|f| &f.joints[i])
    };
    let mut seen = HashMap::new();
    for (i, l) in robot.links.iter().enumerate() {
        if let Some(first) = seen.insert(l.name.as_str(), i) {
            return Err(SimError::DuplicateLink {
                file: file.into(),
                link: l.name.clone(),
                first: occurrence("link", first, link_text(first)),
                second: occurrence("link", i, link_text(i)),
            });
        }
    }
    let mut seen = HashMap::new();
    let describe = |i: usize| {
        let j = &robot.joints[i];
        format!(
            "{}, {} -> {}",
            occurrence("joint", i, joint_text(i)),
            j.parent.link,
            j.child.link
        )
    };
    for (i, j) in robot.joints.iter().enumerate() {
        if let Some(first) = seen.insert(j.name.as_str(), i) {
            return Err(SimError::DuplicateJoint {
                file: file.into(),
                joint: j.name.clone(),
                first: describe(first),
                second: describe(i),
            });
        }
    }
    Ok(())
}

/// The link tree: every joint names known links, one root, no link with two parents, no cycle.
struct Tree {
    root: usize,
    /// Joints leaving each link, in file order.
    children: Vec<Vec<usize>>,
    joint_parent: Vec<usize>,
    joint_child: Vec<usize>,
}

fn link_tree(robot: &urdf_rs::Robot, file: &str) -> Result<Tree, SimError> {
    let index: HashMap<&str, usize> = robot
        .links
        .iter()
        .enumerate()
        .map(|(i, l)| (l.name.as_str(), i))
        .collect();
    let n = robot.links.len();
    let mut parent_joint: Vec<Option<usize>> = vec![None; n];
    let mut children: Vec<Vec<usize>> = vec![Vec::new(); n];
    let (mut joint_parent, mut joint_child) = (Vec::new(), Vec::new());
    for (j, joint) in robot.joints.iter().enumerate() {
        let lookup = |name: &str| {
            index
                .get(name)
                .copied()
                .ok_or_else(|| SimError::UnknownLink {
                    file: file.into(),
                    joint: joint.name.clone(),
                    link: name.to_string(),
                })
        };
        let p = lookup(&joint.parent.link)?;
        let c = lookup(&joint.child.link)?;
        if parent_joint[c].is_some() || p == c {
            return Err(SimError::Cycle {
                file: file.into(),
                link: joint.child.link.clone(),
            });
        }
        parent_joint[c] = Some(j);
        children[p].push(j);
        joint_parent.push(p);
        joint_child.push(c);
    }
    let roots: Vec<usize> = (0..n).filter(|&i| parent_joint[i].is_none()).collect();
    let root = match roots[..] {
        [] => {
            return Err(SimError::Cycle {
                file: file.into(),
                link: robot.links[0].name.clone(),
            });
        }
        [root] => root,
        _ => {
            return Err(SimError::MultipleRoots {
                file: file.into(),
                roots: roots.iter().map(|&i| robot.links[i].name.clone()).collect(),
            });
        }
    };
    // Every link must be reachable from the root; unreachable ones sit on a cycle.
    let mut reach = vec![false; n];
    let mut stack = vec![root];
    while let Some(l) = stack.pop() {
        reach[l] = true;
        stack.extend(children[l].iter().map(|&j| joint_child[j]));
    }
    if let Some(l) = (0..n).find(|&l| !reach[l]) {
        return Err(SimError::Cycle {
            file: file.into(),
            link: robot.links[l].name.clone(),
        });
    }
    Ok(Tree {
        root,
        children,
        joint_parent,
        joint_child,
    })
}

/// `exclude_links` names existing links and not the root.
fn check_exclusions(
    robot: &urdf_rs::Robot,
    tree: &Tree,
    file: &str,
    options: &LoadOptions,
) -> Result<(), SimError> {
    for (option, names) in [
        ("exclude_links", &options.exclude_links),
        ("accept_inertia_triangle", &options.accept_inertia_triangle),
    ] {
        if let Some(name) = names
            .iter()
            .find(|&name| !robot.links.iter().any(|l| &l.name == name))
        {
            return Err(SimError::BadExclusion {
                file: file.into(),
                option,
                reason: format!("`{name}` is not a link of this file"),
            });
        }
    }
    let root = &robot.links[tree.root].name;
    if options.exclude_links.contains(root) {
        return Err(SimError::BadExclusion {
            file: file.into(),
            option: "exclude_links",
            reason: format!("`{root}` is the root link: excluding it would leave no bodies"),
        });
    }
    Ok(())
}

/// The pose of a URDF `<origin>`, or the error naming the element and field when it is not finite.
fn origin_pose(
    file: &str,
    element: &str,
    field: &'static str,
    o: &urdf_rs::Pose,
) -> Result<Iso, SimError> {
    if !o.xyz.0.iter().chain(&o.rpy.0).all(|x| x.is_finite()) {
        return Err(SimError::NonFinite {
            file: file.into(),
            element: element.into(),
            field,
        });
    }
    Ok(Iso::from_xyz_rpy(o.xyz.0, o.rpy.0))
}

/// A kept joint: origin, type, limits, axis.
fn check_joint(
    joint: &urdf_rs::Joint,
    text: Option<&ElementText>,
    file: &str,
) -> Result<JointData, SimError> {
    let origin = origin_pose(file, &joint.name, "joint origin", &joint.origin)?;
    let limits = match joint.joint_type {
        urdf_rs::JointType::Fixed => None,
        urdf_rs::JointType::Revolute => Some(check_revolute_limits(joint, text, file)?),
        urdf_rs::JointType::Continuous => Some((f64::NEG_INFINITY, f64::INFINITY)),
        ref other => {
            return Err(SimError::UnsupportedJoint {
                file: file.into(),
                joint: joint.name.clone(),
                kind: format!("{other:?}").to_lowercase(),
            });
        }
    };
    let axis = DVec3::from_array(joint.axis.xyz.0);
    if limits.is_some() && (!axis.is_finite() || axis.length() < 1e-9) {
        return Err(SimError::InvalidAxis {
            file: file.into(),
            joint: joint.name.clone(),
            axis: joint.axis.xyz.0,
        });
    }
    Ok(JointData {
        origin,
        limits,
        axis: axis.normalize_or_zero(),
        effort: joint.limit.effort,
        velocity: joint.limit.velocity,
    })
}

/// A revolute joint has a `<limit>` that writes `lower` or `upper` (from text), or is not all zero
/// (from a parsed robot, where omission cannot be seen); both finite, `lower ≤ upper`.
fn check_revolute_limits(
    joint: &urdf_rs::Joint,
    text: Option<&ElementText>,
    file: &str,
) -> Result<(f64, f64), SimError> {
    let lim = &joint.limit;
    let name = || joint.name.clone();
    match text.map(|t| t.limit) {
        Some(None) => {
            return Err(SimError::RevoluteWithoutLimits {
                file: file.into(),
                joint: name(),
            });
        }
        Some(Some((false, false))) => {
            return Err(SimError::RevoluteLimitsOmitted {
                file: file.into(),
                joint: name(),
            });
        }
        Some(Some(_)) => {}
        None => {
            if [lim.lower, lim.upper, lim.effort, lim.velocity] == [0.0; 4] {
                return Err(SimError::RevoluteWithoutLimits {
                    file: file.into(),
                    joint: name(),
                });
            }
        }
    }
    let bad = |reason| SimError::InvalidLimits {
        file: file.into(),
        joint: name(),
        lower: lim.lower,
        upper: lim.upper,
        reason,
    };
    if !(lim.lower.is_finite() && lim.upper.is_finite()) {
        return Err(bad(
            "limits must be finite (use type=\"continuous\" for none)",
        ));
    }
    if lim.lower > lim.upper {
        return Err(bad("lower is above upper"));
    }
    Ok((lim.lower, lim.upper))
}

/// A kept link: inertial and collisions.
fn check_link(
    link: &urdf_rs::Link,
    file: &str,
    options: &LoadOptions,
) -> Result<LinkData, SimError> {
    let accept_triangle = options.accept_inertia_triangle.contains(&link.name);
    let inertial = check_inertial(link, file, accept_triangle)?;
    let mut collisions = Vec::new();
    let mut skipped_meshes = 0;
    for co in &link.collision {
        let pose = origin_pose(file, &link.name, "collision origin", &co.origin)?;
        match check_geometry(&link.name, &co.geometry, file)? {
            Geometry::Mesh => skipped_meshes += 1,
            Geometry::Empty => {}
            Geometry::Shape(shape) => collisions.push((shape, pose)),
        }
    }
    Ok(LinkData {
        inertial,
        collisions,
        skipped_meshes,
    })
}

/// Mass ≥ 0 and finite; zero mass only with a zero inertia (a frame); positive mass with a physical
/// inertia.
fn check_inertial(
    link: &urdf_rs::Link,
    file: &str,
    accept_triangle: bool,
) -> Result<Option<Inertial>, SimError> {
    let inertial = &link.inertial;
    let mass = inertial.mass.value;
    let i = &inertial.inertia;
    let zero_inertia = [i.ixx, i.ixy, i.ixz, i.iyy, i.iyz, i.izz] == [0.0; 6];
    if !mass.is_finite() || mass < 0.0 || (mass == 0.0 && !zero_inertia) {
        return Err(SimError::NonPositiveMass {
            file: file.into(),
            link: link.name.clone(),
            mass,
        });
    }
    if mass == 0.0 {
        return Ok(None);
    }
    let inertia = check_inertia(file, &link.name, mass, i, accept_triangle)?;
    let origin = origin_pose(file, &link.name, "inertial origin", &inertial.origin)?;
    Ok(Some(Inertial {
        mass,
        origin,
        inertia,
    }))
}

/// Eigenvalues of a symmetric 3×3 matrix, ascending (cyclic Jacobi; exact to rounding for the
/// well-scaled inputs here, and total on any finite input).
pub(super) fn principal_moments(m: DMat3) -> [f64; 3] {
    let mut a = m.transpose().to_cols_array_2d(); // a[row][col]
    for _sweep in 0..64 {
        let off = a[0][1].abs() + a[0][2].abs() + a[1][2].abs();
        let diag = a[0][0].abs() + a[1][1].abs() + a[2][2].abs();
        if off == 0.0 || off <= 1e-300 + diag * f64::EPSILON * 1e-3 {
            break;
        }
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            let apq = a[p][q];
            if apq == 0.0 {
                continue;
            }
            let theta = (a[q][q] - a[p][p]) / (2.0 * apq);
            let t = if theta.abs() > 1e150 {
                0.5 / theta
            } else {
                theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt())
            };
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            a[p][p] -= t * apq;
            a[q][q] += t * apq;
            a[p][q] = 0.0;
            a[q][p] = 0.0;
            let r = 3 - p - q;
            let (arp, arq) = (a[r][p], a[r][q]);
            a[r][p] = c * arp - s * arq;
            a[p][r] = a[r][p];
            a[r][q] = s * arp + c * arq;
            a[q][r] = a[r][q];
        }
    }
    let mut e = [a[0][0], a[1][1], a[2][2]];
    e.sort_by(f64::total_cmp);
    e
}

/// A physical inertia for a body of mass `mass > 0`: finite, non-negative diagonal, positive
/// definite above the floor of [`INERTIA_MIN_RATIO`] and [`INERTIA_MIN_GYRATION`], and principal
/// moments satisfying the triangle inequality (unless `accept_triangle`).
fn check_inertia(
    file: &str,
    link: &str,
    mass: f64,
    i: &urdf_rs::Inertia,
    accept_triangle: bool,
) -> Result<DMat3, SimError> {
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
    if i.ixx < 0.0 || i.iyy < 0.0 || i.izz < 0.0 {
        return Err(bad(format!(
            "negative diagonal ({}, {}, {})",
            i.ixx, i.iyy, i.izz
        )));
    }
    let [i1, i2, i3] = principal_moments(m);
    let moments = format!("principal moments ({i1:.6e}, {i2:.6e}, {i3:.6e}) kg·m²");
    if i1 < -1e-9 * i3 {
        return Err(bad(format!("not positive semi-definite: {moments}")));
    }
    let floor = (INERTIA_MIN_RATIO * i3).max(mass * INERTIA_MIN_GYRATION * INERTIA_MIN_GYRATION);
    if i1 < floor {
        return Err(bad(format!(
            "singular or near-singular for its mass {mass} kg: {moments}, the smallest is below \
             {floor:.3e} (max of {INERTIA_MIN_RATIO:e} × the largest and mass × \
             ({INERTIA_MIN_GYRATION} m)²)"
        )));
    }
    if !accept_triangle && i1 + i2 < i3 * (1.0 - INERTIA_TRIANGLE_TOL) {
        return Err(bad(format!(
            "{moments} violate the triangle inequality I1 + I2 ≥ I3 that every physical body \
             satisfies (I1 + I2 = {:.6e}); to keep the link with its mass and this inertia anyway, \
             list it in LoadOptions::accept_inertia_triangle",
            i1 + i2
        )));
    }
    Ok(m)
}

/// A checked collision geometry.
enum Geometry {
    Shape(Shape),
    /// A zero-size box (a placeholder some exporters write): dropped.
    Empty,
    Mesh,
}

/// Dimensions finite; radii > 0; lengths and box sides ≥ 0.
fn check_geometry(link: &str, g: &urdf_rs::Geometry, file: &str) -> Result<Geometry, SimError> {
    let bad = |shape: &'static str, reason: String| SimError::InvalidGeometry {
        file: file.into(),
        link: link.into(),
        shape,
        reason,
    };
    let radius_length = |shape: &'static str, radius: f64, length: f64| {
        if !(radius.is_finite() && length.is_finite()) {
            Err(bad(
                shape,
                format!("non-finite radius {radius} or length {length}"),
            ))
        } else if radius <= 0.0 {
            Err(bad(shape, format!("radius {radius} must be > 0")))
        } else if length < 0.0 {
            Err(bad(shape, format!("length {length} must be ≥ 0")))
        } else {
            Ok(())
        }
    };
    Ok(match g {
        urdf_rs::Geometry::Box { size } => {
            let s = size.0;
            if !s.iter().all(|x| x.is_finite()) {
                return Err(bad("box", format!("non-finite size {s:?}")));
            }
            if s.iter().any(|&x| x < 0.0) {
                return Err(bad("box", format!("size {s:?} has a negative side")));
            }
            if s == [0.0; 3] {
                Geometry::Empty
            } else {
                Geometry::Shape(Shape::Box {
                    half: DVec3::from_array(s) * 0.5,
                })
            }
        }
        &urdf_rs::Geometry::Cylinder { radius, length } => {
            radius_length("cylinder", radius, length)?;
            Geometry::Shape(Shape::Cylinder { radius, length })
        }
        &urdf_rs::Geometry::Capsule { radius, length } => {
            radius_length("capsule", radius, length)?;
            Geometry::Shape(Shape::Capsule { radius, length })
        }
        &urdf_rs::Geometry::Sphere { radius } => {
            if !radius.is_finite() {
                return Err(bad("sphere", format!("non-finite radius {radius}")));
            }
            if radius <= 0.0 {
                return Err(bad("sphere", format!("radius {radius} must be > 0")));
            }
            Geometry::Shape(Shape::Sphere { radius })
        }
        urdf_rs::Geometry::Mesh { .. } => Geometry::Mesh,
    })
}

/// A rigid group (one body after collapsing) with no mass at all.
pub(super) fn check_body_mass(file: &str, body: &str, mass: f64) -> Result<(), SimError> {
    if mass > 0.0 {
        Ok(())
    } else {
        Err(SimError::NonPositiveMass {
            file: file.into(),
            link: body.into(),
            mass,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DQuat;

    #[test]
    fn principal_moments_of_known_tensors() {
        let d = principal_moments(DMat3::from_diagonal(DVec3::new(3.0, 1.0, 2.0)));
        assert_eq!(d, [1.0, 2.0, 3.0]);
        // ANYmal C's `hatch`: every entry 0.001, rank one.
        let h = principal_moments(DMat3::from_cols_array(&[1e-3; 9]));
        assert!(h[0].abs() < 1e-15 && h[1].abs() < 1e-15, "{h:?}");
        assert!((h[2] - 3e-3).abs() < 1e-15, "{h:?}");
        // A rotated diagonal keeps its eigenvalues.
        let r = DMat3::from_quat(DQuat::from_euler(glam::EulerRot::ZYX, 0.3, -1.1, 2.0));
        let m = r * DMat3::from_diagonal(DVec3::new(0.5, 0.2, 0.6)) * r.transpose();
        let e = principal_moments(m);
        for (a, b) in e.iter().zip([0.2, 0.5, 0.6]) {
            assert!((a - b).abs() < 1e-14, "{e:?}");
        }
    }
}
