//! Slice quality.
//!
//! *Entropy difference* (slicing paper section 3.2): the slice's virtual frame (event
//! counts) and the edges of the APS frame nearest in time (Sobel gradient magnitude),
//! their information entropies, and the absolute difference. The paper does not fix the
//! normalisation. Here an image is read as a distribution over its pixels,
//! `p(x, y) = I(x, y) / Σ I`, and its entropy `-Σ p log2 p` is divided by `log2` of the
//! pixel count, so it lies in [0, 1] (1: intensity spread evenly over the frame). A
//! 256-bin gray-level histogram, the other common reading, was tried first and dropped: on
//! sparse event frames against dense edge images it measures little but their sparsity
//! (every slicer scored within 0.001 of every other on the real recording).
//!
//! *Precision / recall / F1* against a simulator's sharp edge map at the slice's end: a
//! slice pixel with an event is correct if an edge pixel lies within `tolerance` pixels
//! (Chebyshev distance); an edge pixel is found if an event pixel lies within it.

use crate::Slice;
use dvs_events::{EventBuffer, Frame, Resolution, repr};
use ndarray::Array2;

/// Shannon entropy in bits of a histogram, divided by 8 (so 256 bins give [0, 1]).
pub fn entropy_of_histogram(hist: &[u32; 256]) -> f64 {
    let n: u64 = hist.iter().map(|&c| c as u64).sum();
    if n == 0 {
        return 0.0;
    }
    let h: f64 = hist
        .iter()
        .filter(|&&c| c > 0)
        .map(|&c| {
            let p = c as f64 / n as f64;
            -p * p.log2()
        })
        .sum();
    h / 8.0
}

/// Normalised spatial entropy of a non-negative image (see the module documentation).
pub fn image_entropy(img: &Array2<f32>) -> f64 {
    let total: f64 = img.iter().map(|&v| v.max(0.0) as f64).sum();
    if total <= 0.0 || img.len() < 2 {
        return 0.0;
    }
    let h: f64 = img
        .iter()
        .filter(|&&v| v > 0.0)
        .map(|&v| {
            let p = v as f64 / total;
            -p * p.log2()
        })
        .sum();
    h / (img.len() as f64).log2()
}

/// Sobel gradient magnitude of an 8-bit frame.
pub fn sobel(frame: &Frame) -> Array2<f32> {
    let img = frame.image.mapv(f32::from);
    let (h, w) = img.dim();
    Array2::from_shape_fn((h, w), |(y, x)| {
        if x == 0 || y == 0 || x + 1 >= w || y + 1 >= h {
            return 0.0;
        }
        let p =
            |dy: isize, dx: isize| img[[(y as isize + dy) as usize, (x as isize + dx) as usize]];
        let gx = p(-1, 1) + 2.0 * p(0, 1) + p(1, 1) - p(-1, -1) - 2.0 * p(0, -1) - p(1, -1);
        let gy = p(1, -1) + 2.0 * p(1, 0) + p(1, 1) - p(-1, -1) - 2.0 * p(-1, 0) - p(-1, 1);
        (gx * gx + gy * gy).sqrt()
    })
}

/// Entropy of each slice's virtual frame, of the nearest APS frame's edges, and their
/// absolute difference; `None` where a slice has no frame to compare with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EntropyRow {
    pub t: i64,
    pub slice: f64,
    pub aps: f64,
    pub diff: f64,
}

/// The paper's metric for every slice; frames must be sorted by time.
pub fn entropy_differences(
    events: &EventBuffer,
    res: Resolution,
    slices: &[Slice],
    frames: &[Frame],
) -> Vec<EntropyRow> {
    if frames.is_empty() {
        return Vec::new();
    }
    let aps: Vec<f64> = frames.iter().map(|f| image_entropy(&sobel(f))).collect();
    let times: Vec<i64> = frames.iter().map(|f| f.t).collect();
    slices
        .iter()
        .filter_map(|s| {
            let ev = events.get_range(s.start..s.end)?;
            let vf = repr::virtual_frame(ev, res).ok()?;
            let mid = (s.t0 + s.t1) / 2;
            let k = times.partition_point(|&t| t < mid);
            let best = [k.saturating_sub(1), k.min(times.len() - 1)]
                .into_iter()
                .min_by_key(|&i| (times[i] - mid).abs())?;
            let h = image_entropy(&vf);
            Some(EntropyRow {
                t: mid,
                slice: h,
                aps: aps[best],
                diff: (h - aps[best]).abs(),
            })
        })
        .collect()
}

