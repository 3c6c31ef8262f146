//! The slicing paper's adaptive slicer (Algorithms 1-3) and ATSLTD.
//!
//! ## Reading of the paper, and the options it leads to
//!
//! *Algorithm 1 (reference frame).* Each event updates a surface of active events (the
//! latest timestamp per pixel). The neighbourhood R of eq. (7) holds the 8 neighbours'
//! latest events at any earlier time (`t ≤ t_i`); if one of them has never fired (or, with
//! `noise_window_us`, not within it) the event is noise and stays out of the reference. A
//! plane `t = a dx + b dy + c` is fitted by least squares to the event and those neighbours
//! that fired within `fit_window_us` (at least 3 of them), and gives the event's flow
//! `(a, b) / (a² + b²)` px/µs (zero when the fit is degenerate). Its motion vector is its own flow plus its 8 neighbours' latest flows (eq. 8);
//! kept events at the `removal_steps` pixels behind it along that vector are removed, so
//! each edge keeps only its latest events, and each pixel only its latest event (eq. 9).
//! The reference frame is the set of kept pixels of the last `reference_window_us`.
//!
//! *Algorithm 3 (similarity).* The virtual frame is the slice's event-count image; the
//! reference frame is binary. Both hashes come from the 8 x 8 highest-frequency block of
//! the orthonormal DCT-II, kept up to date per pixel change ([`crate::dct`]).
//!
//! *Algorithm 2 (slicing).* A slice starts with the reference hash of that moment and
//! grows in 1 ms steps; step `Δt` gives similarity `s(Δt)`. With no interval yet, the first
//! `samples` similarities `s(1..n)` of the slice give `[α, β] = mean ± z sqrt(var / n)`
//! (eq. 15; `z` = 1.984 as in the paper, or a Student t quantile), and the slice ends at
//! the first `Δt` whose `s` lies strictly inside (the slice is cut back to it; the events
//! after the cut start the next slice). With an interval, the slice ends at the first `s`
//! inside it; on the conditions of eq. 16 (`s > β`, or `s ≤ α` and falling) the interval
//! is re-estimated from this slice's `s(1..n)` — once per slice, so a slice cannot loop.
//! A slice also ends at `max_slice_us`, and a slice with no events does not grow through
//! a gap: the next one starts at the next event.

use crate::dct::{HashConfig, HighFreqDct, similarity};
use crate::{Cursor, Error, Open, Result, Slice, Slicer};
use dvs_events::{EventSlice, Resolution};
use std::collections::VecDeque;

/// The critical value of the confidence interval (eq. 15).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ZValue {
    /// A fixed value; the paper uses 1.984.
    Fixed(f64),
    /// The two-sided Student t quantile for this confidence with `samples - 1` degrees of freedom.
    StudentT { confidence: f64 },
}

impl ZValue {
    /// The critical value for an interval from `n` samples.
    pub fn value(self, n: usize) -> f64 {
        match self {
            ZValue::Fixed(z) => z,
            ZValue::StudentT { confidence } => {
                use statrs::distribution::{ContinuousCDF, StudentsT};
                let dof = (n.max(2) - 1) as f64;
                StudentsT::new(0.0, 1.0, dof)
                    .map_or(1.984, |d| d.inverse_cdf(0.5 + confidence / 2.0))
            }
        }
    }
}

