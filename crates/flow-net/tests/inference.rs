//! The network at inference: architecture cost, padding invariance, dense vs
//! event-driven agreement (the shipped network's too), the event gate, drain steps and
//! the evaluation's FWL.
#![allow(clippy::unwrap_used)]

use common::{on_grid, spikes};
use flow_net::data::{DataConfig, Sequence};
use flow_net::eval::{Engine, Predictor, protocol_for};
use flow_net::train::Trainer;
use flow_net::{FlowNet, Kind, NetConfig};
use lif_core::Reset;

mod common;
use common::*;

#[test]
fn the_paper_preset_costs_what_the_worked_example_says() {
    let net = FlowNet::new(NetConfig::paper(), 1).unwrap();
    // 3x3 convs 2->32, 32->64, 64->128, 128->256, 256->256, 384->128, 192->64, 96->32 and
    // a 1x1 32->2 head at 256 x 256 (PROTOCOL.md).
    let px = |d: usize| (256 / d) * (256 / d);
    let want = 9 * (2 * 32 * px(1) + 32 * 64 * px(2) + 64 * 128 * px(4) + 128 * 256 * px(8))
        + 9 * (256 * 256 * px(8) + 384 * 128 * px(4) + 192 * 64 * px(2) + 96 * 32 * px(1))
        + 32 * 2 * px(1);
    assert_eq!(net.dense_macs(256, 256), want as u64);
    assert!((net.dense_macs(256, 256) as f64 / 1e9 - 6.99).abs() < 0.01);
}

#[test]
fn empty_steps_change_nothing_in_front_and_only_the_leaky_head_at_the_end() {
    let (h, w) = (16, 24);
    let x = spikes(5, h, w, 0.2, 9);
    let pad = |front: usize, back: usize| {
        let mut p = vec![0f32; front * 2 * h * w];
        p.extend_from_slice(&x);
        p.resize(p.len() + back * 2 * h * w, 0.0);
        p
    };
    for head_decay in [None, Some(0.8)] {
        let mut cfg = tiny_net(Kind::Spiking);
        cfg.spiking_mut().unwrap().lif.v_th = 0.3;
        cfg.head_decay = head_decay;
        let net = FlowNet::new(cfg, 3).unwrap();
        let a = net.predict_dense(&x, 5, h, w).unwrap();
        let b = net.predict_dense(&pad(3, 0), 8, h, w).unwrap();
        assert!(
            a.iter().any(|v| *v != 0.0),
            "the network must produce some flow"
        );
        assert_eq!(a, b, "head_decay {head_decay:?}");
        // Empty steps at the end: with the hard reset no neuron fires once the input
        // stops, so the plain integrator keeps its sum and the leaky one decays; only a
        // head with a leaky group tells early spikes from late ones.
        let mut cfg = net.config.clone();
        cfg.spiking_mut().unwrap().lif.reset = Reset::Hard;
        let net = FlowNet::from_params(cfg, net.params.clone()).unwrap();
        let a = net.predict_dense(&x, 5, h, w).unwrap();
        let c = net.predict_dense(&pad(0, 3), 8, h, w).unwrap();
        assert_eq!(a == c, head_decay.is_none(), "head_decay {head_decay:?}");
    }
}

