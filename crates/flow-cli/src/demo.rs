//! `spikeflow demo`, the README's main job: simulate a short test sequence, slice it as
//! the shipped network does (`configs/default.toml`: one slice per frame interval, seen in
//! one pass), predict flow with the shipped weights (compiled into the binary) by
//! event-driven inference, evaluate against the simulator's exact ground truth beside zero
//! flow and a classical baseline, and write a report with pictures. Beside it, the
//! shipped converted network (`weights/converted.*`, `cargo xtask train-converted`: the
//! spike-count twin in signed spiking neurons, one slice per frame, the event gate) on
//! the same events. `--train` trains a network for a short budget instead of loading the
//! shipped STBP one.

use crate::bars::Bars;
use anyhow::{Context, Result};
use dvs_events::{Recording, Resolution, png, repr};
use flow_eval::colour::{error_to_gray, flow_to_rgb};
use flow_net::data::Sequence;
use flow_net::eval::{self, Engine};
use flow_net::model::FlowNet;
use flow_net::progress::Quiet;
use flow_net::train::{TrainConfig, Trainer};
use ndarray::Array2;
use std::path::Path;
use std::time::Instant;

/// The demo sequence's length: as long as a test suite's, since the room preset's
/// first seconds differ from seed to seed (from near-still to fast turns), and 1.5 s
/// scored the shipped networks anywhere from 0.46 to 1.17 x zero flow over seeds 1-5.
const DEMO_SECS: f64 = 5.0;

const TRAIN_CONFIG: &str = include_str!("../../../configs/default.toml");

fn simulate(preset: &str, size: u16, seed: u64, secs: f64, name: &str) -> Result<Recording> {
    let bar = indicatif::ProgressBar::new(1000);
    bar.set_message(format!("simulating {name}"));
    let sim = dvs_sim::Simulation::preset(preset, size, size, seed, secs, |f| {
        bar.set_position((f * 1000.0) as u64)
    })?;
    bar.finish_and_clear();
    Ok(sim.to_recording(name))
}

fn plane(f: &[f32], c: usize, h: usize, w: usize) -> Result<Array2<f32>> {
    Ok(Array2::from_shape_vec(
        (h, w),
        f[c * h * w..(c + 1) * h * w].to_vec(),
    )?)
}

