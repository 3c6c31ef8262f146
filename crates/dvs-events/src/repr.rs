//! Event representations used by the papers, each a pure function of a slice of events.
//!
//! | function | shape | what |
//! |---|---|---|
//! | [`spike_tensor`] | `[T, 2, H, W]` | ON/OFF spikes in bins of `bin_us` (1 ms in the SNN paper, section 2.1) |
//! | [`count_image`] | `[2, H, W]` | events per pixel, ON and OFF |
//! | [`timestamp_image`] | `[2, H, W]` | time of the latest ON / OFF event, scaled to [0, 1] over the window |
//! | [`ev_flownet_image`] | `[4, H, W]` | EV-FlowNet's input: the two above stacked |
//! | [`voxel_grid`] | `[B, H, W]` | the thesis's eq. (2.6), temporal bilinear weights |
//! | [`virtual_frame`] | `[H, W]` | the slicing paper's eq. (3)/(5): events accumulated per pixel |
//! | [`HighPassFilter`] | `[H, W]` | the thesis's eq. (4.1) |
//! | [`LeakyIntegrator`] | `[H, W]` | the thesis's eq. (4.2) |
//!
//! Channel 0 is ON and channel 1 is OFF throughout. Time bins are half-open,
//! `[t0 + k·bin, t0 + (k+1)·bin)`, so an event exactly on a bin edge belongs to the later bin.
//! Every function returns an error naming the event when a coordinate is off the sensor.

use crate::buffer::EventSlice;
use crate::error::{Error, Result};
use crate::types::Resolution;
use ndarray::{Array2, Array3, Array4};

fn off_sensor(s: &EventSlice<'_>, i: usize, res: Resolution) -> Error {
    Error::InvalidArgument(format!(
        "event {} at ({}, {}) lies outside the {res} sensor",
        s.start + i,
        s.x[i],
        s.y[i]
    ))
}

/// Row-major pixel index of event `i`, or the error naming it when it is off the sensor.
#[inline]
fn pixel(events: &EventSlice<'_>, i: usize, res: Resolution) -> Result<usize> {
    let (x, y) = (events.x[i], events.y[i]);
    if x >= res.width || y >= res.height {
        return Err(off_sensor(events, i, res));
    }
    Ok(y as usize * res.width as usize + x as usize)
}

/// Number of `bin_us` bins needed to cover `[t0, t1)` (at least 1).
pub fn bins_for(t0: i64, t1: i64, bin_us: i64) -> usize {
    if bin_us <= 0 || t1 <= t0 {
        return 1;
    }
    (((t1 - t0) + bin_us - 1) / bin_us) as usize
}

/// What a spike-tensor cell holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SpikeMode {
    /// 1 if the pixel had at least one event of that polarity in the bin (a spike).
    #[default]
    Binary,
    /// The number of such events.
    Count,
}

/// ON/OFF spike tensor `[n_bins, 2, H, W]` of the events in `[t0, t0 + n_bins·bin_us)`;
/// events outside that window are ignored. Events must be in time order (as buffers are).
/// Allocates a new tensor; loops over many slices should reuse one with
/// [`spike_tensor_into`] and [`spike_tensor_clear`].
pub fn spike_tensor(
    events: EventSlice<'_>,
    res: Resolution,
    t0: i64,
    n_bins: usize,
    bin_us: i64,
    mode: SpikeMode,
) -> Result<Array4<f32>> {
    if n_bins == 0 {
        return Err(Error::InvalidArgument(
            "spike tensor needs n_bins > 0".into(),
        ));
    }
    let mut out = Array4::<f32>::zeros((n_bins, 2, res.height as usize, res.width as usize));
    spike_tensor_into(&mut out, events, t0, bin_us, mode)?;
    Ok(out)
}

/// Writes the spikes of `events` into `out` (`[T, 2, H, W]`, expected zero where the
/// events land), the bins starting at `t0`. The sensor size is `out`'s.
pub fn spike_tensor_into(
    out: &mut Array4<f32>,
    events: EventSlice<'_>,
    t0: i64,
    bin_us: i64,
    mode: SpikeMode,
) -> Result<()> {
    spike_cells(out, events, t0, bin_us, |c| match mode {
        SpikeMode::Binary => *c = 1.0,
        SpikeMode::Count => *c += 1.0,
    })
}

