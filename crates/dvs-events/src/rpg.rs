//! The RPG Event Camera Dataset layout (Mueggler et al. 2017), a directory with
//!
//! - `events.txt`: `t x y p` a line, `t` in seconds, `p` in {0, 1} or {-1, +1};
//! - `images.txt`: `t path` a line, paths relative to the directory (8-bit gray PNGs);
//! - `imu.txt`: `t ax ay az gx gy gz` a line;
//! - `calib.txt` (optional): `fx fy cx cy k1 k2 p1 p2 k3`.
//!
//! Empty lines and lines starting with `#` are skipped. The layout stores no sensor size:
//! it is taken from the caller, else from the first image, else left unknown.

use crate::atomic::{AtomicDir, Overwrite, write_file};
use crate::buffer::{DEFAULT_CHUNK, EventBuffer, EventSource};
use crate::error::{Error, Location, Result};
use crate::text::{format_seconds, parse_int, parse_seconds_us, skip_blanks};
use crate::types::{Frame, ImuSample, Resolution};
use ndarray::Array2;
use std::fs::File;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

/// Streaming reader of an RPG-layout directory.
#[derive(Debug)]
pub struct RpgReader {
    dir: PathBuf,
    events_path: PathBuf,
    file: File,
    buf: Vec<u8>,
    pos: usize,
    filled: usize,
    eof: bool,
    line: u64,
    prev_t: Option<i64>,
    chunk: usize,
    check_order: bool,
    resolution: Option<Resolution>,
    frames: Vec<(i64, PathBuf)>,
}

impl RpgReader {
    /// Opens `dir`; `resolution` overrides the size read from the first image.
    pub fn open(dir: &Path, resolution: Option<Resolution>) -> Result<Self> {
        let events_path = dir.join("events.txt");
        let file = File::open(&events_path).map_err(|e| Error::io(&events_path, e))?;
        let frames = read_image_list(dir)?;
        let resolution = match resolution {
            Some(r) => Some(r),
            None => match frames.first() {
                Some((_, p)) => {
                    let (w, h) = image::image_dimensions(p).map_err(|e| Error::Image {
                        path: p.clone(),
                        reason: e.to_string(),
                    })?;
                    Some(
                        Resolution::checked(w.into(), h.into()).ok_or_else(|| Error::Image {
                            path: p.clone(),
                            reason: format!(
                                "{w} x {h} px: sensor sides must lie in 1..={}",
                                Resolution::MAX_SIDE
                            ),
                        })?,
                    )
                }
                None => None,
            },
        };
        Ok(RpgReader {
            dir: dir.to_path_buf(),
            events_path,
            file,
            buf: vec![0; 1 << 20],
            pos: 0,
            filled: 0,
            eof: false,
            line: 0,
            prev_t: None,
            chunk: DEFAULT_CHUNK,
            check_order: true,
            resolution,
            frames,
        })
    }

    /// Sets the number of events per chunk (at least 1).
    pub fn with_chunk_size(mut self, n: usize) -> Self {
        self.chunk = n.max(1);
        self
    }

