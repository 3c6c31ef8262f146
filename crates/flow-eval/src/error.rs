//! The crate's error type.

/// Errors of `flow-eval`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    #[error("{what}: shape {got:?}, expected {expected:?}")]
    Shape {
        what: &'static str,
        expected: (usize, usize),
        got: (usize, usize),
    },
    #[error("invalid evaluation input: {0}")]
    Invalid(String),
    #[error(transparent)]
    Events(#[from] dvs_events::Error),
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
