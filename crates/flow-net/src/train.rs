//! Self-supervised training (SNN paper section 2.4-2.5, eq. 10-13): the flows of a
//! sample's slices are composed and scored by the photometric + λ smoothness loss on the
//! two gray frames; Adam (lr 1e-3, batch 8, λ = 0.5 by default); seeded augmentation
//! (random crops to the network's input size, horizontal and vertical flips, optionally
//! transposition, which with the flips gives the 90° rotations); validation
//! each epoch; an atomic checkpoint each epoch from which `resume` continues bit for bit
//! (the shuffling and augmentation of epoch `e` are drawn from `seed` and `e` alone);
//! optionally a second checkpoint, `best`, of the epoch that scored best on validation
//! (its loss, or its AEE when the validation worlds have ground truth).

use crate::config::{Activation, NetConfig, Neurons, Twin};
use crate::data::{BatchItem, DataConfig, PixelDrop, Sequence, View, batch};
use crate::error::{Error, Result};
use crate::model::FlowNet;
use crate::progress::Progress;
use flow_eval::protocol::EvalConfig;
use flow_losses::LossConfig;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
pub use stbp_autograd::param::checkpoint_paths;
use stbp_autograd::{Adam, Tape, Tensor, Var};
use std::path::{Path, PathBuf};
use std::time::Instant;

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

fn unit_pair() -> [f32; 2] {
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

/// One epoch's line of the training log.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EpochLog {
    pub epoch: usize,
    pub train_loss: f64,
    pub train_photometric: f64,
    pub train_smoothness: f64,
    pub val_loss: f64,
    /// AEE on the validation sequences (computed with `select = "val-aee"`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub val_aee: Option<f64>,
    pub samples: usize,
    pub samples_per_s: f64,
    pub seconds: f64,
    /// The training batches' mean spike activity, as `spikeflow energy` figures it,
    /// in epochs with the activity regulariser on.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub train_activity: Option<f64>,
    /// The activity regulariser's weight in this epoch (steered with an activity budget).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub activity_weight: Option<f64>,
    /// The spike activity on the validation worlds' whole frames, as `spikeflow energy`
    /// figures it (spiking networks with `select = "val-aee"`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub val_activity: Option<f64>,
}

impl EpochLog {
    /// The line a training run prints after the epoch.
    pub fn summary(&self) -> String {
        let aee = self
            .val_aee
            .map_or(String::new(), |a| format!(" (AEE {a:.3})"));
        let activity = self
            .train_activity
            .zip(self.activity_weight)
            .map_or(String::new(), |(a, w)| {
                format!(", activity {:.2} % at weight {w:.3}", 100.0 * a)
            });
        let activity = match self.val_activity {
            Some(v) => format!("{activity}, validation activity {:.2} %", 100.0 * v),
            None => activity,
        };
        format!(
            "epoch {}: train loss {:.4} (photometric {:.4}, smoothness {:.4}), validation {:.4}{aee}, {:.2} samples/s{activity}",
            self.epoch,
            self.train_loss,
            self.train_photometric,
            self.train_smoothness,
            self.val_loss,
            self.samples_per_s,
        )
    }
}

