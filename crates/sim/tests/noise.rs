//! Contract: a scan point is corrupted exactly as its region's `NoiseConfig` says (measured σ, offset,
//! drift, jitter, outlier and missing rates match within sampling tolerance), intensities scale presets
//! linearly from none to full, regions draw presets and intensities from the configured distribution and
//! are resampled every episode, and everything is deterministic under (seed, env).

use std::collections::HashMap;

use glam::Vec2;
use wary_sim::config::{Validate, from_toml_str};
use wary_sim::noise::{
    Background, HazardCover, NoiseConfig, NoiseField, NoisePreset, NoiseRegion, PartitionShape,
    PresetWeights, RegionId, RegionNoiseConfig,
};
use wary_sim::terrain::HeightGrid;

fn flat() -> HeightGrid {
    HeightGrid::flat(Vec2::splat(-10.0), 0.05, 401, 401)
}

/// h = x on [-10, 10]².
fn ramp() -> HeightGrid {
    let mut g = flat();
    for iy in 0..g.ny() {
        for ix in 0..g.nx() {
            g.set(ix, iy, -10.0 + 0.05 * ix as f32, true);
        }
    }
    g
}

/// Noisy minus true height of `n` points spread over [-5, 5]², `None` for missing ones.
fn errors(grid: &HeightGrid, field: &mut NoiseField, n: usize) -> Vec<Option<f64>> {
    (0..n)
        .map(|k| {
            let (x, y) = (
                -5.0 + 10.0 * ((k * 37) % 1000) as f32 / 1000.0,
                -5.0 + 10.0 * (k % 997) as f32 / 997.0,
            );
            let truth = grid.height(x, y);
            field.sample(grid, x, y).map(|z| (z - truth) as f64)
        })
        .collect()
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0);
    (m, var.sqrt())
}

fn uniform(cfg: NoiseConfig) -> NoiseField {
    NoiseField::new(Background::Uniform(cfg), 0, 0)
}

const N: usize = 100_000;

#[test]
fn z_sigma_and_offset_match_the_config() {
    let cfg = NoiseConfig {
        z_sigma: 0.1,
        z_offset: -0.3,
        ..NoiseConfig::NONE
    };
    let e: Vec<f64> = errors(&flat(), &mut uniform(cfg), N)
        .into_iter()
        .map(Option::unwrap)
        .collect();
    let (m, s) = mean_std(&e);
    // Mean within 4 standard errors, σ within 2 % (its standard error is σ/√(2N) ≈ 0.2 %).
    assert!((m + 0.3).abs() < 4.0 * 0.1 / (N as f64).sqrt(), "mean {m}");
    assert!((s / 0.1 - 1.0).abs() < 0.02, "sigma {s}");
}

#[test]
fn xy_jitter_shows_as_height_noise_on_a_unit_ramp() {
    let cfg = NoiseConfig {
        xy_sigma: 0.05,
        ..NoiseConfig::NONE
    };
    let e: Vec<f64> = errors(&ramp(), &mut uniform(cfg), N)
        .into_iter()
        .map(Option::unwrap)
        .collect();
    let (m, s) = mean_std(&e);
    assert!(m.abs() < 4.0 * 0.05 / (N as f64).sqrt(), "mean {m}");
    assert!((s / 0.05 - 1.0).abs() < 0.02, "sigma {s}");
    // On flat ground the same jitter changes nothing.
    assert!(
        errors(&flat(), &mut uniform(cfg), 1000)
            .iter()
            .all(|e| *e == Some(0.0))
    );
}

#[test]
fn outlier_rate_and_magnitude_match_the_config() {
    let cfg = NoiseConfig {
        outlier_prob: 0.2,
        outlier_magnitude: 0.5,
        ..NoiseConfig::NONE
    };
    let e: Vec<f64> = errors(&flat(), &mut uniform(cfg), N)
        .into_iter()
        .map(Option::unwrap)
        .collect();
    let out: Vec<f64> = e.iter().copied().filter(|&x| x != 0.0).collect();
    let rate = out.len() as f64 / N as f64;
    let se = (0.2f64 * 0.8 / N as f64).sqrt();
    assert!((rate - 0.2).abs() < 4.0 * se, "outlier rate {rate}");
    assert!(
        out.iter().all(|x| x.abs() <= 0.5),
        "outlier beyond its magnitude"
    );
    // U(-0.5, 0.5): mean |u| = 0.25, symmetric.
    let mean_abs = out.iter().map(|x| x.abs()).sum::<f64>() / out.len() as f64;
    assert!((mean_abs - 0.25).abs() < 0.01, "mean |outlier| {mean_abs}");
    let (m, _) = mean_std(&out);
    assert!(m.abs() < 0.01, "outliers not symmetric: mean {m}");
}

