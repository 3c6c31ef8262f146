//! The two engines cannot drift: every preset and every head, input and neuron variant,
//! built from its one description ([`flow_net::topology::Topology`]), gives the same
//! flow and the same spike counts on the tape (dense) and event-driven engines.
#![allow(clippy::unwrap_used)]

use flow_net::config::EventGate;
use flow_net::topology::Topology;
use flow_net::{EventNet, FlowNet, NetConfig};
use lif_core::Reset;

mod common;
use common::{on_grid, spikes};

/// The variants: each preset, then the small one with one option changed.
fn variants() -> Vec<(String, NetConfig)> {
    let grid = |mut c: NetConfig| {
        // Hard reset with tau 0.5 and thresholds on the grid keep the membranes exact.
        c.spiking_mut().unwrap().lif.reset = Reset::Hard;
        c.spiking_mut().unwrap().lif.v_th = 0.375;
        c.height = 16;
        c.width = 16;
        c
    };
    let small = grid(NetConfig::small());
    let with = |name: &str, f: &dyn Fn(&mut NetConfig)| {
        let mut c = small.clone();
        f(&mut c);
        (name.to_string(), c)
    };
    vec![
        ("paper".into(), grid(NetConfig::paper())),
        ("small".into(), small.clone()),
        with("kernel 5", &|c| c.kernel = 5),
        with("leaky head", &|c| c.head_decay = Some(0.5)),
        with("temporal bins, one pass", &|c| {
            c.input_bins = 4;
            c.spiking_mut().unwrap().slice_steps = Some(1);
        }),
        with("two network steps", &|c| {
            c.input_bins = 2;
            c.spiking_mut().unwrap().slice_steps = Some(2);
        }),
        with("side heads", &|c| c.side_heads = Some(0.5)),
        with("event gate", &|c| {
            c.event_gate = Some(EventGate {
                radius: 1,
                events: 2.0,
            })
        }),
        with("ternary neurons", &|c| {
            c.spiking_mut().unwrap().lif.reset = Reset::Ternary;
        }),
        with("ternary neurons, one pass", &|c| {
            c.input_bins = 4;
            c.spiking_mut().unwrap().lif.reset = Reset::Ternary;
            c.spiking_mut().unwrap().slice_steps = Some(1);
        }),
        with("signed neurons, drain steps", &|c| {
            c.spiking_mut().unwrap().lif.reset = Reset::Signed;
            c.spiking_mut().unwrap().lif.tau = 1.0;
            c.spiking_mut().unwrap().drain_steps = 2;
        }),
    ]
}

#[test]
fn every_network_description_gives_the_same_flow_on_both_engines() {
    let (h, w, steps) = (16, 24, 6);
    let x = spikes(steps, h, w, 0.2, 11);
    let active = lif_core::conv::active(&x);
    for (name, config) in variants() {
        let net = on_grid(FlowNet::new(config, 7).unwrap());
        let flow_net::model::DenseInference {
            flow: dense,
            input_spikes,
            output_spikes,
            channel_spikes,
            ..
        } = net.infer_dense(&x, steps, h, w).unwrap();
        let mut ev = EventNet::new(&net, h, w).unwrap();
        let sparse = ev.run(&active, steps).unwrap();
        assert!(dense.iter().any(|v| *v != 0.0), "{name}: no flow");
        // Per channel too, each layer's channels adding up to its spikes.
        let per_channel: Vec<Vec<f64>> = ev
            .channel_spikes
            .iter()
            .map(|c| c.iter().map(|&n| n as f64).collect())
            .collect();
        assert_eq!(channel_spikes, per_channel, "{name}: spikes per channel");
        for (c, total) in channel_spikes.iter().zip(&output_spikes) {
            assert_eq!(c.iter().sum::<f64>(), *total, "{name}: channels' sum");
        }
        assert!(
            channel_spikes
                .iter()
                .flatten()
                .filter(|n| **n > 0.0)
                .count()
                > 1,
            "{name}: fewer than two channels fire"
        );
        assert_eq!(dense, sparse, "{name}: flow");
        // Ternary neurons fire -1 here: the same network with the soft reset alone,
        // which differs from them only by those spikes, gives another flow.
        if net.config.spiking().unwrap().lif.reset == Reset::Ternary {
            let mut soft = net.clone();
            soft.config.spiking_mut().unwrap().lif.reset = Reset::Soft;
            let other = soft.infer_dense(&x, steps, h, w).unwrap().flow;
            assert_ne!(dense, other, "{name}: no -1 spike changed the flow");
        }
        let counted = |v: &[u64]| v.iter().map(|&c| c as f64).collect::<Vec<_>>();
        assert_eq!(
            input_spikes,
            counted(&ev.input_spikes),
            "{name}: input spikes"
        );
        assert_eq!(
            output_spikes,
            counted(&ev.output_spikes),
            "{name}: output spikes"
        );
        // Both engines report every inference layer of the description.
        let inference = Topology::of(&net.config).inference();
        assert_eq!(input_spikes.len(), inference.len(), "{name}");
    }
}

