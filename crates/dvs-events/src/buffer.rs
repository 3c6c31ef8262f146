//! Struct-of-arrays event storage and borrowed views of it.
//!
//! Each field lives in its own contiguous array so that the hot loops of the
//! representations and slicers read only what they need. Views ([`EventSlice`]) are cut
//! by index range or by time range; the time cut is a binary search on `t`, which is valid
//! because buffers keep timestamps non-decreasing (see [`EventBuffer::check_order`]).

use crate::error::{Error, Location, Result};
use crate::types::{Event, Polarity, Resolution};
use std::ops::Range;
use std::path::Path;

/// Owned events, struct of arrays. Timestamps are expected to be non-decreasing; readers
/// guarantee it, [`EventBuffer::push`] does not check (use [`EventBuffer::check_order`]).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct EventBuffer {
    pub(crate) t: Vec<i64>,
    pub(crate) x: Vec<u16>,
    pub(crate) y: Vec<u16>,
    pub(crate) on: Vec<bool>,
}

/// A borrowed run of events; `start` is the index of its first event in the stream or
/// buffer it was cut from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EventSlice<'a> {
    pub t: &'a [i64],
    pub x: &'a [u16],
    pub y: &'a [u16],
    pub on: &'a [bool],
    pub start: usize,
}

impl EventBuffer {
    pub fn new() -> Self {
        Self::default()
    }
    pub fn with_capacity(n: usize) -> Self {
        EventBuffer {
            t: Vec::with_capacity(n),
            x: Vec::with_capacity(n),
            y: Vec::with_capacity(n),
            on: Vec::with_capacity(n),
        }
    }
    /// Builds a buffer from parallel arrays; they must have one length.
    pub fn from_arrays(t: Vec<i64>, x: Vec<u16>, y: Vec<u16>, on: Vec<bool>) -> Result<Self> {
        let n = t.len();
        if x.len() != n || y.len() != n || on.len() != n {
            return Err(Error::InvalidArgument(format!(
                "event arrays differ in length: t {}, x {}, y {}, polarity {}",
                n,
                x.len(),
                y.len(),
                on.len()
            )));
        }
        Ok(EventBuffer { t, x, y, on })
    }
    /// The parallel arrays `(t, x, y, polarity)`, moved out without a copy.
    pub fn into_arrays(self) -> (Vec<i64>, Vec<u16>, Vec<u16>, Vec<bool>) {
        (self.t, self.x, self.y, self.on)
    }
    #[inline]
    pub fn push(&mut self, e: Event) {
        self.t.push(e.t);
        self.x.push(e.x);
        self.y.push(e.y);
        self.on.push(e.polarity.is_on());
    }
    pub fn len(&self) -> usize {
        self.t.len()
    }
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }
    pub fn clear(&mut self) {
        self.t.clear();
        self.x.clear();
        self.y.clear();
        self.on.clear();
    }
    /// Drops the first `n` events (all of them when `n` exceeds the length), keeping the
    /// allocation: a streaming consumer's window moving on.
    pub fn remove_front(&mut self, n: usize) {
        let n = n.min(self.len());
        self.t.drain(..n);
        self.x.drain(..n);
        self.y.drain(..n);
        self.on.drain(..n);
    }
    /// Appends every event of `s`.
    pub fn extend_from_slice(&mut self, s: EventSlice<'_>) {
        self.t.extend_from_slice(s.t);
        self.x.extend_from_slice(s.x);
        self.y.extend_from_slice(s.y);
        self.on.extend_from_slice(s.on);
    }
    /// A view of all events.
    pub fn as_slice(&self) -> EventSlice<'_> {
        EventSlice {
            t: &self.t,
            x: &self.x,
            y: &self.y,
            on: &self.on,
            start: 0,
        }
    }
    /// Events `range` (indices into this buffer), or `None` when out of range.
    pub fn get_range(&self, range: Range<usize>) -> Option<EventSlice<'_>> {
        self.as_slice().get_range(range)
    }
    /// Events with `t0 <= t < t1`.
    pub fn time_range(&self, t0: i64, t1: i64) -> EventSlice<'_> {
        self.as_slice().time_range(t0, t1)
    }
    pub fn iter(&self) -> impl ExactSizeIterator<Item = Event> + '_ {
        self.as_slice().iter()
    }
    pub fn timestamps(&self) -> &[i64] {
        &self.t
    }
    /// Verifies non-decreasing timestamps; `path` only labels the error.
    pub fn check_order(&self, path: &Path) -> Result<()> {
        check_order(path, &self.t, 0, None)
    }
    /// Verifies every event lies on a sensor of `res`.
    pub fn check_bounds(&self, path: &Path, res: Resolution) -> Result<()> {
        self.as_slice().check_bounds(path, res)
    }
    /// Sorts by timestamp, keeping the original order among equal timestamps.
    pub fn sort_by_time(&mut self) {
        if self.t.windows(2).all(|w| w[0] <= w[1]) {
            return;
        }
        let mut idx: Vec<u32> = (0..self.len() as u32).collect();
        idx.sort_by_key(|&i| self.t[i as usize]);
        let take = |v: &Vec<_>| -> Vec<_> { idx.iter().map(|&i| v[i as usize]).collect() };
        let t = idx.iter().map(|&i| self.t[i as usize]).collect();
        let x = take(&self.x);
        let y = take(&self.y);
        let on = idx.iter().map(|&i| self.on[i as usize]).collect();
        *self = EventBuffer { t, x, y, on };
    }
}

