//! `datasets.toml`: the project's datasets (MVSEC sequences, the real recordings, the
//! simulator's suites), and opening one by name, or a user's recording by path (a file,
//! a folder, or a list file of them). A synthetic suite is simulated on first use and
//! written under the data folder in the RPG layout with its ground truth. Cutting an
//! opened recording into training samples is flow-net's (`flow_net::datasets::cut`);
//! this crate has no ML dependencies, so `cargo xtask fetch` and `suite` build without
//! them.

mod error;
pub mod progress;

use dvs_events::Recording;
pub use error::{Error, Result};
use progress::Progress;
use serde::Deserialize;
use std::path::{Path, PathBuf};

#[derive(Debug, Deserialize, Default, Clone)]
pub struct Defaults {
    pub dir: Option<String>,
}

#[derive(Debug, Deserialize, Clone)]
pub struct FileEntry {
    pub name: String,
    pub url: Option<String>,
    pub size: Option<u64>,
    pub sha256: Option<String>,
}

#[derive(Debug, Deserialize, Clone)]
pub struct Dataset {
    pub name: String,
    pub kind: String,
    #[serde(default)]
    pub role: Option<String>,
    #[serde(default)]
    pub path: Option<String>,
    #[serde(default)]
    pub files: Vec<FileEntry>,
    #[serde(default)]
    pub gt_range: Option<[u32; 2]>,
    #[serde(default)]
    pub score_rows: Option<u32>,
    /// Synthetic suites: simulator preset, seed, seconds and size.
    #[serde(default)]
    pub preset: Option<String>,
    #[serde(default)]
    pub seed: Option<u64>,
    #[serde(default)]
    pub duration: Option<f64>,
    #[serde(default)]
    pub width: Option<u16>,
    #[serde(default)]
    pub height: Option<u16>,
}

#[derive(Debug, Deserialize, Clone)]
pub struct Manifest {
    #[serde(default)]
    pub defaults: Defaults,
    #[serde(rename = "dataset", default)]
    pub datasets: Vec<Dataset>,
    /// The folder the manifest's relative paths (`path`, `defaults.dir`) start from: the
    /// manifest file's own.
    #[serde(skip)]
    pub root: PathBuf,
    /// The file it was read from, for messages.
    #[serde(skip)]
    pub file: PathBuf,
}

impl Manifest {
    /// A manifest file (the repository's `datasets.toml`, or a user's of the same form).
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::file(path, e))?;
        let mut m: Manifest = toml::from_str(&text).map_err(|e| Error::file(path, e))?;
        m.root = path
            .parent()
            .map_or_else(|| PathBuf::from("."), Path::to_path_buf);
        m.file = path.to_path_buf();
        Ok(m)
    }

    /// The repository's `datasets.toml`.
    pub fn repository() -> Result<Self> {
        Self::load(&repo_root().join("datasets.toml"))
    }

    pub fn get(&self, name: &str) -> Result<&Dataset> {
        self.datasets
            .iter()
            .find(|d| d.name == name)
            .ok_or_else(|| {
                let names: Vec<_> = self.datasets.iter().map(|d| d.name.as_str()).collect();
                Error::Manifest(format!(
                    "no dataset named `{name}` in {} (known: {}), and no file or folder of \
                     that name",
                    self.source(),
                    names.join(", ")
                ))
            })
    }

    /// The manifest's file for messages (`datasets.toml` when built in memory).
    fn source(&self) -> String {
        if self.file.as_os_str().is_empty() {
            "datasets.toml".into()
        } else {
            self.file.display().to_string()
        }
    }

    /// The data folder: `dir`, or `defaults.dir` relative to the manifest.
    pub fn data_dir(&self, dir: Option<&Path>) -> PathBuf {
        dir.map(Path::to_path_buf).unwrap_or_else(|| {
            self.root
                .join(self.defaults.dir.as_deref().unwrap_or("data"))
        })
    }

    /// What a `--data` item names: a dataset of this manifest, else an existing
    /// recording (file or folder), else a list file (one recording per line, relative
    /// to the list's folder; `#` starts a comment), expanded.
    pub fn resolve(&self, item: &str) -> Result<Vec<Source>> {
        if self.datasets.iter().any(|d| d.name == item) {
            return Ok(vec![Source::Named(item.to_string())]);
        }
        let path = Path::new(item);
        if !path.exists() {
            self.get(item)?;
        }
        if path.is_dir() || dvs_events::detect(path).is_ok() {
            return Ok(vec![Source::Path(path.to_path_buf())]);
        }
        let text = std::fs::read_to_string(path)
            .map_err(|e| Error::file(path, format!("neither a recording nor a list file: {e}")))?;
        let base = path.parent().unwrap_or(Path::new("."));
        let mut out = Vec::new();
        for (i, line) in text.lines().enumerate() {
            let entry = line.split('#').next().unwrap_or("").trim();
            if entry.is_empty() {
                continue;
            }
            let p = base.join(entry);
            if !(p.is_dir() || dvs_events::detect(&p).is_ok()) {
                return Err(Error::file(
                    path,
                    format!("line {}: {} is not a recording", i + 1, p.display()),
                ));
            }
            out.push(Source::Path(p));
        }
        if out.is_empty() {
            return Err(Error::file(path, "a list file naming no recording"));
        }
        Ok(out)
    }
}

