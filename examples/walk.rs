//! The foot trajectory generator on its own: ANYmal D trots in place with zero actions, then walks
//! forward with a constant forward offset (the same +0.07 rad HFE residual on every leg, i.e. action
//! 0.14 on the four HFE residual entries), on flat ground.
//!
//! Writes `trajectory.png` (base paths over the terrain, top view), `gait.png` (foot contacts over time)
//! and `summary.json` into `--out`, prints the distance walked, falls and physics speed.
//!
//! `cargo run --release --example walk -- --out runs/walk --seed 0`

use std::path::Path;
use std::time::Instant;

use clap::Parser;
use plotters::prelude::*;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use wary::cli::{RunArgs, write_json};
use wary_sim::gait::{Ftg, GaitConfig, action_to_targets};
use wary_sim::glam::{Quat, Vec3};
use wary_sim::robot::{NUM_JOINTS, RobotConfig, RobotModel};
use wary_sim::world::{Contacts, Ground, PhysicsConfig, RobotState, RobotWorld};

#[derive(Parser)]
struct Args {
    #[command(flatten)]
    run: RunArgs,
    /// Seconds per run.
    #[arg(long, default_value_t = 20.0)]
    seconds: f32,
    /// Forward offset of the second run: action on the four HFE residuals (× residual_scale 0.5 rad).
    #[arg(long, default_value_t = 0.14)]
    forward: f32,
}

struct Trace {
    name: String,
    xy: Vec<(f64, f64)>,
    z: Vec<f64>,
    contacts: Vec<[bool; 4]>,
    falls: usize,
    policy_steps: usize,
    seconds: f64,
}

fn run(
    name: &str,
    model: &std::sync::Arc<RobotModel>,
    ground: &Ground,
    forward: f32,
    seconds: f32,
    rng: &mut ChaCha8Rng,
) -> Trace {
    let robot = RobotConfig::default();
    let physics = PhysicsConfig::default();
    let gait = GaitConfig::default();
    let policy_dt = physics.dt * physics.decimation as f32;
    let nominal = model.foot_positions_fk(&robot.default_pose);
    let start = Vec3::new(0.0, 0.0, robot.base_height);
    let mut world = RobotWorld::new(model.clone(), ground, &physics, &robot, start);
    // A small random initial yaw from the seed, so that seeds differ.
    let yaw = rng.random_range(-0.05f32..0.05);
    world.reset(0, start, Quat::from_rotation_z(yaw), &robot.default_pose);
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
        xy: Vec::new(),
        z: Vec::new(),
        contacts: Vec::new(),
        falls: 0,
        policy_steps: steps,
        seconds: 0.0,
    };
    let t0 = Instant::now();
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
        trace.xy.push((st.base_pos.x as f64, st.base_pos.y as f64));
        trace.z.push(st.base_pos.z as f64);
        trace.contacts.push(ct.foot);
        let up = st.base_rot * Vec3::Z;
        if ct.base || st.base_pos.z < 0.3 || up.z < 0.5 {
            trace.falls += 1;
            world.reset(0, start, Quat::IDENTITY, &robot.default_pose);
            ftg = Ftg::new(&gait);
        }
    }
    trace.seconds = t0.elapsed().as_secs_f64();
    trace
}

fn plot_trajectory(path: &Path, traces: &[&Trace]) -> anyhow::Result<()> {
    let (mut x0, mut x1, mut y0, mut y1) = (-1.0f64, 1.0f64, -1.0f64, 1.0f64);
    for t in traces {
        for &(x, y) in &t.xy {
            x0 = x0.min(x - 0.5);
            x1 = x1.max(x + 0.5);
            y0 = y0.min(y - 0.5);
            y1 = y1.max(y + 0.5);
        }
    }
    // Equal aspect: widen the narrower range.
    let (w, h) = (x1 - x0, y1 - y0);
    if w > 1.6 * h {
        let c = 0.5 * (y0 + y1);
        y0 = c - w / 3.2;
        y1 = c + w / 3.2;
    } else {
        let c = 0.5 * (x0 + x1);
        x0 = c - 0.8 * h;
        x1 = c + 0.8 * h;
    }
    let root = BitMapBackend::new(path, (1000, 660)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "ANYmal D, FTG trot: base path over flat ground (top view)",
            ("sans-serif", 22),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    chart.plotting_area().fill(&RGBColor(225, 225, 215))?;
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .draw()?;
    let colours = [RGBColor(31, 119, 180), RGBColor(214, 39, 40)];
    for (t, c) in traces.iter().zip(colours) {
        chart
            .draw_series(LineSeries::new(t.xy.iter().copied(), c.stroke_width(2)))?
            .label(format!("{} ({} falls)", t.name, t.falls))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
        if let (Some(&a), Some(&b)) = (t.xy.first(), t.xy.last()) {
            chart.draw_series([
                Circle::new(a, 5, c.filled()),
                Circle::new(b, 5, BLACK.filled()),
            ])?;
        }
    }
    chart
        .configure_series_labels()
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
            ("sans-serif", 22),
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
    let model = RobotModel::anymal_d();
    let ground = Ground::flat(100.0);
    let mut rng = ChaCha8Rng::seed_from_u64(args.run.seed);
    let in_place = run(
        "zero action (trot in place)",
        &model,
        &ground,
        0.0,
        args.seconds,
        &mut rng,
    );
    let forward = run(
        &format!("forward offset {:.2}", args.forward),
        &model,
        &ground,
        args.forward,
        args.seconds,
        &mut rng,
    );
    let policy_dt = 0.02;
    plot_trajectory(&out.join("trajectory.png"), &[&in_place, &forward])?;
    plot_gait(&out.join("gait.png"), &forward, policy_dt, 4.0)?;
    let mut summary = Vec::new();
    for t in [&in_place, &forward] {
        let (a, b) = (t.xy[0], *t.xy.last().unwrap_or(&t.xy[0]));
        let dist = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
        let zmin = t.z.iter().copied().fold(f64::MAX, f64::min);
        let rate = t.policy_steps as f64 / t.seconds;
        println!(
            "{}: distance {dist:.2} m (dx {:.2} m), falls {}, min base z {zmin:.3} m, {rate:.0} policy steps/s ({:.0} physics steps/s)",
            t.name,
            b.0 - a.0,
            t.falls,
            rate * 4.0
        );
        summary.push(serde_json::json!({
            "run": t.name, "seconds": args.seconds, "distance_m": dist, "dx_m": b.0 - a.0,
            "falls": t.falls, "min_base_z_m": zmin, "policy_steps_per_s": rate,
        }));
    }
    write_json(&out.join("summary.json"), &summary)?;
    let total: f64 = [&in_place, &forward]
        .iter()
        .map(|t| t.policy_steps as f64)
        .sum::<f64>()
        / [&in_place, &forward].iter().map(|t| t.seconds).sum::<f64>();
    println!(
        "walk: in place {:.2} m / {} falls, forward {:.2} m / {} falls, {total:.0} policy steps/s, wrote {}",
        {
            let (a, b) = (in_place.xy[0], *in_place.xy.last().unwrap());
            ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt()
        },
        in_place.falls,
        forward.xy.last().unwrap().0 - forward.xy[0].0,
        forward.falls,
        out.display()
    );
    Ok(())
}
