//! Contract of the training steps on a synthetic setting (no physics).
//!
//! A hidden variable `z ~ U(−1, 1)` is drawn per episode; the true heights are `z` plus a fixed
//! pattern, the privileged state is `z·cos(0.7 i)`, and the teacher acts `a_i = z·cos(i)`. The student sees
//! the heights through noise made of a part common to all points of a step (which only averaging over
//! time removes) and an independent part per point, each with σ = 0.02 in quiet episodes and σ = 1.0 in noisy ones (half of them, at random).
//!
//! - Distillation (tiny config, 600 chunks of 8 steps × 16 envs, truncated BPTT across chunks, a few
//!   seconds) drives the action MSE on quiet episodes below 0.02 (the teacher actions' variance is
//!   about 0.17) and cuts the training action loss by 4×, and the predicted total height variance
//!   (mean over the 208 points, from steps 4.. of fresh episodes) is at least twice as high in noisy
//!   episodes as in quiet ones.
//! - Fine-tuning with PPO on the same task (through `BeliefEnv`) runs, keeps the frozen belief
//!   encoder bit-identical and changes the action net; the unfrozen option trains the encoder too,
//!   recurrently, and its update reproduces the rollout's action distribution (first-minibatch KL ≈ 0).

use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use wary_nn::{Checkpoint, Tensor};
use wary_policy::finetune::RAW_ACTOR_DIM;
use wary_policy::obs::{ACTION_DIM, HEIGHTS_DIM, PRIVILEGED_DIM, PROPRIO_DIM, TEACHER_OBS_DIM};
use wary_policy::{
    BeliefEnv, BeliefObserver, DistillBatch, DistillConfig, Distiller, FinetuneConfig,
    FinetunePolicy, InferenceMode, Student, StudentConfig, StudentInference, StudentState,
    UnfrozenPolicy, VarianceEncoding,
};
use wary_rl::actor_critic::Policy;
use wary_rl::config::RunnerConfig;
use wary_rl::env::{ACTOR, CRITIC, VecEnv};
use wary_rl::envs::{Batched, Env};
use wary_rl::ppo::PpoConfig;
use wary_rl::runner::Runner;
use wary_uncertainty::LogVarRange;

const EPISODE: usize = 16;
const QUIET: f32 = 0.02;
const NOISY: f32 = 1.0;

fn tiny() -> StudentConfig {
    StudentConfig {
        extero_hidden: vec![16],
        extero_out: 4,
        members: 2,
        dropout_passes: 2,
        gru_hidden: 16,
        belief_hidden: 16,
        decoder_hidden: 32,
        action_hidden: vec![32],
        // σ ≥ 0.05: the targets are exact functions of z, so the NLL would otherwise drive s to the
        // default bound −10 and the clipped gradients would be all e^{-s}(ŷ − y)
        log_var: LogVarRange {
            min: -6.0,
            ..LogVarRange::default()
        },
        ..StudentConfig::default()
    }
}

fn teacher(z: f32, a: &mut [f32]) {
    for (i, v) in a.iter_mut().enumerate() {
        *v = z * (i as f32).cos();
    }
}

/// One synthetic episode's state.
#[derive(Clone, Debug, Default)]
struct Synth {
    z: f32,
    sigma: f32,
    t: usize,
    offset: f32,
    point: Vec<f32>,
}

impl Synth {
    fn reset(&mut self, rng: &mut (impl Rng + ?Sized)) {
        self.z = rng.random_range(-1.0..1.0);
        self.sigma = if rng.random::<bool>() { NOISY } else { QUIET };
        self.t = 0;
        self.point.resize(HEIGHTS_DIM, 0.0);
        self.next(rng);
    }
    fn next(&mut self, rng: &mut (impl Rng + ?Sized)) {
        let n: f32 = rand_distr::Distribution::sample(&rand_distr::StandardNormal, rng);
        self.offset = self.sigma * n;
        for v in self.point.iter_mut() {
            let n: f32 = rand_distr::Distribution::sample(&rand_distr::StandardNormal, rng);
            *v = self.sigma * n;
        }
    }
    fn proprio(&self, p: &mut [f32]) {
        p.fill(0.0);
        p[0] = 1.0;
        p[1] = self.t as f32 / EPISODE as f32;
    }
    fn true_heights(&self, h: &mut [f32]) {
        for (j, v) in h.iter_mut().enumerate() {
            *v = self.z + 0.1 * (j as f32 * 0.3).sin();
        }
    }
    fn noisy_heights(&self, h: &mut [f32]) {
        self.true_heights(h);
        for (v, p) in h.iter_mut().zip(&self.point) {
            *v += self.offset + p;
        }
    }
    fn privileged(&self, s: &mut [f32]) {
        for (i, v) in s.iter_mut().enumerate() {
            *v = self.z * (0.7 * i as f32).cos();
        }
    }
}

