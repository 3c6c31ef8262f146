//! The encoder-decoder (SNN paper section 2.3) on an `stbp-autograd` tape.
//!
//! Spiking form: input `[T N, 2, H, W]` (ON/OFF spikes, time outermost; with
//! `input_bins` B > 1, `[T N, 2 B, H, W]`, each spike in its slice's temporal channel),
//! each conv followed by the fused LIF op over T (eq. 8-9, STBP backward eq. 14-17); the
//! head is a 1x1 conv of the decoder's spikes summed over T, i.e. a non-spiking neuron
//! that integrates its input current over the slice (optionally beside a leaky
//! integration of the same spikes, `NetConfig::head_decay`). Analog twin: the same convs
//! with leaky ReLU on the slice's count image `[N, 2, H, W]` (or its events in
//! `input_bins` temporal bins per polarity, `[N, 2 bins, H, W]`). With
//! `NetConfig::side_heads`, three training-only 1x1 heads on `dec0`..`dec2` give flows
//! at 1/8, 1/4, 1/2 resolution, upsampled to full size (after EV-FlowNet's multi-scale
//! predictions, but read by the loss alone), which the training loss scores beside the
//! main head's.

use crate::config::{Activation, NetConfig, Neurons, Spiking, Twin, TwinInput};
use crate::error::{Error, Result};
use crate::topology::{Role, Source, Topology};
use stbp_autograd::{Conv2dSpec, Init, Params, Tape, Var};

pub use crate::topology::{LAYER_NAMES, LayerSpec, SIDE_NAMES};

/// The name of layer `layer`'s learnt thresholds (`Spiking::learn_threshold`).
pub fn threshold_name(layer: &str) -> String {
    format!("{layer}.threshold")
}

/// The network: its configuration and its weights (`<layer>.weight`, PyTorch's layout).
#[derive(Debug, Clone, PartialEq)]
pub struct FlowNet {
    pub config: NetConfig,
    pub params: Params,
}

/// What a forward pass gives.
#[derive(Debug, Clone)]
pub struct Output {
    /// Flow `[N, 2, H, W]` in pixels over the slice.
    pub flow: Var,
    /// Per layer (as [`FlowNet::layers`]): spikes entering it, summed over steps and
    /// samples (the analog twin: non-zero activations).
    pub input_spikes: Vec<f64>,
    /// Per spiking layer (all but the head): spikes it emitted, summed likewise.
    pub output_spikes: Vec<f64>,
    /// Per spiking layer, per output channel: spikes it emitted, summed likewise.
    pub channel_spikes: Vec<Vec<f64>>,
    /// Steps times samples the sums cover.
    pub step_samples: usize,
    /// The spiking layers' outputs on the tape (the activity regulariser's input).
    pub layer_outputs: Vec<Var>,
    /// The same layers' inputs after their convolutions (the membranes' input current;
    /// the twin's pre-activations), to compare a converted network's layers with its
    /// twin's.
    pub layer_inputs: Vec<Var>,
    /// With side heads: their flows `[N, 2, H, W]` from `dec0`, `dec1`, `dec2` (coarse
    /// to fine), upsampled to full resolution, in full-resolution pixels; else empty.
    pub side_flows: Vec<Var>,
    /// Each spiking layer's state after the slice's last step, for a network that
    /// carries it into the next slice ([`FlowNet::forward_from`]); empty for the others
    /// (started from rest) and for the twin.
    pub membranes: Membranes,
}

/// Each spiking layer's membranes and spikes at one time step (`[N, C, H, W]` flat per
/// layer, in the order of [`FlowNet::layers`]): where a slice ended, for the next to
/// start from when the network carries its state (`Spiking::carry_intervals`).
pub type Membranes = Vec<stbp_autograd::LifState>;

/// One slice through the dense path ([`FlowNet::infer_dense`]).
#[derive(Debug, Clone, PartialEq)]
pub struct DenseInference {
    /// `[2, H, W]`.
    pub flow: Vec<f32>,
    /// The spike counts of [`Output`].
    pub input_spikes: Vec<f64>,
    pub output_spikes: Vec<f64>,
    pub channel_spikes: Vec<Vec<f64>>,
    /// The state the slice ended in ([`Output::membranes`]).
    pub membranes: Membranes,
}

