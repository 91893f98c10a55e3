//! Plotting helpers shared by the examples (plotters with its bitmap backend).
//!
//! plotters draws text through `ab_glyph` and needs a TrueType font at run time. [`init_fonts`] registers
//! the first font found among common system locations (DejaVu Sans, Liberation Sans) or the file named by
//! the `WARY_FONT` environment variable; without one, plots fail with an error saying so.

use std::path::Path;
use std::sync::OnceLock;

use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

const FONT_CANDIDATES: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/Library/Fonts/Arial.ttf",
    "C:\\Windows\\Fonts\\arial.ttf",
];

/// Register a TrueType font with plotters (once per process).
///
/// Looks at `$WARY_FONT` first, then common system paths. Returns an error naming the paths tried.
pub fn init_fonts() -> anyhow::Result<()> {
    static RESULT: OnceLock<Result<(), String>> = OnceLock::new();
    RESULT
        .get_or_init(|| {
            let env = std::env::var("WARY_FONT").ok();
            let candidates = env.iter().map(String::as_str).chain(FONT_CANDIDATES.iter().copied());
            for path in candidates {
                if let Ok(bytes) = std::fs::read(path) {
                    let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                    for style in [FontStyle::Normal, FontStyle::Bold] {
                        plotters::style::register_font("sans-serif", style, bytes)
                            .map_err(|_| format!("{path} is not a usable TrueType font"))?;
                    }
                    return Ok(());
                }
            }
            Err(format!(
                "no TrueType font found for plot labels: set WARY_FONT=/path/to/font.ttf or install \
                 fonts-dejavu-core (tried {FONT_CANDIDATES:?})"
            ))
        })
        .clone()
        .map_err(anyhow::Error::msg)
}

/// A tick label with three significant digits and no trailing zeros (`0.6`, `12.5`, `0.00123`).
pub fn tick(v: &f64) -> String {
    let v = *v;
    // Axis ticks at "zero" often come out as ±1e-17 from the range arithmetic.
    if v.abs() < 1e-12 {
        return "0".into();
    }
    if !v.is_finite() {
        return format!("{v}");
    }
    let decimals = (2 - v.abs().log10().floor() as i32).max(0) as usize;
    let s = format!("{v:.decimals$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// One named line of a [`line_chart`].
pub struct Series<'a> {
    /// Legend label.
    pub label: &'a str,
    /// (x, y) points.
    pub points: &'a [(f64, f64)],
    /// Line colour.
    pub color: RGBColor,
}

/// Colours for successive series.
pub const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// Draw a simple line chart (e.g. a loss or learning curve) to a PNG file.
pub fn line_chart(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series<'_>],
    log_y: bool,
) -> anyhow::Result<()> {
    init_fonts()?;
    let root = BitMapBackend::new(path, (900, 560)).into_drawing_area();
    root.fill(&WHITE)?;
    draw_lines(&root, title, x_label, y_label, series, log_y)
        .map_err(|e| anyhow::anyhow!("line_chart {}: {e}", path.display()))?;
    root.present()?;
    Ok(())
}

/// One chart of a [`panel_chart`].
pub struct Panel<'a> {
    /// Caption.
    pub title: &'a str,
    /// x-axis label (with units).
    pub x_label: &'a str,
    /// y-axis label (with units).
    pub y_label: &'a str,
    /// The lines.
    pub series: Vec<Series<'a>>,
    /// Logarithmic y axis.
    pub log_y: bool,
}

/// Several line charts in a grid of `columns` columns, one PNG of `size` pixels. A panel without
/// finite points is left blank with its title.
pub fn panel_chart(
    path: &Path,
    size: (u32, u32),
    columns: usize,
    panels: &[Panel<'_>],
) -> anyhow::Result<()> {
    init_fonts()?;
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE)?;
    let cols = columns.max(1);
    let rows = panels.len().div_ceil(cols).max(1);
    let areas = root.split_evenly((rows, cols));
    for (p, area) in panels.iter().zip(&areas) {
        if draw_lines(area, p.title, p.x_label, p.y_label, &p.series, p.log_y).is_err() {
            area.titled(p.title, ("sans-serif", 20))?;
        }
    }
    root.present()?;
    Ok(())
}

