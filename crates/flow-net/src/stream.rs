//! Inference over a stream of events in bounded memory, for recordings of any length and
//! cameras that give events only: sensor events go in chunk by chunk, are cropped to the
//! network's size and cut by any streaming slicer; each finished slice becomes the
//! network's spike input (cut again at `max_steps`, as [`crate::data::Sequence`] does),
//! and its flow comes out with its FWL and RSAT (`flow_eval::warp`), which need no
//! ground truth. Memory holds the events of the slice being cut, not the recording.
//!
//! The network starts each slice from rest, as it was trained (eq. 8 per slice), unless
//! it carries its state (`Spiking::carry_intervals`): then each slice continues from
//! where the last ended, over the whole stream, as event_flow's stateful networks run
//! (training warms each sample up on the intervals before it). A network trained with
//! `lookback_frames` gets each slice's input begun that many of its lengths early, as
//! [`crate::data::Sequence`] cuts it; memory then also holds the events of the longest
//! slice's span before the last.

use crate::data::{Crop, DataConfig, lookback_start, slice_spikes};
use crate::error::{Error, Result};
use crate::eval::{Engine, Predictor, compose};
use crate::model::FlowNet;
use adaptive_slice::{Slice, Slicer};
use dvs_events::{EventBuffer, EventSlice, FlowField};
use flow_eval::warp::{WarpQuality, warp_quality};
use ndarray::{Array3, Axis};

pub use crate::data::FRAMELESS_SLICE_US;

/// The flow of one slice.
#[derive(Debug, Clone)]
pub struct SliceFlow {
    /// The slice's time range in µs.
    pub t0: i64,
    pub t1: i64,
    /// Events in the crop.
    pub events: usize,
    /// Spike-tensor steps the network ran (over all pieces of a long slice).
    pub steps: usize,
    /// Displacement over the slice in pixels, `[2, H, W]` (u then v), row-major.
    pub flow: Vec<f32>,
    /// FWL and RSAT of the flow on the slice's events; `None` where they are undefined
    /// (no event scored, or a flat image of events).
    pub quality: Option<WarpQuality>,
}

/// Cuts a stream of sensor events into slices and predicts each slice's flow.
pub struct StreamInference<'a> {
    predictor: Predictor<'a>,
    slicer: Box<dyn Slicer>,
    crop: Crop,
    data: DataConfig,
    /// Cropped events from the start of the first unfinished slice on (with
    /// `lookback_frames`, from the longest slice's span before the last slice's end).
    pending: EventBuffer,
    /// Index in the cropped stream of `pending`'s first event.
    base: usize,
    cropped: EventBuffer,
    finished: Vec<Slice>,
    /// Slices outside this time range are cut but not run.
    within: (i64, i64),
}

impl std::fmt::Debug for StreamInference<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StreamInference")
            .field("slicer", &self.slicer.name())
            .field("crop", &self.crop)
            .field("data", &self.data)
            .field("pending", &self.pending.len())
            .field("base", &self.base)
            .finish_non_exhaustive()
    }
}

impl<'a> StreamInference<'a> {
    /// `slicer` cuts the cropped stream, whose sensor is `crop`'s size; `data` gives the
    /// spike bins (`bin_us`, `max_steps`) the network was trained on.
    pub fn new(
        net: &'a FlowNet,
        engine: Engine,
        crop: Crop,
        data: DataConfig,
        slicer: Box<dyn Slicer>,
    ) -> Result<Self> {
        if data.bin_us <= 0 || data.max_steps == 0 {
            return Err(Error::Config(format!(
                "data: bin_us and max_steps must be > 0, got {} and {}",
                data.bin_us, data.max_steps
            )));
        }
        Ok(StreamInference {
            predictor: Predictor::new(net, engine, crop.height(), crop.width())?,
            slicer,
            crop,
            data,
            pending: EventBuffer::new(),
            base: 0,
            cropped: EventBuffer::new(),
            finished: Vec::new(),
            within: (i64::MIN, i64::MAX),
        })
    }

    /// Runs only the slices that lie within `[t0, t1]`; per-frame slicing thus keeps the
    /// frame intervals and leaves out the events before the first frame and after the last.
    pub fn only_within(mut self, t0: i64, t1: i64) -> Self {
        self.within = (t0, t1);
        self
    }

