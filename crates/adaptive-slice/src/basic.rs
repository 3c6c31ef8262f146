//! The baseline slicers: constant time interval, constant event count, AreaEventNumber.

use crate::{Cursor, Error, Result, Slice, Slicer};
use dvs_events::{EventSlice, Resolution};

/// Ends the slice of events `*start..cur.seen` that began at `t0`; its time range ends
/// just after `t_last`. Shared by the count-based slicers.
fn cut(out: &mut Vec<Slice>, start: &mut usize, cur: &Cursor, t0: i64, t_last: i64) {
    out.push(Slice {
        start: *start,
        end: cur.seen,
        t0,
        t1: t_last + 1,
    });
    *start = cur.seen;
}

/// Slices of a fixed duration on a grid starting at the first event; windows with no
/// event produce no slice (so slices tile the events, not every instant of a long gap).
#[derive(Debug, Clone)]
pub struct ConstantTime {
    dt: i64,
    cur: Cursor,
    origin: Option<i64>,
    window: i64,
    start: usize,
}

impl ConstantTime {
    pub fn new(dt_us: i64) -> Result<Self> {
        if dt_us <= 0 || dt_us > dvs_events::MAX_TIME_US {
            return Err(Error::Config(format!(
                "constant time interval must lie in 1..=2^60 us, got {dt_us}"
            )));
        }
        Ok(ConstantTime {
            dt: dt_us,
            cur: Cursor::default(),
            origin: None,
            window: 0,
            start: 0,
        })
    }
}

impl Slicer for ConstantTime {
    fn push(&mut self, ev: EventSlice<'_>, out: &mut Vec<Slice>) -> Result<()> {
        for &t in ev.t {
            self.cur.check(t)?;
            let o = *self.origin.get_or_insert(t);
            let w = (t - o) / self.dt;
            if w != self.window && self.cur.seen > self.start {
                out.push(Slice {
                    start: self.start,
                    end: self.cur.seen,
                    t0: o + self.window * self.dt,
                    t1: o + (self.window + 1) * self.dt,
                });
                self.start = self.cur.seen;
            }
            self.window = w;
            self.cur.seen += 1;
        }
        Ok(())
    }
    fn flush(&mut self, out: &mut Vec<Slice>) -> Result<()> {
        if let Some(o) = self.origin
            && self.cur.seen > self.start
        {
            out.push(Slice {
                start: self.start,
                end: self.cur.seen,
                t0: o + self.window * self.dt,
                t1: o + (self.window + 1) * self.dt,
            });
            self.start = self.cur.seen;
        }
        Ok(())
    }
    fn name(&self) -> &'static str {
        "constant-time"
    }
}

/// Slices between given times (the frame timestamps, for per-frame slicing of a stream):
/// boundaries `b_0 < b_1 < ...` cut the stream into `[b_k, b_k+1)`. Events before `b_0`
/// form a slice from the first of them, events after the last boundary one to just after
/// the last event, so the slices still tile the stream; intervals without events give
/// no slice.
#[derive(Debug, Clone)]
pub struct AtTimes {
    bounds: Vec<i64>,
    next: usize,
    cur: Cursor,
    start: usize,
    t0: Option<i64>,
}

impl AtTimes {
    pub fn new(bounds: Vec<i64>) -> Result<Self> {
        if let Some(w) = bounds.windows(2).find(|w| w[1] <= w[0]) {
            return Err(Error::Config(format!(
                "slice boundaries must increase, got {} then {} us",
                w[0], w[1]
            )));
        }
        if let Some(b) = bounds
            .iter()
            .find(|b| b.unsigned_abs() > dvs_events::MAX_TIME_US as u64)
        {
            return Err(Error::Config(format!(
                "slice boundary {b} us beyond +-2^60 us"
            )));
        }
        Ok(AtTimes {
            bounds,
            next: 0,
            cur: Cursor::default(),
            start: 0,
            t0: None,
        })
    }

    fn emit(&mut self, out: &mut Vec<Slice>, t1: i64) {
        if let Some(t0) = self.t0
            && self.cur.seen > self.start
        {
            out.push(Slice {
                start: self.start,
                end: self.cur.seen,
                t0,
                t1,
            });
        }
        self.start = self.cur.seen;
    }
}

