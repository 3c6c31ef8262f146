//! Procedural textures with edges at several scales and contrasts, generated once into
//! tileable rasters (1 texel per local pixel) and sampled bilinearly while rendering.
//! Hard edges (stripes, checker, blob rims) are drawn with a one-texel linear ramp, so
//! the raster carries no aliasing of its own.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// A texture description (intensities in [0, 1]: `mean ± contrast / 2`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Texture {
    Constant {
        value: f64,
    },
    /// Fractal value noise: `octaves` layers, the first with cells of `scale` pixels.
    ValueNoise {
        scale: f64,
        #[serde(default = "three")]
        octaves: u32,
        mean: f64,
        contrast: f64,
    },
    /// Parallel bars of `period` pixels at `angle` radians.
    Stripes {
        period: f64,
        #[serde(default)]
        angle: f64,
        mean: f64,
        contrast: f64,
    },
    /// Squares of `size` pixels.
    Checker {
        size: f64,
        mean: f64,
        contrast: f64,
    },
    /// `count` random discs of about `radius` pixels, lighter or darker than `mean`.
    Blobs {
        count: u32,
        radius: f64,
        mean: f64,
        contrast: f64,
    },
}

fn three() -> u32 {
    3
}

/// A periodic raster of intensities.
#[derive(Debug, Clone)]
pub struct Raster {
    pub size: usize,
    pub data: Vec<f32>,
}