#[test]
fn missing_rate_matches_the_config() {
    for p in [0.0, 0.05, 0.5, 1.0] {
        let cfg = NoiseConfig {
            missing_prob: p,
            ..NoiseConfig::NONE
        };
        let e = errors(&flat(), &mut uniform(cfg), N);
        let rate = e.iter().filter(|x| x.is_none()).count() as f64 / N as f64;
        let se = (p as f64 * (1.0 - p as f64) / N as f64).sqrt().max(1e-9);
        assert!((rate - p as f64).abs() <= 4.0 * se, "p={p}: rate {rate}");
    }
}

#[test]
fn outliers_and_missing_are_independent() {
    let cfg = NoiseConfig {
        outlier_prob: 0.3,
        outlier_magnitude: 1.0,
        missing_prob: 0.4,
        ..NoiseConfig::NONE
    };
    let e = errors(&flat(), &mut uniform(cfg), N);
    let present: Vec<f64> = e.iter().flatten().copied().collect();
    let rate = present.iter().filter(|&&x| x != 0.0).count() as f64 / present.len() as f64;
    assert!(
        (rate - 0.3).abs() < 0.01,
        "outlier rate among present points {rate}"
    );
}

#[test]
fn drift_grows_with_episode_time_and_resets() {
    let cfg = NoiseConfig {
        z_offset: 0.1,
        drift_rate: 0.02,
        ..NoiseConfig::NONE
    };
    let mut f = uniform(cfg);
    let before = f.sample(&flat(), 1.0, 1.0).unwrap();
    assert!((before - 0.1).abs() < 1e-6);
    for _ in 0..500 {
        f.advance(0.02);
    }
    let after = f.sample(&flat(), 1.0, 1.0).unwrap();
    assert!((after - 0.3).abs() < 1e-4, "after 10 s: {after}");
    f.reset_episode();
    assert_eq!(f.time(), 0.0);
    assert!((f.sample(&flat(), 1.0, 1.0).unwrap() - 0.1).abs() < 1e-6);
}

#[test]
fn intensity_scales_presets_from_none_to_full() {
    for p in NoisePreset::ALL {
        let full = NoiseConfig::preset(p);
        assert!(full.scaled(0.0).is_none(), "{p:?}");
        assert_eq!(full.scaled(0.0), NoiseConfig::NONE);
        assert_eq!(full.scaled(1.0), full);
        let half = full.scaled(0.5);
        assert!((half.z_sigma - 0.5 * full.z_sigma).abs() < 1e-7);
        assert!((half.missing_prob - 0.5 * full.missing_prob).abs() < 1e-7);
        assert!(full.validate().is_ok());
        assert!(!full.is_none());
    }
    // The presets do what their names say.
    let (nom, off, noisy, miss) = (
        NoiseConfig::preset(NoisePreset::Nominal),
        NoiseConfig::preset(NoisePreset::Offset),
        NoiseConfig::preset(NoisePreset::Noisy),
        NoiseConfig::preset(NoisePreset::Missing),
    );
    assert!(off.z_offset > 0.1 && nom.z_offset == 0.0);
    assert!(noisy.z_sigma > 5.0 * nom.z_sigma && noisy.outlier_prob > nom.outlier_prob);
    assert!(miss.missing_prob > 0.5);
}

fn regions(partition: PartitionShape) -> RegionNoiseConfig {
    RegionNoiseConfig {
        partition,
        region_size_min: 1.0,
        region_size_max: 2.0,
        ..Default::default()
    }
}

/// Sample region ids and configs on a 0.1 m lattice over [0, 40)².
fn survey(f: &NoiseField) -> HashMap<RegionId, (NoiseConfig, Vec2, Vec2)> {
    let mut m: HashMap<RegionId, (NoiseConfig, Vec2, Vec2)> = HashMap::new();
    for iy in 0..400 {
        for ix in 0..400 {
            let p = Vec2::new(ix as f32 * 0.1 + 0.05, iy as f32 * 0.1 + 0.05);
            let id = f.region_at(p.x, p.y);
            let cfg = f.config_at(p.x, p.y);
            let e = m.entry(id).or_insert((cfg, p, p));
            assert_eq!(e.0, cfg, "one region, two configurations");
            e.1 = e.1.min(p);
            e.2 = e.2.max(p);
        }
    }
    m
}

