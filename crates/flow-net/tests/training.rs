//! Training: losses that fall, exact resume and logs, supervision, the activity
//! regulariser, weight averaging, checkpoint selection, side heads, blurred frames, and
//! the committed configs.
#![allow(clippy::unwrap_used)]

use common::spikes;
use flow_net::data::{BatchItem, DataConfig, Sequence, View};
use flow_net::eval::{self, Engine, protocol_for};
use flow_net::train::{Select, SelfSupervision, Supervision, TrainConfig, Trainer, best_stem};
use flow_net::{FlowNet, Kind};

mod common;
use common::*;

#[test]
fn training_resumes_bit_for_bit_and_writes_its_log() {
    let rec = recording(12, 0.25);
    let seqs = vec![Sequence::from_recording("t", &rec, DataConfig::default()).unwrap()];
    let val = [(seqs[0].clone(), protocol_for("synthetic", "t", 1))];
    let d = tempfile::tempdir().unwrap();
    // With a learning-rate milestone after the first epoch: the resumed run must decay too;
    // and with pixel dropout, whose draws the resumed run must repeat.
    let decayed = TrainConfig {
        lr_milestones: vec![1],
        lr_gamma: 0.1,
        event_dropout: 0.5,
        ..train_config()
    };
    assert_eq!(decayed.lr_at(0), decayed.lr);
    assert_eq!(decayed.lr_at(1), decayed.lr * 0.1);
    let mut straight = Trainer::new(decayed.clone()).unwrap();
    straight
        .train(&seqs, &val, d.path(), &flow_net::progress::Quiet)
        .unwrap();
    assert_eq!(straight.adam.lr, decayed.lr * 0.1);
    let mut constant = Trainer::new(train_config()).unwrap();
    constant
        .train(
            &seqs,
            &val,
            tempfile::tempdir().unwrap().path(),
            &flow_net::progress::Quiet,
        )
        .unwrap();
    assert_ne!(
        constant.net.params, straight.net.params,
        "the decay and the dropout change training"
    );
    let mut first = Trainer::new(TrainConfig {
        epochs: 1,
        ..decayed.clone()
    })
    .unwrap();
    let d2 = tempfile::tempdir().unwrap();
    first
        .train(&seqs, &val, d2.path(), &flow_net::progress::Quiet)
        .unwrap();
    let mut resumed = Trainer::resume(&flow_net::train::checkpoint_stem(d2.path())).unwrap();
    assert_eq!(resumed.epoch, 1);
    resumed.config.epochs = 2;
    resumed
        .train(&seqs, &val, d2.path(), &flow_net::progress::Quiet)
        .unwrap();
    assert_eq!(resumed.net.params, straight.net.params);
    assert_eq!(resumed.log.len(), 2);
    assert_eq!(resumed.log[1].train_loss, straight.log[1].train_loss);
    for f in [
        "train_log.csv",
        "train_log.json",
        "loss.png",
        "checkpoint.safetensors",
        "checkpoint.toml",
    ] {
        assert!(d.path().join(f).exists(), "{f}");
    }
    let csv = std::fs::read_to_string(d.path().join("train_log.csv")).unwrap();
    assert_eq!(csv.lines().count(), 3);
}

#[test]
fn training_lowers_the_loss_on_a_fixed_batch() {
    let rec = recording(13, 0.25);
    let seq = Sequence::from_recording("t", &rec, DataConfig::default()).unwrap();
    let cm = SelfSupervision::ContrastMaximisation;
    for (kind, objective) in [
        (Kind::Spiking, SelfSupervision::Photometric),
        (Kind::Analog, SelfSupervision::Photometric),
        (Kind::Spiking, cm),
    ] {
        let mut c = train_config();
        c.net = c.net.clone().with_kind(kind);
        c.lr = 3e-3;
        c.self_supervision = objective;
        let mut t = Trainer::new(c).unwrap();
        let items: Vec<_> = seq
            .samples
            .iter()
            .filter(|s| !s.slices.is_empty())
            .take(2)
            .map(|s| {
                let view = View {
                    h: 32,
                    w: 40,
                    ..View::full(&seq)
                };
                BatchItem::new(&seq, s, view)
            })
            .collect();
        let first = t.step(&items).unwrap().unwrap().total;
        let mut last = first;
        for _ in 0..15 {
            last = t.step(&items).unwrap().unwrap().total;
        }
        assert!(
            last < first,
            "{kind:?} {objective:?}: loss {first} -> {last}"
        );
        // Contrast maximisation scores the mean squared average timestamp of the hit
        // pixels (about 1/4 to 1/3 per warp and polarity): 0.5 to 1.5 for both warps,
        // where the photometric sum here is in the hundreds.
        if objective == cm {
            assert!((0.5..1.5).contains(&first), "{objective:?}: loss {first}");
        }
    }
    let mut c = train_config();
    c.self_supervision = cm;
    c.net.side_heads = Some(0.5);
    let e = Trainer::new(c).unwrap_err();
    assert!(e.to_string().contains("side_heads"), "{e}");
}

#[test]
fn a_step_returns_the_gradients_it_applies() {
    // Adam's first step moves each weight by lr g / (|g| + eps): by lr against the sign of
    // the gradient wherever it is well above eps. So the returned gradients must be the
    // applied ones, weight by weight.
    let rec = recording(13, 0.25);
    let seq = Sequence::from_recording("t", &rec, DataConfig::default()).unwrap();
    let mut t = Trainer::new(train_config()).unwrap();
    let lr = t.config.lr;
    let before = t.net.params.clone();
    let items: Vec<_> = seq
        .samples
        .iter()
        .filter(|s| !s.slices.is_empty())
        .take(2)
        .map(|s| BatchItem::new(&seq, s, View::full(&seq)))
        .collect();
    let (_, grads) = t.step_with_gradients(&items).unwrap().unwrap();
    assert_eq!(grads.len(), before.len());
    let mut checked = 0;
    for (i, g) in grads.iter().enumerate() {
        let g = g.as_ref().expect("every weight gets a gradient");
        let (w0, w1) = (before.get(i).data(), t.net.params.get(i).data());
        for k in 0..g.len() {
            if g.data()[k].abs() > 1e-5 {
                let moved = w1[k] - w0[k];
                let want = -lr * g.data()[k].signum();
                assert!(
                    (moved - want).abs() < 1e-2 * lr,
                    "{}[{k}]: {moved} vs {want}",
                    before.name(i)
                );
                checked += 1;
            }
        }
    }
    assert!(checked > 100, "only {checked} weights with a gradient");
}

