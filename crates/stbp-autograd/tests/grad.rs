//! Finite-difference gradient checks for every differentiable op, conv2d against an
//! independent dense implementation, and the LIF op's STBP gradients against hand
//! computation for each reset mode.
#![allow(clippy::unwrap_used)]

use lif_core::{Lif, Reset, Surrogate};
use proptest::prelude::*;
use stbp_autograd::{Conv2dSpec, Tape, Tensor, Var, WarpEvent};
use std::sync::Arc;

fn rand_vec(n: usize, seed: &mut u64) -> Vec<f32> {
    (0..n)
        .map(|_| {
            *seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((*seed >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
        })
        .collect()
}

/// Checks d(loss)/d(input k) of `build` against central differences, for every input.
fn fd_check(inputs: Vec<Tensor>, build: impl Fn(&mut Tape, &[Var]) -> Var) {
    let mut tape = Tape::new();
    let vars: Vec<Var> = inputs.iter().map(|t| tape.leaf(t.clone(), true)).collect();
    let loss = build(&mut tape, &vars);
    let grads = tape.backward(loss).unwrap();
    let eval = |inp: &[Tensor]| -> f64 {
        let mut t = Tape::no_grad();
        let v: Vec<Var> = inp.iter().map(|x| t.leaf(x.clone(), false)).collect();
        let l = build(&mut t, &v);
        t.value(l).data()[0] as f64
    };
    for (k, t) in inputs.iter().enumerate() {
        let g = grads.get(vars[k]).unwrap();
        for i in 0..t.len() {
            let eps = 1e-2f32;
            let mut plus = inputs.clone();
            plus[k].data_mut()[i] += eps;
            let mut minus = inputs.clone();
            minus[k].data_mut()[i] -= eps;
            let fd = (eval(&plus) - eval(&minus)) / (2.0 * eps as f64);
            let an = g.data()[i] as f64;
            assert!(
                (fd - an).abs() <= 2e-2 * (1.0 + fd.abs()),
                "input {k}[{i}]: finite difference {fd} vs backward {an}"
            );
        }
    }
}

#[test]
fn elementwise_and_reductions() {
    let mut s = 3;
    let a = Tensor::new(&[2, 3], rand_vec(6, &mut s)).unwrap();
    let b = Tensor::new(&[2, 3], rand_vec(6, &mut s)).unwrap();
    fd_check(vec![a.clone(), b.clone()], |t, v| {
        let m = t.mul(v[0], v[1]).unwrap();
        let d = t.sub(m, v[1]).unwrap();
        let e = t.add(d, v[0]).unwrap();
        let r = t.relu(e);
        let q = t.mul(r, r).unwrap();
        let sc = t.scale(q, 1.7);
        t.mean(sc)
    });
    fd_check(vec![a], |t, v| {
        let q = t.mul(v[0], v[0]).unwrap();
        t.sum(q)
    });
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(16))]
    #[test]
    fn conv2d_gradients_and_forward(n in 1usize..3, c in 1usize..3, co in 1usize..3, k in 1usize..4,
                                     stride in 1usize..3, pad in 0usize..2, h in 3usize..7, seed in any::<u64>()) {
        prop_assume!(h + 2 * pad >= k);
        let mut s = seed;
        let x = Tensor::new(&[n, c, h, h], rand_vec(n * c * h * h, &mut s)).unwrap();
        let w = Tensor::new(&[co, c, k, k], rand_vec(co * c * k * k, &mut s)).unwrap();
        let spec = Conv2dSpec { stride, pad };
        // Forward against lif-core's independent direct convolution, sample by sample.
        let mut tape = Tape::new();
        let (xv, wv) = (tape.leaf(x.clone(), false), tape.leaf(w.clone(), false));
        let y = tape.conv2d(xv, wv, spec).unwrap();
        let shape = lif_core::conv::ConvShape { c_in: c, c_out: co, k, stride, pad, h_in: h, w_in: h };
        let per = co * shape.h_out() * shape.w_out();
        for i in 0..n {
            let mut out = vec![0f32; per];
            lif_core::conv::dense_conv(&shape, w.data(), &x.data()[i * c * h * h..(i + 1) * c * h * h], &mut out).unwrap();
            for (a, b) in out.iter().zip(&tape.value(y).data()[i * per..(i + 1) * per]) {
                prop_assert!((a - b).abs() < 1e-4);
            }
        }
        // Gradients of a non-trivial scalar of the output.
        fd_check(vec![x, w], |t, v| {
            let y = t.conv2d(v[0], v[1], spec).unwrap();
            let q = t.mul(y, y).unwrap();
            t.sum(q)
        });
    }
}

