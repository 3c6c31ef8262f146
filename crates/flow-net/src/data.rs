//! Training and evaluation samples from a recording.
//!
//! A [`Sequence`] is a recording cropped to a size the network takes (multiples of 8;
//! MVSEC's central 256 x 256 by the protocol), cut into one [`Sample`] per pair of gray
//! frames `k`, `k + dt`: the slices that fall between them (adaptive by default, cut
//! again at the frame times and at `max_steps`), each as binary ON/OFF spikes in
//! `bin_us` steps stored sparsely, and the two frames. A recording without frames is cut
//! at windows of [`FRAMELESS_SLICE_US`] instead, its frames blank. When several slices fall between
//! two frames their flows are composed for the loss and the evaluation (section 3.1).

use crate::error::{Error, Result};
use adaptive_slice::{
    Adaptive, AdaptiveConfig, ConstantTime, Motion, MotionConfig, Slicer, slice_all,
};
use dvs_events::synthetic::SplitMix64;
use dvs_events::{Event, EventBuffer, EventSlice, FlowField, Recording, Resolution};
use ndarray::{Array2, s};
use serde::{Deserialize, Serialize};
use stbp_autograd::WarpEvent;

/// How the event stream is cut.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case", tag = "method")]
pub enum Slicing {
    /// The slicing paper's adaptive slicer (defaults of `AdaptiveConfig`).
    #[default]
    Adaptive,
    /// Constant time slices of `dt_us`.
    ConstantTime { dt_us: i64 },
    /// One slice per frame interval (the SNN paper's "constant time interval, dt = 1").
    PerFrame,
    /// Ours: slices as long as the median edge takes to move `displacement_px` pixels
    /// (`adaptive_slice::Motion`, its other options at their defaults).
    Motion { displacement_px: f64 },
}

impl Slicing {
    /// The streaming slicer that cuts a sensor of `res` this way; `None` for per-frame
    /// slicing, which cuts at the frame times instead.
    pub fn stream_slicer(&self, res: Resolution) -> Result<Option<Box<dyn Slicer>>> {
        Ok(match *self {
            Slicing::PerFrame => None,
            Slicing::Adaptive => Some(Box::new(Adaptive::new(res, AdaptiveConfig::default())?)),
            Slicing::ConstantTime { dt_us } => Some(Box::new(ConstantTime::new(dt_us)?)),
            Slicing::Motion { displacement_px } => Some(Box::new(Motion::new(
                res,
                MotionConfig {
                    displacement_px,
                    ..Default::default()
                },
            )?)),
        })
    }

    pub fn name(&self) -> String {
        match self {
            Slicing::Adaptive => "adaptive".into(),
            Slicing::ConstantTime { dt_us } => format!("constant-time {} ms", *dt_us as f64 / 1e3),
            Slicing::PerFrame => "per-frame".into(),
            Slicing::Motion { displacement_px } => format!("motion {displacement_px} px"),
        }
    }
}

/// A rectangle of rows `r0..r1`, columns `c0..c1` of the sensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Crop {
    pub r0: usize,
    pub r1: usize,
    pub c0: usize,
    pub c1: usize,
}

impl Crop {
    /// Refuses a crop that does not lie within a sensor of `res`, or that is empty.
    pub fn check_fits(&self, res: Resolution) -> Result<()> {
        if self.r1 > res.height as usize || self.c1 > res.width as usize || self.height() == 0 {
            return Err(Error::Config(format!(
                "the network's crop {self:?} does not fit the {}x{} sensor",
                res.width, res.height
            )));
        }
        Ok(())
    }

    /// The largest centred crop with both sides multiples of 8.
    pub fn centred(res: Resolution) -> Self {
        let (h, w) = (res.height as usize, res.width as usize);
        let (ch, cw) = (h / 8 * 8, w / 8 * 8);
        Crop {
            r0: (h - ch) / 2,
            r1: (h - ch) / 2 + ch,
            c0: (w - cw) / 2,
            c1: (w - cw) / 2 + cw,
        }
    }
    /// MVSEC's central 256 x 256 (rows 2..258, cols 45..301).
    pub const MVSEC: Crop = Crop {
        r0: 2,
        r1: 258,
        c0: 45,
        c1: 301,
    };
    pub fn height(&self) -> usize {
        self.r1 - self.r0
    }
    /// Appends the events inside the crop to `out`, in crop coordinates.
    pub fn append_events(&self, events: EventSlice<'_>, out: &mut EventBuffer) {
        for e in events.iter() {
            let (x, y) = (e.x as usize, e.y as usize);
            if (self.r0..self.r1).contains(&y) && (self.c0..self.c1).contains(&x) {
                out.push(Event {
                    x: (x - self.c0) as u16,
                    y: (y - self.r0) as u16,
                    ..e
                });
            }
        }
    }
    pub fn width(&self) -> usize {
        self.c1 - self.c0
    }
}

/// How samples are made.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataConfig {
    pub slicing: Slicing,
    pub bin_us: i64,
    pub max_steps: usize,
    /// Frames between the two frames of a sample (MVSEC's dt = 1 or 4).
    pub dt_frames: usize,
    /// Sensor crop; `None`: the largest centred multiple of 8.
    pub crop: Option<Crop>,
    /// Ours: each slice (with per-frame slicing, each frame interval) also holds the
    /// events of `lookback_frames` of its lengths before it (the slice starts that much
    /// earlier, its flow still scored over its own span), so that the network sees
    /// an edge's motion over a longer stretch: slow edges move under a pixel per
    /// interval. The lookback is shortened where the slice would outgrow `bin_us` times
    /// `max_steps` ([`lookback_start`]). 0: none.
    #[serde(default)]
    pub lookback_frames: usize,
}

