//! `TaskEnv::save_state` / `load_state` are exact: a `TaskEnv` restored from a checkpoint (written to
//! safetensors bytes and read back) into a freshly built env continues bit for bit, and a checkpoint
//! that does not fit is an error naming the key.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use wary::env::{ObsSpec, TaskEnv};
use wary_nn::Checkpoint;
use wary_rl::env::{CRITIC, VecEnv};
use wary_sim::task::TaskConfig;
use wary_sim::terrain::TerrainConfig;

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
    c
}

fn run(env: &mut TaskEnv, rng: &mut ChaCha8Rng, steps: usize) -> Vec<u32> {
    let mut actions = vec![0.0f32; env.num_envs() * env.action_dim()];
    let mut bits = Vec::new();
    for _ in 0..steps {
        for a in &mut actions {
            *a = rng.random_range(-1.5..1.5);
        }
        let res = env.step(&actions);
        bits.extend(res.rewards.iter().map(|v| v.to_bits()));
        bits.extend(
            res.terminated
                .iter()
                .chain(&res.truncated)
                .map(|&b| b as u32),
        );
        bits.extend(format!("{:?}", res.obs).bytes().map(u32::from));
        // Rows of `final_obs` are specified only where an episode ended.
        for i in 0..res.rewards.len() {
            if res.terminated[i] || res.truncated[i] {
                bits.extend(res.final_obs.row(CRITIC, i).iter().map(|v| v.to_bits()));
            }
        }
    }
    bits
}

#[test]
fn a_loaded_env_state_continues_bit_identically() {
    let mut a = TaskEnv::new(cfg(), ObsSpec::teacher(), 5).unwrap();
    a.reset();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    run(&mut a, &mut rng, 20);
    let mut ckpt = Checkpoint::new();
    a.save_state(&mut ckpt, "env");
    let bytes = ckpt.to_bytes().unwrap();
    let obs_at = a.observations().clone();
    let expected = run(&mut a, &mut rng.clone(), 40);

    let ckpt = Checkpoint::from_bytes(&bytes, "mem.safetensors".as_ref()).unwrap();
    // Built with another seed: the checkpoint's seed wins.
    let mut b = TaskEnv::new(cfg(), ObsSpec::teacher(), 77).unwrap();
    b.load_state(&ckpt, "env").unwrap();
    assert!(
        *b.observations() == obs_at,
        "observations right after the load differ"
    );
    let got = run(&mut b, &mut rng, 40);
    assert!(expected == got, "the loaded env diverged");
}

#[test]
fn a_checkpoint_that_does_not_fit_names_the_key() {
    let a = TaskEnv::new(cfg(), ObsSpec::teacher(), 5).unwrap();
    let mut ckpt = Checkpoint::new();
    a.save_state(&mut ckpt, "env");
    let mut other = cfg();
    other.num_envs = 2;
    let mut b = TaskEnv::new(other, ObsSpec::teacher(), 5).unwrap();
    let e = b.load_state(&ckpt, "env").unwrap_err().to_string();
    assert!(e.contains("env.snapshot") && e.contains("num_envs"), "{e}");
    let mut bad = ckpt.clone();
    bad.set_meta("env.format", "wary-task-env/unknown-9");
    let e = b.load_state(&bad, "env").unwrap_err().to_string();
    assert!(e.contains("env.format"), "{e}");
    let mut bad = ckpt.clone();
    bad.set_meta("env.snapshot_bytes", "5");
    let e = b.load_state(&bad, "env").unwrap_err().to_string();
    assert!(e.contains("env.snapshot"), "{e}");
}

#[test]
fn a_legacy_levels_checkpoint_restores_the_curriculum() {
    let mut ckpt = Checkpoint::new();
    ckpt.set_meta("env.format", wary::env::LEGACY_LEVELS_FORMAT);
    ckpt.set_meta("env.seed", "7");
    ckpt.set_meta("env.levels", "1,0,1,1");
    let mut b = TaskEnv::new(cfg(), ObsSpec::teacher(), 5).unwrap();
    b.load_state(&ckpt, "env").unwrap();
    let levels: Vec<usize> = (0..4).map(|i| b.task().level(i)).collect();
    assert_eq!(levels, [1, 0, 1, 1]);
    ckpt.set_meta("env.levels", "1,0,9,1");
    let e = b.load_state(&ckpt, "env").unwrap_err().to_string();
    assert!(e.contains("env.levels"), "{e}");
}