/// Precision, recall and F1 of a slice's event pixels against an edge map.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EdgeScore {
    pub precision: f64,
    pub recall: f64,
    pub f1: f64,
}

fn dilate(m: &Array2<bool>, r: usize) -> Array2<bool> {
    let (h, w) = m.dim();
    let mut out = Array2::from_elem((h, w), false);
    for ((y, x), &v) in m.indexed_iter() {
        if v {
            for yy in y.saturating_sub(r)..(y + r + 1).min(h) {
                for xx in x.saturating_sub(r)..(x + r + 1).min(w) {
                    out[[yy, xx]] = true;
                }
            }
        }
    }
    out
}

/// Scores the event pixels of `slice` against `edges` (shape height x width).
pub fn edge_score(
    events: &EventBuffer,
    slice: &Slice,
    edges: &Array2<bool>,
    tolerance: usize,
) -> Option<EdgeScore> {
    let (h, w) = edges.dim();
    let mut ev = Array2::from_elem((h, w), false);
    for e in events.get_range(slice.start..slice.end)?.iter() {
        if (e.y as usize) < h && (e.x as usize) < w {
            ev[[e.y as usize, e.x as usize]] = true;
        }
    }
    let (de, dg) = (dilate(edges, tolerance), dilate(&ev, tolerance));
    let n_ev = ev.iter().filter(|&&v| v).count();
    let n_g = edges.iter().filter(|&&v| v).count();
    let tp_e = ev.iter().zip(&de).filter(|(a, b)| **a && **b).count();
    let tp_g = edges.iter().zip(&dg).filter(|(a, b)| **a && **b).count();
    let precision = if n_ev > 0 {
        tp_e as f64 / n_ev as f64
    } else {
        0.0
    };
    let recall = if n_g > 0 {
        tp_g as f64 / n_g as f64
    } else {
        0.0
    };
    let f1 = if precision + recall > 0.0 {
        2.0 * precision * recall / (precision + recall)
    } else {
        0.0
    };
    Some(EdgeScore {
        precision,
        recall,
        f1,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn entropies_of_known_images() {
        // One bright pixel: no uncertainty. Uniform: the maximum, 1.
        let mut a = Array2::<f32>::zeros((4, 4));
        a[[1, 2]] = 5.0;
        assert_eq!(image_entropy(&a), 0.0);
        assert!((image_entropy(&Array2::from_elem((4, 4), 3.0)) - 1.0).abs() < 1e-12);
        // Two equal pixels of 16: 1 bit of log2(16) = 4 bits.
        a[[3, 3]] = 5.0;
        assert!((image_entropy(&a) - 0.25).abs() < 1e-12);
        let mut h = [0u32; 256];
        h[0] = 1;
        h[255] = 1;
        assert!((entropy_of_histogram(&h) - 1.0 / 8.0).abs() < 1e-12);
    }

    #[test]
    fn edge_score_counts_with_tolerance() {
        use dvs_events::{Event, Polarity};
        let mut edges = Array2::from_elem((5, 5), false);
        edges[[2, 1]] = true;
        edges[[2, 3]] = true;
        let ev: EventBuffer = [(2u16, 2u16), (0, 4)]
            .into_iter()
            .map(|(x, y)| Event {
                t: 0,
                x,
                y,
                polarity: Polarity::On,
            })
            .collect();
        let s = Slice {
            start: 0,
            end: 2,
            t0: 0,
            t1: 1,
        };
        let sc = edge_score(&ev, &s, &edges, 1).unwrap();
        // (2, 2) is next to both edge pixels; (0, 4) is near none.
        assert_eq!(sc.precision, 0.5);
        assert_eq!(sc.recall, 1.0);
        assert!((sc.f1 - 2.0 / 3.0).abs() < 1e-12);
    }
}

/// Spearman's rank correlation of paired samples (ties take their mean rank; statrs),
/// `None` for fewer than 3 pairs or a constant sample.
pub fn spearman(a: &[f64], b: &[f64]) -> Option<f64> {
    use statrs::statistics::{Data, OrderStatistics, RankTieBreaker};
    let n = a.len().min(b.len());
    if n < 3 {
        return None;
    }
    let ra = Data::new(a[..n].to_vec()).ranks(RankTieBreaker::Average);
    let rb = Data::new(b[..n].to_vec()).ranks(RankTieBreaker::Average);
    let mean = (n as f64 + 1.0) / 2.0;
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in ra.iter().zip(&rb) {
        sab += (x - mean) * (y - mean);
        saa += (x - mean).powi(2);
        sbb += (y - mean).powi(2);
    }
    (saa > 0.0 && sbb > 0.0).then(|| sab / (saa * sbb).sqrt())
}

/// How slice length follows the motion (issue 29), from each slice's duration and its
/// ground-truth mean flow speed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Adaptation {
    /// Spearman's rank correlation of duration and speed (-1: length falls with speed).
    pub spearman: f64,
    /// Mean duration of the fast slices (speed at least 4 x the slow quartile's upper
    /// bound) over the slow ones' (speed at most that bound); `None` without both.
    pub fast_over_slow: Option<f64>,
}

/// [`Adaptation`] of `(duration, speed)` pairs; `None` for fewer than 3 pairs or a
/// constant sample.
pub fn adaptation(pairs: &[(f64, f64)]) -> Option<Adaptation> {
    let (d, s): (Vec<f64>, Vec<f64>) = pairs.iter().copied().unzip();
    let spearman = spearman(&d, &s)?;
    let mut sorted = s.clone();
    sorted.sort_by(f64::total_cmp);
    let slow = sorted[(sorted.len() - 1) / 4];
    let mean_of = |keep: &dyn Fn(f64) -> bool| {
        let v: Vec<f64> = pairs.iter().filter(|p| keep(p.1)).map(|p| p.0).collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    };
    let fast_over_slow = match (mean_of(&|v| v >= 4.0 * slow), mean_of(&|v| v <= slow)) {
        (Some(f), Some(s)) if s > 0.0 && slow > 0.0 => Some(f / s),
        _ => None,
    };
    Some(Adaptation {
        spearman,
        fast_over_slow,
    })
}

/// The mean speed (px/s) of the ground-truth `flow` over slice `s` of `events` (a sensor
/// of `res`), at the pixels its events hit, each once; `None` if none has a finite flow.
/// `flow` is the displacement over the slice's time range.
pub fn mean_speed(
    events: &EventBuffer,
    res: Resolution,
    s: &Slice,
    flow: &dvs_events::FlowField,
) -> Option<f64> {
    let seconds = s.duration_us() as f64 * 1e-6;
    let ev = events.get_range(s.start..s.end)?;
    if seconds <= 0.0 {
        return None;
    }
    let w = res.width as usize;
    let mut hit = vec![false; res.pixels()];
    let (mut sum, mut n) = (0.0, 0usize);
    for (&x, &y) in ev.x.iter().zip(ev.y) {
        let (x, y) = (x as usize, y as usize);
        if std::mem::replace(&mut hit[y * w + x], true) {
            continue;
        }
        let (u, v) = (flow.u[[y, x]], flow.v[[y, x]]);
        if u.is_finite() && v.is_finite() {
            sum += f64::from(u.hypot(v));
            n += 1;
        }
    }
    (n > 0).then(|| sum / n as f64 / seconds)
}

/// The slices covering `n` times spread evenly over the slices' span, each once, in order:
/// every phase of a recording weighs by its duration, not by how many slices cut it.
pub fn spread_in_time(slices: &[Slice], n: i64) -> Vec<&Slice> {
    let (Some(first), Some(last)) = (slices.first(), slices.last()) else {
        return Vec::new();
    };
    let (t0, t1) = (first.t0, last.t1);
    let mut chosen: Vec<usize> = (0..n.max(0))
        .map(|k| t0 + (t1 - t0) * (2 * k + 1) / (2 * n))
        .map(|t| slices.partition_point(|s| s.t1 <= t).min(slices.len() - 1))
        .collect();
    chosen.dedup();
    chosen.into_iter().map(|i| &slices[i]).collect()
}
