//! The training configuration (`TrainConfig`, read from TOML with `base = "FILE"`
//! overlays) and the checks that refuse a config no run can use, naming the key.

use super::loss::Objective;
use crate::config::NetConfig;
use crate::data::DataConfig;
use crate::error::{Error, Result};
use flow_losses::LossConfig;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The most epochs a configuration may ask for (a bound on impossible values, not a
/// budget: the shipped runs take 300).
pub const MAX_EPOCHS: usize = 1_000_000;
/// The most threads a configuration may ask for.
pub const MAX_THREADS: usize = 1024;

/// Everything a training run depends on. Unknown keys are refused by name.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    pub net: NetConfig,
    pub data: DataConfig,
    /// Dataset names (datasets.toml) to train and validate on.
    pub train: Vec<String>,
    pub val: Vec<String>,
    /// Ours: training recordings (names, as `train`) that join `train` from epoch
    /// `train_later_from` (0-based, as [`TrainConfig::lr_milestones`]) on, so that a
    /// network which has learnt the common motion meets the rarer one late, at a lower
    /// learning rate. Until then each epoch draws from `train` alone, as a run without
    /// them does, so that a run resumed at `train_later_from` with these added to its
    /// `train` trains the same weights. Empty (the default): none.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub train_later: Vec<String>,
    #[serde(default, skip_serializing_if = "is_zero")]
    pub train_later_from: usize,
    pub epochs: usize,
    pub batch: usize,
    pub lr: f32,
    /// Epochs after which the learning rate is multiplied by `lr_gamma` (a multi-step
    /// decay, as Spike-FlowNet trains); empty: a constant rate, as the SNN paper states.
    #[serde(default)]
    pub lr_milestones: Vec<usize>,
    #[serde(default = "default_gamma")]
    pub lr_gamma: f32,
    pub lambda: f32,
    pub weight_decay: f32,
    pub seed: u64,
    pub flips: bool,
    /// Also transpose half the (square) training views, which with the flips gives all
    /// 90° rotations (the optional rotation; exact, no resampling).
    #[serde(default)]
    pub rotations: bool,
    /// Each training view drops the events of a share of its pixels drawn uniformly from
    /// `[0, event_dropout)` (`data::PixelDrop`; 0 = off), to train on scenes sparser than
    /// the simulator's: its suites have events at 7-10 % of the pixels in a frame interval,
    /// the real DAVIS346 recording at 0.7 %. Must lie in `[0, 1)`.
    #[serde(default)]
    pub event_dropout: f32,
    /// Average the photometric penalty over valid pixels instead of the paper's sum
    /// (which leaves the smoothness term, normalised by H W, almost without weight).
    #[serde(default)]
    pub photometric_mean: bool,
    /// Ours: the photometric term again on both frames box-blurred with each of these
    /// radii (`flow_losses::box_blur`), each added with weight 1: the coarse levels of an
    /// image pyramid (EV-FlowNet's multi-scale loss) scored on the full-resolution flow,
    /// whose gradient reaches beyond the sharp frames' pixel-wide one. Empty (the paper):
    /// the sharp frames alone.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub photometric_blurs: Vec<usize>,
    /// Weight of the activity regulariser: this times the spiking layers' mean firing
    /// rate (spikes per neuron and step, averaged over the layers) joins the loss, to
    /// push the network toward the paper's sparsity (0 = off, the paper's loss).
    #[serde(default)]
    pub activity: f32,
    /// The activity regulariser joins the loss from this epoch (0-based) on: a start
    /// without it, so that the spiking layers find the flow before they are made sparse.
    #[serde(default)]
    pub activity_from: usize,
    /// The spiking layers the activity regulariser covers, by name (`enc0`..`dec3`; the
    /// mean is over these). `None`: all of them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub activity_layers: Option<Vec<String>>,
    /// How the activity regulariser averages the covered layers' firing rates.
    #[serde(default)]
    pub activity_weighting: ActivityWeighting,
    /// Ours: the activity regulariser acts only above this firing rate (spikes per
    /// neuron per step, averaged as `activity_weighting` says): `activity` times
    /// `max(0, rate - activity_target)` per batch, a budget rather than a pull toward
    /// silence. 0 (the default): `activity` times the rate. Must lie in `[0, 1)`.
    #[serde(default)]
    pub activity_target: f32,
    /// Ours: a factor on each named spiking layer's share of the activity regulariser
    /// (1 for a layer not named), so that one layer can be held sparser than the rest;
    /// e.g. `{ dec3 = 2.0 }`, where `dec3`, at full resolution, fires most. The target
    /// compares with the rate so weighed. Factors must be finite and >= 0.
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub activity_scales: std::collections::BTreeMap<String, f32>,
    /// Ours: the spike activity the regulariser's weight is steered to, in the figure
    /// `spikeflow energy` reports (input spikes over input neurons of every inference
    /// layer, the network's input included; `activity_weighting = "energy"` only). After
    /// each epoch from `activity_from` on, the weight is multiplied by `exp(gain min(a /
    /// B - 1, 1))`, `a` the epoch's mean activity over its training batches, `B` this
    /// budget, `gain` [`TrainConfig::activity_budget_gain`], and kept within 1/100 and 100
    /// times `activity` (its start): a multiplier of a constraint `a <= B`, raised while
    /// the network spends more and lowered while it spends less, where a fixed weight
    /// lets the activity drift as training goes on. The activity is measured on the
    /// training crops, whose borders fire less than whole frames do (64 x 64 crops of the
    /// 3-D rooms: about 0.8 x the figure on their whole 128 x 128 frames, and from 0.7 to
    /// 1.0 x between runs of one recipe; the validation worlds' whole frames predict a
    /// test suite's no better, docs/experiments.md, 2026-12-22 afternoon). Each epoch's
    /// weight and activity are in the log, from which `--resume` takes them up. `None`
    /// (the default): `activity` throughout.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub activity_budget: Option<f32>,
    /// How fast the budget's multiplier moves ([`TrainConfig::activity_budget`]): at
    /// 1, an epoch 10 % over the budget raises the weight by 10.5 %. The activity follows
    /// a new weight over tens of epochs, so a gain much above `1 / epochs of that lag`
    /// overshoots; the default is 0.05. Finite and > 0.
    #[serde(default = "default_budget_gain")]
    pub activity_budget_gain: f32,
    /// Ours: epochs (0-based, as [`TrainConfig::lr_milestones`]) from which the activity
    /// budget is multiplied by `activity_budget_gamma`, so that a budget can follow a
    /// drop of the learning rate. Each epoch's activity is compared with the budget that
    /// epoch trained under ([`TrainConfig::budget_at`]), so a run resumed at a milestone
    /// trains as this one does. Empty (the default): one budget throughout.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub activity_budget_milestones: Vec<usize>,
    /// The factor on the budget at each of `activity_budget_milestones`: finite, > 0.
    #[serde(default = "default_gamma")]
    pub activity_budget_gamma: f32,
    /// Ours, after the lower-bound rate regulariser of Zenke & Vogels (2021): a floor
    /// under each channel's firing rate in the layers the activity regulariser covers,
    /// so that the regulariser thins the channels out instead of silencing some whole
    /// (the shipped network's dec0-dec2 fire in 49, 36 and 30 of their 64, 64 and 48
    /// channels; `spikeflow energy` lists the silent ones). See [`ChannelFloor`].
    /// `None` (the default): no floor.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub channel_floor: Option<ChannelFloor>,
    /// Keep an exponential moving average of the weights with this decay per step
    /// (Polyak averaging; e.g. 0.995, a horizon of about 200 steps) and validate, select
    /// and save `best` with the averaged weights. `None`: the raw weights throughout.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weight_average: Option<f32>,
    /// Train on the ground-truth flow instead of the paper's loss (see [`Supervision`]).
    #[serde(default)]
    pub supervision: Supervision,
    /// Ours, a diagnostic: with `supervision`, the L1 of u and of v weighted by these
    /// (each pixel's valid entries weighted so, the sum divided by the weights' sum over
    /// them), e.g. `[0.0, 1.0]` for v alone, to tell whether a network can learn one
    /// component when the other does not compete for its features. Finite, >= 0, not
    /// both 0; `[1.0, 1.0]` (the default) is the plain L1.
    #[serde(default = "unit_pair", skip_serializing_if = "is_unit_pair")]
    pub supervision_weights: [f32; 2],
    /// The self-supervised data term beside the smoothness (see [`SelfSupervision`]).
    #[serde(default)]
    pub self_supervision: SelfSupervision,
    /// At most this many batches per epoch (all samples when absent).
    pub batches_per_epoch: Option<usize>,
    /// At most this many validation samples (per validation sequence for `val-aee`).
    pub val_samples: usize,
    pub threads: usize,
    /// Data-parallel shards of every batch ([`crate::parallel`]): `batch / shards` samples
    /// of each step come from each shard's share of the training recordings, and the
    /// step's gradient is the mean of the shards' gradients. Part of the recipe: the same
    /// value gives the same weights on any number of processes up to it. 1 (the default)
    /// is one batch over all recordings.
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub shards: usize,
    /// Which epoch's weights the `best` checkpoint keeps, beside the last epoch's.
    #[serde(default)]
    pub select: Select,
    /// Start from the weights of this checkpoint (a stem such as `RUN/checkpoint`, or a
    /// run folder for its last epoch) instead of fresh ones. A spike-count twin's
    /// checkpoint under a spiking `net` is converted first
    /// ([`FlowNet::to_integrate_and_fire`], with `net`'s `drain_steps`, and signed neurons if `net`'s `reset` is `signed`): STBP then fine-tunes the converted network
    /// (hybrid training after Rathi et al. 2020). The checkpoint's network, converted or
    /// not, must be `net`. Only a fresh run reads it; `--resume` continues from its own
    /// checkpoint.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub init: Option<PathBuf>,
}

