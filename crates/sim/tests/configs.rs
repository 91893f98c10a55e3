//! Contract: the TOML presets shipped under `configs/sim/` parse, validate, and equal the `Default`s
//! they document.

use wary_sim::config::from_toml_str;
use wary_sim::noise::RegionNoiseConfig;
use wary_sim::terrain::TerrainConfig;

#[test]
fn shipped_terrain_config_is_the_default() {
    let cfg: TerrainConfig =
        from_toml_str(include_str!("../../../configs/sim/terrain.toml")).unwrap();
    assert_eq!(cfg, TerrainConfig::default());
}

#[test]
fn shipped_noise_config_is_the_default() {
    let cfg: RegionNoiseConfig =
        from_toml_str(include_str!("../../../configs/sim/noise_regions.toml")).unwrap();
    let d = RegionNoiseConfig::default();
    // The weights are written with 8 digits.
    assert!((cfg.weights.offset - d.weights.offset).abs() < 1e-7);
    assert_eq!(cfg.presets, d.presets);
    assert_eq!(
        RegionNoiseConfig {
            weights: d.weights,
            ..cfg
        },
        d,
        "everything but the rounded weights is exact"
    );
}

#[test]
fn an_empty_file_is_the_default() {
    assert_eq!(
        from_toml_str::<TerrainConfig>("").unwrap(),
        TerrainConfig::default()
    );
    assert_eq!(
        from_toml_str::<RegionNoiseConfig>("").unwrap(),
        RegionNoiseConfig::default()
    );
}
