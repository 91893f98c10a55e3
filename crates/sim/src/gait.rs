//! The foot trajectory generator of Lee et al. 2020 and the two action spaces built on it.
//!
//! Each leg i has a phase φ_i ∈ [0, 2π) advanced by `2π (f0 + f_i) Δt` per policy step. For φ < π the
//! foot is in stance (height 0); for φ ∈ [π, 2π) it swings with `k = 2(φ − π)/π`:
//! `z = h(−2k³ + 3k²)` for k ∈ [0, 1] and `z = h(2k³ − 9k² + 12k − 4)` for k ∈ [1, 2].
//! The foot target is the nominal standing foot position (base frame) raised by `z`; the analytic leg
//! inverse kinematics ([`RobotModel::leg_ik`]) turns it into joint targets.
//!
//! Actions ([`ActionMode`]):
//! - `Ftg` (16): 4 frequency offsets `f_i = freq_scale · a_i` then 12 joint residuals added to the IK
//!   targets: `q* = IK(FTG) + residual_scale · a[4..16]`.
//! - `Joint` (12): `q* = q_default + joint_scale · a`.

use std::f32::consts::{PI, TAU};

use glam::DVec3;

use crate::robot::{NUM_JOINTS, NUM_LEGS, RobotModel};

/// Action space.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActionMode {
    /// 16-dim: 4 leg-frequency offsets + 12 joint residuals over the FTG.
    Ftg,
    /// 12-dim joint-position action around the default pose.
    Joint,
}

impl ActionMode {
    /// Action dimension.
    pub fn dim(self) -> usize {
        match self {
            ActionMode::Ftg => 16,
            ActionMode::Joint => 12,
        }
    }
}

/// FTG and action-scaling settings.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GaitConfig {
    /// Action space.
    pub mode: ActionMode,
    /// Base frequency f0 (Hz).
    pub base_frequency: f32,
    /// Maximum swing height h (m).
    pub swing_height: f32,
    /// Initial phases per leg (LF, RF, LH, RH); trot = diagonal pairs in phase.
    pub initial_phases: [f32; NUM_LEGS],
    /// Frequency offset per unit action (Hz).
    pub freq_scale: f32,
    /// Joint residual per unit action (rad), FTG mode.
    pub residual_scale: f32,
    /// Joint offset per unit action (rad), joint mode (`q_default + joint_scale · a`).
    pub joint_scale: f32,
}

impl Default for GaitConfig {
    fn default() -> Self {
        GaitConfig {
            mode: ActionMode::Ftg,
            base_frequency: 1.25,
            swing_height: 0.12,
            initial_phases: [0.0, PI, PI, 0.0],
            freq_scale: 1.0,
            residual_scale: 0.5,
            joint_scale: 0.5,
        }
    }
}

impl crate::config::Validate for GaitConfig {
    fn validate(&self) -> Result<(), crate::SimError> {
        let bad = |field: &str, reason: &str| {
            Err(crate::SimError::InvalidConfig {
                field: format!("gait.{field}"),
                reason: reason.into(),
            })
        };
        if !(self.base_frequency >= 0.0 && self.base_frequency < 10.0) {
            return bad("base_frequency", "must be in [0, 10) Hz");
        }
        if !(self.swing_height >= 0.0 && self.swing_height < 0.5) {
            return bad("swing_height", "must be in [0, 0.5) m");
        }
        if self.initial_phases.iter().any(|p| !p.is_finite()) {
            return bad("initial_phases", "must be finite");
        }
        for (name, v) in [
            ("freq_scale", self.freq_scale),
            ("residual_scale", self.residual_scale),
            ("joint_scale", self.joint_scale),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(name, "must be finite and >= 0");
            }
        }
        Ok(())
    }
}

/// Lee et al. 2020 swing profile: foot height for phase `phi` ∈ [0, 2π) and maximum height `h`.
pub fn swing_height(phi: f32, h: f32) -> f32 {
    let phi = phi.rem_euclid(TAU);
    if phi < PI {
        return 0.0;
    }
    let k = 2.0 * (phi - PI) / PI;
    if k <= 1.0 {
        h * (-2.0 * k * k * k + 3.0 * k * k)
    } else {
        h * (2.0 * k * k * k - 9.0 * k * k + 12.0 * k - 4.0)
    }
}

/// Per-env FTG state.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Ftg {
    /// Leg phases φ_i ∈ [0, 2π).
    pub phase: [f32; NUM_LEGS],
    /// Leg frequencies f0 + f_i of the last step (Hz).
    pub frequency: [f32; NUM_LEGS],
}

