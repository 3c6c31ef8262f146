//! Data-parallel training (ours): every global batch of `batch` samples is cut into
//! `shards` equal parts, each drawn from its own share of the training recordings. The
//! rank that owns a shard (shard `k` belongs to rank `k mod ranks`) computes that part's
//! gradient; the parts are gathered, and every rank sums them in shard order, divides by
//! their number and applies the same Adam step. The sum's order is fixed by the shards,
//! not by the ranks, so a configuration gives the same weights bit for bit on any number
//! of ranks from 1 to `shards`, and `--resume` may change the number.
//!
//! The gradients travel by an all-gather ([`Collective::all_gather_f32`], MPI's
//! `MPI_Allgatherv` in `spikeflow train` built with the `mpi` feature) rather than an
//! all-reduce: an all-reduce sums in an order the MPI library chooses, which need not be
//! the shards' order. The price is traffic: each rank receives the `shards - own` parts
//! it does not compute, where a ring all-reduce moves about two parts' worth.

use crate::data::Sequence;
use crate::error::{Error, Result};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use stbp_autograd::Tensor;

/// The processes of a training run and the one collective operation it needs.
pub trait Collective {
    /// This process's rank, `0..ranks()`.
    fn rank(&self) -> usize;
    /// The number of processes.
    fn ranks(&self) -> usize;
    /// Every rank's `local` in rank order, rank `r`'s being `counts[r]` values long
    /// (`MPI_Allgatherv`).
    fn all_gather_f32(&self, local: &[f32], counts: &[usize]) -> Result<Vec<f32>>;
    /// [`Collective::all_gather_f32`] for `f64`.
    fn all_gather_f64(&self, local: &[f64], counts: &[usize]) -> Result<Vec<f64>>;
}

/// A run in one process: rank 0 of 1.
#[derive(Debug, Clone, Copy, Default)]
pub struct OneProcess;

impl Collective for OneProcess {
    fn rank(&self) -> usize {
        0
    }
    fn ranks(&self) -> usize {
        1
    }
    fn all_gather_f32(&self, local: &[f32], _: &[usize]) -> Result<Vec<f32>> {
        Ok(local.to_vec())
    }
    fn all_gather_f64(&self, local: &[f64], _: &[usize]) -> Result<Vec<f64>> {
        Ok(local.to_vec())
    }
}

/// The training recordings of one shard, in the configuration's order.
#[derive(Debug, Clone)]
pub struct Shard<'a> {
    pub index: usize,
    pub seqs: Vec<&'a Sequence>,
}

/// The shards rank `rank` of `ranks` computes: `rank`, `rank + ranks`, ...
pub fn owned(rank: usize, ranks: usize, shards: usize) -> Vec<usize> {
    (rank..shards).step_by(ranks.max(1)).collect()
}

/// Refuses more ranks than shards (a rank would have nothing to compute).
pub fn check_ranks(shards: usize, ranks: usize) -> Result<()> {
    if ranks == 0 || ranks > shards {
        return Err(Error::Config(format!(
            "{ranks} processes but shards = {shards}: run at most {shards} processes, or train with more shards (`shards` in the config, --shards on a fresh run)"
        )));
    }
    Ok(())
}

/// The shard of each of `n` training recordings: a permutation seeded by `seed`, dealt
/// round-robin, so every shard has `n / shards` or one more. With one shard, all are
/// shard 0 and their order is the configuration's.
pub fn source_shards(n: usize, shards: usize, seed: u64) -> Result<Vec<usize>> {
    if shards == 0 || n < shards {
        return Err(Error::Config(format!(
            "shards = {shards} with {n} training recordings: every shard needs at least one"
        )));
    }
    let mut order: Vec<usize> = (0..n).collect();
    if shards > 1 {
        order.shuffle(&mut ChaCha8Rng::seed_from_u64(seed ^ 0x5348_4152_4453_0001));
    }
    let mut shard = vec![0; n];
    for (i, &source) in order.iter().enumerate() {
        shard[source] = i % shards;
    }
    Ok(shard)
}

/// All of `seqs` cut into `shards` by [`source_shards`], for a run in one process.
pub fn split(seqs: &[Sequence], shards: usize, seed: u64) -> Result<Vec<Shard<'_>>> {
    let of = source_shards(seqs.len(), shards, seed)?;
    let tagged: Vec<_> = of.into_iter().zip(seqs).collect();
    Ok(gather(&(0..shards).collect::<Vec<_>>(), &tagged))
}

/// The shards `owned` of recordings tagged with their shard, each recording kept in its
/// order.
pub fn gather<'a>(owned: &[usize], tagged: &[(usize, &'a Sequence)]) -> Vec<Shard<'a>> {
    owned
        .iter()
        .map(|&index| Shard {
            index,
            seqs: tagged
                .iter()
                .filter(|(k, _)| *k == index)
                .map(|(_, s)| *s)
                .collect(),
        })
        .collect()
}

/// One shard's part of a step: its loss terms and sample count (`None` when none of its
/// samples had a slice) and each parameter's gradient.
#[derive(Debug, Clone, Default)]
pub struct Part {
    pub loss: Option<PartLoss>,
    pub grads: Vec<Option<Tensor>>,
}

/// The loss terms of a part ([`crate::train::BatchLoss`]) and its samples.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PartLoss {
    pub total: f64,
    pub photometric: f64,
    pub smoothness: f64,
    pub activity: Option<f64>,
    pub samples: usize,
}

const SCALARS: usize = 7;

