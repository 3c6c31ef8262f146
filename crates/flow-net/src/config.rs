//! The network's configuration and its presets.

use crate::error::{Error, Result};
use lif_core::{Lif, Reset, Surrogate};
use serde::{Deserialize, Serialize};

/// Spiking network or its non-spiking twin of the same structure.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Kind {
    /// The SNN paper's network: LIF neurons, spike-tensor input over 1 ms steps.
    #[default]
    Spiking,
    /// The same layers with leaky-ReLU activations on the slice's event-count image
    /// (one pass): the "CNN with the same network structure" of the energy comparison.
    Analog,
}

/// The analog twin's activation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum TwinActivation {
    /// Leaky ReLU with slope `leak`.
    #[default]
    LeakyRelu,
    /// Spike counts, `floor(max(y, 0) / v_th)` with a straight-through gradient
    /// (`Tape::spike_count`), the spiking layers' `init_gain`, and the spiking input
    /// summed over its steps (each spike wholly in its temporal channel, not spread by
    /// the voxel grid's kernel): what an integrate-and-fire network (`tau = 1`, reset by
    /// subtraction) passes on from a slice, up to the order in which inputs arrive. It
    /// tells whether the threshold's quantisation or the spiking dynamics lose what the
    /// leaky-ReLU twin learns.
    SpikeCount,
    /// The spike's smooth relative: `sigmoid(4 (y - v_th) / a) - sigmoid(-4 v_th / a)`,
    /// `a` the surrogate's width (`surrogate_width`), whose slope at `v_th` is the
    /// rectangle surrogate's height `1 / a` and whose value at rest is 0 (a unit without
    /// input passes nothing on); with the spiking network's `init_gain`. Bounded and thresholded as
    /// a one-pass spike is, but continuous, with its exact gradient: it tells what the
    /// spike's binary forward costs from what its saturating, thresholded shape costs.
    Sigmoid,
}

