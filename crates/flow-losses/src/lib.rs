//! # flow-losses
//!
//! The self-supervised loss of the SNN paper (eq. 10-13), built from `stbp-autograd` ops
//! so it is differentiable in the predicted flow:
//!
//! - photometric (eq. 11-12): `Σ ρ(I_t(x, y) - I_{t+Δt}(x + u, y + v))`, the second frame
//!   sampled bilinearly at the flowed position, `ρ(x) = (x² + η²)^r`, r = 0.45, η = 1e-3.
//!   Pixels whose flowed position leaves the image (any of the four bilinear neighbours
//!   outside) are masked out: their penalty is multiplied by 0. The paper sums; the sum
//!   is taken per sample and averaged over the batch (`PhotometricReduction::Sum`), or
//!   averaged over valid pixels as an option;
//! - smoothness (eq. 13): `(1/HW) Σ |u_{i,j} - u_{i+1,j}| + |u_{i,j} - u_{i,j+1}|` and the
//!   same for v, averaged over the batch; a second-order form (Spike-FlowNet) as an option;
//! - total (eq. 10): `L = L_photo + λ L_smooth`, λ = 0.5; optionally [`multiscale`], a
//!   weighted sum over decoder scales with the frames mean-pooled to each;
//! - [`ground_truth_l1`]: the mean L1 distance to a ground-truth flow, the supervised
//!   loss of RAFT that the thesis's chapter 4 trains with, for worlds that have exact flow
//!   (a reference for what a network can learn from the events, not the paper's loss);
//! - [`contrast_maximisation`]: the self-supervised loss of Zhu et al. 2019 (eq. 4-5) that
//!   tudelft/event_flow trains its spiking flow networks with: the window's events warped
//!   by the predicted flow to its end and to its start, each polarity's image of average
//!   timestamps squared and summed over pixels, per sample divided by the pixels that
//!   received an event; it needs no frames;
//! - [`box_blur`]: frames blurred for the photometric term at coarser scales, kept at
//!   full resolution (flow-net's `photometric_blurs`; ours, after the image pyramids of
//!   EV-FlowNet's multi-scale loss);
//! - [`compose`]: flows of consecutive slices between two gray frames composed so the
//!   loss sees the flow over the frame interval: `f(x) = f_1(x) + f_2(x + f_1(x))`, each
//!   later flow sampled where the earlier ones carried the pixel (section 3.1).

use stbp_autograd::{Result, Tape, Tensor, Var, WarpEvent};
use std::sync::Arc;

/// How the photometric penalties are reduced.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PhotometricReduction {
    /// The paper's eq. (11): the sum over pixels (per sample, averaged over the batch).
    #[default]
    Sum,
    /// The mean over valid pixels.
    MeanValid,
}

/// Order of the smoothness term.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Smoothness {
    /// The paper's eq. (13): first-order absolute differences.
    #[default]
    FirstOrder,
    /// Second-order differences (Spike-FlowNet's form).
    SecondOrder,
}

/// Loss options; `Default` is the paper's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LossConfig {
    pub r: f32,
    pub eta: f32,
    pub lambda: f32,
    pub reduction: PhotometricReduction,
    pub smoothness: Smoothness,
}

impl Default for LossConfig {
    fn default() -> Self {
        LossConfig {
            r: 0.45,
            eta: 1e-3,
            lambda: 0.5,
            reduction: PhotometricReduction::Sum,
            smoothness: Smoothness::FirstOrder,
        }
    }
}

/// The terms of one loss evaluation.
#[derive(Debug, Clone, Copy)]
pub struct Loss {
    pub total: Var,
    pub photometric: Var,
    pub smoothness: Var,
}

/// Photometric loss of `flow [N, 2, H, W]` between frames `i0`, `i1` (`[N, 1, H, W]`).
pub fn photometric(tape: &mut Tape, i0: Var, i1: Var, flow: Var, cfg: &LossConfig) -> Result<Var> {
    let n = tape.value(flow).shape()[0].max(1) as f32;
    let warped = tape.warp(i1, flow)?;
    let mask_t = tape.warp_mask(flow)?;
    let valid = mask_t.data().iter().sum::<f32>().max(1.0);
    let mask = tape.leaf(mask_t, false);
    let d = tape.sub(i0, warped)?;
    let d2 = tape.mul(d, d)?;
    let e = tape.add_scalar(d2, cfg.eta * cfg.eta);
    let rho = tape.powf(e, cfg.r)?;
    let masked = tape.mul(rho, mask)?;
    let s = tape.sum(masked);
    Ok(match cfg.reduction {
        PhotometricReduction::Sum => tape.scale(s, 1.0 / n),
        PhotometricReduction::MeanValid => tape.scale(s, 1.0 / valid),
    })
}

