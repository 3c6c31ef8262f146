//! Writing a simulation in the formats the `dvs-events` readers open, with its ground
//! truth (MVSEC's `flow_dist` conventions: displacement between consecutive APS frames for
//! dt = 1, across four frame gaps for dt = 4; NaN where invalid), the scene and the sensor
//! configuration as TOML, so a recording says how it was made. Beside them,
//! `frame_truth.npz` holds per APS frame its timestamp `t` (µs), the sharp edge map
//! `edges` (u8, log-intensity gradient above 0.2 per pixel) and, for 3-D scenes, the
//! camera-frame `depth` in metres (float32, inf where the pixel sees the sky).

use crate::Simulation;
use crate::error::{Error, Result};
use dvs_events::aedat::{Compression, write_aedat};
use dvs_events::gt_npz::write_gt_npz;
use dvs_events::{AtomicDir, Overwrite, rpg::write_rpg, write_file};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Output layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutFormat {
    /// RPG directory; GT as `flow_gt.npz` (dt = 1) and `flow_gt_dt4.npz` inside it.
    Rpg,
    /// A directory with `events.aedat4` and the same GT files.
    Aedat4,
    /// A directory with `events.npz` (see `dvs_events::npz_rec`) and the same GT files.
    Npz,
    /// A directory with `<name>_data.hdf5`, `<name>_gt.hdf5` (dt = 1) and
    /// `<name>_gt_flow_dist_dt4.npz` (feature `hdf5`).
    Mvsec,
}

fn text(dir: &Path, name: &str, s: &str) -> Result<()> {
    Ok(write_file(&dir.join(name), |w| w.write_all(s.as_bytes()))?)
}

/// Writes `sim` to `path` (a directory, written atomically; a non-empty one is refused
/// unless `overwrite` replaces it). Returns the path a reader should open: the directory
/// for RPG, the file inside it otherwise.
pub fn write(
    sim: &Simulation,
    path: &Path,
    format: OutFormat,
    overwrite: Overwrite,
) -> Result<PathBuf> {
    let dir = AtomicDir::create(path, overwrite)?;
    let root = dir.path().to_path_buf();
    let res = sim.resolution();
    let dt1 = sim.frame_flows(1);
    let dt4 = sim.frame_flows(4);
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "sim".into());
    let open = match format {
        OutFormat::Rpg => {
            write_rpg_into(&root, sim)?;
            write_gt_npz(&root.join("flow_gt.npz"), &dt1)?;
            path.to_path_buf()
        }
        OutFormat::Aedat4 => {
            write_aedat(
                &root.join("events.aedat4"),
                res,
                Compression::Lz4,
                &sim.events,
                &sim.frames,
                &sim.imu,
            )?;
            write_gt_npz(&root.join("flow_gt.npz"), &dt1)?;
            path.join("events.aedat4")
        }
        OutFormat::Npz => {
            dvs_events::npz_rec::write_npz_recording(
                &root.join("events.npz"),
                res,
                &sim.events,
                &sim.frames,
                &sim.imu,
            )?;
            write_gt_npz(&root.join("flow_gt.npz"), &dt1)?;
            path.join("events.npz")
        }
        OutFormat::Mvsec => {
            #[cfg(feature = "hdf5")]
            {
                use dvs_events::mvsec::{Camera, write_gt_hdf5, write_mvsec_data};
                write_mvsec_data(
                    &root.join(format!("{name}_data.hdf5")),
                    Camera::Left,
                    res,
                    &sim.events,
                    &sim.frames,
                    &sim.imu,
                )?;
                write_gt_hdf5(&root.join(format!("{name}_gt.hdf5")), Camera::Left, &dt1)?;
                path.join(format!("{name}_data.hdf5"))
            }
            #[cfg(not(feature = "hdf5"))]
            {
                return Err(Error::Config(
                    "MVSEC output needs the `hdf5` feature".into(),
                ));
            }
        }
    };
    let dt4_name = if format == OutFormat::Mvsec {
        format!("{name}_gt_flow_dist_dt4.npz")
    } else {
        "flow_gt_dt4.npz".into()
    };
    write_gt_npz(&root.join(dt4_name), &dt4)?;
    write_frame_truth(&root.join("frame_truth.npz"), sim)?;
    text(&root, "scene.toml", &sim.renderer.to_toml()?)?;
    text(
        &root,
        "sensor.toml",
        &toml::to_string(&sim.config).map_err(|e| Error::Toml(e.to_string()))?,
    )?;
    text(
        &root,
        "simulation.toml",
        &format!(
            "duration_s = {}\nevents = {}\nframes = {}\nsteps = {}\n",
            sim.duration,
            sim.events.len(),
            sim.frames.len(),
            sim.steps
        ),
    )?;
    dir.commit()?;
    Ok(open)
}