#[test]
fn dense_and_event_driven_inference_agree() {
    let (h, w) = (24, 32);
    let x = spikes(6, h, w, 0.15, 2);
    let active = lif_core::conv::active(&x);
    // Exactly, when every sum is exact: weights on a 1/64 grid, hard reset with τ = 0.5
    // (and a leaky head group decaying by 0.5, or the input in 4 temporal channels per
    // polarity, each spike routed by its step).
    // Also with the steps grouped into fewer network steps (`slice_steps`).
    for (head_decay, bins, slice_steps) in [
        (None, 1, None),
        (Some(0.5), 1, None),
        (None, 4, None),
        (None, 3, Some(1)),
        (None, 2, Some(2)),
    ] {
        let mut cfg = tiny_net(Kind::Spiking);
        cfg.spiking_mut().unwrap().lif.reset = Reset::Hard;
        cfg.spiking_mut().unwrap().lif.v_th = 0.4;
        cfg.head_decay = head_decay;
        cfg.input_bins = bins;
        cfg.spiking_mut().unwrap().slice_steps = slice_steps;
        let net = on_grid(FlowNet::new(cfg, 5).unwrap());
        let dense = net.predict_dense(&x, 6, h, w).unwrap();
        let mut ev = flow_net::EventNet::new(&net, h, w).unwrap();
        let sparse = ev.run(&active, 6).unwrap();
        assert!(dense.iter().any(|v| *v != 0.0));
        assert_eq!(
            dense, sparse,
            "head_decay {head_decay:?}, bins {bins}, slice_steps {slice_steps:?}"
        );
        assert_eq!(ev.steps as usize, slice_steps.unwrap_or(6));
        assert!(
            ev.output_spikes.iter().all(|&s| s > 0),
            "{:?}",
            ev.output_spikes
        );
    }
    // Closely, with the paper's reset and unrounded weights.
    let mut cfg = tiny_net(Kind::Spiking);
    cfg.spiking_mut().unwrap().lif.v_th = 0.4;
    let net = FlowNet::new(cfg, 6).unwrap();
    let dense = net.predict_dense(&x, 6, h, w).unwrap();
    let sparse = flow_net::EventNet::new(&net, h, w)
        .unwrap()
        .run(&active, 6)
        .unwrap();
    let scale = dense
        .iter()
        .map(|v| v.abs())
        .fold(0.0f32, f32::max)
        .max(1e-6);
    let off = dense
        .iter()
        .zip(&sparse)
        .filter(|(a, b)| (*a - *b).abs() > 1e-3 * scale)
        .count();
    assert!(
        off * 100 <= dense.len(),
        "{off} of {} values differ",
        dense.len()
    );
    // The predictor's two engines report the same spike counts for the energy table.
    let mut pd = Predictor::new(&net, Engine::Dense, h, w).unwrap();
    let mut pe = Predictor::new(&net, Engine::EventDriven, h, w).unwrap();
    pd.slice(&active, 6, 6000).unwrap();
    pe.slice(&active, 6, 6000).unwrap();
    assert_eq!(pd.input_spikes[0], pe.input_spikes[0]);
    assert_eq!(pd.input_spikes[0], active.len() as f64);
    let (ed, ee) = (pd.energy().unwrap(), pe.energy().unwrap());
    assert!(
        (ed.snn_ops - ee.snn_ops).abs() <= 0.05 * ed.snn_ops,
        "{ed:?} vs {ee:?}"
    );
    assert!(ed.cnn_ops > ed.snn_ops);
}