/// [`TrainConfig::channel_floor`]: `weight` times the mean, over the covered layers and
/// their channels, of `max(0, rate - r_c)`, `r_c` channel `c`'s spikes per neuron and
/// step over the batch. A channel under the floor is pulled up by `weight / (L C)` per
/// unit of rate (`L` layers, `C` channels), where the activity term pulls it down by
/// `activity` times its layer's share over `C`: a `weight` above `activity` times `L`
/// times the largest share holds every channel at the floor. The gradient reaches a
/// channel only through its neurons within the surrogate's window of the threshold, so
/// the floor keeps channels from dying rather than waking dead ones.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChannelFloor {
    /// Spikes per neuron and step, in `(0, 1)`.
    pub rate: f32,
    /// Finite and > 0.
    pub weight: f32,
}

/// How the activity regulariser averages the spiking layers' firing rates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ActivityWeighting {
    /// The mean of the layers' rates: every layer counts alike, the bottleneck's few
    /// neurons as much as a full-resolution layer's many.
    #[default]
    Layers,
    /// Spikes over neurons across the layers, each layer weighted by its neuron count.
    Neurons,
    /// Ours: the figure `spikeflow energy` reports, spikes over input neurons across the
    /// inference layers: each layer's spikes counted as often as later layers read them
    /// ([`crate::topology::Topology::reads`]: twice for an encoder layer read again by a
    /// skip, four times for an upsampled decoder layer, once for `dec3`), the network's
    /// input among the neurons (its spikes are no weight's doing and stay out).
    Energy,
}

