//! `cargo xtask`: project automation. This binary holds what needs no ML crates —
//! `fetch`, `suite` and `datasets` — so that downloading MVSEC or simulating a suite
//! does not build the network; every other command (regress, train-default,
//! reproduce-table1, ablation-slicing, torch-parity, baselines, ...) is in `xtask-lab`
//! (xtask/lab), which it builds and runs with the same arguments.

mod fetch;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use flow_datasets::Manifest;
use std::path::{Path, PathBuf};

#[derive(Parser)]
#[command(
    name = "cargo xtask",
    bin_name = "cargo xtask",
    after_help = "Reproduction, training and regression commands (baselines, regress, \
                  train-default, train-converted, reproduce-table1, ablation-slicing, \
                  torch-parity) run in xtask-lab, built on first use: \
                  `cargo xtask lab --help` lists them."
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// List the datasets of datasets.toml and whether their files are present.
    Datasets {
        #[arg(long)]
        dir: Option<PathBuf>,
    },
    /// Generate synthetic suites of datasets.toml with the simulator (RPG layout + GT).
    Suite {
        #[arg(required = true)]
        names: Vec<String>,
        #[arg(long)]
        dir: Option<PathBuf>,
    },
    /// Download datasets listed in datasets.toml (resumable, verified).
    Fetch {
        /// Dataset names from datasets.toml, e.g. indoor_flying1 outdoor_day2.
        #[arg(required = true)]
        names: Vec<String>,
        /// Where to put the files (default: `defaults.dir` of datasets.toml).
        #[arg(long)]
        dir: Option<PathBuf>,
    },
    /// A command of xtask-lab (`lab --help` lists them), built and run with these
    /// arguments.
    #[command(external_subcommand)]
    Lab(Vec<String>),
}

fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The repository's datasets.toml and the data folder (`dir`, else its default).
fn manifest(dir: Option<PathBuf>) -> Result<(Manifest, PathBuf)> {
    let root = repo_root();
    let m = Manifest::load(&root.join("datasets.toml"))?;
    let dir = dir.unwrap_or_else(|| root.join(m.defaults.dir.as_deref().unwrap_or("data")));
    Ok((m, dir))
}

fn list(m: &Manifest, dir: &Path) {
    let root = repo_root();
    for d in &m.datasets {
        let place = match &d.path {
            Some(p) if root.join(p).exists() => format!("local {p}"),
            Some(p) => format!("missing {p}"),
            None => {
                let have = d
                    .files
                    .iter()
                    .filter(|f| dir.join(&f.name).exists())
                    .count();
                format!("{have}/{} files in {}", d.files.len(), dir.display())
            }
        };
        let range = d
            .gt_range
            .map_or(String::new(), |[a, b]| format!(" GT [{a}, {b})"));
        let rows = d
            .score_rows
            .map_or(String::new(), |r| format!(" top {r} rows"));
        println!(
            "{:<24} {:<8} {:<6} {place}{range}{rows}",
            d.name,
            d.kind,
            d.role.as_deref().unwrap_or("-")
        );
    }
}

/// Runs `xtask-lab ARGS` through cargo, release, with this binary's `hdf5` feature, and
/// fails as it fails. `lab` as the first argument is dropped (`cargo xtask lab --help`).
fn lab(mut args: Vec<String>) -> Result<()> {
    if args.first().is_some_and(|a| a == "lab") {
        args.remove(0);
    }
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let mut cmd = std::process::Command::new(cargo);
    cmd.args(["run", "--release", "-q", "-p", "xtask-lab"]);
    if cfg!(feature = "hdf5") {
        cmd.args(["--features", "hdf5"]);
    }
    let status = cmd
        .arg("--")
        .args(&args)
        .current_dir(repo_root())
        .status()
        .context("running cargo for xtask-lab")?;
    if !status.success() {
        match status.code() {
            Some(code) => std::process::exit(code),
            None => bail!("xtask-lab was stopped by a signal"),
        }
    }
    Ok(())
}

fn main() -> Result<()> {
    match Cli::parse().cmd {
        Cmd::Datasets { dir } => {
            let (m, dir) = manifest(dir)?;
            list(&m, &dir);
            Ok(())
        }
        Cmd::Suite { names, dir } => {
            let (m, dir) = manifest(dir)?;
            for n in &names {
                let p = flow_datasets::generate(m.get(n)?, &dir, &flow_datasets::progress::Lines)?;
                println!("{n}: {}", p.display());
            }
            Ok(())
        }
        Cmd::Fetch { names, dir } => {
            let (m, dir) = manifest(dir)?;
            fetch::fetch(&m, &names, &dir)
        }
        Cmd::Lab(args) => lab(args),
    }
}

#[cfg(test)]
mod tests {
    /// `cargo xtask fetch` must not build the network: none of the ML crates is in this
    /// binary's dependency tree.
    #[test]
    fn the_light_binary_depends_on_no_ml_crate() {
        let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
        let out = std::process::Command::new(cargo)
            .args(["tree", "-p", "xtask", "-e", "normal", "--prefix", "none"])
            .args(["--offline", "--manifest-path"])
            .arg(super::repo_root().join("Cargo.toml"))
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let tree = String::from_utf8_lossy(&out.stdout);
        assert!(tree.contains("flow-datasets"), "{tree}");
        for ml in [
            "flow-net ",
            "stbp-autograd",
            "lif-core",
            "flow-losses",
            "flow-eval",
        ] {
            assert!(!tree.contains(ml), "xtask depends on {ml}:\n{tree}");
        }
    }
}
