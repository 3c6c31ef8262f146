//! `cargo xtask`: project automation. Each subcommand is a function.

mod ablation;
mod fetch;

use anyhow::Result;
use clap::{Parser, Subcommand};
use std::path::PathBuf;

#[derive(Parser)]
#[command(name = "xtask")]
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
    /// The slicing ablation; `--quality` is the slice-quality half (the SNN half comes
    /// with the network).
    AblationSlicing {
        #[arg(long)]
        quality: bool,
        /// One simulated second per recording instead of three.
        #[arg(long)]
        quick: bool,
        #[arg(long, default_value = "target/ablation-slicing")]
        out: PathBuf,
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
}

fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn main() -> Result<()> {
    match Cli::parse().cmd {
        Cmd::Datasets { dir } => {
            let root = repo_root();
            let m = flow_net::datasets::Manifest::load(&root.join("datasets.toml"))?;
            let dir = dir.unwrap_or_else(|| root.join(m.defaults.dir.as_deref().unwrap_or("data")));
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
            Ok(())
        }
        Cmd::Suite { names, dir } => {
            let root = repo_root();
            let m = flow_net::datasets::Manifest::load(&root.join("datasets.toml"))?;
            let dir = dir.unwrap_or_else(|| root.join(m.defaults.dir.as_deref().unwrap_or("data")));
            for n in &names {
                let p = flow_net::datasets::generate(m.get(n)?, &dir)?;
                println!("{n}: {}", p.display());
            }
            Ok(())
        }
        Cmd::AblationSlicing {
            quality,
            quick,
            out,
        } => {
            if !quality {
                anyhow::bail!(
                    "only --quality exists yet: the network half of the ablation needs flow-net"
                );
            }
            let root = repo_root();
            let out = if out.is_absolute() {
                out
            } else {
                root.join(out)
            };
            ablation::run(&root, &out, quick).map(|_| ())
        }
        Cmd::Fetch { names, dir } => {
            let root = repo_root();
            let m = flow_net::datasets::Manifest::load(&root.join("datasets.toml"))?;
            let dir = dir.unwrap_or_else(|| root.join(m.defaults.dir.as_deref().unwrap_or("data")));
            fetch::fetch(&m, &names, &dir)
        }
    }
}
