//! Prophesee's event files: RAW with EVT 2.0 or EVT 3.0 words, and the DAT files of
//! Prophesee's older datasets (Gen1, 1 Mpx). Readers stream in chunks (bounded memory);
//! writers exist so that round trips and corrupt files can be tested.
//!
//! - **RAW.** A text header of lines starting with `%` (`% evt 3.0`, `% format
//!   EVT3;height=720;width=1280`, `% geometry 1280x720`, ..., ending with `% end`), then
//!   little-endian words. The resolution comes from the header's `format` or `geometry`
//!   line, the encoding from `evt` or `format`.
//! - **EVT 2.0**, 32-bit words, type in bits 31-28: `CD_OFF` / `CD_ON` (0 / 1: time LSBs
//!   27-22, x 21-11, y 10-0), `EVT_TIME_HIGH` (8: time bits 33-6 in 27-0); `EXT_TRIGGER`
//!   (10), `OTHERS` (14) and `CONTINUED` (15) are skipped.
//! - **EVT 3.0**, 16-bit words, type in bits 15-12: `EVT_ADDR_Y` (0: y), `EVT_ADDR_X` (2:
//!   polarity bit 11, x: one event), `VECT_BASE_X` (3: polarity and base x for vectors),
//!   `VECT_12` / `VECT_8` (4 / 5: a mask of events at base x + bit, then base x advances by
//!   12 / 8), `EVT_TIME_LOW` / `EVT_TIME_HIGH` (6 / 8: 12 bits each of a 24-bit time);
//!   `CONTINUED_4` (7), the padding code 9, `EXT_TRIGGER` (10), `OTHERS` (14) and
//!   `CONTINUED_12` (15) are skipped.
//! - Both time bases wrap (EVT 2.0 after 2^34 µs, EVT 3.0 after 2^24 µs, 16.8 s): a time
//!   high word below the previous one starts a new period, as Prophesee's decoders count
//!   them. Events before the first time high word have no time base and are skipped (as
//!   Prophesee's decoders do); the count is kept ([`RawReader::skipped_before_time`]).
//!   The writers emit a time high word at its period's end and one at 0 for every period
//!   an event gap spans, so any non-decreasing times from 0 on round-trip exactly.
//! - **DAT**: a `%` header (`% Height`, `% Width`), one byte of event type and one of
//!   event size (8), then per event a little-endian u32 time in µs and a u32 with x in bits
//!   13-0, y in 27-14 and the polarity in 31-28. Times are u32: a DAT file spans at most
//!   71 minutes.
//!
//! Reserved word types, events off the sensor, a truncated last word and headers without
//! a resolution are errors naming the byte offset. Written by hand: the `evt3` crate
//! decodes EVT 3.0 only, and neither EVT 2.0 nor DAT has a crate.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use crate::{Error, EventBuffer, EventSlice, EventSource, Location, Resolution, Result};

/// The word encoding of a RAW file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Encoding {
    Evt2,
    Evt3,
}

impl Encoding {
    fn word_bytes(self) -> usize {
        match self {
            Encoding::Evt2 => 4,
            Encoding::Evt3 => 2,
        }
    }
}

/// What a `%` header says.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Header {
    pub encoding: Option<Encoding>,
    pub resolution: Option<Resolution>,
    /// Bytes of header before the binary part.
    pub len: usize,
}

/// Headers longer than this are not headers (a text file, or no end line).
const MAX_HEADER_BYTES: usize = 1 << 16;

