//! The one error type of `wary-sim`: what user input (configs, files) can break.
//!
//! Caller bugs (buffer sizes that do not match, indices out of range) are not errors but panics with a
//! message naming the sizes; see the `# Panics` sections of the functions concerned.

use std::path::PathBuf;

/// Everything in `wary-sim` that can fail on user input.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A config value is out of its valid range; `field` is its dotted path (`terrain.resolution`).
    #[error("invalid config: `{field}` {reason}")]
    InvalidConfig {
        /// Dotted path of the offending field, e.g. `noise.presets.noisy.outlier_prob`.
        field: String,
        /// What is wrong with it, including the value.
        reason: String,
    },
    /// A TOML text could not be parsed (syntax, wrong type, or an unknown field; toml names it).
    #[error("cannot parse {origin}: {source}")]
    Toml {
        /// The file path, or `<string>` for in-memory text.
        origin: String,
        /// The parser's error, which names the line and the field.
        #[source]
        source: toml::de::Error,
    },
    /// A config file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file that could not be read.
        path: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
}

impl SimError {
    /// An [`SimError::InvalidConfig`] for `field` with the given reason.
    pub fn invalid(field: impl Into<String>, reason: impl Into<String>) -> Self {
        SimError::InvalidConfig {
            field: field.into(),
            reason: reason.into(),
        }
    }

    /// The offending field's dotted path, if this is a validation error.
    pub fn field(&self) -> Option<&str> {
        match self {
            SimError::InvalidConfig { field, .. } => Some(field),
            _ => None,
        }
    }
}