#[test]
fn supervised_training_scores_the_ground_truth_through_each_view_and_lowers_it() {
    let rec = recording(13, 0.25);
    let seq = Sequence::from_recording("t", &rec, DataConfig::default()).unwrap();
    let mut c = train_config();
    c.net = c.net.clone().with_kind(Kind::Analog);
    c.lr = 3e-3;
    c.supervision = Supervision::AllPixels;
    let mut t = Trainer::new(c).unwrap();
    // Two samples, one seen flipped and transposed.
    let view = View {
        h: 32,
        w: 32,
        ..View::full(&seq)
    };
    let turned = View {
        x0: 8,
        flip_x: true,
        transpose: true,
        ..view
    };
    let items: Vec<_> = seq
        .samples
        .iter()
        .filter(|s| !s.slices.is_empty())
        .take(2)
        .zip([view, turned])
        .map(|(s, v)| BatchItem::new(&seq, s, v))
        .collect();
    // The loss is the mean |flow - gt| over the views' pixels, the ground truth carried
    // through each view; the photometric term is still reported.
    // With `EventPixels`, over the pixels where the sample's slices have an event.
    let base = t.config.objective();
    // With `weights`, u's and v's entries weighted so, the sum over the weights' sum.
    let weighted_l1 = |net: &FlowNet, supervision: Supervision, weights: [f32; 2]| {
        let objective = flow_net::train::Objective {
            supervision,
            supervision_weights: weights,
            ..base.clone()
        };
        let mut tape = stbp_autograd::Tape::no_grad();
        let vars = net.params.bind(&mut tape);
        let flow_net::train::BatchTerms {
            loss: l, flow: f, ..
        } = flow_net::train::batch_loss(net, &mut tape, &vars, &items, &objective)
            .unwrap()
            .unwrap();
        let flow = tape.value(f).data().to_vec();
        let (mut want, mut n, mut weight) = (0.0f64, 0usize, 0.0f64);
        for (
            b,
            &BatchItem {
                seq: sq,
                sample: s,
                view: v,
            },
        ) in items.iter().enumerate()
        {
            let (u, w) = sq.ground_truth(s).unwrap().unwrap();
            let g = v.flow(&u, &w);
            let plane = v.h * v.w;
            let mut fired = vec![supervision == Supervision::AllPixels; plane];
            for c in &s.slices {
                for a in v.spikes(c, sq.height, sq.width, 0) {
                    fired[a as usize % plane] = true;
                }
            }
            let p = &flow[b * g.len()..(b + 1) * g.len()];
            for (i, (a, b)) in p.iter().zip(&g).enumerate() {
                if fired[i % plane] {
                    let w = f64::from(weights[i / plane]);
                    want += w * f64::from((a - b).abs());
                    n += 1;
                    weight += w;
                }
            }
        }
        assert!(n > 0 && n <= flow.len());
        if supervision == Supervision::EventPixels {
            assert!(
                n < flow.len() / 2,
                "{n} of {} entries at events",
                flow.len()
            );
        }
        want /= weight;
        let got = f64::from(tape.value(l.total).data()[0]);
        assert!(
            (got - want).abs() < 1e-4 * want,
            "loss {got}, mean L1 {want}"
        );
        assert!(tape.value(l.photometric).data()[0] > 0.0);
        got
    };
    let l1_of = |net: &FlowNet, supervision| weighted_l1(net, supervision, [1.0, 1.0]);
    let l1 = |net: &FlowNet| l1_of(net, Supervision::AllPixels);
    // v alone, and u counted a quarter: each a different figure from the plain L1.
    let plain = l1_of(&t.net, Supervision::EventPixels);
    for weights in [[0.0, 1.0], [0.25, 1.0]] {
        let got = weighted_l1(&t.net, Supervision::EventPixels, weights);
        assert!(
            (got - plain).abs() > 1e-4 * plain,
            "{weights:?}: {got} vs {plain}"
        );
    }
    let first = l1(&t.net);
    let s0 = t.step(&items).unwrap().unwrap().total;
    assert!((s0 - first).abs() < 1e-6 * first, "{s0} vs {first}");
    for _ in 0..15 {
        t.step(&items).unwrap();
    }
    let last = l1(&t.net);
    assert!(
        last < 0.9 * first,
        "L1 to the ground truth {first} -> {last}"
    );
    // A world without ground truth is refused, and the error names it.
    let mut bare = seq.clone();
    bare.name = "no-gt".into();
    bare.gt.clear();
    let err = t
        .train(
            &[bare],
            &[],
            tempfile::tempdir().unwrap().path(),
            &flow_net::progress::Quiet,
        )
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("no-gt") && err.contains("ground-truth"),
        "{err}"
    );
}

