//! A batch's objective: the composed flows of its slices, scored by the photometric +
//! smoothness loss (eq. 10-13), contrast maximisation or supervision, plus the activity
//! regulariser and the channel floor.

use super::config::{ActivityWeighting, ChannelFloor, SelfSupervision, Supervision, unit_pair};
use crate::config::{Activation, Neurons, Twin};
use crate::data::{BatchItem, batch, batch_slots};
use crate::error::Result;
use crate::model::{FlowNet, Membranes};
use flow_losses::LossConfig;
use stbp_autograd::{Tape, Tensor, Var};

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
    let carry = net.config.carry_intervals().is_some();
    let mut state = warm_state(net, tape.threads(), items)?;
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
        let mut out = net.forward_from(tape, vars, x, slot.steps, state.as_ref())?;
        if carry {
            state = Some(std::mem::take(&mut out.membranes));
        }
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
            // Signed and ternary neurons' -1 spikes are spikes too, and the sigmoid
            // twin's units below rest go negative: the rates count |o| (whose gradient,
            // 0 at o = 0, reaches the neurons that fired alone), the figure the energy
            // analysis and the budget count, so that no rate is lowered by going negative.
            let negative = match net.config.spiking() {
                Some(s) => s.lif.fires_negative(),
                None => true,
            };
            for (i, o) in covered {
                let o = if negative { tape.abs(o) } else { o };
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

/// The state each item's sample starts from when the network carries its state
/// (`Spiking::carry_intervals = m`): the state after running the (at most `m`) samples
/// just before it in its sequence ([`crate::data::Sequence::preceding`]), through the same view, from
/// rest and without gradient, as the evaluation does ([`crate::eval::Predictor::sample_in`]);
/// `None` (rest) for a network that does not carry, or when no item has a predecessor.
/// Predecessors are aligned on their last: an item with fewer, or with a predecessor of
/// fewer slices, keeps its state over the slots it lacks.
pub fn warm_state(
    net: &FlowNet,
    threads: usize,
    items: &[BatchItem<'_>],
) -> Result<Option<Membranes>> {
    let Some(m) = net.config.carry_intervals() else {
        return Ok(None);
    };
    let before: Vec<Vec<usize>> = items.iter().map(|x| x.seq.preceding(x.sample, m)).collect();
    let Some(depth) = before.iter().map(Vec::len).max().filter(|&d| d > 0) else {
        return Ok(None);
    };
    let Some(v0) = items.first().map(|x| x.view) else {
        return Ok(None);
    };
    let mut tape = Tape::no_grad().with_threads(threads);
    let vars = net.params.bind(&mut tape);
    let mut state: Option<Membranes> = None;
    for k in 0..depth {
        let warm: Vec<Option<BatchItem<'_>>> = items
            .iter()
            .zip(&before)
            .map(|(x, p)| {
                let j = (k + p.len()).checked_sub(depth)?;
                Some(BatchItem::new(x.seq, &x.seq.samples[p[j]], x.view))
            })
            .collect();
        for slot in batch_slots(&warm) {
            let input = net.input(&slot.spikes, slot.steps, &slot.lengths, v0.h, v0.w)?;
            let x = tape.leaf(input, false);
            let out = net.forward_from(&mut tape, &vars, x, slot.steps, state.as_ref())?;
            let mut next = out.membranes;
            keep_where_idle(&mut next, state.as_ref(), &slot.lengths);
            state = Some(next);
        }
    }
    Ok(state)
}

/// Puts back, in `next`, the state of each sample that had no slice in the slot
/// (`lengths[i] = 0`): its `prev` segment, or rest before any.
fn keep_where_idle(next: &mut Membranes, prev: Option<&Membranes>, lengths: &[usize]) {
    let b = lengths.len().max(1);
    for (l, layer) in next.iter_mut().enumerate() {
        let per = layer.u.len() / b;
        for (i, _) in lengths.iter().enumerate().filter(|(_, n)| **n == 0) {
            let seg = i * per..(i + 1) * per;
            match prev.and_then(|p| p.get(l)) {
                Some(p) => {
                    layer.u[seg.clone()].copy_from_slice(&p.u[seg.clone()]);
                    layer.o[seg.clone()].copy_from_slice(&p.o[seg]);
                }
                None => {
                    layer.u[seg.clone()].fill(0.0);
                    layer.o[seg].fill(0.0);
                }
            }
        }
    }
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

pub(super) fn value(tape: &Tape, v: Var) -> f64 {
    tape.value(v).data().first().copied().unwrap_or(0.0) as f64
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

#[cfg(test)]
mod tests {
    use super::*;
    use stbp_autograd::{Tape, Tensor};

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
