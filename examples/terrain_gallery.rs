//! Pictures of the terrain, the noise regions and a height scan, plus the measurement behind the default
//! map resolution.
//!
//! `cargo run --release --example terrain_gallery [-- --out DIR --seed N]` writes into `DIR`
//! (default `runs/terrain_gallery`):
//! - `curriculum_map.png`: the default curriculum map coloured by height, non-traversable cells in red
//!   (like the paper's Fig. 5);
//! - `tiles.png`: one tile of every kind at difficulty 0.8;
//! - `noise_regions.png`: one episode's region partition (rectangles and Voronoi), by preset and intensity;
//! - `scan_overlay.png`: the true and noisy foot scans of a robot standing on a region boundary (like
//!   Fig. 3);
//! - `resolution.json`: surface error and cost of the map at 0.1 m and 0.05 m.

use std::path::Path;
use std::time::Instant;

use anyhow::Context;
use clap::Parser;
use glam::Vec2;
use plotters::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use wary::cli::{RunArgs, write_json};
use wary::plot::init_fonts;
use wary_sim::noise::{
    Background, NoiseConfig, NoiseField, NoisePreset, NoiseRegion, PartitionShape,
    RegionNoiseConfig,
};
use wary_sim::scan::{ScanInput, ScanOutput, ScanPattern, Scanner};
use wary_sim::terrain::{HeightGrid, TerrainConfig, TerrainKind, TerrainMap};

#[derive(Parser)]
#[command(about = "Render the terrain, noise regions and a height scan to PNGs")]
struct Args {
    #[command(flatten)]
    run: RunArgs,
}

/// Height colour ramp over `[-1.2, 1.2]` m: deep blue (pits) → teal → green (0) → ochre → white (walls).
fn height_colour(h: f32) -> (f64, f64, f64) {
    const STOPS: [(f32, (f64, f64, f64)); 6] = [
        (-1.2, (20.0, 30.0, 90.0)),
        (-0.4, (40.0, 120.0, 160.0)),
        (0.0, (110.0, 170.0, 100.0)),
        (0.3, (200.0, 190.0, 110.0)),
        (0.7, (150.0, 100.0, 60.0)),
        (1.2, (245.0, 245.0, 245.0)),
    ];
    let h = h.clamp(STOPS[0].0, STOPS[5].0);
    for w in STOPS.windows(2) {
        let ((a, ca), (b, cb)) = (w[0], w[1]);
        if h <= b {
            let t = ((h - a) / (b - a)) as f64;
            return (
                ca.0 + t * (cb.0 - ca.0),
                ca.1 + t * (cb.1 - ca.1),
                ca.2 + t * (cb.2 - ca.2),
            );
        }
    }
    STOPS[5].1
}

/// Lambertian hill-shade factor in `[0.55, 1.15]` from the local gradient (light from the north-west).
fn shade(grid: &HeightGrid, x: f32, y: f32) -> f64 {
    let e = grid.resolution();
    let gx = (grid.height(x + e, y) - grid.height(x - e, y)) / (2.0 * e);
    let gy = (grid.height(x, y + e) - grid.height(x, y - e)) / (2.0 * e);
    let n = glam::Vec3::new(-gx, -gy, 1.0).normalize();
    let light = glam::Vec3::new(-0.5, 0.5, 0.7).normalize();
    0.55 + 0.6 * n.dot(light).max(0.0) as f64
}

fn terrain_pixel(grid: &HeightGrid, x: f32, y: f32, hillshade: bool) -> RGBColor {
    let (r, g, b) = height_colour(grid.height(x, y));
    let s = if hillshade { shade(grid, x, y) } else { 1.0 };
    let (mut r, mut g, mut b) = ((r * s).min(255.0), (g * s).min(255.0), (b * s).min(255.0));
    if !grid.is_traversable(x, y) {
        // Non-traversable: blend strongly towards red.
        r = 0.35 * r + 0.65 * 230.0;
        g *= 0.35;
        b *= 0.35;
    }
    RGBColor(r as u8, g as u8, b as u8)
}

/// Draw world `[x0, x0 + h·m) × [y0, y0 + w·m)` into `area` at `m` metres per pixel: world y runs to the
/// right, world x downwards (so curriculum levels are rows).
fn draw_terrain<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    grid: &HeightGrid,
    origin: Vec2,
    m: f32,
    hillshade: bool,
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let (w, h) = area.dim_in_pixel();
    for py in 0..h {
        for px in 0..w {
            let (x, y) = (
                origin.x + (py as f32 + 0.5) * m,
                origin.y + (px as f32 + 0.5) * m,
            );
            area.draw_pixel(
                (px as i32, py as i32),
                &terrain_pixel(grid, x, y, hillshade),
            )
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        }
    }
    Ok(())
}

