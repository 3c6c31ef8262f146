//! A classical event-based baseline for Table 1: Lucas-Kanade (1981) between high-pass
//! filter reconstructions (thesis eq. 4.1) of the event stream at the two frame times.
//! Each reconstruction is smoothed by a 3 x 3 box; the flow solves the 2 x 2 normal
//! equations of the brightness constancy over a `(2r + 1)²` window, refined by
//! `iterations` warps of the second image, and is zero where the structure tensor's
//! smaller eigenvalue is below `min_eig` (no texture: the aperture problem).

use crate::{Error, Result};
use dvs_events::repr::HighPassFilter;
use dvs_events::{EventSlice, Resolution};

/// Lucas-Kanade settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LkConfig {
    /// High-pass cut-off α, rad/s.
    pub alpha: f64,
    pub radius: usize,
    pub iterations: usize,
    pub min_eig: f32,
}

impl Default for LkConfig {
    fn default() -> Self {
        LkConfig {
            alpha: 10.0,
            radius: 3,
            iterations: 3,
            min_eig: 1e-3,
        }
    }
}

fn box3(img: &[f32], h: usize, w: usize) -> Vec<f32> {
    let mut out = vec![0f32; h * w];
    for y in 0..h {
        for x in 0..w {
            let (mut s, mut n) = (0.0, 0.0);
            for yy in y.saturating_sub(1)..(y + 2).min(h) {
                for xx in x.saturating_sub(1)..(x + 2).min(w) {
                    s += img[yy * w + xx];
                    n += 1.0;
                }
            }
            out[y * w + x] = s / n;
        }
    }
    out
}

/// `img` (`h x w`) sampled at `(x + u, y + v)` for the flow `[2, h, w]`, bilinear between
/// the four neighbours, and whether all four lie inside the image (0 where not). The
/// same sampling, float for float, as the photometric loss's warp
/// (`stbp_autograd::Tape::warp` and `warp_mask`); flow-net's tests hold the two equal.
pub fn warp(img: &[f32], flow: &[f32], h: usize, w: usize) -> (Vec<f32>, Vec<bool>) {
    let mut out = vec![0f32; h * w];
    let mut inside = vec![false; h * w];
    for y in 0..h {
        for x in 0..w {
            let k = y * w + x;
            let (sx, sy) = (x as f32 + flow[k], y as f32 + flow[h * w + k]);
            if !(sx >= 0.0 && sy >= 0.0 && sx <= (w - 1) as f32 && sy <= (h - 1) as f32) {
                continue;
            }
            let (x0, y0) = (
                (sx as usize).min(w.saturating_sub(2)),
                (sy as usize).min(h.saturating_sub(2)),
            );
            let (ax, ay) = (sx - x0 as f32, sy - y0 as f32);
            let top = img[y0 * w + x0] * (1.0 - ax) + img[y0 * w + x0 + 1] * ax;
            let bot = img[(y0 + 1) * w + x0] * (1.0 - ax) + img[(y0 + 1) * w + x0 + 1] * ax;
            out[k] = top * (1.0 - ay) + bot * ay;
            inside[k] = true;
        }
    }
    (out, inside)
}

