//! Loading and validating the crate's serde configs.
//!
//! Every config struct is `#[serde(default, deny_unknown_fields)]`: a TOML file names only what it changes,
//! and a misspelt field is an error naming it. [`Validate::validate`] then checks ranges and returns
//! [`SimError::InvalidConfig`] with the field's dotted path.
//!
//! ```
//! use wary_sim::config::from_toml_str;
//! use wary_sim::terrain::TerrainConfig;
//!
//! let cfg: TerrainConfig = from_toml_str("resolution = 0.1\nlevels = 4").unwrap();
//! assert_eq!(cfg.levels, 4);
//! let err = from_toml_str::<TerrainConfig>("resolution = -0.1").unwrap_err();
//! assert_eq!(err.field(), Some("resolution"));
//! ```

use std::path::Path;

use serde::de::DeserializeOwned;

use crate::SimError;

/// Range checks of a config, run after parsing.
pub trait Validate {
    /// `Ok` if every field is in range, else the first offending field (dotted path) and why.
    fn validate(&self) -> Result<(), SimError>;
}

/// Parse a config from TOML text and validate it.
pub fn from_toml_str<T: DeserializeOwned + Validate>(text: &str) -> Result<T, SimError> {
    parse(text, "<string>")
}

/// Read, parse and validate a TOML config file; errors name the path and the field.
pub fn from_toml_file<T: DeserializeOwned + Validate>(path: &Path) -> Result<T, SimError> {
    let text = std::fs::read_to_string(path).map_err(|source| SimError::Io {
        path: path.to_owned(),
        source,
    })?;
    parse(&text, &path.display().to_string())
}

fn parse<T: DeserializeOwned + Validate>(text: &str, origin: &str) -> Result<T, SimError> {
    let value: T = toml::from_str(text).map_err(|source| SimError::Toml {
        origin: origin.to_owned(),
        source,
    })?;
    value.validate()?;
    Ok(value)
}

/// `Err` naming `field` unless `value` is finite and `> 0`.
pub(crate) fn positive(field: &str, value: f32) -> Result<(), SimError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(SimError::invalid(
            field,
            format!("must be finite and > 0, got {value}"),
        ))
    }
}

/// `Err` naming `field` unless `value` is finite and `>= 0`.
pub(crate) fn non_negative(field: &str, value: f32) -> Result<(), SimError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(SimError::invalid(
            field,
            format!("must be finite and >= 0, got {value}"),
        ))
    }
}

/// `Err` naming `field` unless `value` is a probability in `[0, 1]`.
pub(crate) fn probability(field: &str, value: f32) -> Result<(), SimError> {
    if (0.0..=1.0).contains(&value) {
        Ok(())
    } else {
        Err(SimError::invalid(
            field,
            format!("must be a probability in [0, 1], got {value}"),
        ))
    }
}

/// `Err` naming `field` unless `value` is finite.
pub(crate) fn finite(field: &str, value: f32) -> Result<(), SimError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(SimError::invalid(
            field,
            format!("must be finite, got {value}"),
        ))
    }
}