/// Smoothness of `flow [N, 2, H, W]` (eq. 13, normalised by H·W, averaged over N).
pub fn smoothness(tape: &mut Tape, flow: Var, order: Smoothness) -> Result<Var> {
    let s = tape.value(flow).shape().to_vec();
    let (n, h, w) = (s[0].max(1) as f32, s[2] as f32, s[3] as f32);
    let mut terms = Vec::new();
    for axis in [2, 3] {
        let d = tape.diff(flow, axis)?;
        let d = match order {
            Smoothness::FirstOrder => d,
            Smoothness::SecondOrder => tape.diff(d, axis)?,
        };
        let a = tape.abs(d);
        terms.push(tape.sum(a));
    }
    let t = tape.add(terms[0], terms[1])?;
    Ok(tape.scale(t, 1.0 / (h * w * n)))
}

/// Eq. (10): photometric + λ smoothness.
pub fn total(tape: &mut Tape, i0: Var, i1: Var, flow: Var, cfg: &LossConfig) -> Result<Loss> {
    let photometric = photometric(tape, i0, i1, flow, cfg)?;
    let smoothness = smoothness(tape, flow, cfg.smoothness)?;
    let s = tape.scale(smoothness, cfg.lambda);
    let total = tape.add(photometric, s)?;
    Ok(Loss {
        total,
        photometric,
        smoothness,
    })
}

/// The mean over valid entries of `|flow - gt|` (both `[N, 2, H, W]`; `valid` the same
/// shape, 1 where the ground truth holds and 0 elsewhere): RAFT's L1 loss. Its gradient is
/// `sign(flow - gt) / count` at valid entries. An all-invalid `valid` gives 0.
pub fn ground_truth_l1(tape: &mut Tape, flow: Var, gt: Var, valid: Var) -> Result<Var> {
    let count = tape.value(valid).data().iter().sum::<f32>().max(1.0);
    let d = tape.sub(flow, gt)?;
    let a = tape.abs(d);
    let masked = tape.mul(a, valid)?;
    let s = tape.sum(masked);
    Ok(tape.scale(s, 1.0 / count))
}

/// Contrast maximisation of `flow [N, 2, H, W]` (the displacement over each sample's
/// window) on the window's `events` (times scaled to `[0, 1]`): for the forward
/// (`t_ref = 1`) and backward (`t_ref = 0`) warps, `Σ_q T+(q)² + T-(q)²` over the images
/// of average timestamps ([`Tape::warped_timestamps`]), divided per sample by its pixels
/// where either image is nonzero, averaged over the batch; the two warps summed. A sample
/// without events adds 0.
pub fn contrast_maximisation(tape: &mut Tape, flow: Var, events: Arc<[WarpEvent]>) -> Result<Var> {
    let n = tape.value(flow).shape()[0];
    let warp = |tape: &mut Tape, t_ref: f32| -> Result<Var> {
        let img = tape.warped_timestamps(flow, events.clone(), t_ref, 1e-9)?;
        let scale = per_sample_scale(tape.value(img), n)?;
        let sq = tape.mul(img, img)?;
        let c = tape.leaf(scale, false);
        let scaled = tape.mul(sq, c)?;
        Ok(tape.sum(scaled))
    };
    let forward = warp(tape, 1.0)?;
    let backward = warp(tape, 0.0)?;
    let s = tape.add(forward, backward)?;
    Ok(tape.scale(s, 1.0 / n.max(1) as f32))
}

/// `1 / (pixels of sample n where either polarity's image is nonzero)`, broadcast to
/// the image's shape `[N, 2, H, W]`.
fn per_sample_scale(img: &Tensor, n: usize) -> Result<Tensor> {
    let per = img.len() / n.max(1);
    let plane = per / 2;
    let mut out = vec![0f32; img.len()];
    for (o, d) in out.chunks_mut(per).zip(img.data().chunks(per)) {
        let hit = (0..plane)
            .filter(|&q| d[q] != 0.0 || d[plane + q] != 0.0)
            .count();
        o.fill(1.0 / hit.max(1) as f32);
    }
    Tensor::new(img.shape(), out)
}

/// Composes the flows of consecutive slices (each `[N, 2, H, W]`, in time order):
/// `f = f_1 + f_2 ∘ (id + f_1) + ...`, every later flow sampled bilinearly where the
/// earlier ones carried the pixel (0 where that leaves the image).
pub fn compose(tape: &mut Tape, flows: &[Var]) -> Result<Option<Var>> {
    let Some((&first, rest)) = flows.split_first() else {
        return Ok(None);
    };
    let mut acc = first;
    for &f in rest {
        let sampled = tape.warp(f, acc)?;
        acc = tape.add(acc, sampled)?;
    }
    Ok(Some(acc))
}

