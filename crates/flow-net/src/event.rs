//! Event-driven inference of a trained spiking network: every layer is a
//! [`lif_core::conv::SpikingConv`] that scatters only the spikes it receives (cost
//! proportional to the spikes, one accumulate per synapse reached), upsampling and skip
//! concatenation act on spike index lists, and the head integrates its input current over
//! the slice (and, with `head_decay`, through a leaky integrator too); an analog readout
//! (`Spiking::analog_readout`) is folded into the head, which then integrates the
//! readout layer's input spikes through the product of the two convs. Signed neurons'
//! `-1` spikes travel in lists of their own and subtract their synapses' weights. Gives
//! the same flow as the dense tape path (tested).

use crate::data::step_bin;
use crate::error::{Error, Result};
use crate::model::FlowNet;
use crate::topology::{LayerSpec, Role, Source};
use lif_core::conv::{ConvShape, SparseConv, Spikes, SpikingConv};
use std::borrow::Cow;

/// A spiking network prepared for event-driven inference at one input size.
#[derive(Debug, Clone)]
pub struct EventNet {
    layers: Vec<SpikingConv>,
    /// Where each of `layers` reads its spikes (the network's [`Topology`]).
    wiring: Vec<Wire>,
    /// Per layer of `layers`: the global context it reads, if any.
    contexts: Vec<Option<ContextCurrent>>,
    head: SparseConv,
    /// What the head integrates: one layer's spikes, or with an analog readout the
    /// readout layer's input spikes (the two linear maps folded into one conv).
    head_source: Wire,
    /// With `head_decay`: the head's weights on the leaky integration.
    leaky_head: Option<LeakyHead>,
    h: usize,
    w: usize,
    /// Temporal channels per polarity of the input (`NetConfig::input_bins`).
    bins: usize,
    /// Empty steps after each slice (`NetConfig::drain_steps`).
    drain: usize,
    /// Network steps per slice (`Spiking::slice_steps`; `None`: one per input step).
    slice_steps: Option<usize>,
    gain: f32,
    /// `NetConfig::event_gate`, applied by [`EventNet::run`].
    gate: Option<crate::config::EventGate>,
    /// Membranes carried from each slice into the next (`Spiking::carry_intervals`):
    /// [`EventNet::run`] then starts where the last slice ended; [`EventNet::reset`]
    /// returns to rest.
    carry: bool,
    /// Integrated head current, channel-last `[H, W, 2]`.
    acc: Vec<f32>,
    /// Per layer (enc0..dec3, head): spikes received and accumulates performed.
    pub input_spikes: Vec<u64>,
    pub accumulates: Vec<u64>,
    /// Per spiking layer: spikes emitted.
    pub output_spikes: Vec<u64>,
    /// Per spiking layer, per output channel: spikes emitted (a channel at 0 over a
    /// recording is silent there).
    pub channel_spikes: Vec<Vec<u64>>,
    /// Time steps run since the last reset.
    pub steps: u64,
}

/// The head's leaky group: its 1x1 conv, decay and leaky-integrated current
/// (channel-last `[H, W, 2]`).
#[derive(Debug, Clone)]
struct LeakyHead {
    conv: SparseConv,
    decay: f32,
    acc: Vec<f32>,
}

/// A layer's global context (`NetConfig::global_context`): the mean of each channel of
/// layer `from`'s spikes over its `plane` pixels, through `weights` (`[C_out, C_in]`),
/// as a current the same at every pixel. Each spike adds its column to the current:
/// `C_out` accumulates.
#[derive(Debug, Clone)]
struct ContextCurrent {
    from: usize,
    plane: usize,
    c_in: usize,
    weights: Vec<f32>,
}

impl ContextCurrent {
    /// The current per output channel for `from`'s spikes this step.
    fn current(&self, from: &Spikes) -> Vec<f32> {
        let co = self.weights.len() / self.c_in.max(1);
        let mut current = vec![0f32; co];
        for (spikes, sign) in [(&from.pos, 1.0f32), (&from.neg, -1.0)] {
            for &s in spikes {
                let k = s as usize / self.plane.max(1);
                for (c, v) in current.iter_mut().enumerate() {
                    *v += sign * self.weights[c * self.c_in + k];
                }
            }
        }
        let scale = 1.0 / self.plane.max(1) as f32;
        current.iter_mut().for_each(|v| *v *= scale);
        current
    }
}

