//! The locomotion task's contracts: observation shapes and finiteness, bitwise determinism for any rayon
//! pool size, time-out as truncation, terminations, and a non-finite env quarantined (terminated, reset)
//! without stopping the batch (implausible states: `health.rs`).

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use wary_sim::glam::{Quat, Vec3};
use wary_sim::task::obs::{HEIGHTS_DIM, PRIVILEGED_DIM, PROPRIO_DIM};
use wary_sim::task::{LocomotionTask, Observations, StepOutputs, TaskConfig};
use wary_sim::terrain::TerrainConfig;

pub(crate) fn small(num_envs: usize) -> TaskConfig {
    TaskConfig {
        num_envs,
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
    }
}

pub(crate) struct Buffers {
    pub(crate) proprio: Vec<f32>,
    pub(crate) truth: Vec<f32>,
    pub(crate) noisy: Vec<f32>,
    pub(crate) missing: Vec<f32>,
    pub(crate) privileged: Vec<f32>,
    pub(crate) reward: Vec<f32>,
    pub(crate) terminated: Vec<bool>,
    pub(crate) truncated: Vec<bool>,
}

impl Buffers {
    pub(crate) fn new(n: usize) -> Self {
        Buffers {
            proprio: vec![0.0; n * PROPRIO_DIM],
            truth: vec![0.0; n * HEIGHTS_DIM],
            noisy: vec![0.0; n * HEIGHTS_DIM],
            missing: vec![0.0; n * HEIGHTS_DIM],
            privileged: vec![0.0; n * PRIVILEGED_DIM],
            reward: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
        }
    }

    pub(crate) fn step(&mut self, task: &mut LocomotionTask, actions: &[f32]) {
        task.step(
            actions,
            StepOutputs {
                reward: &mut self.reward,
                terminated: &mut self.terminated,
                truncated: &mut self.truncated,
            },
        );
        self.observe(task);
    }

    pub(crate) fn observe(&mut self, task: &mut LocomotionTask) {
        task.observe(Observations {
            proprio: &mut self.proprio,
            heights_true: &mut self.truth,
            heights_noisy: &mut self.noisy,
            heights_missing: &mut self.missing,
            privileged: &mut self.privileged,
        });
    }
}

/// Run `steps` random-action steps and return every observation and reward as bits.
fn trajectory(seed: u64, steps: usize) -> Vec<u32> {
    let n = 5;
    // Two worlds (3 + 2 robots), so that the split over threads is exercised.
    let cfg = TaskConfig {
        robots_per_world: 3,
        ..small(n)
    };
    let mut task = LocomotionTask::new(cfg, seed).unwrap();
    let mut b = Buffers::new(n);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut bits = Vec::new();
    let mut actions = vec![0.0f32; n * task.action_dim()];
    for _ in 0..steps {
        for a in &mut actions {
            *a = rng.random_range(-1.0..1.0);
        }
        b.step(&mut task, &actions);
        for v in b
            .proprio
            .iter()
            .chain(&b.noisy)
            .chain(&b.truth)
            .chain(&b.privileged)
            .chain(&b.reward)
        {
            bits.push(v.to_bits());
        }
    }
    bits
}

