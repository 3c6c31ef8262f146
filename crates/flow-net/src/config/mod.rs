//! The network's configuration and its presets: a typed description ([`NetConfig`],
//! its neurons a [`Neurons`]) that both engines interpret, read from and written to the
//! flat `[net]` table of configs and checkpoints ([`file`]).

mod file;

pub use file::DEFAULT_LEAK;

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
/// The lowest learnt threshold, as a share of `v_th` (`Spiking::learn_threshold`).
pub const MIN_THRESHOLD: f32 = 0.05;

/// The analog twin's input (`Twin::input`; `[net] twin_input`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum TwinInput {
    #[default]
    Voxel,
    Presence,
}

/// The hidden layers' neurons and how the network steps through a slice: the spiking
/// network's LIF neurons, or the non-spiking twin's activation. Each combination the
/// flat `[net]` keys could write but no engine runs has no value here.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Neurons {
    Spiking(Spiking),
    Twin(Twin),
}

/// The spiking network's neurons (SNN paper eq. 8-9, surrogate eq. 16) and its stepping.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spiking {
    /// Threshold, decay, reset (signed neurons with their cap) and surrogate.
    pub lif: Lif,
    /// Network time steps per slice; `None` (the paper): one per spike-tensor step
    /// (`[net] slice_steps`).
    pub slice_steps: Option<usize>,
    /// Empty steps after each slice before the head is read (`[net] drain_steps`).
    pub drain_steps: usize,
    /// A learnt threshold per channel (`[net] learn_threshold`; one step per slice).
    pub learn_threshold: bool,
    /// Membranes carried from each slice into the next (`[net] carry_intervals`, after
    /// tudelft/event_flow's stateful LIF layers): `Some(m)`, and training starts each
    /// sample from the state the `m` frame intervals before it leave (run without
    /// gradient from rest: truncated BPTT), as does evaluation at a frame whose
    /// predecessors it did not run; inference otherwise carries the state over the
    /// whole stream. Needs `slice_steps`. `None` (the paper): every slice starts from
    /// rest.
    pub carry_intervals: Option<usize>,
    /// The head's source layer (`dec3`) does not spike (`[net] analog_readout`, ours):
    /// the head reads its input current summed over the slice, so a flow of any size is
    /// one unit's value, where a spiking `dec3` gives the head one bit per neuron per
    /// step. Every other layer spikes; the head's 1x1 conv and `dec3`'s conv are two
    /// linear maps, one k x k conv of `dec3`'s input spikes, which the event-driven
    /// engine runs (and the energy analysis counts). `false` (the paper): `dec3` spikes.
    pub analog_readout: bool,
}

/// The non-spiking twin: the same layers with an activation, in one pass.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Twin {
    pub activation: Activation,
    pub input: TwinInput,
}

/// The twin's activation ([`TwinActivation`] with its parameters).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Activation {
    /// Leaky ReLU with this negative slope (`[net] leak`).
    LeakyRelu { slope: f32 },
    /// `min(floor(levels max(y, 0) / v_th), max_spikes) / levels` with a straight-through
    /// gradient.
    SpikeCount {
        v_th: f32,
        max_spikes: Option<u32>,
        levels: u32,
    },
    /// `sigmoid(4 (y - v_th) / width) - sigmoid(-4 v_th / width)`.
    Sigmoid { v_th: f32, width: f32 },
}

impl Neurons {
    /// Whether the neurons fire spikes over time steps (the event-driven engine runs
    /// only these).
    pub fn spikes(&self) -> bool {
        matches!(self, Neurons::Spiking(_))
    }
    /// The kind of network these neurons make.
    pub fn kind(&self) -> Kind {
        match self {
            Neurons::Spiking(_) => Kind::Spiking,
            Neurons::Twin(_) => Kind::Analog,
        }
    }
}

