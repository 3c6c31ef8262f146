//! Python bindings of spikeflow: the extension module `spikeflow._core`, which the Python
//! package `spikeflow` (`python/spikeflow`) wraps with structured event arrays,
//! docstrings and type stubs.
//!
//! Arrays cross without copies where their memory allows: vectors the Rust side made
//! become NumPy arrays in place, and contiguous NumPy arrays are read in place. Events go
//! in as four parallel arrays `t` (µs, int64), `x`, `y` (uint16) and `p` (bool, ON = True);
//! the Python layer splits and joins structured arrays. Every error of the Rust core is
//! raised as `spikeflow.SpikeflowError` (a `ValueError`) with the core's message, which
//! names the file, offset or shape.

mod net;
mod slicers;

use adaptive_slice::Slice;
use dvs_events::repr::{self, SpikeMode, VoxelTime};
use dvs_events::{EventBuffer, EventSlice, EventSource, Recording, Resolution};
use numpy::{
    IntoPyArray, PyArray2, PyArray3, PyArray4, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray3,
};
use pyo3::exceptions::{PyFileNotFoundError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;

pyo3::create_exception!(
    spikeflow,
    SpikeflowError,
    PyValueError,
    "An error of spikeflow's Rust core; the message names the file, offset or shape."
);

/// The core's error as a Python exception.
pub(crate) fn err(e: impl std::fmt::Display) -> PyErr {
    SpikeflowError::new_err(e.to_string())
}

/// A sensor size from Python's `(width, height)`.
pub(crate) fn resolution(size: (u32, u32)) -> PyResult<Resolution> {
    Resolution::checked(u64::from(size.0), u64::from(size.1)).ok_or_else(|| {
        err(format!(
            "sensor size must be 1..=65535 on each side, got {size:?}"
        ))
    })
}

/// Four parallel event arrays `(t, x, y, p)`, borrowed from NumPy: every function takes
/// its events as this one tuple.
pub(crate) type EventArrays<'py> = (
    PyReadonlyArray1<'py, i64>,
    PyReadonlyArray1<'py, u16>,
    PyReadonlyArray1<'py, u16>,
    PyReadonlyArray1<'py, bool>,
);

/// The events as the core's slice, read in place: the arrays must be contiguous and of
/// one length.
pub(crate) fn event_slice<'a>(events: &'a EventArrays<'_>) -> PyResult<EventSlice<'a>> {
    let contiguous = |name: &str| err(format!("event array `{name}` is not contiguous"));
    let t = events.0.as_slice().map_err(|_| contiguous("t"))?;
    let x = events.1.as_slice().map_err(|_| contiguous("x"))?;
    let y = events.2.as_slice().map_err(|_| contiguous("y"))?;
    let on = events.3.as_slice().map_err(|_| contiguous("p"))?;
    if x.len() != t.len() || y.len() != t.len() || on.len() != t.len() {
        return Err(err(format!(
            "event arrays differ in length: t {}, x {}, y {}, p {}",
            t.len(),
            x.len(),
            y.len(),
            on.len()
        )));
    }
    Ok(EventSlice {
        t,
        x,
        y,
        on,
        start: 0,
    })
}

/// Moves a buffer's events into a dict of NumPy arrays `t`, `x`, `y`, `p`.
fn events_dict<'py>(py: Python<'py>, events: EventBuffer, d: &Bound<'py, PyDict>) -> PyResult<()> {
    let (t, x, y, on) = events.into_arrays();
    d.set_item("t", t.into_pyarray(py))?;
    d.set_item("x", x.into_pyarray(py))?;
    d.set_item("y", y.into_pyarray(py))?;
    d.set_item("p", on.into_pyarray(py))?;
    Ok(())
}

