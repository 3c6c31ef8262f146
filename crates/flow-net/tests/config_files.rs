//! Training configurations read from files: overlays on a `base` file.
#![allow(clippy::unwrap_used)]

use flow_net::train::TrainConfig;
use std::path::Path;

fn write(dir: &Path, name: &str, text: &str) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn an_overlay_replaces_the_keys_it_states_and_keeps_the_rest() {
    let dir = tempfile::tempdir().unwrap();
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/default.toml");
    let base = TrainConfig::from_file(&shipped).unwrap();
    std::fs::create_dir(dir.path().join("exp")).unwrap();
    write(
        dir.path(),
        "base.toml",
        &std::fs::read_to_string(&shipped).unwrap(),
    );
    // Relative to the overlay's folder; a nested table merged key by key, an array
    // replaced whole; an overlay of an overlay.
    write(
        dir.path(),
        "exp/a.toml",
        "base = \"../base.toml\"\nlambda = 0.5\ntrain = [\"x\"]\n[net]\nv_th = 0.5\n",
    );
    let b = write(dir.path(), "exp/b.toml", "base = \"a.toml\"\nepochs = 7\n");
    let c = TrainConfig::from_file(&b).unwrap();
    let mut want = base.clone();
    want.lambda = 0.5;
    want.train = vec!["x".into()];
    want.net.spiking_mut().unwrap().lif.v_th = 0.5;
    want.epochs = 7;
    assert_eq!(c, want);
    assert_eq!(c.net.widths, base.net.widths);
}

#[test]
fn bad_overlays_are_errors_that_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let missing = write(dir.path(), "m.toml", "base = \"nowhere.toml\"\n");
    let err = TrainConfig::from_file(&missing).unwrap_err().to_string();
    assert!(err.contains("nowhere.toml"), "{err}");
    let cycle = write(dir.path(), "c.toml", "base = \"c.toml\"\n");
    let err = TrainConfig::from_file(&cycle).unwrap_err().to_string();
    assert!(err.contains("cycle"), "{err}");
    let number = write(dir.path(), "n.toml", "base = 3\n");
    let err = TrainConfig::from_file(&number).unwrap_err().to_string();
    assert!(err.contains("n.toml") && err.contains("string"), "{err}");
    let unknown = write(
        dir.path(),
        "u.toml",
        "base = \"c2.toml\"\nno_such_key = 1\n",
    );
    write(
        dir.path(),
        "c2.toml",
        &std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/default.toml"),
        )
        .unwrap(),
    );
    let err = TrainConfig::from_file(&unknown).unwrap_err().to_string();
    assert!(
        err.contains("u.toml") && err.contains("no_such_key"),
        "{err}"
    );
}

#[test]
fn a_malformed_config_names_the_file_and_the_line() {
    let dir = tempfile::tempdir().unwrap();
    let bad = write(dir.path(), "bad.toml", "epochs = 3\nlambda = = 1\n");
    let err = TrainConfig::from_file(&bad).unwrap_err().to_string();
    assert!(err.contains("bad.toml") && err.contains("line 2"), "{err}");
}

/// Every config that ships and every experiment's overlay reads as a training
/// configuration, its `base` chain included; an experiment's `datasets.toml` (a user's
/// datasets file, for `--datasets`) reads as one.
#[test]
fn every_shipped_and_experiment_config_reads() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut read = 0;
    for dir in ["configs", "experiments"] {
        let mut stack = vec![root.join(dir)];
        while let Some(d) = stack.pop() {
            for e in std::fs::read_dir(&d).unwrap() {
                let p = e.unwrap().path();
                if p.is_dir() {
                    stack.push(p);
                } else if p.file_name().is_some_and(|n| n == "datasets.toml") {
                    let m = flow_net::datasets::Manifest::load(&p)
                        .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
                    assert!(!m.datasets.is_empty(), "{}", p.display());
                } else if p.extension().is_some_and(|x| x == "toml") {
                    TrainConfig::from_file(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
                    read += 1;
                }
            }
        }
    }
    assert!(read > 100, "{read} configs");
}

/// The shipped one-pass SNN's config overlaid with `kind = "analog"` is its twin: one
/// step per slice is the twin's own single pass (the shipped analog readout is the
/// spiking network's, and is turned off). More steps per slice stay the spiking
/// network's, and are refused for the twin with the key named.
#[test]
fn a_one_pass_config_overlaid_with_the_analog_kind_is_its_twin() {
    let dir = tempfile::tempdir().unwrap();
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/default.toml");
    write(
        dir.path(),
        "base.toml",
        &std::fs::read_to_string(&shipped).unwrap(),
    );
    let twin = write(
        dir.path(),
        "twin.toml",
        "base = \"base.toml\"\n[net]\nkind = \"analog\"\ntwin_input = \"presence\"\nanalog_readout = false\n",
    );
    let c = TrainConfig::from_file(&twin).unwrap();
    assert_eq!(c.net.kind(), flow_net::Kind::Analog);
    let base = TrainConfig::from_file(&shipped).unwrap();
    assert_eq!(c.net.widths, base.net.widths);
    assert_eq!(c.net.input_bins, base.net.input_bins);
    let three = write(
        dir.path(),
        "three.toml",
        "base = \"twin.toml\"\n[net]\nslice_steps = 3\n",
    );
    let err = TrainConfig::from_file(&three).unwrap_err().to_string();
    assert!(err.contains("slice_steps 3"), "{err}");
}