/// Zeroes the cells of `out` that `events` set: cost proportional to the events, not to
/// the tensor, so one buffer serves every slice.
pub fn spike_tensor_clear(
    out: &mut Array4<f32>,
    events: EventSlice<'_>,
    t0: i64,
    bin_us: i64,
) -> Result<()> {
    spike_cells(out, events, t0, bin_us, |c| *c = 0.0)
}

fn spike_cells(
    out: &mut Array4<f32>,
    events: EventSlice<'_>,
    t0: i64,
    bin_us: i64,
    mut cell: impl FnMut(&mut f32),
) -> Result<()> {
    let (n_bins, c2, h, w) = out.dim();
    if bin_us <= 0 || n_bins == 0 || c2 != 2 {
        return Err(Error::InvalidArgument(format!(
            "spike tensor needs bin_us > 0 and shape [T > 0, 2, H, W], got {bin_us} us and {:?}",
            out.dim()
        )));
    }
    let res = Resolution::new(w as u16, h as u16);
    let plane = w * h;
    let o = out
        .as_slice_mut()
        .ok_or_else(|| Error::InvalidArgument("spike tensor must be contiguous".into()))?;
    let t_end = t0.saturating_add(bin_us.saturating_mul(n_bins as i64));
    let start = events.t.partition_point(|&t| t < t0);
    let (mut bin, mut edge_lo, mut edge_hi) = (0usize, t0, t0 + bin_us);
    for i in start..events.len() {
        let t = events.t[i];
        if t >= t_end {
            break;
        }
        let px = pixel(&events, i, res)?;
        if t >= edge_hi || t < edge_lo {
            bin = ((t - t0) / bin_us) as usize;
            edge_lo = t0 + bin as i64 * bin_us;
            edge_hi = edge_lo + bin_us;
        }
        let c = usize::from(!events.on[i]);
        cell(&mut o[(bin * 2 + c) * plane + px]);
    }
    Ok(())
}

/// Events per pixel, `[2, H, W]`.
pub fn count_image(events: EventSlice<'_>, res: Resolution) -> Result<Array3<f32>> {
    let (w, h) = (res.width as usize, res.height as usize);
    let mut out = Array3::<f32>::zeros((2, h, w));
    let o = out
        .as_slice_mut()
        .ok_or_else(|| Error::InvalidArgument("layout".into()))?;
    for i in 0..events.len() {
        let px = pixel(&events, i, res)?;
        o[usize::from(!events.on[i]) * w * h + px] += 1.0;
    }
    Ok(out)
}

/// Events per pixel of each slice `ranges[k]` of `events` (indices into it): `[n, 2, H, W]`,
/// ON then OFF, as [`count_image`] of each slice, in one tensor.
pub fn count_images(
    events: EventSlice<'_>,
    res: Resolution,
    ranges: &[std::ops::Range<usize>],
) -> Result<Array4<f32>> {
    let mut out = vec![0f32; ranges.len() * 2 * res.pixels()];
    count_images_into(&mut out, events, res, ranges)?;
    let (w, h) = (res.width as usize, res.height as usize);
    Array4::from_shape_vec((ranges.len(), 2, h, w), out)
        .map_err(|e| Error::InvalidArgument(e.to_string()))
}

/// A cell type count images are written in: `f32`, the network's input, or `i16`, as
/// tonic's frames (counts past `i16::MAX` saturate).
pub trait CountCell: Copy {
    fn from_count(n: u32) -> Self;
}

impl CountCell for f32 {
    fn from_count(n: u32) -> Self {
        n as f32
    }
}

impl CountCell for i16 {
    fn from_count(n: u32) -> Self {
        i16::try_from(n).unwrap_or(i16::MAX)
    }
}