#[test]
fn the_activity_regulariser_adds_the_mean_firing_rate_and_training_lowers_it() {
    let (seq, view) = per_frame_sequence(17);
    let items = two_single_slice_items(&seq, view);
    assert_eq!(items.len(), 2, "two samples of one slice");
    let mut c = train_config();
    c.net.spiking_mut().unwrap().lif.v_th = 0.4;
    c.lr = 1e-2;
    c.activity = 10.0;
    c.photometric_mean = true;
    let mut t = Trainer::new(c).unwrap();
    let loss = t.config.loss();
    // The penalty is the firing rate of the spiking layers, averaged over them.
    let rate_and_gap = |net: &FlowNet| {
        let mut tape = stbp_autograd::Tape::no_grad();
        let vars = net.params.bind(&mut tape);
        let with_rate = flow_net::train::Objective {
            activity: 1.0,
            ..loss.into()
        };
        let flow_net::train::BatchTerms { loss: with, .. } =
            flow_net::train::batch_loss(net, &mut tape, &vars, &items, &with_rate)
                .unwrap()
                .unwrap();
        let flow_net::train::BatchTerms { loss: without, .. } =
            flow_net::train::batch_loss(net, &mut tape, &vars, &items, &loss.into())
                .unwrap()
                .unwrap();
        let out = first_slot_forward(net, &mut tape, &vars, &items);
        let rates: Vec<f64> = out
            .layer_outputs
            .iter()
            .map(|&o| {
                let v = tape.value(o);
                v.data().iter().map(|&s| s as f64).sum::<f64>() / v.len() as f64
            })
            .collect();
        let rate = rates.iter().sum::<f64>() / rates.len() as f64;
        let gap = tape.value(with.total).data()[0] - tape.value(without.total).data()[0];
        (rate, gap as f64)
    };
    let (before, gap) = rate_and_gap(&t.net);
    assert!(before > 0.01, "the layers fire: {before}");
    assert!(
        (gap - before).abs() < 1e-5,
        "penalty {gap} vs rate {before}"
    );
    for _ in 0..20 {
        t.step(&items).unwrap();
    }
    let (after, _) = rate_and_gap(&t.net);
    assert!(after < 0.5 * before, "firing rate {before} -> {after}");
    // With `activity_from`, the regulariser waits for its epoch.
    let mut late = t.config.clone();
    late.activity_from = 1;
    assert_eq!(late.objective_at(0).activity, 0.0);
    assert_eq!(late.objective_at(1).activity, 10.0);
    let lambda = late.lambda as f64;
    let l = Trainer::new(late).unwrap().step(&items).unwrap().unwrap();
    let unregularised = l.photometric + lambda * l.smoothness;
    assert!((l.total - unregularised).abs() < 1e-6, "{l:?}");
    // With `activity_layers`, the penalty is the mean rate of the layers named alone.
    let mut only = t.config.clone();
    only.activity_layers = Some(vec!["enc0".into(), "dec3".into()]);
    // The loss with the regulariser at 1 under `config`'s coverage, less the loss without.
    let penalty = |config: &TrainConfig| {
        let mut tape = stbp_autograd::Tape::no_grad();
        let vars = t.net.params.bind(&mut tape);
        let objective = flow_net::train::Objective {
            activity: 1.0,
            ..config.objective()
        };
        let total = |tape: &mut stbp_autograd::Tape, o: &flow_net::train::Objective| {
            let flow_net::train::BatchTerms { loss: l, .. } =
                flow_net::train::batch_loss(&t.net, tape, &vars, &items, o)
                    .unwrap()
                    .unwrap();
            tape.value(l.total).data()[0] as f64
        };
        total(&mut tape, &objective) - total(&mut tape, &loss.into())
    };
    let gap = penalty(&only);
    let mut tape = stbp_autograd::Tape::no_grad();
    let vars = t.net.params.bind(&mut tape);
    let out = first_slot_forward(&t.net, &mut tape, &vars, &items);
    let rate = |i: usize| {
        let v = tape.value(out.layer_outputs[i]);
        v.data().iter().map(|&s| s as f64).sum::<f64>() / v.len() as f64
    };
    let want = (rate(0) + rate(7)) / 2.0;
    let count = |i: usize| tape.value(out.layer_outputs[i]).len() as f64;
    // enc0 and enc3 (four times fewer neurons at an eighth of the resolution, twice the
    // channels): their mean rate and their spikes per neuron differ.
    let spikes_per_neuron = (rate(0) * count(0) + rate(3) * count(3)) / (count(0) + count(3));
    let mean_rate = (rate(0) + rate(3)) / 2.0;
    assert!(
        (gap - want).abs() < 1e-5,
        "penalty {gap} vs enc0 and dec3's {want}"
    );
    // Weighted by neurons, the penalty is spikes over neurons across the layers covered
    // (the energy figure), not the layers' mean rate.
    only.activity_layers = Some(vec!["enc0".into(), "enc3".into()]);
    only.activity_weighting = flow_net::train::ActivityWeighting::Neurons;
    let gap = penalty(&only);
    assert!(
        (gap - spikes_per_neuron).abs() < 1e-5,
        "penalty {gap} vs enc0 and enc3's spikes per neuron {spikes_per_neuron}"
    );
    assert!(
        (mean_rate - spikes_per_neuron).abs() > 1e-4,
        "the two weightings differ here: {mean_rate} {spikes_per_neuron}"
    );
    // With `activity_target`, the penalty is the rate above the target, and none below.
    only.activity_target = (spikes_per_neuron / 2.0) as f32;
    let above = penalty(&only);
    assert!(
        (above - spikes_per_neuron / 2.0).abs() < 1e-5,
        "penalty {above} vs half the rate {spikes_per_neuron}"
    );
    only.activity_target = (spikes_per_neuron * 1.5) as f32;
    assert_eq!(penalty(&only), 0.0, "below the target");
    only.activity_target = 1.0;
    let e = Trainer::new(only.clone()).unwrap_err();
    assert!(e.to_string().contains("activity_target"), "{e}");
    only.activity_target = 0.0;
    // With `activity_scales`, a layer's share is weighed by its factor.
    only.activity_scales = [("enc3".to_string(), 3.0)].into();
    let scaled = penalty(&only);
    let want = (rate(0) * count(0) + 3.0 * rate(3) * count(3)) / (count(0) + count(3));
    assert!(
        (scaled - want).abs() < 1e-5,
        "penalty {scaled} vs enc3 weighed thrice {want}"
    );
    assert!(
        (scaled - spikes_per_neuron).abs() > 1e-4,
        "the factor counts"
    );
    only.activity_scales = [("enc3".to_string(), -1.0)].into();
    let e = Trainer::new(only.clone()).unwrap_err();
    assert!(e.to_string().contains("enc3"), "{e}");
    only.activity_scales = [("head".to_string(), 2.0)].into();
    let e = Trainer::new(only.clone()).unwrap_err();
    assert!(e.to_string().contains("head"), "{e}");
    only.activity_scales.clear();
    // Weighted as the energy analysis counts, the penalty is the figure `spikeflow energy`
    // reports less the network input's share: every spike entering a layer (an upsampled
    // one four times) over every layer's input neurons.
    only.activity_layers = None;
    only.activity_weighting = flow_net::train::ActivityWeighting::Energy;
    let gap = penalty(&only);
    let rows = (flow_net::data::batch(&items).slots[0].steps * 2) as f64;
    let inputs: f64 = t
        .net
        .energy_layers(32, 40)
        .iter()
        .map(|l| l.inputs() as f64)
        .sum();
    let entering: f64 = out.input_spikes[1..].iter().sum();
    let want = entering / (inputs * rows);
    assert!(
        (gap - want).abs() < 1e-5,
        "penalty {gap} vs the energy figure less the input's {want}"
    );
    // The batch's activity is that figure with the input's share: `spikeflow energy`'s.
    let mut tape2 = stbp_autograd::Tape::no_grad();
    let vars2 = t.net.params.bind(&mut tape2);
    let objective = flow_net::train::Objective {
        activity: 1.0,
        ..only.objective()
    };
    let terms = flow_net::train::batch_loss(&t.net, &mut tape2, &vars2, &items, &objective)
        .unwrap()
        .unwrap();
    let figure = out.input_spikes.iter().sum::<f64>() / (inputs * rows);
    let got = f64::from(terms.activity.unwrap());
    assert!(
        (got - figure).abs() < 1e-6 && out.input_spikes[0] > 0.0,
        "activity {got} vs the energy figure {figure}"
    );
    only.activity_weighting = flow_net::train::ActivityWeighting::Neurons;
    only.activity_layers = Some(vec!["enc9".into()]);
    let e = Trainer::new(only).unwrap_err();
    assert!(e.to_string().contains("enc9"), "{e}");
}

