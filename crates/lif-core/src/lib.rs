//! # lif-core
//!
//! Leaky integrate-and-fire neurons for spikeflow's network (SNN paper sections 2.2 and
//! 2.5): parameters, the paper's eq. (8)-(9) dynamics and the STBP code's hard reset (and
//! a soft reset, and signed neurons for ANN-to-SNN conversion, with an optional cap on
//! their count), the rectangular surrogate of eq. (16) and a fast sigmoid, per-layer spike
//! statistics for the energy analysis, and event-driven kernels whose cost follows the
//! number of spikes (of either sign).
//!
//! ```
//! use lif_core::{Lif, Reset};
//! let lif = Lif { reset: Reset::Hard, ..Lif::default() };
//! let (u, o) = lif.run(&[0.6, 0.6, 0.6], 1);
//! assert_eq!(o, vec![0.0, 1.0, 0.0]); // 0.6, then 0.5 * 0.6 + 0.6 = 0.9 > 0.75
//! assert!((u[2] - 0.6).abs() < 1e-6); // reset to 0, then the input
//! ```

pub mod conv;
mod error;
mod neuron;
pub mod stats;

pub use error::{Error, Result};
pub use neuron::{Carry, HardCarry, Lif, PaperCarry, Reset, SoftCarry, Surrogate};
