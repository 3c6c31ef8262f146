//! A whole recording (events, frames, IMU, optional ground-truth flow), format detection,
//! and a streaming summary for `spikeflow info`.

use crate::aedat::{AedatReader, Packet};
use crate::buffer::{EventBuffer, EventSource, TimeOrder};
use crate::error::{Error, Location, Result};
use crate::gt_npz::{GtOptions, read_gt_npz};
use crate::rpg::RpgReader;
use crate::types::{FlowField, Frame, ImuSample, Resolution};
use std::io::Read;
use std::path::{Path, PathBuf};

/// File formats the readers know.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// RPG Event Camera Dataset directory (`events.txt`, `images.txt`, ...).
    Rpg,
    /// iniVation AEDAT 4 file.
    Aedat4,
    /// MVSEC `<seq>_data.hdf5` (feature `hdf5`).
    Mvsec,
    /// A whole recording in one `.npz` ([`crate::npz_rec`]).
    Npz,
    /// Prophesee RAW, EVT 2.0 or EVT 3.0 words ([`crate::prophesee`]).
    Raw,
    /// Prophesee DAT ([`crate::prophesee`]).
    Dat,
}

impl std::fmt::Display for Format {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Format::Rpg => "RPG text directory",
            Format::Aedat4 => "AEDAT 4",
            Format::Mvsec => "MVSEC HDF5",
            Format::Npz => "npz recording",
            Format::Raw => "Prophesee RAW",
            Format::Dat => "Prophesee DAT",
        })
    }
}

/// Detects the format of `path` from its content (a directory with `events.txt`, the
/// AEDAT 4 magic line, or the HDF5 signature).
pub fn detect(path: &Path) -> Result<Format> {
    if path.is_dir() {
        if path.join("events.txt").is_file() {
            return Ok(Format::Rpg);
        }
        return Err(Error::Unsupported {
            path: path.to_path_buf(),
            reason: "a directory without events.txt (expected the RPG layout)".into(),
        });
    }
    let mut head = [0u8; 14];
    let mut f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let n = f.read(&mut head).map_err(|e| Error::io(path, e))?;
    if head[..n].starts_with(b"#!AER-DAT4") {
        return Ok(Format::Aedat4);
    }
    if head[..n].starts_with(b"\x89HDF\r\n\x1a\n") {
        return Ok(Format::Mvsec);
    }
    if head[..n].starts_with(b"PK\x03\x04") && crate::npz_rec::is_npz_recording(path) {
        return Ok(Format::Npz);
    }
    if head[..n].starts_with(b"%") {
        let (_, text) = crate::prophesee::read_head(path)?;
        let h = crate::prophesee::parse_header(path, &text)?;
        if h.encoding.is_some() {
            return Ok(Format::Raw);
        }
        if path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("dat"))
        {
            return Ok(Format::Dat);
        }
        return Err(Error::Unsupported {
            path: path.to_path_buf(),
            reason:
                "a `%` header naming no encoding (`% evt 2.0` / `% evt 3.0`), and not a .dat file"
                    .into(),
        });
    }
    if head[..n].starts_with(b"#!AER-DAT") {
        return Err(Error::Unsupported {
            path: path.to_path_buf(),
            reason: "AEDAT 2/3 files are not supported; convert to AEDAT 4".into(),
        });
    }
    Err(Error::Unsupported {
        path: path.to_path_buf(),
        reason: "unknown format (expected an RPG directory, AEDAT 4, Prophesee RAW or DAT, an npz recording or MVSEC HDF5)".into(),
    })
}

/// Options of [`Recording::open_with`].
#[derive(Debug, Clone, Default)]
pub struct OpenOptions {
    pub order: TimeOrder,
    /// Sensor size for formats that do not store it (RPG without images).
    pub resolution: Option<Resolution>,
    pub gt: GtOptions,
}

/// Everything a recording holds, in memory.
#[derive(Debug, Clone)]
pub struct Recording {
    pub path: PathBuf,
    pub format: Format,
    pub resolution: Resolution,
    pub events: EventBuffer,
    pub frames: Vec<Frame>,
    pub imu: Vec<ImuSample>,
    /// Ground-truth flow, empty when the recording has none.
    pub flow: Vec<FlowField>,
}

