//! Event-driven convolution: with a binary spike map as input, each spike adds its weight
//! column to the outputs it reaches, so the cost is proportional to the number of spikes
//! (one accumulate per synapse reached — the SNN operations of the energy analysis)
//! instead of to the input size. The output is channel-last (`[H_out, W_out, C_out]`) so
//! that the per-spike inner loop over output channels is contiguous; [`dense_conv`] is
//! the plain reference, channel-first, that it is tested and benchmarked against.

use crate::error::{Error, Result};
use crate::neuron::{Carry, HardCarry, PaperCarry};

/// A 2-D convolution's shape (square kernel, equal stride and padding on both axes).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvShape {
    pub c_in: usize,
    pub c_out: usize,
    pub k: usize,
    pub stride: usize,
    pub pad: usize,
    pub h_in: usize,
    pub w_in: usize,
}

impl ConvShape {
    pub fn h_out(&self) -> usize {
        (self.h_in + 2 * self.pad - self.k) / self.stride + 1
    }
    pub fn w_out(&self) -> usize {
        (self.w_in + 2 * self.pad - self.k) / self.stride + 1
    }
    pub fn validate(&self) -> Result<()> {
        if self.c_in == 0 || self.c_out == 0 || self.k == 0 || self.stride == 0 {
            return Err(Error::Shape(format!(
                "convolution {self:?} has a zero dimension"
            )));
        }
        if self.h_in + 2 * self.pad < self.k || self.w_in + 2 * self.pad < self.k {
            return Err(Error::Shape(format!(
                "kernel larger than the padded input in {self:?}"
            )));
        }
        Ok(())
    }
    fn weights(&self) -> usize {
        self.c_out * self.c_in * self.k * self.k
    }
}

fn check_len(what: &str, got: usize, want: usize) -> Result<()> {
    if got == want {
        Ok(())
    } else {
        Err(Error::Shape(format!(
            "{what}: {got} values, expected {want}"
        )))
    }
}

/// Dense direct convolution: `w` is `[C_out, C_in, K, K]`, `x` is `[C_in, H, W]`, `out`
/// is `[C_out, H_out, W_out]` (overwritten).
pub fn dense_conv(s: &ConvShape, w: &[f32], x: &[f32], out: &mut [f32]) -> Result<()> {
    s.validate()?;
    let (ho, wo) = (s.h_out(), s.w_out());
    check_len("weights", w.len(), s.weights())?;
    check_len("input", x.len(), s.c_in * s.h_in * s.w_in)?;
    check_len("output", out.len(), s.c_out * ho * wo)?;
    out.iter_mut().for_each(|v| *v = 0.0);
    for co in 0..s.c_out {
        let o = &mut out[co * ho * wo..(co + 1) * ho * wo];
        for ci in 0..s.c_in {
            let xi = &x[ci * s.h_in * s.w_in..(ci + 1) * s.h_in * s.w_in];
            for ky in 0..s.k {
                for kx in 0..s.k {
                    let wv = w[((co * s.c_in + ci) * s.k + ky) * s.k + kx];
                    if wv == 0.0 {
                        continue;
                    }
                    for oy in 0..ho {
                        let iy = (oy * s.stride + ky) as isize - s.pad as isize;
                        if iy < 0 || iy >= s.h_in as isize {
                            continue;
                        }
                        let row = &xi[iy as usize * s.w_in..(iy as usize + 1) * s.w_in];
                        let orow = &mut o[oy * wo..(oy + 1) * wo];
                        for (ox, ov) in orow.iter_mut().enumerate() {
                            let ix = (ox * s.stride + kx) as isize - s.pad as isize;
                            if ix >= 0 && ix < s.w_in as isize {
                                *ov += wv * row[ix as usize];
                            }
                        }
                    }
                }
            }
        }
    }
    Ok(())
}

/// Flat indices (`c * H * W + y * W + x`) of the non-zero entries of a spike map.
pub fn active(x: &[f32]) -> Vec<u32> {
    x.iter()
        .enumerate()
        .filter(|(_, v)| **v != 0.0)
        .map(|(i, _)| i as u32)
        .collect()
}

