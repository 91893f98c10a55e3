//! A 2-D point mass that must reach a goal without entering a forbidden disc.

use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use super::Env;

/// A point mass on the plane, pushed by a bounded acceleration.
///
/// - Start near `(−1, y₀)`, goal near `(1, y_g)` with `y₀, y_g ~ U[−0.5, 0.5]`; a forbidden disc of
///   radius [`PointMass::DISC_RADIUS`] sits at the origin, between them.
/// - Action `[a_x, a_y]` clipped to `[−1, 1]`; `v ← 0.95 v + a·dt`, `|v| ≤ 1`, `p ← p + v·dt`, dt 0.1.
/// - Reward: progress toward the goal (`d_prev − d`, dense but small), `−0.01` per step, `+1` and
///   **terminated** on reaching the goal (distance < 0.1), `−1` and **terminated** on entering the disc;
///   **truncated** after 100 steps.
/// - Observation (8): position, velocity, goal − position, position − disc centre.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointMass {
    /// Position.
    pub pos: [f64; 2],
    /// Velocity.
    pub vel: [f64; 2],
    /// Goal.
    pub goal: [f64; 2],
}

impl PointMass {
    /// Radius of the forbidden disc at the origin.
    pub const DISC_RADIUS: f64 = 0.3;
    /// Distance at which the goal counts as reached.
    pub const GOAL_RADIUS: f64 = 0.1;
    /// Time step.
    pub const DT: f64 = 0.1;
    /// Episode length.
    pub const EPISODE_STEPS: usize = 100;

    /// A point mass at the origin (call [`Env::reset`]).
    pub fn new() -> Self {
        Self::default()
    }

    fn dist_goal(&self) -> f64 {
        (self.goal[0] - self.pos[0]).hypot(self.goal[1] - self.pos[1])
    }
}

impl Env for PointMass {
    fn actor_dim(&self) -> usize {
        8
    }

    fn action_dim(&self) -> usize {
        2
    }

    fn max_episode_steps(&self) -> usize {
        Self::EPISODE_STEPS
    }

    fn reset(&mut self, rng: &mut ChaCha8Rng) {
        self.pos = [-1.0, rng.random_range(-0.5..0.5)];
        self.vel = [0.0, 0.0];
        self.goal = [1.0, rng.random_range(-0.5..0.5)];
    }

    fn step(&mut self, action: &[f32], _rng: &mut ChaCha8Rng) -> (f32, bool) {
        let before = self.dist_goal();
        for k in 0..2 {
            let a = (action[k] as f64).clamp(-1.0, 1.0);
            self.vel[k] = 0.95 * self.vel[k] + a * Self::DT;
        }
        let speed = self.vel[0].hypot(self.vel[1]);
        if speed > 1.0 {
            self.vel = [self.vel[0] / speed, self.vel[1] / speed];
        }
        for k in 0..2 {
            self.pos[k] += self.vel[k] * Self::DT;
        }
        let after = self.dist_goal();
        let mut r = (before - after) - 0.01;
        let mut done = false;
        if after < Self::GOAL_RADIUS {
            r += 1.0;
            done = true;
        } else if self.pos[0].hypot(self.pos[1]) < Self::DISC_RADIUS {
            r -= 1.0;
            done = true;
        }
        (r as f32, done)
    }

    fn observe(&self, actor: &mut [f32], critic: &mut [f32]) {
        let o = [
            self.pos[0],
            self.pos[1],
            self.vel[0],
            self.vel[1],
            self.goal[0] - self.pos[0],
            self.goal[1] - self.pos[1],
            self.pos[0],
            self.pos[1],
        ]
        .map(|x| x as f32);
        actor.copy_from_slice(&o);
        critic.copy_from_slice(&o);
    }

    fn state(&self) -> Vec<f64> {
        [self.pos, self.vel, self.goal].concat()
    }

    fn set_state(&mut self, s: &[f64]) -> bool {
        if s.len() != 6 {
            return false;
        }
        self.pos = [s[0], s[1]];
        self.vel = [s[2], s[3]];
        self.goal = [s[4], s[5]];
        true
    }
}
