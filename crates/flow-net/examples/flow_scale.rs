//! Is a network's flow on a recording wrong in direction or in size? Runs a checkpoint
//! on a sequence once and prints the photometric error (`eval::photometric_errors`, the
//! real-recording check of `spikeflow eval`) of its flow times each of several factors,
//! (factor 0 is zero flow): if a factor below 1 beats both 1 and 0, the flow points the right
//! way but is too long; if -1 beats 1, it points the wrong way. A second column scores the
//! same flow kept only at the pixels with an event in the frame interval (zero elsewhere),
//! where the AEE reads it: it tells whether the error comes from flow the network spreads
//! over pixels without events.
//!
//! `cargo run --release -p flow-net --example flow_scale -- CHECKPOINT SEQUENCE [max=N]
//! [scales=-1,0,0.25,0.5,0.75,1,1.5]` (`max` frame pairs, evenly spread, default all),
//! from the repository root (it reads `datasets.toml`).
#![allow(clippy::unwrap_used)]

use flow_net::datasets::{Manifest, sequence};
use flow_net::eval::{Engine, Predictor, chosen, event_masked, photometric_errors};
use flow_net::train::{Trainer, resolve_checkpoint};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [ckpt, name, options @ ..] = args.as_slice() else {
        eprintln!("usage: flow_scale CHECKPOINT SEQUENCE [max=N] [scales=A,B,...]");
        std::process::exit(2);
    };
    let mut max = None;
    let mut scales = vec![-1.0f32, 0.0, 0.25, 0.5, 0.75, 1.0, 1.5];
    for o in options {
        match o.split_once('=') {
            Some(("max", v)) => max = Some(v.parse().unwrap()),
            Some(("scales", v)) => scales = v.split(',').map(|s| s.parse().unwrap()).collect(),
            _ => {
                eprintln!("unknown option {o}");
                std::process::exit(2);
            }
        }
    }
    let run = Trainer::resume(&resolve_checkpoint(std::path::Path::new(ckpt))).unwrap();
    let m = Manifest::repository().unwrap();
    let (seq, _) = sequence(&m, name, &m.data_dir(None), run.config.data).unwrap();
    let engine = if run.net.config.runs_event_driven() {
        Engine::EventDriven
    } else {
        Engine::Dense
    };
    let mut pred = Predictor::new(&run.net, engine, seq.height, seq.width).unwrap();
    let picked = chosen(&seq, max);
    let mut sums = vec![0f64; scales.len()];
    let mut masked = vec![0f64; scales.len()];
    let (mut length, mut event_px) = (0f64, 0f64);
    for &k in &picked {
        let s = &seq.samples[k];
        let f = pred.sample(s).unwrap();
        let hw = seq.height * seq.width;
        let events = seq.events.as_slice().get_range(s.events.clone()).unwrap();
        let sparse = event_masked(&f, events, seq.height, seq.width);
        let fired: std::collections::HashSet<(u16, u16)> =
            events.iter().map(|e| (e.x, e.y)).collect();
        event_px += fired.len() as f64 / hw as f64;
        length += (0..hw)
            .map(|p| f64::from(f[p].hypot(f[hw + p])))
            .sum::<f64>()
            / hw as f64;
        for (sum, &a) in sums.iter_mut().zip(&scales) {
            let g: Vec<f32> = f.iter().map(|v| v * a).collect();
            let (p, _) = photometric_errors(&s.i0, &s.i1, &g, seq.height, seq.width).unwrap();
            *sum += p;
        }
        for (sum, &a) in masked.iter_mut().zip(&scales) {
            let g: Vec<f32> = sparse.iter().map(|v| v * a).collect();
            let (p, _) = photometric_errors(&s.i0, &s.i1, &g, seq.height, seq.width).unwrap();
            *sum += p;
        }
    }
    let n = picked.len().max(1) as f64;
    println!(
        "{name}: {} frame pairs, mean flow length {:.3} px ({engine:?}), events at {:.2} % of the pixels",
        picked.len(),
        length / n,
        100.0 * event_px / n
    );
    println!("  scale  photometric  at event pixels only");
    for ((a, sum), m) in scales.iter().zip(&sums).zip(&masked) {
        println!("  {a:>5}  {:.5}      {:.5}", sum / n, m / n);
    }
}
