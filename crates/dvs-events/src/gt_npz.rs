//! Ground-truth flow as MVSEC's `<seq>_gt_flow_dist.npz`: keys `timestamps` (N,) seconds,
//! `x_flow_dist` and `y_flow_dist` (N, H, W) pixel displacements over one GT interval,
//! which ends at the next timestamp. Our writer adds `end_timestamps` (N,), the end of
//! each interval, so that flows over longer gaps (dt = 4) keep their span; the reader uses
//! it when present and MVSEC's tools ignore it. The simulator writes these files beside
//! its recordings.

use crate::atomic::file_temp;
use crate::error::{Error, Location, Result};
use crate::types::FlowField;
use ndarray::{Array1, Array3, Axis};
use ndarray_npy::{NpzReader, NpzWriter};
use std::path::Path;

/// How ground-truth frames map to time windows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GtOptions {
    /// Replace GT frame 0 by frame 1, as the MVSEC reader does (frame 0 is often empty).
    pub replace_first: bool,
}

impl Default for GtOptions {
    fn default() -> Self {
        GtOptions {
            replace_first: true,
        }
    }
}

/// Turns GT timestamps (seconds) and displacement frames into flow fields. Frame `i`
/// covers `[ts[i], ts[i+1]]`; the last frame takes the previous interval's length.
pub(crate) fn flows_from_arrays(
    path: &Path,
    ts: &[f64],
    ends: Option<&[f64]>,
    u: &Array3<f32>,
    v: &Array3<f32>,
    opts: GtOptions,
) -> Result<Vec<FlowField>> {
    let n = ts.len();
    if u.dim() != v.dim() || u.dim().0 != n {
        return Err(Error::Shape {
            path: path.to_path_buf(),
            dataset: "flow".into(),
            expected: format!("x and y flow of shape ({n}, H, W) like the timestamps"),
            got: v.shape().to_vec(),
        });
    }
    let mut us = Vec::with_capacity(n);
    for (i, &t) in ts.iter().enumerate() {
        if !t.is_finite() {
            return Err(Error::NonFinite {
                path: path.to_path_buf(),
                at: Location::Row(i as u64),
                what: "GT timestamp",
            });
        }
        let t = (t * 1e6).round() as i64;
        if let Some(&p) = us.last()
            && t < p
        {
            return Err(Error::Unordered {
                path: path.to_path_buf(),
                at: Location::Row(i as u64),
                prev: p,
                t,
            });
        }
        us.push(t);
    }
    if let Some(e) = ends
        && e.len() != n
    {
        return Err(Error::Shape {
            path: path.to_path_buf(),
            dataset: "end_timestamps".into(),
            expected: format!("({n},) like timestamps"),
            got: vec![e.len()],
        });
    }
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let t0 = us[i];
        let t1 = if let Some(e) = ends {
            if !e[i].is_finite() {
                return Err(Error::NonFinite {
                    path: path.to_path_buf(),
                    at: Location::Row(i as u64),
                    what: "GT end timestamp",
                });
            }
            (e[i] * 1e6).round() as i64
        } else if i + 1 < n {
            us[i + 1]
        } else if n >= 2 {
            t0 + (us[n - 1] - us[n - 2])
        } else {
            t0
        };
        let src = if i == 0 && opts.replace_first && n > 1 {
            1
        } else {
            i
        };
        out.push(FlowField {
            t0,
            t1,
            u: u.index_axis(Axis(0), src).to_owned(),
            v: v.index_axis(Axis(0), src).to_owned(),
        });
    }
    Ok(out)
}