#[test]
fn rectangles_have_the_drawn_size_and_one_config_each() {
    let f = NoiseField::new(
        Background::Regions(regions(PartitionShape::Rectangles)),
        3,
        0,
    );
    let s = f.cell_size();
    assert!(
        (1.0..=2.0).contains(&s.x) && (1.0..=2.0).contains(&s.y),
        "{s}"
    );
    let m = survey(&f);
    // Interior rectangles span exactly one cell: the lattice points inside a side of length s span
    // between s − 0.2 and s.
    let interior: Vec<_> = m
        .values()
        .filter(|(_, lo, hi)| lo.min_element() > 3.0 && hi.max_element() < 37.0)
        .collect();
    assert!(!interior.is_empty());
    for (_, lo, hi) in interior {
        let ext = *hi - *lo;
        let ok = |e: f32, s: f32| e <= s + 1e-3 && e >= s - 0.2 - 1e-3;
        assert!(ok(ext.x, s.x) && ok(ext.y, s.y), "{ext} vs {s}");
    }
    let expected = 1600.0 / (s.x * s.y);
    assert!(
        (m.len() as f32) > 0.8 * expected && (m.len() as f32) < 1.3 * expected + 50.0,
        "{}",
        m.len()
    );
}

#[test]
fn voronoi_regions_are_compact_and_about_one_per_cell() {
    let f = NoiseField::new(Background::Regions(regions(PartitionShape::Voronoi)), 5, 0);
    let s = f.cell_size().x;
    let m = survey(&f);
    let expected = 1600.0 / (s * s);
    assert!(
        (m.len() as f32) > 0.8 * expected && (m.len() as f32) < 1.3 * expected + 50.0,
        "{}",
        m.len()
    );
    for (_, lo, hi) in m.values() {
        assert!(
            (*hi - *lo).max_element() < 3.0 * s,
            "region spans {lo}..{hi} with cells of {s}"
        );
    }
    // Not a rectangle grid: some regions' bounding boxes are not one cell wide.
    let odd = m
        .values()
        .filter(|(_, lo, hi)| ((*hi - *lo).x - s).abs() > 0.3)
        .count();
    assert!(odd > m.len() / 4, "{odd} of {} regions irregular", m.len());
}

#[test]
fn regions_draw_presets_by_weight_and_intensities_uniformly() {
    let cfg = RegionNoiseConfig {
        weights: PresetWeights {
            nominal: 1.0,
            offset: 2.0,
            noisy: 3.0,
            missing: 4.0,
        },
        intensity_min: 1.0,
        intensity_max: 1.0,
        ..regions(PartitionShape::Rectangles)
    };
    let f = NoiseField::new(Background::Regions(cfg), 1, 0);
    let mut counts = [0usize; 4];
    let mut offset_signs = [0usize; 2];
    let mut n = 0;
    for cy in 0..80 {
        for cx in 0..80 {
            let c = f.region_config(RegionId::Cell(cx, cy));
            let mut unsigned = c;
            unsigned.z_offset = c.z_offset.abs();
            unsigned.drift_rate = c.drift_rate.abs();
            let k = NoisePreset::ALL
                .iter()
                .position(|&p| NoiseConfig::preset(p) == unsigned)
                .expect("a preset");
            counts[k] += 1;
            if k == 1 {
                offset_signs[(c.z_offset > 0.0) as usize] += 1;
            }
            n += 1;
        }
    }
    for (k, w) in [0.1, 0.2, 0.3, 0.4].into_iter().enumerate() {
        let rate = counts[k] as f64 / n as f64;
        let se = (w * (1.0 - w) / n as f64).sqrt();
        assert!((rate - w).abs() < 4.0 * se, "preset {k}: {rate} vs {w}");
    }
    let pos = offset_signs[1] as f64 / (offset_signs[0] + offset_signs[1]) as f64;
    assert!((pos - 0.5).abs() < 0.06, "positive offsets {pos}");

    // Intensities: only the noisy preset, i ~ U[0.2, 0.6]; i = z_sigma / 0.15.
    let cfg = RegionNoiseConfig {
        weights: PresetWeights {
            nominal: 0.0,
            offset: 0.0,
            noisy: 1.0,
            missing: 0.0,
        },
        intensity_min: 0.2,
        intensity_max: 0.6,
        ..regions(PartitionShape::Rectangles)
    };
    let f = NoiseField::new(Background::Regions(cfg), 2, 0);
    let is: Vec<f64> = (0..6400)
        .map(|k| (f.region_config(RegionId::Cell(k % 80, k / 80)).z_sigma / 0.15) as f64)
        .collect();
    assert!(is.iter().all(|&i| (0.2 - 1e-6..=0.6 + 1e-6).contains(&i)));
    let (m, s) = mean_std(&is);
    assert!((m - 0.4).abs() < 0.005, "mean intensity {m}");
    assert!(
        (s - 0.4 / 12f64.sqrt()).abs() < 0.005,
        "intensity spread {s}"
    );
}

