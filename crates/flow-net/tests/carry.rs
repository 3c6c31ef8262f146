//! A network that carries its membranes from slice to slice (`Spiking::carry_intervals`,
//! after event_flow's stateful LIF layers): both engines carry the same state, the
//! evaluation warms a sample up on the intervals before it as training does, and
//! training's warm-up reaches the state the evaluation reaches.
#![allow(clippy::unwrap_used)]

use flow_net::data::{BatchItem, DataConfig, Sequence, Slicing, View};
use flow_net::eval::{Engine, Predictor};
use flow_net::train::TrainConfig;
use flow_net::{EventNet, FlowNet, Kind, NetConfig};
use lif_core::Reset;
use std::path::Path;

mod common;
use common::{on_grid, per_frame_sequence, spikes, tiny_net};

/// `c` carrying `m` intervals, at two network steps per slice (two input bins).
fn carrying(mut c: NetConfig, m: usize) -> NetConfig {
    c.input_bins = 2;
    let s = c.spiking_mut().unwrap();
    (s.carry_intervals, s.slice_steps) = (Some(m), Some(2));
    c
}

#[test]
fn both_engines_carry_the_same_state_from_slice_to_slice() {
    let (h, w, steps) = (16, 16, 6);
    let mut config = carrying(NetConfig::small(), 2);
    // Hard reset with tau 0.5 and thresholds on the grid keep the membranes exact.
    config.spiking_mut().unwrap().lif.reset = Reset::Hard;
    config.spiking_mut().unwrap().lif.v_th = 0.375;
    (config.height, config.width) = (h, w);
    let net = on_grid(FlowNet::new(config, 7).unwrap());
    let xs: Vec<Vec<f32>> = (0..3).map(|k| spikes(steps, h, w, 0.2, 20 + k)).collect();
    let mut ev = EventNet::new(&net, h, w).unwrap();
    let mut state = None;
    let mut carried = Vec::new();
    for x in &xs {
        let out = net
            .infer_dense_from(x, steps, h, w, state.as_ref())
            .unwrap();
        let sparse = ev.run(&lif_core::conv::active(x), steps).unwrap();
        assert_eq!(out.flow, sparse, "slice {}", carried.len());
        assert!(out.flow.iter().any(|v| *v != 0.0));
        state = Some(out.membranes);
        carried.push(out.flow);
    }
    // The state matters: slice 2 from rest gives another flow, on both engines alike.
    let rest = net.infer_dense(&xs[2], steps, h, w).unwrap().flow;
    assert_ne!(rest, carried[2], "the carried state changed nothing");
    ev.reset();
    assert_eq!(
        ev.run(&lif_core::conv::active(&xs[2]), steps).unwrap(),
        rest
    );
    // A network that does not carry starts every slice from rest.
    let mut plain = net.clone();
    plain.config.spiking_mut().unwrap().carry_intervals = None;
    let mut ev = EventNet::new(&plain, h, w).unwrap();
    ev.run(&lif_core::conv::active(&xs[1]), steps).unwrap();
    assert_eq!(
        ev.run(&lif_core::conv::active(&xs[2]), steps).unwrap(),
        rest
    );
}

#[test]
fn the_evaluation_warms_a_sample_up_on_the_intervals_before_it() {
    let (seq, _) = per_frame_sequence(3);
    assert!(seq.samples.len() > 6, "{} samples", seq.samples.len());
    assert_eq!(seq.preceding(&seq.samples[4], 2), vec![2, 3]);
    assert_eq!(seq.preceding(&seq.samples[1], 2), vec![0]);
    assert!(seq.preceding(&seq.samples[0], 2).is_empty());
    let mut c = tiny_net(Kind::Spiking);
    c.spiking_mut().unwrap().lif.v_th = 0.5;
    let net = FlowNet::new(carrying(c, 2), 6).unwrap();
    let (h, w) = (seq.height, seq.width);
    for engine in [Engine::Dense, Engine::EventDriven] {
        let mut warm = Predictor::new(&net, engine, h, w).unwrap();
        let flow = warm.sample_in(&seq, &seq.samples[4]).unwrap();
        // The warm-up is not counted in the figures.
        assert_eq!(warm.slices as usize, seq.samples[4].slices.len());
        let mut by_hand = Predictor::new(&net, engine, h, w).unwrap();
        by_hand.sample(&seq.samples[2]).unwrap();
        by_hand.sample(&seq.samples[3]).unwrap();
        assert_eq!(flow, by_hand.sample(&seq.samples[4]).unwrap(), "{engine:?}");
        // The next sample continues; a jump back starts again from rest.
        assert_eq!(
            warm.sample_in(&seq, &seq.samples[5]).unwrap(),
            by_hand.sample(&seq.samples[5]).unwrap(),
            "{engine:?}"
        );
        let mut fresh = Predictor::new(&net, engine, h, w).unwrap();
        assert_eq!(
            warm.sample_in(&seq, &seq.samples[1]).unwrap(),
            fresh.sample_in(&seq, &seq.samples[1]).unwrap(),
            "{engine:?}"
        );
        let mut rest = Predictor::new(&net, engine, h, w).unwrap();
        assert_ne!(flow, rest.sample(&seq.samples[4]).unwrap(), "{engine:?}");
    }
}