/// [`count_images`] into `out` (`n * 2 * H * W` cells, zero). Cells an event reaches
/// are written once each, nothing else is touched: a fresh allocation's pages are then
/// faulted once, on that write, where counting in place faults them twice (a read, then
/// a write), and on large tensors the page faults cost more than the counting.
pub fn count_images_into<T: CountCell>(
    out: &mut [T],
    events: EventSlice<'_>,
    res: Resolution,
    ranges: &[std::ops::Range<usize>],
) -> Result<()> {
    let plane = res.pixels();
    if out.len() != ranges.len() * 2 * plane {
        return Err(Error::InvalidArgument(format!(
            "count images: {} cells for {} slices of 2 x {plane} pixels",
            out.len(),
            ranges.len()
        )));
    }
    let mut counts = vec![0u32; 2 * plane];
    let mut touched = Vec::new();
    for (r, o) in ranges.iter().zip(out.chunks_exact_mut(2 * plane)) {
        let part = events.get_range(r.clone()).ok_or_else(|| {
            Error::InvalidArgument(format!(
                "slice {r:?} is not a range of the {} events",
                events.len()
            ))
        })?;
        for i in 0..part.len() {
            let k = usize::from(!part.on[i]) * plane + pixel(&part, i, res)?;
            if counts[k] == 0 {
                touched.push(k);
            }
            counts[k] += 1;
        }
        for &k in &touched {
            o[k] = T::from_count(counts[k]);
            counts[k] = 0;
        }
        touched.clear();
    }
    Ok(())
}

/// Latest-event time per pixel and polarity, `(t - t0) / (t1 - t0)`, 0 where no event.
pub fn timestamp_image(
    events: EventSlice<'_>,
    res: Resolution,
    t0: i64,
    t1: i64,
) -> Result<Array3<f32>> {
    if t1 <= t0 {
        return Err(Error::InvalidArgument(format!("empty window [{t0}, {t1})")));
    }
    let (w, h) = (res.width as usize, res.height as usize);
    let mut out = Array3::<f32>::zeros((2, h, w));
    let o = out
        .as_slice_mut()
        .ok_or_else(|| Error::InvalidArgument("layout".into()))?;
    let span = (t1 - t0) as f64;
    for i in 0..events.len() {
        let px = pixel(&events, i, res)?;
        let v = ((events.t[i] - t0) as f64 / span).clamp(0.0, 1.0) as f32;
        let k = usize::from(!events.on[i]) * w * h + px;
        o[k] = o[k].max(v);
    }
    Ok(out)
}

/// EV-FlowNet's four-channel input `[4, H, W]`: ON count, OFF count, ON latest time, OFF
/// latest time (times scaled over `[t0, t1]`).
pub fn ev_flownet_image(
    events: EventSlice<'_>,
    res: Resolution,
    t0: i64,
    t1: i64,
) -> Result<Array3<f32>> {
    let c = count_image(events, res)?;
    let t = timestamp_image(events, res, t0, t1)?;
    ndarray::concatenate(ndarray::Axis(0), &[c.view(), t.view()])
        .map_err(|e| Error::InvalidArgument(e.to_string()))
}

/// How [`voxel_grid`] maps time onto `[0, B - 1]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum VoxelTime {
    /// First event to 0, last event to B - 1: eq. (2.6) with its denominator read as the
    /// span of the events, as in Zhu et al.'s code.
    #[default]
    EventSpan,
    /// The window `[t0, t1]` to `[0, B - 1]`, so grids of adjacent windows line up.
    Window { t0: i64, t1: i64 },
    /// First event to 0, last event to B, as tonic's `ToVoxelGrid` scales it: the last
    /// event then lies past the last bin and adds nothing.
    EventSpanToBins,
}