#[test]
fn distillation_learns_the_teacher_and_the_variance_follows_the_noise() {
    let (b, t_len) = (16, 8);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut student = Student::new(&tiny(), &mut rng).unwrap();
    let cfg = DistillConfig {
        learning_rate: 3e-3,
        ..DistillConfig::default()
    };
    let mut dist = Distiller::new(cfg, &student, b).unwrap();
    let mut envs = vec![Synth::default(); b];
    envs.iter_mut().for_each(|e| e.reset(&mut rng));
    let r = t_len * b;
    let (mut p, mut h, mut th, mut s, mut a, mut resets) = (
        vec![0.0; r * PROPRIO_DIM],
        vec![0.0; r * HEIGHTS_DIM],
        vec![0.0; r * HEIGHTS_DIM],
        vec![0.0; r * PRIVILEGED_DIM],
        vec![0.0; r * ACTION_DIM],
        vec![0.0; r],
    );
    let mut first = None;
    let mut last = Default::default();
    for _ in 0..600 {
        for t in 0..t_len {
            for (j, e) in envs.iter_mut().enumerate() {
                let i = t * b + j;
                resets[i] = if e.t == 0 { 1.0 } else { 0.0 };
                e.proprio(&mut p[i * PROPRIO_DIM..(i + 1) * PROPRIO_DIM]);
                e.noisy_heights(&mut h[i * HEIGHTS_DIM..(i + 1) * HEIGHTS_DIM]);
                e.true_heights(&mut th[i * HEIGHTS_DIM..(i + 1) * HEIGHTS_DIM]);
                e.privileged(&mut s[i * PRIVILEGED_DIM..(i + 1) * PRIVILEGED_DIM]);
                teacher(e.z, &mut a[i * ACTION_DIM..(i + 1) * ACTION_DIM]);
                e.t += 1;
                if e.t == EPISODE {
                    e.reset(&mut rng);
                } else {
                    e.next(&mut rng);
                }
            }
        }
        let batch = DistillBatch {
            steps: t_len,
            envs: b,
            proprio: &p,
            heights: &h,
            true_heights: &th,
            privileged: &s,
            teacher_actions: &a,
            resets: &resets,
            variance: None,
        };
        last = dist.step(&mut student, &batch).unwrap();
        first.get_or_insert(last);
    }
    let first = first.unwrap();
    assert!(
        last.action < first.action / 4.0 && last.heights_nll < first.heights_nll,
        "first {first:?}, last {last:?}"
    );

    // evaluate with the control step: fresh episodes, every mode's variance from its own passes
    let n = 32;
    let mut st = StudentState::new(&student, n);
    let mut inf = StudentInference::new();
    let mut eval = vec![Synth::default(); n];
    eval.iter_mut().for_each(|e| e.reset(&mut rng));
    let (mut p, mut h) = (vec![0.0; n * PROPRIO_DIM], vec![0.0; n * HEIGHTS_DIM]);
    let mut teach = vec![0.0; ACTION_DIM];
    let (mut quiet_err, mut quiet_n) = (0.0f64, 0usize);
    let (mut var_q, mut var_n) = ((0.0f64, 0usize), (0.0f64, 0usize));
    let mode = InferenceMode::configured(&student);
    for t in 0..EPISODE {
        for (j, e) in eval.iter().enumerate() {
            e.proprio(&mut p[j * PROPRIO_DIM..(j + 1) * PROPRIO_DIM]);
            e.noisy_heights(&mut h[j * HEIGHTS_DIM..(j + 1) * HEIGHTS_DIM]);
        }
        let out = inf.step(&student, &mut st, &p, &h, mode, &mut rng).unwrap();
        for (j, e) in eval.iter_mut().enumerate() {
            if t >= 4 {
                let v: f64 = out.total_variance[j * HEIGHTS_DIM..(j + 1) * HEIGHTS_DIM]
                    .iter()
                    .map(|x| *x as f64)
                    .sum::<f64>()
                    / HEIGHTS_DIM as f64;
                let slot = if e.sigma == QUIET {
                    &mut var_q
                } else {
                    &mut var_n
                };
                slot.0 += v;
                slot.1 += 1;
                if e.sigma == QUIET {
                    teacher(e.z, &mut teach);
                    let a = &out.actions[j * ACTION_DIM..(j + 1) * ACTION_DIM];
                    quiet_err += a
                        .iter()
                        .zip(&teach)
                        .map(|(x, y)| ((x - y) as f64).powi(2))
                        .sum::<f64>()
                        / ACTION_DIM as f64;
                    quiet_n += 1;
                }
            }
            e.t += 1;
            e.next(&mut rng);
        }
    }
    let quiet_mse = quiet_err / quiet_n.max(1) as f64;
    let (vq, vn) = (
        var_q.0 / var_q.1.max(1) as f64,
        var_n.0 / var_n.1.max(1) as f64,
    );
    eprintln!(
        "quiet action MSE {quiet_mse:.4}, variance quiet {vq:.4} noisy {vn:.4}, last {last:?}"
    );
    assert!(quiet_n > 0 && var_q.1 > 0 && var_n.1 > 0);
    assert!(quiet_mse < 0.02, "quiet-episode action MSE {quiet_mse}");
    assert!(vn >= 2.0 * vq, "variance noisy {vn} vs quiet {vq}");
}