fn colour_bar<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let (w, h) = area.dim_in_pixel();
    let bar_h = h as i32 - 60;
    for py in 0..bar_h {
        let z = 1.2 - 2.4 * py as f32 / bar_h as f32;
        let (r, g, b) = height_colour(z);
        area.draw(&Rectangle::new(
            [(10, 30 + py), (30, 31 + py)],
            RGBColor(r as u8, g as u8, b as u8).filled(),
        ))?;
    }
    for z in [-1.2f32, -0.6, 0.0, 0.6, 1.2] {
        let py = 30 + ((1.2 - z) / 2.4 * bar_h as f32) as i32;
        area.draw(&Text::new(
            format!("{z:+.1} m"),
            (34, py - 7),
            ("sans-serif", 14),
        ))?;
    }
    area.draw(&Text::new("height", (5, 8), ("sans-serif", 14)))?;
    let _ = w;
    Ok(())
}

fn short(kind: TerrainKind) -> &'static str {
    match kind {
        TerrainKind::Flat => "flat",
        TerrainKind::SlopeUp => "slope up",
        TerrainKind::SlopeDown => "slope dn",
        TerrainKind::RoughSlope => "rough",
        TerrainKind::StairsUp => "stairs up",
        TerrainKind::StairsDown => "stairs dn",
        TerrainKind::Discrete => "discrete",
        TerrainKind::SteppingStones => "stones",
        TerrainKind::Gaps => "gaps",
        TerrainKind::Pits => "pits",
        TerrainKind::Walls => "walls",
    }
}

fn curriculum_map(path: &Path, map: &TerrainMap) -> anyhow::Result<()> {
    let grid = map.grid();
    let cfg = map.config();
    let m = 0.1f32; // metres per pixel
    let (w, h) = (
        (grid.ny() as f32 * cfg.resolution / m) as u32,
        (grid.nx() as f32 * cfg.resolution / m) as u32,
    );
    let (left, top, right) = (70u32, 90u32, 110u32);
    let root = BitMapBackend::new(path, (left + w + right, top + h + 10)).into_drawing_area();
    root.fill(&WHITE)?;
    root.draw(&Text::new(
        format!(
            "Curriculum map: {} levels (rows, d = 0 → 1) × {} columns of 8 m tiles, {} m resolution; red = non-traversable",
            cfg.levels, cfg.columns, cfg.resolution
        ),
        (left as i32, 12),
        ("sans-serif", 20),
    ))?;
    let body = root.clone().shrink((left, top), (w, h));
    draw_terrain(&body, grid, grid.origin(), m, true)?;
    let px_per_tile = (cfg.tile_size / m) as i32;
    let border_px = (cfg.border / m) as i32;
    for (c, kind) in map.column_kinds().iter().enumerate() {
        let x = left as i32 + border_px + c as i32 * px_per_tile + 4;
        root.draw(&Text::new(
            short(*kind),
            (x, top as i32 - 22),
            ("sans-serif", 13),
        ))?;
    }
    for level in 0..cfg.levels {
        let y = top as i32 + border_px + level as i32 * px_per_tile + px_per_tile / 2 - 7;
        let d = wary_sim::terrain::difficulty(level, cfg.levels);
        root.draw(&Text::new(format!("d={d:.2}"), (8, y), ("sans-serif", 13)))?;
    }
    // Tile outlines.
    for level in 0..=cfg.levels as i32 {
        let y = top as i32 + border_px + level * px_per_tile;
        root.draw(&PathElement::new(
            vec![
                (left as i32 + border_px, y),
                (
                    left as i32 + border_px + cfg.columns as i32 * px_per_tile,
                    y,
                ),
            ],
            BLACK.mix(0.35),
        ))?;
    }
    for c in 0..=cfg.columns as i32 {
        let x = left as i32 + border_px + c * px_per_tile;
        root.draw(&PathElement::new(
            vec![
                (x, top as i32 + border_px),
                (x, top as i32 + border_px + cfg.levels as i32 * px_per_tile),
            ],
            BLACK.mix(0.35),
        ))?;
    }
    colour_bar(
        &root
            .clone()
            .shrink((left + w + 5, top), (right - 5, h.min(500))),
    )?;
    root.present()?;
    Ok(())
}

