//! MVSEC HDF5 files (feature `hdf5`), in the layout of the published dataset:
//!
//! - data file `<seq>_data.hdf5`, group `davis/left` (or `davis/right`): `events` (N, 4)
//!   float64 columns `x, y, t, p` (t absolute seconds, p ±1); `image_raw` (M, 260, 346)
//!   uint8; `image_raw_ts` (M,) float64 seconds; `image_raw_event_inds` (M,) int64, the
//!   index of the last event before each image; `imu` (K, 6) float64 and `imu_ts` (K,);
//! - ground-truth file `<seq>_gt.hdf5`: `davis/left/flow_dist` (G, 2, 260, 346) and
//!   `davis/left/flow_dist_ts` (G,), displacements in pixels over one GT interval.
//!
//! Events are read by hyperslab, a chunk of rows at a time.

use crate::atomic::file_temp;
use crate::buffer::{DEFAULT_CHUNK, EventBuffer, EventSource};
use crate::error::{Error, Location, Result};
use crate::gt_npz::{GtOptions, flows_from_arrays, flows_to_arrays};
use crate::types::{FlowField, Frame, ImuSample, Resolution};
/// The HDF5 crate, re-exported so tests and tools can write files in odd layouts.
pub use hdf5_metno as hdf5;
use ndarray::{Array1, Array2, Array3, Array4, s};
use std::path::{Path, PathBuf};

/// Which DAVIS of the stereo rig.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Camera {
    #[default]
    Left,
    Right,
}

impl Camera {
    fn group(self) -> &'static str {
        match self {
            Camera::Left => "davis/left",
            Camera::Right => "davis/right",
        }
    }
}

fn h5(path: &Path) -> impl Fn(hdf5::Error) -> Error + '_ {
    move |e| Error::Hdf5 {
        path: path.to_path_buf(),
        reason: e.to_string(),
    }
}

fn dataset(file: &hdf5::File, path: &Path, name: &str) -> Result<hdf5::Dataset> {
    file.dataset(name).map_err(|_| Error::Missing {
        path: path.to_path_buf(),
        what: format!("dataset {name}"),
    })
}

fn expect_shape(path: &Path, name: &str, got: &[usize], ok: bool, expected: &str) -> Result<()> {
    if ok {
        Ok(())
    } else {
        Err(Error::Shape {
            path: path.to_path_buf(),
            dataset: name.to_string(),
            expected: expected.to_string(),
            got: got.to_vec(),
        })
    }
}

/// Rounds to the nearest integer (halves away from zero) with plain conversions: `f64::round`
/// is a libm call on the baseline x86-64 target, and this sits in the per-event loop.
#[inline]
fn round_i64(v: f64) -> i64 {
    let r = v as i64;
    let d = v - r as f64;
    r + i64::from(d >= 0.5) - i64::from(d <= -0.5)
}

fn seconds_to_us(path: &Path, row: usize, t: f64, what: &'static str) -> Result<i64> {
    if !t.is_finite() {
        return Err(Error::NonFinite {
            path: path.to_path_buf(),
            at: Location::Row(row as u64),
            what,
        });
    }
    let us = t * 1e6;
    if us.is_nan() || us.abs() > crate::MAX_TIME_US as f64 {
        return Err(Error::TimeOutOfRange {
            path: path.to_path_buf(),
            at: Location::Row(row as u64),
            what,
            t: us as i64,
        });
    }
    Ok(round_i64(us))
}

/// Streaming reader of an MVSEC data file.
#[derive(Debug)]
pub struct MvsecReader {
    path: PathBuf,
    file: hdf5::File,
    camera: Camera,
    events: hdf5::Dataset,
    n: usize,
    next: usize,
    chunk: usize,
    prev_t: Option<i64>,
    check_order: bool,
    resolution: Resolution,
}

