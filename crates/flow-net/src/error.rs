//! The crate's error type.

use std::path::PathBuf;

/// Errors of `flow-net`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    #[error(transparent)]
    Autograd(#[from] stbp_autograd::Error),
    #[error(transparent)]
    Events(#[from] dvs_events::Error),
    #[error(transparent)]
    Slice(#[from] adaptive_slice::Error),
    #[error(transparent)]
    Sim(#[from] dvs_sim::Error),
    #[error(transparent)]
    Datasets(#[from] flow_datasets::Error),
    #[error(transparent)]
    Eval(#[from] flow_eval::Error),
    #[error(transparent)]
    Lif(#[from] lif_core::Error),
    #[error("{path}: {reason}")]
    File { path: PathBuf, reason: String },
    #[error("configuration: {0}")]
    Config(String),
    #[error("data: {0}")]
    Data(String),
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
