//! Accumulates per second of the event-driven scatter on one layer shape at 1 % input
//! density, over many calls: the timing program behind the interleaved A/B of
//! docs/experiments.md ("The event-driven scatter at 1 % density"), built at two commits
//! and run in turns.
//!
//! `cargo run --release -p lif-core --example scatter_rate -- C_IN C_OUT STRIDE SIZE CALLS`
//! (e.g. `384 128 1 64 50` for the `paper` preset's dec1).
use lif_core::conv::{ConvShape, SparseConv, active};

fn main() {
    let a: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|s| s.parse().ok())
        .collect();
    let [c_in, c_out, stride, size, calls] = a[..] else {
        eprintln!("usage: scatter_rate C_IN C_OUT STRIDE SIZE CALLS");
        std::process::exit(2);
    };
    let s = ConvShape {
        c_in,
        c_out,
        k: 3,
        stride,
        pad: 1,
        h_in: size,
        w_in: size,
    };
    let mut seed = 1u64;
    let mut rnd = move || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (seed >> 40) as f32 / (1u64 << 24) as f32
    };
    let w: Vec<f32> = (0..c_out * c_in * 9).map(|_| rnd() - 0.5).collect();
    let sc = SparseConv::new(s, &w).expect("shape");
    let x: Vec<f32> = (0..c_in * size * size)
        .map(|_| if rnd() < 0.01 { 1.0 } else { 0.0 })
        .collect();
    let spikes = active(&x);
    let mut out = vec![0f32; s.h_out() * s.w_out() * c_out];
    let t = std::time::Instant::now();
    let mut ops = 0;
    for _ in 0..calls {
        out.iter_mut().for_each(|v| *v = 0.0);
        ops += sc.scatter(&spikes, &mut out).expect("scatter");
    }
    println!("{:.2} G AC/s", ops as f64 / t.elapsed().as_secs_f64() / 1e9);
}
