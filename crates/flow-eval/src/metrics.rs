//! Per-window flow metrics (SNN paper eq. 18 and the tables' outlier share; thesis
//! section 4.4's n-px accuracies) and their aggregation as the mean over windows.

use ndarray::ArrayView2;
use serde::Serialize;
use std::ops::Range;

/// Metrics of one window over its masked pixels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct WindowMetrics {
    /// Average end-point error (eq. 18), pixels.
    pub aee: f64,
    /// Share of pixels with EE > 3 px and EE > 5 % of the GT magnitude (KITTI; the tables' %Outlier).
    pub outliers: f64,
    /// Shares of pixels with EE below 1, 3 (EV-FlowNet's printed "%AEE") and 5 px.
    pub acc1: f64,
    pub acc3: f64,
    pub acc5: f64,
    pub pixels: usize,
}

/// Accumulates end-point errors of one window.
#[derive(Debug, Clone, Default)]
pub struct WindowAccumulator {
    sum_ee: f64,
    n: usize,
    out: usize,
    a1: usize,
    a3: usize,
    a5: usize,
}

impl WindowAccumulator {
    /// Adds one pixel: predicted and ground-truth displacement.
    #[inline]
    pub fn add(&mut self, pu: f32, pv: f32, gu: f32, gv: f32) {
        let ee = ((pu - gu) as f64).hypot((pv - gv) as f64);
        let mag = (gu as f64).hypot(gv as f64);
        self.sum_ee += ee;
        self.n += 1;
        self.out += usize::from(ee > 3.0 && ee > 0.05 * mag);
        self.a1 += usize::from(ee < 1.0);
        self.a3 += usize::from(ee < 3.0);
        self.a5 += usize::from(ee < 5.0);
    }
    /// The window's metrics, `None` when no pixel was scored.
    pub fn finish(&self) -> Option<WindowMetrics> {
        (self.n > 0).then(|| {
            let n = self.n as f64;
            WindowMetrics {
                aee: self.sum_ee / n,
                outliers: self.out as f64 / n,
                acc1: self.a1 as f64 / n,
                acc3: self.a3 as f64 / n,
                acc5: self.a5 as f64 / n,
                pixels: self.n,
            }
        })
    }
}

/// The metrics of one window over the pixels the protocol scores, within rows `rows` and
/// columns `cols`: `mask` true (every pixel without one), the truth finite and not zero
/// in both components (MVSEC marks pixels without truth by zero flow). `pred` and
/// `truth` are `(u, v)`; `None` when no pixel is scored.
pub fn score_window(
    pred: [ArrayView2<'_, f32>; 2],
    truth: [ArrayView2<'_, f32>; 2],
    mask: Option<ArrayView2<'_, bool>>,
    rows: Range<usize>,
    cols: Range<usize>,
) -> Option<WindowMetrics> {
    let mut acc = WindowAccumulator::default();
    for y in rows {
        for x in cols.clone() {
            let (a, b) = (truth[0][[y, x]], truth[1][[y, x]]);
            if mask.as_ref().is_some_and(|m| !m[[y, x]])
                || !a.is_finite()
                || !b.is_finite()
                || (a == 0.0 && b == 0.0)
            {
                continue;
            }
            acc.add(pred[0][[y, x]], pred[1][[y, x]], a, b);
        }
    }
    acc.finish()
}

/// Mean over windows (the reported figure: every window weighs the same).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Aggregate {
    pub aee: f64,
    pub outliers: f64,
    pub acc1: f64,
    pub acc3: f64,
    pub acc5: f64,
    pub windows: usize,
}

pub fn aggregate(w: &[WindowMetrics]) -> Option<Aggregate> {
    if w.is_empty() {
        return None;
    }
    let n = w.len() as f64;
    let mean = |f: fn(&WindowMetrics) -> f64| w.iter().map(f).sum::<f64>() / n;
    Some(Aggregate {
        aee: mean(|m| m.aee),
        outliers: mean(|m| m.outliers),
        acc1: mean(|m| m.acc1),
        acc3: mean(|m| m.acc3),
        acc5: mean(|m| m.acc5),
        windows: w.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::{Array2, array};

    fn views(a: &[Array2<f32>; 2]) -> [ArrayView2<'_, f32>; 2] {
        [a[0].view(), a[1].view()]
    }

    #[test]
    fn a_window_scores_masked_pixels_with_nonzero_finite_truth() {
        let pred = [Array2::<f32>::zeros((2, 2)), Array2::<f32>::zeros((2, 2))];
        let gu = array![[3.0f32, 0.0], [f32::NAN, 4.0]];
        let gv = array![[4.0f32, 0.0], [1.0, 0.0]];
        let truth = [gu, gv];
        // (0, 1) has zero truth, (1, 0) a NaN: two pixels of EE 5 and 4.
        let all = score_window(views(&pred), views(&truth), None, 0..2, 0..2).unwrap();
        assert_eq!((all.pixels, all.aee), (2, 4.5));
        let mask = array![[false, true], [true, true]];
        let m = score_window(views(&pred), views(&truth), Some(mask.view()), 0..2, 0..2);
        assert_eq!(m.map(|m| (m.pixels, m.aee)), Some((1, 4.0)));
        assert!(score_window(views(&pred), views(&truth), None, 0..1, 1..2).is_none());
    }
}