impl FlowNet {
    /// A fresh network, weights drawn with `seed`: Spike-FlowNet's initialiser times
    /// `init_gain` for the hidden layers, a tenth of Kaiming for the head.
    pub fn new(config: NetConfig, seed: u64) -> Result<Self> {
        config.validate()?;
        let mut params = Params::new();
        for (i, l) in Topology::of(&config).weights().iter().enumerate() {
            let head = l.role != Role::Neurons;
            let init = if head {
                Init::Kaiming
            } else {
                Init::SpikeFlowNet
            };
            let mut p = Params::new();
            p.add(
                "w",
                &l.weight_shape(),
                init,
                seed.wrapping_mul(1000).wrapping_add(i as u64),
            );
            // The head starts near zero flow: composed over a frame's slices, full-size
            // initial flows would throw the photometric loss far from its basin.
            let gain = match (head, config.neurons) {
                (true, _) => 0.1,
                (
                    false,
                    Neurons::Twin(Twin {
                        activation: Activation::LeakyRelu { .. },
                        ..
                    }),
                ) => 1.0,
                (false, _) => config.init_gain,
            };
            let t = p.get(0);
            let scaled: Vec<f32> = t.data().iter().map(|v| v * gain).collect();
            params.insert(
                &l.weight_name(),
                stbp_autograd::Tensor::new(t.shape(), scaled)?,
            );
        }
        if let Some(s) = config.spiking() {
            for l in Self::threshold_layers(&config) {
                params.insert(
                    &threshold_name(l.name),
                    stbp_autograd::Tensor::new(&[l.c_out], vec![s.lif.v_th; l.c_out])?,
                );
            }
        }
        // The global context starts silent: the network begins as it would without it.
        for (name, shape) in Self::context_weights(&config) {
            let zeros = vec![0.0; shape.iter().product()];
            params.insert(&name, stbp_autograd::Tensor::new(&shape, zeros)?);
        }
        Ok(FlowNet { config, params })
    }

    /// The layers with a learnt threshold per channel (`Spiking::learn_threshold`):
    /// every spiking layer, or none.
    fn threshold_layers(config: &NetConfig) -> Vec<LayerSpec> {
        if !config.learns_thresholds() {
            return Vec::new();
        }
        Topology::of(config)
            .weights()
            .into_iter()
            .filter(|l| l.role == Role::Neurons)
            .collect()
    }

    /// The global context's weights (`NetConfig::global_context`), names and shapes, in
    /// the layers' order.
    fn context_weights(config: &NetConfig) -> Vec<(String, [usize; 4])> {
        Topology::of(config)
            .layers()
            .iter()
            .filter_map(LayerSpec::context_weight)
            .collect()
    }

    /// Layer `name`'s thresholds per channel as its neurons apply them (each at least
    /// [`crate::config::MIN_THRESHOLD`] times `v_th`), or `None` without learnt
    /// thresholds.
    pub fn thresholds(&self, name: &str) -> Option<Vec<f32>> {
        let i = self.threshold_index(name)?;
        let floor = crate::config::MIN_THRESHOLD * self.config.spiking()?.lif.v_th;
        Some(
            self.params
                .get(i)
                .data()
                .iter()
                .map(|t| t.max(floor))
                .collect(),
        )
    }

    /// Where layer `name`'s learnt thresholds are in `params`, if it has any.
    fn threshold_index(&self, name: &str) -> Option<usize> {
        let wanted = threshold_name(name);
        self.params.names().position(|n| n == wanted)
    }

