//! `spikeflow train`, `eval`, `infer` and `energy`: the network commands.

use crate::bars::Bars;
use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use flow_net::config::EventGate;
use flow_net::data::{DataConfig, Sequence, Slicing};
use flow_net::datasets::{self, Manifest};
use flow_net::eval::{self, Engine, SeqReport};
use flow_net::parallel::{self, Collective};
use flow_net::progress::Quiet;
use flow_net::train::{TrainConfig, Trainer, checkpoint_stem, resolve_checkpoint};
use flow_net::{FlowNet, Kind, NetConfig};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Clone, Copy, ValueEnum)]
pub enum SlicingArg {
    Adaptive,
    PerFrame,
    ConstantTime,
    /// Ours: slices of 1 px of the median edge's motion.
    Motion,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum KindArg {
    Spiking,
    Analog,
}

#[derive(Clone, Copy, ValueEnum)]
pub enum EngineArg {
    EventDriven,
    Dense,
}

/// The engine asked for, or the dense one where the event-driven engine cannot run the
/// network (the analog twin).
pub fn engine_for(arg: EngineArg, net: &FlowNet) -> Engine {
    match arg {
        EngineArg::EventDriven => Engine::EventDriven,
        EngineArg::Dense => Engine::Dense,
    }
    .for_network(net)
}

#[derive(Args)]
pub struct TrainArgs {
    /// A TOML of flow_net::train::TrainConfig (overrides --preset); `base = "FILE"` in it
    /// makes it an overlay of FILE (its keys replace FILE's)
    #[arg(long)]
    config: Option<PathBuf>,
    /// Network preset: small or paper.
    #[arg(long, default_value = "small")]
    preset: String,
    /// Training datasets: names in datasets.toml (or --datasets), recording paths, or list
    /// files of paths. Recordings without gray frames are cut at 33.3 ms windows and train
    /// with a loss that needs no frames (contrast maximisation, or supervised).
    #[arg(long, num_args = 1..)]
    data: Vec<String>,
    /// Validation datasets, likewise.
    #[arg(long, num_args = 1..)]
    val: Vec<String>,
    /// A datasets.toml of your own, for the names in --data, --val and the config.
    #[arg(long)]
    datasets: Option<PathBuf>,
    /// The network's kind, same layers: `analog` gives a spiking config's network the
    /// leaky-ReLU twin's neurons, `spiking` a twin's the paper's LIF neurons; a network
    /// already of that kind is kept as configured.
    #[arg(long, value_enum)]
    kind: Option<KindArg>,
    #[arg(long, value_enum)]
    slicing: Option<SlicingArg>,
    /// constant-time slicing: interval in ms.
    #[arg(long, default_value_t = 5.0)]
    slice_ms: f64,
    #[arg(long)]
    epochs: Option<usize>,
    #[arg(long)]
    batches_per_epoch: Option<usize>,
    #[arg(long)]
    batch: Option<usize>,
    #[arg(long)]
    lr: Option<f32>,
    /// Epochs after which the learning rate is multiplied by --lr-gamma (e.g. 20,30).
    #[arg(long, value_delimiter = ',')]
    lr_milestones: Option<Vec<usize>>,
    #[arg(long)]
    lr_gamma: Option<f32>,
    #[arg(long)]
    seed: Option<u64>,
    #[arg(long)]
    threads: Option<usize>,
    /// Weight of the smoothness term (the paper: 0.5).
    #[arg(long)]
    lambda: Option<f32>,
    /// Photometric penalty averaged over valid pixels instead of summed (the paper).
    #[arg(long)]
    photometric_mean: bool,
    /// Weight of the activity regulariser (mean firing rate of the spiking layers).
    #[arg(long)]
    activity: Option<f32>,
    /// Also transpose half the training views: with the flips, the 90° rotations.
    #[arg(long)]
    rotations: bool,
    /// Data-parallel shards of every batch (must divide --batch; part of the recipe: the
    /// same shards give the same weights on any number of processes). Under `mpirun -np
    /// N` a fresh run takes at least N.
    #[arg(long)]
    shards: Option<usize>,
    /// Continue from the checkpoint in --out (on any number of processes up to its
    /// shards).
    #[arg(long)]
    resume: bool,
    /// Where datasets live (default: datasets.toml's).
    #[arg(long)]
    data_dir: Option<PathBuf>,
    #[arg(long, default_value = "runs/train")]
    out: PathBuf,
}

fn slicing(s: SlicingArg, ms: f64) -> Slicing {
    match s {
        SlicingArg::Adaptive => Slicing::Adaptive,
        SlicingArg::PerFrame => Slicing::PerFrame,
        SlicingArg::ConstantTime => Slicing::ConstantTime {
            dt_us: (ms * 1e3).round() as i64,
        },
        SlicingArg::Motion => Slicing::Motion {
            displacement_px: 1.0,
        },
    }
}

/// The manifest `--datasets` gives, else the repository's `datasets.toml`.
pub fn manifest(file: Option<&Path>) -> Result<Manifest> {
    Ok(match file {
        Some(f) => Manifest::load(f).with_context(|| format!("reading {}", f.display()))?,
        None => Manifest::repository()?,
    })
}

/// Opens every `--data` item: dataset names, recording paths and list files of them;
/// `gt` (`--gt`) is the ground truth of the one recording given.
pub fn open_all(
    m: &Manifest,
    items: &[String],
    dir: &Path,
    gt: Option<&Path>,
) -> Result<Vec<datasets::Opened>> {
    let mut sources = Vec::new();
    for item in items {
        sources.extend(m.resolve(item)?);
    }
    if gt.is_some() && sources.len() != 1 {
        bail!(
            "--gt gives the ground truth of one recording, and --data names {}",
            sources.len()
        );
    }
    sources
        .iter()
        .map(|s| {
            datasets::open_source(m, s, dir, gt).with_context(|| format!("loading {}", s.label()))
        })
        .collect()
}

/// Loads `names` (names, paths, list files) as sequences with `data`'s slicing.
pub fn load(
    m: &Manifest,
    names: &[String],
    dir: &Path,
    data: DataConfig,
) -> Result<Vec<(Sequence, flow_eval::protocol::EvalConfig)>> {
    open_all(m, names, dir, None)?
        .iter()
        .map(|o| cut(o, data, false))
        .collect()
}

/// Cuts an opened source into samples, saying how it went.
fn cut(
    o: &datasets::Opened,
    data: DataConfig,
    mirrored: bool,
) -> Result<(Sequence, flow_eval::protocol::EvalConfig)> {
    let t = Instant::now();
    let s = datasets::cut(o, data, mirrored).with_context(|| format!("loading {}", o.label))?;
    let (per, most, ms) = s.0.slice_stats();
    eprintln!(
        "{}: {} samples of {}x{}, {per:.1} slices per sample (at most {most}), mean slice {ms:.2} ms, loaded in {:.1} s",
        s.0.name,
        s.0.samples.len(),
        s.0.width,
        s.0.height,
        t.elapsed().as_secs_f64()
    );
    Ok(s)
}

/// `spikeflow train` as rank `comm.rank()` of `comm.ranks()` processes: every rank
/// reads only the training recordings of its shards; rank 0 alone reads the validation
/// recordings, reports and writes.
pub fn train(a: TrainArgs, comm: &dyn Collective) -> Result<()> {
    let root = comm.rank() == 0;
    let m = manifest(a.datasets.as_deref())?;
    let dir = m.data_dir(a.data_dir.as_deref());
    let mut trainer = if a.resume {
        let stem = checkpoint_stem(&a.out);
        let mut t =
            Trainer::resume(&stem).with_context(|| format!("resuming from {}", stem.display()))?;
        if let Some(e) = a.epochs {
            t.config.epochs = e;
        }
        if root {
            eprintln!("resuming after epoch {} of {}", t.epoch, t.config.epochs);
        }
        t
    } else {
        Trainer::new(fresh_config(&a, comm.ranks(), root)?)?
    };
    let c = trainer.config.clone();
    parallel::check_ranks(c.shards, comm.ranks())?;
    let owned = parallel::owned(comm.rank(), comm.ranks(), c.shards);
    let train = load_shards(&m, &c, &dir, &owned)?;
    let val = if root {
        load(&m, &c.val, &dir, c.data)?
    } else {
        Vec::new()
    };
    let tagged: Vec<_> = train.iter().map(|(k, s)| (*k, s)).collect();
    let shards = parallel::gather(&owned, &tagged);
    if root {
        describe_run(&trainer, comm.ranks());
    }
    let t = Instant::now();
    let progress: &dyn flow_net::progress::Progress = if root { &Bars::default() } else { &Quiet };
    trainer.train_shards(&shards, &val, &a.out, progress, comm)?;
    if root {
        report_run(&trainer, comm.ranks());
        eprintln!(
            "trained to epoch {} in {:.1} s; checkpoint {}",
            trainer.epoch,
            t.elapsed().as_secs_f64(),
            checkpoint_stem(&a.out).display()
        );
    }
    Ok(())
}

/// A fresh run's configuration: the config file or preset, with the flags over it; under
/// `ranks` processes at least `ranks` shards (`root`: this process tells the user).
fn fresh_config(a: &TrainArgs, ranks: usize, root: bool) -> Result<TrainConfig> {
    let mut c = match &a.config {
        Some(p) => TrainConfig::from_file(p)?,
        None => TrainConfig::new(NetConfig::preset(&a.preset)?),
    };
    if !a.data.is_empty() {
        c.set_train(a.data.clone());
    }
    if !a.val.is_empty() {
        c.val = a.val.clone();
    }
    if let Some(k) = a.kind {
        c.net = c.net.with_kind(match k {
            KindArg::Spiking => Kind::Spiking,
            KindArg::Analog => Kind::Analog,
        });
    }
    if let Some(s) = a.slicing {
        c.data.slicing = slicing(s, a.slice_ms);
    }
    c.epochs = a.epochs.unwrap_or(c.epochs);
    c.batches_per_epoch = a.batches_per_epoch.or(c.batches_per_epoch);
    c.batch = a.batch.unwrap_or(c.batch);
    c.lr = a.lr.unwrap_or(c.lr);
    c.lr_milestones = a.lr_milestones.clone().unwrap_or(c.lr_milestones);
    c.lr_gamma = a.lr_gamma.unwrap_or(c.lr_gamma);
    c.seed = a.seed.unwrap_or(c.seed);
    c.threads = a.threads.unwrap_or(c.threads);
    c.photometric_mean |= a.photometric_mean;
    c.rotations |= a.rotations;
    c.activity = a.activity.unwrap_or(c.activity);
    c.lambda = a.lambda.unwrap_or(c.lambda);
    if let Some(k) = a.shards {
        c.shards = k;
    } else if c.shards < ranks {
        if ranks == 0 || !c.batch.is_multiple_of(ranks) {
            bail!(
                "{ranks} processes need at least {ranks} shards, which must divide batch = {}",
                c.batch
            );
        }
        if root {
            eprintln!("shards = {ranks}, one per process (give --shards to choose)");
        }
        c.shards = ranks;
    }
    if let (Some(init), true) = (&c.init, root) {
        eprintln!("starting from the weights of {}", init.display());
    }
    Ok(c)
}

/// The training recordings of the shards `owned`, each with its shard: the configuration's
/// recordings are dealt to `shards` by [`parallel::source_shards`], and only the owned
/// ones are read.
fn load_shards(
    m: &Manifest,
    c: &TrainConfig,
    dir: &Path,
    owned: &[usize],
) -> Result<Vec<(usize, Sequence)>> {
    let mut sources = Vec::new();
    for item in c.train_all() {
        sources.extend(m.resolve(item)?);
    }
    // The trainer tells a `train_later` recording by its name, which a list file's
    // entries do not carry; every rank checks here, before the recordings are dealt.
    for item in &c.train_later {
        let named = m.resolve(item)?;
        if !matches!(&named[..], [s] if s.label() == *item) {
            bail!(
                "train_later entry {item} must name one recording (a dataset or a recording \
                 path), not a list of {}",
                named.len()
            );
        }
    }
    let of = parallel::source_shards(sources.len(), c.shards, c.seed)?;
    sources
        .iter()
        .zip(of)
        .filter(|(_, k)| owned.contains(k))
        .map(|(s, k)| {
            let o = datasets::open_source(m, s, dir, None)
                .with_context(|| format!("loading {}", s.label()))?;
            Ok((k, cut(&o, c.data, false)?.0))
        })
        .collect()
}

/// What is about to train, for the user.
fn describe_run(trainer: &Trainer, ranks: usize) {
    let (c, net) = (&trainer.config, &trainer.net);
    eprintln!(
        "{:?} network, widths {:?}, {} weights, {:.3e} dense MACs per step at {}x{}; training {} epochs, batch {}{}, lr {}, loss: {}",
        c.net.kind(),
        c.net.widths,
        net.params.count(),
        net.dense_macs(c.net.height, c.net.width) as f64,
        c.net.width,
        c.net.height,
        c.epochs,
        c.batch,
        if c.shards > 1 {
            format!(" in {} shards on {ranks} process(es)", c.shards)
        } else {
            String::new()
        },
        c.lr,
        loss_name(c),
    );
    if ranks > 1 {
        let p = &net.params;
        eprintln!(
            "each step's gradient exchange brings {} bytes into each of the {ranks} processes",
            parallel::bytes_received_per_step(p.count(), p.len(), c.shards, ranks)
        );
    }
}

/// The objective in words.
fn loss_name(c: &TrainConfig) -> &'static str {
    match (c.supervision, c.self_supervision) {
        (flow_net::train::Supervision::Off, flow_net::train::SelfSupervision::Photometric) => {
            "photometric + smoothness (self-supervised)"
        }
        (flow_net::train::Supervision::Off, _) => {
            "contrast maximisation of the events + smoothness (self-supervised)"
        }
        (flow_net::train::Supervision::AllPixels, _) => {
            "L1 to the ground-truth flow at every pixel (supervised)"
        }
        (flow_net::train::Supervision::EventPixels, _) => {
            "L1 to the ground-truth flow at the event pixels (supervised)"
        }
    }
}

