//! # flow-net
//!
//! The SNN paper's optical-flow network (Zhang et al. 2023, sections 2.1-2.5 and 3.1):
//!
//! - [`config`]: widths, kernel, neuron (eq. 8-9, V_th = 0.75) and surrogate (eq. 16)
//!   settings, presets `paper` (256 x 256) and `small`;
//! - [`model`]: four spiking encoder layers (1, 1/2, 1/4, 1/8), four spiking decoder
//!   layers back up with skips, an integrating 2-channel flow head; no biases. The same
//!   structure with leaky ReLU is the non-spiking twin;
//! - [`topology`]: the wiring both engines interpret, layers and weights by name;
//! - [`event`]: event-driven inference (spike scattering) that agrees with the dense path;
//! - [`data`]: samples of (slices' spike tensors, the bracketing gray frames, GT) from any
//!   recording, sliced adaptively (slicing paper) or at constant time;
//! - [`train`]: self-supervised training, eq. (10)-(13), with Adam, augmentation,
//!   validation, checkpoints and exact resume;
//! - [`parallel`]: data-parallel training, the shards of every batch spread over
//!   processes (MPI in `spikeflow train`), the same weights on any number of them;
//! - [`eval`]: AEE / outliers / n-px accuracy (Table 1) and the energy analysis (Table 2);
//! - [`stream`]: inference over a stream of events in bounded memory, any slicer, FWL and
//!   RSAT per slice;
//! - [`shipped`]: the shipped checkpoints, compiled in;
//! - [`datasets`]: datasets.toml (the repository's or a user's) and recordings by path;
//! - [`progress`]: the callback long calls report through (the binaries draw it).

pub mod config;
pub mod data;
pub mod datasets;
mod error;
pub mod eval;
pub mod event;
pub mod model;
pub mod parallel;
pub mod shipped;
pub mod stream;
pub mod topology;
pub mod train;

pub use flow_datasets::progress;

pub use config::{Activation, Kind, NetConfig, Neurons, Spiking, Twin, TwinActivation};
pub use error::{Error, Result};
pub use event::EventNet;
pub use model::FlowNet;

/// Writes `bytes` to `path` atomically (temp file + rename).
pub(crate) fn write_bytes(path: &std::path::Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write;
    Ok(dvs_events::write_file(path, |w| w.write_all(bytes))?)
}