    /// Accepts decreasing timestamps (for loads that sort afterwards).
    pub fn allow_unordered(mut self) -> Self {
        self.check_order = false;
        self
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Frame timestamps and image paths from `images.txt`, without decoding the images.
    pub fn frame_list(&self) -> &[(i64, PathBuf)] {
        &self.frames
    }

    /// Decodes frame `i` of `images.txt`.
    pub fn load_frame(&self, i: usize) -> Result<Frame> {
        let (t, path) = self.frames.get(i).ok_or_else(|| {
            Error::InvalidArgument(format!("frame {i} of {} frames", self.frames.len()))
        })?;
        load_gray_png(path, *t)
    }

    /// Decodes every frame.
    pub fn load_frames(&self) -> Result<Vec<Frame>> {
        (0..self.frames.len()).map(|i| self.load_frame(i)).collect()
    }

    /// Reads `imu.txt`, or an empty list when the file is absent.
    pub fn load_imu(&self) -> Result<Vec<ImuSample>> {
        read_imu(&self.dir.join("imu.txt"))
    }

    /// Reads `calib.txt` (`fx fy cx cy k1 k2 p1 p2 k3`), when present.
    pub fn load_calibration(&self) -> Result<Option<Vec<f64>>> {
        let path = self.dir.join("calib.txt");
        if !path.exists() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
        let vals: std::result::Result<Vec<f64>, _> =
            text.split_whitespace().map(str::parse).collect();
        match vals {
            Ok(v) if v.len() >= 4 && v.iter().all(|x| x.is_finite()) => Ok(Some(v)),
            _ => Err(Error::parse(
                &path,
                Location::Line(1),
                "expected at least 4 finite numbers fx fy cx cy [k1 k2 p1 p2 k3]",
            )),
        }
    }

    /// Refills the buffer, keeping the unparsed tail. Returns false at end of file.
    fn refill(&mut self) -> Result<bool> {
        if self.eof {
            return Ok(false);
        }
        self.buf.copy_within(self.pos..self.filled, 0);
        self.filled -= self.pos;
        self.pos = 0;
        if self.filled == self.buf.len() {
            // A single line longer than the buffer: grow.
            self.buf.resize(self.buf.len() * 2, 0);
        }
        let n = self
            .file
            .read(&mut self.buf[self.filled..])
            .map_err(|e| Error::io(&self.events_path, e))?;
        if n == 0 {
            self.eof = true;
        }
        self.filled += n;
        Ok(n > 0)
    }

    fn parse_line(&self, line: &[u8]) -> Result<Option<(i64, u16, u16, bool)>> {
        let at = Location::Line(self.line);
        let bad = |reason: &str| Error::parse(&self.events_path, at, reason.to_string());
        let mut s = &line[skip_blanks(line)..];
        if s.is_empty() || s[0] == b'#' || s == b"\r" {
            return Ok(None);
        }
        let (t, n) = parse_seconds_us(s).ok_or_else(|| {
            bad("timestamp is not a decimal number of seconds within +-2^60 us (MAX_TIME_US)")
        })?;
        s = &s[n..];
        let field = |s: &mut &[u8], what: &str| -> Result<i64> {
            let k = skip_blanks(s);
            if k == 0 {
                return Err(bad(&format!("expected blank before {what}")));
            }
            *s = &s[k..];
            let (v, n) = parse_int(s).ok_or_else(|| bad(&format!("{what} is not an integer")))?;
            *s = &s[n..];
            Ok(v)
        };
        let x = field(&mut s, "x")?;
        let y = field(&mut s, "y")?;
        let p = field(&mut s, "polarity")?;
        let rest = &s[skip_blanks(s)..];
        if !(rest.is_empty() || rest == b"\r") {
            return Err(bad("unexpected text after polarity"));
        }
        let on = match p {
            1 => true,
            0 | -1 => false,
            _ => return Err(bad("polarity must be 0/1 or -1/+1")),
        };
        let (w, h) = self
            .resolution
            .map_or((u16::MAX as i64 + 1, u16::MAX as i64 + 1), |r| {
                (r.width as i64, r.height as i64)
            });
        if x < 0 || y < 0 || x >= w || y >= h {
            return Err(Error::OutOfBounds {
                path: self.events_path.clone(),
                at,
                x,
                y,
                width: self.resolution.map_or(u16::MAX, |r| r.width),
                height: self.resolution.map_or(u16::MAX, |r| r.height),
            });
        }
        if let Some(prev) = self.prev_t
            && self.check_order
            && t < prev
        {
            return Err(Error::Unordered {
                path: self.events_path.clone(),
                at,
                prev,
                t,
            });
        }
        Ok(Some((t, x as u16, y as u16, on)))
    }
}

impl EventSource for RpgReader {
    fn resolution(&self) -> Option<Resolution> {
        self.resolution
    }

    fn read_chunk(&mut self, out: &mut EventBuffer) -> Result<usize> {
        out.clear();
        while out.len() < self.chunk {
            let avail = &self.buf[self.pos..self.filled];
            let line_end = match avail.iter().position(|&c| c == b'\n') {
                Some(k) => k,
                None if self.eof => {
                    if avail.is_empty() {
                        break;
                    }
                    avail.len()
                }
                None => {
                    self.refill()?;
                    continue;
                }
            };
            self.line += 1;
            let start = self.pos;
            let parsed = self.parse_line(&self.buf[start..start + line_end])?;
            self.pos = (start + line_end + 1).min(self.filled);
            if let Some((t, x, y, on)) = parsed {
                out.t.push(t);
                out.x.push(x);
                out.y.push(y);
                out.on.push(on);
                self.prev_t = Some(t);
            }
        }
        Ok(out.len())
    }
}

fn read_lines(path: &Path) -> Result<Vec<(u64, String)>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    Ok(text
        .lines()
        .enumerate()
        .map(|(i, l)| (i as u64 + 1, l.trim().to_string()))
        .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'))
        .collect())
}

