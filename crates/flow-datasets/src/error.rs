//! The crate's error type.

use std::path::PathBuf;

/// Errors of `flow-datasets`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    #[error(transparent)]
    Events(#[from] dvs_events::Error),
    #[error(transparent)]
    Sim(#[from] dvs_sim::Error),
    #[error("{path}: {reason}")]
    File { path: PathBuf, reason: String },
    /// A name, entry or argument that does not fit the manifest.
    #[error("datasets: {0}")]
    Manifest(String),
}

impl Error {
    pub(crate) fn file(path: &std::path::Path, reason: impl std::fmt::Display) -> Self {
        Error::File {
            path: path.to_path_buf(),
            reason: reason.to_string(),
        }
    }
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
