//! How well can the architecture do with ground truth? Trains a network on the
//! simulator's exact flow (L1 between the composed flow and the GT, no photometric term)
//! and scores it on test suites with the same protocol as `spikeflow eval`. This is not
//! the paper's method (which is self-supervised); it bounds what the self-supervised
//! training can reach from the same input with the same budget.
//!
//! `cargo run --release -p flow-net --example supervised_bound -- KIND STEPS TRAIN,...
//! TEST,... [tau=F] [head_decay=F] [bins=N] [lr=F] [reset=paper|hard|soft] [surrogate=F]
//! [gain=F] [flow_gain=F] [bin_us=N] [threads=N] [calibrate=RATE] [widths=A,B,C,D]
//! [mask=events] [side=W] [act=count] [convert] [finetune=N] [drain=N]`
//! e.g. `... -- analog 2000 sim-random-train1,sim-indoor_flying-train sim-indoor_flying1`.
//! KIND is `analog` (one slice per frame interval), `spiking` (adaptive slices) or
//! `spiking-per-frame` (one slice per frame interval, 1 ms steps); `tau` the membrane decay
//! (default the small preset's), `head_decay` the head's leaky group
//! (`NetConfig::head_decay`, default none), `bins` the input's temporal bins per
//! polarity (`NetConfig::input_bins`, default 1: plain ON/OFF spikes, the count image);
//! `lr` Adam's learning rate (default 1e-3), `reset`, `surrogate` (its width) and `gain`
//! (`init_gain`) the spiking layers' options, `flow_gain` the head's output factor,
//! `bin_us` the spike tensor's time step (default 1000 µs), `threads` the tape's (default
//! 2), `calibrate` the spiking layers' activity after [`FlowNet::calibrate`] on the
//! first batch (one rate for all, or eight comma-separated with `-` for a layer left
//! alone; default none: `init_gain` alone), `widths` the encoder's, `mask=events` the L1
//! on the pixels with events only (what the AEE scores), `side` the side heads' weight
//! (`NetConfig::side_heads`: the L1 of each side head's flow joins the loss times W),
//! `act=count` the analog twin's spike-count activation (`TwinActivation::SpikeCount`,
//! with `gain` as its initial weights' factor), `convert` (with `act=count`) the trained
//! twin's weights scored again in integrate-and-fire neurons
//! (`FlowNet::to_integrate_and_fire`, event-driven), `finetune` (with `act=count`) N more
//! steps of STBP on the converted network, which is then the one scored, `drain` the
//! spiking (or converted) network's empty steps after each slice
//! (`NetConfig::drain_steps`, default 0);
//! views are random 64 x 64 crops without flips, batch 8, seed 1. Prints the mean L1 of each 100 steps (and zero
//! flow's on the same batches), each layer's gradient relative to its weights every 100
//! steps, and per test suite the AEE, the AEE of the training GT's median flow as a
//! constant (what a network that learnt no motion predicts) and each layer's spike
//! activity.
#![allow(clippy::unwrap_used)]

use flow_net::config::{Kind, NetConfig};
use flow_net::data::{DataConfig, Sample, Sequence, Slicing, View};
use flow_net::datasets::{Manifest, sequence};
use flow_net::eval::{Engine, evaluate};
use flow_net::model::FlowNet;
use rand::{Rng, SeedableRng};
use stbp_autograd::{Adam, Tape, Tensor};

