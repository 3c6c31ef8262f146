//! Inference over a stream of events in bounded memory, for recordings of any length and
//! cameras that give events only: sensor events go in chunk by chunk, are cropped to the
//! network's size and cut by any streaming slicer; each finished slice becomes the
//! network's spike input (cut again at `max_steps`, as [`crate::data::Sequence`] does),
//! and its flow comes out with its FWL and RSAT (`flow_eval::warp`), which need no
//! ground truth. Memory holds the events of the slice being cut, not the recording.
//!
//! The network starts each slice from rest, as it was trained (eq. 8 per slice): no
//! shipped recipe carries membrane state across slices, so carrying it would run the
//! network outside what it learnt.

use crate::data::{Crop, DataConfig, Slicing, slice_spikes};
use crate::error::{Error, Result};
use crate::eval::{Engine, Predictor, SeqReport, compose};
use crate::model::FlowNet;
use adaptive_slice::{ConstantTime, Slice, Slicer};
use dvs_events::{EventBuffer, EventSlice, FlowField, Recording, Resolution};
use flow_eval::warp::{WarpQuality, warp_quality};
use ndarray::{Array3, Axis};

/// The frame interval of the presets the shipped networks train on (30 Hz): constant-time
/// slices of this length stand in for per-frame slicing on a recording without frames.
pub const FRAMELESS_SLICE_US: i64 = 33_333;

/// The slicer `slicing` names for a stream without frames, and its name: per-frame
/// slicing becomes constant time at [`FRAMELESS_SLICE_US`].
pub fn frameless_slicer(slicing: Slicing, res: Resolution) -> Result<(Box<dyn Slicer>, String)> {
    Ok(match slicing.stream_slicer(res)? {
        Some(s) => (s, slicing.name()),
        None => {
            let s = Slicing::ConstantTime {
                dt_us: FRAMELESS_SLICE_US,
            };
            (Box::new(ConstantTime::new(FRAMELESS_SLICE_US)?), s.name())
        }
    })
}

/// Scores `net` on a recording without gray frames, where neither the photometric error
/// nor a frame-pair sample exists: its events streamed through [`StreamInference`] in
/// the checkpoint's slicing ([`frameless_slicer`]), each slice's FWL and RSAT averaged.
/// The photometric fields are NaN.
pub fn evaluate_events(
    net: &FlowNet,
    label: &str,
    rec: &Recording,
    engine: Engine,
    data: DataConfig,
) -> Result<SeqReport> {
    let start = std::time::Instant::now();
    let crop = data.crop.unwrap_or_else(|| Crop::centred(rec.resolution));
    let res = Resolution::new(crop.width() as u16, crop.height() as u16);
    let (slicer, slicing) = frameless_slicer(data.slicing, res)?;
    let mut s = StreamInference::new(net, engine, crop, data, slicer)?;
    let mut scores = Vec::new();
    let mut windows = 0;
    let mut keep = |f: SliceFlow| {
        windows += 1;
        scores.extend(f.quality);
        Ok(())
    };
    s.push(rec.events.as_slice(), &mut keep)?;
    s.finish(&mut keep)?;
    let p = s.predictor();
    Ok(SeqReport {
        name: label.to_string(),
        kind: net.config.kind,
        event_gate: net.config.event_gate,
        engine,
        slicing: format!("{slicing} (no frames)"),
        samples: windows,
        protocol: "no gray frames: FWL and RSAT per slice only".into(),
        metrics: None,
        zero_flow: None,
        photometric: f64::NAN,
        photometric_zero: f64::NAN,
        photometric_events: f64::NAN,
        photometric_events_zero: f64::NAN,
        warp: flow_eval::warp::mean_quality(&scores),
        warp_gt: None,
        layer_activity: p.layer_activity(),
        energy: p.energy(),
        slices: p.slices,
        mean_steps: p.steps as f64 / p.slices.max(1) as f64,
        ms_per_slice: p.slice_seconds * 1e3 / p.slices.max(1) as f64,
        mean_slice_ms: p.slice_duration_us as f64 / 1e3 / p.slices.max(1) as f64,
        seconds: start.elapsed().as_secs_f64(),
    })
}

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
    /// Cropped events from the start of the first unfinished slice on.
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
            let inside = s.t0 >= self.within.0 && s.t1 <= self.within.1;
            let out = if inside {
                self.run_slice(s, events)?
            } else {
                None
            };
            consumed = s.end;
            if let Some(out) = out {
                each(out)?;
            }
        }
        pending.remove_front(consumed - self.base);
        self.pending = pending;
        self.base = consumed;
        self.finished = finished;
        self.finished.clear();
        Ok(())
    }

    fn run_slice(&mut self, s: &Slice, events: EventSlice<'_>) -> Result<Option<SliceFlow>> {
        let (h, w) = (self.crop.height(), self.crop.width());
        let pieces = slice_spikes(events, s.t0, s.t1, h, w, &self.data);
        if pieces.is_empty() {
            return Ok(None);
        }
        let mut flows = Vec::with_capacity(pieces.len());
        for p in &pieces {
            flows.push(self.predictor.slice(&p.active, p.steps, p.t1 - p.t0)?);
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