/// The ground-truth file beside a recording, if any: `flow_gt.npz` in an RPG directory or
/// beside an AEDAT 4 file; `<seq>_gt.hdf5` or `<seq>_gt_flow_dist.npz` beside an MVSEC
/// `<seq>_data.hdf5`.
pub fn ground_truth_path(path: &Path, format: Format) -> Option<PathBuf> {
    match format {
        Format::Rpg => Some(path.join("flow_gt.npz")).filter(|p| p.is_file()),
        Format::Aedat4 | Format::Npz | Format::Raw | Format::Dat => {
            Some(path.with_file_name("flow_gt.npz")).filter(|p| p.is_file() && p != path)
        }
        Format::Mvsec => {
            let name = path.file_name()?.to_str()?;
            let seq = name.strip_suffix("_data.hdf5")?;
            [format!("{seq}_gt.hdf5"), format!("{seq}_gt_flow_dist.npz")]
                .into_iter()
                .map(|n| path.with_file_name(n))
                .find(|p| p.is_file())
        }
    }
}

/// Reads a ground-truth flow file: `.npz` (MVSEC's `*_gt_flow_dist.npz`, or the
/// `flow_gt.npz` the simulator writes), otherwise MVSEC's `_gt.hdf5` (feature `hdf5`).
pub fn read_ground_truth(path: &Path, opts: GtOptions) -> Result<Vec<FlowField>> {
    read_gt(path, opts)
}

fn read_gt(path: &Path, opts: GtOptions) -> Result<Vec<FlowField>> {
    if path.extension().is_some_and(|e| e == "npz") {
        return read_gt_npz(path, opts);
    }
    if !path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("hdf5") || e.eq_ignore_ascii_case("h5"))
    {
        return Err(Error::Unsupported {
            path: path.to_path_buf(),
            reason: "a ground-truth flow file is an .npz (flow_gt.npz, *_gt_flow_dist.npz) \
                     or MVSEC's _gt.hdf5"
                .into(),
        });
    }
    #[cfg(feature = "hdf5")]
    {
        crate::mvsec::read_gt_hdf5(path, crate::mvsec::Camera::Left, opts)
    }
    #[cfg(not(feature = "hdf5"))]
    {
        Err(no_hdf5(path))
    }
}

#[cfg(not(feature = "hdf5"))]
fn no_hdf5(path: &Path) -> Error {
    Error::Unsupported {
        path: path.to_path_buf(),
        reason: "MVSEC HDF5 needs spikeflow built with the `hdf5` feature".into(),
    }
}

fn resolution_or_extent(
    path: &Path,
    r: Option<Resolution>,
    ev: &EventBuffer,
) -> Result<Resolution> {
    if let Some(r) = r {
        return Ok(r);
    }
    let s = ev.as_slice();
    match (s.x.iter().max(), s.y.iter().max()) {
        (Some(&x), Some(&y)) => {
            Resolution::checked(u64::from(x) + 1, u64::from(y) + 1).ok_or_else(|| Error::Missing {
                path: path.to_path_buf(),
                what: format!(
                    "the sensor size: events reach ({x}, {y}), beyond a {0} x {0} sensor, and no \
                     images give it (pass a resolution)",
                    Resolution::MAX_SIDE
                ),
            })
        }
        _ => Err(Error::Missing {
            path: path.to_path_buf(),
            what: "the sensor size (no images, no events; pass a resolution)".into(),
        }),
    }
}

/// `a` with its columns in reverse order (a left-right mirror image).
fn flip_columns<T: Clone>(a: &ndarray::Array2<T>) -> ndarray::Array2<T> {
    a.slice(ndarray::s![.., ..;-1]).to_owned()
}

