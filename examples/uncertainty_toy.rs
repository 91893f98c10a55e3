//! Train every uncertainty estimator of `wary-uncertainty` on the two 1-D toy problems and show what
//! each one knows and does not know.
//!
//! ```text
//! cargo run --release --example uncertainty_toy [-- --out DIR --seed N --seeds 3]
//! ```
//!
//! Estimators: heteroscedastic head only; MC dropout (p 0.1, 50 passes) twice, on a heteroscedastic
//! head (mean, log σ²) and on the common MSE head with one noise variance fitted to the training
//! residuals afterwards (`EstimatorConfig::mc_dropout_mse`); an ensemble of 5; and an ensemble of 5 ×
//! MC dropout 8 — all MLP 1→100→100→(2 or 1), ReLU, Adam 1e-3. Problems: the deep-ensembles cubic
//! (20 points, 500 full-batch steps) and a heteroscedastic sine with a gap (500 points, 6000 steps of
//! minibatches of 100; see `wary_uncertainty::toy`). The estimators standardise x and y (their
//! default) and report in the original units.
//!
//! Writes into `--out` (default `runs/uncertainty_toy`): `cubic.png`, `sine.png` (data, mean, ±2σ bands
//! split into aleatoric and the epistemic addition, and the std curves against the true noise) and
//! `metrics.json` (held-out NLL, RMSE, coverage, calibration curve, ECE, sharpness, epistemic std
//! out/in, aleatoric error, per seed, and their median, min and max over seeds), then prints a table
//! of medians (NLL and 90 % coverage with their [min, max] over seeds: a single bad seed can dominate a
//! mean of the NLL) and one summary line.

use std::path::Path;
use std::time::Instant;

use anyhow::Result;
use clap::Parser;
use plotters::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use wary::cli::{RunArgs, write_json};
use wary::plot::init_fonts;
use wary_nn::Tensor;
use wary_uncertainty::toy::{Problem, ToyMetrics, toy_metrics};
use wary_uncertainty::{Estimator, EstimatorConfig, MaskSharing, Prediction, TrainConfig};

#[derive(Parser, Debug)]
#[command(about = "Uncertainty estimators on the cubic and sine toy problems")]
struct Args {
    #[command(flatten)]
    run: RunArgs,
    /// Seeds summarised in the metrics table (the plot shows the first).
    #[arg(long, default_value_t = 5)]
    seeds: u64,
    /// Adam steps on the cubic (full batch of 20 points).
    #[arg(long, default_value_t = 500)]
    cubic_steps: usize,
    /// Adam steps on the sine (minibatches of 100 of the 500 points).
    #[arg(long, default_value_t = 6000)]
    sine_steps: usize,
    /// Only these problems (comma-separated: cubic,sine).
    #[arg(long, value_delimiter = ',', default_value = "cubic,sine")]
    problems: Vec<String>,
}

/// The estimators of the issue (MC dropout with either head), with display names. The D dropout passes
/// share one mask per pass over the batch, so each pass is one sub-network and the curves over the
/// grid are smooth.
fn estimators() -> Vec<(&'static str, &'static str, EstimatorConfig)> {
    let per_pass = |cfg: EstimatorConfig| EstimatorConfig {
        mask_sharing: MaskSharing::PerPass,
        ..cfg
    };
    let list = vec![
        (
            "heteroscedastic",
            "heteroscedastic",
            EstimatorConfig::heteroscedastic(),
        ),
        (
            "mc_dropout",
            "MC dropout (p 0.1, 50 passes), heteroscedastic head",
            EstimatorConfig::mc_dropout(0.1, 50),
        ),
        (
            "mc_dropout_mse",
            "MC dropout (p 0.1, 50 passes), MSE head + fitted noise",
            EstimatorConfig::mc_dropout_mse(0.1, 50),
        ),
        ("ensemble", "ensemble of 5", EstimatorConfig::ensemble(5)),
        (
            "ensemble_x_dropout",
            "ensemble 5 × MC dropout 8",
            EstimatorConfig::ensemble_mc_dropout(5, 8, 0.1),
        ),
    ];
    list.into_iter()
        .map(|(k, l, c)| (k, l, per_pass(c)))
        .collect()
}

fn train_config(problem: Problem, args: &Args) -> TrainConfig {
    let (steps, batch_size) = match problem {
        Problem::Cubic => (args.cubic_steps, 0),
        Problem::Sine => (args.sine_steps, 100),
    };
    TrainConfig {
        steps: steps.max(1),
        batch_size,
        lr: 1e-3,
        ..TrainConfig::default()
    }
}

#[derive(Serialize)]
struct RunRecord {
    seed: u64,
    train_seconds: f64,
    final_loss: f32,
    metrics: ToyMetrics,
}