/// With `activity_budget`, the regulariser's weight moves by `exp(gain (a / B - 1))`
/// after each epoch, from what that epoch's batches fired; the log holds both, a resumed
/// run takes the weight up from it, and a budget it cannot serve is refused.
/// Ternary neurons' `-1` spikes cost as `+1` spikes do: the regulariser's rate is the
/// mean of `|o|`, not of the net count, which they would lower.
#[test]
fn the_activity_regulariser_counts_ternary_neurons_negative_spikes() {
    let mut c = train_config();
    c.net.spiking_mut().unwrap().lif.v_th = 0.4;
    c.net.spiking_mut().unwrap().lif.reset = lif_core::Reset::Ternary;
    the_activity_regulariser_counts_negative_outputs(c);
}

/// The sigmoid twin's units below rest are negative (its activation less its value at
/// rest): they cost too, or the regulariser would pay the twin to push every unit below
/// rest (a run with an activity budget did so, its loss falling below zero).
#[test]
fn the_activity_regulariser_counts_the_sigmoid_twins_units_below_rest() {
    let mut c = train_config();
    c.net = c.net.clone().with_twin(flow_net::Activation::Sigmoid {
        v_th: 0.4,
        width: 1.0,
    });
    the_activity_regulariser_counts_negative_outputs(c);
}

/// The penalty at weight 1 is the layers' mean `|o|` on the first slot, not their mean
/// `o`, and some `o` are negative.
fn the_activity_regulariser_counts_negative_outputs(mut c: TrainConfig) {
    let (seq, view) = per_frame_sequence(17);
    let items = two_single_slice_items(&seq, view);
    c.photometric_mean = true;
    let t = Trainer::new(c).unwrap();
    let loss = t.config.loss();
    let mut tape = stbp_autograd::Tape::no_grad();
    let vars = t.net.params.bind(&mut tape);
    let total = |tape: &mut stbp_autograd::Tape, activity: f32| {
        let o = flow_net::train::Objective {
            activity,
            ..loss.into()
        };
        let flow_net::train::BatchTerms { loss: l, .. } =
            flow_net::train::batch_loss(&t.net, tape, &vars, &items, &o)
                .unwrap()
                .unwrap();
        f64::from(tape.value(l.total).data()[0])
    };
    let gap = total(&mut tape, 1.0) - total(&mut tape, 0.0);
    let out = first_slot_forward(&t.net, &mut tape, &vars, &items);
    let (mut abs, mut net, mut negative) = (0.0, 0.0, 0usize);
    for &o in &out.layer_outputs {
        let v = tape.value(o);
        let n = v.len() as f64;
        abs += v.data().iter().map(|s| f64::from(s.abs())).sum::<f64>() / n;
        net += v.data().iter().map(|&s| f64::from(s)).sum::<f64>() / n;
        negative += v.data().iter().filter(|s| **s < 0.0).count();
    }
    let layers = out.layer_outputs.len() as f64;
    let (abs, net) = (abs / layers, net / layers);
    assert!(negative > 0, "no negative output to count");
    assert!((gap - abs).abs() < 1e-5, "penalty {gap} vs mean |o| {abs}");
    assert!((gap - net).abs() > 1e-3, "penalty {gap} vs net rate {net}");
}

#[test]
fn an_activity_budget_steers_the_regulariser_weight_epoch_by_epoch() {
    let (seq, _) = per_frame_sequence(17);
    let seqs = [seq];
    let mut c = train_config();
    c.epochs = 3;
    c.activity = 0.5;
    c.activity_from = 1;
    c.activity_weighting = flow_net::train::ActivityWeighting::Energy;
    c.activity_budget = Some(0.01);
    c.activity_budget_gain = 2.0;
    // The step: none at the budget, the exponential off it (at most e^gain up), within
    // 100 x `activity` either way.
    assert_eq!(c.budget_step(0.5, 0.01, 0), 0.5);
    assert!((c.budget_step(0.5, 0.011, 0) - 0.5 * 0.2f32.exp()).abs() < 1e-6);
    assert!((c.budget_step(0.5, 1.0, 0) - 0.5 * 2.0f32.exp()).abs() < 1e-5);
    assert!((c.budget_step(0.5, 0.0, 0) - 0.5 * (-2.0f32).exp()).abs() < 1e-6);
    assert_eq!(c.budget_step(40.0, 1.0, 0), 50.0);
    assert_eq!(c.budget_step(0.006, 0.0, 0), 0.005);
    let d = tempfile::tempdir().unwrap();
    let mut t = Trainer::new(c.clone()).unwrap();
    t.train(&seqs, &[], d.path(), &flow_net::progress::Quiet)
        .unwrap();
    let log = &t.log;
    assert!(
        log[0].train_activity.is_none() && log[0].activity_weight.is_none(),
        "off in epoch 0"
    );
    let (a1, w1) = (
        log[1].train_activity.unwrap(),
        log[1].activity_weight.unwrap(),
    );
    assert!(
        a1 > 0.0 && a1 < 1.0,
        "the first regularised epoch's activity {a1}"
    );
    assert_eq!(w1, 0.5, "it starts at `activity`");
    let w2 = log[2].activity_weight.unwrap();
    assert_eq!(
        w2,
        f64::from(c.budget_step(0.5, a1, 1)),
        "then moves by the first epoch's activity"
    );
    assert!(
        (w2 - 0.5).abs() > 1e-3,
        "off the budget, the weight moves: {a1} -> {w2}"
    );
    let csv = std::fs::read_to_string(d.path().join("train_log.csv")).unwrap();
    assert!(
        csv.lines()
            .next()
            .unwrap()
            .ends_with("train_activity,activity_weight,val_activity"),
        "{csv}"
    );
    // Resumed after two epochs, the third runs at the same weight.
    let d2 = tempfile::tempdir().unwrap();
    let mut first = Trainer::new(TrainConfig {
        epochs: 2,
        ..c.clone()
    })
    .unwrap();
    first
        .train(&seqs, &[], d2.path(), &flow_net::progress::Quiet)
        .unwrap();
    let resumed = Trainer::resume(&flow_net::train::checkpoint_stem(d2.path())).unwrap();
    assert_eq!(f64::from(resumed.objective().activity), w2);
    // Refused: outside (0, 1), without a weight to start from, over another figure, or
    // beside a target.
    let refuse = |f: &dyn Fn(&mut TrainConfig), what: &str| {
        let mut bad = c.clone();
        f(&mut bad);
        let e = Trainer::new(bad).unwrap_err().to_string();
        assert!(e.contains("activity_budget") && e.contains(what), "{e}");
    };
    refuse(&|b| b.activity_budget = Some(1.5), "(0, 1)");
    refuse(&|b| b.activity = 0.0, "activity > 0");
    refuse(
        &|b| b.activity_weighting = flow_net::train::ActivityWeighting::Neurons,
        "energy",
    );
    refuse(&|b| b.activity_target = 0.01, "activity_target");
    refuse(&|b| b.activity_budget_gain = 0.0, "gain");
    refuse(&|b| b.activity_budget_gamma = 0.0, "gamma");
    refuse(
        &|b| (b.activity_budget_milestones, b.activity_budget_gamma) = (vec![1], 200.0),
        "(0, 1)",
    );
    let mut bad = c.clone();
    (bad.activity_budget, bad.activity_budget_milestones) = (None, vec![1]);
    let e = Trainer::new(bad).unwrap_err().to_string();
    assert!(e.contains("activity_budget_milestones"), "{e}");
}

