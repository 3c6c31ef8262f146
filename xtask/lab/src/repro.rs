//! `cargo xtask train-default`, `reproduce-table1` and the network half of
//! `ablation-slicing`: the SNN paper's Tables 1-3 on MVSEC when it is present, otherwise
//! on the simulator's train/test suites (labelled synthetic).

use anyhow::{Context, Result};
use flow_eval::metrics::Aggregate;
use flow_net::data::{Sequence, Slicing};
use flow_net::datasets::{self, Manifest};
use flow_net::eval::{self, Engine, SeqReport};
use flow_net::progress::Lines;
use flow_net::train::{Select, SelfSupervision, TrainConfig, Trainer, checkpoint_stem};
use flow_net::{FlowNet, Kind};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The simulator's stand-ins for MVSEC's Table 1 test sequences: the 3-D suites, rooms
/// for indoor_flying1-3 and a street for outdoor_day1 (the 2-D suites they replaced,
/// `sim-indoor_flying1-3` and `sim-outdoor_day1`, stay in datasets.toml beside them).
pub const SYNTHETIC_TESTS: [&str; 4] = [
    "sim3d-room_flying1",
    "sim3d-room_flying2",
    "sim3d-room_flying3",
    "sim3d-street_driving1",
];

/// The Table 1 sequences: MVSEC's training sequence and tests when all five are fetched
/// and this build reads HDF5, else no training sequence (training follows the
/// configuration's own list) and the simulator's stand-ins, [`SYNTHETIC_TESTS`].
pub fn sequences(m: &Manifest, dir: &Path) -> (Option<String>, Vec<String>) {
    let mvsec = [
        "outdoor_day2",
        "indoor_flying1",
        "indoor_flying2",
        "indoor_flying3",
        "outdoor_day1",
    ];
    let present = cfg!(feature = "hdf5")
        && mvsec.iter().all(|n| {
            m.get(n)
                .is_ok_and(|d| d.files.iter().all(|f| dir.join(&f.name).exists()))
        });
    let tests = if present {
        &mvsec[1..]
    } else {
        &SYNTHETIC_TESTS[..]
    };
    let tests = tests.iter().map(|s| s.to_string()).collect();
    (present.then(|| mvsec[0].to_string()), tests)
}

pub fn commit(root: &Path) -> String {
    std::process::Command::new("git")
        .args(["rev-parse", "--short", "HEAD"])
        .current_dir(root)
        .output()
        .ok()
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .map(|s| s.trim().to_string())
        .unwrap_or_default()
}

/// The committed default training configuration (the shipped network's).
pub fn default_config(root: &Path) -> Result<TrainConfig> {
    config(root, "configs/default.toml")
}

/// The paper's recipe as first shipped (adaptive slices, 1-ms steps): Table 1's and
/// Table 3's SNN rows and torch-parity's presets.
pub fn paper_config(root: &Path) -> Result<TrainConfig> {
    config(root, "configs/paper.toml")
}

/// The default run as shipped: its flow zeroed at pixels without an event in their 3 x 3
/// neighbourhood (event gate 1:1), which leaves the AEE at event pixels as it is and keeps
/// the decoder's flow off the pixels no event supports (the real recording's photometric
/// error; configs/default.toml).
pub fn ship(mut t: Trainer) -> Result<Trainer> {
    let gate = flow_net::config::EventGate {
        radius: 1,
        events: 1.0,
    };
    t.config.net.event_gate = Some(gate);
    t.net.config.event_gate = Some(gate);
    t.config.net.validate()?;
    Ok(t)
}

/// A committed training configuration, by its path in the repository.
fn config(root: &Path, path: &str) -> Result<TrainConfig> {
    Ok(TrainConfig::from_file(&root.join(path))?)
}

/// The twin behind the shipped converted network: the 4-level spike-count twin.
pub const CONVERTED_TWIN: &str = "configs/twin-count-levels.toml";

