//! Animations of trials: per-step [`Frame`]s (the robot's skeleton from the sim's link poses, its scan
//! points and their per-point total variance, the command) drawn as an animated GIF with a side view
//! and a top view over the height map (the paper's Fig. 3 in motion).

use std::path::Path;

use plotters::prelude::*;
use serde::Serialize;
use wary_sim::glam::{Vec2, Vec3};
use wary_sim::scan::ScanPattern;
use wary_sim::terrain::HeightGrid;

use wary_rl::env::VecEnv;

use crate::env::TaskEnv;
use crate::plot::{draw_height_map, init_fonts, tick};

/// One recorded policy step of one env.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Frame {
    /// Time since the trial's start (s).
    pub t: f32,
    /// Base position (world, m).
    pub base: [f32; 3],
    /// Base yaw (rad).
    pub yaw: f32,
    /// The base box's 8 corners (world), for drawing.
    pub corners: [[f32; 3]; 8],
    /// Per leg (LF, RF, LH, RH): HAA, HFE, KFE joints and the foot (world).
    pub legs: [[[f32; 3]; 4]; 4],
    /// World xy of the 208 scan points.
    pub scan_xy: Vec<[f32; 2]>,
    /// Terrain height under each scan point (world z, m).
    pub scan_z: Vec<f32>,
    /// Whether the noisy scan point was missing.
    pub missing: Vec<bool>,
    /// The student's per-point total variance (m²), when a student acts.
    pub variance: Option<Vec<f32>>,
    /// The command (v_x, v_y, yaw rate) in the base frame.
    pub command: [f32; 3],
}

/// Half extents of the drawn base box (m): ANYmal D's trunk, about 0.58 × 0.24 × 0.16 m.
const BASE_HALF: [f32; 3] = [0.29, 0.12, 0.08];

/// Record env `i` of `env` after a step (`t` s into the trial); `variance` the student's per-point
/// total variance `[208]` of the last act, if any.
pub fn record_frame(env: &TaskEnv, i: usize, t: f32, variance: Option<&[f32]>) -> Frame {
    let task = env.task();
    let s = task.state(i);
    let f = s.base_rot * Vec3::X;
    let yaw = f.y.atan2(f.x);
    let mut corners = [[0.0f32; 3]; 8];
    for (k, c) in corners.iter_mut().enumerate() {
        let local = Vec3::new(
            if k & 1 == 0 { -1.0 } else { 1.0 } * BASE_HALF[0],
            if k & 2 == 0 { -1.0 } else { 1.0 } * BASE_HALF[1],
            if k & 4 == 0 { -1.0 } else { 1.0 } * BASE_HALF[2],
        );
        *c = (s.base_pos + s.base_rot * local).to_array();
    }
    let (world, slot) = task.world(i);
    let legs = world.skeleton(slot).map(|leg| leg.map(|p| p.to_array()));
    let pattern = ScanPattern::foot_rings();
    let (c, sn) = (yaw.cos(), yaw.sin());
    let grid = task.terrain().grid();
    let mut scan_xy = Vec::with_capacity(pattern.points_per_robot());
    let mut scan_z = Vec::with_capacity(pattern.points_per_robot());
    for foot in s.feet {
        for o in pattern.offsets() {
            let p = Vec2::new(foot.x + c * o.x - sn * o.y, foot.y + sn * o.x + c * o.y);
            scan_xy.push([p.x, p.y]);
            scan_z.push(grid.height(p.x, p.y));
        }
    }
    let obs = env.observations();
    let p = scan_xy.len();
    let missing = obs
        .dim(crate::env::HEIGHTS_MISSING)
        .and_then(|_| obs.get(crate::env::HEIGHTS_MISSING).get(i * p..(i + 1) * p))
        .map(|m| m.iter().map(|&v| v > 0.5).collect())
        .unwrap_or_else(|| vec![false; p]);
    Frame {
        t,
        base: s.base_pos.to_array(),
        yaw,
        corners,
        legs,
        scan_xy,
        scan_z,
        missing,
        variance: variance.map(<[f32]>::to_vec),
        command: task.command(i),
    }
}

/// What a GIF shows.
pub struct GifSpec<'a> {
    /// The title line (policy, scenario, outcome).
    pub title: String,
    /// World x range of both views (m).
    pub x: (f64, f64),
    /// World y range of the top view (m).
    pub y: (f64, f64),
    /// World z range of the side view (m).
    pub z: (f64, f64),
    /// The terrain.
    pub grid: &'a HeightGrid,
    /// Draw every `stride`-th frame.
    pub stride: usize,
    /// Delay between drawn frames (ms).
    pub delay_ms: u32,
    /// Variance at which the colour scale saturates (m²).
    pub variance_max: f32,
}