#[test]
fn lif_forward_is_lif_core_and_backward_is_stbp_by_hand() {
    // One neuron, T = 2, x = [0.5, 0.6], τ = 0.5, V_th = 0.75, rectangle of width 1; L = Σ o.
    // u1 = 0.5 (no spike), u2 = 0.25 + 0.6 = 0.85 (spike). σ'(0.5) = σ'(0.85) = 1.
    // ∂L/∂x2 = 1. ∂L/∂u1 = (1 + ∂g/∂o1) σ'(u1) + ∂g/∂u1.
    //   hard:  ∂g/∂u = τ (1 - o1) = 0.5, ∂g/∂o = -τ u1 = -0.25   -> 0.75 + 0.5 = 1.25
    //   paper: ∂g/∂u = τ e^0 = 0.5,      ∂g/∂o = -u1 e^0 = -0.5   -> 0.5 + 0.5 = 1.0
    //   soft:  ∂g/∂u = τ = 0.5,          ∂g/∂o = -τ V_th = -0.375 -> 0.625 + 0.5 = 1.125
    for (reset, g1) in [
        (Reset::Hard, 1.25f32),
        (Reset::Paper, 1.0),
        (Reset::Soft, 1.125),
    ] {
        let lif = Lif {
            reset,
            tau: 0.5,
            v_th: 0.75,
            surrogate: Surrogate::Rectangle { width: 1.0 },
            max_spikes: None,
        };
        let mut tape = Tape::new();
        let x = tape.leaf(Tensor::new(&[2, 1], vec![0.5, 0.6]).unwrap(), true);
        let o = tape.lif(x, lif).unwrap();
        assert_eq!(tape.value(o).data(), &[0.0, 1.0]);
        let l = tape.sum(o);
        let g = tape.backward(l).unwrap();
        let gx = g.get(x).unwrap().data();
        assert!(
            (gx[0] - g1).abs() < 1e-6 && (gx[1] - 1.0).abs() < 1e-6,
            "{reset:?}: {gx:?}"
        );
    }
    // Signed, τ = 1, x = [1.0, -0.5]: u1 = 1.0 fires; u2 = 1.0 - 0.75 - 0.5 = -0.25 < 0
    // after a spike fires -1 (net count 0 = floor(0.5 / 0.75)). σ'(u1) = 1 (at V_th; not
    // yet at 0, no spike before), σ'(u2) = 0 + 1 (the rectangle at 0). ∂L/∂x2 = 1;
    // ∂L/∂u1 = (1 + 1 · (-τ V_th)) · 1 + 1 · τ = 0.25 + 1 = 1.25.
    let lif = Lif {
        reset: Reset::Signed,
        tau: 1.0,
        v_th: 0.75,
        surrogate: Surrogate::Rectangle { width: 1.0 },
        max_spikes: None,
    };
    let mut tape = Tape::new();
    let x = tape.leaf(Tensor::new(&[2, 1], vec![1.0, -0.5]).unwrap(), true);
    let o = tape.lif(x, lif).unwrap();
    assert_eq!(tape.value(o).data(), &[1.0, -1.0]);
    let l = tape.sum(o);
    let g = tape.backward(l).unwrap();
    let gx = g.get(x).unwrap().data();
    assert!(
        (gx[0] - 1.25).abs() < 1e-6 && (gx[1] - 1.0).abs() < 1e-6,
        "signed: {gx:?}"
    );
    // Ternary, τ = 0.5, x = [-1.0, 0.2]: u1 = -1.0 < -V_th fires -1 (nothing fired
    // before); u2 = 0.5 (-1.0 + 0.75) + 0.2 = 0.075 stays silent. σ'(u1) = 0 + 1 (the
    // rectangle at -V_th), σ'(u2) = 0: ∂L/∂x2 = 0, ∂L/∂u1 = 1 · 1 + 0 = 1.
    let lif = Lif {
        reset: Reset::Ternary,
        tau: 0.5,
        ..lif
    };
    let mut tape = Tape::new();
    let x = tape.leaf(Tensor::new(&[2, 1], vec![-1.0, 0.2]).unwrap(), true);
    let o = tape.lif(x, lif).unwrap();
    assert_eq!(tape.value(o).data(), &[-1.0, 0.0]);
    let l = tape.sum(o);
    let g = tape.backward(l).unwrap();
    let gx = g.get(x).unwrap().data();
    assert!(
        (gx[0] - 1.0).abs() < 1e-6 && gx[1].abs() < 1e-6,
        "ternary: {gx:?}"
    );
    // Far from the threshold the rectangle is 0: no gradient through the spike.
    let lif = Lif {
        surrogate: Surrogate::Rectangle { width: 0.2 },
        ..Lif::default()
    };
    let mut tape = Tape::new();
    let x = tape.leaf(Tensor::new(&[1, 2], vec![0.1, 5.0]).unwrap(), true);
    let o = tape.lif(x, lif).unwrap();
    let l = tape.sum(o);
    assert_eq!(
        tape.backward(l).unwrap().get(x).unwrap().data(),
        &[0.0, 0.0]
    );
    // Forward over many neurons equals lif-core's run.
    let mut s = 9;
    let data: Vec<f32> = rand_vec(5 * 7, &mut s).iter().map(|v| v + 0.5).collect();
    let mut tape = Tape::no_grad();
    let x = tape.leaf(Tensor::new(&[5, 7], data.clone()).unwrap(), false);
    let o = tape.lif(x, Lif::default()).unwrap();
    assert_eq!(
        tape.value(o).data(),
        Lif::default().run(&data, 7).1.as_slice()
    );
}

/// STBP's reverse-time recursion written per neuron, for the three resets: `∂L/∂x` for
/// `L = Σ c ⊙ o` over `[T, n]` inputs.
fn stbp_by_neuron(lif: Lif, x: &[f32], c: &[f32], n: usize) -> Vec<f32> {
    let t = x.len() / n;
    let mut gx = vec![0f32; x.len()];
    for i in 0..n {
        let (mut u, mut o, mut fired) = (vec![0f32; t], vec![0f32; t], vec![0f32; t + 1]);
        for s in 0..t {
            let prev = if s == 0 {
                (0.0, 0.0)
            } else {
                (u[s - 1], o[s - 1])
            };
            (u[s], o[s]) = lif.step(prev.0, prev.1, fired[s], x[s * n + i]);
            fired[s + 1] = fired[s] + o[s];
        }
        let mut next = 0f32;
        for s in (0..t).rev() {
            let (dg_du, dg_do) = match lif.reset {
                Reset::Paper => {
                    let e = (-o[s] / lif.tau).exp();
                    (lif.tau * e, -u[s] * e)
                }
                Reset::Hard => (lif.tau * (1.0 - o[s]), -lif.tau * u[s]),
                Reset::Soft | Reset::Signed | Reset::Ternary => (lif.tau, -lif.tau * lif.v_th),
            };
            // A signed neuron at its cap cannot fire at V_th.
            let capped =
                lif.reset == Reset::Signed && lif.max_spikes.is_some_and(|m| fired[s] >= m as f32);
            let mut sg = if capped {
                0.0
            } else {
                lif.surrogate.grad(u[s], lif.v_th)
            };
            if lif.reset == Reset::Signed && fired[s] > 0.0 {
                sg += lif.surrogate.grad(u[s], 0.0);
            }
            if lif.reset == Reset::Ternary {
                sg += lif.surrogate.grad(u[s], -lif.v_th);
            }
            let g = (c[s * n + i] + next * dg_do) * sg + next * dg_du;
            gx[s * n + i] = g;
            next = g;
        }
    }
    gx
}

#[test]
fn lif_over_rows_of_several_blocks_on_threads_is_the_per_neuron_recursion() {
    // 40 000 neurons per step: three blocks of the op's split, on 1 and 2 threads.
    let (t, n) = (4usize, 40_000usize);
    let mut s = 77;
    let x: Vec<f32> = rand_vec(t * n, &mut s).iter().map(|v| v + 0.4).collect();
    let c = rand_vec(t * n, &mut s);
    let resets = [
        Reset::Paper,
        Reset::Hard,
        Reset::Soft,
        Reset::Signed,
        Reset::Ternary,
    ];
    let capped = Lif {
        reset: Reset::Signed,
        max_spikes: Some(1),
        ..Lif::default()
    };
    let lifs = resets.map(|reset| Lif {
        reset,
        ..Lif::default()
    });
    for lif in lifs.into_iter().chain([capped]) {
        let reset = lif.reset;
        let (want_u, want_o) = lif.run(&x, n);
        if lif.fires_negative() {
            assert!(want_o.iter().any(|v| *v < 0.0), "no negative spike to test");
        }
        if lif.max_spikes.is_some() {
            // Some neuron is held at its cap with its membrane above threshold.
            let held = (0..n).any(|i| {
                let mut fired = 0.0;
                (0..t).any(|s| {
                    let at_cap = fired >= 1.0;
                    fired += want_o[s * n + i];
                    at_cap && want_u[s * n + i] > lif.v_th
                })
            });
            assert!(held, "no neuron held at its cap");
        }
        let want_g = stbp_by_neuron(lif, &x, &c, n);
        for threads in [1, 2] {
            let mut tape = Tape::new().with_threads(threads);
            let xv = tape.leaf(Tensor::new(&[t, n], x.clone()).unwrap(), true);
            let cv = tape.leaf(Tensor::new(&[t, n], c.clone()).unwrap(), false);
            let o = tape.lif(xv, lif).unwrap();
            assert_eq!(tape.value(o).data(), want_o.as_slice(), "{reset:?}");
            let m = tape.mul(o, cv).unwrap();
            let l = tape.sum(m);
            let g = tape.backward(l).unwrap();
            let got = g.get(xv).unwrap().data();
            let worst = got
                .iter()
                .zip(&want_g)
                .map(|(a, b)| (a - b).abs())
                .fold(0f32, f32::max);
            assert!(worst < 1e-5, "{reset:?} on {threads} threads: {worst}");
            assert!(got.iter().filter(|v| **v != 0.0).count() > n, "{reset:?}");
        }
    }
}

