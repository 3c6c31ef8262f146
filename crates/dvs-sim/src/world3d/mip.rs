//! A mip-mapped texture: the raster and its 2 x 2 box-filtered halvings down to one texel,
//! sampled trilinearly at the level that matches a pixel's footprint, so a surface far
//! away is averaged instead of aliased and a near one keeps its finest detail.

use crate::texture::Raster;

#[derive(Debug, Clone)]
pub struct Mip {
    levels: Vec<Raster>,
}

impl Mip {
    pub fn new(base: Raster) -> Self {
        let mut levels = vec![base];
        while let Some(last) = levels.last().filter(|r| r.size > 1) {
            let (n, m) = (last.size, last.size / 2);
            let d = &last.data;
            let data = (0..m * m)
                .map(|k| {
                    let (x, y) = (2 * (k % m), 2 * (k / m));
                    0.25 * (d[y * n + x]
                        + d[y * n + x + 1]
                        + d[(y + 1) * n + x]
                        + d[(y + 1) * n + x + 1])
                })
                .collect();
            levels.push(Raster { size: m, data });
        }
        Mip { levels }
    }

    /// The intensity at texel coordinates `(u, v)` of the base level, averaged over a
    /// footprint `fp` texels wide (trilinear between the two levels around `log2 fp`).
    #[inline]
    pub fn sample(&self, u: f64, v: f64, fp: f64) -> f32 {
        let top = self.levels.len() - 1;
        let lod = log2_approx(fp.max(1.0)).min(top as f64);
        let l0 = lod as usize;
        let frac = (lod - l0 as f64) as f32;
        let at = |l: usize| {
            let k = 1.0 / f64::from(1u32 << l);
            self.levels[l].sample(u * k, v * k)
        };
        let a = at(l0);
        if frac < 1e-3 || l0 == top {
            a
        } else {
            a + frac * (at(l0 + 1) - a)
        }
    }
}

/// `log2 x` for `x >= 1` to within 0.005 (exponent bits plus a quadratic in the
/// mantissa): the level of detail needs no more, and libm's log2 was a tenth of a render.
#[inline]
fn log2_approx(x: f64) -> f64 {
    let bits = x.to_bits();
    let exp = ((bits >> 52) & 0x7ff) as f64 - 1023.0;
    let m = f64::from_bits((bits & 0x000f_ffff_ffff_ffff) | 0x3ff0_0000_0000_0000);
    exp + (-0.344_848_43 * m + 2.024_665_78) * m - 1.674_877_59
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fast_log2_is_close() {
        for i in 0..2000 {
            let x = 1.0 + i as f64 * 0.37;
            assert!((log2_approx(x) - x.log2()).abs() < 5e-3, "{x}");
        }
    }
    use crate::texture::Texture;

    #[test]
    fn levels_keep_the_mean_and_lose_the_contrast() {
        let t = Texture::Checker {
            size: 8.0,
            mean: 0.5,
            contrast: 0.8,
        };
        let m = Mip::new(t.raster(64, 1));
        assert_eq!(m.levels.len(), 7);
        let mean = |r: &Raster| r.data.iter().sum::<f32>() / r.data.len() as f32;
        for l in &m.levels {
            assert!((mean(l) - mean(&m.levels[0])).abs() < 1e-4);
        }
        // A checker of 8-texel squares seen at a footprint of 32 texels is flat grey.
        let spread = |fp: f64| {
            let s: Vec<f32> = (0..50)
                .map(|i| m.sample(i as f64 * 0.37, 3.1, fp))
                .collect();
            s.iter().fold(0f32, |a, &b| a.max(b)) - s.iter().fold(1f32, |a, &b| a.min(b))
        };
        assert!(spread(1.0) > 0.5);
        assert!(spread(32.0) < 0.05);
        assert!(spread(4.0) > spread(16.0));
    }
}