/// [`SparseConv::scatter_body`] built for one x86-64 target feature, `$feature`.
macro_rules! scatter_for {
    ($name:ident, $feature:literal, $doc:literal) => {
        #[doc = $doc]
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $feature)]
        fn $name<const NEG: bool, const S: usize>(
            &self,
            spikes: &[u32],
            out: &mut [f32],
            reached: impl FnMut(usize, usize),
        ) -> u64 {
            self.scatter_body::<NEG, S>(spikes, out, reached)
        }
    };
}

/// The event-driven convolution with its weights stored `[C_in, K, K, C_out]`, the kernel
/// columns reversed (`kx` runs `K - 1` down to 0): a spike at input column `x` reaches the
/// output columns `x + pad - kx`, so with stride 1 the outputs of one kernel row are
/// consecutive and their weights too, and the spike adds one contiguous run per row.
#[derive(Debug, Clone)]
pub struct SparseConv {
    pub shape: ConvShape,
    wt: Vec<f32>,
}

impl SparseConv {
    /// From weights `[C_out, C_in, K, K]`.
    pub fn new(shape: ConvShape, w: &[f32]) -> Result<Self> {
        shape.validate()?;
        check_len("weights", w.len(), shape.weights())?;
        let (ci_n, co_n, k) = (shape.c_in, shape.c_out, shape.k);
        let mut wt = vec![0f32; w.len()];
        for co in 0..co_n {
            for ci in 0..ci_n {
                for ky in 0..k {
                    for kx in 0..k {
                        wt[((ci * k + ky) * k + (k - 1 - kx)) * co_n + co] =
                            w[((co * ci_n + ci) * k + ky) * k + kx];
                    }
                }
            }
        }
        Ok(SparseConv { shape, wt })
    }

    /// Adds the contributions of the binary input spikes `spikes` (flat `[C_in, H, W]`
    /// indices) to `out` (`[H_out, W_out, C_out]`, not cleared). Returns the accumulates done.
    pub fn scatter(&self, spikes: &[u32], out: &mut [f32]) -> Result<u64> {
        self.scatter_merged(spikes, &[], out, &mut |_, _| {})
    }

    /// [`SparseConv::scatter`] of `+1` spikes `pos` and `-1` spikes `neg` (whose
    /// contributions are subtracted), in the order of their indices when both lists are
    /// sorted, as a dense convolution of the signed input sums them.
    pub fn scatter_signed(&self, pos: &[u32], neg: &[u32], out: &mut [f32]) -> Result<u64> {
        self.scatter_merged(pos, neg, out, &mut |_, _| {})
    }

    /// [`SparseConv::scatter_signed`], telling `reached(first, n)` each run of output
    /// pixels `first..first + n` (flat `H_out W_out` indices) that a spike adds to.
    /// Every index is checked before any is scattered.
    fn scatter_merged(
        &self,
        pos: &[u32],
        neg: &[u32],
        out: &mut [f32],
        reached: &mut impl FnMut(usize, usize),
    ) -> Result<u64> {
        let s = &self.shape;
        check_len("output", out.len(), s.h_out() * s.w_out() * s.c_out)?;
        let n = s.c_in * s.h_in * s.w_in;
        if let Some(&idx) = pos.iter().chain(neg).find(|&&i| i as usize >= n) {
            return Err(Error::Shape(format!(
                "spike index {idx} outside [{}, {}, {}]",
                s.c_in, s.h_in, s.w_in
            )));
        }
        Ok(self.scatter_runs(pos, neg, out, reached))
    }

    /// The contributions of `pos` and `neg` (checked indices): runs of either sign in
    /// index order.
    fn scatter_runs(
        &self,
        pos: &[u32],
        neg: &[u32],
        out: &mut [f32],
        reached: &mut impl FnMut(usize, usize),
    ) -> u64 {
        let (mut i, mut j, mut ops) = (0, 0, 0);
        while i < pos.len() || j < neg.len() {
            if j == neg.len() || (i < pos.len() && pos[i] < neg[j]) {
                // The run of `pos` before `neg[j]` (at least one spike, sorted or not).
                let end = match neg.get(j) {
                    Some(&q) => i + pos[i..].partition_point(|&p| p < q).max(1),
                    None => pos.len(),
                };
                ops += self.scatter_with::<false>(&pos[i..end], out, &mut *reached);
                i = end;
            } else {
                let end = match pos.get(i) {
                    Some(&p) => j + neg[j..].partition_point(|&q| q <= p).max(1),
                    None => neg.len(),
                };
                ops += self.scatter_with::<true>(&neg[j..end], out, &mut *reached);
                j = end;
            }
        }
        ops
    }

