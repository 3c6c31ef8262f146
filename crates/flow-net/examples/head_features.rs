//! What the head could read: dumps, at every event pixel of a suite's frame intervals,
//! the input the flow head reads (the last decoder layer's spikes summed over the
//! interval, one value per channel), the exact flow and the network's flow, so that
//! `experiments/vertical/head_probe.py` can fit the best linear head on them. Tells
//! "the head has not learnt to read vertical flow" from "the decoder's spikes do not
//! carry it".
//!
//! `cargo run --release -p flow-net --example head_features -- CHECKPOINT SUITE OUT
//! [max=N] [datasets=PATH] [layer=NAME]` (`max` frame pairs spread over the suite,
//! default 149; `datasets` another datasets.toml, e.g.
//! experiments/fresh-seeds/datasets.toml; `layer` another layer's spikes instead of the
//! head's input, `dec3`, each pixel given its cell's at a coarser layer). Writes `OUT.f32`,
//! rows of `channels + 4` little-endian f32 (the channels, then GT u, v, network u, v),
//! and `OUT.shape`, the row count and width.
#![allow(clippy::unwrap_used)]

use flow_net::data::sum_over_steps;
use flow_net::datasets::{Manifest, sequence};
use std::io::Write;

mod common;
use common::{fail, forward_whole_frame, per_frame_run};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [ckpt, suite, out, options @ ..] = args.as_slice() else {
        fail("usage: head_features CHECKPOINT SUITE OUT [max=N] [datasets=PATH] [layer=NAME]");
    };
    let (mut max, mut manifest, mut layer) = (149usize, None, "dec3".to_string());
    for o in options {
        match o.split_once('=') {
            Some(("max", v)) => max = v.parse().unwrap(),
            Some(("datasets", v)) => manifest = Some(v.to_string()),
            Some(("layer", v)) => layer = v.to_string(),
            _ => fail(format!("unknown option {o}")),
        }
    }
    let run = per_frame_run("head_features", ckpt);
    let net = run.net;
    let layers = net.layers();
    let Some(index) = layers.iter().position(|l| l.name == layer) else {
        fail(format!("no layer {layer} in {ckpt}"));
    };
    let scale = layers[index].scale;
    let m = match manifest {
        Some(p) => Manifest::load(std::path::Path::new(&p)).unwrap(),
        None => Manifest::repository().unwrap(),
    };
    let (seq, _) = sequence(&m, suite, &m.data_dir(None), run.config.data).unwrap();
    let (h, w) = (seq.height, seq.width);
    let plane = h * w;
    let every = (seq.samples.len() / max.max(1)).max(1);
    let (mut table, mut rows, mut width) = (Vec::<f32>::new(), 0usize, 0usize);
    for s in seq.samples.iter().step_by(every).take(max) {
        let Some((gu, gv)) = seq.ground_truth(s).unwrap() else {
            continue;
        };
        let (tape, o) = forward_whole_frame(&net, &seq, s);
        let flow = tape.value(o.flow).data().to_vec();
        // The head reads the last decoder layer (`dec3`, full resolution); a coarser
        // layer's value at a pixel is that of the cell holding it.
        let spikes = tape.value(o.layer_outputs[index]);
        let per = spikes.data().len() / spikes.shape()[0].max(1);
        let summed = sum_over_steps(spikes.data(), per);
        let (lh, lw) = (h / scale, w / scale);
        let channels = summed.len() / (lh * lw);
        width = channels + 4;
        // The AEE's pixels: an event in the frame interval (not in its lookback).
        let events = seq.events.get_range(s.events.clone()).unwrap();
        let fired = flow_eval::protocol::event_pixels(events, h, w);
        let fired = fired.as_slice().unwrap();
        let (gu, gv) = (gu.as_slice().unwrap(), gv.as_slice().unwrap());
        for p in (0..plane).filter(|&p| fired[p] && gu[p].is_finite() && gv[p].is_finite()) {
            let cell = (p / w / scale) * lw + (p % w) / scale;
            let mut row: Vec<f32> = (0..channels).map(|c| summed[c * lh * lw + cell]).collect();
            row.extend([gu[p], gv[p], flow[p], flow[plane + p]]);
            table.extend(row);
            rows += 1;
        }
    }
    let write = |path: String, bytes: &[u8]| {
        dvs_events::write_file(std::path::Path::new(&path), |f| f.write_all(bytes)).unwrap()
    };
    let bytes: Vec<u8> = table.iter().flat_map(|v| v.to_le_bytes()).collect();
    write(format!("{out}.f32"), &bytes);
    write(
        format!("{out}.shape"),
        format!("{rows} {width}\n").as_bytes(),
    );
    println!(
        "{out}.f32: {rows} rows of {width} f32 ({} {layer} channels, then GT u, v, network u, v)",
        width.saturating_sub(4)
    );
}
