//! Height-scan cost: true + noisy scan of the 208 foot points (4 feet × 52) for 1 and 256 robots on the
//! default curriculum map, under the default region-noise distribution; serial and over the rayon pool.
//! Also the true scan alone and the 187-point base grid. Buffers are allocated once.
//!
//! The `scan_cpu` group repeats the serial cases measured in CPU time of the benchmarking thread
//! (`benches/common`), which stays meaningful on a shared, busy machine where wall time mostly
//! measures the wait for a core.
//!
//! `scan_cpu/direct_208` is the reference workload, "direct interpolation of 208 points": the
//! plain per-point loop over the public API (rotate the offset by the robot's yaw, one
//! [`HeightGrid::height`](wary_sim::terrain::HeightGrid::height) call per point, minus the foot
//! height), no noise. Measured in the same sitting as the scanner, it calibrates the machine's speed
//! for this memory-bound workload (the issue measured it at ~4.4 µs per robot).
//!
//! Run: `cargo bench -p wary --bench scan` (instruction counts: `examples/scan_cost.rs`).

use std::hint::black_box;

mod common;
use common::ThreadCpu;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use wary_sim::noise::{Background, NoiseField, PartitionShape, RegionNoiseConfig};
use wary_sim::scan::{ScanInput, ScanOutput, ScanPattern, Scanner};
use wary_sim::terrain::{TerrainConfig, TerrainMap};

struct Batch {
    anchors: Vec<[f32; 3]>,
    yaw: Vec<f32>,
    fields: Vec<NoiseField>,
    truth: Vec<f32>,
    noisy: Vec<f32>,
    missing: Vec<f32>,
}

fn batch(map: &TerrainMap, scanner: &Scanner, n: usize, noise: RegionNoiseConfig) -> Batch {
    let a = scanner.pattern().anchors();
    let feet = [[0.35f32, 0.2], [0.35, -0.2], [-0.35, 0.2], [-0.35, -0.2]];
    let mut anchors = Vec::with_capacity(n * a);
    for r in 0..n {
        // Robots spread over the tiles, each near its tile centre.
        let c = map.tile_centre(r % map.levels(), (r / map.levels()) % map.columns());
        for k in 0..a {
            let f = if a == 4 { feet[k] } else { [0.0, 0.0] };
            let (x, y) = (
                c.x + f[0] + 0.3 * (r % 5) as f32,
                c.y + f[1] - 0.2 * (r % 3) as f32,
            );
            anchors.push([x, y, map.grid().height(x, y)]);
        }
    }
    let p = n * scanner.pattern().points_per_robot();
    Batch {
        anchors,
        yaw: (0..n).map(|r| 0.37 * r as f32).collect(),
        fields: (0..n as u64)
            .map(|r| NoiseField::new(Background::Regions(noise), 0, r))
            .collect(),
        truth: vec![0.0; p],
        noisy: vec![0.0; p],
        missing: vec![0.0; p],
    }
}