/// The position of spiking layer `name` among `spiking`.
fn spiking_index(spiking: &[&str], name: &str) -> Result<usize> {
    spiking
        .iter()
        .position(|n| *n == name)
        .ok_or_else(|| Error::Config(format!("no spiking layer `{name}` to read")))
}

/// The head's convolutions from its weights `[2, G C, 1, 1]` with G integrator groups:
/// one 1x1 conv per group, the plain integrator's and, with `head_decay`, the leaky
/// one's (over `pixels` pixels).
fn head_convs(
    net: &FlowNet,
    l: &LayerSpec,
    shape: ConvShape,
    weights: &[f32],
    pixels: usize,
) -> Result<(SparseConv, Option<LeakyHead>)> {
    let groups = net.config.head_groups();
    let c = l.c_in / groups;
    let group = |g: usize| -> Vec<f32> {
        weights
            .chunks(l.c_in)
            .flat_map(|row| row[g * c..(g + 1) * c].iter().copied())
            .collect()
    };
    grouped_head(net, ConvShape { c_in: c, ..shape }, group, pixels)
}

/// The head's plain integrator's conv, of `shape` with group 0's weights, and with
/// `head_decay` the leaky integrator's, with group 1's (over `pixels` pixels).
fn grouped_head(
    net: &FlowNet,
    shape: ConvShape,
    group: impl Fn(usize) -> Vec<f32>,
    pixels: usize,
) -> Result<(SparseConv, Option<LeakyHead>)> {
    let leaky = match net.config.head_decay {
        Some(decay) => Some(LeakyHead {
            conv: SparseConv::new(shape, &group(1))?,
            decay,
            acc: vec![0.0; pixels * 2],
        }),
        None => None,
    };
    Ok((SparseConv::new(shape, &group(0))?, leaky))
}

/// `weights` (`C_out` rows) with row `c` times `v_th / thresholds[c]`: learnt thresholds
/// θ per channel (one step from rest) fire at `u > θ` as the weights so scaled fire at
/// `u v_th / θ > v_th`. Borrowed unchanged without thresholds.
fn scaled_by_thresholds<'w>(
    weights: &'w [f32],
    thresholds: Option<&[f32]>,
    c_out: usize,
    v_th: f32,
) -> Cow<'w, [f32]> {
    match thresholds {
        Some(th) => Cow::Owned(
            weights
                .chunks((weights.len() / c_out.max(1)).max(1))
                .zip(th)
                .flat_map(|(row, t)| row.iter().map(move |w| w * v_th / t))
                .collect(),
        ),
        None => Cow::Borrowed(weights),
    }
}

/// A spiking layer's input, resolved to positions in `EventNet::layers`.
#[derive(Debug, Clone, Copy)]
enum Wire {
    Input,
    Layer(usize),
    /// `from`'s spikes (a `[C, h, w]` map) upsampled x2, then `skip`'s after them,
    /// their channel indices shifted by `offset` (the upsampled part's size).
    UpSkip {
        from: usize,
        skip: usize,
        h: usize,
        w: usize,
        offset: u32,
    },
}

/// Nearest x2 upsampling of spike indices of a `[C, h, w]` map into `[C, 2h, 2w]`.
fn upsample_indices(spikes: &[u32], h: usize, w: usize, out: &mut Vec<u32>) {
    let plane = h * w;
    for &s in spikes {
        let s = s as usize;
        let (c, y, x) = (s / plane, (s % plane) / w, s % w);
        for dy in 0..2 {
            for dx in 0..2 {
                out.push(((c * 2 * h + 2 * y + dy) * 2 * w + 2 * x + dx) as u32);
            }
        }
    }
}

/// How a layer whose input is `(h, w)` reads its source, given the layers built so far
/// and the index of each spiking layer by name.
fn wire_of(
    source: Source,
    layers: &[SpikingConv],
    index: &dyn Fn(&str) -> Result<usize>,
    (h, w): (usize, usize),
) -> Result<Wire> {
    Ok(match source {
        Source::Input => Wire::Input,
        Source::Layer(from) => Wire::Layer(index(from)?),
        Source::UpSkip { from, skip } => {
            let from = index(from)?;
            let c = layers.get(from).map_or(0, |l| l.conv.shape.c_out);
            let (hs, ws) = (h / 2, w / 2);
            Wire::UpSkip {
                from,
                skip: index(skip)?,
                h: hs,
                w: ws,
                offset: (c * 4 * hs * ws) as u32,
            }
        }
    })
}

