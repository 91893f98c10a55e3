//! Cost of the 208-point foot scan (true + noisy, or true only) on the default curriculum map under the
//! default region noise, with the robot placement of `benches/scan.rs`: a fixed number of serial scans,
//! for `valgrind --tool=callgrind` instruction counts and for process CPU time on a busy machine.
//!
//! ```text
//! cargo build --release --example scan_cost
//! valgrind --tool=callgrind --callgrind-out-file=/dev/null \
//!     target/release/examples/scan_cost --robots 256 --iters 2     # then --iters 10
//! ```
//! Instructions per robot = (Ir at 10 iterations − Ir at 2) / (8 × robots), which cancels the map
//! generation and the first-call set-up (for `--robots 1`, use 200 and 1200 iterations). Without
//! valgrind it prints the CPU time per robot.

use std::hint::black_box;

use clap::Parser;
use wary_sim::noise::{Background, NoiseField, PartitionShape, RegionNoiseConfig};
use wary_sim::scan::{ScanInput, ScanOutput, ScanPattern, Scanner};
use wary_sim::terrain::{TerrainConfig, TerrainMap};

#[derive(Parser)]
struct Args {
    /// Robots per scan call.
    #[arg(long, default_value_t = 256)]
    robots: usize,
    /// Scan calls.
    #[arg(long, default_value_t = 20)]
    iters: usize,
    /// The true scan only (`Scanner::scan_true`).
    #[arg(long)]
    true_only: bool,
    /// Voronoi regions instead of rectangles.
    #[arg(long)]
    voronoi: bool,
}

/// CPU seconds (user + system) of this process.
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after = stat.rsplit_once(')').map(|(_, r)| r).unwrap_or("");
    let f: Vec<&str> = after.split_whitespace().collect();
    // utime and stime, in clock ticks (100 per second on Linux).
    let ticks: f64 = [11, 12]
        .iter()
        .filter_map(|&i| f.get(i)?.parse::<f64>().ok())
        .sum();
    ticks / 100.0
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let map = TerrainMap::generate(&TerrainConfig::default(), 0)?;
    let grid = map.grid();
    let scanner = Scanner::new(ScanPattern::foot_rings());
    let noise = RegionNoiseConfig {
        partition: if args.voronoi {
            PartitionShape::Voronoi
        } else {
            PartitionShape::Rectangles
        },
        ..Default::default()
    };
    let n = args.robots;
    // The placement of `benches/scan.rs`: robots spread over the tiles, each near its tile centre.
    let feet = [[0.35f32, 0.2], [0.35, -0.2], [-0.35, 0.2], [-0.35, -0.2]];
    let mut anchors = Vec::with_capacity(4 * n);
    for r in 0..n {
        let c = map.tile_centre(r % map.levels(), (r / map.levels()) % map.columns());
        for f in feet {
            let (x, y) = (
                c.x + f[0] + 0.3 * (r % 5) as f32,
                c.y + f[1] - 0.2 * (r % 3) as f32,
            );
            anchors.push([x, y, grid.height(x, y)]);
        }
    }
    let yaw: Vec<f32> = (0..n).map(|r| 0.37 * r as f32).collect();
    let mut fields: Vec<NoiseField> = (0..n as u64)
        .map(|r| NoiseField::new(Background::Regions(noise), 0, r))
        .collect();
    let p = n * scanner.pattern().points_per_robot();
    let (mut truth, mut noisy, mut missing) = (vec![0.0; p], vec![0.0; p], vec![0.0; p]);

    let t0 = cpu_seconds();
    for _ in 0..args.iters {
        let input = ScanInput {
            anchors: &anchors,
            yaw: &yaw,
        };
        if args.true_only {
            scanner.scan_true(black_box(grid), input, &mut truth);
        } else {
            let out = ScanOutput {
                truth: &mut truth,
                noisy: &mut noisy,
                missing: &mut missing,
            };
            scanner.scan(black_box(grid), input, &mut fields, out);
        }
        black_box(&noisy);
    }
    let cpu = cpu_seconds() - t0;
    println!(
        "{} robots × {} scans ({}): {:.2} µs CPU per robot ({cpu:.2} s total, 10 ms resolution)",
        n,
        args.iters,
        if args.true_only {
            "true only"
        } else {
            "true + noisy"
        },
        cpu * 1e6 / (n * args.iters) as f64
    );
    Ok(())
}