/// Everything a recording holds, as a dict of NumPy arrays.
fn recording_dict<'py>(py: Python<'py>, rec: Recording) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("path", rec.path.display().to_string())?;
    d.set_item("format", format!("{:?}", rec.format).to_lowercase())?;
    d.set_item("size", (rec.resolution.width, rec.resolution.height))?;
    let (h, w) = (
        usize::from(rec.resolution.height),
        usize::from(rec.resolution.width),
    );
    let frame_times: Vec<i64> = rec.frames.iter().map(|f| f.t).collect();
    let mut pixels: Vec<u8> = Vec::with_capacity(rec.frames.len() * h * w);
    for f in &rec.frames {
        if f.image.dim() != (h, w) {
            return Err(err(format!(
                "{}: a frame of {:?} on a {w}x{h} sensor",
                rec.path.display(),
                f.image.dim()
            )));
        }
        pixels.extend(f.image.iter());
    }
    d.set_item("frame_times", frame_times.into_pyarray(py))?;
    d.set_item("frames", array3(py, pixels, (rec.frames.len(), h, w))?)?;
    let imu_t: Vec<i64> = rec.imu.iter().map(|s| s.t).collect();
    let imu: Vec<f32> = rec
        .imu
        .iter()
        .flat_map(|s| s.accel.into_iter().chain(s.gyro))
        .collect();
    d.set_item("imu_t", imu_t.into_pyarray(py))?;
    d.set_item("imu", array2(py, imu, (rec.imu.len(), 6))?)?;
    let flow_t: Vec<[i64; 2]> = rec.flow.iter().map(|f| [f.t0, f.t1]).collect();
    let mut flow: Vec<f32> = Vec::with_capacity(rec.flow.len() * 2 * h * w);
    for f in &rec.flow {
        flow.extend(f.u.iter().chain(f.v.iter()));
    }
    d.set_item("flow_t", array2(py, flow_t.concat(), (rec.flow.len(), 2))?)?;
    d.set_item("flow", array4(py, flow, (rec.flow.len(), 2, h, w))?)?;
    events_dict(py, rec.events, &d)?;
    Ok(d)
}

pub(crate) fn array2<'py, T: numpy::Element>(
    py: Python<'py>,
    v: Vec<T>,
    shape: (usize, usize),
) -> PyResult<Bound<'py, PyArray2<T>>> {
    v.into_pyarray(py).reshape([shape.0, shape.1])
}

pub(crate) fn array3<'py, T: numpy::Element>(
    py: Python<'py>,
    v: Vec<T>,
    shape: (usize, usize, usize),
) -> PyResult<Bound<'py, PyArray3<T>>> {
    v.into_pyarray(py).reshape([shape.0, shape.1, shape.2])
}

pub(crate) fn array4<'py, T: numpy::Element>(
    py: Python<'py>,
    v: Vec<T>,
    shape: (usize, usize, usize, usize),
) -> PyResult<Bound<'py, PyArray4<T>>> {
    v.into_pyarray(py)
        .reshape([shape.0, shape.1, shape.2, shape.3])
}

fn existing(path: PathBuf) -> PyResult<PathBuf> {
    if path.exists() {
        Ok(path)
    } else {
        Err(PyFileNotFoundError::new_err(format!(
            "{}: no such file or folder",
            path.display()
        )))
    }
}

/// Reads a whole recording (RPG folder, AEDAT 4, Prophesee RAW / DAT, MVSEC hdf5 where
/// built with it, .npz) with its frames, IMU and ground truth.
#[pyfunction]
#[pyo3(signature = (path, size=None))]
fn read<'py>(
    py: Python<'py>,
    path: PathBuf,
    size: Option<(u32, u32)>,
) -> PyResult<Bound<'py, PyDict>> {
    let path = existing(path)?;
    let opts = dvs_events::OpenOptions {
        resolution: size.map(resolution).transpose()?,
        ..Default::default()
    };
    let rec = py
        .detach(|| Recording::open_with(&path, &opts))
        .map_err(err)?;
    recording_dict(py, rec)
}

/// A recording's events in chunks, in bounded memory.
#[pyclass(unsendable)]
struct EventReader {
    source: Box<dyn EventSource>,
    size: Option<(u16, u16)>,
}

#[pymethods]
impl EventReader {
    #[new]
    #[pyo3(signature = (path, size=None))]
    fn new(path: PathBuf, size: Option<(u32, u32)>) -> PyResult<Self> {
        let path = existing(path)?;
        let res = size.map(resolution).transpose()?;
        let source = dvs_events::open_events(&path, res).map_err(err)?;
        let size = source.resolution().map(|r| (r.width, r.height));
        Ok(EventReader { source, size })
    }

    /// The sensor size `(width, height)`, `None` where the file stores none.
    #[getter]
    fn size(&self) -> Option<(u16, u16)> {
        self.size
    }

    fn __iter__(slf: PyRef<'_, Self>) -> PyRef<'_, Self> {
        slf
    }

    fn __next__<'py>(&mut self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let mut buf = EventBuffer::new();
        let n = self.source.read_chunk(&mut buf).map_err(err)?;
        if n == 0 {
            return Ok(None);
        }
        let d = PyDict::new(py);
        events_dict(py, buf, &d)?;
        Ok(Some(d))
    }
}

