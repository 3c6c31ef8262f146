//! The `[net]` table's flat form: the keys configs and checkpoints have always used,
//! read into the typed [`NetConfig`] and written back from it. Combinations that the
//! typed form cannot hold are refused here, naming the keys.

use super::{
    Activation, EventGate, Kind, NetConfig, Neurons, Spiking, Twin, TwinActivation, TwinInput,
};
use crate::error::{Error, Result};
use lif_core::{Lif, Reset, Surrogate};
use serde::{Deserialize, Serialize};

/// The `[net]` table as it is written in configs and checkpoints: flat keys, read into the
/// typed [`NetConfig`] (and refused where they combine illegally) and written back from it.
/// Keys that the network's kind does not use are written at their defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetFile {
    pub(super) kind: Kind,
    /// Encoder widths at 1, 1/2, 1/4, 1/8; the decoder mirrors them. Exactly four.
    #[serde(deserialize_with = "four_widths")]
    pub(super) widths: [usize; 4],
    /// Kernel size of every conv but the head (odd).
    pub(super) kernel: usize,
    /// Training input size (random crops), multiples of 8.
    pub(super) height: usize,
    pub(super) width: usize,
    /// Neuron threshold, decay and reset (SNN paper eq. 8-9); `reset` is `paper`, `hard`,
    /// `soft`, `signed` or `ternary` (`lif_core::Reset`).
    pub(super) v_th: f32,
    pub(super) tau: f32,
    pub(super) reset: Reset,
    /// Width `a` of the rectangle surrogate (eq. 16).
    pub(super) surrogate_width: f32,
    /// With `Some(k)` the surrogate is the fast sigmoid `1 / (1 + k |u - v_th|)²`
    /// (`lif_core::Surrogate::FastSigmoid`) instead of the rectangle. `None` (the paper):
    /// the rectangle.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(super) fast_sigmoid_slope: Option<f32>,
    /// Read from configs and checkpoints written before these moved to `[data]`
    /// ([`crate::data::DataConfig`]), and ignored; never written.
    #[serde(default, skip_serializing)]
    pub(super) bin_us: Option<i64>,
    #[serde(default, skip_serializing)]
    pub(super) max_steps: Option<usize>,
    /// Negative slope of the analog twin's leaky ReLU.
    pub(super) leak: f32,
    /// A fixed gain on the head's output (pixels per unit of integrated current).
    pub(super) flow_gain: f32,
    /// Factor on the initial weights of the spiking layers (the leaky-ReLU twin keeps 1, the
    /// spike-count and sigmoid twins take it too) (Spike-FlowNet's
    /// `N(0, sqrt(3 / fan_in))` times this). Over 1-ms steps a gain near 1 left the deep
    /// layers silent and without gradient; in the one-pass network (`slice_steps = 1`) a
    /// start at 1, nearly silent, learns from its tenth epoch, where 2, whose random
    /// weights make the decoder fire at 20-25 %, sits near zero flow for 50 epochs
    /// (docs/experiments.md, 2026-12-18, "What the SNN's first 50 epochs wait for").
    #[serde(default = "default_gain")]
    pub(super) init_gain: f32,
    /// A second, leaky group of head neurons: with `Some(d)` the head reads the decoder's
    /// spikes both summed over the slice and through a leaky integrator `u_t = d u_(t-1)
    /// + x_t` (non-spiking, `0 < d < 1`), so its output can weigh late spikes against
    /// early ones — which way a texture moved is in when its events fire, not only in how
    /// many fire. `None` (the paper): the plain integrator alone.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(super) head_decay: Option<f32>,
    /// Temporal bins of the input, per polarity; 1 (the paper) keeps two channels.
    /// Analog twin: the slice's events per polarity in this many bins (a voxel grid per
    /// polarity, thesis section 2.4.1, with the bilinear kernel in time) instead of the
    /// count image. Spiking: the spikes stay binary and in their 1 ms steps, but a spike in
    /// the `b`-th part of its slice enters channel `polarity * bins + b`, so `enc0` has
    /// its own weights for early and late events and the rate-coded layers can carry the
    /// slice's timing to the head (see `data::temporal_channels`).
    #[serde(default = "one", skip_serializing_if = "is_one", alias = "analog_bins")]
    pub(super) input_bins: usize,
    /// Training-only side heads (after EV-FlowNet's and Spike-FlowNet's multi-scale flow
    /// predictions, which also feed the next decoder layer; these feed only the loss):
    /// with `Some(w)`, 1x1 flow heads on `dec0`, `dec1` and `dec2` (1/8, 1/4, 1/2
    /// resolution, their spikes summed over the slice), each upsampled
    /// bilinearly to full resolution and scored by the same loss as the main head, with
    /// weight `w` each. They give the deep layers a short gradient path that does not
    /// cross three more spiking layers; inference reads only the main head. `None` (the
    /// paper): no side heads.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(super) side_heads: Option<f32>,
    /// Ours: every decoder layer also reads a global context, the mean over the image of
    /// each of `enc3`'s channels (its spikes' rate), through a 1x1 weight of its own
    /// (`<layer>.context.weight`, zero at the start): a current the same at every pixel.
    /// The encoder-decoder's receptive field (47 px) covers a third of a 128-px frame,
    /// where the camera's motion, which sets most of the flow, is in the whole image.
    /// `false` (the paper): none.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub(super) global_context: bool,
    /// The analog twin's activation (the spiking network refuses any but the default).
    #[serde(default, skip_serializing_if = "is_leaky_relu")]
    pub(super) twin_activation: TwinActivation,
    /// Empty steps the spiking network runs after each slice before the head's integral
    /// is read (spiking only; 0, the paper: none). A neuron fires at most once per step,
    /// so charge that arrives late, or in bursts above twice the threshold, is still in
    /// its membrane when the slice ends; these steps let it fire and reach the head.
    /// They are the remedy of ANN-to-SNN conversion for the spikes a converted
    /// spike-count twin would pass on but its integrate-and-fire neurons have not fired
    /// yet. Steps run, and the activity per step, include them.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub(super) drain_steps: usize,
    /// The most spikes a neuron passes on per slice: the spike-count twin's activation
    /// becomes `min(floor(max(y, 0) / v_th), max_spikes)` (no gradient at the cap), and
    /// its signed-neuron conversion keeps the cap (`lif_core::Lif::max_spikes`), so the
    /// twin learns within the spikes the SNN can fire: one per step, so with a cap at
    /// most `drain_steps` a neuron has the steps to fire what it holds when the slice
    /// ends (what reaches it late in the drain steps may still be left). `None` (the
    /// default): no cap. Only for the
    /// spike-count twin and for spiking networks with `reset = "signed"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(super) max_spikes: Option<u32>,
    /// Spikes per unit of the spike-count twin's activation (1, the default: one per
    /// `v_th`): with `L` the activation is `min(floor(L max(y, 0) / v_th), max_spikes) /
    /// L`, the quantised ReLU of ANN-to-SNN conversion with `L` levels per threshold (Bu
    /// et al. 2022, without their shift: signed neurons count exactly by the floor), so
    /// that pre-activations below `v_th` still pass on what they hold. Its conversion
    /// takes `L` times `enc0`'s weights and `1 / L` times the head's, the rest unchanged:
    /// each neuron, at the same threshold, then fires the twin's `L max(y, 0) / v_th`
    /// spikes (floored, capped). Only for the spike-count twin.
    #[serde(default = "one_u32", skip_serializing_if = "is_one_u32")]
    pub(super) count_levels: u32,
    /// Network time steps per slice (spiking only; the twin takes `Some(1)`, its own single
    /// pass, so one-pass configs overlay to their twin). `None` (the paper): one per `bin_us`
    /// step of the spike tensor. `Some(k)`: the slice's steps are grouped into `k` equal
    /// parts ([`crate::data::step_bin`]), each one step of the network, whose input holds
    /// per temporal channel whether the pixel fired in it (binary; [`crate::data::grouped_channels`]).
    /// With `k = 1` and `input_bins = B` the network sees a whole slice at once, the
    /// timing of its events in the `B` channels per polarity, and each neuron fires at
    /// most once per slice: the one-pass spiking network that learns to read motion in
    /// `experiments/snn-diagnosis` (docs/experiments.md, 2026-12-18). Not in the paper.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(super) slice_steps: Option<usize>,
    /// Flow drawn toward zero where the slice has few events ([`EventGate`]; not in the
    /// paper). `None` (the paper): the head's flow as it is.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(super) event_gate: Option<EventGate>,
    /// A learnable threshold per channel of every spiking layer (`<layer>.threshold`,
    /// starting at `v_th`, kept at or above [`MIN_THRESHOLD`] times `v_th` so that a
    /// neuron without input never fires), as tudelft/event_flow's LIF layers learn
    /// theirs. One network step per slice only (`slice_steps = 1`, no drain steps):
    /// each neuron then fires once at most, from rest, so the threshold is the one
    /// parameter the layer's weights cannot set (with binary input, no bias). `false`
    /// (the paper): `v_th` everywhere.
    #[serde(default, skip_serializing_if = "is_false")]
    pub(super) learn_threshold: bool,
    /// Membranes carried across slices, training from the state of this many frame
    /// intervals before each sample ([`crate::config::Spiking::carry_intervals`];
    /// spiking only). Absent (the paper): every slice starts from rest.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(super) carry_intervals: Option<usize>,
    /// `dec3` passes its input current to the head instead of spikes
    /// ([`crate::config::Spiking::analog_readout`]; spiking only). `false` (the paper):
    /// it spikes.
    #[serde(default, skip_serializing_if = "is_false")]
    pub(super) analog_readout: bool,
    /// The analog twin's input: `voxel` (the default), the slice's events in
    /// `input_bins` bins per polarity with the bilinear kernel in time; `presence`, the
    /// spiking network's one-pass input (1 where a pixel fired in the bin, else 0;
    /// [`crate::data::grouped_channels`]), to tell what the twin gains from its input
    /// from what it gains from its activation.
    #[serde(default, skip_serializing_if = "is_voxel")]
    pub(super) twin_input: TwinInput,
}

