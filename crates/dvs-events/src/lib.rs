//! # dvs-events
//!
//! Event-camera data for spikeflow: address events (`t` in µs, `x`, `y`, polarity) in
//! struct-of-arrays buffers with borrowed slices, gray frames, IMU samples and dense
//! flow fields; streaming readers and writers for the RPG Event Camera Dataset text
//! layout, AEDAT 4, Prophesee RAW (EVT 2.0, EVT 3.0) and DAT, and (feature `hdf5`) MVSEC; and the event representations the papers use.
//! Readers refuse what no camera writes: timestamps beyond ±2^60 µs ([`MAX_TIME_US`]),
//! sensor sides above 8192 px ([`Resolution::MAX_SIDE`]), AEDAT packets larger than the
//! file or decompressing past 64 MiB, and `.npy` shapes larger than their zip entry.

pub mod aedat;
mod atomic;
mod buffer;
mod error;
pub mod gt_npz;
#[cfg(feature = "hdf5")]
pub mod mvsec;
mod npy_guard;
pub mod npz_rec;
pub mod png;
pub mod prophesee;
mod recording;
pub mod repr;
pub mod rpg;
pub mod synthetic;
mod text;
mod types;

pub use atomic::{AtomicDir, AtomicFile, Overwrite, stale_temps, temp_sibling, write_file};
pub use buffer::{DEFAULT_CHUNK, EventBuffer, EventSlice, EventSource, MAX_TIME_US, TimeOrder};
pub use error::{Error, Location, Result};
pub use ndarray;
pub use recording::{
    Format, OpenOptions, Recording, RecordingInfo, detect, ground_truth_path, inspect, open_events,
    read_ground_truth,
};
pub use types::{Event, FlowField, Frame, ImuSample, Polarity, Resolution};
