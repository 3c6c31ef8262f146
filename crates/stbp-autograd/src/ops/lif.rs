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
//! STBP code). Signed neurons ([`Reset::Signed`]) also fire `-1` below 0 once their net
//! count is positive; their `σ'` adds the same surrogate centred at 0 there (and, at their
//! `max_spikes`, loses the one at `V_th`, where they cannot fire). Ternary neurons
//! ([`Reset::Ternary`]) also fire `-1` below `-V_th`; their `σ'` adds the surrogate
//! centred there. Saved for backward: the membranes; the spikes are the op's output.

use super::Op;
use crate::error::{Error, Result};
use crate::tape::{Tape, Var};
use crate::tensor::Tensor;
use lif_core::{Carry, HardCarry, Lif, PaperCarry, Reset};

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
        Ok(self.lif_run(x, lif, steps, None, false)?.0)
    }

    /// [`Tape::lif_steps`] from the state `from` (a previous run's last step, as a
    /// constant: no gradient reaches it, truncated BPTT) instead of rest; also returns
    /// the last step's state, for the next slice. Signed neurons, whose spikes depend on
    /// their count since rest, run from rest only.
    pub fn lif_steps_from(
        &mut self,
        x: Var,
        lif: Lif,
        steps: usize,
        from: Option<&LifState>,
    ) -> Result<(Var, LifState)> {
        self.lif_run(x, lif, steps, from, true)
    }

    /// The fused LIF op from rest or `from`, and the last step's state: copied out with
    /// `keep`, else empty (so a network that does not carry its state pays no copy).
    fn lif_run(
        &mut self,
        x: Var,
        lif: Lif,
        steps: usize,
        from: Option<&LifState>,
        keep: bool,
    ) -> Result<(Var, LifState)> {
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
        if let Some(s) = from {
            if s.u.len() != n || s.o.len() != n {
                return Err(Error::ShapeMismatch {
                    op: "lif",
                    expected: format!("a state of {n} neurons (one time step of the input)"),
                    got: vec![s.u.len(), s.o.len()],
                });
            }
            if matches!(lif.reset, Reset::Signed) {
                return Err(Error::Domain {
                    op: "lif",
                    reason: "signed neurons run from rest only (their spikes depend on their count since rest)".into(),
                });
            }
        }
        let par = self.parallel();
        let (u, o) = self.run(|| super::with_parallel(par, || forward(&lif, xt.data(), n, from)));
        let last = (t - 1) * n..t * n;
        let state = match keep {
            true => LifState {
                u: u[last.clone()].to_vec(),
                o: o[last].to_vec(),
            },
            false => LifState::rest(0),
        };
        let out = Tensor::new(xt.shape(), o)?;
        Ok((
            self.push(out, Op::Lif(Saved { lif, u, t }), vec![x.0]),
            state,
        ))
    }
}

/// LIF neurons' membranes and spikes at one time step (one row of `n` neurons): where a
/// run ended, for the next to start from ([`Tape::lif_steps_from`]).
#[derive(Debug, Clone, PartialEq)]
pub struct LifState {
    pub u: Vec<f32>,
    pub o: Vec<f32>,
}

impl LifState {
    /// `n` neurons at rest.
    pub fn rest(n: usize) -> Self {
        LifState {
            u: vec![0.0; n],
            o: vec![0.0; n],
        }
    }
}

/// Neurons per block of one time step's row; blocks run in parallel when the tape has
/// threads. Neurons are independent, so results do not depend on the split.
const BLOCK: usize = 16 * 1024;

/// Runs `f(first neuron, a block, b block)` over matching blocks of two rows.
fn blocks2(a: &mut [f32], b: &mut [f32], f: impl Fn(usize, &mut [f32], &mut [f32]) + Sync + Send) {
    use rayon::prelude::*;
    if super::parallel() {
        a.par_chunks_mut(BLOCK)
            .zip(b.par_chunks_mut(BLOCK))
            .enumerate()
            .for_each(|(i, (a, b))| f(i * BLOCK, a, b));
    } else {
        a.chunks_mut(BLOCK)
            .zip(b.chunks_mut(BLOCK))
            .enumerate()
            .for_each(|(i, (a, b))| f(i * BLOCK, a, b));
    }
}

/// Runs `f(first neuron, block)` over the blocks of one row.
fn blocks1(a: &mut [f32], f: impl Fn(usize, &mut [f32]) + Sync + Send) {
    use rayon::prelude::*;
    if super::parallel() {
        a.par_chunks_mut(BLOCK)
            .enumerate()
            .for_each(|(i, a)| f(i * BLOCK, a));
    } else {
        a.chunks_mut(BLOCK)
            .enumerate()
            .for_each(|(i, a)| f(i * BLOCK, a));
    }
}

