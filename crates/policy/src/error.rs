//! Errors of this crate.

use std::path::PathBuf;

/// What can go wrong building, loading or running a policy.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A config field is out of range; `field` is its dotted path.
    #[error("invalid config `{field}`: {reason}")]
    Config {
        /// Dotted path of the field.
        field: String,
        /// Why it is invalid.
        reason: String,
    },
    /// A checkpoint or config file could not be used.
    #[error("{}: {reason}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// A NaN or infinite observation.
    #[error("non-finite {what} observation of env {env}")]
    NonFinite {
        /// The observation group.
        what: String,
        /// The first env (row) holding it.
        env: usize,
    },
    /// From wary-nn (shapes, checkpoint tensors).
    #[error(transparent)]
    Nn(#[from] wary_nn::Error),
}

/// `Result` with this crate's [`Error`].
pub type Result<T> = std::result::Result<T, Error>;

pub(crate) fn bad(field: &str, reason: impl Into<String>) -> Error {
    Error::Config {
        field: field.into(),
        reason: reason.into(),
    }
}