#[test]
fn observations_have_the_documented_shapes_and_are_finite() {
    let n = 2;
    let mut task = LocomotionTask::new(small(n), 1).unwrap();
    assert_eq!(task.action_dim(), 16);
    let mut b = Buffers::new(n);
    b.observe(&mut task);
    let actions = vec![0.0; n * 16];
    for _ in 0..25 {
        b.step(&mut task, &actions);
    }
    for v in b
        .proprio
        .iter()
        .chain(&b.truth)
        .chain(&b.noisy)
        .chain(&b.privileged)
        .chain(&b.reward)
    {
        assert!(v.is_finite());
    }
    // Gravity in the base frame is a unit vector, mostly down, while standing/trotting.
    let g = &b.proprio[3..6];
    assert!(((g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt() - 1.0).abs() < 1e-4);
    assert!(g[2] < -0.8, "{g:?}");
    // The feet are near the ground: the innermost ring point is a few cm below/above.
    assert!(b.truth[0].abs() < 0.15, "{}", b.truth[0]);
    // Friction in the privileged state lies in the randomisation range.
    let mu = b.privileged[28];
    assert!((0.5..=1.25).contains(&mu), "{mu}");
}

#[test]
fn same_seed_is_bitwise_identical_for_any_thread_count() {
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let two = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let a = one.install(|| trajectory(7, 30));
    let b = two.install(|| trajectory(7, 30));
    assert_eq!(a.len(), b.len());
    assert!(a == b, "trajectories differ between 1 and 2 threads");
    let c = two.install(|| trajectory(8, 30));
    assert!(a != c, "different seeds should differ");
}

#[test]
fn time_out_is_a_truncation() {
    let mut cfg = small(2);
    cfg.termination.episode_seconds = 0.2;
    let mut task = LocomotionTask::new(cfg, 3).unwrap();
    let mut b = Buffers::new(2);
    let actions = vec![0.0; 2 * 16];
    for i in 0..10 {
        b.step(&mut task, &actions);
        let last = i == 9;
        assert_eq!(b.truncated, vec![last; 2], "step {i}");
        assert_eq!(b.terminated, vec![false; 2], "step {i}");
    }
    assert_eq!(task.stats().timeouts, 2);
}

#[test]
fn upside_down_terminates_with_the_penalty() {
    let mut task = LocomotionTask::new(small(2), 4).unwrap();
    let pos = task.state(0).base_pos;
    let pose = task.config().robot.default_pose;
    let (w, r) = task.world_mut(0);
    w.reset(r, pos, Quat::from_rotation_x(2.5), &pose);
    let mut b = Buffers::new(2);
    b.step(&mut task, &[0.0; 2 * 16]);
    assert!(
        b.terminated[0] && !b.truncated[0],
        "{:?}",
        task.done_flags(0)
    );
    assert!(task.done_flags(0).tilt);
    assert!(!b.terminated[1]);
    // The step's (clipped, non-negative) reward plus the termination penalty.
    let pen = task.config().rewards.termination;
    assert!(
        b.reward[0] >= pen && b.reward[0] < pen + 0.05,
        "{}",
        b.reward[0]
    );
    assert_eq!(task.stats().terminations, 1);
}

#[test]
fn a_non_finite_env_is_reset_and_counted_while_the_batch_goes_on() {
    let mut task = LocomotionTask::new(small(3), 5).unwrap();
    let mut b = Buffers::new(3);
    let actions = vec![0.0; 3 * 16];
    b.step(&mut task, &actions);
    {
        let (w, r) = task.world_mut(1);
        let h = w.robot(r).body_handles()[0];
        w.rapier_mut().bodies[h].set_linvel(Vec3::new(f32::NAN, 0.0, 0.0), true);
    }
    b.step(&mut task, &actions);
    assert!(task.done_flags(1).non_finite, "{:?}", task.done_flags(1));
    // A quarantine: terminated (nothing bootstraps from the meaningless state), zero reward, counted
    // apart from the ordinary terminations.
    assert!(b.terminated[1] && !b.truncated[1]);
    assert_eq!(b.reward[1], 0.0);
    assert_eq!(task.stats().non_finite_resets, 1);
    assert_eq!(task.stats().terminations, 0);
    for _ in 0..5 {
        b.step(&mut task, &actions);
    }
    assert!(b.proprio.iter().chain(&b.reward).all(|v| v.is_finite()));
    assert!(task.state(1).base_pos.is_finite());
}

#[test]
fn heading_and_goal_commands_turn_towards_the_target() {
    let mut task = LocomotionTask::new(small(1), 6).unwrap();
    let p = task.state(0).base_pos;
    // A goal to the robot's left (in world terms, +90° from its heading) asks for a positive yaw rate.
    let fwd = task.state(0).base_rot * Vec3::X;
    let left = Vec3::new(-fwd.y, fwd.x, 0.0);
    task.set_goal(
        0,
        wary_sim::glam::Vec2::new(p.x + 3.0 * left.x, p.y + 3.0 * left.y),
        0.8,
    );
    let mut b = Buffers::new(1);
    b.step(&mut task, &[0.0; 16]);
    let c = task.command(0);
    assert!(c[2] > 0.3, "{c:?}");
}

/// With a hazard cover configured, every new episode (at construction and at each reset) lays one over
/// the non-traversable ground near the env's spawn: on a pits-only map the covers are centred on a pit
/// far more often than chance (the share of pit ground within the cover's radius of the spawns); with
/// `hide = 1` every cover on a pit hides it under a phantom floor at its spawn's ground height. The
/// same with deferred resets (the RL adapter's mode), where [`LocomotionTask::reset_done`] starts the
/// new episodes: until session 13 it reset the robots but kept every env's first noise episode, so the
/// students of stages 2 and 3 trained with one partition and one cover per env, left where that env
/// first spawned.
#[test]
fn every_episode_gets_a_hazard_cover_over_a_pit_near_the_spawn() {
    covers_follow_the_spawns(false);
}

#[test]
fn every_episode_gets_a_hazard_cover_over_a_pit_near_the_spawn_with_deferred_resets() {
    covers_follow_the_spawns(true);
}

fn covers_follow_the_spawns(deferred: bool) {
    use wary_sim::glam::Vec2;
    use wary_sim::terrain::{TerrainKind, TerrainProportions};
    let mut cfg = small(8);
    cfg.terrain.proportions = TerrainProportions::only(TerrainKind::Pits);
    cfg.terrain.tile_size = 8.0;
    cfg.noise.cover.probability = 1.0;
    cfg.noise.cover.hide = 1.0;
    cfg.termination.episode_seconds = 0.1;
    let mut task = LocomotionTask::new(cfg, 5).unwrap();
    task.set_deferred_reset(deferred);
    // (cover centre, spawn, hides) of every env's current episode.
    let covers = |task: &mut LocomotionTask| -> Vec<(Vec2, Vec2, bool)> {
        (0..8)
            .map(|i| {
                let b = task.state(i).base_pos;
                let ground = task.terrain().grid().height(b.x, b.y);
                let field = task.noise_field_mut(i);
                let c = *field.cover().expect("a cover every episode");
                if let Some(floor) = field.cover_floor() {
                    assert!(
                        (floor - ground).abs() < 0.05,
                        "floor {floor}, ground {ground}"
                    );
                }
                (
                    Vec2::new(0.5 * (c.min[0] + c.max[0]), 0.5 * (c.min[1] + c.max[1])),
                    Vec2::new(b.x, b.y),
                    field.cover_floor().is_some(),
                )
            })
            .collect()
    };
    let mut all = covers(&mut task);
    let mut b = Buffers::new(8);
    let actions = vec![0.0; 8 * 16];
    for _ in 0..5 {
        b.step(&mut task, &actions);
        if deferred {
            task.reset_done();
            b.observe(&mut task);
        }
    }
    assert_eq!(task.stats().timeouts, 8, "every env was reset once");
    let second = covers(&mut task);
    assert!(
        all.iter().zip(&second).all(|(a, b)| a.0 != b.0),
        "new covers after the resets"
    );
    all.extend(second);
    let grid = task.terrain().grid();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let (mut on_pits, mut chance, mut dense) = (0, 0.0, 0);
    for (c, spawn, hides) in &all {
        assert!(
            c.distance(*spawn) <= 3.0 + 1e-3,
            "cover {c} is {} m from its spawn",
            c.distance(*spawn)
        );
        on_pits += !grid.is_traversable(c.x, c.y) as usize;
        assert_eq!(
            *hides,
            !grid.is_traversable(c.x, c.y),
            "cover {c}: hides only a pit"
        );
        let pit = (0..500)
            .filter(|_| {
                let (r, a) = (
                    3.0 * rng.random::<f32>().sqrt(),
                    rng.random_range(0.0..std::f32::consts::TAU),
                );
                !grid.is_traversable(spawn.x + r * a.cos(), spawn.y + r * a.sin())
            })
            .count();
        chance += pit as f64 / 500.0 / all.len() as f64;
        // Where pits make up a tenth of the disc, 64 tries miss them with probability 0.9^64 ≈ 0.001.
        if pit >= 50 {
            dense += 1;
            assert!(
                !grid.is_traversable(c.x, c.y),
                "cover {c} missed the pits ({pit} of 500)"
            );
        }
    }
    assert!(
        dense >= 4 && on_pits as f64 / 16.0 > 2.0 * chance,
        "{on_pits} of 16 covers centred on a pit; chance {chance:.3}"
    );
}

/// 8 robots sent to a goal every episode (`toward_cover = 1`) at 0.5-0.7 m/s, with a hazard cover in
/// each episode with probability `cover`; commands would resample every 2 steps and episodes last
/// 10 steps, so a test sees resets and any command that is not the goal's.
fn toward_cover_task(
    cover: f32,
    deferred: bool,
    adjust: impl FnOnce(&mut TaskConfig),
) -> LocomotionTask {
    let mut cfg = small(8);
    cfg.noise.cover.probability = cover;
    cfg.commands.toward_cover = 1.0;
    cfg.commands.toward_cover_speed = [0.5, 0.7];
    cfg.commands.resample_seconds = 0.04;
    cfg.termination.episode_seconds = 0.2;
    adjust(&mut cfg);
    let mut task = LocomotionTask::new(cfg, 8).unwrap();
    task.set_deferred_reset(deferred);
    task
}

/// `commands.toward_cover = 1` in an episode without a cover: a goal 2-8 m straight ahead at a speed
/// in `toward_cover_speed`, the robot keeping its spawn heading, for the whole episode.
#[test]
fn toward_cover_without_a_cover_sends_the_robot_straight_ahead() {
    for deferred in [false, true] {
        let mut task = toward_cover_task(0.0, deferred, |_| {});
        let mut b = Buffers::new(8);
        let actions = vec![0.0; 8 * 16];
        let mut start_yaw = [0.0f32; 8];
        for step in 0..25 {
            for i in 0..8 {
                assert!(task.noise_field_mut(i).cover().is_none());
                let fwd = task.state(i).base_rot * Vec3::X;
                let yaw = fwd.y.atan2(fwd.x);
                if step % 10 == 0 {
                    start_yaw[i] = yaw;
                } else {
                    // A goal 2-8 m ahead at 0.5-0.7 m/s, not a random velocity command (whose
                    // resampling every 2 steps would draw backward and sideways ones too), and the
                    // robot keeps its heading.
                    let cmd = task.command(i);
                    assert!(
                        cmd[0] > 0.3 && cmd[0] <= 0.7 + 1e-4 && cmd[1].abs() < 0.2,
                        "env {i}, step {step}: command {cmd:?}"
                    );
                    let off = yaw - start_yaw[i];
                    assert!(off.sin().atan2(off.cos()).abs() < 0.3, "env {i} turned");
                }
            }
            b.step(&mut task, &actions);
            if deferred {
                task.reset_done();
                b.observe(&mut task);
            }
        }
        assert_eq!(task.stats().timeouts, 16, "two resets per env");
    }
}

/// `commands.clear_path`: an episode without a cover turns the robot at its spawn to a heading along
/// which the ground is traversable for at least the 2.5 m of the nearest goal, on tiles full of pits,
/// where the spawn's random heading often is not.
#[test]
fn clear_path_turns_a_robot_without_a_cover_away_from_the_pits() {
    use wary_sim::glam::Vec2;
    use wary_sim::terrain::{TerrainKind, TerrainProportions};
    let clear_episodes = |clear_path: bool| {
        let mut task = toward_cover_task(0.0, true, |cfg| {
            cfg.terrain.proportions = TerrainProportions::only(TerrainKind::Pits);
            cfg.terrain.tile_size = 8.0;
            cfg.terrain.levels = 10;
            cfg.max_init_level = 9;
            cfg.commands.clear_path = clear_path;
        });
        let mut b = Buffers::new(8);
        let actions = vec![0.0; 8 * 16];
        let (mut clear, mut episodes) = (0, 0);
        for step in 0..30 {
            if step % 10 == 0 {
                for i in 0..8 {
                    let s = *task.state(i);
                    let fwd = s.base_rot * Vec3::X;
                    let dir = Vec2::new(fwd.x, fwd.y).normalize();
                    let p = Vec2::new(s.base_pos.x, s.base_pos.y);
                    let grid = task.terrain().grid();
                    episodes += 1;
                    if (0..=50).all(|k| {
                        let q = p + dir * (0.05 * k as f32);
                        grid.is_traversable(q.x, q.y)
                    }) {
                        clear += 1;
                    }
                }
            }
            b.step(&mut task, &actions);
            task.reset_done();
            b.observe(&mut task);
        }
        (clear, episodes)
    };
    let (clear, n) = clear_episodes(true);
    assert!(clear >= n - 1, "{clear} of {n} episodes on a clear path");
    let (plain, n) = clear_episodes(false);
    assert!(
        plain + 4 <= clear,
        "{plain} of {n} straight-ahead paths were clear too"
    );
}

/// `termination.hidden_cover`: a foot or the base inside a cover that hides its hazard ends the
/// episode as a fall, on flat ground; a cover that hides nothing does not, nor does either without
/// the setting.
#[test]
fn stepping_into_a_cover_that_hides_a_hazard_ends_the_episode() {
    use wary_sim::noise::{NoiseConfig, NoisePreset, NoiseRegion};
    use wary_sim::terrain::{TerrainKind, TerrainProportions};
    for on in [false, true] {
        let mut cfg = small(3);
        cfg.terrain.proportions = TerrainProportions::only(TerrainKind::Flat);
        cfg.termination.hidden_cover = on;
        let mut task = LocomotionTask::new(cfg, 4).unwrap();
        task.set_deferred_reset(true);
        let centre = task.terrain().tile_centre(0, 0);
        // Env 0 stands with its front feet (about 0.35 m ahead of the base) in a hiding cover, env 1
        // in the middle of one that hides nothing, env 2 just in front of a hiding one.
        let square = |x0: f32, x1: f32| NoiseRegion {
            min: [centre.x + x0, centre.y - 1.0],
            max: [centre.x + x1, centre.y + 1.0],
            config: NoiseConfig::preset(NoisePreset::Noisy),
        };
        for (i, (x0, floor)) in [(0.2, Some(0.0)), (-1.0, None), (0.8, Some(0.0))]
            .into_iter()
            .enumerate()
        {
            task.place(i, centre, 0.0);
            task.noise_field_mut(i)
                .set_cover(square(x0, x0 + 2.0), floor);
        }
        let mut b = Buffers::new(3);
        b.step(&mut task, &[0.0; 3 * 16]);
        let fell: Vec<bool> = (0..3).map(|i| task.done_flags(i).fall).collect();
        assert_eq!(fell, [on, false, false], "hidden_cover = {on}");
        assert_eq!(b.terminated[0], on);
    }
}

/// `commands.cover_approach = [2.5, 3.5]`: an episode with a cover starts with the cover's near side
/// 2.5-3.5 m ahead of the robot, on the line to its centre, wherever the ground allows (on tiles full
/// of pits not always); without it the cover lies wherever its pit happens to, mostly nearer.
#[test]
fn cover_approach_moves_the_spawn_to_a_distance_before_the_cover() {
    use wary_sim::glam::Vec2;
    use wary_sim::terrain::{TerrainKind, TerrainProportions};
    let near_sides = |approach: [f32; 2]| {
        let mut task = toward_cover_task(1.0, true, |cfg| {
            cfg.terrain.proportions = TerrainProportions::only(TerrainKind::Pits);
            cfg.terrain.tile_size = 8.0;
            cfg.terrain.levels = 10;
            cfg.max_init_level = 9;
            cfg.noise.cover.at_edge = true;
            cfg.commands.cover_approach = approach;
        });
        let mut b = Buffers::new(8);
        let actions = vec![0.0; 8 * 16];
        let mut near = Vec::new();
        for step in 0..30 {
            if step % 10 == 0 {
                for i in 0..8 {
                    let s = *task.state(i);
                    let p = Vec2::new(s.base_pos.x, s.base_pos.y);
                    let c = *task.noise_field_mut(i).cover().expect("a cover");
                    let (lo, hi) = (Vec2::from(c.min), Vec2::from(c.max));
                    let to = 0.5 * (lo + hi) - p;
                    let dir = to.normalize();
                    let reach = 0.5 * (hi.x - lo.x) / dir.x.abs().max(dir.y.abs());
                    // The robot stands on traversable ground, at its spawn's height.
                    assert!(task.terrain().grid().is_traversable(p.x, p.y));
                    near.push(to.length() - reach);
                }
            }
            b.step(&mut task, &actions);
            task.reset_done();
            b.observe(&mut task);
        }
        near
    };
    let within = |near: &[f32]| near.iter().filter(|&&d| (2.48..=3.52).contains(&d)).count();
    let moved = near_sides([2.5, 3.5]);
    let fixed = near_sides([0.0, 0.0]);
    let n = moved.len();
    assert!(
        within(&moved) * 3 >= 2 * n && within(&fixed) * 6 <= n,
        "near sides 2.5-3.5 m ahead: {} of {n} with the approach ({moved:?}), {} without ({fixed:?})",
        within(&moved),
        within(&fixed)
    );
}

/// `commands.toward_cover = 1`: every episode with a cover (at construction, at auto and deferred
/// resets) turns the robot to face the cover's centre within 0.3 rad and walks it to a goal beyond the
/// cover on the line from the spawn through its centre, at a speed in `toward_cover_speed`; the
/// command stays for the episode (no resampling). `place` (the evaluations) leaves commands alone.
#[test]
fn toward_cover_sends_the_robot_through_the_cover() {
    use wary_sim::glam::Vec2;
    use wary_sim::terrain::{TerrainKind, TerrainProportions};
    for deferred in [false, true] {
        let mut task = toward_cover_task(1.0, deferred, |cfg| {
            cfg.terrain.proportions = TerrainProportions::only(TerrainKind::Pits);
            cfg.terrain.tile_size = 8.0;
        });
        let mut b = Buffers::new(8);
        let actions = vec![0.0; 8 * 16];
        let mut checked = 0;
        for step in 0..25 {
            for i in 0..8 {
                let s = *task.state(i);
                let p = Vec2::new(s.base_pos.x, s.base_pos.y);
                let c = *task
                    .noise_field_mut(i)
                    .cover()
                    .expect("a cover every episode");
                let centre = Vec2::new(0.5 * (c.min[0] + c.max[0]), 0.5 * (c.min[1] + c.max[1]));
                let fwd = s.base_rot * Vec3::X;
                let to = centre - p;
                // At an episode's start (step 0 and right after the resets at steps 10 and 20).
                if step % 10 == 0 && to.length() > 0.5 {
                    let off = fwd.y.atan2(fwd.x) - to.y.atan2(to.x);
                    let off = off.sin().atan2(off.cos()).abs();
                    assert!(
                        off < 0.3 + 0.02,
                        "env {i}, step {step}: {off} rad off the cover"
                    );
                    checked += 1;
                }
                // The goal lies ahead, beyond the cover: the command walks forward at 0.5-0.7 m/s
                // at most, turning towards it.
                let cmd = task.command(i);
                if step % 10 != 0 {
                    assert!(
                        (0.0..=0.7 + 1e-4).contains(&cmd[0]) && cmd[0] > 0.3,
                        "env {i}, step {step}: command {cmd:?}"
                    );
                }
            }
            b.step(&mut task, &actions);
            if deferred {
                task.reset_done();
                b.observe(&mut task);
            }
        }
        assert_eq!(task.stats().timeouts, 16, "two resets per env");
        assert!(
            checked >= 12,
            "only {checked} episodes started outside their cover"
        );
        // `place` keeps the robot's heading.
        task.place(0, Vec2::new(20.0, 20.0), 1.0);
        let fwd = task.state(0).base_rot * Vec3::X;
        assert!((fwd.y.atan2(fwd.x) - 1.0).abs() < 1e-3);
    }
}