fn tiles(path: &Path, seed: u64) -> anyhow::Result<()> {
    let d = 0.8;
    let (cols, rows, px) = (4u32, 3u32, 320u32);
    let root = BitMapBackend::new(path, (cols * (px + 10) + 10, rows * (px + 34) + 50))
        .into_drawing_area();
    root.fill(&WHITE)?;
    root.draw(&Text::new(
        format!("One 8 m × 8 m tile of each kind at difficulty d = {d} (hill-shaded; red = non-traversable)"),
        (10, 12),
        ("sans-serif", 20),
    ))?;
    for (k, kind) in TerrainKind::ALL.iter().enumerate() {
        let (c, r) = (k as u32 % cols, k as u32 / cols);
        let mut tile = HeightGrid::flat(Vec2::ZERO, 0.05, 160, 160);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(k as u64);
        kind.generate(&mut tile, d, &mut rng);
        let (x0, y0) = (10 + c * (px + 10), 44 + r * (px + 34));
        root.draw(&Text::new(
            kind.name(),
            (x0 as i32, y0 as i32),
            ("sans-serif", 16),
        ))?;
        let area = root.clone().shrink((x0, y0 + 20), (px, px));
        draw_terrain(&area, &tile, Vec2::ZERO, 8.0 / px as f32, true)?;
    }
    colour_bar(&root.clone().shrink(
        (10 + 3 * (px + 10) + 40, 44 + 2 * (px + 34) + 20),
        (120, px),
    ))?;
    root.present()?;
    Ok(())
}

fn preset_colour(cfg: &NoiseConfig, presets: &wary_sim::noise::NoisePresets) -> RGBColor {
    // Hue by preset, lightness by intensity (pale = weak).
    let classify = |c: &NoiseConfig| -> (NoisePreset, f32) {
        for p in NoisePreset::ALL {
            let full = presets.get(p);
            let i = if full.missing_prob > 0.0 {
                c.missing_prob / full.missing_prob
            } else {
                0.0
            };
            let mut probe = full.scaled(i.clamp(0.0, 1.0));
            probe.z_offset = probe.z_offset.copysign(c.z_offset);
            probe.drift_rate = probe.drift_rate.copysign(c.drift_rate);
            if (probe.z_sigma - c.z_sigma).abs() < 1e-6
                && (probe.z_offset - c.z_offset).abs() < 1e-6
            {
                return (p, i);
            }
        }
        (NoisePreset::Nominal, 0.0)
    };
    let (p, i) = classify(cfg);
    let base = match p {
        NoisePreset::Nominal => (60.0, 160.0, 60.0),
        NoisePreset::Offset => (60.0, 90.0, 220.0),
        NoisePreset::Noisy => (220.0, 60.0, 40.0),
        NoisePreset::Missing => (90.0, 90.0, 90.0),
    };
    let t = 0.25 + 0.75 * i as f64;
    let mix = |c: f64| (255.0 - t * (255.0 - c)) as u8;
    RGBColor(mix(base.0), mix(base.1), mix(base.2))
}

fn noise_regions(path: &Path, seed: u64) -> anyhow::Result<()> {
    let px = 420u32;
    let root = BitMapBackend::new(path, (2 * px + 60, px + 120)).into_drawing_area();
    root.fill(&WHITE)?;
    root.draw(&Text::new(
        "One episode's noise regions over 16 m × 16 m: hue = preset, depth = intensity",
        (20, 12),
        ("sans-serif", 20),
    ))?;
    for (k, shape) in [PartitionShape::Rectangles, PartitionShape::Voronoi]
        .into_iter()
        .enumerate()
    {
        let cfg = RegionNoiseConfig {
            partition: shape,
            ..Default::default()
        };
        let field = NoiseField::new(Background::Regions(cfg), seed, k as u64);
        let x0 = 20 + k as u32 * (px + 20);
        root.draw(&Text::new(
            format!(
                "{} (cell {:.1} × {:.1} m this episode)",
                if k == 0 { "rectangles" } else { "Voronoi" },
                field.cell_size().x,
                field.cell_size().y
            ),
            (x0 as i32, 44),
            ("sans-serif", 16),
        ))?;
        let m = 16.0 / px as f32;
        for py in 0..px {
            for qx in 0..px {
                let (x, y) = ((py as f32 + 0.5) * m, (qx as f32 + 0.5) * m);
                let c = preset_colour(&field.config_at(x, y), &cfg.presets);
                root.draw_pixel(((x0 + qx) as i32, (66 + py) as i32), &c)?;
            }
        }
    }
    let mut x = 20;
    for (name, c) in [
        ("nominal", RGBColor(60, 160, 60)),
        ("offset", RGBColor(60, 90, 220)),
        ("noisy", RGBColor(220, 60, 40)),
        ("missing", RGBColor(90, 90, 90)),
    ] {
        root.draw(&Rectangle::new(
            [(x, px as i32 + 80), (x + 16, px as i32 + 96)],
            c.filled(),
        ))?;
        root.draw(&Text::new(
            name,
            (x + 22, px as i32 + 80),
            ("sans-serif", 15),
        ))?;
        x += 120;
    }
    root.present()?;
    Ok(())
}

