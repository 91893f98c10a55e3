//! Contract: the runner collects, updates, logs and checkpoints; a run killed after iteration k and
//! resumed from its last checkpoint reaches iteration n bit-for-bit equal to an uninterrupted run
//! (weights, optimizer state, learning rate, metrics); a truncated checkpoint is an error and resume
//! falls back to the previous good one; loading for evaluation never changes the file; non-finite
//! values are quarantined, skipped and counted, never silently trained on.

use std::path::PathBuf;

use rand_chacha::ChaCha8Rng;
use wary_nn::Tensor;
use wary_rl::actor_critic::{ActorCritic, ActorCriticConfig, Policy};
use wary_rl::config::RunnerConfig;
use wary_rl::env::VecEnv;
use wary_rl::envs::{Batched, Env, Pendulum, PointMass};
use wary_rl::normalizer::Normalizer;
use wary_rl::ppo::{Minibatch, Ppo, PpoConfig};
use wary_rl::rng::{stream, streams};
use wary_rl::runner::{Runner, list_checkpoints, load_for_eval};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("wary-rl-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn pendulum_runner(seed: u64, rnn: usize) -> Runner<Batched<Pendulum>, ActorCritic> {
    pendulum_runner_with(seed, rnn, 4, 0.0)
}

fn pendulum_runner_with(
    seed: u64,
    rnn: usize,
    envs: usize,
    rho: f32,
) -> Runner<Batched<Pendulum>, ActorCritic> {
    let env = Batched::new(envs, seed, |_| Pendulum::new());
    let pc = ActorCriticConfig {
        actor_hidden: vec![16],
        critic_hidden: vec![16],
        rnn_hidden: rnn,
        ..ActorCriticConfig::default()
    };
    let policy = ActorCritic::new(3, 3, 1, &pc, &mut stream(seed, streams::INIT)).unwrap();
    let rc = RunnerConfig {
        num_steps_per_env: 8,
        save_interval: 2,
        seed,
        empirical_normalization: true,
        action_noise_correlation: rho,
        ..RunnerConfig::default()
    };
    let ppo = PpoConfig {
        num_mini_batches: 2,
        num_learning_epochs: 2,
        ..PpoConfig::default()
    };
    Runner::new(env, policy, rc, ppo).unwrap()
}

#[test]
fn smoke_4_envs_8_steps() {
    let env = Batched::new(4, 3, |_| PointMass::new());
    let pc = ActorCriticConfig {
        actor_hidden: vec![8],
        critic_hidden: vec![8],
        ..ActorCriticConfig::default()
    };
    let policy = ActorCritic::new(8, 8, 2, &pc, &mut stream(3, streams::INIT)).unwrap();
    let rc = RunnerConfig {
        num_steps_per_env: 8,
        ..RunnerConfig::default()
    };
    let mut r = Runner::new(env, policy, rc, PpoConfig::default()).unwrap();
    let log = r.step_iteration().unwrap().clone();
    assert_eq!(r.global_step(), 32);
    assert_eq!(r.storage().len(), 32);
    assert_eq!(r.storage().actions.len(), 64);
    assert_eq!(log.skipped_updates, 0.0);
    for (name, v) in wary_rl::log::IterationLog::COLUMNS.iter().zip(log.values()) {
        // No episode of 200 steps ends in 8: the episode metrics are NaN until one does.
        if !["mean_return", "mean_episode_length", "termination_share"].contains(name) {
            assert!(v.is_finite(), "{name} = {v}");
        }
    }
    r.step_iteration().unwrap();
    assert_eq!(r.iteration(), 2);
    assert_eq!(r.global_step(), 64);
}

fn adam_state(r: &Runner<Batched<Pendulum>, ActorCritic>) -> Vec<(String, Tensor)> {
    let c = r.checkpoint();
    c.names()
        .filter(|n| n.starts_with("optim.") || n.starts_with("policy."))
        .map(|n| (n.to_string(), c.get(n).unwrap().clone()))
        .collect()
}

