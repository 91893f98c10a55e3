//! Gymnasium's `Pendulum-v1`, exactly.

use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use super::Env;

/// Gymnasium `Pendulum-v1`: g = 10, m = l = 1, dt = 0.05, max speed 8, max torque 2; reward
/// `−(θ² + 0.1 θ̇² + 0.001 u²)` with θ normalised to `[−π, π)`; 200-step episodes (truncated, never
/// terminated); start θ ~ U[−π, π], θ̇ ~ U[−1, 1].
///
/// Observation `[cos θ, sin θ, θ̇]`, action `[u]` (clipped to ±2). Dynamics are computed in f64 like
/// Gymnasium's NumPy code; observations and rewards are returned as f32.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Pendulum {
    /// Angle θ (0 = upright).
    pub theta: f64,
    /// Angular velocity θ̇.
    pub theta_dot: f64,
}

impl Pendulum {
    /// Gravity.
    pub const G: f64 = 10.0;
    /// Mass.
    pub const M: f64 = 1.0;
    /// Length.
    pub const L: f64 = 1.0;
    /// Time step.
    pub const DT: f64 = 0.05;
    /// Velocity bound.
    pub const MAX_SPEED: f64 = 8.0;
    /// Torque bound.
    pub const MAX_TORQUE: f64 = 2.0;
    /// Episode length.
    pub const EPISODE_STEPS: usize = 200;

    /// A pendulum at rest, upright (call [`Env::reset`] to randomise).
    pub fn new() -> Self {
        Self::default()
    }

    /// `((x + π) mod 2π) − π` with Python's floored modulo.
    pub fn angle_normalize(x: f64) -> f64 {
        use std::f64::consts::PI;
        (x + PI).rem_euclid(2.0 * PI) - PI
    }

    /// One step of the dynamics with torque `u` (an f32 action, as Gymnasium receives it); returns
    /// the reward.
    ///
    /// NumPy ≥ 2 evaluates the torque terms `0.001·u²` and `3/(m l²)·u` in f32 (the action's dtype)
    /// and the rest in f64; this does the same, so trajectories match Gymnasium to f64 rounding.
    pub fn advance(&mut self, u: f32) -> f64 {
        let u = u.clamp(-Self::MAX_TORQUE as f32, Self::MAX_TORQUE as f32);
        let (th, thdot) = (self.theta, self.theta_dot);
        let u_cost = (0.001f32 * (u * u)) as f64;
        let torque = ((3.0 / (Self::M * Self::L.powi(2))) as f32 * u) as f64;
        let costs = Self::angle_normalize(th).powi(2) + 0.1 * thdot.powi(2) + u_cost;
        let newthdot = thdot + (3.0 * Self::G / (2.0 * Self::L) * th.sin() + torque) * Self::DT;
        let newthdot = newthdot.clamp(-Self::MAX_SPEED, Self::MAX_SPEED);
        self.theta = th + newthdot * Self::DT;
        self.theta_dot = newthdot;
        -costs
    }
}

impl Env for Pendulum {
    fn actor_dim(&self) -> usize {
        3
    }

    fn action_dim(&self) -> usize {
        1
    }

    fn max_episode_steps(&self) -> usize {
        Self::EPISODE_STEPS
    }

    fn reset(&mut self, rng: &mut ChaCha8Rng) {
        use std::f64::consts::PI;
        self.theta = rng.random_range(-PI..PI);
        self.theta_dot = rng.random_range(-1.0..1.0);
    }

    fn step(&mut self, action: &[f32], _rng: &mut ChaCha8Rng) -> (f32, bool) {
        // A NaN action stays NaN through the clip, as in NumPy; the runner's guards catch it.
        (self.advance(action[0]) as f32, false)
    }

    fn observe(&self, actor: &mut [f32], critic: &mut [f32]) {
        let o = [
            self.theta.cos() as f32,
            self.theta.sin() as f32,
            self.theta_dot as f32,
        ];
        actor.copy_from_slice(&o);
        critic.copy_from_slice(&o);
    }

    fn state(&self) -> Vec<f64> {
        vec![self.theta, self.theta_dot]
    }

    fn set_state(&mut self, state: &[f64]) -> bool {
        if let [th, thdot] = *state {
            self.theta = th;
            self.theta_dot = thdot;
            true
        } else {
            false
        }
    }
}