/// The global context (`NetConfig::global_context`): a weight per decoder layer, zero
/// at the start (the network then infers as without it), gives the same flow and counts
/// on both engines once set, and changes the flow.
#[test]
fn the_global_context_gives_the_same_flow_on_both_engines_and_moves_it() {
    // 16 x 32: enc3's plane has 8 pixels, so its mean is exact in floats.
    let (h, w, steps) = (16, 32, 6);
    let x = spikes(steps, h, w, 0.2, 13);
    let active = lif_core::conv::active(&x);
    let (_, mut config) = variants().swap_remove(1);
    config.height = h;
    config.width = w;
    let plain = on_grid(FlowNet::new(config.clone(), 7).unwrap());
    config.global_context = true;
    let fresh = FlowNet::new(config.clone(), 7).unwrap();
    let names: Vec<&str> = fresh
        .params
        .names()
        .filter(|n| n.contains("context"))
        .collect();
    assert_eq!(names.len(), 4, "one per decoder layer: {names:?}");
    let zero = on_grid(fresh.clone());
    let before = plain.infer_dense(&x, steps, h, w).unwrap().flow;
    assert_eq!(
        zero.infer_dense(&x, steps, h, w).unwrap().flow,
        before,
        "silent at the start"
    );
    // Context weights on the grid, large enough to move spikes.
    let mut params = stbp_autograd::Params::new();
    let mut seed = 5u32;
    for i in 0..fresh.params.len() {
        let t = fresh.params.get(i).clone();
        let t = if fresh.params.name(i).contains("context") {
            let data = t
                .data()
                .iter()
                .map(|_| {
                    seed = seed.wrapping_mul(1_103_515_245).wrapping_add(12_345);
                    ((seed >> 16) % 64) as f32 / 16.0 - 2.0
                })
                .collect();
            stbp_autograd::Tensor::new(t.shape(), data).unwrap()
        } else {
            t
        };
        params.insert(fresh.params.name(i), t);
    }
    let net = on_grid(FlowNet::from_params(config, params).unwrap());
    let flow_net::model::DenseInference {
        flow: dense,
        input_spikes,
        output_spikes,
        ..
    } = net.infer_dense(&x, steps, h, w).unwrap();
    let mut ev = EventNet::new(&net, h, w).unwrap();
    let sparse = ev.run(&active, steps).unwrap();
    assert_eq!(dense, sparse, "flow");
    let counted = |v: &[u64]| v.iter().map(|&c| c as f64).collect::<Vec<_>>();
    assert_eq!(input_spikes, counted(&ev.input_spikes), "input spikes");
    assert_eq!(output_spikes, counted(&ev.output_spikes), "output spikes");
    assert_ne!(dense, before, "the context moves the flow");
}

#[test]
fn weights_are_found_by_name_in_any_order_and_a_wrong_one_is_named() {
    let net = FlowNet::new(NetConfig::small(), 3).unwrap();
    // Reversed order loads into the description's order.
    let mut reversed = stbp_autograd::Params::new();
    for i in (0..net.params.len()).rev() {
        reversed.insert(net.params.name(i), net.params.get(i).clone());
    }
    let back = FlowNet::from_params(net.config.clone(), reversed).unwrap();
    assert_eq!(back, net);
    // A weight of the wrong shape, or a missing one, is refused by name.
    let mut bad = stbp_autograd::Params::new();
    for i in 0..net.params.len() {
        let t = net.params.get(i);
        let t = if net.params.name(i) == "dec1.weight" {
            stbp_autograd::Tensor::zeros(&[1, 1, 3, 3])
        } else {
            t.clone()
        };
        bad.insert(net.params.name(i), t);
    }
    let e = FlowNet::from_params(net.config.clone(), bad).unwrap_err();
    assert!(e.to_string().contains("dec1.weight"), "{e}");
    let mut renamed = stbp_autograd::Params::new();
    for i in 0..net.params.len() {
        let name = net.params.name(i).replace("enc2", "enc9");
        renamed.insert(&name, net.params.get(i).clone());
    }
    let e = FlowNet::from_params(net.config.clone(), renamed).unwrap_err();
    assert!(e.to_string().contains("enc2.weight"), "{e}");
}