/// Membranes and spikes of `n` neurons over the time-major input `x`, from rest (or from
/// `from`, not for signed neurons): lif-core's `Lif::run` (bit for bit), one time step at
/// a time over blocks of neurons. Spikes are 0 or 1, so the paper's reset factor
/// `τ e^{-o/τ}` takes one of two precomputed values.
fn forward(lif: &Lif, x: &[f32], n: usize, from: Option<&LifState>) -> (Vec<f32>, Vec<f32>) {
    let (tau, v_th) = (lif.tau, lif.v_th);
    let binary = |u: f32| if u > v_th { 1.0 } else { 0.0 };
    match lif.reset {
        Reset::Paper => forward_with(x, n, from, PaperCarry::new(tau), binary),
        Reset::Hard => forward_with(x, n, from, HardCarry { tau }, binary),
        Reset::Soft => forward_with(x, n, from, lif.soft_carry(), binary),
        // No count decides a ternary neuron's spike: its `Lif::fire`, count-free.
        Reset::Ternary => forward_with(x, n, from, lif.soft_carry(), |u| lif.fire(u, 0.0)),
        Reset::Signed => forward_signed(lif, x, n),
    }
}

/// Row `t` of the membranes, spikes and input (`n` neurons per time step), and the
/// previous step's membranes and spikes (none at `t = 0`).
type Rows<'a> = (
    &'a mut [f32],
    &'a mut [f32],
    &'a [f32],
    Option<(&'a [f32], &'a [f32])>,
);

fn step_rows<'a>(u: &'a mut [f32], o: &'a mut [f32], x: &'a [f32], n: usize, t: usize) -> Rows<'a> {
    let (u_prev, u_row) = u.split_at_mut(t * n);
    let (o_prev, o_row) = o.split_at_mut(t * n);
    let prev = (t > 0).then(|| (&u_prev[(t - 1) * n..], &o_prev[(t - 1) * n..]));
    (
        &mut u_row[..n],
        &mut o_row[..n],
        &x[t * n..(t + 1) * n],
        prev,
    )
}

/// One block of a time step's row: its index, membranes, spikes and net counts.
type Blocks<'a> = (usize, ((&'a mut [f32], &'a mut [f32]), &'a mut [f32]));

/// Signed neurons: `Lif::step` with each neuron's net count so far, which decides
/// whether it may fire a `-1` (and, with `max_spikes`, a `+1`); one time step at a time
/// over blocks of neurons and their counts.
fn forward_signed(lif: &Lif, x: &[f32], n: usize) -> (Vec<f32>, Vec<f32>) {
    use rayon::prelude::*;
    let mut u = vec![0f32; x.len()];
    let mut o = vec![0f32; x.len()];
    let mut fired = vec![0f32; n];
    let steps = x.len().checked_div(n).unwrap_or(0);
    for t in 0..steps {
        let (u_row, o_row, x_row, prev) = step_rows(&mut u, &mut o, x, n, t);
        let block = |(i, ((ub, ob), fb)): Blocks<'_>| {
            let r = i * BLOCK..i * BLOCK + ub.len();
            let now = ub.iter_mut().zip(ob.iter_mut()).zip(fb.iter_mut());
            let xb = &x_row[r.clone()];
            match prev {
                Some((up, op)) => {
                    let before = xb.iter().zip(&up[r.clone()]).zip(&op[r]);
                    for (((u, o), f), ((&x, &u0), &o0)) in now.zip(before) {
                        (*u, *o) = lif.step(u0, o0, *f, x);
                        *f += *o;
                    }
                }
                None => {
                    for (((u, o), f), &x) in now.zip(xb) {
                        (*u, *o) = lif.step(0.0, 0.0, *f, x);
                        *f += *o;
                    }
                }
            }
        };
        if super::parallel() {
            u_row
                .par_chunks_mut(BLOCK)
                .zip(o_row.par_chunks_mut(BLOCK))
                .zip(fired.par_chunks_mut(BLOCK))
                .enumerate()
                .for_each(block);
        } else {
            u_row
                .chunks_mut(BLOCK)
                .zip(o_row.chunks_mut(BLOCK))
                .zip(fired.chunks_mut(BLOCK))
                .enumerate()
                .for_each(block);
        }
    }
    (u, o)
}

