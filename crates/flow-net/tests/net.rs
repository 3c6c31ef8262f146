//! The network end to end on simulated data: architecture cost, padding invariance,
//! dense vs event-driven agreement, data slicing, learning, and exact resume.
#![allow(clippy::unwrap_used)]

use dvs_events::{Recording, Resolution};
use flow_net::data::{DataConfig, Sequence, Slicing, View};
use flow_net::eval::{Engine, Predictor, protocol_for};
use flow_net::train::{Select, SelfSupervision, Supervision, TrainConfig, Trainer, best_stem};
use flow_net::{FlowNet, Kind, NetConfig};
use lif_core::Reset;

mod common;
use common::{on_grid, spikes};

fn tiny_net(kind: Kind) -> NetConfig {
    NetConfig {
        kind,
        widths: [4, 6, 8, 8],
        height: 32,
        width: 32,
        ..NetConfig::small()
    }
}

fn recording(seed: u64, secs: f64) -> Recording {
    let sim = dvs_sim::Simulation::preset("driving", 48, 40, seed, secs, |_| {}).unwrap();
    sim.to_recording(&format!("sim-{seed}"))
}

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
        cfg.v_th = 0.3;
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
        cfg.reset = Reset::Hard;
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
        cfg.reset = Reset::Hard;
        cfg.v_th = 0.4;
        cfg.head_decay = head_decay;
        cfg.input_bins = bins;
        cfg.slice_steps = slice_steps;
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
    cfg.v_th = 0.4;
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
        cfg.reset = Reset::Hard;
        cfg.v_th = 0.4;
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
        let r = flow_net::eval::evaluate(&net, &seq, Engine::EventDriven, &cfg, Some(2), false)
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
fn sequences_cut_slices_inside_frame_windows() {
    let rec = recording(11, 0.3);
    let seq = Sequence::from_recording("t", &rec, DataConfig::default()).unwrap();
    assert_eq!((seq.height, seq.width), (40, 48));
    assert_eq!(seq.samples.len(), rec.frames.len() - 1);
    assert_eq!(seq.gt.len(), rec.flow.len());
    let mut n = 0;
    for s in &seq.samples {
        for c in &s.slices {
            assert!(c.t0 >= s.t0 && c.t1 <= s.t1 && c.t1 > c.t0);
            assert!(c.steps <= 40 && c.steps as i64 >= (c.t1 - c.t0) / 1000);
            assert!(
                c.active
                    .iter()
                    .all(|&a| (a as usize) < c.steps * 2 * 40 * 48)
            );
            assert!(c.active.windows(2).all(|w| w[0] < w[1]));
            n += c.active.len();
        }
    }
    assert!(n > 0);
    let per_frame = Sequence::from_recording(
        "t",
        &rec,
        DataConfig {
            slicing: Slicing::PerFrame,
            ..DataConfig::default()
        },
    )
    .unwrap();
    assert!(per_frame.samples.iter().all(|s| s.slices.len() <= 1));
    assert!(seq.slice_stats().0 >= per_frame.slice_stats().0);
    // Over two frame intervals per sample, per-frame slicing cuts at the middle frame.
    let two = Sequence::from_recording(
        "t",
        &rec,
        DataConfig {
            slicing: Slicing::PerFrame,
            dt_frames: 2,
            ..DataConfig::default()
        },
    )
    .unwrap();
    for s in two.samples.iter().filter(|s| s.slices.len() == 2) {
        let mid = rec.frames[s.frame + 1].t;
        assert_eq!(
            (
                s.slices[0].t0,
                s.slices[0].t1,
                s.slices[1].t0,
                s.slices[1].t1
            ),
            (s.t0, mid, mid, s.t1)
        );
    }
    assert!(two.samples.iter().any(|s| s.slices.len() == 2));
    // With a lookback of one interval, each slice begins an interval early, ends at its
    // frame and holds the earlier events too; the window's events stay the interval's.
    let lookback = |max_steps| {
        Sequence::from_recording(
            "t",
            &rec,
            DataConfig {
                slicing: Slicing::PerFrame,
                lookback_frames: 1,
                max_steps,
                ..DataConfig::default()
            },
        )
    };
    let back = lookback(200).unwrap();
    let mut longer = 0;
    for (b, p) in back.samples.iter().zip(&per_frame.samples) {
        assert_eq!(
            (b.t0, b.t1, b.events.clone()),
            (p.t0, p.t1, p.events.clone())
        );
        let (Some(bs), Some(ps)) = (b.slices.first(), p.slices.first()) else {
            continue;
        };
        assert_eq!((bs.t0, bs.t1), (2 * p.t0 - p.t1, p.t1));
        assert!(bs.steps > ps.steps);
        longer += usize::from(bs.active.len() > ps.active.len());
    }
    assert!(longer > 0, "the earlier events are in");
    // Where the lookback would outgrow `max_steps`, it is shortened to fit.
    let short = lookback(40).unwrap();
    for (b, p) in short.samples.iter().zip(&per_frame.samples) {
        if let (Some(bs), Some(_)) = (b.slices.first(), p.slices.first()) {
            let want = (2 * p.t0 - p.t1).max(p.t1 - 40_000).min(p.t0);
            assert_eq!((bs.t0, bs.t1), (want, p.t1));
            assert_eq!(b.slices.len(), 1, "one network input per interval");
        }
    }
    assert!(
        short
            .samples
            .iter()
            .any(|s| s.slices.first().is_some_and(|c| c.t0 > 2 * s.t0 - s.t1))
    );
    // A view's events: the window's, mapped like the spikes, times scaled to [0, 1].
    let s = &per_frame.samples[3];
    let flipped = View {
        flip_x: true,
        ..View::full(&per_frame)
    };
    let ev = flipped.events(&per_frame, s, 5);
    assert_eq!(ev.len(), s.events.len());
    let first = per_frame.events.as_slice().get(s.events.start).unwrap();
    assert_eq!(
        (ev[0].n, ev[0].x, ev[0].y, ev[0].positive),
        (5, 47 - first.x, first.y, first.polarity.is_on())
    );
    assert!(ev.iter().all(|e| (0.0..=1.0).contains(&e.t)));
    assert!(ev.windows(2).all(|w| w[0].t <= w[1].t) && ev.last().unwrap().t > 0.5);
    // A crop outside the sensor is refused.
    let bad = DataConfig {
        crop: Some(flow_net::data::Crop {
            r0: 0,
            r1: 48,
            c0: 0,
            c1: 48,
        }),
        ..DataConfig::default()
    };
    assert!(Sequence::from_recording("t", &rec, bad).is_err());
    // A frame of another size than the sensor is refused, naming it.
    let mut odd = rec.clone();
    odd.frames[2].image = ndarray::Array2::zeros((10, 10));
    let e = Sequence::from_recording("t", &odd, DataConfig::default()).unwrap_err();
    assert!(e.to_string().contains("frame 2"), "{e}");
    // A flipped view maps spikes and frames consistently.
    let s = seq.samples.iter().find(|s| !s.slices.is_empty()).unwrap();
    let v = View {
        flip_x: true,
        ..View::full(&seq)
    };
    let sp = v.spikes(&s.slices[0], 40, 48, 0);
    assert_eq!(sp.len(), s.slices[0].active.len());
    let f = v.frame(&s.i0, 48);
    assert_eq!(f[0], s.i0[47]);
    // A transposed view of a square crop: frame pixel (y, x) comes from (x, y), and so do
    // the spikes; with flip_x as well it is a 90° rotation.
    let sq = View {
        h: 40,
        w: 40,
        transpose: true,
        ..View::full(&seq)
    };
    let (fs, plane) = (sq.frame(&s.i0, 48), 40 * 40);
    for (y, x) in [(0, 5), (7, 31), (39, 0)] {
        assert_eq!(fs[y * 40 + x], s.i0[x * 48 + y]);
    }
    let inside: Vec<u32> = s.slices[0]
        .active
        .iter()
        .copied()
        .filter(|&a| (a as usize % (40 * 48)) % 48 < 40)
        .collect();
    let mut want: Vec<u32> = inside
        .iter()
        .map(|&a| {
            let (tc, p) = (a as usize / (40 * 48), a as usize % (40 * 48));
            (tc * plane + (p % 48) * 40 + p / 48) as u32
        })
        .collect();
    let mut got = sq.spikes(&s.slices[0], 40, 48, 0);
    want.sort_unstable();
    got.sort_unstable();
    assert_eq!(got, want);
    let rot = View { flip_x: true, ..sq };
    let fr = rot.frame(&s.i0, 48);
    assert_eq!(fr[3 * 40 + 10], s.i0[10 * 48 + (39 - 3)]);
    assert_eq!(Resolution::new(48, 40), rec.resolution);
}