/// Voxel grid `[bins, H, W]` (thesis eq. 2.6): `V(x, y, b) = Σ p_i max(0, 1 - |b - t*_i|)`,
/// `t*_i = (B - 1)(t_i - t_first) / (t_last - t_first)`, `p_i = ±1`. With integer pixel
/// coordinates the spatial kernels select the event's own pixel. A zero time span puts
/// every event in bin 0.
pub fn voxel_grid(
    events: EventSlice<'_>,
    res: Resolution,
    bins: usize,
    time: VoxelTime,
) -> Result<Array3<f32>> {
    if bins == 0 {
        return Err(Error::InvalidArgument(
            "voxel grid needs at least one bin".into(),
        ));
    }
    let (w, h) = (res.width as usize, res.height as usize);
    let plane = w * h;
    let mut out = vec![0f32; bins * plane];
    let (ta, tb) = match time {
        VoxelTime::EventSpan | VoxelTime::EventSpanToBins => events.time_span().unwrap_or((0, 0)),
        VoxelTime::Window { t0, t1 } => (t0, t1),
    };
    let last = match time {
        VoxelTime::EventSpanToBins => bins,
        _ => bins - 1,
    };
    let scale = if tb > ta {
        last as f64 / (tb - ta) as f64
    } else {
        0.0
    };
    let mut block = VoxelBlock::default();
    let mut start = 0;
    while start < events.len() {
        let end = (start + VOXEL_BLOCK).min(events.len());
        block.weigh(&events, start..end, res, (ta, scale, last))?;
        for k in 0..end - start {
            // A cell past the grid is an event in bin `bins` (the last one, "tonic").
            let c = block.cell[k] as usize;
            if let Some(v) = out.get_mut(c) {
                *v += block.left[k];
            }
            if block.right[k] != 0.0
                && let Some(v) = out.get_mut(c.saturating_add(plane))
            {
                *v += block.right[k];
            }
        }
        start = end;
    }
    Array3::from_shape_vec((bins, h, w), out).map_err(|e| Error::InvalidArgument(e.to_string()))
}

/// Events per block of [`voxel_grid`]'s two passes: the first weighs each event (its
/// cell and the shares of its two bins, without branches, so that it compiles to packed
/// arithmetic), the second adds the shares.
const VOXEL_BLOCK: usize = 512;

/// One block's cells (bin `lo` x plane + pixel) and the shares of bins `lo` and `lo + 1`.
#[derive(Debug)]
struct VoxelBlock {
    cell: [u64; VOXEL_BLOCK],
    left: [f32; VOXEL_BLOCK],
    right: [f32; VOXEL_BLOCK],
}

impl Default for VoxelBlock {
    fn default() -> Self {
        VoxelBlock {
            cell: [0; VOXEL_BLOCK],
            left: [0.0; VOXEL_BLOCK],
            right: [0.0; VOXEL_BLOCK],
        }
    }
}

impl VoxelBlock {
    /// Weighs events `range` of `ev`: time `t` maps to `ts = (t - ta) x scale` clamped to
    /// `[0, last]`, bin `lo = floor(ts)` gets `p (1 - frac)` and `lo + 1` gets `p frac`.
    /// Blocks whose times lie within 2^31 µs after `ta`, in a grid of at most 2^32 cells,
    /// take 32-bit integers to and from the f64 (packed on any x86-64), others 64-bit;
    /// both give the same values.
    fn weigh(
        &mut self,
        ev: &EventSlice<'_>,
        range: std::ops::Range<usize>,
        res: Resolution,
        (ta, scale, last): (i64, f64, usize),
    ) -> Result<()> {
        let (t, x, y, on) = (
            &ev.t[range.clone()],
            &ev.x[range.clone()],
            &ev.y[range.clone()],
            &ev.on[range.clone()],
        );
        // Reductions without early exits, which compile to packed compares.
        let off = x.iter().zip(y).fold(false, |b, (&x, &y)| {
            b | (x >= res.width) | (y >= res.height)
        });
        if off && let Some(k) = (0..t.len()).find(|&k| x[k] >= res.width || y[k] >= res.height) {
            return Err(off_sensor(ev, range.start + k, res));
        }
        let w = u64::from(res.width);
        let plane = w * u64::from(res.height);
        let narrow = (last as u64 + 1) * plane <= u64::from(u32::MAX)
            && t.iter().fold(true, |b, &v| {
                b & (v >= ta) & (v.wrapping_sub(ta) <= i64::from(i32::MAX))
            });
        if narrow {
            self.fill::<true>((t, x, y, on), (ta, scale, last), w, plane);
        } else {
            self.fill::<false>((t, x, y, on), (ta, scale, last), w, plane);
        }
        Ok(())
    }

