//! The spike-count twin and its conversion: whole counts and their gradient, signed
//! neurons, activity calibration, runs started from a converted twin.
#![allow(clippy::unwrap_used)]

use common::{on_grid, spikes};
use flow_net::eval::{Engine, Predictor};
use flow_net::train::{TrainConfig, Trainer};
use flow_net::{FlowNet, Kind, NetConfig};
use lif_core::Reset;

mod common;
use common::*;

#[test]
fn calibration_brings_every_spiking_layer_to_the_target_activity() {
    let (steps, h, w) = (12, 32, 32);
    let x = spikes(steps, h, w, 0.01, 5);
    let mut net = FlowNet::new(tiny_net(Kind::Spiking), 3).unwrap();
    let activity = |net: &FlowNet| -> Vec<f64> {
        let out = net.infer_dense(&x, steps, h, w).unwrap().output_spikes;
        net.layers()
            .iter()
            .zip(out)
            .map(|(l, s)| s / (steps * l.neurons(h, w)) as f64)
            .collect()
    };
    let target = 0.05;
    let before = activity(&net);
    assert!(
        before
            .iter()
            .any(|a| !(target / 2.0..target * 2.0).contains(a)),
        "the initial activities {before:?} are already near the target"
    );
    let input = net.input(&x, steps, &[steps], h, w).unwrap();
    let factors = net.calibrate(&input, steps, &[Some(target); 8]).unwrap();
    assert_eq!(factors.len(), 8);
    let after = activity(&net);
    for (l, a) in net.layers().iter().zip(&after) {
        assert!(
            (a - target).abs() < 0.25 * target,
            "{} fires at {a} after calibration, not {target} ({after:?}, factors {factors:?})",
            l.name
        );
    }
    // The head is not a spiking layer and keeps its weights.
    let fresh = FlowNet::new(tiny_net(Kind::Spiking), 3).unwrap();
    assert_eq!(net.params.get(8), fresh.params.get(8));
    assert!(net.calibrate(&input, steps, &[Some(1.5); 8]).is_err());
    assert!(net.calibrate(&input, steps, &[Some(target); 7]).is_err());
    // A layer left out keeps its weights; the others still reach their targets.
    let mut partial = fresh.clone();
    let mut targets = [Some(target); 8];
    targets[0] = None;
    let f = partial.calibrate(&input, steps, &targets).unwrap();
    assert_eq!((f[0], partial.params.get(0)), (1.0, fresh.params.get(0)));
    for (l, a) in partial.layers().iter().zip(activity(&partial)).skip(1) {
        assert!(
            (a - target).abs() < 0.25 * target,
            "{} fires at {a} after a calibration without enc0",
            l.name
        );
    }
    let mut twin = FlowNet::new(tiny_net(Kind::Analog), 3).unwrap();
    let before = twin.clone();
    let counts = twin.input(&x, steps, &[steps], h, w).unwrap();
    assert!(
        twin.calibrate(&counts, steps, &[Some(target); 8])
            .unwrap()
            .is_empty()
    );
    assert_eq!(twin, before);
}