impl TryFrom<NetFile> for NetConfig {
    type Error = Error;
    fn try_from(f: NetFile) -> Result<Self> {
        // Checked whatever the kind, as they were when every network carried them.
        if !(f.v_th > 0.0 && f.tau > 0.0 && f.surrogate_width > 0.0) {
            return refuse(format!(
                "v_th {}, tau {} and surrogate_width {} must be > 0",
                f.v_th, f.tau, f.surrogate_width
            ));
        }
        let neurons = match f.kind {
            Kind::Spiking => Neurons::Spiking(spiking(&f)?),
            Kind::Analog => Neurons::Twin(twin(&f)?),
        };
        let c = NetConfig {
            widths: f.widths,
            kernel: f.kernel,
            height: f.height,
            width: f.width,
            neurons,
            flow_gain: f.flow_gain,
            init_gain: f.init_gain,
            head_decay: f.head_decay,
            input_bins: f.input_bins,
            side_heads: f.side_heads,
            global_context: f.global_context,
            event_gate: f.event_gate,
        };
        c.validate()?;
        Ok(c)
    }
}

fn refuse<T>(m: String) -> Result<T> {
    Err(Error::Config(m))
}

/// The spiking network's neurons; the twin's keys are refused.
fn spiking(f: &NetFile) -> Result<Spiking> {
    if f.twin_activation != TwinActivation::LeakyRelu {
        return refuse(format!(
            "twin_activation {:?} is for the analog twin; the spiking network fires LIF spikes",
            f.twin_activation
        ));
    }
    if f.twin_input != TwinInput::Voxel {
        return refuse(format!(
            "twin_input {:?} is for the analog twin; the spiking network takes spikes",
            f.twin_input
        ));
    }
    if f.count_levels != 1 {
        return refuse(format!(
            "count_levels {} must be 1, or more for the spike-count twin",
            f.count_levels
        ));
    }
    let surrogate = match f.fast_sigmoid_slope {
        Some(slope) => Surrogate::FastSigmoid { slope },
        None => Surrogate::Rectangle {
            width: f.surrogate_width,
        },
    };
    Ok(Spiking {
        lif: Lif {
            v_th: f.v_th,
            tau: f.tau,
            reset: f.reset,
            surrogate,
            max_spikes: f.max_spikes,
        },
        slice_steps: f.slice_steps,
        drain_steps: f.drain_steps,
        learn_threshold: f.learn_threshold,
        carry_intervals: f.carry_intervals,
        analog_readout: f.analog_readout,
    })
}

