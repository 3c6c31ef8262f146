//! The crate's error type.

/// Errors of `stbp-autograd`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    #[error("{op}: shape mismatch, expected {expected}, got {got:?}")]
    ShapeMismatch {
        op: &'static str,
        expected: String,
        got: Vec<usize>,
    },
    /// A value outside the op's domain (a non-positive base, threshold...).
    #[error("{op}: {reason}")]
    Domain { op: &'static str, reason: String },
    #[error("backward from a tensor of shape {0:?}: the loss must be a scalar")]
    NotScalar(Vec<usize>),
    #[error("{0} was recorded in no-grad mode, or on another tape")]
    NotOnTape(String),
    #[error("no parameter `{name}` (known: {known})")]
    UnknownParam { name: String, known: String },
    #[error("{path}: {reason}")]
    Checkpoint {
        path: std::path::PathBuf,
        reason: String,
    },
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