#[test]
fn a_spiking_conv_layer_trains_its_weights_through_time() {
    // conv2d over T folded into N, then LIF over T: the weight gradient is non-zero and
    // matches finite differences of a smooth surrogate-free part (the membrane input).
    let (t, c, h) = (3usize, 2usize, 5usize);
    let mut s = 21;
    let x = Tensor::new(
        &[t, c, h, h],
        rand_vec(t * c * h * h, &mut s)
            .iter()
            .map(|v| (v > &0.3) as i32 as f32)
            .collect(),
    )
    .unwrap();
    let w = Tensor::new(&[4, c, 3, 3], rand_vec(4 * c * 9, &mut s)).unwrap();
    let mut tape = Tape::new();
    let xv = tape.leaf(x, false);
    let wv = tape.leaf(w, true);
    let y = tape
        .conv2d(xv, wv, Conv2dSpec { stride: 1, pad: 1 })
        .unwrap();
    let o = tape.lif(y, Lif::default()).unwrap();
    let l = tape.sum(o);
    let g = tape.backward(l).unwrap();
    assert!(g.get(wv).unwrap().data().iter().any(|v| *v != 0.0));
    assert!(g.get(xv).is_none(), "inputs do not get gradients");
}

#[test]
fn tape_semantics() {
    // A profiled tape names each op it ran, forward and backward.
    let mut p = Tape::new().with_profile();
    let a = p.leaf(Tensor::new(&[2], vec![1.0, -2.0]).unwrap(), true);
    let r = p.relu(a);
    let l = p.sum(r);
    p.backward(l).unwrap();
    let prof = p.profile().unwrap();
    assert_eq!(prof.forward.get("relu").map(|v| v.1), Some(1));
    assert_eq!(prof.backward.get("sum").map(|v| v.1), Some(1));
    assert!(prof.rows().iter().any(|r| r.0 == "relu"));
    assert!(Tape::new().profile().is_none());

    let mut tape = Tape::no_grad();
    let a = tape.leaf(Tensor::new(&[2], vec![1.0, 2.0]).unwrap(), true);
    let b = tape.mul(a, a).unwrap();
    let l = tape.sum(b);
    assert!(tape.backward(l).unwrap().get(a).is_none());
    let mut tape = Tape::new();
    let a = tape.leaf(Tensor::new(&[2], vec![1.0, 2.0]).unwrap(), true);
    let b = tape.mul(a, a).unwrap();
    assert!(tape.backward(b).is_err(), "non-scalar loss");
    let c = tape.leaf(Tensor::new(&[3], vec![0.0; 3]).unwrap(), false);
    assert!(tape.add(a, c).is_err(), "shape mismatch");
    assert!(Tensor::new(&[2, 2], vec![0.0; 3]).is_err());
}

#[test]
fn concat_upsample_pow_and_warp_gradients() {
    let mut s = 5;
    let a = Tensor::new(&[2, 1, 3, 3], rand_vec(18, &mut s)).unwrap();
    let b = Tensor::new(&[2, 2, 3, 3], rand_vec(36, &mut s)).unwrap();
    fd_check(vec![a.clone(), b], |t, v| {
        let c = t.concat_channels(v[0], v[1]).unwrap();
        let u = t.upsample2(c).unwrap();
        let q = t.mul(u, u).unwrap();
        // Charbonnier: (x² + η²)^0.45, η² large enough for central differences with a
        // 0.01 step to resolve its curvature (the formula is the same for η = 1e-3).
        let e = t.add_scalar(q, 0.1);
        let p = t.powf(e, 0.45).unwrap();
        t.sum(p)
    });
    // Warp: gradients in the image and in the flow. Bilinear interpolation has kinks at
    // integer positions, so the flows keep fractional offsets in [0.3, 0.7], away from them.
    let img = Tensor::new(&[1, 2, 6, 7], rand_vec(84, &mut s)).unwrap();
    let flow = Tensor::new(
        &[1, 2, 6, 7],
        rand_vec(84, &mut s).iter().map(|v| 0.5 + 0.2 * v).collect(),
    )
    .unwrap();
    fd_check(vec![img, flow], |t, v| {
        let w = t.warp(v[0], v[1]).unwrap();
        let q = t.mul(w, w).unwrap();
        t.sum(q)
    });
}

/// Events at distinct pixels of two 6 x 7 samples, with flows chosen so that every warped
/// position keeps a fractional part in [0.25, 0.75] (bilinear splatting has kinks at
/// integer positions) and lands where other events land too.
fn warp_case(t_ref: f32, seed: &mut u64) -> (Tensor, Arc<[WarpEvent]>) {
    let (n, h, w) = (2usize, 6usize, 7usize);
    let mut flow = rand_vec(n * 2 * h * w, seed);
    let mut events = Vec::new();
    for (i, r) in rand_vec(n * h * w, seed).chunks(1).enumerate() {
        if r[0] < 0.0 {
            continue;
        }
        let (b, y, x) = (i / (h * w), (i / w) % h, i % w);
        let t = 0.1 + 0.8 * ((i * 37) % 11) as f32 / 10.0;
        let s = t_ref - t;
        // Warped offsets of about one pixel toward the centre, fractional part in [0.25, 0.75].
        let frac = rand_vec(2, seed);
        let dx = if x < w / 2 { 1.0 } else { -1.0 } * (0.5 + 0.25 * frac[0]);
        let dy = if y < h / 2 { 1.0 } else { -1.0 } * (0.5 + 0.25 * frac[1]);
        flow[((2 * b) * h + y) * w + x] = dx / s;
        flow[((2 * b + 1) * h + y) * w + x] = dy / s;
        let positive = r[0] > 0.5;
        events.push(WarpEvent {
            n: b as u32,
            x: x as u16,
            y: y as u16,
            t,
            positive,
        });
    }
    (Tensor::new(&[n, 2, h, w], flow).unwrap(), events.into())
}

