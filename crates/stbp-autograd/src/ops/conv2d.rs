//! 2-D convolution, `x [N, C, H, W]` with `w [C_out, C, K, K]` to `[N, C_out, H_out, W_out]`,
//! no bias (spiking layers have none). Time is folded into `N` by the caller, so one call
//! is one large product per sample: im2col, then a faer matrix product, in blocks of
//! output rows whose columns fit in cache (a 256 x 256 decoder layer's full columns are
//! hundreds of MB, and streaming them through memory was most of the time). Work is split
//! into blocks of rows, not only samples, so that batch-1 slices of one step use every
//! thread. Backward: `dW = Σ_n dY_n cols_nᵀ` by the same blocks (columns are rebuilt from
//! the saved input rather than kept); `dX` for stride 1 is the convolution of `dY` by the
//! flipped, transposed kernel, otherwise `col2im(Wᵀ dY_n)`.

use super::Op;
use crate::error::{Error, Result};
use crate::tape::{Tape, Var};
use crate::tensor::Tensor;
use faer::{Accum, MatMut, MatRef, Par};

/// Stride and zero padding (equal on both axes).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Conv2dSpec {
    pub stride: usize,
    pub pad: usize,
}

#[derive(Debug)]
pub(crate) struct Saved {
    spec: Conv2dSpec,
    /// Whether the input needs a gradient (not for the network's input spikes).
    need_x: bool,
}

pub(super) struct Dims {
    pub n: usize,
    pub c: usize,
    pub h: usize,
    pub w: usize,
    pub co: usize,
    pub k: usize,
    pub ho: usize,
    pub wo: usize,
}

fn dims(x: &Tensor, w: &Tensor, s: Conv2dSpec) -> Result<Dims> {
    let (xs, ws) = (x.shape(), w.shape());
    let bad = |what: &str, got: &[usize]| Error::ShapeMismatch {
        op: "conv2d",
        expected: what.into(),
        got: got.to_vec(),
    };
    if xs.len() != 4 {
        return Err(bad("input [N, C, H, W]", xs));
    }
    if ws.len() != 4 || ws[1] != xs[1] || ws[2] != ws[3] {
        return Err(bad(&format!("weights [C_out, {}, K, K]", xs[1]), ws));
    }
    let k = ws[2];
    if s.stride == 0 || xs[2] + 2 * s.pad < k || xs[3] + 2 * s.pad < k {
        return Err(bad(
            "a kernel that fits the padded input and stride > 0",
            xs,
        ));
    }
    Ok(Dims {
        n: xs[0],
        c: xs[1],
        h: xs[2],
        w: xs[3],
        co: ws[0],
        k,
        ho: (xs[2] + 2 * s.pad - k) / s.stride + 1,
        wo: (xs[3] + 2 * s.pad - k) / s.stride + 1,
    })
}

/// The output columns `ox` whose input column `ox * stride + kx - pad` lies in `0..w`.
#[inline]
fn valid_range(d: &Dims, s: Conv2dSpec, kx: usize) -> std::ops::Range<usize> {
    let lo = (s.pad.saturating_sub(kx)).div_ceil(s.stride);
    let hi = if d.w + s.pad > kx {
        ((d.w - 1 + s.pad - kx) / s.stride + 1).min(d.wo)
    } else {
        0
    };
    lo..hi.max(lo)
}

/// Floats of im2col columns per block of output rows (1 MB: the block stays in cache
/// between im2col and the product).
const BLOCK_FLOATS: usize = 1 << 18;

/// Output rows per block for columns of `ckk` rows.
fn block_rows(d: &Dims, ckk: usize) -> usize {
    (BLOCK_FLOATS / (ckk * d.wo).max(1)).clamp(1, d.ho.max(1))
}