impl Default for DataConfig {
    fn default() -> Self {
        DataConfig {
            slicing: Slicing::Adaptive,
            bin_us: 1000,
            max_steps: 40,
            dt_frames: 1,
            crop: None,
            lookback_frames: 0,
        }
    }
}

/// One slice's spikes: flat `[steps, 2, H, W]` indices of the cells holding a spike.
#[derive(Debug, Clone, PartialEq)]
pub struct SliceSpikes {
    /// The input's time range in µs (with `lookback_frames`, begun before the window).
    pub t0: i64,
    pub t1: i64,
    pub steps: usize,
    pub active: Vec<u32>,
}

impl SliceSpikes {
    /// The stream time in µs the slice stands for in a window that starts at `start`:
    /// its input less any lookback before `start`, which was an earlier slice's time.
    pub fn own_us(&self, start: i64) -> i64 {
        self.t1 - self.t0.max(start)
    }
}

/// A frame pair and the slices between.
#[derive(Debug, Clone)]
pub struct Sample {
    /// Index of the first frame.
    pub frame: usize,
    pub t0: i64,
    pub t1: i64,
    pub slices: Vec<SliceSpikes>,
    /// Gray frames in [0, 1], `H x W`, row-major.
    pub i0: Vec<f32>,
    pub i1: Vec<f32>,
    /// Events of the window (indices into the sequence's events).
    pub events: std::ops::Range<usize>,
}

/// A cropped recording cut into samples.
#[derive(Debug, Clone)]
pub struct Sequence {
    pub name: String,
    pub height: usize,
    pub width: usize,
    pub config: DataConfig,
    pub samples: Vec<Sample>,
    /// Cropped events (coordinates relative to the crop).
    pub events: EventBuffer,
    /// Cropped ground truth (empty when the recording has none).
    pub gt: Vec<FlowField>,
    /// No gray frame pairs: samples at virtual frame times every [`FRAMELESS_SLICE_US`],
    /// their frames blank.
    pub frameless: bool,
}

/// The frame interval of the presets the shipped networks train on (30 Hz): windows of
/// this length stand in for frame intervals in a recording without frames.
pub const FRAMELESS_SLICE_US: i64 = 33_333;

impl Sequence {
    /// The indices of the (at most `m`) samples just before `s` in time, oldest first,
    /// each ending where the next begins: the frame intervals whose state a network that
    /// carries its membranes starts `s` from (`Spiking::carry_intervals`).
    pub fn preceding(&self, s: &Sample, m: usize) -> Vec<usize> {
        let mut out = Vec::with_capacity(m);
        let mut t0 = s.t0;
        let mut k = self.samples.partition_point(|x| x.t0 < t0);
        while out.len() < m && k > 0 {
            let before = &self.samples[k - 1];
            if before.t1 != t0 {
                break;
            }
            out.push(k - 1);
            (t0, k) = (before.t0, k - 1);
        }
        out.reverse();
        out
    }

    /// The ground-truth displacement over sample `s`'s frame interval, `(u, v)` each
    /// `height x width` (`flow_eval::gt::gt_for_window`); `None` when the ground truth
    /// does not cover the interval (as the evaluation skips such a window), an error
    /// naming the sequence when it has no ground truth at all.
    pub fn ground_truth(&self, s: &Sample) -> Result<Option<(Array2<f32>, Array2<f32>)>> {
        if self.gt.is_empty() {
            return Err(Error::Data(format!(
                "{}: no ground-truth flow (supervised training needs it)",
                self.name
            )));
        }
        match flow_eval::gt::gt_for_window(&self.gt, s.t0, s.t1) {
            Ok(g) => Ok(g.ok()),
            Err(e) => Err(Error::Data(format!(
                "{}: frame {} [{}, {}] us: {e}",
                self.name, s.frame, s.t0, s.t1
            ))),
        }
    }

