//! The health check (`HealthConfig`): an env whose physics state becomes implausible (a broken model,
//! a huge push) is quarantined at the step it happens: reported as terminated with zero reward, reset
//! inside the step (also with deferred resets), counted in `TaskStats` by cause, while the rest of the
//! batch steps on exactly as without it and nothing non-physical reaches the outputs. Healthy robots
//! are never quarantined.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::MassProperties;
use wary_sim::SimError;
use wary_sim::config::{Validate, from_toml_str};
use wary_sim::glam::Vec3;
use wary_sim::task::obs::{self, PRIVILEGED, PRIVILEGED_DIM, PROPRIO, PROPRIO_DIM};
use wary_sim::task::{HealthConfig, Implausible, LocomotionTask, TaskConfig};

use crate::task::{Buffers, small};

/// 4 envs, 2 per world: env 1 is the victim, env 0 shares its world, envs 2 and 3 live in another.
fn cfg() -> TaskConfig {
    TaskConfig {
        robots_per_world: 2,
        ..small(4)
    }
}

/// Every output is finite and physically plausible: base speeds within the health bounds, no external
/// force beyond a randomised push (~500 N), rewards bounded.
fn assert_plausible(b: &Buffers, cfg: &TaskConfig, step: usize) {
    let n = b.reward.len();
    for v in b
        .proprio
        .iter()
        .chain(&b.truth)
        .chain(&b.noisy)
        .chain(&b.missing)
        .chain(&b.privileged)
        .chain(&b.reward)
    {
        assert!(v.is_finite(), "step {step}: non-finite output");
    }
    let lin = obs::range(&PROPRIO, "base_lin_vel");
    let ang = obs::range(&PROPRIO, "base_ang_vel");
    let wrench = obs::offset(&PRIVILEGED, "external_wrench");
    for i in 0..n {
        let p = &b.proprio[i * PROPRIO_DIM..(i + 1) * PROPRIO_DIM];
        let v = Vec3::from_slice(&p[lin.clone()]) / 2.0;
        let w = Vec3::from_slice(&p[ang.clone()]) / 0.25;
        assert!(
            v.length() <= cfg.health.max_base_speed
                && w.length() <= cfg.health.max_base_angular_speed,
            "step {step}, env {i}: base velocity {v} / {w}"
        );
        let s = &b.privileged[i * PRIVILEGED_DIM..(i + 1) * PRIVILEGED_DIM];
        let f = Vec3::from_slice(&s[wrench..wrench + 3]) / 0.01;
        assert!(
            f.length() < 2000.0,
            "step {step}, env {i}: external force {f}"
        );
        assert!(
            b.reward[i].abs() < 10.0,
            "step {step}, env {i}: {}",
            b.reward[i]
        );
    }
}

/// Rows of env `i` in every output, as bits.
fn row_bits(b: &Buffers, i: usize) -> Vec<u32> {
    b.proprio[i * PROPRIO_DIM..(i + 1) * PROPRIO_DIM]
        .iter()
        .chain(&b.privileged[i * PRIVILEGED_DIM..(i + 1) * PRIVILEGED_DIM])
        .chain(std::iter::once(&b.reward[i]))
        .map(|v| v.to_bits())
        .collect()
}

/// Step a reference task and one that `perturb` breaks after its first step, with the same random
/// actions, `deferred` resets (calling `reset_done` as the adapter does); `check` sees the perturbed
/// task after each step (step index from 1). Envs 2 and 3 (the other world) must step bit for bit as in
/// the reference, and every output must stay plausible. Returns all outputs of the perturbed task.
fn perturbed_run(
    steps: usize,
    deferred: bool,
    perturb: impl Fn(&mut LocomotionTask),
    mut check: impl FnMut(&LocomotionTask, &Buffers, usize),
) -> Vec<u32> {
    let cfg = cfg();
    let n = cfg.num_envs;
    let mut reference = LocomotionTask::new(cfg.clone(), 5).unwrap();
    let mut task = LocomotionTask::new(cfg.clone(), 5).unwrap();
    reference.set_deferred_reset(deferred);
    task.set_deferred_reset(deferred);
    let (mut rb, mut b) = (Buffers::new(n), Buffers::new(n));
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut actions = vec![0.0f32; n * 16];
    let mut bits = Vec::new();
    for step in 0..=steps {
        for a in &mut actions {
            *a = rng.random_range(-0.5..0.5);
        }
        if step == 1 {
            perturb(&mut task);
        }
        rb.step(&mut reference, &actions);
        b.step(&mut task, &actions);
        if deferred {
            reference.reset_done();
            let ends = (0..n)
                .filter(|&i| task.done_flags(i).terminated() || task.done_flags(i).truncated())
                .filter(|&i| !task.done_flags(i).unhealthy())
                .count();
            // Quarantined envs were reset inside the step already.
            assert_eq!(task.reset_done(), ends, "step {step}");
            rb.observe(&mut reference);
            b.observe(&mut task);
        }
        assert_plausible(&b, &cfg, step);
        for i in [2, 3] {
            assert!(
                row_bits(&b, i) == row_bits(&rb, i),
                "step {step}: env {i} in the other world differs from the reference"
            );
            assert_eq!(task.done_flags(i), reference.done_flags(i), "step {step}");
        }
        if step >= 1 {
            check(&task, &b, step);
        }
        bits.extend((0..n).flat_map(|i| row_bits(&b, i)));
    }
    bits
}