/// Columns `[C K K, rows.len() W_out]` of sample `xn` (`[C, H, W]`) for output rows `rows`.
pub(super) fn im2col(
    d: &Dims,
    s: Conv2dSpec,
    xn: &[f32],
    cols: &mut [f32],
    rows: std::ops::Range<usize>,
) {
    let hw = rows.len() * d.wo;
    for ci in 0..d.c {
        for ky in 0..d.k {
            for kx in 0..d.k {
                let row = &mut cols[((ci * d.k + ky) * d.k + kx) * hw..][..hw];
                let r = valid_range(d, s, kx);
                for oy in rows.clone() {
                    let out = &mut row[(oy - rows.start) * d.wo..][..d.wo];
                    let iy = (oy * s.stride + ky) as isize - s.pad as isize;
                    if iy < 0 || iy as usize >= d.h || r.is_empty() {
                        out.fill(0.0);
                        continue;
                    }
                    let src = &xn[(ci * d.h + iy as usize) * d.w..][..d.w];
                    out[..r.start].fill(0.0);
                    out[r.end..].fill(0.0);
                    let x0 = r.start * s.stride + kx - s.pad;
                    if s.stride == 1 {
                        out[r.clone()].copy_from_slice(&src[x0..x0 + r.len()]);
                    } else {
                        for (o, ix) in out[r.clone()].iter_mut().zip((x0..).step_by(s.stride)) {
                            *o = src[ix];
                        }
                    }
                }
            }
        }
    }
}

/// Adds the columns of output rows `rows` back into an input-shaped gradient (the adjoint
/// of [`im2col`]). `gx` holds input rows `iy0..` of each channel (`[C, gx.len() / (C W), W]`);
/// input rows outside it get nothing.
pub(super) fn col2im(
    d: &Dims,
    s: Conv2dSpec,
    cols: &[f32],
    gx: &mut [f32],
    rows: std::ops::Range<usize>,
    iy0: usize,
) {
    let hw = rows.len() * d.wo;
    let hl = gx.len() / (d.c * d.w).max(1);
    for ci in 0..d.c {
        for ky in 0..d.k {
            for kx in 0..d.k {
                let row = &cols[((ci * d.k + ky) * d.k + kx) * hw..][..hw];
                let r = valid_range(d, s, kx);
                if r.is_empty() {
                    continue;
                }
                let x0 = r.start * s.stride + kx - s.pad;
                for oy in rows.clone() {
                    let iy = (oy * s.stride + ky) as isize - (s.pad + iy0) as isize;
                    if iy < 0 || iy as usize >= hl {
                        continue;
                    }
                    let dst = &mut gx[(ci * hl + iy as usize) * d.w..][..d.w];
                    let src = &row[(oy - rows.start) * d.wo..][r.clone()];
                    if s.stride == 1 {
                        dst[x0..x0 + r.len()]
                            .iter_mut()
                            .zip(src)
                            .for_each(|(a, b)| *a += b);
                    } else {
                        for (v, ix) in src.iter().zip((x0..).step_by(s.stride)) {
                            dst[ix] += v;
                        }
                    }
                }
            }
        }
    }
}

/// Row-block groups per sample in backward (a constant, so that results do not depend
/// on the thread count; enough to keep 2-4 threads busy on one sample).
const GROUPS: usize = 8;

/// The input rows `lo..hi` that output rows `rows` read.
fn input_rows(d: &Dims, s: Conv2dSpec, rows: &std::ops::Range<usize>) -> (usize, usize) {
    let lo = (rows.start * s.stride).saturating_sub(s.pad).min(d.h);
    let hi = ((rows.end.max(1) - 1) * s.stride + d.k)
        .saturating_sub(s.pad)
        .clamp(lo, d.h);
    (lo, hi)
}

/// One sample's block of output rows: (sample, block index, its rows in each channel).
type RowBlock<'a> = (usize, usize, Vec<&'a mut [f32]>);

/// Splits `out` (samples of `per_sample` floats, channel planes of `plane` floats) into
/// blocks of `block` floats of every plane, sample-major then block order.
fn row_blocks(out: &mut [f32], per_sample: usize, plane: usize, block: usize) -> Vec<RowBlock<'_>> {
    let mut tasks = Vec::new();
    for (n, sample) in out.chunks_mut(per_sample.max(1)).enumerate() {
        let nb = plane.div_ceil(block.max(1));
        let mut per_block: Vec<Vec<&mut [f32]>> = (0..nb).map(|_| Vec::new()).collect();
        for p in sample.chunks_mut(plane.max(1)) {
            for (b, piece) in p.chunks_mut(block.max(1)).enumerate() {
                per_block[b].push(piece);
            }
        }
        tasks.extend(per_block.into_iter().enumerate().map(|(b, v)| (n, b, v)));
    }
    tasks
}