#[test]
fn pixel_dropout_drops_whole_pixels_at_its_rate_and_a_bad_rate_is_refused() {
    let rec = recording(12, 0.5);
    let seq = Sequence::from_recording("t", &rec, DataConfig::default()).unwrap();
    let plane = seq.height * seq.width;
    let full = View::full(&seq);
    let with = |rate: f32, seed: u64| View {
        drop: Some(flow_net::data::PixelDrop { seed, rate }),
        ..full
    };
    // Pixels with events over the sequence, and the cells each view keeps.
    let (mut fired, mut kept_a, mut kept_b) = (
        std::collections::BTreeSet::new(),
        std::collections::BTreeSet::new(),
        std::collections::BTreeSet::new(),
    );
    for s in &seq.samples {
        for c in &s.slices {
            let all = full.spikes(c, seq.height, seq.width, 0);
            assert_eq!(with(0.0, 3).spikes(c, seq.height, seq.width, 0), all);
            let a = with(0.5, 3).spikes(c, seq.height, seq.width, 0);
            // What is kept is a part of the cells, in their order.
            let want: Vec<u32> = all.iter().copied().filter(|x| a.contains(x)).collect();
            assert_eq!(a, want);
            fired.extend(all.iter().map(|&x| x as usize % plane));
            kept_a.extend(a.iter().map(|&x| x as usize % plane));
            kept_b.extend(
                with(0.5, 4)
                    .spikes(c, seq.height, seq.width, 0)
                    .iter()
                    .map(|&x| x as usize % plane),
            );
        }
    }
    // A pixel is kept in every slice or in none: no kept pixel lost a cell elsewhere.
    for s in &seq.samples {
        for c in &s.slices {
            let a = with(0.5, 3).spikes(c, seq.height, seq.width, 0);
            for x in full.spikes(c, seq.height, seq.width, 0) {
                assert_eq!(a.contains(&x), kept_a.contains(&(x as usize % plane)));
            }
        }
    }
    let share = kept_a.len() as f64 / fired.len() as f64;
    eprintln!(
        "{} pixels fired, {} kept at rate 0.5",
        fired.len(),
        kept_a.len()
    );
    assert!(
        fired.len() > 500 && (0.45..0.55).contains(&share),
        "kept {share}"
    );
    assert_ne!(kept_a, kept_b, "another seed drops other pixels");
    let mut cfg = train_config();
    cfg.event_dropout = 1.0;
    let e = Trainer::new(cfg).unwrap_err();
    assert!(e.to_string().contains("event_dropout"), "{e}");
}