#[test]
fn the_spike_count_twin_passes_whole_counts_and_a_straight_through_gradient() {
    let mut cfg = tiny_net(Kind::Analog).with_twin(counts(0.75, None, 1));
    cfg.init_gain = 1.5;
    let count = FlowNet::new(cfg.clone(), 3).unwrap();
    let relu = FlowNet::new(tiny_net(Kind::Analog), 3).unwrap();
    // The spiking layers' initial weights are `init_gain` times the leaky-ReLU twin's; the
    // head's are the same.
    for i in 0..count.params.len() {
        let (a, b) = (count.params.get(i).data(), relu.params.get(i).data());
        let f = if i + 1 == count.params.len() {
            1.0
        } else {
            1.5
        };
        assert!(
            a.iter()
                .zip(b)
                .all(|(x, y)| (x - f * y).abs() <= 1e-6 * y.abs().max(1.0))
        );
    }
    let (h, w, steps) = (16, 16, 6);
    let x = spikes(steps, h, w, 0.3, 5);
    let mut tape = stbp_autograd::Tape::new();
    let vars = count.params.bind(&mut tape);
    let input = tape.leaf(count.input(&x, steps, &[steps], h, w).unwrap(), false);
    let out = count.forward(&mut tape, &vars, input, steps).unwrap();
    let mut fired = 0;
    for &o in &out.layer_outputs {
        for &v in tape.value(o).data() {
            assert!(
                v >= 0.0 && v.fract() == 0.0,
                "activation {v} is not a spike count"
            );
            fired += usize::from(v > 0.0);
        }
    }
    assert!(fired > 0, "no layer fired");
    // The twin runs once per slice, so its activity is the share of non-zero activations
    // of that one pass, whatever the slice's steps.
    let active: Vec<u32> = (0..x.len() as u32)
        .filter(|i| x[*i as usize] > 0.0)
        .collect();
    let mut pd = Predictor::new(&count, Engine::Dense, h, w).unwrap();
    pd.slice(&active, steps, 6000).unwrap();
    let outputs = count.infer_dense(&x, steps, h, w).unwrap().output_spikes;
    for ((l, a), (spec, o)) in pd
        .layer_activity()
        .iter()
        .zip(count.layers().iter().zip(&outputs))
    {
        let want = o / spec.neurons(h, w) as f64;
        assert!(
            (a - want).abs() < 1e-12,
            "{l}: activity {a}, non-zero share {want}"
        );
    }
    // The staircase's own derivative is zero almost everywhere; the straight-through one
    // reaches the first layer.
    let sq = tape.mul(out.flow, out.flow).unwrap();
    let loss = tape.sum(sq);
    let g = tape.backward(loss).unwrap();
    let enc0 = g.get(vars[0]).unwrap().data();
    assert!(enc0.iter().any(|v| *v != 0.0), "no gradient reaches enc0");
    // Converted: the same weights in integrate-and-fire neurons.
    let snn = count.to_integrate_and_fire(0, false).unwrap();
    assert_eq!(snn.params, count.params);
    assert_eq!(
        (
            snn.config.kind(),
            lif(&snn.config).tau,
            lif(&snn.config).reset
        ),
        (Kind::Spiking, 1.0, Reset::Soft)
    );
    assert_eq!(snn.config.input_bins, count.config.input_bins);
    assert!(relu.to_integrate_and_fire(0, false).is_err());
    assert!(snn.to_integrate_and_fire(0, false).is_err());
    // The spiking network fires LIF spikes; the count activation is the twin's alone.
    let text = toml::to_string(&cfg).unwrap();
    assert!(text.contains("twin_activation = \"spike-count\""), "{text}");
    assert_eq!(toml::from_str::<NetConfig>(&text).unwrap(), cfg);
    let spiking = text.replace("kind = \"analog\"", "kind = \"spiking\"");
    assert!(toml::from_str::<NetConfig>(&spiking).is_err());
}

