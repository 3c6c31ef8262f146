//! Concatenation along channels, nearest-neighbour x2 and bilinear upsampling of
//! `[N, C, H, W]` tensors (the decoder's skip connections and resolution steps), forward
//! differences, slices along time and empty steps after them.

use super::Op;
use crate::error::{Error, Result};
use crate::tape::{Tape, Var};
use crate::tensor::Tensor;

fn nchw(t: &Tensor, op: &'static str) -> Result<[usize; 4]> {
    match t.shape() {
        [n, c, h, w] => Ok([*n, *c, *h, *w]),
        s => Err(Error::ShapeMismatch {
            op,
            expected: "[N, C, H, W]".into(),
            got: s.to_vec(),
        }),
    }
}

impl Tape {
    /// `[N, C1, H, W]` and `[N, C2, H, W]` to `[N, C1 + C2, H, W]`.
    pub fn concat_channels(&mut self, a: Var, b: Var) -> Result<Var> {
        let ([n, c1, h, w], [n2, c2, h2, w2]) = (
            nchw(self.value(a), "concat")?,
            nchw(self.value(b), "concat")?,
        );
        if (n, h, w) != (n2, h2, w2) {
            return Err(Error::ShapeMismatch {
                op: "concat",
                expected: format!("[{n}, C, {h}, {w}]"),
                got: self.value(b).shape().to_vec(),
            });
        }
        let (pa, pb) = (c1 * h * w, c2 * h * w);
        let mut out = Vec::with_capacity(n * (pa + pb));
        for i in 0..n {
            out.extend_from_slice(&self.value(a).data()[i * pa..(i + 1) * pa]);
            out.extend_from_slice(&self.value(b).data()[i * pb..(i + 1) * pb]);
        }
        let v = Tensor::new(&[n, c1 + c2, h, w], out)?;
        Ok(self.push(v, Op::Concat { c1 }, vec![a.0, b.0]))
    }

    /// Forward difference along H (`axis` 2) or W (`axis` 3) of `[N, C, H, W]`:
    /// `a[.., i + 1, ..] - a[.., i, ..]`, one shorter along that axis.
    pub fn diff(&mut self, a: Var, axis: usize) -> Result<Var> {
        let [n, c, h, w] = nchw(self.value(a), "diff")?;
        if !(axis == 2 && h >= 2 || axis == 3 && w >= 2) {
            return Err(Error::ShapeMismatch {
                op: "diff",
                expected: "axis 2 or 3 of length >= 2".into(),
                got: vec![n, c, h, w],
            });
        }
        let d = self.value(a).data();
        let (ho, wo) = if axis == 2 { (h - 1, w) } else { (h, w - 1) };
        let mut out = Vec::with_capacity(n * c * ho * wo);
        for p in 0..n * c {
            for y in 0..ho {
                for x in 0..wo {
                    let (ny, nx) = if axis == 2 { (y + 1, x) } else { (y, x + 1) };
                    out.push(d[(p * h + ny) * w + nx] - d[(p * h + y) * w + x]);
                }
            }
        }
        let v = Tensor::new(&[n, c, ho, wo], out)?;
        Ok(self.push(v, Op::Diff { axis }, vec![a.0]))
    }

    /// Sums `a [T N, ...]` (time outermost in the leading axis) over its `steps` time
    /// steps to `[N, ...]`: what an integrating, non-spiking output layer accumulates.
    pub fn sum_steps(&mut self, a: Var, steps: usize) -> Result<Var> {
        let v = self.integrate_steps(a, steps, 1.0, "sum_steps")?;
        Ok(self.push(v, Op::SumSteps, vec![a.0]))
    }

    /// A leaky integrator's state after the last of `steps` steps: `a [T N, ...]` to
    /// `[N, ...]`, `Σ_t decay^(T-1-t) a_t` (`u_t = decay u_(t-1) + a_t` from rest;
    /// `decay = 1` is [`Tape::sum_steps`]). Empty steps at the front change nothing.
    pub fn leaky_sum_steps(&mut self, a: Var, steps: usize, decay: f32) -> Result<Var> {
        let v = self.integrate_steps(a, steps, decay, "leaky_sum_steps")?;
        Ok(self.push(v, Op::LeakySumSteps { decay }, vec![a.0]))
    }

