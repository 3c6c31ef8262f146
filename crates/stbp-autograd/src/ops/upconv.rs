//! A decoder stage in one op: the 3x3 convolution (stride 1, pad 1) of the nearest x2
//! upsampling of `a` concatenated with a skip, `conv2d(concat(upsample2(a), skip), w)`,
//! without building the upsampled or concatenated tensors.
//!
//! The convolution is linear in its input channels, so it splits into the skip's part
//! (a plain 3x3 convolution) and the upsampled part. On a nearest-upsampled image, each
//! of the four output phases `(y mod 2, x mod 2)` reads only 2 x 2 source pixels, whose
//! weights are sums of the 3x3 taps that land on them: output row `2i` reads source rows
//! `i - 1` (tap 0) and `i` (taps 1 + 2), row `2i + 1` reads `i` (taps 0 + 1) and `i + 1`
//! (tap 2), and likewise along x. The four phases are one 2x2 convolution (pad 1) of `a`
//! with `4 C_out` output channels, interleaved into the output: 16 multiply-accumulates
//! per source pixel and channel pair instead of 36. Backward is the same decomposition:
//! the 2x2 and 3x3 convolutions' gradients, with the phase kernels' weight gradient
//! summed back onto the taps they were built from.

use super::Op;
use super::conv2d::{Conv2dSpec, Dims, forward, grads};
use crate::error::{Error, Result};
use crate::tape::{Tape, Var};
use crate::tensor::Tensor;

#[derive(Debug)]
pub(crate) struct Saved {
    /// Whether `a` and the skip need gradients.
    need: [bool; 2],
}

/// The 3x3 taps (along one axis) that phase `p` merges into its 2-tap kernel's tap `t`.
fn taps(p: usize, t: usize) -> &'static [usize] {
    match (p, t) {
        (0, 0) => &[0],
        (0, _) => &[1, 2],
        (_, 0) => &[0, 1],
        _ => &[2],
    }
}

/// The shapes: `a [N, Ca, h, w]`, `skip [N, Cs, 2h, 2w]`, `w [Co, Ca + Cs, 3, 3]`.
struct Shapes {
    n: usize,
    ca: usize,
    cs: usize,
    co: usize,
    h: usize,
    w: usize,
}

impl Shapes {
    fn of(a: &Tensor, skip: &Tensor, w: &Tensor) -> Result<Self> {
        let (sa, ss, sw) = (a.shape(), skip.shape(), w.shape());
        let ok = sa.len() == 4
            && ss.len() == 4
            && sw.len() == 4
            && ss[0] == sa[0]
            && ss[2] == 2 * sa[2]
            && ss[3] == 2 * sa[3]
            && sa[2] > 0
            && sa[3] > 0
            && ss[1] > 0
            && sw[1] == sa[1] + ss[1]
            && sw[2] == 3
            && sw[3] == 3;
        if !ok {
            return Err(Error::ShapeMismatch {
                op: "conv2d_up_skip",
                expected: format!(
                    "a [N, Ca, h, w] = {sa:?}, skip [N, Cs, 2h, 2w], weights [Co, Ca + Cs, 3, 3]; skip and weights"
                ),
                got: ss.iter().chain(sw).copied().collect(),
            });
        }
        Ok(Shapes {
            n: sa[0],
            ca: sa[1],
            cs: ss[1],
            co: sw[0],
            h: sa[2],
            w: sa[3],
        })
    }
    /// The 2x2 convolution of `a` into the four phases.
    fn phases(&self) -> Dims {
        Dims {
            n: self.n,
            c: self.ca,
            h: self.h,
            w: self.w,
            co: 4 * self.co,
            k: 2,
            ho: self.h + 1,
            wo: self.w + 1,
        }
    }
    /// The 3x3 convolution of the skip.
    fn skip(&self) -> Dims {
        Dims {
            n: self.n,
            c: self.cs,
            h: 2 * self.h,
            w: 2 * self.w,
            co: self.co,
            k: 3,
            ho: 2 * self.h,
            wo: 2 * self.w,
        }
    }
    /// Calls `f(phase output index, output index)` for every output pixel of every sample
    /// and channel: phase `(py, px)`'s pixel `(i + py, j + px)` is output `(2i + py, 2j + px)`.
    fn for_each_phase_pixel(&self, mut f: impl FnMut(usize, usize)) {
        let (h, w, co) = (self.h, self.w, self.co);
        let (hp, wp) = (h + 1, w + 1);
        for n in 0..self.n {
            for p in 0..4 {
                let (py, px) = (p / 2, p % 2);
                for o in 0..co {
                    let src = (n * 4 * co + p * co + o) * hp * wp;
                    let dst = (n * co + o) * 4 * h * w;
                    for i in 0..h {
                        let s = src + (i + py) * wp + px;
                        let d = dst + (2 * i + py) * 2 * w + px;
                        for j in 0..w {
                            f(s + j, d + 2 * j);
                        }
                    }
                }
            }
        }
    }
}

