//! Ours, not the slicing paper's: slices as long as the scene's edges take to move a set
//! number of pixels.
//!
//! The paper's similarity signal does not carry the motion on our recordings (issue 29:
//! its slices last about 2 ms whatever the speed). The motion it is meant to follow is
//! already measured in its own Algorithm 1: the plane `t = a dx + b dy + c` fitted to each
//! event's neighbourhood on the surface of active events has the gradient `|(a, b)|`,
//! the microseconds the local edge takes to move one pixel along its normal. This slicer
//! keeps the latest `fits` of those gradients in a logarithmic histogram (8 bins per
//! octave, 1 µs to 17 s per pixel) and ends a slice once it has lasted `displacement_px`
//! times their median: a slice then holds about the same motion, `displacement_px`
//! pixels of the median edge, whether the scene is slow or fast. The median of normal
//! speeds reads the scene's typical motion, not its fastest object's; it does not see the
//! motion along an edge, which blurs nothing.
//!
//! The fits follow Algorithm 1 (eq. 7's noise test and the same least squares, shared
//! with [`crate::Adaptive`]), but with a fit window that follows the estimate: 10 times
//! the current median gradient, at most 300 ms (`window_factor`, `fit_window_us`). A slow
//! edge's neighbours fire tens of milliseconds apart: with a fixed 100 ms window the slow
//! phases' only fits were the fast motion's and noise's (on `speed-change` a rank
//! correlation of slice duration and speed of -0.68), while a fixed 300 ms window admits
//! stale neighbours where the motion is fast and blurs the slices (edge F1 0.731 on
//! `shapes` against 0.868 at 100 ms); the following window keeps both (-0.76 and 0.864;
//! `docs/experiments.md`, "Slices whose length follows the motion"). A slice lasts at least
//! `min_slice_us` and at most `max_slice_us` (also before the first fit), a slice
//! never ends between two events of the same timestamp, and it does not grow through a
//! gap: after a pause longer than the slice's length the next slice starts at the next
//! event.

use crate::adaptive::{NONE, plane_gradient};
use crate::{Cursor, Error, Open, Result, Slice, Slicer};
use dvs_events::{EventSlice, Resolution};
use std::collections::VecDeque;

/// Histogram bins per octave of µs per pixel (the top 3 bits of the mantissa).
const BINS_PER_OCTAVE: usize = 8;
/// Bins from 1 µs to 2^24 µs (17 s) per pixel.
const BINS: usize = 24 * BINS_PER_OCTAVE;
/// Fits between two recomputations of the median.
const MEDIAN_EVERY: usize = 32;

/// Options of [`Motion`].
#[derive(Debug, Clone, PartialEq)]
pub struct MotionConfig {
    /// Pixels the median edge moves per slice.
    pub displacement_px: f64,
    /// The latest plane fits whose median gradient sets the slice length.
    pub fits: usize,
    /// Neighbours enter the plane fit if they fired within this time (with
    /// `window_factor`, the longest window it may follow).
    pub fit_window_us: i64,
    /// If set, the fit window follows the estimate: this many times the current median
    /// gradient, within `min_slice_us..=fit_window_us`.
    pub window_factor: Option<f64>,
    /// Neighbours count as present (not noise) only if they fired within this time;
    /// `None` is the paper's reading (any earlier event).
    pub noise_window_us: Option<i64>,
    /// Neighbours a plane fit needs within the fit window (the paper: 3, of 8).
    pub min_fit: usize,
    /// One surface of active events per polarity (the paper: one for both).
    pub per_polarity: bool,
    pub min_slice_us: i64,
    pub max_slice_us: i64,
}

impl Default for MotionConfig {
    fn default() -> Self {
        MotionConfig {
            displacement_px: 1.0,
            fits: 2000,
            fit_window_us: 300_000,
            window_factor: Some(10.0),
            noise_window_us: None,
            min_fit: 3,
            per_polarity: false,
            min_slice_us: 1000,
            max_slice_us: 100_000,
        }
    }
}

/// The latest fits' gradients as a histogram of `log2(µs per px)`, and their median.
#[derive(Debug, Clone)]
struct Gradients {
    hist: [u32; BINS],
    latest: VecDeque<u8>,
    capacity: usize,
    since: usize,
    median_us_per_px: Option<f64>,
}

impl Gradients {
    fn new(capacity: usize) -> Self {
        Gradients {
            hist: [0; BINS],
            latest: VecDeque::with_capacity(capacity + 1),
            capacity,
            since: 0,
            median_us_per_px: None,
        }
    }

    /// The bin of `us_per_px`: its binary exponent and the top bits of its mantissa
    /// (a logarithm without the cost of one).
    fn bin(us_per_px: f64) -> usize {
        let bits = us_per_px.clamp(1.0, (1u64 << 24) as f64 - 1.0).to_bits();
        let exponent = ((bits >> 52) & 0x7ff) as usize - 1023;
        let mantissa = ((bits >> (52 - 3)) & 0x7) as usize;
        (exponent * BINS_PER_OCTAVE + mantissa).min(BINS - 1)
    }

    /// The middle of bin `bin`, µs per pixel.
    fn centre(bin: usize) -> f64 {
        let (exponent, mantissa) = (bin / BINS_PER_OCTAVE, bin % BINS_PER_OCTAVE);
        (1u64 << exponent) as f64 * (1.0 + (mantissa as f64 + 0.5) / BINS_PER_OCTAVE as f64)
    }

