//! The crate's error type.

/// Errors of `adaptive-slice`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    #[error(
        "event {index}: timestamp {t} us is earlier than the previous one ({prev} us); slicers need time order"
    )]
    Unordered { index: usize, prev: i64, t: i64 },
    #[error(
        "event {index}: timestamp {t} us lies beyond +-2^60 us (dvs_events::MAX_TIME_US); slicers refuse it"
    )]
    TimeOutOfRange { index: usize, t: i64 },
    #[error("event {index} at ({x}, {y}) lies outside the {width} x {height} sensor")]
    OutOfBounds {
        index: usize,
        x: u16,
        y: u16,
        width: u16,
        height: u16,
    },
    #[error("invalid slicer configuration: {0}")]
    Config(String),
    #[error(transparent)]
    Events(#[from] dvs_events::Error),
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