/// The GT of `s` inside `v` as `[2, h, w]` (0 where it is undefined), or `None`.
fn gt_in_view(seq: &Sequence, s: &Sample, v: View) -> Option<Vec<f32>> {
    let (u, w) = seq.ground_truth(s).ok()??;
    let mut out = v.flow(&u, &w);
    out.iter_mut()
        .filter(|g| !g.is_finite())
        .for_each(|g| *g = 0.0);
    Some(out)
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let usage = || -> ! {
        eprintln!(
            "usage: supervised_bound analog|spiking|spiking-per-frame STEPS TRAIN,... TEST,... [tau=F] [head_decay=F] [bins=N] [lr=F] [reset=paper|hard|soft] [surrogate=F] [gain=F] [flow_gain=F] [bin_us=N] [threads=N] [calibrate=RATE] [widths=A,B,C,D] [mask=events] [side=W] [act=count] [convert] [finetune=N] [drain=N]"
        );
        std::process::exit(2);
    };
    let [kind, steps, train, test, options @ ..] = args.as_slice() else {
        usage()
    };
    let small = NetConfig::small();
    let mut net_cfg = small.clone();
    let (mut lr, mut threads, mut calibrate, mut masked, mut convert, mut finetune) =
        (1e-3, 2, None::<Vec<Option<f64>>>, false, false, 0);
    let (mut drain, mut bin_us, mut counts) = (0, 1000, false);
    for o in options {
        match o.split_once('=') {
            Some(("tau", v)) => net_cfg.spiking_mut().unwrap().lif.tau = v.parse().unwrap(),
            Some(("head_decay", v)) => net_cfg.head_decay = Some(v.parse().unwrap()),
            Some(("bins", v)) => net_cfg.input_bins = v.parse().unwrap(),
            Some(("lr", v)) => lr = v.parse().unwrap(),
            Some(("reset", v)) => {
                net_cfg.spiking_mut().unwrap().lif.reset = match v {
                    "paper" => lif_core::Reset::Paper,
                    "hard" => lif_core::Reset::Hard,
                    "soft" => lif_core::Reset::Soft,
                    _ => usage(),
                }
            }
            Some(("surrogate", v)) => {
                net_cfg.spiking_mut().unwrap().lif.surrogate = lif_core::Surrogate::Rectangle {
                    width: v.parse().unwrap(),
                }
            }
            Some(("gain", v)) => net_cfg.init_gain = v.parse().unwrap(),
            Some(("flow_gain", v)) => net_cfg.flow_gain = v.parse().unwrap(),
            Some(("bin_us", v)) => bin_us = v.parse().unwrap(),
            Some(("threads", v)) => threads = v.parse().unwrap(),
            Some(("mask", "events")) => masked = true,
            Some(("side", v)) => net_cfg.side_heads = Some(v.parse().unwrap()),
            Some(("act", "count")) => counts = true,
            None if o == "convert" => convert = true,
            Some(("finetune", v)) => finetune = v.parse().unwrap(),
            Some(("drain", v)) => drain = v.parse().unwrap(),
            Some(("calibrate", v)) => {
                let t: Vec<Option<f64>> = v
                    .split(',')
                    .map(|x| (x != "-").then(|| x.parse().unwrap()))
                    .collect();
                calibrate = Some(if t.len() == 1 { vec![t[0]; 8] } else { t });
            }
            Some(("widths", v)) => {
                let w: Vec<usize> = v.split(',').map(|x| x.parse().unwrap()).collect();
                net_cfg.widths = w.try_into().unwrap_or_else(|_| usage());
            }
            _ => usage(),
        }
    }
    let per_frame = kind != "spiking";
    let kind = if kind.starts_with("spiking") {
        Kind::Spiking
    } else {
        Kind::Analog
    };
    let steps: usize = steps.parse().unwrap();
    let m = Manifest::repository().unwrap();
    let dir = m.data_dir(None);
    let data = DataConfig {
        slicing: if per_frame {
            Slicing::PerFrame
        } else {
            Slicing::Adaptive
        },
        bin_us,
        ..DataConfig::default()
    };
    let load = |names: &str| -> Vec<_> {
        names
            .split(',')
            .map(|n| sequence(&m, n, &dir, data).unwrap())
            .collect()
    };
    let train = load(train);
    match (kind, net_cfg.spiking_mut()) {
        (Kind::Spiking, Some(s)) => s.drain_steps = drain,
        _ if counts => {
            net_cfg = net_cfg.with_twin(flow_net::Activation::SpikeCount {
                v_th: 0.75,
                max_spikes: None,
                levels: 1,
            })
        }
        _ => net_cfg = net_cfg.with_kind(kind),
    }
    let (h, w) = (net_cfg.height, net_cfg.width);
    let mut net = FlowNet::new(net_cfg, 1).unwrap();
    let mut adam = Adam::new(&net.params, lr);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let start = std::time::Instant::now();
    let (mut window, mut window_zero) = (0f64, 0f64);
    // A sample of the training GT, for its median flow: the constant that minimises the
    // L1 loss, what a network that learnt no motion would predict.
    let mut seen_gt: [Vec<f32>; 2] = [Vec::new(), Vec::new()];
    // With `finetune`, a second phase trains the converted network by STBP.
    for (phase, steps) in [steps, finetune].into_iter().enumerate() {
        if phase == 1 {
            if steps == 0 {
                break;
            }
            net = net.to_integrate_and_fire(drain, false).unwrap();
            adam = Adam::new(&net.params, lr);
            println!("fine-tuning the integrate-and-fire network for {steps} steps");
        }
        for step in 0..steps {
            let (mut items, mut gt) = (Vec::new(), Vec::new());
            while items.len() < 8 {
                let (seq, _) = &train[rng.random_range(0..train.len())];
                let s = &seq.samples[rng.random_range(0..seq.samples.len())];
                let v = View {
                    y0: rng.random_range(0..=seq.height - h),
                    x0: rng.random_range(0..=seq.width - w),
                    h,
                    w,
                    ..View::full(seq)
                };
                if s.slices.is_empty() {
                    continue;
                }
                if let Some(g) = gt_in_view(seq, s, v) {
                    items.push(flow_net::data::BatchItem::new(seq, s, v));
                    gt.extend(g);
                }
            }
            if let Some(target) = calibrate.take() {
                let slots = flow_net::data::batch(&items).slots;
                let slot = &slots[0];
                let x = net
                    .input(&slot.spikes, slot.steps, &slot.lengths, h, w)
                    .unwrap();
                let f = net.calibrate(&x, slot.steps, &target).unwrap();
                let f: Vec<String> = f.iter().map(|v| format!("{v:.3}")).collect();
                println!(
                    "calibrated to {target:?} activity: weight factors {}",
                    f.join(", ")
                );
            }
            let mut tape = Tape::new().with_threads(threads);
            let vars = net.params.bind(&mut tape);
            let out = flow_net::train::batch_flows(&net, &mut tape, &vars, &items, None)
                .unwrap()
                .unwrap();
            for (i, c) in gt.chunks(h * w).enumerate() {
                seen_gt[i % 2].extend(c.iter().step_by(16));
            }
            // With `mask=events`, the L1 counts only pixels where the sample has events, as
            // the evaluation's AEE does (MVSEC's event mask).
            let mask = if masked {
                flow_net::train::event_pixel_mask(&items)
            } else {
                vec![1f32; gt.len()]
            };
            let kept = mask.iter().sum::<f32>().max(1.0);
            window_zero += gt
                .iter()
                .zip(&mask)
                .map(|(v, m)| f64::from(v.abs() * m))
                .sum::<f64>()
                / f64::from(kept);
            let g = tape.leaf(Tensor::new(&[8, 2, h, w], gt).unwrap(), false);
            let mv = tape.leaf(Tensor::new(&[8, 2, h, w], mask).unwrap(), false);
            let l1_of =
                |tape: &mut Tape, flow| flow_losses::ground_truth_l1(tape, flow, g, mv).unwrap();
            let l1 = l1_of(&mut tape, out.flow);
            let value = tape.value(l1).data()[0];
            let mut total = l1;
            for &f in &out.sides {
                let side = l1_of(&mut tape, f);
                let side = tape.scale(side, net.config.side_heads.unwrap_or(0.0));
                total = tape.add(total, side).unwrap();
            }
            let grads = tape.backward(total).unwrap();
            if step % 100 == 0 {
                // How steep the loss is in each layer, against the layer's scale (Adam
                // normalises its steps, so this is not how far a step moves the weights).
                let norm = |t: &Tensor| {
                    t.data()
                        .iter()
                        .map(|x| f64::from(x * x))
                        .sum::<f64>()
                        .sqrt()
                };
                let rel: Vec<String> = flow_net::model::LAYER_NAMES
                    .iter()
                    .chain(&flow_net::model::SIDE_NAMES)
                    .zip(&vars)
                    .map(|(n, v)| {
                        let g = grads.get(*v).map_or(0.0, norm);
                        format!("{n} {:.1e}", g / norm(tape.value(*v)).max(1e-30))
                    })
                    .collect();
                println!("step {step}: |grad| / |weight|: {}", rel.join(", "));
            }
            adam.update(&mut net.params, &vars, &grads).unwrap();
            window += f64::from(value);
            if (step + 1) % 100 == 0 {
                println!(
                    "steps {}-{step}: mean L1 {:.4} (zero flow {:.4})",
                    step - 99,
                    window / 100.0,
                    window_zero / 100.0
                );
                (window, window_zero) = (0.0, 0.0);
            }
        }
    }
    println!(
        "{} steps of batch 8 in {:.0} s",
        steps + finetune,
        start.elapsed().as_secs_f64()
    );
    let median = |v: &mut Vec<f32>| {
        v.sort_by(f32::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(0.0)
    };
    let [mut su, mut sv] = seen_gt;
    let (cu, cv) = (median(&mut su), median(&mut sv));
    for (seq, protocol) in load(test) {
        let r = evaluate(
            &net,
            &seq,
            Engine::Dense,
            &protocol,
            None,
            &flow_net::progress::Quiet,
        )
        .unwrap();
        let (a, z) = (r.metrics.unwrap(), r.zero_flow.unwrap());
        println!(
            "{}: supervised {:?} AEE {:.3} against zero flow's {:.3} ({} frame pairs)",
            seq.name,
            net.config.kind(),
            a.aee,
            z.aee,
            a.windows
        );
        let constant = flow_net::eval::score(
            &seq,
            &protocol,
            &flow_net::eval::chosen(&seq, None),
            &flow_net::progress::Quiet,
            |_| {
                let plane = seq.height * seq.width;
                let mut f = vec![cu; 2 * plane];
                f[plane..].fill(cv);
                Ok(f)
            },
        )
        .unwrap();
        println!(
            "  the training GT's median flow ({cu:.3}, {cv:.3}) everywhere: AEE {:.3}",
            constant.metrics.unwrap().aee
        );
        let activity = |r: &flow_net::eval::SeqReport| -> String {
            let act: Vec<String> = r
                .layer_activity
                .iter()
                .map(|(l, a)| format!("{l} {:.2}%", 100.0 * a))
                .collect();
            act.join(", ")
        };
        let counting = net.config.is_spike_count_twin();
        if net.config.kind() == Kind::Spiking || counting {
            let what = if counting {
                "neurons with a spike"
            } else {
                "spike activity"
            };
            println!("  {what}: {}", activity(&r));
        }
        if convert && counting {
            let snn = net.to_integrate_and_fire(drain, false).unwrap();
            let rs = evaluate(
                &snn,
                &seq,
                Engine::EventDriven,
                &protocol,
                None,
                &flow_net::progress::Quiet,
            )
            .unwrap();
            println!(
                "  converted to integrate-and-fire: AEE {:.3}; spike activity: {}",
                rs.metrics.as_ref().unwrap().aee,
                activity(&rs)
            );
        }
    }
}