/// A push of 100 kN (a 50 kg robot gains 40 m/s in 20 ms): the env is quarantined at that step for
/// its base speed, reported as terminated with zero reward, reset in the step (deferred mode too), and
/// then walks on healthily; the other envs are untouched.
#[test]
fn a_huge_push_is_quarantined_at_the_step_and_the_env_reset() {
    for deferred in [false, true] {
        let mut first = None;
        perturbed_run(
            12,
            deferred,
            |task| task.push(1, Vec3::new(1.0e5, 0.0, 0.0), 0.1),
            |task, b, step| {
                let d = task.done_flags(1);
                if step == 1 {
                    assert_eq!(d.implausible, Some(Implausible::BaseSpeed), "{d:?}");
                    assert!(b.terminated[1] && !b.truncated[1], "{d:?}");
                    assert_eq!(b.reward[1], 0.0);
                    first = Some(task.stats());
                    // Reset inside the step: at rest at its new spawn, the push gone.
                    let s = task.state(1);
                    assert!(s.base_linvel.length() < 1e-3, "{s:?}");
                    let (w, r) = task.world(1);
                    assert_eq!(w.robot(r).external_force, Vec3::ZERO);
                } else {
                    assert!(!d.unhealthy(), "step {step}: {d:?}");
                }
                assert!(!task.done_flags(0).unhealthy(), "env 0 at step {step}");
            },
        );
        let s = first.unwrap();
        assert_eq!(s.implausible_base_speed, 1, "{s:?}");
        assert_eq!(s.unhealthy_resets(), 1, "{s:?}");
        assert_eq!(s.terminations, 0, "{s:?}");
    }
}

/// A broken model: env 1's links lose (almost) all mass and inertia, as a URDF with zero-inertia links
/// would give them (the loader rejects such files; an exact zero would lock the links' rotation in
/// rapier, so this uses a vanishing one). Its joints fly apart at every step: it is quarantined for
/// the joint error at every step, each time reset, while the batch steps on.
#[test]
fn a_broken_link_is_quarantined_at_every_step_while_the_batch_goes_on() {
    let steps = 10;
    let mut last = None;
    perturbed_run(
        steps,
        true,
        |task| {
            let (w, r) = task.world_mut(1);
            let bodies = w.robot(r).body_handles().to_vec();
            for &h in &bodies[1..] {
                let body = &mut w.rapier_mut().bodies[h];
                let com = body.mass_properties().local_mprops.local_com;
                body.set_additional_mass_properties(
                    MassProperties::new(com, 1e-6, Vec3::splat(1e-12)),
                    true,
                );
            }
        },
        |task, b, step| {
            let d = task.done_flags(1);
            assert_eq!(d.implausible, Some(Implausible::JointError), "step {step}");
            assert!(b.terminated[1] && !b.truncated[1] && b.reward[1] == 0.0);
            assert!(!task.done_flags(0).unhealthy(), "env 0 at step {step}");
            last = Some(task.stats());
        },
    );
    let s = last.unwrap();
    assert_eq!(s.implausible_joint_error, steps as u64, "{s:?}");
    assert_eq!(s.unhealthy_resets(), steps as u64, "{s:?}");
    assert_eq!(s.terminations, 0, "{s:?}");
}

/// Quarantines do not depend on the rayon pool size.
#[test]
fn quarantines_are_the_same_for_any_thread_count() {
    let pool = |n| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .unwrap()
    };
    let single = pool(1).install(quarantine_bits);
    let double = pool(2).install(quarantine_bits);
    assert!(single == double, "1 and 2 threads differ");
}

/// All outputs of 6 steps of the 4-env task with env 1 pushed hard and one link of env 3 broken
/// after the first step.
fn quarantine_bits() -> Vec<u32> {
    let cfg = cfg();
    let n = cfg.num_envs;
    let mut task = LocomotionTask::new(cfg, 9).unwrap();
    let mut b = Buffers::new(n);
    let mut bits = Vec::new();
    for step in 0..6 {
        if step == 1 {
            task.push(1, Vec3::new(0.0, 3.0e4, 1.0e4), 0.1);
            let (w, r) = task.world_mut(3);
            let h = w.robot(r).body_handles()[5];
            let body = &mut w.rapier_mut().bodies[h];
            let com = body.mass_properties().local_mprops.local_com;
            body.set_additional_mass_properties(
                MassProperties::new(com, 1e-6, Vec3::splat(1e-12)),
                true,
            );
        }
        b.step(&mut task, &vec![0.1; n * 16]);
        bits.extend((0..n).flat_map(|i| row_bits(&b, i)));
        bits.extend(b.terminated.iter().map(|&t| t as u32));
    }
    let s = task.stats();
    assert!(s.unhealthy_resets() >= 2, "{s:?}");
    bits
}