/// The committed configuration of the twin behind `weights/converted.*`.
pub fn converted_twin_config(root: &Path) -> Result<TrainConfig> {
    config(root, CONVERTED_TWIN)
}

/// The twin as the shipped converted SNN: signed neurons, 34 empty steps after each
/// slice (the twin's cap on its spikes, so every neuron can fire them all), and the
/// event gate 4:15, the one the validation worlds picked (docs/experiments.md, "Falling
/// back to zero flow where events are few").
pub fn convert(twin: &Trainer) -> Result<Trainer> {
    let gate = flow_net::config::EventGate {
        radius: 4,
        events: 15.0,
    };
    let mut t = twin.to_integrate_and_fire(34, true)?;
    t.config.net.event_gate = Some(gate);
    t.net.config.event_gate = Some(gate);
    t.config.net.validate()?;
    Ok(t)
}

/// `cargo xtask train-converted`: trains the twin of [`CONVERTED_TWIN`] (or loads its
/// finished run), converts the epoch its `select` keeps with [`convert`] and writes
/// `weights/converted.*`.
pub fn train_converted(root: &Path) -> Result<()> {
    let m = Manifest::repository()?;
    let cfg = converted_twin_config(root)?;
    let run = root.join("runs/count-levels");
    train_or_load(&cfg, &run, &m.data_dir(None), &m)?;
    let (twin, stem) = selected(&cfg, &run)?;
    let out = root.join("weights/converted");
    convert(&twin)?.save(&out)?;
    println!("wrote {}.* from {}", out.display(), stem.display());
    Ok(())
}

/// The epoch of finished run `run` that `cfg.select` keeps: its `best` checkpoint, or
/// the last epoch for `select = "last"`; returns it and its stem.
fn selected(cfg: &TrainConfig, run: &Path) -> Result<(Trainer, PathBuf)> {
    let stem = if cfg.select == Select::Last {
        checkpoint_stem(run)
    } else {
        flow_net::train::best_stem(run)
    };
    let t = Trainer::resume(&stem).with_context(|| format!("loading {}", stem.display()))?;
    Ok((t, stem))
}

/// Trains `cfg` into `dir`, or loads the finished checkpoint there when its
/// configuration is the same; returns the run.
pub fn train_or_load(
    cfg: &TrainConfig,
    dir: &Path,
    data_dir: &Path,
    m: &Manifest,
) -> Result<Trainer> {
    let stem = checkpoint_stem(dir);
    if let Ok(t) = Trainer::resume(&stem)
        && t.config == *cfg
        && t.epoch >= cfg.epochs
    {
        println!("{}: finished checkpoint, not retrained", dir.display());
        return Ok(t);
    }
    let load = |names: &[String]| -> Result<Vec<_>> {
        names
            .iter()
            .map(|n| Ok(datasets::sequence(m, n, data_dir, cfg.data)?))
            .collect()
    };
    let train: Vec<Sequence> = load(&cfg.train_all().cloned().collect::<Vec<_>>())?
        .into_iter()
        .map(|s| s.0)
        .collect();
    let val = load(&cfg.val)?;
    let mut t = Trainer::new(cfg.clone())?;
    let start = Instant::now();
    t.train(&train, &val, dir, &Lines)?;
    println!(
        "{}: {:?} network, {} slicing, {} epochs in {:.0} s",
        dir.display(),
        cfg.net.kind(),
        cfg.data.slicing.name(),
        cfg.epochs,
        start.elapsed().as_secs_f64()
    );
    Ok(t)
}

/// `cargo xtask train-default`: trains the shipped weights from `configs/default.toml`
/// and copies the checkpoint to `weights/default.*`.
pub fn train_default(root: &Path) -> Result<()> {
    let m = Manifest::repository()?;
    let cfg = default_config(root)?;
    let run = root.join("runs/default");
    train_or_load(&cfg, &run, &m.data_dir(None), &m)?;
    let (chosen, stem) = selected(&cfg, &run)?;
    let out = root.join("weights/default");
    std::fs::create_dir_all(root.join("weights"))?;
    ship(chosen)?.save(&out)?;
    println!("wrote {}.* from {}", out.display(), stem.display());
    Ok(())
}