/// The validation score that picks the `best` checkpoint (lowest wins).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Select {
    /// No `best` checkpoint: the last epoch is the network (the paper's protocol).
    #[default]
    Last,
    /// The validation loss (photometric + smoothness, no ground truth needed).
    ValLoss,
    /// The AEE on the validation sequences (their ground truth; whole frames, the
    /// dense engine, the evaluation protocol of `spikeflow eval`). The validation worlds
    /// must not be test suites, or the test score picks the network.
    ValAee,
}

fn one() -> usize {
    1
}

fn is_one(n: &usize) -> bool {
    *n == 1
}

pub(super) fn unit_pair() -> [f32; 2] {
    [1.0, 1.0]
}

fn is_unit_pair(w: &[f32; 2]) -> bool {
    *w == unit_pair()
}

fn default_gamma() -> f32 {
    0.5
}

/// A multi-step schedule's factor at epoch `epoch` (0-based): `gamma` once for each
/// milestone at or before it.
fn milestone_factor(milestones: &[usize], gamma: f32, epoch: usize) -> f32 {
    let passed = milestones.iter().filter(|&&m| m <= epoch).count();
    gamma.powi(passed as i32)
}

fn is_zero(v: &usize) -> bool {
    *v == 0
}

fn default_budget_gain() -> f32 {
    0.05
}