/// `fire` gives a neuron's spike from its membrane (no count reaches it).
fn forward_with(
    x: &[f32],
    n: usize,
    from: Option<&LifState>,
    carry: impl Carry,
    fire: impl Fn(f32) -> f32 + Sync + Send,
) -> (Vec<f32>, Vec<f32>) {
    let mut u = vec![0f32; x.len()];
    let mut o = vec![0f32; x.len()];
    let steps = x.len().checked_div(n).unwrap_or(0);
    for t in 0..steps {
        let (u_row, o_row, x_row, prev) = step_rows(&mut u, &mut o, x, n, t);
        let prev = prev.or_else(|| from.map(|s| (&s.u[..], &s.o[..])));
        blocks2(u_row, o_row, |lo, ub, ob| {
            let xb = &x_row[lo..lo + ub.len()];
            match prev {
                Some((up, op)) => {
                    let (up, op) = (&up[lo..lo + ub.len()], &op[lo..lo + ub.len()]);
                    for j in 0..ub.len() {
                        ub[j] = carry.carry(up[j], op[j]) + xb[j];
                    }
                }
                None => ub.copy_from_slice(xb),
            }
            for (o, u) in ob.iter_mut().zip(ub.iter()) {
                *o = fire(*u);
            }
        });
    }
    (u, o)
}

/// `out` is the op's output, the spikes.
pub(super) fn backward(s: &Saved, g: &Tensor, out: &Tensor) -> Result<Vec<Option<Tensor>>> {
    let lif = s.lif;
    let (tau, v_th) = (lif.tau, lif.v_th);
    // The surrogate at neuron-step `i` (flat `t n + j`), from its saved membrane.
    let sg = |i: usize| lif.surrogate.grad(s.u[i], v_th);
    let (grad, spikes) = (g.data(), out.data());
    let gx = match lif.reset {
        Reset::Paper => backward_with(s, grad, spikes, sg, PaperCarry::new(tau)),
        Reset::Hard => backward_with(s, grad, spikes, sg, HardCarry { tau }),
        Reset::Soft => backward_with(s, grad, spikes, sg, lif.soft_carry()),
        Reset::Signed => {
            // A neuron that has fired may also fire at 0: its surrogate has a second
            // rectangle there; one at its `max_spikes` cannot fire at V_th, and loses
            // that rectangle (the count that gates both passes no gradient).
            let n = s.u.len().checked_div(s.t).unwrap_or(0);
            let mut fired = vec![0f32; s.u.len()];
            for t in 1..s.t {
                for j in 0..n {
                    fired[t * n + j] = fired[(t - 1) * n + j] + spikes[(t - 1) * n + j];
                }
            }
            let u = &s.u;
            let sg_at = |i: usize| {
                let neg = if fired[i] > 0.0 {
                    lif.surrogate.grad(u[i], 0.0)
                } else {
                    0.0
                };
                let pos = if lif.below_cap(fired[i]) { sg(i) } else { 0.0 };
                pos + neg
            };
            backward_with(s, grad, spikes, sg_at, lif.soft_carry())
        }
        Reset::Ternary => {
            // A second rectangle at -V_th, where the neuron fires -1.
            let sg_at = |i: usize| sg(i) + lif.surrogate.grad(s.u[i], -v_th);
            backward_with(s, grad, spikes, sg_at, lif.soft_carry())
        }
    };
    Ok(vec![Some(Tensor::new(g.shape(), gx)?)])
}

/// STBP's reverse-time recursion, one time step at a time over blocks of neurons; the
/// row of `∂L/∂x_{t+1} = ∂L/∂u_{t+1}` already written is the temporal path into step t.
fn backward_with(
    s: &Saved,
    g: &[f32],
    spikes: &[f32],
    sg: impl Fn(usize) -> f32 + Sync + Send,
    carry: impl Carry,
) -> Vec<f32> {
    let n = s.u.len().checked_div(s.t).unwrap_or(0);
    let mut gx = vec![0f32; s.u.len()];
    for t in (0..s.t).rev() {
        let (head, tail) = gx.split_at_mut((t + 1) * n);
        let row = &mut head[t * n..];
        let next = (t + 1 < s.t).then(|| &tail[..n]);
        let (u, o, g) = (
            &s.u[t * n..(t + 1) * n],
            &spikes[t * n..(t + 1) * n],
            &g[t * n..(t + 1) * n],
        );
        blocks1(row, |lo, part| {
            let r = lo..lo + part.len();
            let (u, o, g) = (&u[r.clone()], &o[r.clone()], &g[r.clone()]);
            match next {
                Some(next) => {
                    let next = &next[r];
                    for j in 0..part.len() {
                        let (dg_du, dg_do) = carry.partials(u[j], o[j]);
                        let go = g[j] + next[j] * dg_do;
                        part[j] = go * sg(t * n + lo + j) + next[j] * dg_du;
                    }
                }
                None => {
                    for j in 0..part.len() {
                        part[j] = g[j] * sg(t * n + lo + j);
                    }
                }
            }
        });
    }
    gx
}
