//! Slice quality.
//!
//! *Entropy difference* (slicing paper section 3.2): the slice's virtual frame and the
//! edges of the APS frame nearest in time, each as an 8-bit image, their information
//! entropies, and the absolute difference. The paper does not fix the normalisation; here
//! each image is scaled so its largest value is 255 (the virtual frame from event counts,
//! the edge image from the Sobel gradient magnitude), entropy is taken over the 256-bin
//! histogram of all pixels in bits and divided by 8, so it lies in [0, 1].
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

/// Normalised entropy of a non-negative image scaled so its maximum is 255.
pub fn image_entropy(img: &Array2<f32>) -> f64 {
    let m = img.iter().fold(0f32, |a, &b| a.max(b));
    let mut hist = [0u32; 256];
    for &v in img {
        let q = if m > 0.0 {
            (255.0 * v / m).round() as usize
        } else {
            0
        };
        hist[q.min(255)] += 1;
    }
    entropy_of_histogram(&hist)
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