impl TrainConfig {
    /// Reads a training configuration from a TOML file. A top-level `base = "PATH"`
    /// (relative to the file's folder) makes the file an overlay: the base is read first
    /// (itself possibly an overlay, at most 8 deep) and the file's keys replace its keys,
    /// tables merged key by key and arrays replaced whole, so an experiment states only
    /// what it changes.
    pub fn from_file(path: &Path) -> Result<TrainConfig> {
        let table = overlaid_table(path, 0)?;
        table
            .try_into()
            .map_err(|e: toml::de::Error| Error::file(path, e))
    }

    /// Trains on `names` alone from the first epoch: `train` replaced, no `train_later`.
    pub fn set_train(&mut self, names: Vec<String>) {
        self.train = names;
        self.train_later.clear();
        self.train_later_from = 0;
    }

    /// Every training recording's name: `train`, then `train_later`.
    pub fn train_all(&self) -> impl Iterator<Item = &String> {
        self.train.iter().chain(&self.train_later)
    }

    /// Whether epoch `epoch` (0-based) draws from the recording `name`: a `train_later`
    /// one only from `train_later_from` on.
    pub fn trains_on(&self, name: &str, epoch: usize) -> bool {
        epoch >= self.train_later_from || !self.train_later.iter().any(|n| n == name)
    }

    /// The learning rate of epoch `epoch` (0-based): `lr` times `lr_gamma` for each
    /// milestone at or before it.
    pub fn lr_at(&self, epoch: usize) -> f32 {
        self.lr * milestone_factor(&self.lr_milestones, self.lr_gamma, epoch)
    }
    /// The paper's optimisation settings around a network preset.
    pub fn new(net: NetConfig) -> Self {
        TrainConfig {
            net,
            data: DataConfig::default(),
            train: vec!["sim3d-room_flying-train1".into()],
            val: vec!["sim3d-room_flying-val1".into()],
            epochs: 100,
            batch: 8,
            lr: 1e-3,
            train_later: Vec::new(),
            train_later_from: 0,
            lr_milestones: Vec::new(),
            lr_gamma: default_gamma(),
            lambda: 0.5,
            weight_decay: 0.0,
            seed: 1,
            flips: true,
            rotations: false,
            event_dropout: 0.0,
            photometric_mean: false,
            photometric_blurs: Vec::new(),
            activity: 0.0,
            activity_from: 0,
            activity_layers: None,
            activity_weighting: ActivityWeighting::Layers,
            activity_target: 0.0,
            activity_scales: Default::default(),
            activity_budget: None,
            activity_budget_gain: default_budget_gain(),
            activity_budget_milestones: Vec::new(),
            activity_budget_gamma: default_gamma(),
            channel_floor: None,
            weight_average: None,
            supervision: Supervision::Off,
            supervision_weights: unit_pair(),
            self_supervision: SelfSupervision::Photometric,
            batches_per_epoch: None,
            val_samples: 64,
            threads: 2,
            shards: 1,
            select: Select::Last,
            init: None,
        }
    }
    /// What a batch's loss is made of.
    pub fn objective(&self) -> Objective {
        Objective {
            loss: self.loss(),
            activity: self.activity,
            activity_mask: self.activity_mask(),
            activity_weighting: self.activity_weighting,
            activity_target: self.activity_target,
            activity_scales: self.activity_scales(),
            channel_floor: self.channel_floor,
            supervision: self.supervision,
            supervision_weights: self.supervision_weights,
            self_supervision: self.self_supervision,
            photometric_blurs: self.photometric_blurs.clone(),
        }
    }
    /// Bit `i` set where the `i`-th spiking layer ([`crate::topology::LAYER_NAMES`]) is in
    /// `activity_layers` (every bit without it). Bit 8, the head, is never read.
    fn activity_mask(&self) -> u32 {
        match &self.activity_layers {
            None => u32::MAX,
            Some(names) => crate::topology::LAYER_NAMES
                .iter()
                .enumerate()
                .filter(|(_, n)| names.iter().any(|m| m == *n))
                .fold(0, |m, (i, _)| m | 1 << i),
        }
    }
    /// Each spiking layer's factor in the activity regulariser (`activity_scales`).
    fn activity_scales(&self) -> [f32; 8] {
        std::array::from_fn(|i| {
            let name = crate::topology::LAYER_NAMES[i];
            self.activity_scales.get(name).copied().unwrap_or(1.0)
        })
    }
    /// The objective of epoch `epoch` (0-based): [`TrainConfig::objective`], without the
    /// activity regulariser before `activity_from`.
    pub fn objective_at(&self, epoch: usize) -> Objective {
        let mut o = self.objective();
        if epoch < self.activity_from {
            o.activity = 0.0;
        }
        o
    }
    /// The activity budget of epoch `epoch` (0-based): `activity_budget` times
    /// `activity_budget_gamma` for each milestone at or before it.
    pub fn budget_at(&self, epoch: usize) -> Option<f32> {
        let factor = milestone_factor(
            &self.activity_budget_milestones,
            self.activity_budget_gamma,
            epoch,
        );
        self.activity_budget.map(|b| b * factor)
    }
    /// The regulariser's weight after epoch `epoch` (0-based), trained at weight
    /// `weight`, whose training batches fired at `activity`
    /// ([`TrainConfig::activity_budget`]); `weight` itself without a budget.
    pub fn budget_step(&self, weight: f32, activity: f64, epoch: usize) -> f32 {
        let Some(budget) = self.budget_at(epoch) else {
            return weight;
        };
        let off = (activity / f64::from(budget) - 1.0).min(1.0);
        let factor = (f64::from(self.activity_budget_gain) * off).exp();
        let (lo, hi) = (self.activity / 100.0, self.activity * 100.0);
        ((f64::from(weight) * factor) as f32).clamp(lo, hi)
    }
    pub fn loss(&self) -> LossConfig {
        LossConfig {
            lambda: self.lambda,
            reduction: if self.photometric_mean {
                flow_losses::PhotometricReduction::MeanValid
            } else {
                flow_losses::PhotometricReduction::Sum
            },
            ..LossConfig::default()
        }
    }
}

