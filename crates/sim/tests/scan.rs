//! Contract: scans sample the documented pattern (4 feet × 52 ring points, or legged_gym's 17 × 11 base
//! grid), yaw-aligned, as terrain height minus anchor height, in `[robot][anchor][point]` order; the
//! noisy scan corrupts each point by the region its world position falls in; results do not depend on
//! the batch split or the thread count; wrong buffer sizes panic naming the sizes.

use glam::Vec2;
use wary_sim::noise::{
    Background, MISSING_FILL, NoiseConfig, NoiseField, NoiseRegion, RegionNoiseConfig,
};
use wary_sim::scan::{FOOT_RING_RADII, Interpolation, ScanInput, ScanOutput, ScanPattern, Scanner};
use wary_sim::terrain::{HeightGrid, TerrainConfig, TerrainMap};

/// h = 2x + 3y + 1 on [-5, 5]² at 0.05 m.
fn plane() -> HeightGrid {
    let mut g = HeightGrid::flat(Vec2::splat(-5.0), 0.05, 201, 201);
    for iy in 0..201 {
        for ix in 0..201 {
            let (x, y) = (-5.0 + 0.05 * ix as f32, -5.0 + 0.05 * iy as f32);
            g.set(ix, iy, 2.0 * x + 3.0 * y + 1.0, true);
        }
    }
    g
}

struct Buffers {
    truth: Vec<f32>,
    noisy: Vec<f32>,
    missing: Vec<f32>,
}

impl Buffers {
    fn new(n: usize) -> Self {
        Buffers {
            truth: vec![f32::NAN; n],
            noisy: vec![f32::NAN; n],
            missing: vec![f32::NAN; n],
        }
    }
    fn out(&mut self) -> ScanOutput<'_> {
        ScanOutput {
            truth: &mut self.truth,
            noisy: &mut self.noisy,
            missing: &mut self.missing,
        }
    }
}

#[test]
fn patterns_have_the_documented_points() {
    let p = ScanPattern::foot_rings();
    assert_eq!(
        (p.anchors(), p.offsets().len(), p.points_per_robot()),
        (4, 52, 208)
    );
    let mut k = 0;
    for (r, n) in FOOT_RING_RADII.iter().zip([6, 8, 10, 12, 16]) {
        for j in 0..n {
            let o = p.offsets()[k];
            assert!((o.length() - r).abs() < 1e-6, "point {k}");
            let a = std::f32::consts::TAU * j as f32 / n as f32;
            assert!((o.y.atan2(o.x).rem_euclid(std::f32::consts::TAU) - a).abs() < 1e-4 || j == 0);
            k += 1;
        }
    }
    assert_eq!(
        p.offsets()[0],
        Vec2::new(0.08, 0.0),
        "each ring starts straight ahead"
    );
    let g = ScanPattern::base_grid();
    assert_eq!((g.anchors(), g.points_per_robot()), (1, 187));
    assert!((g.offsets()[0] - Vec2::new(-0.8, -0.5)).length() < 1e-6);
    assert!(
        (g.offsets()[1] - Vec2::new(-0.8, -0.4)).length() < 1e-6,
        "y is the inner index"
    );
    assert!((g.offsets()[186] - Vec2::new(0.8, 0.5)).length() < 1e-6);
}

