//! Fit a small MLP to a noisy 1-D function with wary-nn and print the loss curve.
//!
//! `cargo run --release --example fit_regression -- [--out DIR] [--seed N] [--epochs N]`
//!
//! Data: y = sin(3x) + 0.3x² + ε, ε ~ N(0, 0.1²), x ~ U[−2, 2]; 1,024 training and 256 held-out points.
//! Model: MLP 1→64→64→1 (tanh), Adam lr 3e-3, minibatch 128. Writes `loss.csv`, `loss.png`, `fit.png`,
//! `model.safetensors` (loadable with `safetensors.torch.load_file`) and `summary.json` into `--out`.

use anyhow::Result;
use clap::Parser;
use plotters::prelude::*;
use rand::seq::SliceRandom;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use wary::cli::{RunArgs, write_json};
use wary::plot::{PALETTE, Series, init_fonts, line_chart};
use wary_nn::{
    Activation, Adam, AdamConfig, Grads, Init, Mlp, ParamStore, Tape, Tensor, mse, save_params,
};

#[derive(Parser)]
#[command(about = "Fit an MLP to a noisy 1-D function and print the loss curve")]
struct Args {
    #[command(flatten)]
    run: RunArgs,
    /// Training epochs.
    #[arg(long, default_value_t = 200)]
    epochs: usize,
}

fn target(x: f32) -> f32 {
    (3.0 * x).sin() + 0.3 * x * x
}

fn dataset(n: usize, rng: &mut ChaCha8Rng) -> (Vec<f32>, Vec<f32>) {
    let normal = rand_distr::Normal::new(0.0f32, 0.1).expect("valid std");
    let xs: Vec<f32> = (0..n).map(|_| rng.random_range(-2.0f32..2.0)).collect();
    let ys = xs
        .iter()
        .map(|&x| target(x) + rand_distr::Distribution::sample(&normal, rng))
        .collect();
    (xs, ys)
}

fn main() -> Result<()> {
    let args = Args::parse();
    let out = args.run.out_dir("fit_regression")?;
    let start = std::time::Instant::now();
    let mut rng = ChaCha8Rng::seed_from_u64(args.run.seed);
    let (xtr, ytr) = dataset(1024, &mut rng);
    let (xte, yte) = dataset(256, &mut rng);

    let mut store = ParamStore::new();
    let net = Mlp::new(
        &mut store,
        "net",
        &[1, 64, 64, 1],
        Activation::Tanh,
        Init::TorchDefault,
        Init::TorchDefault,
        &mut rng,
    );
    let mut adam = Adam::new(
        AdamConfig {
            lr: 3e-3,
            ..Default::default()
        },
        &store,
    );
    let mut tape = Tape::new();
    let mut grads = Grads::zeros_like(&store);
    let test_loss = |tape: &mut Tape, store: &ParamStore| {
        let mut g = tape.no_grad(store);
        let x = g.input_slice(&xte, [xte.len(), 1]);
        let y = g.input_slice(&yte, [yte.len(), 1]);
        let p = net.forward(&mut g, x);
        let l = mse(&mut g, p, y);
        g.scalar(l)
    };

    let batch = 128;
    let mut order: Vec<usize> = (0..xtr.len()).collect();
    let (mut bx, mut by) = (vec![0.0f32; batch], vec![0.0f32; batch]);
    let mut curve = Vec::with_capacity(args.epochs);
    let mut csv = String::from("epoch,train_mse,test_mse\n");
    println!("epoch  train_mse  test_mse");
    for epoch in 1..=args.epochs {
        order.shuffle(&mut rng);
        let mut sum = 0.0;
        for chunk in order.chunks_exact(batch) {
            for (j, &i) in chunk.iter().enumerate() {
                bx[j] = xtr[i];
                by[j] = ytr[i];
            }
            grads.zero();
            let mut g = tape.graph(&store);
            let x = g.input_slice(&bx, [batch, 1]);
            let y = g.input_slice(&by, [batch, 1]);
            let p = net.forward(&mut g, x);
            let l = mse(&mut g, p, y);
            g.backward(l, &mut grads);
            sum += g.scalar(l);
            adam.step(&mut store, &grads);
        }
        let train = sum / (xtr.len() / batch) as f32;
        let test = test_loss(&mut tape, &store);
        curve.push((epoch as f64, train as f64, test as f64));
        csv.push_str(&format!("{epoch},{train},{test}\n"));
        if epoch == 1 || epoch % (args.epochs / 10).max(1) == 0 {
            println!("{epoch:5}  {train:9.5}  {test:8.5}");
        }
    }
    wary::cli::write_atomic(&out.join("loss.csv"), csv.as_bytes())?;
    let train: Vec<(f64, f64)> = curve.iter().map(|c| (c.0, c.1)).collect();
    let test: Vec<(f64, f64)> = curve.iter().map(|c| (c.0, c.2)).collect();
    line_chart(
        &out.join("loss.png"),
        "MLP regression: mean squared error",
        "epoch",
        "MSE (log scale)",
        &[
            Series {
                label: "train",
                points: &train,
                color: PALETTE[0],
            },
            Series {
                label: "held-out",
                points: &test,
                color: PALETTE[1],
            },
        ],
        true,
    )?;
    plot_fit(&out.join("fit.png"), &net, &store, &xtr, &ytr)?;
    save_params(out.join("model.safetensors"), &store)?;
    let final_test = curve.last().map_or(f64::NAN, |c| c.2);
    write_json(
        &out.join("summary.json"),
        &serde_json::json!({
            "seed": args.run.seed, "epochs": args.epochs, "final_test_mse": final_test,
            "noise_floor_mse": 0.01, "wall_s": start.elapsed().as_secs_f64(),
        }),
    )?;
    println!(
        "fit_regression: held-out MSE {final_test:.4} after {} epochs (noise floor 0.0100) in {:.1} s; artifacts in {}",
        args.epochs,
        start.elapsed().as_secs_f64(),
        out.display()
    );
    Ok(())
}

fn plot_fit(
    path: &std::path::Path,
    net: &Mlp,
    store: &ParamStore,
    xs: &[f32],
    ys: &[f32],
) -> Result<()> {
    init_fonts()?;
    let grid: Vec<f32> = (0..400).map(|i| -2.0 + 4.0 * i as f32 / 399.0).collect();
    let mut tape = Tape::new();
    let mut g = tape.no_grad(store);
    let x = g.input(&Tensor::from_slice(&grid, [grid.len(), 1]));
    let p = net.forward(&mut g, x);
    let pred = g.value(p).to_vec();
    let root = BitMapBackend::new(path, (900, 560)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption("MLP fit of sin(3x) + 0.3x²", ("sans-serif", 24))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(-2.0f32..2.0, -1.5f32..2.5)?;
    chart.configure_mesh().x_desc("x").y_desc("y").draw()?;
    chart
        .draw_series(
            xs.iter()
                .zip(ys)
                .map(|(&x, &y)| Circle::new((x, y), 2, PALETTE[0].mix(0.4).filled())),
        )?
        .label("training data")
        .legend(|(x, y)| Circle::new((x + 10, y), 3, PALETTE[0].filled()));
    chart
        .draw_series(LineSeries::new(
            grid.iter().map(|&x| (x, target(x))),
            BLACK.stroke_width(1),
        ))?
        .label("true function")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
    chart
        .draw_series(LineSeries::new(
            grid.iter().copied().zip(pred),
            PALETTE[3].stroke_width(3),
        ))?
        .label("MLP")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], PALETTE[3]));
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    Ok(())
}