/// The TOML table of `path` with its `base` chain applied ([`TrainConfig::from_file`]).
fn overlaid_table(path: &Path, depth: usize) -> Result<toml::Table> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::file(path, e))?;
    let mut table: toml::Table = text
        .parse()
        .map_err(|e: toml::de::Error| Error::file(path, e))?;
    let Some(base) = table.remove("base") else {
        return Ok(table);
    };
    let toml::Value::String(base) = base else {
        return Err(Error::file(path, "`base` must be a path (a string)"));
    };
    if depth >= 8 {
        return Err(Error::file(
            path,
            "more than 8 nested `base` files (a cycle?)",
        ));
    }
    let base_path = path.parent().unwrap_or(Path::new(".")).join(base);
    let mut merged = overlaid_table(&base_path, depth + 1)?;
    merge_into(&mut merged, table);
    Ok(merged)
}

/// `overlay`'s keys into `base`: tables merged recursively, anything else replaced.
fn merge_into(base: &mut toml::Table, overlay: toml::Table) {
    for (key, value) in overlay {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge_into(b, o),
            (_, v) => {
                base.insert(key, v);
            }
        }
    }
}

/// Training on the ground-truth flow: the loss is the mean L1 distance of the composed
/// flow to the ground truth over each sample's frame interval
/// ([`flow_losses::ground_truth_l1`], RAFT's loss, which the thesis's chapter 4 trains
/// with; side heads likewise) in place of eq. (10), plus the activity regulariser. Every
/// training and validation world needs ground truth (the simulator's suites have it). A
/// reference for what the network can learn from the events given exact targets, not the
/// SNN paper's self-supervised method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Supervision {
    /// The paper's self-supervised loss, eq. (10).
    #[default]
    Off,
    /// The L1 over every pixel of the view.
    AllPixels,
    /// The L1 over the pixels with an event in the sample's slices (as seen by the
    /// network, after any dropout), where the evaluation's AEE reads the flow.
    EventPixels,
}

