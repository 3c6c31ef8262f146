//! Where does ANN-to-SNN conversion lose the flow? Runs a spike-count twin's checkpoint
//! and the same weights in integrate-and-fire neurons ([`FlowNet::to_integrate_and_fire`])
//! on the samples of test suites, and compares each layer's spike counts over a frame
//! interval with the twin's counts.
//!
//! `cargo run --release -p flow-net --example conversion_gap -- CHECKPOINT SUITE,...
//! [drain=N] [max=N] [signed]` (`max` frame pairs per suite, default 40, spread over the
//! suite; `signed` converts to signed neurons, `lif_core::Reset::Signed`).
//!
//! Per layer it prints the twin's spikes and the SNN's (summed over neurons and samples),
//! the share of the twin's spikes the SNN gets wrong (`sum |S - C|` over `sum C`) and,
//! to tell a layer's own loss from what its input already lost, the SNN's own error: `S`
//! against `floor(max(X, 0) / V_th)` (at most `max_spikes`), the count the twin's
//! activation gives on the
//! SNN's summed input current `X` (after the convolution). With `tau = 1` and reset by
//! subtraction the membrane ends at `r = X - V_th S`, so a neuron's count is the twin's
//! exactly when `0 <= r < V_th`; `over` counts the spikes of neurons whose later input
//! took back charge they had fired (`r < 0`), `under` those still held above the
//! threshold when the slice ended below their cap (`r >= V_th`; drain steps let them
//! fire). A twin with `count_levels` L is compared at L spikes per unit. Last, the
//! flows' mean end-point distance between the two networks and the twin's mean flow
//! magnitude, on the pixels with events.
#![allow(clippy::unwrap_used)]

use flow_net::data::sum_over_steps;
use flow_net::datasets::{Manifest, sequence};
use flow_net::model::FlowNet;

mod common;
use common::{fail, forward_whole_frame, per_frame_run};

/// Per layer: twin spikes, SNN spikes, sum |S - C|, SNN's own over- and under-count.
#[derive(Default, Clone, Copy)]
struct Gap {
    twin: f64,
    snn: f64,
    diff: f64,
    over: f64,
    under: f64,
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [ckpt, suites, options @ ..] = args.as_slice() else {
        fail("usage: conversion_gap CHECKPOINT SUITE,... [drain=N] [max=N] [signed]");
    };
    let (mut drain, mut max, mut signed) = (0usize, 40usize, false);
    for o in options {
        if o == "signed" {
            signed = true;
            continue;
        }
        match o.split_once('=') {
            Some(("drain", v)) => drain = v.parse().unwrap(),
            Some(("max", v)) => max = v.parse().unwrap(),
            _ => fail(format!("unknown option {o}")),
        }
    }
    let run = per_frame_run("conversion_gap", ckpt);
    let twin = run.net.clone();
    let snn = twin.to_integrate_and_fire(drain, signed).unwrap();
    // A twin with `count_levels` L passes on its counts divided by L; a neuron at its
    // `max_spikes` holds the rest of its charge by design.
    let flow_net::Neurons::Twin(flow_net::Twin {
        activation:
            flow_net::Activation::SpikeCount {
                v_th,
                max_spikes,
                levels,
            },
        ..
    }) = twin.config.neurons
    else {
        unreachable!("to_integrate_and_fire converts the spike-count twin only")
    };
    let (v_th, levels) = (f64::from(v_th), f64::from(levels));
    let cap = max_spikes.map_or(f64::INFINITY, f64::from);
    let names: Vec<String> = twin.layers().iter().map(|l| l.name.to_string()).collect();
    let m = Manifest::repository().unwrap();
    let dir = m.data_dir(None);
    for suite in suites.split(',') {
        let (seq, _) = sequence(&m, suite, &dir, run.config.data).unwrap();
        let every = (seq.samples.len() / max.max(1)).max(1);
        let mut gaps = vec![Gap::default(); names.len() - 1];
        let (mut epe, mut mag, mut pixels) = (0f64, 0f64, 0usize);
        for s in seq.samples.iter().step_by(every).take(max) {
            // Per-frame slicing (checked above): one slot, one slice per sample.
            let run_net = |net: &FlowNet| {
                let (tape, out) = forward_whole_frame(net, &seq, s);
                let get = |v| tape.value(v).data().to_vec();
                let flow = get(out.flow);
                let outs: Vec<Vec<f32>> = out.layer_outputs.iter().map(|&v| get(v)).collect();
                let ins: Vec<Vec<f32>> = out.layer_inputs.iter().map(|&v| get(v)).collect();
                (flow, outs, ins)
            };
            let (tf, touts, _) = run_net(&twin);
            let (sf, souts, sins) = run_net(&snn);
            for (k, g) in gaps.iter_mut().enumerate() {
                let per = touts[k].len();
                let s_count = sum_over_steps(&souts[k], per);
                let s_in = sum_over_steps(&sins[k], per);
                for ((&c, &sc), &xin) in touts[k].iter().zip(&s_count).zip(&s_in) {
                    let (c, sc, xin) = (levels * f64::from(c), f64::from(sc), f64::from(xin));
                    g.twin += c;
                    g.snn += sc;
                    g.diff += (sc - c).abs();
                    let own = (xin.max(0.0) / v_th).floor().min(cap);
                    let r = xin - v_th * sc;
                    if r < 0.0 {
                        g.over += sc - own;
                    } else if r >= v_th && sc < cap {
                        g.under += own - sc;
                    }
                }
            }
            // Pixels with events in the frame interval (either polarity, any step).
            let plane = seq.height * seq.width;
            let mut active = vec![false; plane];
            for &a in &s.slices[0].active {
                active[a as usize % plane] = true;
            }
            for (p, &on) in active.iter().enumerate() {
                if on {
                    let (du, dv) = (sf[p] - tf[p], sf[plane + p] - tf[plane + p]);
                    epe += f64::from((du * du + dv * dv).sqrt());
                    mag += f64::from((tf[p] * tf[p] + tf[plane + p] * tf[plane + p]).sqrt());
                    pixels += 1;
                }
            }
        }
        println!(
            "{suite} (drain {drain}{}):",
            if signed { ", signed" } else { "" }
        );
        println!("  layer   twin spikes    SNN spikes  |S-C|/C   over/C  under/C");
        for (name, g) in names.iter().zip(&gaps) {
            let c = g.twin.max(1.0);
            println!(
                "  {name:<6} {:>12.0} {:>13.0} {:>8.3} {:>8.3} {:>8.3}",
                g.twin,
                g.snn,
                g.diff / c,
                g.over / c,
                g.under / c
            );
        }
        let px = pixels.max(1) as f64;
        println!(
            "  flow: SNN - twin end-point distance {:.3} px, twin magnitude {:.3} px ({pixels} pixels)",
            epe / px,
            mag / px
        );
    }
}