impl MvsecReader {
    pub fn open(path: &Path, camera: Camera) -> Result<Self> {
        let file = hdf5::File::open(path).map_err(h5(path))?;
        let name = format!("{}/events", camera.group());
        let events = dataset(&file, path, &name)?;
        let shape = events.shape();
        expect_shape(
            path,
            &name,
            &shape,
            shape.len() == 2 && shape[1] == 4,
            "(N, 4): x, y, t, p",
        )?;
        let img = format!("{}/image_raw", camera.group());
        let resolution = match file.dataset(&img) {
            Ok(d) => {
                let s = d.shape();
                expect_shape(path, &img, &s, s.len() == 3, "(M, height, width)")?;
                Resolution::checked(s[2] as u64, s[1] as u64).ok_or_else(|| Error::Shape {
                    path: path.to_path_buf(),
                    dataset: img.clone(),
                    expected: format!("(M, height, width), sides in 1..={}", Resolution::MAX_SIDE),
                    got: s.clone(),
                })?
            }
            Err(_) => Resolution::DAVIS346,
        };
        Ok(MvsecReader {
            path: path.to_path_buf(),
            file,
            camera,
            n: shape[0],
            events,
            next: 0,
            chunk: DEFAULT_CHUNK,
            prev_t: None,
            check_order: true,
            resolution,
        })
    }

    pub fn with_chunk_size(mut self, n: usize) -> Self {
        self.chunk = n.max(1);
        self
    }

    /// Accepts decreasing timestamps (for loads that sort afterwards).
    pub fn allow_unordered(mut self) -> Self {
        self.check_order = false;
        self
    }

    /// Number of events in the file.
    pub fn n_events(&self) -> usize {
        self.n
    }

    fn ds(&self, leaf: &str) -> Result<Option<hdf5::Dataset>> {
        let name = format!("{}/{leaf}", self.camera.group());
        Ok(self.file.dataset(&name).ok())
    }

    fn read_ts(&self, leaf: &str) -> Result<Vec<i64>> {
        let Some(d) = self.ds(leaf)? else {
            return Ok(Vec::new());
        };
        let v: Vec<f64> = d.read_raw().map_err(h5(&self.path))?;
        v.iter()
            .enumerate()
            .map(|(i, &t)| seconds_to_us(&self.path, i, t, "timestamp"))
            .collect()
    }

    /// Image timestamps in microseconds.
    pub fn frame_timestamps(&self) -> Result<Vec<i64>> {
        self.read_ts("image_raw_ts")
    }

    /// `image_raw_event_inds`: the index of the last event before each image.
    pub fn image_event_indices(&self) -> Result<Vec<i64>> {
        let Some(d) = self.ds("image_raw_event_inds")? else {
            return Ok(Vec::new());
        };
        d.read_raw().map_err(h5(&self.path))
    }

    /// Number of images.
    pub fn n_frames(&self) -> Result<usize> {
        Ok(self.ds("image_raw")?.map_or(0, |d| d.shape()[0]))
    }

    /// Reads image `i` (one hyperslab).
    pub fn load_frame(&self, i: usize) -> Result<Frame> {
        let ts = self.frame_timestamps()?;
        self.load_frame_at(i, &ts)
    }

    fn load_frame_at(&self, i: usize, ts: &[i64]) -> Result<Frame> {
        let d = self.ds("image_raw")?.ok_or_else(|| Error::Missing {
            path: self.path.clone(),
            what: format!("dataset {}/image_raw", self.camera.group()),
        })?;
        let n = d.shape()[0];
        if i >= n || ts.len() != n {
            return Err(Error::Shape {
                path: self.path.clone(),
                dataset: format!("{}/image_raw_ts", self.camera.group()),
                expected: format!("{n} timestamps and an index below {n} (asked for {i})"),
                got: vec![ts.len()],
            });
        }
        let image: Array2<u8> = d.read_slice_2d(s![i, .., ..]).map_err(h5(&self.path))?;
        Ok(Frame {
            t: ts[i],
            exposure: None,
            image,
        })
    }