/// Confidence interval of samples (eq. 13-15).
fn interval(s: &[f64], z: f64) -> (f64, f64) {
    let n = s.len() as f64;
    let mean = s.iter().sum::<f64>() / n;
    let var = if s.len() > 1 {
        s.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    let h = z * (var / n).sqrt();
    (mean - h, mean + h)
}

/// Options of [`Adaptive`] (defaults after the paper where it gives them).
#[derive(Debug, Clone, PartialEq)]
pub struct AdaptiveConfig {
    /// Accumulation step (the paper: 1 ms).
    pub step_us: i64,
    /// Similarity samples per confidence interval.
    pub samples: usize,
    pub z: ZValue,
    /// Longest slice.
    pub max_slice_us: i64,
    /// Age limit of the reference frame's kept events (Δf of eq. 9).
    pub reference_window_us: i64,
    /// Neighbours enter the plane fit if they fired within this time.
    pub fit_window_us: i64,
    /// Neighbours count as present (not noise) only if they fired within this time;
    /// `None` is the paper's reading (any earlier event).
    pub noise_window_us: Option<i64>,
    /// Pixels behind an event (along its motion vector) whose older events are removed.
    pub removal_steps: usize,
    /// The hash's block and frame grid (the paper: highest frequencies, full resolution).
    pub hash: HashConfig,
}

impl Default for AdaptiveConfig {
    fn default() -> Self {
        AdaptiveConfig {
            step_us: 1000,
            samples: 10,
            z: ZValue::Fixed(1.984),
            max_slice_us: 100_000,
            reference_window_us: 30_000,
            fit_window_us: 30_000,
            noise_window_us: None,
            removal_steps: 2,
            hash: HashConfig::default(),
        }
    }
}

pub(crate) const NONE: i64 = i64::MIN;

/// The first step boundary (from `t_s`, every `step`) after time `last`: where a flushed
/// slice ends.
fn step_after(t_s: i64, last: i64, step: i64) -> i64 {
    t_s + ((last - t_s) / step + 1) * step
}

/// Algorithm 1's state: surface of active events, flows, kept events and the reference
/// frame's DCT block.
#[derive(Debug, Clone)]
struct Reference {
    res: Resolution,
    sae: Vec<i64>,
    flow: Vec<[f32; 2]>,
    kept: Vec<i64>,
    queue: VecDeque<(i64, u32)>,
    dct: HighFreqDct,
    fit_window: i64,
    noise_window: Option<i64>,
    window: i64,
    steps: usize,
}

impl Reference {
    fn remove(&mut self, p: usize) {
        if self.kept[p] != NONE {
            self.kept[p] = NONE;
            let w = self.res.width as usize;
            self.dct.add(p % w, p / w, -1.0);
        }
    }

    fn expire(&mut self, now: i64) {
        while let Some(&(t, p)) = self.queue.front() {
            if t >= now - self.window {
                break;
            }
            self.queue.pop_front();
            if self.kept[p as usize] == t {
                self.remove(p as usize);
            }
        }
    }

    fn update(&mut self, t: i64, x: usize, y: usize) {
        let w = self.res.width as usize;
        let h = self.res.height as usize;
        let p = y * w + x;
        self.sae[p] = t;
        self.expire(t);
        // No full neighbourhood, or a neighbour missing from R: noise (eq. 7).
        let Some(gradient) = plane_gradient(
            &self.sae,
            w,
            (x, y),
            t,
            (self.fit_window, 3),
            self.noise_window,
        ) else {
            return;
        };
        let mut flow_sum = [0f32; 2];
        for q in neighbours(w, x, y) {
            flow_sum[0] += self.flow[q][0];
            flow_sum[1] += self.flow[q][1];
        }
        let own = gradient.map_or([0.0, 0.0], |[a, b]| {
            let g2 = a * a + b * b;
            if g2 > 0.0 {
                [(a / g2) as f32, (b / g2) as f32]
            } else {
                [0.0, 0.0]
            }
        });
        self.flow[p] = own;
        // Eq. (8): own flow plus the neighbours'.
        let v = [own[0] + flow_sum[0], own[1] + flow_sum[1]];
        let n = (v[0] * v[0] + v[1] * v[1]).sqrt();
        if n > 0.0 {
            for k in 1..=self.steps {
                let qx = (x as f32 - v[0] / n * k as f32).round();
                let qy = (y as f32 - v[1] / n * k as f32).round();
                if qx >= 0.0 && qy >= 0.0 && (qx as usize) < w && (qy as usize) < h {
                    let q = qy as usize * w + qx as usize;
                    if q != p && self.kept[q] != NONE && self.kept[q] < t {
                        self.remove(q);
                    }
                }
            }
        }
        if self.kept[p] == NONE {
            self.dct.add(x, y, 1.0);
        }
        self.kept[p] = t;
        self.queue.push_back((t, p as u32));
    }
}

/// The 8 neighbours' offsets `(dx, dy)`, row by row.
const NEIGHBOURS: [(i64, i64); 8] = [
    (-1, -1),
    (0, -1),
    (1, -1),
    (-1, 0),
    (1, 0),
    (-1, 1),
    (0, 1),
    (1, 1),
];

/// The 8 neighbours of interior pixel `(x, y)` of a sensor `w` wide, row by row.
fn neighbours(w: usize, x: usize, y: usize) -> impl Iterator<Item = usize> {
    let p = (y * w + x) as i64;
    NEIGHBOURS
        .iter()
        .map(move |&(dx, dy)| (p + dy * w as i64 + dx) as usize)
}

/// Algorithm 1's local plane at the event `(x, y)` at time `t` on the surface of active
/// events `sae` (the event's own pixel already set to `t`): `None` when the event is noise
/// by eq. 7 (a neighbour that never fired, or not within `noise_window`) or lies on the
/// border; else the least-squares plane `t_q - t = a dx + b dy + c` through the event and
/// the neighbours that fired within `fit_window` (`None` inside when fewer than `min_fit`
/// neighbours fit, the paper's 3, or the system is singular). The event's flow is
/// `(a, b) / (a² + b²)` px/µs.
pub(crate) fn plane_gradient(
    sae: &[i64],
    w: usize,
    (x, y): (usize, usize),
    t: i64,
    (fit_window, min_fit): (i64, usize),
    noise_window: Option<i64>,
) -> Option<Option<[f64; 2]>> {
    if x == 0 || y == 0 || x + 1 >= w || (y + 2) * w > sae.len() {
        return None;
    }
    // Normal equations of t - t_i = a dx + b dy + c over the event and recent neighbours.
    let (mut sxx, mut sxy, mut syy, mut sx, mut sy, mut n) = (0f64, 0f64, 0f64, 0f64, 0f64, 1f64);
    let (mut sxt, mut syt, mut st) = (0f64, 0f64, 0f64);
    for (&(dx, dy), q) in NEIGHBOURS.iter().zip(neighbours(w, x, y)) {
        let tq = sae[q];
        if tq == NONE || noise_window.is_some_and(|nw| t - tq > nw) {
            return None;
        }
        if t - tq <= fit_window {
            let (fx, fy, d) = (dx as f64, dy as f64, (tq - t) as f64);
            sxx += fx * fx;
            sxy += fx * fy;
            syy += fy * fy;
            sx += fx;
            sy += fy;
            n += 1.0;
            sxt += fx * d;
            syt += fy * d;
            st += d;
        }
    }
    // Solve [sxx sxy sx; sxy syy sy; sx sy n] [a b c] = [sxt syt st] (Cramer's rule).
    let det3 = |m: [[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let det = det3([[sxx, sxy, sx], [sxy, syy, sy], [sx, sy, n]]);
    if n < (min_fit + 1) as f64 || det.abs() <= 1e-9 {
        return Some(None);
    }
    let a = det3([[sxt, sxy, sx], [syt, syy, sy], [st, sy, n]]) / det;
    let b = det3([[sxx, sxt, sx], [sxy, syt, sy], [sx, st, n]]) / det;
    Some(Some([a, b]))
}

/// The slicing paper's adaptive slicer. See the module documentation for its reading.
#[derive(Debug, Clone)]
pub struct Adaptive {
    cfg: AdaptiveConfig,
    res: Resolution,
    reference: Reference,
    virt: HighFreqDct,
    cursor: Cursor,
    /// Events of the current slice (t, x, y), global index `start + i`.
    cur: Vec<(i64, u16, u16)>,
    start: usize,
    t_s: i64,
    ref_hash: u64,
    sims: Vec<f64>,
    step_end: Vec<usize>,
    interval: Option<(f64, f64)>,
    resample: bool,
    resampled: bool,
    started: bool,
    /// Intervals computed so far (initial one and updates).
    pub interval_updates: usize,
}

impl Adaptive {
    pub fn new(res: Resolution, cfg: AdaptiveConfig) -> Result<Self> {
        if cfg.step_us <= 0
            || cfg.samples < 2
            || cfg.max_slice_us < cfg.step_us
            || cfg.max_slice_us > dvs_events::MAX_TIME_US
            || cfg.reference_window_us <= 0
            || cfg.reference_window_us > dvs_events::MAX_TIME_US
        {
            return Err(Error::Config(format!(
                "adaptive slicer needs step > 0, samples >= 2, step <= max slice <= 2^60 us, 0 < reference window <= 2^60 us: {cfg:?}"
            )));
        }
        let dct = HighFreqDct::with_config(res, cfg.hash).ok_or_else(|| {
            Error::Config(format!("hash {:?} does not fit the {res} sensor", cfg.hash))
        })?;
        let n = res.pixels();
        Ok(Adaptive {
            reference: Reference {
                res,
                sae: vec![NONE; n],
                flow: vec![[0.0; 2]; n],
                kept: vec![NONE; n],
                queue: VecDeque::new(),
                dct: dct.clone(),
                fit_window: cfg.fit_window_us,
                noise_window: cfg.noise_window_us,
                window: cfg.reference_window_us,
                steps: cfg.removal_steps,
            },
            virt: dct,
            res,
            cursor: Cursor::default(),
            cur: Vec::new(),
            start: 0,
            t_s: 0,
            ref_hash: 0,
            sims: Vec::new(),
            step_end: Vec::new(),
            interval: None,
            resample: false,
            resampled: false,
            started: false,
            interval_updates: 0,
            cfg,
        })
    }

    /// Pixels in the reference frame now (kept events younger than the window).
    pub fn reference_pixels(&self) -> usize {
        self.reference.kept.iter().filter(|&&t| t != NONE).count()
    }

    /// Similarities of the current slice so far, one per step.
    pub fn similarities(&self) -> &[f64] {
        &self.sims
    }

    /// The current confidence interval, if one has been estimated.
    pub fn interval(&self) -> Option<(f64, f64)> {
        self.interval
    }

    fn begin(&mut self, t_s: i64) {
        self.t_s = t_s;
        self.virt.clear();
        self.sims.clear();
        self.step_end.clear();
        self.resampled = false;
        self.reference.expire(t_s);
        self.ref_hash = self.reference.dct.hash();
    }

    /// Ends the slice after step `k` (1-based); returns the events carried to the next one.
    fn cut(&mut self, k: usize, out: &mut Vec<Slice>) -> Vec<(i64, u16, u16)> {
        let pos = self.step_end[k - 1];
        let t1 = self.t_s + k as i64 * self.cfg.step_us;
        out.push(Slice {
            start: self.start,
            end: self.start + pos,
            t0: self.t_s,
            t1,
        });
        let carried = self.cur.split_off(pos);
        self.cur.clear();
        self.start += pos;
        self.begin(t1);
        carried
    }

    /// Evaluates the next step; returns the step to cut after, if the slice ends.
    fn step(&mut self) -> Option<usize> {
        let s = similarity(self.virt.hash(), self.ref_hash);
        self.sims.push(s);
        self.step_end.push(self.cur.len());
        let k = self.sims.len();
        let at_max = k as i64 * self.cfg.step_us >= self.cfg.max_slice_us;
        match self.interval {
            Some((a, b)) if !self.resample => {
                if a < s && s < b {
                    return Some(k);
                }
                let falling = k >= 2 && self.sims[k - 2] > s;
                if !self.resampled && (s > b || (s <= a && falling)) {
                    self.resample = true;
                    self.resampled = true;
                }
            }
            _ => {}
        }
        if (self.interval.is_none() || self.resample) && k >= self.cfg.samples {
            let n = self.cfg.samples;
            let (a, b) = interval(&self.sims[..n], self.cfg.z.value(n));
            self.interval = Some((a, b));
            self.resample = false;
            self.interval_updates += 1;
            if let Some(j) = self.sims.iter().position(|&v| a < v && v < b) {
                return Some(j + 1);
            }
        }
        at_max.then_some(k)
    }

    fn feed(&mut self, first: (i64, u16, u16), out: &mut Vec<Slice>) {
        let mut queue: VecDeque<(i64, u16, u16)> = VecDeque::from([first]);
        while let Some(&(t, x, y)) = queue.front() {
            if self.cur.is_empty() && t >= self.t_s + self.cfg.step_us {
                // Nothing accumulated: the slice starts at this event's step, not before.
                let skip = (t - self.t_s) / self.cfg.step_us;
                let t_s = self.t_s + skip * self.cfg.step_us;
                self.begin(t_s);
            }
            let mut cut = None;
            while t >= self.t_s + (self.sims.len() as i64 + 1) * self.cfg.step_us {
                if let Some(k) = self.step() {
                    cut = Some(k);
                    break;
                }
            }
            if let Some(k) = cut {
                let carried = self.cut(k, out);
                for e in carried.into_iter().rev() {
                    queue.push_front(e);
                }
                continue;
            }
            queue.pop_front();
            self.cur.push((t, x, y));
            self.virt.add(x as usize, y as usize, 1.0);
        }
    }
}

impl Slicer for Adaptive {
    fn push(&mut self, ev: EventSlice<'_>, out: &mut Vec<Slice>) -> Result<()> {
        for i in 0..ev.len() {
            let (t, x, y) = (ev.t[i], ev.x[i], ev.y[i]);
            self.cursor.check_event(t, x, y, self.res)?;
            if !self.started {
                self.started = true;
                self.begin(t);
            }
            self.reference.update(t, x as usize, y as usize);
            self.feed((t, x, y), out);
            self.cursor.seen += 1;
        }
        Ok(())
    }

    fn flush(&mut self, out: &mut Vec<Slice>) -> Result<()> {
        if !self.cur.is_empty() {
            let last = self.cur.last().map_or(self.t_s, |e| e.0);
            let t1 = step_after(self.t_s, last, self.cfg.step_us);
            out.push(Slice {
                start: self.start,
                end: self.start + self.cur.len(),
                t0: self.t_s,
                t1,
            });
            self.start += self.cur.len();
            self.cur.clear();
            self.begin(t1);
        }
        Ok(())
    }

    fn name(&self) -> &'static str {
        "adaptive"
    }
}

/// Options of [`Atsltd`].
#[derive(Debug, Clone, PartialEq)]
pub struct AtsltdConfig {
    pub step_us: i64,
    pub samples: usize,
    pub z: ZValue,
    pub max_slice_us: i64,
}

impl Default for AtsltdConfig {
    fn default() -> Self {
        AtsltdConfig {
            step_us: 1000,
            samples: 10,
            z: ZValue::Fixed(1.984),
            max_slice_us: 100_000,
        }
    }
}

/// ATSLTD after Chen et al. 2019, as the slicing paper describes it: a confidence interval
/// on the information entropy of the accumulating frame, estimated once from the first
/// slice's first `samples` steps and never updated; each slice ends at the first 1 ms step
/// whose entropy lies inside it. Choices (the description leaves them open): the frame
/// is the time surface with linear decay over the slice, quantised to 8 bits (a pixel's
/// value is `255 (1 + (t - t_s) / span)/2` for its latest event, so newer events are
/// brighter), and the entropy is that of its 256-bin histogram over event pixels.
#[derive(Debug, Clone)]
pub struct Atsltd {
    cfg: AtsltdConfig,
    res: Resolution,
    cursor: Cursor,
    last: Vec<i64>,
    touched: Vec<u32>,
    open: Open,
    steps: usize,
    samples: Vec<f64>,
    interval: Option<(f64, f64)>,
    started: bool,
}

impl Atsltd {
    pub fn new(res: Resolution, cfg: AtsltdConfig) -> Result<Self> {
        if cfg.step_us <= 0
            || cfg.samples < 2
            || cfg.max_slice_us < cfg.step_us
            || cfg.max_slice_us > dvs_events::MAX_TIME_US
        {
            return Err(Error::Config(format!(
                "ATSLTD needs step > 0, samples >= 2, max slice >= step: {cfg:?}"
            )));
        }
        Ok(Atsltd {
            cfg,
            res,
            cursor: Cursor::default(),
            last: vec![NONE; res.pixels()],
            touched: Vec::new(),
            open: Open::default(),
            steps: 0,
            samples: Vec::new(),
            interval: None,
            started: false,
        })
    }

    fn entropy(&self, now: i64) -> f64 {
        let span = (now - self.open.t0).max(1) as f64;
        let mut hist = [0u32; 256];
        for &p in &self.touched {
            let t = self.last[p as usize];
            let v =
                (255.0 * (1.0 + ((t - self.open.t0) as f64 / span).clamp(0.0, 1.0)) / 2.0) as usize;
            hist[v.min(255)] += 1;
        }
        crate::quality::entropy_of_histogram(&hist)
    }

    fn end(&mut self, t1: i64, out: &mut Vec<Slice>) {
        out.push(self.open.close(t1));
        for &p in &self.touched {
            self.last[p as usize] = NONE;
        }
        self.touched.clear();
        self.steps = 0;
    }
}

impl Slicer for Atsltd {
    fn push(&mut self, ev: EventSlice<'_>, out: &mut Vec<Slice>) -> Result<()> {
        for i in 0..ev.len() {
            let (t, x, y) = (ev.t[i], ev.x[i], ev.y[i]);
            self.cursor.check_event(t, x, y, self.res)?;
            if !self.started {
                self.started = true;
                self.open.t0 = t;
            }
            while self.open.n > 0 && t >= self.open.t0 + (self.steps as i64 + 1) * self.cfg.step_us
            {
                self.steps += 1;
                let now = self.open.t0 + self.steps as i64 * self.cfg.step_us;
                let h = self.entropy(now);
                let inside = match self.interval {
                    Some((a, b)) => a < h && h < b,
                    None => {
                        self.samples.push(h);
                        if self.samples.len() == self.cfg.samples {
                            let n = self.cfg.samples;
                            self.interval = Some(interval(&self.samples, self.cfg.z.value(n)));
                        }
                        false
                    }
                };
                if inside || self.steps as i64 * self.cfg.step_us >= self.cfg.max_slice_us {
                    self.end(now, out);
                }
            }
            if self.open.n == 0 && t >= self.open.t0 + self.cfg.step_us {
                // Nothing accumulated: the slice starts at this event's step.
                self.open.t0 += (t - self.open.t0) / self.cfg.step_us * self.cfg.step_us;
                self.steps = 0;
            }
            let p = y as usize * self.res.width as usize + x as usize;
            if self.last[p] == NONE {
                self.touched.push(p as u32);
            }
            self.last[p] = t;
            self.open.n += 1;
            self.cursor.seen += 1;
        }
        Ok(())
    }

    fn flush(&mut self, out: &mut Vec<Slice>) -> Result<()> {
        if self.open.n > 0 {
            let last = self.cursor.last_t.unwrap_or(self.open.t0);
            let t1 = step_after(self.open.t0, last, self.cfg.step_us);
            self.end(t1, out);
        }
        Ok(())
    }

    fn name(&self) -> &'static str {
        "atsltd"
    }
}