    /// Adds a fit; true when the median was recomputed.
    fn push(&mut self, us_per_px: f64) -> bool {
        let bin = Self::bin(us_per_px);
        self.hist[bin] += 1;
        self.latest.push_back(bin as u8);
        if self.latest.len() > self.capacity
            && let Some(old) = self.latest.pop_front()
        {
            self.hist[old as usize] -= 1;
        }
        self.since += 1;
        if self.since >= MEDIAN_EVERY || self.median_us_per_px.is_none() {
            self.since = 0;
            self.median_us_per_px = self.median();
            return true;
        }
        false
    }

    /// The median bin's centre.
    fn median(&self) -> Option<f64> {
        let n = self.latest.len();
        if n == 0 {
            return None;
        }
        let mut seen = 0usize;
        for (bin, &c) in self.hist.iter().enumerate() {
            seen += c as usize;
            if 2 * seen >= n {
                return Some(Self::centre(bin));
            }
        }
        None
    }
}

/// Slices of about `displacement_px` pixels of the median edge's motion. See the module
/// documentation.
#[derive(Debug, Clone)]
pub struct Motion {
    cfg: MotionConfig,
    res: Resolution,
    cursor: Cursor,
    sae: Vec<i64>,
    gradients: Gradients,
    /// The slice length and fit window the current median gives.
    length_us: i64,
    fit_window_us: i64,
    open: Open,
}

impl Motion {
    pub fn new(res: Resolution, cfg: MotionConfig) -> Result<Self> {
        let ok = cfg.displacement_px.is_finite()
            && cfg.displacement_px > 0.0
            && (1..=1 << 24).contains(&cfg.fits)
            && cfg.fit_window_us > 0
            && cfg.window_factor.is_none_or(|k| k.is_finite() && k > 0.0)
            && (3..=8).contains(&cfg.min_fit)
            && cfg.min_slice_us > 0
            && cfg.min_slice_us <= cfg.max_slice_us
            && cfg.max_slice_us <= dvs_events::MAX_TIME_US;
        if !ok {
            return Err(Error::Config(format!(
                "motion slicer needs displacement > 0 px, 1 <= fits <= 2^24, fit window > 0, window factor > 0, 3 <= min fit <= 8, 0 < min slice <= max slice <= 2^60 us: {cfg:?}"
            )));
        }
        Ok(Motion {
            gradients: Gradients::new(cfg.fits),
            length_us: cfg.max_slice_us,
            fit_window_us: cfg.fit_window_us,
            sae: vec![NONE; res.pixels() * if cfg.per_polarity { 2 } else { 1 }],
            cfg,
            res,
            cursor: Cursor::default(),
            open: Open::default(),
        })
    }

    /// The current slice length: `displacement_px` times the median gradient, within the
    /// bounds.
    pub fn slice_us(&self) -> i64 {
        self.length_us
    }

    /// Sets the slice length and the fit window from the current median.
    fn retune(&mut self) {
        let Some(g) = self.gradients.median_us_per_px else {
            return;
        };
        let c = &self.cfg;
        self.length_us = ((c.displacement_px * g) as i64).clamp(c.min_slice_us, c.max_slice_us);
        if let Some(k) = c.window_factor {
            self.fit_window_us = ((k * g) as i64).clamp(c.min_slice_us, c.fit_window_us);
        }
    }
}

impl Slicer for Motion {
    fn push(&mut self, ev: EventSlice<'_>, out: &mut Vec<Slice>) -> Result<()> {
        let w = self.res.width as usize;
        let n = self.res.pixels();
        for i in 0..ev.len() {
            let (t, x, y) = (ev.t[i], ev.x[i], ev.y[i]);
            let prev = self.cursor.last_t;
            self.cursor.check_event(t, x, y, self.res)?;
            let prev = prev.unwrap_or_else(|| {
                self.open.t0 = t;
                t
            });
            let (length, open) = (self.length_us, &mut self.open);
            if open.n > 0 && t > prev && t >= open.t0 + length {
                out.push(open.close((open.t0 + length).max(prev + 1).min(t)));
            }
            if open.n == 0 && t >= open.t0 + length {
                open.t0 = t; // a gap: the slice starts at this event
            }
            let (xu, yu) = (x as usize, y as usize);
            let surface = if self.cfg.per_polarity && ev.on[i] {
                &mut self.sae[n..]
            } else {
                &mut self.sae[..n]
            };
            surface[yu * w + xu] = t;
            let fit = plane_gradient(
                surface,
                w,
                (xu, yu),
                t,
                (self.fit_window_us, self.cfg.min_fit),
                self.cfg.noise_window_us,
            );
            if let Some(Some([a, b])) = fit {
                let g = (a * a + b * b).sqrt();
                if g > 0.0 && self.gradients.push(g) {
                    self.retune();
                }
            }
            self.open.n += 1;
            self.cursor.seen += 1;
        }
        Ok(())
    }

    fn flush(&mut self, out: &mut Vec<Slice>) -> Result<()> {
        if let (true, Some(last)) = (self.open.n > 0, self.cursor.last_t) {
            out.push(self.open.close(last + 1));
        }
        Ok(())
    }

    fn name(&self) -> &'static str {
        "motion"
    }
}
