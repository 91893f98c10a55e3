//! The one error type of `wary-sim`: what user input (configs, URDF files) can break.
//!
//! Caller bugs (buffer sizes that do not match, indices out of range) are not errors but panics with a
//! message naming the sizes; see the `# Panics` sections of the functions concerned.

use std::path::PathBuf;

/// Everything in `wary-sim` that can fail on user input.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A config value is out of its valid range; `field` is its dotted path (`terrain.resolution`).
    #[error("invalid config: `{field}` {reason}")]
    InvalidConfig {
        /// Dotted path of the offending field, e.g. `noise.presets.noisy.outlier_prob`.
        field: String,
        /// What is wrong with it, including the value.
        reason: String,
    },
    /// A TOML text could not be parsed (syntax, wrong type, or an unknown field; toml names it).
    #[error("cannot parse {origin}: {source}")]
    Toml {
        /// The file path, or `<string>` for in-memory text.
        origin: String,
        /// The parser's error, which names the line and the field.
        #[source]
        source: toml::de::Error,
    },
    /// A task or world snapshot does not decode, or does not fit the task it is restored into;
    /// `field` names the part (`config.terrain`, `num_envs`, `worlds[3]`, `envs[17]`, ...).
    #[error("snapshot: `{field}` {reason}")]
    Snapshot {
        /// The part of the snapshot that is wrong.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A config file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file that could not be read.
        path: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
    // --- URDF loading (crate::urdf, crate::robot) ---
    /// The URDF text is not well-formed XML or does not follow the URDF schema.
    #[error("{file}: malformed URDF: {message}")]
    UrdfXml {
        /// The file (or `"<string>"`).
        file: String,
        /// The parser's message.
        message: String,
    },
    /// The root element is not `<robot>`.
    #[error("{file}: the root element is <{found}>, expected <robot>")]
    WrongRoot {
        /// The file.
        file: String,
        /// The element found.
        found: String,
    },
    /// A number or a vector of numbers (`xyz`, `rpy`, `size`, ...) that is not what URDF expects:
    /// urdf-rs would otherwise silently drop the tokens it cannot parse.
    #[error("{file}:{line}: {attribute} in {element}: {reason}")]
    BadNumber {
        /// The file.
        file: String,
        /// 1-based line of the element.
        line: u64,
        /// The enclosing link or joint, e.g. ``joint `RF_HAA` ``.
        element: String,
        /// The element and attribute as written, e.g. `<origin xyz="0.304 0.1O9 0 0">`.
        attribute: String,
        /// What is wrong with it.
        reason: String,
    },
    /// Two links share a name.
    #[error("{file}: link `{link}` is defined twice ({first} and {second})")]
    DuplicateLink {
        /// The file.
        file: String,
        /// The link name.
        link: String,
        /// The first occurrence (its position among the `<link>` elements, and its line when known).
        first: String,
        /// The second occurrence.
        second: String,
    },
    /// Two joints share a name.
    #[error("{file}: joint `{joint}` is defined twice ({first} and {second})")]
    DuplicateJoint {
        /// The file.
        file: String,
        /// The joint name.
        joint: String,
        /// The first occurrence (position among the `<joint>` elements, line when known, parent and
        /// child links).
        first: String,
        /// The second occurrence.
        second: String,
    },
    /// `LoadOptions::exclude_links` names the root link (nothing would remain), or one of the
    /// `LoadOptions` link lists names a link the file does not have.
    #[error("{file}: LoadOptions::{option}: {reason}")]
    BadExclusion {
        /// The file.
        file: String,
        /// `exclude_links` or `accept_inertia_triangle`.
        option: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// A joint names a link that does not exist.
    #[error("{file}: joint `{joint}` names unknown link `{link}`")]
    UnknownLink {
        /// The file.
        file: String,
        /// The joint.
        joint: String,
        /// The missing link.
        link: String,
    },
    /// The link tree has more than one root.
    #[error("{file}: the URDF has {} roots ({}), expected one", .roots.len(), .roots.join(", "))]
    MultipleRoots {
        /// The file.
        file: String,
        /// The names of the parentless links.
        roots: Vec<String>,
    },
    /// A link has two parent joints, or the joints form a cycle.
    #[error("{file}: the joints form a cycle or give link `{link}` two parents")]
    Cycle {
        /// The file.
        file: String,
        /// A link on the cycle (or with two parents).
        link: String,
    },
    /// A revolute joint has no `<limit>` (or an all-zero one).
    #[error("{file}: revolute joint `{joint}` has no <limit lower upper effort velocity>")]
    RevoluteWithoutLimits {
        /// The file.
        file: String,
        /// The joint.
        joint: String,
    },
    /// A revolute joint whose `<limit>` gives neither `lower` nor `upper`: URDF defaults both to 0,
    /// which would lock the joint without a word.
    #[error(
        "{file}: revolute joint `{joint}` has a <limit> without lower and upper; URDF defaults both to 0, \
         which locks the joint: write lower=\"..\" upper=\"..\" (lower=\"0\" upper=\"0\" to lock it on \
         purpose), or make it type=\"fixed\" or \"continuous\""
    )]
    RevoluteLimitsOmitted {
        /// The file.
        file: String,
        /// The joint.
        joint: String,
    },
    /// A revolute joint with a non-finite limit or `lower > upper`.
    #[error(
        "{file}: revolute joint `{joint}` has invalid limits lower = {lower}, upper = {upper}: {reason}"
    )]
    InvalidLimits {
        /// The file.
        file: String,
        /// The joint.
        joint: String,
        /// The lower limit as written.
        lower: f64,
        /// The upper limit as written.
        upper: f64,
        /// What is wrong.
        reason: &'static str,
    },
    /// A joint type the simulator does not support (prismatic, floating, planar, spherical).
    #[error("{file}: joint `{joint}` has unsupported type {kind}")]
    UnsupportedJoint {
        /// The file.
        file: String,
        /// The joint.
        joint: String,
        /// The joint type as written.
        kind: String,
    },
    /// A joint axis of zero length or with non-finite components.
    #[error("{file}: joint `{joint}` has an invalid axis {axis:?}")]
    InvalidAxis {
        /// The file.
        file: String,
        /// The joint.
        joint: String,
        /// The axis as written.
        axis: [f64; 3],
    },
    /// A link (or a rigid group of links after collapsing fixed joints) with mass ≤ 0.
    #[error("{file}: link `{link}` has non-positive mass {mass}")]
    NonPositiveMass {
        /// The file.
        file: String,
        /// The link (for a collapsed group, its root link).
        link: String,
        /// The mass found.
        mass: f64,
    },
    /// An inertia tensor that is not finite, not positive definite, (near-)singular for the link's
    /// mass, or whose principal moments violate the triangle inequality (see the table in
    /// [`crate::urdf`]).
    #[error(
        "{file}: link `{link}` has an invalid inertia: {reason}; fix its <inertia>, or drop the link \
         and its subtree with LoadOptions {{ exclude_links: vec![\"{link}\".into()], .. }}"
    )]
    InvalidInertia {
        /// The file.
        file: String,
        /// The link.
        link: String,
        /// What is wrong.
        reason: String,
    },
    /// A collision shape with a negative, zero or non-finite dimension.
    #[error("{file}: link `{link}` has an invalid <{shape}> collision: {reason}")]
    InvalidGeometry {
        /// The file.
        file: String,
        /// The link.
        link: String,
        /// `box`, `cylinder`, `capsule` or `sphere`.
        shape: &'static str,
        /// What is wrong, with the values.
        reason: String,
    },
    /// A non-finite number in an origin (only reachable through [`crate::urdf::UrdfModel::from_robot`]:
    /// text input is rejected earlier with [`SimError::BadNumber`]).
    #[error("{file}: non-finite value in {field} of `{element}`")]
    NonFinite {
        /// The file.
        file: String,
        /// The link or joint.
        element: String,
        /// Which field.
        field: &'static str,
    },
    /// The robot lacks a joint or link the quadruped model needs.
    #[error("{file}: the quadruped model needs a {kind} named `{name}`")]
    MissingElement {
        /// The file.
        file: String,
        /// `"joint"` or `"link"`.
        kind: &'static str,
        /// The name looked for.
        name: String,
    },
    /// The legs are not ANYmal-like (HAA about x, HFE and KFE about y at q = 0), so the analytic leg
    /// inverse kinematics does not apply.
    #[error("{file}: leg {leg} is not ANYmal-like: {reason}")]
    LegGeometry {
        /// The file.
        file: String,
        /// The leg (LF, RF, LH, RH).
        leg: &'static str,
        /// What is wrong.
        reason: String,
    },
}

impl SimError {
    /// An [`SimError::InvalidConfig`] for `field` with the given reason.
    pub fn invalid(field: impl Into<String>, reason: impl Into<String>) -> Self {
        SimError::InvalidConfig {
            field: field.into(),
            reason: reason.into(),
        }
    }

    /// The offending field's dotted path, if this is a validation error.
    pub fn field(&self) -> Option<&str> {
        match self {
            SimError::InvalidConfig { field, .. } => Some(field),
            _ => None,
        }
    }
}