    /// The predictor: timing, spike counts and energy of the slices run so far.
    pub fn predictor(&self) -> &Predictor<'a> {
        &self.predictor
    }

    /// Feeds the stream's next sensor events (in time order); `each` receives every
    /// slice they finish, in order. After an error the stream cannot go on.
    pub fn push(
        &mut self,
        events: EventSlice<'_>,
        mut each: impl FnMut(SliceFlow) -> Result<()>,
    ) -> Result<()> {
        self.cropped.clear();
        self.crop.append_events(events, &mut self.cropped);
        self.slicer
            .push(self.cropped.as_slice(), &mut self.finished)?;
        self.pending.extend_from_slice(self.cropped.as_slice());
        self.run_finished(&mut each)
    }

    /// Ends the stream: the last, unfinished slice goes to `each`.
    pub fn finish(&mut self, mut each: impl FnMut(SliceFlow) -> Result<()>) -> Result<()> {
        self.slicer.flush(&mut self.finished)?;
        self.run_finished(&mut each)
    }

    fn run_finished(&mut self, each: &mut impl FnMut(SliceFlow) -> Result<()>) -> Result<()> {
        let finished = std::mem::take(&mut self.finished);
        let mut pending = std::mem::take(&mut self.pending);
        let mut consumed = self.base;
        for s in &finished {
            let range = s.start - self.base..s.end - self.base;
            let events = pending.get_range(range).ok_or_else(|| {
                Error::Data(format!(
                    "slice of events {}..{} beyond the {} held from {}",
                    s.start,
                    s.end,
                    pending.len(),
                    self.base
                ))
            })?;
            // With `lookback_frames`, the network's input begins that many of the
            // slice's lengths early, as `Sequence` cuts it.
            let early = lookback_start(s.t0, s.t1, &self.data);
            let input = if early < s.t0 {
                pending.time_range(early, s.t1)
            } else {
                events
            };
            let inside = s.t0 >= self.within.0 && s.t1 <= self.within.1;
            let out = if inside {
                self.run_slice(s, events, input, early)?
            } else {
                None
            };
            consumed = s.end;
            if let Some(out) = out {
                each(out)?;
            }
        }
        // What a later slice's lookback may still read: the events within the longest
        // slice's span before the last slice's end (a slice with its lookback is at
        // most `bin_us` times `max_steps` long).
        let mut drop = consumed - self.base;
        if let (true, Some(last)) = (self.data.lookback_frames > 0, finished.last()) {
            let from = last.t1 - self.data.bin_us * self.data.max_steps as i64;
            drop = pending.timestamps()[..drop].partition_point(|&t| t < from);
        }
        pending.remove_front(drop);
        self.pending = pending;
        self.base += drop;
        self.finished = finished;
        self.finished.clear();
        Ok(())
    }

    /// The flow of slice `s` (its own `events`) from the network's `input`, the events
    /// from `early` (the slice's start, or before it with `lookback_frames`) to its end.
    fn run_slice(
        &mut self,
        s: &Slice,
        events: EventSlice<'_>,
        input: EventSlice<'_>,
        early: i64,
    ) -> Result<Option<SliceFlow>> {
        let (h, w) = (self.crop.height(), self.crop.width());
        let pieces = slice_spikes(input, early, s.t1, h, w, &self.data);
        if pieces.is_empty() {
            return Ok(None);
        }
        let mut flows = Vec::with_capacity(pieces.len());
        for p in &pieces {
            flows.push(self.predictor.slice(&p.active, p.steps, p.own_us(s.t0))?);
        }
        let flow = match flows.len() {
            1 => flows.pop().unwrap_or_default(),
            _ => compose(&flows, h, w)?,
        };
        let uv = Array3::from_shape_vec((2, h, w), flow)
            .map_err(|e| Error::Data(format!("flow of [2, {h}, {w}]: {e}")))?;
        let field = FlowField {
            t0: s.t0,
            t1: s.t1,
            u: uv.index_axis(Axis(0), 0).to_owned(),
            v: uv.index_axis(Axis(0), 1).to_owned(),
        };
        Ok(Some(SliceFlow {
            t0: s.t0,
            t1: s.t1,
            events: events.len(),
            steps: pieces.iter().map(|p| p.steps).sum(),
            quality: warp_quality(&field, events)?,
            flow: uv.into_raw_vec_and_offset().0,
        }))
    }
}