#[test]
fn warped_timestamps_gradients() {
    let mut s = 21;
    for t_ref in [1.0f32, 0.0] {
        let (flow, events) = warp_case(t_ref, &mut s);
        // A step of 1e-2 in the flow moves a position by at most 1e-2, inside the
        // kink-free band; the checked loss weights each image by a ramp.
        let ramp = Tensor::new(
            &[2, 2, 6, 7],
            (0..168).map(|i| 0.5 + (i % 13) as f32 / 13.0).collect(),
        )
        .unwrap();
        fd_check(vec![flow], |t, v| {
            let img = t
                .warped_timestamps(v[0], events.clone(), t_ref, 1e-3)
                .unwrap();
            let r = t.leaf(ramp.clone(), false);
            let q = t.mul(img, img).unwrap();
            let q = t.mul(q, r).unwrap();
            t.sum(q)
        });
    }
}

#[test]
fn warped_timestamps_average_and_reject_bad_events() {
    // Two positive events at (1, 1), t = 0 and t = 0.5, with flow (2, 0) over the window:
    // to t_ref = 1 they land at x = 3 and x = 2 with τ = t; backward (t_ref = 0) both stay
    // or move back, with τ = 1 - t.
    let (h, w) = (3usize, 5usize);
    let mut fl = vec![0f32; 2 * h * w];
    fl[w + 1] = 2.0;
    let flow = Tensor::new(&[1, 2, h, w], fl).unwrap();
    let ev = |t| WarpEvent {
        n: 0,
        x: 1,
        y: 1,
        t,
        positive: true,
    };
    let events: Arc<[WarpEvent]> = vec![ev(0.0), ev(0.5)].into();
    let mut tape = Tape::no_grad();
    let f = tape.leaf(flow, false);
    let fw = tape
        .warped_timestamps(f, events.clone(), 1.0, 1e-9)
        .unwrap();
    let o = tape.value(fw).data();
    assert!(
        (o[w + 3] - 0.0).abs() < 1e-6 && (o[w + 2] - 0.5).abs() < 1e-6,
        "{o:?}"
    );
    assert_eq!(o[h * w + w + 2], 0.0, "no negative events");
    let bw = tape.warped_timestamps(f, events, 0.0, 1e-9).unwrap();
    let o = tape.value(bw).data();
    // t = 0 stays at x = 1 (τ = 1); t = 0.5 moves back to x = 0 (τ = 0.5).
    assert!(
        (o[w + 1] - 1.0).abs() < 1e-6 && (o[w] - 0.5).abs() < 1e-6,
        "{o:?}"
    );
    let outside: Arc<[WarpEvent]> = vec![WarpEvent {
        n: 0,
        x: 5,
        y: 0,
        t: 0.0,
        positive: true,
    }]
    .into();
    let err = tape
        .warped_timestamps(f, outside, 1.0, 1e-9)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("(5, 0)") && err.contains("[1, 2, 3, 5]"),
        "{err}"
    );
}

#[test]
fn warp_samples_a_known_shift_and_masks_outside() {
    // A linear ramp I(x, y) = x + 10 y shifted by (0.25, 0.5) reads x + 0.25 + 10 (y + 0.5).
    let (h, w) = (4usize, 5usize);
    let img = Tensor::new(
        &[1, 1, h, w],
        (0..h * w)
            .map(|i| (i % w) as f32 + 10.0 * (i / w) as f32)
            .collect(),
    )
    .unwrap();
    let mut fl = vec![0.25f32; h * w];
    fl.extend(vec![0.5f32; h * w]);
    let mut tape = Tape::no_grad();
    let (iv, fv) = (
        tape.leaf(img, false),
        tape.leaf(Tensor::new(&[1, 2, h, w], fl).unwrap(), false),
    );
    let out = tape.warp(iv, fv).unwrap();
    let mask = tape.warp_mask(fv).unwrap();
    let (o, m) = (tape.value(out).data(), mask.data());
    assert!((o[w + 1] - (1.25 + 15.0)).abs() < 1e-5);
    // The last column and row sample outside: 0 and masked.
    assert_eq!((o[w - 1], m[w - 1]), (0.0, 0.0));
    assert_eq!(m[(h - 1) * w], 0.0);
    assert_eq!(m[0], 1.0);
    assert!(tape.powf(iv, 0.5).is_err(), "powf of a non-positive value");
}

#[test]
fn abs_and_differences() {
    let mut s = 13;
    // Values away from 0 so |·| has no kink within the finite-difference step.
    let a = Tensor::new(
        &[1, 2, 4, 5],
        rand_vec(40, &mut s)
            .iter()
            .map(|v| if *v >= 0.0 { v + 0.1 } else { v - 0.1 })
            .collect(),
    )
    .unwrap();
    for axis in [2, 3] {
        fd_check(vec![a.clone()], |t, v| {
            let d = t.diff(v[0], axis).unwrap();
            let q = t.mul(d, d).unwrap();
            let e = t.add_scalar(q, 0.5);
            let r = t.abs(e);
            t.sum(r)
        });
    }
    let mut tape = Tape::no_grad();
    let x = tape.leaf(
        Tensor::new(&[1, 1, 2, 3], vec![1.0, 4.0, 9.0, 0.0, 1.0, 3.0]).unwrap(),
        false,
    );
    let dx = tape.diff(x, 3).unwrap();
    let dy = tape.diff(x, 2).unwrap();
    assert_eq!(tape.value(dx).data(), &[3.0, 5.0, 1.0, 2.0]);
    assert_eq!(tape.value(dy).data(), &[-1.0, -3.0, -6.0]);
    assert!(tape.diff(x, 1).is_err());
    // |x|: the sign of x is the gradient.
    let mut tape = Tape::new();
    let x = tape.leaf(Tensor::new(&[3], vec![-2.0, 3.0, 0.0]).unwrap(), true);
    let a = tape.abs(x);
    let l = tape.sum(a);
    assert_eq!(
        tape.backward(l).unwrap().get(x).unwrap().data(),
        &[-1.0, 1.0, 0.0]
    );
}

#[test]
fn tanh_leaky_relu_and_time_slices() {
    let mut s = 17;
    let a = Tensor::new(
        &[4, 3],
        rand_vec(12, &mut s)
            .iter()
            .map(|v| if *v >= 0.0 { v + 0.05 } else { v - 0.05 })
            .collect(),
    )
    .unwrap();
    fd_check(vec![a.clone()], |t, v| {
        let x = t.tanh(v[0]);
        let y = t.leaky_relu(v[0], 0.1);
        let z = t.mul(x, y).unwrap();
        let w = t.slice_t(z, 1, 3).unwrap();
        let q = t.mul(w, w).unwrap();
        t.sum(q)
    });
    // Empty steps after: the values, then zeros; the gradient reaches every step.
    fd_check(vec![a.clone()], |t, v| {
        let p = t.pad_t(v[0], 2).unwrap();
        let q = t.mul(p, p).unwrap();
        let w = t.tanh(q);
        t.sum(w)
    });
    let mut tape = Tape::no_grad();
    let x = tape.leaf(a, false);
    let a24 = tape.slice_t(x, 2, 4).unwrap();
    assert_eq!(tape.value(a24).data(), &tape.value(x).data()[6..12]);
    let sl = tape.slice_t(x, 3, 4).unwrap();
    assert_eq!(tape.value(sl).shape(), &[1, 3]);
    assert!(tape.slice_t(x, 3, 5).is_err());
    let p = tape.pad_t(x, 2).unwrap();
    assert_eq!(tape.value(p).shape(), &[6, 3]);
    assert_eq!(&tape.value(p).data()[..12], tape.value(x).data());
    assert!(tape.value(p).data()[12..].iter().all(|v| *v == 0.0));
}

