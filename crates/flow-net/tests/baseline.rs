//! The baseline's bilinear sampler ([`flow_eval::baseline::warp`]) samples exactly as the
//! photometric loss's warp does (`Tape::warp`, `Tape::warp_mask`), so Lucas-Kanade
//! refines its flow against the image the loss would compare.
#![allow(clippy::unwrap_used)]

use rand::{Rng, SeedableRng};
use stbp_autograd::{Tape, Tensor};

#[test]
fn the_baselines_warp_samples_as_the_losss_warp_does() {
    let (h, w) = (9, 13);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let img: Vec<f32> = (0..h * w).map(|_| rng.random::<f32>()).collect();
    // Flows up to 4 px each way: many samples fall outside, some on the last row or
    // column exactly.
    let mut flow: Vec<f32> = (0..2 * h * w)
        .map(|_| rng.random_range(-4.0f32..4.0))
        .collect();
    flow[0] = (w - 1) as f32;
    flow[h * w] = (h - 1) as f32;
    let (warped, inside) = flow_eval::baseline::warp(&img, &flow, h, w);

    let mut tape = Tape::no_grad();
    let i = tape.leaf(Tensor::new(&[1, 1, h, w], img).unwrap(), false);
    let f = tape.leaf(Tensor::new(&[1, 2, h, w], flow).unwrap(), false);
    let out = tape.warp(i, f).unwrap();
    let mask = tape.warp_mask(f).unwrap();
    assert_eq!(warped, tape.value(out).data());
    let masked: Vec<bool> = mask.data().iter().map(|&m| m == 1.0).collect();
    assert_eq!(inside, masked);
    let n = inside.iter().filter(|&&b| b).count();
    assert!(n > 10 && n < h * w, "{n} of {} samples inside", h * w);
    assert!(inside[0], "a sample on the last row and column is inside");
}
