//! The network's wiring, written once: named layers, what each does and where it reads
//! from. The tape engine ([`crate::model`]) and the event-driven engine
//! ([`crate::event`]) both interpret this description, so they cannot disagree on how
//! the encoder-decoder of the SNN paper (section 2.3) is connected; each layer's weight
//! is looked up by its name (`<layer>.weight`) with a shape check.

use crate::config::NetConfig;
use crate::error::{Error, Result};

/// Where a layer's input comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// The network's input: ON/OFF spikes in their temporal channels (the analog twin:
    /// its count or voxel image).
    Input,
    /// Another layer's output.
    Layer(&'static str),
    /// `from`'s output upsampled x2 (nearest), then `skip`'s output concatenated after
    /// it on the channel axis: the U-Net's decoder step.
    UpSkip {
        from: &'static str,
        skip: &'static str,
    },
}

/// What a layer does after its convolution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// The network's neurons: LIF (eq. 8-9), or the analog twin's activation.
    Neurons,
    /// The flow head: a 1x1 conv of its source's spikes integrated over the slice (and,
    /// with `head_decay`, through a leaky integrator too), scaled by `flow_gain`. No
    /// spikes.
    Head,
    /// A training-only side head (`NetConfig::side_heads`): like the head on its
    /// source, its flow upsampled bilinearly to full resolution; inference skips it.
    Side,
}

/// A global context a layer reads beside its source (`NetConfig::global_context`): the
/// mean over the image of each of `from`'s `c_in` channels, through the 1x1 weight
/// `<layer>.context.weight` (`[C_out, c_in, 1, 1]`), added to every pixel's current.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Context {
    pub from: &'static str,
    pub c_in: usize,
}

/// One conv layer of the network.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LayerSpec {
    pub name: &'static str,
    pub c_in: usize,
    pub c_out: usize,
    pub k: usize,
    pub stride: usize,
    /// The output's resolution divisor (1, 2, 4 or 8).
    pub scale: usize,
    pub source: Source,
    pub role: Role,
    pub context: Option<Context>,
}

impl LayerSpec {
    /// Neurons in this layer's output for an `h` x `w` input (the denominator of its
    /// spike activity, spikes per neuron per step).
    pub fn neurons(&self, h: usize, w: usize) -> usize {
        self.c_out * (h / self.scale) * (w / self.scale)
    }
    /// The name of this layer's weight tensor.
    pub fn weight_name(&self) -> String {
        format!("{}.weight", self.name)
    }
    /// The weight's shape, `[C_out, C_in, K, K]` (PyTorch's layout).
    pub fn weight_shape(&self) -> [usize; 4] {
        [self.c_out, self.c_in, self.k, self.k]
    }
    /// The name and shape of the global context's weight, if the layer reads one.
    pub fn context_weight(&self) -> Option<(String, [usize; 4])> {
        self.context.map(|c| {
            (
                format!("{}.context.weight", self.name),
                [self.c_out, c.c_in, 1, 1],
            )
        })
    }
}

/// The inference layers' names in order (what [`Topology::inference`] gives).
pub const LAYER_NAMES: [&str; 9] = [
    "enc0", "enc1", "enc2", "enc3", "dec0", "dec1", "dec2", "dec3", "head",
];

/// The training-only side heads (`NetConfig::side_heads`) on `dec0`, `dec1`, `dec2`.
pub const SIDE_NAMES: [&str; 3] = ["side0", "side1", "side2"];

/// The layers in the order a forward pass runs them (each after its sources).
#[derive(Debug, Clone, PartialEq)]
pub struct Topology {
    layers: Vec<LayerSpec>,
}

impl Topology {
    /// The SNN paper's encoder-decoder for `c`: four encoder layers at 1, 1/2, 1/4, 1/8
    /// resolution, four decoder layers at 1/8, 1/4, 1/2, 1 (each reading the one before
    /// it upsampled beside the encoder's skip), the head at full resolution, and with
    /// `side_heads` a side head on each of `dec0`..`dec2` just after it.
    pub fn of(c: &NetConfig) -> Self {
        let [w0, w1, w2, w3] = c.widths;
        let k = c.kernel;
        let neurons = |name, c_in, c_out, stride, scale, source| LayerSpec {
            name,
            c_in,
            c_out,
            k,
            stride,
            scale,
            source,
            role: Role::Neurons,
            context: None,
        };
        let up = |from, skip| Source::UpSkip { from, skip };
        let side = |name, from, c_in, scale| LayerSpec {
            name,
            c_in,
            c_out: 2,
            k: 1,
            stride: 1,
            scale,
            source: Source::Layer(from),
            role: Role::Side,
            context: None,
        };
        let sides = c.side_heads.is_some();
        let mut layers = vec![
            neurons("enc0", c.input_channels(), w0, 1, 1, Source::Input),
            neurons("enc1", w0, w1, 2, 2, Source::Layer("enc0")),
            neurons("enc2", w1, w2, 2, 4, Source::Layer("enc1")),
            neurons("enc3", w2, w3, 2, 8, Source::Layer("enc2")),
            neurons("dec0", w3, w3, 1, 8, Source::Layer("enc3")),
        ];
        if sides {
            layers.push(side("side0", "dec0", w3, 8));
        }
        layers.push(neurons("dec1", w3 + w2, w2, 1, 4, up("dec0", "enc2")));
        if sides {
            layers.push(side("side1", "dec1", w2, 4));
        }
        layers.push(neurons("dec2", w2 + w1, w1, 1, 2, up("dec1", "enc1")));
        if sides {
            layers.push(side("side2", "dec2", w1, 2));
        }
        layers.push(neurons("dec3", w1 + w0, w0, 1, 1, up("dec2", "enc0")));
        layers.push(LayerSpec {
            name: "head",
            c_in: w0 * c.head_groups(),
            c_out: 2,
            k: 1,
            stride: 1,
            scale: 1,
            source: Source::Layer("dec3"),
            role: Role::Head,
            context: None,
        });
        if c.global_context {
            for l in layers.iter_mut().filter(|l| l.name.starts_with("dec")) {
                l.context = Some(Context {
                    from: "enc3",
                    c_in: w3,
                });
            }
        }
        Topology { layers }
    }

