//! Helpers shared by the network's test files.
#![allow(dead_code, clippy::unwrap_used)]

use dvs_events::Recording;
use flow_net::data::{DataConfig, Sequence, Slicing, View};
use flow_net::train::TrainConfig;
use flow_net::{FlowNet, Kind, NetConfig};

/// A random binary spike tensor `[steps, 2, h, w]` at density `p`.
pub fn spikes(steps: usize, h: usize, w: usize, p: f64, seed: u64) -> Vec<f32> {
    let mut s = seed;
    (0..steps * 2 * h * w)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            f32::from(((s >> 33) as f64 / (1u64 << 31) as f64) < p)
        })
        .collect()
}

/// `net` with its weights rounded to a 1/64 grid, so that every sum either engine forms
/// is exact whatever its order.
pub fn on_grid(net: FlowNet) -> FlowNet {
    let mut q = stbp_autograd::Params::new();
    for i in 0..net.params.len() {
        let t = net.params.get(i);
        let data: Vec<f32> = t.data().iter().map(|v| (v * 64.0).round() / 64.0).collect();
        q.insert(
            net.params.name(i),
            stbp_autograd::Tensor::new(t.shape(), data).unwrap(),
        );
    }
    FlowNet::from_params(net.config.clone(), q).unwrap()
}

pub fn tiny_net(kind: Kind) -> NetConfig {
    NetConfig {
        widths: [4, 6, 8, 8],
        height: 32,
        width: 32,
        ..NetConfig::small()
    }
    .with_kind(kind)
}

pub fn recording(seed: u64, secs: f64) -> Recording {
    let sim = dvs_sim::Simulation::preset("driving", 48, 40, seed, secs, |_| {}).unwrap();
    sim.to_recording(&format!("sim-{seed}"))
}

pub fn train_config() -> TrainConfig {
    let mut c = TrainConfig::new(tiny_net(Kind::Spiking));
    c.net.spiking_mut().unwrap().lif.v_th = 0.5;
    c.epochs = 2;
    c.batch = 2;
    c.batches_per_epoch = Some(3);
    c.val_samples = 2;
    c.threads = 1;
    c
}

/// A simulated recording cut one slice per frame interval, and a 32 x 40 view of it.
pub fn per_frame_sequence(seed: u64) -> (Sequence, View) {
    let per_frame = DataConfig {
        slicing: Slicing::PerFrame,
        ..DataConfig::default()
    };
    let seq = Sequence::from_recording("t", &recording(seed, 0.25), per_frame).unwrap();
    let view = View {
        h: 32,
        w: 40,
        ..View::full(&seq)
    };
    (seq, view)
}

/// The first two samples of `seq` that hold one slice each, seen through `view`.
pub fn two_single_slice_items(seq: &Sequence, view: View) -> Vec<flow_net::data::BatchItem<'_>> {
    seq.samples
        .iter()
        .filter(|s| s.slices.len() == 1)
        .take(2)
        .map(|s| flow_net::data::BatchItem::new(seq, s, view))
        .collect()
}

/// [`train_config`] for the spike-count twin.
pub fn twin_train_config() -> TrainConfig {
    let mut c = train_config();
    c.net = c.net.clone().with_twin(flow_net::Activation::SpikeCount {
        v_th: 0.5,
        max_spikes: None,
        levels: 1,
    });
    c.net.init_gain = 1.0;
    c
}

/// The spike-count twin's activation.
pub fn counts(v_th: f32, max_spikes: Option<u32>, levels: u32) -> flow_net::Activation {
    flow_net::Activation::SpikeCount {
        v_th,
        max_spikes,
        levels,
    }
}

/// A spiking network's LIF neurons (panics on the twin).
pub fn lif(c: &NetConfig) -> lif_core::Lif {
    c.spiking().expect("a spiking network").lif
}