#[test]
fn scans_are_yaw_aligned_and_relative_to_the_anchor() {
    let grid = plane();
    let scanner = Scanner::new(ScanPattern::foot_rings());
    let yaw = [0.7f32, -2.0];
    let feet: Vec<[f32; 3]> = (0..8)
        .map(|k| [0.3 * k as f32 - 1.0, 0.1 * k as f32, 0.5 + 0.01 * k as f32])
        .collect();
    let mut truth = vec![0.0; 2 * 208];
    scanner.scan_true(
        &grid,
        ScanInput {
            anchors: &feet,
            yaw: &yaw,
        },
        &mut truth,
    );
    for r in 0..2 {
        let (s, c) = yaw[r].sin_cos();
        for f in 0..4 {
            let [ax, ay, az] = feet[r * 4 + f];
            for (k, o) in scanner.pattern().offsets().iter().enumerate() {
                let (x, y) = (ax + c * o.x - s * o.y, ay + s * o.x + c * o.y);
                let want = 2.0 * x + 3.0 * y + 1.0 - az;
                let got = truth[r * 208 + f * 52 + k];
                assert!(
                    (got - want).abs() < 1e-4,
                    "robot {r} foot {f} point {k}: {got} vs {want}"
                );
            }
        }
    }
    // Heading +y (yaw = π/2): the first point of each ring lies straight ahead, i.e. at +y.
    let feet = [[0.0, 0.0, 0.0]; 4];
    scanner.scan_true(
        &grid,
        ScanInput {
            anchors: &feet,
            yaw: &[std::f32::consts::FRAC_PI_2],
        },
        &mut truth[..208],
    );
    assert!((truth[0] - (3.0 * 0.08 + 1.0)).abs() < 1e-4, "{}", truth[0]);
}

#[test]
fn base_grid_uses_the_same_machinery() {
    let grid = plane();
    let scanner =
        Scanner::new(ScanPattern::base_grid()).with_interpolation(Interpolation::Bilinear);
    let mut truth = vec![0.0; 187];
    scanner.scan_true(
        &grid,
        ScanInput {
            anchors: &[[1.0, -1.0, 0.6]],
            yaw: &[0.0],
        },
        &mut truth,
    );
    // Corner (-0.8, -0.5) of the grid around (1, -1): h = 2·0.2 + 3·(-1.5) + 1 − 0.6.
    assert!((truth[0] - (0.4 - 4.5 + 1.0 - 0.6)).abs() < 1e-4);
}

#[test]
fn noiseless_fields_reproduce_the_truth_and_full_missing_masks_everything() {
    let grid = plane();
    let scanner = Scanner::new(ScanPattern::foot_rings());
    let feet = [
        [0.0, 0.0, 0.2],
        [0.5, 0.2, 0.2],
        [-0.5, 0.2, 0.1],
        [0.1, -0.3, 0.0],
    ];
    let input = ScanInput {
        anchors: &feet,
        yaw: &[0.3],
    };
    let mut b = Buffers::new(208);
    let mut fields = [NoiseField::new(
        Background::Uniform(NoiseConfig::NONE),
        0,
        0,
    )];
    scanner.scan(&grid, input, &mut fields, b.out());
    assert_eq!(b.truth, b.noisy);
    assert!(b.missing.iter().all(|&m| m == 0.0));

    let mut fields = [NoiseField::new(
        Background::Uniform(NoiseConfig {
            missing_prob: 1.0,
            ..NoiseConfig::NONE
        }),
        0,
        0,
    )];
    scanner.scan(&grid, input, &mut fields, b.out());
    assert!(b.missing.iter().all(|&m| m == 1.0));
    assert!(b.noisy.iter().all(|&z| z == MISSING_FILL));
    assert!(b.truth.iter().all(|z| z.is_finite()));
}