fn kill_and_resume(rnn: usize, rho: f32) {
    let (n, k) = (6, 5);
    let dir_a = tmp(&format!("resume-a-{rnn}-{rho}"));
    let dir_b = tmp(&format!("resume-b-{rnn}-{rho}"));
    let pendulum_runner = |seed, rnn| pendulum_runner_with(seed, rnn, 4, rho);
    // Uninterrupted.
    let mut a = pendulum_runner(5, rnn);
    a.log_to(&dir_a).unwrap();
    a.learn(n, |_| {}).unwrap();
    // Killed after iteration k = 5 (the last checkpoint is iteration 4; iteration 5 is lost).
    {
        let mut b = pendulum_runner(5, rnn);
        b.log_to(&dir_b).unwrap();
        for _ in 0..k {
            b.step_iteration().unwrap();
        }
    }
    let mut c = pendulum_runner(5, rnn);
    let resumed = c.resume(&dir_b).unwrap();
    assert_eq!(resumed.iteration, 4);
    assert!(resumed.skipped.is_empty());
    c.log_to(&dir_b).unwrap();
    assert_eq!(
        c.history().len(),
        4,
        "metrics.csv must be cut back to the checkpoint"
    );
    c.learn(n, |_| {}).unwrap();
    assert_eq!(c.iteration(), n);
    assert_eq!(c.global_step(), a.global_step());
    assert_eq!(
        c.ppo.learning_rate().to_bits(),
        a.ppo.learning_rate().to_bits()
    );
    assert_eq!(c.ppo.optimizer.steps(), a.ppo.optimizer.steps());
    let (sa, sc) = (adam_state(&a), adam_state(&c));
    assert_eq!(sa.len(), sc.len());
    for ((na, ta), (nc, tc)) in sa.iter().zip(&sc) {
        assert_eq!(na, nc);
        let bits = |t: &Tensor| t.data().iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(ta), bits(tc), "{na} differs after resume");
    }
    assert_eq!(a.actor_norm, c.actor_norm);
    assert_eq!(a.critic_norm, c.critic_norm);
    assert_eq!(a.history().len(), n);
    assert_eq!(c.history().len(), n);
    for (x, y) in a.history().iter().zip(c.history()) {
        assert!(x.same_metrics(y), "metrics differ:\n{x:?}\n{y:?}");
    }
    // The CSV holds each iteration once.
    let csv = std::fs::read_to_string(dir_b.join("metrics.csv")).unwrap();
    assert_eq!(csv.lines().count(), n + 1);
    let _ = std::fs::remove_dir_all(&dir_a);
    let _ = std::fs::remove_dir_all(&dir_b);
}

#[test]
fn kill_and_resume_is_bit_for_bit_feed_forward() {
    kill_and_resume(0, 0.0);
}

#[test]
fn kill_and_resume_is_bit_for_bit_recurrent() {
    kill_and_resume(8, 0.0);
}

#[test]
fn kill_and_resume_is_bit_for_bit_with_correlated_exploration_noise() {
    // The noise each env carries into its next step is part of the run's state.
    kill_and_resume(0, 0.9);
}

/// The exploration noise `z = (a − μ)/σ` of one 8-step rollout of 128 pendulums (no episode ends
/// in it): its lag-1 autocorrelation within each env and its standard deviation.
fn noise_stats(rho: f32) -> (f64, f64) {
    let (n, na) = (128, 1);
    let mut r = pendulum_runner_with(9, 0, n, rho);
    r.step_iteration().unwrap();
    let s = r.storage();
    let z: Vec<f64> = (0..s.actions.len())
        .map(|k| ((s.actions[k] - s.mu[k]) / s.sigma[k]) as f64)
        .collect();
    let steps = z.len() / (n * na);
    let (mut xy, mut xx, mut sq) = (0.0, 0.0, 0.0);
    for t in 0..steps {
        for k in 0..n * na {
            let x = z[t * n * na + k];
            sq += x * x;
            if t + 1 < steps {
                xy += x * z[(t + 1) * n * na + k];
                xx += x * x;
            }
        }
    }
    (xy / xx, (sq / z.len() as f64).sqrt())
}