/// The analog twin's activation; the spiking network's stepping keys are refused.
fn twin(f: &NetFile) -> Result<Twin> {
    if f.drain_steps > 0 {
        return refuse(format!(
            "drain_steps {} is for the spiking network; the analog twin runs one pass",
            f.drain_steps
        ));
    }
    // One step per slice is the twin's own single pass, so a spiking one-pass config
    // overlaid with `kind = "analog"` stays valid; more steps are the spiking network's.
    if let Some(k) = f.slice_steps.filter(|&k| k != 1) {
        return refuse(format!(
            "slice_steps {k} is for the spiking network; the analog twin runs one pass"
        ));
    }
    if f.learn_threshold {
        return refuse(
            "learn_threshold is for a spiking network of one step per slice (slice_steps = 1, no drain steps), not the analog twin".into(),
        );
    }
    if let Some(m) = f.carry_intervals {
        return refuse(format!(
            "carry_intervals {m} is for the spiking network; the analog twin has no membranes to carry"
        ));
    }
    if f.analog_readout {
        return refuse(
            "analog_readout is for the spiking network; the analog twin's layers are all analog"
                .into(),
        );
    }
    let counts = f.twin_activation == TwinActivation::SpikeCount;
    if let (Some(m), false) = (f.max_spikes, counts) {
        return refuse(format!(
            "max_spikes {m} is for the spike-count twin and for signed neurons (reset = \"signed\"), not an analog network with {:?}",
            f.twin_activation
        ));
    }
    if f.count_levels != 1 && !counts {
        return refuse(format!(
            "count_levels {} must be 1, or more for the spike-count twin",
            f.count_levels
        ));
    }
    let activation = match f.twin_activation {
        TwinActivation::LeakyRelu => Activation::LeakyRelu { slope: f.leak },
        TwinActivation::SpikeCount => Activation::SpikeCount {
            v_th: f.v_th,
            max_spikes: f.max_spikes,
            levels: f.count_levels,
        },
        TwinActivation::Sigmoid => Activation::Sigmoid {
            v_th: f.v_th,
            width: f.surrogate_width,
        },
    };
    Ok(Twin {
        activation,
        input: f.twin_input,
    })
}

