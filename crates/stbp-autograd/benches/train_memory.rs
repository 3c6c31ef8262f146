//! Peak memory and time of one training step (forward, backward) of a 4-layer spiking
//! encoder at 256 x 256, T = 10, batch 8 (T x batch = 80 folded into N for the convs):
//! 3x3 convs 2->32 (stride 1), 32->64, 64->128, 128->256 (stride 2), each followed by the
//! fused LIF op over T, no biases; input spikes at 2 % density. Peak memory is the
//! process's high-water mark (`VmHWM` in /proc/self/status) on Linux.
//!
//! `cargo bench -p stbp-autograd --bench train_memory [-- THREADS]`

use lif_core::Lif;
use rand::{Rng, SeedableRng};
use stbp_autograd::{Conv2dSpec, Init, Params, Tape, Tensor};
use std::time::Instant;

fn hwm_mib() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

fn main() {
    let threads: usize = std::env::args()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(2);
    let (t, b, hw) = (10usize, 8usize, 256usize);
    let layers = [
        (2usize, 32usize, 1usize),
        (32, 64, 2),
        (64, 128, 2),
        (128, 256, 2),
    ];
    let mut params = Params::new();
    for (i, &(c, co, _)) in layers.iter().enumerate() {
        params.add(
            &format!("enc{i}"),
            &[co, c, 3, 3],
            Init::Kaiming,
            7 + i as u64,
        );
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let input: Vec<f32> = (0..t * b * 2 * hw * hw)
        .map(|_| if rng.random::<f32>() < 0.02 { 1.0 } else { 0.0 })
        .collect();
    let input = Tensor::new(&[t * b, 2, hw, hw], input).expect("input");
    let before = hwm_mib();
    let start = Instant::now();
    let mut tape = Tape::new().with_threads(threads);
    let vars = params.bind(&mut tape);
    let mut x = tape.leaf(input, false);
    let mut size = hw;
    for (i, &(_, co, stride)) in layers.iter().enumerate() {
        let y = tape
            .conv2d(x, vars[i], Conv2dSpec { stride, pad: 1 })
            .expect("conv");
        size = (size + 2 - 3) / stride + 1;
        x = tape.lif_steps(y, Lif::default(), t).expect("lif");
        debug_assert_eq!(tape.value(x).shape(), &[t * b, co, size, size]);
    }
    let loss = tape.mean(x);
    let fwd = start.elapsed().as_secs_f64();
    let grads = tape.backward(loss).expect("backward");
    let total = start.elapsed().as_secs_f64();
    let nonzero = vars
        .iter()
        .filter(|v| {
            grads
                .get(**v)
                .is_some_and(|g| g.data().iter().any(|x| *x != 0.0))
        })
        .count();
    println!(
        "4-layer spiking encoder, 256x256, T={t}, batch {b}, {threads} thread(s): forward {fwd:.2} s, forward+backward {total:.2} s; {nonzero}/4 layers with a non-zero gradient"
    );
    match (before, hwm_mib()) {
        (Some(a), Some(p)) => println!(
            "peak memory (VmHWM): {p:.0} MiB for the process, {:.0} MiB above the input's allocation",
            p - a
        ),
        _ => println!("peak memory: /proc/self/status not available on this system"),
    }
}
