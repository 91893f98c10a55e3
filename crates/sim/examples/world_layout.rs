//! One rapier world per robot versus all robots in one world: physics steps per second of N robots
//! holding their pose with PD torques and targets changing at 50 Hz, on flat ground, one thread.
//!
//! `cargo run --release -p wary-sim --example world_layout -- 64`

use std::time::Instant;

use glam::{Quat, Vec3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::*;
use wary_sim::robot::{NUM_JOINTS, RobotConfig, RobotModel, pd_torque};
use wary_sim::world::{Ground, PhysicsConfig, RobotWorld};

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
            w.step(t, &robot);
        }
    }
    let per_world = (n * steps) as f64 / t0.elapsed().as_secs_f64();

    // (b) all robots in one world: the same template inserted n times, PD computed the same way.
    let mut world = PhysicsWorld::new();
    world.gravity = Vec3::new(0.0, 0.0, -9.81);
    world.integration_parameters.dt = physics.dt;
    world.integration_parameters.num_solver_iterations = physics.solver_iterations;
    world.integration_parameters.num_internal_pgs_iterations = physics.pgs_iterations;
    world.integration_parameters.warmstart_joints = physics.warmstart_joints;
    world.integration_parameters.max_ccd_substeps = 0;
    world.insert_collider(
        ColliderBuilder::cuboid(200.0, 200.0, 0.5)
            .translation(Vec3::new(0.0, 0.0, -0.5))
            .collision_groups(InteractionGroups::new(
                Group::GROUP_2,
                Group::GROUP_1,
                InteractionTestMode::And,
            ))
            .build(),
        None,
    );
    let poses = model.body_poses(&robot.default_pose);
    let mut robots = Vec::new();
    for i in 0..n {
        let handles = model.rapier_template().clone().insert_using_impulse_joints(
            &mut world.bodies,
            &mut world.colliders,
            &mut world.impulse_joints,
        );
        let bodies: Vec<RigidBodyHandle> = handles.links.iter().map(|l| l.body).collect();
        let base = Vec3::new(2.0 * i as f32, 0.0, 0.6);
        for (b, h) in bodies.iter().enumerate() {
            let p = &poses[b];
            world.bodies[*h].set_position(
                Pose::from_parts(base + p.pos.as_vec3(), p.rot.as_quat()),
                true,
            );
        }
        robots.push(bodies);
    }
    let t0 = Instant::now();
    for s in 0..steps {
        if s % 4 == 0 {
            new_targets(&mut rng, &mut targets);
        }
        for (bodies, t) in robots.iter().zip(&targets) {
            for h in bodies {
                world.bodies[*h].reset_torques(false);
            }
            for (k, j) in model.joints.iter().enumerate() {
                let (rp, rc) = (
                    *world.bodies[bodies[j.parent]].rotation(),
                    *world.bodies[bodies[j.child]].rotation(),
                );
                let frame: Quat = rp * j.rot;
                let rel = frame.inverse() * rc;
                let q = 2.0 * Vec3::new(rel.x, rel.y, rel.z).dot(j.axis).atan2(rel.w);
                let axis = frame * j.axis;
                let qd = (world.bodies[bodies[j.child]].angvel()
                    - world.bodies[bodies[j.parent]].angvel())
                .dot(axis);
                let tau = pd_torque(&robot, 1.0, t[k], q, qd);
                world.bodies[bodies[j.child]].add_torque(tau * axis, false);
                world.bodies[bodies[j.parent]].add_torque(-tau * axis, false);
            }
        }
        world.step();
    }
    let one_world = (n * steps) as f64 / t0.elapsed().as_secs_f64();
    let z: f32 = robots
        .iter()
        .map(|b| world.bodies[b[0]].translation().z)
        .sum::<f32>()
        / n as f32;
    println!(
        "world_layout: {n} robots, {steps} physics steps: one world each {per_world:.0} robot-steps/s, all in one world {one_world:.0} robot-steps/s (mean base z {z:.3})"
    );
}
