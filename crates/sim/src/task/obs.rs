//! Observation layouts: the one place that says which slice of each observation vector is what.
//!
//! Every entry is `(name, length, scale)`; the value written is `scale × quantity`. Offsets follow from
//! the order ([`offset`]). Frames: "base" = the base body frame.

/// One field of an observation vector.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Field {
    /// Name.
    pub name: &'static str,
    /// Number of values.
    pub len: usize,
    /// Multiplier applied to the physical quantity.
    pub scale: f32,
}

const fn f(name: &'static str, len: usize, scale: f32) -> Field {
    Field { name, len, scale }
}

/// Proprioceptive observation o_p (133), as in ARCHITECTURE.md §3; scales are legged_gym's.
///
/// | field | len | content |
/// |---|---|---|
/// | `command` | 3 | (v_x, v_y) × 2.0, yaw rate × 0.25, base frame |
/// | `gravity` | 3 | unit gravity direction in the base frame |
/// | `base_lin_vel` | 3 | base linear velocity in the base frame (m/s) × 2.0 |
/// | `base_ang_vel` | 3 | base angular velocity in the base frame (rad/s) × 0.25 |
/// | `joint_pos` | 12 | q − q_default (rad) |
/// | `joint_vel` | 12 | q̇ (rad/s) × 0.05 |
/// | `joint_pos_err_hist` | 24 | q* − q at the previous two policy steps (newest first) |
/// | `joint_vel_hist` | 24 | q̇ × 0.05 at the previous two policy steps (newest first) |
/// | `prev_actions` | 32 | the last two actions (newest first); 12-dim actions fill 12 of each 16 |
/// | `leg_phase` | 8 | sin φ_i (4) then cos φ_i (4) |
/// | `leg_freq` | 4 | leg frequencies f0 + f_i (Hz) |
/// | `padding` | 5 | zeros (reserved, keeps the documented 133) |
pub const PROPRIO: [Field; 12] = [
    f("command", 3, 1.0),
    f("gravity", 3, 1.0),
    f("base_lin_vel", 3, 2.0),
    f("base_ang_vel", 3, 0.25),
    f("joint_pos", 12, 1.0),
    f("joint_vel", 12, 0.05),
    f("joint_pos_err_hist", 24, 1.0),
    f("joint_vel_hist", 24, 0.05),
    f("prev_actions", 32, 1.0),
    f("leg_phase", 8, 1.0),
    f("leg_freq", 4, 1.0),
    f("padding", 5, 0.0),
];

/// Privileged state s (50).
///
/// | field | len | content |
/// |---|---|---|
/// | `foot_contact` | 4 | 1 if the foot touches the ground |
/// | `foot_force` | 12 | contact force on each shank (foot included), world frame (N) × 0.01 |
/// | `foot_normal` | 12 | contact normal at each foot (world frame), zero without contact |
/// | `friction` | 4 | ground friction coefficient per foot |
/// | `thigh_shank_contact` | 8 | thigh contacts (4) then shank contacts (4) |
/// | `external_wrench` | 6 | external force (N) × 0.01 then torque (N·m) × 0.1 on the base, world frame |
/// | `feet_air_time` | 4 | time since each foot left the ground (s) |
pub const PRIVILEGED: [Field; 7] = [
    f("foot_contact", 4, 1.0),
    f("foot_force", 12, 0.01),
    f("foot_normal", 12, 1.0),
    f("friction", 4, 1.0),
    f("thigh_shank_contact", 8, 1.0),
    f("external_wrench", 6, 1.0),
    f("feet_air_time", 4, 1.0),
];

/// Length of a layout.
pub const fn total(layout: &[Field]) -> usize {
    let mut n = 0;
    let mut i = 0;
    while i < layout.len() {
        n += layout[i].len;
        i += 1;
    }
    n
}

/// Offset of the field named `name` in `layout`.
///
/// # Panics
/// If there is no such field (a caller bug).
#[track_caller]
pub fn offset(layout: &[Field], name: &str) -> usize {
    let mut o = 0;
    for field in layout {
        if field.name == name {
            return o;
        }
        o += field.len;
    }
    panic!("observation layout has no field `{name}`")
}

/// The `[start, end)` range of field `name`.
#[track_caller]
pub fn range(layout: &[Field], name: &str) -> std::ops::Range<usize> {
    let o = offset(layout, name);
    let len = layout.iter().find(|f| f.name == name).map_or(0, |f| f.len);
    o..o + len
}

/// Proprio dimension.
pub const PROPRIO_DIM: usize = total(&PROPRIO);
/// Privileged dimension.
pub const PRIVILEGED_DIM: usize = total(&PRIVILEGED);
/// Height-scan points per robot (4 feet × 52).
pub const HEIGHTS_DIM: usize = 4 * crate::scan::POINTS_PER_FOOT;

const _: () = assert!(PROPRIO_DIM == 133);
const _: () = assert!(PRIVILEGED_DIM == 50);
const _: () = assert!(HEIGHTS_DIM == 208);

/// Sequential writer of one observation vector following a layout.
pub(crate) struct Writer<'a> {
    out: &'a mut [f32],
    layout: &'static [Field],
    field: usize,
    pos: usize,
    written: usize,
}

impl<'a> Writer<'a> {
    pub(crate) fn new(out: &'a mut [f32], layout: &'static [Field]) -> Self {
        Writer {
            out,
            layout,
            field: 0,
            pos: 0,
            written: 0,
        }
    }

    /// Write field `name` (must be the next one) from `values` (scaled).
    #[track_caller]
    pub(crate) fn put(&mut self, name: &str, values: impl IntoIterator<Item = f32>) {
        let field = self.layout[self.field];
        debug_assert_eq!(field.name, name, "observation writer: fields out of order");
        let mut n = 0;
        for v in values.into_iter().take(field.len) {
            self.out[self.pos + n] = field.scale * v;
            n += 1;
        }
        for k in n..field.len {
            self.out[self.pos + k] = 0.0;
        }
        self.pos += field.len;
        self.written += 1;
        self.field += 1;
    }

    pub(crate) fn finish(self) {
        debug_assert_eq!(
            self.written,
            self.layout.len(),
            "observation writer: missing fields"
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layouts_have_the_documented_sizes_and_offsets() {
        assert_eq!(PROPRIO_DIM, 133);
        assert_eq!(PRIVILEGED_DIM, 50);
        assert_eq!(offset(&PROPRIO, "gravity"), 3);
        assert_eq!(range(&PROPRIO, "joint_pos"), 12..24);
        assert_eq!(range(&PROPRIO, "prev_actions"), 84..116);
        assert_eq!(range(&PROPRIO, "padding"), 128..133);
        assert_eq!(range(&PRIVILEGED, "feet_air_time"), 46..50);
    }
}