#[test]
fn learnt_thresholds_give_the_same_flow_on_both_engines_and_move_the_spikes() {
    let (h, w, steps) = (16, 24, 6);
    let x = spikes(steps, h, w, 0.2, 5);
    let active = lif_core::conv::active(&x);
    let mut config = NetConfig::small();
    (config.height, config.width, config.input_bins) = (16, 16, 3);
    let s = config.spiking_mut().unwrap();
    (s.lif.v_th, s.slice_steps) = (0.375, Some(1));
    let plain = on_grid(FlowNet::new(config.clone(), 7).unwrap());
    config.spiking_mut().unwrap().learn_threshold = true;
    let mut net = on_grid(FlowNet::new(config, 7).unwrap());
    // Thresholds start at v_th: the network is the plain one.
    let run = |net: &FlowNet| net.infer_dense(&x, steps, h, w).unwrap();
    assert_eq!(run(&net), run(&plain));
    // Every layer's thresholds set channel by channel from `cycle`.
    let set = |net: &mut FlowNet, cycle: [f32; 4]| {
        for i in 0..net.params.len() {
            if net.params.name(i).ends_with(".threshold") {
                for (c, t) in net.params.data_mut(i).iter_mut().enumerate() {
                    *t = cycle[c % 4];
                }
            }
        }
    };
    // One below the floor acts at the floor.
    set(&mut net, [0.1875, 0.375, 0.75, -1.0]);
    assert_eq!(
        net.thresholds("enc0").unwrap()[..4],
        [0.1875, 0.375, 0.75, 0.05 * 0.375]
    );
    // Thresholds of v_th / 2, v_th and 2 v_th (exact in both engines' sums).
    set(&mut net, [0.1875, 0.375, 0.75, 0.375]);
    let flow_net::model::DenseInference {
        flow: dense,
        output_spikes,
        ..
    } = run(&net);
    assert_ne!(
        output_spikes,
        run(&plain).output_spikes,
        "the thresholds change no spike"
    );
    let mut ev = EventNet::new(&net, h, w).unwrap();
    assert_eq!(dense, ev.run(&active, steps).unwrap());
    let counted: Vec<f64> = ev.output_spikes.iter().map(|&c| c as f64).collect();
    assert_eq!(output_spikes, counted);
    // Saved and loaded by name, in any order; refused without one pass per slice.
    let mut reversed = stbp_autograd::Params::new();
    for i in (0..net.params.len()).rev() {
        reversed.insert(net.params.name(i), net.params.get(i).clone());
    }
    assert_eq!(
        FlowNet::from_params(net.config.clone(), reversed).unwrap(),
        net
    );
    let mut multi = net.config.clone();
    multi.spiking_mut().unwrap().slice_steps = None;
    let e = FlowNet::new(multi, 1).unwrap_err();
    assert!(e.to_string().contains("learn_threshold"), "{e}");
}

#[test]
fn learnt_thresholds_take_the_surrogate_gradient() {
    let (h, w, steps) = (16, 16, 6);
    let x = spikes(steps, h, w, 0.2, 9);
    let mut config = NetConfig::small();
    (config.height, config.width, config.input_bins) = (16, 16, 3);
    let s = config.spiking_mut().unwrap();
    (s.slice_steps, s.learn_threshold) = (Some(1), true);
    let net = FlowNet::new(config, 4).unwrap();
    let mut tape = stbp_autograd::Tape::new();
    let vars = net.params.bind(&mut tape);
    let xv = tape.leaf(net.input(&x, steps, &[steps], h, w).unwrap(), false);
    let flow = net.forward(&mut tape, &vars, xv, steps).unwrap().flow;
    let sq = tape.mul(flow, flow).unwrap();
    let loss = tape.sum(sq);
    let grads = tape.backward(loss).unwrap();
    // d loss / d threshold is minus the surrogate-weighted gradient of the input current:
    // every layer's thresholds get one, and the head's input layer's is non-zero.
    let mut named = 0;
    for (i, v) in vars.iter().enumerate() {
        if net.params.name(i).ends_with(".threshold") {
            named += 1;
            let g = grads.get(*v).unwrap();
            assert!(g.data().iter().all(|v| v.is_finite()));
            if net.params.name(i) == "dec3.threshold" {
                assert!(g.data().iter().any(|v| *v != 0.0), "no gradient on dec3");
            }
        }
    }
    assert_eq!(named, 8);
}

