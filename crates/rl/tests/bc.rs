//! Contract: behaviour cloning drives the student's actions to the teacher's on the student's own
//! DAgger rollouts, and the extra-loss hook's term is added to the loss and optimised with it.

use wary_rl::actor_critic::{ActorCritic, ActorCriticConfig, Policy};
use wary_rl::bc::{Bc, BcConfig, dagger_collect};
use wary_rl::env::{ACTOR, VecEnv};
use wary_rl::envs::{Batched, PointMass};
use wary_rl::normalizer::Normalizer;
use wary_rl::rng::{stream, streams};

/// A scripted teacher: accelerate toward the goal.
fn teacher(obs: &wary_rl::env::Observations, labels: &mut [f32]) {
    let o = obs.get(ACTOR);
    for i in 0..obs.num_envs() {
        let row = &o[i * 8..(i + 1) * 8];
        labels[i * 2] = (2.0 * row[4]).clamp(-1.0, 1.0);
        labels[i * 2 + 1] = (2.0 * row[5]).clamp(-1.0, 1.0);
    }
}

#[test]
fn dagger_bc_imitates_the_teacher_and_optimises_the_extra_loss() {
    let mut env = Batched::new(8, 0, |_| PointMass::new());
    let pc = ActorCriticConfig {
        actor_hidden: vec![32],
        critic_hidden: vec![8],
        ..ActorCriticConfig::default()
    };
    let mut student = ActorCritic::new(8, 8, 2, &pc, &mut stream(0, streams::INIT)).unwrap();
    let mut norm = Normalizer::new(8, false);
    let mut bc = Bc::new(
        BcConfig {
            learning_rate: 3e-3,
            ..BcConfig::default()
        },
        &student,
    )
    .unwrap();
    let mut rng = stream(0, streams::SHUFFLE);
    let ls = student.log_std_param();
    let mut calls = 0usize;
    let mut first = None;
    let mut last = f32::NAN;
    for _ in 0..15 {
        let data = dagger_collect(&mut env, &student, &mut norm, 32, teacher);
        assert_eq!(data.obs.len(), 8 * 32 * 8);
        assert_eq!(data.labels.len(), 8 * 32 * 2);
        // Extra term: pull the log-std to −1 (a stand-in for a reconstruction loss).
        let st = bc.update(&mut student, &data.obs, &data.labels, &mut rng, |g, b| {
            calls += 1;
            assert!(!b.rows.is_empty());
            let p = g.param(ls);
            let d = g.add_scalar(p, 1.0);
            let d = g.square(d);
            Some(g.mean(d))
        });
        assert_eq!(st.skipped, 0);
        first.get_or_insert(st.action_loss);
        last = st.action_loss;
    }
    assert_eq!(calls, 15 * 5 * 4);
    let first = first.unwrap();
    assert!(last < 0.25 * first, "action MSE {first} → {last}");
    let l = student.params().get(ls).data()[0];
    assert!(l < -0.5, "extra loss was not optimised: log_std {l}");
    let _ = env.observations();
}