/// Splits `w [Co, Ca + Cs, 3, 3]` into the phase kernels `[4 Co, Ca, 2, 2]` (phase-major)
/// and the skip's kernel `[Co, Cs, 3, 3]`.
fn split_weights(s: &Shapes, w: &[f32]) -> (Vec<f32>, Vec<f32>) {
    let c = s.ca + s.cs;
    let mut wp = vec![0f32; 4 * s.co * s.ca * 4];
    let mut ws = Vec::with_capacity(s.co * s.cs * 9);
    for o in 0..s.co {
        let wo = &w[o * c * 9..(o + 1) * c * 9];
        for ci in 0..s.ca {
            let k = &wo[ci * 9..(ci + 1) * 9];
            for p in 0..4 {
                for t in 0..4 {
                    let v: f32 = taps(p / 2, t / 2)
                        .iter()
                        .flat_map(|&ky| taps(p % 2, t % 2).iter().map(move |&kx| k[ky * 3 + kx]))
                        .sum();
                    wp[((p * s.co + o) * s.ca + ci) * 4 + t] = v;
                }
            }
        }
        ws.extend_from_slice(&wo[s.ca * 9..]);
    }
    (wp, ws)
}

/// The adjoint of [`split_weights`]: the gradient of `w` from those of its two parts.
fn join_weight_grads(s: &Shapes, gwp: &[f32], gws: &[f32]) -> Vec<f32> {
    let c = s.ca + s.cs;
    let mut gw = vec![0f32; s.co * c * 9];
    for o in 0..s.co {
        let go = &mut gw[o * c * 9..(o + 1) * c * 9];
        for ci in 0..s.ca {
            let k = &mut go[ci * 9..(ci + 1) * 9];
            for p in 0..4 {
                for t in 0..4 {
                    let g = gwp[((p * s.co + o) * s.ca + ci) * 4 + t];
                    for &ky in taps(p / 2, t / 2) {
                        for &kx in taps(p % 2, t % 2) {
                            k[ky * 3 + kx] += g;
                        }
                    }
                }
            }
        }
        go[s.ca * 9..].copy_from_slice(&gws[o * s.cs * 9..(o + 1) * s.cs * 9]);
    }
    gw
}

const SPEC: Conv2dSpec = Conv2dSpec { stride: 1, pad: 1 };

impl Tape {
    /// `conv2d(concat_channels(upsample2(a), skip), w, stride 1, pad 1)` for 3x3 kernels
    /// `w [C_out, C_a + C_skip, 3, 3]`, computed without the upsampled and concatenated
    /// tensors (see the module's documentation).
    pub fn conv2d_up_skip(&mut self, a: Var, skip: Var, w: Var) -> Result<Var> {
        let (at, st, wt) = (self.value(a), self.value(skip), self.value(w));
        let s = Shapes::of(at, st, wt)?;
        let par = self.parallel();
        let out = self.run(|| {
            super::with_parallel(par, || {
                let (wp, ws) = split_weights(&s, wt.data());
                let mut out = forward(&s.skip(), SPEC, st.data(), &ws);
                let y4 = forward(&s.phases(), SPEC, at.data(), &wp);
                s.for_each_phase_pixel(|p, o| out[o] += y4[p]);
                out
            })
        });
        let v = Tensor::new(&[s.n, s.co, 2 * s.h, 2 * s.w], out)?;
        let need = [
            self.nodes[a.0].requires_grad,
            self.nodes[skip.0].requires_grad,
        ];
        Ok(self.push(v, Op::UpConv(Saved { need }), vec![a.0, skip.0, w.0]))
    }
}

pub(super) fn backward(sv: &Saved, g: &Tensor, p: &[&Tensor]) -> Result<Vec<Option<Tensor>>> {
    let (at, st, wt) = (p[0], p[1], p[2]);
    let s = Shapes::of(at, st, wt)?;
    let (wp, ws) = split_weights(&s, wt.data());
    let dp = s.phases();
    let mut g4 = vec![0f32; dp.n * dp.co * dp.ho * dp.wo];
    s.for_each_phase_pixel(|p, o| g4[p] = g.data()[o]);
    let (ga, gwp) = grads(&dp, SPEC, sv.need[0], at.data(), &wp, &g4);
    drop(g4);
    let (gs, gws) = grads(&s.skip(), SPEC, sv.need[1], st.data(), &ws, g.data());
    let gw = join_weight_grads(&s, &gwp, &gws);
    let tensor = |shape: &[usize], v: Option<Vec<f32>>| -> Result<Option<Tensor>> {
        v.map(|v| Tensor::new(shape, v)).transpose()
    };
    Ok(vec![
        tensor(at.shape(), ga)?,
        tensor(st.shape(), gs)?,
        Some(Tensor::new(wt.shape(), gw)?),
    ])
}