    /// `u_t = decay u_(t-1) + a_t` over the steps of `a [T N, ...]`, the last `u`.
    fn integrate_steps(
        &self,
        a: Var,
        steps: usize,
        decay: f32,
        op: &'static str,
    ) -> Result<Tensor> {
        let t = self.value(a);
        let lead = t.shape().first().copied().unwrap_or(0);
        if steps == 0 || lead % steps != 0 {
            return Err(Error::ShapeMismatch {
                op,
                expected: format!("a leading axis that is a multiple of {steps} time steps"),
                got: t.shape().to_vec(),
            });
        }
        let per = t.len() / steps;
        let mut out = vec![0f32; per];
        for chunk in t.data().chunks(per.max(1)) {
            // `decay = 1` multiplies exactly: the plain sum.
            out.iter_mut()
                .zip(chunk)
                .for_each(|(o, v)| *o = decay * *o + v);
        }
        let mut shape = t.shape().to_vec();
        shape[0] = lead / steps;
        Tensor::new(&shape, out)
    }

    /// The same values under another shape with as many elements.
    pub fn reshape(&mut self, a: Var, shape: &[usize]) -> Result<Var> {
        let v = self.value(a).clone().reshape(shape)?;
        Ok(self.push(v, Op::Reshape, vec![a.0]))
    }

    /// Steps `start..end` of the leading (time) axis of `a [T, ...]`.
    pub fn slice_t(&mut self, a: Var, start: usize, end: usize) -> Result<Var> {
        let t = self.value(a);
        let steps = *t.shape().first().unwrap_or(&0);
        if start >= end || end > steps {
            return Err(Error::ShapeMismatch {
                op: "slice_t",
                expected: format!("0 <= start < end <= {steps}, got {start}..{end}"),
                got: t.shape().to_vec(),
            });
        }
        let per = t.len() / steps;
        let mut shape = t.shape().to_vec();
        shape[0] = end - start;
        let v = Tensor::new(&shape, t.data()[start * per..end * per].to_vec())?;
        Ok(self.push(v, Op::SliceT { start }, vec![a.0]))
    }

    /// `a [T, ...]` followed by `rows` zero entries along the leading (time) axis (for a
    /// time-major `[T N, ...]` tensor, `k N` rows are `k` empty steps): empty steps after
    /// a slice, in which a spiking network fires the charge its membranes still hold.
    pub fn pad_t(&mut self, a: Var, rows: usize) -> Result<Var> {
        let t = self.value(a);
        let Some(&lead) = t.shape().first() else {
            return Err(Error::ShapeMismatch {
                op: "pad_t",
                expected: "a leading (time) axis".into(),
                got: t.shape().to_vec(),
            });
        };
        let per = t.len().checked_div(lead).unwrap_or(0);
        let mut data = Vec::with_capacity(t.len() + rows * per);
        data.extend_from_slice(t.data());
        data.resize(t.len() + rows * per, 0.0);
        let mut shape = t.shape().to_vec();
        shape[0] = lead + rows;
        let v = Tensor::new(&shape, data)?;
        Ok(self.push(v, Op::PadT, vec![a.0]))
    }

    /// `a [N, C, H, W]` plus `bias [C]` at every sample and pixel: a learnable
    /// per-channel offset of a layer's input current.
    pub fn add_channel_bias(&mut self, a: Var, bias: Var) -> Result<Var> {
        let [_, c, h, w] = nchw(self.value(a), "add_channel_bias")?;
        let b = self.value(bias);
        if b.shape() != [c] {
            return Err(Error::ShapeMismatch {
                op: "add_channel_bias",
                expected: format!("[{c}]"),
                got: b.shape().to_vec(),
            });
        }
        let plane = h * w;
        let mut v = self.value(a).data().to_vec();
        for (i, block) in v.chunks_mut(plane.max(1)).enumerate() {
            let add = b.data()[i % c];
            block.iter_mut().for_each(|x| *x += add);
        }
        let v = Tensor::new(self.value(a).shape(), v)?;
        Ok(self.push(v, Op::ChannelBias, vec![a.0, bias.0]))
    }

    /// The mean of each `[H, W]` plane: `[N, C, H, W]` to `[N, C, 1, 1]` (a layer's
    /// firing rate per sample and channel, the global context of `NetConfig::global_context`).
    pub fn plane_mean(&mut self, a: Var) -> Result<Var> {
        let [n, c, h, w] = nchw(self.value(a), "plane_mean")?;
        let plane = (h * w).max(1);
        let v: Vec<f32> = self
            .value(a)
            .data()
            .chunks(plane)
            .map(|p| p.iter().sum::<f32>() / plane as f32)
            .collect();
        let v = Tensor::new(&[n, c, 1, 1], v)?;
        Ok(self.push(v, Op::PlaneMean, vec![a.0]))
    }