/// `activity_budget_milestones` lower the budget from their epochs on; each epoch's
/// activity is compared with the budget it trained under, so the epochs before a
/// milestone are steered as without it.
#[test]
fn budget_milestones_lower_the_budget_from_their_epoch_on() {
    let (seq, _) = per_frame_sequence(17);
    let seqs = [seq];
    let mut c = train_config();
    (c.epochs, c.activity, c.activity_from) = (4, 0.5, 1);
    c.activity_weighting = flow_net::train::ActivityWeighting::Energy;
    // Budgets high enough that the step is not at its cap for either.
    (c.activity_budget, c.activity_budget_gain) = (Some(0.4), 2.0);
    let mut m = c.clone();
    (m.activity_budget_milestones, m.activity_budget_gamma) = (vec![2], 0.5);
    assert_eq!((m.budget_at(1), m.budget_at(2)), (Some(0.4), Some(0.2)));
    assert_eq!(m.budget_at(9), Some(0.2));
    assert_eq!(c.budget_at(9), Some(0.4));
    let run = |cfg: &TrainConfig| {
        let d = tempfile::tempdir().unwrap();
        let mut t = Trainer::new(cfg.clone()).unwrap();
        t.train(&seqs, &[], d.path(), &flow_net::progress::Quiet)
            .unwrap();
        t.log
    };
    let (plain, moved) = (run(&c), run(&m));
    let weight = |l: &[flow_net::train::EpochLog], i: usize| l[i].activity_weight.unwrap();
    assert_eq!(
        weight(&plain, 2),
        weight(&moved, 2),
        "steered alike before it"
    );
    let a2 = moved[2].train_activity.unwrap();
    assert_eq!(
        weight(&moved, 3),
        f64::from(m.budget_step(weight(&moved, 2) as f32, a2, 2))
    );
    assert!(
        weight(&moved, 3) > weight(&plain, 3),
        "the lower budget raises the weight: {} against {}",
        weight(&moved, 3),
        weight(&plain, 3)
    );
}

/// `train_later` recordings join from `train_later_from` on: the epochs before draw from
/// `train` alone, as a run without them does, and the run equals one resumed there with
/// them added to `train`. Bad lists are refused by name.
#[test]
fn later_training_recordings_join_from_their_epoch_on() {
    let named = |seed, name: &str| {
        let (mut s, _) = per_frame_sequence(seed);
        s.name = name.into();
        s
    };
    let seqs = [named(17, "a"), named(18, "b")];
    let mut only_a = train_config();
    (only_a.epochs, only_a.train) = (3, vec!["a".into()]);
    let mut later = only_a.clone();
    (later.train_later, later.train_later_from) = (vec!["b".into()], 2);
    assert!(later.trains_on("a", 0) && !later.trains_on("b", 1) && later.trains_on("b", 2));
    assert_eq!(later.train_all().collect::<Vec<_>>(), ["a", "b"]);
    let run = |cfg: &TrainConfig, seqs: &[Sequence], dir: &std::path::Path| {
        let mut t = Trainer::new(cfg.clone()).unwrap();
        t.train(seqs, &[], dir, &flow_net::progress::Quiet).unwrap();
        t
    };
    let tmp = || tempfile::tempdir().unwrap();
    let alone = run(&only_a, &seqs[..1], tmp().path());
    let joined = run(&later, &seqs, tmp().path());
    let losses = |t: &Trainer| t.log.iter().map(|l| l.train_loss).collect::<Vec<_>>();
    assert_eq!(
        losses(&joined)[..2],
        losses(&alone)[..2],
        "before epoch 2, as without them"
    );
    assert_ne!(losses(&joined)[2], losses(&alone)[2], "then b is drawn too");
    // Resumed after epoch 2 with b in `train`: the same weights.
    let d = tmp();
    run(
        &TrainConfig {
            epochs: 2,
            ..only_a.clone()
        },
        &seqs[..1],
        d.path(),
    );
    let mut resumed = Trainer::resume(&flow_net::train::checkpoint_stem(d.path())).unwrap();
    (resumed.config.epochs, resumed.config.train) = (3, vec!["a".into(), "b".into()]);
    resumed
        .train(&seqs, &[], d.path(), &flow_net::progress::Quiet)
        .unwrap();
    assert_eq!(resumed.net.params, joined.net.params);
    // `set_train` replaces the whole list.
    let mut replaced = later.clone();
    replaced.set_train(vec!["c".into()]);
    assert_eq!(replaced.train_all().collect::<Vec<_>>(), ["c"]);
    // Refused: a name in both lists, named twice, a start without recordings, and a name
    // no training recording has.
    for (f, what) in [
        (
            &(|c: &mut TrainConfig| c.train_later = vec!["a".into()]) as &dyn Fn(&mut TrainConfig),
            "train already has",
        ),
        (&|c| c.train_later = vec!["b".into(), "b".into()], "twice"),
        (&|c| c.train_later.clear(), "nothing to add"),
    ] {
        let mut bad = later.clone();
        f(&mut bad);
        let e = Trainer::new(bad).unwrap_err().to_string();
        assert!(e.contains("train_later") && e.contains(what), "{e}");
    }
    let e = Trainer::new(later)
        .unwrap()
        .train(&seqs[..1], &[], tmp().path(), &flow_net::progress::Quiet)
        .unwrap_err()
        .to_string();
    assert!(e.contains("train_later names b"), "{e}");
}

/// With `select = "val-aee"`, the whole-frame pass that scores the validation AEE also
/// gives the spike activity on those frames, logged each epoch as `val_activity`: the
/// figure `spikeflow energy` reports on the same frame pairs.
#[test]
fn the_validation_pass_logs_the_activity_energy_reports_on_its_frames() {
    let (seq, _) = per_frame_sequence(17);
    let val = [(seq.clone(), protocol_for("synthetic", "t", 1))];
    let mut c = train_config();
    (c.epochs, c.activity, c.activity_from) = (2, 0.5, 1);
    c.select = Select::ValAee;
    let d = tempfile::tempdir().unwrap();
    let mut t = Trainer::new(c.clone()).unwrap();
    t.train(&[seq], &val, d.path(), &flow_net::progress::Quiet)
        .unwrap();
    let scored = t.validate_scores(&val).unwrap().1.unwrap();
    let report = eval::evaluate(
        &t.net,
        &val[0].0,
        Engine::Dense,
        &val[0].1,
        Some(c.val_samples),
        &flow_net::progress::Quiet,
    )
    .unwrap();
    assert!((scored - report.energy.unwrap().spike_activity).abs() < 1e-12);
    assert!(scored > 0.0);
    assert_eq!(t.log[1].val_activity, Some(scored));
    assert!(
        t.log[0].val_activity.is_some(),
        "logged before the regulariser starts"
    );
    let twin = Trainer::new(TrainConfig {
        net: c.net.clone().with_kind(Kind::Analog),
        ..c
    })
    .unwrap();
    assert_eq!(
        twin.validate_scores(&val).unwrap().1,
        None,
        "the twin fires no spikes"
    );
}

