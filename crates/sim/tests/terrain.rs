//! Contract: every generator is a seeded function of the difficulty with the documented geometry (slope
//! angle, step height and tread, obstacle heights, voids ≥ 1 m deep and walls ≥ 0.5 m high flagged
//! non-traversable, growing with d), every tile keeps a flat traversable spawn platform, and the
//! curriculum map is bit-identical for a seed whatever the thread count.

use glam::Vec2;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use wary_sim::config::{Validate, from_toml_str};
use wary_sim::terrain::generators::{PLATFORM, STAIR_WIDTH, VOID_DEPTH};
use wary_sim::terrain::{
    HeightGrid, TerrainConfig, TerrainKind, TerrainMap, TerrainProportions, fingerprint,
};

const RES: f32 = 0.05;

fn tile(kind: TerrainKind, d: f32, seed: u64) -> HeightGrid {
    let mut t = HeightGrid::flat(Vec2::ZERO, RES, 160, 160);
    kind.generate(&mut t, d, &mut ChaCha8Rng::seed_from_u64(seed));
    t
}

fn non_traversable_fraction(t: &HeightGrid) -> f32 {
    t.traversable().iter().filter(|&&x| !x).count() as f32 / t.traversable().len() as f32
}

#[test]
fn every_kind_keeps_a_flat_traversable_platform_and_is_seeded() {
    for kind in TerrainKind::ALL {
        for d in [0.0, 0.5, 1.0] {
            let t = tile(kind, d, 3);
            // The central 2.8 m square (inside the 3 m platform) is flat and walkable, except for rough
            // slopes whose roughness covers the platform too. Slopes and stairs have it at their summit
            // or bottom; every other kind at 0.
            let centre = t.sample(80, 80);
            if !matches!(
                kind,
                TerrainKind::SlopeUp
                    | TerrainKind::SlopeDown
                    | TerrainKind::RoughSlope
                    | TerrainKind::StairsUp
                    | TerrainKind::StairsDown
            ) {
                assert_eq!(centre, 0.0, "{kind:?} d={d}");
            }
            for iy in 0..t.ny() {
                for ix in 0..t.nx() {
                    let p = Vec2::new(ix as f32, iy as f32) * RES - Vec2::splat(4.0);
                    if p.abs().max_element() < 0.5 * PLATFORM - 0.1 {
                        assert!(
                            t.traversable()[t.index(ix, iy)],
                            "{kind:?} d={d} platform flag"
                        );
                        let h = t.sample(ix, iy) - centre;
                        let tol = if kind == TerrainKind::RoughSlope {
                            0.1 + 1e-6
                        } else {
                            0.0
                        };
                        assert!(h.abs() <= tol, "{kind:?} d={d} platform height {h}");
                    }
                }
            }
            assert_eq!(t, tile(kind, d, 3), "{kind:?} is not deterministic");
        }
    }
    // Random kinds differ between seeds.
    for kind in [
        TerrainKind::Discrete,
        TerrainKind::Pits,
        TerrainKind::Walls,
        TerrainKind::RoughSlope,
    ] {
        assert_ne!(
            tile(kind, 0.5, 1),
            tile(kind, 0.5, 2),
            "{kind:?} ignores the seed"
        );
    }
}

#[test]
fn slopes_reach_the_configured_angle() {
    for (d, up) in [(1.0, true), (1.0, false), (0.5, true)] {
        let kind = if up {
            TerrainKind::SlopeUp
        } else {
            TerrainKind::SlopeDown
        };
        let t = tile(kind, d, 0);
        // Gradient along the x axis through the centre, away from the platform.
        let row = 80;
        let g = (t.sample(10, row) - t.sample(30, row)) / (20.0 * RES);
        let want = (0.4 * d).tan();
        assert!(
            (g.abs() - want).abs() < 1e-3,
            "d={d}: gradient {g}, want ±{want}"
        );
        // Up: the centre is below the edge; down: above.
        let (centre, edge) = (t.sample(80, 80), t.sample(0, 80));
        assert_eq!(edge, 0.0);
        assert!(
            if up { centre < -0.5 } else { centre > 0.5 },
            "d={d} up={up}: centre {centre}"
        );
    }
    assert!(
        tile(TerrainKind::SlopeUp, 0.0, 0)
            .heights()
            .iter()
            .all(|&h| h == 0.0)
    );
}

#[test]
fn stairs_have_the_configured_step_and_tread() {
    for d in [0.0, 0.6, 1.0] {
        for up in [true, false] {
            let kind = if up {
                TerrainKind::StairsUp
            } else {
                TerrainKind::StairsDown
            };
            let t = tile(kind, d, 0);
            let profile: Vec<f32> = (0..80).map(|ix| t.sample(ix, 80)).collect();
            let step = 0.05 + 0.18 * d;
            let mut edges = vec![];
            for ix in 1..profile.len() {
                let dz = profile[ix] - profile[ix - 1];
                if dz != 0.0 {
                    assert!(
                        (dz.abs() - step).abs() < 1e-5,
                        "d={d}: step {dz}, want {step}"
                    );
                    assert_eq!(dz < 0.0, up, "d={d} up={up}: wrong direction");
                    edges.push(ix);
                }
            }
            // (4 − 1.5) / 0.31 = 8 steps between the edge and the platform.
            assert_eq!(edges.len(), 8, "d={d}: {edges:?}");
            for w in edges.windows(2) {
                let tread = (w[1] - w[0]) as f32 * RES;
                assert!((tread - STAIR_WIDTH).abs() <= RES, "tread {tread}");
            }
        }
    }
}

