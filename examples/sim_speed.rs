//! Env steps per second of the locomotion task with random actions on the default mixed terrain,
//! observations included, by wall clock and by CPU time (`wary::cli::process_cpu_seconds`, so the
//! figure per core holds on a busy machine), for profiling and the report. Flags override the physics
//! settings one at a time (`--iters`, `--pgs`, `--stab`, `--pred`, `--per-world`, `--resolution`).
//!
//! `cargo run --release --example sim_speed -- --envs 64 --threads 1 --steps 300`
//!
//! Instruction counts (repeatable under load): `valgrind --tool=callgrind` on
//! `sim_speed --envs 16 --threads 1 --steps 40 --small`, then the inclusive counts of
//! `LocomotionTask::step` and `LocomotionTask::observe` divided by 640 env steps.

use std::time::Instant;

use clap::Parser;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use wary::cli::{RunArgs, process_cpu_seconds as cpu_seconds, write_json};
use wary_sim::task::obs::{HEIGHTS_DIM, PRIVILEGED_DIM, PROPRIO_DIM};
use wary_sim::task::{LocomotionTask, Observations, StepOutputs, TaskConfig};
use wary_sim::terrain::{TerrainKind, TerrainProportions};

#[derive(Parser)]
struct Args {
    #[command(flatten)]
    run: RunArgs,
    /// Number of envs.
    #[arg(long, default_value_t = 64)]
    envs: usize,
    /// Rayon threads.
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// Policy steps to run.
    #[arg(long, default_value_t = 200)]
    steps: usize,
    /// Robots per rapier world (default: the task default).
    #[arg(long)]
    per_world: Option<usize>,
    /// Rapier solver iterations (default: the task default).
    #[arg(long)]
    iters: Option<usize>,
    /// Rapier internal PGS iterations.
    #[arg(long)]
    pgs: Option<usize>,
    /// Warm-start joints.
    #[arg(long)]
    warm: Option<bool>,
    /// Rapier internal stabilisation iterations.
    #[arg(long)]
    stab: Option<usize>,
    /// Speculative contact (prediction) distance, m.
    #[arg(long)]
    pred: Option<f32>,
    /// Robot-terrain contacts through `wary_sim::contact::GroundContacts` (default: the task default).
    #[arg(long)]
    ground_contacts: Option<bool>,
    /// Flat terrain instead of the mixed curriculum map.
    #[arg(long)]
    flat: bool,
    /// Zero actions (the FTG alone) instead of uniform random actions in [-1, 1].
    #[arg(long)]
    zero: bool,
    /// A small map (2 levels × 4 columns) instead of the default 10 × 20, for callgrind runs.
    #[arg(long)]
    small: bool,
    /// Terrain resolution (m; default: the terrain default, 0.05). Physics and scans share it.
    #[arg(long)]
    resolution: Option<f32>,
    /// Also track the joint constraint error of every env after every step (not timed separately; adds
    /// a little work): its largest value and its mean over envs and steps.
    #[arg(long)]
    joint_error: bool,
    /// Skip observations.
    #[arg(long)]
    no_observe: bool,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let out = args.run.out_dir("sim_speed")?;
    let mut cfg = TaskConfig {
        num_envs: args.envs,
        ..TaskConfig::default()
    };
    if let Some(v) = args.per_world {
        cfg.robots_per_world = v;
    }
    if let Some(v) = args.iters {
        cfg.physics.solver_iterations = v;
    }
    if let Some(v) = args.pgs {
        cfg.physics.pgs_iterations = v;
    }
    if let Some(v) = args.warm {
        cfg.physics.warmstart_joints = v;
    }
    if let Some(v) = args.stab {
        cfg.physics.stabilization_iterations = v;
    }
    if let Some(v) = args.pred {
        cfg.physics.prediction_distance = v;
    }
    if let Some(v) = args.ground_contacts {
        cfg.physics.ground_contacts = v;
    }
    if args.small {
        cfg.terrain.levels = 2;
        cfg.terrain.columns = 4;
        cfg.max_init_level = 1;
    }
    if let Some(v) = args.resolution {
        cfg.terrain.resolution = v;
    }
    if args.flat {
        cfg.terrain.proportions = TerrainProportions::only(TerrainKind::Flat);
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads)
        .build()?;
    let mut task = pool.install(|| LocomotionTask::new(cfg.clone(), args.run.seed))?;
    let n = args.envs;
    let a = task.action_dim();
    let mut rng = ChaCha8Rng::seed_from_u64(args.run.seed);
    let mut actions = vec![0.0f32; n * a];
    let (mut reward, mut term, mut trunc) = (vec![0.0; n], vec![false; n], vec![false; n]);
    let mut proprio = vec![0.0; n * PROPRIO_DIM];
    let (mut ht, mut hn, mut hm) = (
        vec![0.0; n * HEIGHTS_DIM],
        vec![0.0; n * HEIGHTS_DIM],
        vec![0.0; n * HEIGHTS_DIM],
    );
    let mut privileged = vec![0.0; n * PRIVILEGED_DIM];
    let (c0, t0) = (cpu_seconds(), Instant::now());
    let mut dones = 0usize;
    let (mut err_max, mut err_sum) = (0.0f32, 0.0f64);
    pool.install(|| {
        for _ in 0..args.steps {
            if !args.zero {
                for v in &mut actions {
                    *v = rng.random_range(-1.0..1.0);
                }
            }
            task.step(
                &actions,
                StepOutputs {
                    reward: &mut reward,
                    terminated: &mut term,
                    truncated: &mut trunc,
                },
            );
            dones += term.iter().filter(|&&d| d).count();
            if args.joint_error {
                for i in 0..n {
                    let (w, r) = task.world(i);
                    let e = w.joint_error(r);
                    err_max = err_max.max(e);
                    err_sum += e as f64;
                }
            }
            if !args.no_observe {
                task.observe(Observations {
                    proprio: &mut proprio,
                    heights_true: &mut ht,
                    heights_noisy: &mut hn,
                    heights_missing: &mut hm,
                    privileged: &mut privileged,
                });
            }
        }
    });
    let wall = t0.elapsed().as_secs_f64();
    let cpu = cpu_seconds() - c0;
    let env_steps = (n * args.steps) as f64;
    let summary = serde_json::json!({
        "envs": n, "threads": args.threads, "steps": args.steps, "flat": args.flat, "zero_actions": args.zero,
        "robots_per_world": cfg.robots_per_world, "solver_iterations": cfg.physics.solver_iterations, "pgs_iterations": cfg.physics.pgs_iterations,
        "warmstart_joints": cfg.physics.warmstart_joints, "stabilization_iterations": cfg.physics.stabilization_iterations,
        "prediction_distance": cfg.physics.prediction_distance, "resolution": cfg.terrain.resolution, "observe": !args.no_observe,
        "env_steps_per_wall_s": env_steps / wall, "env_steps_per_cpu_s": env_steps / cpu.max(1e-9),
        "terminations": dones, "non_finite_resets": task.stats().non_finite_resets,
        "unhealthy_resets": task.stats().unhealthy_resets(),
        "joint_error_max_m": args.joint_error.then_some(err_max),
        "joint_error_mean_m": args.joint_error.then_some(err_sum / env_steps),
    });
    write_json(&out.join("summary.json"), &summary)?;
    println!(
        "sim_speed: {n} envs ({} per world), {} threads, i{} pgs{} stab{} warm {} pred {} res {}: {:.0} env steps/s wall, {:.0} per CPU-second, {dones} terminations",
        cfg.robots_per_world,
        args.threads,
        cfg.physics.solver_iterations,
        cfg.physics.pgs_iterations,
        cfg.physics.stabilization_iterations,
        cfg.physics.warmstart_joints,
        cfg.physics.prediction_distance,
        cfg.terrain.resolution,
        env_steps / wall,
        env_steps / cpu.max(1e-9)
    );
    if args.joint_error {
        println!(
            "sim_speed: joint error over envs and steps: max {:.1} mm, mean {:.2} mm",
            1e3 * err_max,
            1e3 * err_sum / env_steps
        );
    }
    Ok(())
}
