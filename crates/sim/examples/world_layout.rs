//! One rapier world per robot versus all robots in one world: physics steps per second of N robots
//! holding their pose with PD torques and targets changing at 50 Hz, on flat ground, one thread.
//!
//! `cargo run --release -p wary-sim --example world_layout -- 64`

use std::time::Instant;

use glam::Vec3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use wary_sim::robot::{NUM_JOINTS, RobotConfig, RobotModel};
use wary_sim::world::{Ground, PhysicsConfig, RobotState, RobotWorld};

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|v| v.parse().ok())
        .unwrap_or(16);
    let steps = 400usize;
    let model = RobotModel::anymal_d();
    let robot = RobotConfig::default();
    let physics = PhysicsConfig::default();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut targets = vec![[0.0f32; NUM_JOINTS]; n];
    let new_targets = |rng: &mut ChaCha8Rng, t: &mut Vec<[f32; NUM_JOINTS]>| {
        for tt in t.iter_mut() {
            for k in 0..NUM_JOINTS {
                tt[k] = robot.default_pose[k] + rng.random_range(-0.2..0.2);
            }
        }
    };

    // (a) one world per robot.
    let ground = Ground::flat(100.0);
    let mut worlds: Vec<RobotWorld> = (0..n)
        .map(|i| {
            RobotWorld::new(
                model.clone(),
                &ground,
                &physics,
                &robot,
                Vec3::new(2.0 * i as f32, 0.0, 0.6),
            )
        })
        .collect();
    let t0 = Instant::now();
    for s in 0..steps {
        if s % 4 == 0 {
            new_targets(&mut rng, &mut targets);
        }
        for (w, t) in worlds.iter_mut().zip(&targets) {
            w.step(std::slice::from_ref(t), &robot, &mut [true]);
        }
    }
    let per_world = (n * steps) as f64 / t0.elapsed().as_secs_f64();

    // (b) all robots in one world.
    let starts: Vec<Vec3> = (0..n)
        .map(|i| Vec3::new(2.0 * i as f32, 0.0, 0.6))
        .collect();
    let mut world = RobotWorld::with_robots(model.clone(), &ground, &physics, &robot, &starts);
    let mut ok = vec![true; n];
    let t0 = Instant::now();
    for s in 0..steps {
        if s % 4 == 0 {
            new_targets(&mut rng, &mut targets);
        }
        world.step(&targets, &robot, &mut ok);
    }
    let one_world = (n * steps) as f64 / t0.elapsed().as_secs_f64();
    let mut st = RobotState::default();
    let z: f32 = (0..n)
        .map(|r| {
            world.state(r, &mut st);
            st.base_pos.z
        })
        .sum::<f32>()
        / n as f32;
    println!(
        "world_layout: {n} robots, {steps} physics steps: one world each {per_world:.0} robot-steps/s, all in one world {one_world:.0} robot-steps/s (mean base z {z:.3})"
    );
}