    /// The contributions of `spikes` (`NEG`: of `-1` spikes), through the body built for
    /// the layer's stride.
    fn scatter_with<const NEG: bool>(
        &self,
        spikes: &[u32],
        out: &mut [f32],
        reached: impl FnMut(usize, usize),
    ) -> u64 {
        match self.shape.stride {
            1 => self.scatter_simd::<NEG, 1>(spikes, out, reached),
            2 => self.scatter_simd::<NEG, 2>(spikes, out, reached),
            _ => self.scatter_simd::<NEG, 0>(spikes, out, reached),
        }
    }

    /// [`SparseConv::scatter_body`] compiled for the widest vector unit the CPU has
    /// (detected once): the sums are the same, element by element, at any width.
    #[allow(unsafe_code)]
    fn scatter_simd<const NEG: bool, const S: usize>(
        &self,
        spikes: &[u32],
        out: &mut [f32],
        reached: impl FnMut(usize, usize),
    ) -> u64 {
        #[cfg(target_arch = "x86_64")]
        match simd_level() {
            // SAFETY: the CPU reported the features these builds were compiled for.
            Simd::Avx512 => return unsafe { self.scatter_avx512::<NEG, S>(spikes, out, reached) },
            Simd::Avx2 => return unsafe { self.scatter_avx2::<NEG, S>(spikes, out, reached) },
            Simd::Baseline => {}
        }
        self.scatter_body::<NEG, S>(spikes, out, reached)
    }

    scatter_for!(
        scatter_avx512,
        "avx512f",
        "[`SparseConv::scatter_body`] with AVX-512 (16 lanes)."
    );
    scatter_for!(
        scatter_avx2,
        "avx2",
        "[`SparseConv::scatter_body`] with AVX2 (8 lanes)."
    );

    /// The scatter of checked spike indices with stride `S` (0: the shape's), returning
    /// the accumulates done.
    #[inline(always)]
    fn scatter_body<const NEG: bool, const S: usize>(
        &self,
        spikes: &[u32],
        out: &mut [f32],
        mut reached: impl FnMut(usize, usize),
    ) -> u64 {
        let s = &self.shape;
        let stride = if S == 0 { s.stride } else { S };
        let (ho, wo, co, k) = (s.h_out(), s.w_out(), s.c_out, s.k);
        let mut at = Cursor::new(s);
        let mut ops = 0u64;
        for &idx in spikes {
            let (c, y, x) = at.locate(idx as usize);
            // Output columns reached, as reversed kernel columns `r = K - 1 - kx`: column
            // `x + pad - (K - 1) + r` (stride 1).
            let first = (x + s.pad) as isize - (k - 1) as isize;
            let (r_lo, r_hi) = (
                (-first).max(0) as usize,
                ((wo as isize - first).max(0) as usize).min(k),
            );
            for ky in 0..k {
                let ny = (y + s.pad) as isize - ky as isize;
                if ny < 0 || !(ny as usize).is_multiple_of(stride) {
                    continue;
                }
                let oy = ny as usize / stride;
                if oy >= ho {
                    continue;
                }
                let wrow = &self.wt[(c * k + ky) * k * co..][..k * co];
                if stride == 1 {
                    if r_lo < r_hi {
                        let ox = (first + r_lo as isize) as usize;
                        let n = (r_hi - r_lo) * co;
                        accumulate::<NEG>(
                            &mut out[(oy * wo + ox) * co..][..n],
                            &wrow[r_lo * co..][..n],
                        );
                        reached(oy * wo + ox, r_hi - r_lo);
                        ops += n as u64;
                    }
                    continue;
                }
                for kx in 0..k {
                    let nx = (x + s.pad) as isize - kx as isize;
                    if nx < 0 || !(nx as usize).is_multiple_of(stride) {
                        continue;
                    }
                    let ox = nx as usize / stride;
                    if ox >= wo {
                        continue;
                    }
                    let wcol = &wrow[(k - 1 - kx) * co..][..co];
                    accumulate::<NEG>(&mut out[(oy * wo + ox) * co..][..co], wcol);
                    reached(oy * wo + ox, 1);
                    ops += co as u64;
                }
            }
        }
        ops
    }
}

