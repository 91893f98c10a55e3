//! Contract: `Pendulum` reproduces Gymnasium's `Pendulum-v1` trajectory (observations, rewards,
//! truncation at 200 steps); `PointMass` terminates on the goal and on the forbidden disc and truncates
//! at its time limit; `Batched` auto-resets and is reproducible from its seed.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use wary_rl::env::{ACTOR, VecEnv};
use wary_rl::envs::{Batched, Env, Pendulum, PointMass};

/// Golden from Gymnasium 1.4.0 (NumPy 2):
/// ```python
/// import gymnasium as gym, numpy as np
/// env = gym.make("Pendulum-v1"); env.reset(seed=0); env.unwrapped.state = np.array([2.5, -0.7])
/// for t in range(200):
///     o, r, term, trunc, _ = env.step(np.array([2.5 * np.sin(0.37 * t)], dtype=np.float32))
/// ```
#[test]
fn pendulum_matches_gymnasium_trajectory() {
    // Gymnasium's f32 observations, printed as f64.
    let golden: &[(usize, [f64; 3], f64)] = &[
        (
            0,
            [-0.7935654520988464, 0.6084848642349243, -0.2511458992958069],
            -6.299,
        ),
        (
            1,
            [-0.8038190603256226, 0.5948739051818848, 0.34082356095314026],
            -6.194495924362434,
        ),
        (
            2,
            [-0.8336474895477295, 0.5522968769073486, 1.0398370027542114],
            -6.28689724491263,
        ),
        (
            50,
            [-0.8154448866844177, -0.5788347125053406, -2.058070659637451],
            -6.0697826239607,
        ),
        (
            150,
            [-0.732250452041626, -0.6810354590415955, -1.4170022010803223],
            -5.426006071656136,
        ),
        (
            198,
            [-0.8736376762390137, 0.4865770637989044, 0.05077199637889862],
            -6.925589541789809,
        ),
        (
            199,
            [
                -0.8764380216598511,
                0.48151472210884094,
                0.11570478230714798,
            ],
            -6.939186266166536,
        ),
    ];
    let mut p = Pendulum {
        theta: 2.5,
        theta_dot: -0.7,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let (mut o, mut c) = ([0.0f32; 3], [0.0f32; 3]);
    let mut k = 0;
    for t in 0..200 {
        let u = (2.5 * (0.37 * t as f64).sin()) as f32;
        let before = p.clone();
        let (r, term) = p.step(&[u], &mut rng);
        assert!(!term);
        let mut q = before;
        let r64 = q.advance(u);
        assert_eq!(r, r64 as f32);
        p.observe(&mut o, &mut c);
        if k < golden.len() && golden[k].0 == t {
            let (_, go, gr) = golden[k];
            for j in 0..3 {
                assert!(
                    (o[j] as f64 - go[j]).abs() <= 2e-6,
                    "t={t} obs[{j}] {} vs gymnasium {}",
                    o[j],
                    go[j]
                );
            }
            assert!(
                (r64 - gr).abs() <= 1e-9 * gr.abs().max(1.0),
                "t={t} reward {r64} vs gymnasium {gr}"
            );
            k += 1;
        }
    }
    assert_eq!(k, golden.len());
    assert_eq!(p.max_episode_steps(), 200);
}

#[test]
fn pendulum_angle_normalize_is_floored_modulo() {
    use std::f64::consts::PI;
    assert!((Pendulum::angle_normalize(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
    assert!((Pendulum::angle_normalize(-3.0 * PI / 2.0) - PI / 2.0).abs() < 1e-12);
    assert_eq!(Pendulum::angle_normalize(0.0), 0.0);
}

#[test]
fn batched_pendulum_truncates_at_200_and_auto_resets() {
    let mut env = Batched::new(3, 7, |_| Pendulum::new());
    let actions = vec![0.0f32; 3];
    for t in 1..=200 {
        let r = env.step(&actions);
        assert!(r.terminated.iter().all(|&x| !x));
        assert_eq!(r.truncated.iter().all(|&x| x), t == 200, "step {t}");
        if t == 200 {
            // final_obs holds the end of the episode, obs the start of the next one.
            assert_ne!(r.final_obs.get(ACTOR), r.obs.get(ACTOR));
        }
    }
    assert!(env.episode_steps().iter().all(|&s| s == 0));
}

#[test]
fn batched_is_reproducible_from_its_seed_and_streams_differ_per_env() {
    let a = Batched::new(4, 11, |_| Pendulum::new());
    let b = Batched::new(4, 11, |_| Pendulum::new());
    let c = Batched::new(4, 12, |_| Pendulum::new());
    assert_eq!(a.observations(), b.observations());
    assert_ne!(a.observations(), c.observations());
    let o = a.observations().get(ACTOR);
    assert_ne!(&o[0..3], &o[3..6], "envs 0 and 1 share a stream");
}

#[test]
fn point_mass_terminates_on_goal_and_on_disc_and_truncates() {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    // Straight into the disc.
    let mut p = PointMass {
        pos: [-0.5, 0.0],
        vel: [0.0; 2],
        goal: [1.0, 0.0],
    };
    let mut ended = None;
    for t in 0..100 {
        let (r, term) = p.step(&[1.0, 0.0], &mut rng);
        if term {
            ended = Some((t, r));
            break;
        }
    }
    let (_, r) = ended.expect("never entered the disc");
    assert!(r < -0.5, "disc penalty missing: {r}");
    // Next to the goal.
    let mut p = PointMass {
        pos: [0.95, 0.5],
        vel: [0.0; 2],
        goal: [1.0, 0.5],
    };
    let (r, term) = p.step(&[0.0, 0.0], &mut rng);
    assert!(term && r > 0.5, "goal bonus missing: {r}");
    // Standing still is truncated at the time limit.
    let mut env = Batched::new(2, 0, |_| PointMass::new());
    let zeros = vec![0.0f32; 4];
    for t in 1..=PointMass::EPISODE_STEPS {
        let r = env.step(&zeros);
        assert!(r.terminated.iter().all(|&x| !x));
        assert_eq!(r.truncated[0], t == PointMass::EPISODE_STEPS);
    }
}