    /// The spike-count twin's weights in a spiking network of integrate-and-fire neurons
    /// (`tau = 1`, reset by subtraction, the same threshold, input bins and heads):
    /// ANN-to-SNN conversion after Rueckauer et al. (2017). Each neuron then fires about
    /// as many spikes over a slice as the twin's count, less what arrives too late to
    /// be fired before the slice ends (one spike per step at most) and what a later
    /// negative input would have cancelled; `drain_steps` empty steps after each slice
    /// ([`NetConfig::drain_steps`]) let it fire some of the former, and `signed`
    /// neurons ([`lif_core::Reset::Signed`]) take back the latter
    /// with negative spikes, so that each neuron's net count is the twin's whatever the
    /// order of its input. A twin with `max_spikes` converts to signed neurons only,
    /// which keep its cap; one with `count_levels` L takes L times `enc0`'s weights and
    /// 1 / L times the head's. Refuses any other network.
    pub fn to_integrate_and_fire(&self, drain_steps: usize, signed: bool) -> Result<Self> {
        let Neurons::Twin(Twin {
            activation:
                Activation::SpikeCount {
                    v_th,
                    max_spikes,
                    levels,
                },
            ..
        }) = self.config.neurons
        else {
            return Err(Error::Config(format!(
                "only the spike-count twin converts to integrate-and-fire neurons, not a network of {:?}",
                self.config.neurons
            )));
        };
        let lif = lif_core::Lif {
            v_th,
            tau: 1.0,
            reset: if signed {
                lif_core::Reset::Signed
            } else {
                lif_core::Reset::Soft
            },
            surrogate: lif_core::Surrogate::default(),
            max_spikes,
        };
        let config = NetConfig {
            neurons: Neurons::Spiking(Spiking {
                lif,
                slice_steps: None,
                drain_steps,
                learn_threshold: false,
                carry_intervals: None,
                analog_readout: false,
            }),
            ..self.config.clone()
        };
        // `count_levels` L: enc0 fires L spikes per unit of the twin's activation, and
        // the heads read each as 1 / L of one (every other layer sees L times the twin's
        // input and fires L times its activation at the same threshold).
        let levels = levels as f32;
        let mut params = self.params.clone();
        for i in 0..params.len() {
            let name = params.name(i).trim_end_matches(".weight");
            let s = match name {
                "enc0" => levels,
                // The head and the training-only side heads read spike counts.
                _ if name == "head" || SIDE_NAMES.contains(&name) => 1.0 / levels,
                _ => continue,
            };
            params.data_mut(i).iter_mut().for_each(|w| *w *= s);
        }
        Self::from_params(config, params)
    }

    /// A network from loaded weights, checked against the configuration: each layer's
    /// weight is found by its name (`<layer>.weight`) and shape, in any order, and none
    /// may be left over. The weights are kept in [`Topology::weights`]' order.
    pub fn from_params(config: NetConfig, params: Params) -> Result<Self> {
        config.validate()?;
        let layers = Topology::of(&config).weights();
        let thresholds = Self::threshold_layers(&config);
        let contexts = Self::context_weights(&config);
        if params.len() != layers.len() + thresholds.len() + contexts.len() {
            return Err(Error::Config(format!(
                "{} weight tensors ({}) for a network of {} layers ({})",
                params.len(),
                params.names().collect::<Vec<_>>().join(", "),
                layers.len(),
                layers.iter().map(|l| l.name).collect::<Vec<_>>().join(", ")
            )));
        }
        let mut ordered = Params::new();
        for l in &layers {
            let i = params.lookup(&l.weight_name(), &l.weight_shape())?;
            ordered.insert(params.name(i), params.get(i).clone());
        }
        for l in &thresholds {
            let i = params.lookup(&threshold_name(l.name), &[l.c_out])?;
            ordered.insert(params.name(i), params.get(i).clone());
        }
        for (name, shape) in &contexts {
            let i = params.lookup(name, shape)?;
            ordered.insert(params.name(i), params.get(i).clone());
        }
        Ok(FlowNet {
            config,
            params: ordered,
        })
    }

    /// The network's wiring ([`Topology::of`] its configuration).
    pub fn topology(&self) -> Topology {
        Topology::of(&self.config)
    }

    /// The layers in order: enc0..enc3, dec0..dec3, head (what inference runs).
    pub fn layers(&self) -> Vec<LayerSpec> {
        self.topology().inference()
    }

