//! The shipped checkpoints, compiled in from `weights/`: `default` (the SNN trained by
//! STBP from fresh weights, `cargo xtask train-default`) and `converted` (the spike-count
//! twin in signed neurons, `cargo xtask train-converted`). The demo and the Python
//! package load them with no file beside the binary.

use crate::error::{Error, Result};
use crate::train::Trainer;
use std::path::Path;

/// A shipped checkpoint: its stem and its three files (weights, optimiser state, TOML).
#[derive(Debug, Clone, Copy)]
pub struct Shipped {
    pub name: &'static str,
    pub files: [(&'static str, &'static [u8]); 3],
}

pub const DEFAULT: Shipped = Shipped {
    name: "default",
    files: [
        (
            "default.safetensors",
            include_bytes!("../../../weights/default.safetensors"),
        ),
        (
            "default.optim.safetensors",
            include_bytes!("../../../weights/default.optim.safetensors"),
        ),
        (
            "default.toml",
            include_bytes!("../../../weights/default.toml"),
        ),
    ],
};

pub const CONVERTED: Shipped = Shipped {
    name: "converted",
    files: [
        (
            "converted.safetensors",
            include_bytes!("../../../weights/converted.safetensors"),
        ),
        (
            "converted.optim.safetensors",
            include_bytes!("../../../weights/converted.optim.safetensors"),
        ),
        (
            "converted.toml",
            include_bytes!("../../../weights/converted.toml"),
        ),
    ],
};

/// The shipped checkpoint called `name`.
pub fn by_name(name: &str) -> Result<Shipped> {
    [DEFAULT, CONVERTED]
        .into_iter()
        .find(|s| s.name == name)
        .ok_or_else(|| {
            Error::Config(format!(
                "no shipped network {name:?}; shipped are \"default\" and \"converted\""
            ))
        })
}

impl Shipped {
    /// Writes the files into `dir` (created if missing; each written atomically) and
    /// loads the checkpoint from them.
    pub fn unpack(&self, dir: &Path) -> Result<Trainer> {
        std::fs::create_dir_all(dir).map_err(|e| Error::file(dir, e.to_string()))?;
        for (file, bytes) in self.files {
            dvs_events::write_file(&dir.join(file), |w| std::io::Write::write_all(w, bytes))?;
        }
        Trainer::resume(&dir.join(self.name))
    }
}