#[test]
fn regions_are_resampled_every_episode_and_seeded() {
    let bg = Background::Regions(regions(PartitionShape::Rectangles));
    let configs = |f: &NoiseField| -> Vec<NoiseConfig> {
        (0..200)
            .map(|k| f.config_at(0.37 * k as f32, 0.21 * k as f32))
            .collect()
    };
    let mut a = NoiseField::new(bg, 9, 4);
    let b = NoiseField::new(bg, 9, 4);
    let c = NoiseField::new(bg, 9, 5);
    assert_eq!(configs(&a), configs(&b));
    assert_ne!(configs(&a), configs(&c), "env streams must differ");
    let first = configs(&a);
    a.reset_episode();
    let second = configs(&a);
    let changed = first.iter().zip(&second).filter(|(x, y)| x != y).count();
    assert!(
        changed > 100,
        "only {changed} of 200 points changed configuration"
    );
}

#[test]
fn fixed_regions_override_the_background() {
    let band = NoiseRegion {
        min: [4.0, -100.0],
        max: [6.0, 100.0],
        config: NoiseConfig::preset(NoisePreset::Noisy).scaled(0.6),
    };
    let mut f = uniform(NoiseConfig::NONE);
    f.push_fixed(band);
    let g = flat();
    for k in 0..1000 {
        let x = 10.0 * k as f32 / 1000.0;
        let got = f.sample(&g, x, 0.3);
        if !(4.0..6.0).contains(&x) {
            assert_eq!(got, Some(0.0), "x={x} outside the band must be exact");
            assert_eq!(f.region_at(x, 0.3), RegionId::Uniform);
        } else {
            assert_eq!(f.region_at(x, 0.3), RegionId::Fixed(0));
        }
    }
    f.reset_episode();
    assert_eq!(
        f.fixed().len(),
        1,
        "fixed regions survive the episode reset"
    );
    f.clear_fixed();
    assert_eq!(f.config_at(5.0, 0.0), NoiseConfig::NONE);
}

/// Value stability: freezes the noise stream of (seed 0, env 0) under the default region distribution.
#[test]
fn seed_0_noise_samples_are_frozen() {
    let mut f = NoiseField::new(Background::Regions(RegionNoiseConfig::default()), 0, 0);
    let g = ramp();
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for k in 0..2000 {
        let v = f
            .sample(&g, -4.0 + 0.004 * k as f32, 1.5)
            .map_or(u32::MAX, f32::to_bits);
        for b in v.to_le_bytes() {
            h = (h ^ b as u64).wrapping_mul(0x0100_0000_01b3);
        }
        f.advance(0.02);
    }
    // Changed with the 32-bin cubic normal sampler (the uniform bits and the point words did not).
    assert_eq!(h, 13_066_694_794_531_914_101, "seed-0 noise stream changed");
}

/// Persistent noise: a cell reads the same every time in an episode (so re-reading averages nothing
/// away), points in different cells draw independently with the configured statistics, and a new
/// episode draws anew. Per-read noise (the default) differs between reads.
#[test]
fn persistent_noise_is_tied_to_world_cells_for_the_episode() {
    let g = flat();
    let cfg = NoiseConfig {
        z_sigma: 0.1,
        missing_prob: 0.3,
        ..NoiseConfig::NONE
    };
    let regions = RegionNoiseConfig {
        persistence_cell: 0.1,
        weights: PresetWeights {
            nominal: 1.0,
            offset: 0.0,
            noisy: 0.0,
            missing: 0.0,
        },
        intensity_min: 1.0,
        ..Default::default()
    };
    let mut f = NoiseField::new(Background::Regions(regions), 4, 0);
    assert_eq!(f.persistence_cell(), 0.1);
    // The background changes, the persistence stays (the evaluation's fixed bands rely on it).
    f.set_background(Background::Uniform(cfg));
    assert_eq!(f.persistence_cell(), 0.1);
    // Cell centres on a 100 x 100 raster, read three times (twice within each cell).
    let read = |f: &mut NoiseField, dx: f32| -> Vec<Option<f32>> {
        (0..10_000)
            .map(|k| {
                let (x, y) = (
                    -5.0 + 0.1 * (k % 100) as f32 + 0.05 + dx,
                    -5.0 + 0.1 * (k / 100) as f32 + 0.05,
                );
                f.corrupt(&g, &cfg, x, y, 0.0)
            })
            .collect()
    };
    let first = read(&mut f, 0.0);
    f.advance(1.0);
    assert_eq!(read(&mut f, 0.0), first, "same cells, same noise");
    assert_eq!(read(&mut f, 0.03), first, "same cells, other points");
    let missing = first.iter().filter(|v| v.is_none()).count() as f64 / 1e4;
    assert!((missing - 0.3).abs() < 0.02, "missing rate {missing}");
    let z: Vec<f64> = first.iter().flatten().map(|&v| v as f64).collect();
    let (m, s) = mean_std(&z);
    assert!(
        m.abs() < 0.005 && (s - 0.1).abs() < 0.005,
        "mean {m}, std {s}"
    );
    f.reset_episode();
    let next = read(&mut f, 0.0);
    let same = next.iter().zip(&first).filter(|(a, b)| a == b).count();
    assert!(same < 3_500, "{same} of 10,000 cells repeat after a reset");
    // Per-read noise: the same points differ from one read to the next.
    let mut f = uniform(cfg);
    assert_eq!(f.persistence_cell(), 0.0);
    let (a, b) = (read(&mut f, 0.0), read(&mut f, 0.0));
    let same = a.iter().zip(&b).filter(|(a, b)| a == b).count();
    assert!(same < 1_500, "{same} of 10,000 per-read points repeat");
}