impl Recording {
    /// The recording seen in a mirror, left and right swapped: each event's `x` becomes
    /// `width - 1 - x`, every frame and flow field is flipped column-wise and the flow's
    /// horizontal component changes sign; the IMU turns with it, its axes taken as the
    /// camera's (a reflection of the x axis negates `accel[0]`, `gyro[1]` and `gyro[2]`).
    /// The scene it shows is as physical as the original, so a network that reads motion
    /// from the events scores about as well on it, and one that has learnt the prevailing
    /// motion of its training worlds does not. An event outside the sensor is an error
    /// naming its index.
    pub fn mirrored(&self) -> Result<Self> {
        let w = self.resolution.width;
        let mut events = self.events.clone();
        for (i, x) in events.x.iter_mut().enumerate() {
            *x = w
                .checked_sub(1)
                .and_then(|m| m.checked_sub(*x))
                .ok_or_else(|| Error::OutOfBounds {
                    path: self.path.clone(),
                    at: crate::error::Location::Event(i as u64),
                    x: i64::from(*x),
                    y: i64::from(self.events.y[i]),
                    width: w,
                    height: self.resolution.height,
                })?;
        }
        let frames = self
            .frames
            .iter()
            .map(|f| Frame {
                image: flip_columns(&f.image),
                ..f.clone()
            })
            .collect();
        let flow = self
            .flow
            .iter()
            .map(|g| FlowField {
                t0: g.t0,
                t1: g.t1,
                u: -flip_columns(&g.u),
                v: flip_columns(&g.v),
            })
            .collect();
        let imu = self
            .imu
            .iter()
            .map(|m| ImuSample {
                t: m.t,
                accel: [-m.accel[0], m.accel[1], m.accel[2]],
                gyro: [m.gyro[0], -m.gyro[1], -m.gyro[2]],
            })
            .collect();
        Ok(Recording {
            path: self.path.clone(),
            format: self.format,
            resolution: self.resolution,
            events,
            frames,
            imu,
            flow,
        })
    }

    /// Loads a recording with the default options (decreasing timestamps are an error).
    pub fn open(path: &Path) -> Result<Self> {
        Self::open_with(path, &OpenOptions::default())
    }

    /// Loads a recording into memory. For files larger than memory use the streaming
    /// readers ([`RpgReader`], [`AedatReader`], `MvsecReader`) directly.
    pub fn open_with(path: &Path, opts: &OpenOptions) -> Result<Self> {
        let format = detect(path)?;
        let sort = opts.order == TimeOrder::Sort;
        let (resolution, mut events, frames, imu) = match format {
            Format::Rpg => {
                let mut r = RpgReader::open(path, opts.resolution)?;
                if sort {
                    r = r.allow_unordered();
                }
                let ev = r.read_all()?;
                let res = resolution_or_extent(path, r.resolution(), &ev)?;
                (res, ev, r.load_frames()?, r.load_imu()?)
            }
            Format::Aedat4 => {
                let mut r = AedatReader::open(path)?;
                if sort {
                    r = r.allow_unordered();
                }
                let (mut ev, mut frames, mut imu) = (EventBuffer::new(), Vec::new(), Vec::new());
                while let Some(p) = r.next_packet()? {
                    match p {
                        Packet::Events(b) => ev.extend_from_slice(b.as_slice()),
                        Packet::Frame(f) => frames.push(f),
                        Packet::Imu(s) => imu.extend(s),
                        Packet::Skipped { .. } => {}
                    }
                }
                let res = resolution_or_extent(path, opts.resolution.or(r.resolution()), &ev)?;
                (res, ev, frames, imu)
            }
            Format::Npz => {
                let r = crate::npz_rec::read_npz_recording_with(path, !sort)?;
                (r.resolution, r.events, r.frames, r.imu)
            }
            Format::Raw | Format::Dat => {
                let mut r = prophesee_source(path, format, opts.resolution)?;
                let ev = r.read_all()?;
                if !sort {
                    ev.check_order(path)?;
                }
                let res = resolution_or_extent(path, r.resolution(), &ev)?;
                (res, ev, Vec::new(), Vec::new())
            }
            #[cfg(feature = "hdf5")]
            Format::Mvsec => {
                let mut r = crate::mvsec::MvsecReader::open(path, crate::mvsec::Camera::Left)?;
                if sort {
                    r = r.allow_unordered();
                }
                let ev = r.read_all()?;
                let res = r.resolution().unwrap_or(Resolution::DAVIS346);
                (res, ev, r.load_frames()?, r.load_imu()?)
            }
            #[cfg(not(feature = "hdf5"))]
            Format::Mvsec => return Err(no_hdf5(path)),
        };
        if sort {
            events.sort_by_time();
        }
        let (frames, imu) = check_frames_and_imu(path, resolution, frames, imu, sort)?;
        // MVSEC's reader rule (GT frame 0 replaced by frame 1) is for MVSEC's files only.
        let gt_opts = if format == Format::Mvsec {
            opts.gt
        } else {
            GtOptions {
                replace_first: false,
            }
        };
        let flow = match ground_truth_path(path, format) {
            Some(p) => read_gt(&p, gt_opts)?,
            None => Vec::new(),
        };
        Ok(Recording {
            path: path.to_path_buf(),
            format,
            resolution,
            events,
            frames,
            imu,
            flow,
        })
    }
}

