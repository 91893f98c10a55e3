//! The foot trajectory generator on its own (no policy): ANYmal D
//! 1. trots in place on flat ground with zero actions,
//! 2. walks forward on flat ground with a constant forward offset (the same +0.07 rad HFE residual on
//!    every leg, i.e. action 0.14 on the four HFE residual entries),
//! 3. walks forward with the same offset over rough terrain (by default a `discrete` obstacles tile at
//!    difficulty 0.3: 1–2 m rectangles raised or lowered by 0.055 or 0.11 m, starting 5 m from the tile
//!    centre, off its flat platform). The open-loop gait steps down such blocks but stalls at rises of
//!    ~0.2 m: it is the generator alone, without a policy.
//!
//! Writes into `--out`: `trajectory.png` (the rough-terrain base path, top view, over the terrain's height
//! map), `trajectory_flat.png` (the two flat runs), `gait.png` and `gait_flat.png` (foot contacts over the
//! last 4 s of the forward runs) and `summary.json`; prints per run the distance walked, falls, the
//! largest joint constraint error and the simulation speed (policy steps per wall- and CPU-second, one
//! robot in one world, one thread).
//!
//! `cargo run --release --example walk -- --out runs/walk --seed 0`

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use clap::Parser;
use plotters::prelude::*;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use wary::cli::{RunArgs, process_cpu_seconds, write_json};
use wary_sim::gait::{Ftg, GaitConfig, action_to_targets};
use wary_sim::glam::{Quat, Vec2, Vec3};
use wary_sim::robot::{NUM_JOINTS, RobotConfig, RobotModel};
use wary_sim::terrain::{HeightGrid, TerrainKind};
use wary_sim::world::{Contacts, Ground, PhysicsConfig, RobotState, RobotWorld};

#[derive(Parser)]
struct Args {
    #[command(flatten)]
    run: RunArgs,
    /// Seconds per run.
    #[arg(long, default_value_t = 20.0)]
    seconds: f32,
    /// Forward offset of the walking runs: action on the four HFE residuals (× residual_scale 0.5 rad).
    #[arg(long, default_value_t = 0.14)]
    forward: f32,
    /// Terrain kind of the third run (a `TerrainKind` name: rough_slope, discrete, stairs_up, ...).
    #[arg(long, default_value = "discrete")]
    terrain: String,
    /// Difficulty of that terrain tile, in [0, 1].
    #[arg(long, default_value_t = 0.3)]
    difficulty: f32,
    /// Start of the rough-terrain run along x (m from the tile centre; the central 3 m platform of the
    /// generators is flat, so the default starts among the obstacles).
    #[arg(long, default_value_t = -5.0)]
    start_x: f32,
    /// Override the rapier solver iterations (default: `PhysicsConfig::default()`).
    #[arg(long)]
    iters: Option<usize>,
    /// Override the internal PGS iterations per solver iteration.
    #[arg(long)]
    pgs: Option<usize>,
    /// Override the internal stabilisation iterations.
    #[arg(long)]
    stab: Option<usize>,
    /// Override the contact prediction distance (m).
    #[arg(long)]
    pred: Option<f32>,
    /// Robot-terrain contacts through `wary_sim::contact::GroundContacts` (default: true).
    #[arg(long)]
    ground_contacts: Option<bool>,
}

struct Trace {
    name: String,
    xy: Vec<(f64, f64)>,
    /// Base height above the ground under it.
    clearance: Vec<f64>,
    contacts: Vec<[bool; 4]>,
    /// Where each fall happened.
    fall_at: Vec<(f64, f64)>,
    /// Largest joint constraint error seen (m).
    joint_error: f32,
    policy_steps: usize,
    wall: f64,
    cpu: f64,
}

impl Trace {
    /// Straight-line distance from the start to the end, summed over segments between falls (m).
    fn distance(&self) -> f64 {
        self.segments()
            .iter()
            .map(|s| {
                let (a, b) = (s[0], s[s.len() - 1]);
                ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt()
            })
            .sum()
    }

    /// Forward progress (x) summed over segments between falls (m).
    fn dx(&self) -> f64 {
        self.segments()
            .iter()
            .map(|s| s[s.len() - 1].0 - s[0].0)
            .sum()
    }

