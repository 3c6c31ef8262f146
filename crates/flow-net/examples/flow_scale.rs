//! Is a network's flow on a recording wrong in direction or in size? Runs a checkpoint
//! on a sequence once and prints the photometric error (`eval::photometric_errors`, the
//! real-recording check of `spikeflow eval`) of its flow times each of several factors,
//! (factor 0 is zero flow): if a factor below 1 beats both 1 and 0, the flow points the right
//! way but is too long; if -1 beats 1, it points the wrong way. A second column scores the
//! same flow kept only at the pixels with an event in the frame interval (zero elsewhere),
//! where the AEE reads it: it tells whether the error comes from flow the network spreads
//! over pixels without events. With ground truth it prints the AEE of each factor too: a
//! factor above 1 that lowers it means the flow is too short.
//!
//! With GT, the error at factor 1 is also split by bands of GT length (share of the event
//! pixels, mean lengths, AEE, cosine to the GT), and `frames` prints one line per frame
//! pair (first frame, start in s, event pixels with GT, the flow's mean end-point error and
//! zero flow's there), to find the stretches of a sequence where a network loses.
//!
//! `gate=RADIUS:EVENTS` runs the network with that event gate (`NetConfig::event_gate`)
//! in place of its own, `gate=none` without any.
//!
//! `cargo run --release -p flow-net --example flow_scale -- CHECKPOINT SEQUENCE [max=N]
//! [scales=-1,0,0.25,0.5,0.75,1,1.5] [frames] [gate=R:K]` (`max` frame pairs, evenly
//! spread, default all), from the repository root (it reads `datasets.toml`).
#![allow(clippy::unwrap_used)]

use flow_eval::protocol::event_pixels;
use flow_net::config::EventGate;
use flow_net::datasets::{Manifest, sequence};
use flow_net::eval::{Engine, Predictor, chosen, score};
use flow_net::train::{Trainer, resolve_checkpoint};

mod common;
use common::fail;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [ckpt, name, options @ ..] = args.as_slice() else {
        fail("usage: flow_scale CHECKPOINT SEQUENCE [max=N] [scales=A,B,...] [frames]");
    };
    let (mut max, mut frames, mut gate) = (None, false, None);
    let mut scales = vec![-1.0f32, 0.0, 0.25, 0.5, 0.75, 1.0, 1.5];
    for o in options {
        if o == "frames" {
            frames = true;
            continue;
        }
        match o.split_once('=') {
            Some(("max", v)) => max = Some(v.parse().unwrap()),
            Some(("scales", v)) => scales = v.split(',').map(|s| s.parse().unwrap()).collect(),
            Some(("gate", v)) => gate = Some(EventGate::parse(v).unwrap()),
            _ => fail(format!("unknown option {o}")),
        }
    }
    let mut run = Trainer::resume(&resolve_checkpoint(std::path::Path::new(ckpt))).unwrap();
    if let Some(g) = gate {
        run.net.config.event_gate = g;
    }
    let m = Manifest::repository().unwrap();
    let (seq, cfg) = sequence(&m, name, &m.data_dir(None), run.config.data).unwrap();
    let engine = Engine::EventDriven.for_network(&run.net);
    let mut pred = Predictor::new(&run.net, engine, seq.height, seq.width).unwrap();
    let picked = chosen(&seq, max);
    let hw = seq.height * seq.width;
    // The network runs once per frame pair; each factor rescores the stored flows.
    let mut flows = std::collections::HashMap::new();
    let (mut length, mut event_px) = (0f64, 0f64);
    // Per band of GT length (1 px wide, the last open): pixels, GT length, predicted
    // length, end-point error, cosine between the two, summed over event pixels.
    const BANDS: usize = 5;
    let mut bands = [[0f64; 5]; BANDS];
    for &k in &picked {
        let s = &seq.samples[k];
        let f = pred.sample(s).unwrap();
        let events = seq.events.as_slice().get_range(s.events.clone()).unwrap();
        let fired: Vec<usize> = event_pixels(events, seq.height, seq.width)
            .iter()
            .enumerate()
            .filter_map(|(p, &f)| f.then_some(p))
            .collect();
        event_px += fired.len() as f64 / hw as f64;
        length += (0..hw)
            .map(|p| f64::from(f[p].hypot(f[hw + p])))
            .sum::<f64>()
            / hw as f64;
        if !seq.gt.is_empty()
            && let Ok((u, v)) = flow_eval::gt::gt_for_window(&seq.gt, s.t0, s.t1).unwrap()
        {
            let (mut err, mut zero, mut px) = (0f64, 0f64, 0usize);
            for &p in &fired {
                let g = [u.as_slice().unwrap()[p], v.as_slice().unwrap()[p]];
                let m = g[0].hypot(g[1]);
                if m.is_finite() && m > 0.0 {
                    let b = (m as usize).min(BANDS - 1);
                    let e = (f[p] - g[0]).hypot(f[hw + p] - g[1]);
                    let cos =
                        (f[p] * g[0] + f[hw + p] * g[1]) / (m * f[p].hypot(f[hw + p]).max(1e-6));
                    for (k, x) in [1.0, m, f[p].hypot(f[hw + p]), e, cos]
                        .into_iter()
                        .enumerate()
                    {
                        bands[b][k] += f64::from(x);
                    }
                    err += f64::from(e);
                    zero += f64::from(m);
                    px += 1;
                }
            }
            if frames {
                let n = px.max(1) as f64;
                println!(
                    "  frame {} t0 {:.3} s  pixels {px}  AEE {:.3}  zero {:.3}",
                    s.frame,
                    s.t0 as f64 / 1e6,
                    err / n,
                    zero / n
                );
            }
        }
        flows.insert((s.t0, s.t1), f);
    }
    let n = picked.len().max(1) as f64;
    println!(
        "{name}: {} frame pairs, mean flow length {:.3} px ({engine:?}), events at {:.2} % of the pixels",
        picked.len(),
        length / n,
        100.0 * event_px / n
    );
    println!("  scale  photometric  at event pixels only  AEE (outliers %)");
    for &a in &scales {
        let sc = score(&seq, &cfg, &picked, &flow_net::progress::Quiet, |s| {
            Ok(flows[&(s.t0, s.t1)].iter().map(|v| v * a).collect())
        })
        .unwrap();
        let aee = sc.metrics.map_or("-".into(), |m| {
            format!("{:.3} ({:.1})", m.aee, 100.0 * m.outliers)
        });
        println!(
            "  {a:>5}  {:.5}      {:.5}               {aee}",
            sc.photometric, sc.photometric_events
        );
    }
    let total: f64 = bands.iter().map(|b| b[0]).sum();
    if total > 0.0 {
        println!("  by GT length at the event pixels (factor 1):");
        println!("  GT px   share %  mean GT  mean pred  AEE    cos");
        for (i, b) in bands.iter().enumerate().filter(|(_, b)| b[0] > 0.0) {
            println!(
                "  {i}-{}     {:5.1}    {:.3}    {:.3}      {:.3}  {:.3}",
                if i + 1 == BANDS {
                    "inf".into()
                } else {
                    (i + 1).to_string()
                },
                100.0 * b[0] / total,
                b[1] / b[0],
                b[2] / b[0],
                b[3] / b[0],
                b[4] / b[0]
            );
        }
    }
}