/// The checks every format's frames and IMU samples pass alike, so that what one reader
/// accepts another's writer can write and read back: frames of the sensor's size, frame
/// and IMU times in order (sorted instead under `TimeOrder::Sort`), finite IMU values.
/// (Each reader bounds its own times by [`crate::MAX_TIME_US`], naming the place.)
fn check_frames_and_imu(
    path: &Path,
    res: Resolution,
    mut frames: Vec<Frame>,
    mut imu: Vec<ImuSample>,
    sort: bool,
) -> Result<(Vec<Frame>, Vec<ImuSample>)> {
    if let Some((i, f)) = frames
        .iter()
        .enumerate()
        .find(|(_, f)| f.resolution() != res)
    {
        let (h, w) = f.image.dim();
        return Err(Error::Shape {
            path: path.to_path_buf(),
            dataset: format!("frame {i}"),
            expected: format!("{} x {} like the sensor", res.width, res.height),
            got: vec![h, w],
        });
    }
    if let Some(i) = imu
        .iter()
        .position(|s| !s.accel.iter().chain(&s.gyro).all(|v| v.is_finite()))
    {
        return Err(Error::NonFinite {
            path: path.to_path_buf(),
            at: Location::Row(i as u64),
            what: "IMU value",
        });
    }
    if sort {
        frames.sort_by_key(|f| f.t);
        imu.sort_by_key(|s| s.t);
    }
    let ft: Vec<i64> = frames.iter().map(|f| f.t).collect();
    let it: Vec<i64> = imu.iter().map(|s| s.t).collect();
    for times in [&ft, &it] {
        if let Some(i) = times.windows(2).position(|w| w[1] < w[0]) {
            return Err(Error::Unordered {
                path: path.to_path_buf(),
                at: Location::Row(i as u64 + 1),
                prev: times[i],
                t: times[i + 1],
            });
        }
    }
    Ok((frames, imu))
}

/// A summary of a recording, computed in one streaming pass over its events.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordingInfo {
    pub format: Format,
    pub resolution: Option<Resolution>,
    pub n_events: u64,
    pub n_on: u64,
    /// First and last event timestamps (µs).
    pub event_span: Option<(i64, i64)>,
    pub frame_times: Vec<i64>,
    pub n_imu: usize,
    /// Ground-truth flow file, when one is beside the recording.
    pub ground_truth: Option<PathBuf>,
    /// The events' largest x and y plus 1: the smallest sensor that holds them.
    pub extent: Option<Resolution>,
}

impl RecordingInfo {
    /// Event time span in seconds.
    pub fn duration_s(&self) -> f64 {
        self.event_span.map_or(0.0, |(a, b)| (b - a) as f64 * 1e-6)
    }
    pub fn event_rate(&self) -> f64 {
        let d = self.duration_s();
        if d > 0.0 {
            self.n_events as f64 / d
        } else {
            0.0
        }
    }
    pub fn on_share(&self) -> f64 {
        if self.n_events > 0 {
            self.n_on as f64 / self.n_events as f64
        } else {
            0.0
        }
    }
    /// Mean frame rate over the frames' span.
    pub fn frame_rate(&self) -> f64 {
        match (self.frame_times.first(), self.frame_times.last()) {
            (Some(a), Some(b)) if b > a => {
                (self.frame_times.len() - 1) as f64 / ((b - a) as f64 * 1e-6)
            }
            _ => 0.0,
        }
    }
}

