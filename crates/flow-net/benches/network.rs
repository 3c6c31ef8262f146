//! Training throughput (samples/s) of the `small` and `paper` presets on 2 threads with
//! the share of time per op, and inference latency per slice, dense vs event-driven on
//! one core, next to the slice's own duration (real time = latency below duration).
//! Data: simulated driving at 128 x 128 (small) and 256 x 256 (paper), adaptive slices.
//! The small preset runs the shipped weights (`weights/default.*`), the paper preset a
//! fresh initialisation.
//!
//! `cargo bench -p flow-net --bench network [-- --quick]`

use dvs_events::Recording;
use flow_net::data::{DataConfig, Sequence, View};
use flow_net::eval::{Engine, Predictor};
use flow_net::train::{TrainConfig, Trainer};
use flow_net::{FlowNet, NetConfig};
use std::time::Instant;

fn recording(size: u16, secs: f64) -> Recording {
    let sim =
        dvs_sim::Simulation::preset("driving", size, size, 5, secs, |_| {}).expect("simulation");
    sim.to_recording("bench")
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn train_throughput(name: &str, net: NetConfig, seq: &Sequence, batch: usize, runs: usize) {
    let mut cfg = TrainConfig::new(net);
    cfg.batch = batch;
    cfg.threads = 2;
    cfg.photometric_mean = true;
    let mut t = Trainer::new(cfg.clone()).expect("trainer");
    let samples: Vec<_> = seq
        .samples
        .iter()
        .filter(|s| !s.slices.is_empty())
        .collect();
    let view = View {
        h: cfg.net.height.min(seq.height),
        w: cfg.net.width.min(seq.width),
        ..View::full(seq)
    };
    let mut times = Vec::new();
    for r in 0..runs {
        let items: Vec<_> = (0..batch)
            .map(|i| (seq, samples[(r * batch + i) % samples.len()], view))
            .collect();
        let start = Instant::now();
        t.step(&items).expect("step");
        times.push(start.elapsed().as_secs_f64());
    }
    let m = median(times);
    println!(
        "training, {name}: batch {batch} at {}x{}, 2 threads: {:.2} s per step (median of {runs}), {:.2} samples/s",
        view.w,
        view.h,
        m,
        batch as f64 / m
    );
    for (op, f, b, share) in t.profile.rows().iter().take(6) {
        println!(
            "    {op:<12} forward {f:>7.2} s backward {b:>7.2} s  {:>5.1} %",
            100.0 * share
        );
    }
}

fn latency(name: &str, net: &FlowNet, seq: &Sequence, slices: usize) {
    for engine in [Engine::Dense, Engine::EventDriven] {
        let mut p = Predictor::new(net, engine, seq.height, seq.width).expect("predictor");
        let mut per = Vec::new();
        for c in seq
            .samples
            .iter()
            .flat_map(|s| s.slices.iter())
            .take(slices)
        {
            let start = Instant::now();
            p.slice(&c.active, c.steps, c.t1 - c.t0).expect("slice");
            per.push(start.elapsed().as_secs_f64());
        }
        let m = median(per) * 1e3;
        let dur = p.slice_duration_us as f64 / 1e3 / p.slices.max(1) as f64;
        println!(
            "inference, {name}, {engine:?}, 1 core: {m:.2} ms per slice (median of {}), slices last {dur:.2} ms: {:.2}x real time, spike activity {:.2} %",
            p.slices,
            dur / m,
            100.0 * p.energy().map_or(0.0, |e| e.spike_activity)
        );
    }
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let small_rec = recording(128, 1.0);
    let small = Sequence::from_recording("driving-128", &small_rec, DataConfig::default())
        .expect("sequence");
    let shipped = Trainer::resume(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../weights/default"),
    )
    .map(|t| t.net)
    .unwrap_or_else(|_| FlowNet::new(NetConfig::small(), 1).expect("net"));
    train_throughput(
        "small",
        NetConfig::small(),
        &small,
        8,
        if quick { 2 } else { 5 },
    );
    latency(
        "small (shipped weights)",
        &shipped,
        &small,
        if quick { 20 } else { 100 },
    );
    let paper_rec = recording(256, if quick { 0.15 } else { 0.3 });
    let paper = Sequence::from_recording("driving-256", &paper_rec, DataConfig::default())
        .expect("sequence");
    let net = FlowNet::new(NetConfig::paper(), 1).expect("net");
    latency(
        "paper (fresh weights)",
        &net,
        &paper,
        if quick { 3 } else { 10 },
    );
    train_throughput(
        "paper",
        NetConfig::paper(),
        &paper,
        1,
        if quick { 1 } else { 2 },
    );
}