/// One row of Table 1.
#[derive(Debug, Serialize)]
pub struct Row {
    pub method: String,
    pub sequence: String,
    pub aee: Option<f64>,
    pub outliers: Option<f64>,
    pub acc1: Option<f64>,
    pub photometric: f64,
    pub windows: usize,
}

impl Row {
    fn new(method: &str, sequence: &str, m: Option<Aggregate>, photometric: f64) -> Row {
        Row {
            method: method.into(),
            sequence: sequence.into(),
            aee: m.map(|a| a.aee),
            outliers: m.map(|a| a.outliers),
            acc1: m.map(|a| a.acc1),
            photometric,
            windows: m.map_or(0, |a| a.windows),
        }
    }
}

fn row(method: &str, r: &SeqReport) -> Row {
    Row::new(method, &r.name, r.metrics, r.photometric)
}

/// Zero flow and the classical baseline (HPF + Lucas-Kanade) on each of `tests`, read
/// with `cfg`'s data configuration, on at most `max_eval` frame pairs each.
pub fn baseline_rows(
    m: &Manifest,
    dir: &Path,
    tests: &[String],
    cfg: &TrainConfig,
    max_eval: Option<usize>,
) -> Result<Vec<Row>> {
    let mut rows = Vec::new();
    for n in tests {
        let (seq, protocol) = datasets::sequence(m, n, dir, cfg.data)?;
        let chosen = eval::chosen(&seq, max_eval);
        let sc = eval::score_lucas_kanade(&seq, &protocol, &chosen, &Lines)?;
        rows.push(Row::new("zero flow", n, sc.zero_flow, sc.photometric_zero));
        rows.push(Row::new(
            "HPF + Lucas-Kanade",
            n,
            sc.metrics,
            sc.photometric,
        ));
    }
    Ok(rows)
}

/// `cargo xtask baselines NAMES...`: zero flow and HPF + Lucas-Kanade on every frame pair
/// of each suite, as a Markdown table.
pub fn baselines(root: &Path, names: &[String], datasets: Option<&Path>) -> Result<()> {
    let m = match datasets {
        Some(p) => Manifest::load(p)?,
        None => Manifest::repository()?,
    };
    let dir = m.data_dir(None);
    let cfg = default_config(root)?;
    let rows = baseline_rows(&m, &dir, names, &cfg, None)?;
    println!(
        "| sequence | method | AEE | outliers % | photometric | frame pairs |\n|---|---|---|---|---|---|"
    );
    for r in rows {
        println!(
            "| {} | {} | {} | {} | {:.4} | {} |",
            r.sequence,
            r.method,
            fmt(r.aee, 3),
            fmt(r.outliers.map(|o| 100.0 * o), 1),
            r.photometric,
            r.windows
        );
    }
    Ok(())
}

/// Evaluates a network on `tests` with its own slicing.
pub fn eval_net(
    net: &FlowNet,
    slicing: Slicing,
    cfg: &TrainConfig,
    tests: &[String],
    m: &Manifest,
    dir: &Path,
    max: Option<usize>,
) -> Result<Vec<SeqReport>> {
    let mut data = cfg.data;
    data.slicing = slicing;
    let engine = Engine::EventDriven.for_network(net);
    tests
        .iter()
        .map(|n| {
            let (seq, protocol) = datasets::sequence(m, n, dir, data)?;
            Ok(eval::evaluate(net, &seq, engine, &protocol, max, &Lines)?)
        })
        .collect()
}

pub struct Budget {
    pub epochs: usize,
    pub batches: usize,
    pub max_eval: Option<usize>,
}