    /// The path split at the resets after falls.
    fn segments(&self) -> Vec<&[(f64, f64)]> {
        let mut out = Vec::new();
        let mut start = 0;
        for (i, w) in self.xy.windows(2).enumerate() {
            let jump = ((w[1].0 - w[0].0).powi(2) + (w[1].1 - w[0].1).powi(2)).sqrt();
            if jump > 0.5 {
                out.push(&self.xy[start..=i]);
                start = i + 1;
            }
        }
        out.push(&self.xy[start..]);
        out
    }
}

struct Scene<'a> {
    ground: Ground,
    height: &'a dyn Fn(f32, f32) -> f32,
    start: Vec2,
}

fn run(
    name: &str,
    model: &Arc<RobotModel>,
    scene: &Scene<'_>,
    physics: &PhysicsConfig,
    forward: f32,
    seconds: f32,
    rng: &mut ChaCha8Rng,
) -> Trace {
    let robot = RobotConfig::default();
    let gait = GaitConfig::default();
    let policy_dt = physics.dt * physics.decimation as f32;
    let nominal = model.foot_positions_fk(&robot.default_pose);
    let (sx, sy) = (scene.start.x, scene.start.y);
    let start = Vec3::new(sx, sy, (scene.height)(sx, sy) + robot.base_height);
    let mut world = RobotWorld::new(model.clone(), &scene.ground, physics, &robot, start);
    // A small random initial yaw from the seed, so that seeds differ.
    let yaw = Quat::from_rotation_z(rng.random_range(-0.05f32..0.05));
    world.reset(0, start, yaw, &robot.default_pose);
    let mut ftg = Ftg::new(&gait);
    let mut action = [0.0f32; 16];
    for leg in 0..4 {
        action[4 + 3 * leg + 1] = forward;
    }
    let mut targets = [0.0f32; NUM_JOINTS];
    let (mut st, mut ct) = (RobotState::default(), Contacts::default());
    let mut ok = [true];
    let steps = (seconds / policy_dt).round() as usize;
    let mut trace = Trace {
        name: name.into(),
        xy: Vec::with_capacity(steps),
        clearance: Vec::with_capacity(steps),
        contacts: Vec::with_capacity(steps),
        fall_at: Vec::new(),
        joint_error: 0.0,
        policy_steps: steps,
        wall: 0.0,
        cpu: 0.0,
    };
    let (t0, c0) = (Instant::now(), process_cpu_seconds());
    for _ in 0..steps {
        action_to_targets(
            model,
            &gait,
            &robot.default_pose,
            &nominal,
            &mut ftg,
            policy_dt,
            &action,
            &mut targets,
        );
        for _ in 0..physics.decimation {
            world.step(std::slice::from_ref(&targets), &robot, &mut ok);
        }
        world.state(0, &mut st);
        world.contacts(std::slice::from_mut(&mut ct));
        trace.joint_error = trace.joint_error.max(world.joint_error(0));
        let (x, y) = (st.base_pos.x, st.base_pos.y);
        let clearance = st.base_pos.z - (scene.height)(x, y);
        trace.xy.push((x as f64, y as f64));
        trace.clearance.push(clearance as f64);
        trace.contacts.push(ct.foot);
        let up = st.base_rot * Vec3::Z;
        if ct.base || clearance < 0.3 || up.z < 0.5 || !ok[0] {
            trace.fall_at.push((x as f64, y as f64));
            world.reset(0, start, yaw, &robot.default_pose);
            ftg = Ftg::new(&gait);
            ok[0] = true;
        }
    }
    trace.wall = t0.elapsed().as_secs_f64();
    trace.cpu = process_cpu_seconds() - c0;
    trace
}

/// A window around every path, padded by `pad`, widened to the aspect `w / h`.
fn window(traces: &[&Trace], pad: f64, aspect: f64) -> ((f64, f64), (f64, f64)) {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for t in traces {
        for &(x, y) in &t.xy {
            x0 = x0.min(x - pad);
            x1 = x1.max(x + pad);
            y0 = y0.min(y - pad);
            y1 = y1.max(y + pad);
        }
    }
    let (w, h) = (x1 - x0, y1 - y0);
    if w > aspect * h {
        let c = 0.5 * (y0 + y1);
        (y0, y1) = (c - 0.5 * w / aspect, c + 0.5 * w / aspect);
    } else {
        let c = 0.5 * (x0 + x1);
        (x0, x1) = (c - 0.5 * h * aspect, c + 0.5 * h * aspect);
    }
    ((x0, x1), (y0, y1))
}