/// A dataset named in a manifest, or a recording given by path.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Source {
    Named(String),
    Path(PathBuf),
}

impl Source {
    /// The name reports give it: the dataset's, or the path.
    pub fn label(&self) -> String {
        match self {
            Source::Named(n) => n.clone(),
            Source::Path(p) => p.display().to_string(),
        }
    }
}

/// The repository root (this crate lives in `crates/flow-datasets`).
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Simulates a synthetic suite entry, reporting to `progress`.
pub fn simulate(d: &Dataset, progress: &dyn Progress) -> Result<dvs_sim::Simulation> {
    if d.kind != "synthetic" {
        return Err(Error::Manifest(format!(
            "{} is not a synthetic suite (kind = {})",
            d.name, d.kind
        )));
    }
    let need =
        |what: &str| Error::Manifest(format!("{}: missing `{what}` in datasets.toml", d.name));
    let preset = d.preset.as_deref().ok_or_else(|| need("preset"))?;
    let seed = d.seed.ok_or_else(|| need("seed"))?;
    let duration = d.duration.ok_or_else(|| need("duration"))?;
    let (w, h) = (d.width.unwrap_or(346), d.height.unwrap_or(260));
    progress.begin(&format!("simulating {}", d.name), 1000);
    let sim = dvs_sim::Simulation::preset(preset, w, h, seed, duration, |f| {
        progress.at((f * 1000.0) as u64, "")
    })?;
    progress.end();
    Ok(sim)
}

/// Simulates `d` and writes it under `dir/<name>` in the RPG layout with its GT,
/// replacing what is there (`cargo xtask suite`).
pub fn generate(d: &Dataset, dir: &Path, progress: &dyn Progress) -> Result<PathBuf> {
    let sim = simulate(d, progress)?;
    std::fs::create_dir_all(dir).map_err(|e| Error::file(dir, e))?;
    Ok(dvs_sim::output::write(
        &sim,
        &dir.join(&d.name),
        dvs_sim::output::OutFormat::Rpg,
        dvs_events::Overwrite::Replace,
    )?)
}