impl Budget {
    /// `--quick`: 3 epochs of 10 batches, 40 frame pairs scored per sequence; else the
    /// default configuration's budget and every frame pair.
    pub fn new(base: &TrainConfig, quick: bool) -> Self {
        if quick {
            Budget {
                epochs: 3,
                batches: 10,
                max_eval: Some(40),
            }
        } else {
            Budget {
                epochs: base.epochs,
                batches: base.batches_per_epoch.unwrap_or(25),
                max_eval: None,
            }
        }
    }
}

/// The variants of the default configuration a reproduction trains.
pub fn variant(base: &TrainConfig, kind: Kind, slicing: Slicing, b: &Budget) -> TrainConfig {
    let mut c = base.clone();
    c.net = c.net.with_kind(kind);
    c.data.slicing = slicing;
    c.epochs = b.epochs;
    c.batches_per_epoch = Some(b.batches);
    c
}

const PUBLISHED: [(&str, [f64; 4]); 5] = [
    ("EV-FlowNet", [1.03, 1.72, 1.53, 0.49]),
    ("Spike-FlowNet", [0.84, 1.28, 1.11, 0.49]),
    ("Zhu et al. 2019", [0.58, 1.02, 0.87, 0.32]),
    ("STRN-FlowNet", [0.57, 0.79, 0.72, 0.42]),
    ("SNN paper", [0.76, 1.13, 0.95, 0.45]),
];

fn fmt(v: Option<f64>, d: usize) -> String {
    v.map_or("-".into(), |x| format!("{x:.d$}"))
}

/// `cargo xtask reproduce-table1`.
pub fn reproduce_table1(
    root: &Path,
    out: &Path,
    quick: bool,
    checkpoint: Option<PathBuf>,
) -> Result<PathBuf> {
    let start = Instant::now();
    let m = Manifest::repository()?;
    let dir = m.data_dir(None);
    let (mvsec_train, tests) = sequences(&m, &dir);
    let real = mvsec_train.is_some();
    let mut base = paper_config(root)?;
    if let Some(t) = mvsec_train {
        base.set_train(vec![t]);
    }
    let train_name = base.train.join(" + ");
    let budget = Budget::new(&base, quick);
    let runs = out.join("runs");
    let mut rows = Vec::new();
    let mut notes = Vec::new();
    rows.extend(baseline_rows(&m, &dir, &tests, &base, budget.max_eval)?);
    // Trains `cfg` into `runs/<run>` (or loads it); its rows, on one slice per frame
    // interval with `scored`'s data configuration.
    let per_frame_rows =
        |cfg: &TrainConfig, scored: &TrainConfig, run: &str, label: &str| -> Result<Vec<Row>> {
            let net = train_or_load(cfg, &runs.join(run), &dir, &m)?.net;
            let reports = eval_net(
                &net,
                Slicing::PerFrame,
                scored,
                &tests,
                &m,
                &dir,
                budget.max_eval,
            )?;
            Ok(reports.iter().map(|r| row(label, r)).collect())
        };
    // The analog twin, the SNN on one slice per frame interval, the SNN on adaptive slices.
    for (kind, run, label) in [
        (Kind::Analog, "analog", "non-spiking twin (per-frame)"),
        (
            Kind::Spiking,
            "snn-per-frame",
            "SNN, constant time (1 frame)",
        ),
    ] {
        let cfg = variant(&base, kind, Slicing::PerFrame, &budget);
        rows.extend(per_frame_rows(&cfg, &base, run, label)?);
    }
    let (snn_ad, ad_label) = match &checkpoint {
        Some(p) => {
            let t = Trainer::resume(&flow_net::train::resolve_checkpoint(p))?;
            (t.net, format!("checkpoint {}", p.display()))
        }
        None => {
            let c = variant(&base, Kind::Spiking, Slicing::Adaptive, &budget);
            let net = train_or_load(&c, &runs.join("snn-adaptive"), &dir, &m)?.net;
            (net, "trained here".into())
        }
    };
    let (adaptive, max) = (Slicing::Adaptive, budget.max_eval);
    let ad_reports = eval_net(&snn_ad, adaptive, &base, &tests, &m, &dir, max)?;
    for r in &ad_reports {
        rows.push(row("SNN, adaptive slices (configs/paper.toml)", r));
    }
    notes.push(format!("SNN adaptive: {ad_label}"));
    let default = default_config(root)?;
    for (c, run, label) in default_recipes(&default, &base, real, &budget) {
        rows.extend(per_frame_rows(&c, &default, run, label)?);
    }
    rows.extend(shipped_rows(root, &tests, &m, &dir, budget.max_eval)?);
    std::fs::create_dir_all(out)?;
    let label = if real {
        "MVSEC"
    } else {
        "SYNTHETIC (simulator suites; not MVSEC)"
    };
    let mut md = format!(
        "# Table 1 — {label}\n\nCommit {}, {} mode, seed {}, wall time {:.0} s. Trained on `{train_name}`; \
         evaluated at dt = 1 frame on {}. Training: {} epochs of {} batches of {} (configs/paper.toml otherwise; the one-pass rows configs/default.toml). \
         Protocol: {}. {}\n\n",
        commit(root),
        if quick { "quick" } else { "full" },
        base.seed,
        start.elapsed().as_secs_f64(),
        tests.join(", "),
        budget.epochs,
        budget.batches,
        base.batch,
        ad_reports
            .first()
            .map_or(String::new(), |r| r.protocol.clone()),
        notes.join("; "),
    );
    md += &rows_markdown(&rows, &tests);
    md += &published_markdown(real);
    md += &table2_markdown(&snn_ad, &ad_reports)?;
    let md_path = out.join("table1.md");
    dvs_events::write_file(&md_path, |w| std::io::Write::write_all(w, md.as_bytes()))?;
    let json = serde_json::to_string_pretty(&serde_json::json!({
        "dataset": label, "commit": commit(root), "quick": quick, "seed": base.seed,
        "wall_time_s": start.elapsed().as_secs_f64(), "train": train_name, "tests": tests,
        "config": base, "budget": {"epochs": budget.epochs, "batches_per_epoch": budget.batches},
        "rows": rows, "snn_adaptive": ad_reports,
    }))?;
    dvs_events::write_file(&out.join("table1.json"), |w| {
        std::io::Write::write_all(w, json.as_bytes())
    })?;
    print!("{md}");
    Ok(md_path)
}