impl std::fmt::Display for RecordingInfo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let res = match (self.resolution, self.extent) {
            (Some(r), _) => r.to_string(),
            (None, Some(e)) => format!(
                "not stored; at least {e}, the events' largest coordinates + 1 (give --resolution WxH if the sensor is larger)"
            ),
            (None, None) => "unknown (no images, no events)".to_string(),
        };
        writeln!(f, "format        {}", self.format)?;
        writeln!(f, "resolution    {res}")?;
        writeln!(f, "duration      {:.6} s", self.duration_s())?;
        writeln!(f, "events        {}", self.n_events)?;
        writeln!(f, "event rate    {:.0} events/s", self.event_rate())?;
        writeln!(
            f,
            "ON / OFF      {:.1} % / {:.1} %",
            100.0 * self.on_share(),
            100.0 * (1.0 - self.on_share())
        )?;
        writeln!(
            f,
            "frames        {} ({:.2} Hz)",
            self.frame_times.len(),
            self.frame_rate()
        )?;
        writeln!(f, "IMU samples   {}", self.n_imu)?;
        match &self.ground_truth {
            Some(p) => write!(f, "ground truth  yes ({})", p.display()),
            None => write!(f, "ground truth  no"),
        }
    }
}

impl RecordingInfo {
    fn add_events(&mut self, s: crate::EventSlice<'_>) {
        if let (Some(&x), Some(&y)) = (s.x.iter().max(), s.y.iter().max()) {
            let (w0, h0) = self.extent.map_or((0, 0), |e| (e.width, e.height));
            let (w, h) = (w0.max(x.saturating_add(1)), h0.max(y.saturating_add(1)));
            self.extent = Some(Resolution::new(w, h));
        }
        self.n_events += s.len() as u64;
        self.n_on += s.count_on() as u64;
        if let Some((a, b)) = s.time_span() {
            self.event_span = Some(self.event_span.map_or((a, b), |(a0, _)| (a0, b)));
        }
    }
}

fn count_stream(src: &mut dyn EventSource, info: &mut RecordingInfo) -> Result<()> {
    let mut buf = EventBuffer::new();
    while src.read_chunk(&mut buf)? > 0 {
        info.add_events(buf.as_slice());
    }
    Ok(())
}

/// The streaming reader of a Prophesee file.
fn prophesee_source(
    path: &Path,
    format: Format,
    resolution: Option<Resolution>,
) -> Result<Box<dyn EventSource>> {
    Ok(match format {
        Format::Raw => Box::new(crate::prophesee::RawReader::open(path)?),
        _ => Box::new(crate::prophesee::DatReader::open(path, resolution)?),
    })
}

/// A streaming reader of the events of any supported recording, in time order (a
/// decreasing timestamp is an error naming the file), in bounded memory; frames and IMU
/// are skipped. `resolution` is the sensor size for formats that may store none (RPG
/// folders without images, DAT). An `.npz` recording cannot be streamed and is loaded
/// whole.
pub fn open_events(path: &Path, resolution: Option<Resolution>) -> Result<Box<dyn EventSource>> {
    let format = detect(path)?;
    Ok(match format {
        Format::Rpg => Box::new(RpgReader::open(path, resolution)?),
        Format::Aedat4 => Box::new(AedatReader::open(path)?),
        Format::Raw | Format::Dat => prophesee_source(path, format, resolution)?,
        Format::Npz => {
            let r = crate::npz_rec::read_npz_recording_with(path, true)?;
            Box::new(Loaded {
                resolution: r.resolution,
                events: r.events,
                pos: 0,
            })
        }
        #[cfg(feature = "hdf5")]
        Format::Mvsec => Box::new(crate::mvsec::MvsecReader::open(
            path,
            crate::mvsec::Camera::Left,
        )?),
        #[cfg(not(feature = "hdf5"))]
        Format::Mvsec => return Err(no_hdf5(path)),
    })
}

/// Events already in memory, handed out in chunks as a streaming reader would.
struct Loaded {
    resolution: Resolution,
    events: EventBuffer,
    pos: usize,
}

impl EventSource for Loaded {
    fn resolution(&self) -> Option<Resolution> {
        Some(self.resolution)
    }

    fn read_chunk(&mut self, buf: &mut EventBuffer) -> Result<usize> {
        buf.clear();
        let end = (self.pos + crate::DEFAULT_CHUNK).min(self.events.len());
        if let Some(s) = self.events.get_range(self.pos..end) {
            buf.extend_from_slice(s);
        }
        self.pos = end;
        Ok(buf.len())
    }
}