/// The architecture: four encoder layers at 1, 1/2, 1/4, 1/8 resolution, four decoder
/// layers at 1/8, 1/4, 1/2, 1 (nearest x2 upsampling, concatenated skip, conv), and a 1x1
/// flow head with 2 channels at full resolution that integrates over time (no spikes).
/// No biases anywhere, so empty time steps change nothing. Read from and written to the
/// flat `[net]` table, whose keys `config/file.rs` (`NetFile`) documents.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "file::NetFile", into = "file::NetFile")]
pub struct NetConfig {
    /// Encoder widths at 1, 1/2, 1/4, 1/8; the decoder mirrors them.
    pub widths: [usize; 4],
    /// Kernel size of every conv but the head (odd).
    pub kernel: usize,
    /// Training input size (random crops), multiples of 8.
    pub height: usize,
    pub width: usize,
    pub neurons: Neurons,
    /// A fixed gain on the head's output (pixels per unit of integrated current).
    pub flow_gain: f32,
    /// Factor on the initial weights of the spiking layers (`[net] init_gain`).
    pub init_gain: f32,
    /// A second, leaky group of head neurons (`[net] head_decay`).
    pub head_decay: Option<f32>,
    /// Temporal bins of the input, per polarity (`[net] input_bins`).
    pub input_bins: usize,
    /// Training-only side heads' loss weight (`[net] side_heads`).
    pub side_heads: Option<f32>,
    /// Decoder layers read `enc3`'s mean rates (`[net] global_context`, ours).
    pub global_context: bool,
    /// Flow drawn toward zero where the slice has few events.
    pub event_gate: Option<EventGate>,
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
impl NetConfig {
    /// The paper-scale network at 256 x 256 (dense cost 6.99 x 10^9 MACs per step,
    /// next to the paper's 7.89 x 10^9).
    pub fn paper() -> Self {
        NetConfig {
            widths: [32, 64, 128, 256],
            kernel: 3,
            height: 256,
            width: 256,
            neurons: Neurons::Spiking(Spiking::paper()),
            flow_gain: 1.0,
            init_gain: 2.0,
            head_decay: None,
            input_bins: 1,
            side_heads: None,
            global_context: false,
            event_gate: None,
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
    /// The same network with the leaky-ReLU twin's neurons (slope [`DEFAULT_LEAK`], voxel
    /// input).
    pub fn leaky_relu_twin(self) -> Self {
        self.with_twin(Activation::LeakyRelu {
            slope: DEFAULT_LEAK,
        })
    }
    /// The same network with the twin's `activation` (voxel input).
    pub fn with_twin(self, activation: Activation) -> Self {
        NetConfig {
            neurons: Neurons::Twin(Twin {
                activation,
                input: TwinInput::Voxel,
            }),
            ..self
        }
    }
    /// The same layers as a network of `kind`: a twin becomes the paper's spiking
    /// network (the `paper` preset's neurons), a spiking network the leaky-ReLU twin;
    /// a network already of `kind` is kept as it is.
    pub fn with_kind(self, kind: Kind) -> Self {
        match (kind, self.neurons) {
            (Kind::Spiking, Neurons::Twin(_)) => NetConfig {
                neurons: Neurons::Spiking(Spiking::paper()),
                ..self
            },
            (Kind::Analog, Neurons::Spiking(_)) => self.leaky_relu_twin(),
            _ => self,
        }
    }
    /// Spiking network or twin.
    pub fn kind(&self) -> Kind {
        self.neurons.kind()
    }
    /// The spiking network's neurons and stepping, or `None` for the twin.
    pub fn spiking(&self) -> Option<&Spiking> {
        match &self.neurons {
            Neurons::Spiking(s) => Some(s),
            Neurons::Twin(_) => None,
        }
    }
    /// The spiking network's neurons and stepping to edit; `None` for the twin.
    pub fn spiking_mut(&mut self) -> Option<&mut Spiking> {
        match &mut self.neurons {
            Neurons::Spiking(s) => Some(s),
            Neurons::Twin(_) => None,
        }
    }
    /// Empty steps after each slice (0 for the twin).
    pub fn drain_steps(&self) -> usize {
        self.spiking().map_or(0, |s| s.drain_steps)
    }
    /// Whether the spiking layers learn a threshold per channel.
    pub fn learns_thresholds(&self) -> bool {
        self.spiking().is_some_and(|s| s.learn_threshold)
    }
    /// Channels of the network's input: ON/OFF spikes or counts in `input_bins`
    /// temporal bins each.
    pub fn input_channels(&self) -> usize {
        2 * self.input_bins
    }
    /// The analog twin with spike counts for activations (`TwinActivation::SpikeCount`),
    /// which `FlowNet::to_integrate_and_fire` converts.
    pub fn is_spike_count_twin(&self) -> bool {
        matches!(
            self.neurons,
            Neurons::Twin(Twin {
                activation: Activation::SpikeCount { .. },
                ..
            })
        )
    }
    /// `Spiking::carry_intervals`: `Some(m)` for a spiking network that carries its
    /// membranes from slice to slice.
    pub fn carry_intervals(&self) -> Option<usize> {
        self.spiking().and_then(|s| s.carry_intervals)
    }
    /// `Spiking::analog_readout`: the head's source layer passes its current on.
    pub fn analog_readout(&self) -> bool {
        self.spiking().is_some_and(|s| s.analog_readout)
    }
    /// Whether the event-driven engine runs this network: any spiking one (signed
    /// neurons included), not the analog twin.
    pub fn runs_event_driven(&self) -> bool {
        self.neurons.spikes()
    }
    /// Integrator groups the head reads: the plain sum, and the leaky one with
    /// `head_decay`.
    pub fn head_groups(&self) -> usize {
        1 + usize::from(self.head_decay.is_some())
    }
    /// The network's time steps for a slice of `steps` spike-tensor steps (see
    /// [`Spiking::slice_steps`]; the analog twin runs one pass).
    pub fn network_steps(&self, steps: usize) -> usize {
        match &self.neurons {
            Neurons::Spiking(s) => s.slice_steps.unwrap_or(steps),
            Neurons::Twin(_) => 1,
        }
    }
    /// What the typed form cannot refuse by its shape: sizes, positive parameters, and
    /// the learnt threshold's and spike cap's conditions.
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
        if let Some(g) = self.event_gate {
            g.check()?;
        }
        if self.analog_readout() && self.global_context {
            return Err(Error::Config(
                "analog_readout is refused with global_context: inference folds the readout into the head, without the context's current".into(),
            ));
        }
        match self.neurons {
            Neurons::Spiking(s) => s.validate(),
            Neurons::Twin(t) => t.activation.validate(),
        }
    }
}

impl Spiking {
    /// The SNN paper's neurons (eq. 8-9: V_th 0.75, τ 0.5, its reset, the rectangle
    /// surrogate of width 1) stepped once per spike-tensor step.
    pub fn paper() -> Self {
        Spiking {
            lif: Lif {
                v_th: 0.75,
                tau: 0.5,
                reset: Reset::Paper,
                surrogate: Surrogate::Rectangle { width: 1.0 },
                max_spikes: None,
            },
            slice_steps: None,
            drain_steps: 0,
            learn_threshold: false,
            carry_intervals: None,
            analog_readout: false,
        }
    }
    fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Config(m));
        let Lif {
            v_th,
            tau,
            reset,
            surrogate,
            max_spikes,
        } = self.lif;
        let surrogate_ok = match surrogate {
            Surrogate::Rectangle { width } => width > 0.0,
            Surrogate::FastSigmoid { slope } => slope > 0.0,
        };
        if !(v_th > 0.0 && tau > 0.0 && surrogate_ok) {
            return bad(format!(
                "v_th {v_th}, tau {tau} and the surrogate's width or slope ({surrogate:?}) must be > 0"
            ));
        }
        match max_spikes {
            Some(0) => return bad("max_spikes must be > 0".into()),
            Some(m) if reset != Reset::Signed => {
                return bad(format!(
                    "max_spikes {m} is for the spike-count twin and for signed neurons (reset = \"signed\"), not a spiking network with {reset:?}"
                ));
            }
            _ => {}
        }
        if self.slice_steps == Some(0) {
            return bad("slice_steps must be > 0".into());
        }
        if self.learn_threshold && !(self.slice_steps == Some(1) && self.drain_steps == 0) {
            return bad(format!(
                "learn_threshold is for a spiking network of one step per slice (slice_steps = 1, no drain steps), not one with slice_steps {:?} and {} drain steps",
                self.slice_steps, self.drain_steps
            ));
        }
        if self.analog_readout && (self.carry_intervals.is_some() || self.learn_threshold) {
            return bad(format!(
                "analog_readout is refused with carry_intervals ({:?}) and learn_threshold ({}): its layer has no membrane to carry and no threshold to learn",
                self.carry_intervals, self.learn_threshold
            ));
        }
        if let Some(m) = self.carry_intervals {
            if m == 0 {
                return bad(
                    "carry_intervals must be > 0 (leave it out to start every slice from rest)"
                        .into(),
                );
            }
            if self.slice_steps.is_none() {
                return bad(format!(
                    "carry_intervals {m} needs slice_steps (a fixed number of network steps per slice): batched training pads a shorter slice with empty steps, which would leak the state it carries"
                ));
            }
            if reset == Reset::Signed || self.learn_threshold {
                return bad(format!(
                    "carry_intervals {m} needs neurons whose state is their membrane alone: not signed neurons (their spikes depend on their count since rest) nor learnt thresholds (set for one step from rest)"
                ));
            }
        }
        Ok(())
    }
}