fn read_image_list(dir: &Path) -> Result<Vec<(i64, PathBuf)>> {
    let path = dir.join("images.txt");
    if !path.exists() {
        return Ok(Vec::new());
    }
    let mut out: Vec<(i64, PathBuf)> = Vec::new();
    for (n, l) in read_lines(&path)? {
        let mut it = l.split_whitespace();
        let t = it
            .next()
            .and_then(|s| parse_seconds_us(s.as_bytes()).filter(|v| v.1 == s.len()))
            .ok_or_else(|| {
                Error::parse(
                    &path,
                    Location::Line(n),
                    "timestamp is not a decimal number of seconds within +-2^60 us (MAX_TIME_US)",
                )
            })?
            .0;
        let p = it
            .next()
            .ok_or_else(|| Error::parse(&path, Location::Line(n), "missing image path"))?;
        if let Some((prev, _)) = out.last()
            && t < *prev
        {
            return Err(Error::Unordered {
                path: path.clone(),
                at: Location::Line(n),
                prev: *prev,
                t,
            });
        }
        out.push((t, dir.join(p)));
    }
    Ok(out)
}

fn read_imu(path: &Path) -> Result<Vec<ImuSample>> {
    if !path.exists() {
        return Ok(Vec::new());
    }
    let mut out: Vec<ImuSample> = Vec::new();
    for (n, l) in read_lines(path)? {
        let at = Location::Line(n);
        let mut it = l.split_whitespace();
        let t = it
            .next()
            .and_then(|s| parse_seconds_us(s.as_bytes()).filter(|v| v.1 == s.len()))
            .ok_or_else(|| {
                Error::parse(
                    path,
                    at,
                    "timestamp is not a decimal number of seconds within +-2^60 us (MAX_TIME_US)",
                )
            })?
            .0;
        let mut v = [0f32; 6];
        for (k, slot) in v.iter_mut().enumerate() {
            let s = it.next().ok_or_else(|| {
                Error::parse(path, at, format!("expected 7 columns, found {}", k + 1))
            })?;
            *slot = s
                .parse::<f32>()
                .map_err(|_| Error::parse(path, at, format!("column {} is not a number", k + 2)))?;
            if !slot.is_finite() {
                return Err(Error::NonFinite {
                    path: path.to_path_buf(),
                    at,
                    what: "IMU value",
                });
            }
        }
        if let Some(prev) = out.last()
            && t < prev.t
        {
            return Err(Error::Unordered {
                path: path.to_path_buf(),
                at,
                prev: prev.t,
                t,
            });
        }
        out.push(ImuSample {
            t,
            accel: [v[0], v[1], v[2]],
            gyro: [v[3], v[4], v[5]],
        });
    }
    Ok(out)
}

/// Decodes an 8-bit gray PNG (colour images are converted to luma).
pub fn load_gray_png(path: &Path, t: i64) -> Result<Frame> {
    let img = image::open(path)
        .map_err(|e| Error::Image {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?
        .into_luma8();
    let (w, h) = img.dimensions();
    let image = Array2::from_shape_vec((h as usize, w as usize), img.into_raw())
        .map_err(|e| Error::InvalidArgument(e.to_string()))?;
    Ok(Frame {
        t,
        exposure: None,
        image,
    })
}

/// Writes an RPG-layout directory atomically (built in a temporary sibling, then renamed);
/// a non-empty `dir` is refused unless `overwrite` replaces it ([`AtomicDir`]).
pub fn write_rpg(
    dir: &Path,
    events: &EventBuffer,
    frames: &[Frame],
    imu: &[ImuSample],
    overwrite: Overwrite,
) -> Result<()> {
    let tmp = AtomicDir::create(dir, overwrite)?;
    let root = tmp.path().to_path_buf();
    write_file(&root.join("events.txt"), |w| {
        let mut line = Vec::with_capacity(48);
        for e in events.iter() {
            line.clear();
            write!(
                line,
                "{} {} {} {}",
                format_seconds(e.t),
                e.x,
                e.y,
                u8::from(e.polarity.is_on())
            )?;
            line.push(b'\n');
            w.write_all(&line)?;
        }
        Ok(())
    })?;
    if !frames.is_empty() {
        let img_dir = root.join("images");
        std::fs::create_dir_all(&img_dir).map_err(|e| Error::io(&img_dir, e))?;
        let mut list = String::new();
        for (i, f) in frames.iter().enumerate() {
            let name = format!("images/frame_{i:08}.png");
            crate::png::save_gray8(&root.join(&name), &f.image)?;
            list.push_str(&format!("{} {name}\n", format_seconds(f.t)));
        }
        write_file(&root.join("images.txt"), |w| w.write_all(list.as_bytes()))?;
    }
    if !imu.is_empty() {
        write_file(&root.join("imu.txt"), |w| {
            for s in imu {
                writeln!(
                    w,
                    "{} {} {} {} {} {} {}",
                    format_seconds(s.t),
                    s.accel[0],
                    s.accel[1],
                    s.accel[2],
                    s.gyro[0],
                    s.gyro[1],
                    s.gyro[2]
                )?;
            }
            Ok(())
        })?;
    }
    tmp.commit()
}
