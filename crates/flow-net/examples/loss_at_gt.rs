//! Does a self-supervised loss know the true flow? Scores the exact ground-truth flow of
//! each frame pair of a sequence, times each of several factors (0 is zero flow), by the
//! photometric term (eq. 11-12, averaged over valid pixels, as `configs/default.toml`
//! trains), the smoothness (eq. 13) and the contrast-maximisation loss of the interval's
//! events (`flow_losses::contrast_maximisation`), over whole frames. A loss that teaches
//! flow on a sequence scores factor 1 below its neighbours; one that scores 0 or 0.5
//! lowest pulls a network toward short flow there, whatever the network.
//!
//! `cargo run --release -p flow-net --example loss_at_gt -- SEQUENCE... [max=N]
//! [scales=0,0.5,1,1.5,2,-1] [dt=FRAMES] [v=FACTOR]` from the repository root (it reads
//! `datasets.toml`); `v` scales the vertical component alone on top (0: the horizontal
//! flow only), to tell whether the loss sees each component.
#![allow(clippy::unwrap_used)]

use flow_losses::{LossConfig, PhotometricReduction, Smoothness};
use flow_net::data::{DataConfig, View};
use flow_net::datasets::{Manifest, sequence};
use flow_net::eval::chosen;
use stbp_autograd::{Tape, Tensor};

fn main() {
    let mut dt = 1usize;
    let mut v_factor = 1.0f32;
    let (mut max, mut scales, mut names) =
        (Some(40), vec![0.0f32, 0.5, 1.0, 1.5, 2.0, -1.0], vec![]);
    for a in std::env::args().skip(1) {
        match a.split_once('=') {
            Some(("max", v)) => max = v.parse().ok(),
            Some(("dt", v)) => dt = v.parse().unwrap(),
            Some(("v", v)) => v_factor = v.parse().unwrap(),
            Some(("scales", v)) => scales = v.split(',').map(|s| s.parse().unwrap()).collect(),
            _ => names.push(a),
        }
    }
    let m = Manifest::repository().unwrap();
    let cfg = LossConfig {
        reduction: PhotometricReduction::MeanValid,
        ..LossConfig::default()
    };
    println!("| sequence | factor | photometric | smoothness | contrast maximisation |");
    println!("|---|---|---|---|---|");
    for name in &names {
        let (seq, _) = sequence(
            &m,
            name,
            &m.data_dir(None),
            DataConfig {
                dt_frames: dt,
                ..DataConfig::default()
            },
        )
        .unwrap();
        let view = View::full(&seq);
        let (h, w) = (seq.height, seq.width);
        let mut sums = vec![[0f64; 3]; scales.len()];
        let mut n = 0usize;
        for k in chosen(&seq, max) {
            let s = &seq.samples[k];
            let Some((u, v)) = seq.ground_truth(s).unwrap() else {
                continue;
            };
            let gt: Vec<f32> = view
                .flow(&u, &v)
                .into_iter()
                .map(|x| if x.is_finite() { x } else { 0.0 })
                .collect();
            let events: std::sync::Arc<[_]> = view.events(&seq, s, 0).into();
            for (f, sum) in scales.iter().zip(sums.iter_mut()) {
                let mut t = Tape::no_grad();
                let flow = t.leaf(
                    Tensor::new(
                        &[1, 2, h, w],
                        gt.iter()
                            .enumerate()
                            .map(|(i, g)| g * f * if i < h * w { 1.0 } else { v_factor })
                            .collect(),
                    )
                    .unwrap(),
                    false,
                );
                let i0 = t.leaf(Tensor::new(&[1, 1, h, w], s.i0.clone()).unwrap(), false);
                let i1 = t.leaf(Tensor::new(&[1, 1, h, w], s.i1.clone()).unwrap(), false);
                let p = flow_losses::photometric(&mut t, i0, i1, flow, &cfg).unwrap();
                let sm = flow_losses::smoothness(&mut t, flow, Smoothness::FirstOrder).unwrap();
                let cm = flow_losses::contrast_maximisation(&mut t, flow, events.clone()).unwrap();
                for (acc, var) in sum.iter_mut().zip([p, sm, cm]) {
                    *acc += t.value(var).data()[0] as f64;
                }
            }
            n += 1;
        }
        for (f, sum) in scales.iter().zip(&sums) {
            let [p, sm, cm] = sum.map(|x| x / n.max(1) as f64);
            println!("| {name} | {f} | {p:.5} | {sm:.4} | {cm:.4} |");
        }
    }
}
