//! Flow quality without ground truth, for any recording: how sharp the window's events
//! become when each is moved along the flow to the window's end.
//!
//! - **FWL**, the flow warp loss (Stoffregen, Scheerlinck et al., ECCV 2020, section
//!   4.1): the spatial variance of the image of warped events over that of the image of
//!   the same events unwarped. Zero flow scores 1; higher is better.
//! - **RSAT**, the ratio of squared average timestamps (Hagenaars, Paredes-Vallés and de
//!   Croon, NeurIPS 2021): per polarity, the image of the events' mean normalised
//!   timestamp at each pixel they warp to; its sum of squares over the pixels hit, for the
//!   flow over that for zero flow. Zero flow scores 1; lower is better.
//!
//! An event at `(x, y)` and time `t` of a window `[t0, t1]` with displacement `(u, v)`
//! over the window at its pixel lands at `(x, y) + (1 - s) (u, v)`, `s = (t - t0) / (t1 -
//! t0)`, rounded to the nearest pixel (as tudelft/event_flow's metrics do); events landing
//! outside the frame drop out. Events outside `[t0, t1]`, outside the frame, or at pixels
//! where the flow is not finite (a GT field's holes) are left out of both images, so that a
//! flow and zero flow are scored on the same events.
//!
//! Both assume motion along straight lines at constant speed over the window: where the
//! velocity changes inside it, or the flow is below about a pixel (rounding), even the
//! exact flow scores about 1.

use dvs_events::{EventSlice, FlowField, Polarity};

use crate::{Error, Result};

/// One window's FWL and RSAT.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct WarpQuality {
    pub fwl: f64,
    pub rsat: f64,
    /// Events scored.
    pub events: usize,
}

/// Per-pixel images of one warp: event counts (both polarities), and per polarity the
/// count and the sum of normalised timestamps.
struct Images {
    count: Vec<f64>,
    pol_count: [Vec<f64>; 2],
    pol_time: [Vec<f64>; 2],
}

impl Images {
    fn new(n: usize) -> Self {
        Images {
            count: vec![0.0; n],
            pol_count: [vec![0.0; n], vec![0.0; n]],
            pol_time: [vec![0.0; n], vec![0.0; n]],
        }
    }

    fn add(&mut self, i: usize, polarity: Polarity, s: f64) {
        let p = usize::from(polarity == Polarity::Off);
        self.count[i] += 1.0;
        self.pol_count[p][i] += 1.0;
        self.pol_time[p][i] += s;
    }

    fn variance(&self) -> f64 {
        let n = self.count.len().max(1) as f64;
        let mean = self.count.iter().sum::<f64>() / n;
        self.count.iter().map(|c| (c - mean).powi(2)).sum::<f64>() / n
    }

    /// Σ over polarities and pixels of the squared mean timestamp, over the pixels where
    /// either polarity has an event.
    fn squared_average_timestamps(&self) -> f64 {
        let mut sum = 0.0;
        for (count, time) in self.pol_count.iter().zip(&self.pol_time) {
            for (c, t) in count.iter().zip(time) {
                if *c > 0.0 {
                    sum += (t / c).powi(2);
                }
            }
        }
        let hit = self.count.iter().filter(|&&c| c > 0.0).count();
        sum / hit.max(1) as f64
    }
}

/// FWL and RSAT of `flow` on the window's `events` (full-frame coordinates); `None` when
/// no event is scored or the unwarped image is flat.
pub fn warp_quality(flow: &FlowField, events: EventSlice<'_>) -> Result<Option<WarpQuality>> {
    let (h, w) = flow.u.dim();
    if flow.v.dim() != (h, w) {
        return Err(Error::Shape {
            what: "flow v",
            expected: (h, w),
            got: flow.v.dim(),
        });
    }
    if flow.t1 <= flow.t0 {
        return Err(Error::Invalid(format!(
            "window [{}, {}] µs is empty",
            flow.t0, flow.t1
        )));
    }
    let span = (flow.t1 - flow.t0) as f64;
    let mut warped = Images::new(h * w);
    let mut still = Images::new(h * w);
    let mut scored = 0usize;
    for e in events.iter() {
        let (x, y) = (usize::from(e.x), usize::from(e.y));
        if x >= w || y >= h || e.t < flow.t0 || e.t > flow.t1 {
            continue;
        }
        let (u, v) = (flow.u[[y, x]], flow.v[[y, x]]);
        if !u.is_finite() || !v.is_finite() {
            continue;
        }
        let s = (e.t - flow.t0) as f64 / span;
        scored += 1;
        still.add(y * w + x, e.polarity, s);
        let xw = (x as f64 + (1.0 - s) * f64::from(u)).round();
        let yw = (y as f64 + (1.0 - s) * f64::from(v)).round();
        if (0.0..w as f64).contains(&xw) && (0.0..h as f64).contains(&yw) {
            warped.add(yw as usize * w + xw as usize, e.polarity, s);
        }
    }
    let (var0, sat0) = (still.variance(), still.squared_average_timestamps());
    if scored == 0 || var0 <= 0.0 || sat0 <= 0.0 {
        return Ok(None);
    }
    Ok(Some(WarpQuality {
        fwl: warped.variance() / var0,
        rsat: warped.squared_average_timestamps() / sat0,
        events: scored,
    }))
}

/// The mean FWL and RSAT over windows.
pub fn mean_quality(windows: &[WarpQuality]) -> Option<(f64, f64)> {
    let n = windows.len();
    (n > 0).then(|| {
        let f = windows.iter().map(|q| q.fwl).sum::<f64>() / n as f64;
        let r = windows.iter().map(|q| q.rsat).sum::<f64>() / n as f64;
        (f, r)
    })
}