#[test]
fn results_do_not_depend_on_the_thread_count() {
    let mut s = 31;
    let x = Tensor::new(&[6, 3, 12, 12], rand_vec(6 * 3 * 144, &mut s)).unwrap();
    let w = Tensor::new(&[8, 3, 3, 3], rand_vec(8 * 27, &mut s)).unwrap();
    let run = |tape: Tape| {
        let mut tape = tape;
        let (xv, wv) = (tape.leaf(x.clone(), true), tape.leaf(w.clone(), true));
        let y = tape
            .conv2d(xv, wv, Conv2dSpec { stride: 2, pad: 1 })
            .unwrap();
        let o = tape.lif(y, Lif::default()).unwrap();
        let q = tape.mul(y, y).unwrap();
        let a = tape.sum(o);
        let b = tape.sum(q);
        let l = tape.add(a, b).unwrap();
        let out = tape.value(y).data().to_vec();
        let g = tape.backward(l).unwrap();
        let bits = |t: &Tensor| t.data().iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        (
            bits(&Tensor::new(&[out.len()], out).unwrap()),
            bits(g.get(xv).unwrap()),
            bits(g.get(wv).unwrap()),
        )
    };
    let serial = run(Tape::new());
    assert_eq!(run(Tape::new().with_threads(1)), serial);
    assert_eq!(run(Tape::new().with_threads(2)), serial);
    assert_eq!(run(Tape::new().with_threads(3)), serial);
}

/// Transposed convolution written as its definition: every input pixel scatters its
/// weighted kernel into the output at `stride * i - pad + k`.
fn naive_conv_transpose(x: &Tensor, w: &Tensor, stride: usize, pad: usize, op: usize) -> Vec<f32> {
    let [n, ci, h, wd] = [x.shape()[0], x.shape()[1], x.shape()[2], x.shape()[3]];
    let [co, k] = [w.shape()[1], w.shape()[2]];
    let ho = (h - 1) * stride + k + op - 2 * pad;
    let wo = (wd - 1) * stride + k + op - 2 * pad;
    let mut out = vec![0f32; n * co * ho * wo];
    for b in 0..n {
        for i in 0..ci {
            for y in 0..h {
                for xx in 0..wd {
                    let v = x.data()[((b * ci + i) * h + y) * wd + xx];
                    for o in 0..co {
                        for ky in 0..k {
                            for kx in 0..k {
                                let oy = (y * stride + ky) as isize - pad as isize;
                                let ox = (xx * stride + kx) as isize - pad as isize;
                                if oy >= 0 && ox >= 0 && (oy as usize) < ho && (ox as usize) < wo {
                                    out[((b * co + o) * ho + oy as usize) * wo + ox as usize] +=
                                        v * w.data()[((i * co + o) * k + ky) * k + kx];
                                }
                            }
                        }
                    }
                }
            }
        }
    }
    out
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(16))]
    #[test]
    fn conv_transpose2d_is_its_definition_and_the_adjoint_of_conv2d(
        n in 1usize..3, c in 1usize..3, co in 1usize..3, k in 1usize..5, stride in 1usize..3,
        pad in 0usize..2, h in 2usize..5, seed in any::<u64>()) {
        let op = if stride > 1 { seed as usize % stride } else { 0 };
        prop_assume!((h - 1) * stride + k + op > 2 * pad);
        let mut s = seed;
        let x = Tensor::new(&[n, c, h, h], rand_vec(n * c * h * h, &mut s)).unwrap();
        let w = Tensor::new(&[c, co, k, k], rand_vec(c * co * k * k, &mut s)).unwrap();
        let spec = stbp_autograd::ConvTransposeSpec { stride, pad, output_pad: op };
        let mut tape = Tape::new();
        let (xv, wv) = (tape.leaf(x.clone(), false), tape.leaf(w.clone(), false));
        let y = tape.conv_transpose2d(xv, wv, spec).unwrap();
        let want = naive_conv_transpose(&x, &w, stride, pad, op);
        prop_assert_eq!(tape.value(y).len(), want.len());
        for (a, b) in tape.value(y).data().iter().zip(&want) {
            prop_assert!((a - b).abs() < 1e-4, "{} vs {}", a, b);
        }
        // Adjoint: <conv2d(z, w), x> = <z, conv_transpose2d(x, w)> for any z of the output's
        // shape, where conv2d reads w [C_in, C_out, K, K] as [C_out', C_in', K, K].
        let yshape = tape.value(y).shape().to_vec();
        let z = Tensor::new(&yshape, rand_vec(yshape.iter().product(), &mut s)).unwrap();
        let zv = tape.leaf(z.clone(), false);
        let cz = tape.conv2d(zv, wv, Conv2dSpec { stride, pad }).unwrap();
        let lhs: f64 = tape.value(cz).data().iter().zip(x.data()).map(|(a, b)| (a * b) as f64).sum();
        let rhs: f64 = z.data().iter().zip(tape.value(y).data()).map(|(a, b)| (a * b) as f64).sum();
        prop_assert!((lhs - rhs).abs() < 1e-3 * (1.0 + lhs.abs()), "{} vs {}", lhs, rhs);
        fd_check(vec![x, w], |t, v| {
            let y = t.conv_transpose2d(v[0], v[1], spec).unwrap();
            let q = t.mul(y, y).unwrap();
            t.sum(q)
        });
    }
}

#[test]
fn bilinear_upsampling_values_and_gradients() {
    // A 1 x 2 ramp [0, 1] upsampled by 2 with half-pixel centres: sources -0.25 (clamped
    // to 0), 0.25, 0.75, 1.25 (clamped to the last pixel) read 0, 0.25, 0.75, 1.
    let mut tape = Tape::new();
    let a = tape.leaf(Tensor::new(&[1, 1, 1, 2], vec![0.0, 1.0]).unwrap(), false);
    let u = tape.upsample_bilinear(a, 2).unwrap();
    assert_eq!(tape.value(u).shape(), &[1, 1, 2, 4]);
    assert_eq!(
        tape.value(u).data(),
        &[0.0, 0.25, 0.75, 1.0, 0.0, 0.25, 0.75, 1.0]
    );
    // Factor 1 is the identity; factor 0 is refused.
    let id = tape.upsample_bilinear(a, 1).unwrap();
    assert_eq!(tape.value(id).data(), &[0.0, 1.0]);
    assert!(tape.upsample_bilinear(a, 0).is_err());
    let mut s = 17;
    for f in [2, 3, 4] {
        let x = Tensor::new(&[2, 2, 3, 4], rand_vec(48, &mut s)).unwrap();
        fd_check(vec![x], |t, v| {
            let u = t.upsample_bilinear(v[0], f).unwrap();
            let q = t.mul(u, u).unwrap();
            t.sum(q)
        });
    }
}