/// Index ranges and times of the slices a slicer cuts: `(n, 4)` int64 rows of
/// `start, end, t0, t1`.
#[pyfunction]
#[pyo3(signature = (events, size, method, **options))]
fn slices<'py>(
    py: Python<'py>,
    events: EventArrays<'py>,
    size: (u32, u32),
    method: &str,
    options: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyArray2<i64>>> {
    let ev = event_slice(&events)?;
    let mut slicer = slicers::build(method, resolution(size)?, options)?;
    let cut: Vec<Slice> = py
        .detach(|| adaptive_slice::slice_all(slicer.as_mut(), ev))
        .map_err(err)?;
    let rows: Vec<i64> = cut
        .iter()
        .flat_map(|s| [s.start as i64, s.end as i64, s.t0, s.t1])
        .collect();
    array2(py, rows, (cut.len(), 4))
}

/// Events per pixel and polarity of each slice `[start, end)`: `(n, 2, H, W)` of
/// `dtype` ("float32" or "int16"), channel 0 ON, 1 OFF.
#[pyfunction]
#[pyo3(signature = (events, size, ranges, dtype="float32"))]
fn count_images<'py>(
    py: Python<'py>,
    events: EventArrays<'py>,
    size: (u32, u32),
    ranges: PyReadonlyArray1<'py, i64>,
    dtype: &str,
) -> PyResult<Bound<'py, PyAny>> {
    let ev = event_slice(&events)?;
    let res = resolution(size)?;
    let bounds = ranges
        .as_slice()
        .map_err(|_| err("slice bounds are not contiguous"))?;
    if bounds.len() % 2 != 0 {
        return Err(err(format!(
            "slice bounds come in (start, end) pairs, got {} values",
            bounds.len()
        )));
    }
    let ranges = bounds
        .chunks_exact(2)
        .map(|b| range_of(ev.len(), b[0], b[1]))
        .collect::<PyResult<Vec<_>>>()?;
    // NumPy allocates the tensor (large arrays get huge pages there, so far fewer page
    // faults than a Rust allocation of the same size); the core fills it.
    let (w, h) = (usize::from(res.width), usize::from(res.height));
    let shape = [ranges.len(), 2, h, w];
    match dtype {
        "float32" => fill(
            py,
            PyArray4::<f32>::zeros(py, shape, false),
            ev,
            res,
            &ranges,
        ),
        "int16" => fill(
            py,
            PyArray4::<i16>::zeros(py, shape, false),
            ev,
            res,
            &ranges,
        ),
        other => Err(err(format!(
            "count images come as float32 or int16, not {other}"
        ))),
    }
}

/// Counts the events of each range into a zeroed NumPy tensor.
fn fill<'py, T: repr::CountCell + numpy::Element>(
    py: Python<'py>,
    images: Bound<'py, PyArray4<T>>,
    ev: EventSlice<'_>,
    res: Resolution,
    ranges: &[std::ops::Range<usize>],
) -> PyResult<Bound<'py, PyAny>> {
    {
        let mut rw = images.readwrite();
        let out = rw.as_slice_mut().map_err(err)?;
        py.detach(|| repr::count_images_into(out, ev, res, ranges))
            .map_err(err)?;
    }
    Ok(images.into_any())
}

fn range_of(n: usize, start: i64, end: i64) -> PyResult<std::ops::Range<usize>> {
    usize::try_from(start)
        .ok()
        .zip(usize::try_from(end).ok())
        .filter(|&(s, e)| s <= e && e <= n)
        .map(|(s, e)| s..e)
        .ok_or_else(|| {
            err(format!(
                "slice [{start}, {end}) is not a range of the {n} events"
            ))
        })
}

/// Latest-event time per pixel and polarity over `[t0, t1]`, scaled to [0, 1]:
/// `(2, H, W)` float32.
#[pyfunction]
fn timestamp_image<'py>(
    py: Python<'py>,
    events: EventArrays<'py>,
    size: (u32, u32),
    t0: i64,
    t1: i64,
) -> PyResult<Bound<'py, PyArray3<f32>>> {
    let img =
        repr::timestamp_image(event_slice(&events)?, resolution(size)?, t0, t1).map_err(err)?;
    Ok(img.into_pyarray(py))
}

