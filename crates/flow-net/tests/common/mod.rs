//! Helpers shared by the network's test files.
#![allow(dead_code, clippy::unwrap_used)]

use flow_net::FlowNet;

/// A random binary spike tensor `[steps, 2, h, w]` at density `p`.
pub fn spikes(steps: usize, h: usize, w: usize, p: f64, seed: u64) -> Vec<f32> {
    let mut s = seed;
    (0..steps * 2 * h * w)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            f32::from(((s >> 33) as f64 / (1u64 << 31) as f64) < p)
        })
        .collect()
}

/// `net` with its weights rounded to a 1/64 grid, so that every sum either engine forms
/// is exact whatever its order.
pub fn on_grid(net: FlowNet) -> FlowNet {
    let mut q = stbp_autograd::Params::new();
    for i in 0..net.params.len() {
        let t = net.params.get(i);
        let data: Vec<f32> = t.data().iter().map(|v| (v * 64.0).round() / 64.0).collect();
        q.insert(
            net.params.name(i),
            stbp_autograd::Tensor::new(t.shape(), data).unwrap(),
        );
    }
    FlowNet::from_params(net.config.clone(), q).unwrap()
}