    /// Cuts `rec` into samples.
    pub fn from_recording(name: &str, rec: &Recording, cfg: DataConfig) -> Result<Self> {
        if cfg.bin_us <= 0 || cfg.max_steps == 0 || cfg.dt_frames == 0 {
            return Err(Error::Config(format!(
                "data: bin_us, max_steps and dt_frames must be > 0, got {cfg:?}"
            )));
        }
        let crop = checked_crop(rec, &cfg)?;
        let (sh, sw) = (
            rec.resolution.height as usize,
            rec.resolution.width as usize,
        );
        let frameless = rec.frames.len() < cfg.dt_frames + 1;
        let times = sample_times(rec, &cfg, frameless)?;
        if let Some((i, f)) = rec
            .frames
            .iter()
            .enumerate()
            .find(|(_, f)| f.image.dim() != (sh, sw))
        {
            return Err(Error::Data(format!(
                "{}: frame {i} is {:?} (rows, cols), the sensor {sw}x{sh}",
                rec.path.display(),
                f.image.dim()
            )));
        }
        let (h, w) = (crop.height(), crop.width());
        let mut events = EventBuffer::with_capacity(rec.events.len());
        crop.append_events(rec.events.as_slice(), &mut events);
        let res = Resolution::new(w as u16, h as u16);
        // Slice boundaries over the whole stream; the frame times cut them again.
        let cuts: Vec<(i64, i64)> = match cfg.slicing.stream_slicer(res)? {
            None => Vec::new(),
            Some(mut s) => slice_all(s.as_mut(), events.as_slice())?
                .iter()
                .map(|s| (s.t0, s.t1))
                .collect(),
        };
        let frame = |i: usize| -> Vec<f32> {
            match rec.frames.get(i).filter(|_| !frameless) {
                Some(f) => f
                    .image
                    .slice(s![crop.r0..crop.r1, crop.c0..crop.c1])
                    .iter()
                    .map(|&v| v as f32 / 255.0)
                    .collect(),
                None => vec![0.0; h * w],
            }
        };
        let mut samples = Vec::new();
        let mut cut = 0usize;
        for k in 0..times.len() - cfg.dt_frames {
            let (fa, fb) = (times[k], times[k + cfg.dt_frames]);
            if fb <= fa {
                continue;
            }
            let pieces = sample_pieces(&times, k, (&cuts, &mut cut), &cfg);
            let mut slices = Vec::new();
            for (a, b) in pieces {
                slices.extend(slice_spikes(events.as_slice(), a, b, h, w, &cfg));
            }
            let win = events.time_range(fa, fb);
            samples.push(Sample {
                frame: k,
                t0: fa,
                t1: fb,
                slices,
                i0: frame(k),
                i1: frame(k + cfg.dt_frames),
                events: win.start..win.start + win.len(),
            });
        }
        let gt = rec
            .flow
            .iter()
            .map(|f| FlowField {
                t0: f.t0,
                t1: f.t1,
                u: crop_arr(&f.u, crop),
                v: crop_arr(&f.v, crop),
            })
            .filter(|f| f.u.dim() == (h, w))
            .collect();
        Ok(Sequence {
            frameless,
            name: name.to_string(),
            height: h,
            width: w,
            config: cfg,
            samples,
            events,
            gt,
        })
    }

    /// Slices per sample: mean and largest; and the mean slice duration in ms.
    pub fn slice_stats(&self) -> (f64, usize, f64) {
        let n: usize = self.samples.iter().map(|s| s.slices.len()).sum();
        let most = self
            .samples
            .iter()
            .map(|s| s.slices.len())
            .max()
            .unwrap_or(0);
        let dur: i64 = self
            .samples
            .iter()
            .flat_map(|s| s.slices.iter().map(|c| c.own_us(s.t0)))
            .sum();
        (
            n as f64 / self.samples.len().max(1) as f64,
            most,
            if n > 0 {
                dur as f64 / n as f64 / 1e3
            } else {
                0.0
            },
        )
    }
}

fn crop_arr(a: &Array2<f32>, c: Crop) -> Array2<f32> {
    if a.nrows() >= c.r1 && a.ncols() >= c.c1 {
        a.slice(s![c.r0..c.r1, c.c0..c.c1]).to_owned()
    } else {
        a.clone()
    }
}

/// The spikes of `events` (cropped to `h x w`) in `[a, b)`, in `cfg.bin_us` steps, cut
/// into pieces of at most `cfg.max_steps` steps; pieces without events are left out.
pub fn slice_spikes(
    events: EventSlice<'_>,
    a: i64,
    b: i64,
    h: usize,
    w: usize,
    cfg: &DataConfig,
) -> Vec<SliceSpikes> {
    let longest = cfg.bin_us.max(1) * cfg.max_steps.max(1) as i64;
    let mut out = Vec::new();
    let mut t = a;
    while t < b {
        let e = t.saturating_add(longest).min(b);
        out.extend(spikes(events, t, e, h, w, cfg.bin_us.max(1)));
        t = e;
    }
    out
}

/// The crop of `rec` that `cfg` asks for (the centred one without), checked against the
/// sensor: inside it, with sides multiples of 8.
fn checked_crop(rec: &Recording, cfg: &DataConfig) -> Result<Crop> {
    let crop = cfg.crop.unwrap_or_else(|| Crop::centred(rec.resolution));
    let (sh, sw) = (
        rec.resolution.height as usize,
        rec.resolution.width as usize,
    );
    if crop.r1 > sh
        || crop.c1 > sw
        || !crop.height().is_multiple_of(8)
        || !crop.width().is_multiple_of(8)
        || crop.height() == 0
        || crop.width() == 0
    {
        return Err(Error::Config(format!(
            "{}: crop {crop:?} must lie in the {sw}x{sh} sensor with sides multiples of 8",
            rec.path.display()
        )));
    }
    Ok(crop)
}

/// The times samples are cut at: the gray frames' or, `frameless`, virtual frame times
/// every FRAMELESS_SLICE_US over the events, so that losses and scores that need no
/// frames (contrast maximisation, the ground truth, FWL) work on such recordings.
fn sample_times(rec: &Recording, cfg: &DataConfig, frameless: bool) -> Result<Vec<i64>> {
    let times: Vec<i64> = if frameless {
        match rec.events.as_slice().time_span() {
            Some((a, b)) => (0..)
                .map(|k| a + k * FRAMELESS_SLICE_US)
                .take_while(|&t| t <= b + FRAMELESS_SLICE_US)
                .collect(),
            None => Vec::new(),
        }
    } else {
        rec.frames.iter().map(|f| f.t).collect()
    };
    if times.len() < cfg.dt_frames + 1 {
        return Err(Error::Data(format!(
            "{}: {} gray frames and too few events for a sample",
            rec.path.display(),
            rec.frames.len(),
        )));
    }
    Ok(times)
}