/// Where the training steps spent their time: per op on the tape and, across processes,
/// in the gradient exchange.
fn report_run(trainer: &Trainer, ranks: usize) {
    let total = trainer.profile.total();
    if total > 0.0 {
        eprintln!("time per op over the training steps ({total:.1} s on the tape):");
        for (op, f, b, share) in trainer.profile.rows().iter().take(10) {
            eprintln!(
                "  {op:<18} forward {f:>8.2} s  backward {b:>8.2} s  {:>5.1} %",
                100.0 * share
            );
        }
    }
    let x = trainer.exchange;
    if ranks > 1 && x.steps > 0 {
        eprintln!(
            "gradient exchange on rank 0: {:.2} s of {:.2} s in {} steps ({:.1} %)",
            x.exchange_seconds,
            x.step_seconds,
            x.steps,
            100.0 * x.exchange_seconds / x.step_seconds.max(1e-9),
        );
    }
}

#[derive(Args)]
pub struct EvalArgs {
    /// A run folder (its last epoch) or a checkpoint stem, e.g. `RUN/best` for the epoch
    /// a config with `select` kept.
    #[arg(long)]
    checkpoint: PathBuf,
    /// Names in datasets.toml (or --datasets), recording paths (the GT found beside them:
    /// `flow_gt.npz`, MVSEC's `_gt.hdf5` or `_gt_flow_dist.npz`), or list files of paths.
    /// A recording without gray frames is cut at 33.3 ms windows and scored without the
    /// photometric error.
    #[arg(long, num_args = 1.., required = true)]
    data: Vec<String>,
    /// A datasets.toml of your own.
    #[arg(long)]
    datasets: Option<PathBuf>,
    /// The ground-truth flow of the one recording in --data (npz or MVSEC hdf5).
    #[arg(long)]
    gt: Option<PathBuf>,
    /// Prediction window in gray frames (1 or 4).
    #[arg(long, default_value_t = 1)]
    dt: usize,
    #[arg(long, value_enum, default_value = "event-driven")]
    engine: EngineArg,
    /// Slicing at evaluation (default: the checkpoint's).
    #[arg(long, value_enum)]
    slicing: Option<SlicingArg>,
    #[arg(long, default_value_t = 5.0)]
    slice_ms: f64,
    /// At most this many frame pairs per sequence (evenly spread).
    #[arg(long)]
    max_samples: Option<usize>,
    #[arg(long)]
    data_dir: Option<PathBuf>,
    /// Also write the reports as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Run the network with this event gate instead of the checkpoint's:
    /// `RADIUS:EVENTS` scales its flow by `min(1, n / EVENTS)`, `n` the event pixels
    /// within RADIUS (`NetConfig::event_gate`), or `none`.
    #[arg(long, value_parser = parse_gate)]
    event_gate: Option<GateArg>,
    /// Evaluate each dataset seen in a mirror (left and right swapped, the horizontal
    /// flow negated): a network that reads motion from the events scores about as well
    /// there; one that learnt its training worlds' prevailing motion does not.
    #[arg(long)]
    mirror: bool,
}

