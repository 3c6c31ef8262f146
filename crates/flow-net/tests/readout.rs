//! The analog readout (`Spiking::analog_readout`): `dec3` passes its input current to
//! the head instead of spikes, so the flow is linear in `dec3`'s weights; the layers below
//! still spike; the gradient reaches them through the current; the event-driven engine
//! runs the readout folded into the head and agrees with the tape; the twin, the carried
//! state and the global context refuse it by name.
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
    // dec3 fires nothing (the tape counts no spikes for it; a spiking dec3's are the
    // eighth entry, below); the layers below it fire.
    assert_eq!(one.output_spikes.len(), 7, "{:?}", one.output_spikes);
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
fn both_engines_give_the_readouts_flow_and_count_the_same_spikes() {
    let (h, w, steps) = (32, 32, 5);
    for decay in [None, Some(0.8)] {
        let mut c = readout(true);
        c.head_decay = decay;
        let net = FlowNet::new(c, 4).unwrap();
        let x = spikes(steps, h, w, 0.3, 13);
        let dense = net.infer_dense(&x, steps, h, w).unwrap();
        let mut ev = EventNet::new(&net, h, w).unwrap();
        let sparse = ev.run(&lif_core::conv::active(&x), steps).unwrap();
        let scale = dense.flow.iter().fold(0f32, |m, v| m.max(v.abs()));
        assert!(scale > 1e-4, "no flow");
        for (a, b) in dense.flow.iter().zip(&sparse) {
            assert!((a - b).abs() <= 1e-5 * scale, "{a} {b} ({decay:?})");
        }
        // The readout's input spikes are the head's, in both engines; it fires none.
        let ev_inputs: Vec<f64> = ev.input_spikes.iter().map(|&s| s as f64).collect();
        assert_eq!(dense.input_spikes, ev_inputs);
        assert_eq!(dense.input_spikes[7], 0.0);
        assert!(dense.input_spikes[8] > 0.0);
        assert_eq!(ev.output_spikes[7], 0);
        // The energy analysis sees the folded head: two outputs per group of the
        // readout's input, nothing at the readout.
        let layers = net.energy_layers(h, w);
        assert_eq!(layers[7].fan_out(), 0.0);
        let groups = if decay.is_some() { 2 } else { 1 };
        assert_eq!(layers[8].c_in, net.layers()[7].c_in);
        assert_eq!(layers[8].fan_out(), (2 * groups * 9) as f64);
    }
}

#[test]
fn the_analog_readout_round_trips_and_is_refused_where_it_cannot_work() {
    let net = FlowNet::new(readout(true), 3).unwrap();
    let text = toml::to_string(&net.config).unwrap();
    assert!(text.contains("analog_readout = true"), "{text}");
    let back: NetConfig = toml::from_str(&text).unwrap();
    assert!(back.analog_readout());
    let plain = toml::to_string(&readout(false)).unwrap();
    assert!(!plain.contains("analog_readout"));
    // The twin, a carried state and the global context refuse it.
    let twin = text.replace("kind = \"spiking\"", "kind = \"analog\"");
    let e = toml::from_str::<NetConfig>(&twin).unwrap_err().to_string();
    assert!(e.contains("analog_readout"), "{e}");
    let mut carried = readout(true);
    let s = carried.spiking_mut().unwrap();
    (s.carry_intervals, s.slice_steps) = (Some(1), Some(1));
    let e = carried.validate().unwrap_err().to_string();
    assert!(e.contains("analog_readout"), "{e}");
    let mut context = readout(true);
    context.global_context = true;
    let e = context.validate().unwrap_err().to_string();
    assert!(e.contains("global_context"), "{e}");
}