    /// Reads every image.
    pub fn load_frames(&self) -> Result<Vec<Frame>> {
        let ts = self.frame_timestamps()?;
        (0..self.n_frames()?)
            .map(|i| self.load_frame_at(i, &ts))
            .collect()
    }

    /// Reads the IMU (m/s², rad/s), or nothing when absent.
    pub fn load_imu(&self) -> Result<Vec<ImuSample>> {
        let Some(d) = self.ds("imu")? else {
            return Ok(Vec::new());
        };
        let name = format!("{}/imu", self.camera.group());
        let sh = d.shape();
        expect_shape(
            &self.path,
            &name,
            &sh,
            sh.len() == 2 && sh[1] == 6,
            "(K, 6)",
        )?;
        let a: Array2<f64> = d.read_2d().map_err(h5(&self.path))?;
        let ts = self.read_ts("imu_ts")?;
        if ts.len() != a.nrows() {
            return Err(Error::Shape {
                path: self.path.clone(),
                dataset: format!("{}/imu_ts", self.camera.group()),
                expected: format!("({},) like imu", a.nrows()),
                got: vec![ts.len()],
            });
        }
        Ok(a.rows()
            .into_iter()
            .zip(ts)
            .map(|(r, t)| ImuSample {
                t,
                accel: [r[0] as f32, r[1] as f32, r[2] as f32],
                gyro: [r[3] as f32, r[4] as f32, r[5] as f32],
            })
            .collect())
    }
}

impl MvsecReader {
    /// The precise error for an event row that failed the fast checks.
    fn row_error(&self, row: usize, r: &[f64], prev: i64) -> Error {
        let at = Location::Row(row as u64);
        let (x, y, t, p) = (r[0], r[1], r[2], r[3]);
        if !(x.is_finite() && y.is_finite() && t.is_finite() && p.is_finite()) {
            return Error::NonFinite {
                path: self.path.clone(),
                at,
                what: "event field",
            };
        }
        if x != (x as i64) as f64 || y != (y as i64) as f64 {
            return Error::parse(&self.path, at, format!("non-integer pixel ({x}, {y})"));
        }
        if !self.resolution.contains(x as i64, y as i64) {
            return Error::OutOfBounds {
                path: self.path.clone(),
                at,
                x: x as i64,
                y: y as i64,
                width: self.resolution.width,
                height: self.resolution.height,
            };
        }
        if !(p == 1.0 || p == -1.0 || p == 0.0) {
            return Error::parse(&self.path, at, format!("polarity {p} is not ±1 or 0/1"));
        }
        if let Err(e) = seconds_to_us(&self.path, row, t, "timestamp") {
            return e;
        }
        Error::Unordered {
            path: self.path.clone(),
            at,
            prev,
            t: round_i64(t * 1e6),
        }
    }
}

impl EventSource for MvsecReader {
    fn resolution(&self) -> Option<Resolution> {
        Some(self.resolution)
    }