/// The convolution of `x` (`[N, C, H, W]` of `d`) by `w` (`[C_out, C, K, K]`), in parallel
/// when the ops' parallel mode is on. One task per block of output rows of one sample
/// (batch-1 slices of one step have one sample but hundreds of blocks): each writes its
/// own rows of every output channel, so the result does not depend on the thread count.
pub(super) fn forward(d: &Dims, spec: Conv2dSpec, x: &[f32], w: &[f32]) -> Vec<f32> {
    let (hw, ckk) = (d.ho * d.wo, d.c * d.k * d.k);
    let mut out = vec![0f32; d.n * d.co * hw];
    let rb = block_rows(d, ckk);
    let tasks = row_blocks(&mut out, d.co * hw, hw, rb * d.wo);
    let block = |scratch: &mut [f32], (n, b, mut pieces): RowBlock<'_>| {
        let (cols, ob) = scratch.split_at_mut(ckk * rb * d.wo);
        let xn = &x[n * d.c * d.h * d.w..][..d.c * d.h * d.w];
        let a = MatRef::from_row_major_slice(w, d.co, ckk);
        let rows = b * rb..(b * rb + rb).min(d.ho);
        let cw = rows.len() * d.wo;
        im2col(d, spec, xn, cols, rows);
        let bm = MatRef::from_row_major_slice(&cols[..ckk * cw], ckk, cw);
        let c = MatMut::from_row_major_slice_mut(&mut ob[..d.co * cw], d.co, cw);
        faer::linalg::matmul::matmul(c, Accum::Replace, a, bm, 1.0f32, Par::Seq);
        for (piece, row) in pieces.iter_mut().zip(ob.chunks(cw)) {
            piece.copy_from_slice(row);
        }
    };
    super::per_task(super::parallel(), tasks, (ckk + d.co) * rb * d.wo, block);
    out
}

/// `dX` of a stride-1 convolution as the convolution of `dY` by the flipped, transposed
/// kernel with padding `K - 1 - pad`: a gather with `C_out K K` terms per input pixel,
/// where `col2im(Wᵀ dY)` multiplies with only `C_out` terms and scatters `C K K` columns.
fn input_grad_stride1(d: &Dims, pad: usize, g: &[f32], w: &[f32]) -> Vec<f32> {
    let k = d.k;
    let mut wf = vec![0f32; w.len()];
    for o in 0..d.co {
        for c in 0..d.c {
            for ky in 0..k {
                for kx in 0..k {
                    wf[((c * d.co + o) * k + ky) * k + kx] =
                        w[((o * d.c + c) * k + (k - 1 - ky)) * k + (k - 1 - kx)];
                }
            }
        }
    }
    let dt = Dims {
        n: d.n,
        c: d.co,
        h: d.ho,
        w: d.wo,
        co: d.c,
        k,
        ho: d.h,
        wo: d.w,
    };
    forward(
        &dt,
        Conv2dSpec {
            stride: 1,
            pad: k - 1 - pad,
        },
        g,
        &wf,
    )
}

impl Tape {
    /// Convolution of `x [N, C, H, W]` by `w [C_out, C, K, K]`.
    pub fn conv2d(&mut self, x: Var, w: Var, spec: Conv2dSpec) -> Result<Var> {
        let (xt, wt) = (self.value(x), self.value(w));
        let d = dims(xt, wt, spec)?;
        let par = self.parallel();
        let out =
            self.run(|| super::with_parallel(par, || forward(&d, spec, xt.data(), wt.data())));
        let v = Tensor::new(&[d.n, d.co, d.ho, d.wo], out)?;
        let need_x = self.nodes[x.0].requires_grad;
        Ok(self.push(v, Op::Conv2d(Saved { spec, need_x }), vec![x.0, w.0]))
    }
}

pub(super) fn backward(s: &Saved, g: &Tensor, p: &[&Tensor]) -> Result<Vec<Option<Tensor>>> {
    let (xt, wt) = (p[0], p[1]);
    let d = dims(xt, wt, s.spec)?;
    let (gx, gw) = grads(&d, s.spec, s.need_x, xt.data(), wt.data(), g.data());
    let gx = match gx {
        Some(gx) => Some(Tensor::new(xt.shape(), gx)?),
        None => None,
    };
    Ok(vec![gx, Some(Tensor::new(wt.shape(), gw)?)])
}

