//! The PNG learning curve (feature `plot`): the mean return of the training episodes against env
//! steps, in the reward the agent was trained on (a wrapper's scaled reward, if any), or rescaled.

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

/// Draw the training episodes' `mean_return` against `global_step` to `path` (iterations before the
/// first finished episode are left out). The return is the one the agent was trained on, so the axis
/// says "training reward": with a reward-scaling wrapper it is the scaled return; see
/// [`learning_curve_scaled`] to plot it in other units.
pub fn learning_curve(path: &Path, history: &[IterationLog]) -> Result<(), String> {
    learning_curve_scaled(
        path,
        history,
        1.0,
        "mean training episode return (training reward)",
    )
}

/// [`learning_curve`] with the returns multiplied by `scale` (e.g. `1 / reward_scale` to undo a
/// reward-scaling wrapper) under the y-axis label `y_label`.
///
/// # Errors
/// No finished episode, a non-finite or zero `scale`, no usable font, or a drawing/writing failure.
pub fn learning_curve_scaled(
    path: &Path,
    history: &[IterationLog],
    scale: f64,
    y_label: &str,
) -> Result<(), String> {
    if !(scale.is_finite() && scale != 0.0) {
        return Err(format!(
            "learning curve scale {scale} is not finite and non-zero"
        ));
    }
    let pts: Vec<(f64, f64)> = history
        .iter()
        .filter(|h| h.mean_return.is_finite())
        .map(|h| (h.global_step, h.mean_return * scale))
        .collect();
    if pts.is_empty() {
        return Err("no finished episode to plot".into());
    }
    init_font()?;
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
        .y_desc(y_label)
        .draw()
        .map_err(|x| e(&x))?;
    chart
        .draw_series(LineSeries::new(pts, &RGBColor(31, 119, 180)))
        .map_err(|x| e(&x))?;
    root.present().map_err(|x| e(&x))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn history() -> Vec<IterationLog> {
        (0..5)
            .map(|i| IterationLog {
                global_step: 100.0 * i as f64,
                mean_return: if i == 0 { f64::NAN } else { -50.0 + i as f64 },
                ..IterationLog::default()
            })
            .collect()
    }

    #[test]
    fn learning_curve_scaled_rejects_a_bad_scale_and_draws_a_rescaled_curve() {
        let dir = std::env::temp_dir().join(format!("wary-rl-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("curve.png");
        for bad in [0.0, f64::NAN, f64::INFINITY] {
            let e = learning_curve_scaled(&path, &history(), bad, "y").unwrap_err();
            assert!(e.contains("scale"), "scale {bad}: {e}");
        }
        let e = learning_curve_scaled(&path, &history()[..1], 10.0, "y").unwrap_err();
        assert!(e.contains("no finished episode"), "{e}");
        // drawing needs a font; without one the error says so
        match learning_curve_scaled(&path, &history(), 10.0, "mean return (unscaled)") {
            Ok(()) => assert!(std::fs::metadata(&path).unwrap().len() > 0),
            Err(e) => assert!(e.contains("font"), "{e}"),
        }
        std::fs::remove_dir_all(&dir).ok();
    }
}
