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
        c.reset = Reset::Hard;
        c.v_th = 0.375;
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
            c.slice_steps = Some(1);
        }),
        with("two network steps", &|c| {
            c.input_bins = 2;
            c.slice_steps = Some(2);
        }),
        with("side heads", &|c| c.side_heads = Some(0.5)),
        with("event gate", &|c| {
            c.event_gate = Some(EventGate {
                radius: 1,
                events: 2.0,
            })
        }),
        with("signed neurons, drain steps", &|c| {
            c.reset = Reset::Signed;
            c.tau = 1.0;
            c.drain_steps = 2;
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
        let (dense, input_spikes, output_spikes) = net.infer_dense(&x, steps, h, w).unwrap();
        let mut ev = EventNet::new(&net, h, w).unwrap();
        let sparse = ev.run(&active, steps).unwrap();
        assert!(dense.iter().any(|v| *v != 0.0), "{name}: no flow");
        assert_eq!(dense, sparse, "{name}: flow");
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