/// With `weight_average`, the trainer keeps a moving average of the weights: validation
/// and `best` use it, the last checkpoint keeps the raw weights with the average beside
/// it, and a resumed run continues both bit for bit.
#[test]
fn weight_averaging_validates_on_the_average_and_resumes() {
    let rec = recording(12, 0.25);
    let seqs = vec![Sequence::from_recording("t", &rec, DataConfig::default()).unwrap()];
    let val = [(seqs[0].clone(), protocol_for("synthetic", "t", 1))];
    for bad in [0.0, 1.0, -0.5, f32::NAN] {
        let c = TrainConfig {
            weight_average: Some(bad),
            ..train_config()
        };
        let e = Trainer::new(c).unwrap_err().to_string();
        assert!(e.contains("weight_average"), "{e}");
    }
    let c = TrainConfig {
        weight_average: Some(0.5),
        select: Select::ValLoss,
        ..train_config()
    };
    let d = tempfile::tempdir().unwrap();
    let mut straight = Trainer::new(c.clone()).unwrap();
    let start = straight.net.params.clone();
    straight
        .train(&seqs, &val, d.path(), &flow_net::progress::Quiet)
        .unwrap();
    let avg = straight.average.clone().unwrap();
    assert_ne!(avg, straight.net.params, "the average lags the weights");
    assert_ne!(avg, start, "the average moves");
    // The validation loss logged is the average's.
    let mut probe = Trainer::new(train_config()).unwrap();
    probe.net.params = avg.clone();
    let last = straight.log.last().unwrap().val_loss;
    assert_eq!(probe.validate(&val).unwrap(), last);
    // `best` holds an average as its weights and needs no average file.
    let best = Trainer::resume(&best_stem(d.path())).unwrap();
    assert!(best.average.is_none() && best.config.weight_average.is_none());
    let stem = flow_net::train::checkpoint_stem(d.path());
    assert!(flow_net::train::average_path(&stem).exists());
    // Resuming continues the raw weights and the average alike.
    let d2 = tempfile::tempdir().unwrap();
    let mut first = Trainer::new(TrainConfig { epochs: 1, ..c }).unwrap();
    first
        .train(&seqs, &val, d2.path(), &flow_net::progress::Quiet)
        .unwrap();
    let mut resumed = Trainer::resume(&flow_net::train::checkpoint_stem(d2.path())).unwrap();
    resumed.config.epochs = straight.config.epochs;
    resumed
        .train(&seqs, &val, d2.path(), &flow_net::progress::Quiet)
        .unwrap();
    assert_eq!(resumed.net.params, straight.net.params);
    assert_eq!(resumed.average, straight.average);
}

#[test]
fn every_committed_training_config_parses_and_builds_its_network() {
    // The shipped configs and the experiments' (`experiments/<name>/*.toml`, overlays
    // read through their `base`).
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut dirs = vec![root.join("configs")];
    for e in std::fs::read_dir(root.join("experiments")).unwrap() {
        dirs.push(e.unwrap().path());
    }
    let m = flow_net::datasets::Manifest::repository().unwrap();
    let mut seen = 0;
    let files = dirs
        .iter()
        .filter(|d| d.is_dir())
        .flat_map(|d| std::fs::read_dir(d).unwrap());
    for entry in files {
        let path = entry.unwrap().path();
        // An experiment's datasets.toml is a datasets file (config_files.rs reads it).
        if path.extension().is_none_or(|e| e != "toml")
            || path.file_name().is_some_and(|n| n == "datasets.toml")
        {
            continue;
        }
        let cfg = TrainConfig::from_file(&path).unwrap_or_else(|e| panic!("{e}"));
        let net =
            FlowNet::new(cfg.net.clone(), 1).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        // The network takes the input the data path builds for it (ON/OFF spikes or
        // binned counts), here an empty slice of 4 steps at the training size: no biases,
        // so the flow is zero.
        let (h, w) = (cfg.net.height, cfg.net.width);
        let flow = net
            .predict_dense(&vec![0.0; 4 * 2 * h * w], 4, h, w)
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert_eq!(flow.len(), 2 * h * w);
        assert!(flow.iter().all(|v| *v == 0.0), "{}", path.display());
        // Every dataset it names is known, and a config that picks its epoch on
        // validation does not validate on a test suite.
        for name in cfg.train.iter().chain(&cfg.val) {
            let d = m
                .get(name)
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            let picks = cfg.select != Select::Last && cfg.val.contains(name);
            assert!(
                !(picks && d.role.as_deref() == Some("test")),
                "{}: selects on the test suite {name}",
                path.display()
            );
        }
        seen += 1;
    }
    assert!(
        seen >= 5,
        "configs/ and experiments/ hold {seen} configurations"
    );
}