/// Dense Lucas-Kanade flow `[2, H, W]` from image `a` to image `b`.
pub fn lucas_kanade(a: &[f32], b: &[f32], h: usize, w: usize, cfg: &LkConfig) -> Result<Vec<f32>> {
    for (what, img) in [
        ("Lucas-Kanade's first image", a),
        ("Lucas-Kanade's second image", b),
    ] {
        if img.len() != h * w || h < 2 || w < 2 {
            return Err(Error::Invalid(format!(
                "{what}: {} values for a {h} x {w} image (at least 2 x 2)",
                img.len()
            )));
        }
    }
    let (a, b) = (box3(a, h, w), box3(b, h, w));
    let grad = |img: &[f32], y: usize, x: usize| -> (f32, f32) {
        let at = |yy: usize, xx: usize| img[yy * w + xx];
        let gx = (at(y, (x + 1).min(w - 1)) - at(y, x.saturating_sub(1))) / 2.0;
        let gy = (at((y + 1).min(h - 1), x) - at(y.saturating_sub(1), x)) / 2.0;
        (gx, gy)
    };
    let mut flow = vec![0f32; 2 * h * w];
    let r = cfg.radius as isize;
    for _ in 0..cfg.iterations.max(1) {
        // b warped by the current flow, bilinear as the loss's warp samples it.
        let (warped, inside) = warp(&b, &flow, h, w);
        let mut next = flow.clone();
        for y in 0..h {
            for x in 0..w {
                let (mut sxx, mut sxy, mut syy, mut sxt, mut syt) = (0f32, 0f32, 0f32, 0f32, 0f32);
                for dy in -r..=r {
                    for dx in -r..=r {
                        let (yy, xx) = (y as isize + dy, x as isize + dx);
                        if yy < 0 || xx < 0 || yy >= h as isize || xx >= w as isize {
                            continue;
                        }
                        let (yy, xx) = (yy as usize, xx as usize);
                        let k = yy * w + xx;
                        if !inside[k] {
                            continue;
                        }
                        let (gx, gy) = grad(&a, yy, xx);
                        let it = warped[k] - a[k];
                        sxx += gx * gx;
                        sxy += gx * gy;
                        syy += gy * gy;
                        sxt += gx * it;
                        syt += gy * it;
                    }
                }
                let tr = sxx + syy;
                let det = sxx * syy - sxy * sxy;
                let min_eig = tr / 2.0 - ((tr * tr / 4.0 - det).max(0.0)).sqrt();
                if min_eig < cfg.min_eig || det.abs() < 1e-12 {
                    continue;
                }
                let du = -(syy * sxt - sxy * syt) / det;
                let dv = -(sxx * syt - sxy * sxt) / det;
                let k = y * w + x;
                next[k] += du.clamp(-2.0, 2.0);
                next[h * w + k] += dv.clamp(-2.0, 2.0);
            }
        }
        flow = next;
    }
    Ok(flow)
}

/// Runs the high-pass filter over a recording's events and predicts each frame
/// interval's flow.
#[derive(Debug)]
pub struct HpfLk {
    filter: HighPassFilter,
    fed: usize,
    height: usize,
    width: usize,
    pub config: LkConfig,
}

impl HpfLk {
    /// For a recording on `res` whose events begin at `t_start` (µs).
    pub fn new(res: Resolution, t_start: i64, config: LkConfig) -> Self {
        HpfLk {
            filter: HighPassFilter::new(res, config.alpha, t_start),
            fed: 0,
            height: usize::from(res.height),
            width: usize::from(res.width),
            config,
        }
    }
    /// Flow `[2, H, W]` from `t0` to `t1` (µs); `events` is the whole recording, the
    /// same slice at every call, and the intervals come in time order.
    pub fn predict(&mut self, events: EventSlice<'_>, t0: i64, t1: i64) -> Result<Vec<f32>> {
        let upto = |t: i64| events.t.partition_point(|&x| x < t);
        let mut image_at = |t: i64| -> Result<Vec<f32>> {
            let end = upto(t);
            if end > self.fed {
                self.filter.update(
                    events
                        .get_range(self.fed..end)
                        .unwrap_or_else(|| EventSlice::empty()),
                )?;
                self.fed = end;
            }
            Ok(self.filter.image_at(t).iter().copied().collect())
        };
        let a = image_at(t0)?;
        let b = image_at(t1)?;
        lucas_kanade(&a, &b, self.height, self.width, &self.config)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lucas_kanade_recovers_a_subpixel_shift_of_a_smooth_pattern() {
        let (h, w) = (32, 32);
        let img = |dx: f32, dy: f32| -> Vec<f32> {
            (0..h * w)
                .map(|k| {
                    let (y, x) = ((k / w) as f32 - dy, (k % w) as f32 - dx);
                    (x * 0.35).sin() * (y * 0.3).cos()
                })
                .collect()
        };
        // b(x) = a(x - d): the pattern moved by d = (0.6, -0.4).
        let (a, b) = (img(0.0, 0.0), img(0.6, -0.4));
        let f = lucas_kanade(&a, &b, h, w, &LkConfig::default()).unwrap();
        let k = 16 * w + 16;
        assert!((f[k] - 0.6).abs() < 0.1, "u = {}", f[k]);
        assert!((f[h * w + k] + 0.4).abs() < 0.1, "v = {}", f[h * w + k]);
        // A flat image has no texture: zero flow.
        let flat = vec![0.5f32; h * w];
        assert!(
            lucas_kanade(&flat, &flat, h, w, &LkConfig::default())
                .unwrap()
                .iter()
                .all(|v| *v == 0.0)
        );
    }
}