fn plot_trajectory(
    path: &Path,
    title: &str,
    traces: &[&Trace],
    terrain: Option<&HeightGrid>,
) -> anyhow::Result<()> {
    let (w, h) = (1000u32, 700u32);
    // Plot area aspect (the label areas and margins take ~95 px across and ~90 px down).
    let aspect = (w - 95) as f64 / (h - 90) as f64;
    let ((x0, x1), (y0, y1)) = window(traces, 1.2, aspect);
    let mut caption = title.to_string();
    let range = terrain.map(|g| {
        let (mut lo, mut hi) = (f64::MAX, f64::MIN);
        let step = g.resolution() as f64;
        let mut y = y0;
        while y <= y1 {
            let mut x = x0;
            while x <= x1 {
                let z = g.height(x as f32, y as f32) as f64;
                lo = lo.min(z);
                hi = hi.max(z);
                x += step;
            }
            y += step;
        }
        (lo, hi.max(lo + 0.01))
    });
    if let Some((lo, hi)) = range {
        caption = format!("{caption}; ground {lo:.2} (dark) to {hi:.2} m (light)");
    }
    let root = BitMapBackend::new(path, (w, h)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(caption, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    match (terrain, range) {
        (Some(g), Some(r)) => wary::plot::draw_height_map(
            &mut chart,
            (x0, x1),
            (y0, y1),
            g.resolution() as f64,
            r,
            |x, y| g.height(x as f32, y as f32) as f64,
        )?,
        _ => chart.plotting_area().fill(&RGBColor(225, 225, 215))?,
    }
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .light_line_style(TRANSPARENT)
        .draw()?;
    let colours = [RGBColor(31, 119, 180), RGBColor(214, 39, 40)];
    let colours = if terrain.is_some() {
        [WHITE, WHITE]
    } else {
        colours
    };
    for (t, c) in traces.iter().zip(colours) {
        let mut first = true;
        for seg in t.segments() {
            let s = chart.draw_series(LineSeries::new(seg.iter().copied(), c.stroke_width(3)))?;
            if first {
                s.label(format!(
                    "{}: {:.2} m, {} falls",
                    t.name,
                    t.distance(),
                    t.fall_at.len()
                ))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(3))
                });
                first = false;
            }
        }
        if let (Some(&a), Some(&b)) = (t.xy.first(), t.xy.last()) {
            chart.draw_series([
                Circle::new(a, 6, GREEN.filled()),
                Circle::new(b, 6, BLACK.filled()),
            ])?;
        }
        chart.draw_series(
            t.fall_at
                .iter()
                .map(|&p| Cross::new(p, 7, RED.stroke_width(3))),
        )?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    Ok(())
}