#[test]
fn each_point_takes_the_noise_of_its_own_region() {
    // A robot standing on the boundary x = 0 between a clean half and a half offset by +0.5 m.
    let grid = plane();
    let scanner = Scanner::new(ScanPattern::foot_rings());
    let mut field = NoiseField::new(Background::Uniform(NoiseConfig::NONE), 0, 0);
    field.push_fixed(NoiseRegion {
        min: [0.0, -10.0],
        max: [10.0, 10.0],
        config: NoiseConfig {
            z_offset: 0.5,
            ..NoiseConfig::NONE
        },
    });
    let feet = [
        [0.3, 0.2, 0.0],
        [0.3, -0.2, 0.0],
        [-0.3, 0.2, 0.0],
        [-0.3, -0.2, 0.0],
    ];
    let yaw = [0.4];
    let mut b = Buffers::new(208);
    scanner.scan(
        &grid,
        ScanInput {
            anchors: &feet,
            yaw: &yaw,
        },
        std::slice::from_mut(&mut field),
        b.out(),
    );
    let (s, c) = yaw[0].sin_cos();
    let (mut shifted, mut clean) = (0, 0);
    for f in 0..4 {
        for (k, o) in scanner.pattern().offsets().iter().enumerate() {
            let x = feet[f][0] + c * o.x - s * o.y;
            let d = b.noisy[f * 52 + k] - b.truth[f * 52 + k];
            if x >= 0.0 {
                assert!((d - 0.5).abs() < 1e-5, "foot {f} point {k} at x={x}: {d}");
                shifted += 1;
            } else {
                assert_eq!(d, 0.0, "foot {f} point {k} at x={x}");
                clean += 1;
            }
        }
    }
    assert!(
        shifted > 50 && clean > 50,
        "{shifted} shifted, {clean} clean"
    );
}

fn batch(n: usize) -> (Vec<[f32; 3]>, Vec<f32>, Vec<NoiseField>) {
    let feet = (0..4 * n)
        .map(|k| {
            [
                8.0 + 0.37 * k as f32 % 30.0,
                8.0 + 0.91 * k as f32 % 60.0,
                0.05 * (k % 7) as f32,
            ]
        })
        .collect();
    let yaw = (0..n).map(|r| 0.1 * r as f32).collect();
    let fields = (0..n as u64)
        .map(|r| NoiseField::new(Background::Regions(RegionNoiseConfig::default()), 7, r))
        .collect();
    (feet, yaw, fields)
}

/// The 3-level, 8-column curriculum map of seed 1 that the batch tests scan.
fn small_map() -> TerrainMap {
    TerrainMap::generate(
        &TerrainConfig {
            levels: 3,
            columns: 8,
            ..Default::default()
        },
        1,
    )
    .unwrap()
}

#[test]
fn results_do_not_depend_on_batch_split_or_threads() {
    let map = small_map();
    let grid = map.grid();
    let scanner = Scanner::new(ScanPattern::foot_rings());
    let n = 12;
    let (feet, yaw, fields) = batch(n);
    let input = ScanInput {
        anchors: &feet,
        yaw: &yaw,
    };

    let mut serial = Buffers::new(n * 208);
    let mut f1 = fields.clone();
    scanner.scan(grid, input, &mut f1, serial.out());

    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let mut par = Buffers::new(n * 208);
        let mut f2 = fields.clone();
        pool.install(|| scanner.scan_par(grid, input, &mut f2, par.out()));
        assert_eq!(serial.truth, par.truth, "{threads} threads");
        assert_eq!(serial.noisy, par.noisy, "{threads} threads");
        assert_eq!(serial.missing, par.missing, "{threads} threads");
    }

    // Robot by robot gives the same as the batch.
    let mut f3 = fields.clone();
    for r in 0..n {
        let mut one = Buffers::new(208);
        let input = ScanInput {
            anchors: &feet[4 * r..4 * r + 4],
            yaw: &yaw[r..r + 1],
        };
        scanner.scan(grid, input, &mut f3[r..r + 1], one.out());
        assert_eq!(one.noisy, serial.noisy[r * 208..(r + 1) * 208], "robot {r}");
    }
    // The default distribution really corrupts: some points differ, some are missing.
    assert!(serial.noisy.iter().zip(&serial.truth).any(|(a, b)| a != b));
    assert!(serial.missing.contains(&1.0));
    // And the truth agrees with scan_true.
    let mut truth = vec![0.0; n * 208];
    scanner.scan_true(grid, input, &mut truth);
    assert_eq!(truth, serial.truth);
}