#[test]
fn the_event_gate_scales_the_flow_by_the_event_pixels_near_it_on_both_engines_and_in_training() {
    use flow_net::config::EventGate;
    let (h, w, steps) = (24, 32, 6);
    let hw = h * w;
    // Events in the left 10 columns only, so the right of the image has none.
    let mut x = spikes(steps, h, w, 0.2, 2);
    for (i, v) in x.iter_mut().enumerate() {
        if i % w >= 10 {
            *v = 0.0;
        }
    }
    let active = lif_core::conv::active(&x);
    let gate = EventGate {
        radius: 2,
        events: 6.0,
    };
    // The factors by brute force: event pixels within the 5 x 5 window, over 6, at most 1.
    let fired: Vec<bool> = (0..hw)
        .map(|p| (0..2 * steps).any(|c| x[c * hw + p] != 0.0))
        .collect();
    let want: Vec<f32> = (0..hw)
        .map(|p| {
            let (py, px) = ((p / w) as i64, (p % w) as i64);
            let n = (0..hw)
                .filter(|&q| {
                    let (qy, qx) = ((q / w) as i64, (q % w) as i64);
                    fired[q] && (qy - py).abs() <= 2 && (qx - px).abs() <= 2
                })
                .count();
            (n as f32 / 6.0).min(1.0)
        })
        .collect();
    assert_eq!(gate.factors(&fired, h, w), want);
    assert!(want.contains(&0.0) && want.contains(&1.0));
    assert!(want.iter().any(|g| *g > 0.0 && *g < 1.0));
    for kind in [Kind::Spiking, Kind::Analog] {
        let mut cfg = tiny_net(kind);
        if let Some(s) = cfg.spiking_mut() {
            (s.lif.reset, s.lif.v_th) = (Reset::Hard, 0.4);
        }
        let plain = on_grid(FlowNet::new(cfg, 5).unwrap());
        let mut cfg = plain.config.clone();
        cfg.event_gate = Some(gate);
        let gated = FlowNet::from_params(cfg, plain.params.clone()).unwrap();
        let f0 = plain.predict_dense(&x, steps, h, w).unwrap();
        let f1 = gated.predict_dense(&x, steps, h, w).unwrap();
        for c in 0..2 {
            for p in 0..hw {
                assert_eq!(f1[c * hw + p], f0[c * hw + p] * want[p], "{kind:?} {c} {p}");
            }
        }
        // The decoder spreads flow where no event is; the gate takes it away.
        assert!((0..hw).any(|p| want[p] == 0.0 && f0[p] != 0.0), "{kind:?}");
        assert!((0..hw).any(|p| want[p] == 1.0 && f1[p] != 0.0), "{kind:?}");
        if kind == Kind::Spiking {
            let mut ev = flow_net::EventNet::new(&gated, h, w).unwrap();
            assert_eq!(ev.run(&active, steps).unwrap(), f1);
        }
        // Training: the gradient is the plain network's with the loss weighted by the
        // factors.
        let grad = |net: &FlowNet, weigh: bool| {
            let mut tape = stbp_autograd::Tape::new();
            let vars = net.params.bind(&mut tape);
            let input = net.input(&x, steps, &[steps], h, w).unwrap();
            let xv = tape.leaf(input, false);
            let mut flow = net.forward(&mut tape, &vars, xv, steps).unwrap().flow;
            if weigh {
                let mut g = want.clone();
                g.extend_from_slice(&want);
                let g = tape.leaf(stbp_autograd::Tensor::new(&[1, 2, h, w], g).unwrap(), false);
                flow = tape.mul(flow, g).unwrap();
            }
            let loss = tape.sum(flow);
            let grads = tape.backward(loss).unwrap();
            (0..vars.len())
                .map(|i| grads.get(vars[i]).unwrap().data().to_vec())
                .collect::<Vec<_>>()
        };
        let g1 = grad(&gated, false);
        assert_eq!(g1, grad(&plain, true), "{kind:?}");
        assert_ne!(g1, grad(&plain, false), "{kind:?}");
    }
    // The evaluation's table names the gate a network ran with.
    let rec = recording(15, 0.3);
    let seq = Sequence::from_recording("t", &rec, DataConfig::default()).unwrap();
    let cfg = protocol_for("synthetic", "t", 1);
    let mut net = tiny_net(Kind::Spiking);
    let table = |net: &NetConfig| {
        let net = FlowNet::new(net.clone(), 1).unwrap();
        let r = flow_net::eval::evaluate(
            &net,
            &seq,
            Engine::EventDriven,
            &cfg,
            Some(2),
            &flow_net::progress::Quiet,
        )
        .unwrap();
        flow_net::eval::table1_markdown(&[r])
    };
    assert!(!table(&net).contains("gate"));
    net.event_gate = Some(gate);
    assert!(table(&net).contains("| Spiking, event gate 2:6 |"));
    // A gate needs a positive, finite number of events.
    for bad in [0.0, -1.0, f32::NAN, f32::INFINITY] {
        let mut cfg = tiny_net(Kind::Spiking);
        cfg.event_gate = Some(EventGate {
            radius: 1,
            events: bad,
        });
        assert!(FlowNet::new(cfg, 1).is_err(), "events {bad}");
    }
}