fn plot_gait(path: &Path, trace: &Trace, policy_dt: f64, window: f64) -> anyhow::Result<()> {
    let n = trace.contacts.len();
    let first = n.saturating_sub((window / policy_dt) as usize);
    let t_end = n as f64 * policy_dt;
    let t_start = first as f64 * policy_dt;
    let root = BitMapBackend::new(path, (1000, 360)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!(
                "Gait diagram ({}): foot contacts, last {window:.0} s",
                trace.name
            ),
            ("sans-serif", 20),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(t_start..t_end, 0.0..4.0)?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_labels(9)
        .y_label_formatter(&|y: &f64| {
            let names = ["RH", "LH", "RF", "LF"];
            if (y.fract() - 0.5).abs() < 1e-6 && *y < 4.0 {
                names[*y as usize].into()
            } else {
                String::new()
            }
        })
        .disable_y_mesh()
        .draw()?;
    // Diagonal pairs share a colour: LF + RH and RF + LH step together in a trot.
    let colours = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(255, 127, 14),
        RGBColor(31, 119, 180),
    ];
    for leg in 0..4 {
        let row = 3.0 - leg as f64;
        let mut rects = Vec::new();
        for i in first..n {
            if trace.contacts[i][leg] {
                let t = i as f64 * policy_dt;
                rects.push(Rectangle::new(
                    [(t, row + 0.15), (t + policy_dt, row + 0.85)],
                    colours[leg].filled(),
                ));
            }
        }
        chart.draw_series(rects)?;
    }
    root.present()?;
    Ok(())
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let out = args.run.out_dir("walk")?;
    wary::plot::init_fonts()?;
    let kind = TerrainKind::ALL
        .into_iter()
        .find(|k| k.name() == args.terrain)
        .ok_or_else(|| anyhow::anyhow!("--terrain {}: not a terrain kind", args.terrain))?;
    anyhow::ensure!(
        (0.0..=1.0).contains(&args.difficulty),
        "--difficulty must be in [0, 1]"
    );
    let mut physics = PhysicsConfig::default();
    if let Some(v) = args.iters {
        physics.solver_iterations = v;
    }
    if let Some(v) = args.pgs {
        physics.pgs_iterations = v;
    }
    if let Some(v) = args.stab {
        physics.stabilization_iterations = v;
    }
    if let Some(v) = args.pred {
        physics.prediction_distance = v;
    }
    if let Some(v) = args.ground_contacts {
        physics.ground_contacts = v;
    }
    let model = RobotModel::anymal_d();
    let mut rng = ChaCha8Rng::seed_from_u64(args.run.seed);

    let flat_height = |_: f32, _: f32| 0.0f32;
    let flat = Scene {
        ground: Ground::flat(100.0),
        height: &flat_height,
        start: Vec2::ZERO,
    };
    // One 16 m tile centred on the origin; the robot starts at (start_x, 0) facing +x.
    let side = 16.0f32;
    let resolution = 0.05f32;
    let n = (side / resolution).round() as usize + 1;
    let mut grid = HeightGrid::flat(Vec2::splat(-0.5 * side), resolution, n, n);
    kind.generate(&mut grid, args.difficulty, &mut rng);
    let terrain_height = |x: f32, y: f32| grid.height(x, y);
    let rough = Scene {
        ground: Ground::from_grid(&grid),
        height: &terrain_height,
        start: Vec2::new(args.start_x, 0.0),
    };

    let f = args.forward;
    let s = args.seconds;
    let runs = [
        run(
            "flat, zero action",
            &model,
            &flat,
            &physics,
            0.0,
            s,
            &mut rng,
        ),
        run(
            &format!("flat, forward {f:.2}"),
            &model,
            &flat,
            &physics,
            f,
            s,
            &mut rng,
        ),
        run(
            &format!("{} d {:.2}, forward {f:.2}", kind.name(), args.difficulty),
            &model,
            &rough,
            &physics,
            f,
            s,
            &mut rng,
        ),
    ];
    let policy_dt = (physics.dt * physics.decimation as f32) as f64;
    plot_trajectory(
        &out.join("trajectory.png"),
        &format!("ANYmal D, FTG trot on {}", kind.name()),
        &[&runs[2]],
        Some(&grid),
    )?;
    plot_trajectory(
        &out.join("trajectory_flat.png"),
        "ANYmal D, FTG trot on flat ground (top view)",
        &[&runs[0], &runs[1]],
        None,
    )?;
    plot_gait(&out.join("gait.png"), &runs[2], policy_dt, 4.0)?;
    plot_gait(&out.join("gait_flat.png"), &runs[1], policy_dt, 4.0)?;
    let mut summary = Vec::new();
    for t in &runs {
        let zmin = t.clearance.iter().copied().fold(f64::MAX, f64::min);
        let (wall, cpu) = (
            t.policy_steps as f64 / t.wall,
            t.policy_steps as f64 / t.cpu.max(1e-9),
        );
        println!(
            "{}: distance {:.2} m (dx {:.2} m), falls {}, min base clearance {zmin:.3} m, max joint error {:.1} mm, {wall:.0} policy steps/s wall, {cpu:.0} per CPU-second",
            t.name,
            t.distance(),
            t.dx(),
            t.fall_at.len(),
            1e3 * t.joint_error
        );
        summary.push(serde_json::json!({
            "run": t.name, "seconds": args.seconds, "distance_m": t.distance(), "dx_m": t.dx(),
            "falls": t.fall_at.len(), "min_base_clearance_m": zmin, "max_joint_error_m": t.joint_error,
            "policy_steps_per_wall_s": wall, "policy_steps_per_cpu_s": cpu,
        }));
    }
    write_json(&out.join("summary.json"), &summary)?;
    let steps: usize = runs.iter().map(|t| t.policy_steps).sum();
    let wall: f64 = runs.iter().map(|t| t.wall).sum();
    println!(
        "walk: in place {:.2} m / {} falls, flat forward {:.2} m / {} falls, {} forward {:.2} m / {} falls, {:.0} policy steps/s (one robot), wrote {}",
        runs[0].distance(),
        runs[0].fall_at.len(),
        runs[1].dx(),
        runs[1].fall_at.len(),
        kind.name(),
        runs[2].dx(),
        runs[2].fall_at.len(),
        steps as f64 / wall,
        out.display()
    );
    Ok(())
}