    /// `a [N, C, H, W]` plus `offset [N, C, 1, 1]` at every pixel of its plane: a current
    /// that is the same across the image, per sample and channel.
    pub fn add_plane_offset(&mut self, a: Var, offset: Var) -> Result<Var> {
        let [n, c, h, w] = nchw(self.value(a), "add_plane_offset")?;
        let b = self.value(offset);
        if b.shape() != [n, c, 1, 1] {
            return Err(Error::ShapeMismatch {
                op: "add_plane_offset",
                expected: format!("[{n}, {c}, 1, 1]"),
                got: b.shape().to_vec(),
            });
        }
        let mut v = self.value(a).data().to_vec();
        for (block, add) in v.chunks_mut((h * w).max(1)).zip(b.data()) {
            block.iter_mut().for_each(|x| *x += add);
        }
        let v = Tensor::new(self.value(a).shape(), v)?;
        Ok(self.push(v, Op::PlaneOffset, vec![a.0, offset.0]))
    }

    /// Nearest-neighbour upsampling by 2: `[N, C, H, W]` to `[N, C, 2H, 2W]`.
    pub fn upsample2(&mut self, a: Var) -> Result<Var> {
        let [n, c, h, w] = nchw(self.value(a), "upsample2")?;
        let src = self.value(a).data();
        let mut out = vec![0f32; n * c * 4 * h * w];
        for p in 0..n * c {
            for y in 0..2 * h {
                for x in 0..2 * w {
                    out[(p * 2 * h + y) * 2 * w + x] = src[(p * h + y / 2) * w + x / 2];
                }
            }
        }
        let v = Tensor::new(&[n, c, 2 * h, 2 * w], out)?;
        Ok(self.push(v, Op::Upsample2, vec![a.0]))
    }
}

/// Source taps of bilinear upsampling by `f` along an axis of length `n`, as PyTorch's
/// `interpolate(mode="bilinear", align_corners=False)`: output `i` reads
/// `src = max((i + 0.5) / f - 0.5, 0)` from `i0 = ⌊src⌋` and `min(i0 + 1, n - 1)`.
fn bilinear_taps(n: usize, f: usize) -> Vec<(usize, usize, f32)> {
    (0..n * f)
        .map(|i| {
            let src = ((i as f32 + 0.5) / f as f32 - 0.5).max(0.0);
            let i0 = (src as usize).min(n - 1);
            (i0, (i0 + 1).min(n - 1), src - i0 as f32)
        })
        .collect()
}

impl Tape {
    /// Bilinear upsampling by an integer `factor`: `[N, C, H, W]` to `[N, C, fH, fW]`
    /// (half-pixel centres, PyTorch's `align_corners=False`).
    pub fn upsample_bilinear(&mut self, a: Var, factor: usize) -> Result<Var> {
        let [n, c, h, w] = nchw(self.value(a), "upsample_bilinear")?;
        if factor == 0 || h == 0 || w == 0 {
            return Err(Error::ShapeMismatch {
                op: "upsample_bilinear",
                expected: "a factor >= 1 and a non-empty image".into(),
                got: vec![n, c, h, w],
            });
        }
        let (ty, tx) = (bilinear_taps(h, factor), bilinear_taps(w, factor));
        let (ho, wo) = (h * factor, w * factor);
        let src = self.value(a).data();
        let mut out = vec![0f32; n * c * ho * wo];
        for q in 0..n * c {
            let s = &src[q * h * w..][..h * w];
            for (y, &(y0, y1, ly)) in ty.iter().enumerate() {
                for (x, &(x0, x1, lx)) in tx.iter().enumerate() {
                    let top = s[y0 * w + x0] * (1.0 - lx) + s[y0 * w + x1] * lx;
                    let bot = s[y1 * w + x0] * (1.0 - lx) + s[y1 * w + x1] * lx;
                    out[(q * ho + y) * wo + x] = top * (1.0 - ly) + bot * ly;
                }
            }
        }
        let v = Tensor::new(&[n, c, ho, wo], out)?;
        Ok(self.push(v, Op::UpsampleBilinear { factor }, vec![a.0]))
    }
}

/// The gradient of [`Tape::leaky_sum_steps`] (and, with `decay = 1`, of
/// [`Tape::sum_steps`]): step `t` of `T` gets `decay^(T-1-t)` times the output's.
fn integrate_backward(g: &Tensor, a: &Tensor, decay: f32) -> Result<Vec<Option<Tensor>>> {
    let per = g.len().max(1);
    let mut ga = vec![0f32; a.len()];
    let mut w = 1f32;
    for chunk in ga.rchunks_mut(per) {
        for (x, y) in chunk.iter_mut().zip(g.data()) {
            *x = w * y;
        }
        w *= decay;
    }
    Ok(vec![Some(Tensor::new(a.shape(), ga)?)])
}