/// Parses the `%` lines at the start of `bytes`: up to and including a `% end` line, or up
/// to the first line that does not start with `%`.
pub fn parse_header(path: &Path, bytes: &[u8]) -> Result<Header> {
    let mut h = Header {
        encoding: None,
        resolution: None,
        len: 0,
    };
    let (mut width, mut height) = (None, None);
    while bytes.get(h.len) == Some(&b'%') {
        let rest = &bytes[h.len..];
        let Some(end) = rest.iter().position(|&b| b == b'\n') else {
            return Err(corrupt(path, h.len, "header line without an end"));
        };
        if h.len + end > MAX_HEADER_BYTES {
            return Err(corrupt(path, h.len, "a header longer than 64 KiB"));
        }
        let line = String::from_utf8_lossy(&rest[1..end]);
        let line = line.trim();
        h.len += end + 1;
        let lower = line.to_ascii_lowercase();
        let mut words = lower.split_whitespace();
        match (words.next(), words.next()) {
            (Some("end"), None) => break,
            (Some("evt"), Some("2.0")) => h.encoding = Some(Encoding::Evt2),
            (Some("evt"), Some("3.0")) => h.encoding = Some(Encoding::Evt3),
            (Some("format"), Some(spec)) => {
                let mut parts = spec.split(';');
                match parts.next() {
                    Some("evt2") => h.encoding = Some(Encoding::Evt2),
                    Some("evt3") => h.encoding = Some(Encoding::Evt3),
                    _ => {}
                }
                for kv in parts {
                    match kv.split_once('=') {
                        Some(("width", v)) => width = v.parse::<u64>().ok(),
                        Some(("height", v)) => height = v.parse::<u64>().ok(),
                        _ => {}
                    }
                }
            }
            (Some("geometry"), Some(g)) => {
                if let Some((w, hh)) = g.split_once('x') {
                    width = width.or(w.parse().ok());
                    height = height.or(hh.parse().ok());
                }
            }
            (Some("width"), Some(v)) => width = width.or(v.parse().ok()),
            (Some("height"), Some(v)) => height = height.or(v.parse().ok()),
            _ => {}
        }
    }
    if let (Some(w), Some(hh)) = (width, height) {
        h.resolution = Some(Resolution::checked(w, hh).ok_or_else(|| {
            corrupt(
                path,
                0,
                &format!(
                    "header resolution {w} x {hh} is not 1..={} per side",
                    Resolution::MAX_SIDE
                ),
            )
        })?);
    }
    Ok(h)
}

fn corrupt(path: &Path, at: usize, reason: &str) -> Error {
    Error::Corrupt {
        path: path.to_path_buf(),
        at: Location::Byte(at as u64),
        reason: reason.into(),
    }
}

/// Reads the start of a file (at most [`MAX_HEADER_BYTES`] + 1) for its header.
pub(crate) fn read_head(path: &Path) -> Result<(std::fs::File, Vec<u8>)> {
    let mut f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut head = Vec::new();
    (&mut f)
        .take(MAX_HEADER_BYTES as u64 + 1)
        .read_to_end(&mut head)
        .map_err(|e| Error::io(path, e))?;
    Ok((f, head))
}

/// The decoding state both encodings carry across words.
#[derive(Debug, Clone, Default)]
struct Clock {
    /// The time high word seen last, `None` before the first.
    high: Option<u64>,
    /// Periods of the time high counter completed.
    periods: u64,
    low: u64,
}

impl Clock {
    fn set_high(&mut self, high: u64) {
        if self.high.is_some_and(|h| high < h) {
            self.periods += 1;
        }
        self.high = Some(high);
    }
}

/// Streaming reader of a RAW file.
#[derive(Debug)]
pub struct RawReader {
    path: PathBuf,
    file: std::fs::File,
    encoding: Encoding,
    resolution: Resolution,
    /// The read buffer, allocated once: its first `pending` bytes are read but not yet
    /// decoded (a partial word at the end of the last chunk).
    bytes: Vec<u8>,
    pending: usize,
    /// File offset of `bytes[0]`.
    offset: u64,
    chunk_bytes: usize,
    clock: Clock,
    /// The time of the next event, `None` before the first time high word.
    now: Option<i64>,
    y: u16,
    base_x: u16,
    vector_on: bool,
    skipped: u64,
    done: bool,
    slots: RunSlots,
}

/// The most words [`RawReader::evt3_plain_run`] decodes in one run.
const RUN: usize = 4096;

/// Scratch slots of one run of plain EVT 3.0 words, reused from run to run. A slot packs
/// the decoder's state after one word: x in bits 0-10, polarity in 11, y in 12-22 and time
/// low in 23-34, so that each word costs one store; the slots of x address words are
/// unpacked into the buffer once the run ends.
#[derive(Debug)]
struct RunSlots(Box<[u64; RUN]>);

impl RunSlots {
    fn new() -> Self {
        RunSlots(Box::new([0; RUN]))
    }
}