/// The synthetic task as a raw env for fine-tuning: actor `[o_p | h~]`, critic `[o_p | h* | s]`,
/// reward `−mean((a − a_T)²)`.
#[derive(Clone, Debug, Default)]
struct SynthEnv(Synth);

impl Env for SynthEnv {
    fn actor_dim(&self) -> usize {
        RAW_ACTOR_DIM
    }
    fn critic_dim(&self) -> usize {
        TEACHER_OBS_DIM
    }
    fn action_dim(&self) -> usize {
        ACTION_DIM
    }
    fn max_episode_steps(&self) -> usize {
        EPISODE
    }
    fn reset(&mut self, rng: &mut ChaCha8Rng) {
        self.0.reset(rng);
    }
    fn step(&mut self, action: &[f32], rng: &mut ChaCha8Rng) -> (f32, bool) {
        let mut a = [0.0; ACTION_DIM];
        teacher(self.0.z, &mut a);
        let r = -action
            .iter()
            .zip(&a)
            .map(|(x, y)| (x - y).powi(2))
            .sum::<f32>()
            / ACTION_DIM as f32;
        self.0.t += 1;
        self.0.next(rng);
        (r, false)
    }
    fn observe(&self, actor: &mut [f32], critic: &mut [f32]) {
        self.0.proprio(&mut actor[..PROPRIO_DIM]);
        self.0.noisy_heights(&mut actor[PROPRIO_DIM..]);
        self.0.proprio(&mut critic[..PROPRIO_DIM]);
        self.0
            .true_heights(&mut critic[PROPRIO_DIM..PROPRIO_DIM + HEIGHTS_DIM]);
        self.0.privileged(&mut critic[PROPRIO_DIM + HEIGHTS_DIM..]);
    }
    fn state(&self) -> Vec<f64> {
        let s = &self.0;
        vec![s.z as f64, s.sigma as f64, s.t as f64, s.offset as f64]
    }
    fn set_state(&mut self, st: &[f64]) -> bool {
        if st.len() != 4 {
            return false;
        }
        self.0 = Synth {
            z: st[0] as f32,
            sigma: st[1] as f32,
            t: st[2] as usize,
            offset: st[3] as f32,
            point: vec![0.0; HEIGHTS_DIM],
        };
        true
    }
}

