//! The event-driven convolution against dense convolution (single thread, median of runs),
//! on layer shapes of the SNN paper's encoder at 256 x 256, at 0.5 %, 2 % and 10 % input
//! spike density (the paper reports 0.4-0.75 % activity). The dense reference is im2col
//! plus a faer matrix product — the way the autograd's dense path computes a convolution;
//! the crate's direct loop (`dense_conv`, the test oracle) is shown for scale.
//!
//! `cargo bench -p lif-core --bench sparse_conv`

use lif_core::conv::{ConvShape, SparseConv, active, dense_conv};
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

fn main() {
    let shapes = [
        (
            "2->32, 3x3, stride 1, 256x256",
            ConvShape {
                c_in: 2,
                c_out: 32,
                k: 3,
                stride: 1,
                pad: 1,
                h_in: 256,
                w_in: 256,
            },
        ),
        (
            "32->64, 3x3, stride 2, 256->128",
            ConvShape {
                c_in: 32,
                c_out: 64,
                k: 3,
                stride: 2,
                pad: 1,
                h_in: 256,
                w_in: 256,
            },
        ),
        (
            "64->128, 3x3, stride 2, 128->64",
            ConvShape {
                c_in: 64,
                c_out: 128,
                k: 3,
                stride: 2,
                pad: 1,
                h_in: 128,
                w_in: 128,
            },
        ),
    ];
    let mut seed = 1u64;
    let mut rnd = move || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (seed >> 40) as f32 / (1u64 << 24) as f32
    };
    for (name, s) in shapes {
        let w: Vec<f32> = (0..s.c_out * s.c_in * s.k * s.k)
            .map(|_| rnd() - 0.5)
            .collect();
        let sc = SparseConv::new(s, &w).expect("shape");
        let (ho, wo) = (s.h_out(), s.w_out());
        let macs = (s.c_out * s.c_in * s.k * s.k * ho * wo) as f64;
        for density in [0.005f32, 0.02, 0.10] {
            let x: Vec<f32> = (0..s.c_in * s.h_in * s.w_in)
                .map(|_| if rnd() < density { 1.0 } else { 0.0 })
                .collect();
            let spikes = active(&x);
            let mut out = vec![0f32; s.c_out * ho * wo];
            let tdirect = median(3, || dense_conv(&s, &w, &x, &mut out).expect("dense"));
            let mut cols = vec![0f32; s.c_in * s.k * s.k * ho * wo];
            let mut out2 = vec![0f32; s.c_out * ho * wo];
            let td = median(5, || gemm_conv(&s, &w, &x, &mut cols, &mut out2));
            let err = out
                .iter()
                .zip(&out2)
                .fold(0f32, |m, (a, b)| m.max((a - b).abs()));
            assert!(err < 1e-3, "GEMM and direct convolutions disagree by {err}");
            let mut hwc = vec![0f32; ho * wo * s.c_out];
            let ts = median(7, || {
                hwc.iter_mut().for_each(|v| *v = 0.0);
                sc.scatter(&spikes, &mut hwc).expect("sparse");
            });
            println!(
                "{name:<34} density {:>4.1} %: dense im2col+GEMM {:>7.2} ms ({:.1} GMAC/s; direct loop {:.0} ms), event-driven {:>7.3} ms: {:>6.1}x faster than GEMM",
                100.0 * density,
                td * 1e3,
                macs / td / 1e9,
                tdirect * 1e3,
                ts * 1e3,
                td / ts
            );
        }
    }
}