fn bench_scan_cpu(c: &mut Criterion<ThreadCpu>) {
    if !common::cpu_clock_available("scan_cpu") {
        return;
    }
    let map = TerrainMap::generate(&TerrainConfig::default(), 0).expect("default terrain");
    let grid = map.grid();
    let feet = Scanner::new(ScanPattern::foot_rings());
    let mut g = c.benchmark_group("scan_cpu");
    common::flat(&mut g);
    for &n in &[1usize, 256] {
        g.throughput(Throughput::Elements(n as u64));
        let mut b = batch(&map, &feet, n, RegionNoiseConfig::default());
        g.bench_with_input(
            BenchmarkId::new("feet_208_true_noisy", n),
            &n,
            |bench, _| {
                bench.iter(|| {
                    let input = ScanInput {
                        anchors: &b.anchors,
                        yaw: &b.yaw,
                    };
                    let out = ScanOutput {
                        truth: &mut b.truth,
                        noisy: &mut b.noisy,
                        missing: &mut b.missing,
                    };
                    feet.scan(black_box(grid), input, &mut b.fields, out);
                    black_box(&b.noisy);
                })
            },
        );
        g.bench_with_input(BenchmarkId::new("feet_208_true_only", n), &n, |bench, _| {
            bench.iter(|| {
                let input = ScanInput {
                    anchors: &b.anchors,
                    yaw: &b.yaw,
                };
                feet.scan_true(black_box(grid), input, &mut b.truth);
                black_box(&b.truth);
            })
        });
        let offsets = feet.pattern().offsets().to_vec();
        let a = feet.pattern().anchors();
        let direct = |b: &mut Batch| {
            let grid = black_box(grid);
            let mut out = b.truth.iter_mut();
            for (r, &yaw) in b.yaw.iter().enumerate() {
                let (s, c) = yaw.sin_cos();
                for &[ax, ay, az] in &b.anchors[r * a..(r + 1) * a] {
                    for o in &offsets {
                        let (x, y) = (ax + (c * o.x - s * o.y), ay + (s * o.x + c * o.y));
                        *out.next().expect("one value per point") = grid.height(x, y) - az;
                    }
                }
            }
        };
        // The anchor does the scanner's work: the same true scan, bit for bit.
        direct(&mut b);
        let reference = b.truth.clone();
        let input = ScanInput {
            anchors: &b.anchors,
            yaw: &b.yaw,
        };
        feet.scan_true(grid, input, &mut b.truth);
        assert_eq!(
            b.truth, reference,
            "direct_208 differs from Scanner::scan_true"
        );
        g.bench_with_input(BenchmarkId::new("direct_208", n), &n, |bench, _| {
            bench.iter(|| {
                direct(&mut b);
                black_box(&b.truth);
            })
        });
    }
    g.finish();
}

fn bench_scan(c: &mut Criterion) {
    let map = TerrainMap::generate(&TerrainConfig::default(), 0).expect("default terrain");
    let grid = map.grid();
    let feet = Scanner::new(ScanPattern::foot_rings());
    let base = Scanner::new(ScanPattern::base_grid());
    let voronoi = RegionNoiseConfig {
        partition: PartitionShape::Voronoi,
        ..Default::default()
    };

    let mut g = c.benchmark_group("scan");
    for &n in &[1usize, 256] {
        g.throughput(Throughput::Elements(n as u64));
        let cases: [(&str, &Scanner, RegionNoiseConfig, bool); 4] = [
            (
                "feet_208_true_noisy",
                &feet,
                RegionNoiseConfig::default(),
                false,
            ),
            ("feet_208_true_noisy_voronoi", &feet, voronoi, false),
            (
                "feet_208_true_noisy_par",
                &feet,
                RegionNoiseConfig::default(),
                true,
            ),
            (
                "base_187_true_noisy",
                &base,
                RegionNoiseConfig::default(),
                false,
            ),
        ];
        for (name, scanner, noise, par) in cases {
            let mut b = batch(&map, scanner, n, noise);
            g.bench_with_input(BenchmarkId::new(name, n), &n, |bench, _| {
                bench.iter(|| {
                    let input = ScanInput {
                        anchors: &b.anchors,
                        yaw: &b.yaw,
                    };
                    let out = ScanOutput {
                        truth: &mut b.truth,
                        noisy: &mut b.noisy,
                        missing: &mut b.missing,
                    };
                    if par {
                        scanner.scan_par(black_box(grid), input, &mut b.fields, out);
                    } else {
                        scanner.scan(black_box(grid), input, &mut b.fields, out);
                    }
                    black_box(&b.noisy);
                })
            });
        }
        let mut b = batch(&map, &feet, n, RegionNoiseConfig::default());
        g.bench_with_input(BenchmarkId::new("feet_208_true_only", n), &n, |bench, _| {
            bench.iter(|| {
                let input = ScanInput {
                    anchors: &b.anchors,
                    yaw: &b.yaw,
                };
                feet.scan_true(black_box(grid), input, &mut b.truth);
                black_box(&b.truth);
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench_scan);
criterion_group! {
    name = cpu;
    config = common::cpu_criterion();
    targets = bench_scan_cpu
}
criterion_main!(benches, cpu);