/// The median of a metric over seeds and its spread.
#[derive(Serialize)]
struct Stat {
    median: f64,
    min: f64,
    max: f64,
}

impl Stat {
    /// Over the finite values (NaN when there are none).
    fn of(values: impl Iterator<Item = f64>) -> Self {
        let mut v: Vec<f64> = values.filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            return Self {
                median: f64::NAN,
                min: f64::NAN,
                max: f64::NAN,
            };
        }
        v.sort_by(f64::total_cmp);
        let n = v.len();
        let median = if n % 2 == 1 {
            v[n / 2]
        } else {
            0.5 * (v[n / 2 - 1] + v[n / 2])
        };
        Self {
            median,
            min: v[0],
            max: v[n - 1],
        }
    }
}

#[derive(Serialize)]
struct Summary {
    nll: Stat,
    rmse: Stat,
    coverage_50: Stat,
    coverage_90: Stat,
    coverage_95: Stat,
    ece: Stat,
    sharpness: Stat,
    epistemic_out_in: Stat,
    epistemic_std_gap: Stat,
    aleatoric_rel_error: Stat,
}

#[derive(Serialize)]
struct EstimatorRecord {
    name: &'static str,
    config: EstimatorConfig,
    train: TrainConfig,
    over_seeds: Summary,
    runs: Vec<RunRecord>,
}

#[derive(Serialize)]
struct ProblemRecord {
    problem: Problem,
    train_points: usize,
    held_out_points: usize,
    grid_points: usize,
    estimators: Vec<EstimatorRecord>,
}

fn summarize(runs: &[RunRecord]) -> Summary {
    let avg = |f: &dyn Fn(&ToyMetrics) -> f64| Stat::of(runs.iter().map(|r| f(&r.metrics)));
    Summary {
        nll: avg(&|m| m.held_out.nll),
        rmse: avg(&|m| m.held_out.rmse),
        coverage_50: avg(&|m| m.held_out.coverage_50),
        coverage_90: avg(&|m| m.held_out.coverage_90),
        coverage_95: avg(&|m| m.held_out.coverage_95),
        ece: avg(&|m| m.held_out.ece),
        sharpness: avg(&|m| m.held_out.sharpness),
        epistemic_out_in: avg(&|m| m.epistemic_out_in),
        epistemic_std_gap: avg(&|m| m.epistemic_std_gap),
        aleatoric_rel_error: avg(&|m| m.aleatoric_rel_error),
    }
}

/// What one panel of the figure shows.
struct Panel {
    title: String,
    grid: Vec<f32>,
    pred: Prediction,
}

fn main() -> Result<()> {
    let args = Args::parse();
    let out = args.run.out_dir("uncertainty_toy")?;
    init_fonts()?;
    let mut records = Vec::new();
    let mut summary_bits = Vec::new();
    println!(
        "medians over {} seeds, [min, max] for the NLL and the 90 % coverage",
        args.seeds
    );
    println!(
        "| problem / estimator | held-out NLL | RMSE | coverage 50/90/95 | 90 % range | ECE | epistemic std out/in | aleatoric rel. error |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for problem in [Problem::Cubic, Problem::Sine] {
        if !args.problems.iter().any(|p| p == problem.name()) {
            continue;
        }
        let n_train = problem.default_train_size();
        let (n_test, n_grid) = (2000, 241);
        let grid = problem.grid(n_grid);
        let mut panels = Vec::new();
        let mut data0 = None;
        let mut est_records = Vec::new();
        for (key, label, cfg) in estimators() {
            let train = train_config(problem, &args);
            let mut runs = Vec::new();
            for s in 0..args.seeds {
                let seed = args.run.seed + s;
                // independent streams for data, held-out data, init, training and prediction
                let stream =
                    |i: u64| ChaCha8Rng::seed_from_u64(seed.wrapping_mul(1000).wrapping_add(i));
                let (x, y) = problem.sample(n_train, &mut stream(1));
                let (tx, ty) = problem.sample(n_test, &mut stream(2));
                let mut est = Estimator::new(cfg.clone(), &mut stream(3))?;
                let t0 = Instant::now();
                let losses = est.fit(&x, &y, &train, &mut stream(4))?;
                let train_seconds = t0.elapsed().as_secs_f64();
                let grid_pred = est.predict(&grid, &mut stream(5));
                let test_pred = est.predict(&tx, &mut stream(6));
                let metrics = toy_metrics(problem, &grid, &grid_pred, &ty, &test_pred);
                if s == 0 {
                    panels.push(Panel {
                        title: label.to_string(),
                        grid: grid.data().to_vec(),
                        pred: grid_pred,
                    });
                    data0.get_or_insert((x.clone(), y.clone()));
                }
                runs.push(RunRecord {
                    seed,
                    train_seconds,
                    final_loss: *losses.last().unwrap_or(&f32::NAN),
                    metrics,
                });
            }
            let m = summarize(&runs);
            let fmt_ratio = |v: f64| {
                if v.is_finite() {
                    format!("{v:.1}")
                } else {
                    "—".into()
                }
            };
            println!(
                "| {}, {} | {:.2} [{:.2}, {:.2}] | {:.3} | {:.2}/{:.2}/{:.2} | [{:.2}, {:.2}] | {:.3} | {} | {:.2} |",
                problem.name(),
                label,
                m.nll.median,
                m.nll.min,
                m.nll.max,
                m.rmse.median,
                m.coverage_50.median,
                m.coverage_90.median,
                m.coverage_95.median,
                m.coverage_90.min,
                m.coverage_90.max,
                m.ece.median,
                fmt_ratio(m.epistemic_out_in.median),
                m.aleatoric_rel_error.median
            );
            if key == "ensemble_x_dropout" {
                summary_bits.push(format!(
                    "{} ens×drop median NLL {:.2} [{:.2}, {:.2}] cov90 {:.2} epi out/in {:.1}",
                    problem.name(),
                    m.nll.median,
                    m.nll.min,
                    m.nll.max,
                    m.coverage_90.median,
                    m.epistemic_out_in.median
                ));
            }
            est_records.push(EstimatorRecord {
                name: key,
                config: cfg,
                train,
                over_seeds: m,
                runs,
            });
        }
        let (x, y) = data0.expect("at least one seed");
        let png = out.join(format!("{}.png", problem.name()));
        draw_problem(&png, problem, &x, &y, &panels)?;
        records.push(ProblemRecord {
            problem,
            train_points: n_train,
            held_out_points: n_test,
            grid_points: n_grid,
            estimators: est_records,
        });
    }
    let json = out.join("metrics.json");
    write_json(&json, &records)?;
    println!(
        "uncertainty_toy: {} ({} seeds); wrote {} and {}",
        summary_bits.join("; "),
        args.seeds,
        args.problems
            .iter()
            .map(|p| format!("{p}.png"))
            .collect::<Vec<_>>()
            .join(", "),
        json.display()
    );
    Ok(())
}