fn covered(probability: f32) -> RegionNoiseConfig {
    RegionNoiseConfig {
        cover: HazardCover {
            probability,
            ..Default::default()
        },
        ..Default::default()
    }
}

/// The hazard cover lies over a hazard within its radius of the spawn when there is one, over safe
/// ground near the spawn when there is none, takes a preset and intensity from its own distribution,
/// overrides the partition but not the fixed regions, is gone after a reset, comes with the
/// configured probability, and draws nothing when off (the streams stay as without it).
#[test]
fn hazard_cover_lies_over_a_hazard_near_the_spawn() {
    let spawn = Vec2::new(10.0, -3.0);
    // A 0.5 m strip of hazard 2 m east of the spawn.
    let strip = |x: f32, _: f32| (12.0..12.5).contains(&x);
    let mut f = NoiseField::new(Background::Regions(covered(1.0)), 9, 2);
    let mut presets = HashMap::new();
    for episode in 0..200 {
        f.reset_episode();
        assert!(f.cover().is_none(), "a reset removes the cover");
        let c = f.draw_cover(spawn, 0.0, strip).expect("probability 1");
        assert_eq!(f.cover(), Some(&c));
        let centre = Vec2::new(0.5 * (c.min[0] + c.max[0]), 0.5 * (c.min[1] + c.max[1]));
        let side = c.max[0] - c.min[0];
        assert!((1.5..=3.0).contains(&side), "side {side}");
        assert!((c.max[1] - c.min[1] - side).abs() < 1e-4, "square");
        // 64 samples in a 3 m disc miss a 0.5 m strip 2 m away with probability (1 - 0.05)^64 ≈ 0.04.
        if strip(centre.x, centre.y) {
            presets.entry("hazard").and_modify(|n| *n += 1).or_insert(1);
        }
        assert!(
            (centre - spawn).length() <= 3.0 + 1e-4,
            "episode {episode}: {centre}"
        );
        assert_eq!(f.region_at(centre.x, centre.y), RegionId::Cover);
        let cfg = f.config_at(centre.x, centre.y);
        let noisy = NoiseConfig::preset(NoisePreset::Noisy);
        let missing = NoiseConfig::preset(NoisePreset::Missing);
        let i = if cfg.missing_prob > 0.2 {
            presets
                .entry("missing")
                .and_modify(|n| *n += 1)
                .or_insert(1);
            cfg.missing_prob / missing.missing_prob
        } else {
            presets.entry("noisy").and_modify(|n| *n += 1).or_insert(1);
            cfg.z_sigma / noisy.z_sigma
        };
        assert!((0.5 - 1e-4..=1.0 + 1e-4).contains(&i), "intensity {i}");
    }
    let hazard = presets["hazard"];
    assert!(
        (175..=200).contains(&hazard),
        "{hazard} of 200 covers on the hazard"
    );
    let (m, n) = (presets["missing"], presets["noisy"]);
    assert!(
        (70..=130).contains(&m) && m + n == 200,
        "{m} missing, {n} noisy"
    );
    // No hazard anywhere: the cover lies near the spawn, over safe ground.
    f.reset_episode();
    let c = f.draw_cover(spawn, 0.0, |_, _| false).unwrap();
    let centre = Vec2::new(0.5 * (c.min[0] + c.max[0]), 0.5 * (c.min[1] + c.max[1]));
    assert!((centre - spawn).length() <= 3.0 + 1e-4);
    // Fixed regions stay on top.
    f.push_fixed(NoiseRegion {
        min: [c.min[0] - 1.0, c.min[1] - 1.0],
        max: [c.max[0] + 1.0, c.max[1] + 1.0],
        config: NoiseConfig::NONE,
    });
    assert_eq!(f.region_at(centre.x, centre.y), RegionId::Fixed(0));
    // Probability 0.3: about 30 % of episodes.
    let mut f = NoiseField::new(Background::Regions(covered(0.3)), 9, 2);
    let got = (0..1000)
        .filter(|_| {
            f.reset_episode();
            f.draw_cover(spawn, 0.0, strip).is_some()
        })
        .count();
    assert!((250..=350).contains(&got), "{got} covers in 1000 episodes");
    // Off: no cover and the same partition stream as a field that never asks.
    let mut off = NoiseField::new(Background::Regions(covered(0.0)), 9, 2);
    let mut plain = NoiseField::new(Background::Regions(RegionNoiseConfig::default()), 9, 2);
    for _ in 0..10 {
        off.reset_episode();
        plain.reset_episode();
        assert!(off.draw_cover(spawn, 0.0, strip).is_none());
        assert_eq!(off.cell_size(), plain.cell_size());
        for k in 0..20 {
            let id = RegionId::Cell(k, -k);
            assert_eq!(off.region_config(id), plain.region_config(id));
        }
    }
    // A uniform background never gets a cover.
    let mut u = uniform(NoiseConfig::NONE);
    assert!(u.draw_cover(spawn, 0.0, |_, _| true).is_none());
}

