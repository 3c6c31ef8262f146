//! A whole recording in one `.npz` (NumPy) file, for Python users and the simulator's
//! `--format npz`: arrays `resolution` (u16 [width, height]), `t` (i64 µs), `x`, `y` (u16),
//! `p` (u8, 1 = ON), `frames` (u8 [M, H, W]), `frame_ts` (i64 µs), `imu` (f32 [K, 6]:
//! accelerometer then gyroscope) and `imu_ts` (i64 µs). NumPy arrays are read whole, so
//! this format is for recordings that fit in memory; the streaming readers are the RPG,
//! AEDAT 4 and MVSEC ones.

use crate::atomic::file_temp;
use crate::buffer::{EventBuffer, check_order, check_times};
use crate::error::{Error, Location, Result};
use crate::types::{Frame, ImuSample, Resolution};
use ndarray::{Array1, Array2, Array3, Axis};
use ndarray_npy::{NpzReader, NpzWriter};
use std::path::Path;

/// What an npz recording holds.
#[derive(Debug, Clone, PartialEq)]
pub struct NpzRecording {
    pub resolution: Resolution,
    pub events: EventBuffer,
    pub frames: Vec<Frame>,
    pub imu: Vec<ImuSample>,
}

fn bad(path: &Path, reason: impl Into<String>) -> Error {
    Error::corrupt(path, Location::Byte(0), reason)
}

/// Writes an npz recording atomically.
pub fn write_npz_recording(
    path: &Path,
    res: Resolution,
    events: &EventBuffer,
    frames: &[Frame],
    imu: &[ImuSample],
) -> Result<()> {
    let (h, w) = (res.height as usize, res.width as usize);
    let mut fr = Array3::<u8>::zeros((frames.len(), h, w));
    for (i, f) in frames.iter().enumerate() {
        if f.image.dim() != (h, w) {
            return Err(Error::InvalidArgument(format!(
                "frame {i} is {:?}, the sensor is {res}",
                f.image.dim()
            )));
        }
        fr.index_axis_mut(Axis(0), i).assign(&f.image);
    }
    let s = events.as_slice();
    let mut im = Array2::<f32>::zeros((imu.len(), 6));
    for (i, v) in imu.iter().enumerate() {
        for k in 0..3 {
            im[[i, k]] = v.accel[k];
            im[[i, 3 + k]] = v.gyro[k];
        }
    }
    let tmp = file_temp(path)?;
    let r = (|| -> std::result::Result<(), String> {
        let f = std::fs::File::create(&tmp).map_err(|e| e.to_string())?;
        let mut z = NpzWriter::new_compressed(f);
        let e = |e: ndarray_npy::WriteNpzError| e.to_string();
        z.add_array("resolution", &Array1::from(vec![res.width, res.height]))
            .map_err(e)?;
        z.add_array("t", &Array1::from(s.t.to_vec())).map_err(e)?;
        z.add_array("x", &Array1::from(s.x.to_vec())).map_err(e)?;
        z.add_array("y", &Array1::from(s.y.to_vec())).map_err(e)?;
        z.add_array(
            "p",
            &Array1::from(s.on.iter().map(|&b| u8::from(b)).collect::<Vec<u8>>()),
        )
        .map_err(e)?;
        z.add_array("frames", &fr).map_err(e)?;
        z.add_array(
            "frame_ts",
            &Array1::from(frames.iter().map(|f| f.t).collect::<Vec<i64>>()),
        )
        .map_err(e)?;
        z.add_array("imu", &im).map_err(e)?;
        z.add_array(
            "imu_ts",
            &Array1::from(imu.iter().map(|v| v.t).collect::<Vec<i64>>()),
        )
        .map_err(e)?;
        z.finish().map_err(e)?;
        std::fs::rename(&tmp, path).map_err(|e| e.to_string())
    })();
    r.map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::io(path, std::io::Error::other(e))
    })
}

/// Whether `path` is an npz recording (a zip whose members include `t.npy`).
pub fn is_npz_recording(path: &Path) -> bool {
    std::fs::File::open(path)
        .ok()
        .and_then(|f| NpzReader::new(f).ok())
        .and_then(|mut z| z.names().ok())
        .is_some_and(|n| n.iter().any(|k| k == "t" || k == "t.npy"))
}