#[test]
fn event_driven_inference_refuses_the_analog_twin_and_bad_sizes() {
    let net = FlowNet::new(tiny_net(Kind::Analog), 1).unwrap();
    assert!(flow_net::EventNet::new(&net, 32, 32).is_err());
    let net = FlowNet::new(tiny_net(Kind::Spiking), 1).unwrap();
    assert!(flow_net::EventNet::new(&net, 30, 32).is_err());
    let mut ev = flow_net::EventNet::new(&net, 16, 16).unwrap();
    assert!(ev.run(&[5 * 2 * 256], 5).is_err());
    // The analog twin runs densely on counts.
    let f = net
        .predict_dense(&spikes(3, 16, 16, 0.1, 1), 3, 16, 16)
        .unwrap();
    assert_eq!(f.len(), 2 * 16 * 16);
}

#[test]
fn the_shipped_network_infers_the_same_flow_dense_and_event_driven() {
    let stem = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../weights/default");
    let t = Trainer::resume(&stem).unwrap();
    let rec = recording(16, 0.2);
    let seq = Sequence::from_recording("t", &rec, t.config.data).unwrap();
    let (h, w) = (seq.height, seq.width);
    let mut dense = Predictor::new(&t.net, Engine::Dense, h, w).unwrap();
    let mut event = Predictor::new(&t.net, Engine::EventDriven, h, w).unwrap();
    let mut n = 0;
    for c in seq.samples.iter().flat_map(|s| s.slices.iter()).take(6) {
        let a = dense.slice(&c.active, c.steps, c.t1 - c.t0).unwrap();
        let b = event.slice(&c.active, c.steps, c.t1 - c.t0).unwrap();
        let scale = a.iter().map(|v| v.abs()).fold(0.0f32, f32::max).max(1e-6);
        let off = a
            .iter()
            .zip(&b)
            .filter(|(x, y)| (*x - *y).abs() > 1e-3 * scale)
            .count();
        assert!(
            off * 100 <= a.len(),
            "{off} of {} flow values differ",
            a.len()
        );
        n += 1;
    }
    assert!(n > 0);
    assert_eq!(dense.input_spikes[0], event.input_spikes[0]);
}