    /// The loop of [`VoxelBlock::weigh`]; `NARROW`: 32-bit time offsets and cells.
    #[inline(always)]
    fn fill<const NARROW: bool>(
        &mut self,
        (t, x, y, on): (&[i64], &[u16], &[u16], &[bool]),
        (ta, scale, last): (i64, f64, usize),
        w: u64,
        plane: u64,
    ) {
        let lastf = last as f64;
        for k in 0..t.len() {
            let (cell, frac) = if NARROW {
                let ts = (f64::from((t[k] - ta) as i32) * scale).clamp(0.0, lastf);
                let lo = ts as i32;
                let px = u32::from(y[k]) * w as u32 + u32::from(x[k]);
                let cell = u64::from(lo as u32 * plane as u32 + px);
                (cell, (ts - f64::from(lo)) as f32)
            } else {
                let ts = ((t[k] - ta) as f64 * scale).clamp(0.0, lastf);
                let lo = ts as u64; // ts >= 0: truncation is floor
                let px = u64::from(y[k]) * w + u64::from(x[k]);
                let cell = lo.saturating_mul(plane).saturating_add(px);
                (cell, (ts - lo as f64) as f32)
            };
            let p = f32::from(i8::from(on[k]) * 2 - 1);
            self.cell[k] = cell;
            self.left[k] = p * (1.0 - frac);
            self.right[k] = p * frac;
        }
    }
}

/// The slicing paper's virtual frame (eq. 3 and 5): the number of events at each pixel.
pub fn virtual_frame(events: EventSlice<'_>, res: Resolution) -> Result<Array2<f32>> {
    let (w, h) = (res.width as usize, res.height as usize);
    let mut out = Array2::<f32>::zeros((h, w));
    let o = out
        .as_slice_mut()
        .ok_or_else(|| Error::InvalidArgument("layout".into()))?;
    for i in 0..events.len() {
        let px = pixel(&events, i, res)?;
        o[px] += 1.0;
    }
    Ok(out)
}

/// High-pass filter reconstruction (thesis eq. 4.1, after Scheerlinck et al.):
/// at each event, `L ← exp(-α Δt) L + p` with `Δt` the time since the pixel's previous
/// event (or since the filter's start) and `p = ±contrast`. Stateful, so it runs over a
/// stream chunk by chunk.
#[derive(Debug, Clone)]
pub struct HighPassFilter {
    res: Resolution,
    /// Cut-off frequency α in rad/s.
    pub alpha: f64,
    /// Value added per event (the contrast threshold; 1 in eq. 4.1).
    pub contrast: f32,
    state: Vec<f32>,
    last: Vec<i64>,
}

impl HighPassFilter {
    pub fn new(res: Resolution, alpha: f64, t_start: i64) -> Self {
        HighPassFilter {
            res,
            alpha,
            contrast: 1.0,
            state: vec![0.0; res.pixels()],
            last: vec![t_start; res.pixels()],
        }
    }
    /// Feeds events in time order.
    pub fn update(&mut self, events: EventSlice<'_>) -> Result<()> {
        for i in 0..events.len() {
            let k = pixel(&events, i, self.res)?;
            let dt = (events.t[i] - self.last[k]).max(0) as f64 * 1e-6;
            let p = if events.on[i] {
                self.contrast
            } else {
                -self.contrast
            };
            self.state[k] = ((-self.alpha * dt).exp() as f32) * self.state[k] + p;
            self.last[k] = events.t[i];
        }
        Ok(())
    }
    /// The reconstruction at time `t`: every pixel decayed from its last event to `t`.
    pub fn image_at(&self, t: i64) -> Array2<f32> {
        let (w, h) = (self.res.width as usize, self.res.height as usize);
        Array2::from_shape_fn((h, w), |(y, x)| {
            let k = y * w + x;
            let dt = (t - self.last[k]).max(0) as f64 * 1e-6;
            ((-self.alpha * dt).exp() as f32) * self.state[k]
        })
    }
}

