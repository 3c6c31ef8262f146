//! The crate's one error type: every failure names the file and where in it.

use std::fmt;
use std::path::PathBuf;

/// Where in a file a problem was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Location {
    /// 1-based line of a text file.
    Line(u64),
    /// Byte offset from the start of a binary file.
    Byte(u64),
    /// 0-based row of a dataset or array (HDF5, npz).
    Row(u64),
    /// 0-based index of an event in a stream or buffer.
    Event(u64),
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Location::Line(n) => write!(f, "line {n}"),
            Location::Byte(n) => write!(f, "byte offset {n}"),
            Location::Row(n) => write!(f, "row {n}"),
            Location::Event(n) => write!(f, "event {n}"),
        }
    }
}

/// Errors of `dvs-events`. Each variant names the file (or `<memory>`) and the place.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}, {at}: cannot parse: {reason}")]
    Parse {
        path: PathBuf,
        at: Location,
        reason: String,
    },
    #[error("{path}, {at}: corrupt or truncated: {reason}")]
    Corrupt {
        path: PathBuf,
        at: Location,
        reason: String,
    },
    #[error("{path}, {at}: event at ({x}, {y}) lies outside the {width} x {height} sensor")]
    OutOfBounds {
        path: PathBuf,
        at: Location,
        x: i64,
        y: i64,
        width: u16,
        height: u16,
    },
    #[error(
        "{path}, {at}: timestamp {t} us is earlier than the previous one ({prev} us); \
         timestamps must not decrease (load with TimeOrder::Sort to sort them)"
    )]
    Unordered {
        path: PathBuf,
        at: Location,
        prev: i64,
        t: i64,
    },
    #[error(
        "{path}, {at}: {what} {t} us lies beyond +-2^60 us (about 36,500 years): a corrupt field, \
         not a time (crate::MAX_TIME_US)"
    )]
    TimeOutOfRange {
        path: PathBuf,
        at: Location,
        what: &'static str,
        t: i64,
    },
    #[error("{path}, {at}: {what} is not a finite number")]
    NonFinite {
        path: PathBuf,
        at: Location,
        what: &'static str,
    },
    #[error("{path}: dataset {dataset} has shape {got:?}, expected {expected}")]
    Shape {
        path: PathBuf,
        dataset: String,
        expected: String,
        got: Vec<usize>,
    },
    #[error("{path}: missing {what}")]
    Missing { path: PathBuf, what: String },
    #[error("{path}: unsupported: {reason}")]
    Unsupported { path: PathBuf, reason: String },
    #[error("{path}: HDF5 error: {reason}")]
    Hdf5 { path: PathBuf, reason: String },
    #[error("{path}: image error: {reason}")]
    Image { path: PathBuf, reason: String },
    #[error("invalid argument: {0}")]
    InvalidArgument(String),
}

/// Result alias of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }
    pub(crate) fn corrupt(
        path: impl Into<PathBuf>,
        at: Location,
        reason: impl Into<String>,
    ) -> Self {
        Error::Corrupt {
            path: path.into(),
            at,
            reason: reason.into(),
        }
    }
    pub(crate) fn parse(path: impl Into<PathBuf>, at: Location, reason: impl Into<String>) -> Self {
        Error::Parse {
            path: path.into(),
            at,
            reason: reason.into(),
        }
    }
}