#[test]
fn signed_neurons_fire_the_spike_count_twins_counts_where_the_soft_reset_does_not() {
    // Weights on a 1/64 grid make every sum exact in any order; a threshold off the grid
    // keeps sums off its multiples (where the twin counts and a neuron, firing above it,
    // does not).
    let mut cfg = tiny_net(Kind::Analog).with_twin(counts(0.74, None, 1));
    cfg.init_gain = 1.0;
    let twin = on_grid(FlowNet::new(cfg, 3).unwrap());
    let (h, w, steps) = (16, 16, 6);
    let x = spikes(steps, h, w, 0.3, 5);
    // Each spiking layer's counts over the slice, and the flow.
    let run = |net: &FlowNet| -> (Vec<Vec<f32>>, Vec<f32>, usize) {
        let mut tape = stbp_autograd::Tape::no_grad();
        let vars = net.params.bind(&mut tape);
        let input = tape.leaf(net.input(&x, steps, &[steps], h, w).unwrap(), false);
        let out = net.forward(&mut tape, &vars, input, steps).unwrap();
        let mut negative = 0;
        let counts = out
            .layer_outputs
            .iter()
            .map(|&o| {
                let v = tape.value(o).data();
                negative += v.iter().filter(|s| **s < 0.0).count();
                let per = v.len() / (out.step_samples.max(1));
                let per = if net.config.kind() == Kind::Spiking {
                    per
                } else {
                    v.len()
                };
                flow_net::data::sum_over_steps(v, per)
            })
            .collect();
        (counts, tape.value(out.flow).data().to_vec(), negative)
    };
    let (want, want_flow, _) = run(&twin);
    assert!(
        want.iter().all(|c| c.iter().any(|v| *v > 0.0)),
        "a layer is silent"
    );
    // Enough empty steps after the slice that no neuron is still above threshold.
    let signed = twin.to_integrate_and_fire(300, true).unwrap();
    assert_eq!(lif(&signed.config).reset, Reset::Signed);
    let (got, flow, negative) = run(&signed);
    assert!(
        negative > 0,
        "no negative spike: the test does not exercise them"
    );
    for (k, (g, c)) in got.iter().zip(&want).enumerate() {
        let most = c.iter().copied().fold(0f32, f32::max);
        assert!(
            most < 300.0,
            "layer {k}: counts up to {most} saturate the 306 steps"
        );
        let wrong = g.iter().zip(c).filter(|(a, b)| a != b).count();
        assert_eq!(wrong, 0, "layer {k}: {wrong} of {} counts differ", c.len());
    }
    assert_eq!(flow, want_flow);
    // The soft reset keeps the charge a later negative input takes back.
    let soft = twin.to_integrate_and_fire(300, false).unwrap();
    let (got, _, negative) = run(&soft);
    assert_eq!(negative, 0);
    assert!(got != want, "the soft reset counted what the twin counts");
    // The event-driven engine runs signed neurons (their -1 spikes in lists of their
    // own) to the same flow: with weights on the grid, exactly.
    assert!(signed.config.runs_event_driven() && soft.config.runs_event_driven());
    let active: Vec<u32> = (0..x.len() as u32)
        .filter(|i| x[*i as usize] > 0.0)
        .collect();
    for engine in [Engine::EventDriven, Engine::Dense] {
        let mut p = Predictor::new(&signed, engine, h, w).unwrap();
        assert_eq!(
            p.slice(&active, steps, 6000).unwrap(),
            want_flow,
            "{engine:?}"
        );
    }
    // A cap of 2 spikes per neuron: the capped twin's counts, exactly, on both engines.
    let capped_cfg = twin.config.clone().with_twin(counts(0.74, Some(2), 1));
    let capped_twin = FlowNet::from_params(capped_cfg, twin.params.clone()).unwrap();
    let (want_capped, want_capped_flow, _) = run(&capped_twin);
    assert!(
        want_capped.iter().flatten().any(|v| *v == 2.0) && want.iter().flatten().any(|v| *v > 2.0),
        "the cap does not bite"
    );
    let capped = capped_twin.to_integrate_and_fire(300, true).unwrap();
    assert_eq!(lif(&capped.config).max_spikes, Some(2));
    let (got, flow, _) = run(&capped);
    assert_eq!(got, want_capped);
    assert_eq!(flow, want_capped_flow);
    let mut p = Predictor::new(&capped, Engine::EventDriven, h, w).unwrap();
    assert_eq!(p.slice(&active, steps, 6000).unwrap(), want_capped_flow);
    // Integrate-and-fire neurons cannot keep a cap.
    assert!(capped_twin.to_integrate_and_fire(300, false).is_err());
    // Four levels per threshold (and the cap at 8 spikes): the SNN fires 4 times the
    // twin's activations, and its flow is the twin's.
    let fine_cfg = twin.config.clone().with_twin(counts(0.74, Some(8), 4));
    let fine_twin = FlowNet::from_params(fine_cfg, twin.params.clone()).unwrap();
    let (want_fine, want_fine_flow, _) = run(&fine_twin);
    let fine = fine_twin.to_integrate_and_fire(300, true).unwrap();
    assert!(fine.config.runs_event_driven());
    let (got, flow, _) = run(&fine);
    let levels: Vec<Vec<f32>> = want_fine
        .iter()
        .map(|c| c.iter().map(|v| v * 4.0).collect())
        .collect();
    assert!(
        levels
            .iter()
            .flatten()
            .any(|v| v.fract() == 0.0 && v % 4.0 != 0.0),
        "no activation between two whole spike counts"
    );
    assert_eq!(got, levels);
    assert_eq!(flow, want_fine_flow);
    let mut p = Predictor::new(&fine, Engine::EventDriven, h, w).unwrap();
    assert_eq!(p.slice(&active, steps, 6000).unwrap(), want_fine_flow);
}