/// Every shard's part of a step, in shard order, on every rank: `mine` are this rank's
/// parts (of [`owned`] shards, in order), `shapes` the parameters' shapes.
pub fn exchange(
    comm: &dyn Collective,
    shards: usize,
    mine: Vec<Part>,
    shapes: &[Vec<usize>],
) -> Result<Vec<Part>> {
    let ranks = comm.ranks();
    if ranks == 1 {
        return Ok(mine);
    }
    let sizes: Vec<usize> = shapes.iter().map(|s| s.iter().product()).collect();
    let record = shapes.len() + sizes.iter().sum::<usize>();
    let (mut grads, mut scalars) = (Vec::new(), Vec::new());
    for part in &mine {
        pack(part, &sizes, &mut grads, &mut scalars);
    }
    let count = |r: usize| owned(r, ranks, shards).len();
    let rank_counts = |per: usize| (0..ranks).map(|r| count(r) * per).collect::<Vec<_>>();
    let grads = comm.all_gather_f32(&grads, &rank_counts(record))?;
    let scalars = comm.all_gather_f64(&scalars, &rank_counts(SCALARS))?;
    if grads.len() != shards * record || scalars.len() != shards * SCALARS {
        return Err(Error::Data(format!(
            "gradient exchange: {} values and {} scalars gathered, expected {} and {}",
            grads.len(),
            scalars.len(),
            shards * record,
            shards * SCALARS
        )));
    }
    let mut parts = vec![Part::default(); shards];
    let mut slot = 0;
    for r in 0..ranks {
        for k in owned(r, ranks, shards) {
            parts[k] = unpack(
                &grads[slot * record..(slot + 1) * record],
                &scalars[slot * SCALARS..(slot + 1) * SCALARS],
                shapes,
            )?;
            slot += 1;
        }
    }
    Ok(parts)
}

fn pack(part: &Part, sizes: &[usize], grads: &mut Vec<f32>, scalars: &mut Vec<f64>) {
    grads.extend(part.grads.iter().map(|g| f32::from(u8::from(g.is_some()))));
    for (g, &n) in part.grads.iter().zip(sizes) {
        match g {
            Some(t) => grads.extend_from_slice(t.data()),
            None => grads.extend(std::iter::repeat_n(0.0, n)),
        }
    }
    let flag = |b: bool| f64::from(u8::from(b));
    match part.loss {
        Some(l) => scalars.extend([
            1.0,
            l.total,
            l.photometric,
            l.smoothness,
            flag(l.activity.is_some()),
            l.activity.unwrap_or(0.0),
            l.samples as f64,
        ]),
        None => scalars.extend([0.0; SCALARS]),
    }
}

fn unpack(grads: &[f32], scalars: &[f64], shapes: &[Vec<usize>]) -> Result<Part> {
    let (flags, mut rest) = grads.split_at(shapes.len());
    let mut out = Vec::with_capacity(shapes.len());
    for (&flag, shape) in flags.iter().zip(shapes) {
        let n: usize = shape.iter().product();
        let (values, tail) = rest.split_at(n);
        rest = tail;
        out.push(if flag > 0.5 {
            Some(Tensor::new(shape, values.to_vec())?)
        } else {
            None
        });
    }
    let loss = (scalars[0] > 0.5).then(|| PartLoss {
        total: scalars[1],
        photometric: scalars[2],
        smoothness: scalars[3],
        activity: (scalars[4] > 0.5).then_some(scalars[5]),
        samples: scalars[6] as usize,
    });
    Ok(Part { loss, grads: out })
}

/// The step's gradient: the mean over the parts that have a loss of their gradients,
/// summed in shard order (a parameter a part's loss does not reach counts as zero there);
/// `None` when no part has a loss. With one part it is that part's gradient, unchanged.
pub fn combine(parts: &[Part], params: usize) -> Result<Option<Vec<Option<Tensor>>>> {
    let with_loss: Vec<&Part> = parts.iter().filter(|p| p.loss.is_some()).collect();
    if with_loss.is_empty() {
        return Ok(None);
    }
    let mut sum: Vec<Option<Tensor>> = vec![None; params];
    for part in &with_loss {
        for (acc, g) in sum.iter_mut().zip(&part.grads) {
            let Some(g) = g else { continue };
            match acc {
                None => *acc = Some(g.clone()),
                Some(a) => a
                    .data_mut()
                    .iter_mut()
                    .zip(g.data())
                    .for_each(|(x, y)| *x += y),
            }
        }
    }
    let m = with_loss.len() as f32;
    if with_loss.len() > 1 {
        for t in sum.iter_mut().flatten() {
            t.data_mut().iter_mut().for_each(|x| *x /= m);
        }
    }
    Ok(Some(sum))
}

/// Bytes one step's exchange brings into each rank of `ranks` (the parts it does not
/// compute) for a network of `scalars` weights in `params` tensors: what
/// `docs/training-on-clusters.md` quotes.
pub fn bytes_received_per_step(scalars: usize, params: usize, shards: usize, ranks: usize) -> u64 {
    if ranks <= 1 {
        return 0;
    }
    let others = shards - owned(0, ranks, shards).len();
    (others * ((scalars + params) * 4 + SCALARS * 8)) as u64
}

/// Where a process's training steps spent their time (not saved in checkpoints).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ExchangeStats {
    pub steps: u64,
    /// Wall time of the steps, exchange included.
    pub step_seconds: f64,
    /// Wall time in [`exchange`], waiting for the slowest rank included.
    pub exchange_seconds: f64,
}
