//! Observation layouts the networks of this crate read: the one place that names their sizes.
//!
//! The networks see plain `[rows, dim]` tensors. Their layouts match `wary_sim::task::obs` (the
//! top-level package checks that the two agree); this crate does not depend on the simulator.
//!
//! | group | size | content |
//! |---|---|---|
//! | proprio o_p | 133 | command, gravity, base velocities, joint states and histories, actions, FTG phases |
//! | heights | 208 | 4 feet (LF, RF, LH, RH) × 52 ring points, terrain minus foot height (m) |
//! | privileged s | 50 | contacts, contact forces and normals, friction, external wrench, air times |
//!
//! The teacher's actor and critic read `[proprio | true heights | privileged]` (391).

/// Proprioceptive observation size.
pub const PROPRIO_DIM: usize = 133;
/// Number of feet (height-scan groups).
pub const FEET: usize = 4;
/// Scan points per foot.
pub const POINTS_PER_FOOT: usize = 52;
/// Height-scan size (all feet).
pub const HEIGHTS_DIM: usize = FEET * POINTS_PER_FOOT;
/// Privileged-state size.
pub const PRIVILEGED_DIM: usize = 50;
/// Action size of the foot-trajectory-generator action space (4 frequency offsets + 12 residuals).
pub const ACTION_DIM: usize = 16;
/// The teacher's observation `[proprio | true heights | privileged]`.
pub const TEACHER_OBS_DIM: usize = PROPRIO_DIM + HEIGHTS_DIM + PRIVILEGED_DIM;

/// Offsets of the groups inside the teacher observation.
pub mod teacher {
    use super::*;
    /// `[start, len]` of the proprioception.
    pub const PROPRIO: [usize; 2] = [0, PROPRIO_DIM];
    /// `[start, len]` of the true heights.
    pub const HEIGHTS: [usize; 2] = [PROPRIO_DIM, HEIGHTS_DIM];
    /// `[start, len]` of the privileged state.
    pub const PRIVILEGED: [usize; 2] = [PROPRIO_DIM + HEIGHTS_DIM, PRIVILEGED_DIM];
}
