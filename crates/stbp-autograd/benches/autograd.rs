//! conv2d forward and forward+backward in GFLOP/s (2 FLOP per multiply-accumulate), on
//! the SNN encoder's layer shapes at 256 x 256 with T x batch folded into N, one thread
//! (the tape has no thread budget yet); the machine's f32 peak on 2 AVX-512 cores is about
//! 330 GFLOP/s. And the fused LIF op in neuron-steps per second, forward and backward.
//!
//! `cargo bench -p stbp-autograd --bench autograd`

use lif_core::Lif;
use stbp_autograd::{Conv2dSpec, Tape, Tensor};
use std::time::Instant;

fn median(runs: usize, mut f: impl FnMut()) -> f64 {
    f();
    let mut v: Vec<f64> = (0..runs)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .collect();
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    // N = 2 (T x batch folded; the full 8 x T would take minutes per point on one thread).
    let n = 2;
    for (name, c, co, stride, hw) in [
        (
            "2->32, stride 1, 256x256",
            2usize,
            32usize,
            1usize,
            256usize,
        ),
        ("32->64, stride 2, 256->128", 32, 64, 2, 256),
        ("64->128, stride 2, 128->64", 64, 128, 2, 128),
        ("128->256, stride 2, 64->32", 128, 256, 2, 64),
    ] {
        let x = Tensor::full(&[n, c, hw, hw], 0.5);
        let w = Tensor::full(&[co, c, 3, 3], 0.01);
        let spec = Conv2dSpec { stride, pad: 1 };
        let ho = (hw + 2 - 3) / stride + 1;
        let flop = 2.0 * (n * co * c * 9 * ho * ho) as f64;
        for threads in [1usize, 2] {
            let fwd = median(3, || {
                let mut t = Tape::no_grad().with_threads(threads);
                let (xv, wv) = (t.leaf(x.clone(), false), t.leaf(w.clone(), false));
                let _ = t.conv2d(xv, wv, spec).map(|y| t.value(y).len());
            });
            let both = median(3, || {
                let mut t = Tape::new().with_threads(threads);
                let (xv, wv) = (t.leaf(x.clone(), true), t.leaf(w.clone(), true));
                if let Ok(y) = t.conv2d(xv, wv, spec) {
                    let l = t.sum(y);
                    let _ = t.backward(l);
                }
            });
            println!(
                "conv2d {name:<28} N={n}, {threads} thread(s): forward {:>6.1} GFLOP/s, forward+backward {:>6.1} GFLOP/s (3x the forward FLOP)",
                flop / fwd / 1e9,
                3.0 * flop / both / 1e9
            );
        }
    }
    let (steps, neurons) = (10usize, 32 * 128 * 128);
    let x = Tensor::new(
        &[steps, neurons],
        (0..steps * neurons)
            .map(|i| ((i * 7919) % 1000) as f32 / 1000.0)
            .collect(),
    )
    .expect("tensor");
    let fwd = median(5, || {
        let mut t = Tape::no_grad();
        let xv = t.leaf(x.clone(), false);
        let _ = t.lif(xv, Lif::default());
    });
    let both = median(5, || {
        let mut t = Tape::new();
        let xv = t.leaf(x.clone(), true);
        if let Ok(o) = t.lif(xv, Lif::default()) {
            let l = t.sum(o);
            let _ = t.backward(l);
        }
    });
    let ns = (steps * neurons) as f64;
    println!(
        "fused LIF, T={steps}, {neurons} neurons: forward {:.0} M neuron-steps/s, forward+backward {:.0} M neuron-steps/s",
        ns / fwd / 1e6,
        ns / both / 1e6
    );
}