/// Leaky integrator reconstruction (thesis eq. 4.2): at each event of a pixel,
/// `L ← β L + p`, `β ∈ [0, 1]`, `p = ±1`; β = 1 integrates directly.
#[derive(Debug, Clone)]
pub struct LeakyIntegrator {
    res: Resolution,
    pub beta: f32,
    state: Vec<f32>,
}

impl LeakyIntegrator {
    pub fn new(res: Resolution, beta: f32) -> Result<Self> {
        if !(0.0..=1.0).contains(&beta) {
            return Err(Error::InvalidArgument(format!(
                "leak β must be in [0, 1], got {beta}"
            )));
        }
        Ok(LeakyIntegrator {
            res,
            beta,
            state: vec![0.0; res.pixels()],
        })
    }
    pub fn update(&mut self, events: EventSlice<'_>) -> Result<()> {
        for i in 0..events.len() {
            let k = pixel(&events, i, self.res)?;
            self.state[k] = self.beta * self.state[k] + if events.on[i] { 1.0 } else { -1.0 };
        }
        Ok(())
    }
    pub fn image(&self) -> Array2<f32> {
        let (w, h) = (self.res.width as usize, self.res.height as usize);
        Array2::from_shape_fn((h, w), |(y, x)| self.state[y * w + x])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Event, EventBuffer, Polarity};

    fn buf(ev: &[(i64, u16, u16, bool)]) -> EventBuffer {
        ev.iter()
            .map(|&(t, x, y, on)| Event {
                t,
                x,
                y,
                polarity: Polarity::from_bool(on),
            })
            .collect()
    }
    const R: Resolution = Resolution::new(3, 2);

    #[test]
    fn spike_bins_are_half_open_at_exact_millisecond_edges() {
        // t0 = 1000: bins [1000, 2000), [2000, 3000), [3000, 4000).
        let b = buf(&[
            (999, 0, 0, true),   // before the window: ignored
            (1000, 0, 0, true),  // bin 0
            (1999, 1, 0, false), // bin 0, OFF
            (2000, 2, 1, true),  // exactly on the edge: bin 1
            (2000, 2, 1, true),  // same pixel again: still one spike, two counts
            (3999, 0, 1, true),  // bin 2
            (4000, 0, 1, true),  // end of window: ignored
        ]);
        let s = spike_tensor(b.as_slice(), R, 1000, 3, 1000, SpikeMode::Binary).unwrap();
        assert_eq!(s.dim(), (3, 2, 2, 3));
        assert_eq!(s.sum(), 4.0);
        assert_eq!(s[[0, 0, 0, 0]], 1.0);
        assert_eq!(s[[0, 1, 0, 1]], 1.0);
        assert_eq!(s[[1, 0, 1, 2]], 1.0);
        assert_eq!(s[[2, 0, 1, 0]], 1.0);
        let mut c = spike_tensor(b.as_slice(), R, 1000, 3, 1000, SpikeMode::Count).unwrap();
        assert_eq!(c[[1, 0, 1, 2]], 2.0);
        // Clearing the same events leaves a zero tensor, ready for the next slice.
        spike_tensor_clear(&mut c, b.as_slice(), 1000, 1000).unwrap();
        assert_eq!(c.sum(), 0.0);
        spike_tensor_into(&mut c, b.as_slice(), 1000, 1000, SpikeMode::Binary).unwrap();
        assert_eq!(c, s);
        assert_eq!(bins_for(1000, 4000, 1000), 3);
        assert_eq!(bins_for(1000, 4001, 1000), 4);
    }

    #[test]
    fn voxel_weights_interpolate_linearly_in_time() {
        // Span 0..400 over B = 3 bins: t* = 2 t / 400.
        let b = buf(&[
            (0, 0, 0, true),
            (100, 1, 0, true),
            (300, 1, 0, false),
            (400, 2, 1, true),
        ]);
        let v = voxel_grid(b.as_slice(), R, 3, VoxelTime::EventSpan).unwrap();
        assert_eq!(v[[0, 0, 0]], 1.0);
        // t* = 0.5 (ON): 0.5 to bins 0 and 1; t* = 1.5 (OFF): -0.5 to bins 1 and 2.
        assert!((v[[0, 0, 1]] - 0.5).abs() < 1e-6);
        assert!((v[[1, 0, 1]] - 0.0).abs() < 1e-6);
        assert!((v[[2, 0, 1]] + 0.5).abs() < 1e-6);
        assert_eq!(v[[2, 1, 2]], 1.0);
        // Every event's weights sum to its polarity.
        assert!((v.sum() - 2.0).abs() < 1e-6);
    }

