//! Reward terms: one weight per legged_gym term, plus the termination penalty.
//!
//! The reward of a policy step is `Σ_i w_i · term_i · Δt_policy` (legged_gym scales by dt), clipped at 0
//! from below if [`RewardWeights::only_positive`], then the termination penalty `w_termination` is added
//! when the episode terminates (not on a time-out).

use serde::{Deserialize, Serialize};

use crate::SimError;
use crate::config::Validate;

/// Weights of the reward terms (defaults: legged_gym's `LeggedRobotCfg.rewards.scales`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RewardWeights {
    /// `exp(−|v*_xy − v_xy|² / σ)`, base frame.
    pub tracking_lin_vel: f32,
    /// `exp(−(ω*_z − ω_z)² / σ)`.
    pub tracking_ang_vel: f32,
    /// `v_z²` (base frame).
    pub lin_vel_z: f32,
    /// `ω_x² + ω_y²` (roll and pitch rates, base frame).
    pub ang_vel_xy: f32,
    /// `g_x² + g_y²` of the gravity direction in the base frame (flat orientation).
    pub orientation: f32,
    /// `Σ τ²`.
    pub torques: f32,
    /// `Σ ((q̇_t − q̇_{t−1}) / Δt)²`.
    pub dof_acc: f32,
    /// `Σ (a_t − a_{t−1})²`.
    pub action_rate: f32,
    /// `Σ_feet (t_air − 0.5) · first_contact`, only when `|v*_xy| > 0.1`.
    pub feet_air_time: f32,
    /// Number of thigh and shank (non-foot) contacts.
    pub collision: f32,
    /// Added once when an episode terminates (not on time-out).
    pub termination: f32,
    /// σ of the tracking kernels.
    pub tracking_sigma: f32,
    /// Clip the per-step sum (before the termination penalty) at 0.
    pub only_positive: bool,
}

impl Default for RewardWeights {
    fn default() -> Self {
        RewardWeights {
            tracking_lin_vel: 1.0,
            tracking_ang_vel: 0.5,
            lin_vel_z: -2.0,
            ang_vel_xy: -0.05,
            orientation: 0.0,
            torques: -1e-5,
            dof_acc: -2.5e-7,
            action_rate: -0.01,
            feet_air_time: 1.0,
            collision: -1.0,
            // legged_gym's default is 0; the issue asks for a penalty (ours).
            termination: -1.0,
            tracking_sigma: 0.25,
            only_positive: true,
        }
    }
}

impl Validate for RewardWeights {
    fn validate(&self) -> Result<(), SimError> {
        let all = [
            ("tracking_lin_vel", self.tracking_lin_vel),
            ("tracking_ang_vel", self.tracking_ang_vel),
            ("lin_vel_z", self.lin_vel_z),
            ("ang_vel_xy", self.ang_vel_xy),
            ("orientation", self.orientation),
            ("torques", self.torques),
            ("dof_acc", self.dof_acc),
            ("action_rate", self.action_rate),
            ("feet_air_time", self.feet_air_time),
            ("collision", self.collision),
            ("termination", self.termination),
        ];
        for (name, w) in all {
            if !w.is_finite() {
                return Err(SimError::invalid(
                    format!("rewards.{name}"),
                    format!("must be finite, got {w}"),
                ));
            }
        }
        if self.tracking_sigma.is_nan() || self.tracking_sigma <= 0.0 {
            return Err(SimError::invalid("rewards.tracking_sigma", "must be > 0"));
        }
        Ok(())
    }
}

/// The value of every term for one step (before weighting), for logging.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct RewardTerms {
    /// See [`RewardWeights::tracking_lin_vel`].
    pub tracking_lin_vel: f32,
    /// See [`RewardWeights::tracking_ang_vel`].
    pub tracking_ang_vel: f32,
    /// See [`RewardWeights::lin_vel_z`].
    pub lin_vel_z: f32,
    /// See [`RewardWeights::ang_vel_xy`].
    pub ang_vel_xy: f32,
    /// See [`RewardWeights::orientation`].
    pub orientation: f32,
    /// See [`RewardWeights::torques`].
    pub torques: f32,
    /// See [`RewardWeights::dof_acc`].
    pub dof_acc: f32,
    /// See [`RewardWeights::action_rate`].
    pub action_rate: f32,
    /// See [`RewardWeights::feet_air_time`].
    pub feet_air_time: f32,
    /// See [`RewardWeights::collision`].
    pub collision: f32,
}

impl RewardTerms {
    /// `Σ w_i term_i · dt`, clipped at 0 if `only_positive`.
    pub fn total(&self, w: &RewardWeights, dt: f32) -> f32 {
        let r = w.tracking_lin_vel * self.tracking_lin_vel
            + w.tracking_ang_vel * self.tracking_ang_vel
            + w.lin_vel_z * self.lin_vel_z
            + w.ang_vel_xy * self.ang_vel_xy
            + w.orientation * self.orientation
            + w.torques * self.torques
            + w.dof_acc * self.dof_acc
            + w.action_rate * self.action_rate
            + w.feet_air_time * self.feet_air_time
            + w.collision * self.collision;
        let r = r * dt;
        if w.only_positive { r.max(0.0) } else { r }
    }
}

impl RewardTerms {
    /// Names of the terms, in the order of [`RewardTerms::weighted`].
    pub const NAMES: [&'static str; 10] = [
        "tracking_lin_vel",
        "tracking_ang_vel",
        "lin_vel_z",
        "ang_vel_xy",
        "orientation",
        "torques",
        "dof_acc",
        "action_rate",
        "feet_air_time",
        "collision",
    ];

    /// Each term's contribution `w_i · term_i · dt` to the step reward (before the clip), in the order
    /// of [`RewardTerms::NAMES`].
    pub fn weighted(&self, w: &RewardWeights, dt: f32) -> [f32; 10] {
        [
            w.tracking_lin_vel * self.tracking_lin_vel,
            w.tracking_ang_vel * self.tracking_ang_vel,
            w.lin_vel_z * self.lin_vel_z,
            w.ang_vel_xy * self.ang_vel_xy,
            w.orientation * self.orientation,
            w.torques * self.torques,
            w.dof_acc * self.dof_acc,
            w.action_rate * self.action_rate,
            w.feet_air_time * self.feet_air_time,
            w.collision * self.collision,
        ]
        .map(|x| x * dt)
    }
}