/// `(dX, dW)` of the convolution `x * w` (of `d`, `spec`) for the output gradient `g`;
/// `dX` only when `need_x`.
pub(super) fn grads(
    d: &Dims,
    spec: Conv2dSpec,
    need_x: bool,
    x: &[f32],
    w: &[f32],
    g: &[f32],
) -> (Option<Vec<f32>>, Vec<f32>) {
    let (hw, ckk) = (d.ho * d.wo, d.c * d.k * d.k);
    let per_x = d.c * d.h * d.w;
    // Tasks are groups of consecutive row blocks of one sample, a fixed number per sample
    // (not per thread). Each returns its weight gradient and the gradient of the input
    // rows its outputs read; the parts are summed in task order afterwards, so the result
    // does not depend on the thread count.
    // Stride 1 (with the output size `H + 2 pad - K + 1`): dX as a gather, the groups only
    // compute dW.
    let gather = need_x && spec.stride == 1 && spec.pad < d.k;
    let scatter = need_x && !gather;
    let rb = block_rows(d, ckk);
    let nb = d.ho.div_ceil(rb);
    let groups = nb.min(GROUPS);
    let tasks: Vec<(usize, std::ops::Range<usize>)> = (0..d.n)
        .flat_map(|n| {
            (0..groups).map(move |gi| {
                (
                    n,
                    gi * nb / groups * rb..((gi + 1) * nb / groups * rb).min(d.ho),
                )
            })
        })
        .collect();
    let group = |scratch: &mut [f32], (n, out_rows): (usize, std::ops::Range<usize>)| {
        let (cols, gcols) = scratch.split_at_mut(ckk * rb * d.wo);
        let mut gwn = vec![0f32; d.co * ckk];
        let (iy0, iy1) = input_rows(d, spec, &out_rows);
        let mut gxn = vec![0f32; if scatter { d.c * (iy1 - iy0) * d.w } else { 0 }];
        let wm = MatRef::from_row_major_slice(w, d.co, ckk);
        let gn = &g[n * d.co * hw..][..d.co * hw];
        let xn = &x[n * per_x..][..per_x];
        for y0 in out_rows.clone().step_by(rb) {
            let rows = y0..(y0 + rb).min(out_rows.end);
            let cw = rows.len() * d.wo;
            let gy = MatRef::from_row_major_slice_with_stride(&gn[y0 * d.wo..], d.co, cw, hw);
            im2col(d, spec, xn, cols, rows.clone());
            let cm = MatRef::from_row_major_slice(&cols[..ckk * cw], ckk, cw);
            let gwm = MatMut::from_row_major_slice_mut(&mut gwn, d.co, ckk);
            let acc = if y0 == out_rows.start {
                Accum::Replace
            } else {
                Accum::Add
            };
            faer::linalg::matmul::matmul(gwm, acc, gy, cm.transpose(), 1.0f32, Par::Seq);
            if scatter {
                let gc = MatMut::from_row_major_slice_mut(&mut gcols[..ckk * cw], ckk, cw);
                faer::linalg::matmul::matmul(
                    gc,
                    Accum::Replace,
                    wm.transpose(),
                    gy,
                    1.0f32,
                    Par::Seq,
                );
                col2im(d, spec, gcols, &mut gxn, rows, iy0);
            }
        }
        (n, iy0, gxn, gwn)
    };
    let scratch = if scatter { 2 } else { 1 } * ckk * rb * d.wo;
    let parts = super::per_task(super::parallel(), tasks, scratch, group);
    let mut gw = vec![0f32; d.co * ckk];
    let mut gx = if gather {
        input_grad_stride1(d, spec.pad, g, w)
    } else {
        vec![0f32; if scatter { x.len() } else { 0 }]
    };
    for (n, iy0, gxn, gwn) in &parts {
        gw.iter_mut().zip(gwn).for_each(|(a, b)| *a += b);
        let rows = gxn.len() / (d.c * d.w).max(1);
        for ci in (0..d.c).filter(|_| rows > 0) {
            let dst = &mut gx[n * per_x + (ci * d.h + iy0) * d.w..][..rows * d.w];
            let src = &gxn[ci * rows * d.w..][..rows * d.w];
            dst.iter_mut().zip(src).for_each(|(a, b)| *a += b);
        }
    }
    (need_x.then_some(gx), gw)
}