/// The recipes of configs/default.toml trained at the table's budget: its photometric
/// loss, and contrast maximisation (event_flow's loss) over four frame intervals, one
/// pass per frame interval, the four flows composed (docs/experiments.md: over one frame
/// interval the loss prefers zero flow on these worlds). On MVSEC they train on the
/// paper's sequence; each with its run folder and row label.
fn default_recipes(
    default: &TrainConfig,
    base: &TrainConfig,
    real: bool,
    budget: &Budget,
) -> Vec<(TrainConfig, &'static str, &'static str)> {
    let mut out = Vec::new();
    for (run, label, contrast) in [
        (
            "one-pass",
            "SNN, one pass per frame (configs/default.toml)",
            false,
        ),
        (
            "one-pass-contrast",
            "SNN, one pass per frame, contrast maximisation over 4 frames",
            true,
        ),
    ] {
        let mut c = default.clone();
        c.epochs = budget.epochs;
        c.batches_per_epoch = Some(budget.batches);
        if real {
            c.set_train(base.train.clone());
            c.val = base.val.clone();
            c.select = base.select;
        }
        if contrast {
            c.self_supervision = SelfSupervision::ContrastMaximisation;
            c.lambda = 0.5;
            c.data.dt_frames = 4;
        }
        out.push((c, run, label));
    }
    out
}