#[test]
fn correlated_exploration_noise_has_the_configured_autocorrelation_and_unit_spread() {
    // 896 pairs: the estimate's standard error is about 0.01 at ρ = 0.9 and 0.03 at ρ = 0.
    let (r9, sd9) = noise_stats(0.9);
    assert!(
        (r9 - 0.9).abs() < 0.05,
        "lag-1 autocorrelation {r9} at ρ = 0.9"
    );
    assert!((sd9 - 1.0).abs() < 0.1, "spread {sd9} at ρ = 0.9");
    let (r0, sd0) = noise_stats(0.0);
    assert!(r0.abs() < 0.12, "lag-1 autocorrelation {r0} at ρ = 0");
    assert!((sd0 - 1.0).abs() < 0.1, "spread {sd0} at ρ = 0");
}

#[test]
fn a_correlated_noise_run_refuses_a_checkpoint_without_its_noise_state() {
    let mut a = pendulum_runner(2, 0);
    a.step_iteration().unwrap();
    let ckpt = a.checkpoint();
    let mut b = pendulum_runner_with(2, 0, 4, 0.5);
    let err = b.restore(&ckpt).unwrap_err().to_string();
    assert!(err.contains("runner.action_noise"), "{err}");
    let bad = RunnerConfig {
        action_noise_correlation: 1.0,
        ..RunnerConfig::default()
    };
    let err = bad.validate().unwrap_err().to_string();
    assert!(err.contains("runner.action_noise_correlation"), "{err}");
}