/// The RPG folder's files of `sim`, written in `root`'s own child (write_rpg refuses an
/// existing folder) and moved up into `root`.
fn write_rpg_into(root: &Path, sim: &Simulation) -> Result<()> {
    let inner = root.join("rec");
    write_rpg(
        &inner,
        &sim.events,
        &sim.frames,
        &sim.imu,
        Overwrite::Refuse,
    )?;
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| dvs_events::Error::Io { path, source }
    };
    for e in std::fs::read_dir(&inner).map_err(io(&inner))? {
        let e = e.map_err(io(&inner))?;
        std::fs::rename(e.path(), root.join(e.file_name())).map_err(io(&e.path()))?;
    }
    std::fs::remove_dir(&inner).map_err(io(&inner))?;
    Ok(())
}

/// Edge maps (and depth maps, for a 3-D scene) at every APS frame's time.
fn write_frame_truth(path: &Path, sim: &Simulation) -> Result<()> {
    use ndarray::{Array1, Array3, Axis};
    let res = sim.resolution();
    let (h, w, n) = (res.height as usize, res.width as usize, sim.frames.len());
    let ts: Array1<i64> = sim.frames.iter().map(|f| f.t).collect();
    let mut edges = Array3::<u8>::zeros((n, h, w));
    let solid = matches!(sim.renderer, crate::World::Solid(_));
    let mut depth = solid.then(|| Array3::<f32>::zeros((n, h, w)));
    for (i, f) in sim.frames.iter().enumerate() {
        let t = f.t as f64 * 1e-6;
        edges
            .index_axis_mut(Axis(0), i)
            .assign(&sim.renderer.edge_map(t, 0.2).mapv(u8::from));
        if let (Some(d), Some(m)) = (depth.as_mut(), sim.renderer.depth(t)) {
            d.index_axis_mut(Axis(0), i).assign(&m);
        }
    }
    let io = |e: String| {
        Error::Events(dvs_events::Error::Io {
            path: path.to_path_buf(),
            source: std::io::Error::other(e),
        })
    };
    let file = std::fs::File::create(path).map_err(|e| io(e.to_string()))?;
    let mut z = ndarray_npy::NpzWriter::new_compressed(file);
    z.add_array("t", &ts).map_err(|e| io(e.to_string()))?;
    z.add_array("edges", &edges)
        .map_err(|e| io(e.to_string()))?;
    if let Some(d) = &depth {
        z.add_array("depth", d).map_err(|e| io(e.to_string()))?;
    }
    z.finish().map_err(|e| io(e.to_string()))?;
    Ok(())
}

/// What `frame_truth.npz` holds: per APS frame its time, edge map and (3-D scenes) depth.
#[derive(Debug, Clone)]
pub struct FrameTruth {
    pub t: ndarray::Array1<i64>,
    pub edges: ndarray::Array3<u8>,
    pub depth: Option<ndarray::Array3<f32>>,
}

/// Reads a `frame_truth.npz` written by [`write`]; the arrays must agree in their frame
/// count and image size.
pub fn read_frame_truth(path: &Path) -> Result<FrameTruth> {
    let bad = |what: String| {
        Error::Events(dvs_events::Error::Io {
            path: path.to_path_buf(),
            source: std::io::Error::other(what),
        })
    };
    let file = std::fs::File::open(path).map_err(|e| bad(e.to_string()))?;
    let mut z = ndarray_npy::NpzReader::new(file).map_err(|e| bad(e.to_string()))?;
    let names = z.names().map_err(|e| bad(e.to_string()))?;
    let t: ndarray::Array1<i64> = z.by_name("t").map_err(|e| bad(format!("t: {e}")))?;
    let edges: ndarray::Array3<u8> = z.by_name("edges").map_err(|e| bad(format!("edges: {e}")))?;
    let depth: Option<ndarray::Array3<f32>> = if names.iter().any(|n| n.starts_with("depth")) {
        Some(z.by_name("depth").map_err(|e| bad(format!("depth: {e}")))?)
    } else {
        None
    };
    if edges.dim().0 != t.len() || depth.as_ref().is_some_and(|d| d.dim() != edges.dim()) {
        return Err(bad(format!(
            "{} times, edges {:?}, depth {:?}: shapes disagree",
            t.len(),
            edges.dim(),
            depth.as_ref().map(|d| d.dim())
        )));
    }
    Ok(FrameTruth { t, edges, depth })
}