/// Healthy robots under random actions on the mixed terrain are never quarantined.
#[test]
fn healthy_robots_are_never_quarantined() {
    let n = 32;
    let mut cfg = TaskConfig {
        num_envs: n,
        max_init_level: 9,
        ..TaskConfig::default()
    };
    cfg.randomization.push_interval = 2.0;
    let mut task = LocomotionTask::new(cfg, 11).unwrap();
    let mut b = Buffers::new(n);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut actions = vec![0.0f32; n * 16];
    for _ in 0..400 {
        for a in &mut actions {
            *a = rng.random_range(-1.5..1.5);
        }
        b.step(&mut task, &actions);
    }
    let s = task.stats();
    assert_eq!(s.unhealthy_resets(), 0, "{s:?}");
    assert!(
        s.terminations > 0,
        "the random actions should make robots fall: {s:?}"
    );
}

/// The envelope `HealthConfig`'s docs quote: the bounds off, random actions, the largest joint error,
/// penetration, base speeds and the base height range. Slow; run with `--ignored --nocapture`.
#[test]
#[ignore]
fn health_envelope() {
    let n = 64;
    let mut cfg = TaskConfig {
        num_envs: n,
        max_init_level: 9,
        ..TaskConfig::default()
    };
    let inf = f32::INFINITY;
    cfg.health = HealthConfig {
        max_joint_error: inf,
        max_base_speed: inf,
        max_base_angular_speed: inf,
        base_height: [-inf, inf],
        max_penetration: inf,
    };
    let mut task = LocomotionTask::new(cfg, 11).unwrap();
    let mut b = Buffers::new(n);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut actions = vec![0.0f32; n * 16];
    let (mut je, mut v, mut w) = (0f32, 0f32, 0f32);
    let (mut lo, mut hi) = (f32::MAX, f32::MIN);
    let mut pens = Vec::new();
    for _ in 0..1500 {
        for a in &mut actions {
            *a = rng.random_range(-1.5..1.5);
        }
        b.step(&mut task, &actions);
        for i in 0..n {
            let (world, r) = task.world(i);
            je = je.max(world.joint_error(r));
            pens.push(task.contacts(i).penetration);
            let s = task.state(i);
            v = v.max(s.base_linvel.length());
            w = w.max(s.base_angvel.length());
            let h = s.base_pos.z - task.terrain().grid().height(s.base_pos.x, s.base_pos.y);
            lo = lo.min(h);
            hi = hi.max(h);
        }
    }
    pens.sort_by(|a, b| b.total_cmp(a));
    println!(
        "joint error {je} m, penetration {} m (99.9%: {} m), base speed {v} m/s, angular {w} rad/s, \
         height [{lo}, {hi}] m, {:?}",
        pens[0],
        pens[pens.len() / 1000],
        task.stats()
    );
}

fn field_of(e: SimError) -> String {
    match e {
        SimError::InvalidConfig { field, .. } => field,
        e => panic!("not a config error: {e}"),
    }
}

/// The bounds are a documented config section; bad values are errors naming the field.
#[test]
fn health_config_is_validated_and_read_from_toml() {
    let cfg: TaskConfig =
        from_toml_str("[health]\nmax_joint_error = 0.05\nbase_height = [-0.5, inf]\n").unwrap();
    assert_eq!(cfg.health.max_joint_error, 0.05);
    assert_eq!(cfg.health.base_height, [-0.5, f32::INFINITY]);
    assert_eq!(
        cfg.health.max_penetration,
        HealthConfig::default().max_penetration
    );
    assert!(from_toml_str::<TaskConfig>("[health]\nmax_joint_eror = 0.05\n").is_err());
    let bad = |f: fn(&mut HealthConfig)| {
        let mut h = HealthConfig::default();
        f(&mut h);
        field_of(h.validate().unwrap_err())
    };
    assert_eq!(bad(|h| h.max_joint_error = 0.0), "health.max_joint_error");
    assert_eq!(
        bad(|h| h.max_base_speed = f32::NAN),
        "health.max_base_speed"
    );
    assert_eq!(
        bad(|h| h.max_base_angular_speed = -1.0),
        "health.max_base_angular_speed"
    );
    assert_eq!(bad(|h| h.max_penetration = 0.0), "health.max_penetration");
    assert_eq!(bad(|h| h.base_height = [1.0, 0.5]), "health.base_height");
    assert_eq!(
        bad(|h| h.base_height = [f32::NAN, 0.5]),
        "health.base_height"
    );
    let mut cfg = TaskConfig::default();
    cfg.health.max_joint_error = -1.0;
    assert_eq!(
        field_of(cfg.validate().unwrap_err()),
        "health.max_joint_error"
    );
}