/// The time spans of sample `k`'s slices: per-frame, one per frame interval; otherwise
/// the stream slicer's `cuts` cut again at the sample's frame times (`cut`, the first cut
/// not before it, moves on). Each is begun `lookback_frames` of its lengths early.
fn sample_pieces(
    times: &[i64],
    k: usize,
    (cuts, cut): (&[(i64, i64)], &mut usize),
    cfg: &DataConfig,
) -> Vec<(i64, i64)> {
    let (fa, fb) = (times[k], times[k + cfg.dt_frames]);
    let mut pieces = Vec::new();
    if cfg.slicing == Slicing::PerFrame {
        for i in k..k + cfg.dt_frames {
            let (a, b) = (times[i], times[i + 1]);
            pieces.push((lookback_start(a, b, cfg), b));
        }
    } else {
        while *cut < cuts.len() && cuts[*cut].1 <= fa {
            *cut += 1;
        }
        let mut j = *cut;
        while j < cuts.len() && cuts[j].0 < fb {
            let (a, b) = (cuts[j].0.max(fa), cuts[j].1.min(fb));
            if b > a {
                pieces.push((lookback_start(a, b, cfg), b));
            }
            j += 1;
        }
    }
    pieces
}

/// Where the network's input for the slice `[a, b)` begins with `lookback_frames` L:
/// L of its lengths early, but no earlier than the longest slice (`bin_us` times
/// `max_steps`) before `b`, so that the slice stays one network input (a real camera's
/// longer frame intervals get a shorter lookback), and never after `a`.
pub fn lookback_start(a: i64, b: i64, cfg: &DataConfig) -> i64 {
    if cfg.lookback_frames == 0 {
        return a;
    }
    let longest = cfg.bin_us.max(1) * cfg.max_steps.max(1) as i64;
    (a - cfg.lookback_frames as i64 * (b - a))
        .max(b - longest)
        .min(a)
}

/// The spikes of `[a, b)` in `bin_us` steps, or `None` without events.
fn spikes(
    events: EventSlice<'_>,
    a: i64,
    b: i64,
    h: usize,
    w: usize,
    bin_us: i64,
) -> Option<SliceSpikes> {
    let ev = events.time_range(a, b);
    if ev.is_empty() {
        return None;
    }
    let steps = dvs_events::repr::bins_for(a, b, bin_us);
    let plane = h * w;
    let mut active: Vec<u32> = (0..ev.len())
        .map(|i| {
            let bin = (((ev.t[i] - a) / bin_us) as usize).min(steps - 1);
            let c = usize::from(!ev.on[i]);
            ((bin * 2 + c) * plane + ev.y[i] as usize * w + ev.x[i] as usize) as u32
        })
        .collect();
    active.sort_unstable();
    active.dedup();
    Some(SliceSpikes {
        t0: a,
        t1: b,
        steps,
        active,
    })
}

/// A training view of a sample: a crop `h` x `w` at `(y0, x0)`, optionally flipped and
/// then transposed (flips and transposition together give the eight symmetries of the
/// square, the 90° rotations among them). Transposition needs a square crop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    pub y0: usize,
    pub x0: usize,
    pub h: usize,
    pub w: usize,
    pub flip_x: bool,
    pub flip_y: bool,
    pub transpose: bool,
    /// Drops every event of a share of the pixels (training augmentation: sparser scenes).
    pub drop: Option<PixelDrop>,
}

/// Pixel dropout of a view's events: each sequence pixel is dropped, in every step and
/// polarity of every slice, when its hash under `seed` falls below `rate`, so a sample sees
/// fewer pixels fire as in a sparser scene (its frames are unchanged).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PixelDrop {
    pub seed: u64,
    pub rate: f32,
}

impl PixelDrop {
    /// Whether sequence pixel `p` (row-major) keeps its events.
    #[inline]
    pub fn keeps(&self, p: usize) -> bool {
        // The first draw of a SplitMix64 seeded by (seed, p): a uniform draw per pixel
        // that needs no stream.
        let z = SplitMix64(self.seed ^ (p as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)).next_u64();
        ((z >> 40) as f32 / (1u64 << 24) as f32) >= self.rate
    }
}