/// `o += w` (`NEG`: `o -= w`), element by element.
#[inline(always)]
fn accumulate<const NEG: bool>(o: &mut [f32], w: &[f32]) {
    for (a, b) in o.iter_mut().zip(w) {
        if NEG { *a -= *b } else { *a += *b }
    }
}

/// A spike index's channel, row and column, found by stepping from the previous one's
/// row when it is at most a few rows on (spike lists come sorted), else by division.
struct Cursor {
    plane: usize,
    w: usize,
    h: usize,
    /// Index of the current row's first pixel, its channel and row.
    row: usize,
    c: usize,
    y: usize,
}

impl Cursor {
    fn new(s: &ConvShape) -> Self {
        Cursor {
            plane: s.h_in * s.w_in,
            w: s.w_in,
            h: s.h_in,
            row: 0,
            c: 0,
            y: 0,
        }
    }

    #[inline(always)]
    fn locate(&mut self, idx: usize) -> (usize, usize, usize) {
        if idx < self.row || idx >= self.row + 4 * self.w {
            self.c = idx / self.plane;
            self.y = (idx - self.c * self.plane) / self.w;
            self.row = self.c * self.plane + self.y * self.w;
        } else {
            while idx >= self.row + self.w {
                self.row += self.w;
                self.y += 1;
                if self.y == self.h {
                    self.y = 0;
                    self.c += 1;
                }
            }
        }
        (self.c, self.y, idx - self.row)
    }
}

/// The vector units the scatter can use.
#[cfg(target_arch = "x86_64")]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Simd {
    Avx512,
    Avx2,
    Baseline,
}

#[cfg(target_arch = "x86_64")]
fn simd_level() -> Simd {
    static LEVEL: std::sync::OnceLock<Simd> = std::sync::OnceLock::new();
    *LEVEL.get_or_init(|| {
        if std::arch::is_x86_feature_detected!("avx512f") {
            Simd::Avx512
        } else if std::arch::is_x86_feature_detected!("avx2") {
            Simd::Avx2
        } else {
            Simd::Baseline
        }
    })
}

/// One LIF step of neurons: `u = carry(u, o) + x`, `o = 1[u > V_th]`; the input is
/// consumed (cleared for the next step).
fn update(
    u: &mut [f32],
    o: &mut [f32],
    x: &mut [f32],
    carry: impl Carry,
    fire: impl Fn(f32) -> f32,
) {
    for ((u, o), x) in u.iter_mut().zip(o.iter_mut()).zip(x.iter_mut()) {
        *u = carry.carry(*u, *o) + *x;
        *o = fire(*u);
        *x = 0.0;
    }
}

/// One step of signed neurons (`Lif::step` with the soft reset and the net counts
/// `fired`, which it advances); the input is consumed.
fn update_signed(u: &mut [f32], o: &mut [f32], x: &mut [f32], fired: &mut [f32], lif: &crate::Lif) {
    for (((u, o), x), n) in u.iter_mut().zip(o.iter_mut()).zip(x.iter_mut()).zip(fired) {
        (*u, *o) = lif.step(*u, *o, *n, *x);
        *n += *o;
        *x = 0.0;
    }
}

/// The spikes of one step, as sorted flat indices: `+1` spikes, and `-1` spikes (signed
/// and ternary neurons only; empty for the others).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Spikes {
    pub pos: Vec<u32>,
    pub neg: Vec<u32>,
}

impl Spikes {
    /// Spikes of either sign.
    pub fn len(&self) -> usize {
        self.pos.len() + self.neg.len()
    }
    pub fn is_empty(&self) -> bool {
        self.pos.is_empty() && self.neg.is_empty()
    }
}

/// Channel-first indices `c * hw + p` found in pixel order, sorted (a counting sort by
/// channel keeps the pixel order within each).
fn by_channel(found: &[u32], hw: usize, co: usize) -> Vec<u32> {
    let mut start = vec![0usize; co + 1];
    for &i in found {
        start[i as usize / hw + 1] += 1;
    }
    for c in 0..co {
        start[c + 1] += start[c];
    }
    let mut out = vec![0u32; found.len()];
    for &i in found {
        let c = i as usize / hw;
        out[start[c]] = i;
        start[c] += 1;
    }
    out
}