/// [`generate`] for a suite that is not on disk: the folder is written under a name of
/// this writer's own and renamed into place, and a rename onto a folder that another
/// process wrote meanwhile (the same seeded simulation) keeps theirs, so processes that
/// open a suite at once never read a folder while it is replaced.
fn generate_missing(d: &Dataset, dir: &Path) -> Result<PathBuf> {
    // A temporary sibling's name, so that `dvs_events::stale_temps` finds what a killed
    // writer left.
    let own = dvs_events::temp_sibling(&dir.join(&d.name))
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .ok_or_else(|| Error::Manifest(format!("{}: no folder name", d.name)))?;
    progress::Lines.note(&format!("simulating {} (first use)", d.name));
    let written = generate(
        &Dataset {
            name: own,
            ..d.clone()
        },
        dir,
        &progress::Quiet,
    )?;
    let target = dir.join(&d.name);
    match std::fs::rename(&written, &target) {
        Ok(()) => Ok(target),
        Err(_) if target.join("events.txt").exists() => {
            let _ = std::fs::remove_dir_all(&written);
            Ok(target)
        }
        Err(e) => Err(Error::file(&target, e)),
    }
}

/// Where a dataset's recording is (or would be): the local path (relative to the
/// manifest `root`), the suite's folder, or MVSEC's `<name>_data.hdf5` in the data folder.
pub fn recording_path(d: &Dataset, root: &Path, dir: &Path) -> PathBuf {
    match (&d.path, d.kind.as_str()) {
        (Some(p), _) => root.join(p),
        (None, "synthetic") => dir.join(&d.name),
        _ => d
            .files
            .iter()
            .find(|f| f.name.ends_with("_data.hdf5"))
            .map_or_else(|| dir.join(&d.name), |f| dir.join(&f.name)),
    }
}

/// Opens a dataset by name, simulating a synthetic suite first if it is not on disk.
/// MVSEC sequences must have been fetched (`cargo xtask fetch NAME`) and need the
/// `hdf5` feature.
pub fn open(m: &Manifest, name: &str, dir: &Path) -> Result<Recording> {
    let d = m.get(name)?;
    let path = recording_path(d, &m.root, dir);
    if d.kind == "synthetic" && !path.exists() {
        generate_missing(d, dir)?;
    }
    if !path.exists() {
        return Err(Error::file(
            &path,
            format!("dataset `{name}` is not here; `cargo xtask fetch {name}` downloads it"),
        ));
    }
    Ok(Recording::open(&path)?)
}

/// A `--data` source opened: its recording, the label reports give it and its kind
/// (`mvsec`, `synthetic`, `real`, ...: which protocol scores it).
#[derive(Debug, Clone)]
pub struct Opened {
    pub label: String,
    pub kind: String,
    pub recording: Recording,
}