impl FromIterator<Event> for EventBuffer {
    fn from_iter<I: IntoIterator<Item = Event>>(iter: I) -> Self {
        let mut b = EventBuffer::new();
        for e in iter {
            b.push(e);
        }
        b
    }
}

impl<'a> EventSlice<'a> {
    pub fn len(&self) -> usize {
        self.t.len()
    }
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }
    /// The event at `i`, if any.
    #[inline]
    pub fn get(&self, i: usize) -> Option<Event> {
        Some(Event {
            t: *self.t.get(i)?,
            x: self.x[i],
            y: self.y[i],
            polarity: Polarity::from_bool(self.on[i]),
        })
    }
    /// Index range of this slice in the stream it was cut from.
    pub fn index_range(&self) -> Range<usize> {
        self.start..self.start + self.len()
    }
    /// First and last timestamps, or `None` when empty.
    pub fn time_span(&self) -> Option<(i64, i64)> {
        Some((*self.t.first()?, *self.t.last()?))
    }
    /// Sub-slice by indices relative to this slice, or `None` when out of range.
    pub fn get_range(&self, r: Range<usize>) -> Option<EventSlice<'a>> {
        if r.start > r.end || r.end > self.len() {
            return None;
        }
        Some(EventSlice {
            t: &self.t[r.clone()],
            x: &self.x[r.clone()],
            y: &self.y[r.clone()],
            on: &self.on[r.clone()],
            start: self.start + r.start,
        })
    }
    /// Events with `t0 <= t < t1` (binary search; timestamps must be non-decreasing).
    pub fn time_range(&self, t0: i64, t1: i64) -> EventSlice<'a> {
        let a = self.t.partition_point(|&t| t < t0);
        let b = self.t.partition_point(|&t| t < t1).max(a);
        self.get_range(a..b).unwrap_or(EventSlice {
            start: self.start + a,
            ..EventSlice::empty()
        })
    }
    /// A slice with no events.
    pub fn empty() -> EventSlice<'static> {
        EventSlice {
            t: &[],
            x: &[],
            y: &[],
            on: &[],
            start: 0,
        }
    }
    pub fn iter(self) -> impl ExactSizeIterator<Item = Event> + 'a {
        let s = self;
        (0..s.len()).map(move |i| Event {
            t: s.t[i],
            x: s.x[i],
            y: s.y[i],
            polarity: Polarity::from_bool(s.on[i]),
        })
    }
    pub fn to_buffer(&self) -> EventBuffer {
        let mut b = EventBuffer::with_capacity(self.len());
        b.extend_from_slice(*self);
        b
    }
    /// Number of ON events.
    pub fn count_on(&self) -> usize {
        self.on.iter().filter(|&&p| p).count()
    }
    /// Verifies every event lies on a sensor of `res`; `path` only labels the error.
    pub fn check_bounds(&self, path: &Path, res: Resolution) -> Result<()> {
        for i in 0..self.len() {
            if self.x[i] >= res.width || self.y[i] >= res.height {
                return Err(Error::OutOfBounds {
                    path: path.to_path_buf(),
                    at: Location::Event((self.start + i) as u64),
                    x: self.x[i] as i64,
                    y: self.y[i] as i64,
                    width: res.width,
                    height: res.height,
                });
            }
        }
        Ok(())
    }
}

/// The largest timestamp magnitude any reader accepts, in µs: 2^60 µs, about 36,500 years,
/// far beyond any absolute (Unix) time. Within it, the sum or difference of two times and a
/// step cannot overflow an `i64`, so the slicers' and samples' time arithmetic is exact.
pub const MAX_TIME_US: i64 = 1 << 60;