/// A cover laid `at_edge` begins, on the line from the spawn through its centre, 0-0.3 m before the
/// hazard's near edge (so a robot that enters it meets the hazard at once); over safe ground it is
/// the cover of `at_edge = false`, drawn from the same stream.
#[test]
fn a_cover_at_the_edge_begins_just_before_the_hazard() {
    let spawn = Vec2::new(10.0, -3.0);
    // A pit for x in [12, 20], 2 m east of the spawn: 64 samples in a 3 m disc miss it with
    // probability about 1e-4, and a cover laid at its edge has its centre in it.
    let pit = |x: f32, _: f32| (12.0..20.0).contains(&x);
    let cfg = |at_edge: bool| {
        Background::Regions(RegionNoiseConfig {
            cover: HazardCover {
                probability: 1.0,
                at_edge,
                ..Default::default()
            },
            ..Default::default()
        })
    };
    let mut f = NoiseField::new(cfg(true), 9, 3);
    let mut margins = Vec::new();
    for episode in 0..200 {
        f.reset_episode();
        let c = f.draw_cover(spawn, 0.0, pit).expect("probability 1");
        let (lo, hi) = (Vec2::from(c.min), Vec2::from(c.max));
        let side = hi.x - lo.x;
        assert!(
            (1.5..=3.0).contains(&side),
            "episode {episode}: side {side}"
        );
        let centre = 0.5 * (lo + hi);
        assert!(
            pit(centre.x, centre.y),
            "episode {episode}: centre {centre}"
        );
        let d = (centre - spawn).normalize();
        // Where the line from the spawn through the centre meets the pit, and enters the square.
        let edge = (12.0 - spawn.x) / d.x;
        let slab = |s: f32, d: f32, lo: f32, hi: f32| {
            let (a, b) = ((lo - s) / d, (hi - s) / d);
            a.min(b)
        };
        let enter = slab(spawn.x, d.x, lo.x, hi.x).max(slab(spawn.y, d.y, lo.y, hi.y));
        let margin = edge - enter;
        assert!(
            (-0.03..=HazardCover::EDGE_MARGIN + 0.03).contains(&margin),
            "episode {episode}: the cover begins {margin} m before the pit's edge"
        );
        let inside = spawn + (edge + 0.05) * d;
        assert_eq!(
            f.region_at(inside.x, inside.y),
            RegionId::Cover,
            "episode {episode}: the pit's edge lies in the cover"
        );
        margins.push(margin);
    }
    let near = margins.iter().filter(|&&m| m < 0.1).count();
    let far = margins.iter().filter(|&&m| m > 0.2).count();
    assert!(
        near > 20 && far > 20,
        "margins spread over [0, 0.3]: {near} below 0.1, {far} above 0.2"
    );
    // Over safe ground: the same covers as without the setting.
    let (mut f, mut plain) = (
        NoiseField::new(cfg(true), 9, 3),
        NoiseField::new(cfg(false), 9, 3),
    );
    for _ in 0..50 {
        f.reset_episode();
        plain.reset_episode();
        assert_eq!(
            f.draw_cover(spawn, 0.0, |_, _| false),
            plain.draw_cover(spawn, 0.0, |_, _| false)
        );
    }
}