/// What a plain EVT 3.0 word does to a run slot: `state & clear | (word & keep) * place`,
/// with `place` a power of two, and `event` 1 for the word that makes an event.
#[derive(Debug, Clone, Copy)]
struct PlainField {
    keep: u64,
    place: u64,
    clear: u64,
    event: usize,
}

/// The plain words by kind: 0 (y address), 2 (x address with polarity) and 6 (time
/// low); `place` 0 marks the kinds a run stops at.
const PLAIN_FIELDS: [PlainField; 16] = {
    const fn field(keep: u64, shift: u32, event: usize) -> PlainField {
        PlainField {
            keep,
            place: 1 << shift,
            clear: !(keep << shift),
            event,
        }
    }
    let stop = PlainField {
        keep: 0,
        place: 0,
        clear: !0,
        event: 0,
    };
    let mut t = [stop; 16];
    t[0] = field(0x7FF, 12, 0);
    t[2] = field(0xFFF, 0, 1);
    t[6] = field(0xFFF, 23, 0);
    t
};

impl RawReader {
    pub fn open(path: &Path) -> Result<Self> {
        let (file, head) = read_head(path)?;
        let h = parse_header(path, &head)?;
        let missing = |what: &str| Error::Missing {
            path: path.to_path_buf(),
            what: what.into(),
        };
        let encoding = h.encoding.ok_or_else(|| {
            missing("the encoding (`% evt 2.0` / `% evt 3.0` / `% format EVT3`) in the RAW header")
        })?;
        let resolution = h
            .resolution
            .ok_or_else(|| missing("the resolution (`% format ...;width=W;height=H` or `% geometry WxH`) in the RAW header"))?;
        let mut file = file;
        use std::io::Seek;
        file.seek(std::io::SeekFrom::Start(h.len as u64))
            .map_err(|e| Error::io(path, e))?;
        Ok(RawReader {
            path: path.to_path_buf(),
            file,
            encoding,
            resolution,
            bytes: Vec::new(),
            pending: 0,
            offset: h.len as u64,
            chunk_bytes: 1 << 20,
            clock: Clock::default(),
            now: None,
            y: 0,
            base_x: 0,
            vector_on: false,
            skipped: 0,
            done: false,
            slots: RunSlots::new(),
        })
    }

    pub fn encoding(&self) -> Encoding {
        self.encoding
    }

    /// Events skipped because they came before the first time high word.
    pub fn skipped_before_time(&self) -> u64 {
        self.skipped
    }

    /// Reads at most `bytes` of the file per chunk (rounded to whole words).
    pub fn with_chunk_bytes(mut self, bytes: usize) -> Self {
        self.chunk_bytes = bytes.max(4);
        self
    }

    /// Appends one event at the current time (skipped before the first time high word).
    #[inline(always)]
    fn event(&mut self, at: u64, x: u16, y: u16, on: bool, buf: &mut EventBuffer) -> Result<()> {
        if x >= self.resolution.width || y >= self.resolution.height {
            return Err(self.off_sensor(at, x, y));
        }
        match self.now {
            Some(t) => {
                buf.t.push(t);
                buf.x.push(x);
                buf.y.push(y);
                buf.on.push(on);
            }
            None => self.skipped += 1,
        }
        Ok(())
    }

    #[cold]
    fn off_sensor(&self, at: u64, x: u16, y: u16) -> Error {
        Error::OutOfBounds {
            path: self.path.clone(),
            at: Location::Byte(at),
            x: i64::from(x),
            y: i64::from(y),
            width: self.resolution.width,
            height: self.resolution.height,
        }
    }

    /// The current time after a time word: periods, time high and time low together.
    #[inline(always)]
    fn retime(&mut self, high_shift: u32, period_shift: u32) {
        self.now = self.clock.high.map(|h| {
            ((self.clock.periods << period_shift) | (h << high_shift) | self.clock.low) as i64
        });
    }

    fn reserved(&self, at: u64, kind: u32) -> Error {
        Error::Corrupt {
            path: self.path.clone(),
            at: Location::Byte(at),
            reason: format!("reserved {:?} word type {kind:#x}", self.encoding),
        }
    }

