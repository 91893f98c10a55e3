//! The sim → rl adapter: observation layouts, the final observation of ended episodes.

use wary::env::{
    HEIGHTS_MISSING, HEIGHTS_NOISY, HEIGHTS_TRUE, ObsSpec, PRIVILEGED, PROPRIO, Part, TaskEnv,
};
use wary_rl::env::{ACTOR, CRITIC, VecEnv};
use wary_sim::task::TaskConfig;
use wary_sim::terrain::TerrainConfig;

/// A small task: 4 envs, 2 per world, a 2 × 2-tile map of 4 m tiles.
pub fn tiny_task() -> TaskConfig {
    TaskConfig {
        num_envs: 4,
        robots_per_world: 2,
        terrain: TerrainConfig {
            tile_size: 4.0,
            levels: 2,
            columns: 2,
            border: 2.0,
            ..TerrainConfig::default()
        },
        max_init_level: 1,
        ..TaskConfig::default()
    }
}

#[test]
fn policy_and_sim_layouts_agree() {
    use wary_sim::task::obs as sim;
    assert_eq!(sim::PROPRIO_DIM, wary_policy::obs::PROPRIO_DIM);
    assert_eq!(sim::total(&sim::PROPRIO), wary_policy::obs::PROPRIO_DIM);
    assert_eq!(sim::PRIVILEGED_DIM, wary_policy::obs::PRIVILEGED_DIM);
    assert_eq!(
        sim::total(&sim::PRIVILEGED),
        wary_policy::obs::PRIVILEGED_DIM
    );
    assert_eq!(sim::HEIGHTS_DIM, wary_policy::obs::HEIGHTS_DIM);
    let pattern = wary_sim::scan::ScanPattern::foot_rings();
    assert_eq!(pattern.offsets().len(), wary_policy::obs::POINTS_PER_FOOT);
    assert_eq!(pattern.anchors(), wary_policy::obs::FEET);
    let env = TaskEnv::new(tiny_task(), ObsSpec::teacher(), 0).unwrap();
    assert_eq!(env.action_dim(), wary_policy::obs::ACTION_DIM);
    let o = env.observations();
    assert_eq!(o.dim(ACTOR), Some(wary_policy::obs::TEACHER_OBS_DIM));
    assert_eq!(o.dim(CRITIC), Some(wary_policy::obs::TEACHER_OBS_DIM));
    // The actor row is [proprio | heights_true | privileged] at the offsets the teacher reads.
    use wary_policy::obs::teacher as off;
    for i in 0..env.num_envs() {
        let row = o.row(ACTOR, i);
        assert_eq!(
            &row[off::PROPRIO[0]..][..off::PROPRIO[1]],
            o.row(PROPRIO, i)
        );
        assert_eq!(
            &row[off::HEIGHTS[0]..][..off::HEIGHTS[1]],
            o.row(HEIGHTS_TRUE, i)
        );
        assert_eq!(
            &row[off::PRIVILEGED[0]..][..off::PRIVILEGED[1]],
            o.row(PRIVILEGED, i)
        );
        assert_eq!(o.row(ACTOR, i), o.row(CRITIC, i));
    }
    for p in Part::ALL {
        assert_eq!(o.dim(p.name()), Some(p.dim()), "group {}", p.name());
    }
}