/// The self-supervised data term, beside `lambda` times the smoothness (eq. 13).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum SelfSupervision {
    /// The SNN paper's photometric term (eq. 11-12) between the frame pair.
    #[default]
    Photometric,
    /// Contrast maximisation of the frame interval's events warped by the flow
    /// ([`flow_losses::contrast_maximisation`]; Zhu et al. 2019, the loss of
    /// tudelft/event_flow): needs no frames, so it trains on event-only recordings too.
    ContrastMaximisation,
}

/// Refuses an activity budget outside (0, 1) (before or after its milestones), without a
/// regulariser to steer, or over another figure than the energy one it is stated in, and
/// milestones without a budget.
fn check_budget(config: &TrainConfig) -> Result<()> {
    let Some(b) = config.activity_budget else {
        if config.activity_budget_milestones.is_empty() {
            return Ok(());
        }
        return Err(Error::Config(
            "activity_budget_milestones need an activity_budget to move".into(),
        ));
    };
    let gain = config.activity_budget_gain;
    let gamma = config.activity_budget_gamma;
    // The budget after the last milestone, the furthest the milestones move it.
    let last = config.activity_budget_milestones.iter().max().copied();
    let last_budget = last.and_then(|e| config.budget_at(e)).unwrap_or(b);
    let why = if !(b > 0.0 && b < 1.0) {
        format!("must lie in (0, 1), got {b}")
    } else if !(gain > 0.0 && gain.is_finite()) {
        format!("needs activity_budget_gain finite and > 0, got {gain}")
    } else if !(gamma > 0.0 && gamma.is_finite() && last_budget > 0.0 && last_budget < 1.0) {
        format!(
            "needs activity_budget_gamma finite and > 0, and every budget it sets in (0, 1), got gamma {gamma}"
        )
    } else if config.activity <= 0.0 {
        "needs activity > 0, the weight it starts from".into()
    } else if config.activity_weighting != ActivityWeighting::Energy {
        "needs activity_weighting = \"energy\", the figure it is stated in".into()
    } else if config.activity_target > 0.0 {
        "and activity_target are two ways to a budget; give one".into()
    } else {
        return Ok(());
    };
    Err(Error::Config(format!("activity_budget {why}")))
}

/// Refuses `train_later` recordings also in `train` or named twice, and a
/// `train_later_from` without them.
fn check_train_later(config: &TrainConfig) -> Result<()> {
    let later = &config.train_later;
    let why = if let Some(n) = later.iter().find(|n| config.train.contains(n)) {
        format!("names {n}, which train already has")
    } else if let Some((i, n)) = later
        .iter()
        .enumerate()
        .find(|(i, n)| later[..*i].contains(n))
        .map(|(i, n)| (i, n.clone()))
    {
        format!("names {n} twice (entry {})", i + 1)
    } else if later.is_empty() && config.train_later_from > 0 {
        "is empty, so train_later_from has nothing to add".into()
    } else {
        return Ok(());
    };
    Err(Error::Config(format!("train_later {why}")))
}

/// Refuses a channel floor outside (0, 1), without a positive weight, or on a network
/// without spikes.
fn check_channel_floor(config: &TrainConfig) -> Result<()> {
    let Some(ChannelFloor { rate, weight }) = config.channel_floor else {
        return Ok(());
    };
    let why = if !(rate > 0.0 && rate < 1.0) {
        format!("rate must lie in (0, 1), got {rate}")
    } else if !(weight > 0.0 && weight.is_finite()) {
        format!("weight must be finite and > 0, got {weight}")
    } else if config.net.kind() != crate::Kind::Spiking {
        "needs a spiking network, whose channels fire".into()
    } else {
        return Ok(());
    };
    Err(Error::Config(format!("channel_floor {why}")))
}

/// Refuses a training config no run can use, naming the key: sizes, rates and
/// weights, the budget, the channel floor, the later recordings, and the options.
pub(super) fn check_config(config: &TrainConfig) -> Result<()> {
    check_sizes_and_rates(config)?;
    check_budget(config)?;
    check_channel_floor(config)?;
    check_train_later(config)?;
    check_options(config)
}