#[test]
fn finetuning_keeps_the_belief_frozen_and_changes_the_action_net() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let student = Student::new(&tiny(), &mut rng).unwrap();
    let frozen: Vec<(String, Tensor)> = student
        .params()
        .iter()
        .map(|(_, n, t)| (n.to_string(), t.clone()))
        .collect();
    let n = 8;
    let inner = Batched::new(n, 0, |_| SynthEnv::default());
    let observer = BeliefObserver::new(
        student.clone(),
        n,
        InferenceMode::configured(&student),
        ChaCha8Rng::seed_from_u64(2),
    );
    let env = BeliefEnv::new(inner, observer).unwrap();
    let policy = FinetunePolicy::new(&student, &FinetuneConfig::default(), &mut rng).unwrap();
    assert_eq!(policy.actor_dim(), 133 + 16 + 208);
    let actor0: Vec<Tensor> = policy
        .params()
        .iter()
        .filter(|(_, n, _)| n.starts_with("actor."))
        .map(|(_, _, t)| t.clone())
        .collect();
    // the actor starts from the distilled action net
    let sp = student.params();
    assert_eq!(
        &actor0[0],
        sp.get(sp.id("action.0.weight").unwrap()),
        "actor.0.weight is not the student's action.0.weight"
    );
    let rc = RunnerConfig {
        num_steps_per_env: 16,
        seed: 0,
        ..RunnerConfig::default()
    };
    let ppo = PpoConfig {
        num_mini_batches: 2,
        num_learning_epochs: 2,
        ..PpoConfig::default()
    };
    let mut runner = Runner::new(env, policy, rc, ppo).unwrap();
    for _ in 0..2 {
        runner.step_iteration().unwrap();
    }
    for ((n1, t1), (_, n2, t2)) in frozen
        .iter()
        .zip(runner.env.observer.student().params().iter())
    {
        assert_eq!(n1, n2);
        assert!(
            t1.data()
                .iter()
                .zip(t2.data())
                .all(|(a, b)| a.to_bits() == b.to_bits()),
            "frozen parameter {n1} changed"
        );
    }
    let actor1: Vec<Tensor> = runner
        .policy
        .params()
        .iter()
        .filter(|(_, n, _)| n.starts_with("actor."))
        .map(|(_, _, t)| t.clone())
        .collect();
    assert!(
        actor0.iter().zip(&actor1).any(|(a, b)| a != b),
        "PPO did not change the action net"
    );
    // env state round-trips through a checkpoint (GRU states, encoded observations, mask stream)
    let mut ckpt = Checkpoint::new();
    wary_rl::env::VecEnv::save_state(&runner.env, &mut ckpt, "env");
    let h = runner.env.observer.state().clone();
    wary_rl::env::VecEnv::load_state(&mut runner.env, &ckpt, "env").unwrap();
    assert_eq!(runner.env.observer.state(), &h);
}

#[test]
fn unfrozen_finetuning_trains_the_encoder_and_reproduces_the_rollout() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let student = Student::new(&tiny(), &mut rng).unwrap();
    let env = Batched::new(8, 0, |_| SynthEnv::default());
    let policy = UnfrozenPolicy::new(&student, &FinetuneConfig::default(), &mut rng).unwrap();
    assert_eq!(policy.hidden_dim(), 2 * 16);
    let rc = RunnerConfig {
        num_steps_per_env: 12,
        seed: 0,
        ..RunnerConfig::default()
    };
    let ppo = PpoConfig {
        num_mini_batches: 2,
        num_learning_epochs: 2,
        ..PpoConfig::default()
    };
    let mut runner = Runner::new(env, policy, rc, ppo).unwrap();
    for _ in 0..2 {
        let log = runner.step_iteration().unwrap();
        // 1.6e-4 is the f32 floor of this KL at σ = 0.2: the feed-forward policy above shows the same
        assert!(
            log.kl_first.abs() < 1e-3,
            "update and rollout disagree: first-minibatch KL {}",
            log.kl_first
        );
    }
    let tuned = runner.policy.student();
    let w = |s: &Student, n: &str| s.params().get(s.params().id(n).unwrap()).clone();
    for name in [
        "extero.0.weight",
        "belief.gru.weight_hh",
        "belief.head.2.weight",
        "action.0.weight",
    ] {
        assert_ne!(w(&tuned, name), w(&student, name), "{name} did not change");
    }
    // the variance input is detached: the decoders receive no gradient from PPO
    let name = "decoder.heights.0.weight";
    assert_eq!(w(&tuned, name), w(&student, name), "{name} changed");
}

