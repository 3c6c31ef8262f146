//! A minimal line plot to PNG (loss curves): each series scaled into a shared range, drawn
//! over a light grid. Hand-written because a plotting crate (plotters) would bring font
//! and drawing backends for two polylines.

use crate::Result;
use std::path::Path;

const W: usize = 480;
const H: usize = 300;
const M: usize = 24;

/// Draws `series` (values by index, NaN skipped) with their RGB colours into `path`.
pub fn curves(path: &Path, series: &[(&[f64], [u8; 3])]) -> Result<()> {
    let mut img = vec![255u8; W * H * 3];
    let finite = series
        .iter()
        .flat_map(|(s, _)| s.iter().copied())
        .filter(|v| v.is_finite());
    let (lo, hi) = finite.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    let (lo, hi) = if lo.is_finite() && hi > lo {
        (lo, hi)
    } else {
        (lo.min(0.0), lo.max(0.0) + 1.0)
    };
    let n = series
        .iter()
        .map(|(s, _)| s.len())
        .max()
        .unwrap_or(0)
        .max(2);
    let mut put = |x: usize, y: usize, c: [u8; 3]| {
        if x < W && y < H {
            img[(y * W + x) * 3..][..3].copy_from_slice(&c);
        }
    };
    for k in 0..=4 {
        let y = M + k * (H - 2 * M) / 4;
        for x in M..W - M {
            put(x, y, [225, 225, 225]);
        }
    }
    for y in M..H - M {
        put(M, y, [120, 120, 120]);
    }
    let px = |i: usize, v: f64| -> (f64, f64) {
        (
            M as f64 + i as f64 * (W - 2 * M) as f64 / (n - 1) as f64,
            (H - M) as f64 - (v - lo) / (hi - lo) * (H - 2 * M) as f64,
        )
    };
    for (s, c) in series {
        let pts: Vec<(f64, f64)> = s
            .iter()
            .enumerate()
            .filter(|(_, v)| v.is_finite())
            .map(|(i, &v)| px(i, v))
            .collect();
        for p in &pts {
            for dy in -2i64..=2 {
                for dx in -2i64..=2 {
                    put((p.0 as i64 + dx) as usize, (p.1 as i64 + dy) as usize, *c);
                }
            }
        }
        for w in pts.windows(2) {
            let steps = ((w[1].0 - w[0].0).abs().max((w[1].1 - w[0].1).abs()) as usize).max(1);
            for k in 0..=steps {
                let t = k as f64 / steps as f64;
                let (x, y) = (
                    w[0].0 + t * (w[1].0 - w[0].0),
                    w[0].1 + t * (w[1].1 - w[0].1),
                );
                put(x as usize, y as usize, *c);
                put(x as usize, y as usize + 1, *c);
            }
        }
    }
    Ok(dvs_events::png::save_rgb(path, W as u32, H as u32, &img)?)
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_curve_is_drawn_in_its_colour() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("c.png");
        super::curves(&p, &[(&[3.0, 2.0, 1.5, f64::NAN, 1.0], [200, 0, 0])]).unwrap();
        let img = image::open(&p).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (480, 300));
        assert!(img.pixels().any(|p| p.0 == [200, 0, 0]));
    }
}