#[test]
fn a_run_starts_from_a_converted_spike_count_twin_when_init_names_one() {
    let d = tempfile::tempdir().unwrap();
    let mut twin_cfg = twin_train_config();
    twin_cfg.seed = 7;
    let twin = Trainer::new(twin_cfg.clone()).unwrap();
    twin.save(&flow_net::train::checkpoint_stem(d.path()))
        .unwrap();
    let converted = twin.net.to_integrate_and_fire(0, false).unwrap();
    // A spiking run whose `net` is the converted one starts from the twin's weights; the
    // run folder names its last checkpoint.
    let mut c = train_config();
    c.net = converted.config.clone();
    c.init = Some(d.path().to_path_buf());
    let t = Trainer::new(c.clone()).unwrap();
    assert!(t.net.params == twin.net.params);
    assert_eq!(t.net.config.kind(), Kind::Spiking);
    // Not the fresh weights the run's own seed would give.
    let fresh = Trainer::new(TrainConfig {
        init: None,
        ..c.clone()
    })
    .unwrap();
    assert!(fresh.net.params != t.net.params);
    // The run chooses its own empty steps after each slice.
    let mut drained = c.clone();
    drained.net.spiking_mut().unwrap().drain_steps = 2;
    let t = Trainer::new(drained).unwrap();
    assert_eq!(t.net.config.drain_steps(), 2);
    assert!(t.net.params == twin.net.params);
    // ... and signed neurons, when its `net` has them.
    let mut signed = c.clone();
    signed.net.spiking_mut().unwrap().lif.reset = Reset::Signed;
    let t = Trainer::new(signed).unwrap();
    assert_eq!(lif(&t.net.config).reset, Reset::Signed);
    assert!(t.net.params == twin.net.params);
    // An analog run may start from the twin as it is.
    let again = Trainer::new(TrainConfig {
        init: Some(flow_net::train::checkpoint_stem(d.path())),
        ..twin_cfg
    })
    .unwrap();
    assert!(again.net.params == twin.net.params);
    // A `net` that is not the checkpoint's is refused, naming the checkpoint; so is a
    // missing one.
    let mut other = c.clone();
    other.net.spiking_mut().unwrap().lif.tau = 0.5;
    let e = Trainer::new(other).err().unwrap().to_string();
    assert!(e.contains("checkpoint") && e.contains("converted"), "{e}");
    let missing = TrainConfig {
        init: Some(d.path().join("nothing")),
        ..c
    };
    let e = Trainer::new(missing).err().unwrap().to_string();
    assert!(e.contains("nothing"), "{e}");
}

#[test]
fn a_spike_count_twin_run_converts_to_a_spiking_run_that_saves_and_resumes() {
    let d = tempfile::tempdir().unwrap();
    let mut twin = Trainer::new(twin_train_config()).unwrap();
    twin.epoch = 3;
    let run = twin.to_integrate_and_fire(2, false).unwrap();
    assert_eq!(run.net.config.drain_steps(), 2);
    // The weights, epoch and log are the twin's; `net` is the converted network, in the
    // training configuration too, so that a resumed run trains the spiking network.
    assert!(run.net.params == twin.net.params);
    assert_eq!(
        run.net.config,
        twin.net.to_integrate_and_fire(2, false).unwrap().config
    );
    assert_eq!(run.config.net, run.net.config);
    assert_eq!(run.net.config.kind(), Kind::Spiking);
    assert_eq!(run.epoch, 3);
    let stem = d.path().join("if");
    run.save(&stem).unwrap();
    let back = Trainer::resume(&stem).unwrap();
    assert_eq!(back.net.config, run.net.config);
    assert!(back.net.params == twin.net.params);
    assert_eq!(back.epoch, 3);
    // A run that is not the spike-count twin's does not convert.
    let e = Trainer::new(train_config())
        .unwrap()
        .to_integrate_and_fire(0, false)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("spike-count twin"), "{e}");
}