#[test]
fn the_best_checkpoint_is_the_epoch_with_the_lowest_validation_aee() {
    let rec = recording(12, 0.25);
    let seq = Sequence::from_recording("t", &rec, DataConfig::default()).unwrap();
    assert!(!seq.gt.is_empty());
    let val = [(seq.clone(), protocol_for("synthetic", "t", 1))];
    let seqs = vec![seq];
    let cfg = TrainConfig {
        epochs: 4,
        lr: 0.3,
        select: Select::ValAee,
        ..train_config()
    };
    let d = tempfile::tempdir().unwrap();
    let mut t = Trainer::new(cfg.clone()).unwrap();
    t.train(&seqs, &val, d.path(), &flow_net::progress::Quiet)
        .unwrap();
    let aee: Vec<f64> = t.log.iter().map(|l| l.val_aee.unwrap()).collect();
    let best = (0..aee.len())
        .min_by(|&a, &b| aee[a].total_cmp(&aee[b]))
        .unwrap();
    // A rate this high makes the later epochs worse, so `best` is not the last epoch.
    assert!(best + 1 < aee.len(), "val AEE per epoch {aee:?}");
    let kept = Trainer::resume(&best_stem(d.path())).unwrap();
    assert_eq!(kept.epoch, best + 1, "val AEE per epoch {aee:?}");
    assert_eq!(kept.log.last().unwrap().val_aee, Some(aee[best]));
    // The kept weights score what the log says they scored.
    assert_eq!(kept.validate_aee(&val).unwrap(), Some(aee[best]));
    let csv = std::fs::read_to_string(d.path().join("train_log.csv")).unwrap();
    assert!(csv.lines().next().unwrap().contains("val_aee"));

    // By validation loss, the epoch with the lowest loss (here the last: the loss falls
    // while the AEE above rises).
    let d3 = tempfile::tempdir().unwrap();
    let mut by_loss = Trainer::new(TrainConfig {
        select: Select::ValLoss,
        ..cfg.clone()
    })
    .unwrap();
    by_loss
        .train(&seqs, &val, d3.path(), &flow_net::progress::Quiet)
        .unwrap();
    let loss: Vec<f64> = by_loss.log.iter().map(|l| l.val_loss).collect();
    let lowest = (0..loss.len())
        .min_by(|&a, &b| loss[a].total_cmp(&loss[b]))
        .unwrap();
    let kept = Trainer::resume(&best_stem(d3.path())).unwrap();
    assert_eq!(kept.epoch, lowest + 1, "val loss per epoch {loss:?}");
    assert!(by_loss.log.iter().all(|l| l.val_aee.is_none()));

    // Without a selection there is no `best`; without ground truth `val-aee` is refused.
    let d2 = tempfile::tempdir().unwrap();
    let mut plain = Trainer::new(train_config()).unwrap();
    plain
        .train(&seqs, &val, d2.path(), &flow_net::progress::Quiet)
        .unwrap();
    assert!(!best_stem(d2.path()).with_extension("toml").exists());
    assert!(plain.log.iter().all(|l| l.val_aee.is_none()));
    let mut blind = val[0].clone();
    blind.0.gt.clear();
    let err = Trainer::new(cfg)
        .unwrap()
        .train(&seqs, &[blind], d2.path(), &flow_net::progress::Quiet)
        .unwrap_err();
    assert!(err.to_string().contains("ground truth"), "{err}");
}

#[test]
fn side_heads_add_their_losses_on_a_short_path_and_leave_inference_alone() {
    let (seq, view) = per_frame_sequence(18);
    let items: Vec<_> = seq
        .samples
        .iter()
        .filter(|s| !s.slices.is_empty())
        .take(2)
        .map(|s| BatchItem::new(&seq, s, view))
        .collect();
    let mut cfg = tiny_net(Kind::Spiking);
    cfg.spiking_mut().unwrap().lif.v_th = 0.4;
    let plain = FlowNet::new(cfg.clone(), 5).unwrap();
    cfg.side_heads = Some(0.7);
    let side = FlowNet::new(cfg.clone(), 5).unwrap();
    // The side heads' weights follow the main ones, which they leave as they were.
    assert_eq!(side.params.len(), plain.params.len() + 3);
    for i in 0..plain.params.len() {
        assert_eq!(side.params.get(i), plain.params.get(i), "weight {i}");
    }
    for (i, name) in flow_net::model::SIDE_NAMES.iter().enumerate() {
        assert_eq!(side.params.name(9 + i), format!("{name}.weight"));
    }
    // A checkpoint with side heads does not load into a network without, nor back.
    assert!(FlowNet::from_params(plain.config.clone(), side.params.clone()).is_err());
    assert!(FlowNet::from_params(cfg.clone(), plain.params.clone()).is_err());
    FlowNet::from_params(cfg, side.params.clone()).unwrap();
    // Inference reads the main head alone, dense and event-driven.
    let (h, w) = (24, 32);
    let x = spikes(6, h, w, 0.15, 2);
    let dense = side.predict_dense(&x, 6, h, w).unwrap();
    assert!(dense.iter().any(|v| *v != 0.0));
    assert_eq!(dense, plain.predict_dense(&x, 6, h, w).unwrap());
    let active = lif_core::conv::active(&x);
    let ev = |net: &FlowNet| {
        flow_net::EventNet::new(net, h, w)
            .unwrap()
            .run(&active, 6)
            .unwrap()
    };
    assert_eq!(ev(&side), ev(&plain));
    // The loss: the main head's plus 0.7 times each side head's, every side flow at full
    // resolution and its own.
    let loss = flow_losses::LossConfig::default();
    let mut tape = stbp_autograd::Tape::new();
    let vars = side.params.bind(&mut tape);
    let out = flow_net::train::batch_flows(&side, &mut tape, &vars, &items, None)
        .unwrap()
        .unwrap();
    assert_eq!(out.sides.len(), 3);
    let (a, c) = out.frames;
    let mut side_sum = 0f64;
    for (k, &f) in out.sides.iter().enumerate() {
        assert_eq!(tape.value(f).shape(), tape.value(out.flow).shape());
        assert_ne!(
            tape.value(f).data(),
            tape.value(out.flow).data(),
            "side {k}"
        );
        let l = flow_losses::total(&mut tape, a, c, f, &loss).unwrap();
        side_sum += f64::from(tape.value(l.total).data()[0]);
    }
    let total = |net: &FlowNet| {
        let mut tape = stbp_autograd::Tape::no_grad();
        let vars = net.params.bind(&mut tape);
        let flow_net::train::BatchTerms { loss: l, .. } =
            flow_net::train::batch_loss(net, &mut tape, &vars, &items, &loss.into())
                .unwrap()
                .unwrap();
        f64::from(tape.value(l.total).data()[0])
    };
    let gap = total(&side) - total(&plain);
    assert!(side_sum > 0.0);
    assert!(
        (gap - 0.7 * side_sum).abs() < 1e-4 * gap.abs().max(1.0),
        "gap {gap} vs 0.7 x {side_sum}"
    );
    // The coarsest side head's gradient reaches the encoder and dec0 and nothing after
    // them: its path to the bottleneck crosses no other decoder layer.
    let l = flow_losses::total(&mut tape, a, c, out.sides[0], &loss).unwrap();
    let grads = tape.backward(l.total).unwrap();
    let reached = |i: usize| {
        grads
            .get(vars[i])
            .is_some_and(|g| g.data().iter().any(|v| *v != 0.0))
    };
    for i in [0, 1, 2, 3, 4, 9] {
        assert!(reached(i), "side0's loss reaches weight {i}");
    }
    for i in [5, 6, 7, 8, 10, 11] {
        assert!(!reached(i), "side0's loss reaches weight {i}");
    }
}