#[test]
fn truncated_checkpoint_errors_and_resume_falls_back() {
    let dir = tmp("truncated");
    let mut a = pendulum_runner(1, 0);
    a.log_to(&dir).unwrap();
    a.learn(4, |_| {}).unwrap();
    let cks = list_checkpoints(&dir).unwrap();
    assert_eq!(cks.iter().map(|c| c.0).collect::<Vec<_>>(), [4, 2]);
    let newest = &cks[0].1;
    let bytes = std::fs::read(newest).unwrap();
    std::fs::write(newest, &bytes[..bytes.len() / 2]).unwrap();
    let err = wary_nn::Checkpoint::load(newest).unwrap_err().to_string();
    assert!(
        err.contains("model_000004"),
        "error must name the file: {err}"
    );
    let mut b = pendulum_runner(1, 0);
    let r = b.resume(&dir).unwrap();
    assert_eq!(r.iteration, 2);
    assert_eq!(r.skipped.len(), 1);
    assert_eq!(&r.skipped[0].0, newest);
    // With every checkpoint broken, resume is an error.
    let older = &cks[1].1;
    std::fs::write(older, b"garbage").unwrap();
    let mut c = pendulum_runner(1, 0);
    assert!(matches!(
        c.resume(&dir),
        Err(wary_rl::Error::NoCheckpoint { tried: 2, .. })
    ));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn eval_loading_never_changes_the_file() {
    let dir = tmp("eval");
    let mut a = pendulum_runner(2, 0);
    a.log_to(&dir).unwrap();
    a.learn(2, |_| {}).unwrap();
    let path = list_checkpoints(&dir).unwrap()[0].1.clone();
    let before = std::fs::read(&path).unwrap();
    let mtime = std::fs::metadata(&path).unwrap().modified().unwrap();
    let pc = ActorCriticConfig {
        actor_hidden: vec![16],
        critic_hidden: vec![16],
        ..ActorCriticConfig::default()
    };
    let mut p = ActorCritic::new(3, 3, 1, &pc, &mut stream(99, streams::INIT)).unwrap();
    let mut norm = Normalizer::new(3, false);
    let it = load_for_eval(&path, &mut p, &mut norm).unwrap();
    assert_eq!(it, 2);
    assert_eq!(norm, a.actor_norm);
    for ((_, n, x), (_, _, y)) in p.params().iter().zip(a.policy.params().iter()) {
        assert_eq!(x, y, "{n}");
    }
    assert_eq!(std::fs::read(&path).unwrap(), before);
    assert_eq!(std::fs::metadata(&path).unwrap().modified().unwrap(), mtime);
    // A mismatched policy is an error, and the file is still untouched.
    let mut wrong = ActorCritic::new(
        3,
        3,
        1,
        &ActorCriticConfig {
            actor_hidden: vec![7],
            ..pc
        },
        &mut stream(0, 3),
    )
    .unwrap();
    assert!(load_for_eval(&path, &mut wrong, &mut Normalizer::new(3, true)).is_err());
    assert_eq!(std::fs::read(&path).unwrap(), before);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Pendulum that emits a NaN reward once, from env 1 at its 5th step.
#[derive(Clone, Debug, Default)]
struct Faulty {
    inner: Pendulum,
    index: usize,
    steps: usize,
}

impl Env for Faulty {
    fn actor_dim(&self) -> usize {
        3
    }
    fn action_dim(&self) -> usize {
        1
    }
    fn max_episode_steps(&self) -> usize {
        200
    }
    fn reset(&mut self, rng: &mut ChaCha8Rng) {
        self.inner.reset(rng);
    }
    fn step(&mut self, a: &[f32], rng: &mut ChaCha8Rng) -> (f32, bool) {
        self.steps += 1;
        let (r, t) = self.inner.step(a, rng);
        if self.index == 1 && self.steps == 5 {
            (f32::NAN, t)
        } else {
            (r, t)
        }
    }
    fn observe(&self, a: &mut [f32], c: &mut [f32]) {
        self.inner.observe(a, c);
    }
    fn state(&self) -> Vec<f64> {
        let mut s = self.inner.state();
        s.push(self.steps as f64);
        s
    }
    fn set_state(&mut self, s: &[f64]) -> bool {
        self.steps = s[2] as usize;
        self.inner.set_state(&s[..2])
    }
}

#[test]
fn nonfinite_reward_quarantines_the_env_and_is_counted() {
    let env = Batched::new(4, 0, |index| Faulty {
        index,
        ..Faulty::default()
    });
    let pc = ActorCriticConfig {
        actor_hidden: vec![8],
        critic_hidden: vec![8],
        ..ActorCriticConfig::default()
    };
    let policy = ActorCritic::new(3, 3, 1, &pc, &mut stream(0, streams::INIT)).unwrap();
    let rc = RunnerConfig {
        num_steps_per_env: 8,
        ..RunnerConfig::default()
    };
    let mut r = Runner::new(env, policy, rc, PpoConfig::default()).unwrap();
    let log = r.step_iteration().unwrap().clone();
    assert_eq!(r.nonfinite_envs(), 1);
    assert_eq!(log.nonfinite_envs, 1.0);
    let s = r.storage();
    let k = 4 * 4 + 1; // step 5 (t = 4) of env 1
    assert!(s.terminated[k] && !s.truncated[k] && s.rewards[k] == 0.0);
    assert!(s.rewards.iter().all(|x| x.is_finite()));
    assert!(r.policy.params().iter().all(|(_, _, t)| t.is_finite()));
}

#[test]
fn nonfinite_gradients_skip_the_update_and_leave_the_weights() {
    let mut r = pendulum_runner(0, 0);
    r.collect().unwrap();
    let mut b = Minibatch::default();
    let rows: Vec<usize> = (0..8).collect();
    b.gather(r.storage(), &rows);
    b.advantages[3] = f32::NAN;
    let before = r.policy.params().clone();
    let mut ppo = Ppo::new(PpoConfig::default(), &r.policy).unwrap();
    let err = ppo.step_minibatch(&mut r.policy, &b).unwrap_err();
    assert!(err.contains("non-finite"), "{err}");
    for ((_, n, x), (_, _, y)) in r.policy.params().iter().zip(before.iter()) {
        assert_eq!(x, y, "{n} changed by a skipped update");
    }
    assert_eq!(ppo.optimizer.steps(), 0);
}

#[test]
fn configs_reject_unknown_fields_and_name_bad_ones() {
    use wary_rl::config::TrainConfig;
    let p = std::path::Path::new("x.toml");
    assert!(
        TrainConfig::from_toml("[ppo]\nclip_parm = 0.1\n", p)
            .unwrap_err()
            .to_string()
            .contains("clip_parm")
    );
    let e = TrainConfig::from_toml("[ppo]\nclip_param = -1.0\n", p)
        .unwrap_err()
        .to_string();
    assert!(e.contains("ppo.clip_param"), "{e}");
    let e = TrainConfig::from_toml("[runner]\nnum_steps_per_env = 0\n", p)
        .unwrap_err()
        .to_string();
    assert!(e.contains("runner.num_steps_per_env"), "{e}");
    let d = TrainConfig::default();
    assert_eq!(TrainConfig::from_toml(&d.to_toml(), p).unwrap(), d);
    let c = PpoConfig::default();
    assert_eq!(
        (
            c.clip_param,
            c.value_loss_coef,
            c.entropy_coef,
            c.gamma,
            c.lam
        ),
        (0.2, 1.0, 0.01, 0.99, 0.95)
    );
    assert_eq!(
        (
            c.num_learning_epochs,
            c.num_mini_batches,
            c.learning_rate,
            c.desired_kl,
            c.max_grad_norm
        ),
        (5, 4, 1e-3, 0.01, 1.0)
    );
}

#[test]
fn same_seed_same_run() {
    let mut a = pendulum_runner(9, 0);
    let mut b = pendulum_runner(9, 0);
    for _ in 0..2 {
        let (x, y) = (
            a.step_iteration().unwrap().clone(),
            b.step_iteration().unwrap().clone(),
        );
        assert!(x.same_metrics(&y));
    }
    assert_eq!(a.env.observations(), b.env.observations());
}

#[test]
fn a_warm_start_takes_the_learnt_state_and_keeps_its_own_counters() {
    let dir = tmp("warm");
    let mut a = pendulum_runner(5, 0);
    a.log_to(&dir).unwrap();
    a.learn(4, |_| {}).unwrap();
    let path = list_checkpoints(&dir).unwrap()[0].1.clone();
    let ckpt = wary_nn::Checkpoint::load(&path).unwrap();
    // Another seed: another initial network, other RNG streams.
    let mut b = pendulum_runner(9, 0);
    assert_ne!(adam_state(&a), adam_state(&b));
    assert_eq!(b.warm_start(&ckpt).unwrap(), 4);
    assert_eq!(
        adam_state(&a),
        adam_state(&b),
        "weights and Adam moments come from the checkpoint"
    );
    assert_eq!(
        b.ppo.learning_rate().to_bits(),
        a.ppo.learning_rate().to_bits()
    );
    assert_eq!(b.ppo.optimizer.steps(), a.ppo.optimizer.steps());
    assert_eq!(a.actor_norm, b.actor_norm);
    assert_eq!(a.critic_norm, b.critic_norm);
    assert_eq!(b.iteration(), 0, "the warm-started run counts from 0");
    assert_eq!(b.global_step(), 0);
    assert!(b.history().is_empty());
    // It trains on from there.
    b.step_iteration().unwrap();
    assert_eq!(b.iteration(), 1);
    assert_ne!(adam_state(&a), adam_state(&b));

    // A policy of another shape is refused, naming the tensor, and nothing changes.
    let env = Batched::new(4, 5, |_| Pendulum::new());
    let pc = ActorCriticConfig {
        actor_hidden: vec![32],
        critic_hidden: vec![16],
        ..ActorCriticConfig::default()
    };
    let policy = ActorCritic::new(3, 3, 1, &pc, &mut stream(5, streams::INIT)).unwrap();
    let mut c = Runner::new(env, policy, RunnerConfig::default(), PpoConfig::default()).unwrap();
    let before = c.checkpoint();
    let err = c.warm_start(&ckpt).unwrap_err().to_string();
    assert!(err.contains("policy.actor.0.weight"), "{err}");
    let after = c.checkpoint();
    for n in before.names() {
        assert_eq!(
            before.get(n),
            after.get(n),
            "{n} changed by a failed warm start"
        );
    }

    // An export (weights only) is not a run checkpoint.
    let mut only_weights = wary_nn::Checkpoint::new();
    only_weights.insert_params("policy", a.policy.params());
    let err = b.warm_start(&only_weights).unwrap_err().to_string();
    assert!(err.contains("run checkpoint"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