/// The `+1` and `-1` spikes a reader of `wire` receives this step, given the network's
/// `input` and the spikes of the layers run so far.
fn gather<'a>(
    wire: Wire,
    input: &'a [u32],
    outs: &'a [Spikes],
) -> (Cow<'a, [u32]>, Cow<'a, [u32]>) {
    match wire {
        Wire::Input => (Cow::Borrowed(input), Cow::Borrowed(&[])),
        Wire::Layer(j) => (Cow::Borrowed(&outs[j].pos), Cow::Borrowed(&outs[j].neg)),
        Wire::UpSkip {
            from,
            skip,
            h,
            w,
            offset,
        } => {
            let cat = |d: &[u32], skip: &[u32]| {
                let mut cat = Vec::with_capacity(4 * d.len() + skip.len());
                upsample_indices(d, h, w, &mut cat);
                cat.extend(skip.iter().map(|s| s + offset));
                Cow::Owned(cat)
            };
            let (d, skip) = (&outs[from], &outs[skip]);
            (cat(&d.pos, &skip.pos), cat(&d.neg, &skip.neg))
        }
    }
}

/// An analog readout (`Spiking::analog_readout`): the layer the head reads, of `shape`
/// and `weights`, passes its current on, so the head's 1x1 conv of it and its conv are
/// one conv of the layer's input spikes, `W_head W_layer`, which the head runs.
struct Readout<'w> {
    shape: ConvShape,
    weights: &'w [f32],
}

impl Readout<'_> {
    /// The head's convolutions (as [`head_convs`]) folded through the readout layer:
    /// per integrator group `g`, `[2, C_in, K, K]` weights `sum_k head[c, g C + k]
    /// layer[k, ..]`.
    fn convs(
        &self,
        net: &FlowNet,
        head: &LayerSpec,
        head_weights: &[f32],
        pixels: usize,
    ) -> Result<(SparseConv, Option<LeakyHead>)> {
        let (c, per) = (
            self.shape.c_out,
            self.weights.len() / self.shape.c_out.max(1),
        );
        let groups = net.config.head_groups();
        if head.c_in != groups * c || head_weights.len() != 2 * head.c_in {
            return Err(Error::Config(format!(
                "a head of {} inputs does not read the {c} channels of its readout layer",
                head.c_in
            )));
        }
        let group = |g: usize| -> Vec<f32> {
            let mut folded = vec![0f32; 2 * per];
            for (o, row) in folded.chunks_mut(per).zip(head_weights.chunks(head.c_in)) {
                for (k, &wk) in row[g * c..(g + 1) * c].iter().enumerate() {
                    let layer = &self.weights[k * per..(k + 1) * per];
                    o.iter_mut().zip(layer).for_each(|(o, l)| *o += wk * l);
                }
            }
            folded
        };
        let shape = ConvShape {
            c_out: 2,
            ..self.shape
        };
        grouped_head(net, shape, group, pixels)
    }
}

/// Adds each of `o`'s spikes (flat `[C, H_out, W_out]` indices of a layer of `shape`)
/// to its channel's count.
fn count_channels(o: &Spikes, shape: &ConvShape, counts: &mut [u64]) {
    let plane = (shape.h_out() * shape.w_out()).max(1);
    for &s in o.pos.iter().chain(&o.neg) {
        if let Some(c) = counts.get_mut(s as usize / plane) {
            *c += 1;
        }
    }
}

