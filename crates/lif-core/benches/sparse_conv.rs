//! The event-driven convolution against dense convolution (single thread, median of runs),
//! on the `paper` preset's layer shapes at 256 x 256, at 0.5-20 % input spike density
//! (the paper reports 0.4-0.75 % activity): synaptic accumulates per second, the speed
//! against dense, and the density where the two cross. The dense reference is im2col plus
//! a faer matrix product, the way the autograd's dense path computes a convolution.
//!
//! `cargo bench -p lif-core --bench sparse_conv [-- --quick]`

use lif_core::conv::{ConvShape, SparseConv, active};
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

/// im2col + faer GEMM: out[C_out, Ho*Wo] = W[C_out, C_in*K*K] x cols[C_in*K*K, Ho*Wo].
fn gemm_conv(s: &ConvShape, w: &[f32], x: &[f32], cols: &mut [f32], out: &mut [f32]) {
    let (ho, wo) = (s.h_out(), s.w_out());
    let kk = s.c_in * s.k * s.k;
    for ci in 0..s.c_in {
        for ky in 0..s.k {
            for kx in 0..s.k {
                let r = (ci * s.k + ky) * s.k + kx;
                let row = &mut cols[r * ho * wo..(r + 1) * ho * wo];
                for oy in 0..ho {
                    let iy = (oy * s.stride + ky) as isize - s.pad as isize;
                    for ox in 0..wo {
                        let ix = (ox * s.stride + kx) as isize - s.pad as isize;
                        row[oy * wo + ox] = if iy >= 0
                            && ix >= 0
                            && (iy as usize) < s.h_in
                            && (ix as usize) < s.w_in
                        {
                            x[(ci * s.h_in + iy as usize) * s.w_in + ix as usize]
                        } else {
                            0.0
                        };
                    }
                }
            }
        }
    }
    let a = faer::MatRef::from_row_major_slice(w, s.c_out, kk);
    let b = faer::MatRef::from_row_major_slice(cols, kk, ho * wo);
    let c = faer::MatMut::from_row_major_slice_mut(out, s.c_out, ho * wo);
    faer::linalg::matmul::matmul(c, faer::Accum::Replace, a, b, 1.0f32, faer::Par::Seq);
}

/// The `paper` preset's layers at 256 x 256 (widths 32-64-128-256, `flow_net::Topology`),
/// each as the plain convolution of its input resolution (a decoder layer reads its
/// source upsampled beside the skip).
fn paper_layers() -> Vec<(&'static str, ConvShape)> {
    let conv = |c_in, c_out, stride, h| ConvShape {
        c_in,
        c_out,
        k: 3,
        stride,
        pad: 1,
        h_in: h,
        w_in: h,
    };
    vec![
        ("enc0  2->32,  s1, 256", conv(2, 32, 1, 256)),
        ("enc1  32->64, s2, 256", conv(32, 64, 2, 256)),
        ("enc2  64->128, s2, 128", conv(64, 128, 2, 128)),
        ("enc3  128->256, s2, 64", conv(128, 256, 2, 64)),
        ("dec0  256->256, s1, 32", conv(256, 256, 1, 32)),
        ("dec1  384->128, s1, 64", conv(384, 128, 1, 64)),
        ("dec2  192->64, s1, 128", conv(192, 64, 1, 128)),
        ("dec3  96->32,  s1, 256", conv(96, 32, 1, 256)),
    ]
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let mut seed = 1u64;
    let mut rnd = move || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (seed >> 40) as f32 / (1u64 << 24) as f32
    };
    let densities = [0.005f32, 0.01, 0.02, 0.05, 0.1, 0.2];
    println!(
        "one thread; G AC/s = 1e9 synaptic accumulates per second (event-driven), GMAC/s (dense)"
    );
    let mut at_1pc = Vec::new();
    for (name, s) in paper_layers() {
        let w: Vec<f32> = (0..s.c_out * s.c_in * s.k * s.k)
            .map(|_| rnd() - 0.5)
            .collect();
        let sc = SparseConv::new(s, &w).expect("shape");
        let (ho, wo) = (s.h_out(), s.w_out());
        let macs = (s.c_out * s.c_in * s.k * s.k * ho * wo) as f64;
        let x0: Vec<f32> = (0..s.c_in * s.h_in * s.w_in).map(|_| rnd()).collect();
        let mut cols = vec![0f32; s.c_in * s.k * s.k * ho * wo];
        let mut dense_out = vec![0f32; s.c_out * ho * wo];
        let td = median(if quick { 3 } else { 5 }, || {
            gemm_conv(&s, &w, &x0, &mut cols, &mut dense_out)
        });
        println!(
            "{name:<24} dense im2col+GEMM {:>8.3} ms ({:.1} GMAC/s)",
            td * 1e3,
            macs / td / 1e9
        );
        let mut ratios = Vec::new();
        for &density in &densities {
            let x: Vec<f32> = x0
                .iter()
                .map(|&v| if v < density { 1.0 } else { 0.0 })
                .collect();
            let spikes = active(&x);
            gemm_conv(&s, &w, &x, &mut cols, &mut dense_out);
            let mut hwc = vec![0f32; ho * wo * s.c_out];
            let ops = sc.scatter(&spikes, &mut hwc).expect("sparse");
            let err = (0..s.c_out * ho * wo).fold(0f32, |m, i| {
                let (c, p) = (i / (ho * wo), i % (ho * wo));
                m.max((dense_out[i] - hwc[p * s.c_out + c]).abs())
            });
            assert!(
                err < 1e-3,
                "event-driven and GEMM convolutions disagree by {err}"
            );
            let ts = median(if quick { 5 } else { 9 }, || {
                hwc.iter_mut().for_each(|v| *v = 0.0);
                sc.scatter(&spikes, &mut hwc).expect("sparse");
            });
            let acs = ops as f64 / ts / 1e9;
            if density == 0.01 {
                at_1pc.push(acs);
            }
            ratios.push(td / ts);
            println!(
                "  density {:>4.1} %: event-driven {:>8.3} ms, {:>5.2} G AC/s, {:>6.2}x GEMM's speed",
                100.0 * density,
                ts * 1e3,
                acs,
                td / ts
            );
        }
        // Where the event-driven speed falls to the dense speed (log-linear between the
        // two densities around it).
        let cross = ratios
            .windows(2)
            .zip(densities.windows(2))
            .find_map(|(r, d)| {
                (r[0] >= 1.0 && r[1] < 1.0).then(|| {
                    let f = r[0].ln() / (r[0].ln() - r[1].ln());
                    d[0] * (d[1] / d[0]).powf(f as f32)
                })
            });
        match cross {
            Some(d) => println!("  crossover with dense at about {:.1} % density", 100.0 * d),
            None if ratios[0] < 1.0 => println!("  dense is faster at every density measured"),
            None => println!("  event-driven is faster at every density measured (to 20 %)"),
        }
    }
    at_1pc.sort_by(f64::total_cmp);
    println!(
        "at 1 % density: {:.2} G AC/s median over the layers ({:.2}-{:.2})",
        at_1pc[at_1pc.len() / 2],
        at_1pc[0],
        at_1pc[at_1pc.len() - 1]
    );
}