/// A network, its optimizer and its history.
#[derive(Debug, Clone)]
pub struct Trainer {
    pub config: TrainConfig,
    pub net: FlowNet,
    pub adam: Adam,
    /// Epochs done.
    pub epoch: usize,
    pub log: Vec<EpochLog>,
    /// The moving average of the weights (with `weight_average`), saved beside the
    /// checkpoint as `<stem>.average.safetensors`.
    pub average: Option<stbp_autograd::Params>,
    /// Time per op over the training steps of this process (not saved).
    pub profile: stbp_autograd::Profile,
    /// Time in steps and in the gradient exchange of this process (not saved).
    pub exchange: crate::parallel::ExchangeStats,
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

/// What [`batch_loss`] minimises: eq. (10) with `loss` (its data term `self_supervision`;
/// or, with `supervision`, the L1 distance to the ground truth; eq. 10's terms reported
/// either way), plus `activity` times the spiking layers' mean firing rate.
#[derive(Debug, Clone, PartialEq)]
pub struct Objective {
    pub loss: LossConfig,
    pub activity: f32,
    /// The layers the activity term covers (bit `i`: the `i`-th spiking layer).
    pub activity_mask: u32,
    pub activity_weighting: ActivityWeighting,
    /// The rate below which the activity term is zero ([`TrainConfig::activity_target`]).
    pub activity_target: f32,
    /// Each spiking layer's factor in the activity term (`TrainConfig::activity_scales`).
    pub activity_scales: [f32; 8],
    /// The floor under each covered channel's rate ([`TrainConfig::channel_floor`]).
    pub channel_floor: Option<ChannelFloor>,
    pub supervision: Supervision,
    /// The weights of u and v in the supervised L1 ([`TrainConfig::supervision_weights`]).
    pub supervision_weights: [f32; 2],
    pub self_supervision: SelfSupervision,
    /// Radii of the blurred frames' photometric terms ([`TrainConfig::photometric_blurs`]).
    pub photometric_blurs: Vec<usize>,
}

impl From<LossConfig> for Objective {
    /// The paper's objective: eq. (10) alone.
    fn from(loss: LossConfig) -> Self {
        Objective {
            loss,
            activity: 0.0,
            activity_mask: u32::MAX,
            activity_weighting: ActivityWeighting::Layers,
            activity_target: 0.0,
            activity_scales: [1.0; 8],
            channel_floor: None,
            supervision: Supervision::Off,
            supervision_weights: unit_pair(),
            self_supervision: SelfSupervision::Photometric,
            photometric_blurs: Vec::new(),
        }
    }
}

/// Loss terms of one batch.
#[derive(Debug, Clone, Copy)]
pub struct BatchLoss {
    pub total: f64,
    pub photometric: f64,
    pub smoothness: f64,
    /// The batch's spike activity as `spikeflow energy` figures it
    /// ([`BatchFlows::input_spikes`]), where the activity term was computed.
    pub activity: Option<f64>,
}

/// What [`batch_loss`] builds: the loss terms, the composed flow `[B, 2, h, w]`, and the
/// batch's spike activity as `spikeflow energy` figures it (where the activity term is
/// on).
#[derive(Debug, Clone, Copy)]
pub struct BatchTerms {
    pub loss: flow_losses::Loss,
    pub flow: Var,
    pub activity: Option<f32>,
}

/// A batch's flows on the tape.
#[derive(Debug, Clone)]
pub struct BatchFlows {
    /// The main head's flow `[B, 2, h, w]`, composed over each sample's slices.
    pub flow: Var,
    /// The side heads' flows (`NetConfig::side_heads`), composed likewise, coarse to
    /// fine; empty without side heads.
    pub sides: Vec<Var>,
    /// Each spiking layer's mean firing rate on each slot (with `rates` asked for).
    pub rates: Vec<Var>,
    /// The neurons each of `rates` averages over.
    pub neurons: Vec<f32>,
    /// The spiking layer (its index in `enc0`..`dec3`) each of `rates` belongs to.
    pub rate_layers: Vec<usize>,
    /// The output `[T N, C, H, W]` each of `rates` averages.
    pub rate_outputs: Vec<Var>,
    /// How often the energy analysis counts a spike of each spiking layer
    /// ([`crate::topology::Topology::spike_reads`]).
    pub layer_reads: [f32; 8],
    /// The inference layers' input neurons over every slot and step, as the energy
    /// analysis counts them (the network's input included).
    pub input_neurons: f32,
    /// The spikes those input neurons receive, as the energy analysis counts them (each
    /// spike of either sign as often as it is read, the network's input included):
    /// over `input_neurons`, the batch's figure of `spikeflow energy`.
    pub input_spikes: f32,
    /// The gray frames bracketing each sample, `[B, 1, h, w]`.
    pub frames: (Var, Var),
}

/// Runs the network on a batch; `None` when no sample has a slice. With `rates`
/// (spiking only), also each spiking layer's firing rate on the tape.
pub fn batch_flows(
    net: &FlowNet,
    tape: &mut Tape,
    vars: &[Var],
    items: &[BatchItem<'_>],
    rates: Option<u32>,
) -> Result<Option<BatchFlows>> {
    let crate::data::Batch {
        slots,
        first_frames,
        second_frames,
    } = batch(items);
    let b = items.len();
    let Some(v0) = items.first().map(|x| x.view) else {
        return Ok(None);
    };
    let (h, w) = (v0.h, v0.w);
    let mut flows = Vec::with_capacity(slots.len());
    let mut sides: Vec<Vec<Var>> = Vec::new();
    let mut layer_rates = Vec::new();
    let mut neurons = Vec::new();
    let mut rate_layers = Vec::new();
    let mut rate_outputs = Vec::new();
    let (mut input_neurons, mut input_spikes) = (0.0, 0.0);
    let spikes = |t: &Tensor| t.data().iter().map(|v| v.abs()).sum::<f32>();
    let layer_reads = net.topology().spike_reads();
    for slot in &slots {
        let input = net.input(&slot.spikes, slot.steps, &slot.lengths, h, w)?;
        let x = tape.leaf(input, false);
        let out = net.forward(tape, vars, x, slot.steps)?;
        // The spiking layers' firing rates, and the sigmoid twin's mean activations.
        let bounded = matches!(
            net.config.neurons,
            Neurons::Spiking(_)
                | Neurons::Twin(Twin {
                    activation: Activation::Sigmoid { .. },
                    ..
                })
        );
        if let Some(mask) = rates.filter(|_| bounded) {
            input_neurons += tape.value(x).len() as f32;
            input_spikes += spikes(tape.value(x));
            for (o, f) in out.layer_outputs.iter().zip(&layer_reads) {
                input_neurons += f * tape.value(*o).len() as f32;
                input_spikes += f * spikes(tape.value(*o));
            }
            let covered = out
                .layer_outputs
                .into_iter()
                .enumerate()
                .filter(|(i, _)| mask & (1 << i) != 0);
            for (i, o) in covered {
                let n = tape.value(o).len().max(1) as f32;
                let s = tape.sum(o);
                layer_rates.push(tape.scale(s, 1.0 / n));
                neurons.push(n);
                rate_layers.push(i);
                rate_outputs.push(o);
            }
        }
        sides.resize(out.side_flows.len(), Vec::new());
        for (k, f) in out.side_flows.into_iter().enumerate() {
            sides[k].push(f);
        }
        flows.push(out.flow);
    }
    let Some(flow) = flow_losses::compose(tape, &flows)? else {
        return Ok(None);
    };
    let mut composed = Vec::with_capacity(sides.len());
    for k in &sides {
        composed.extend(flow_losses::compose(tape, k)?);
    }
    let a = tape.leaf(Tensor::new(&[b, 1, h, w], first_frames)?, false);
    let c = tape.leaf(Tensor::new(&[b, 1, h, w], second_frames)?, false);
    Ok(Some(BatchFlows {
        flow,
        sides: composed,
        rates: layer_rates,
        neurons,
        rate_layers,
        rate_outputs,
        layer_reads,
        input_neurons,
        input_spikes,
        frames: (a, c),
    }))
}

/// 1 where a batch's sample has an event in its view (any slice, after any dropout),
/// else 0, for both flow components: `[B, 2, h, w]` flat, the pixels the evaluation's AEE
/// reads.
pub fn event_pixel_mask(items: &[BatchItem<'_>]) -> Vec<f32> {
    let mut mask = Vec::new();
    for &BatchItem { seq, sample, view } in items {
        let plane = view.h * view.w;
        let mut m = vec![0f32; 2 * plane];
        for c in &sample.slices {
            for a in view.spikes(c, seq.height, seq.width, 0) {
                let p = a as usize % plane;
                (m[p], m[plane + p]) = (1.0, 1.0);
            }
        }
        mask.extend(m);
    }
    mask
}

/// The ground-truth flow of a batch's samples through their views, `[B, 2, h, w]`, and
/// its validity (1 where finite, and with `at_events` where the sample has an event; 0
/// over a sample whose interval the ground truth does not cover; u's entries times
/// `weights[0]`, v's times `weights[1]`), on `tape`.
fn batch_ground_truth(
    tape: &mut Tape,
    items: &[BatchItem<'_>],
    at_events: bool,
    weights: [f32; 2],
) -> Result<(Var, Var)> {
    let mut gt = Vec::new();
    let mut shape = [items.len(), 2, 0, 0];
    for &BatchItem { seq, sample, view } in items {
        (shape[2], shape[3]) = (view.h, view.w);
        match seq.ground_truth(sample)? {
            Some((u, v)) => gt.extend(view.flow(&u, &v)),
            None => gt.extend(std::iter::repeat_n(f32::NAN, 2 * view.h * view.w)),
        }
    }
    let mut valid: Vec<f32> = gt
        .iter()
        .map(|g| f32::from(u8::from(g.is_finite())))
        .collect();
    if at_events {
        valid
            .iter_mut()
            .zip(event_pixel_mask(items))
            .for_each(|(v, m)| *v *= m);
    }
    if weights != unit_pair() {
        let plane = shape[2] * shape[3];
        for (i, v) in valid.iter_mut().enumerate() {
            *v *= weights[i / plane.max(1) % 2];
        }
    }
    gt.iter_mut()
        .filter(|g| !g.is_finite())
        .for_each(|g| *g = 0.0);
    let g = tape.leaf(Tensor::new(&shape, gt)?, false);
    let m = tape.leaf(Tensor::new(&shape, valid)?, false);
    Ok((g, m))
}

/// Runs the network on a batch and builds its loss on `tape` (`None` when no sample has
/// a slice). With
/// side heads the total also holds their losses times their weight (the reported
/// photometric and smoothness terms stay the main head's); with `activity > 0`
/// (spiking only), `activity` times the mean firing rate of the spiking layers. With
/// `supervision`, the total is the L1 distance to the ground truth (side heads
/// likewise), and the photometric and smoothness terms are reported beside it.
pub fn batch_loss(
    net: &FlowNet,
    tape: &mut Tape,
    vars: &[Var],
    items: &[BatchItem<'_>],
    objective: &Objective,
) -> Result<Option<BatchTerms>> {
    let Some(out) = batch_flows(
        net,
        tape,
        vars,
        items,
        (objective.activity > 0.0 || objective.channel_floor.is_some())
            .then_some(objective.activity_mask),
    )?
    else {
        return Ok(None);
    };
    let (a, c) = out.frames;
    let loss = &objective.loss;
    let gt = match objective.supervision {
        Supervision::Off => None,
        Supervision::AllPixels => Some(batch_ground_truth(
            tape,
            items,
            false,
            objective.supervision_weights,
        )?),
        Supervision::EventPixels => Some(batch_ground_truth(
            tape,
            items,
            true,
            objective.supervision_weights,
        )?),
    };
    let l1 = |tape: &mut Tape, f: Var| {
        gt.map(|(g, m)| flow_losses::ground_truth_l1(tape, f, g, m))
            .transpose()
    };
    // The main head's eq. (10) terms are reported either way; a side head's are computed
    // only when they are its loss.
    let mut terms = flow_losses::total(tape, a, c, out.flow, loss)?;
    if let Some(t) = l1(tape, out.flow)? {
        terms.total = t;
    } else if objective.self_supervision == SelfSupervision::ContrastMaximisation {
        terms.total = contrast_total(tape, items, out.flow, terms.smoothness, loss.lambda)?;
    } else {
        for &radius in &objective.photometric_blurs {
            let blurred = |tape: &mut Tape, frame: Var| -> Result<Var> {
                let b = flow_losses::box_blur(tape.value(frame), radius)?;
                Ok(tape.leaf(b, false))
            };
            let (ab, cb) = (blurred(tape, a)?, blurred(tape, c)?);
            let coarse = flow_losses::photometric(tape, ab, cb, out.flow, loss)?;
            terms.total = tape.add(terms.total, coarse)?;
        }
    }
    let weight = net.config.side_heads.unwrap_or(0.0);
    for &f in &out.sides {
        let side = match l1(tape, f)? {
            Some(t) => t,
            None => flow_losses::total(tape, a, c, f, loss)?.total,
        };
        let weighted = tape.scale(side, weight);
        terms.total = tape.add(terms.total, weighted)?;
    }
    if let Some(penalty) = activity_penalty(tape, &out, objective)? {
        terms.total = tape.add(terms.total, penalty)?;
    }
    if let Some(floor) = objective.channel_floor {
        let layers: Vec<(usize, Var)> = out
            .rate_layers
            .iter()
            .copied()
            .zip(out.rate_outputs.iter().copied())
            .collect();
        if let Some(penalty) = channel_floor_penalty(tape, &layers, floor)? {
            terms.total = tape.add(terms.total, penalty)?;
        }
    }
    let activity = (!out.rates.is_empty()).then(|| out.input_spikes / out.input_neurons.max(1.0));
    Ok(Some(BatchTerms {
        loss: terms,
        flow: out.flow,
        activity,
    }))
}

/// `activity` times the covered layers' firing rate (averaged as `activity_weighting`
/// says, each layer's share times its `activity_scales` factor) above `activity_target`,
/// zero below it; `None` without rates or below it.
fn activity_penalty(
    tape: &mut Tape,
    out: &BatchFlows,
    objective: &Objective,
) -> Result<Option<Var>> {
    let total: f32 = out.neurons.iter().sum();
    let weights: Vec<f32> = out
        .neurons
        .iter()
        .zip(&out.rate_layers)
        .map(|(&n, &layer)| {
            let share = match objective.activity_weighting {
                ActivityWeighting::Layers => 1.0 / out.rates.len() as f32,
                ActivityWeighting::Neurons => n / total,
                ActivityWeighting::Energy => {
                    out.layer_reads[layer] * n / out.input_neurons.max(1.0)
                }
            };
            share * objective.activity_scales[layer]
        })
        .collect();
    let rate: f32 = out
        .rates
        .iter()
        .zip(&weights)
        .map(|(&r, &w)| tape.value(r).data()[0] * w)
        .sum();
    let target = objective.activity_target;
    if out.rates.is_empty() || objective.activity == 0.0 || (target > 0.0 && rate <= target) {
        return Ok(None);
    }
    let mut sum = tape.leaf(Tensor::scalar(-objective.activity * target), false);
    for (&r, &w) in out.rates.iter().zip(&weights) {
        let term = tape.scale(r, objective.activity * w);
        sum = tape.add(sum, term)?;
    }
    Ok(Some(sum))
}

/// Contrast maximisation of the batch's events under `flow` plus `lambda` smoothness.
fn contrast_total(
    tape: &mut Tape,
    items: &[BatchItem<'_>],
    flow: Var,
    smoothness: Var,
    lambda: f32,
) -> Result<Var> {
    let events: Vec<_> = items
        .iter()
        .enumerate()
        .flat_map(|(n, x)| x.view.events(x.seq, x.sample, n as u32))
        .collect();
    let cm = flow_losses::contrast_maximisation(tape, flow, events.into())?;
    let s = tape.scale(smoothness, lambda);
    Ok(tape.add(cm, s)?)
}

fn value(tape: &Tape, v: Var) -> f64 {
    tape.value(v).data().first().copied().unwrap_or(0.0) as f64
}

/// An epoch's losses summed over its samples, each batch's weighted by its samples.
#[derive(Debug, Default)]
struct EpochSums {
    total: f64,
    photometric: f64,
    smoothness: f64,
    samples: usize,
    /// Spike activity summed over the batches that measured it, and their number.
    activity: f64,
    activity_batches: usize,
}

/// [`ChannelFloor`]'s term over `layers` (each a spiking layer's index and its output
/// `[T N, C, H, W]` on one slot; a layer's slots pooled), `None` when every channel is at
/// or above the floor. Built as `sum(o * g)` with `g` the hinge's gradient with respect to
/// each spike (`-weight / (L C n_c)` in a channel under the floor, `n_c` its neurons over
/// the slots; 0 elsewhere), plus a constant that makes its value the hinge's: the exact
/// gradient of the term at these spikes.
fn channel_floor_penalty(
    tape: &mut Tape,
    layers: &[(usize, Var)],
    floor: ChannelFloor,
) -> Result<Option<Var>> {
    let mut by_layer: std::collections::BTreeMap<usize, Vec<Var>> = Default::default();
    for &(i, o) in layers {
        by_layer.entry(i).or_default().push(o);
    }
    let l = by_layer.len().max(1) as f32;
    let (mut value, mut linear) = (0.0f32, None::<Var>);
    for outputs in by_layer.values() {
        let shape = tape.value(outputs[0]).shape().to_vec();
        let (c, plane) = (shape[1].max(1), shape[2..].iter().product::<usize>().max(1));
        // Each channel's spikes and neurons over the layer's slots.
        let (mut spikes, mut neurons) = (vec![0f64; c], 0usize);
        for &o in outputs {
            let x = tape.value(o);
            let per = crate::model::per_channel(x, |p| p.iter().map(|v| f64::from(v.abs())).sum());
            spikes.iter_mut().zip(per).for_each(|(a, b)| *a += b);
            neurons += x.len() / c;
        }
        let neurons = neurons.max(1) as f32;
        let scale = floor.weight / (l * c as f32);
        let per_spike: Vec<f32> = (0..c)
            .map(|ch| {
                let short = floor.rate - spikes[ch] as f32 / neurons;
                if short > 0.0 {
                    value += scale * short;
                    -scale / neurons
                } else {
                    0.0
                }
            })
            .collect();
        if per_spike.iter().all(|g| *g == 0.0) {
            continue;
        }
        for &o in outputs {
            let t = tape.value(o);
            let (shape, rows) = (t.shape().to_vec(), t.len() / (c * plane));
            let g: Vec<f32> = (0..rows * c)
                .flat_map(|k| std::iter::repeat_n(per_spike[k % c], plane))
                .collect();
            let g = tape.leaf(Tensor::new(&shape, g)?, false);
            let term = tape.mul(o, g)?;
            let term = tape.sum(term);
            linear = Some(match linear {
                Some(sum) => tape.add(sum, term)?,
                None => term,
            });
        }
    }
    let Some(linear) = linear else {
        return Ok(None);
    };
    let offset = value - tape.value(linear).data()[0];
    let offset = tape.leaf(Tensor::scalar(offset), false);
    Ok(Some(tape.add(linear, offset)?))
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

/// The samples that have at least one slice, as (sequence, sample) indices.
fn usable<'a>(seqs: impl IntoIterator<Item = &'a Sequence>) -> Vec<(usize, usize)> {
    seqs.into_iter()
        .enumerate()
        .flat_map(|(i, s)| {
            s.samples
                .iter()
                .enumerate()
                .filter(|(_, x)| !x.slices.is_empty())
                .map(move |(j, _)| (i, j))
        })
        .collect()
}

/// A random training view of the network's input size (the whole sample when it is
/// smaller), with the configuration's augmentation.
pub fn random_view(seq: &Sequence, cfg: &TrainConfig, rng: &mut ChaCha8Rng) -> View {
    let (h, w) = (cfg.net.height.min(seq.height), cfg.net.width.min(seq.width));
    View {
        y0: rng.random_range(0..=seq.height - h),
        x0: rng.random_range(0..=seq.width - w),
        h: h / 8 * 8,
        w: w / 8 * 8,
        flip_x: cfg.flips && rng.random::<bool>(),
        flip_y: cfg.flips && rng.random::<bool>(),
        transpose: cfg.rotations && h / 8 == w / 8 && rng.random::<bool>(),
        // Drawn last and only when on, so runs without it keep their streams.
        drop: (cfg.event_dropout > 0.0).then(|| PixelDrop {
            rate: rng.random::<f32>() * cfg.event_dropout,
            seed: rng.random(),
        }),
    }
}

/// The centred view of the network's input size (validation).
fn centre_view(seq: &Sequence, cfg: &TrainConfig) -> View {
    let (h, w) = (
        cfg.net.height.min(seq.height) / 8 * 8,
        cfg.net.width.min(seq.width) / 8 * 8,
    );
    View {
        y0: (seq.height - h) / 2,
        x0: (seq.width - w) / 2,
        h,
        w,
        flip_x: false,
        flip_y: false,
        transpose: false,
        drop: None,
    }
}

/// Paths of a run's outputs in `dir`.
pub fn checkpoint_stem(dir: &Path) -> PathBuf {
    dir.join("checkpoint")
}

/// The moving average's weights beside checkpoint `stem`.
pub fn average_path(stem: &Path) -> PathBuf {
    format!("{}.average.safetensors", stem.to_string_lossy()).into()
}

/// Path stem of the `best` checkpoint of a run folder (see [`Select`]).
pub fn best_stem(dir: &Path) -> PathBuf {
    dir.join("best")
}

/// A fresh Adam for `net`'s weights with `config`'s learning rate and weight decay.
fn optimizer(config: &TrainConfig, net: &FlowNet) -> Adam {
    let mut adam = Adam::new(&net.params, config.lr);
    adam.weight_decay = config.weight_decay;
    adam
}

/// The network a run with `init = path` starts from (see [`TrainConfig::init`]).
fn initial_network(path: &Path, want: &NetConfig) -> Result<FlowNet> {
    let stem = resolve_checkpoint(path);
    let loaded = Trainer::resume(&stem)?.net;
    let convert = loaded.config.is_spike_count_twin() && want.runs_event_driven();
    let net = match want.spiking() {
        Some(s) if convert => {
            loaded.to_integrate_and_fire(s.drain_steps, s.lif.reset == lif_core::Reset::Signed)?
        }
        _ => loaded,
    };
    if net.config != *want {
        return Err(Error::file(
            &stem,
            format!(
                "init: the checkpoint's network{} is {:?}, the configuration's `net` is {want:?}",
                if convert {
                    ", converted to integrate-and-fire,"
                } else {
                    ""
                },
                net.config
            ),
        ));
    }
    Ok(net)
}

/// Refuses a training config no run can use, naming the key: sizes, rates and
/// weights, the budget, the channel floor, the later recordings, and the options.
fn check_config(config: &TrainConfig) -> Result<()> {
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

impl Trainer {
    pub fn new(config: TrainConfig) -> Result<Self> {
        check_config(&config)?;
        let net = match &config.init {
            None => FlowNet::new(config.net.clone(), config.seed)?,
            Some(path) => initial_network(path, &config.net)?,
        };
        Ok(Trainer {
            adam: optimizer(&config, &net),
            average: config.weight_average.map(|_| net.params.clone()),
            config,
            net,
            epoch: 0,
            log: Vec::new(),
            profile: Default::default(),
            exchange: Default::default(),
        })
    }

    /// Continues from the checkpoint at `stem` (written by [`Trainer::save`]).
    pub fn resume(stem: &Path) -> Result<Self> {
        let (params, adam, table) = stbp_autograd::load_checkpoint(stem)?;
        let bad = |what: &str| Error::file(stem, format!("checkpoint TOML: {what}"));
        let config: TrainConfig = table
            .get("train")
            .cloned()
            .ok_or_else(|| bad("no [train] table"))?
            .try_into()
            .map_err(|e| bad(&format!("[train]: {e}")))?;
        let epoch = table
            .get("epoch")
            .and_then(|v| v.as_integer())
            .ok_or_else(|| bad("no `epoch`"))? as usize;
        let log: Vec<EpochLog> = match table.get("log") {
            Some(v) => v
                .clone()
                .try_into()
                .map_err(|e| bad(&format!("log: {e}")))?,
            None => Vec::new(),
        };
        let net = FlowNet::from_params(config.net.clone(), params)?;
        let average = match config.weight_average {
            None => None,
            Some(_) => Some(stbp_autograd::load_params(
                &average_path(stem),
                &net.params,
            )?),
        };
        Ok(Trainer {
            config,
            net,
            adam,
            epoch,
            log,
            average,
            profile: Default::default(),
            exchange: Default::default(),
        })
    }

    /// This run's spike-count twin as a run of integrate-and-fire neurons
    /// ([`FlowNet::to_integrate_and_fire`]): the same weights, epoch and log, `net` (in
    /// the training configuration too) the converted network, and a fresh optimizer, so
    /// the checkpoint it saves evaluates, infers and trains (`--resume`) as a spiking run.
    pub fn to_integrate_and_fire(&self, drain_steps: usize, signed: bool) -> Result<Self> {
        let net = self.net.to_integrate_and_fire(drain_steps, signed)?;
        let config = TrainConfig {
            net: net.config.clone(),
            ..self.config.clone()
        };
        Ok(Trainer {
            adam: optimizer(&config, &net),
            average: config.weight_average.map(|_| net.params.clone()),
            config,
            net,
            epoch: self.epoch,
            log: self.log.clone(),
            profile: Default::default(),
            exchange: Default::default(),
        })
    }

    /// Writes the checkpoint (weights, optimizer, configuration, epoch, log) atomically,
    /// with the moving average beside it.
    pub fn save(&self, stem: &Path) -> Result<()> {
        self.save_as(stem, &self.config, self.average.as_ref())
    }

    /// [`Trainer::save`] under `config`, with `average` (if any) beside the weights.
    fn save_as(
        &self,
        stem: &Path,
        config: &TrainConfig,
        average: Option<&stbp_autograd::Params>,
    ) -> Result<()> {
        let mut t = toml::Table::new();
        t.insert("train".into(), toml_value(config)?);
        t.insert("net".into(), toml_value(&self.net.config)?);
        t.insert("epoch".into(), toml::Value::Integer(self.epoch as i64));
        t.insert("log".into(), toml_value(&self.log)?);
        if let Some(dir) = stem.parent() {
            std::fs::create_dir_all(dir).map_err(|e| Error::file(dir, e))?;
        }
        if let Some(avg) = average {
            stbp_autograd::save_params(&average_path(stem), avg)?;
        }
        Ok(stbp_autograd::save_checkpoint(
            stem,
            &self.net.params,
            &self.adam,
            &t,
        )?)
    }

    /// Swaps the raw weights with their moving average (a no-op without one): called
    /// twice, around validation and the `best` checkpoint, which then hold the average.
    fn swap_average(&mut self) {
        if let Some(avg) = &mut self.average {
            std::mem::swap(avg, &mut self.net.params);
        }
    }

    /// One optimisation step on `items`.
    pub fn step(&mut self, items: &[BatchItem<'_>]) -> Result<Option<BatchLoss>> {
        Ok(self.step_with_gradients(items)?.map(|(loss, _)| loss))
    }

    /// [`Trainer::step`], also returning each parameter's gradient before the update (in
    /// the order of `net.params`; `None` where the loss does not reach a parameter), for
    /// comparisons with another implementation (`cargo xtask torch-parity`).
    pub fn step_with_gradients(
        &mut self,
        items: &[BatchItem<'_>],
    ) -> Result<Option<(BatchLoss, Vec<Option<Tensor>>)>> {
        let Some((loss, gradients)) = self.gradient(items)? else {
            return Ok(None);
        };
        self.apply(&gradients)?;
        Ok(Some((loss, gradients)))
    }

    /// The loss on `items` and each parameter's gradient (in the order of `net.params`),
    /// the weights unchanged; `None` when no sample has a slice.
    pub fn gradient(
        &mut self,
        items: &[BatchItem<'_>],
    ) -> Result<Option<(BatchLoss, Vec<Option<Tensor>>)>> {
        let mut tape = Tape::new().with_threads(self.config.threads).with_profile();
        let vars = self.net.params.bind(&mut tape);
        let Some(terms) = batch_loss(&self.net, &mut tape, &vars, items, &self.objective())? else {
            return Ok(None);
        };
        let l = terms.loss;
        let out = BatchLoss {
            total: value(&tape, l.total),
            photometric: value(&tape, l.photometric),
            smoothness: value(&tape, l.smoothness),
            activity: terms.activity.map(f64::from),
        };
        let mut grads = tape.backward(l.total)?;
        if let Some(p) = tape.profile() {
            self.profile.merge(p);
        }
        Ok(Some((out, vars.iter().map(|v| grads.take(*v)).collect())))
    }

    /// The Adam step from `gradients` (a parameter without one is left as it is), and the
    /// moving average after it.
    fn apply(&mut self, gradients: &[Option<Tensor>]) -> Result<()> {
        self.adam.update_from(&mut self.net.params, gradients)?;
        if let (Some(avg), Some(d)) = (&mut self.average, self.config.weight_average) {
            avg.average_toward(&self.net.params, d)?;
        }
        Ok(())
    }

    /// The objective of the next epoch: [`TrainConfig::objective_at`], its activity
    /// weight steered by the epochs logged so far when there is an activity budget.
    pub fn objective(&self) -> Objective {
        let mut o = self.config.objective_at(self.epoch);
        if o.activity > 0.0 {
            o.activity = self.activity_weight();
        }
        o
    }

    /// The activity regulariser's weight for the next epoch (from `activity_from` on):
    /// `activity`, moved by [`TrainConfig::budget_step`] after each logged epoch that
    /// measured its activity.
    pub fn activity_weight(&self) -> f32 {
        self.log
            .iter()
            .filter_map(|l| Some((l.train_activity?, l.epoch.checked_sub(1)?)))
            .fold(self.config.activity, |w, (a, e)| {
                self.config.budget_step(w, a, e)
            })
    }

    /// Mean loss over (at most `val_samples`) centred validation views, no gradients.
    pub fn validate(&self, seqs: &[(Sequence, EvalConfig)]) -> Result<f64> {
        let idx = usable(seqs.iter().map(|p| &p.0));
        let take = idx.len().min(self.config.val_samples);
        if take == 0 {
            return Ok(f64::NAN);
        }
        let stride = idx.len() / take;
        let chosen: Vec<_> = (0..take).map(|i| idx[i * stride]).collect();
        let mut sum = 0.0;
        let mut n = 0usize;
        for chunk in chosen.chunks(self.config.batch) {
            let items: Vec<_> = chunk
                .iter()
                .map(|&(i, j)| {
                    let seq = &seqs[i].0;
                    BatchItem {
                        seq,
                        sample: &seq.samples[j],
                        view: centre_view(seq, &self.config),
                    }
                })
                .collect();
            let mut tape = Tape::no_grad().with_threads(self.config.threads);
            let vars = self.net.params.bind(&mut tape);
            let objective = Objective {
                activity: 0.0,
                channel_floor: None,
                ..self.config.objective()
            };
            if let Some(t) = batch_loss(&self.net, &mut tape, &vars, &items, &objective)? {
                sum += value(&tape, t.loss.total) * items.len() as f64;
                n += items.len();
            }
        }
        Ok(sum / n.max(1) as f64)
    }

    /// AEE over (at most `val_samples` evenly spread) frame pairs of each validation
    /// sequence, whole frames, with its protocol; `None` when none has ground truth.
    pub fn validate_aee(&self, seqs: &[(Sequence, EvalConfig)]) -> Result<Option<f64>> {
        Ok(self.validate_scores(seqs)?.0)
    }

    /// [`Trainer::validate_aee`], and the spike activity of the same pass, spikes over
    /// neurons across the sequences as `spikeflow energy` figures them (`None` for the
    /// twin).
    pub fn validate_scores(
        &self,
        seqs: &[(Sequence, EvalConfig)],
    ) -> Result<(Option<f64>, Option<f64>)> {
        let (mut active, mut steps) = (0.0, 0.0);
        let (mut sum, mut n) = (0.0, 0usize);
        for (seq, protocol) in seqs {
            let r = crate::eval::evaluate(
                &self.net,
                seq,
                crate::eval::Engine::Dense,
                protocol,
                Some(self.config.val_samples),
                &crate::progress::Quiet,
            )?;
            if let Some(m) = r.metrics {
                sum += m.aee * m.windows as f64;
                n += m.windows;
            }
            if let Some(e) = r.energy {
                let run = r.slices as f64 * r.mean_steps;
                active += e.spike_activity * run;
                steps += run;
            }
        }
        let activity = (steps > 0.0).then(|| active / steps);
        Ok(((n > 0).then(|| sum / n as f64), activity))
    }

    /// The `select` score of a log line.
    fn score(&self, l: &EpochLog) -> Option<f64> {
        match self.config.select {
            Select::Last => None,
            Select::ValLoss => Some(l.val_loss),
            Select::ValAee => l.val_aee,
        }
        .filter(|v| v.is_finite())
    }

    /// Trains up to `config.epochs`, checkpointing into `dir` after each epoch and
    /// writing `train_log.csv`, `train_log.json` and `loss.png` there; with `select`,
    /// also `best.*` whenever an epoch beats the earlier ones on validation. In one
    /// process, over all of `train` (cut into `config.shards` by
    /// [`crate::parallel::split`]).
    pub fn train(
        &mut self,
        train: &[Sequence],
        val: &[(Sequence, EvalConfig)],
        dir: &Path,
        progress: &dyn Progress,
    ) -> Result<()> {
        let shards = crate::parallel::split(train, self.config.shards, self.config.seed)?;
        self.train_shards(&shards, val, dir, progress, &crate::parallel::OneProcess)
    }

    /// [`Trainer::train`] as rank `comm.rank()` of a data-parallel run: `shards` are the
    /// shards this rank owns ([`crate::parallel::owned`]). Every rank takes the same
    /// steps; rank 0 alone validates (`val` is read there only), reports to `progress`
    /// and writes the checkpoints and logs.
    pub fn train_shards(
        &mut self,
        shards: &[crate::parallel::Shard<'_>],
        val: &[(Sequence, EvalConfig)],
        dir: &Path,
        progress: &dyn Progress,
        comm: &dyn crate::parallel::Collective,
    ) -> Result<()> {
        let root = comm.rank() == 0;
        crate::parallel::check_ranks(self.config.shards, comm.ranks())?;
        let want = crate::parallel::owned(comm.rank(), comm.ranks(), self.config.shards);
        if shards.iter().map(|s| s.index).ne(want.iter().copied()) {
            return Err(Error::Config(format!(
                "rank {} of {} computes shards {want:?} of {}, and was given {:?}",
                comm.rank(),
                comm.ranks(),
                self.config.shards,
                shards.iter().map(|s| s.index).collect::<Vec<_>>()
            )));
        }
        // The usable samples before `train_later_from` and from it on, and the steps of
        // an epoch over each.
        let phases = [0, self.config.train_later_from].map(|epoch| {
            let idx: Vec<Vec<(usize, usize)>> = shards
                .iter()
                .map(|s| {
                    let mut i = usable(s.seqs.iter().copied());
                    i.retain(|&(q, _)| self.config.trains_on(&s.seqs[q].name, epoch));
                    i
                })
                .collect();
            (epoch, idx)
        });
        for (epoch, idx) in &phases {
            if let Some((s, _)) = shards.iter().zip(idx).find(|(_, i)| i.is_empty()) {
                return Err(Error::Data(format!(
                    "no training sample of shard {} has events (at epoch {epoch})",
                    s.index
                )));
            }
        }
        let mine: Vec<&Sequence> = shards.iter().flat_map(|s| s.seqs.iter().copied()).collect();
        self.check_train_later(&mine)?;
        self.check_data(&mine, if root { val } else { &[] }, root)?;
        let steps = [
            self.steps_per_epoch(&phases[0].1, comm)?,
            self.steps_per_epoch(&phases[1].1, comm)?,
        ];
        while self.epoch < self.config.epochs {
            self.adam.set_lr(self.config.lr_at(self.epoch));
            let start = Instant::now();
            let weight = self.objective().activity;
            let p = usize::from(self.epoch >= self.config.train_later_from);
            let sums = self.run_epoch(shards, &phases[p].1, steps[p], comm, progress)?;
            let train_secs = start.elapsed().as_secs_f64();
            self.swap_average();
            let (val_loss, val_aee, val_activity) = if root {
                let loss = self.validate(val)?;
                let (aee, activity) = match self.config.select {
                    Select::ValAee => self.validate_scores(val)?,
                    _ => (None, None),
                };
                (loss, aee, activity)
            } else {
                (f64::NAN, None, None)
            };
            let n = sums.samples;
            let d = n.max(1) as f64;
            self.epoch += 1;
            let line = EpochLog {
                epoch: self.epoch,
                train_loss: sums.total / d,
                train_photometric: sums.photometric / d,
                train_smoothness: sums.smoothness / d,
                val_loss,
                val_aee,
                samples: n,
                samples_per_s: n as f64 / train_secs.max(1e-9),
                seconds: start.elapsed().as_secs_f64(),
                train_activity: (sums.activity_batches > 0)
                    .then(|| sums.activity / sums.activity_batches as f64),
                activity_weight: (weight > 0.0).then_some(f64::from(weight)),
                val_activity,
            };
            if root {
                progress.note(&line.summary());
                self.log_epoch(line, dir, progress)?;
            } else {
                self.log.push(line);
                self.swap_average();
            }
        }
        Ok(())
    }

    /// The steps of an epoch: as many as the shard with the fewest batches of
    /// `batch / shards` samples has (every shard's sample count gathered from the rank
    /// that owns it), at most `batches_per_epoch`.
    fn steps_per_epoch(
        &self,
        idx: &[Vec<(usize, usize)>],
        comm: &dyn crate::parallel::Collective,
    ) -> Result<usize> {
        let k = self.config.shards;
        let counts: Vec<usize> = (0..comm.ranks())
            .map(|r| crate::parallel::owned(r, comm.ranks(), k).len())
            .collect();
        let mine: Vec<f64> = idx.iter().map(|i| i.len() as f64).collect();
        let all = comm.all_gather_f64(&mine, &counts)?;
        let per = self.config.batch / k;
        let steps = all
            .iter()
            .map(|&n| (n as usize).div_ceil(per))
            .min()
            .unwrap_or(0);
        Ok(self
            .config
            .batches_per_epoch
            .map_or(steps, |m| steps.min(m)))
    }

    /// Refuses `train_later` names that no training recording of this process has (with
    /// one process, all of them; a rank sees only its shards' recordings, and
    /// `spikeflow train` checks the names before it deals them).
    fn check_train_later(&self, train: &[&Sequence]) -> Result<()> {
        if self.config.shards > 1 {
            return Ok(());
        }
        match self
            .config
            .train_later
            .iter()
            .find(|n| !train.iter().any(|s| &s.name == *n))
        {
            Some(n) => Err(Error::Config(format!(
                "train_later names {n}, which is not among the training recordings given ({})",
                train
                    .iter()
                    .map(|s| s.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            ))),
            None => Ok(()),
        }
    }

    /// Refuses data the configured objective cannot train or select on: supervision
    /// without ground truth, the photometric loss without frames, `val-aee` without
    /// validation ground truth.
    /// (`validates`: whether this process validates, and so reads `val`.)
    fn check_data(
        &self,
        train: &[&Sequence],
        val: &[(Sequence, EvalConfig)],
        validates: bool,
    ) -> Result<()> {
        if self.config.supervision != Supervision::Off {
            let missing: Vec<&str> = train
                .iter()
                .copied()
                .chain(val.iter().map(|(s, _)| s))
                .filter(|s| s.gt.is_empty())
                .map(|s| s.name.as_str())
                .collect();
            if !missing.is_empty() {
                return Err(Error::Config(format!(
                    "supervised training needs ground-truth flow, which {} lack",
                    missing.join(", ")
                )));
            }
        }
        if self.config.supervision == Supervision::Off
            && self.config.self_supervision == SelfSupervision::Photometric
        {
            let frameless: Vec<&str> = train
                .iter()
                .filter(|s| s.frameless)
                .map(|s| s.name.as_str())
                .collect();
            if !frameless.is_empty() {
                return Err(Error::Config(format!(
                    "the photometric loss needs gray frames, which {} lack: train them with \
                     self_supervision = \"contrast-maximisation\" (or supervised, with ground \
                     truth)",
                    frameless.join(", ")
                )));
            }
        }
        if validates
            && self.config.select == Select::ValAee
            && !val.iter().any(|(s, _)| !s.gt.is_empty())
        {
            let names: Vec<&str> = val.iter().map(|(s, _)| s.name.as_str()).collect();
            return Err(Error::Config(format!(
                "select = \"val-aee\" needs validation sequences with ground truth; {names:?} have none"
            )));
        }
        Ok(())
    }

    /// One epoch's `steps` over the usable samples `idx` of this rank's `shards`: each
    /// shard's shuffled by the epoch's and the shard's seed and cut into batches of
    /// `batch / shards`, whose parts the ranks exchange; the sample-weighted sums of the
    /// losses of all shards.
    fn run_epoch(
        &mut self,
        shards: &[crate::parallel::Shard<'_>],
        idx: &[Vec<(usize, usize)>],
        steps: usize,
        comm: &dyn crate::parallel::Collective,
        progress: &dyn Progress,
    ) -> Result<EpochSums> {
        let start = Instant::now();
        let per = self.config.batch / self.config.shards;
        let mut plans: Vec<(ChaCha8Rng, Vec<(usize, usize)>)> = shards
            .iter()
            .zip(idx)
            .map(|(s, i)| {
                let mut rng = self.epoch_rng(s.index);
                let mut order = i.clone();
                order.shuffle(&mut rng);
                (rng, order)
            })
            .collect();
        let shapes: Vec<Vec<usize>> = (0..self.net.params.len())
            .map(|i| self.net.params.get(i).shape().to_vec())
            .collect();
        let what = format!("epoch {}/{}", self.epoch + 1, self.config.epochs);
        progress.begin(&what, steps as u64);
        let mut sums = EpochSums::default();
        for step in 0..steps {
            let t = Instant::now();
            let mut mine = Vec::with_capacity(shards.len());
            for (shard, (rng, order)) in shards.iter().zip(&mut plans) {
                let lo = (step * per).min(order.len());
                let chunk = &order[lo..(lo + per).min(order.len())];
                mine.push(self.part(&shard.seqs, chunk, rng)?);
            }
            let x = Instant::now();
            let parts = crate::parallel::exchange(comm, self.config.shards, mine, &shapes)?;
            self.exchange.exchange_seconds += x.elapsed().as_secs_f64();
            for l in parts.iter().filter_map(|p| p.loss) {
                let k = l.samples as f64;
                sums.total += l.total * k;
                sums.photometric += l.photometric * k;
                sums.smoothness += l.smoothness * k;
                sums.samples += l.samples;
                if let Some(a) = l.activity {
                    sums.activity += a;
                    sums.activity_batches += 1;
                }
            }
            if let Some(g) = crate::parallel::combine(&parts, shapes.len())? {
                self.apply(&g)?;
            }
            self.exchange.steps += 1;
            self.exchange.step_seconds += t.elapsed().as_secs_f64();
            let secs = start.elapsed().as_secs_f64();
            let status = format!(
                "loss {:.4}, {:.2} samples/s",
                sums.total / sums.samples.max(1) as f64,
                sums.samples as f64 / secs.max(1e-9)
            );
            progress.at(step as u64 + 1, &status);
        }
        progress.end();
        Ok(sums)
    }

    /// The random stream of shard `shard` in this epoch: from `seed`, the epoch and the
    /// shard alone (shard 0's is the one-batch run's), so that resume and any number of
    /// ranks draw the same shuffles and views.
    fn epoch_rng(&self, shard: usize) -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(
            self.config.seed
                ^ (self.epoch as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15)
                ^ (shard as u64).wrapping_mul(0xD1B5_4A32_D192_ED03),
        )
    }

    /// One shard's part of a step: the gradient on the samples `chunk` of `seqs`, their
    /// views drawn from `rng`.
    fn part(
        &mut self,
        seqs: &[&Sequence],
        chunk: &[(usize, usize)],
        rng: &mut ChaCha8Rng,
    ) -> Result<crate::parallel::Part> {
        let views: Vec<View> = chunk
            .iter()
            .map(|&(i, _)| random_view(seqs[i], &self.config, rng))
            .collect();
        let items: Vec<_> = chunk
            .iter()
            .zip(&views)
            .map(|(&(i, j), &view)| BatchItem {
                seq: seqs[i],
                sample: &seqs[i].samples[j],
                view,
            })
            .collect();
        Ok(match self.gradient(&items)? {
            None => crate::parallel::Part {
                loss: None,
                grads: vec![None; self.net.params.len()],
            },
            Some((l, grads)) => crate::parallel::Part {
                loss: Some(crate::parallel::PartLoss {
                    total: l.total,
                    photometric: l.photometric,
                    smoothness: l.smoothness,
                    activity: l.activity,
                    samples: items.len(),
                }),
                grads,
            },
        })
    }

    /// Logs a finished epoch (validated on the averaged weights, which are swapped in):
    /// saves `best` if it is the best so far, then swaps the raw weights back and writes
    /// the checkpoint and the log.
    fn log_epoch(&mut self, line: EpochLog, dir: &Path, progress: &dyn Progress) -> Result<()> {
        let best_before = self
            .log
            .iter()
            .filter_map(|l| self.score(l))
            .fold(f64::INFINITY, f64::min);
        self.log.push(line);
        // `best` before the last checkpoint: a run stopped between the two redoes this
        // epoch on resume (the same weights) and writes `best` again.
        if let Some(s) = self.score(&line)
            && s < best_before
        {
            self.save_best(&best_stem(dir))?;
            progress.note(&format!(
                "epoch {}: best on validation so far ({s:.4}), saved {}",
                line.epoch,
                best_stem(dir).display()
            ));
        }
        self.swap_average();
        self.save(&checkpoint_stem(dir))?;
        self.write_log(dir)
    }

    /// The `best` checkpoint, written while the averaged weights (if any) are swapped in:
    /// their average is the network, with no average file of its own.
    fn save_best(&self, stem: &Path) -> Result<()> {
        match self.average {
            None => self.save(stem),
            Some(_) => {
                let plain = TrainConfig {
                    weight_average: None,
                    ..self.config.clone()
                };
                self.save_as(stem, &plain, None)
            }
        }
    }

    /// `train_log.csv`, `train_log.json` and the loss curve `loss.png`, atomically.
    pub fn write_log(&self, dir: &Path) -> Result<()> {
        let mut csv = String::from(
            "epoch,train_loss,train_photometric,train_smoothness,val_loss,val_aee,samples,samples_per_s,seconds,train_activity,activity_weight,val_activity\n",
        );
        let opt = |v: Option<f64>| v.map_or(String::new(), |a| a.to_string());
        for l in &self.log {
            csv += &format!(
                "{},{},{},{},{},{},{},{},{},{},{},{}\n",
                l.epoch,
                l.train_loss,
                l.train_photometric,
                l.train_smoothness,
                l.val_loss,
                opt(l.val_aee),
                l.samples,
                l.samples_per_s,
                l.seconds,
                opt(l.train_activity),
                opt(l.activity_weight),
                opt(l.val_activity)
            );
        }
        let p = dir.join("train_log.csv");
        crate::write_bytes(&p, csv.as_bytes())?;
        let p = dir.join("train_log.json");
        let json = serde_json::to_vec_pretty(&self.log).map_err(|e| Error::file(&p, e))?;
        crate::write_bytes(&p, &json)?;
        let train: Vec<f64> = self.log.iter().map(|l| l.train_loss).collect();
        let val: Vec<f64> = self.log.iter().map(|l| l.val_loss).collect();
        Ok(flow_eval::plot::curves(
            &dir.join("loss.png"),
            &[(&train, [200, 60, 40]), (&val, [40, 90, 200])],
        )?)
    }
}

/// A checkpoint table entry.
fn toml_value(v: &impl Serialize) -> Result<toml::Value> {
    toml::Value::try_from(v).map_err(|e| Error::Config(format!("checkpoint: {e}")))
}

/// The checkpoint stem for a path that is a run folder or a stem.
pub fn resolve_checkpoint(path: &Path) -> PathBuf {
    if path.is_dir() {
        checkpoint_stem(path)
    } else {
        let s = path.to_string_lossy();
        for ext in [".optim.safetensors", ".safetensors", ".toml"] {
            if let Some(stem) = s.strip_suffix(ext) {
                return PathBuf::from(stem);
            }
        }
        path.to_path_buf()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Channel 0 silent, 1 under the floor, 2 above it: the term's value is the hinge's
    /// and its gradient pulls each spike of the two short channels alike, none of the
    /// third's.
    #[test]
    fn the_channel_floor_pulls_the_channels_under_it_and_no_other() {
        let mut tape = Tape::new();
        // [rows 2, C 3, 2 x 2]: 8 neurons per channel.
        let mut x = vec![0f32; 24];
        x[4] = 1.0; // channel 1, row 0
        for k in [8, 9, 20, 21] {
            x[k] = 1.0; // channel 2, rows 0 and 1
        }
        let o = tape.leaf(Tensor::new(&[2, 3, 2, 2], x).unwrap(), true);
        let floor = ChannelFloor {
            rate: 0.25,
            weight: 2.0,
        };
        let p = channel_floor_penalty(&mut tape, &[(7, o)], floor)
            .unwrap()
            .unwrap();
        // 2 / 3 x ((0.25 - 0) + (0.25 - 0.125)).
        assert!((tape.value(p).data()[0] - 0.25).abs() < 1e-6);
        let grads = tape.backward(p).unwrap();
        let g = grads.get(o).unwrap().data().to_vec();
        for (k, g) in g.iter().enumerate() {
            let want = if (k / 4) % 3 == 2 {
                0.0
            } else {
                -2.0 / 3.0 / 8.0
            };
            assert!((g - want).abs() < 1e-7, "entry {k}: {g} vs {want}");
        }
        // A second layer halves each layer's share; all at the floor: no term.
        let q = tape.leaf(Tensor::new(&[1, 3, 1, 1], vec![1.0; 3]).unwrap(), true);
        let both = channel_floor_penalty(&mut tape, &[(0, q), (7, o)], floor).unwrap();
        assert!((tape.value(both.unwrap()).data()[0] - 0.125).abs() < 1e-6);
        assert!(
            channel_floor_penalty(&mut tape, &[(0, q)], floor)
                .unwrap()
                .is_none()
        );
    }
}
