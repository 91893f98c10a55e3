//! The error type for what the world can break: files, formats, checkpoints.

use std::path::PathBuf;

/// Errors from checkpoint I/O and from validating loaded data.
///
/// Shape bugs in the caller's own code are not errors: they panic with the op and both shapes.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The file is not a valid safetensors file (truncated, garbage header, ...).
    #[error("{path}: not a valid safetensors file: {reason}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A tensor the model expects is missing from the checkpoint.
    #[error("{path}: tensor `{name}` is missing")]
    MissingTensor {
        /// The file.
        path: PathBuf,
        /// The tensor name.
        name: String,
    },
    /// A tensor has a different shape than the model expects.
    #[error("{path}: tensor `{name}` has shape {found:?}, expected {expected:?}")]
    ShapeMismatch {
        /// The file.
        path: PathBuf,
        /// The tensor name.
        name: String,
        /// Shape the model expects.
        expected: Vec<usize>,
        /// Shape found in the file.
        found: Vec<usize>,
    },
    /// A tensor has a dtype the reader does not know.
    #[error(
        "{path}: tensor `{name}` has dtype {found}, expected F32, F16, BF16 or I8 (with `.qscale`)"
    )]
    DtypeMismatch {
        /// The file.
        path: PathBuf,
        /// The tensor name.
        name: String,
        /// Dtype found in the file.
        found: String,
    },
    /// The checkpoint holds tensors the model does not know.
    #[error("{path}: unexpected tensor `{name}` (not a parameter of this model)")]
    UnexpectedTensor {
        /// The file.
        path: PathBuf,
        /// The tensor name.
        name: String,
    },
    /// A metadata entry is missing or malformed.
    #[error("{path}: metadata `{key}`: {reason}")]
    Metadata {
        /// The file.
        path: PathBuf,
        /// The metadata key.
        key: String,
        /// What is wrong.
        reason: String,
    },
    /// A gradient or value is NaN or infinite.
    #[error("non-finite value in `{name}` at element {index}: {value}")]
    NonFinite {
        /// Name of the tensor (parameter name for gradients).
        name: String,
        /// Flat index of the first offending element.
        index: usize,
        /// The offending value.
        value: f32,
    },
}

/// `Result` with [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