/// A cover that hides its hazard: inside it the scan reads the phantom floor (the spawn's ground)
/// with the cover's noise on top, not the pit; an honest cover over the same pit reads the pit. With
/// `hide = 0.5` about half the covers over a hazard hide it, and a cover over safe ground never does.
#[test]
fn a_hiding_cover_shows_a_phantom_floor_over_the_pit() {
    // Flat ground at 0.2 m with a pit 1 m deep for x in [1, 3].
    let mut grid = flat();
    for iy in 0..grid.ny() {
        for ix in 0..grid.nx() {
            let x = -10.0 + 0.05 * ix as f32;
            let pit = (1.0..3.0).contains(&x);
            grid.set(ix, iy, if pit { -0.8 } else { 0.2 }, !pit);
        }
    }
    let pit = |x: f32, _: f32| (1.0..3.0).contains(&x);
    let cover = |hide: f32| {
        Background::Regions(RegionNoiseConfig {
            cover: HazardCover {
                probability: 1.0,
                hide,
                weights: PresetWeights {
                    nominal: 0.0,
                    offset: 0.0,
                    noisy: 1.0,
                    missing: 0.0,
                },
                intensity_min: 1.0,
                ..Default::default()
            },
            ..Default::default()
        })
    };
    let spawn = Vec2::ZERO;
    // Mean noisy height and count of the points of the cover that lie over the pit.
    let over_pit = |f: &mut NoiseField, c: &NoiseRegion| {
        let mut v = Vec::new();
        for k in 0..4000 {
            let x = c.min[0] + (c.max[0] - c.min[0]) * ((k * 37) % 1000) as f32 / 1000.0;
            let y = c.min[1] + (c.max[1] - c.min[1]) * (k % 997) as f32 / 997.0;
            if pit(x, y)
                && f.region_at(x, y) == RegionId::Cover
                && let Some(z) = f.sample(&grid, x, y)
            {
                v.push(z as f64);
            }
        }
        (mean_std(&v).0, v.len())
    };
    let mut hiding = NoiseField::new(cover(1.0), 4, 1);
    let mut honest = NoiseField::new(cover(0.0), 4, 1);
    for episode in 0..20 {
        for (f, hides) in [(&mut hiding, true), (&mut honest, false)] {
            f.reset_episode();
            let ground = grid.height(spawn.x, spawn.y);
            let c = f.draw_cover(spawn, ground, pit).expect("probability 1");
            if !pit(0.5 * (c.min[0] + c.max[0]), 0.0) {
                continue; // the 64 samples missed the pit (rare)
            }
            assert_eq!(f.cover_floor(), hides.then_some(0.2), "episode {episode}");
            let (mean, n) = over_pit(f, &c);
            assert!(n > 500, "episode {episode}: {n} points over the pit");
            let want = if hides { 0.2 } else { -0.8 };
            assert!(
                (mean - want).abs() < 0.1,
                "episode {episode}, hides {hides}: mean noisy height {mean} over the pit, want {want}"
            );
        }
    }
    // Half the covers over the pit hide it; none over safe ground.
    let mut half = NoiseField::new(cover(0.5), 4, 2);
    let hidden = (0..400)
        .filter(|_| {
            half.reset_episode();
            half.draw_cover(spawn, 0.2, pit);
            half.cover_floor().is_some()
        })
        .count();
    assert!((150..=250).contains(&hidden), "{hidden} of 400 covers hide");
    let mut safe = NoiseField::new(cover(1.0), 4, 2);
    for _ in 0..50 {
        safe.reset_episode();
        assert!(safe.draw_cover(spawn, 0.2, |_, _| false).is_some());
        assert_eq!(safe.cover_floor(), None, "nothing to hide");
    }
    // A reset removes the phantom floor with the cover.
    hiding.reset_episode();
    assert_eq!(hiding.cover_floor(), None);
    // A cover laid by hand over the pit hides it the same way, and a reset removes it too.
    let by_hand = NoiseRegion {
        min: [1.0, -5.0],
        max: [3.0, 5.0],
        config: NoiseConfig::preset(NoisePreset::Noisy),
    };
    hiding.set_cover(by_hand, Some(0.2));
    assert_eq!(
        (hiding.cover(), hiding.cover_floor()),
        (Some(&by_hand), Some(0.2))
    );
    let (mean, n) = over_pit(&mut hiding, &by_hand);
    assert!(
        n > 2000 && (mean - 0.2).abs() < 0.1,
        "{n} points, mean {mean}"
    );
    hiding.reset_episode();
    assert_eq!((hiding.cover(), hiding.cover_floor()), (None, None));
    let mut bad = RegionNoiseConfig::default();
    bad.cover.hide = 1.5;
    assert_eq!(bad.validate().unwrap_err().field(), Some("cover.hide"));
}

