//! Task snapshots are exact: a task restored from `LocomotionTask::snapshot` into a freshly built task
//! steps bit for bit as the original (observations, rewards, done flags, states, stats), for any
//! rayon pool size; a snapshot that does not fit the task is an error naming the part.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use wary_sim::SimError;
use wary_sim::task::obs::{HEIGHTS_DIM, PRIVILEGED_DIM, PROPRIO_DIM};
use wary_sim::task::{LocomotionTask, Observations, StepOutputs, TaskConfig};
use wary_sim::terrain::TerrainConfig;

/// 4 envs, 2 per world, short episodes and frequent pushes so that resets and pushes happen.
fn cfg() -> TaskConfig {
    let mut c = TaskConfig {
        num_envs: 4,
        robots_per_world: 2,
        terrain: TerrainConfig {
            resolution: 0.1,
            tile_size: 4.0,
            levels: 2,
            columns: 2,
            border: 2.0,
            ..TerrainConfig::default()
        },
        max_init_level: 1,
        ..TaskConfig::default()
    };
    c.termination.episode_seconds = 0.8;
    c.randomization.push_interval = 0.3;
    c
}

/// Step `steps` times with actions from `rng`, returning every output and state as bits.
fn run(task: &mut LocomotionTask, rng: &mut ChaCha8Rng, steps: usize, deferred: bool) -> Vec<u32> {
    let n = task.num_envs();
    let mut actions = vec![0.0f32; n * task.action_dim()];
    let (mut p, mut t, mut h, mut m, mut s) = (
        vec![0.0; n * PROPRIO_DIM],
        vec![0.0; n * HEIGHTS_DIM],
        vec![0.0; n * HEIGHTS_DIM],
        vec![0.0; n * HEIGHTS_DIM],
        vec![0.0; n * PRIVILEGED_DIM],
    );
    let (mut r, mut te, mut tr) = (vec![0.0; n], vec![false; n], vec![false; n]);
    let mut bits = Vec::new();
    for _ in 0..steps {
        for a in &mut actions {
            *a = rng.random_range(-1.5..1.5);
        }
        task.step(
            &actions,
            StepOutputs {
                reward: &mut r,
                terminated: &mut te,
                truncated: &mut tr,
            },
        );
        if deferred {
            task.reset_done();
        }
        task.observe(Observations {
            proprio: &mut p,
            heights_true: &mut t,
            heights_noisy: &mut h,
            heights_missing: &mut m,
            privileged: &mut s,
        });
        bits.extend(
            p.iter()
                .chain(&t)
                .chain(&h)
                .chain(&m)
                .chain(&s)
                .chain(&r)
                .map(|v| v.to_bits()),
        );
        bits.extend(te.iter().chain(&tr).map(|&b| b as u32));
        for i in 0..n {
            let st = task.state(i);
            bits.extend(
                format!("{st:?}{:?}", task.world(i).0.joint_error(i % 2))
                    .bytes()
                    .map(u32::from),
            );
        }
    }
    bits.extend(format!("{:?}", task.stats()).bytes().map(u32::from));
    bits
}

fn continues_exactly(deferred: bool) {
    let (k, m) = (25, 60);
    let mut a = LocomotionTask::new(cfg(), 11).unwrap();
    a.set_deferred_reset(deferred);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    run(&mut a, &mut rng, k, deferred);
    let snap = a.snapshot();
    let rng_at = rng.clone();
    let expected = run(&mut a, &mut rng, m, deferred);
    assert!(
        a.stats().terminations + a.stats().timeouts > 0,
        "no episode ended"
    );

    let mut b = LocomotionTask::new(cfg(), 11).unwrap();
    b.restore(&snap).unwrap();
    let got = run(&mut b, &mut rng_at.clone(), m, deferred);
    assert_eq!(expected.len(), got.len());
    assert!(expected == got, "the restored task diverged");
    assert!(a.snapshot() == b.snapshot(), "final snapshots differ");
}

#[test]
fn a_restored_snapshot_continues_bit_identically() {
    continues_exactly(false);
}

#[test]
fn a_restored_snapshot_continues_bit_identically_with_deferred_resets() {
    continues_exactly(true);
}

#[test]
fn snapshots_do_not_depend_on_the_thread_count() {
    let snap = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut t = LocomotionTask::new(cfg(), 12).unwrap();
            run(&mut t, &mut ChaCha8Rng::seed_from_u64(1), 10, false);
            t.snapshot()
        })
    };
    assert!(snap(1) == snap(2));
}

fn field_of(e: SimError) -> String {
    match e {
        SimError::Snapshot { field, .. } => field,
        e => panic!("not a snapshot error: {e}"),
    }
}

#[test]
fn a_snapshot_that_does_not_fit_is_an_error_naming_the_part() {
    let mut a = LocomotionTask::new(cfg(), 13).unwrap();
    run(&mut a, &mut ChaCha8Rng::seed_from_u64(2), 3, false);
    let snap = a.snapshot();

    let mut other = cfg();
    other.termination.episode_seconds = 5.0;
    let mut b = LocomotionTask::new(other, 13).unwrap();
    assert_eq!(
        field_of(b.restore(&snap).unwrap_err()),
        "config.termination"
    );

    let mut fewer = cfg();
    fewer.num_envs = 3;
    let mut b = LocomotionTask::new(fewer, 13).unwrap();
    assert_eq!(field_of(b.restore(&snap).unwrap_err()), "config.num_envs");

    let mut b = LocomotionTask::new(cfg(), 14).unwrap();
    assert_eq!(field_of(b.restore(&snap).unwrap_err()), "seed");

    let mut b = LocomotionTask::new(cfg(), 13).unwrap();
    let before = b.snapshot();
    assert_eq!(
        field_of(b.restore(&snap[..snap.len() / 2]).unwrap_err()),
        "body"
    );
    assert_eq!(field_of(b.restore(b"garbage").unwrap_err()), "format");
    assert!(b.snapshot() == before, "a failed restore changed the task");
    b.restore(&snap).unwrap();
    assert!(b.snapshot() == snap);
}

/// Size and time of a snapshot of the default 256-env task (prints them; not a timing assertion).
#[test]
#[ignore = "builds the full default terrain; run by hand: cargo test -p wary-sim --test integration snapshot_size -- --ignored --nocapture"]
fn snapshot_size_of_256_envs() {
    let cfg = TaskConfig {
        num_envs: 256,
        ..TaskConfig::default()
    };
    let mut a = LocomotionTask::new(cfg.clone(), 0).unwrap();
    run(&mut a, &mut ChaCha8Rng::seed_from_u64(0), 20, false);
    let t = std::time::Instant::now();
    let snap = a.snapshot();
    let save = t.elapsed();
    let mut b = LocomotionTask::new(cfg, 0).unwrap();
    let t = std::time::Instant::now();
    b.restore(&snap).unwrap();
    let load = t.elapsed();
    println!(
        "256 envs: snapshot {} bytes ({:.2} MB), save {:.1} ms, restore {:.1} ms",
        snap.len(),
        snap.len() as f64 / 1e6,
        save.as_secs_f64() * 1e3,
        load.as_secs_f64() * 1e3
    );
}
