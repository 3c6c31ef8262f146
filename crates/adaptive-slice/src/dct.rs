//! The slicing paper's image hash (Algorithm 3, eq. 10-12): the orthonormal 2-D DCT-II of
//! a frame, its 8 x 8 block of highest-frequency coefficients (the bottom-right corner),
//! one bit per coefficient above the block's mean; similarity = share of equal bits.
//!
//! The DCT is linear and the hash needs 64 coefficients, so [`HighFreqDct`] keeps them
//! up to date per pixel change (64 multiply-adds) instead of transforming whole frames
//! every millisecond. [`full_dct_block`] computes the same block with `rustdct` over the
//! whole frame: the paper's way, kept as the reference the incremental form is tested and
//! benchmarked against.

use dvs_events::Resolution;

/// Side of the hashed block.
pub const BLOCK: usize = 8;

/// Which 8 x 8 block of DCT coefficients the hash uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Block {
    /// The highest frequencies, bottom-right (the slicing paper, section 2.2.1).
    #[default]
    Highest,
    /// The lowest frequencies after the DC term, top-left (classic pHash).
    Lowest,
}

/// What frame the DCT is taken of.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct HashConfig {
    pub block: Block,
    /// Sum the frame into a `grid` x `grid` image first (classic pHash: 32); `None` keeps
    /// full resolution (the paper).
    pub grid: Option<u16>,
}

impl HashConfig {
    /// Classic pHash: the lowest frequencies of a 32 x 32 grid.
    pub fn phash() -> Self {
        HashConfig {
            block: Block::Lowest,
            grid: Some(32),
        }
    }
}

/// For each pixel coordinate `x` of a side of `n` pixels: the basis values
/// `c(u) cos((X + 0.5) π u / m)` of its cell `X` (of `m` cells) for the block's 8 frequencies.
fn basis(n: usize, m: usize, block: Block) -> Vec<[f32; BLOCK]> {
    let mf = m as f64;
    (0..n)
        .map(|x| {
            let cell = (x * m / n) as f64;
            let mut row = [0f32; BLOCK];
            for (i, r) in row.iter_mut().enumerate() {
                let u = match block {
                    Block::Highest => (m - BLOCK + i) as f64,
                    Block::Lowest => (i + 1) as f64,
                };
                let c = if u == 0.0 {
                    (1.0 / mf).sqrt()
                } else {
                    (2.0 / mf).sqrt()
                };
                *r = (c * ((cell + 0.5) * std::f64::consts::PI * u / mf).cos()) as f32;
            }
            row
        })
        .collect()
}

/// The 64 highest-frequency DCT-II coefficients of a frame, updated per pixel change.
#[derive(Debug, Clone)]
pub struct HighFreqDct {
    cx: Vec<[f32; BLOCK]>,
    cy: Vec<[f32; BLOCK]>,
    coef: [f32; BLOCK * BLOCK],
}

impl HighFreqDct {
    /// The paper's hash for frames of `res`; both sides must be at least 8.
    pub fn new(res: Resolution) -> Option<Self> {
        Self::with_config(res, HashConfig::default())
    }

    /// A hash block of `cfg` for frames of `res` (the grid must fit in the frame and hold
    /// the block).
    pub fn with_config(res: Resolution, cfg: HashConfig) -> Option<Self> {
        let (w, h) = (res.width as usize, res.height as usize);
        let (gw, gh) = match cfg.grid {
            Some(g) => (g as usize, g as usize),
            None => (w, h),
        };
        let need = if cfg.block == Block::Lowest {
            BLOCK + 1
        } else {
            BLOCK
        };
        if gw < need || gh < need || gw > w || gh > h {
            return None;
        }
        Some(HighFreqDct {
            cx: basis(w, gw, cfg.block),
            cy: basis(h, gh, cfg.block),
            coef: [0.0; BLOCK * BLOCK],
        })
    }
    /// Adds `delta` to pixel `(x, y)` of the frame.
    #[inline]
    pub fn add(&mut self, x: usize, y: usize, delta: f32) {
        let (cx, cy) = (&self.cx[x], &self.cy[y]);
        for (v, row) in self.coef.chunks_exact_mut(BLOCK).enumerate() {
            let a = delta * cy[v];
            for (u, c) in row.iter_mut().enumerate() {
                *c += a * cx[u];
            }
        }
    }
    pub fn clear(&mut self) {
        self.coef = [0.0; BLOCK * BLOCK];
    }
    /// Coefficients, row `v` (vertical frequency) major: `coef[v * 8 + u]`.
    pub fn coefficients(&self) -> &[f32; BLOCK * BLOCK] {
        &self.coef
    }
    pub fn hash(&self) -> u64 {
        hash_of(&self.coef)
    }
}

