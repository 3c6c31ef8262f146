//! Images of warped events, the contrast-maximisation loss's core (Zhu et al. 2019,
//! section 3.2; Hagenaars et al. 2021, eq. 2-3): each event `(x, y, t, p)` of sample `n`
//! moves to the reference time `t_ref` along the flow at its pixel,
//! `(x + (t_ref - t) u, y + (t_ref - t) v)` with `(u, v) = flow[n, :, y, x]` the
//! displacement over the window and `t` the event's time in it scaled to `[0, 1]`, and is
//! splatted bilinearly onto the four pixels around its new position (a neighbour outside
//! the image gets nothing). Per polarity the op returns the image of average timestamps,
//! `T(q) = Σ_e w_e(q) τ_e / (Σ_e w_e(q) + ε)` with `τ_e = 1 - |t_ref - t_e|` (the time
//! from the window's other end): events that the flow carries onto one another leave
//! sharp, low images. Differentiable in the flow.

use super::Op;
use crate::error::{Error, Result};
use crate::tape::{Tape, Var};
use crate::tensor::Tensor;
use std::sync::Arc;

/// One event to warp: sample `n`, pixel `(x, y)`, time `t` in `[0, 1]` of the window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WarpEvent {
    pub n: u32,
    pub x: u16,
    pub y: u16,
    pub t: f32,
    pub positive: bool,
}

#[derive(Debug)]
pub(crate) struct Saved {
    events: Arc<[WarpEvent]>,
    t_ref: f32,
    eps: f32,
    /// `Σ_e w_e(q)` per sample, polarity and pixel, `[N, 2, H, W]`.
    weight: Vec<f32>,
}

/// The four bilinear neighbours of the event's warped position that lie inside the
/// image, as (flat pixel, weight, d weight / dx, d weight / dy).
fn splat(
    e: &WarpEvent,
    u: f32,
    v: f32,
    t_ref: f32,
    h: usize,
    w: usize,
) -> [Option<(usize, f32, f32, f32)>; 4] {
    let s = t_ref - e.t;
    let (px, py) = (e.x as f32 + s * u, e.y as f32 + s * v);
    let (fx, fy) = (px.floor(), py.floor());
    let (ax, ay) = (px - fx, py - fy);
    let mut out = [None; 4];
    for (k, (dx, dy)) in [(0, 0), (1, 0), (0, 1), (1, 1)].into_iter().enumerate() {
        let (qx, qy) = (fx + dx as f32, fy + dy as f32);
        if !(qx >= 0.0 && qy >= 0.0 && qx < w as f32 && qy < h as f32) {
            continue;
        }
        let (wx, gx) = if dx == 0 { (1.0 - ax, -1.0) } else { (ax, 1.0) };
        let (wy, gy) = if dy == 0 { (1.0 - ay, -1.0) } else { (ay, 1.0) };
        out[k] = Some((qy as usize * w + qx as usize, wx * wy, gx * wy, wx * gy));
    }
    out
}

/// `[N, H, W]` of a flow `[N, 2, H, W]`.
fn dims(flow: &Tensor) -> Result<[usize; 3]> {
    match flow.shape() {
        [n, 2, h, w] => Ok([*n, *h, *w]),
        s => Err(Error::ShapeMismatch {
            op: "warped_timestamps",
            expected: "flow [N, 2, H, W]".into(),
            got: s.to_vec(),
        }),
    }
}

/// Where an event reads and writes: the flat indices of its flow `(u, v)`, the start of
/// its sample's and polarity's image, and its timestamp `τ` toward `t_ref`.
fn placement(e: &WarpEvent, t_ref: f32, h: usize, w: usize) -> (usize, usize, usize, f32) {
    let (n, p, plane) = (e.n as usize, e.y as usize * w + e.x as usize, h * w);
    let image = (2 * n + usize::from(!e.positive)) * plane;
    (
        2 * n * plane + p,
        (2 * n + 1) * plane + p,
        image,
        1.0 - (t_ref - e.t).abs(),
    )
}

impl Tape {
    /// Per-polarity images of average timestamps `[N, 2, H, W]` (channel 0 the positive
    /// events) of `events` warped by `flow [N, 2, H, W]` to `t_ref`; `eps` keeps the
    /// division finite where no event lands. An error names an event outside the flow.
    pub fn warped_timestamps(
        &mut self,
        flow: Var,
        events: Arc<[WarpEvent]>,
        t_ref: f32,
        eps: f32,
    ) -> Result<Var> {
        let ft = self.value(flow);
        let [n, h, w] = dims(ft)?;
        if let Some(e) = events
            .iter()
            .find(|e| e.n as usize >= n || e.x as usize >= w || e.y as usize >= h)
        {
            return Err(Error::Domain {
                op: "warped_timestamps",
                reason: format!(
                    "event of sample {} at ({}, {}) outside the flow of shape {:?}",
                    e.n,
                    e.x,
                    e.y,
                    ft.shape()
                ),
            });
        }
        let fd = ft.data();
        let plane = h * w;
        let mut weight = vec![0f32; n * 2 * plane];
        let mut stamp = vec![0f32; n * 2 * plane];
        for e in events.iter() {
            let (ui, vi, base, tau) = placement(e, t_ref, h, w);
            for (q, wq, _, _) in splat(e, fd[ui], fd[vi], t_ref, h, w).into_iter().flatten() {
                weight[base + q] += wq;
                stamp[base + q] += wq * tau;
            }
        }
        let out: Vec<f32> = stamp
            .iter()
            .zip(&weight)
            .map(|(s, c)| s / (c + eps))
            .collect();
        let value = Tensor::new(&[n, 2, h, w], out)?;
        let saved = Saved {
            events,
            t_ref,
            eps,
            weight,
        };
        Ok(self.push(value, Op::EventWarp(saved), vec![flow.0]))
    }
}

/// `dL/dw_e(q) = g(q) (τ_e - T(q)) / (Σ w(q) + ε)`, carried to the event's flow through
/// the bilinear weights' slopes times `t_ref - t_e`.
pub(super) fn backward(
    s: &Saved,
    g: &Tensor,
    p: &[&Tensor],
    out: &Tensor,
) -> Result<Vec<Option<Tensor>>> {
    let ft = p[0];
    let [_, h, w] = dims(ft)?;
    let (fd, gd, od) = (ft.data(), g.data(), out.data());
    let mut gf = vec![0f32; ft.len()];
    for e in s.events.iter() {
        let (ui, vi, base, tau) = placement(e, s.t_ref, h, w);
        let (mut dx, mut dy) = (0f32, 0f32);
        for (q, _, gx, gy) in splat(e, fd[ui], fd[vi], s.t_ref, h, w)
            .into_iter()
            .flatten()
        {
            let i = base + q;
            let dw = gd[i] * (tau - od[i]) / (s.weight[i] + s.eps);
            dx += dw * gx;
            dy += dw * gy;
        }
        let step = s.t_ref - e.t;
        gf[ui] += dx * step;
        gf[vi] += dy * step;
    }
    Ok(vec![Some(Tensor::new(ft.shape(), gf)?)])
}