#[test]
fn nan_positions_give_nan_not_a_panic() {
    let grid = plane();
    let scanner = Scanner::new(ScanPattern::foot_rings());
    let mut feet = [[0.0f32; 3]; 4];
    feet[2] = [f32::NAN, 0.0, 0.0];
    let mut truth = vec![0.0; 208];
    scanner.scan_true(
        &grid,
        ScanInput {
            anchors: &feet,
            yaw: &[0.0],
        },
        &mut truth,
    );
    assert!(truth[104..156].iter().all(|z| z.is_nan()));
    assert!(
        truth[..104]
            .iter()
            .chain(&truth[156..])
            .all(|z| z.is_finite())
    );
}

#[test]
#[should_panic(expected = "`noisy` must hold 2 robots × 208 points = 416, got 415")]
fn short_buffers_panic_naming_the_sizes() {
    let grid = plane();
    let scanner = Scanner::new(ScanPattern::foot_rings());
    let (feet, yaw, mut fields) = batch(2);
    let (mut t, mut z, mut m) = (vec![0.0; 416], vec![0.0; 415], vec![0.0; 416]);
    scanner.scan(
        &grid,
        ScanInput {
            anchors: &feet,
            yaw: &yaw,
        },
        &mut fields,
        ScanOutput {
            truth: &mut t,
            noisy: &mut z,
            missing: &mut m,
        },
    );
}

#[test]
#[should_panic(expected = "3 yaws need 3 × 4 = 12 anchors, got 8")]
fn missing_anchors_panic_naming_the_sizes() {
    let grid = plane();
    let scanner = Scanner::new(ScanPattern::foot_rings());
    let mut truth = vec![0.0; 3 * 208];
    scanner.scan_true(
        &grid,
        ScanInput {
            anchors: &[[0.0; 3]; 8],
            yaw: &[0.0; 3],
        },
        &mut truth,
    );
}