    fn read_chunk(&mut self, out: &mut EventBuffer) -> Result<usize> {
        out.clear();
        if self.next >= self.n {
            return Ok(0);
        }
        let end = (self.next + self.chunk).min(self.n);
        let rows: Array2<f64> = self
            .events
            .read_slice_2d(s![self.next..end, ..])
            .map_err(h5(&self.path))?;
        let flat = rows
            .as_slice()
            .ok_or_else(|| Error::InvalidArgument("HDF5 hyperslab is not contiguous".into()))?;
        let n = flat.len() / 4;
        out.t.resize(n, 0);
        out.x.resize(n, 0);
        out.y.resize(n, 0);
        out.on.resize(n, false);
        let (w, h) = (self.resolution.width as i64, self.resolution.height as i64);
        let mut prev = self.prev_t.unwrap_or(i64::MIN);
        let mut bad = None;
        // Fast path: every check is a comparison (a NaN fails the integer round trip).
        for (k, r) in flat.chunks_exact(4).enumerate() {
            let (x, y, t, p) = (r[0], r[1], r[2], r[3]);
            let (xi, yi) = (x as i64, y as i64);
            let tu = round_i64(t * 1e6);
            let ok = (xi as f64 == x)
                & (yi as f64 == y)
                & (xi >= 0)
                & (yi >= 0)
                & (xi < w)
                & (yi < h)
                & ((p == 1.0) | (p == -1.0) | (p == 0.0))
                & t.is_finite()
                & (tu.unsigned_abs() <= crate::MAX_TIME_US as u64)
                & (!self.check_order | (tu >= prev));
            if !ok {
                bad = Some(k);
                break;
            }
            prev = tu;
            out.t[k] = tu;
            out.x[k] = xi as u16;
            out.y[k] = yi as u16;
            out.on[k] = p == 1.0;
        }
        if let Some(k) = bad {
            let r = &flat[4 * k..4 * k + 4];
            return Err(self.row_error(self.next + k, r, prev));
        }
        self.prev_t = Some(prev);
        self.next = end;
        Ok(out.len())
    }
}

/// Reads `davis/<camera>/flow_dist` and `flow_dist_ts` of an MVSEC ground-truth file.
pub fn read_gt_hdf5(path: &Path, camera: Camera, opts: GtOptions) -> Result<Vec<FlowField>> {
    let file = hdf5::File::open(path).map_err(h5(path))?;
    let name = format!("{}/flow_dist", camera.group());
    let d = dataset(&file, path, &name)?;
    let sh = d.shape();
    expect_shape(
        path,
        &name,
        &sh,
        sh.len() == 4 && sh[1] == 2,
        "(G, 2, height, width)",
    )?;
    let ts_name = format!("{}/flow_dist_ts", camera.group());
    let ts: Vec<f64> = dataset(&file, path, &ts_name)?
        .read_raw()
        .map_err(h5(path))?;
    if ts.len() != sh[0] {
        return Err(Error::Shape {
            path: path.to_path_buf(),
            dataset: ts_name,
            expected: format!("({},) like flow_dist", sh[0]),
            got: vec![ts.len()],
        });
    }
    let (g, h, w) = (sh[0], sh[2], sh[3]);
    let mut u = Array3::<f32>::zeros((g, h, w));
    let mut v = Array3::<f32>::zeros((g, h, w));
    for i in 0..g {
        let f: Array3<f64> = d.read_slice(s![i, .., .., ..]).map_err(h5(path))?;
        u.slice_mut(s![i, .., ..])
            .assign(&f.slice(s![0, .., ..]).mapv(|x| x as f32));
        v.slice_mut(s![i, .., ..])
            .assign(&f.slice(s![1, .., ..]).mapv(|x| x as f32));
    }
    flows_from_arrays(path, &ts, None, &u, &v, opts)
}