    fn evt2_word(&mut self, at: u64, w: u32, buf: &mut EventBuffer) -> Result<()> {
        match w >> 28 {
            kind @ (0 | 1) => {
                self.clock.low = u64::from((w >> 22) & 0x3F);
                self.retime(6, 34);
                let x = ((w >> 11) & 0x7FF) as u16;
                let y = (w & 0x7FF) as u16;
                self.event(at, x, y, kind == 1, buf)
            }
            8 => {
                self.clock.set_high(u64::from(w & 0x0FFF_FFFF));
                self.retime(6, 34);
                Ok(())
            }
            10 | 14 | 15 => Ok(()),
            kind => Err(self.reserved(at, kind)),
        }
    }

    /// Decodes whole EVT 3.0 words starting at `self.offset`: runs of the commonest words
    /// by [`Self::evt3_plain_run`], every other word by [`Self::evt3_word`], which also
    /// names the byte offset of an error.
    fn evt3_words(&mut self, bytes: &[u8], buf: &mut EventBuffer) -> Result<()> {
        let words = bytes.len() / 2;
        let mut i = 0;
        while i < words {
            if self.now.is_some() {
                let k = self.evt3_plain_run(&bytes[2 * i..], buf);
                if k > 0 {
                    i += k;
                    continue;
                }
            }
            let at = self.offset + (2 * i) as u64;
            let w = u16::from_le_bytes([bytes[2 * i], bytes[2 * i + 1]]);
            self.evt3_word(at, w, buf)?;
            i += 1;
        }
        Ok(())
    }

    /// Decodes the run at the start of `bytes` (at most [`RUN`] words) made of the three
    /// commonest EVT 3.0 words alone, y address, x address and time low, once the clock
    /// runs, without a branch per word kind: each word writes an event slot that only an
    /// x address keeps. Returns the words decoded; 0 when the first word is another kind,
    /// or when an event of the run lies off the sensor (which the word-by-word path then
    /// reports with its offset).
    fn evt3_plain_run(&mut self, bytes: &[u8], buf: &mut EventBuffer) -> usize {
        let Some(high) = self.clock.high else {
            return 0;
        };
        let room = (bytes.len() / 2).min(RUN);
        let slots = &mut self.slots.0;
        let mut state = (u64::from(self.y) << 12) | (self.clock.low << 23);
        let (mut n, mut k) = (0usize, 0usize);
        for c in bytes[..2 * room].chunks_exact(2) {
            let w = u64::from(u16::from_le_bytes([c[0], c[1]]));
            let f = PLAIN_FIELDS[(w >> 12) as usize & 15];
            if f.place == 0 {
                break;
            }
            state = (state & f.clear) | ((w & f.keep) * f.place);
            // n < k <= RUN, so the mask never wraps; it lets the compiler drop the check.
            slots[n & (RUN - 1)] = state;
            n += f.event;
            k += 1;
        }
        if k == 0 {
            return 0;
        }
        let events = &slots[..n];
        let base = buf.len();
        let top = ((self.clock.periods << 24) | (high << 12)) as i64;
        buf.t
            .extend(events.iter().map(|&s| top | ((s >> 23) & 0xFFF) as i64));
        buf.x.extend(events.iter().map(|&s| (s & 0x7FF) as u16));
        buf.y
            .extend(events.iter().map(|&s| ((s >> 12) & 0x7FF) as u16));
        buf.on.extend(events.iter().map(|&s| s & 0x800 != 0));
        let max = |v: &[u16]| v.iter().copied().max().unwrap_or(0);
        if max(&buf.x[base..]) >= self.resolution.width
            || max(&buf.y[base..]) >= self.resolution.height
        {
            buf.t.truncate(base);
            buf.x.truncate(base);
            buf.y.truncate(base);
            buf.on.truncate(base);
            return 0;
        }
        self.y = ((state >> 12) & 0x7FF) as u16;
        self.clock.low = (state >> 23) & 0xFFF;
        self.retime(12, 24);
        k
    }