    /// The layer that passes its current to the head (`Spiking::analog_readout`), if any.
    pub fn readout_layer(&self) -> Option<&'static str> {
        self.topology()
            .head_source()
            .filter(|_| self.config.analog_readout())
    }

    /// The layers' shapes for the energy analysis at an `h` x `w` input.
    /// With an analog readout its layer has none (it fires nothing) and the head is the
    /// conv inference runs, the two folded: the readout's input, its kernel, two outputs
    /// per integrator group.
    pub fn energy_layers(&self, h: usize, w: usize) -> Vec<flow_eval::energy::Layer> {
        let layers = self.layers();
        let readout = self
            .readout_layer()
            .and_then(|name| layers.iter().find(|l| l.name == name).copied());
        let shape = |l: &LayerSpec| flow_eval::energy::Layer {
            c_in: l.c_in,
            c_out: l.c_out,
            k_h: l.k,
            k_w: l.k,
            stride: l.stride,
            h_out: h / l.scale,
            w_out: w / l.scale,
        };
        layers
            .iter()
            .map(|l| match readout {
                Some(r) if r.name == l.name => flow_eval::energy::Layer {
                    c_in: 0,
                    c_out: 0,
                    ..shape(l)
                },
                Some(r) if l.role == Role::Head => flow_eval::energy::Layer {
                    c_out: 2 * self.config.head_groups(),
                    ..shape(&r)
                },
                _ => shape(l),
            })
            .collect()
    }

    /// Dense multiply-accumulates per time step at `h` x `w` (SNN paper eq. 21).
    pub fn dense_macs(&self, h: usize, w: usize) -> u64 {
        self.energy_layers(h, w).iter().map(|l| l.macs()).sum()
    }

    /// Forward pass. Spiking: `input` is `[steps N, 2 bins, H, W]`; analog: `[N, 2 bins,
    /// H, W]` (`steps` ignored). `vars` are `self.params` bound on `tape`.
    pub fn forward(
        &self,
        tape: &mut Tape,
        vars: &[Var],
        input: Var,
        steps: usize,
    ) -> Result<Output> {
        self.forward_from(tape, vars, input, steps, None)
    }

    /// [`FlowNet::forward`] with each spiking layer starting from `from` (the state a
    /// previous slice of the same samples ended in, [`Output::membranes`]; a constant,
    /// so no gradient crosses into the previous slice) instead of rest.
    pub fn forward_from(
        &self,
        tape: &mut Tape,
        vars: &[Var],
        input: Var,
        steps: usize,
        from: Option<&Membranes>,
    ) -> Result<Output> {
        let (samples, steps) = self.check_input(tape, vars, input, steps)?;
        // `drain_steps` empty steps after the slice, so the membranes fire what they hold.
        let drain = self.config.drain_steps();
        let gate = self.gate_factors(tape, input, samples)?;
        let (input, steps) = if drain > 0 {
            (tape.pad_t(input, drain * samples)?, steps + drain)
        } else {
            (input, steps)
        };
        let topology = self.topology();
        let layers = topology.layers();
        let spiking = layers.iter().filter(|l| l.role == Role::Neurons).count();
        if let Some(m) = from
            && m.len() != spiking
        {
            return Err(Error::Config(format!(
                "a carried state of {} layers for a network of {spiking} spiking layers",
                m.len()
            )));
        }
        let n = layers.len();
        let mut outputs: Vec<Option<Var>> = vec![None; n];
        let mut input_spikes = Vec::with_capacity(n);
        let mut output_spikes = Vec::with_capacity(n - 1);
        let mut channel_spikes = Vec::with_capacity(n - 1);
        let mut layer_outputs = Vec::with_capacity(n - 1);
        let mut layer_inputs = Vec::with_capacity(n - 1);
        let mut side_flows = Vec::new();
        let mut membranes = Vec::new();
        let mut head = None;
        let readout = self.readout_layer();
        let mut readout_inputs = None;
        for (i, l) in layers.iter().enumerate() {
            let w = vars[self.params.lookup(&l.weight_name(), &l.weight_shape())?];
            let spec = Conv2dSpec {
                stride: l.stride,
                pad: l.k / 2,
            };
            match l.role {
                Role::Neurons => {
                    let (y, inputs) =
                        self.layer_current(tape, vars, (l, w, spec), input, layers, &outputs)?;
                    if readout == Some(l.name) {
                        // The analog readout: its current is what the head reads; it
                        // fires nothing, so it has no rate and no spikes to count. Its
                        // input spikes are the head's, as inference folds the two.
                        input_spikes.push(0.0);
                        readout_inputs = Some(inputs);
                        outputs[i] = Some(y);
                        continue;
                    }
                    input_spikes.push(inputs);
                    let threshold = self.threshold_index(l.name).map(|k| vars[k]);
                    let y = self.thresholded(tape, y, threshold)?;
                    layer_inputs.push(y);
                    let start = from.and_then(|m| m.get(layer_outputs.len()));
                    let (o, end) = self.activate(tape, y, steps, start)?;
                    membranes.extend(end);
                    let per_channel = nonzero_per_channel(tape, o);
                    output_spikes.push(per_channel.iter().sum());
                    channel_spikes.push(per_channel);
                    layer_outputs.push(o);
                    outputs[i] = Some(o);
                }
                Role::Side => {
                    let x = read_one(layers, &outputs, l)?;
                    let integrated = self.integrate(tape, x, steps)?;
                    let raw = tape.conv2d(integrated, w, spec)?;
                    let up = tape.upsample_bilinear(raw, l.scale)?;
                    side_flows.push(tape.scale(up, self.config.flow_gain));
                }
                Role::Head => {
                    let x = read_one(layers, &outputs, l)?;
                    let inputs = readout_inputs.unwrap_or_else(|| nonzero(tape, x));
                    let integrated = self.head_input(tape, x, steps)?;
                    let raw = tape.conv2d(integrated, w, spec)?;
                    head = Some((tape.scale(raw, self.config.flow_gain), inputs));
                }
            }
        }
        let (mut flow, head_inputs) =
            head.ok_or_else(|| Error::Config("the network has no head".into()))?;
        input_spikes.push(head_inputs);
        if let Some(g) = gate {
            let g = tape.leaf(g, false);
            flow = tape.mul(flow, g)?;
        }
        Ok(Output {
            flow,
            input_spikes,
            output_spikes,
            channel_spikes,
            step_samples: steps * samples,
            layer_outputs,
            layer_inputs,
            side_flows,
            membranes,
        })
    }

    /// Checks `forward`'s input against the network; returns the samples in it and the
    /// network's steps per slice.
    fn check_input(
        &self,
        tape: &Tape,
        vars: &[Var],
        input: Var,
        steps: usize,
    ) -> Result<(usize, usize)> {
        let shape = tape.value(input).shape();
        let (h, w) = (shape.get(2).copied(), shape.get(3).copied());
        let c_in = self.config.input_channels();
        let ok = shape.len() == 4
            && shape[1] == c_in
            && h.is_some_and(|h| h > 0 && h % 8 == 0)
            && w.is_some_and(|w| w > 0 && w % 8 == 0);
        let weights = self.params.len();
        if !ok || vars.len() != weights {
            return Err(Error::Config(format!(
                "network input must be [T N, {c_in}, H, W] with H, W multiples of 8 and {weights} weights, got {shape:?} and {} weights",
                vars.len()
            )));
        }
        let steps = self.config.network_steps(steps).max(1);
        if !shape[0].is_multiple_of(steps) {
            return Err(Error::Config(format!(
                "leading axis {} is not a multiple of {steps} steps",
                shape[0]
            )));
        }
        Ok((shape[0] / steps, steps))
    }

    /// The event gate's factors, `[N, 2, H, W]`, from the pixels with any input; `None`
    /// without the gate.
    fn gate_factors(
        &self,
        tape: &Tape,
        input: Var,
        samples: usize,
    ) -> Result<Option<stbp_autograd::Tensor>> {
        let Some(g) = self.config.event_gate else {
            return Ok(None);
        };
        let x = tape.value(input);
        let (rows, h, w) = (x.shape()[0], x.shape()[2], x.shape()[3]);
        let fired = fired_pixels(x.data(), rows, samples, h * w);
        let mut factors = Vec::with_capacity(samples * 2 * h * w);
        for f in fired.chunks(h * w) {
            let g = g.factors(f, h, w);
            factors.extend_from_slice(&g);
            factors.extend_from_slice(&g);
        }
        Ok(Some(stbp_autograd::Tensor::new(
            &[samples, 2, h, w],
            factors,
        )?))
    }

    /// A spiking (or twin) layer's input current: its convolution of what it reads, plus
    /// the global context's current; and the non-zero values that entered the
    /// convolution.
    fn layer_current(
        &self,
        tape: &mut Tape,
        vars: &[Var],
        (l, w, spec): (&LayerSpec, Var, Conv2dSpec),
        input: Var,
        layers: &[LayerSpec],
        outputs: &[Option<Var>],
    ) -> Result<(Var, f64)> {
        let (y, n) = match l.source {
            Source::Input => (tape.conv2d(input, w, spec)?, nonzero(tape, input)),
            Source::Layer(from) => {
                let x = output_of(layers, outputs, from)?;
                (tape.conv2d(x, w, spec)?, nonzero(tape, x))
            }
            Source::UpSkip { from, skip } => {
                let d = output_of(layers, outputs, from)?;
                let skip = output_of(layers, outputs, skip)?;
                // 3x3 kernels: the fused op, without the upsampled and concatenated
                // tensors.
                let y = if l.k == 3 {
                    tape.conv2d_up_skip(d, skip, w)?
                } else {
                    let up = tape.upsample2(d)?;
                    let cat = tape.concat_channels(up, skip)?;
                    tape.conv2d(cat, w, spec)?
                };
                // Nearest upsampling replicates each value 4 times.
                (y, 4.0 * nonzero(tape, d) + nonzero(tape, skip))
            }
        };
        // The global context: a 1x1 conv of the source's channel means, the same current
        // at every pixel. Its spikes are not counted among the layer's input: the energy
        // analysis gives each input spike the layer's K² C_out synapses, the context's
        // reach C_out.
        let y = match (l.context, l.context_weight()) {
            (Some(ctx), Some((name, shape))) => {
                let x = output_of(layers, outputs, ctx.from)?;
                let mean = tape.plane_mean(x)?;
                let wc = vars[self.params.lookup(&name, &shape)?];
                let one = Conv2dSpec { stride: 1, pad: 0 };
                let current = tape.conv2d(mean, wc, one)?;
                tape.add_plane_offset(y, current)?
            }
            _ => y,
        };
        Ok((y, n))
    }

    /// A learnt threshold θ per channel, kept at or above its floor: with one step from
    /// rest, firing at `u > θ` is firing at `u + v_th - θ > v_th`.
    fn thresholded(&self, t: &mut Tape, y: Var, threshold: Option<Var>) -> Result<Var> {
        Ok(match (threshold, self.config.spiking()) {
            (Some(th), Some(&Spiking { lif, .. })) => {
                let floor = crate::config::MIN_THRESHOLD * lif.v_th;
                let above = t.add_scalar(th, -floor);
                let above = t.relu(above);
                let offset = t.scale(above, -1.0);
                let offset = t.add_scalar(offset, lif.v_th - floor);
                t.add_channel_bias(y, offset)?
            }
            _ => y,
        })
    }

    /// A layer's neurons on their input current `y`: LIF over `steps` (eq. 8-9) from rest
    /// or from `from`, with the state they end in where the network carries it; or the
    /// twin's activation (no state).
    fn activate(
        &self,
        t: &mut Tape,
        y: Var,
        steps: usize,
        from: Option<&stbp_autograd::LifState>,
    ) -> Result<(Var, Option<stbp_autograd::LifState>)> {
        let activation = match self.config.neurons {
            Neurons::Spiking(s) if s.carry_intervals.is_some() || from.is_some() => {
                let (o, end) = t.lif_steps_from(y, s.lif, steps, from)?;
                return Ok((o, Some(end)));
            }
            Neurons::Spiking(s) => return Ok((t.lif_steps(y, s.lif, steps)?, None)),
            Neurons::Twin(twin) => twin.activation,
        };
        Ok((self.twin_activation(t, y, activation)?, None))
    }

    /// The twin's activation of its pre-activation `y`.
    fn twin_activation(&self, t: &mut Tape, y: Var, activation: Activation) -> Result<Var> {
        Ok(match activation {
            Activation::LeakyRelu { slope } => t.leaky_relu(y, slope),
            Activation::Sigmoid { v_th, width } => {
                // sigmoid(z) = (1 + tanh(z / 2)) / 2 with z = 4 (y - v_th) / width, less
                // its value at rest (y = 0), so that a unit without input passes nothing
                // on, as a neuron without input does not fire.
                let z = t.add_scalar(y, -v_th);
                let z = t.scale(z, 2.0 / width);
                let s = t.tanh(z);
                let rest = (-2.0 * v_th / width).tanh();
                let s = t.add_scalar(s, -rest);
                t.scale(s, 0.5)
            }
            Activation::SpikeCount {
                v_th,
                max_spikes,
                levels,
            } => {
                let max = max_spikes.map_or(f32::INFINITY, |m| m as f32);
                let levels = levels as f32;
                let n = t.spike_count(y, v_th / levels, max)?;
                if levels == 1.0 {
                    n
                } else {
                    t.scale(n, 1.0 / levels)
                }
            }
        })
    }

    /// The head's and side heads' input: the spikes summed over the slice (the analog
    /// twin's single pass is its own sum).
    fn integrate(&self, t: &mut Tape, x: Var, steps: usize) -> Result<Var> {
        Ok(if self.config.neurons.spikes() {
            t.sum_steps(x, steps)?
        } else {
            x
        })
    }

    /// The head's input: the summed spikes, and with `head_decay` beside them a leaky
    /// integration of the same spikes.
    fn head_input(&self, t: &mut Tape, x: Var, steps: usize) -> Result<Var> {
        let integrated = self.integrate(t, x, steps)?;
        Ok(match self.config.head_decay {
            Some(decay) => {
                let leaky = if self.config.neurons.spikes() {
                    t.leaky_sum_steps(x, steps, decay)?
                } else {
                    x
                };
                t.concat_channels(integrated, leaky)?
            }
            None => integrated,
        })
    }

    /// The network's input from a time-major spike tensor `[steps N, 2, h, w]` whose
    /// sample `i` fills the last `lengths[i]` steps: spiking, the spikes in their
    /// temporal channels `[steps N, 2 bins, h, w]` ([`crate::data::temporal_channels`]);
    /// analog, the binned counts `[N, 2 bins, h, w]` ([`crate::data::binned_counts`]);
    /// the spike-count twin, the spiking input summed over the steps (each spike wholly
    /// in its temporal channel, as the spiking `enc0` integrates it;
    /// [`crate::data::step_binned_counts`]).
    pub fn input(
        &self,
        spikes: &[f32],
        steps: usize,
        lengths: &[usize],
        h: usize,
        w: usize,
    ) -> Result<stbp_autograd::Tensor> {
        let (bins, n) = (self.config.input_bins, lengths.len());
        let twin = match self.config.neurons {
            Neurons::Spiking(Spiking {
                slice_steps: None, ..
            }) => {
                return Ok(stbp_autograd::Tensor::new(
                    &[steps * n, 2 * bins, h, w],
                    crate::data::temporal_channels(spikes, steps, lengths, bins),
                )?);
            }
            Neurons::Spiking(Spiking {
                slice_steps: Some(k),
                ..
            }) => {
                return Ok(stbp_autograd::Tensor::new(
                    &[k * n, 2 * bins, h, w],
                    crate::data::grouped_channels(spikes, steps, lengths, bins, k),
                )?);
            }
            Neurons::Twin(twin) => twin,
        };
        Ok(stbp_autograd::Tensor::new(
            &[n, 2 * bins, h, w],
            match (twin.activation, twin.input) {
                (_, TwinInput::Presence) => {
                    crate::data::grouped_channels(spikes, steps, lengths, bins, 1)
                }
                (Activation::LeakyRelu { .. } | Activation::Sigmoid { .. }, TwinInput::Voxel) => {
                    crate::data::binned_counts(spikes, steps, lengths, bins)
                }
                (Activation::SpikeCount { .. }, TwinInput::Voxel) => {
                    crate::data::step_binned_counts(spikes, steps, lengths, bins)
                }
            },
        )?)
    }

    /// One slice's spike tensor `[T, 2, H, W]` (flat) through the dense tape path, no
    /// grad (the analog twin sees its count image): its flow and spike counts.
    pub fn infer_dense(
        &self,
        spikes: &[f32],
        steps: usize,
        h: usize,
        w: usize,
    ) -> Result<DenseInference> {
        self.infer_dense_from(spikes, steps, h, w, None)
    }

    /// [`FlowNet::infer_dense`] from the state a previous slice ended in
    /// ([`DenseInference::membranes`]) instead of rest.
    pub fn infer_dense_from(
        &self,
        spikes: &[f32],
        steps: usize,
        h: usize,
        w: usize,
        from: Option<&Membranes>,
    ) -> Result<DenseInference> {
        let mut tape = Tape::no_grad();
        let vars = self.params.bind(&mut tape);
        let x = tape.leaf(self.input(spikes, steps, &[steps], h, w)?, false);
        let out = self.forward_from(&mut tape, &vars, x, steps, from)?;
        Ok(DenseInference {
            flow: tape.value(out.flow).data().to_vec(),
            input_spikes: out.input_spikes,
            output_spikes: out.output_spikes,
            channel_spikes: out.channel_spikes,
            membranes: out.membranes,
        })
    }

    /// Data-driven initialisation of a spiking network: scales each spiking layer's
    /// weights, from `enc0` to `dec3` in order, so that its spike activity (share of its
    /// neurons firing per step) on `input` (`[T N, 2 bins, H, W]`, as
    /// [`FlowNet::forward`]) is its entry of `targets` (one per spiking layer; `None`
    /// leaves the layer as it is). A fixed `init_gain` cannot do this: on sparse event
    /// input the encoder fires almost never while the decoder, which also reads the
    /// skips, fires at a large share of steps, and both silent and saturated neurons
    /// pass no surrogate gradient (eq. 16). Each layer's factor is found by bisection in
    /// log scale within 1/64..8: a layer too sparse to reach its target at 8 times its
    /// weights stays there (larger factors make each input spike a burst whose membrane
    /// sits far above threshold, where the surrogate passes no gradient). Returns the
    /// factors (1 for a layer left alone); the analog twin is left alone (empty).
    pub fn calibrate(
        &mut self,
        input: &stbp_autograd::Tensor,
        steps: usize,
        targets: &[Option<f64>],
    ) -> Result<Vec<f32>> {
        let spiking_layers = LAYER_NAMES.len() - 1;
        if targets.len() != spiking_layers
            || targets.iter().flatten().any(|t| !(*t > 0.0 && *t < 1.0))
        {
            return Err(Error::Config(format!(
                "calibration wants {spiking_layers} target activities in (0, 1) or none, got {targets:?}"
            )));
        }
        if !self.config.runs_event_driven() {
            return Ok(Vec::new());
        }
        let shape = input.shape().to_vec();
        let (h, w) = (shape.get(2).copied(), shape.get(3).copied());
        let (Some(h), Some(w)) = (h, w) else {
            return Err(Error::Config(format!(
                "calibration input must be [T N, C, H, W], got {shape:?}"
            )));
        };
        let layers = self.layers();
        let mut factors = Vec::with_capacity(spiking_layers);
        for (i, (l, target)) in layers.iter().zip(targets).enumerate() {
            let Some(target) = *target else {
                factors.push(1.0);
                continue;
            };
            let original = self.params.get(i).clone();
            let neurons = l.neurons(h, w) as f64;
            let activity_at = |net: &mut FlowNet, log2: f32| -> Result<f64> {
                let s = log2.exp2();
                for (p, o) in net.params.data_mut(i).iter_mut().zip(original.data()) {
                    *p = o * s;
                }
                let mut tape = Tape::no_grad();
                let vars = net.params.bind(&mut tape);
                let x = tape.leaf(input.clone(), false);
                let out = net.forward(&mut tape, &vars, x, steps)?;
                Ok(out.output_spikes.get(i).copied().unwrap_or(0.0)
                    / (out.step_samples as f64 * neurons))
            };
            let (mut lo, mut hi) = (-6f32, 3f32);
            for _ in 0..12 {
                let mid = 0.5 * (lo + hi);
                if activity_at(self, mid)? < target {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            let best = 0.5 * (lo + hi);
            activity_at(self, best)?;
            factors.push(best.exp2());
        }
        Ok(factors)
    }

    /// The flow `[2, H, W]` of [`FlowNet::infer_dense`].
    pub fn predict_dense(
        &self,
        spikes: &[f32],
        steps: usize,
        h: usize,
        w: usize,
    ) -> Result<Vec<f32>> {
        Ok(self.infer_dense(spikes, steps, h, w)?.flow)
    }
}

/// Per sample of a time-major input `[rows = T N, C, plane]` (flat, `N = samples`),
/// whether each of its `plane` pixels has a non-zero value in any step and channel:
/// `[N, plane]`, flat.
/// The non-zero values of `v` (the spikes, or the twin's activations, a layer passes on).
fn nonzero(t: &Tape, v: Var) -> f64 {
    t.value(v).data().iter().filter(|x| **x != 0.0).count() as f64
}

/// The non-zero values of `v` (`[rows, C, H, W]`) per channel.
fn nonzero_per_channel(t: &Tape, v: Var) -> Vec<f64> {
    per_channel(t.value(v), |plane| {
        plane.iter().filter(|x| **x != 0.0).count() as f64
    })
}

/// `reduce` of each `H x W` plane of `x` (`[rows, C, H, W]`), summed per channel over
/// the rows.
pub(crate) fn per_channel(x: &stbp_autograd::Tensor, reduce: impl Fn(&[f32]) -> f64) -> Vec<f64> {
    let c = x.shape().get(1).copied().unwrap_or(1).max(1);
    let plane = x.shape().iter().skip(2).product::<usize>().max(1);
    let mut sums = vec![0.0; c];
    for (k, p) in x.data().chunks(plane).enumerate() {
        sums[k % c] += reduce(p);
    }
    sums
}

/// The output of layer `name`, which must have run.
fn output_of(layers: &[LayerSpec], outputs: &[Option<Var>], name: &str) -> Result<Var> {
    outputs[Topology::position(layers, name)?]
        .ok_or_else(|| Error::Config(format!("layer `{name}` is read before it has run")))
}

/// The one layer's output a head or side head reads.
fn read_one(layers: &[LayerSpec], outputs: &[Option<Var>], l: &LayerSpec) -> Result<Var> {
    match l.source {
        Source::Layer(from) => output_of(layers, outputs, from),
        other => Err(Error::Config(format!(
            "{} must read one layer, not {other:?}",
            l.name
        ))),
    }
}

fn fired_pixels(input: &[f32], rows: usize, samples: usize, plane: usize) -> Vec<bool> {
    let mut fired = vec![false; samples * plane];
    if rows == 0 || samples == 0 || plane == 0 {
        return fired;
    }
    for (r, row) in input.chunks((input.len() / rows).max(1)).enumerate() {
        let n = r % samples;
        for c in row.chunks(plane) {
            for (p, &v) in c.iter().enumerate() {
                if v != 0.0 {
                    fired[n * plane + p] = true;
                }
            }
        }
    }
    fired
}
