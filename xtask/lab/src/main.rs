//! `cargo xtask`'s reproduction, training and regression tasks, which need the ML crates:
//! the light `xtask` binary (fetch, suite, datasets) builds and runs this one for them.
//! Each subcommand is a function.

mod ablation;
mod parity;
mod regress;
mod repro;

use anyhow::Result;
use clap::{Parser, Subcommand};
use std::path::{Path, PathBuf};

#[derive(Parser)]
#[command(name = "cargo xtask", bin_name = "cargo xtask")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Zero flow and HPF + Lucas-Kanade on every frame pair of the named suites.
    Baselines {
        #[arg(required = true)]
        names: Vec<String>,
        /// A datasets.toml of your own for the names (as `spikeflow eval --datasets`).
        #[arg(long)]
        datasets: Option<PathBuf>,
    },
    /// Fixed-seed quick runs against tests/baselines/regress.json; --bless rewrites it.
    Regress {
        #[arg(long)]
        bless: bool,
    },
    /// Train the shipped default network (configs/default.toml) into weights/default.*.
    TrainDefault,
    /// Train the 4-level spike-count twin (configs/twin-count-levels.toml) and ship it
    /// converted to signed spiking neurons with the event gate 4:15 as weights/converted.*.
    TrainConverted,
    /// The SNN paper's Table 1 (and Table 2) on MVSEC if fetched, else on the simulator.
    ReproduceTable1 {
        /// A few minutes instead of the full budget.
        #[arg(long)]
        quick: bool,
        /// Evaluate this checkpoint as the adaptive-slice SNN instead of training one.
        #[arg(long)]
        checkpoint: Option<PathBuf>,
        #[arg(long, default_value = "target/reproduce-table1")]
        out: PathBuf,
    },
    /// The slicing ablation: slice quality (slicing paper) and the network trained on
    /// constant-time vs adaptive slices (SNN paper Table 3), one report.
    AblationSlicing {
        /// Only the slice-quality half.
        #[arg(long)]
        quality: bool,
        /// Only the network half.
        #[arg(long)]
        network: bool,
        /// One simulated second per recording instead of three.
        #[arg(long)]
        quick: bool,
        /// The network half's training recipe.
        #[arg(long, value_enum, default_value = "shipped")]
        recipe: repro::Recipe,
        /// The network half's epochs (default: the recipe's own; `--quick`: 3).
        #[arg(long)]
        epochs: Option<usize>,
        /// The network half's slicings (per-frame, adaptive, motion), comma-separated.
        #[arg(
            long,
            value_delimiter = ',',
            default_value = "per-frame,adaptive,motion"
        )]
        slicings: Vec<String>,
        #[arg(long, default_value = "target/ablation-slicing")]
        out: PathBuf,
    },
    /// Our STBP trainer beside a PyTorch one (xtask/torch_parity.py) on the same weights
    /// and batches: step-0 gradients and the loss curve must agree. Skipped without torch
    /// (the Python in TORCH_PYTHON, else python3).
    TorchParity {
        #[arg(long, default_value_t = 100)]
        steps: usize,
        #[arg(long, default_value = "target/torch-parity")]
        out: PathBuf,
        /// Only this preset (small, wide, shipped, shipped-trained or blurred-trained); all
        /// when absent.
        #[arg(long)]
        preset: Option<String>,
    },
}

fn absolute(root: &Path, p: PathBuf) -> PathBuf {
    if p.is_absolute() { p } else { root.join(p) }
}

fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn main() -> Result<()> {
    match Cli::parse().cmd {
        Cmd::Baselines { names, datasets } => {
            repro::baselines(&repo_root(), &names, datasets.as_deref())
        }
        Cmd::TrainDefault => repro::train_default(&repo_root()),
        Cmd::TrainConverted => repro::train_converted(&repo_root()),
        Cmd::Regress { bless } => regress::run(&repo_root(), bless),
        Cmd::TorchParity { steps, out, preset } => {
            let root = repo_root();
            let python = std::env::var("TORCH_PYTHON").unwrap_or_else(|_| "python3".into());
            parity::run(
                &root,
                steps,
                &absolute(&root, out),
                &python,
                preset.as_deref(),
            )
        }
        Cmd::ReproduceTable1 {
            quick,
            checkpoint,
            out,
        } => {
            let root = repo_root();
            repro::reproduce_table1(&root, &absolute(&root, out), quick, checkpoint).map(|_| ())
        }
        Cmd::AblationSlicing {
            quality,
            network,
            quick,
            recipe,
            epochs,
            slicings,
            out,
        } => {
            let root = repo_root();
            let out = absolute(&root, out);
            let (q, n) = if quality || network {
                (quality, network)
            } else {
                (true, true)
            };
            let mut parts = Vec::new();
            if q {
                parts.push(ablation::run(&root, &out, quick)?);
            }
            if n {
                parts.push(repro::ablation_network(
                    &root, &out, quick, recipe, epochs, &slicings,
                )?);
            }
            let mut report = String::from("# Slicing ablation\n\n");
            for p in &parts {
                report += &std::fs::read_to_string(p)?;
                report += "\n";
            }
            let p = out.join("ablation.md");
            dvs_events::write_file(&p, |w| std::io::Write::write_all(w, report.as_bytes()))?;
            println!("report: {}", p.display());
            Ok(())
        }
    }
}