/// The shipped network's rows (weights/default, on its own slicing, as shipped).
fn shipped_rows(
    root: &Path,
    tests: &[String],
    m: &Manifest,
    dir: &Path,
    max: Option<usize>,
) -> Result<Vec<Row>> {
    let shipped =
        Trainer::resume(&root.join("weights/default")).context("loading weights/default")?;
    let slicing = shipped.config.data.slicing;
    let reports = eval_net(&shipped.net, slicing, &shipped.config, tests, m, dir, max)?;
    let label = "SNN, one pass per frame (shipped, weights/default)";
    Ok(reports.iter().map(|r| row(label, r)).collect())
}

/// Table 1's rows as Markdown: one line per method, its AEE (outliers %) per test.
fn rows_markdown(rows: &[Row], tests: &[String]) -> String {
    let mut methods: Vec<&String> = Vec::new();
    for r in rows {
        if !methods.contains(&&r.method) {
            methods.push(&r.method);
        }
    }
    let columns: Vec<String> = tests
        .iter()
        .map(|t| format!("{t} AEE (outliers %)"))
        .collect();
    let mut md = format!(
        "| method | {} |\n|---|{}\n",
        columns.join(" | "),
        "---|".repeat(tests.len())
    );
    for meth in methods {
        md += &format!("| {meth} |");
        for t in tests {
            let r = rows.iter().find(|r| &r.method == meth && &r.sequence == t);
            md += &format!(
                " {} ({}) |",
                fmt(r.and_then(|r| r.aee), 3),
                fmt(r.and_then(|r| r.outliers.map(|o| 100.0 * o)), 1)
            );
        }
        md += "\n";
    }
    md
}

/// Table 2 for the adaptive SNN, with the dense cost per step of it and of the `paper`
/// preset.
fn table2_markdown(snn: &FlowNet, reports: &[SeqReport]) -> Result<String> {
    let mut md = String::from("\n## Table 2 — energy (SNN, adaptive slices)\n\n");
    md += &eval::table2_markdown(reports);
    md += &format!(
        "\nDense cost per step of this network (widths {:?}) at 256 x 256: {:.2e} MACs; of the `paper` preset: {:.2e} (the paper: 7.89e9); of this network at the evaluated size: {:.2e}.\n",
        snn.config.widths,
        snn.dense_macs(256, 256) as f64,
        FlowNet::new(flow_net::NetConfig::paper(), 0)?.dense_macs(256, 256) as f64,
        reports
            .first()
            .map_or(0.0, |r| r.energy.map_or(0.0, |e| e.cnn_ops)),
    );
    Ok(md)
}

/// The SNN paper's published Table 1 rows, said comparable or not.
fn published_markdown(real: bool) -> String {
    let mut md = format!(
        "\nPublished (SNN paper Table 1, MVSEC, dt = 1, AEE; {}):\n\n| method | indoor_flying1 | indoor_flying2 | indoor_flying3 | outdoor_day1 |\n|---|---|---|---|---|\n",
        if real {
            "same sequences as above"
        } else {
            "a different dataset from the rows above: not comparable number for number"
        }
    );
    for (name, v) in PUBLISHED {
        md += &format!("| {name} | {} | {} | {} | {} |\n", v[0], v[1], v[2], v[3]);
    }
    md
}

/// The slicings Table 3 can train on, by their names in `--slicings`.
pub const TABLE3_SLICINGS: [(&str, &str, Slicing); 3] = [
    ("per-frame", "constant time (1 frame)", Slicing::PerFrame),
    ("adaptive", "adaptive (paper)", Slicing::Adaptive),
    (
        "motion",
        "motion (ours, 1 px)",
        Slicing::Motion {
            displacement_px: 1.0,
        },
    ),
];

/// Which training recipe Table 3's networks follow.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Recipe {
    /// `configs/default.toml`, the shipped network's (one pass per slice), its `best`
    /// epoch on the validation worlds kept and the shipped event gate.
    Shipped,
    /// `configs/paper.toml` (1-ms steps), its last epoch kept.
    Paper,
}