/// Summarises a recording in one streaming pass (bounded memory).
pub fn inspect(path: &Path) -> Result<RecordingInfo> {
    let format = detect(path)?;
    let mut info = RecordingInfo {
        format,
        resolution: None,
        n_events: 0,
        n_on: 0,
        event_span: None,
        frame_times: Vec::new(),
        n_imu: 0,
        ground_truth: ground_truth_path(path, format),
        extent: None,
    };
    match format {
        Format::Rpg => {
            let mut r = RpgReader::open(path, None)?;
            info.resolution = r.resolution();
            info.frame_times = r.frame_list().iter().map(|f| f.0).collect();
            info.n_imu = r.load_imu()?.len();
            count_stream(&mut r, &mut info)?;
        }
        Format::Aedat4 => {
            let mut r = AedatReader::open(path)?;
            info.resolution = r.resolution();
            while let Some(p) = r.next_packet()? {
                match p {
                    Packet::Events(b) => info.add_events(b.as_slice()),
                    Packet::Frame(f) => info.frame_times.push(f.t),
                    Packet::Imu(s) => info.n_imu += s.len(),
                    Packet::Skipped { .. } => {}
                }
            }
        }
        Format::Raw | Format::Dat => {
            let mut r = prophesee_source(path, format, None)?;
            info.resolution = r.resolution();
            count_stream(r.as_mut(), &mut info)?;
        }
        Format::Npz => {
            let r = crate::npz_rec::read_npz_recording(path)?;
            info.resolution = Some(r.resolution);
            info.frame_times = r.frames.iter().map(|f| f.t).collect();
            info.n_imu = r.imu.len();
            info.add_events(r.events.as_slice());
        }
        #[cfg(feature = "hdf5")]
        Format::Mvsec => {
            let mut r = crate::mvsec::MvsecReader::open(path, crate::mvsec::Camera::Left)?;
            info.resolution = r.resolution();
            info.frame_times = r.frame_timestamps()?;
            info.n_imu = r.load_imu()?.len();
            count_stream(&mut r, &mut info)?;
        }
        #[cfg(not(feature = "hdf5"))]
        Format::Mvsec => return Err(no_hdf5(path)),
    }
    Ok(info)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    fn tiny() -> Recording {
        let events = EventBuffer::from_arrays(
            vec![10, 20, 30],
            vec![0, 1, 2],
            vec![0, 1, 1],
            vec![true, false, true],
        )
        .unwrap();
        Recording {
            path: PathBuf::from("tiny"),
            format: Format::Rpg,
            resolution: Resolution {
                width: 3,
                height: 2,
            },
            events,
            frames: vec![Frame {
                t: 0,
                exposure: None,
                image: array![[1u8, 2, 3], [4, 5, 6]],
            }],
            imu: vec![ImuSample {
                t: 5,
                accel: [1.0, 2.0, 3.0],
                gyro: [4.0, 5.0, 6.0],
            }],
            flow: vec![FlowField {
                t0: 0,
                t1: 40,
                u: array![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]],
                v: array![[0.5, 0.0, -0.5], [1.0, 0.0, -1.0]],
            }],
        }
    }

    #[test]
    fn a_mirror_swaps_left_and_right_and_the_horizontal_motion() {
        let r = tiny();
        let m = r.mirrored().unwrap();
        assert_eq!(m.events.x, vec![2, 1, 0]);
        assert_eq!(
            (m.events.t.clone(), m.events.y.clone()),
            (r.events.t.clone(), r.events.y.clone())
        );
        assert_eq!(m.frames[0].image, array![[3u8, 2, 1], [6, 5, 4]]);
        assert_eq!(m.flow[0].u, array![[-3.0, -2.0, -1.0], [-6.0, -5.0, -4.0]]);
        assert_eq!(m.flow[0].v, array![[-0.5, 0.0, 0.5], [-1.0, 0.0, 1.0]]);
        assert_eq!(m.imu[0].accel, [-1.0, 2.0, 3.0]);
        assert_eq!(m.imu[0].gyro, [4.0, -5.0, -6.0]);
        let back = m.mirrored().unwrap();
        assert_eq!(back.events, r.events);
        assert_eq!(back.frames, r.frames);
        assert_eq!(back.flow, r.flow);
        assert_eq!(back.imu, r.imu);
    }

    #[test]
    fn an_event_outside_the_sensor_is_an_error_that_names_it() {
        let mut r = tiny();
        r.events.x[1] = 3;
        let e = r.mirrored().unwrap_err().to_string();
        assert!(e.contains("event 1") && e.contains("(3, 1)"), "{e}");
    }
}