#[test]
fn a_training_config_with_an_unknown_key_or_an_impossible_value_is_refused_by_name() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let text = std::fs::read_to_string(root.join("configs/default.toml")).unwrap();
    let parse = |t: &str| toml::from_str::<TrainConfig>(t);
    let good = parse(&text).unwrap();
    // A typo at the top level, in [net] and in [data] is an error that names it.
    for (at, key) in [
        ("lr = 0.001", "learning_rate = 0.1\nlr = 0.001"),
        ("[net]", "[net]\nthreshold = 1.0"),
        ("[data]", "[data]\nbins_us = 1000"),
    ] {
        let e = parse(&text.replacen(at, key, 1)).unwrap_err().to_string();
        let name = key.lines().find(|l| l.contains(" = ")).unwrap();
        let name = name.split(" = ").next().unwrap();
        assert!(e.contains(name), "{name}: {e}");
    }
    // Ten widths for four stages are refused, not cut to four.
    let widths = text
        .lines()
        .find(|l| l.starts_with("widths = ["))
        .expect("configs/default.toml gives widths");
    let ten = widths.replace(']', ", 1, 2, 3, 4, 5, 6]");
    assert!(parse(&text.replacen(widths, &ten, 1)).is_err(), "{ten}");
    // Values no run can use are refused by Trainer::new, naming the key.
    let refused = |edit: &dyn Fn(&mut TrainConfig), key: &str| {
        let mut c = good.clone();
        edit(&mut c);
        let e = Trainer::new(c)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.contains(key), "{key}: `{e}`");
    };
    refused(&|c| c.lr = f32::INFINITY, "lr");
    refused(&|c| c.lr = f32::NAN, "lr");
    refused(&|c| c.lambda = f32::NAN, "lambda");
    refused(&|c| c.activity = -1.0, "activity");
    refused(&|c| c.batches_per_epoch = Some(0), "batches_per_epoch");
    refused(&|c| c.epochs = usize::MAX, "epochs");
    refused(&|c| c.threads = 100_000, "threads");
    refused(&|c| c.threads = 0, "threads");
    assert!(Trainer::new(good).is_ok());
}

#[test]
fn photometric_blurs_add_the_blurred_frames_photometric_term() {
    let (seq, view) = per_frame_sequence(23);
    let items = two_single_slice_items(&seq, view);
    let mut c = train_config();
    c.photometric_mean = true;
    c.net.flow_gain = 4.0;
    let t = Trainer::new(c.clone()).unwrap();
    let sharp = t.config.objective();
    let blurred = flow_net::train::Objective {
        photometric_blurs: vec![2, 4],
        ..sharp.clone()
    };
    let mut tape = stbp_autograd::Tape::no_grad();
    let vars = t.net.params.bind(&mut tape);
    let flow_net::train::BatchTerms {
        loss: with, flow, ..
    } = flow_net::train::batch_loss(&t.net, &mut tape, &vars, &items, &blurred)
        .unwrap()
        .unwrap();
    let flow_net::train::BatchTerms { loss: without, .. } =
        flow_net::train::batch_loss(&t.net, &mut tape, &vars, &items, &sharp)
            .unwrap()
            .unwrap();
    let frames = flow_net::data::batch(&items);
    let frame = |d: Vec<f32>| stbp_autograd::Tensor::new(&[2, 1, 32, 40], d).unwrap();
    let (i0, i1) = (frame(frames.first_frames), frame(frames.second_frames));
    let mut want = 0.0;
    for radius in [2, 4] {
        let a = tape.leaf(flow_losses::box_blur(&i0, radius).unwrap(), false);
        let b = tape.leaf(flow_losses::box_blur(&i1, radius).unwrap(), false);
        let p = flow_losses::photometric(&mut tape, a, b, flow, &t.config.loss()).unwrap();
        want += tape.value(p).data()[0];
    }
    assert!(want > 0.0);
    let gap = tape.value(with.total).data()[0] - tape.value(without.total).data()[0];
    assert!((gap - want).abs() < 1e-6 * want.max(1.0), "{gap} vs {want}");
    // The reported photometric term stays the sharp frames'.
    assert_eq!(
        tape.value(with.photometric).data(),
        tape.value(without.photometric).data()
    );
    for bad in [0, 33] {
        c.photometric_blurs = vec![2, bad];
        let err = Trainer::new(c.clone()).err().unwrap().to_string();
        assert!(err.contains("photometric_blurs"), "{err}");
    }
}

/// The channel floor joins the loss as its hinge (every channel is under a floor of 0.9)
/// beside the same loss without it, and bad floors are refused by name.
#[test]
fn the_channel_floor_adds_its_hinge_to_the_loss_and_bad_floors_are_refused() {
    let (seq, view) = per_frame_sequence(17);
    let items = two_single_slice_items(&seq, view);
    let mut c = train_config();
    c.net.spiking_mut().unwrap().lif.v_th = 0.4;
    let floor = flow_net::train::ChannelFloor {
        rate: 0.9,
        weight: 2.0,
    };
    let t = Trainer::new(TrainConfig {
        channel_floor: Some(floor),
        ..c.clone()
    })
    .unwrap();
    let total = |objective: &flow_net::train::Objective| {
        let mut tape = stbp_autograd::Tape::no_grad();
        let vars = t.net.params.bind(&mut tape);
        let terms = flow_net::train::batch_loss(&t.net, &mut tape, &vars, &items, objective)
            .unwrap()
            .unwrap();
        f64::from(tape.value(terms.loss.total).data()[0])
    };
    let with = total(&t.config.objective());
    let without = total(&flow_net::train::Objective {
        channel_floor: None,
        ..t.config.objective()
    });
    // Every channel under 0.9: the hinge is 2 (0.9 - the covered layers' mean rate),
    // between 0 and 1.8.
    let hinge = with - without;
    assert!(hinge > 0.5 && hinge < 1.8, "{with} - {without}");
    let refuse = |f: &dyn Fn(&mut TrainConfig), what: &str| {
        let mut bad = TrainConfig {
            channel_floor: Some(floor),
            ..c.clone()
        };
        f(&mut bad);
        let e = Trainer::new(bad).unwrap_err().to_string();
        assert!(e.contains("channel_floor") && e.contains(what), "{e}");
    };
    refuse(&|b| b.channel_floor.as_mut().unwrap().rate = 1.0, "(0, 1)");
    refuse(&|b| b.channel_floor.as_mut().unwrap().weight = 0.0, "> 0");
    refuse(
        &|b| b.net = b.net.clone().with_kind(Kind::Analog),
        "spiking",
    );
}

/// The network's forward pass on the first slot of `items`' batch (two 32 x 40 views).
fn first_slot_forward(
    net: &FlowNet,
    tape: &mut stbp_autograd::Tape,
    vars: &[stbp_autograd::Var],
    items: &[BatchItem<'_>],
) -> flow_net::model::Output {
    let slots = flow_net::data::batch(items).slots;
    let (h, w) = (items[0].view.h, items[0].view.w);
    let s = &slots[0];
    let input = net.input(&s.spikes, s.steps, &s.lengths, h, w).unwrap();
    let x = tape.leaf(input, false);
    net.forward(tape, vars, x, s.steps).unwrap()
}