/// One bit per coefficient strictly above the block mean (bit `v * 8 + u`).
pub fn hash_of(coef: &[f32; BLOCK * BLOCK]) -> u64 {
    let mean = coef.iter().map(|&c| c as f64).sum::<f64>() / (BLOCK * BLOCK) as f64;
    coef.iter().enumerate().fold(
        0u64,
        |h, (i, &c)| if c as f64 > mean { h | (1 << i) } else { h },
    )
}

/// Share of equal bits of two hashes (1 - Hamming distance / 64).
pub fn similarity(a: u64, b: u64) -> f64 {
    1.0 - (a ^ b).count_ones() as f64 / 64.0
}

/// The same 8 x 8 block from a full orthonormal 2-D DCT-II of `frame` (row-major,
/// `res.height` rows), with `rustdct`.
pub fn full_dct_block(frame: &[f32], res: Resolution) -> [f32; BLOCK * BLOCK] {
    let (w, h) = (res.width as usize, res.height as usize);
    let mut planner = rustdct::DctPlanner::new();
    let (dw, dh) = (planner.plan_dct2(w), planner.plan_dct2(h));
    let mut rows: Vec<f32> = frame.to_vec();
    for r in rows.chunks_exact_mut(w) {
        dw.process_dct2(r);
    }
    let scale = |k: usize, n: usize| {
        if k == 0 {
            (1.0 / n as f32).sqrt()
        } else {
            (2.0 / n as f32).sqrt()
        }
    };
    let mut out = [0f32; BLOCK * BLOCK];
    let mut col = vec![0f32; h];
    for i in 0..BLOCK {
        let u = w - BLOCK + i;
        for (y, c) in col.iter_mut().enumerate() {
            *c = rows[y * w + u];
        }
        dh.process_dct2(&mut col);
        for j in 0..BLOCK {
            let v = h - BLOCK + j;
            out[j * BLOCK + i] = col[v] * scale(u, w) * scale(v, h);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn incremental_block_equals_rustdct_full_transform() {
        let res = Resolution::new(37, 29);
        let mut frame = vec![0f32; 37 * 29];
        let mut inc = HighFreqDct::new(res).unwrap();
        let mut s = 12345u64;
        for _ in 0..400 {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let (x, y) = ((s >> 33) as usize % 37, (s >> 13) as usize % 29);
            frame[y * 37 + x] += 1.0;
            inc.add(x, y, 1.0);
        }
        let full = full_dct_block(&frame, res);
        for (a, b) in inc.coefficients().iter().zip(&full) {
            assert!((a - b).abs() < 1e-3, "{a} vs {b}");
        }
        assert_eq!(inc.hash(), hash_of(&full));
        // Hand check of one coefficient, straight from eq. (10)-(12).
        let (u, v) = (36usize, 28usize);
        let c = |k: usize, n: usize| {
            if k == 0 {
                (1.0 / n as f64).sqrt()
            } else {
                (2.0 / n as f64).sqrt()
            }
        };
        let mut direct = 0f64;
        for y in 0..29 {
            for x in 0..37 {
                direct += frame[y * 37 + x] as f64
                    * ((x as f64 + 0.5) * std::f64::consts::PI * u as f64 / 37.0).cos()
                    * ((y as f64 + 0.5) * std::f64::consts::PI * v as f64 / 29.0).cos();
            }
        }
        direct *= c(u, 37) * c(v, 29);
        assert!((inc.coefficients()[63] as f64 - direct).abs() < 1e-3);
    }

    #[test]
    fn similarity_counts_equal_bits() {
        assert_eq!(similarity(0, 0), 1.0);
        assert_eq!(similarity(0, u64::MAX), 0.0);
        assert_eq!(similarity(0b1011, 0b0001), 1.0 - 2.0 / 64.0);
        assert!(HighFreqDct::new(Resolution::new(7, 100)).is_none());
    }
}