impl View {
    pub fn full(seq: &Sequence) -> Self {
        View {
            y0: 0,
            x0: 0,
            h: seq.height,
            w: seq.width,
            flip_x: false,
            flip_y: false,
            transpose: false,
            drop: None,
        }
    }
    /// Maps a sequence pixel into the view, or `None` outside.
    #[inline]
    fn map(&self, y: usize, x: usize) -> Option<(usize, usize)> {
        if y < self.y0 || x < self.x0 || y >= self.y0 + self.h || x >= self.x0 + self.w {
            return None;
        }
        let (vy, vx) = (y - self.y0, x - self.x0);
        let (fy, fx) = (
            if self.flip_y { self.h - 1 - vy } else { vy },
            if self.flip_x { self.w - 1 - vx } else { vx },
        );
        Some(if self.transpose { (fx, fy) } else { (fy, fx) })
    }
    /// A frame seen through the view.
    pub fn frame(&self, f: &[f32], seq_w: usize) -> Vec<f32> {
        let mut out = vec![0f32; self.h * self.w];
        for cy in 0..self.h {
            for cx in 0..self.w {
                if let Some((vy, vx)) = self.map(self.y0 + cy, self.x0 + cx) {
                    out[vy * self.w + vx] = f[(self.y0 + cy) * seq_w + self.x0 + cx];
                }
            }
        }
        out
    }
    /// A flow field `(u, v)` of the sequence (`seq_h x seq_w`) seen through the view, as
    /// `[2, h, w]`: cropped, each flip negating its component, a transposition swapping
    /// them, so the view's flow carries a view pixel where the sequence's flow carries
    /// the sequence pixel it shows; NaN where the field has no value (outside it).
    pub fn flow(&self, u: &Array2<f32>, v: &Array2<f32>) -> Vec<f32> {
        let plane = self.h * self.w;
        let mut out = vec![f32::NAN; 2 * plane];
        let (sx, sy) = (
            if self.flip_x { -1.0 } else { 1.0 },
            if self.flip_y { -1.0 } else { 1.0 },
        );
        for cy in 0..self.h {
            for cx in 0..self.w {
                let (y, x) = (self.y0 + cy, self.x0 + cx);
                let (Some((vy, vx)), Some(&fu), Some(&fv)) =
                    (self.map(y, x), u.get((y, x)), v.get((y, x)))
                else {
                    continue;
                };
                let (a, b) = (sx * fu, sy * fv);
                let (a, b) = if self.transpose { (b, a) } else { (a, b) };
                out[vy * self.w + vx] = a;
                out[plane + vy * self.w + vx] = b;
            }
        }
        out
    }
    /// The sample's events in the view, as sample `n` of a batch, their times scaled to
    /// `[0, 1]` over its frame interval (the contrast-maximisation loss's input); a
    /// dropped pixel's events are left out, as from the network's input.
    pub fn events(&self, seq: &Sequence, s: &Sample, n: u32) -> Vec<WarpEvent> {
        let Some(ev) = seq.events.get_range(s.events.clone()) else {
            return Vec::new();
        };
        let span = (s.t1 - s.t0).max(1) as f64;
        (0..ev.len())
            .filter_map(|i| {
                let (x, y) = (ev.x[i] as usize, ev.y[i] as usize);
                if self.drop.is_some_and(|d| !d.keeps(y * seq.width + x)) {
                    return None;
                }
                let (vy, vx) = self.map(y, x)?;
                Some(WarpEvent {
                    n,
                    x: vx as u16,
                    y: vy as u16,
                    t: ((ev.t[i] - s.t0) as f64 / span).clamp(0.0, 1.0) as f32,
                    positive: ev.on[i],
                })
            })
            .collect()
    }
    /// A slice's active cells in the view, as flat `[steps, 2, h, w]` indices, with
    /// `shift` empty steps in front.
    pub fn spikes(&self, s: &SliceSpikes, seq_h: usize, seq_w: usize, shift: usize) -> Vec<u32> {
        let plane = seq_h * seq_w;
        let vplane = self.h * self.w;
        s.active
            .iter()
            .filter_map(|&a| {
                let a = a as usize;
                let (tc, p) = (a / plane, a % plane);
                if self.drop.is_some_and(|d| !d.keeps(p)) {
                    return None;
                }
                let (vy, vx) = self.map(p / seq_w, p % seq_w)?;
                Some(((tc + 2 * shift) * vplane + vy * self.w + vx) as u32)
            })
            .collect()
    }
}

/// One batch slot: the `j`-th slice of every sample, front-padded to a common length.
#[derive(Debug, Clone)]
pub struct SlotInput {
    pub steps: usize,
    /// `[steps B, 2, h, w]`, time outermost.
    pub spikes: Vec<f32>,
    /// Per sample: its slice's own steps, the last ones of the slot (0: no slice).
    pub lengths: Vec<usize>,
}

/// One sample of a batch: its sequence, the sample, and the view it is seen through.
#[derive(Debug, Clone, Copy)]
pub struct BatchItem<'a> {
    pub seq: &'a Sequence,
    pub sample: &'a Sample,
    pub view: View,
}

impl<'a> BatchItem<'a> {
    pub fn new(seq: &'a Sequence, sample: &'a Sample, view: View) -> Self {
        BatchItem { seq, sample, view }
    }
}

/// A batch's network inputs ([`batch`]).
#[derive(Debug, Clone)]
pub struct Batch {
    /// Per slice position, the spike tensors of all samples.
    pub slots: Vec<SlotInput>,
    /// The gray frames bracketing each sample, `[B, 1, h, w]` flat.
    pub first_frames: Vec<f32>,
    pub second_frames: Vec<f32>,
}

/// Builds the network inputs of a batch: per slice position, the spike tensors of all
/// samples (a sample with fewer slices gets an empty one, which yields zero flow and
/// leaves the composition unchanged), and the frames `[B, 1, h, w]`.
pub fn batch(items: &[BatchItem<'_>]) -> Batch {
    let b = items.len();
    let (h, w) = items.first().map_or((0, 0), |x| (x.view.h, x.view.w));
    let slots = batch_slots(&items.iter().map(|&x| Some(x)).collect::<Vec<_>>());
    let mut first_frames = Vec::with_capacity(b * h * w);
    let mut second_frames = Vec::with_capacity(b * h * w);
    for x in items {
        first_frames.extend(x.view.frame(&x.sample.i0, x.seq.width));
        second_frames.extend(x.view.frame(&x.sample.i1, x.seq.width));
    }
    Batch {
        slots,
        first_frames,
        second_frames,
    }
}

/// [`batch`]'s spike tensors alone, of items some of which may be missing (`None`: an
/// empty slice in every slot, as a sample with fewer slices gets). The items present
/// share one view size.
pub fn batch_slots(items: &[Option<BatchItem<'_>>]) -> Vec<SlotInput> {
    let b = items.len();
    fn slices<'a>(x: &Option<BatchItem<'a>>) -> &'a [SliceSpikes] {
        x.map_or(&[][..], |x| &x.sample.slices[..])
    }
    let k = items.iter().map(|x| slices(x).len()).max().unwrap_or(0);
    let (h, w) = items
        .iter()
        .flatten()
        .next()
        .map_or((0, 0), |x| (x.view.h, x.view.w));
    let plane = 2 * h * w;
    let mut slots = Vec::with_capacity(k);
    for j in 0..k {
        let steps = items
            .iter()
            .filter_map(|x| slices(x).get(j).map(|c| c.steps))
            .max()
            .unwrap_or(1);
        let mut data = vec![0f32; steps * b * plane];
        for (bi, x) in items.iter().enumerate() {
            let (Some(x), Some(c)) = (x, slices(x).get(j)) else {
                continue;
            };
            for a in x.view.spikes(c, x.seq.height, x.seq.width, steps - c.steps) {
                let a = a as usize;
                let (t, rest) = (a / plane, a % plane);
                data[(t * b + bi) * plane + rest] = 1.0;
            }
        }
        let lengths = items
            .iter()
            .map(|x| slices(x).get(j).map_or(0, |c| c.steps))
            .collect();
        slots.push(SlotInput {
            steps,
            spikes: data,
            lengths,
        });
    }
    slots
}

