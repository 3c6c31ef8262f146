//! `cargo xtask suite`: generates the simulator's suites listed in datasets.toml.

use crate::manifest::Dataset;
use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};

/// Simulates `d` and writes it under `dir/<name>` in the RPG layout with its GT.
pub fn generate(d: &Dataset, dir: &Path) -> Result<PathBuf> {
    if d.kind != "synthetic" {
        bail!("{} is not a synthetic suite (kind = {})", d.name, d.kind);
    }
    let need = |what: &str| format!("{}: missing `{what}` in datasets.toml", d.name);
    let preset = d.preset.as_deref().with_context(|| need("preset"))?;
    let seed = d.seed.with_context(|| need("seed"))?;
    let duration = d.duration.with_context(|| need("duration"))?;
    let (w, h) = (d.width.unwrap_or(346), d.height.unwrap_or(260));
    let scene = dvs_sim::presets::preset(preset, w, h, seed)?;
    let cfg = dvs_sim::SensorConfig {
        seed,
        ..dvs_sim::SensorConfig::default()
    };
    let bar = indicatif::ProgressBar::new(1000);
    bar.set_message(d.name.clone());
    let sim = dvs_sim::Simulation::run_with_progress(scene, &cfg, duration, |f| {
        bar.set_position((f * 1000.0) as u64)
    })?;
    bar.finish_and_clear();
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    Ok(dvs_sim::output::write(
        &sim,
        &dir.join(&d.name),
        dvs_sim::output::OutFormat::Rpg,
    )?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::manifest::Manifest;

    #[test]
    fn a_suite_entry_generates_a_readable_recording_with_gt() {
        let m: Manifest = toml::from_str(
            "[[dataset]]\nname = \"tiny\"\nkind = \"synthetic\"\npreset = \"shapes\"\nseed = 3\nduration = 0.2\nwidth = 48\nheight = 40\n",
        )
        .unwrap();
        let d = tempfile::tempdir().unwrap();
        let p = generate(m.get("tiny").unwrap(), d.path()).unwrap();
        let rec = dvs_events::Recording::open(&p).unwrap();
        assert_eq!(rec.resolution, dvs_events::Resolution::new(48, 40));
        assert!(!rec.events.is_empty());
        assert_eq!(rec.flow.len(), rec.frames.len() - 1);
        let bad: Manifest =
            toml::from_str("[[dataset]]\nname = \"x\"\nkind = \"synthetic\"\n").unwrap();
        assert!(
            generate(bad.get("x").unwrap(), d.path())
                .unwrap_err()
                .to_string()
                .contains("preset")
        );
    }
}