/// The unfrozen actor over a window of T steps equals T single steps with the state carried (the
/// rollout's way), episode resets included.
#[test]
fn unfrozen_actor_window_equals_single_steps() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let student = Student::new(&tiny(), &mut rng).unwrap();
    let policy = UnfrozenPolicy::new(&student, &FinetuneConfig::default(), &mut rng).unwrap();
    let (t_len, b, hd) = (5, 3, policy.hidden_dim());
    let obs = Tensor::randn([t_len * b, RAW_ACTOR_DIM], &mut rng);
    let h0 = Tensor::randn([b, hd], &mut rng);
    let mut resets = vec![0.0; t_len * b];
    resets[2 * b + 1] = 1.0;
    resets[4 * b] = 1.0;
    let mut tape = wary_nn::Tape::new();
    let (window, h_last) = {
        let mut g = tape.no_grad(policy.params());
        let o = g.input(&obs);
        let h = g.input(&h0);
        let mem = wary_rl::actor_critic::Memory {
            h0: h,
            resets: Some(&resets),
            steps: t_len,
        };
        let a = policy.actor(&mut g, o, Some(mem));
        (
            g.value(a.mean).to_vec(),
            g.value(a.hidden.unwrap()).to_vec(),
        )
    };
    let mut h = h0.data().to_vec();
    let mut steps = Vec::new();
    for t in 0..t_len {
        let mut g = tape.no_grad(policy.params());
        let o = g.input_slice(
            &obs.data()[t * b * RAW_ACTOR_DIM..(t + 1) * b * RAW_ACTOR_DIM],
            [b, RAW_ACTOR_DIM],
        );
        let hv = g.input_slice(&h, [b, hd]);
        let mem = wary_rl::actor_critic::Memory {
            h0: hv,
            resets: Some(&resets[t * b..(t + 1) * b]),
            steps: 1,
        };
        let a = policy.actor(&mut g, o, Some(mem));
        steps.extend_from_slice(g.value(a.mean));
        h = g.value(a.hidden.unwrap()).to_vec();
    }
    let d = window
        .iter()
        .zip(&steps)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max);
    let dh = h_last
        .iter()
        .zip(&h)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max);
    assert!(
        d <= 1e-5 && dh <= 1e-5,
        "window vs steps: actions {d}, hidden {dh}"
    );
}

/// `num_minibatches = 2`: two Adam steps per chunk, each on its own half of the env columns. The
/// first half runs on the weights before any step, so its carried GRU states equal those of a
/// distiller that owns those columns alone; the chunk's samples are all used once.
#[test]
fn minibatches_split_the_env_columns_and_step_once_each() {
    let (b, t_len) = (6, 4);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let student = Student::new(
        &StudentConfig {
            dropout: 0.0,
            ..tiny()
        },
        &mut rng,
    )
    .unwrap();
    let r = t_len * b;
    let mut fill = |n: usize| -> Vec<f32> { (0..n).map(|_| rng.random::<f32>() - 0.5).collect() };
    let (p, h, th, s, a) = (
        fill(r * PROPRIO_DIM),
        fill(r * HEIGHTS_DIM),
        fill(r * HEIGHTS_DIM),
        fill(r * PRIVILEGED_DIM),
        fill(r * ACTION_DIM),
    );
    let mut resets = vec![0.0; r];
    resets[2 * b + 1] = 1.0; // an episode starts at step 2 of column 1
    let batch = DistillBatch {
        steps: t_len,
        envs: b,
        proprio: &p,
        heights: &h,
        true_heights: &th,
        privileged: &s,
        teacher_actions: &a,
        resets: &resets,
        variance: None,
    };
    let cfg = DistillConfig {
        member_fraction: 1.0,
        num_minibatches: 2,
        ..DistillConfig::default()
    };
    let mut split = student.clone();
    let mut two = Distiller::new(cfg.clone(), &split, b).unwrap();
    let l = two.step(&mut split, &batch).unwrap();
    assert!(l.total.is_finite() && l.grad_norm > 0.0, "{l:?}");
    assert_eq!(two.optimizer.steps(), 2);
    // the first three columns alone, one group
    let cols = |x: &[f32], dim: usize| -> Vec<f32> {
        (0..t_len)
            .flat_map(|t| x[t * b * dim..(t * b + 3) * dim].to_vec())
            .collect()
    };
    let (p3, h3, th3, s3, a3, r3) = (
        cols(&p, PROPRIO_DIM),
        cols(&h, HEIGHTS_DIM),
        cols(&th, HEIGHTS_DIM),
        cols(&s, PRIVILEGED_DIM),
        cols(&a, ACTION_DIM),
        cols(&resets, 1),
    );
    let mut alone = student.clone();
    let mut one = Distiller::new(
        DistillConfig {
            num_minibatches: 1,
            ..cfg
        },
        &alone,
        3,
    )
    .unwrap();
    one.step(
        &mut alone,
        &DistillBatch {
            steps: t_len,
            envs: 3,
            proprio: &p3,
            heights: &h3,
            true_heights: &th3,
            privileged: &s3,
            teacher_actions: &a3,
            resets: &r3,
            variance: None,
        },
    )
    .unwrap();
    assert_eq!(one.optimizer.steps(), 1);
    let (k, hs) = (student.members(), student.hidden());
    for km in 0..k {
        let got = &two.hidden().data()[km * b * hs..(km * b + 3) * hs];
        let want = &one.hidden().data()[km * 3 * hs..(km + 1) * 3 * hs];
        for (x, y) in got.iter().zip(want) {
            assert!((x - y).abs() <= 1e-5, "member {km}: {x} vs {y}");
        }
    }
    // the second group ran on stepped weights: its states are not those of the first weights
    let moved = two.hidden().data()[3 * hs..6 * hs]
        .iter()
        .any(|&x| x != 0.0);
    assert!(moved, "the second group's states were carried");
    assert!(
        DistillConfig {
            num_minibatches: 0,
            ..DistillConfig::default()
        }
        .validate()
        .unwrap_err()
        .to_string()
        .contains("distill.num_minibatches")
    );
}