/// Voxel grid `(bins, H, W)` float32 (thesis eq. 2.6). `time`: "span" (first event to
/// bin 0, last to bin B - 1), "tonic" (last to B, as tonic's ToVoxelGrid), or a window
/// `(t0, t1)` mapped to `[0, B - 1]`.
#[pyfunction]
fn voxel_grid<'py>(
    py: Python<'py>,
    events: EventArrays<'py>,
    size: (u32, u32),
    bins: usize,
    time: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray3<f32>>> {
    let time = if let Ok((t0, t1)) = time.extract::<(i64, i64)>() {
        VoxelTime::Window { t0, t1 }
    } else {
        match time.extract::<String>()?.as_str() {
            "span" => VoxelTime::EventSpan,
            "tonic" => VoxelTime::EventSpanToBins,
            other => {
                return Err(err(format!(
                    "voxel time {other:?}: expected \"span\", \"tonic\" or (t0, t1)"
                )));
            }
        }
    };
    let ev = event_slice(&events)?;
    let res = resolution(size)?;
    let grid = py
        .detach(|| repr::voxel_grid(ev, res, bins, time))
        .map_err(err)?;
    Ok(grid.into_pyarray(py))
}

/// ON/OFF spike tensor `(bins, 2, H, W)` float32 of the events in
/// `[t0, t0 + bins * bin_us)`: 1 where a pixel fired in a bin, or the event count.
#[pyfunction]
#[pyo3(signature = (events, size, t0, bins, bin_us, count=false))]
fn spike_tensor<'py>(
    py: Python<'py>,
    events: EventArrays<'py>,
    size: (u32, u32),
    t0: i64,
    bins: usize,
    bin_us: i64,
    count: bool,
) -> PyResult<Bound<'py, PyArray4<f32>>> {
    let mode = if count {
        SpikeMode::Count
    } else {
        SpikeMode::Binary
    };
    let st = repr::spike_tensor(
        event_slice(&events)?,
        resolution(size)?,
        t0,
        bins,
        bin_us,
        mode,
    )
    .map_err(err)?;
    Ok(st.into_pyarray(py))
}

/// High-pass filter reconstruction at time `at` (thesis eq. 4.1), `(H, W)` float32.
#[pyfunction]
#[pyo3(signature = (events, size, alpha, at, contrast=1.0))]
fn high_pass<'py>(
    py: Python<'py>,
    events: EventArrays<'py>,
    size: (u32, u32),
    alpha: f64,
    at: i64,
    contrast: f32,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    if !(alpha.is_finite() && alpha >= 0.0) {
        return Err(err(format!("alpha must be finite and >= 0, got {alpha}")));
    }
    let ev = event_slice(&events)?;
    let start = ev.t.first().copied().unwrap_or(at);
    let mut f = repr::HighPassFilter::new(resolution(size)?, alpha, start);
    f.contrast = contrast;
    f.update(ev).map_err(err)?;
    Ok(f.image_at(at).into_pyarray(py))
}

/// Leaky integrator reconstruction (thesis eq. 4.2), `(H, W)` float32.
#[pyfunction]
fn leaky<'py>(
    py: Python<'py>,
    events: EventArrays<'py>,
    size: (u32, u32),
    beta: f32,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let mut f = repr::LeakyIntegrator::new(resolution(size)?, beta).map_err(err)?;
    f.update(event_slice(&events)?).map_err(err)?;
    Ok(f.image().into_pyarray(py))
}

/// Simulates `duration` seconds of a simulator preset with exact ground truth, returned
/// as `read` returns a recording (the flow between consecutive frames).
#[pyfunction]
#[pyo3(signature = (preset, duration=1.0, size=(128, 128), seed=1))]
fn simulate<'py>(
    py: Python<'py>,
    preset: &str,
    duration: f64,
    size: (u32, u32),
    seed: u64,
) -> PyResult<Bound<'py, PyDict>> {
    let res = resolution(size)?;
    let rec = py
        .detach(|| {
            dvs_sim::Simulation::preset(preset, res.width, res.height, seed, duration, |_| {})
                .map(|s| s.to_recording(preset))
        })
        .map_err(err)?;
    recording_dict(py, rec)
}