/// Colour of a scan point: grey when its variance is unknown (the teacher), else blue (low) to red
/// (at or above `max`); missing points are drawn hollow by the caller.
fn variance_colour(v: Option<f32>, max: f32) -> RGBColor {
    match v {
        None => RGBColor(90, 90, 90),
        Some(v) => {
            let t = (v / max.max(1e-9)).clamp(0.0, 1.0);
            RGBColor(
                (40.0 + 215.0 * t) as u8,
                (90.0 * (1.0 - t)) as u8,
                (230.0 * (1.0 - t)) as u8,
            )
        }
    }
}

/// Write `frames` as an animated GIF: a side view (x–z, the terrain profile along the robot's path,
/// the skeleton, the scan points at terrain height) above a top view (x–y over the height map, the
/// base outline, the feet, the scan points coloured by variance and the command arrow).
///
/// # Errors
/// If there are no frames or the file cannot be written.
pub fn write_gif(path: &Path, frames: &[Frame], spec: &GifSpec<'_>) -> anyhow::Result<()> {
    anyhow::ensure!(
        !frames.is_empty(),
        "write_gif {}: no frames",
        path.display()
    );
    init_fonts()?;
    let e = |x: &dyn std::fmt::Display| anyhow::anyhow!("{}: {x}", path.display());
    let root = BitMapBackend::gif(path, SIZE, spec.delay_ms)
        .map_err(|x| e(&x))?
        .into_drawing_area();
    let range = height_range(spec);
    for f in frames.iter().step_by(spec.stride.max(1)) {
        draw_frame(&root, f, spec, range).map_err(|x| e(&x))?;
        root.present().map_err(|x| e(&x))?;
    }
    Ok(())
}

/// Draw one frame as a PNG (the still of [`write_gif`]).
///
/// # Errors
/// If the file cannot be written.
pub fn write_frame_png(path: &Path, frame: &Frame, spec: &GifSpec<'_>) -> anyhow::Result<()> {
    init_fonts()?;
    let e = |x: &dyn std::fmt::Display| anyhow::anyhow!("{}: {x}", path.display());
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    draw_frame(&root, frame, spec, height_range(spec)).map_err(|x| e(&x))?;
    root.present().map_err(|x| e(&x))?;
    Ok(())
}

/// Pixel size of a frame.
const SIZE: (u32, u32) = (640, 580);

/// The terrain's height range over the top view's window.
fn height_range(spec: &GifSpec<'_>) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    let n = 40;
    for a in 0..=n {
        for b in 0..=n {
            let x = spec.x.0 + (spec.x.1 - spec.x.0) * a as f64 / n as f64;
            let y = spec.y.0 + (spec.y.1 - spec.y.0) * b as f64 / n as f64;
            let z = spec.grid.height(x as f32, y as f32) as f64;
            lo = lo.min(z);
            hi = hi.max(z);
        }
    }
    (lo, hi.max(lo + 0.1))
}