#[test]
fn discrete_obstacles_take_the_four_heights() {
    for d in [0.0, 1.0] {
        let t = tile(TerrainKind::Discrete, d, 5);
        let h = 0.05 + 0.2 * d;
        let allowed = [0.0, -h, -0.5 * h, 0.5 * h, h];
        let mut seen = [false; 5];
        for &z in t.heights() {
            let k = allowed.iter().position(|&a| (a - z).abs() < 1e-6);
            seen[k.unwrap_or_else(|| panic!("height {z} not in {allowed:?}"))] = true;
        }
        assert!(
            seen.iter().all(|&s| s),
            "d={d}: not every height used: {seen:?}"
        );
        assert_eq!(non_traversable_fraction(&t), 0.0);
    }
}

#[test]
fn rough_slope_noise_stays_within_five_centimetres() {
    let t = tile(TerrainKind::RoughSlope, 0.0, 9);
    let (lo, hi) = t.height_range();
    assert!(lo >= -0.05 - 1e-6 && hi <= 0.05 + 1e-6, "range {lo}..{hi}");
    assert!(hi - lo > 0.06, "too little roughness: {lo}..{hi}");
}

#[test]
fn pits_are_deep_non_traversable_and_grow_with_difficulty() {
    let mut last = 0.0;
    for d in [0.0, 0.5, 1.0] {
        let t = tile(TerrainKind::Pits, d, 11);
        let frac = non_traversable_fraction(&t);
        for (&z, &ok) in t.heights().iter().zip(t.traversable()) {
            if ok {
                assert_eq!(z, 0.0);
            } else {
                assert!(z <= -1.0 && z >= -1.0 - d - 1e-6, "pit depth {z} at d={d}");
            }
        }
        assert!(
            frac > last,
            "d={d}: non-traversable fraction {frac} did not grow from {last}"
        );
        last = frac;
    }
    assert!(last > 0.2, "pits at d=1 cover only {last}");
}

#[test]
fn walls_are_high_non_traversable_and_grow_with_difficulty() {
    let mut last = 0.0;
    for d in [0.0, 0.5, 1.0] {
        let t = tile(TerrainKind::Walls, d, 13);
        let frac = non_traversable_fraction(&t);
        for (&z, &ok) in t.heights().iter().zip(t.traversable()) {
            if !ok {
                assert!(
                    (0.5..=0.5 + 0.5 * d + 1e-6).contains(&z),
                    "wall height {z} at d={d}"
                );
            }
        }
        assert!(frac > last, "d={d}: {frac} did not grow from {last}");
        last = frac;
    }
}

#[test]
fn stones_and_gaps_are_voids_that_grow_with_difficulty() {
    let stones: Vec<f32> = [0.0, 0.5, 1.0]
        .iter()
        .map(|&d| non_traversable_fraction(&tile(TerrainKind::SteppingStones, d, 2)))
        .collect();
    assert!(
        stones[0] > 0.0 && stones[0] < stones[1] && stones[1] < stones[2],
        "{stones:?}"
    );
    let gaps: Vec<f32> = [0.0, 0.5, 1.0]
        .iter()
        .map(|&d| non_traversable_fraction(&tile(TerrainKind::Gaps, d, 0)))
        .collect();
    assert_eq!(gaps[0], 0.0);
    // A ring of width 1 m around a 3 m platform: 5² − 3² = 16 m² of the 64 m² tile.
    assert!((gaps[2] - 16.0 / 64.0).abs() < 0.01, "{gaps:?}");
    for kind in [TerrainKind::SteppingStones, TerrainKind::Gaps] {
        let t = tile(kind, 1.0, 0);
        for (&z, &ok) in t.heights().iter().zip(t.traversable()) {
            assert_eq!(ok, z == 0.0, "{kind:?}");
            assert!(ok || z == -VOID_DEPTH);
        }
    }
}

fn small_config() -> TerrainConfig {
    TerrainConfig {
        levels: 3,
        columns: 11,
        border: 1.0,
        proportions: TerrainProportions::uniform(),
        ..TerrainConfig::default()
    }
}