/// With the missing mask as input, distillation learns where the scan carries no information: each
/// foot's true heights are its own `z_f ~ U(−1, 1)`; in half of the episodes the last foot's points are
/// missing (filled with 0 m, mask 1, as the sim does). The predicted variance of those points ends at
/// least 5× that of the observed feet (whose heights the scan gives to σ = 0.02).
#[test]
fn the_missing_mask_lets_the_variance_flag_missing_points() {
    use wary_policy::obs::{FEET, POINTS_PER_FOOT};
    let (b, t_len) = (16, 8);
    let cfg = StudentConfig {
        missing_input: true,
        ..tiny()
    };
    let hi = cfg.height_input();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut student = Student::new(&cfg, &mut rng).unwrap();
    let mut dist = Distiller::new(
        DistillConfig {
            learning_rate: 3e-3,
            ..DistillConfig::default()
        },
        &student,
        b,
    )
    .unwrap();
    // per env: (z per foot, last foot missing, step)
    let draw = |rng: &mut ChaCha8Rng| -> ([f32; FEET], bool, usize) {
        let mut z = [0.0; FEET];
        z.iter_mut().for_each(|v| *v = rng.random_range(-1.0..1.0));
        (z, rng.random::<bool>(), 0)
    };
    let fill =
        |e: &([f32; FEET], bool, usize), rng: &mut ChaCha8Rng, h: &mut [f32], th: &mut [f32]| {
            for f in 0..FEET {
                for k in 0..POINTS_PER_FOOT {
                    let j = f * POINTS_PER_FOOT + k;
                    th[j] = e.0[f];
                    let missing = e.1 && f == FEET - 1;
                    let n: f32 = rand_distr::Distribution::sample(&rand_distr::StandardNormal, rng);
                    h[j] = if missing { 0.0 } else { e.0[f] + QUIET * n };
                    h[HEIGHTS_DIM + j] = if missing { 1.0 } else { 0.0 };
                }
            }
        };
    let mut envs: Vec<_> = (0..b).map(|_| draw(&mut rng)).collect();
    let r = t_len * b;
    let (mut p, mut h, mut th, s, a, mut resets) = (
        vec![0.0; r * PROPRIO_DIM],
        vec![0.0; r * hi],
        vec![0.0; r * HEIGHTS_DIM],
        vec![0.0; r * PRIVILEGED_DIM],
        vec![0.0; r * ACTION_DIM],
        vec![0.0; r],
    );
    for _ in 0..300 {
        for t in 0..t_len {
            for (j, e) in envs.iter_mut().enumerate() {
                let i = t * b + j;
                resets[i] = if e.2 == 0 { 1.0 } else { 0.0 };
                p[i * PROPRIO_DIM] = 1.0;
                fill(
                    e,
                    &mut rng,
                    &mut h[i * hi..(i + 1) * hi],
                    &mut th[i * HEIGHTS_DIM..(i + 1) * HEIGHTS_DIM],
                );
                e.2 += 1;
                if e.2 == EPISODE {
                    *e = draw(&mut rng);
                }
            }
        }
        let batch = DistillBatch {
            steps: t_len,
            envs: b,
            proprio: &p,
            heights: &h,
            true_heights: &th,
            privileged: &s,
            teacher_actions: &a,
            resets: &resets,
            variance: None,
        };
        dist.step(&mut student, &batch).unwrap();
    }
    // fresh episodes with the last foot missing: variance per foot from step 2 on
    let n = 16;
    let mut st = StudentState::new(&student, n);
    let mut inf = StudentInference::new();
    let eval: Vec<_> = (0..n).map(|_| (draw(&mut rng).0, true, 0)).collect();
    let (pe, mut he, mut the) = (
        {
            let mut v = vec![0.0; n * PROPRIO_DIM];
            v.iter_mut().step_by(PROPRIO_DIM).for_each(|x| *x = 1.0);
            v
        },
        vec![0.0; n * hi],
        vec![0.0; n * HEIGHTS_DIM],
    );
    let mode = InferenceMode::configured(&student);
    let (mut seen, mut unseen) = (0.0f64, 0.0f64);
    for t in 0..6 {
        for (j, e) in eval.iter().enumerate() {
            fill(
                e,
                &mut rng,
                &mut he[j * hi..(j + 1) * hi],
                &mut the[j * HEIGHTS_DIM..(j + 1) * HEIGHTS_DIM],
            );
        }
        let out = inf
            .step(&student, &mut st, &pe, &he, mode, &mut rng)
            .unwrap();
        if t >= 2 {
            for row in out.total_variance.chunks_exact(HEIGHTS_DIM) {
                let last = (FEET - 1) * POINTS_PER_FOOT;
                seen += row[..last].iter().map(|&v| v as f64).sum::<f64>() / last as f64;
                unseen +=
                    row[last..].iter().map(|&v| v as f64).sum::<f64>() / POINTS_PER_FOOT as f64;
            }
        }
    }
    eprintln!(
        "mean total variance: observed feet {seen:.4}, missing foot {unseen:.4} (summed over rows)"
    );
    assert!(unseen >= 5.0 * seen, "missing {unseen} vs observed {seen}");
}