/// The architecture: four encoder layers at 1, 1/2, 1/4, 1/8 resolution, four decoder
/// layers at 1/8, 1/4, 1/2, 1 (nearest x2 upsampling, concatenated skip, conv), and a 1x1
/// flow head with 2 channels at full resolution that integrates over time (no spikes).
/// No biases anywhere, so empty time steps change nothing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetConfig {
    pub kind: Kind,
    /// Encoder widths at 1, 1/2, 1/4, 1/8; the decoder mirrors them. Exactly four.
    #[serde(deserialize_with = "four_widths")]
    pub widths: [usize; 4],
    /// Kernel size of every conv but the head (odd).
    pub kernel: usize,
    /// Training input size (random crops), multiples of 8.
    pub height: usize,
    pub width: usize,
    /// Neuron threshold, decay and reset (SNN paper eq. 8-9).
    pub v_th: f32,
    pub tau: f32,
    pub reset: Reset,
    /// Width `a` of the rectangle surrogate (eq. 16).
    pub surrogate_width: f32,
    /// Time step of the spike tensor, µs (1 ms in the paper).
    pub bin_us: i64,
    /// Longest slice in steps; longer slices are split.
    pub max_steps: usize,
    /// Negative slope of the analog twin's leaky ReLU.
    pub leak: f32,
    /// A fixed gain on the head's output (pixels per unit of integrated current).
    pub flow_gain: f32,
    /// Factor on the initial weights of the spiking layers (the leaky-ReLU twin keeps 1, the
    /// spike-count and sigmoid twins take it too) (Spike-FlowNet's
    /// `N(0, sqrt(3 / fan_in))` times this). Over 1-ms steps a gain near 1 left the deep
    /// layers silent and without gradient; in the one-pass network (`slice_steps = 1`) a
    /// start at 1, nearly silent, learns from its tenth epoch, where 2, whose random
    /// weights make the decoder fire at 20-25 %, sits near zero flow for 50 epochs
    /// (docs/experiments.md, 2026-12-18, "What the SNN's first 50 epochs wait for").
    #[serde(default = "default_gain")]
    pub init_gain: f32,
    /// A second, leaky group of head neurons: with `Some(d)` the head reads the decoder's
    /// spikes both summed over the slice and through a leaky integrator `u_t = d u_(t-1)
    /// + x_t` (non-spiking, `0 < d < 1`), so its output can weigh late spikes against
    /// early ones — which way a texture moved is in when its events fire, not only in how
    /// many fire. `None` (the paper): the plain integrator alone.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub head_decay: Option<f32>,
    /// Temporal bins of the input, per polarity; 1 (the paper) keeps two channels.
    /// Analog twin: the slice's events per polarity in this many bins (a voxel grid per
    /// polarity, thesis section 2.4.1, with the bilinear kernel in time) instead of the
    /// count image. Spiking: the spikes stay binary and in their 1 ms steps, but a spike in
    /// the `b`-th part of its slice enters channel `polarity * bins + b`, so `enc0` has
    /// its own weights for early and late events and the rate-coded layers can carry the
    /// slice's timing to the head (see `data::temporal_channels`).
    #[serde(default = "one", skip_serializing_if = "is_one", alias = "analog_bins")]
    pub input_bins: usize,
    /// Training-only side heads (after EV-FlowNet's and Spike-FlowNet's multi-scale flow
    /// predictions, which also feed the next decoder layer; these feed only the loss):
    /// with `Some(w)`, 1x1 flow heads on `dec0`, `dec1` and `dec2` (1/8, 1/4, 1/2
    /// resolution, their spikes summed over the slice), each upsampled
    /// bilinearly to full resolution and scored by the same loss as the main head, with
    /// weight `w` each. They give the deep layers a short gradient path that does not
    /// cross three more spiking layers; inference reads only the main head. `None` (the
    /// paper): no side heads.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub side_heads: Option<f32>,
    /// Ours: every decoder layer also reads a global context, the mean over the image of
    /// each of `enc3`'s channels (its spikes' rate), through a 1x1 weight of its own
    /// (`<layer>.context.weight`, zero at the start): a current the same at every pixel.
    /// The encoder-decoder's receptive field (47 px) covers a third of a 128-px frame,
    /// where the camera's motion, which sets most of the flow, is in the whole image.
    /// `false` (the paper): none.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub global_context: bool,
    /// The analog twin's activation (the spiking network refuses any but the default).
    #[serde(default, skip_serializing_if = "is_leaky_relu")]
    pub twin_activation: TwinActivation,
    /// Empty steps the spiking network runs after each slice before the head's integral
    /// is read (spiking only; 0, the paper: none). A neuron fires at most once per step,
    /// so charge that arrives late, or in bursts above twice the threshold, is still in
    /// its membrane when the slice ends; these steps let it fire and reach the head.
    /// They are the remedy of ANN-to-SNN conversion for the spikes a converted
    /// spike-count twin would pass on but its integrate-and-fire neurons have not fired
    /// yet. Steps run, and the activity per step, include them.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub drain_steps: usize,
    /// The most spikes a neuron passes on per slice: the spike-count twin's activation
    /// becomes `min(floor(max(y, 0) / v_th), max_spikes)` (no gradient at the cap), and
    /// its signed-neuron conversion keeps the cap (`lif_core::Lif::max_spikes`), so the
    /// twin learns within the spikes the SNN can fire: one per step, so with a cap at
    /// most `drain_steps` a neuron has the steps to fire what it holds when the slice
    /// ends (what reaches it late in the drain steps may still be left). `None` (the
    /// default): no cap. Only for the
    /// spike-count twin and for spiking networks with `reset = "signed"`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_spikes: Option<u32>,
    /// Spikes per unit of the spike-count twin's activation (1, the default: one per
    /// `v_th`): with `L` the activation is `min(floor(L max(y, 0) / v_th), max_spikes) /
    /// L`, the quantised ReLU of ANN-to-SNN conversion with `L` levels per threshold (Bu
    /// et al. 2022, without their shift: signed neurons count exactly by the floor), so
    /// that pre-activations below `v_th` still pass on what they hold. Its conversion
    /// takes `L` times `enc0`'s weights and `1 / L` times the head's, the rest unchanged:
    /// each neuron, at the same threshold, then fires the twin's `L max(y, 0) / v_th`
    /// spikes (floored, capped). Only for the spike-count twin.
    #[serde(default = "one_u32", skip_serializing_if = "is_one_u32")]
    pub count_levels: u32,
    /// Network time steps per slice (spiking only). `None` (the paper): one per `bin_us`
    /// step of the spike tensor. `Some(k)`: the slice's steps are grouped into `k` equal
    /// parts ([`crate::data::step_bin`]), each one step of the network, whose input holds
    /// per temporal channel whether the pixel fired in it (binary; [`crate::data::grouped_channels`]).
    /// With `k = 1` and `input_bins = B` the network sees a whole slice at once, the
    /// timing of its events in the `B` channels per polarity, and each neuron fires at
    /// most once per slice: the one-pass spiking network that learns to read motion in
    /// `experiments/snn-diagnosis` (docs/experiments.md, 2026-12-18). Not in the paper.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slice_steps: Option<usize>,
    /// Flow drawn toward zero where the slice has few events ([`EventGate`]; not in the
    /// paper). `None` (the paper): the head's flow as it is.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub event_gate: Option<EventGate>,
    /// A learnable threshold per channel of every spiking layer (`<layer>.threshold`,
    /// starting at `v_th`, kept at or above [`MIN_THRESHOLD`] times `v_th` so that a
    /// neuron without input never fires), as tudelft/event_flow's LIF layers learn
    /// theirs. One network step per slice only (`slice_steps = 1`, no drain steps):
    /// each neuron then fires once at most, from rest, so the threshold is the one
    /// parameter the layer's weights cannot set (with binary input, no bias). `false`
    /// (the paper): `v_th` everywhere.
    #[serde(default, skip_serializing_if = "is_false")]
    pub learn_threshold: bool,
    /// The analog twin's input: `voxel` (the default), the slice's events in
    /// `input_bins` bins per polarity with the bilinear kernel in time; `presence`, the
    /// spiking network's one-pass input (1 where a pixel fired in the bin, else 0;
    /// [`crate::data::grouped_channels`]), to tell what the twin gains from its input
    /// from what it gains from its activation.
    #[serde(default, skip_serializing_if = "is_voxel")]
    pub twin_input: TwinInput,
}

