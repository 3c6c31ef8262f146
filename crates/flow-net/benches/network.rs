//! Training throughput (samples/s) of the `small` and `paper` presets on 2 threads with
//! the share of time per op, and inference latency per slice, dense vs event-driven on
//! one core, next to the slice's own duration (real time = latency below duration).
//! Data: simulated driving at 128 x 128 (small) and 256 x 256 (paper), adaptive slices.
//! The small preset runs the shipped weights (`weights/default.*`), the paper preset a
//! fresh initialisation. The training steps of batch 1 are timed again in PyTorch on the
//! same slices' shapes and spike density by `benches/torch_network.py` (Python from
//! `$TORCH_PYTHON`, default `python3`; skipped with a printed reason without torch).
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

/// Times training steps; returns the median seconds and, for batch 1, the first sample's
/// slice lengths and input spike density (what the PyTorch reference needs).
fn train_throughput(
    name: &str,
    net: NetConfig,
    seq: &Sequence,
    batch: usize,
    runs: usize,
) -> (f64, Vec<usize>, f64) {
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
            .map(|i| {
                flow_net::data::BatchItem::new(seq, samples[(r * batch + i) % samples.len()], view)
            })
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
    let first = samples[0];
    let steps: Vec<usize> = first.slices.iter().map(|c| c.steps).collect();
    let cells: usize = steps.iter().map(|t| t * 2 * view.h * view.w).sum();
    let active: usize = first
        .slices
        .iter()
        .map(|c| view.spikes(c, seq.height, seq.width, 0).len())
        .sum();
    (m, steps, active as f64 / cells.max(1) as f64)
}

/// The same training step in PyTorch (median seconds), or why there is none.
fn torch_step(net: &NetConfig, steps: &[usize], density: f64, runs: usize) -> Result<f64, String> {
    let python = std::env::var("TORCH_PYTHON").unwrap_or_else(|_| "python3".into());
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/benches/torch_network.py");
    let lif = net
        .spiking()
        .ok_or("PyTorch's step is the spiking network's")?
        .lif;
    let lif_core::Surrogate::Rectangle {
        width: surrogate_width,
    } = lif.surrogate
    else {
        return Err("PyTorch's step takes the rectangle surrogate".into());
    };
    let arg = serde_json::json!({"threads": 2, "h": net.height, "w": net.width,
        "widths": net.widths, "kernel": net.kernel, "steps": steps, "density": density,
        "runs": runs, "v_th": lif.v_th, "tau": lif.tau,
        "surrogate_width": surrogate_width, "lambda": 0.5})
    .to_string();
    let out = std::process::Command::new(&python)
        .arg(script)
        .arg(arg)
        .output()
        .map_err(|e| format!("{python}: {e}"))?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        return Err(format!(
            "{python} {script} failed: {}",
            err.lines().last().unwrap_or("")
        ));
    }
    let v: serde_json::Value =
        serde_json::from_slice(&out.stdout).map_err(|e| format!("{script}: {e}"))?;
    v["step"]
        .as_f64()
        .ok_or_else(|| format!("{script}: no `step` in its output"))
}

/// Prints our training step against PyTorch's on the same shapes.
fn compare(name: &str, net: &NetConfig, ours: f64, steps: &[usize], density: f64, runs: usize) {
    match torch_step(net, steps, density, runs) {
        Ok(t) => println!(
            "training step, {name}, batch 1, {} slices of {} steps in all, input density {:.2} %: ours {ours:.2} s, PyTorch {t:.2} s (2 threads): ours / PyTorch = {:.2}x",
            steps.len(),
            steps.iter().sum::<usize>(),
            100.0 * density,
            ours / t
        ),
        Err(e) => println!("training step, {name}: no PyTorch reference ({e})"),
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
    let runs = if quick { 2 } else { 5 };
    let (m, steps, density) = train_throughput("small", NetConfig::small(), &small, 1, runs);
    compare("small", &NetConfig::small(), m, &steps, density, runs);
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
    let runs = if quick { 1 } else { 2 };
    let (m, steps, density) = train_throughput("paper", NetConfig::paper(), &paper, 1, runs);
    compare("paper", &NetConfig::paper(), m, &steps, density, runs);
}