pub(super) fn backward(op: &Op, g: &Tensor, p: &[&Tensor]) -> Result<Vec<Option<Tensor>>> {
    match op {
        Op::Reshape => Ok(vec![Some(g.clone().reshape(p[0].shape())?)]),
        Op::ChannelBias => {
            let [_, c, h, w] = nchw(p[0], "add_channel_bias")?;
            let mut gb = vec![0f32; c];
            for (i, block) in g.data().chunks((h * w).max(1)).enumerate() {
                gb[i % c] += block.iter().sum::<f32>();
            }
            Ok(vec![Some(g.clone()), Some(Tensor::new(&[c], gb)?)])
        }
        Op::PlaneMean => {
            let [n, c, h, w] = nchw(p[0], "plane_mean")?;
            let plane = (h * w).max(1);
            let mut ga = Vec::with_capacity(n * c * plane);
            for &gi in g.data() {
                ga.extend(std::iter::repeat_n(gi / plane as f32, plane));
            }
            Ok(vec![Some(Tensor::new(p[0].shape(), ga)?)])
        }
        Op::PlaneOffset => {
            let [n, c, h, w] = nchw(p[0], "add_plane_offset")?;
            let gb: Vec<f32> = g
                .data()
                .chunks((h * w).max(1))
                .map(|b| b.iter().sum())
                .collect();
            Ok(vec![Some(g.clone()), Some(Tensor::new(&[n, c, 1, 1], gb)?)])
        }
        Op::SumSteps => integrate_backward(g, p[0], 1.0),
        Op::LeakySumSteps { decay } => integrate_backward(g, p[0], *decay),
        Op::UpsampleBilinear { factor } => {
            let [n, c, h, w] = nchw(p[0], "upsample_bilinear")?;
            let (ty, tx) = (bilinear_taps(h, *factor), bilinear_taps(w, *factor));
            let (ho, wo) = (h * factor, w * factor);
            let mut ga = vec![0f32; n * c * h * w];
            for q in 0..n * c {
                let s = &mut ga[q * h * w..][..h * w];
                for (y, &(y0, y1, ly)) in ty.iter().enumerate() {
                    for (x, &(x0, x1, lx)) in tx.iter().enumerate() {
                        let gv = g.data()[(q * ho + y) * wo + x];
                        s[y0 * w + x0] += gv * (1.0 - ly) * (1.0 - lx);
                        s[y0 * w + x1] += gv * (1.0 - ly) * lx;
                        s[y1 * w + x0] += gv * ly * (1.0 - lx);
                        s[y1 * w + x1] += gv * ly * lx;
                    }
                }
            }
            Ok(vec![Some(Tensor::new(p[0].shape(), ga)?)])
        }
        Op::Concat { c1 } => {
            let [n, c, h, w] = nchw(g, "concat")?;
            let (pa, pb) = (c1 * h * w, (c - c1) * h * w);
            let (mut ga, mut gb) = (Vec::with_capacity(n * pa), Vec::with_capacity(n * pb));
            for i in 0..n {
                let s = &g.data()[i * (pa + pb)..(i + 1) * (pa + pb)];
                ga.extend_from_slice(&s[..pa]);
                gb.extend_from_slice(&s[pa..]);
            }
            Ok(vec![
                Some(Tensor::new(p[0].shape(), ga)?),
                Some(Tensor::new(p[1].shape(), gb)?),
            ])
        }
        Op::PadT => {
            let n = p[0].len();
            Ok(vec![Some(Tensor::new(
                p[0].shape(),
                g.data()[..n].to_vec(),
            )?)])
        }
        Op::SliceT { start } => {
            let per = p[0].len() / p[0].shape()[0].max(1);
            let mut ga = vec![0f32; p[0].len()];
            ga[start * per..start * per + g.len()].copy_from_slice(g.data());
            Ok(vec![Some(Tensor::new(p[0].shape(), ga)?)])
        }
        Op::Diff { axis } => {
            let [n, c, h, w] = nchw(p[0], "diff")?;
            let (ho, wo) = if *axis == 2 { (h - 1, w) } else { (h, w - 1) };
            let mut ga = vec![0f32; n * c * h * w];
            for q in 0..n * c {
                for y in 0..ho {
                    for x in 0..wo {
                        let gv = g.data()[(q * ho + y) * wo + x];
                        let (ny, nx) = if *axis == 2 { (y + 1, x) } else { (y, x + 1) };
                        ga[(q * h + ny) * w + nx] += gv;
                        ga[(q * h + y) * w + x] -= gv;
                    }
                }
            }
            Ok(vec![Some(Tensor::new(p[0].shape(), ga)?)])
        }
        _ => {
            let [n, c, h, w] = nchw(p[0], "upsample2")?;
            let mut ga = vec![0f32; n * c * h * w];
            for q in 0..n * c {
                for y in 0..2 * h {
                    for x in 0..2 * w {
                        ga[(q * h + y / 2) * w + x / 2] += g.data()[(q * 2 * h + y) * 2 * w + x];
                    }
                }
            }
            Ok(vec![Some(Tensor::new(p[0].shape(), ga)?)])
        }
    }
}
