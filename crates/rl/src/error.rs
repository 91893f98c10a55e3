//! The error type of wary-rl: configs, checkpoints, run directories and non-finite training state.

use std::path::PathBuf;

/// What the world can break while training: files, configs, checkpoints, and numerics that went
/// non-finite beyond what the guards may skip.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A config field has an invalid value.
    #[error("invalid config field `{field}`: {reason}")]
    Config {
        /// The field, dotted for nested structs (`ppo.clip_param`).
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// A config file could not be parsed.
    #[error("{path}: {reason}")]
    ConfigParse {
        /// The file.
        path: PathBuf,
        /// The parser's message.
        reason: String,
    },
    /// A file or directory operation failed.
    #[error("{path}: {source}")]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A checkpoint could not be read or does not fit the model (from wary-nn).
    #[error(transparent)]
    Nn(#[from] wary_nn::Error),
    /// A checkpoint is readable but its run state is missing or inconsistent.
    #[error("{path}: {reason}")]
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// No checkpoint in the run directory could be loaded.
    #[error("{dir}: no loadable checkpoint ({tried} tried; last error: {last})")]
    NoCheckpoint {
        /// The run directory.
        dir: PathBuf,
        /// How many checkpoint files were tried.
        tried: usize,
        /// The error of the last one tried (or "none found").
        last: String,
    },
    /// Training cannot continue: non-finite values persisted past the guards.
    #[error("non-finite training state: {what}")]
    NonFinite {
        /// What went non-finite, and where.
        what: String,
    },
}

/// `Result` with [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

pub(crate) fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> Error {
    let path = path.into();
    move |source| Error::Io { path, source }
}