    /// The voxel grid's accumulation, event by event, as it read before its two-pass
    /// blocks: the blocks must give these values bit for bit.
    fn voxel_reference(
        ev: &EventBuffer,
        res: Resolution,
        bins: usize,
        time: VoxelTime,
    ) -> Vec<f32> {
        let s = ev.as_slice();
        let plane = res.pixels();
        let mut out = vec![0f32; bins * plane];
        let (ta, tb) = match time {
            VoxelTime::Window { t0, t1 } => (t0, t1),
            _ => s.time_span().unwrap_or((0, 0)),
        };
        let last = if time == VoxelTime::EventSpanToBins {
            bins
        } else {
            bins - 1
        };
        let scale = if tb > ta {
            last as f64 / (tb - ta) as f64
        } else {
            0.0
        };
        for i in 0..s.len() {
            let px = s.y[i] as usize * res.width as usize + s.x[i] as usize;
            let ts = ((s.t[i] - ta) as f64 * scale).clamp(0.0, last as f64);
            let lo = ts as usize;
            if lo >= bins {
                continue;
            }
            let frac = (ts - lo as f64) as f32;
            let p = if s.on[i] { 1.0 } else { -1.0 };
            out[lo * plane + px] += p * (1.0 - frac);
            if frac > 0.0 && lo + 1 < bins {
                out[(lo + 1) * plane + px] += p * frac;
            }
        }
        out
    }

    #[test]
    fn voxel_blocks_equal_the_event_by_event_sum_bit_for_bit() {
        use rand::{Rng, SeedableRng};
        let res = Resolution::new(17, 11);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        // Sorted and unsorted times; a span within 2^31 µs and one beyond (the 64-bit
        // path); windows that cut events off on both sides; blocks of 512 and a tail.
        for (spread, sorted) in [(50_000i64, true), (50_000, false), (1i64 << 33, true)] {
            let mut ev: Vec<(i64, u16, u16, bool)> = (0..1300)
                .map(|_| {
                    let t = rng.random_range(0..spread);
                    (
                        t,
                        rng.random_range(0..17),
                        rng.random_range(0..11),
                        rng.random(),
                    )
                })
                .collect();
            if sorted {
                ev.sort_by_key(|e| e.0);
            }
            let b = buf(&ev);
            for time in [
                VoxelTime::EventSpan,
                VoxelTime::EventSpanToBins,
                VoxelTime::Window {
                    t0: spread / 4,
                    t1: spread / 2,
                },
            ] {
                for bins in [1, 5] {
                    let got = voxel_grid(b.as_slice(), res, bins, time).unwrap();
                    let want = voxel_reference(&b, res, bins, time);
                    let same = got
                        .iter()
                        .zip(&want)
                        .all(|(a, b)| a.to_bits() == b.to_bits());
                    assert!(same, "{spread} {sorted} {time:?} {bins}");
                }
            }
        }
        // An event off the sensor in the second block is named.
        let mut ev: Vec<_> = (0..700).map(|i| (i as i64, 1u16, 1u16, true)).collect();
        ev[600].1 = 17;
        let e = voxel_grid(buf(&ev).as_slice(), res, 2, VoxelTime::EventSpan).unwrap_err();
        assert!(e.to_string().contains("event 600 at (17, 1)"), "{e}");
    }