#[test]
fn map_layout_kinds_levels_and_spawn_points() {
    let cfg = small_config();
    let map = TerrainMap::generate(&cfg, 0).unwrap();
    let g = map.grid();
    assert_eq!((g.nx(), g.ny()), (2 * 20 + 3 * 160, 2 * 20 + 11 * 160));
    assert_eq!(g.origin(), Vec2::splat(-1.0));
    assert_eq!(map.column_kinds(), &TerrainKind::ALL);
    for level in 0..3 {
        for column in 0..11 {
            let c = map.tile_centre(level, column);
            assert_eq!(map.tile_at(c.x, c.y), Some((level, column)));
            // Spawn points are walkable and, but for the pyramids, at height 0.
            assert!(g.is_traversable(c.x, c.y));
            if !matches!(
                map.column_kinds()[column],
                TerrainKind::SlopeUp
                    | TerrainKind::SlopeDown
                    | TerrainKind::RoughSlope
                    | TerrainKind::StairsUp
                    | TerrainKind::StairsDown
            ) {
                assert_eq!(g.height(c.x, c.y), 0.0);
            }
        }
    }
    assert_eq!(map.tile_at(-0.5, 3.0), None);
    // Border samples are flat.
    assert!((0..g.ny()).all(|iy| g.sample(0, iy) == 0.0 && g.sample(g.nx() - 1, iy) == 0.0));
    // The tile at level 2 (d = 1) of the stairs column equals a freshly generated d = 1 stairs tile.
    let col = TerrainKind::ALL
        .iter()
        .position(|&k| k == TerrainKind::StairsUp)
        .unwrap();
    let t = tile(TerrainKind::StairsUp, 1.0, 0);
    for iy in (0..160).step_by(7) {
        for ix in (0..160).step_by(7) {
            assert_eq!(
                g.sample(20 + 2 * 160 + ix, 20 + col * 160 + iy),
                t.sample(ix, iy)
            );
        }
    }
}

#[test]
fn proportions_decide_the_columns() {
    let p = TerrainProportions {
        stairs_up: 3.0,
        ..TerrainProportions::only(TerrainKind::Pits)
    };
    let kinds: Vec<TerrainKind> = (0..8).map(|c| p.kind_for_column(c, 8)).collect();
    assert_eq!(
        kinds
            .iter()
            .filter(|&&k| k == TerrainKind::StairsUp)
            .count(),
        6
    );
    assert_eq!(kinds.iter().filter(|&&k| k == TerrainKind::Pits).count(), 2);
    let only = TerrainProportions::only(TerrainKind::Walls);
    assert!((0..5).all(|c| only.kind_for_column(c, 5) == TerrainKind::Walls));
}

#[test]
fn map_is_bit_identical_for_any_thread_count() {
    let cfg = TerrainConfig {
        levels: 2,
        columns: 4,
        ..small_config()
    };
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let two = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let a = one.install(|| TerrainMap::generate(&cfg, 42).unwrap());
    let b = two.install(|| TerrainMap::generate(&cfg, 42).unwrap());
    assert_eq!(a.grid(), b.grid());
    let c = TerrainMap::generate(&cfg, 43).unwrap();
    assert_ne!(fingerprint(a.grid()), fingerprint(c.grid()));
}

/// Value stability: freezes the seed-0 map so any change to a generator, the RNG streams or the
/// layout is noticed (x86_64 Linux; `tan`/`cos` come from the platform libm). If you change the terrain
/// on purpose, update the constant and say so in the commit.
#[test]
fn seed_0_map_fingerprint_is_frozen() {
    let map = TerrainMap::generate(&small_config(), 0).unwrap();
    assert_eq!(
        fingerprint(map.grid()),
        7_339_253_324_964_455_614,
        "seed-0 terrain changed"
    );
}

#[test]
fn bad_configs_name_the_field() {
    let cases: [(TerrainConfig, &str); 6] = [
        (
            TerrainConfig {
                resolution: -0.05,
                ..Default::default()
            },
            "resolution",
        ),
        (
            TerrainConfig {
                resolution: f32::NAN,
                ..Default::default()
            },
            "resolution",
        ),
        (
            TerrainConfig {
                levels: 0,
                ..Default::default()
            },
            "levels",
        ),
        (
            TerrainConfig {
                columns: 0,
                ..Default::default()
            },
            "columns",
        ),
        (
            TerrainConfig {
                tile_size: 8.01,
                ..Default::default()
            },
            "tile_size",
        ),
        (
            TerrainConfig {
                proportions: TerrainProportions {
                    pits: -1.0,
                    ..Default::default()
                },
                ..Default::default()
            },
            "proportions.pits",
        ),
    ];
    for (cfg, field) in cases {
        let err = cfg.validate().unwrap_err();
        assert_eq!(err.field(), Some(field), "{err}");
        assert!(err.to_string().contains(field));
        assert!(TerrainMap::generate(&cfg, 0).is_err());
    }
    assert!(TerrainConfig::default().validate().is_ok());
    let err = from_toml_str::<TerrainConfig>("resolutoin = 0.1").unwrap_err();
    assert!(err.to_string().contains("resolutoin"), "{err}");
    let err = from_toml_str::<TerrainConfig>("[proportions]\npitts = 1.0").unwrap_err();
    assert!(err.to_string().contains("pitts"), "{err}");
    let cfg: TerrainConfig = from_toml_str("levels = 4\n[proportions]\nwalls = 2.0").unwrap();
    assert_eq!(
        (cfg.levels, cfg.proportions.walls, cfg.resolution),
        (4, 2.0, 0.05)
    );
}
