//! Ground truth for a prediction window, as EV-FlowNet's `estimate_corresponding_gt_flow`
//! computes it. GT frame `i` is the displacement over `[ts[i], ts[i+1]]` (here
//! `flows[i].t0 .. flows[i].t1`).
//!
//! - The GT frame whose interval contains `t0` is found (`searchsorted(ts, t0, 'right') - 1`).
//! - If the window is shorter than that interval (`gt_dt > dt`, the dt = 1 case), the GT is
//!   that frame scaled by `dt / gt_dt` — even if the window runs into the next interval.
//! - Otherwise (dt = 4) pixel positions are propagated through successive GT frames by
//!   nearest-neighbour lookup, the first and last partial intervals scaled by their time
//!   fraction. As in the original, x and y are masked separately wherever the sampled
//!   flow is exactly 0 or the position leaves the image, and masked components are 0.

use crate::error::{Error, Result};
use dvs_events::FlowField;
use ndarray::Array2;

/// Why no GT exists for a window.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NoGt {
    /// The window starts before the first GT timestamp (skipped and counted by the protocol).
    BeforeFirst,
    /// The window ends after the last GT interval.
    AfterLast,
}

/// A displacement field `(u, v)`.
pub type Displacement = (Array2<f32>, Array2<f32>);

/// Nearest-neighbour sample of `f` at `(x, y)` (pixel indices), 0 outside (OpenCV's
/// `remap` with `INTER_NEAREST` and a constant zero border).
#[inline]
fn nearest(f: &Array2<f32>, x: f32, y: f32) -> f32 {
    let (h, w) = f.dim();
    let (xi, yi) = (x.round(), y.round());
    if xi < 0.0
        || yi < 0.0
        || xi >= w as f32
        || yi >= h as f32
        || !xi.is_finite()
        || !yi.is_finite()
    {
        return 0.0;
    }
    f[[yi as usize, xi as usize]]
}

/// GT displacement `(u, v)` over `[t0, t1]` (µs).
pub fn gt_for_window(
    flows: &[FlowField],
    t0: i64,
    t1: i64,
) -> Result<std::result::Result<Displacement, NoGt>> {
    if t1 <= t0 {
        return Err(Error::Invalid(format!("empty window [{t0}, {t1}]")));
    }
    let Some(first) = flows.first() else {
        return Err(Error::Invalid("no ground-truth frames".into()));
    };
    if flows
        .iter()
        .any(|f| f.u.dim() != first.u.dim() || f.v.dim() != first.u.dim() || f.t1 <= f.t0)
    {
        return Err(Error::Invalid(
            "GT frames differ in shape or have empty intervals".into(),
        ));
    }
    let k = flows.partition_point(|f| f.t0 <= t0);
    if k == 0 {
        return Ok(Err(NoGt::BeforeFirst));
    }
    let mut it = k - 1;
    let g = &flows[it];
    let gt_dt = (g.t1 - g.t0) as f64;
    let dt = (t1 - t0) as f64;
    if gt_dt > dt {
        let s = (dt / gt_dt) as f32;
        return Ok(Ok((g.u.mapv(|v| v * s), g.v.mapv(|v| v * s))));
    }
    let (h, w) = g.u.dim();
    let mut xs = Array2::from_shape_fn((h, w), |(_, x)| x as f32);
    let mut ys = Array2::from_shape_fn((h, w), |(y, _)| y as f32);
    let (x0, y0) = (xs.clone(), ys.clone());
    let mut xm = Array2::from_elem((h, w), true);
    let mut ym = Array2::from_elem((h, w), true);
    let mut prop = |f: &FlowField, scale: f32, xs: &mut Array2<f32>, ys: &mut Array2<f32>| {
        let fx = Array2::from_shape_fn((h, w), |(y, x)| nearest(&f.u, xs[[y, x]], ys[[y, x]]));
        let fy = Array2::from_shape_fn((h, w), |(y, x)| nearest(&f.v, xs[[y, x]], ys[[y, x]]));
        ndarray::Zip::from(&mut xm)
            .and(&fx)
            .for_each(|m, &v| *m &= v != 0.0);
        ndarray::Zip::from(&mut ym)
            .and(&fy)
            .for_each(|m, &v| *m &= v != 0.0);
        *xs += &fx.mapv(|v| v * scale);
        *ys += &fy.mapv(|v| v * scale);
    };
    prop(g, ((g.t1 - t0) as f64 / gt_dt) as f32, &mut xs, &mut ys);
    it += 1;
    loop {
        let Some(f) = flows.get(it) else {
            return Ok(Err(NoGt::AfterLast));
        };
        if f.t1 < t1 {
            prop(f, 1.0, &mut xs, &mut ys);
            it += 1;
        } else {
            prop(
                f,
                ((t1 - f.t0) as f64 / (f.t1 - f.t0) as f64) as f32,
                &mut xs,
                &mut ys,
            );
            break;
        }
    }
    let mut u = &xs - &x0;
    let mut v = &ys - &y0;
    ndarray::Zip::from(&mut u).and(&xm).for_each(|a, &m| {
        if !m {
            *a = 0.0
        }
    });
    ndarray::Zip::from(&mut v).and(&ym).for_each(|a, &m| {
        if !m {
            *a = 0.0
        }
    });
    Ok(Ok((u, v)))
}
