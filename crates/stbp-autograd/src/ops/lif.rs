//! The fused multi-step LIF op (SNN paper eq. 8-9 forward, STBP eq. 14-15 backward).
//!
//! Input `x [T, ...]` (time-major), output spikes `o [T, ...]`. Forward over all T in one
//! call: `u_t = g(u_{t-1}, o_{t-1}) + x_t`, `o_t = 1[u_t > V_th]`, with `g` the reset form
//! of [`lif_core::Reset`]. Backward in reverse time, through the spatial path (`∂L/∂o_t`
//! from the next layer) and the membrane's temporal path (`∂L/∂u_{t+1}`):
//!
//! `∂L/∂u_t = (∂L/∂o_t + ∂L/∂u_{t+1} ∂g/∂o_t) σ'(u_t) + ∂L/∂u_{t+1} ∂g/∂u_t`, `∂L/∂x_t = ∂L/∂u_t`,
//!
//! with `σ'` the surrogate of eq. (16)-(17). The reset path is not detached (as in the
//! STBP code). Saved for backward: the membranes; the spikes are the op's output.

use super::Op;
use crate::error::{Error, Result};
use crate::tape::{Tape, Var};
use crate::tensor::Tensor;
use lif_core::{Lif, Reset};

#[derive(Debug)]
pub(crate) struct Saved {
    lif: Lif,
    u: Vec<f32>,
    t: usize,
}

impl Tape {
    /// Runs LIF neurons over the leading (time) axis of `x`.
    pub fn lif(&mut self, x: Var, lif: Lif) -> Result<Var> {
        let t = *self
            .value(x)
            .shape()
            .first()
            .ok_or_else(|| Error::ShapeMismatch {
                op: "lif",
                expected: "[T, ...]".into(),
                got: vec![],
            })?;
        self.lif_steps(x, lif, t)
    }

    /// Runs LIF neurons over `steps` time steps of `x`, whose leading axis holds time
    /// outermost (`[T N, C, H, W]` as conv layers see it, time folded into the batch).
    /// The output keeps `x`'s shape; nothing is copied to unfold time.
    pub fn lif_steps(&mut self, x: Var, lif: Lif, steps: usize) -> Result<Var> {
        let xt = self.value(x);
        let lead = xt.shape().first().copied().unwrap_or(0);
        if steps == 0 || lead % steps != 0 {
            return Err(Error::ShapeMismatch {
                op: "lif",
                expected: format!("a leading axis that is a multiple of {steps} time steps"),
                got: xt.shape().to_vec(),
            });
        }
        let t = steps;
        let n = xt.len() / t;
        let (u, o) = lif.run(xt.data(), n);
        let out = Tensor::new(xt.shape(), o)?;
        Ok(self.push(out, Op::Lif(Saved { lif, u, t }), vec![x.0]))
    }
}

/// `out` is the op's output, the spikes.
pub(super) fn backward(s: &Saved, g: &Tensor, out: &Tensor) -> Result<Vec<Option<Tensor>>> {
    let n = s.u.len().checked_div(s.t).unwrap_or(0);
    let mut gx = vec![0f32; s.u.len()];
    // Neurons are independent: split them into blocks (in parallel when the tape has
    // threads); each block runs its own reverse-time loop, so results do not depend on
    // the split.
    const BLOCK: usize = 4096;
    let blocks: Vec<usize> = (0..n.div_ceil(BLOCK)).collect();
    let run = |b: usize| -> Vec<f32> {
        let (lo, hi) = (b * BLOCK, ((b + 1) * BLOCK).min(n));
        let mut part = vec![0f32; (hi - lo) * s.t];
        reverse_block(s, g.data(), out.data(), n, lo, hi, &mut part);
        part
    };
    let parts: Vec<Vec<f32>> = if super::parallel() {
        use rayon::prelude::*;
        blocks.par_iter().map(|&b| run(b)).collect()
    } else {
        blocks.iter().map(|&b| run(b)).collect()
    };
    for (b, part) in parts.iter().enumerate() {
        let (lo, hi) = (b * BLOCK, ((b + 1) * BLOCK).min(n));
        for t in 0..s.t {
            gx[t * n + lo..t * n + hi].copy_from_slice(&part[t * (hi - lo)..(t + 1) * (hi - lo)]);
        }
    }
    Ok(vec![Some(Tensor::new(g.shape(), gx)?)])
}

/// STBP's reverse-time recursion for neurons `lo..hi`; `part` is `[T, hi - lo]`.
fn reverse_block(
    s: &Saved,
    g: &[f32],
    spikes: &[f32],
    n: usize,
    lo: usize,
    hi: usize,
    part: &mut [f32],
) {
    let lif = &s.lif;
    let tau = lif.tau;
    let m = hi - lo;
    let mut gu_next = vec![0f32; m];
    for t in (0..s.t).rev() {
        for (j, gnext_slot) in gu_next.iter_mut().enumerate() {
            let k = t * n + lo + j;
            let (u, o) = (s.u[k], spikes[k]);
            // Partial derivatives of g(u_t, o_t), the carry into u_{t+1}.
            let (dg_du, dg_do) = match lif.reset {
                Reset::Paper => {
                    let e = if o == 0.0 { 1.0 } else { (-o / tau).exp() };
                    (tau * e, -u * e)
                }
                Reset::Hard => (tau * (1.0 - o), -tau * u),
                Reset::Soft => (tau, -tau * lif.v_th),
            };
            let gnext = if t + 1 < s.t { *gnext_slot } else { 0.0 };
            let go = g[k] + gnext * dg_do;
            let gu = go * lif.surrogate.grad(u, lif.v_th) + gnext * dg_du;
            part[t * m + j] = gu;
            *gnext_slot = gu;
        }
    }
}