/// AEE, outlier share and 1 / 3 / 5 px accuracies of a flow `(2, H, W)` against the
/// ground truth over the pixels `spikeflow eval` scores (`flow_eval::metrics::score_window`):
/// the truth finite and not zero, and `mask` (if given) true.
#[pyfunction]
#[pyo3(signature = (flow, truth, mask=None))]
fn flow_metrics<'py>(
    py: Python<'py>,
    flow: PyReadonlyArray3<'py, f32>,
    truth: PyReadonlyArray3<'py, f32>,
    mask: Option<numpy::PyReadonlyArray2<'py, bool>>,
) -> PyResult<Option<Bound<'py, PyDict>>> {
    let (f, g) = (flow.as_array(), truth.as_array());
    if f.shape() != g.shape() || f.shape()[0] != 2 {
        return Err(err(format!(
            "flow {:?} and truth {:?} must both be (2, H, W)",
            f.shape(),
            g.shape()
        )));
    }
    let (h, w) = (f.shape()[1], f.shape()[2]);
    let mask = mask.as_ref().map(|m| m.as_array());
    if let Some(m) = &mask
        && m.dim() != (h, w)
    {
        return Err(err(format!(
            "mask {:?} does not match the flow's (H, W) ({h}, {w})",
            m.shape()
        )));
    }
    let plane = ndarray::Axis(0);
    let Some(m) = flow_eval::metrics::score_window(
        [f.index_axis(plane, 0), f.index_axis(plane, 1)],
        [g.index_axis(plane, 0), g.index_axis(plane, 1)],
        mask,
        0..h,
        0..w,
    ) else {
        return Ok(None);
    };
    let d = PyDict::new(py);
    d.set_item("aee", m.aee)?;
    d.set_item("outliers", m.outliers)?;
    d.set_item("acc1", m.acc1)?;
    d.set_item("acc3", m.acc3)?;
    d.set_item("acc5", m.acc5)?;
    d.set_item("pixels", m.pixels)?;
    Ok(Some(d))
}

/// The pixels of a sensor of `size` with at least one of the events: the event mask
/// `spikeflow eval` scores flow over, `(H, W)` bool.
#[pyfunction]
fn event_pixels<'py>(
    py: Python<'py>,
    events: EventArrays<'py>,
    size: (u32, u32),
) -> PyResult<Bound<'py, numpy::PyArray2<bool>>> {
    let res = resolution(size)?;
    let (h, w) = (usize::from(res.height), usize::from(res.width));
    let m = flow_eval::protocol::event_pixels(event_slice(&events)?, h, w);
    Ok(m.into_pyarray(py))
}

/// The flow warp loss and RSAT of a flow `(2, H, W)` over a window's events `[t0, t1]`
/// (no ground truth needed): `(fwl, rsat)`, or `None` where they are undefined.
#[pyfunction]
fn warp_quality<'py>(
    events: EventArrays<'py>,
    flow: PyReadonlyArray3<'py, f32>,
    t0: i64,
    t1: i64,
) -> PyResult<Option<(f64, f64)>> {
    let f = flow.as_array();
    if f.shape()[0] != 2 {
        return Err(err(format!("flow {:?} must be (2, H, W)", f.shape())));
    }
    let field = dvs_events::FlowField {
        t0,
        t1,
        u: f.index_axis(ndarray::Axis(0), 0).to_owned(),
        v: f.index_axis(ndarray::Axis(0), 1).to_owned(),
    };
    let q = flow_eval::warp::warp_quality(&field, event_slice(&events)?).map_err(err)?;
    Ok(q.map(|q| (q.fwl, q.rsat)))
}

/// The version of the Rust crates this module was built from.
#[pyfunction]
fn version() -> &'static str {
    env!("CARGO_PKG_VERSION")
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("SpikeflowError", m.py().get_type::<SpikeflowError>())?;
    m.add_class::<EventReader>()?;
    m.add_class::<net::FlowNet>()?;
    for f in [
        wrap_pyfunction!(read, m)?,
        wrap_pyfunction!(slices, m)?,
        wrap_pyfunction!(count_images, m)?,
        wrap_pyfunction!(timestamp_image, m)?,
        wrap_pyfunction!(voxel_grid, m)?,
        wrap_pyfunction!(spike_tensor, m)?,
        wrap_pyfunction!(high_pass, m)?,
        wrap_pyfunction!(leaky, m)?,
        wrap_pyfunction!(simulate, m)?,
        wrap_pyfunction!(flow_metrics, m)?,
        wrap_pyfunction!(event_pixels, m)?,
        wrap_pyfunction!(warp_quality, m)?,
        wrap_pyfunction!(version, m)?,
    ] {
        m.add_function(f)?;
    }
    Ok(())
}