    /// Decodes whole words starting at `self.offset`.
    fn decode(&mut self, bytes: &[u8], buf: &mut EventBuffer) -> Result<()> {
        match self.encoding {
            Encoding::Evt2 => {
                for (i, c) in bytes.chunks_exact(4).enumerate() {
                    let at = self.offset + (i * 4) as u64;
                    self.evt2_word(at, u32::from_le_bytes([c[0], c[1], c[2], c[3]]), buf)?
                }
                Ok(())
            }
            Encoding::Evt3 => self.evt3_words(bytes, buf),
        }
    }

    fn evt3_word(&mut self, at: u64, w: u16, buf: &mut EventBuffer) -> Result<()> {
        let payload = w & 0x0FFF;
        match w >> 12 {
            0 => self.y = payload & 0x7FF,
            2 => {
                let y = self.y;
                self.event(at, payload & 0x7FF, y, payload & 0x800 != 0, buf)?;
            }
            3 => {
                self.base_x = payload & 0x7FF;
                self.vector_on = payload & 0x800 != 0;
            }
            kind @ (4 | 5) => {
                let (width, mask) = if kind == 4 {
                    (12, payload)
                } else {
                    (8, payload & 0xFF)
                };
                let (y, on) = (self.y, self.vector_on);
                let mut m = mask;
                while m != 0 {
                    let bit = m.trailing_zeros() as u16;
                    self.event(at, self.base_x.saturating_add(bit), y, on, buf)?;
                    m &= m - 1;
                }
                self.base_x = self.base_x.saturating_add(width);
            }
            6 => {
                self.clock.low = u64::from(payload);
                self.retime(12, 24);
            }
            8 => {
                self.clock.set_high(u64::from(payload));
                self.retime(12, 24);
            }
            7 | 9 | 10 | 14 | 15 => {}
            kind => return Err(self.reserved(at, u32::from(kind))),
        }
        Ok(())
    }
}

impl EventSource for RawReader {
    fn resolution(&self) -> Option<Resolution> {
        Some(self.resolution)
    }

    fn read_chunk(&mut self, buf: &mut EventBuffer) -> Result<usize> {
        buf.clear();
        let word = self.encoding.word_bytes();
        while buf.is_empty() && !self.done {
            let have = self.pending;
            let want = have + self.chunk_bytes;
            if self.bytes.len() < want {
                self.bytes.resize(want, 0);
            }
            let n = self
                .file
                .read(&mut self.bytes[have..want])
                .map_err(|e| Error::io(&self.path, e))?;
            if n == 0 {
                self.done = true;
                if have > 0 {
                    return Err(corrupt(
                        &self.path,
                        self.offset as usize,
                        &format!("{have} trailing bytes, not a whole {word}-byte word"),
                    ));
                }
                break;
            }
            let end = have + n;
            let whole = end / word * word;
            buf.t.reserve(whole / word);
            buf.x.reserve(whole / word);
            buf.y.reserve(whole / word);
            buf.on.reserve(whole / word);
            // Taken for the decoders, which borrow the reader, and put back whatever they give.
            let bytes = std::mem::take(&mut self.bytes);
            let decoded = self.decode(&bytes[..whole], buf);
            self.bytes = bytes;
            decoded?;
            self.offset += whole as u64;
            self.bytes.copy_within(whole..end, 0);
            self.pending = end - whole;
        }
        Ok(buf.len())
    }
}

/// The time high words that bring a writer's clock from `clock` to `(periods, high)`,
/// as the reader counts periods: the counter's last value and 0 for each period crossed.
fn time_high_words(clock: &mut Clock, periods: u64, high: u64, max_high: u64) -> Vec<u64> {
    let mut out = Vec::new();
    while clock.periods < periods {
        if clock.high != Some(max_high) {
            out.push(max_high);
            clock.set_high(max_high);
        }
        out.push(0);
        clock.set_high(0);
    }
    if clock.high != Some(high) {
        out.push(high);
        clock.set_high(high);
    }
    out
}