/// A spiking convolution layer run event-driven: scatter the input spikes, then the LIF
/// update of the output neurons (channel-last state).
///
/// When the input reaches few output pixels, only those and the pixels that spiked in the
/// previous step are updated: with no bias, `0 < τ ≤ 1` and `V_th > 0`, a neuron without
/// input that did not just spike only decays, `u ← τ u`, and cannot fire (a signed
/// neuron's membrane keeps its sign, and one below 0 with a positive count fired `-1` when
/// it was last updated, so it spiked). The decays of the skipped steps are applied when
/// the pixel is next updated, one multiplication per step, so the membranes are those of
/// the dense dynamics bit for bit. Otherwise (or with other parameters) every neuron is
/// updated in one pass.
#[derive(Debug, Clone)]
pub struct SpikingConv {
    pub conv: SparseConv,
    pub lif: crate::Lif,
    u: Vec<f32>,
    o: Vec<f32>,
    x: Vec<f32>,
    /// Net spikes fired per neuron since the last reset (read by signed neurons).
    fired: Vec<f32>,
    /// Per output pixel: the step its state is as of (0 = rest, before the first step).
    stamp: Vec<u32>,
    /// Per output pixel: the step it was last listed for an update in.
    mark: Vec<u32>,
    /// Steps run since the last reset.
    now: u32,
    /// Pixels with a spike in the last step (they must be updated in the next).
    spiked: Vec<u32>,
    /// Pixels whose state may differ from rest, listed when first updated since the
    /// last reset, so that [`SpikingConv::reset`] after sparse steps clears only those.
    dirty: Vec<u32>,
    /// Every pixel may differ from rest (a dense step ran, or a step stopped on an error
    /// part way): the next reset clears everything.
    all_dirty: bool,
    /// Accumulates performed so far.
    pub ops: u64,
}

