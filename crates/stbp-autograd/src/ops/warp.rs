//! Bilinear sampling of an image at flowed positions, the warp of the photometric loss
//! (SNN paper eq. 11-12): `out[n, c, y, x] = I[n, c](x + u, y + v)` with `(u, v) =
//! flow[n, :, y, x]`, bilinear between the four neighbours. Samples whose four
//! neighbours are not all inside the image are 0 and carry no gradient; [`Tape::warp_mask`]
//! gives that validity mask so a loss can exclude them. Differentiable in the image
//! (scattered weights) and in the flow (the interpolation's slope).

use super::Op;
use crate::error::{Error, Result};
use crate::tape::{Tape, Var};
use crate::tensor::Tensor;

fn dims(img: &Tensor, flow: &Tensor) -> Result<[usize; 4]> {
    match (img.shape(), flow.shape()) {
        ([n, c, h, w], [n2, 2, h2, w2]) if n == n2 && h == h2 && w == w2 => Ok([*n, *c, *h, *w]),
        (s, f) => Err(Error::ShapeMismatch {
            op: "warp",
            expected: format!("image [N, C, H, W] and flow [N, 2, H, W], image {s:?}"),
            got: f.to_vec(),
        }),
    }
}

/// Sample position, its floor and weights; `None` when a neighbour is outside.
#[inline]
fn at(x: usize, y: usize, u: f32, v: f32, w: usize, h: usize) -> Option<(usize, usize, f32, f32)> {
    let (sx, sy) = (x as f32 + u, y as f32 + v);
    if !(sx >= 0.0 && sy >= 0.0 && sx <= (w - 1) as f32 && sy <= (h - 1) as f32) {
        return None;
    }
    let (x0, y0) = (
        (sx as usize).min(w.saturating_sub(2)),
        (sy as usize).min(h.saturating_sub(2)),
    );
    Some((x0, y0, sx - x0 as f32, sy - y0 as f32))
}

impl Tape {
    /// Samples `img [N, C, H, W]` at `(x + u, y + v)` with `flow [N, 2, H, W]`.
    pub fn warp(&mut self, img: Var, flow: Var) -> Result<Var> {
        let (it, ft) = (self.value(img), self.value(flow));
        let [n, c, h, w] = dims(it, ft)?;
        if h < 2 || w < 2 {
            return Err(Error::ShapeMismatch {
                op: "warp",
                expected: "H, W >= 2".into(),
                got: it.shape().to_vec(),
            });
        }
        let mut out = vec![0f32; it.len()];
        let (id, fd) = (it.data(), ft.data());
        for b in 0..n {
            for y in 0..h {
                for x in 0..w {
                    let (u, v) = (
                        fd[((b * 2) * h + y) * w + x],
                        fd[((b * 2 + 1) * h + y) * w + x],
                    );
                    let Some((x0, y0, ax, ay)) = at(x, y, u, v, w, h) else {
                        continue;
                    };
                    for ch in 0..c {
                        let p = &id[(b * c + ch) * h * w..][..h * w];
                        let top = p[y0 * w + x0] * (1.0 - ax) + p[y0 * w + x0 + 1] * ax;
                        let bot = p[(y0 + 1) * w + x0] * (1.0 - ax) + p[(y0 + 1) * w + x0 + 1] * ax;
                        out[((b * c + ch) * h + y) * w + x] = top * (1.0 - ay) + bot * ay;
                    }
                }
            }
        }
        let v = Tensor::new(it.shape(), out)?;
        Ok(self.push(v, Op::Warp, vec![img.0, flow.0]))
    }

    /// 1 where the flowed position has all four neighbours inside the image, else 0
    /// (`[N, 1, H, W]`, not differentiable).
    pub fn warp_mask(&self, flow: Var) -> Result<Tensor> {
        let ft = self.value(flow);
        let [n, two, h, w] = match ft.shape() {
            [n, 2, h, w] => [*n, 2, *h, *w],
            s => {
                return Err(Error::ShapeMismatch {
                    op: "warp_mask",
                    expected: "[N, 2, H, W]".into(),
                    got: s.to_vec(),
                });
            }
        };
        let fd = ft.data();
        let mut m = vec![0f32; n * h * w];
        for b in 0..n {
            for y in 0..h {
                for x in 0..w {
                    let (u, v) = (
                        fd[((b * two) * h + y) * w + x],
                        fd[((b * two + 1) * h + y) * w + x],
                    );
                    m[(b * h + y) * w + x] = f32::from(u8::from(at(x, y, u, v, w, h).is_some()));
                }
            }
        }
        Tensor::new(&[n, 1, h, w], m)
    }
}

pub(super) fn backward(g: &Tensor, p: &[&Tensor]) -> Result<Vec<Option<Tensor>>> {
    let (it, ft) = (p[0], p[1]);
    let [n, c, h, w] = dims(it, ft)?;
    let (id, fd, gd) = (it.data(), ft.data(), g.data());
    let mut gi = vec![0f32; it.len()];
    let mut gf = vec![0f32; ft.len()];
    for b in 0..n {
        for y in 0..h {
            for x in 0..w {
                let (ui, vi) = (((b * 2) * h + y) * w + x, ((b * 2 + 1) * h + y) * w + x);
                let Some((x0, y0, ax, ay)) = at(x, y, fd[ui], fd[vi], w, h) else {
                    continue;
                };
                let (mut du, mut dv) = (0f32, 0f32);
                for ch in 0..c {
                    let base = (b * c + ch) * h * w;
                    let go = gd[base + y * w + x];
                    let q = &id[base..base + h * w];
                    let (p00, p01, p10, p11) = (
                        q[y0 * w + x0],
                        q[y0 * w + x0 + 1],
                        q[(y0 + 1) * w + x0],
                        q[(y0 + 1) * w + x0 + 1],
                    );
                    gi[base + y0 * w + x0] += go * (1.0 - ax) * (1.0 - ay);
                    gi[base + y0 * w + x0 + 1] += go * ax * (1.0 - ay);
                    gi[base + (y0 + 1) * w + x0] += go * (1.0 - ax) * ay;
                    gi[base + (y0 + 1) * w + x0 + 1] += go * ax * ay;
                    du += go * ((p01 - p00) * (1.0 - ay) + (p11 - p10) * ay);
                    dv += go * ((p10 - p00) * (1.0 - ax) + (p11 - p01) * ax);
                }
                gf[ui] += du;
                gf[vi] += dv;
            }
        }
    }
    Ok(vec![
        Some(Tensor::new(it.shape(), gi)?),
        Some(Tensor::new(ft.shape(), gf)?),
    ])
}