/// Checks what every writer needs: times from 0 on, non-decreasing, events on the sensor.
fn check_writable(path: &Path, events: EventSlice<'_>, res: Resolution, max_t: i64) -> Result<()> {
    let mut prev = 0i64;
    for (i, e) in events.iter().enumerate() {
        let at = Location::Event(i as u64);
        if e.t < prev || e.t > max_t {
            return Err(Error::InvalidArgument(format!(
                "{}: event {i} at {} us: times must be non-decreasing from 0 and at most {max_t} us (previous {prev} us)",
                path.display(),
                e.t
            )));
        }
        if !res.contains(i64::from(e.x), i64::from(e.y)) {
            return Err(Error::OutOfBounds {
                path: path.to_path_buf(),
                at,
                x: i64::from(e.x),
                y: i64::from(e.y),
                width: res.width,
                height: res.height,
            });
        }
        prev = e.t;
    }
    Ok(())
}

fn raw_header(encoding: Encoding, res: Resolution) -> String {
    let (evt, fmt) = match encoding {
        Encoding::Evt2 => ("2.0", "EVT2"),
        Encoding::Evt3 => ("3.0", "EVT3"),
    };
    format!(
        "% evt {evt}\n% format {fmt};height={};width={}\n% geometry {}x{}\n% integrator_name spikeflow\n% end\n",
        res.height, res.width, res.width, res.height
    )
}

/// Writes `events` (non-decreasing times from 0 µs, on a `res` sensor) as a RAW file,
/// atomically. EVT 3.0 packs runs of events at one time, row and polarity into vectors.
pub fn write_raw(
    path: &Path,
    encoding: Encoding,
    res: Resolution,
    events: EventSlice<'_>,
) -> Result<()> {
    check_writable(path, events, res, crate::MAX_TIME_US)?;
    let body = match encoding {
        Encoding::Evt2 => evt2_words(events),
        Encoding::Evt3 => evt3_words(events),
    };
    crate::write_file(path, |w| {
        w.write_all(raw_header(encoding, res).as_bytes())?;
        w.write_all(&body)
    })
}

fn evt2_words(events: EventSlice<'_>) -> Vec<u8> {
    let mut out = Vec::with_capacity(events.len() * 4 + 64);
    let mut clock = Clock::default();
    for e in events.iter() {
        let t = e.t as u64;
        for h in time_high_words(&mut clock, t >> 34, (t >> 6) & 0x0FFF_FFFF, 0x0FFF_FFFF) {
            out.extend_from_slice(&((8u32 << 28) | h as u32).to_le_bytes());
        }
        let kind = u32::from(e.polarity.is_on());
        let w =
            (kind << 28) | (((t & 0x3F) as u32) << 22) | (u32::from(e.x) << 11) | u32::from(e.y);
        out.extend_from_slice(&w.to_le_bytes());
    }
    out
}

fn evt3_words(events: EventSlice<'_>) -> Vec<u8> {
    let mut out: Vec<u8> = Vec::with_capacity(events.len() * 2 + 64);
    let mut push = |w: u16| out.extend_from_slice(&w.to_le_bytes());
    let mut clock = Clock::default();
    let mut low = None;
    let mut y = None;
    let n = events.len();
    let mut i = 0;
    while i < n {
        let (t, ey, on) = (events.t[i] as u64, events.y[i], events.on[i]);
        let highs = time_high_words(&mut clock, t >> 24, (t >> 12) & 0xFFF, 0xFFF);
        for &h in &highs {
            push((8 << 12) | h as u16);
        }
        if !highs.is_empty() || low != Some(t & 0xFFF) {
            push((6 << 12) | (t & 0xFFF) as u16);
            low = Some(t & 0xFFF);
        }
        if y != Some(ey) {
            push(ey);
            y = Some(ey);
        }
        // A run at this time, row and polarity with x rising within 12 of its first.
        let x0 = events.x[i];
        let mut j = i + 1;
        while j < n
            && events.t[j] == events.t[i]
            && events.y[j] == ey
            && events.on[j] == on
            && events.x[j] > events.x[j - 1]
            && events.x[j] - x0 < 12
        {
            j += 1;
        }
        let pol = u16::from(on) << 11;
        if j - i == 1 {
            push((2 << 12) | pol | x0);
        } else {
            let mask = (i..j).fold(0u16, |m, k| m | 1 << (events.x[k] - x0));
            push((3 << 12) | pol | x0);
            if mask < 0x100 {
                push((5 << 12) | mask);
            } else {
                push((4 << 12) | mask);
            }
        }
        i = j;
    }
    out
}