/// Blue for errors below 2 cm, through orange to red at 30 cm and beyond.
fn error_colour(e: f32) -> RGBColor {
    if e < 0.02 {
        return RGBColor(30, 80, 230);
    }
    let t = ((e - 0.02) / 0.28).clamp(0.0, 1.0) as f64;
    RGBColor(250, (190.0 * (1.0 - t)) as u8, 20)
}

fn scan_overlay(path: &Path, map: &TerrainMap, seed: u64) -> anyhow::Result<()> {
    // A robot on the discrete-obstacles column at level 6, heading +x, its body straddling x = bx:
    // behind the boundary the map is nominal (i = 0.5), ahead of it noisy at full intensity; a strip on
    // the left ahead is missing (i = 0.9).
    let column = map
        .column_kinds()
        .iter()
        .position(|&k| k == TerrainKind::Discrete)
        .context("no discrete column in the default map")?;
    let c = map.tile_centre(6, column) + Vec2::new(1.9, 0.4);
    let grid = map.grid();
    let bx = c.x + 0.1;
    let presets = RegionNoiseConfig::default().presets;
    let mut field = NoiseField::new(Background::Uniform(presets.nominal.scaled(0.5)), seed, 0);
    field.push_fixed(NoiseRegion {
        min: [bx, c.y + 0.15],
        max: [bx + 10.0, c.y + 10.0],
        config: presets.missing.scaled(0.9),
    });
    field.push_fixed(NoiseRegion {
        min: [bx, c.y - 10.0],
        max: [bx + 10.0, c.y + 10.0],
        config: presets.noisy,
    });
    let feet_xy = [[0.35f32, 0.2], [0.35, -0.2], [-0.35, 0.2], [-0.35, -0.2]];
    let feet: Vec<[f32; 3]> = feet_xy
        .iter()
        .map(|f| {
            let (x, y) = (c.x + f[0], c.y + f[1]);
            [x, y, grid.height(x, y)]
        })
        .collect();
    let scanner = Scanner::new(ScanPattern::foot_rings());
    let (mut truth, mut noisy, mut missing) = (vec![0.0; 208], vec![0.0; 208], vec![0.0; 208]);
    scanner.scan(
        grid,
        ScanInput {
            anchors: &feet,
            yaw: &[0.0],
        },
        std::slice::from_mut(&mut field),
        ScanOutput {
            truth: &mut truth,
            noisy: &mut noisy,
            missing: &mut missing,
        },
    );
    let points: Vec<(f32, f32, f32, f32, bool)> = (0..208)
        .map(|k| {
            let f = k / 52;
            let o = scanner.pattern().offsets()[k % 52];
            let (x, y, z) = (feet[f][0] + o.x, feet[f][1] + o.y, feet[f][2]);
            (x, y, truth[k] + z, noisy[k] + z, missing[k] == 1.0)
        })
        .collect();

    let (w, h) = (1300u32, 620u32);
    let root = BitMapBackend::new(path, (w, h)).into_drawing_area();
    root.fill(&WHITE)?;
    root.draw(&Text::new(
        "Foot scans (4 × 52) of a robot on a region boundary: nominal (i = 0.5) behind, noisy (i = 1) and missing (i = 0.9) ahead",
        (16, 10),
        ("sans-serif", 18),
    ))?;
    // Top view: 2.4 m × 2.4 m around the robot, world x up the page (heading), y to the left.
    let (side, px) = (2.4f32, 540u32);
    let m = side / px as f32;
    let top = root.clone().shrink((16, 50), (px, px));
    for py in 0..px {
        for qx in 0..px {
            let x = c.x + side / 2.0 - (py as f32 + 0.5) * m;
            let y = c.y + side / 2.0 - (qx as f32 + 0.5) * m;
            let mut col = terrain_pixel(grid, x, y, true);
            let id = field.region_at(x, y);
            if id == wary_sim::noise::RegionId::Fixed(0) {
                col = RGBColor(col.0 / 2 + 60, col.1 / 2 + 60, col.2 / 2 + 60);
            }
            top.draw_pixel((qx as i32, py as i32), &col)?;
        }
    }
    let to_px = |x: f32, y: f32| -> (i32, i32) {
        (
            ((c.y + side / 2.0 - y) / m) as i32,
            ((c.x + side / 2.0 - x) / m) as i32,
        )
    };
    let (_, by_px) = to_px(bx, c.y);
    top.draw(&PathElement::new(
        vec![(0, by_px), (px as i32, by_px)],
        BLACK.stroke_width(2),
    ))?;
    let (sx, _) = to_px(bx, c.y + 0.15);
    top.draw(&PathElement::new(
        vec![(sx, 0), (sx, by_px)],
        BLACK.stroke_width(2),
    ))?;
    top.draw(&Text::new(
        "noisy",
        (sx + 8, 8),
        ("sans-serif", 16).into_font().color(&BLACK),
    ))?;
    top.draw(&Text::new(
        "missing",
        (8, 8),
        ("sans-serif", 16).into_font().color(&BLACK),
    ))?;
    top.draw(&Text::new(
        "nominal",
        (8, by_px + 8),
        ("sans-serif", 16).into_font().color(&BLACK),
    ))?;
    for &(x, y, t, n, miss) in &points {
        let p = to_px(x, y);
        if miss {
            top.draw(&Cross::new(p, 4, RGBColor(60, 60, 60).stroke_width(2)))?;
        } else {
            top.draw(&Circle::new(p, 5, error_colour((n - t).abs()).filled()))?;
            top.draw(&Circle::new(p, 5, BLACK.mix(0.6)))?;
        }
    }
    top.draw(&Text::new(
        "dot: |noisy − true|, blue < 2 cm → red ≥ 30 cm;  ×: missing;  ●: feet",
        (8, px as i32 - 22),
        ("sans-serif", 15).into_font().color(&BLACK),
    ))?;
    for f in &feet {
        top.draw(&Circle::new(to_px(f[0], f[1]), 7, BLACK.filled()))?;
    }
    // Side view: height against world x of every observed point.
    let side_area = root.clone().shrink((580, 40), (w - 590, h - 50));
    let (mut zlo, mut zhi) = (f32::INFINITY, f32::NEG_INFINITY);
    for &(_, _, t, n, miss) in &points {
        zlo = zlo.min(t);
        zhi = zhi.max(t);
        if !miss {
            zlo = zlo.min(n);
            zhi = zhi.max(n);
        }
    }
    let mut chart = ChartBuilder::on(&side_area)
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .caption(
            "side view: true (blue) and noisy (red) terrain heights of the 208 points",
            ("sans-serif", 16),
        )
        .build_cartesian_2d(
            (c.x - 0.9 - bx) as f64..(c.x + 0.9 - bx) as f64,
            (zlo - 0.1) as f64..(zhi + 0.1) as f64,
        )?;
    chart
        .configure_mesh()
        .x_desc("x − boundary (m, heading →)")
        .y_desc("height (m)")
        .draw()?;
    chart.draw_series(std::iter::once(PathElement::new(
        vec![(0.0, (zlo - 0.1) as f64), (0.0, (zhi + 0.1) as f64)],
        BLACK.stroke_width(2),
    )))?;
    chart
        .draw_series(points.iter().filter(|p| !p.4).map(|p| {
            Circle::new(
                ((p.0 - bx) as f64, p.3 as f64),
                3,
                RGBColor(220, 40, 30).filled(),
            )
        }))?
        .label("noisy")
        .legend(|(x, y)| Circle::new((x, y), 4, RGBColor(220, 40, 30).filled()));
    chart
        .draw_series(points.iter().map(|p| {
            Circle::new(
                ((p.0 - bx) as f64, p.2 as f64),
                3,
                RGBColor(30, 60, 220).filled(),
            )
        }))?
        .label("true")
        .legend(|(x, y)| Circle::new((x, y), 4, RGBColor(30, 60, 220).filled()));
    let n_missing = points.iter().filter(|p| p.4).count();
    chart
        .draw_series(std::iter::once(Cross::new((0.0, 0.0), 0, WHITE)))?
        .label(format!(
            "{n_missing} of 208 missing (grey × in the top view)"
        ))
        .legend(|(x, y)| Cross::new((x, y), 4, RGBColor(80, 80, 80).stroke_width(2)));
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    Ok(())
}