fn atomic_h5<F>(path: &Path, fill: F) -> Result<()>
where
    F: FnOnce(&hdf5::File) -> hdf5::Result<()>,
{
    let tmp = file_temp(path)?;
    let r = (|| {
        let f = hdf5::File::create(&tmp)?;
        fill(&f)?;
        f.close()
    })();
    if let Err(e) = r {
        let _ = std::fs::remove_file(&tmp);
        return Err(h5(path)(e));
    }
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

/// Writes an MVSEC-layout data file: events, images (lzf, one chunk per image, as MVSEC
/// stores them), image timestamps and event indices, IMU.
pub fn write_mvsec_data(
    path: &Path,
    camera: Camera,
    resolution: Resolution,
    events: &EventBuffer,
    frames: &[Frame],
    imu: &[ImuSample],
) -> Result<()> {
    let n = events.len();
    let mut ev = Array2::<f64>::zeros((n, 4));
    for (i, e) in events.iter().enumerate() {
        ev[[i, 0]] = e.x as f64;
        ev[[i, 1]] = e.y as f64;
        ev[[i, 2]] = e.t as f64 * 1e-6;
        ev[[i, 3]] = e.polarity.sign() as f64;
    }
    let (h, w) = (resolution.height as usize, resolution.width as usize);
    let mut img = Array3::<u8>::zeros((frames.len(), h, w));
    for (i, f) in frames.iter().enumerate() {
        if f.image.dim() != (h, w) {
            return Err(Error::InvalidArgument(format!(
                "frame {i} is {:?}, the sensor is {resolution}",
                f.image.dim()
            )));
        }
        img.slice_mut(s![i, .., ..]).assign(&f.image);
    }
    let img_ts: Array1<f64> = frames.iter().map(|f| f.t as f64 * 1e-6).collect();
    let inds: Array1<i64> = frames
        .iter()
        .map(|f| events.timestamps().partition_point(|&t| t < f.t) as i64 - 1)
        .collect();
    let mut imu_a = Array2::<f64>::zeros((imu.len(), 6));
    for (i, s) in imu.iter().enumerate() {
        for k in 0..3 {
            imu_a[[i, k]] = s.accel[k] as f64;
            imu_a[[i, 3 + k]] = s.gyro[k] as f64;
        }
    }
    let imu_ts: Array1<f64> = imu.iter().map(|s| s.t as f64 * 1e-6).collect();
    atomic_h5(path, |f| {
        let g = f.create_group("davis")?;
        let g = g.create_group(camera.group().trim_start_matches("davis/"))?;
        let b = g.new_dataset_builder().with_data(&ev);
        if n > 0 {
            b.chunk((n.min(1 << 16), 4)).create("events")?;
        } else {
            b.create("events")?;
        }
        if !frames.is_empty() {
            g.new_dataset_builder()
                .with_data(&img)
                .chunk((1, h, w))
                .lzf()
                .create("image_raw")?;
        } else {
            g.new_dataset_builder()
                .with_data(&img)
                .create("image_raw")?;
        }
        g.new_dataset_builder()
            .with_data(&img_ts)
            .create("image_raw_ts")?;
        g.new_dataset_builder()
            .with_data(&inds)
            .create("image_raw_event_inds")?;
        g.new_dataset_builder().with_data(&imu_a).create("imu")?;
        g.new_dataset_builder()
            .with_data(&imu_ts)
            .create("imu_ts")?;
        Ok(())
    })
}

/// Writes an MVSEC-layout ground-truth file (`flow_dist` float64, `flow_dist_ts`).
pub fn write_gt_hdf5(path: &Path, camera: Camera, flows: &[FlowField]) -> Result<()> {
    let (ts, u, v) = flows_to_arrays(flows)?;
    let (g, h, w) = u.dim();
    let mut a = Array4::<f64>::zeros((g, 2, h, w));
    a.slice_mut(s![.., 0, .., ..]).assign(&u.mapv(|x| x as f64));
    a.slice_mut(s![.., 1, .., ..]).assign(&v.mapv(|x| x as f64));
    atomic_h5(path, |f| {
        let grp = f.create_group("davis")?;
        let grp = grp.create_group(camera.group().trim_start_matches("davis/"))?;
        grp.new_dataset_builder()
            .with_data(&a)
            .create("flow_dist")?;
        grp.new_dataset_builder()
            .with_data(&ts)
            .create("flow_dist_ts")?;
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn round_matches_f64_round() {
        for v in [
            0.0,
            0.49999,
            0.5,
            1.5,
            2.5,
            -0.5,
            -1.4999,
            -2.5,
            1.506e15 + 0.5,
            123456.7,
        ] {
            assert_eq!(super::round_i64(v), v.round() as i64, "{v}");
        }
    }
}