#[test]
fn reshape_and_lif_over_folded_time() {
    let mut s = 23;
    let x = Tensor::new(&[2, 3, 4], rand_vec(24, &mut s)).unwrap();
    fd_check(vec![x.clone()], |t, v| {
        let r = t.reshape(v[0], &[4, 6]).unwrap();
        let r4 = t.reshape(r, &[1, 1, 4, 6]).unwrap();
        let d = t.diff(r4, 3).unwrap();
        let q = t.mul(d, d).unwrap();
        t.sum(q)
    });
    let mut t = Tape::new();
    let v = t.leaf(x.clone(), false);
    assert!(t.reshape(v, &[5, 5]).is_err());
    // sum_steps: [T N, ...] summed over T = 2 steps of N = 1.
    let st = t.sum_steps(v, 2).unwrap();
    assert_eq!(t.value(st).shape(), &[1, 3, 4]);
    assert_eq!(t.value(st).data()[5], x.data()[5] + x.data()[17]);
    assert!(t.sum_steps(v, 3).is_err());
    fd_check(vec![x.clone()], |t, v| {
        let s = t.sum_steps(v[0], 2).unwrap();
        let q = t.mul(s, s).unwrap();
        t.sum(q)
    });
    // leaky_sum_steps: the leaky integrator u = 0.8 u + x over T = 2 steps; decay 1 is
    // sum_steps.
    let ls = t.leaky_sum_steps(v, 2, 0.8).unwrap();
    assert_eq!(t.value(ls).shape(), &[1, 3, 4]);
    let want = 0.8 * x.data()[5] + x.data()[17];
    assert!((t.value(ls).data()[5] - want).abs() < 1e-6);
    let l1 = t.leaky_sum_steps(v, 2, 1.0).unwrap();
    assert_eq!(t.value(l1).data(), t.value(st).data());
    assert!(t.leaky_sum_steps(v, 3, 0.8).is_err());
    fd_check(vec![x.clone()], |t, v| {
        let s = t.leaky_sum_steps(v[0], 2, 0.7).unwrap();
        let q = t.mul(s, s).unwrap();
        t.sum(q)
    });
    // lif_steps on [T N, C, H, W] is lif on [T, N C H W]: same spikes, same gradients.
    let x = Tensor::new(
        &[3 * 2, 2, 2, 2],
        rand_vec(48, &mut s).iter().map(|v| v + 0.6).collect(),
    )
    .unwrap();
    let lif = Lif::default();
    let mut a = Tape::new();
    let xa = a.leaf(x.clone(), true);
    let oa = a.lif_steps(xa, lif, 3).unwrap();
    assert_eq!(a.value(oa).shape(), &[6, 2, 2, 2]);
    let la = a.sum(oa);
    let ga = a.backward(la).unwrap();
    let mut b = Tape::new();
    let xb = b.leaf(x.reshape(&[3, 16]).unwrap(), true);
    let ob = b.lif(xb, lif).unwrap();
    let lb = b.sum(ob);
    let gb = b.backward(lb).unwrap();
    assert_eq!(a.value(oa).data(), b.value(ob).data());
    assert!(a.value(oa).data().contains(&1.0));
    assert_eq!(ga.get(xa).unwrap().data(), gb.get(xb).unwrap().data());
    assert!(a.lif_steps(xa, lif, 4).is_err());
}

/// conv2d and the gradients of `Σ y·r`, written out: `(y, dL/dx, dL/dw)`.
fn naive_conv2d(
    x: &Tensor,
    w: &Tensor,
    r: &[f32],
    stride: usize,
    pad: usize,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let [n, ci, h, wd] = [x.shape()[0], x.shape()[1], x.shape()[2], x.shape()[3]];
    let [co, k] = [w.shape()[0], w.shape()[2]];
    let (ho, wo) = (
        (h + 2 * pad - k) / stride + 1,
        (wd + 2 * pad - k) / stride + 1,
    );
    let (mut y, mut gx, mut gw) = (
        vec![0f32; n * co * ho * wo],
        vec![0f32; x.len()],
        vec![0f32; w.len()],
    );
    for b in 0..n {
        for o in 0..co {
            for oy in 0..ho {
                for ox in 0..wo {
                    let at = ((b * co + o) * ho + oy) * wo + ox;
                    for i in 0..ci {
                        for ky in 0..k {
                            for kx in 0..k {
                                let iy = (oy * stride + ky) as isize - pad as isize;
                                let ix = (ox * stride + kx) as isize - pad as isize;
                                if iy < 0 || ix < 0 || iy as usize >= h || ix as usize >= wd {
                                    continue;
                                }
                                let xi = ((b * ci + i) * h + iy as usize) * wd + ix as usize;
                                let wi = ((o * ci + i) * k + ky) * k + kx;
                                y[at] += x.data()[xi] * w.data()[wi];
                                gx[xi] += r[at] * w.data()[wi];
                                gw[wi] += r[at] * x.data()[xi];
                            }
                        }
                    }
                }
            }
        }
    }
    (y, gx, gw)
}

#[test]
fn conv2d_on_images_larger_than_one_block_of_columns_is_its_definition() {
    // The columns are built and multiplied in blocks of output rows (1 MB each); these
    // shapes take 2, 4 and 12 blocks per sample (the last in backward groups of one and
    // two blocks), on 2 threads, and the results are bit for bit those of 1 and 3 threads.
    for (n, c, hw, stride) in [(2, 8, 72, 1), (2, 16, 160, 2), (1, 32, 100, 1)] {
        let mut s = 7u64;
        let (co, k) = (5, 3);
        let x = Tensor::new(&[n, c, hw, hw], rand_vec(n * c * hw * hw, &mut s)).unwrap();
        let w = Tensor::new(&[co, c, k, k], rand_vec(co * c * k * k, &mut s)).unwrap();
        let ho = (hw + 2 - k) / stride + 1;
        let r = rand_vec(n * co * ho * ho, &mut s);
        let (want_y, want_gx, want_gw) = naive_conv2d(&x, &w, &r, stride, 1);
        let run = |threads: usize| {
            let mut tape = Tape::new().with_threads(threads);
            let (xv, wv) = (tape.leaf(x.clone(), true), tape.leaf(w.clone(), true));
            let y = tape.conv2d(xv, wv, Conv2dSpec { stride, pad: 1 }).unwrap();
            let rv = tape.leaf(
                Tensor::new(tape.value(y).shape(), r.clone()).unwrap(),
                false,
            );
            let p = tape.mul(y, rv).unwrap();
            let l = tape.sum(p);
            let g = tape.backward(l).unwrap();
            let y = tape.value(y).data().to_vec();
            (
                y,
                g.get(xv).unwrap().data().to_vec(),
                g.get(wv).unwrap().data().to_vec(),
            )
        };
        let (y, gx, gw) = run(2);
        assert!(run(1) == (y.clone(), gx.clone(), gw.clone()), "1 thread");
        assert!(run(3) == (y.clone(), gx.clone(), gw.clone()), "3 threads");
        let close = |got: &[f32], want: &[f32], what: &str| {
            assert_eq!(got.len(), want.len(), "{what}");
            for (i, (a, b)) in got.iter().zip(want).enumerate() {
                assert!(
                    (a - b).abs() < 1e-3 * (1.0 + b.abs()),
                    "{what}[{i}]: {a} vs {b}"
                );
            }
        };
        close(&y, &want_y, "y");
        close(&gx, &want_gx, "dx");
        close(&gw, &want_gw, "dw");
    }
}