    #[test]
    fn count_images_are_each_slice_s_count_image() {
        let b = buf(&[
            (0, 0, 0, true),
            (10, 1, 0, false),
            (20, 0, 0, true),
            (30, 2, 1, true),
            (40, 0, 0, true),
        ]);
        let ranges = [0..3, 3..3, 2..5];
        let all = count_images(b.as_slice(), R, &ranges).unwrap();
        for (k, r) in ranges.iter().enumerate() {
            let one = count_image(b.as_slice().get_range(r.clone()).unwrap(), R).unwrap();
            assert_eq!(all.index_axis(ndarray::Axis(0), k), one);
        }
        assert_eq!(all[[0, 0, 0, 0]], 2.0);
        assert!(count_images(b.as_slice(), R, &[0..1, 4..6]).is_err());
        let mut short = vec![0f32; 3];
        assert!(count_images_into(&mut short, b.as_slice(), R, &[0..1, 1..2]).is_err());
        let mut frames = vec![0i16; all.len()];
        count_images_into(&mut frames, b.as_slice(), R, &ranges).unwrap();
        assert!(
            frames
                .iter()
                .zip(all.iter())
                .all(|(&a, &b)| f32::from(a) == b)
        );
    }

    #[test]
    fn tonic_scaling_maps_the_span_to_b_and_drops_the_last_event() {
        // Span 0..400 over B = 4 bins as tonic scales it: t* = 4 t / 400.
        let b = buf(&[(0, 0, 0, true), (150, 1, 0, false), (400, 2, 1, true)]);
        let v = voxel_grid(b.as_slice(), R, 4, VoxelTime::EventSpanToBins).unwrap();
        assert_eq!(v[[0, 0, 0]], 1.0);
        // t* = 1.5 (OFF): -0.5 to bins 1 and 2.
        assert!((v[[1, 0, 1]] + 0.5).abs() < 1e-6 && (v[[2, 0, 1]] + 0.5).abs() < 1e-6);
        // t* = 4 lies past bin 3: the last event adds nothing.
        assert_eq!(v.index_axis(ndarray::Axis(2), 2).sum(), 0.0);
        assert!((v.sum() - 0.0).abs() < 1e-6);
    }

    #[test]
    fn high_pass_decays_with_alpha() {
        let mut f = HighPassFilter::new(R, 10.0, 0);
        let b = buf(&[(0, 0, 0, true), (100_000, 0, 0, true)]);
        f.update(b.as_slice()).unwrap();
        // After 0.1 s at α = 10: 1·e^-1 + 1.
        let l = 1.0 + (-1.0f32).exp();
        assert!((f.image_at(100_000)[[0, 0]] - l).abs() < 1e-6);
        assert!((f.image_at(200_000)[[0, 0]] - l * (-1.0f32).exp()).abs() < 1e-6);
        assert_eq!(f.image_at(0)[[1, 1]], 0.0);
    }

    #[test]
    fn leaky_integrator_and_frames() {
        let b = buf(&[
            (0, 0, 0, true),
            (5, 0, 0, true),
            (9, 0, 0, false),
            (9, 2, 1, true),
        ]);
        let mut l = LeakyIntegrator::new(R, 0.5).unwrap();
        l.update(b.as_slice()).unwrap();
        // ((1·0.5) + 1)·0.5 - 1 = -0.25
        assert!((l.image()[[0, 0]] + 0.25).abs() < 1e-6);
        assert!(LeakyIntegrator::new(R, 1.5).is_err());
        let vf = virtual_frame(b.as_slice(), R).unwrap();
        assert_eq!(vf[[0, 0]], 3.0);
        let ev = ev_flownet_image(b.as_slice(), R, 0, 10).unwrap();
        assert_eq!(ev.dim(), (4, 2, 3));
        assert_eq!(ev[[0, 0, 0]], 2.0);
        assert_eq!(ev[[1, 0, 0]], 1.0);
        assert!((ev[[2, 0, 0]] - 0.5).abs() < 1e-6);
        assert!((ev[[3, 0, 0]] - 0.9).abs() < 1e-6);
    }

    #[test]
    fn off_sensor_events_are_errors() {
        let b = buf(&[(0, 3, 0, true)]);
        let e = count_image(b.as_slice(), R).unwrap_err().to_string();
        assert!(e.contains("event 0") && e.contains("(3, 0)"), "{e}");
        assert!(voxel_grid(b.as_slice(), R, 2, VoxelTime::EventSpan).is_err());
        assert!(spike_tensor(b.as_slice(), R, 0, 1, 1000, SpikeMode::Binary).is_err());
    }
}
