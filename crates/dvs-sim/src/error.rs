//! The crate's error type.

/// Errors of `dvs-sim`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    #[error("scene: {0}")]
    Scene(String),
    #[error("scene TOML: {0}")]
    Toml(String),
    #[error("unknown preset `{name}` (known: {known})")]
    UnknownPreset { name: String, known: String },
    #[error("sensor configuration: {0}")]
    Config(String),
    #[error(transparent)]
    Events(#[from] dvs_events::Error),
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
