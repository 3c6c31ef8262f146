//! What flow-net's long calls report as they go (training epochs, evaluations, suite
//! simulation), through a callback the caller chooses: the library draws nothing, the
//! `spikeflow` binary draws bars, `cargo xtask` prints lines, tests stay quiet.

/// A sink for progress: a task of known length, its position with a status, and lines
/// worth reading (an epoch's summary). Every method does nothing by default.
pub trait Progress: Sync {
    /// A task named `what` of `len` steps begins.
    fn begin(&self, _what: &str, _len: u64) {}
    /// The task is at `pos` of its steps; `status` says how it goes.
    fn at(&self, _pos: u64, _status: &str) {}
    /// The task is done.
    fn end(&self) {}
    /// A line for the user.
    fn note(&self, _line: &str) {}
}

/// Reports nothing.
#[derive(Debug, Clone, Copy, Default)]
pub struct Quiet;

impl Progress for Quiet {}

/// Writes each note to standard error, and nothing else.
#[derive(Debug, Clone, Copy, Default)]
pub struct Lines;

impl Progress for Lines {
    fn note(&self, line: &str) {
        eprintln!("{line}");
    }
}