impl From<NetConfig> for NetFile {
    fn from(c: NetConfig) -> Self {
        let paper = Spiking::paper();
        let mut f = NetFile {
            kind: Kind::Spiking,
            widths: c.widths,
            kernel: c.kernel,
            height: c.height,
            width: c.width,
            v_th: paper.lif.v_th,
            tau: paper.lif.tau,
            reset: paper.lif.reset,
            surrogate_width: 1.0,
            fast_sigmoid_slope: None,
            bin_us: None,
            max_steps: None,
            leak: DEFAULT_LEAK,
            flow_gain: c.flow_gain,
            init_gain: c.init_gain,
            head_decay: c.head_decay,
            input_bins: c.input_bins,
            side_heads: c.side_heads,
            global_context: c.global_context,
            twin_activation: TwinActivation::LeakyRelu,
            drain_steps: 0,
            max_spikes: None,
            count_levels: 1,
            slice_steps: None,
            event_gate: c.event_gate,
            learn_threshold: false,
            carry_intervals: None,
            analog_readout: false,
            twin_input: TwinInput::Voxel,
        };
        match c.neurons {
            Neurons::Spiking(s) => {
                f.v_th = s.lif.v_th;
                f.tau = s.lif.tau;
                f.reset = s.lif.reset;
                match s.lif.surrogate {
                    Surrogate::Rectangle { width } => f.surrogate_width = width,
                    Surrogate::FastSigmoid { slope } => f.fast_sigmoid_slope = Some(slope),
                }
                f.max_spikes = s.lif.max_spikes;
                f.slice_steps = s.slice_steps;
                f.drain_steps = s.drain_steps;
                f.learn_threshold = s.learn_threshold;
                f.carry_intervals = s.carry_intervals;
                f.analog_readout = s.analog_readout;
            }
            Neurons::Twin(t) => {
                f.kind = Kind::Analog;
                f.twin_input = t.input;
                match t.activation {
                    Activation::LeakyRelu { slope } => f.leak = slope,
                    Activation::SpikeCount {
                        v_th,
                        max_spikes,
                        levels,
                    } => {
                        f.twin_activation = TwinActivation::SpikeCount;
                        f.v_th = v_th;
                        f.max_spikes = max_spikes;
                        f.count_levels = levels;
                    }
                    Activation::Sigmoid { v_th, width } => {
                        f.twin_activation = TwinActivation::Sigmoid;
                        f.v_th = v_th;
                        f.surrogate_width = width;
                    }
                }
            }
        }
        f
    }
}

/// The leaky ReLU's negative slope where a config does not say.
pub const DEFAULT_LEAK: f32 = 0.1;

fn one_u32() -> u32 {
    1
}

fn is_one_u32(v: &u32) -> bool {
    *v == 1
}

fn is_zero(v: &usize) -> bool {
    *v == 0
}

fn is_leaky_relu(a: &TwinActivation) -> bool {
    *a == TwinActivation::LeakyRelu
}

fn one() -> usize {
    1
}

fn is_one(v: &usize) -> bool {
    *v == 1
}

fn default_gain() -> f32 {
    2.0
}

fn is_voxel(t: &TwinInput) -> bool {
    *t == TwinInput::Voxel
}

fn is_false(b: &bool) -> bool {
    !*b
}

/// `widths` as exactly four numbers: serde's fixed-size arrays take the first four of a
/// longer list and drop the rest.
fn four_widths<'de, D: serde::Deserializer<'de>>(
    d: D,
) -> std::result::Result<[usize; 4], D::Error> {
    let v = Vec::<usize>::deserialize(d)?;
    <[usize; 4]>::try_from(v.as_slice()).map_err(|_| {
        serde::de::Error::custom(format!(
            "widths: 4 encoder widths (1, 1/2, 1/4, 1/8 resolution), got {}",
            v.len()
        ))
    })
}