/// The event gate `--event-gate` asks for (`None`: no gate).
#[derive(Debug, Clone, Copy)]
pub struct GateArg(Option<EventGate>);

/// `RADIUS:EVENTS` or `none`, for `--event-gate` ([`EventGate::parse`]).
pub fn parse_gate(s: &str) -> std::result::Result<GateArg, String> {
    EventGate::parse(s).map(GateArg).map_err(|e| e.to_string())
}

/// The checkpoint's network, with the event gate `--event-gate` asked for.
pub fn with_gate(mut net: FlowNet, gate: Option<GateArg>) -> FlowNet {
    if let Some(GateArg(g)) = gate {
        net.config.event_gate = g;
    }
    net
}

/// The run saved in a checkpoint (a run folder or a stem), and its stem.
fn load_run(path: &Path) -> Result<(Trainer, PathBuf)> {
    let stem = resolve_checkpoint(path);
    let t =
        Trainer::resume(&stem).with_context(|| format!("loading checkpoint {}", stem.display()))?;
    Ok((t, stem))
}

/// The network and training configuration of a checkpoint.
pub fn load_checkpoint(path: &Path) -> Result<(FlowNet, TrainConfig)> {
    let (t, _) = load_run(path)?;
    Ok((t.net, t.config))
}

pub fn evaluate(a: &EvalArgs) -> Result<Vec<SeqReport>> {
    if !(a.dt == 1 || a.dt == 4) {
        bail!("--dt must be 1 or 4, got {}", a.dt);
    }
    let (net, cfg) = load_checkpoint(&a.checkpoint)?;
    let net = with_gate(net, a.event_gate);
    let m = manifest(a.datasets.as_deref())?;
    let dir = m.data_dir(a.data_dir.as_deref());
    let mut data = cfg.data;
    data.dt_frames = a.dt;
    if let Some(s) = a.slicing {
        data.slicing = slicing(s, a.slice_ms);
    }
    let engine = engine_for(a.engine, &net);
    let mut out = Vec::new();
    for o in open_all(&m, &a.data, &dir, a.gt.as_deref())? {
        let (seq, protocol) = cut(&o, data, a.mirror)?;
        out.push(eval::evaluate(
            &net,
            &seq,
            engine,
            &protocol,
            a.max_samples,
            &Bars::default(),
        )?);
    }
    if let Some(p) = &a.json {
        let json = serde_json::to_vec_pretty(&out)?;
        dvs_events::write_file(p, |w| std::io::Write::write_all(w, &json))?;
    }
    Ok(out)
}