const DATA: RGBColor = RGBColor(40, 40, 40);
const MEAN: RGBColor = RGBColor(200, 30, 30);
const TRUTH: RGBColor = RGBColor(0, 0, 0);
const ALEATORIC: RGBColor = RGBColor(31, 119, 180);
const EPISTEMIC: RGBColor = RGBColor(255, 127, 14);
const ALEATORIC_BAND: RGBColor = RGBColor(160, 198, 232);
const EPISTEMIC_BAND: RGBColor = RGBColor(255, 196, 140);

fn draw_problem(
    path: &Path,
    problem: Problem,
    x: &Tensor,
    y: &Tensor,
    panels: &[Panel],
) -> Result<()> {
    let (w, h) = (1600u32, 1820u32);
    let root = BitMapBackend::new(path, (w, h)).into_drawing_area();
    root.fill(&WHITE)?;
    let title = match problem {
        Problem::Cubic => "cubic: y = x³ + N(0, 3²), 20 training points on [−4, 4]",
        Problem::Sine => "sine: y = sin x + N(0, (0.05 + 0.2|x|)²) on [−3, 3] without [0.5, 1.5]",
    };
    let root = root.titled(title, ("sans-serif", 30))?;
    let cells = root.split_evenly((3, 2));
    let (ylo, yhi, slo, shi) = match problem {
        Problem::Cubic => (-160.0f32, 160.0f32, 0.0f32, 40.0f32),
        Problem::Sine => (-3.0, 3.0, 0.0, 1.6),
    };
    let (xlo, xhi) = problem.eval_range();
    for (cell, panel) in cells.iter().zip(panels) {
        let (top, bottom) = cell.split_vertically((cell.dim_in_pixel().1 as f32 * 0.68) as u32);
        let clampy = |v: f32| v.clamp(ylo, yhi);
        let mean = panel.pred.mean.data();
        let (epi, ale, tot) = (
            panel.pred.epistemic_std(),
            panel.pred.aleatoric_std(),
            panel.pred.total_std(),
        );
        let g = &panel.grid;
        // --- top: data, truth, mean and bands
        let mut chart = ChartBuilder::on(&top)
            .caption(&panel.title, ("sans-serif", 24))
            .margin(10)
            .x_label_area_size(28)
            .y_label_area_size(56)
            .build_cartesian_2d(xlo..xhi, ylo..yhi)?;
        chart
            .configure_mesh()
            .light_line_style(WHITE.mix(0.0))
            .y_desc("y")
            .label_style(("sans-serif", 16))
            .draw()?;
        shade_regions(&mut chart, problem, ylo, yhi)?;
        let band = |k: &[f32], sign: f32| -> Vec<(f32, f32)> {
            g.iter()
                .zip(mean)
                .zip(k)
                .map(|((&x, &m), &s)| (x, clampy(m + sign * 2.0 * s)))
                .collect()
        };
        // total band (outer) drawn first, aleatoric band (inner) over it: the visible orange rim is
        // what the epistemic variance adds
        let (tu, tl) = (band(&tot, 1.0), band(&tot, -1.0));
        let (au, al) = (band(&ale, 1.0), band(&ale, -1.0));
        let poly = |u: &[(f32, f32)], l: &[(f32, f32)]| {
            let mut p = u.to_vec();
            p.extend(l.iter().rev());
            p
        };
        chart
            .draw_series(std::iter::once(Polygon::new(
                poly(&tu, &tl),
                EPISTEMIC_BAND.filled(),
            )))?
            .label("±2σ total: the orange rim is what the epistemic variance adds")
            .legend(|(x, y)| {
                Rectangle::new([(x, y - 6), (x + 20, y + 6)], EPISTEMIC_BAND.filled())
            });
        chart
            .draw_series(std::iter::once(Polygon::new(
                poly(&au, &al),
                ALEATORIC_BAND.filled(),
            )))?
            .label("±2σ aleatoric")
            .legend(|(x, y)| {
                Rectangle::new([(x, y - 6), (x + 20, y + 6)], ALEATORIC_BAND.filled())
            });
        chart
            .draw_series(LineSeries::new(
                g.iter().map(|&x| (x, clampy(problem.true_mean(x)))),
                TRUTH.stroke_width(1),
            ))?
            .label("true mean")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], TRUTH));
        chart
            .draw_series(LineSeries::new(
                g.iter().zip(mean).map(|(&x, &m)| (x, clampy(m))),
                MEAN.stroke_width(2),
            ))?
            .label("predicted mean")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], MEAN.stroke_width(2)));
        chart
            .draw_series(
                x.data()
                    .iter()
                    .zip(y.data())
                    .map(|(&a, &b)| Circle::new((a, clampy(b)), 3, DATA.mix(0.8).filled())),
            )?
            .label("training data")
            .legend(|(x, y)| Circle::new((x + 10, y), 3, DATA.filled()));
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .label_font(("sans-serif", 15))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.3))
            .draw()?;
        // --- bottom: the std curves
        let clamps = |v: f32| v.clamp(slo, shi);
        let mut chart = ChartBuilder::on(&bottom)
            .margin(10)
            .margin_top(0)
            .x_label_area_size(30)
            .y_label_area_size(56)
            .build_cartesian_2d(xlo..xhi, slo..shi)?;
        chart
            .configure_mesh()
            .light_line_style(WHITE.mix(0.0))
            .x_desc("x")
            .y_desc("std")
            .label_style(("sans-serif", 16))
            .draw()?;
        shade_regions(&mut chart, problem, slo, shi)?;
        chart
            .draw_series(LineSeries::new(
                g.iter().map(|&x| (x, clamps(problem.true_sigma(x)))),
                TRUTH.stroke_width(1),
            ))?
            .label("true σ(x)")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], TRUTH));
        chart
            .draw_series(LineSeries::new(
                g.iter().zip(&ale).map(|(&x, &s)| (x, clamps(s))),
                ALEATORIC.stroke_width(2),
            ))?
            .label("aleatoric σ")
            .legend(|(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], ALEATORIC.stroke_width(2))
            });
        chart
            .draw_series(LineSeries::new(
                g.iter().zip(&epi).map(|(&x, &s)| (x, clamps(s))),
                EPISTEMIC.stroke_width(2),
            ))?
            .label("epistemic σ")
            .legend(|(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], EPISTEMIC.stroke_width(2))
            });
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperMiddle)
            .label_font(("sans-serif", 14))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.3))
            .draw()?;
    }
    root.present()?;
    Ok(())
}

/// Grey out where there is no training data: outside the training range (light) and the gap (darker).
fn shade_regions<DB: DrawingBackend>(
    chart: &mut ChartContext<
        '_,
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf32, plotters::coord::types::RangedCoordf32>,
    >,
    problem: Problem,
    lo: f32,
    hi: f32,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let (a, b) = problem.train_range();
    let (xlo, xhi) = problem.eval_range();
    let grey = RGBColor(120, 120, 120);
    let mut rects = vec![
        Rectangle::new([(xlo, lo), (a, hi)], grey.mix(0.10).filled()),
        Rectangle::new([(b, lo), (xhi, hi)], grey.mix(0.10).filled()),
    ];
    if let Some((g0, g1)) = problem.gap() {
        rects.push(Rectangle::new(
            [(g0, lo), (g1, hi)],
            grey.mix(0.22).filled(),
        ));
    }
    chart.draw_series(rects)?;
    Ok(())
}