/// Reads and validates an npz recording: equal lengths, coordinates on the sensor,
/// non-decreasing timestamps; each failure names the file and the array or event.
pub fn read_npz_recording(path: &Path) -> Result<NpzRecording> {
    read_npz_recording_with(path, true)
}

/// As [`read_npz_recording`]; `check_order` false accepts decreasing timestamps (for
/// loads that sort afterwards).
pub fn read_npz_recording_with(path: &Path, check_order_: bool) -> Result<NpzRecording> {
    crate::npy_guard::check_npz_shapes(path)?;
    let f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut z = NpzReader::new(f).map_err(|e| bad(path, format!("npz: {e}")))?;
    macro_rules! get {
        ($name:literal, $ty:ty) => {{
            let a: $ty = z.by_name($name).map_err(|e| Error::Missing {
                path: path.to_path_buf(),
                what: format!("array `{}` of the npz recording layout ({e})", $name),
            })?;
            a
        }};
    }
    let r: Array1<u16> = get!("resolution", Array1<u16>);
    let Some(res) = (r.len() == 2)
        .then(|| Resolution::checked(r[0].into(), r[1].into()))
        .flatten()
    else {
        return Err(bad(
            path,
            format!(
                "resolution {}: expected [width, height], both in 1..={}",
                r,
                Resolution::MAX_SIDE
            ),
        ));
    };
    let t: Array1<i64> = get!("t", Array1<i64>);
    let x: Array1<u16> = get!("x", Array1<u16>);
    let y: Array1<u16> = get!("y", Array1<u16>);
    let p: Array1<u8> = get!("p", Array1<u8>);
    let n = t.len();
    for (name, len) in [("x", x.len()), ("y", y.len()), ("p", p.len())] {
        if len != n {
            return Err(Error::Shape {
                path: path.to_path_buf(),
                dataset: name.into(),
                expected: format!("({n},) like t"),
                got: vec![len],
            });
        }
    }
    if let Some(i) = p.iter().position(|&v| v > 1) {
        return Err(Error::parse(
            path,
            Location::Event(i as u64),
            format!("polarity {} is not 0 or 1", p[i]),
        ));
    }
    let events = EventBuffer::from_arrays(
        t.to_vec(),
        x.to_vec(),
        y.to_vec(),
        p.iter().map(|&v| v == 1).collect(),
    )?;
    check_times(
        path,
        events.timestamps(),
        |i| Location::Event(i as u64),
        "timestamp",
    )?;
    if check_order_ {
        check_order(path, events.timestamps(), 0, None)?;
    }
    events.check_bounds(path, res)?;
    let fr: Array3<u8> = get!("frames", Array3<u8>);
    let fts: Array1<i64> = get!("frame_ts", Array1<i64>);
    check_times(path, &fts, |i| Location::Row(i as u64), "frame_ts")?;
    if fr.dim().0 != fts.len()
        || (fr.dim().0 > 0 && (fr.dim().1, fr.dim().2) != (res.height as usize, res.width as usize))
    {
        return Err(Error::Shape {
            path: path.to_path_buf(),
            dataset: "frames".into(),
            expected: format!(
                "({}, {}, {}) like frame_ts and resolution",
                fts.len(),
                res.height,
                res.width
            ),
            got: fr.shape().to_vec(),
        });
    }
    let frames = fr
        .outer_iter()
        .zip(fts.iter())
        .map(|(img, &t)| Frame {
            t,
            exposure: None,
            image: img.to_owned(),
        })
        .collect();
    let im: Array2<f32> = get!("imu", Array2<f32>);
    let its: Array1<i64> = get!("imu_ts", Array1<i64>);
    check_times(path, &its, |i| Location::Row(i as u64), "imu_ts")?;
    if im.dim() != (its.len(), 6) {
        return Err(Error::Shape {
            path: path.to_path_buf(),
            dataset: "imu".into(),
            expected: format!("({}, 6) like imu_ts", its.len()),
            got: im.shape().to_vec(),
        });
    }
    let imu = im
        .outer_iter()
        .zip(its.iter())
        .map(|(r, &t)| ImuSample {
            t,
            accel: [r[0], r[1], r[2]],
            gyro: [r[3], r[4], r[5]],
        })
        .collect();
    Ok(NpzRecording {
        resolution: res,
        events,
        frames,
        imu,
    })
}