#[test]
fn training_warms_each_sample_up_to_the_state_the_evaluation_reaches() {
    // 12-ms slices: frame intervals of two and of three slices, so that the warm-up
    // meets slots some samples lack.
    let data = DataConfig {
        slicing: Slicing::ConstantTime { dt_us: 12_000 },
        ..DataConfig::default()
    };
    let seq = Sequence::from_recording("t", &common::recording(3, 0.25), data).unwrap();
    let counts: Vec<usize> = seq.samples[..5].iter().map(|s| s.slices.len()).collect();
    assert!(
        counts.iter().any(|&n| n != counts[0]),
        "slices per sample {counts:?}"
    );
    let mut c = tiny_net(Kind::Spiking);
    c.spiking_mut().unwrap().lif.v_th = 0.5;
    let net = FlowNet::new(carrying(c, 2), 6).unwrap();
    let view = View::full(&seq);
    let (h, w) = (seq.height, seq.width);
    // Two predecessors and one in one batch: the warm-up aligns them on their last.
    let picked = [4, 1];
    let items: Vec<_> = picked
        .iter()
        .map(|&k| BatchItem::new(&seq, &seq.samples[k], view))
        .collect();
    let flows = |net: &FlowNet| {
        let mut tape = stbp_autograd::Tape::no_grad();
        let vars = net.params.bind(&mut tape);
        let out = flow_net::train::batch_flows(net, &mut tape, &vars, &items, None)
            .unwrap()
            .unwrap();
        tape.value(out.flow).data().to_vec()
    };
    let trained = flows(&net);
    let plane = 2 * h * w;
    for (i, &k) in picked.iter().enumerate() {
        let mut pred = Predictor::new(&net, Engine::Dense, h, w).unwrap();
        let want = pred.sample_in(&seq, &seq.samples[k]).unwrap();
        let got = &trained[i * plane..(i + 1) * plane];
        let scale = want.iter().fold(1e-6f32, |m, v| m.max(v.abs()));
        let worst = want
            .iter()
            .zip(got)
            .fold(0f32, |m, (a, b)| m.max((a - b).abs()));
        assert!(
            worst <= 1e-5 * scale,
            "sample {k}: off by {worst} of {scale}"
        );
    }
    let mut plain = net.clone();
    plain.config.spiking_mut().unwrap().carry_intervals = None;
    assert_ne!(flows(&plain), trained, "the warm-up changed nothing");
}

#[test]
fn carrying_is_refused_where_there_is_no_membrane_to_carry() {
    let base = || carrying(tiny_net(Kind::Spiking), 2);
    assert!(base().validate().is_ok());
    let mut zero = base();
    zero.spiking_mut().unwrap().carry_intervals = Some(0);
    let mut signed = base();
    signed.spiking_mut().unwrap().lif.reset = Reset::Signed;
    let mut learnt = base();
    let s = learnt.spiking_mut().unwrap();
    (s.learn_threshold, s.slice_steps) = (true, Some(1));
    let mut free_steps = base();
    free_steps.spiking_mut().unwrap().slice_steps = None;
    for (name, c) in [
        ("zero", zero),
        ("signed", signed),
        ("learnt", learnt),
        ("free steps", free_steps),
    ] {
        let err = c.validate().unwrap_err().to_string();
        assert!(err.contains("carry_intervals"), "{name}: {err}");
    }
    let dir = tempfile::tempdir().unwrap();
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/default.toml");
    let overlay = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, format!("base = {shipped:?}\n[net]\n{text}")).unwrap();
        TrainConfig::from_file(&p)
    };
    // The shipped analog readout is refused with carried membranes (tests/readout.rs).
    let ok = overlay("ok.toml", "analog_readout = false\ncarry_intervals = 2\n").unwrap();
    assert_eq!(ok.net.carry_intervals(), Some(2));
    let err = overlay(
        "twin.toml",
        "kind = \"analog\"\nanalog_readout = false\ncarry_intervals = 2\n",
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("twin.toml") && err.contains("carry_intervals"),
        "{err}"
    );
}