/// The analog twin's input from a time-major spike tensor `[steps N, 2, h, w]` whose
/// sample `i` fills the last `lengths[i]` steps (front padding before): `[N, 2 bins, h,
/// w]`, channel `polarity * bins + b` holding the polarity's spikes spread over `bins`
/// temporal bins with the bilinear kernel `max(0, 1 - |b - t*|)`, `t* = (bins - 1) t /
/// (length - 1)` for the sample's own step `t` (the thesis's voxel grid per polarity, so
/// a sample gets the same input batched or alone). One bin is the count image.
pub fn binned_counts(data: &[f32], steps: usize, lengths: &[usize], bins: usize) -> Vec<f32> {
    if bins <= 1 {
        return sum_over_steps(data, data.len() / steps.max(1));
    }
    let mut out = vec![0f32; data.len() / steps.max(1) * bins];
    for_each_own_step(data, steps, lengths, |p| {
        let plane = p.src.len();
        let ts = if p.len > 1 {
            (bins - 1) as f32 * p.local as f32 / (p.len - 1) as f32
        } else {
            0.0
        };
        let lo = (ts.floor() as usize).min(bins - 1);
        let frac = ts - lo as f32;
        let base = (p.sample * 2 * bins + p.polarity * bins) * plane;
        for (b, wgt) in [(lo, 1.0 - frac), (lo + 1, frac)] {
            if b >= bins || wgt == 0.0 {
                continue;
            }
            let dst = &mut out[base + b * plane..][..plane];
            dst.iter_mut().zip(p.src).for_each(|(o, v)| *o += wgt * v);
        }
    });
    out
}

/// The spike-count twin's input: as [`binned_counts`], but each spike wholly in the bin
/// [`step_bin`] gives its step, the spiking network's [`temporal_channels`] summed over the
/// steps (what the spiking `enc0` integrates), without building them.
pub fn step_binned_counts(data: &[f32], steps: usize, lengths: &[usize], bins: usize) -> Vec<f32> {
    if bins <= 1 {
        return sum_over_steps(data, data.len() / steps.max(1));
    }
    let mut out = vec![0f32; data.len() / steps.max(1) * bins];
    for_each_own_step(data, steps, lengths, |p| {
        let plane = p.src.len();
        let b = step_bin(p.local, p.len, bins);
        let at = (p.sample * 2 * bins + p.polarity * bins + b) * plane;
        out[at..at + plane]
            .iter_mut()
            .zip(p.src)
            .for_each(|(o, v)| *o += v);
    });
    out
}

/// One `[h, w]` plane (`src`) of a time-major spike tensor, placed in its sample's own
/// slice.
struct OwnStep<'a> {
    /// Step of the padded tensor, and of the sample's own slice of `len` steps.
    t: usize,
    local: usize,
    len: usize,
    sample: usize,
    polarity: usize,
    src: &'a [f32],
}

/// Calls `f` on every plane of `[steps N, 2, h, w]` that lies within its sample's own
/// slice (sample `i` fills the last `lengths[i]` steps; the front padding is skipped).
fn for_each_own_step<'a>(
    data: &'a [f32],
    steps: usize,
    lengths: &[usize],
    mut f: impl FnMut(OwnStep<'a>),
) {
    let per = data.len() / steps.max(1);
    let plane = per / (2 * lengths.len().max(1));
    for (t, chunk) in data.chunks(per.max(1)).enumerate() {
        for (sp, src) in chunk.chunks(plane.max(1)).enumerate() {
            let len = lengths.get(sp / 2).copied().unwrap_or(steps).min(steps);
            if let Some(local) = (t + len).checked_sub(steps) {
                f(OwnStep {
                    t,
                    local,
                    len,
                    sample: sp / 2,
                    polarity: sp % 2,
                    src,
                });
            }
        }
    }
}

/// The temporal bin of step `local` of a slice of `len` steps cut into `bins` equal
/// parts (the spiking network's `input_bins`).
pub fn step_bin(local: usize, len: usize, bins: usize) -> usize {
    (local * bins / len.max(1)).min(bins.saturating_sub(1))
}