/// Mean-pools a frame `[N, C, H, W]` by `factor` (frames are constants, so this is no
/// tape op); `H` and `W` must be multiples of `factor`.
pub fn downsample(frame: &Tensor, factor: usize) -> Result<Tensor> {
    let s = frame.shape();
    let bad = || stbp_autograd::Error::ShapeMismatch {
        op: "downsample",
        expected: format!("[N, C, H, W] with H and W multiples of {factor}"),
        got: s.to_vec(),
    };
    let [n, c, h, w] = *s else { return Err(bad()) };
    if factor == 0 || h % factor != 0 || w % factor != 0 {
        return Err(bad());
    }
    let (ho, wo) = (h / factor, w / factor);
    let mut out = vec![0f32; n * c * ho * wo];
    let k = (factor * factor) as f32;
    for p in 0..n * c {
        for y in 0..h {
            for x in 0..w {
                out[(p * ho + y / factor) * wo + x / factor] +=
                    frame.data()[(p * h + y) * w + x] / k;
            }
        }
    }
    Tensor::new(&[n, c, ho, wo], out)
}

/// Box-blurs a frame `[N, C, H, W]` with a `(2 radius + 1)²` window, each output the mean
/// of the window's pixels inside the image (frames are constants, so this is no tape op;
/// separable, rows then columns). The photometric term on blurred frames
/// (flow-net's `photometric_blurs`) is the coarse level of an image
/// pyramid kept at full resolution: its gradient in the flow is the blurred image's, which
/// reaches a few pixels further than the sharp frame's.
pub fn box_blur(frame: &Tensor, radius: usize) -> Result<Tensor> {
    let s = frame.shape();
    let [n, c, h, w] = *s else {
        return Err(stbp_autograd::Error::ShapeMismatch {
            op: "box_blur",
            expected: "[N, C, H, W]".into(),
            got: s.to_vec(),
        });
    };
    let mut rows = vec![0f32; frame.len()];
    let mut out = vec![0f32; frame.len()];
    let mut prefix = Vec::with_capacity(h.max(w) + 1);
    for p in 0..n * c {
        let o = p * h * w;
        for y in 0..h {
            let line = o + y * w;
            blur_line(
                &frame.data()[line..],
                &mut rows[line..],
                (w, 1),
                radius,
                &mut prefix,
            );
        }
        for x in 0..w {
            blur_line(
                &rows[o + x..],
                &mut out[o + x..],
                (h, w),
                radius,
                &mut prefix,
            );
        }
    }
    Tensor::new(s, out)
}

/// The running mean over `[i - radius, i + radius]`, clipped to the line, of the line of
/// `len` values `src[i * stride]`, written to `dst[i * stride]` (`prefix`: scratch).
fn blur_line(
    src: &[f32],
    dst: &mut [f32],
    (len, stride): (usize, usize),
    radius: usize,
    prefix: &mut Vec<f64>,
) {
    prefix.clear();
    prefix.push(0.0);
    for i in 0..len {
        prefix.push(prefix[i] + src[i * stride] as f64);
    }
    for i in 0..len {
        let (a, b) = (i.saturating_sub(radius), (i + radius + 1).min(len));
        dst[i * stride] = ((prefix[b] - prefix[a]) / (b - a) as f64) as f32;
    }
}

/// Multi-scale loss: `Σ_s w_s L(flow_s)` with the frames mean-pooled to each flow's size;
/// each flow is in pixels of its own scale. `flows` pairs a flow `[N, 2, H/f, W/f]` with its
/// weight.
pub fn multiscale(
    tape: &mut Tape,
    i0: &Tensor,
    i1: &Tensor,
    flows: &[(Var, f32)],
    cfg: &LossConfig,
) -> Result<Option<Var>> {
    let mut acc: Option<Var> = None;
    for &(f, weight) in flows {
        let h = tape.value(f).shape().get(2).copied().unwrap_or(0).max(1);
        let factor = i0.shape().get(2).copied().unwrap_or(0) / h;
        let (a, b) = (
            downsample(i0, factor.max(1))?,
            downsample(i1, factor.max(1))?,
        );
        let (a, b) = (tape.leaf(a, false), tape.leaf(b, false));
        let l = total(tape, a, b, f, cfg)?;
        let s = tape.scale(l.total, weight);
        acc = Some(match acc {
            Some(x) => tape.add(x, s)?,
            None => s,
        });
    }
    Ok(acc)
}

/// A constant `[N, C, H, W]` tensor on the tape (frames, masks).
pub fn constant(tape: &mut Tape, t: Tensor) -> Var {
    tape.leaf(t, false)
}