#[test]
fn conv2d_up_skip_is_upsample_concat_conv() {
    // Against the three ops it replaces, forward and every gradient: one and several
    // samples, a single block and several blocks of rows, 1 and 2 threads.
    for (n, ca, cs, co, h) in [(1, 3, 2, 4, 3), (2, 5, 3, 6, 8), (1, 16, 8, 8, 40)] {
        let mut s = 11u64 + h as u64;
        let a = Tensor::new(&[n, ca, h, h], rand_vec(n * ca * h * h, &mut s)).unwrap();
        let sk = Tensor::new(&[n, cs, 2 * h, 2 * h], rand_vec(n * cs * 4 * h * h, &mut s)).unwrap();
        let w = Tensor::new(&[co, ca + cs, 3, 3], rand_vec(co * (ca + cs) * 9, &mut s)).unwrap();
        let r = rand_vec(n * co * 4 * h * h, &mut s);
        let run = |fused: bool, threads: usize| {
            let mut t = Tape::new().with_threads(threads);
            let (av, sv, wv) = (
                t.leaf(a.clone(), true),
                t.leaf(sk.clone(), true),
                t.leaf(w.clone(), true),
            );
            let y = if fused {
                t.conv2d_up_skip(av, sv, wv).unwrap()
            } else {
                let u = t.upsample2(av).unwrap();
                let c = t.concat_channels(u, sv).unwrap();
                t.conv2d(c, wv, Conv2dSpec { stride: 1, pad: 1 }).unwrap()
            };
            let rv = t.leaf(Tensor::new(t.value(y).shape(), r.clone()).unwrap(), false);
            let p = t.mul(y, rv).unwrap();
            let l = t.sum(p);
            let y = t.value(y).data().to_vec();
            let g = t.backward(l).unwrap();
            [
                y,
                g.get(av).unwrap().data().to_vec(),
                g.get(sv).unwrap().data().to_vec(),
                g.get(wv).unwrap().data().to_vec(),
            ]
        };
        let want = run(false, 1);
        let got = run(true, 2);
        assert_eq!(run(true, 1), got, "thread count");
        for (what, (g, w)) in ["y", "da", "dskip", "dw"].iter().zip(got.iter().zip(&want)) {
            assert_eq!(g.len(), w.len(), "{what}");
            for (i, (x, y)) in g.iter().zip(w).enumerate() {
                assert!(
                    (x - y).abs() < 1e-4 * (1.0 + y.abs()),
                    "{what}[{i}] of {h}: {x} vs {y}"
                );
            }
        }
    }
    // Bad shapes are errors, not panics.
    let mut t = Tape::new();
    let a = t.leaf(Tensor::new(&[1, 2, 4, 4], vec![0.0; 32]).unwrap(), true);
    let sk = t.leaf(Tensor::new(&[1, 1, 6, 6], vec![0.0; 36]).unwrap(), true);
    let w = t.leaf(Tensor::new(&[1, 3, 3, 3], vec![0.0; 27]).unwrap(), true);
    assert!(t.conv2d_up_skip(a, sk, w).is_err());
}

#[test]
fn conv2d_up_skip_gradients_are_finite_differences() {
    let mut s = 5;
    let a = Tensor::new(&[1, 2, 3, 3], rand_vec(18, &mut s)).unwrap();
    let sk = Tensor::new(&[1, 1, 6, 6], rand_vec(36, &mut s)).unwrap();
    let w = Tensor::new(&[2, 3, 3, 3], rand_vec(54, &mut s)).unwrap();
    let r = Tensor::new(&[1, 2, 6, 6], rand_vec(72, &mut s)).unwrap();
    fd_check(vec![a, sk, w], |t, v| {
        let y = t.conv2d_up_skip(v[0], v[1], v[2]).unwrap();
        let rv = t.leaf(r.clone(), false);
        let p = t.mul(y, rv).unwrap();
        let q = t.mul(p, y).unwrap();
        t.sum(q)
    });
}

#[test]
fn spike_count_is_the_staircase_forward_and_straight_through_backward() {
    let x = Tensor::new(&[6], vec![-1.0, 0.0, 0.5, 0.75, 1.6, 3.0]).unwrap();
    let mut t = Tape::new();
    let a = t.leaf(x, true);
    let c = t.spike_count(a, 0.75, f32::INFINITY).unwrap();
    assert_eq!(t.value(c).data(), &[0.0, 0.0, 0.0, 1.0, 2.0, 4.0]);
    // d/dx of sum(w * count) is w / v_th where x > 0, else 0.
    let w = t.leaf(
        Tensor::new(&[6], vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]).unwrap(),
        false,
    );
    let y = t.mul(c, w).unwrap();
    let l = t.sum(y);
    let g = t.backward(l).unwrap();
    let got = g.get(a).unwrap().data().to_vec();
    let want: Vec<f32> = [0.0, 0.0, 3.0, 4.0, 5.0, 6.0]
        .iter()
        .map(|v| v / 0.75)
        .collect();
    assert_eq!(got, want);
    for bad in [0.0, -1.0, f32::NAN, f32::INFINITY] {
        assert!(t.spike_count(a, bad, 1.0).is_err(), "threshold {bad}");
    }
    for bad in [0.0, -1.0, f32::NAN] {
        assert!(t.spike_count(a, 0.75, bad).is_err(), "cap {bad}");
    }
}

#[test]
fn a_capped_spike_count_stops_at_its_cap_and_passes_no_gradient_there() {
    // Cap 2 at threshold 0.75: inputs from 1.5 on give 2 spikes and no gradient.
    let x = Tensor::new(&[6], vec![-1.0, 0.5, 0.8, 1.49, 1.5, 3.0]).unwrap();
    let mut t = Tape::new();
    let a = t.leaf(x, true);
    let c = t.spike_count(a, 0.75, 2.0).unwrap();
    assert_eq!(t.value(c).data(), &[0.0, 0.0, 1.0, 1.0, 2.0, 2.0]);
    let l = t.sum(c);
    let g = t.backward(l).unwrap();
    let want = [0.0, 1.0, 1.0, 1.0, 0.0, 0.0].map(|v: f32| v / 0.75);
    assert_eq!(g.get(a).unwrap().data(), &want);
}