/// The spiking network's input with temporal channels, from a time-major spike tensor
/// `[steps N, 2, h, w]` whose sample `i` fills the last `lengths[i]` steps: `[steps N,
/// 2 bins, h, w]`, the same binary spikes in the same steps, each in channel `polarity *
/// bins + b` where `b` is [`step_bin`] of its sample's own step (so a sample gets the same
/// input batched or alone). One bin returns the input unchanged.
pub fn temporal_channels(data: &[f32], steps: usize, lengths: &[usize], bins: usize) -> Vec<f32> {
    if bins <= 1 {
        return data.to_vec();
    }
    let n = lengths.len().max(1);
    let mut out = vec![0f32; data.len() * bins];
    for_each_own_step(data, steps, lengths, |p| {
        let (b, plane) = (step_bin(p.local, p.len, bins), p.src.len());
        let at = ((p.t * n + p.sample) * 2 * bins + p.polarity * bins + b) * plane;
        out[at..at + plane].copy_from_slice(p.src);
    });
    out
}

/// The spiking network's input with its slice's steps grouped into `groups` network steps
/// (`Spiking::slice_steps`), from a time-major spike tensor `[steps N, 2, h, w]` whose
/// sample `i` fills the last `lengths[i]` steps: `[groups N, 2 bins, h, w]`, 1 in channel
/// `polarity * bins + b` of network step `g` where the pixel fired in a step of its
/// sample's own slice whose [`step_bin`] is `g` among `groups` and `b` among `bins`
/// (binary: several spikes there are one).
pub fn grouped_channels(
    data: &[f32],
    steps: usize,
    lengths: &[usize],
    bins: usize,
    groups: usize,
) -> Vec<f32> {
    let n = lengths.len().max(1);
    let plane = data.len() / (steps.max(1) * 2 * n);
    let mut out = vec![0f32; groups * n * 2 * bins * plane];
    for_each_own_step(data, steps, lengths, |p| {
        let (g, b) = (
            step_bin(p.local, p.len, groups),
            step_bin(p.local, p.len, bins),
        );
        let at = ((g * n + p.sample) * 2 * bins + p.polarity * bins + b) * plane;
        out[at..at + plane]
            .iter_mut()
            .zip(p.src)
            .for_each(|(o, v)| *o = o.max(*v));
    });
    out
}