impl Activation {
    fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Config(m));
        match *self {
            Activation::LeakyRelu { slope } if !slope.is_finite() => {
                bad(format!("leak {slope} must be finite"))
            }
            Activation::SpikeCount {
                v_th,
                max_spikes,
                levels,
            } => {
                if v_th.is_nan() || v_th <= 0.0 {
                    return bad(format!("v_th {v_th} must be > 0"));
                }
                if max_spikes == Some(0) {
                    return bad("max_spikes must be > 0".into());
                }
                if levels == 0 {
                    return bad("count_levels 0 must be 1, or more for the spike-count twin".into());
                }
                Ok(())
            }
            Activation::Sigmoid { v_th, width } if !(v_th > 0.0 && width > 0.0) => bad(format!(
                "v_th {v_th} and surrogate_width {width} must be > 0"
            )),
            _ => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parsed(c: &NetConfig, edit: impl Fn(&mut toml::Table)) -> Result<NetConfig> {
        let mut t: toml::Table = toml::from_str(&toml::to_string(c).unwrap()).unwrap();
        edit(&mut t);
        toml::from_str::<NetConfig>(&toml::to_string(&t).unwrap())
            .map_err(|e| Error::Config(e.to_string()))
    }

    fn set(key: &'static str, v: impl Into<toml::Value> + Clone) -> impl Fn(&mut toml::Table) {
        move |t| {
            t.insert(key.into(), v.clone().into());
        }
    }

    #[test]
    fn presets_are_valid_and_bad_sizes_are_refused() {
        NetConfig::paper().validate().unwrap();
        NetConfig::small().validate().unwrap();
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
        for bad in [-1.0, f32::NAN, f32::INFINITY] {
            c.side_heads = Some(bad);
            assert!(c.validate().is_err(), "side_heads {bad}");
        }
        c.side_heads = Some(0.5);
        c.validate().unwrap();
        // A config that fails validation does not parse either.
        assert!(parsed(&c, set("kernel", 4)).is_err());
    }

    #[test]
    fn every_kind_of_neuron_round_trips_through_the_flat_table() {
        let small = NetConfig::small();
        let mut signed = small.clone();
        let s = signed.spiking_mut().unwrap();
        s.lif.reset = Reset::Signed;
        s.lif.max_spikes = Some(34);
        s.drain_steps = 34;
        let mut one_pass = small.clone();
        let s = one_pass.spiking_mut().unwrap();
        s.slice_steps = Some(1);
        s.learn_threshold = true;
        s.lif.surrogate = Surrogate::FastSigmoid { slope: 5.0 };
        one_pass.event_gate = Some(EventGate {
            radius: 4,
            events: 15.0,
        });
        one_pass.input_bins = 3;
        let counts = small.clone().with_twin(Activation::SpikeCount {
            v_th: 0.5,
            max_spikes: Some(8),
            levels: 4,
        });
        let sigmoid = small.clone().with_twin(Activation::Sigmoid {
            v_th: 0.75,
            width: 0.5,
        });
        let mut presence = small.clone().leaky_relu_twin();
        if let Neurons::Twin(t) = &mut presence.neurons {
            t.input = TwinInput::Presence;
        }
        let mut ternary = one_pass.clone();
        ternary.spiking_mut().unwrap().lif.reset = Reset::Ternary;
        for c in [small, signed, one_pass, counts, sigmoid, presence, ternary] {
            c.validate().unwrap();
            let text = toml::to_string(&c).unwrap();
            assert!(!text.contains("bin_us") && !text.contains("max_steps"));
            let back: NetConfig = toml::from_str(&text).unwrap();
            assert_eq!(back, c, "{text}");
        }
    }

    #[test]
    fn flat_keys_that_no_engine_runs_together_are_refused_by_name() {
        let spiking = NetConfig::small();
        let twin = NetConfig::small().leaky_relu_twin();
        let counts = NetConfig::small().with_twin(Activation::SpikeCount {
            v_th: 0.75,
            max_spikes: None,
            levels: 1,
        });
        let refused: [(&NetConfig, &str, toml::Value); 11] = [
            (&spiking, "max_spikes", 34.into()),
            (&spiking, "count_levels", 2.into()),
            (&spiking, "twin_activation", "sigmoid".into()),
            (&spiking, "twin_input", "presence".into()),
            (&spiking, "slice_steps", 0.into()),
            (&spiking, "learn_threshold", true.into()),
            (&twin, "drain_steps", 3.into()),
            (&twin, "slice_steps", 2.into()),
            (&twin, "max_spikes", 34.into()),
            (&counts, "count_levels", 0.into()),
            (&twin, "tau", (-1.0).into()),
        ];
        for (c, key, v) in refused {
            let e = parsed(c, set(key, v.clone())).unwrap_err().to_string();
            assert!(e.contains(key), "{key} = {v} on {:?}: {e}", c.kind());
        }
        // The same keys where they belong; one step per slice is the twin's own pass.
        assert_eq!(parsed(&twin, set("slice_steps", 1)).unwrap(), twin);
        let signed = parsed(&spiking, |t| {
            t.insert("max_spikes".into(), 34.into());
            t.insert("reset".into(), "signed".into());
        })
        .unwrap();
        assert_eq!(signed.spiking().unwrap().lif.max_spikes, Some(34));
        let capped = parsed(&counts, set("max_spikes", 34)).unwrap();
        assert!(matches!(
            capped.neurons,
            Neurons::Twin(Twin {
                activation: Activation::SpikeCount {
                    max_spikes: Some(34),
                    ..
                },
                ..
            })
        ));
        // Configs written before the SNN had temporal channels name `input_bins`
        // `analog_bins`; those written before `[data]` held them carry `bin_us` and
        // `max_steps`, read and ignored.
        let three_bins = NetConfig {
            input_bins: 3,
            ..spiking.clone()
        };
        let old = parsed(&three_bins, |t| {
            let bins = t.remove("input_bins").expect("input_bins = 3 is written");
            t.insert("analog_bins".into(), bins);
            t.insert("bin_us".into(), 1000.into());
            t.insert("max_steps".into(), 40.into());
        })
        .unwrap();
        assert_eq!(old, three_bins);
        assert!(parsed(&spiking, set("bin_size", 3)).is_err(), "unknown key");
    }

    #[test]
    fn a_network_changes_kind_by_its_neurons_alone() {
        let c = NetConfig::small();
        assert!(c.runs_event_driven() && c.kind() == Kind::Spiking);
        let twin = c.clone().with_kind(Kind::Analog);
        assert_eq!(twin.kind(), Kind::Analog);
        assert_eq!(twin.network_steps(33), 1);
        assert_eq!(twin.drain_steps(), 0);
        assert!(!twin.runs_event_driven());
        assert_eq!(twin.clone().with_kind(Kind::Spiking), c);
        assert_eq!(c.network_steps(33), 33);
        // A network already of the kind keeps its own neurons.
        let mut custom = c.clone();
        custom.spiking_mut().unwrap().lif.v_th = 0.4;
        assert_eq!(custom.clone().with_kind(Kind::Spiking), custom);
        assert_eq!(twin.clone().with_kind(Kind::Analog), twin);
    }

    #[test]
    fn event_gates_parse_and_refuse_bad_counts() {
        let gate = Some(EventGate {
            radius: 4,
            events: 15.0,
        });
        assert_eq!(EventGate::parse("4:15").unwrap(), gate);
        assert_eq!(EventGate::parse("none").unwrap(), None);
        for bad in ["4", "4:0", "4:-1", "4:inf", "x:3", "4:15:2"] {
            assert!(EventGate::parse(bad).is_err(), "{bad}");
        }
    }
}
