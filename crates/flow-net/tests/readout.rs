//! The analog readout (`Spiking::analog_readout`): `dec3` passes its input current to
//! the head instead of spikes, so the flow is linear in `dec3`'s weights; the layers below
//! still spike; the gradient reaches them through the current; the event-driven engine,
//! the twin and the carried state refuse it by name.
#![allow(clippy::unwrap_used)]

use flow_net::{EventNet, FlowNet, Kind, NetConfig};

mod common;
use common::{spikes, tiny_net};

fn readout(analog: bool) -> NetConfig {
    let mut c = tiny_net(Kind::Spiking);
    let s = c.spiking_mut().unwrap();
    s.lif.v_th = 0.3;
    s.analog_readout = analog;
    c
}

/// `net` with `dec3`'s weights times `k`.
fn dec3_times(net: &FlowNet, k: f32) -> FlowNet {
    let mut scaled = net.clone();
    let i = (0..net.params.len())
        .find(|&i| net.params.name(i) == "dec3.weight")
        .unwrap();
    scaled.params.data_mut(i).iter_mut().for_each(|w| *w *= k);
    scaled
}

#[test]
fn the_analog_readout_passes_dec3s_current_to_the_head() {
    let (h, w, steps) = (32, 32, 5);
    let x = spikes(steps, h, w, 0.3, 11);
    let flows = |analog: bool| {
        let net = FlowNet::new(readout(analog), 3).unwrap();
        let one = net.infer_dense(&x, steps, h, w).unwrap();
        let two = dec3_times(&net, 2.0).infer_dense(&x, steps, h, w).unwrap();
        (one, two)
    };
    let (one, two) = flows(true);
    assert!(one.flow.iter().any(|v| v.abs() > 1e-6), "no flow");
    for (a, b) in one.flow.iter().zip(&two.flow) {
        assert!((2.0 * a - b).abs() <= 1e-5 * (1.0 + b.abs()), "{a} {b}");
    }
    // dec3 fires nothing; the layers below it fire.
    assert_eq!(one.output_spikes.get(7).copied().unwrap_or(0.0), 0.0);
    assert!(
        one.output_spikes.iter().take(7).all(|s| *s > 0.0),
        "{:?}",
        one.output_spikes
    );
    // A spiking dec3 is not linear in its weights.
    let (one, two) = flows(false);
    assert!(one.output_spikes[7] > 0.0);
    let linear = one
        .flow
        .iter()
        .zip(&two.flow)
        .all(|(a, b)| (2.0 * a - b).abs() <= 1e-5 * (1.0 + b.abs()));
    assert!(!linear, "the spiking dec3 scaled its flow linearly");
}

#[test]
fn the_gradient_reaches_the_spiking_layers_through_the_readout() {
    let (h, w, steps) = (32, 32, 4);
    let net = FlowNet::new(readout(true), 5).unwrap();
    let x = spikes(steps, h, w, 0.3, 12);
    let mut tape = stbp_autograd::Tape::new();
    let vars = net.params.bind(&mut tape);
    let input = tape.leaf(net.input(&x, steps, &[steps], h, w).unwrap(), false);
    let out = net.forward(&mut tape, &vars, input, steps).unwrap();
    // Seven spiking layers' outputs: the readout has no rate.
    assert_eq!(out.layer_outputs.len(), 7);
    let sq = tape.mul(out.flow, out.flow).unwrap();
    let l = tape.sum(sq);
    let g = tape.backward(l).unwrap();
    for name in ["enc0.weight", "dec2.weight", "dec3.weight", "head.weight"] {
        let i = (0..net.params.len())
            .find(|&i| net.params.name(i) == name)
            .unwrap();
        let grad = g.get(vars[i]).unwrap();
        assert!(
            grad.data().iter().any(|v| *v != 0.0),
            "no gradient at {name}"
        );
    }
}

#[test]
fn the_analog_readout_is_refused_where_it_is_not_built() {
    let net = FlowNet::new(readout(true), 3).unwrap();
    let e = EventNet::new(&net, 32, 32).unwrap_err().to_string();
    assert!(e.contains("analog_readout") && e.contains("dense"), "{e}");
    // It round-trips through the configuration's text, and absent it reads as false.
    let text = toml::to_string(&net.config).unwrap();
    assert!(text.contains("analog_readout = true"), "{text}");
    let back: NetConfig = toml::from_str(&text).unwrap();
    assert!(back.analog_readout());
    let plain = toml::to_string(&readout(false)).unwrap();
    assert!(!plain.contains("analog_readout"));
    // The twin and a carried state refuse it.
    let twin = text.replace("kind = \"spiking\"", "kind = \"analog\"");
    let e = toml::from_str::<NetConfig>(&twin).unwrap_err().to_string();
    assert!(e.contains("analog_readout"), "{e}");
    let mut carried = readout(true);
    let s = carried.spiking_mut().unwrap();
    (s.carry_intervals, s.slice_steps) = (Some(1), Some(1));
    let e = carried.validate().unwrap_err().to_string();
    assert!(e.contains("analog_readout"), "{e}");
}