/// The batched scan path corrupts every point exactly as `NoiseField::corrupt` does when the same points
/// are corrupted one by one in scan order (same per-point words, same model), for rectangles, Voronoi
/// cells and a fixed region on top; so the statistics tests of `tests/noise.rs`, which go point by point,
/// also cover the scanner.
#[test]
fn batched_noise_equals_point_by_point_noise() {
    let map = small_map();
    let grid = map.grid();
    let n = 5;
    let (feet, yaw, _) = batch(n);
    let bases: Vec<[f32; 3]> = feet.iter().step_by(4).copied().collect();
    let voronoi = RegionNoiseConfig {
        partition: wary_sim::noise::PartitionShape::Voronoi,
        ..Default::default()
    };
    let persistent = RegionNoiseConfig {
        persistence_cell: 0.1,
        ..Default::default()
    };
    // A hazard cover in every episode, over x > 9 m (where most feet are).
    let covered = RegionNoiseConfig {
        cover: wary_sim::noise::HazardCover {
            probability: 1.0,
            ..Default::default()
        },
        ..Default::default()
    };
    // The same cover hiding its hazard under a phantom floor 0.3 m up (the base of its points).
    let hiding = RegionNoiseConfig {
        cover: wary_sim::noise::HazardCover {
            probability: 1.0,
            hide: 1.0,
            ..Default::default()
        },
        ..Default::default()
    };
    // The foot rings (208 points per robot) and the base grid (187, not a multiple of the batch
    // passes' vector width, so padded).
    let feet_scanner = Scanner::new(ScanPattern::foot_rings());
    let base_scanner = Scanner::new(ScanPattern::base_grid());
    for (case, noise, fixed, scanner, anchors) in [
        (
            "rectangles",
            RegionNoiseConfig::default(),
            false,
            &feet_scanner,
            &feet,
        ),
        ("voronoi", voronoi, false, &feet_scanner, &feet),
        ("persistent", persistent, false, &feet_scanner, &feet),
        ("persistent + fixed", persistent, true, &feet_scanner, &feet),
        ("covered", covered, false, &feet_scanner, &feet),
        ("hiding cover", hiding, false, &feet_scanner, &feet),
        (
            "rectangles + fixed",
            RegionNoiseConfig::default(),
            true,
            &feet_scanner,
            &feet,
        ),
        (
            "base grid",
            RegionNoiseConfig::default(),
            false,
            &base_scanner,
            &bases,
        ),
    ] {
        let (a, k_per) = (
            scanner.pattern().anchors(),
            scanner.pattern().offsets().len(),
        );
        let p = scanner.pattern().points_per_robot();
        let mut fields: Vec<NoiseField> = (0..n as u64)
            .map(|r| {
                let mut f = NoiseField::new(Background::Regions(noise), 3, r);
                if fixed {
                    f.push_fixed(NoiseRegion {
                        min: [0.0, 0.0],
                        max: [12.0, 30.0],
                        config: NoiseConfig::preset(wary_sim::noise::NoisePreset::Noisy),
                    });
                }
                let cover = f.draw_cover(glam::Vec2::new(8.0, 8.0), 0.3, |x, _| x > 9.0);
                if noise.cover.hide > 0.0 {
                    assert_eq!(
                        f.cover_floor(),
                        cover.map(|_| 0.3),
                        "{case}: the cover hides"
                    );
                }
                f.advance(2.5);
                f
            })
            .collect();
        let mut singles = fields.clone();
        let mut b = Buffers::new(n * p);
        let input = ScanInput { anchors, yaw: &yaw };
        // Twice, so the second scan continues each field's point sequence.
        for round in 0..2 {
            scanner.scan(grid, input, &mut fields, b.out());
            let mut missing = 0;
            for r in 0..n {
                let (s, c) = yaw[r].sin_cos();
                for f in 0..a {
                    let [ax, ay, az] = anchors[r * a + f];
                    for (k, o) in scanner.pattern().offsets().iter().enumerate() {
                        let (x, y) = (ax + (c * o.x - s * o.y), ay + (s * o.x + c * o.y));
                        let field = &mut singles[r];
                        let got = field.sample(grid, x, y);
                        let i = r * p + f * k_per + k;
                        match got {
                            Some(z) => assert_eq!(
                                (z - az).to_bits(),
                                b.noisy[i].to_bits(),
                                "{case}, round {round}, robot {r}, foot {f}, point {k}"
                            ),
                            None => {
                                assert_eq!(b.missing[i], 1.0, "{case}: point {i}");
                                missing += 1;
                            }
                        }
                    }
                }
            }
            assert_eq!(
                missing,
                b.missing.iter().filter(|&&m| m == 1.0).count(),
                "{case}"
            );
        }
    }
}

/// Value stability: freezes the batched scan path (truth, noise and mask) for seed 7 on a seed-1 map.
#[test]
fn seeded_scan_values_are_frozen() {
    let map = small_map();
    let scanner = Scanner::new(ScanPattern::foot_rings());
    let (feet, yaw, mut fields) = batch(6);
    let mut b = Buffers::new(6 * 208);
    for f in fields.iter_mut() {
        f.advance(3.0);
    }
    scanner.scan(
        map.grid(),
        ScanInput {
            anchors: &feet,
            yaw: &yaw,
        },
        &mut fields,
        b.out(),
    );
    let fnv = |values: &mut dyn Iterator<Item = &f32>| {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for v in values {
            for byte in v.to_bits().to_le_bytes() {
                h = (h ^ byte as u64).wrapping_mul(0x0100_0000_01b3);
            }
        }
        h
    };
    // The truth depends on the terrain and the lookup only; the noise on the per-point stream too.
    let truth = fnv(&mut b.truth.iter());
    let noise = fnv(&mut b.noisy.iter().chain(&b.missing));
    assert_eq!(
        truth, 2_182_743_997_903_710_331,
        "seeded true scan values changed"
    );
    // Changed with the 32-bin cubic normal sampler (truth unchanged).
    assert_eq!(
        noise, 16_103_120_168_554_133_463,
        "seeded noisy scan values changed"
    );
}