/// Deployment reads what fine-tuning trained on: the stage-3 actor on the [`BeliefObserver`]'s
/// observation (variance encoded as the student's config says) gives the actions of the student's
/// own control step once the tuned action net is written back, over several recurrent steps.
#[test]
fn the_finetuning_actor_on_the_observer_acts_as_the_student_does() {
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    for (enc, gain) in [
        (VarianceEncoding::Log, 1.0),
        (VarianceEncoding::Raw, 1.0),
        (VarianceEncoding::Log, 4.0),
    ] {
        let center = if gain == 1.0 { 0.0 } else { -0.6 };
        let cfg = StudentConfig {
            variance_encoding: enc,
            ..tiny()
        };
        let mut student = Student::new(&cfg, &mut rng).unwrap();
        let n = 3;
        let mode = InferenceMode::Deterministic;
        let mut observer =
            BeliefObserver::new(student.clone(), n, mode, ChaCha8Rng::seed_from_u64(7));
        observer.set_variance_gain(gain, center);
        let fc = FinetuneConfig {
            variance_input_gain: gain,
            variance_input_center: center,
            ..FinetuneConfig::default()
        };
        let mut policy = FinetunePolicy::new(&student, &fc, &mut rng).unwrap();
        // with a variance gain the actor's input differs from the student's, its actions do not
        {
            let p = Tensor::randn([n, PROPRIO_DIM], &mut rng).into_vec();
            let h = vec![0.1; n * HEIGHTS_DIM];
            let dim = observer.obs_dim();
            let mut obs = vec![0.0; n * dim];
            let mut probe =
                BeliefObserver::new(student.clone(), n, mode, ChaCha8Rng::seed_from_u64(8));
            probe.set_variance_gain(gain, center);
            probe.observe(&p, &h, &mut obs).unwrap();
            let mut tape = wary_nn::Tape::new();
            let mut g = tape.no_grad(policy.params());
            let x = g.input_slice(&obs, [n, dim]);
            let a = policy.actor(&mut g, x, None).mean;
            let mut state = StudentState::new(&student, n);
            let own = StudentInference::new()
                .step(&student, &mut state, &p, &h, mode, &mut rng)
                .unwrap()
                .actions
                .clone();
            let d = max_abs_diff(g.value(a), &own);
            assert!(d < 1e-4, "gain {gain}: the initial actor differs by {d}");
        }
        // a tuned actor: move every actor weight so a stale copy would show
        for id in policy.params().ids_with_prefix("actor.") {
            for v in policy.params_mut().get_mut(id).data_mut() {
                *v += 0.05 * rng.random::<f32>();
            }
        }
        policy.write_action_net(&mut student).unwrap();
        let mut infer = StudentInference::new();
        let mut state = StudentState::new(&student, n);
        let dim = observer.obs_dim();
        let mut obs = vec![0.0; n * dim];
        for step in 0..3 {
            let p = Tensor::randn([n, PROPRIO_DIM], &mut rng).into_vec();
            let h: Vec<f32> = (0..n * HEIGHTS_DIM)
                .map(|_| 0.3 * rng.random::<f32>())
                .collect();
            observer.observe(&p, &h, &mut obs).unwrap();
            let mut tape = wary_nn::Tape::new();
            let mut g = tape.no_grad(policy.params());
            let x = g.input_slice(&obs, [n, dim]);
            let a = policy.actor(&mut g, x, None).mean;
            let tuned = g.value(a).to_vec();
            let own = infer
                .step(&student, &mut state, &p, &h, mode, &mut rng)
                .unwrap();
            let d = tuned
                .iter()
                .zip(&own.actions)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0f32, f32::max);
            assert!(
                d < 1e-4,
                "{enc:?}, gain {gain}, step {step}: actions differ by {d}"
            );
        }
    }
}