#[derive(serde::Serialize)]
struct ResolutionRow {
    resolution: f32,
    default_map_samples: [usize; 2],
    heights_mb: f64,
    generate_s: f64,
    mean_abs_error_m: Vec<(String, f64)>,
}

/// Mean |surface − reference| per kind at `res`, against the same tile generated at 0.01 m.
fn resolution_study(seed: u64) -> anyhow::Result<Vec<ResolutionRow>> {
    let kinds = [
        TerrainKind::StairsUp,
        TerrainKind::Discrete,
        TerrainKind::SteppingStones,
        TerrainKind::Pits,
        TerrainKind::Walls,
        TerrainKind::RoughSlope,
    ];
    let tile_at = |kind: TerrainKind, res: f32| {
        let n = (8.0 / res).round() as usize;
        let mut t = HeightGrid::flat(Vec2::ZERO, res, n, n);
        kind.generate(&mut t, 0.5, &mut ChaCha8Rng::seed_from_u64(seed));
        t
    };
    let mut rows = vec![];
    for res in [0.1f32, 0.05] {
        let cfg = TerrainConfig {
            resolution: res,
            ..TerrainConfig::default()
        };
        let t0 = Instant::now();
        let map = TerrainMap::generate(&cfg, seed)?;
        let generate_s = t0.elapsed().as_secs_f64();
        let mut errors = vec![];
        for kind in kinds {
            let reference = tile_at(kind, 0.01);
            let coarse = tile_at(kind, res);
            // Points on a 0.013 m lattice inside the part both grids cover.
            let (mut sum, mut n) = (0.0f64, 0usize);
            let lim = 8.0 - res;
            let mut x = 0.003f32;
            while x < lim {
                let mut y = 0.007f32;
                while y < lim {
                    let r =
                        reference.sample((x / 0.01).round() as usize, (y / 0.01).round() as usize);
                    sum += (coarse.height(x, y) - r).abs() as f64;
                    n += 1;
                    y += 0.013;
                }
                x += 0.013;
            }
            errors.push((kind.name().to_owned(), sum / n as f64));
        }
        let g = map.grid();
        rows.push(ResolutionRow {
            resolution: res,
            default_map_samples: [g.nx(), g.ny()],
            heights_mb: (g.nx() * g.ny() * 4) as f64 / 1e6,
            generate_s,
            mean_abs_error_m: errors,
        });
    }
    Ok(rows)
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let out = args.run.out_dir("terrain_gallery")?;
    let seed = args.run.seed;
    init_fonts()?;

    let rows = resolution_study(seed)?;
    for r in &rows {
        let errs: Vec<String> = r
            .mean_abs_error_m
            .iter()
            .map(|(k, e)| format!("{k} {:.1} mm", e * 1e3))
            .collect();
        println!(
            "resolution {} m: map {}×{} samples, {:.0} MB heights, generated in {:.2} s; mean |error| vs 0.01 m: {}",
            r.resolution,
            r.default_map_samples[0],
            r.default_map_samples[1],
            r.heights_mb,
            r.generate_s,
            errs.join(", ")
        );
    }
    write_json(&out.join("resolution.json"), &rows)?;

    let map = TerrainMap::generate(&TerrainConfig::default(), seed)?;
    curriculum_map(&out.join("curriculum_map.png"), &map)?;
    tiles(&out.join("tiles.png"), seed)?;
    noise_regions(&out.join("noise_regions.png"), seed)?;
    scan_overlay(&out.join("scan_overlay.png"), &map, seed)?;

    let blocked = map.grid().traversable().iter().filter(|&&t| !t).count() as f64
        / map.grid().traversable().len() as f64;
    println!(
        "terrain_gallery: wrote curriculum_map, tiles, noise_regions, scan_overlay PNGs and resolution.json to {} \
         (map {}×{} samples at {} m, {:.1} % non-traversable)",
        out.display(),
        map.grid().nx(),
        map.grid().ny(),
        map.config().resolution,
        100.0 * blocked
    );
    Ok(())
}
