//! Transposed 2-D convolution (the decoder's learned x2 upsampling): `x [N, C_in, H, W]`
//! with `w [C_in, C_out, K, K]` (PyTorch's `ConvTranspose2d` layout) to
//! `[N, C_out, (H - 1) s - 2 p + K + op, ...]`, no bias. It is the adjoint of
//! [`Tape::conv2d`] with the same weights: forward scatters `Wᵀ x_n` back with `col2im`,
//! backward gathers with `im2col`: `dX_n = W im2col(dY_n)`, `dW = Σ_n x_n im2col(dY_n)ᵀ`.

use super::Op;
use super::conv2d::{Dims, col2im, im2col};
use crate::error::{Error, Result};
use crate::tape::{Tape, Var};
use crate::tensor::Tensor;
use faer::{Accum, MatMut, MatRef, Par};

/// Stride, zero padding and output padding (equal on both axes), as in PyTorch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvTransposeSpec {
    pub stride: usize,
    pub pad: usize,
    pub output_pad: usize,
}

#[derive(Debug)]
pub(crate) struct Saved {
    spec: ConvTransposeSpec,
}

/// The conv2d dimensions whose adjoint this is: its "input" is our output.
fn dims(x: &Tensor, w: &Tensor, s: ConvTransposeSpec) -> Result<(Dims, super::Conv2dSpec)> {
    let (xs, ws) = (x.shape(), w.shape());
    let bad = |what: String, got: &[usize]| Error::ShapeMismatch {
        op: "conv_transpose2d",
        expected: what,
        got: got.to_vec(),
    };
    if xs.len() != 4 {
        return Err(bad("input [N, C, H, W]".into(), xs));
    }
    if ws.len() != 4 || ws[0] != xs[1] || ws[2] != ws[3] {
        return Err(bad(format!("weights [{}, C_out, K, K]", xs[1]), ws));
    }
    let k = ws[2];
    if s.stride == 0 || s.output_pad >= s.stride {
        return Err(bad(
            format!(
                "stride > 0 and output padding < stride (got stride {}, output padding {})",
                s.stride, s.output_pad
            ),
            xs,
        ));
    }
    let out = |n: usize| ((n.max(1) - 1) * s.stride + k + s.output_pad).checked_sub(2 * s.pad);
    let (Some(ho), Some(wo)) = (out(xs[2]), out(xs[3])) else {
        return Err(bad("padding smaller than the output".into(), xs));
    };
    if xs[2] == 0 || xs[3] == 0 || ho == 0 || wo == 0 {
        return Err(bad("a non-empty input and output".into(), xs));
    }
    Ok((
        Dims {
            n: xs[0],
            c: ws[1],
            h: ho,
            w: wo,
            co: xs[1],
            k,
            ho: xs[2],
            wo: xs[3],
        },
        super::Conv2dSpec {
            stride: s.stride,
            pad: s.pad,
        },
    ))
}

impl Tape {
    /// Transposed convolution of `x [N, C_in, H, W]` by `w [C_in, C_out, K, K]`.
    pub fn conv_transpose2d(&mut self, x: Var, w: Var, spec: ConvTransposeSpec) -> Result<Var> {
        let (xt, wt) = (self.value(x), self.value(w));
        let (d, cs) = dims(xt, wt, spec)?;
        let (hw_in, ckk, per_out) = (d.ho * d.wo, d.c * d.k * d.k, d.c * d.h * d.w);
        let mut out = vec![0f32; d.n * per_out];
        let par = self.parallel();
        let sample = |cols: &mut [f32], n: usize, o: &mut [f32]| {
            let a = MatRef::from_row_major_slice(wt.data(), d.co, ckk);
            let b = MatRef::from_row_major_slice(
                &xt.data()[n * d.co * hw_in..][..d.co * hw_in],
                d.co,
                hw_in,
            );
            let c = MatMut::from_row_major_slice_mut(cols, ckk, hw_in);
            faer::linalg::matmul::matmul(c, Accum::Replace, a.transpose(), b, 1.0f32, Par::Seq);
            col2im(&d, cs, cols, o, 0..d.ho, 0);
        };
        self.run(|| super::per_sample(par, &mut out, per_out, ckk * hw_in, sample));
        let v = Tensor::new(&[d.n, d.c, d.h, d.w], out)?;
        Ok(self.push(v, Op::ConvTranspose2d(Saved { spec }), vec![x.0, w.0]))
    }
}

pub(super) fn backward(s: &Saved, g: &Tensor, p: &[&Tensor]) -> Result<Vec<Option<Tensor>>> {
    let (xt, wt) = (p[0], p[1]);
    let (d, cs) = dims(xt, wt, s.spec)?;
    let (hw_in, ckk, per_out) = (d.ho * d.wo, d.c * d.k * d.k, d.c * d.h * d.w);
    let per_x = d.co * hw_in;
    let mut gx = vec![0f32; xt.len()];
    // Per sample: its own input-gradient block and a weight-gradient part, summed in
    // sample order afterwards (independent of the thread count).
    let sample = |cols: &mut [f32], n: usize, gxn: &mut [f32]| -> Vec<f32> {
        im2col(&d, cs, &g.data()[n * per_out..][..per_out], cols, 0..d.ho);
        let cm = MatRef::from_row_major_slice(cols, ckk, hw_in);
        let wm = MatRef::from_row_major_slice(wt.data(), d.co, ckk);
        let xn = MatRef::from_row_major_slice(&xt.data()[n * per_x..][..per_x], d.co, hw_in);
        let gxm = MatMut::from_row_major_slice_mut(gxn, d.co, hw_in);
        faer::linalg::matmul::matmul(gxm, Accum::Replace, wm, cm, 1.0f32, Par::Seq);
        let mut gwn = vec![0f32; d.co * ckk];
        let gwm = MatMut::from_row_major_slice_mut(&mut gwn, d.co, ckk);
        faer::linalg::matmul::matmul(gwm, Accum::Replace, xn, cm.transpose(), 1.0f32, Par::Seq);
        gwn
    };
    let parts = super::per_sample(super::parallel(), &mut gx, per_x, ckk * hw_in, sample);
    let mut gw = vec![0f32; d.co * ckk];
    for part in &parts {
        gw.iter_mut().zip(part).for_each(|(a, b)| *a += b);
    }
    Ok(vec![
        Some(Tensor::new(xt.shape(), gx)?),
        Some(Tensor::new(wt.shape(), gw)?),
    ])
}
