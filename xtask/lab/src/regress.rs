//! `cargo xtask regress`: fixed-seed quick runs of simulation, slicing, a short training
//! and an evaluation of the shipped weights (both networks), compared against `tests/baselines/
//! regress.json` with the tolerances stated there; fails on a regression. `--bless`
//! rewrites the baselines (deliberately, in a commit that says why).

use anyhow::{Context, Result, bail};
use flow_net::data::{DataConfig, Sequence};
use flow_net::eval::{self, Engine};
use flow_net::progress::Quiet;
use flow_net::train::{TrainConfig, Trainer};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Baseline {
    pub value: f64,
    /// Allowed relative deviation.
    pub rel_tol: f64,
    pub what: String,
}

fn recording(preset: &str, size: u16, seed: u64, secs: f64) -> Result<dvs_events::Recording> {
    let sim = dvs_sim::Simulation::preset(preset, size, size, seed, secs, |_| {})?;
    Ok(sim.to_recording(&format!("regress-{preset}")))
}

/// The measured values, by name, with their tolerance and meaning.
#[derive(Default)]
struct Measures(BTreeMap<String, Baseline>);

impl Measures {
    fn put(&mut self, k: &str, value: f64, rel_tol: f64, what: &str) {
        self.0.insert(
            k.to_string(),
            Baseline {
                value,
                rel_tol,
                what: what.into(),
            },
        );
    }
}

/// The measured values, by name, with their tolerance and meaning.
pub fn measure(root: &Path) -> Result<BTreeMap<String, Baseline>> {
    let mut m = Measures::default();
    simulation_and_slicing(&mut m)?;
    // A 3-D room-flying sequence (the test suites' preset) both shipped networks run on.
    let room = recording("room-flying", 64, 7, 1.0)?;
    let protocol = eval::protocol_for("synthetic", "regress", 1);
    let (committed, shipped_seq) = shipped(&mut m, root, &room, &protocol)?;
    converted(&mut m, root, &room, &protocol)?;
    training(&mut m, committed, shipped_seq, protocol)?;
    Ok(m.0)
}

/// Fixed-seed simulations (2-D and 3-D) and the adaptive slicing of one.
fn simulation_and_slicing(m: &mut Measures) -> Result<()> {
    let rec = recording("indoor-flying", 64, 7, 0.5)?;
    let on = rec.events.iter().filter(|e| e.polarity.is_on()).count();
    m.put(
        "sim.events",
        rec.events.len() as f64,
        0.02,
        "events of 0.5 s of indoor-flying at 64 x 64, seed 7",
    );
    m.put(
        "sim.on_share",
        on as f64 / rec.events.len().max(1) as f64,
        0.02,
        "share of ON events",
    );
    let solid = recording("room-flying", 48, 7, 0.3)?;
    m.put(
        "sim3d.events",
        solid.events.len() as f64,
        0.02,
        "events of 0.3 s of the 3-D room-flying preset at 48 x 48, seed 7",
    );
    let gt = solid.flow.iter().flat_map(|f| f.u.iter().chain(f.v.iter()));
    let (sum, n) = gt
        .filter(|v| v.is_finite())
        .fold((0f64, 0usize), |(s, n), v| (s + f64::from(v.abs()), n + 1));
    m.put(
        "sim3d.gt_mean_abs",
        sum / n.max(1) as f64,
        0.01,
        "mean |u|, |v| of its ground truth between frames, px",
    );
    let seq = Sequence::from_recording("regress", &rec, DataConfig::default())?;
    let (per, _, ms) = seq.slice_stats();
    m.put(
        "slice.per_frame",
        per,
        0.05,
        "adaptive slices per frame pair",
    );
    m.put(
        "slice.mean_ms",
        ms,
        0.05,
        "mean adaptive slice duration, ms",
    );
    Ok(())
}

/// The shipped weights: their configuration is the committed one, and their accuracy and
/// activity on `room` sliced as they slice; returns the committed configuration and that
/// sequence.
fn shipped(
    m: &mut Measures,
    root: &Path,
    room: &dvs_events::Recording,
    protocol: &flow_eval::protocol::EvalConfig,
) -> Result<(TrainConfig, Sequence)> {
    let shipped =
        Trainer::resume(&root.join("weights/default")).context("loading weights/default")?;
    let committed = crate::repro::default_config(root)?;
    if shipped.config != crate::repro::ship(Trainer::new(committed.clone())?)?.config {
        bail!(
            "weights/default.* were not trained from configs/default.toml and shipped as \
             `cargo xtask train-default` does: run it"
        );
    }
    let shipped_seq = Sequence::from_recording("regress", room, committed.data)?;
    let r = eval::evaluate(
        &shipped.net,
        &shipped_seq,
        Engine::EventDriven,
        protocol,
        None,
        &Quiet,
    )?;
    let aee = r.metrics.map_or(f64::NAN, |a| a.aee);
    m.put(
        "eval.aee",
        aee,
        0.03,
        "AEE of the shipped weights on 1 s of room-flying at 64 x 64, seed 7, sliced as they are",
    );
    m.put(
        "eval.zero_aee",
        r.zero_flow.map_or(f64::NAN, |a| a.aee),
        0.02,
        "zero-flow AEE on it",
    );
    m.put(
        "eval.activity",
        r.energy.map_or(f64::NAN, |e| e.spike_activity),
        0.05,
        "spike activity",
    );
    Ok((committed, shipped_seq))
}