impl Ftg {
    /// Initial state.
    pub fn new(cfg: &GaitConfig) -> Ftg {
        Ftg {
            phase: cfg.initial_phases.map(|p| p.rem_euclid(TAU)),
            frequency: [cfg.base_frequency; NUM_LEGS],
        }
    }

    /// Advance the phases by one policy step `dt` with frequency offsets `offsets` (Hz).
    pub fn advance(&mut self, cfg: &GaitConfig, dt: f32, offsets: &[f32; NUM_LEGS]) {
        for i in 0..NUM_LEGS {
            let f = (cfg.base_frequency + offsets[i]).max(0.0);
            self.frequency[i] = f;
            self.phase[i] = (self.phase[i] + TAU * f * dt).rem_euclid(TAU);
        }
    }

    /// Whether leg `i` is in its swing half.
    pub fn swinging(&self, i: usize) -> bool {
        self.phase[i] >= PI
    }

    /// Joint targets of the generator alone: IK of the nominal feet raised by the swing profile.
    pub fn joint_targets(
        &self,
        model: &RobotModel,
        cfg: &GaitConfig,
        nominal_feet: &[DVec3; NUM_LEGS],
        out: &mut [f32; NUM_JOINTS],
    ) {
        for leg in 0..NUM_LEGS {
            let mut p = nominal_feet[leg];
            p.z += swing_height(self.phase[leg], cfg.swing_height) as f64;
            let q = model.leg_ik(leg, p);
            for j in 0..3 {
                out[3 * leg + j] = q[j] as f32;
            }
        }
    }
}

/// Map an action to joint targets (and advance the FTG in `Ftg` mode).
///
/// `action`: `[16]` in `Ftg` mode, `[12]` in `Joint` mode.
///
/// # Panics
/// If `action.len() != cfg.mode.dim()`.
#[track_caller]
pub fn action_to_targets(
    model: &RobotModel,
    cfg: &GaitConfig,
    default_pose: &[f32; NUM_JOINTS],
    nominal_feet: &[DVec3; NUM_LEGS],
    ftg: &mut Ftg,
    dt: f32,
    action: &[f32],
    out: &mut [f32; NUM_JOINTS],
) {
    assert_eq!(
        action.len(),
        cfg.mode.dim(),
        "action_to_targets: action has {} entries",
        action.len()
    );
    match cfg.mode {
        ActionMode::Ftg => {
            let offsets = [0, 1, 2, 3].map(|i| cfg.freq_scale * action[i]);
            ftg.advance(cfg, dt, &offsets);
            ftg.joint_targets(model, cfg, nominal_feet, out);
            for k in 0..NUM_JOINTS {
                out[k] += cfg.residual_scale * action[4 + k];
            }
        }
        ActionMode::Joint => {
            for k in 0..NUM_JOINTS {
                out[k] = default_pose[k] + cfg.joint_scale * action[k];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn swing_profile_matches_lee_et_al() {
        let h = 0.2;
        assert_eq!(swing_height(0.5, h), 0.0);
        assert_eq!(swing_height(PI - 1e-3, h), 0.0);
        assert!(swing_height(PI, h).abs() < 1e-6);
        // k = 1 at φ = 1.5π: the apex.
        assert!((swing_height(1.5 * PI, h) - h).abs() < 1e-6);
        // k = 0.5: h(−2/8 + 3/4) = h/2; k = 1.5: h(6.75 − 20.25 + 18 − 4) = h/2.
        assert!((swing_height(1.25 * PI, h) - 0.5 * h).abs() < 1e-6);
        assert!((swing_height(1.75 * PI, h) - 0.5 * h).abs() < 1e-6);
        assert!(swing_height(TAU - 1e-4, h).abs() < 1e-4);
    }

    #[test]
    fn trot_keeps_diagonal_pairs_in_phase() {
        let cfg = GaitConfig::default();
        let mut ftg = Ftg::new(&cfg);
        for _ in 0..37 {
            ftg.advance(&cfg, 0.02, &[0.0; 4]);
        }
        assert!((ftg.phase[0] - ftg.phase[3]).abs() < 1e-5);
        assert!((ftg.phase[1] - ftg.phase[2]).abs() < 1e-5);
        let d = (ftg.phase[0] - ftg.phase[1]).rem_euclid(TAU);
        assert!((d - PI).abs() < 1e-4, "{d}");
        assert_ne!(ftg.swinging(0), ftg.swinging(1));
    }
}