/// Draw `series` as a line chart on `area`; an error if no point is finite.
pub fn draw_lines<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series<'_>],
    log_y: bool,
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for s in series {
        for &(x, y) in s.points {
            if !x.is_finite() || !y.is_finite() || (log_y && y <= 0.0) {
                continue;
            }
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
    }
    anyhow::ensure!(x0 <= x1 && y0 <= y1, "no finite points to plot");
    if x1 == x0 {
        x1 = x0 + 1.0;
    }
    if y1 == y0 {
        y1 = y0 + 1.0;
    }
    let mut builder = ChartBuilder::on(area);
    builder
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70);
    let e = |x: &dyn std::fmt::Display| anyhow::anyhow!("{x}");
    if log_y {
        let mut chart = builder
            .build_cartesian_2d(x0..x1, (y0..y1).log_scale())
            .map_err(|x| e(&x))?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .draw()
            .map_err(|x| e(&x))?;
        for s in series {
            let pts = s
                .points
                .iter()
                .copied()
                .filter(|&(x, y)| x.is_finite() && y > 0.0);
            chart
                .draw_series(LineSeries::new(pts, s.color.stroke_width(2)))
                .map_err(|x| e(&x))?
                .label(s.label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], s.color));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|x| e(&x))?;
    } else {
        let pad = 0.05 * (y1 - y0);
        let mut chart = builder
            .build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))
            .map_err(|x| e(&x))?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .draw()
            .map_err(|x| e(&x))?;
        for s in series {
            let pts = s
                .points
                .iter()
                .copied()
                .filter(|&(x, y)| x.is_finite() && y.is_finite());
            chart
                .draw_series(LineSeries::new(pts, s.color.stroke_width(2)))
                .map_err(|x| e(&x))?
                .label(s.label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], s.color));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|x| e(&x))?;
    }
    Ok(())
}

/// A terrain colour for a height fraction `t ∈ [0, 1]` (low: dark teal, middle: sand, high: light
/// brown); values outside are clamped.
pub fn terrain_colour(t: f64) -> RGBColor {
    const STOPS: [(f64, [f64; 3]); 4] = [
        (0.0, [30.0, 80.0, 100.0]),
        (0.35, [110.0, 160.0, 120.0]),
        (0.7, [220.0, 205.0, 150.0]),
        (1.0, [170.0, 120.0, 80.0]),
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let k = STOPS.iter().position(|s| s.0 >= t).unwrap_or(3).max(1);
    let ((t0, c0), (t1, c1)) = (STOPS[k - 1], STOPS[k]);
    let u = (t - t0) / (t1 - t0);
    let mix = |i: usize| (c0[i] + u * (c1[i] - c0[i])).round() as u8;
    RGBColor(mix(0), mix(1), mix(2))
}

/// Fill a 2-D chart's `x` × `y` window with a height map: `height(x, y)` sampled every `step` metres,
/// coloured by [`terrain_colour`] over `range = (low, high)` metres.
pub fn draw_height_map(
    chart: &mut ChartContext<'_, BitMapBackend<'_>, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    x: (f64, f64),
    y: (f64, f64),
    step: f64,
    range: (f64, f64),
    height: impl Fn(f64, f64) -> f64,
) -> anyhow::Result<()> {
    anyhow::ensure!(
        step > 0.0 && x.1 > x.0 && y.1 > y.0,
        "draw_height_map: empty window or step {step}"
    );
    let span = (range.1 - range.0).max(1e-9);
    let (nx, ny) = (
        ((x.1 - x.0) / step).ceil() as usize,
        ((y.1 - y.0) / step).ceil() as usize,
    );
    let cells = (0..ny).flat_map(|j| {
        let height = &height;
        (0..nx).map(move |i| {
            let (xa, ya) = (x.0 + i as f64 * step, y.0 + j as f64 * step);
            let (xb, yb) = ((xa + step).min(x.1), (ya + step).min(y.1));
            let h = height(0.5 * (xa + xb), 0.5 * (ya + yb));
            Rectangle::new(
                [(xa, ya), (xb, yb)],
                terrain_colour((h - range.0) / span).filled(),
            )
        })
    });
    chart.draw_series(cells)?;
    Ok(())
}