/// Streaming reader of a DAT file.
#[derive(Debug)]
pub struct DatReader {
    path: PathBuf,
    file: std::io::BufReader<std::fs::File>,
    resolution: Option<Resolution>,
    offset: u64,
    chunk: usize,
    done: bool,
}

/// The bytes of one DAT event.
const DAT_EVENT_BYTES: usize = 8;

impl DatReader {
    /// Opens `path`; `resolution` stands in when the header has none.
    pub fn open(path: &Path, resolution: Option<Resolution>) -> Result<Self> {
        let (mut file, head) = read_head(path)?;
        let h = parse_header(path, &head)?;
        let Some(&[kind, size]) = head.get(h.len..h.len + 2) else {
            return Err(corrupt(
                path,
                h.len,
                "no event type and size after the header",
            ));
        };
        if usize::from(size) != DAT_EVENT_BYTES {
            return Err(corrupt(
                path,
                h.len + 1,
                &format!("event size {size} (type {kind}), expected {DAT_EVENT_BYTES}"),
            ));
        }
        use std::io::Seek;
        let start = h.len as u64 + 2;
        file.seek(std::io::SeekFrom::Start(start))
            .map_err(|e| Error::io(path, e))?;
        Ok(DatReader {
            path: path.to_path_buf(),
            file: std::io::BufReader::with_capacity(1 << 20, file),
            resolution: h.resolution.or(resolution),
            offset: start,
            chunk: crate::DEFAULT_CHUNK,
            done: false,
        })
    }
}

impl EventSource for DatReader {
    fn resolution(&self) -> Option<Resolution> {
        self.resolution
    }

    fn read_chunk(&mut self, buf: &mut EventBuffer) -> Result<usize> {
        buf.clear();
        let mut rec = [0u8; DAT_EVENT_BYTES];
        while !self.done && buf.len() < self.chunk {
            let mut got = 0;
            while got < DAT_EVENT_BYTES {
                let n = self
                    .file
                    .read(&mut rec[got..])
                    .map_err(|e| Error::io(&self.path, e))?;
                if n == 0 {
                    break;
                }
                got += n;
            }
            if got == 0 {
                self.done = true;
                break;
            }
            if got < DAT_EVENT_BYTES {
                return Err(corrupt(
                    &self.path,
                    self.offset as usize,
                    &format!("a truncated event: {got} of {DAT_EVENT_BYTES} bytes"),
                ));
            }
            let t = u32::from_le_bytes([rec[0], rec[1], rec[2], rec[3]]);
            let d = u32::from_le_bytes([rec[4], rec[5], rec[6], rec[7]]);
            let (x, y) = ((d & 0x3FFF) as u16, ((d >> 14) & 0x3FFF) as u16);
            if let Some(r) = self.resolution
                && !r.contains(i64::from(x), i64::from(y))
            {
                return Err(Error::OutOfBounds {
                    path: self.path.clone(),
                    at: Location::Byte(self.offset),
                    x: i64::from(x),
                    y: i64::from(y),
                    width: r.width,
                    height: r.height,
                });
            }
            buf.t.push(i64::from(t));
            buf.x.push(x);
            buf.y.push(y);
            buf.on.push(d >> 28 != 0);
            self.offset += DAT_EVENT_BYTES as u64;
        }
        Ok(buf.len())
    }
}

/// Writes `events` (times in `[0, 2^32)` µs, non-decreasing) as a DAT file of CD events,
/// atomically.
pub fn write_dat(path: &Path, res: Resolution, events: EventSlice<'_>) -> Result<()> {
    check_writable(path, events, res, i64::from(u32::MAX))?;
    crate::write_file(path, |w| {
        write!(
            w,
            "% Data file containing CD events.\n% Version 2\n% Height {}\n% Width {}\n",
            res.height, res.width
        )?;
        w.write_all(&[0x0C, DAT_EVENT_BYTES as u8])?;
        for e in events.iter() {
            let d = u32::from(e.x) | (u32::from(e.y) << 14) | (u32::from(e.polarity.is_on()) << 28);
            w.write_all(&(e.t as u32).to_le_bytes())?;
            w.write_all(&d.to_le_bytes())?;
        }
        Ok(())
    })
}