pub fn run(out: &Path, seed: u64, train: bool) -> Result<()> {
    let t0 = Instant::now();
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    println!(
        "[1/6] simulating {DEMO_SECS} s of the 3-D room-flying scene at 128 x 128 (seed {seed}), exact ground truth"
    );
    let rec = simulate(
        "room-flying",
        128,
        300 + seed,
        DEMO_SECS,
        "demo test sequence",
    )?;
    println!(
        "      {} events, {} gray frames",
        rec.events.len(),
        rec.frames.len()
    );

    println!("[2/6] loading the network");
    let wdir = out.join("weights");
    let (net, cfg) = load_network(out, &wdir, seed, train, t0)?;
    let conv = flow_net::shipped::CONVERTED
        .unpack(&wdir)
        .context("loading the shipped converted weights")?;
    let gate = conv.net.config.event_gate;
    let gate = gate.map_or("none".into(), |g| format!("{}:{}", g.radius, g.events));
    let (epochs, slicing) = (conv.epoch, conv.config.data.slicing.name());
    println!(
        "      beside it, the converted network ({epochs} epochs of its twin, {slicing}, signed neurons, event gate {gate})"
    );

    println!("[3/6] slicing ({})", cfg.data.slicing.name());
    let seq = Sequence::from_recording(
        &format!("demo, {} slices", cfg.data.slicing.name()),
        &rec,
        cfg.data,
    )?;
    let (per, most, ms) = seq.slice_stats();
    println!(
        "      {} frame pairs, {per:.1} slices each (at most {most}), mean slice {ms:.2} ms",
        seq.samples.len()
    );
    let conv_seq = Sequence::from_recording(
        &format!("demo, {} slices", conv.config.data.slicing.name()),
        &rec,
        conv.config.data,
    )?;

    println!("[4/6] event-driven inference and evaluation against the ground truth");
    let (report, conv_report, lk_scores) = evaluate(&seq, &net, &conv_seq, &conv.net)?;

    println!("[5/6] pictures");
    let k = pictures(out, &rec, (&seq, &net), (&conv_seq, &conv.net))?;

    println!("[6/6] report");
    let mut md = format!(
        "# spikeflow demo\n\nA {DEMO_SECS} s simulated 3-D room-flying sequence (128 x 128, seed {seed}), {} events, {} frame pairs; \
         {} slicing: {per:.1} slices per frame pair, mean slice {ms:.2} ms. SNN: {}. Wall time {:.1} s.\n\n\
         ## Flow against the exact ground truth (dt = 1 frame, pixels with events)\n\n| method | AEE | outliers % | 1-px accuracy % |\n|---|---|---|---|\n\
         | zero flow | {} |\n| HPF + Lucas-Kanade | {} |\n| SNN (event-driven) | {} |\n\
         | converted SNN (event-driven, {}) | {} |\n\n\
         The converted SNN is `weights/converted.*` (`cargo xtask train-converted`): the spike-count twin of \
         `configs/twin-count-levels.toml` in signed spiking neurons on one slice per frame interval, {:.0} steps per slice, \
         its flow drawn to zero where events are few (the event gate, not in the paper).\n\n\
         Photometric error (mean Charbonnier of I0 - warped I1): predicted {:.4}, zero flow {:.4}; at the event pixels only (the flow kept there, zero elsewhere) {:.4}, zero flow {:.4}. \
         Converted SNN: {:.4}; at the event pixels {:.4}.\n\n\
         Inference: {:.2} ms per slice of {:.2} ms on one core ({} slices); converted SNN {:.2} ms per slice of {:.2} ms.\n\n## Energy (SNN paper Table 2)\n\n{}\n\
         Pictures: `events.png` (ON red, OFF blue, frame pair {k}), `aps.png`, `slice-*.png` (its first slices), \
         `flow-predicted.png`, `flow-converted.png` and `flow-ground-truth.png` (same colour scale), `error.png` (end-point error of the SNN).\n",
        rec.events.len(),
        seq.samples.len(),
        seq.config.slicing.name(),
        if train {
            "trained here for 3 x 8 batches (--train)"
        } else {
            "the shipped weights (weights/default.*), trained by STBP from fresh weights, self-supervised \
             (configs/default.toml)"
        },
        t0.elapsed().as_secs_f64(),
        row_cells(report.zero_flow),
        row_cells(lk_scores.metrics),
        row_cells(report.metrics),
        conv_report.slicing,
        row_cells(conv_report.metrics),
        conv_report.mean_steps,
        report.photometric,
        report.photometric_zero,
        report.photometric_events,
        report.photometric_events_zero,
        conv_report.photometric,
        conv_report.photometric_events,
        report.ms_per_slice,
        report.mean_slice_ms,
        report.slices,
        conv_report.ms_per_slice,
        conv_report.mean_slice_ms,
        eval::table2_markdown(&[report.clone(), conv_report.clone()]),
    );
    md = md.replace("\n\n\n", "\n\n");
    let p = out.join("report.md");
    dvs_events::write_file(&p, |w| std::io::Write::write_all(w, md.as_bytes()))?;
    print!("{md}");
    println!(
        "\nwrote {} and pictures in {} ({:.1} s)",
        p.display(),
        out.display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}

/// A report row's AEE, outliers and 1-px accuracy cells, `-` without a score.
fn row_cells(a: Option<flow_eval::metrics::Aggregate>) -> String {
    a.map_or("-".into(), |m| {
        format!(
            "{:.3} | {:.1} | {:.1}",
            m.aee,
            100.0 * m.outliers,
            100.0 * m.acc1
        )
    })
}

/// The SNN and the converted network, event-driven, each on its own slicing of the demo
/// sequence, and HPF + Lucas-Kanade on the SNN's.
fn evaluate(
    seq: &Sequence,
    net: &FlowNet,
    conv_seq: &Sequence,
    conv: &FlowNet,
) -> Result<(eval::SeqReport, eval::SeqReport, eval::Scores)> {
    let protocol = eval::protocol_for("synthetic", "demo", 1);
    let run = |net, seq| {
        eval::evaluate(
            net,
            seq,
            Engine::EventDriven,
            &protocol,
            None,
            &Bars::default(),
        )
    };
    let (report, conv_report) = (run(net, seq)?, run(conv, conv_seq)?);
    let lk_scores = eval::score_lucas_kanade(seq, &protocol, &eval::chosen(seq, None), &Quiet)?;
    Ok((report, conv_report, lk_scores))
}

/// The network the demo runs: trained here for 3 x 8 batches (`train`), or the shipped
/// weights, unpacked into `wdir`.
fn load_network(
    out: &Path,
    wdir: &Path,
    seed: u64,
    train: bool,
    t0: Instant,
) -> Result<(FlowNet, TrainConfig)> {
    Ok(if train {
        let mut cfg: TrainConfig = toml::from_str(TRAIN_CONFIG)?;
        cfg.epochs = 3;
        cfg.batches_per_epoch = Some(8);
        let tr = simulate("room-flying", 128, 100 + seed, 4.0, "training sequence")?;
        let seqs = vec![Sequence::from_recording("demo-train", &tr, cfg.data)?];
        let val = [(
            seqs[0].clone(),
            eval::protocol_for("synthetic", "demo-train", cfg.data.dt_frames),
        )];
        let mut t = Trainer::new(cfg.clone())?;
        t.train(&seqs, &val, &out.join("train"), &Bars::default())?;
        println!(
            "      trained {} epochs of {} batches in {:.0} s (checkpoint in {})",
            cfg.epochs,
            8,
            t0.elapsed().as_secs_f64(),
            out.join("train").display()
        );
        (t.net, cfg)
    } else {
        let t = flow_net::shipped::DEFAULT
            .unpack(wdir)
            .context("loading the shipped default weights")?;
        println!(
            "      shipped weights (trained by STBP from fresh weights, self-supervised; epoch {} kept \
             on validation, `cargo xtask train-default`), {:?} network, widths {:?}",
            t.epoch,
            t.net.config.kind(),
            t.net.config.widths
        );
        (t.net, t.config)
    })
}

/// The demo's pictures of the middle frame pair `k` (returned): its events, APS frame
/// and first slices, the SNN's and the converted network's flow beside the ground truth
/// on one colour scale, and the SNN's end-point error.
fn pictures(
    out: &Path,
    rec: &Recording,
    (seq, net): (&Sequence, &FlowNet),
    (conv_seq, conv_net): (&Sequence, &FlowNet),
) -> Result<usize> {
    let (h, w) = (seq.height, seq.width);
    let res = Resolution::new(w as u16, h as u16);
    let k = seq.samples.len() / 2;
    let s = &seq.samples[k];
    let window = seq.events.time_range(s.t0, s.t1);
    png::save_polarity(
        &out.join("events.png"),
        repr::count_image(window, res)?.view(),
    )?;
    png::save_gray8(&out.join("aps.png"), &rec.frames[s.frame].image)?;
    for (i, c) in s.slices.iter().take(3).enumerate() {
        let vf = repr::virtual_frame(seq.events.time_range(c.t0, c.t1), res)?;
        png::save_magnitude_gray(&out.join(format!("slice-{i}.png")), vf.view())?;
    }
    let mut pred = eval::Predictor::new(net, Engine::EventDriven, h, w)?;
    let f = pred.sample_in(seq, s)?;
    let (pu, pv) = (plane(&f, 0, h, w)?, plane(&f, 1, h, w)?);
    let (gu, gv) = flow_eval::gt::gt_for_window(&seq.gt, s.t0, s.t1)?
        .map_err(|e| anyhow::anyhow!("no ground truth for the pictured window: {e:?}"))?;
    let max = gu
        .iter()
        .zip(gv.iter())
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .map(|(a, b)| a.hypot(*b))
        .fold(0.5f32, f32::max);
    png::save_rgb(
        &out.join("flow-predicted.png"),
        w as u32,
        h as u32,
        &flow_to_rgb(&pu, &pv, max),
    )?;
    // The converted network's flow for the same frame pair.
    let conv_sample = conv_seq
        .samples
        .iter()
        .find(|c| c.frame == s.frame)
        .context("the pictured frame pair is missing from the per-frame slicing")?;
    let f = eval::Predictor::new(conv_net, Engine::EventDriven, h, w)?.sample(conv_sample)?;
    png::save_rgb(
        &out.join("flow-converted.png"),
        w as u32,
        h as u32,
        &flow_to_rgb(&plane(&f, 0, h, w)?, &plane(&f, 1, h, w)?, max),
    )?;
    let gz = |a: &Array2<f32>| a.mapv(|x| if x.is_finite() { x } else { 0.0 });
    png::save_rgb(
        &out.join("flow-ground-truth.png"),
        w as u32,
        h as u32,
        &flow_to_rgb(&gz(&gu), &gz(&gv), max),
    )?;
    let ee = Array2::from_shape_fn((h, w), |(y, x)| {
        let (a, b) = (gu[[y, x]], gv[[y, x]]);
        if a.is_finite() && b.is_finite() {
            (pu[[y, x]] - a).hypot(pv[[y, x]] - b)
        } else {
            0.0
        }
    });
    png::save_gray8(&out.join("error.png"), &error_to_gray(&ee, 2.0 * max))?;
    Ok(k)
}