/// The lowest learnt threshold, as a share of `v_th` (`NetConfig::learn_threshold`).
pub const MIN_THRESHOLD: f32 = 0.05;

/// The analog twin's input (`NetConfig::twin_input`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum TwinInput {
    #[default]
    Voxel,
    Presence,
}

fn is_voxel(t: &TwinInput) -> bool {
    *t == TwinInput::Voxel
}

fn is_false(b: &bool) -> bool {
    !*b
}

/// What the network's neurons are: the one reading of `kind`, `twin_activation`, the LIF
/// fields, `max_spikes` and `count_levels` that both engines act on
/// ([`NetConfig::neuron`]), so that a new kind of neuron is one variant here and its op
/// in each engine.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Neuron {
    /// LIF neurons (SNN paper eq. 8-9) with their threshold, decay, reset (signed
    /// neurons with their cap included) and surrogate (eq. 16).
    Lif(Lif),
    /// The analog twin's leaky ReLU with this negative slope.
    LeakyRelu { slope: f32 },
    /// The spike-count twin: `min(floor(levels max(y, 0) / v_th), max_spikes) / levels`
    /// with a straight-through gradient.
    SpikeCount {
        v_th: f32,
        max_spikes: Option<u32>,
        levels: u32,
    },
    /// `sigmoid(4 (y - v_th) / width) - sigmoid(-4 v_th / width)`
    /// ([`TwinActivation::Sigmoid`]).
    Sigmoid { v_th: f32, width: f32 },
}