#[test]
fn the_twin_can_take_the_spiking_networks_input() {
    let (h, w, steps) = (8, 8, 6);
    let x = spikes(steps, h, w, 0.3, 2);
    let mut config = NetConfig::small();
    (config.height, config.width, config.input_bins) = (8, 8, 3);
    config = config.clone().with_kind(flow_net::Kind::Analog);
    let voxel = FlowNet::new(config.clone(), 1).unwrap();
    if let flow_net::Neurons::Twin(t) = &mut config.neurons {
        t.input = flow_net::config::TwinInput::Presence;
    }
    let presence = FlowNet::new(config.clone(), 1).unwrap();
    let got = presence.input(&x, steps, &[steps], h, w).unwrap();
    let want = flow_net::data::grouped_channels(&x, steps, &[steps], 3, 1);
    assert_eq!(got.data(), &want[..]);
    assert_eq!(got.shape(), &[1, 6, h, w]);
    // Binary where the voxel grid holds counts and bilinear weights.
    assert!(got.data().iter().all(|v| *v == 0.0 || *v == 1.0));
    let v = voxel.input(&x, steps, &[steps], h, w).unwrap();
    assert!(v.data().iter().any(|v| *v != 0.0 && *v != 1.0));
    // The spiking network refuses it.
    let text = toml::to_string(&config).unwrap();
    assert!(text.contains("twin_input = \"presence\""));
    let spiking = text.replace("kind = \"analog\"", "kind = \"spiking\"");
    let e = toml::from_str::<NetConfig>(&spiking).unwrap_err();
    assert!(e.to_string().contains("twin_input"), "{e}");
}

#[test]
fn the_sigmoid_twin_is_the_spikes_smooth_relative_and_passes_nothing_at_rest() {
    let (h, w, steps) = (8, 8, 4);
    // Sparse enough that some units of enc0 see no input.
    let x = spikes(steps, h, w, 0.02, 6);
    let mut config = NetConfig::small();
    (config.height, config.width, config.input_bins) = (8, 8, 2);
    let (v_th, a) = (0.75, 1.0);
    config = config
        .clone()
        .with_twin(flow_net::Activation::Sigmoid { v_th, width: a });
    if let flow_net::Neurons::Twin(t) = &mut config.neurons {
        t.input = flow_net::config::TwinInput::Presence;
    }
    let net = FlowNet::new(config, 3).unwrap();
    let mut tape = stbp_autograd::Tape::new();
    let vars = net.params.bind(&mut tape);
    let xv = tape.leaf(net.input(&x, steps, &[steps], h, w).unwrap(), false);
    let out = net.forward(&mut tape, &vars, xv, steps).unwrap();
    let sigmoid = |z: f32| 1.0 / (1.0 + (-z).exp());
    let mut at_rest = 0;
    for (&y, &o) in out.layer_inputs.iter().zip(&out.layer_outputs) {
        for (u, s) in tape.value(y).data().iter().zip(tape.value(o).data()) {
            let want = sigmoid(4.0 * (u - v_th) / a) - sigmoid(-4.0 * v_th / a);
            assert!((s - want).abs() < 1e-5, "{u}: {s} vs {want}");
            // A unit without input passes (next to) nothing on.
            if *u == 0.0 {
                at_rest += 1;
                assert!(s.abs() < 1e-6, "{s} at rest");
            }
        }
    }
    assert!(at_rest > 0, "no unit at rest");
}

/// A channel whose weights are all zero never reaches threshold: the predictor counts it
/// silent on both engines, and only the channels without a spike.
#[test]
fn a_channel_that_never_fires_is_counted_silent() {
    use flow_net::eval::{Engine, Predictor};
    let (h, w, steps) = (16, 16, 6);
    let x = spikes(steps, h, w, 0.2, 11);
    let active = lif_core::conv::active(&x);
    let (_, config) = variants().swap_remove(1);
    let fresh = on_grid(FlowNet::new(config.clone(), 7).unwrap());
    let mut params = stbp_autograd::Params::new();
    for i in 0..fresh.params.len() {
        let mut t = fresh.params.get(i).clone();
        if fresh.params.name(i) == "enc0.weight" {
            let per = t.len() / t.shape()[0];
            let zeroed: Vec<f32> = t
                .data()
                .iter()
                .enumerate()
                .map(|(k, v)| if k < per { 0.0 } else { *v })
                .collect();
            t = stbp_autograd::Tensor::new(t.shape(), zeroed).unwrap();
        }
        params.insert(fresh.params.name(i), t);
    }
    let net = FlowNet::from_params(config, params).unwrap();
    for engine in [Engine::EventDriven, Engine::Dense] {
        let mut pred = Predictor::new(&net, engine, h, w).unwrap();
        pred.slice(&active, steps, 1000).unwrap();
        let silent = pred.silent_channels();
        assert_eq!(silent.len(), 8, "{engine:?}: one entry per spiking layer");
        let (name, n, all) = &silent[0];
        assert_eq!((name.as_str(), *all), ("enc0", net.config.widths[0]));
        assert!(
            pred.channel_spikes[0][0] == 0.0,
            "{engine:?}: channel 0 fired"
        );
        let want = pred.channel_spikes[0].iter().filter(|c| **c == 0.0).count();
        assert!(
            *n >= 1 && *n == want && *n < *all,
            "{engine:?}: {n} of {all} silent"
        );
    }
}