impl EventNet {
    /// Prepares `net` (spiking) for `h` x `w` inputs (multiples of 8).
    pub fn new(net: &FlowNet, h: usize, w: usize) -> Result<Self> {
        let Some(&crate::config::Spiking {
            lif,
            drain_steps,
            slice_steps,
            carry_intervals,
            ..
        }) = net.config.spiking()
        else {
            return Err(Error::Config(
                "event-driven inference needs a spiking network".into(),
            ));
        };
        if h == 0 || w == 0 || !h.is_multiple_of(8) || !w.is_multiple_of(8) {
            return Err(Error::Config(format!(
                "input {h}x{w} must be non-empty multiples of 8"
            )));
        }
        let topology = net.topology();
        let specs = topology.inference();
        // The analog readout's layer fires nothing: it is folded into the head.
        let readout = net.readout_layer();
        let spiking: Vec<&str> = specs
            .iter()
            .filter(|l| l.role == Role::Neurons && Some(l.name) != readout)
            .map(|l| l.name)
            .collect();
        let index = |name: &str| spiking_index(&spiking, name);
        let mut layers = Vec::new();
        let mut wiring = Vec::new();
        let mut contexts = Vec::new();
        let mut head = None;
        let mut leaky_head = None;
        let mut folded = None;
        for l in &specs {
            let in_scale = topology.input_scale(l);
            let shape = ConvShape {
                c_in: l.c_in,
                c_out: l.c_out,
                k: l.k,
                stride: l.stride,
                pad: l.k / 2,
                h_in: h / in_scale,
                w_in: w / in_scale,
            };
            let weights = net
                .params
                .get(net.params.lookup(&l.weight_name(), &l.weight_shape())?)
                .data();
            let wire = || wire_of(l.source, &layers, &index, (h / in_scale, w / in_scale));
            if Some(l.name) == readout {
                folded = Some((shape, weights, wire()?));
                continue;
            }
            if l.role == Role::Head {
                let (conv, leaky, source) = match (folded.take(), l.source) {
                    (Some((dec3, dec3_weights, source)), _) => {
                        let head = Readout {
                            shape: dec3,
                            weights: dec3_weights,
                        };
                        let (conv, leaky) = head.convs(net, l, weights, h * w)?;
                        (conv, leaky, source)
                    }
                    (None, Source::Layer(_)) => {
                        let (conv, leaky) = head_convs(net, l, shape, weights, h * w)?;
                        (conv, leaky, wire()?)
                    }
                    (None, _) => {
                        return Err(Error::Config("the head must read one layer".into()));
                    }
                };
                head = Some((conv, source));
                leaky_head = leaky;
                continue;
            }
            // Learnt thresholds scale each channel's weights (`scaled_by_thresholds`).
            let thresholds = net.thresholds(l.name);
            let per_threshold =
                |weights| scaled_by_thresholds(weights, thresholds.as_deref(), l.c_out, lif.v_th);
            let context = match (l.context, l.context_weight()) {
                (Some(ctx), Some((name, shape))) => {
                    let from = specs
                        .iter()
                        .find(|s| s.name == ctx.from)
                        .ok_or_else(|| Error::Config(format!("no layer `{}`", ctx.from)))?;
                    let wc = net.params.get(net.params.lookup(&name, &shape)?).data();
                    Some(ContextCurrent {
                        from: index(ctx.from)?,
                        plane: (h / from.scale) * (w / from.scale),
                        c_in: ctx.c_in,
                        weights: per_threshold(wc).into_owned(),
                    })
                }
                _ => None,
            };
            wiring.push(wire()?);
            layers.push(SpikingConv::new(
                SparseConv::new(shape, &per_threshold(weights))?,
                lif,
            ));
            contexts.push(context);
        }
        let (head, head_source) =
            head.ok_or_else(|| Error::Config("network without a head".into()))?;
        let n = specs.len();
        let channel_spikes = layers.iter().map(|l| vec![0; l.conv.shape.c_out]).collect();
        Ok(EventNet {
            layers,
            wiring,
            contexts,
            head,
            head_source,
            leaky_head,
            h,
            w,
            bins: net.config.input_bins,
            drain: drain_steps,
            slice_steps,
            gain: net.config.flow_gain,
            gate: net.config.event_gate,
            carry: carry_intervals.is_some(),
            acc: vec![0.0; h * w * 2],
            input_spikes: vec![0; n],
            accumulates: vec![0; n],
            output_spikes: vec![0; n - 1],
            channel_spikes,
            steps: 0,
        })
    }

    /// Back to rest: membranes, integrated flow and counters cleared.
    pub fn reset(&mut self) {
        self.layers.iter_mut().for_each(|l| l.reset());
        self.new_slice();
    }

    /// A slice's start: integrated flow and counters cleared, membranes kept.
    fn new_slice(&mut self) {
        self.layers.iter_mut().for_each(|l| l.ops = 0);
        self.acc.iter_mut().for_each(|v| *v = 0.0);
        if let Some(l) = &mut self.leaky_head {
            l.acc.iter_mut().for_each(|v| *v = 0.0);
        }
        for v in [
            &mut self.input_spikes,
            &mut self.accumulates,
            &mut self.output_spikes,
        ] {
            v.iter_mut().for_each(|c| *c = 0);
        }
        self.channel_spikes
            .iter_mut()
            .flatten()
            .for_each(|c| *c = 0);
        self.steps = 0;
    }