impl Neuron {
    /// Whether the neurons fire spikes over time steps (the event-driven engine runs
    /// only these).
    pub fn spikes(&self) -> bool {
        matches!(self, Neuron::Lif(_))
    }
}

/// The network's flow at a pixel times `min(1, n / events)`, `n` the pixels with an event
/// in the slice within the `(2 radius + 1)^2` window around it (clipped at the border).
/// Where events are dense it passes the flow whole; where they are few or absent, the
/// flow the decoder spreads there (which no event supports) falls to zero flow, the
/// estimate of a still scene. It is a fixed function of the input, applied after the
/// head on both engines and in training (a constant factor, so the gradient is scaled
/// by it). Not in the paper.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EventGate {
    /// Half-width of the window, in pixels.
    pub radius: usize,
    /// Event pixels in the window from which the flow passes whole (> 0).
    pub events: f32,
}

impl EventGate {
    /// `RADIUS:EVENTS` (e.g. `4:15`), or `none` for no gate; the count must be finite
    /// and > 0.
    pub fn parse(s: &str) -> Result<Option<Self>> {
        if s == "none" {
            return Ok(None);
        }
        let bad = || {
            Error::Config(format!(
                "an event gate is RADIUS:EVENTS (e.g. 4:15) or none, got {s:?}"
            ))
        };
        let (r, k) = s.split_once(':').ok_or_else(bad)?;
        let gate = EventGate {
            radius: r.parse().map_err(|_| bad())?,
            events: k.parse().map_err(|_| bad())?,
        };
        gate.check()?;
        Ok(Some(gate))
    }

    /// Refuses a count that is not finite and > 0.
    pub fn check(&self) -> Result<()> {
        if self.events > 0.0 && self.events.is_finite() {
            Ok(())
        } else {
            Err(Error::Config(format!(
                "event gate {}:{}: RADIUS:EVENTS needs EVENTS finite and > 0",
                self.radius, self.events
            )))
        }
    }

    /// The factor per pixel (row-major `h x w`) for the pixels `fired` (row-major, with
    /// at least one event in the slice).
    pub fn factors(&self, fired: &[bool], h: usize, w: usize) -> Vec<f32> {
        // Integral image of the fired pixels, (h + 1) x (w + 1).
        let stride = w + 1;
        let mut sum = vec![0u32; (h + 1) * stride];
        for y in 0..h {
            let mut row = 0u32;
            for x in 0..w {
                row += u32::from(fired.get(y * w + x).copied().unwrap_or(false));
                sum[(y + 1) * stride + x + 1] = sum[y * stride + x + 1] + row;
            }
        }
        let r = self.radius;
        let mut out = Vec::with_capacity(h * w);
        for y in 0..h {
            let (y0, y1) = (y.saturating_sub(r), (y + r + 1).min(h));
            for x in 0..w {
                let (x0, x1) = (x.saturating_sub(r), (x + r + 1).min(w));
                let n = sum[y1 * stride + x1] + sum[y0 * stride + x0]
                    - sum[y0 * stride + x1]
                    - sum[y1 * stride + x0];
                out.push((n as f32 / self.events).min(1.0));
            }
        }
        out
    }
}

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

