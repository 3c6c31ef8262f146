//! # adaptive-slice
//!
//! Streaming slicers of event streams: push chunks of events, receive the slices they
//! complete (index and time ranges into the stream), flush at the end. Slices tile the
//! stream: every event is in exactly one slice, in order. Memory is bounded by the
//! longest slice, whatever the stream's length.
//!
//! - [`AtTimes`]: slices between given times, such as the frame timestamps;
//! - [`ConstantTime`], [`ConstantCount`], [`AreaEventNumber`] (Liu & Delbruck; a slice
//!   ends when any 32 x 32 block reaches `k` events): the baselines;
//! - [`Atsltd`]: a confidence interval on frame entropy, fixed once (after Chen et al. 2019);
//! - [`Adaptive`]: the slicing paper (Zhang et al. 2022): Algorithm 1 (reference frame by
//!   local plane fits and past-event removal, eq. 7-9), Algorithm 3 (DCT hash similarity,
//!   eq. 10-12, kept up to date per event) and Algorithm 2 (confidence interval, eq. 13-16);
//! - [`Motion`] (ours): slices as long as the median edge takes to move a set number of
//!   pixels, read from Algorithm 1's plane fits, where the paper's similarity signal does
//!   not follow the motion;
//! - [`Method`] and [`SlicerOptions`]: every slicer by name, with the command line's
//!   defaults;
//! - [`quality`]: the paper's entropy-difference metric against APS frames, and
//!   precision / recall / F1 against a simulator's edge map.
//!
//! ```
//! use adaptive_slice::{ConstantCount, Slicer};
//! let ev = dvs_events::synthetic::moving_bars(dvs_events::Resolution::new(64, 48), 100_000, 0.0, 40_000, 1).events;
//! let mut s = ConstantCount::new(500).unwrap();
//! let mut out = Vec::new();
//! s.push(ev.as_slice(), &mut out).unwrap();
//! s.flush(&mut out).unwrap();
//! assert_eq!(out.iter().map(|s| s.len()).sum::<usize>(), ev.len());
//! ```

mod adaptive;
mod basic;
pub mod dct;
mod error;
mod motion;
mod named;
pub mod quality;

pub use adaptive::{Adaptive, AdaptiveConfig, Atsltd, AtsltdConfig, ZValue};
pub use basic::{AreaEventNumber, AtTimes, ConstantCount, ConstantTime};
pub use error::{Error, Result};
pub use motion::{Motion, MotionConfig};
pub use named::{Method, SlicerOptions};

use dvs_events::EventSlice;

/// A slice: events `start..end` of the stream (global indices) and its time range
/// `[t0, t1)` in microseconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Slice {
    pub start: usize,
    pub end: usize,
    pub t0: i64,
    pub t1: i64,
}

impl Slice {
    pub fn len(&self) -> usize {
        self.end - self.start
    }
    pub fn is_empty(&self) -> bool {
        self.end == self.start
    }
    pub fn duration_us(&self) -> i64 {
        self.t1 - self.t0
    }
}

/// A streaming slicer.
pub trait Slicer {
    /// Feeds the next events of the stream (in time order, continuing the previous chunk)
    /// and appends the slices they complete to `out`.
    fn push(&mut self, events: EventSlice<'_>, out: &mut Vec<Slice>) -> Result<()>;
    /// Ends the stream: appends the last, unfinished slice if it holds events.
    fn flush(&mut self, out: &mut Vec<Slice>) -> Result<()>;
    /// The method's name as the CLI and tables print it.
    fn name(&self) -> &'static str;
}

/// Slices a whole buffer in one call.
pub fn slice_all(slicer: &mut dyn Slicer, events: EventSlice<'_>) -> Result<Vec<Slice>> {
    let mut out = Vec::new();
    slicer.push(events, &mut out)?;
    slicer.flush(&mut out)?;
    Ok(out)
}

/// The slice being accumulated: its first event's index, its event count and its start
/// time.
#[derive(Debug, Clone, Default)]
pub(crate) struct Open {
    pub start: usize,
    pub n: usize,
    pub t0: i64,
}

impl Open {
    /// Ends the slice at `t1`; the next one starts there, after its last event.
    pub fn close(&mut self, t1: i64) -> Slice {
        let s = Slice {
            start: self.start,
            end: self.start + self.n,
            t0: self.t0,
            t1,
        };
        *self = Open {
            start: s.end,
            n: 0,
            t0: t1,
        };
        s
    }
}

/// Tracks stream position and time order for a slicer.
#[derive(Debug, Clone, Default)]
pub(crate) struct Cursor {
    pub seen: usize,
    pub last_t: Option<i64>,
}

impl Cursor {
    /// Checks time order and range and that `(x, y)` is on a sensor of `res`.
    #[inline]
    pub fn check_event(
        &mut self,
        t: i64,
        x: u16,
        y: u16,
        res: dvs_events::Resolution,
    ) -> Result<()> {
        self.check(t)?;
        if x >= res.width || y >= res.height {
            return Err(Error::OutOfBounds {
                index: self.seen,
                x,
                y,
                width: res.width,
                height: res.height,
            });
        }
        Ok(())
    }

    #[inline]
    pub fn check(&mut self, t: i64) -> Result<()> {
        // Within the range, `t_s + k * step` and `t - t_s` cannot overflow: a time near
        // i64::MAX made them wrap and the slicers loop forever.
        if t.unsigned_abs() > dvs_events::MAX_TIME_US as u64 {
            return Err(Error::TimeOutOfRange {
                index: self.seen,
                t,
            });
        }
        if let Some(p) = self.last_t
            && t < p
        {
            return Err(Error::Unordered {
                index: self.seen,
                prev: p,
                t,
            });
        }
        self.last_t = Some(t);
        Ok(())
    }
}
