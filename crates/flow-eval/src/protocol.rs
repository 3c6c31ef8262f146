//! The MVSEC evaluation protocol (EV-FlowNet / Spike-FlowNet convention), every option
//! explicit: central crop (rows 2..258, cols 45..301 of the 260 x 346 frame), pixels with
//! at least one event in the window, finite and non-zero GT, the top 190 rows of the crop
//! for outdoor sequences, windows before the first GT timestamp skipped and counted, GT
//! for the window by [`crate::gt::gt_for_window`] (dt = 1 or 4 frames).

use crate::error::{Error, Result};
use crate::gt::{NoGt, gt_for_window};
use crate::metrics::{Aggregate, WindowMetrics, aggregate, score_window};
use dvs_events::{EventSlice, FlowField};
use ndarray::Array2;
use serde::Serialize;

/// A rectangle of rows `r0..r1` and columns `c0..c1`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Crop {
    pub rows: (usize, usize),
    pub cols: (usize, usize),
}

impl Crop {
    /// MVSEC's central 256 x 256.
    pub const MVSEC: Crop = Crop {
        rows: (2, 258),
        cols: (45, 301),
    };
}

/// Evaluation options; [`EvalConfig::mvsec`] is the protocol of the tables.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalConfig {
    pub crop: Option<Crop>,
    /// Score only pixels with at least one event in the window.
    pub event_mask: bool,
    /// Score only the first rows of the (cropped) frame: 190 for outdoor (car hood).
    pub top_rows: Option<usize>,
    /// Prediction window in APS frames (1 or 4).
    pub dt_frames: usize,
}

impl EvalConfig {
    pub fn mvsec(outdoor: bool, dt_frames: usize) -> Self {
        EvalConfig {
            crop: Some(Crop::MVSEC),
            event_mask: true,
            top_rows: outdoor.then_some(190),
            dt_frames,
        }
    }
    /// One line stating every option, for reports.
    pub fn describe(&self) -> String {
        format!(
            "crop {}, event mask {}, scored rows {}, dt = {} frame(s), GT finite and non-zero, windows before the first GT skipped",
            self.crop.map_or("none".into(), |c| format!(
                "rows {}..{} cols {}..{}",
                c.rows.0, c.rows.1, c.cols.0, c.cols.1
            )),
            if self.event_mask { "on" } else { "off" },
            self.top_rows.map_or("all".into(), |r| format!("top {r}")),
            self.dt_frames
        )
    }
}

/// Accumulates windows of one sequence.
#[derive(Debug, Clone)]
pub struct Evaluator {
    pub config: EvalConfig,
    windows: Vec<WindowMetrics>,
    /// Windows skipped because they start before the first GT timestamp.
    pub skipped_before_gt: usize,
    /// Windows with no GT after them, or with no scored pixel.
    pub skipped_other: usize,
}

/// The pixels of an `h x w` frame with at least one of `events` (the protocol's event
/// mask; events outside the frame are ignored).
pub fn event_pixels(events: EventSlice<'_>, h: usize, w: usize) -> Array2<bool> {
    let mut fired = Array2::from_elem((h, w), false);
    for e in events.iter() {
        if let Some(f) = fired.get_mut([usize::from(e.y), usize::from(e.x)]) {
            *f = true;
        }
    }
    fired
}

impl Evaluator {
    pub fn new(config: EvalConfig) -> Self {
        Evaluator {
            config,
            windows: Vec::new(),
            skipped_before_gt: 0,
            skipped_other: 0,
        }
    }

    /// Scores a predicted displacement `pred` over `[pred.t0, pred.t1]` against `gt`,
    /// masking by the window's `events` (full-frame coordinates). Returns the window's
    /// metrics, or `None` when skipped.
    pub fn add(
        &mut self,
        pred: &FlowField,
        events: EventSlice<'_>,
        gt: &[FlowField],
    ) -> Result<Option<WindowMetrics>> {
        let (gu, gv) = match gt_for_window(gt, pred.t0, pred.t1)? {
            Ok(g) => g,
            Err(NoGt::BeforeFirst) => {
                self.skipped_before_gt += 1;
                return Ok(None);
            }
            Err(NoGt::AfterLast) => {
                self.skipped_other += 1;
                return Ok(None);
            }
        };
        let (h, w) = gu.dim();
        if pred.u.dim() != (h, w) || pred.v.dim() != (h, w) {
            return Err(Error::Shape {
                what: "prediction",
                expected: (h, w),
                got: pred.u.dim(),
            });
        }
        let has_event = self.config.event_mask.then(|| event_pixels(events, h, w));
        let c = self.config.crop.unwrap_or(Crop {
            rows: (0, h),
            cols: (0, w),
        });
        if c.rows.1 > h || c.cols.1 > w || c.rows.0 >= c.rows.1 || c.cols.0 >= c.cols.1 {
            return Err(Error::Invalid(format!(
                "crop {c:?} does not fit a {h} x {w} frame"
            )));
        }
        let r_end = self
            .config
            .top_rows
            .map_or(c.rows.1, |r| (c.rows.0 + r).min(c.rows.1));
        let m = score_window(
            [pred.u.view(), pred.v.view()],
            [gu.view(), gv.view()],
            has_event.as_ref().map(|m| m.view()),
            c.rows.0..r_end,
            c.cols.0..c.cols.1,
        );
        match m {
            Some(m) => self.windows.push(m),
            None => self.skipped_other += 1,
        }
        Ok(m)
    }

    pub fn windows(&self) -> &[WindowMetrics] {
        &self.windows
    }

    pub fn aggregate(&self) -> Option<Aggregate> {
        aggregate(&self.windows)
    }
}
