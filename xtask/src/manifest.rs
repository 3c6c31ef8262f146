//! `datasets.toml`: the project's list of datasets and their files.

use anyhow::{Context, Result};
use serde::Deserialize;
use std::path::Path;

#[derive(Debug, Deserialize, Default)]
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

#[derive(Debug, Deserialize)]
pub struct Manifest {
    #[serde(default)]
    pub defaults: Defaults,
    #[serde(rename = "dataset", default)]
    pub datasets: Vec<Dataset>,
}

impl Manifest {
    pub fn load(path: &Path) -> Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        toml::from_str(&text).with_context(|| format!("parsing {}", path.display()))
    }

    pub fn get(&self, name: &str) -> Result<&Dataset> {
        self.datasets
            .iter()
            .find(|d| d.name == name)
            .with_context(|| {
                let names: Vec<_> = self.datasets.iter().map(|d| d.name.as_str()).collect();
                format!(
                    "no dataset named `{name}` in datasets.toml (known: {})",
                    names.join(", ")
                )
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_repository_manifest_parses_and_names_the_paper_sequences() {
        let m = Manifest::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../datasets.toml"))
            .unwrap();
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
            assert!(dvs_sim::presets::PRESETS.contains(&p), "{}: {p}", d.name);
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
}