    /// One time step with input spikes at flat `[2 bins, H, W]` indices (with
    /// `input_bins`, the channel already says the spike's temporal bin). Signed neurons'
    /// `-1` spikes travel beside the `+1` ones and count as spikes too (each costs its
    /// accumulates).
    pub fn step(&mut self, input: &[u32]) -> Result<()> {
        let mut outs: Vec<Spikes> = Vec::with_capacity(self.layers.len());
        for i in 0..self.layers.len() {
            let (pos, neg) = gather(self.wiring[i], input, &outs);
            self.input_spikes[i] += (pos.len() + neg.len()) as u64;
            let before = self.layers[i].ops;
            let o = match &self.contexts[i] {
                Some(ctx) => {
                    let from = &outs[ctx.from];
                    let co = self.layers[i].conv.shape.c_out;
                    self.accumulates[i] += (from.len() * co) as u64;
                    let current = ctx.current(from);
                    self.layers[i].step_biased(&pos, &neg, &current)?
                }
                None => self.layers[i].step_signed(&pos, &neg)?,
            };
            self.accumulates[i] += self.layers[i].ops - before;
            self.output_spikes[i] += o.len() as u64;
            count_channels(&o, &self.layers[i].conv.shape, &mut self.channel_spikes[i]);
            // `pos` and `neg` may borrow `outs`: end that before it grows.
            drop((pos, neg));
            outs.push(o);
        }
        let (pos, neg) = gather(self.head_source, input, &outs);
        let last = self.input_spikes.len() - 1;
        self.input_spikes[last] += (pos.len() + neg.len()) as u64;
        self.accumulates[last] += self.head.scatter_signed(&pos, &neg, &mut self.acc)?;
        if let Some(l) = &mut self.leaky_head {
            let decay = l.decay;
            l.acc.iter_mut().for_each(|v| *v *= decay);
            self.accumulates[last] += l.conv.scatter_signed(&pos, &neg, &mut l.acc)?;
        }
        self.steps += 1;
        Ok(())
    }

    /// Runs a slice's spikes: `active` are flat `[T, 2, H, W]` indices of `steps` steps
    /// (any order), routed to their temporal channels with `input_bins` (and grouped into
    /// `slice_steps` network steps, several spikes of a pixel and channel there one), then
    /// `drain_steps` empty steps. Resets first (a network that carries its state keeps
    /// its membranes from the last slice); returns the flow `[2, H, W]`, times the event
    /// gate's factors if the network has one.
    pub fn run(&mut self, active: &[u32], steps: usize) -> Result<Vec<f32>> {
        if self.carry {
            self.new_slice();
        } else {
            self.reset();
        }
        let plane = (self.h * self.w) as u32;
        let per = 2 * plane;
        let groups = self.slice_steps.unwrap_or(steps);
        let mut by_step: Vec<Vec<u32>> = vec![Vec::new(); groups];
        for &a in active {
            let t = (a / per) as usize;
            let beyond = || {
                Error::Data(format!(
                    "spike index {a} beyond {steps} steps of [2, {}, {}]",
                    self.h, self.w
                ))
            };
            if t >= steps {
                return Err(beyond());
            }
            let slot = by_step
                .get_mut(step_bin(t, steps, groups))
                .ok_or_else(beyond)?;
            let (pol, pixel) = ((a % per) / plane, a % plane);
            let channel = pol * self.bins as u32 + step_bin(t, steps, self.bins) as u32;
            slot.push(channel * plane + pixel);
        }
        for s in &mut by_step {
            s.sort_unstable();
            s.dedup();
        }
        for s in &by_step {
            self.step(s)?;
        }
        for _ in 0..self.drain {
            self.step(&[])?;
        }
        let mut flow = self.flow();
        if let Some(g) = self.gate {
            let mut fired = vec![false; plane as usize];
            for &a in active {
                fired[(a % plane) as usize] = true;
            }
            let factors = g.factors(&fired, self.h, self.w);
            for (v, f) in flow.iter_mut().zip(factors.iter().cycle()) {
                *v *= f;
            }
        }
        Ok(flow)
    }

    /// The integrated flow `[2, H, W]` (channel-first) so far.
    pub fn flow(&self) -> Vec<f32> {
        let hw = self.h * self.w;
        let mut f = vec![0f32; 2 * hw];
        let leaky = self.leaky_head.as_ref().map(|l| &l.acc);
        for p in 0..hw {
            for c in 0..2 {
                let i = 2 * p + c;
                f[c * hw + p] = (self.acc[i] + leaky.map_or(0.0, |a| a[i])) * self.gain;
            }
        }
        f
    }
}