fn train_config() -> TrainConfig {
    let mut c = TrainConfig::new(tiny_net(Kind::Spiking));
    c.net.v_th = 0.5;
    c.epochs = 2;
    c.batch = 2;
    c.batches_per_epoch = Some(3);
    c.val_samples = 2;
    c.threads = 1;
    c
}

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
    straight.train(&seqs, &val, d.path(), false).unwrap();
    assert_eq!(straight.adam.lr, decayed.lr * 0.1);
    let mut constant = Trainer::new(train_config()).unwrap();
    constant
        .train(&seqs, &val, tempfile::tempdir().unwrap().path(), false)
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
    first.train(&seqs, &val, d2.path(), false).unwrap();
    let mut resumed = Trainer::resume(&flow_net::train::checkpoint_stem(d2.path())).unwrap();
    assert_eq!(resumed.epoch, 1);
    resumed.config.epochs = 2;
    resumed.train(&seqs, &val, d2.path(), false).unwrap();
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
        c.net.kind = kind;
        c.lr = 3e-3;
        c.self_supervision = objective;
        let mut t = Trainer::new(c).unwrap();
        let items: Vec<_> = seq
            .samples
            .iter()
            .filter(|s| !s.slices.is_empty())
            .take(2)
            .map(|s| {
                (
                    &seq,
                    s,
                    View {
                        h: 32,
                        w: 40,
                        ..View::full(&seq)
                    },
                )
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
        .map(|s| (&seq, s, View::full(&seq)))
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
    c.net.kind = Kind::Analog;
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
        .map(|(s, v)| (&seq, s, v))
        .collect();
    // The loss is the mean |flow - gt| over the views' pixels, the ground truth carried
    // through each view; the photometric term is still reported.
    // With `EventPixels`, over the pixels where the sample's slices have an event.
    let base = t.config.objective();
    let l1_of = |net: &FlowNet, supervision: Supervision| {
        let objective = flow_net::train::Objective {
            supervision,
            ..base.clone()
        };
        let mut tape = stbp_autograd::Tape::no_grad();
        let vars = net.params.bind(&mut tape);
        let (l, f) = flow_net::train::batch_loss(net, &mut tape, &vars, &items, &objective)
            .unwrap()
            .unwrap();
        let flow = tape.value(f).data().to_vec();
        let (mut want, mut n) = (0.0f64, 0usize);
        for (b, (sq, s, v)) in items.iter().enumerate() {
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
                    want += f64::from((a - b).abs());
                    n += 1;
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
        want /= n as f64;
        let got = f64::from(tape.value(l.total).data()[0]);
        assert!(
            (got - want).abs() < 1e-4 * want,
            "loss {got}, mean L1 {want}"
        );
        assert!(tape.value(l.photometric).data()[0] > 0.0);
        got
    };
    let l1 = |net: &FlowNet| l1_of(net, Supervision::AllPixels);
    l1_of(&t.net, Supervision::EventPixels);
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
        .train(&[bare], &[], tempfile::tempdir().unwrap().path(), false)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("no-gt") && err.contains("ground-truth"),
        "{err}"
    );
}

#[test]
fn ground_truth_flow_explains_the_simulated_frames() {
    // The self-supervised signal and the GT agree on conventions: warping the second
    // frame by the GT flow brings it closer to the first than zero flow does.
    let rec = recording(14, 0.4);
    let seq = Sequence::from_recording("t", &rec, DataConfig::default()).unwrap();
    let (h, w) = (seq.height, seq.width);
    let (mut gt_err, mut zero_err) = (0.0, 0.0);
    for s in &seq.samples {
        let Ok((u, v)) = flow_eval::gt::gt_for_window(&seq.gt, s.t0, s.t1).unwrap() else {
            continue;
        };
        let mut f: Vec<f32> = u.iter().chain(v.iter()).copied().collect();
        f.iter_mut()
            .filter(|x| !x.is_finite())
            .for_each(|x| *x = 0.0);
        let (p, z) = flow_net::eval::photometric_errors(&s.i0, &s.i1, &f, h, w).unwrap();
        gt_err += p;
        zero_err += z;
    }
    eprintln!("photometric error: GT flow {gt_err:.4}, zero flow {zero_err:.4}");
    assert!(gt_err < 0.8 * zero_err, "GT {gt_err} vs zero {zero_err}");
}

#[test]
fn the_sparse_photometric_check_keeps_the_flow_at_event_pixels_only() {
    // `event_masked` keeps a flow where the window has an event (both components) and
    // zeroes it elsewhere; events outside the frame are ignored.
    let events = dvs_events::EventBuffer::from_arrays(
        vec![0, 1, 2, 3],
        vec![1, 3, 1, 9],
        vec![0, 2, 0, 0],
        vec![true, false, false, true],
    )
    .unwrap();
    let (h, w) = (3, 4);
    let flow: Vec<f32> = (0..2 * h * w).map(|i| i as f32 + 1.0).collect();
    let kept = flow_net::eval::event_masked(&flow, events.as_slice(), h, w);
    for (i, (&k, &f)) in kept.iter().zip(&flow).enumerate() {
        let p = i % (h * w);
        let fired = p == 1 || p == 2 * w + 3;
        assert_eq!(k, if fired { f } else { 0.0 }, "element {i}");
    }
    // `score` reports the sparse check beside the dense one: with the GT for prediction
    // both beat zero flow and differ (the mask is applied); with zero flow all three agree.
    let rec = recording(14, 0.4);
    let seq = Sequence::from_recording("t", &rec, DataConfig::default()).unwrap();
    let (h, w) = (seq.height, seq.width);
    let cfg = protocol_for("synthetic", "t", 1);
    let picked: Vec<usize> = (0..seq.samples.len()).collect();
    let gt = |s: &flow_net::data::Sample| {
        let (u, v) = flow_eval::gt::gt_for_window(&seq.gt, s.t0, s.t1)
            .unwrap()
            .map_or_else(
                |_| (vec![0.0; h * w], vec![0.0; h * w]),
                |(u, v)| (u.iter().copied().collect(), v.iter().copied().collect()),
            );
        let f: Vec<f32> = u
            .into_iter()
            .chain(v)
            .map(|x| if x.is_finite() { x } else { 0.0 })
            .collect();
        Ok(f)
    };
    let sc = flow_net::eval::score(&seq, &cfg, &picked, false, gt).unwrap();
    eprintln!(
        "photometric: GT {:.5}, GT at events {:.5}, zero {:.5}",
        sc.photometric, sc.photometric_events, sc.photometric_zero
    );
    assert!(sc.photometric_events < sc.photometric_events_zero);
    assert!(sc.photometric < sc.photometric_events);
    let zero =
        flow_net::eval::score(&seq, &cfg, &picked, false, |_| Ok(vec![0.0; 2 * h * w])).unwrap();
    assert_eq!(zero.photometric, zero.photometric_zero);
    assert_eq!(zero.photometric_events, zero.photometric_zero);
    assert_eq!(zero.photometric_events_zero, zero.photometric_zero);
}

#[test]
fn a_sample_in_a_batch_gets_the_flow_it_gets_alone() {
    // Batching front-pads each slice position to the longest slice and gives samples with
    // fewer slices empty ones; neither may change a sample's flow.
    let rec = recording(15, 0.3);
    let seq = Sequence::from_recording("t", &rec, DataConfig::default()).unwrap();
    let mut with: Vec<_> = seq
        .samples
        .iter()
        .filter(|s| !s.slices.is_empty())
        .collect();
    with.sort_by_key(|s| s.slices.len());
    let (a, b) = (with[0], with[with.len() - 1]);
    assert!(
        a.slices.len() < b.slices.len()
            || a.slices
                .iter()
                .map(|c| c.steps)
                .ne(b.slices.iter().map(|c| c.steps))
    );
    let view = View {
        h: 40,
        w: 48,
        ..View::full(&seq)
    };
    // Temporal input channels go by each slice's own steps, not the padded slot's.
    for bins in [1, 3] {
        let mut cfg = tiny_net(Kind::Spiking);
        cfg.v_th = 0.4;
        cfg.input_bins = bins;
        let net = FlowNet::new(cfg, 8).unwrap();
        let flow_of = |items: &[(&Sequence, &flow_net::data::Sample, View)]| {
            let mut tape = stbp_autograd::Tape::no_grad();
            let vars = net.params.bind(&mut tape);
            let loss = flow_losses::LossConfig::default();
            let (_, f) = flow_net::train::batch_loss(&net, &mut tape, &vars, items, &loss.into())
                .unwrap()
                .unwrap();
            tape.value(f).data().to_vec()
        };
        let alone = flow_of(&[(&seq, a, view)]);
        let together = flow_of(&[(&seq, a, view), (&seq, b, view)]);
        assert!(alone.iter().any(|v| *v != 0.0));
        assert_eq!(alone, together[..alone.len()].to_vec(), "bins {bins}");
    }
}

/// A simulated recording cut one slice per frame interval, and a 32 x 40 view of it.
fn per_frame_sequence(seed: u64) -> (Sequence, View) {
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
fn two_single_slice_items(
    seq: &Sequence,
    view: View,
) -> Vec<(&Sequence, &flow_net::data::Sample, View)> {
    seq.samples
        .iter()
        .filter(|s| s.slices.len() == 1)
        .take(2)
        .map(|s| (seq, s, view))
        .collect()
}

#[test]
fn the_activity_regulariser_adds_the_mean_firing_rate_and_training_lowers_it() {
    let (seq, view) = per_frame_sequence(17);
    let items = two_single_slice_items(&seq, view);
    assert_eq!(items.len(), 2, "two samples of one slice");
    let mut c = train_config();
    c.net.v_th = 0.4;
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
        let (with, _) = flow_net::train::batch_loss(net, &mut tape, &vars, &items, &with_rate)
            .unwrap()
            .unwrap();
        let (without, _) = flow_net::train::batch_loss(net, &mut tape, &vars, &items, &loss.into())
            .unwrap()
            .unwrap();
        let (slots, _, _) = flow_net::data::batch(&items);
        let x = tape.leaf(
            stbp_autograd::Tensor::new(&[slots[0].steps * 2, 2, 32, 40], slots[0].spikes.clone())
                .unwrap(),
            false,
        );
        let out = net.forward(&mut tape, &vars, x, slots[0].steps).unwrap();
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
            let (l, _) = flow_net::train::batch_loss(&t.net, tape, &vars, &items, o)
                .unwrap()
                .unwrap();
            tape.value(l.total).data()[0] as f64
        };
        total(&mut tape, &objective) - total(&mut tape, &loss.into())
    };
    let gap = penalty(&only);
    let mut tape = stbp_autograd::Tape::no_grad();
    let vars = t.net.params.bind(&mut tape);
    let (slots, _, _) = flow_net::data::batch(&items);
    let x = tape.leaf(
        stbp_autograd::Tensor::new(&[slots[0].steps * 2, 2, 32, 40], slots[0].spikes.clone())
            .unwrap(),
        false,
    );
    let out = t.net.forward(&mut tape, &vars, x, slots[0].steps).unwrap();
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
    only.activity_layers = Some(vec!["enc9".into()]);
    let e = Trainer::new(only).unwrap_err();
    assert!(e.to_string().contains("enc9"), "{e}");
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
    straight.train(&seqs, &val, d.path(), false).unwrap();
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
    first.train(&seqs, &val, d2.path(), false).unwrap();
    let mut resumed = Trainer::resume(&flow_net::train::checkpoint_stem(d2.path())).unwrap();
    resumed.config.epochs = straight.config.epochs;
    resumed.train(&seqs, &val, d2.path(), false).unwrap();
    assert_eq!(resumed.net.params, straight.net.params);
    assert_eq!(resumed.average, straight.average);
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
        if path.extension().is_none_or(|e| e != "toml") {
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
    t.train(&seqs, &val, d.path(), false).unwrap();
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
    by_loss.train(&seqs, &val, d3.path(), false).unwrap();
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
    plain.train(&seqs, &val, d2.path(), false).unwrap();
    assert!(!best_stem(d2.path()).with_extension("toml").exists());
    assert!(plain.log.iter().all(|l| l.val_aee.is_none()));
    let mut blind = val[0].clone();
    blind.0.gt.clear();
    let err = Trainer::new(cfg)
        .unwrap()
        .train(&seqs, &[blind], d2.path(), false)
        .unwrap_err();
    assert!(err.to_string().contains("ground truth"), "{err}");
}

#[test]
fn calibration_brings_every_spiking_layer_to_the_target_activity() {
    let (steps, h, w) = (12, 32, 32);
    let x = spikes(steps, h, w, 0.01, 5);
    let mut net = FlowNet::new(tiny_net(Kind::Spiking), 3).unwrap();
    let activity = |net: &FlowNet| -> Vec<f64> {
        let (_, _, out) = net.infer_dense(&x, steps, h, w).unwrap();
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
fn side_heads_add_their_losses_on_a_short_path_and_leave_inference_alone() {
    let (seq, view) = per_frame_sequence(18);
    let items: Vec<_> = seq
        .samples
        .iter()
        .filter(|s| !s.slices.is_empty())
        .take(2)
        .map(|s| (&seq, s, view))
        .collect();
    let mut cfg = tiny_net(Kind::Spiking);
    cfg.v_th = 0.4;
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
        let (l, _) = flow_net::train::batch_loss(net, &mut tape, &vars, &items, &loss.into())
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
fn the_spike_count_twin_passes_whole_counts_and_a_straight_through_gradient() {
    use flow_net::TwinActivation;
    let mut cfg = tiny_net(Kind::Analog);
    cfg.twin_activation = TwinActivation::SpikeCount;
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
    let (_, _, outputs) = count.infer_dense(&x, steps, h, w).unwrap();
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
        (snn.config.kind, snn.config.tau, snn.config.reset),
        (Kind::Spiking, 1.0, Reset::Soft)
    );
    assert_eq!(snn.config.input_bins, count.config.input_bins);
    assert!(relu.to_integrate_and_fire(0, false).is_err());
    assert!(snn.to_integrate_and_fire(0, false).is_err());
    // The spiking network fires LIF spikes; the count activation is the twin's alone.
    let mut spiking = cfg;
    spiking.kind = Kind::Spiking;
    assert!(FlowNet::new(spiking, 3).is_err());
    let parsed: NetConfig = toml::from_str(
        &toml::to_string(&NetConfig {
            twin_activation: TwinActivation::SpikeCount,
            ..tiny_net(Kind::Analog)
        })
        .unwrap(),
    )
    .unwrap();
    assert_eq!(parsed.twin_activation, TwinActivation::SpikeCount);
}

#[test]
fn signed_neurons_fire_the_spike_count_twins_counts_where_the_soft_reset_does_not() {
    use flow_net::TwinActivation;
    let mut cfg = tiny_net(Kind::Analog);
    cfg.twin_activation = TwinActivation::SpikeCount;
    // Weights on a 1/64 grid make every sum exact in any order; a threshold off the grid
    // keeps sums off its multiples (where the twin counts and a neuron, firing above it,
    // does not).
    cfg.v_th = 0.74;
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
                let per = if net.config.kind == Kind::Spiking {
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
    assert_eq!(signed.config.reset, Reset::Signed);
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
    let mut capped_cfg = twin.config.clone();
    capped_cfg.max_spikes = Some(2);
    let capped_twin = FlowNet::from_params(capped_cfg, twin.params.clone()).unwrap();
    let (want_capped, want_capped_flow, _) = run(&capped_twin);
    assert!(
        want_capped.iter().flatten().any(|v| *v == 2.0) && want.iter().flatten().any(|v| *v > 2.0),
        "the cap does not bite"
    );
    let capped = capped_twin.to_integrate_and_fire(300, true).unwrap();
    assert_eq!(capped.config.max_spikes, Some(2));
    let (got, flow, _) = run(&capped);
    assert_eq!(got, want_capped);
    assert_eq!(flow, want_capped_flow);
    let mut p = Predictor::new(&capped, Engine::EventDriven, h, w).unwrap();
    assert_eq!(p.slice(&active, steps, 6000).unwrap(), want_capped_flow);
    // Integrate-and-fire neurons cannot keep a cap.
    assert!(capped_twin.to_integrate_and_fire(300, false).is_err());
    // Four levels per threshold (and the cap at 8 spikes): the SNN fires 4 times the
    // twin's activations, and its flow is the twin's.
    let mut fine_cfg = twin.config.clone();
    (fine_cfg.count_levels, fine_cfg.max_spikes) = (4, Some(8));
    let fine_twin = FlowNet::from_params(fine_cfg, twin.params.clone()).unwrap();
    let (want_fine, want_fine_flow, _) = run(&fine_twin);
    let fine = fine_twin.to_integrate_and_fire(300, true).unwrap();
    assert_eq!(fine.config.count_levels, 1);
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

/// [`train_config`] for the spike-count twin.
fn twin_train_config() -> TrainConfig {
    let mut c = train_config();
    c.net.kind = Kind::Analog;
    c.net.twin_activation = flow_net::TwinActivation::SpikeCount;
    c.net.init_gain = 1.0;
    c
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
    assert_eq!(t.net.config.kind, Kind::Spiking);
    // Not the fresh weights the run's own seed would give.
    let fresh = Trainer::new(TrainConfig {
        init: None,
        ..c.clone()
    })
    .unwrap();
    assert!(fresh.net.params != t.net.params);
    // The run chooses its own empty steps after each slice.
    let mut drained = c.clone();
    drained.net.drain_steps = 2;
    let t = Trainer::new(drained).unwrap();
    assert_eq!(t.net.config.drain_steps, 2);
    assert!(t.net.params == twin.net.params);
    // ... and signed neurons, when its `net` has them.
    let mut signed = c.clone();
    signed.net.reset = Reset::Signed;
    let t = Trainer::new(signed).unwrap();
    assert_eq!(t.net.config.reset, Reset::Signed);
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
    other.net.tau = 0.5;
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
    assert_eq!(run.net.config.drain_steps, 2);
    // The weights, epoch and log are the twin's; `net` is the converted network, in the
    // training configuration too, so that a resumed run trains the spiking network.
    assert!(run.net.params == twin.net.params);
    assert_eq!(
        run.net.config,
        twin.net.to_integrate_and_fire(2, false).unwrap().config
    );
    assert_eq!(run.config.net, run.net.config);
    assert_eq!(run.net.config.kind, Kind::Spiking);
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

#[test]
fn drain_steps_are_empty_steps_after_the_slice_dense_event_driven_and_in_training() {
    let (h, w) = (24, 32);
    let x = spikes(6, h, w, 0.15, 2);
    let active = lif_core::conv::active(&x);
    // Integrate-and-fire neurons with reset by subtraction, weights on a 1/64 grid so
    // that dense and event-driven sums are exact.
    let mut cfg = tiny_net(Kind::Spiking);
    cfg.tau = 1.0;
    cfg.reset = Reset::Soft;
    cfg.v_th = 0.4;
    let plain = on_grid(FlowNet::new(cfg.clone(), 5).unwrap());
    let drained = FlowNet::from_params(
        NetConfig {
            drain_steps: 4,
            ..cfg.clone()
        },
        plain.params.clone(),
    )
    .unwrap();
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
    let mut twin = NetConfig {
        drain_steps: 4,
        ..cfg
    };
    twin.kind = Kind::Analog;
    let e = twin.validate().err().unwrap().to_string();
    assert!(e.contains("drain_steps"), "{e}");
    // A configuration without the field reads as none.
    let text = toml::to_string(&plain.config).unwrap();
    assert!(!text.contains("drain_steps"));
    let back: NetConfig = toml::from_str(&toml::to_string(&drained.config).unwrap()).unwrap();
    assert_eq!(back.drain_steps, 4);
}

#[test]
fn a_training_config_with_an_unknown_key_or_an_impossible_value_is_refused_by_name() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let text = std::fs::read_to_string(root.join("configs/default.toml")).unwrap();
    let parse = |t: &str| toml::from_str::<TrainConfig>(t);
    let good = parse(&text).unwrap();
    // A typo at the top level, in [net] and in [data] is an error that names it.
    for (at, key) in [
        ("epochs = 300", "learning_rate = 0.1\nepochs = 300"),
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
    let zero =
        flow_net::eval::score(&seq, &cfg, &chosen, false, |_| Ok(vec![0.0; 2 * h * w])).unwrap();
    let (f0, r0) = zero.warp.unwrap();
    assert!(
        (f0 - 1.0).abs() < 1e-12 && (r0 - 1.0).abs() < 1e-12,
        "{f0} {r0}"
    );
    let truth = flow_net::eval::score(&seq, &cfg, &chosen, false, |s| {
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
    let (with, flow) = flow_net::train::batch_loss(&t.net, &mut tape, &vars, &items, &blurred)
        .unwrap()
        .unwrap();
    let (without, _) = flow_net::train::batch_loss(&t.net, &mut tape, &vars, &items, &sharp)
        .unwrap()
        .unwrap();
    let (_, i0, i1) = flow_net::data::batch(&items);
    let frame = |d: Vec<f32>| stbp_autograd::Tensor::new(&[2, 1, 32, 40], d).unwrap();
    let (i0, i1) = (frame(i0), frame(i1));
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
