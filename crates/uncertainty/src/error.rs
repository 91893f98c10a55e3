//! The error type for what a caller's data can break: configurations and non-finite values.

/// Errors of this crate. Shape bugs in the caller's own code are not errors: they panic naming the
/// function and both shapes.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A configuration field holds a value outside its documented range.
    #[error("config field `{field}`: {reason}")]
    Config {
        /// The dotted field name (`log_var.min`, `passes`, ...).
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A TOML configuration could not be parsed.
    #[error("config: {0}")]
    Parse(String),
    /// A training loss or gradient became NaN or infinite.
    #[error("non-finite training state: {0}")]
    NonFinite(String),
    /// Training data that cannot be used (non-finite values, no rows).
    #[error("data: {0}")]
    Data(String),
    /// A checkpoint could not be written or read, or does not fit the estimator it describes.
    #[error("checkpoint: {0}")]
    Checkpoint(#[from] wary_nn::Error),
}

/// `Result` with [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

pub(crate) fn config_err(field: &str, reason: impl Into<String>) -> Error {
    Error::Config {
        field: field.to_string(),
        reason: reason.into(),
    }
}