#[inline]
fn hash2(x: i64, y: i64, k: u64, seed: u64) -> f64 {
    let mut z = seed
        ^ (x as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (y as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ k.wrapping_mul(0x1656_67B1_9E37_79F9);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 53) as f64
}

#[inline]
fn smooth(t: f64) -> f64 {
    t * t * (3.0 - 2.0 * t)
}

/// A square wave in [-1, 1] of period 1 with one-texel ramps (`ramp` in periods).
#[inline]
fn soft_square(phase: f64, ramp: f64) -> f64 {
    let f = phase.rem_euclid(1.0);
    let r = ramp.clamp(1e-6, 0.25);
    // Distance to the nearest edge at 0, 0.5 or 1, signed by the half we are in.
    let d = if f < 0.5 {
        (f.min(0.5 - f)) / r
    } else {
        -((f - 0.5).min(1.0 - f)) / r
    };
    d.clamp(-1.0, 1.0)
}

impl Texture {
    /// Renders the texture into a periodic raster of `size` (rounded up to a power of two)
    /// texels a side.
    pub fn raster(&self, size: usize, seed: u64) -> Raster {
        let size = size.max(2).next_power_of_two();
        let n = size as f64;
        let (mean, contrast) = match *self {
            Texture::Constant { value } => (value, 0.0),
            Texture::ValueNoise { mean, contrast, .. }
            | Texture::Stripes { mean, contrast, .. }
            | Texture::Checker { mean, contrast, .. }
            | Texture::Blobs { mean, contrast, .. } => (mean, contrast),
        };
        let mut pattern = vec![0f64; size * size];
        match *self {
            Texture::Constant { .. } => {}
            Texture::ValueNoise { scale, octaves, .. } => {
                let mut amp = 1.0;
                let mut norm = 0.0;
                for k in 0..octaves.max(1) {
                    // Integer number of cells per tile keeps the noise periodic.
                    let cells = (n / (scale / f64::from(1u32 << k)).max(2.0))
                        .round()
                        .max(1.0) as i64;
                    let cell = n / cells as f64;
                    // Rows in parallel: each texel depends on its coordinates alone.
                    pattern
                        .par_chunks_mut(size)
                        .enumerate()
                        .for_each(|(y, row)| {
                            for (x, p) in row.iter_mut().enumerate() {
                                let (u, v) = (x as f64 / cell, y as f64 / cell);
                                let (ix, iy) = (u.floor() as i64, v.floor() as i64);
                                let (fx, fy) = (smooth(u - ix as f64), smooth(v - iy as f64));
                                let h = |a: i64, b: i64| {
                                    hash2(a.rem_euclid(cells), b.rem_euclid(cells), k as u64, seed)
                                };
                                let top = h(ix, iy) * (1.0 - fx) + h(ix + 1, iy) * fx;
                                let bot = h(ix, iy + 1) * (1.0 - fx) + h(ix + 1, iy + 1) * fx;
                                *p += amp * (2.0 * (top * (1.0 - fy) + bot * fy) - 1.0);
                            }
                        });
                    norm += amp;
                    amp *= 0.5;
                }
                // Stretch to use the full contrast.
                let m = pattern.iter().fold(0f64, |a, &b| a.max(b.abs())).max(1e-9);
                let _ = norm;
                pattern.iter_mut().for_each(|p| *p /= m);
            }
            Texture::Stripes { period, angle, .. } => {
                // Snap the period so a whole number of bars fits the tile along each axis.
                let (s, c) = angle.sin_cos();
                let kx = (n * c / period).round();
                let ky = (n * s / period).round();
                let p = n / (kx * kx + ky * ky).sqrt().max(1.0);
                for y in 0..size {
                    for x in 0..size {
                        let phase = (kx * x as f64 + ky * y as f64) / n;
                        pattern[y * size + x] = soft_square(phase, 0.5 / p);
                    }
                }
            }
            Texture::Checker { size: sq, .. } => {
                let cells = (n / sq).round().max(1.0);
                let ramp = 0.5 * cells / n;
                for y in 0..size {
                    for x in 0..size {
                        let a = soft_square(x as f64 * cells / (2.0 * n), ramp);
                        let b = soft_square(y as f64 * cells / (2.0 * n), ramp);
                        pattern[y * size + x] = a * b;
                    }
                }
            }
            Texture::Blobs { count, radius, .. } => {
                for k in 0..count {
                    let cx = hash2(k as i64, 0, 1, seed) * n;
                    let cy = hash2(k as i64, 0, 2, seed) * n;
                    let r = radius * (0.5 + hash2(k as i64, 0, 3, seed));
                    let sign = if hash2(k as i64, 0, 4, seed) < 0.5 {
                        -1.0
                    } else {
                        1.0
                    };
                    let reach = (r + 2.0).ceil() as i64;
                    for dy in -reach..=reach {
                        for dx in -reach..=reach {
                            let (px, py) = (cx.floor() as i64 + dx, cy.floor() as i64 + dy);
                            let d = ((px as f64 + 0.5 - cx).powi(2)
                                + (py as f64 + 0.5 - cy).powi(2))
                            .sqrt();
                            let cover = (r - d + 0.5).clamp(0.0, 1.0);
                            if cover > 0.0 {
                                let i = py.rem_euclid(size as i64) as usize * size
                                    + px.rem_euclid(size as i64) as usize;
                                pattern[i] = (pattern[i] + sign * cover).clamp(-1.0, 1.0);
                            }
                        }
                    }
                }
            }
        }
        let data = pattern
            .iter()
            .map(|&p| (mean + 0.5 * contrast * p).clamp(0.0, 1.0) as f32)
            .collect();
        Raster { size, data }
    }
}

impl Raster {
    /// Bilinear sample at texel coordinates `(u, v)`, wrapping around. The size is a power
    /// of two, so wrapping is a mask; `floor` is done with conversions, since it is a libm
    /// call on the baseline x86-64 target and this runs for every pixel of every render.
    #[inline]
    pub fn sample(&self, u: f64, v: f64) -> f32 {
        let n = self.size;
        let mask = (n - 1) as i64;
        let (u, v) = (u - 0.5, v - 0.5);
        let floor = |a: f64| {
            let i = a as i64;
            if (i as f64) > a { i - 1 } else { i }
        };
        let (iu, iv) = (floor(u), floor(v));
        let (ax, ay) = ((u - iu as f64) as f32, (v - iv as f64) as f32);
        let x0 = (iu & mask) as usize;
        let y0 = (iv & mask) as usize;
        let x1 = ((iu + 1) & mask) as usize;
        let y1 = ((iv + 1) & mask) as usize;
        let d = &self.data;
        let top = d[y0 * n + x0] * (1.0 - ax) + d[y0 * n + x1] * ax;
        let bot = d[y1 * n + x0] * (1.0 - ax) + d[y1 * n + x1] * ax;
        top * (1.0 - ay) + bot * ay
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn textures_are_periodic_in_range_and_seeded() {
        let ts = [
            Texture::ValueNoise {
                scale: 40.0,
                octaves: 3,
                mean: 0.5,
                contrast: 0.8,
            },
            Texture::Stripes {
                period: 16.0,
                angle: 0.3,
                mean: 0.5,
                contrast: 0.6,
            },
            Texture::Checker {
                size: 20.0,
                mean: 0.4,
                contrast: 0.5,
            },
            Texture::Blobs {
                count: 30,
                radius: 8.0,
                mean: 0.5,
                contrast: 0.7,
            },
        ];
        for t in &ts {
            let r = t.raster(128, 9);
            assert!(r.data.iter().all(|v| (0.0..=1.0).contains(v)));
            let spread = r.data.iter().fold(0f32, |a, &b| a.max(b))
                - r.data.iter().fold(1f32, |a, &b| a.min(b));
            assert!(spread > 0.2, "{t:?} has no contrast");
            // Wrapping: sampling one tile away gives the same value.
            assert!((r.sample(10.3, 20.7) - r.sample(138.3, 20.7 - 128.0)).abs() < 1e-5);
            assert_eq!(t.raster(128, 9).data, r.data);
        }
        assert_ne!(ts[0].raster(64, 1).data, ts[0].raster(64, 2).data);
    }
}