/// The shipped converted network: the committed twin configuration, converted as
/// `cargo xtask train-converted` does, and its accuracy on one slice per frame.
fn converted(
    m: &mut Measures,
    root: &Path,
    room: &dvs_events::Recording,
    protocol: &flow_eval::protocol::EvalConfig,
) -> Result<()> {
    let conv =
        Trainer::resume(&root.join("weights/converted")).context("loading weights/converted")?;
    let twin = Trainer::new(crate::repro::converted_twin_config(root)?)?;
    if conv.config != crate::repro::convert(&twin)?.config {
        bail!(
            "weights/converted.* are not {} converted as `cargo xtask train-converted` does: run it",
            crate::repro::CONVERTED_TWIN
        );
    }
    let per_frame = Sequence::from_recording("regress", room, conv.config.data)?;
    let r = eval::evaluate(
        &conv.net,
        &per_frame,
        Engine::EventDriven,
        protocol,
        None,
        &Quiet,
    )?;
    m.put(
        "eval.converted_aee",
        r.metrics.map_or(f64::NAN, |a| a.aee),
        0.03,
        "AEE of the shipped converted network on that sequence, one slice per frame",
    );
    m.put(
        "eval.converted_activity",
        r.energy.map_or(f64::NAN, |e| e.spike_activity),
        0.05,
        "spike activity of the shipped converted network",
    );
    Ok(())
}

/// A short fixed-seed training of a tiny network on the committed recipe.
fn training(
    m: &mut Measures,
    committed: TrainConfig,
    shipped_seq: Sequence,
    protocol: flow_eval::protocol::EvalConfig,
) -> Result<()> {
    let mut cfg: TrainConfig = committed;
    cfg.net.widths = [4, 6, 8, 8];
    cfg.net.height = 32;
    cfg.net.width = 32;
    cfg.batch = 2;
    cfg.epochs = 1;
    cfg.batches_per_epoch = Some(4);
    cfg.threads = 1;
    let dir = tempfile_dir()?;
    let mut t = Trainer::new(cfg)?;
    let val = [(shipped_seq.clone(), protocol)];
    t.train(std::slice::from_ref(&shipped_seq), &val, &dir, &Quiet)?;
    let _ = std::fs::remove_dir_all(&dir);
    m.put(
        "train.loss",
        t.log[0].train_loss,
        0.03,
        "mean loss of 4 steps of a tiny network, seed 1",
    );
    m.put(
        "train.val_loss",
        t.log[0].val_loss,
        0.03,
        "its validation loss",
    );
    Ok(())
}

fn tempfile_dir() -> Result<std::path::PathBuf> {
    let d = std::env::temp_dir().join(format!("spikeflow-regress-{}", std::process::id()));
    std::fs::create_dir_all(&d)?;
    Ok(d)
}

pub fn run(root: &Path, bless: bool) -> Result<()> {
    let path = root.join("tests/baselines/regress.json");
    let now = measure(root)?;
    if bless {
        let json = serde_json::to_string_pretty(&now)?;
        std::fs::create_dir_all(path.parent().unwrap_or(root))?;
        dvs_events::write_file(&path, |w| std::io::Write::write_all(w, json.as_bytes()))?;
        println!("blessed {} values into {}", now.len(), path.display());
        return Ok(());
    }
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("reading {} (create it with --bless)", path.display()))?;
    let base: BTreeMap<String, Baseline> = serde_json::from_str(&text)?;
    let mut bad = Vec::new();
    for (k, b) in &base {
        let Some(n) = now.get(k) else {
            bad.push(format!("{k}: no longer measured"));
            continue;
        };
        let dev = (n.value - b.value).abs() / b.value.abs().max(1e-12);
        let ok = dev <= b.rel_tol || (n.value.is_nan() && b.value.is_nan());
        println!(
            "{} {k:<18} {:>12.5} (baseline {:>12.5}, {:+.2} %, tolerance {:.1} %)  {}",
            if ok { "ok  " } else { "FAIL" },
            n.value,
            b.value,
            100.0 * (n.value - b.value) / b.value.abs().max(1e-12),
            100.0 * b.rel_tol,
            b.what
        );
        if !ok {
            bad.push(k.clone());
        }
    }
    if !bad.is_empty() {
        bail!("regression in {}", bad.join(", "));
    }
    println!("no regression ({} values)", base.len());
    Ok(())
}
