//! Self-supervised training (SNN paper section 2.4-2.5, eq. 10-13): the flows of a
//! sample's slices are composed and scored by the photometric + λ smoothness loss on the
//! two gray frames; Adam (lr 1e-3, batch 8, λ = 0.5 by default); seeded augmentation
//! (random crops to the network's input size, horizontal and vertical flips, optionally
//! transposition, which with the flips gives the 90° rotations); validation
//! each epoch; an atomic checkpoint each epoch from which `resume` continues bit for bit
//! (the shuffling and augmentation of epoch `e` are drawn from `seed` and `e` alone);
//! optionally a second checkpoint, `best`, of the epoch that scored best on validation
//! (its loss, or its AEE when the validation worlds have ground truth).

mod config;
mod loss;

pub use config::*;
pub use loss::*;

use crate::config::NetConfig;
use crate::data::{BatchItem, PixelDrop, Sequence, View};
use crate::error::{Error, Result};
use crate::model::FlowNet;
use crate::progress::Progress;
use flow_eval::protocol::EvalConfig;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
pub use stbp_autograd::param::checkpoint_paths;
use stbp_autograd::{Adam, Tape, Tensor};
use std::path::{Path, PathBuf};
use std::time::Instant;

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