impl SpikingConv {
    pub fn new(conv: SparseConv, lif: crate::Lif) -> Self {
        let hw = conv.shape.h_out() * conv.shape.w_out();
        let n = hw * conv.shape.c_out;
        SpikingConv {
            conv,
            lif,
            u: vec![0.0; n],
            o: vec![0.0; n],
            x: vec![0.0; n],
            fired: vec![0.0; n],
            stamp: vec![0; hw],
            mark: vec![0; hw],
            now: 0,
            spiked: Vec::new(),
            dirty: Vec::new(),
            all_dirty: false,
            ops: 0,
        }
    }
    /// Back to rest. After sparse steps only the pixels they updated are cleared (a slice
    /// of a few steps reaches a small part of a layer, and clearing all of every layer's
    /// state took a tenth of event-driven inference).
    pub fn reset(&mut self) {
        if self.all_dirty {
            // Every step consumes its input current, and a scatter checks its spikes
            // before it adds any, so `x` is already zero; only signed neurons count
            // `fired`. A slice's layers are reset at its end, and clearing all four
            // arrays of a full-resolution layer was a tenth of streaming inference.
            debug_assert!(self.x.iter().all(|v| *v == 0.0));
            let signed = self.lif.reset == crate::Reset::Signed;
            for v in [&mut self.u, &mut self.o] {
                v.iter_mut().for_each(|v| *v = 0.0);
            }
            if signed {
                self.fired.iter_mut().for_each(|v| *v = 0.0);
            }
            for v in [&mut self.stamp, &mut self.mark] {
                v.iter_mut().for_each(|v| *v = 0);
            }
        } else {
            let co = self.conv.shape.c_out;
            for &p in &self.dirty {
                let (p, r) = (p as usize, p as usize * co..(p as usize + 1) * co);
                for v in [&mut self.u, &mut self.o, &mut self.x, &mut self.fired] {
                    v[r.clone()].iter_mut().for_each(|v| *v = 0.0);
                }
                self.stamp[p] = 0;
                self.mark[p] = 0;
            }
        }
        self.dirty.clear();
        self.all_dirty = false;
        self.spiked.clear();
        self.now = 0;
    }
    /// One time step: input spikes (flat `[C_in, H, W]`) to output spikes (flat
    /// `[C_out, H_out, W_out]`, sorted). Signed and ternary neurons, which also fire
    /// `-1`, take [`SpikingConv::step_signed`].
    pub fn step(&mut self, spikes: &[u32]) -> Result<Vec<u32>> {
        if self.lif.fires_negative() {
            return Err(Error::Unsupported(format!(
                "{:?} neurons also fire -1 spikes: step them with step_signed",
                self.lif.reset
            )));
        }
        Ok(self.step_signed(spikes, &[])?.pos)
    }
    /// One time step with `+1` input spikes `pos` and `-1` input spikes `neg` (flat
    /// `[C_in, H, W]`), to the output's spikes (flat `[C_out, H_out, W_out]`): every
    /// reset form; only signed and ternary neurons fire `-1`.
    pub fn step_signed(&mut self, pos: &[u32], neg: &[u32]) -> Result<Spikes> {
        self.step_inner(pos, neg, None)
    }
    /// [`SpikingConv::step_signed`] with `bias[c]` more input current at every neuron of
    /// channel `c` this step (`C_out` values): a current the same across the image, such
    /// as a global context's. Every neuron is updated.
    pub fn step_biased(&mut self, pos: &[u32], neg: &[u32], bias: &[f32]) -> Result<Spikes> {
        if bias.len() != self.conv.shape.c_out {
            return Err(Error::Shape(format!(
                "bias of {} values for {} output channels",
                bias.len(),
                self.conv.shape.c_out
            )));
        }
        self.step_inner(pos, neg, Some(bias))
    }
    fn step_inner(&mut self, pos: &[u32], neg: &[u32], bias: Option<&[f32]>) -> Result<Spikes> {
        let s = self.conv.shape;
        let (hw, co) = (s.h_out() * s.w_out(), s.c_out);
        self.now += 1;
        let now = self.now;
        let lif = self.lif;
        let (tau, v_th) = (lif.tau, lif.v_th);
        let paper = PaperCarry::new(tau);
        let binary = |u: f32| if u > v_th { 1.0 } else { 0.0 };
        // The carry of `Lif::carry`, bit for bit, one branch-free pass per reset form.
        let run = |u: &mut [f32], o: &mut [f32], x: &mut [f32], fired: &mut [f32]| match lif.reset {
            crate::Reset::Paper => update(u, o, x, paper, binary),
            crate::Reset::Hard => update(u, o, x, HardCarry { tau }, binary),
            crate::Reset::Soft => update(u, o, x, lif.soft_carry(), binary),
            crate::Reset::Ternary => update(u, o, x, lif.soft_carry(), |u| lif.fire(u, 0.0)),
            crate::Reset::Signed => update_signed(u, o, x, fired, &lif),
        };
        let lazy_ok = tau > 0.0 && tau <= 1.0 && v_th > 0.0;
        // Fewer pixels reached (at most K² per spike) than the layer has, or a layer at
        // rest (its first step since a reset: no pixel but those reached can change):
        // update those and last step's spiking pixels only.
        let at_rest = now == 1;
        let sparse = lazy_ok
            && bias.is_none()
            && (at_rest || (pos.len() + neg.len()).saturating_mul(s.k * s.k) < hw);
        // Spikes found, channel-first `c * hw + p`.
        let (mut up, mut down) = (Vec::new(), Vec::new());
        let spiked = std::mem::take(&mut self.spiked);
        let mut collect = |p: usize, o: &[f32], spiked: &mut Vec<u32>| {
            let before = up.len() + down.len();
            for (c, v) in o.iter().enumerate() {
                if *v > 0.0 {
                    up.push((c * hw + p) as u32);
                } else if *v < 0.0 {
                    down.push((c * hw + p) as u32);
                }
            }
            if up.len() + down.len() > before {
                spiked.push(p as u32);
            }
        };
        if sparse {
            // Until the step completes: a scatter stopped by a bad index adds nothing, but
            // the step's bookkeeping (marks, last step's spiking pixels) is part way.
            let was_dirty = std::mem::replace(&mut self.all_dirty, true);
            let mut active = spiked;
            let mark = &mut self.mark;
            for &p in &active {
                mark[p as usize] = now;
            }
            let mut reach = |first: usize, n: usize| {
                for (p, m) in (first..).zip(&mut mark[first..first + n]) {
                    if *m != now {
                        *m = now;
                        active.push(p as u32);
                    }
                }
            };
            self.ops += self
                .conv
                .scatter_merged(pos, neg, &mut self.x, &mut reach)?;
            for &p in &active {
                let p = p as usize;
                let r = p * co..(p + 1) * co;
                let (u, o, x, fired) = (
                    &mut self.u[r.clone()],
                    &mut self.o[r.clone()],
                    &mut self.x[r.clone()],
                    &mut self.fired[r],
                );
                if self.stamp[p] == 0 {
                    self.dirty.push(p as u32);
                }
                for _ in self.stamp[p] + 1..now {
                    u.iter_mut().for_each(|v| *v *= tau);
                }
                self.stamp[p] = now;
                run(u, o, x, fired);
                collect(p, o, &mut self.spiked);
            }
            self.all_dirty = was_dirty;
            up.sort_unstable();
            down.sort_unstable();
            return Ok(Spikes { pos: up, neg: down });
        }
        self.all_dirty = true;
        self.ops += self.conv.scatter_signed(pos, neg, &mut self.x)?;
        if let Some(b) = bias {
            for x in self.x.chunks_exact_mut(co) {
                x.iter_mut().zip(b).for_each(|(x, b)| *x += b);
            }
        }
        // Every neuron: first the decays of pixels skipped by sparse steps.
        for (p, st) in self.stamp.iter_mut().enumerate() {
            if *st + 1 < now {
                let u = &mut self.u[p * co..(p + 1) * co];
                for _ in *st + 1..now {
                    u.iter_mut().for_each(|v| *v *= tau);
                }
            }
            *st = now;
        }
        run(&mut self.u, &mut self.o, &mut self.x, &mut self.fired);
        for (p, op) in self.o.chunks_exact(co).enumerate() {
            collect(p, op, &mut self.spiked);
        }
        Ok(Spikes {
            pos: by_channel(&up, hw, co),
            neg: by_channel(&down, hw, co),
        })
    }
    /// Membranes as of the last step, channel-first `[C_out, H_out, W_out]`.
    pub fn membranes(&self) -> Vec<f32> {
        let s = &self.conv.shape;
        let (hw, co) = (s.h_out() * s.w_out(), s.c_out);
        let mut m = vec![0f32; hw * co];
        for p in 0..hw {
            for c in 0..co {
                let mut v = self.u[p * co + c];
                for _ in self.stamp[p]..self.now {
                    v *= self.lif.tau;
                }
                m[c * hw + p] = v;
            }
        }
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every build of the scatter (plain, AVX2, AVX-512, whichever the CPU runs) gives
    /// the dispatched one's sums bit for bit, on sorted and unsorted spike lists.
    #[test]
    #[allow(unsafe_code)]
    fn every_vector_build_sums_alike() {
        let mut seed = 5u64;
        let mut rnd = move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 40) as f32 / (1u64 << 24) as f32
        };
        for stride in [1, 2, 3] {
            let s = ConvShape {
                c_in: 5,
                c_out: 24,
                k: 3,
                stride,
                pad: 1,
                h_in: 19,
                w_in: 23,
            };
            let w: Vec<f32> = (0..s.weights()).map(|_| rnd() - 0.5).collect();
            let sc = SparseConv::new(s, &w).expect("shape");
            let mut spikes: Vec<u32> = (0..(s.c_in * s.h_in * s.w_in) as u32)
                .filter(|_| rnd() < 0.1)
                .collect();
            for sorted in [true, false] {
                if !sorted {
                    spikes.reverse();
                }
                let n = s.h_out() * s.w_out() * s.c_out;
                let mut want = vec![0f32; n];
                sc.scatter(&spikes, &mut want).expect("scatter");
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                let mut plain = vec![0f32; n];
                let ops = match stride {
                    1 => sc.scatter_body::<false, 1>(&spikes, &mut plain, |_, _| {}),
                    2 => sc.scatter_body::<false, 2>(&spikes, &mut plain, |_, _| {}),
                    _ => sc.scatter_body::<false, 0>(&spikes, &mut plain, |_, _| {}),
                };
                assert!(ops > 0);
                assert_eq!(
                    bits(&plain),
                    bits(&want),
                    "stride {stride}, sorted {sorted}"
                );
                #[cfg(target_arch = "x86_64")]
                if std::arch::is_x86_feature_detected!("avx2") {
                    let mut v = vec![0f32; n];
                    // SAFETY: the CPU has AVX2.
                    unsafe { sc.scatter_avx2::<false, 0>(&spikes, &mut v, |_, _| {}) };
                    assert_eq!(
                        bits(&v),
                        bits(&want),
                        "AVX2, stride {stride}, sorted {sorted}"
                    );
                }
            }
        }
    }
}