    /// Every layer, in forward order.
    pub fn layers(&self) -> &[LayerSpec] {
        &self.layers
    }

    /// The layers inference runs, in order: the neurons' layers and the head (no side
    /// heads). Spike counts and the energy analysis are reported per entry.
    pub fn inference(&self) -> Vec<LayerSpec> {
        self.layers
            .iter()
            .filter(|l| l.role != Role::Side)
            .copied()
            .collect()
    }

    /// The layer the head reads (`dec3`), if it reads one.
    pub fn head_source(&self) -> Option<&'static str> {
        self.layers.iter().find_map(|l| match (l.role, l.source) {
            (Role::Head, Source::Layer(from)) => Some(from),
            _ => None,
        })
    }

    /// The layers whose weights the network holds, in the checkpoint's order: the
    /// inference layers, then the side heads.
    pub fn weights(&self) -> Vec<LayerSpec> {
        let mut all = self.inference();
        all.extend(self.layers.iter().filter(|l| l.role == Role::Side));
        all
    }

    /// The position of layer `name` in `layers`, or an error naming it.
    pub fn position(layers: &[LayerSpec], name: &str) -> Result<usize> {
        layers
            .iter()
            .position(|l| l.name == name)
            .ok_or_else(|| Error::Config(format!("the network has no layer `{name}`")))
    }

    /// How many input neurons of the inference layers each spike of layer `name` reaches:
    /// one per layer that reads it, four for an upsampled read (nearest upsampling fills
    /// four pixels), the head included, side heads (training only) and the global context
    /// (its channel means) not. The energy analysis counts each spike this often.
    pub fn reads(&self, name: &str) -> f32 {
        self.inference()
            .iter()
            .map(|l| match l.source {
                Source::Layer(from) if from == name => 1.0,
                Source::UpSkip { from, .. } if from == name => 4.0,
                Source::UpSkip { skip, .. } if skip == name => 1.0,
                _ => 0.0,
            })
            .sum()
    }

    /// [`Topology::reads`] of each spiking layer, `enc0`..`dec3` in order.
    pub fn spike_reads(&self) -> [f32; 8] {
        std::array::from_fn(|i| self.reads(LAYER_NAMES[i]))
    }

    /// The resolution divisor of what `layer` reads, before its stride.
    pub fn input_scale(&self, layer: &LayerSpec) -> usize {
        let of = |name: &str| {
            self.layers
                .iter()
                .find(|l| l.name == name)
                .map_or(1, |l| l.scale)
        };
        match layer.source {
            Source::Input => 1,
            Source::Layer(from) => of(from),
            Source::UpSkip { from, .. } => of(from) / 2,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_spike_is_read_once_per_reader_and_four_times_upsampled() {
        let mut c = NetConfig::small();
        // Side heads and the global context read layers too; the energy analysis does
        // not count them.
        c.side_heads = Some(0.5);
        c.global_context = true;
        let t = Topology::of(&c);
        assert_eq!(t.spike_reads(), [2.0, 2.0, 2.0, 1.0, 4.0, 4.0, 4.0, 1.0]);
        assert_eq!(t.reads("head"), 0.0);
    }

    #[test]
    fn every_layer_reads_what_runs_before_it_at_its_resolution() {
        let mut c = NetConfig::small();
        c.side_heads = Some(0.5);
        c.head_decay = Some(0.9);
        let t = Topology::of(&c);
        let layers = t.layers();
        for (i, l) in layers.iter().enumerate() {
            let before = |name: &str| Topology::position(&layers[..i], name).unwrap();
            let c_in = match l.source {
                Source::Input => c.input_channels(),
                // The head reads its layer once per integrator group.
                Source::Layer(from) if l.role == Role::Head => {
                    layers[before(from)].c_out * c.head_groups()
                }
                Source::Layer(from) => layers[before(from)].c_out,
                Source::UpSkip { from, skip } => {
                    layers[before(from)].c_out + layers[before(skip)].c_out
                }
            };
            assert_eq!(l.c_in, c_in, "{}", l.name);
            assert_eq!(t.input_scale(l) * l.stride, l.scale, "{}", l.name);
        }
        let names: Vec<&str> = t.inference().iter().map(|l| l.name).collect();
        assert_eq!(names, LAYER_NAMES);
        let weights: Vec<&str> = t.weights().iter().map(|l| l.name).collect();
        assert_eq!(weights[9..], SIDE_NAMES);
        assert!(Topology::position(layers, "dec9").is_err());
    }
}