/// Batch, epochs, shards, threads, learning rate and the loss weights.
fn check_sizes_and_rates(config: &TrainConfig) -> Result<()> {
    if config.batch == 0 || config.epochs == 0 {
        return Err(Error::Config("batch and epochs must be > 0".into()));
    }
    if config.epochs > MAX_EPOCHS {
        return Err(Error::Config(format!(
            "epochs = {} is more than {MAX_EPOCHS}",
            config.epochs
        )));
    }
    if config.batches_per_epoch == Some(0) {
        return Err(Error::Config(
            "batches_per_epoch = 0 trains nothing: give at least 1, or leave it out for every sample".into(),
        ));
    }
    if config.shards == 0 || !config.batch.is_multiple_of(config.shards) {
        return Err(Error::Config(format!(
            "shards = {} must be at least 1 and divide batch = {}",
            config.shards, config.batch
        )));
    }
    if !(1..=MAX_THREADS).contains(&config.threads) {
        return Err(Error::Config(format!(
            "threads = {} must lie in 1..={MAX_THREADS}",
            config.threads
        )));
    }
    if !(config.lr > 0.0
        && config.lr.is_finite()
        && config.lr_gamma > 0.0
        && config.lr_gamma.is_finite())
    {
        return Err(Error::Config(format!(
            "lr and lr_gamma must be > 0, got {} and {}",
            config.lr, config.lr_gamma
        )));
    }
    for (key, v) in [
        ("lambda", config.lambda),
        ("weight_decay", config.weight_decay),
        ("activity", config.activity),
        ("supervision_weights[0]", config.supervision_weights[0]),
        ("supervision_weights[1]", config.supervision_weights[1]),
    ] {
        if !(v >= 0.0 && v.is_finite()) {
            return Err(Error::Config(format!(
                "{key} must be finite and >= 0, got {v}"
            )));
        }
    }
    if !(0.0..1.0).contains(&config.activity_target) {
        return Err(Error::Config(format!(
            "activity_target must lie in [0, 1), got {}",
            config.activity_target
        )));
    }
    if config.supervision_weights == [0.0, 0.0] {
        return Err(Error::Config(
            "supervision_weights = [0, 0] leaves nothing to learn".into(),
        ));
    }
    Ok(())
}

/// The activity layers and scales, event dropout, side heads, blurs and averaging.
fn check_options(config: &TrainConfig) -> Result<()> {
    if !(0.0..1.0).contains(&config.event_dropout) {
        return Err(Error::Config(format!(
            "event_dropout must lie in [0, 1), got {}",
            config.event_dropout
        )));
    }
    let spiking = &crate::topology::LAYER_NAMES[..crate::topology::LAYER_NAMES.len() - 1];
    if let Some(bad) = config
        .activity_layers
        .iter()
        .flatten()
        .chain(config.activity_scales.keys())
        .find(|n| !spiking.contains(&n.as_str()))
    {
        return Err(Error::Config(format!(
            "activity_layers / activity_scales: no spiking layer `{bad}` (enc0..enc3, dec0..dec3)"
        )));
    }
    if let Some((name, s)) = config
        .activity_scales
        .iter()
        .find(|(_, s)| !(s.is_finite() && **s >= 0.0))
    {
        return Err(Error::Config(format!(
            "activity_scales: `{name}` must be finite and >= 0, got {s}"
        )));
    }
    if config.self_supervision == SelfSupervision::ContrastMaximisation
        && config.net.side_heads.is_some()
    {
        return Err(Error::Config(
            "self_supervision = \"contrast-maximisation\" scores the full-resolution flow only: side_heads must be off".into(),
        ));
    }
    if let Some(r) = config.photometric_blurs.iter().find(|&&r| r == 0 || r > 32) {
        return Err(Error::Config(format!(
            "photometric_blurs: radius {r} must lie in 1..=32 px"
        )));
    }
    if let Some(d) = config.weight_average
        && !(d > 0.0 && d < 1.0)
    {
        return Err(Error::Config(format!(
            "weight_average = {d}: the decay per step must lie in (0, 1)"
        )));
    }
    Ok(())
}