/// Opens a source: a named dataset as [`open`] does; a path as a recording, its ground
/// truth found beside it ([`dvs_events::ground_truth_path`]) or read from `gt`, which
/// must match the sensor's size.
pub fn open_source(m: &Manifest, src: &Source, dir: &Path, gt: Option<&Path>) -> Result<Opened> {
    let (label, kind, mut recording) = match src {
        Source::Named(n) => (n.clone(), m.get(n)?.kind.clone(), open(m, n, dir)?),
        Source::Path(p) => {
            let rec = Recording::open(p)?;
            let kind = match rec.format {
                dvs_events::Format::Mvsec => "mvsec",
                _ => "recording",
            };
            (src.label(), kind.to_string(), rec)
        }
    };
    if let Some(g) = gt {
        // MVSEC's reader rule (GT frame 0 replaced by frame 1) is for MVSEC's files only.
        let opts = dvs_events::gt_npz::GtOptions {
            replace_first: recording.format == dvs_events::Format::Mvsec,
        };
        let flow = dvs_events::read_ground_truth(g, opts)?;
        let res = recording.resolution;
        let want = (res.height as usize, res.width as usize);
        if let Some((i, f)) = flow.iter().enumerate().find(|(_, f)| f.u.dim() != want) {
            return Err(Error::file(
                g,
                format!(
                    "flow field {i} is {:?} (rows, cols), the recording {label} {}x{}",
                    f.u.dim(),
                    res.width,
                    res.height
                ),
            ));
        }
        recording.flow = flow;
    }
    Ok(Opened {
        label,
        kind,
        recording,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_repository_manifest_parses_and_names_the_paper_sequences() {
        let m = Manifest::repository().unwrap();
        for s in [
            "outdoor_day2",
            "indoor_flying1",
            "indoor_flying2",
            "indoor_flying3",
            "outdoor_day1",
        ] {
            let d = m.get(s).unwrap();
            assert_eq!(d.kind, "mvsec");
            assert!(
                d.files
                    .iter()
                    .all(|f| f.url.as_deref().is_some_and(|u| u.ends_with(&f.name)))
            );
        }
        assert_eq!(m.get("indoor_flying1").unwrap().gt_range, Some([60, 1340]));
        assert_eq!(m.get("outdoor_day1").unwrap().score_rows, Some(190));
        assert!(m.get("nope").is_err());
        for d in m.datasets.iter().filter(|d| d.kind == "synthetic") {
            let p = d.preset.as_deref().unwrap();
            assert!(dvs_sim::preset_names().contains(&p), "{}: {p}", d.name);
            assert!(
                d.seed.is_some()
                    && d.duration.unwrap() > 0.0
                    && d.width.is_some()
                    && d.height.is_some()
            );
        }
        assert_eq!(
            m.get("sim-outdoor_day2").unwrap().role.as_deref(),
            Some("train")
        );
    }

    #[test]
    fn a_suite_entry_is_simulated_on_first_open_and_read_back() {
        let m: Manifest = toml::from_str(
            "[[dataset]]\nname = \"tiny\"\nkind = \"synthetic\"\npreset = \"shapes\"\nseed = 3\nduration = 0.2\nwidth = 48\nheight = 40\n",
        )
        .unwrap();
        let d = tempfile::tempdir().unwrap();
        let rec = open(&m, "tiny", d.path()).unwrap();
        assert!(d.path().join("tiny").exists());
        assert_eq!(rec.resolution, dvs_events::Resolution::new(48, 40));
        assert!(!rec.events.is_empty());
        assert_eq!(rec.flow.len(), rec.frames.len() - 1);
        let again = open(&m, "tiny", d.path()).unwrap();
        assert_eq!(again.events.len(), rec.events.len());
        // Simulated again as missing, or by two openers at once, the folder in place stays and no
        // folder of a writer is left behind.
        use std::os::unix::fs::MetadataExt;
        let inode = || std::fs::metadata(d.path().join("tiny")).unwrap().ino();
        let before = inode();
        generate_missing(m.get("tiny").unwrap(), d.path()).unwrap();
        assert_eq!(inode(), before);
        let fresh = tempfile::tempdir().unwrap();
        let counts: Vec<usize> = std::thread::scope(|s| {
            let runs: Vec<_> = (0..2)
                .map(|_| s.spawn(|| open(&m, "tiny", fresh.path()).unwrap().events.len()))
                .collect();
            runs.into_iter().map(|r| r.join().unwrap()).collect()
        });
        assert_eq!(counts, vec![rec.events.len(); 2]);
        for dir in [d.path(), fresh.path()] {
            let names: Vec<_> = std::fs::read_dir(dir)
                .unwrap()
                .map(|e| e.unwrap().file_name())
                .collect();
            assert_eq!(names, vec![std::ffi::OsString::from("tiny")], "{dir:?}");
        }
        let bad: Manifest =
            toml::from_str("[[dataset]]\nname = \"x\"\nkind = \"synthetic\"\n").unwrap();
        assert!(
            generate(bad.get("x").unwrap(), d.path(), &progress::Quiet)
                .unwrap_err()
                .to_string()
                .contains("preset")
        );
        let missing: Manifest =
            toml::from_str("[[dataset]]\nname = \"m\"\nkind = \"mvsec\"\n").unwrap();
        assert!(
            open(&missing, "m", d.path())
                .unwrap_err()
                .to_string()
                .contains("xtask fetch")
        );
    }
}