/// Verifies every time of `t` lies within [`MAX_TIME_US`]; `what` names them in the error.
pub(crate) fn check_times<'a>(
    path: &Path,
    t: impl IntoIterator<Item = &'a i64>,
    at: impl Fn(usize) -> Location,
    what: &'static str,
) -> Result<()> {
    match t
        .into_iter()
        .enumerate()
        .find(|(_, v)| v.unsigned_abs() > MAX_TIME_US as u64)
    {
        Some((i, &t)) => Err(Error::TimeOutOfRange {
            path: path.to_path_buf(),
            at: at(i),
            what,
            t,
        }),
        None => Ok(()),
    }
}

/// Checks that `t` does not decrease, starting from `prev` (the last timestamp of the
/// previous chunk, if any). `first_index` numbers the events in the error.
pub(crate) fn check_order(
    path: &Path,
    t: &[i64],
    first_index: u64,
    prev: Option<i64>,
) -> Result<()> {
    let mut last = prev.unwrap_or(i64::MIN);
    for (i, &ti) in t.iter().enumerate() {
        if ti < last {
            return Err(Error::Unordered {
                path: path.to_path_buf(),
                at: Location::Event(first_index + i as u64),
                prev: last,
                t: ti,
            });
        }
        last = ti;
    }
    Ok(())
}

/// How a reader treats timestamps that go backwards.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TimeOrder {
    /// Decreasing timestamps are an error naming the file and the event (the default:
    /// slicers and representations rely on order, and silent reordering hides bad data).
    #[default]
    Error,
    /// Load everything, then sort stably by timestamp. Only for whole-recording loads
    /// ([`crate::Recording::open_with`]); streaming readers always use `Error`.
    Sort,
}

/// A stream of events read in chunks (bounded memory, whatever the file size).
pub trait EventSource {
    /// Sensor size, where the source knows it.
    fn resolution(&self) -> Option<Resolution>;
    /// Clears `buf` and fills it with the next events (at most the reader's chunk size,
    /// at least one unless the stream has ended). Returns the number of events read; 0
    /// means the end of the stream.
    fn read_chunk(&mut self, buf: &mut EventBuffer) -> Result<usize>;
    /// Reads the rest of the stream into one buffer.
    fn read_all(&mut self) -> Result<EventBuffer> {
        let mut all = EventBuffer::new();
        let mut chunk = EventBuffer::new();
        while self.read_chunk(&mut chunk)? > 0 {
            all.extend_from_slice(chunk.as_slice());
        }
        Ok(all)
    }
}

/// Default number of events per chunk for the streaming readers.
pub const DEFAULT_CHUNK: usize = 1 << 16;

#[cfg(test)]
mod tests {
    use super::*;

    fn ev(t: i64, x: u16) -> Event {
        Event {
            t,
            x,
            y: 0,
            polarity: Polarity::On,
        }
    }

    #[test]
    fn remove_front_keeps_the_rest_in_order() {
        let mut b: EventBuffer = (0..5).map(|i| ev(i * 10, i as u16)).collect();
        b.remove_front(2);
        assert_eq!(b.as_slice().x, &[2, 3, 4]);
        assert_eq!(b.timestamps(), &[20, 30, 40]);
        b.remove_front(9);
        assert!(b.is_empty());
    }

    #[test]
    fn time_range_is_half_open_and_keeps_stream_index() {
        let b: EventBuffer = [ev(0, 0), ev(10, 1), ev(10, 2), ev(20, 3), ev(30, 4)]
            .into_iter()
            .collect();
        let s = b.time_range(10, 30);
        assert_eq!(s.x, &[1, 2, 3]);
        assert_eq!(s.index_range(), 1..4);
        let inner = s.time_range(20, 100);
        assert_eq!(inner.index_range(), 3..4);
        assert!(b.time_range(31, 40).is_empty());
        assert!(b.time_range(30, 10).is_empty());
        assert!(b.get_range(2..9).is_none());
    }

    #[test]
    fn sort_is_stable_and_order_check_names_event() {
        let mut b: EventBuffer = [ev(5, 0), ev(3, 1), ev(5, 2), ev(1, 3)]
            .into_iter()
            .collect();
        let err = b.check_order(Path::new("x.txt")).unwrap_err().to_string();
        assert!(err.contains("event 1"), "{err}");
        b.sort_by_time();
        assert_eq!(b.timestamps(), &[1, 3, 5, 5]);
        assert_eq!(b.as_slice().x, &[3, 1, 0, 2]);
        b.check_order(Path::new("x.txt")).unwrap();
    }
}