impl NetConfig {
    /// The paper-scale network at 256 x 256 (dense cost 6.99 x 10^9 MACs per step,
    /// next to the paper's 7.89 x 10^9).
    pub fn paper() -> Self {
        NetConfig {
            kind: Kind::Spiking,
            widths: [32, 64, 128, 256],
            kernel: 3,
            height: 256,
            width: 256,
            v_th: 0.75,
            tau: 0.5,
            reset: Reset::Paper,
            surrogate_width: 1.0,
            bin_us: 1000,
            max_steps: 40,
            leak: 0.1,
            flow_gain: 1.0,
            init_gain: 2.0,
            head_decay: None,
            input_bins: 1,
            side_heads: None,
            global_context: false,
            twin_activation: TwinActivation::LeakyRelu,
            drain_steps: 0,
            max_spikes: None,
            count_levels: 1,
            slice_steps: None,
            event_gate: None,
            learn_threshold: false,
            twin_input: TwinInput::Voxel,
        }
    }
    /// A narrow network on 64 x 64 crops that trains in minutes on 2 cores.
    pub fn small() -> Self {
        NetConfig {
            widths: [8, 16, 32, 32],
            height: 64,
            width: 64,
            ..NetConfig::paper()
        }
    }
    /// A preset by name: `paper` or `small`.
    pub fn preset(name: &str) -> Result<Self> {
        match name {
            "paper" => Ok(NetConfig::paper()),
            "small" => Ok(NetConfig::small()),
            other => Err(Error::Config(format!(
                "unknown preset `{other}` (known: paper, small)"
            ))),
        }
    }
    /// Channels of the network's input: ON/OFF spikes or counts in `input_bins`
    /// temporal bins each.
    pub fn input_channels(&self) -> usize {
        2 * self.input_bins
    }
    /// The analog twin with spike counts for activations (`TwinActivation::SpikeCount`),
    /// which `FlowNet::to_integrate_and_fire` converts.
    pub fn is_spike_count_twin(&self) -> bool {
        self.kind == Kind::Analog && self.twin_activation == TwinActivation::SpikeCount
    }
    /// Whether the event-driven engine runs this network: any spiking one (signed
    /// neurons included), not the analog twin.
    pub fn runs_event_driven(&self) -> bool {
        self.kind == Kind::Spiking
    }
    /// Integrator groups the head reads: the plain sum, and the leaky one with
    /// `head_decay`.
    pub fn head_groups(&self) -> usize {
        1 + usize::from(self.head_decay.is_some())
    }
    /// The network's time steps for a slice of `steps` spike-tensor steps (see
    /// [`NetConfig::slice_steps`]; the analog twin runs one pass).
    pub fn network_steps(&self, steps: usize) -> usize {
        match (self.kind, self.slice_steps) {
            (Kind::Analog, _) => 1,
            (Kind::Spiking, Some(k)) => k,
            (Kind::Spiking, None) => steps,
        }
    }
    /// The neurons of every hidden layer (checked by [`NetConfig::validate`]).
    pub fn neuron(&self) -> Neuron {
        match (self.kind, self.twin_activation) {
            (Kind::Spiking, _) => Neuron::Lif(self.lif()),
            (Kind::Analog, TwinActivation::LeakyRelu) => Neuron::LeakyRelu { slope: self.leak },
            (Kind::Analog, TwinActivation::SpikeCount) => Neuron::SpikeCount {
                v_th: self.v_th,
                max_spikes: self.max_spikes,
                levels: self.count_levels,
            },
            (Kind::Analog, TwinActivation::Sigmoid) => Neuron::Sigmoid {
                v_th: self.v_th,
                width: self.surrogate_width,
            },
        }
    }
    pub fn lif(&self) -> Lif {
        Lif {
            v_th: self.v_th,
            tau: self.tau,
            reset: self.reset,
            surrogate: Surrogate::Rectangle {
                width: self.surrogate_width,
            },
            max_spikes: self.max_spikes,
        }
    }
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Config(m));
        if self.widths.contains(&0) {
            return bad(format!("widths {:?} must be > 0", self.widths));
        }
        if self.kernel == 0 || self.kernel.is_multiple_of(2) {
            return bad(format!("kernel {} must be odd", self.kernel));
        }
        if self.height == 0
            || self.width == 0
            || !self.height.is_multiple_of(8)
            || !self.width.is_multiple_of(8)
        {
            return bad(format!(
                "input {}x{} must be non-empty multiples of 8",
                self.height, self.width
            ));
        }
        if self.input_bins == 0 {
            return bad("input_bins must be > 0".into());
        }
        if self.bin_us <= 0 || self.max_steps == 0 {
            return bad("bin_us and max_steps must be > 0".into());
        }
        if !(self.v_th > 0.0 && self.tau > 0.0 && self.surrogate_width > 0.0) {
            return bad("v_th, tau and surrogate_width must be > 0".into());
        }
        if let Some(d) = self.head_decay
            && !(d > 0.0 && d < 1.0)
        {
            return bad(format!("head_decay {d} must be in (0, 1)"));
        }
        if let Some(w) = self.side_heads
            && !(w >= 0.0 && w.is_finite())
        {
            return bad(format!("side_heads weight {w} must be finite and >= 0"));
        }
        if self.kind == Kind::Analog && self.drain_steps > 0 {
            return bad(format!(
                "drain_steps {} is for the spiking network; the analog twin runs one pass",
                self.drain_steps
            ));
        }
        if let Some(m) = self.max_spikes {
            if m == 0 {
                return bad("max_spikes must be > 0".into());
            }
            let signed = self.kind == Kind::Spiking && self.reset == Reset::Signed;
            if !(signed || self.is_spike_count_twin()) {
                return bad(format!(
                    "max_spikes {m} is for the spike-count twin and for signed neurons (reset = \"signed\"), not a {:?} network with {:?} and {:?}",
                    self.kind, self.reset, self.twin_activation
                ));
            }
        }
        if self.count_levels == 0 || (self.count_levels > 1 && !self.is_spike_count_twin()) {
            return bad(format!(
                "count_levels {} must be 1, or more for the spike-count twin",
                self.count_levels
            ));
        }
        if let Some(g) = self.event_gate {
            g.check()?;
        }
        match (self.kind, self.slice_steps) {
            (_, Some(0)) => return bad("slice_steps must be > 0".into()),
            (Kind::Analog, Some(k)) => {
                return bad(format!(
                    "slice_steps {k} is for the spiking network; the analog twin runs one pass"
                ));
            }
            _ => {}
        }
        if self.learn_threshold
            && !(self.kind == Kind::Spiking && self.slice_steps == Some(1) && self.drain_steps == 0)
        {
            return bad(format!(
                "learn_threshold is for a spiking network of one step per slice (slice_steps = 1, no drain steps), not a {:?} network with slice_steps {:?} and {} drain steps",
                self.kind, self.slice_steps, self.drain_steps
            ));
        }
        if self.twin_input != TwinInput::Voxel && self.kind != Kind::Analog {
            return bad(format!(
                "twin_input {:?} is for the analog twin; the spiking network takes spikes",
                self.twin_input
            ));
        }
        if self.kind == Kind::Spiking && self.twin_activation != TwinActivation::LeakyRelu {
            return bad(format!(
                "twin_activation {:?} is for the analog twin; the spiking network fires LIF spikes",
                self.twin_activation
            ));
        }
        Ok(())
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_are_valid_and_bad_configs_are_refused() {
        NetConfig::paper().validate().unwrap();
        NetConfig::small().validate().unwrap();
        // One reading of the neuron flags.
        let mut twin = NetConfig::small();
        assert_eq!(twin.neuron(), Neuron::Lif(twin.lif()));
        assert!(twin.neuron().spikes());
        twin.kind = Kind::Analog;
        assert_eq!(twin.neuron(), Neuron::LeakyRelu { slope: twin.leak });
        twin.twin_activation = TwinActivation::SpikeCount;
        twin.count_levels = 4;
        assert_eq!(
            twin.neuron(),
            Neuron::SpikeCount {
                v_th: twin.v_th,
                max_spikes: None,
                levels: 4
            }
        );
        assert!(!twin.neuron().spikes());
        assert!(NetConfig::preset("huge").is_err());
        let mut c = NetConfig::small();
        c.height = 60;
        assert!(c.validate().is_err());
        c = NetConfig::small();
        c.kernel = 2;
        assert!(c.validate().is_err());
        c = NetConfig::small();
        for bad in [0.0, 1.0, f32::NAN] {
            c.head_decay = Some(bad);
            assert!(c.validate().is_err(), "head_decay {bad}");
        }
        c.head_decay = Some(0.9);
        c.input_bins = 0;
        assert!(c.validate().is_err());
        c.input_bins = 3;
        c.validate().unwrap();
        c.slice_steps = Some(0);
        assert!(c.validate().is_err());
        c.slice_steps = Some(1);
        c.validate().unwrap();
        assert_eq!(c.network_steps(33), 1);
        c.kind = Kind::Analog;
        assert!(c.validate().is_err(), "slice_steps on the analog twin");
        c.kind = Kind::Spiking;
        c.slice_steps = None;
        assert_eq!(c.network_steps(33), 33);
        for bad in [-1.0, f32::NAN, f32::INFINITY] {
            c.side_heads = Some(bad);
            assert!(c.validate().is_err(), "side_heads {bad}");
        }
        c.side_heads = Some(0.5);
        c.validate().unwrap();
        let back: NetConfig = toml::from_str(&toml::to_string(&c).unwrap()).unwrap();
        assert_eq!(back, c);
        // Configs written before the SNN had temporal channels name the field
        // `analog_bins`.
        let old = toml::to_string(&c)
            .unwrap()
            .replace("input_bins", "analog_bins");
        assert!(old.contains("analog_bins = 3"));
        assert_eq!(toml::from_str::<NetConfig>(&old).unwrap(), c);
        let text = toml::to_string(&NetConfig::small()).unwrap();
        let back: NetConfig = toml::from_str(&text).unwrap();
        assert_eq!(back, NetConfig::small());
        // An event gate round-trips, and a config without one has none.
        assert!(!text.contains("event_gate"));
        c.event_gate = Some(EventGate {
            radius: 4,
            events: 15.0,
        });
        let back: NetConfig = toml::from_str(&toml::to_string(&c).unwrap()).unwrap();
        assert_eq!(back, c);
        assert_eq!(EventGate::parse("4:15").unwrap(), c.event_gate);
        assert_eq!(EventGate::parse("none").unwrap(), None);
        for bad in ["4", "4:0", "4:-1", "4:inf", "x:3", "4:15:2"] {
            assert!(EventGate::parse(bad).is_err(), "{bad}");
        }
        // A spike cap: for the spike-count twin and signed neurons, positive, and kept
        // by the neurons.
        c = NetConfig::small();
        c.max_spikes = Some(34);
        assert!(c.validate().unwrap_err().to_string().contains("max_spikes"));
        c.reset = Reset::Signed;
        c.validate().unwrap();
        assert_eq!(c.lif().max_spikes, Some(34));
        let back: NetConfig = toml::from_str(&toml::to_string(&c).unwrap()).unwrap();
        assert_eq!(back, c);
        c.max_spikes = Some(0);
        assert!(c.validate().is_err());
        c = NetConfig::small();
        c.kind = Kind::Analog;
        c.max_spikes = Some(34);
        assert!(
            c.validate().is_err(),
            "a leaky-ReLU twin has no spikes to cap"
        );
        c.twin_activation = TwinActivation::SpikeCount;
        c.validate().unwrap();
        c.count_levels = 4;
        c.validate().unwrap();
        let back: NetConfig = toml::from_str(&toml::to_string(&c).unwrap()).unwrap();
        assert_eq!(back, c);
        c.count_levels = 0;
        assert!(c.validate().is_err());
        c = NetConfig::small();
        c.count_levels = 2;
        assert!(c.validate().is_err(), "levels on a spiking network");
    }
}