#[test]
fn drain_steps_are_empty_steps_after_the_slice_dense_event_driven_and_in_training() {
    let (h, w) = (24, 32);
    let x = spikes(6, h, w, 0.15, 2);
    let active = lif_core::conv::active(&x);
    // Integrate-and-fire neurons with reset by subtraction, weights on a 1/64 grid so
    // that dense and event-driven sums are exact.
    let mut cfg = tiny_net(Kind::Spiking);
    cfg.spiking_mut().unwrap().lif.tau = 1.0;
    cfg.spiking_mut().unwrap().lif.reset = Reset::Soft;
    cfg.spiking_mut().unwrap().lif.v_th = 0.4;
    let plain = on_grid(FlowNet::new(cfg.clone(), 5).unwrap());
    let mut drained_cfg = cfg.clone();
    drained_cfg.spiking_mut().unwrap().drain_steps = 4;
    let drained = FlowNet::from_params(drained_cfg, plain.params.clone()).unwrap();
    // The same as four empty steps written after the slice's own.
    let mut padded = x.clone();
    padded.resize(x.len() + 4 * 2 * h * w, 0.0);
    let a = drained.predict_dense(&x, 6, h, w).unwrap();
    assert_eq!(a, plain.predict_dense(&padded, 10, h, w).unwrap());
    // Charge still held when the slice ends fires in them and reaches the head.
    assert_ne!(a, plain.predict_dense(&x, 6, h, w).unwrap());
    // Event-driven inference runs them too, and counts them as steps run.
    let ev = flow_net::EventNet::new(&drained, h, w)
        .unwrap()
        .run(&active, 6)
        .unwrap();
    assert_eq!(a, ev);
    for engine in [Engine::Dense, Engine::EventDriven] {
        let mut pred = Predictor::new(&drained, engine, h, w).unwrap();
        pred.slice(&active, 6, 6000).unwrap();
        assert_eq!(pred.steps, 10);
    }
    // Training: the forward pass on the tape runs them and passes a gradient through.
    let mut tape = stbp_autograd::Tape::new();
    let vars = drained.params.bind(&mut tape);
    let input = tape.leaf(drained.input(&x, 6, &[6], h, w).unwrap(), false);
    let out = drained.forward(&mut tape, &vars, input, 6).unwrap();
    assert_eq!(out.step_samples, 10);
    assert_eq!(tape.value(out.flow).data(), &a[..]);
    let sq = tape.mul(out.flow, out.flow).unwrap();
    let l = tape.sum(sq);
    let g = tape.backward(l).unwrap();
    assert!(g.get(vars[0]).unwrap().data().iter().any(|v| *v != 0.0));
    // The analog twin runs one pass: no drain steps.
    let drained_text = toml::to_string(&drained.config).unwrap();
    let twin = drained_text.replace("kind = \"spiking\"", "kind = \"analog\"");
    let e = toml::from_str::<NetConfig>(&twin).unwrap_err().to_string();
    assert!(e.contains("drain_steps"), "{e}");
    // A configuration without the field reads as none.
    let text = toml::to_string(&plain.config).unwrap();
    assert!(!text.contains("drain_steps"));
    let back: NetConfig = toml::from_str(&drained_text).unwrap();
    assert_eq!(back.drain_steps(), 4);
}

/// The evaluation scores FWL and RSAT of the prediction and of the ground truth: zero flow
/// at exactly 1 and 1, the ground truth's the same whatever is predicted, and the ground
/// truth predicted (zero in its holes) scores FWL above 1 and RSAT below.
#[test]
fn evaluation_reports_fwl_and_rsat_of_the_prediction_and_the_truth() {
    let sim = dvs_sim::Simulation::preset("room-flying", 96, 72, 7, 0.3, |_| {}).unwrap();
    let seq = Sequence::from_recording("t", &sim.to_recording("t"), DataConfig::default()).unwrap();
    let cfg = protocol_for("synthetic", "t", 1);
    let chosen = flow_net::eval::chosen(&seq, None);
    let (h, w) = (seq.height, seq.width);
    let zero = flow_net::eval::score(&seq, &cfg, &chosen, &flow_net::progress::Quiet, |_| {
        Ok(vec![0.0; 2 * h * w])
    })
    .unwrap();
    let (f0, r0) = zero.warp.unwrap();
    assert!(
        (f0 - 1.0).abs() < 1e-12 && (r0 - 1.0).abs() < 1e-12,
        "{f0} {r0}"
    );
    let truth = flow_net::eval::score(&seq, &cfg, &chosen, &flow_net::progress::Quiet, |s| {
        let Ok((u, v)) = flow_eval::gt::gt_for_window(&seq.gt, s.t0, s.t1).unwrap() else {
            return Ok(vec![0.0; 2 * h * w]);
        };
        Ok(u.iter()
            .chain(v.iter())
            .map(|x| if x.is_finite() { *x } else { 0.0 })
            .collect())
    })
    .unwrap();
    assert_eq!(truth.warp_gt, zero.warp_gt);
    let (fg, rg) = truth.warp_gt.unwrap();
    let (fp, rp) = truth.warp.unwrap();
    assert!(fg > 1.0 && rg < 1.0, "GT: FWL {fg}, RSAT {rg}");
    assert!(fp > 1.0 && rp < 1.0, "GT predicted: FWL {fp}, RSAT {rp}");
}