pub fn eval_cmd(a: EvalArgs) -> Result<()> {
    let reports = evaluate(&a)?;
    println!("{}", eval::table1_markdown(&reports));
    for r in &reports {
        println!(
            "{}: {} slices, {:.1} steps each, {:.2} ms of inference per slice of {:.2} ms ({:?}), protocol: {}",
            r.name, r.slices, r.mean_steps, r.ms_per_slice, r.mean_slice_ms, r.engine, r.protocol
        );
    }
    Ok(())
}

pub fn energy_cmd(a: EvalArgs) -> Result<()> {
    let reports = evaluate(&a)?;
    println!("{}", eval::table2_markdown(&reports));
    Ok(())
}

#[derive(Args)]
pub struct ToSpikingArgs {
    /// A spike-count twin's run folder or checkpoint stem (`twin_activation = "spike-count"`).
    #[arg(long)]
    checkpoint: PathBuf,
    /// Stem of the checkpoint to write (`STEM.safetensors`, `.optim.safetensors`, `.toml`).
    #[arg(long)]
    out: PathBuf,
    /// Empty steps after each slice, so the membranes fire the charge they still hold.
    #[arg(long, default_value_t = 0)]
    drain_steps: usize,
    /// Signed neurons: a neuron whose later input takes back charge it has fired sends a
    /// negative spike, so its net count is the twin's (and keeps a capped twin's
    /// `max_spikes`, which integrate-and-fire neurons cannot).
    #[arg(long)]
    signed: bool,
}

/// Writes a spike-count twin's weights as a checkpoint of integrate-and-fire neurons.
pub fn to_spiking(a: ToSpikingArgs) -> Result<()> {
    let (twin, stem) = load_run(&a.checkpoint)?;
    let run = twin
        .to_integrate_and_fire(a.drain_steps, a.signed)
        .with_context(|| format!("converting {}", stem.display()))?;
    run.save(&a.out)?;
    println!(
        "{} (epoch {}) in integrate-and-fire neurons (tau 1, reset by subtraction{}, threshold {}, {} empty steps after each slice): {}",
        stem.display(),
        run.epoch,
        if a.signed { ", signed spikes" } else { "" },
        run.net.config.spiking().map_or(f32::NAN, |s| s.lif.v_th),
        run.net.config.drain_steps(),
        a.out.display()
    );
    Ok(())
}