impl Slicer for AtTimes {
    fn push(&mut self, ev: EventSlice<'_>, out: &mut Vec<Slice>) -> Result<()> {
        for &t in ev.t {
            self.cur.check(t)?;
            self.t0.get_or_insert(t);
            while let Some(&b) = self.bounds.get(self.next)
                && t >= b
            {
                self.emit(out, b);
                self.t0 = Some(b);
                self.next += 1;
            }
            self.cur.seen += 1;
        }
        Ok(())
    }
    fn flush(&mut self, out: &mut Vec<Slice>) -> Result<()> {
        let end = match (self.bounds.get(self.next), self.cur.last_t) {
            (Some(&b), _) => b,
            (None, Some(t)) => t + 1,
            (None, None) => return Ok(()),
        };
        self.emit(out, end);
        Ok(())
    }
    fn name(&self) -> &'static str {
        "at-times"
    }
}

/// Slices of a fixed number of events; the time range runs from the first event to just
/// after the last.
#[derive(Debug, Clone)]
pub struct ConstantCount {
    n: usize,
    cur: Cursor,
    start: usize,
    t0: i64,
}

impl ConstantCount {
    pub fn new(n: usize) -> Result<Self> {
        if n == 0 {
            return Err(Error::Config("constant event count must be > 0".into()));
        }
        Ok(ConstantCount {
            n,
            cur: Cursor::default(),
            start: 0,
            t0: 0,
        })
    }
}

impl Slicer for ConstantCount {
    fn push(&mut self, ev: EventSlice<'_>, out: &mut Vec<Slice>) -> Result<()> {
        for &t in ev.t {
            self.cur.check(t)?;
            if self.cur.seen == self.start {
                self.t0 = t;
            }
            self.cur.seen += 1;
            if self.cur.seen - self.start == self.n {
                cut(out, &mut self.start, &self.cur, self.t0, t);
            }
        }
        Ok(())
    }
    fn flush(&mut self, out: &mut Vec<Slice>) -> Result<()> {
        if self.cur.seen > self.start {
            let last = self.cur.last_t.unwrap_or(self.t0);
            cut(out, &mut self.start, &self.cur, self.t0, last);
        }
        Ok(())
    }
    fn name(&self) -> &'static str {
        "constant-count"
    }
}

/// AreaEventNumber (Liu & Delbruck, jAER): the sensor is cut into `block` x `block`
/// areas; a slice ends with the event that brings any area to `k` events (jAER's
/// defaults: 32 px, k = 700).
#[derive(Debug, Clone)]
pub struct AreaEventNumber {
    res: Resolution,
    block: usize,
    k: u32,
    bw: usize,
    counts: Vec<u32>,
    cur: Cursor,
    start: usize,
    t0: i64,
}

impl AreaEventNumber {
    pub fn new(res: Resolution, block: usize, k: u32) -> Result<Self> {
        if block == 0 || k == 0 {
            return Err(Error::Config(format!(
                "area block ({block}) and k ({k}) must be > 0"
            )));
        }
        let bw = (res.width as usize).div_ceil(block);
        let bh = (res.height as usize).div_ceil(block);
        Ok(AreaEventNumber {
            res,
            block,
            k,
            bw,
            counts: vec![0; bw * bh],
            cur: Cursor::default(),
            start: 0,
            t0: 0,
        })
    }
}

impl Slicer for AreaEventNumber {
    fn push(&mut self, ev: EventSlice<'_>, out: &mut Vec<Slice>) -> Result<()> {
        for i in 0..ev.len() {
            let (t, x, y) = (ev.t[i], ev.x[i], ev.y[i]);
            self.cur.check_event(t, x, y, self.res)?;
            if self.cur.seen == self.start {
                self.t0 = t;
            }
            self.cur.seen += 1;
            let b = (y as usize / self.block) * self.bw + x as usize / self.block;
            self.counts[b] += 1;
            if self.counts[b] >= self.k {
                cut(out, &mut self.start, &self.cur, self.t0, t);
                self.counts.iter_mut().for_each(|c| *c = 0);
            }
        }
        Ok(())
    }
    fn flush(&mut self, out: &mut Vec<Slice>) -> Result<()> {
        if self.cur.seen > self.start {
            let last = self.cur.last_t.unwrap_or(self.t0);
            cut(out, &mut self.start, &self.cur, self.t0, last);
            self.counts.iter_mut().for_each(|c| *c = 0);
        }
        Ok(())
    }
    fn name(&self) -> &'static str {
        "area-event-number"
    }
}