fn draw_frame(
    root: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    f: &Frame,
    spec: &GifSpec<'_>,
    (hmin, hmax): (f64, f64),
) -> anyhow::Result<()> {
    let e = |x: &dyn std::fmt::Display| anyhow::anyhow!("{x}");
    {
        root.fill(&WHITE).map_err(|x| e(&x))?;
        let (top_area, bottom) = root.split_vertically(230);
        // ----- side view (x–z) -------------------------------------------------------------
        let mut side = ChartBuilder::on(&top_area)
            .caption(
                format!("{}   t = {:.1} s", spec.title, f.t),
                ("sans-serif", 16),
            )
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(50)
            .build_cartesian_2d(spec.x.0..spec.x.1, spec.z.0..spec.z.1)
            .map_err(|x| e(&x))?;
        side.configure_mesh()
            .x_desc("x (m)")
            .y_desc("z (m)")
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .light_line_style(WHITE)
            .draw()
            .map_err(|x| e(&x))?;
        let yb = f.base[1];
        let n = 300;
        let profile: Vec<(f64, f64)> = (0..=n)
            .map(|k| {
                let x = spec.x.0 + (spec.x.1 - spec.x.0) * k as f64 / n as f64;
                (x, spec.grid.height(x as f32, yb) as f64)
            })
            .collect();
        side.draw_series(AreaSeries::new(
            profile,
            spec.z.0,
            RGBColor(205, 190, 160).mix(0.8),
        ))
        .map_err(|x| e(&x))?
        .label("terrain under the base (true)")
        .legend(|(x, y)| {
            Rectangle::new(
                [(x, y - 4), (x + 16, y + 4)],
                RGBColor(205, 190, 160).filled(),
            )
        });
        draw_points(&mut side, f, spec, |xy, z| (xy[0] as f64, z as f64))?;
        let body = RGBColor(30, 30, 30);
        for leg in &f.legs {
            let pts: Vec<(f64, f64)> = leg.iter().map(|p| (p[0] as f64, p[2] as f64)).collect();
            side.draw_series(std::iter::once(PathElement::new(pts, body.stroke_width(2))))
                .map_err(|x| e(&x))?;
        }
        let box_xz: Vec<(f64, f64)> = [0usize, 1, 5, 4, 0]
            .iter()
            .map(|&k| (f.corners[k][0] as f64, f.corners[k][2] as f64))
            .collect();
        side.draw_series(std::iter::once(PathElement::new(
            box_xz,
            body.stroke_width(3),
        )))
        .map_err(|x| e(&x))?;
        side.configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|x| e(&x))?;
        // ----- top view (x–y) --------------------------------------------------------------
        let mut top = ChartBuilder::on(&bottom)
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(50)
            .build_cartesian_2d(spec.x.0..spec.x.1, spec.y.0..spec.y.1)
            .map_err(|x| e(&x))?;
        top.configure_mesh()
            .x_desc("x (m)")
            .y_desc("y (m)")
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .disable_mesh()
            .draw()
            .map_err(|x| e(&x))?;
        draw_height_map(&mut top, spec.x, spec.y, 0.1, (hmin, hmax), |x, y| {
            spec.grid.height(x as f32, y as f32) as f64
        })?;
        draw_points(&mut top, f, spec, |xy, _| (xy[0] as f64, xy[1] as f64))?;
        let outline: Vec<(f64, f64)> = [0usize, 1, 3, 2, 0]
            .iter()
            .map(|&k| (f.corners[k][0] as f64, f.corners[k][1] as f64))
            .collect();
        top.draw_series(std::iter::once(PathElement::new(
            outline,
            body.stroke_width(2),
        )))
        .map_err(|x| e(&x))?;
        for leg in &f.legs {
            let p = leg[3];
            top.draw_series(std::iter::once(Circle::new(
                (p[0] as f64, p[1] as f64),
                3,
                body.filled(),
            )))
            .map_err(|x| e(&x))?;
        }
        // the command arrow: v_xy in the base frame rotated to the world, 1 m per m/s
        let (c, s) = (f.yaw.cos(), f.yaw.sin());
        let (vx, vy) = (f.command[0], f.command[1]);
        let d = [(c * vx - s * vy) as f64, (s * vx + c * vy) as f64];
        let b = (f.base[0] as f64, f.base[1] as f64);
        let red = RGBColor(220, 20, 20);
        top.draw_series(std::iter::once(PathElement::new(
            vec![b, (b.0 + d[0], b.1 + d[1])],
            red.stroke_width(3),
        )))
        .map_err(|x| e(&x))?
        .label(format!(
            "command ({:.2}, {:.2}) m/s, {:.2} rad/s",
            f.command[0], f.command[1], f.command[2]
        ))
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], red.stroke_width(3)));
        if f.variance.is_some() {
            let hi = variance_colour(Some(spec.variance_max), spec.variance_max);
            let lo = variance_colour(Some(0.0), spec.variance_max);
            top.draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
                .map_err(|x| e(&x))?
                .label("scan point, total variance ≈ 0")
                .legend(move |(x, y)| Circle::new((x + 8, y), 3, lo.filled()));
            top.draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
                .map_err(|x| e(&x))?
                .label(format!(
                    "scan point, total variance ≥ {:.3} m²",
                    spec.variance_max
                ))
                .legend(move |(x, y)| Circle::new((x + 8, y), 3, hi.filled()));
        }
        top.configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|x| e(&x))?;
    }
    Ok(())
}

/// The scan points of `f` at `at(xy, terrain z)`: filled and coloured by variance, hollow where the
/// noisy point was missing.
fn draw_points(
    chart: &mut ChartContext<
        '_,
        BitMapBackend<'_>,
        plotters::coord::cartesian::Cartesian2d<
            plotters::coord::types::RangedCoordf64,
            plotters::coord::types::RangedCoordf64,
        >,
    >,
    f: &Frame,
    spec: &GifSpec<'_>,
    at: impl Fn([f32; 2], f32) -> (f64, f64),
) -> anyhow::Result<()> {
    let pts = f.scan_xy.iter().enumerate().map(|(k, &xy)| {
        let v = f.variance.as_ref().map(|v| v[k]);
        let col = variance_colour(v, spec.variance_max);
        let style = if f.missing[k] {
            col.stroke_width(1)
        } else {
            col.filled()
        };
        Circle::new(at(xy, f.scan_z[k]), 2, style)
    });
    chart
        .draw_series(pts)
        .map_err(|x| anyhow::anyhow!("drawing scan points: {x}"))?;
    Ok(())
}