#[test]
fn bad_noise_configs_name_the_field() {
    let mut c = RegionNoiseConfig::default();
    c.presets.noisy.outlier_prob = 1.5;
    assert_eq!(
        c.validate().unwrap_err().field(),
        Some("presets.noisy.outlier_prob")
    );
    let mut c = RegionNoiseConfig::default();
    c.presets.missing.missing_prob = -0.1;
    assert_eq!(
        c.validate().unwrap_err().field(),
        Some("presets.missing.missing_prob")
    );
    let c = RegionNoiseConfig {
        region_size_min: 0.0,
        ..Default::default()
    };
    assert_eq!(c.validate().unwrap_err().field(), Some("region_size_min"));
    let c = RegionNoiseConfig {
        persistence_cell: -0.1,
        ..Default::default()
    };
    assert_eq!(c.validate().unwrap_err().field(), Some("persistence_cell"));
    let mut c = covered(0.5);
    c.cover.size_max = 1.0;
    assert_eq!(c.validate().unwrap_err().field(), Some("cover.size_max"));
    let mut c = covered(1.5);
    assert_eq!(c.validate().unwrap_err().field(), Some("cover.probability"));
    c.cover.probability = 0.5;
    c.cover.weights.missing = -1.0;
    assert_eq!(
        c.validate().unwrap_err().field(),
        Some("cover.weights.missing")
    );
    let c = RegionNoiseConfig {
        region_size_min: 3.0,
        region_size_max: 2.0,
        ..Default::default()
    };
    assert_eq!(c.validate().unwrap_err().field(), Some("region_size_max"));
    let c = RegionNoiseConfig {
        intensity_max: 1.2,
        ..Default::default()
    };
    assert_eq!(c.validate().unwrap_err().field(), Some("intensity_max"));
    let c = NoiseConfig {
        z_sigma: -1.0,
        ..NoiseConfig::NONE
    };
    assert_eq!(c.validate().unwrap_err().field(), Some("z_sigma"));
    assert!(RegionNoiseConfig::default().validate().is_ok());

    let err = from_toml_str::<RegionNoiseConfig>("[presets.noisy]\nz_sigmaa = 0.1").unwrap_err();
    assert!(err.to_string().contains("z_sigmaa"), "{err}");
    let err =
        from_toml_str::<RegionNoiseConfig>("[presets.noisy]\nmissing_prob = 2.0").unwrap_err();
    assert_eq!(err.field(), Some("presets.noisy.missing_prob"));
    let c: RegionNoiseConfig =
        from_toml_str("partition = \"voronoi\"\nintensity_max = 0.5\n[weights]\nmissing = 0.0")
            .unwrap();
    assert_eq!(
        (c.partition, c.intensity_max, c.weights.missing),
        (PartitionShape::Voronoi, 0.5, 0.0)
    );
    assert_eq!(c.presets, RegionNoiseConfig::default().presets);
}

/// `cover.safe`: with probability `safe` the cover looks for safe ground rather than a hazard, so a
/// tile with hazards also gets covers over ground a robot may cross; a cover over safe ground never
/// hides anything. `safe = 1`: every cover over safe ground; `safe = 0.5`: about half.
#[test]
fn a_safe_cover_lies_over_safe_ground_even_near_a_hazard() {
    let spawn = Vec2::new(10.0, -3.0);
    // Hazard east of x = 11: most of the 3 m disc around the spawn.
    let east = |x: f32, _: f32| x > 9.5;
    for (safe, lo, hi) in [(1.0, 0, 0), (0.5, 70, 130), (0.0, 200, 200)] {
        let mut cfg = covered(1.0);
        cfg.cover.safe = safe;
        cfg.cover.hide = 1.0;
        let mut f = NoiseField::new(Background::Regions(cfg), 4, 1);
        let mut on_hazard = 0;
        for _ in 0..200 {
            f.reset_episode();
            let c = f.draw_cover(spawn, 0.0, east).expect("probability 1");
            let centre = Vec2::new(0.5 * (c.min[0] + c.max[0]), 0.5 * (c.min[1] + c.max[1]));
            let hazard = east(centre.x, centre.y);
            assert_eq!(
                f.cover_floor().is_some(),
                hazard,
                "only a cover over the hazard hides it"
            );
            on_hazard += usize::from(hazard);
        }
        assert!(
            (lo..=hi).contains(&on_hazard),
            "safe {safe}: {on_hazard} of 200 covers over the hazard"
        );
    }
}