#[test]
fn a_critic_with_noisy_heights_reads_the_privileged_row_then_the_raw_map() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let student = Student::new(&tiny(), &mut rng).unwrap();
    let n = 4;
    let observer = |s: &Student| {
        BeliefObserver::new(
            s.clone(),
            n,
            InferenceMode::configured(s),
            ChaCha8Rng::seed_from_u64(4),
        )
    };
    let inner = Batched::new(n, 0, |_| SynthEnv::default());
    let mut env = BeliefEnv::with_critic_heights(inner, observer(&student), true).unwrap();
    let wide = TEACHER_OBS_DIM + HEIGHTS_DIM;
    let check = |env: &BeliefEnv<Batched<SynthEnv>>, what: &str| {
        let (inner, outer) = (env.inner().observations(), env.observations());
        assert_eq!(outer.dim(CRITIC), Some(wide));
        for i in 0..n {
            let (c, a, o) = (
                inner.row(CRITIC, i),
                inner.row(ACTOR, i),
                outer.row(CRITIC, i),
            );
            assert_eq!(&o[..TEACHER_OBS_DIM], c, "{what}: env {i}, privileged part");
            assert_eq!(
                &o[TEACHER_OBS_DIM..],
                &a[PROPRIO_DIM..],
                "{what}: env {i}, h~"
            );
            // the noisy map is not the true one (else the test could not tell them apart)
            assert_ne!(
                &o[TEACHER_OBS_DIM..],
                &c[PROPRIO_DIM..PROPRIO_DIM + HEIGHTS_DIM]
            );
        }
    };
    env.reset();
    check(&env, "reset");
    let act = vec![0.1; n * ACTION_DIM];
    let mut ended = false;
    for t in 0..EPISODE + 1 {
        let r = env.step(&act);
        if r.truncated.iter().any(|&d| d) {
            // the final observation's critic row is composed the same way
            let f = r.final_obs.get(CRITIC);
            assert_eq!(f.len(), n * wide, "step {t}");
            assert!(f[TEACHER_OBS_DIM..wide].iter().any(|&x| x != 0.0));
            ended = true;
        }
        check(&env, "step");
    }
    assert!(ended, "no episode ended in {} steps", EPISODE + 1);
    env.reset_env(1);
    check(&env, "reset_env");
    let mut ckpt = Checkpoint::new();
    env.save_state(&mut ckpt, "env");
    env.load_state(&ckpt, "env").unwrap();
    check(&env, "load_state");

    // the policy's critic is as wide; a narrow critic on the wide env is refused by the runner
    let cfg = FinetuneConfig {
        critic_noisy_heights: true,
        ..FinetuneConfig::default()
    };
    let policy = FinetunePolicy::new(&student, &cfg, &mut rng).unwrap();
    assert_eq!(policy.critic_dim(), wide);
    let rc = RunnerConfig {
        num_steps_per_env: 8,
        ..RunnerConfig::default()
    };
    let mut runner = Runner::new(env, policy, rc.clone(), PpoConfig::default()).unwrap();
    runner.step_iteration().unwrap();
    let inner = Batched::new(n, 0, |_| SynthEnv::default());
    let env = BeliefEnv::with_critic_heights(inner, observer(&student), true).unwrap();
    let narrow = FinetunePolicy::new(&student, &FinetuneConfig::default(), &mut rng).unwrap();
    assert!(Runner::new(env, narrow, rc, PpoConfig::default()).is_err());
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}