/// The network half of `ablation-slicing` (SNN paper Table 3): the same network and
/// budget trained and evaluated on one slice per frame vs adaptive slices, on the test
/// suites and on `speed-change`, for each of `slicings` (names of [`TABLE3_SLICINGS`]).
/// `epochs` replaces the recipe's own budget.
pub fn ablation_network(
    root: &Path,
    out: &Path,
    quick: bool,
    recipe: Recipe,
    epochs: Option<usize>,
    slicings: &[String],
) -> Result<PathBuf> {
    let chosen = slicings
        .iter()
        .map(|s| {
            TABLE3_SLICINGS
                .iter()
                .find(|(n, _, _)| n == s)
                .with_context(|| format!("no slicing {s} (per-frame, adaptive, motion)"))
        })
        .collect::<Result<Vec<_>>>()?;
    let start = Instant::now();
    let m = Manifest::repository()?;
    let dir = m.data_dir(None);
    let (mvsec_train, mut tests) = sequences(&m, &dir);
    tests.push("sim-speed-change".into());
    let (mut base, recipe_name) = match recipe {
        Recipe::Shipped => (default_config(root)?, "configs/default.toml"),
        Recipe::Paper => (paper_config(root)?, "configs/paper.toml"),
    };
    if let Some(t) = mvsec_train {
        base.set_train(vec![t]);
    }
    let train_name = base.train.join(" + ");
    let mut budget = Budget::new(&base, quick);
    if let Some(e) = epochs {
        budget.epochs = e;
    }
    let mut md = format!(
        "# Table 3 — slicing ablation (same network, same budget: {} epochs of {} batches)\n\nCommit {}, the recipe of `{recipe_name}`, trained on `{train_name}`.\n\n| slicing | sequence | AEE | outliers % | photometric (pred / zero) | slices per sample window | mean slice ms |\n|---|---|---|---|---|---|---|\n",
        budget.epochs,
        budget.batches,
        commit(root)
    );
    let mut all = Vec::new();
    for &&(key, name, slicing) in &chosen {
        let dir_name = match recipe {
            Recipe::Paper => format!("snn-{key}"),
            Recipe::Shipped => format!("shipped-{key}"),
        };
        let c = variant(&base, Kind::Spiking, slicing, &budget);
        let run = out.join("runs").join(dir_name);
        let trained = train_or_load(&c, &run, &dir, &m)?;
        let net = match recipe {
            Recipe::Paper => trained.net,
            Recipe::Shipped => {
                let best = flow_net::train::best_stem(&run);
                let kept = if best.with_extension("toml").exists() {
                    Trainer::resume(&best).with_context(|| format!("loading {}", best.display()))?
                } else {
                    trained
                };
                ship(kept)?.net
            }
        };
        for r in eval_net(&net, slicing, &base, &tests, &m, &dir, budget.max_eval)? {
            md += &format!(
                "| {name} | {} | {} | {} | {:.4} / {:.4} | {:.2} | {:.2} |\n",
                r.name,
                fmt(r.metrics.map(|a| a.aee), 3),
                fmt(r.metrics.map(|a| 100.0 * a.outliers), 1),
                r.photometric,
                r.photometric_zero,
                r.slices as f64 / r.samples.max(1) as f64,
                r.mean_slice_ms
            );
            all.push(r);
        }
    }
    md += &format!(
        "\nPublished (SNN paper Table 3, MVSEC AEE): constant time 0.78 / 1.14 / 0.96 / 0.51 vs adaptive 0.76 / 1.13 / 0.95 / 0.45. Wall time {:.0} s.\n",
        start.elapsed().as_secs_f64()
    );
    std::fs::create_dir_all(out)?;
    let p = out.join("slicing-network.md");
    dvs_events::write_file(&p, |w| std::io::Write::write_all(w, md.as_bytes()))?;
    let json = serde_json::to_string_pretty(
        &serde_json::json!({"commit": commit(root), "quick": quick, "reports": all}),
    )?;
    dvs_events::write_file(&out.join("slicing-network.json"), |w| {
        std::io::Write::write_all(w, json.as_bytes())
    })?;
    print!("{md}");
    Ok(p)
}