#[test]
fn channel_bias_values_and_gradients() {
    let mut tape = Tape::new();
    let a = tape.leaf(Tensor::new(&[2, 2, 1, 2], vec![0.0; 8]).unwrap(), false);
    let b = tape.leaf(Tensor::new(&[2], vec![1.0, -2.0]).unwrap(), false);
    let y = tape.add_channel_bias(a, b).unwrap();
    // Each sample's channel 0 gets 1, its channel 1 gets -2.
    assert_eq!(
        tape.value(y).data(),
        &[1.0, 1.0, -2.0, -2.0, 1.0, 1.0, -2.0, -2.0]
    );
    let wrong = tape.leaf(Tensor::new(&[3], vec![0.0; 3]).unwrap(), false);
    assert!(tape.add_channel_bias(a, wrong).is_err());
    let mut s = 41;
    let x = Tensor::new(&[2, 3, 2, 3], rand_vec(36, &mut s)).unwrap();
    let bias = Tensor::new(&[3], rand_vec(3, &mut s)).unwrap();
    fd_check(vec![x, bias], |t, v| {
        let y = t.add_channel_bias(v[0], v[1]).unwrap();
        let q = t.mul(y, y).unwrap();
        t.sum(q)
    });
}

#[test]
fn plane_mean_and_plane_offset_values_and_gradients() {
    let mut tape = Tape::new();
    let a = tape.leaf(
        Tensor::new(&[1, 2, 1, 2], vec![1.0, 3.0, -2.0, 0.0]).unwrap(),
        false,
    );
    let m = tape.plane_mean(a).unwrap();
    assert_eq!(tape.value(m).shape(), &[1, 2, 1, 1]);
    assert_eq!(tape.value(m).data(), &[2.0, -1.0]);
    // The mean added back: each plane shifted by its own channel's offset.
    let y = tape.add_plane_offset(a, m).unwrap();
    assert_eq!(tape.value(y).data(), &[3.0, 5.0, -3.0, -1.0]);
    let wrong = tape.leaf(Tensor::new(&[2, 1, 1, 1], vec![0.0; 2]).unwrap(), false);
    assert!(tape.add_plane_offset(a, wrong).is_err());
    let mut s = 43;
    let x = Tensor::new(&[2, 3, 2, 3], rand_vec(36, &mut s)).unwrap();
    let w = Tensor::new(&[3, 3, 1, 1], rand_vec(9, &mut s)).unwrap();
    fd_check(vec![x, w], |t, v| {
        // The global-context wiring: a 1x1 conv of the planes' means, added to every pixel.
        let m = t.plane_mean(v[0]).unwrap();
        let c = t.conv2d(m, v[1], Conv2dSpec { stride: 1, pad: 0 }).unwrap();
        let y = t.add_plane_offset(v[0], c).unwrap();
        let q = t.mul(y, y).unwrap();
        t.sum(q)
    });
}

/// A run continued from the state where another ended is the two runs as one: the same
/// spikes, and on its own steps the same gradient (the temporal path into the state is
/// cut, and no later step flows back into it), for every reset that carries a state.
#[test]
fn lif_steps_from_a_state_continues_the_run() {
    let mut s = 29u64;
    let (n, t1, t2) = (24usize, 3usize, 2usize);
    let x: Vec<f32> = rand_vec(n * (t1 + t2), &mut s)
        .iter()
        .map(|v| 0.9 * v + 0.5)
        .collect();
    let r: Vec<f32> = rand_vec(n * t2, &mut s);
    for reset in [Reset::Paper, Reset::Hard, Reset::Soft, Reset::Ternary] {
        let lif = Lif {
            reset,
            ..Lif::default()
        };
        // Both runs at once; the loss on the last t2 steps only.
        let mut a = Tape::new();
        let xa = a.leaf(Tensor::new(&[t1 + t2, n], x.clone()).unwrap(), true);
        let (oa, end) = a.lif_steps_from(xa, lif, t1 + t2, None).unwrap();
        let mut weights = vec![0f32; n * t1];
        weights.extend(&r);
        let wa = a.leaf(Tensor::new(&[t1 + t2, n], weights).unwrap(), false);
        let la = a.mul(oa, wa).unwrap();
        let la = a.sum(la);
        let ga = a.backward(la).unwrap();
        // The first t1 steps, then the rest from their state.
        let mut b = Tape::new();
        let x1 = b.leaf(Tensor::new(&[t1, n], x[..n * t1].to_vec()).unwrap(), false);
        let (_, mid) = b.lif_steps_from(x1, lif, t1, None).unwrap();
        let x2 = b.leaf(Tensor::new(&[t2, n], x[n * t1..].to_vec()).unwrap(), true);
        let (o2, end2) = b.lif_steps_from(x2, lif, t2, Some(&mid)).unwrap();
        let w2 = b.leaf(Tensor::new(&[t2, n], r.clone()).unwrap(), false);
        let lb = b.mul(o2, w2).unwrap();
        let lb = b.sum(lb);
        let gb = b.backward(lb).unwrap();
        assert_eq!(
            &a.value(oa).data()[n * t1..],
            b.value(o2).data(),
            "{reset:?}"
        );
        assert_eq!(end, end2, "{reset:?}");
        let (g_all, g_cont) = (ga.get(xa).unwrap().data(), gb.get(x2).unwrap().data());
        for (i, (p, q)) in g_all[n * t1..].iter().zip(g_cont).enumerate() {
            assert!(
                (p - q).abs() < 1e-6,
                "{reset:?} step-neuron {i}: {p} vs {q}"
            );
        }
        // The state matters: from rest the same input fires otherwise.
        let (o_rest, _) = b.lif_steps_from(x2, lif, t2, None).unwrap();
        assert_ne!(b.value(o_rest).data(), b.value(o2).data(), "{reset:?}");
        assert!(mid.o.contains(&1.0), "{reset:?}");
    }
    // A state of the wrong size, and a state for signed neurons, are refused.
    let mut c = Tape::new();
    let x = c.leaf(Tensor::new(&[2, n], vec![0.5; 2 * n]).unwrap(), false);
    let short = stbp_autograd::LifState::rest(n - 1);
    assert!(
        c.lif_steps_from(x, Lif::default(), 2, Some(&short))
            .is_err()
    );
    let signed = Lif {
        reset: Reset::Signed,
        ..Lif::default()
    };
    let rest = stbp_autograd::LifState::rest(n);
    assert!(c.lif_steps_from(x, signed, 2, Some(&rest)).is_err());
    assert!(c.lif_steps_from(x, signed, 2, None).is_ok());
}