#[test]
fn a_student_reading_the_mask_gets_it_after_the_noisy_heights() {
    use wary_policy::obs::{HEIGHTS_DIM, PROPRIO_DIM};
    let mut task = tiny_task();
    task.noise.weights = wary_sim::noise::PresetWeights {
        nominal: 0.0,
        offset: 0.0,
        noisy: 0.0,
        missing: 1.0,
    };
    task.noise.intensity_min = 1.0;
    let env = TaskEnv::new(task, ObsSpec::student_reading_mask(true), 0).unwrap();
    let o = env.observations();
    assert_eq!(o.dim(ACTOR), Some(PROPRIO_DIM + 2 * HEIGHTS_DIM));
    assert_eq!(
        ObsSpec::student_reading_mask(false),
        ObsSpec::student(),
        "without the mask: the students' groups"
    );
    let mut missing = 0.0;
    for i in 0..env.num_envs() {
        let row = o.row(ACTOR, i);
        assert_eq!(&row[..PROPRIO_DIM], o.row(PROPRIO, i));
        assert_eq!(&row[PROPRIO_DIM..][..HEIGHTS_DIM], o.row(HEIGHTS_NOISY, i));
        assert_eq!(&row[PROPRIO_DIM + HEIGHTS_DIM..], o.row(HEIGHTS_MISSING, i));
        missing += o.row(HEIGHTS_MISSING, i).iter().sum::<f32>();
    }
    // the missing preset at full intensity everywhere (90 % of the points): the mask says so
    assert!(
        missing > 0.5 * (env.num_envs() * HEIGHTS_DIM) as f32,
        "{missing}"
    );
}

#[test]
fn ended_episodes_keep_their_final_observation() {
    // Episodes of 0.1 s: every env times out at the 5th policy step.
    let mut cfg = tiny_task();
    cfg.termination.episode_seconds = 0.1;
    cfg.randomization.push_interval = 0.0;
    let mut env = TaskEnv::new(cfg, ObsSpec::teacher(), 3).unwrap();
    let n = env.num_envs();
    let actions = vec![0.3f32; n * env.action_dim()];
    for _ in 0..4 {
        let r = env.step(&actions);
        assert!(r.truncated.iter().chain(&r.terminated).all(|d| !d));
    }
    let r = env.step(&actions).clone();
    // The joint-velocity history occupies proprio[72..96] (wary_sim::task::obs::PROPRIO).
    let hist = wary_sim::task::obs::offset(&wary_sim::task::obs::PROPRIO, "joint_vel_hist");
    for i in 0..n {
        assert!(r.truncated[i] || r.terminated[i], "env {i} did not end");
        let fin = &r.final_obs.row(PROPRIO, i)[hist..hist + 24];
        let new = &r.obs.row(PROPRIO, i)[hist..hist + 24];
        assert!(
            new.iter().all(|&v| v == 0.0),
            "env {i}: the new episode starts with empty histories"
        );
        assert!(
            fin.iter().any(|&v| v != 0.0),
            "env {i}: the final observation kept its history"
        );
        assert_ne!(r.final_obs.row(ACTOR, i), r.obs.row(ACTOR, i));
    }
}

/// An env the task quarantines (a huge push tears its joints apart or launches it) comes back
/// terminated with zero reward, already reset (its final observation is the new episode's first), and
/// is counted by cause; the others step on.
#[test]
fn a_quarantined_env_is_terminated_and_counted() {
    let mut env = TaskEnv::new(tiny_task(), ObsSpec::teacher(), 4).unwrap();
    let n = env.num_envs();
    let actions = vec![0.0f32; n * env.action_dim()];
    env.step(&actions);
    env.drain_stats();
    env.task_mut()
        .push(1, wary_sim::glam::Vec3::new(0.0, 1.0e5, 0.0), 0.1);
    let r = env.step(&actions).clone();
    assert!(r.terminated[1] && !r.truncated[1]);
    assert_eq!(r.rewards[1], 0.0);
    assert_eq!(r.final_obs.row(ACTOR, 1), r.obs.row(ACTOR, 1));
    for i in [0, 2, 3] {
        assert!(!r.terminated[i] && !r.truncated[i], "env {i}");
    }
    assert!(r.obs.row(ACTOR, 1).iter().all(|v| v.is_finite()));
    let s = env.drain_stats();
    assert_eq!(s.unhealthy(), 1, "{s:?}");
    assert_eq!(s.non_finite, 0, "{s:?}");
    assert_eq!(s.base_contact + s.tilt + s.fall + s.timeout, 0, "{s:?}");
}