/// Stacks flow fields into `(timestamps, u, v)` arrays.
pub(crate) fn flows_to_arrays(
    flows: &[FlowField],
) -> Result<(Array1<f64>, Array3<f32>, Array3<f32>)> {
    let (h, w) = flows.first().map_or((0, 0), |f| f.u.dim());
    let n = flows.len();
    let mut u = Array3::<f32>::zeros((n, h, w));
    let mut v = Array3::<f32>::zeros((n, h, w));
    for (i, f) in flows.iter().enumerate() {
        if f.u.dim() != (h, w) || f.v.dim() != (h, w) {
            return Err(Error::InvalidArgument(format!(
                "flow field {i} has shape {:?}, the first has ({h}, {w})",
                f.u.dim()
            )));
        }
        u.index_axis_mut(Axis(0), i).assign(&f.u);
        v.index_axis_mut(Axis(0), i).assign(&f.v);
    }
    let ts = flows.iter().map(|f| f.t0 as f64 * 1e-6).collect();
    Ok((ts, u, v))
}

fn npz_err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::corrupt(path, Location::Byte(0), format!("npz: {e}"))
}

/// Reads a `*_gt_flow_dist.npz` file.
pub fn read_gt_npz(path: &Path, opts: GtOptions) -> Result<Vec<FlowField>> {
    crate::npy_guard::check_npz_shapes(path)?;
    let f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut npz = NpzReader::new(f).map_err(|e| npz_err(path, e))?;
    let names = npz.names().map_err(|e| npz_err(path, e))?;
    let has = |k: &str| names.iter().any(|n| n == k || n == &format!("{k}.npy"));
    for k in ["timestamps", "x_flow_dist", "y_flow_dist"] {
        if !has(k) {
            return Err(Error::Missing {
                path: path.to_path_buf(),
                what: format!("array `{k}` (found {names:?})"),
            });
        }
    }
    let ts: Array1<f64> = npz.by_name("timestamps").map_err(|e| npz_err(path, e))?;
    let ends: Option<Array1<f64>> = if has("end_timestamps") {
        Some(
            npz.by_name("end_timestamps")
                .map_err(|e| npz_err(path, e))?,
        )
    } else {
        None
    };
    let read3 = |npz: &mut NpzReader<std::fs::File>, k: &str| -> Result<Array3<f32>> {
        if let Ok(a) = npz.by_name::<ndarray::OwnedRepr<f32>, ndarray::Ix3>(k) {
            return Ok(a);
        }
        let a: Array3<f64> = npz
            .by_name(k)
            .map_err(|e| npz_err(path, format!("{k}: {e}")))?;
        Ok(a.mapv(|x| x as f32))
    };
    let u = read3(&mut npz, "x_flow_dist")?;
    let v = read3(&mut npz, "y_flow_dist")?;
    let ts = ts.to_vec();
    let ends = ends.map(|e| e.to_vec());
    flows_from_arrays(path, &ts, ends.as_deref(), &u, &v, opts)
}

/// Writes flow fields as a `*_gt_flow_dist.npz` file (float32 flow, float64 seconds), atomically.
pub fn write_gt_npz(path: &Path, flows: &[FlowField]) -> Result<()> {
    let (ts, u, v) = flows_to_arrays(flows)?;
    let tmp = file_temp(path)?;
    let res = (|| -> std::result::Result<(), String> {
        let f = std::fs::File::create(&tmp).map_err(|e| e.to_string())?;
        let mut npz = NpzWriter::new_compressed(f);
        npz.add_array("timestamps", &ts)
            .map_err(|e| e.to_string())?;
        let ends: Array1<f64> = flows.iter().map(|f| f.t1 as f64 * 1e-6).collect();
        npz.add_array("end_timestamps", &ends)
            .map_err(|e| e.to_string())?;
        npz.add_array("x_flow_dist", &u)
            .map_err(|e| e.to_string())?;
        npz.add_array("y_flow_dist", &v)
            .map_err(|e| e.to_string())?;
        npz.finish().map_err(|e| e.to_string())?;
        std::fs::rename(&tmp, path).map_err(|e| e.to_string())
    })();
    res.map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::io(path, std::io::Error::other(e))
    })
}
