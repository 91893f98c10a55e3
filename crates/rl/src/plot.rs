//! The PNG learning curve (feature `plot`): mean episode return against env steps.

use std::path::Path;

use plotters::prelude::*;

use crate::log::IterationLog;

const FONTS: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
];

fn init_font() -> Result<(), String> {
    static DONE: std::sync::OnceLock<Result<(), String>> = std::sync::OnceLock::new();
    DONE.get_or_init(|| {
        let env = std::env::var("WARY_FONT").ok();
        for path in env.iter().map(String::as_str).chain(FONTS.iter().copied()) {
            if let Ok(bytes) = std::fs::read(path) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                for style in [FontStyle::Normal, FontStyle::Bold] {
                    plotters::style::register_font("sans-serif", style, bytes)
                        .map_err(|_| format!("{path} is not a usable TrueType font"))?;
                }
                return Ok(());
            }
        }
        Err("no TrueType font found: set WARY_FONT=/path/to/font.ttf".into())
    })
    .clone()
}

/// Draw `mean_return` against `global_step` to `path` (iterations before the first finished
/// episode are left out).
pub fn learning_curve(path: &Path, history: &[IterationLog]) -> Result<(), String> {
    init_font()?;
    let pts: Vec<(f64, f64)> = history
        .iter()
        .filter(|h| h.mean_return.is_finite())
        .map(|h| (h.global_step, h.mean_return))
        .collect();
    if pts.is_empty() {
        return Err("no finished episode to plot".into());
    }
    let (x1, mut y0, mut y1) = pts
        .iter()
        .fold((1.0f64, f64::MAX, f64::MIN), |(x1, y0, y1), &(x, y)| {
            (x1.max(x), y0.min(y), y1.max(y))
        });
    if y1 - y0 < 1e-9 {
        y0 -= 1.0;
        y1 += 1.0;
    }
    let pad = 0.05 * (y1 - y0);
    let e = |e: &dyn std::fmt::Display| e.to_string();
    let root = BitMapBackend::new(path, (800, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let mut chart = ChartBuilder::on(&root)
        .caption("learning curve", ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..x1, (y0 - pad)..(y1 + pad))
        .map_err(|x| e(&x))?;
    chart
        .configure_mesh()
        .x_desc("env steps")
        .y_desc("mean episode return")
        .draw()
        .map_err(|x| e(&x))?;
    chart
        .draw_series(LineSeries::new(pts, &RGBColor(31, 119, 180)))
        .map_err(|x| e(&x))?;
    root.present().map_err(|x| e(&x))?;
    Ok(())
}