/// Sums a time-major buffer of `per` values per step over its steps.
pub fn sum_over_steps(data: &[f32], per: usize) -> Vec<f32> {
    let mut out = vec![0f32; per];
    for chunk in data.chunks(per.max(1)) {
        out.iter_mut().zip(chunk).for_each(|(o, v)| *o += v);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_view_carries_flow_as_it_carries_pixels() {
        // An integer flow that varies with position: the sequence pixel p goes to p + f(p).
        // Through any view, the view pixel of p must go by the view's flow to the view
        // pixel of p + f(p), for every flip and transposition.
        let (sh, sw) = (12, 14);
        let u = Array2::from_shape_fn((sh, sw), |(y, x)| (x % 3) as f32 - 1.0 + (y / 6) as f32);
        let v = Array2::from_shape_fn((sh, sw), |(y, x)| {
            1.0 - (y % 2) as f32 * 2.0 + (x / 7) as f32
        });
        let mut checked = 0;
        for bits in 0..8u8 {
            let view = View {
                y0: 2,
                x0: 3,
                h: 8,
                w: 8,
                flip_x: bits & 1 != 0,
                flip_y: bits & 2 != 0,
                transpose: bits & 4 != 0,
                drop: None,
            };
            let f = view.flow(&u, &v);
            assert_eq!(f.len(), 2 * 64);
            for y in 0..sh {
                for x in 0..sw {
                    let (ty, tx) = (y as f32 + v[(y, x)], x as f32 + u[(y, x)]);
                    let (Some((vy, vx)), Some(to)) = (
                        view.map(y, x),
                        (ty >= 0.0 && tx >= 0.0)
                            .then(|| view.map(ty as usize, tx as usize))
                            .flatten(),
                    ) else {
                        continue;
                    };
                    let (a, b) = (f[vy * 8 + vx], f[64 + vy * 8 + vx]);
                    assert_eq!(
                        (vx as f32 + a, vy as f32 + b),
                        (to.1 as f32, to.0 as f32),
                        "view {bits:03b}, pixel ({y}, {x})"
                    );
                    checked += 1;
                }
            }
        }
        assert!(checked > 8 * 30, "only {checked} pixels checked");
    }

    #[test]
    fn step_binned_counts_are_the_temporal_channels_summed_over_steps() {
        // 7 steps of 3 samples of slice lengths 7, 4 and 1, [2, 2, 3] each, spikes where a
        // fixed hash says so.
        let (steps, lengths, plane) = (7, [7, 4, 1], 6);
        let per = lengths.len() * 2 * plane;
        let x: Vec<f32> = (0..steps * per)
            .map(|i| f32::from(u8::from((i * 2654435761usize) % 7 < 3)))
            .collect();
        for bins in [1, 2, 3, 5] {
            let want = sum_over_steps(&temporal_channels(&x, steps, &lengths, bins), per * bins);
            assert_eq!(
                step_binned_counts(&x, steps, &lengths, bins),
                want,
                "{bins} bins"
            );
        }
    }

    #[test]
    fn binned_counts_spread_each_spike_over_two_bins_and_sum_to_the_counts() {
        // 5 steps of 2 samples, [2, 1, 2] each: a spike of sample 1, OFF, pixel 1 at
        // every step, and one of sample 0, ON, pixel 0 at the last step.
        let (steps, n, plane) = (5, 2, 2);
        let per = n * 2 * plane;
        let mut x = vec![0f32; steps * per];
        for t in 0..steps {
            x[t * per + (2 + 1) * plane + 1] = 1.0;
        }
        x[(steps - 1) * per] = 1.0;
        assert_eq!(
            binned_counts(&x, steps, &[5, 5], 1),
            sum_over_steps(&x, per)
        );
        let bins = 3;
        let v = binned_counts(&x, steps, &[steps; 2], bins);
        assert_eq!(v.len(), n * 2 * bins * plane);
        // Sample 0, ON, pixel 0: the last step is t* = 2, all in the last bin.
        let at =
            |s: usize, pol: usize, b: usize, p: usize| v[((s * 2 + pol) * bins + b) * plane + p];
        assert_eq!(
            (at(0, 0, 0, 0), at(0, 0, 1, 0), at(0, 0, 2, 0)),
            (0.0, 0.0, 1.0)
        );
        // Sample 1, OFF, pixel 1: t* = 0, 0.5, 1, 1.5, 2 gives 1.5 / 2 / 1.5.
        assert_eq!(
            (at(1, 1, 0, 1), at(1, 1, 1, 1), at(1, 1, 2, 1)),
            (1.5, 2.0, 1.5)
        );
        // Nothing anywhere else, and the bins add up to the counts.
        assert_eq!(v.iter().sum::<f32>(), x.iter().sum::<f32>());
        // Sample 0 as a slice of its last 2 steps, front-padded: its spike is at its own
        // last step, t* = 2, whatever the padding.
        let short = binned_counts(&x, steps, &[2, steps], bins);
        assert_eq!(short[2 * plane], 1.0);
        let alone: Vec<f32> = x[(steps - 2) * per..]
            .chunks(per)
            .flat_map(|c| c[..2 * plane].to_vec())
            .collect();
        assert_eq!(
            binned_counts(&alone, 2, &[2], bins),
            short[..2 * bins * plane]
        );
    }

    #[test]
    fn grouped_channels_put_each_spike_in_its_group_and_bin_once() {
        // 4 steps of 2 samples of one pixel per polarity plane, lengths [4, 2]: sample 0
        // ON at steps 0, 1 and 3; sample 1 (front-padded, own steps 0 and 1 at padded 2
        // and 3) OFF at both. One group, 2 bins: sample 0 ON in bins 0 (steps 0 and 1,
        // one spike) and 1; sample 1 OFF in bins 0 and 1.
        let (steps, n, plane) = (4, 2, 1);
        let per = n * 2 * plane;
        let mut x = vec![0f32; steps * per];
        for t in [0, 1, 3] {
            x[t * per] = 1.0;
        }
        for t in [2, 3] {
            x[t * per + 2 + 1] = 1.0;
        }
        let one = grouped_channels(&x, steps, &[4, 2], 2, 1);
        // [1 group, 2 samples, 2 polarities x 2 bins, 1 pixel]
        assert_eq!(one, [1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0]);
        // Two groups of one bin: each sample's halves.
        let two = grouped_channels(&x, steps, &[4, 2], 1, 2);
        assert_eq!(two, [1.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0]);
        // As many groups as steps and one bin: the input itself.
        assert_eq!(grouped_channels(&x, steps, &[4, 4], 1, 4), x);
    }

    #[test]
    fn temporal_channels_route_each_spike_by_its_own_slices_time() {
        assert_eq!(
            (0..8).map(|t| step_bin(t, 8, 4)).collect::<Vec<_>>(),
            [0, 0, 1, 1, 2, 2, 3, 3]
        );
        assert_eq!(step_bin(0, 1, 3), 0);
        // 4 steps of 2 samples, [2, 1, 2] each; sample 0 ON pixel 0 every step, sample 1
        // (a 2-step slice, front-padded) OFF pixel 1 at its two steps.
        let (steps, n, plane, bins) = (4, 2, 2, 2);
        let per = n * 2 * plane;
        let mut x = vec![0f32; steps * per];
        for t in 0..steps {
            x[t * per] = 1.0;
        }
        for t in 2..4 {
            x[t * per + (2 + 1) * plane + 1] = 1.0;
        }
        assert_eq!(temporal_channels(&x, steps, &[4, 2], 1), x);
        let v = temporal_channels(&x, steps, &[4, 2], bins);
        assert_eq!(v.len(), steps * n * 2 * bins * plane);
        let at =
            |t: usize, s: usize, c: usize, p: usize| v[((t * n + s) * 2 * bins + c) * plane + p];
        // Sample 0, ON: steps 0-1 in bin 0 (channel 0), steps 2-3 in bin 1 (channel 1).
        assert_eq!(
            (0..steps)
                .map(|t| (at(t, 0, 0, 0), at(t, 0, 1, 0)))
                .collect::<Vec<_>>(),
            [(1.0, 0.0), (1.0, 0.0), (0.0, 1.0), (0.0, 1.0)]
        );
        // Sample 1, OFF: its own steps 0 and 1 are bins 0 and 1 (channels 2 and 3).
        assert_eq!((at(2, 1, 2, 1), at(2, 1, 3, 1)), (1.0, 0.0));
        assert_eq!((at(3, 1, 2, 1), at(3, 1, 3, 1)), (0.0, 1.0));
        // Binary, and no spike lost or added.
        assert!(v.iter().all(|&s| s == 0.0 || s == 1.0));
        assert_eq!(v.iter().sum::<f32>(), x.iter().sum::<f32>());
        // Sample 1 alone, unpadded, gets the same input.
        let alone: Vec<f32> = x[2 * per..]
            .chunks(per)
            .flat_map(|c| c[2 * plane..].to_vec())
            .collect();
        let a = temporal_channels(&alone, 2, &[2], bins);
        let batched: Vec<f32> = (2..4)
            .flat_map(|t| v[(t * n + 1) * 2 * bins * plane..][..2 * bins * plane].to_vec())
            .collect();
        assert_eq!(a, batched);
    }
}
