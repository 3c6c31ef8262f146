//! The loss against known flows, its gradient against finite differences, and flow
//! composition against analytic translations and rotations.
#![allow(clippy::unwrap_used)]

use flow_losses::*;
use stbp_autograd::{Tape, Tensor};

const H: usize = 24;
const W: usize = 28;

/// A smooth pattern: a sum of sines, so bilinear sampling is accurate at sub-pixel shifts.
fn pattern(dx: f32, dy: f32) -> Tensor {
    let v = (0..H * W)
        .map(|i| {
            let (x, y) = ((i % W) as f32 - dx, (i / W) as f32 - dy);
            0.5 + 0.25 * (0.31 * x).sin() * (0.23 * y).cos() + 0.15 * (0.17 * x + 0.11 * y).sin()
        })
        .collect();
    Tensor::new(&[1, 1, H, W], v).unwrap()
}

fn flow_field(f: impl Fn(f32, f32) -> (f32, f32)) -> Tensor {
    let mut v = vec![0f32; 2 * H * W];
    for y in 0..H {
        for x in 0..W {
            let (u, w) = f(x as f32, y as f32);
            v[y * W + x] = u;
            v[H * W + y * W + x] = w;
        }
    }
    Tensor::new(&[1, 2, H, W], v).unwrap()
}

fn photo(dx: f32, dy: f32, u: f32, v: f32, cfg: &LossConfig) -> f32 {
    let mut t = Tape::no_grad();
    let (i0, i1) = (
        constant(&mut t, pattern(0.0, 0.0)),
        constant(&mut t, pattern(dx, dy)),
    );
    let f = constant(&mut t, flow_field(|_, _| (u, v)));
    let p = photometric(&mut t, i0, i1, f, cfg).unwrap();
    t.value(p).data()[0]
}

#[test]
fn photometric_loss_is_lowest_at_the_true_sub_pixel_flow() {
    // Frame 1 is frame 0 moved by (1.3, -0.6): I1(x + d) = I0(x).
    let cfg = LossConfig {
        reduction: PhotometricReduction::MeanValid,
        ..LossConfig::default()
    };
    let at_truth = photo(1.3, -0.6, 1.3, -0.6, &cfg);
    let zero = photo(1.3, -0.6, 0.0, 0.0, &cfg);
    let off = photo(1.3, -0.6, 1.8, -0.1, &cfg);
    assert!(at_truth < 0.02, "loss at the true flow {at_truth}");
    assert!(
        zero > 3.0 * at_truth && off > 3.0 * at_truth,
        "truth {at_truth}, zero {zero}, off {off}"
    );
    // The paper's sum form orders the same way.
    let s = LossConfig::default();
    assert!(photo(1.3, -0.6, 1.3, -0.6, &s) < photo(1.3, -0.6, 0.0, 0.0, &s));
}

#[test]
fn total_loss_gradient_matches_finite_differences() {
    let cfg = LossConfig {
        eta: 0.1,
        ..LossConfig::default()
    }; // η large enough for FD at this step
    let flow0 = flow_field(|x, y| (0.4 + 0.01 * x, 0.35 + 0.005 * y));
    let eval = |f: &Tensor| -> f64 {
        let mut t = Tape::no_grad();
        let (i0, i1) = (
            constant(&mut t, pattern(0.0, 0.0)),
            constant(&mut t, pattern(1.0, 0.5)),
        );
        let fv = t.leaf(f.clone(), false);
        let l = total(&mut t, i0, i1, fv, &cfg).unwrap();
        t.value(l.total).data()[0] as f64
    };
    let mut t = Tape::new();
    let (i0, i1) = (
        constant(&mut t, pattern(0.0, 0.0)),
        constant(&mut t, pattern(1.0, 0.5)),
    );
    let fv = t.leaf(flow0.clone(), true);
    let l = total(&mut t, i0, i1, fv, &cfg).unwrap();
    let g = t.backward(l.total).unwrap();
    let g = g.get(fv).unwrap();
    for i in (0..flow0.len()).step_by(37) {
        let eps = 1e-2f32;
        let (mut p, mut m) = (flow0.clone(), flow0.clone());
        p.data_mut()[i] += eps;
        m.data_mut()[i] -= eps;
        let fd = (eval(&p) - eval(&m)) / (2.0 * eps as f64);
        let an = g.data()[i] as f64;
        assert!(
            (fd - an).abs() <= 3e-2 * (1.0 + fd.abs()),
            "flow[{i}]: finite difference {fd} vs backward {an}"
        );
    }
}

#[test]
fn smoothness_is_zero_for_constant_flow_and_counts_edges() {
    let mut t = Tape::no_grad();
    let c = constant(&mut t, flow_field(|_, _| (2.0, -1.0)));
    let s = smoothness(&mut t, c, Smoothness::FirstOrder).unwrap();
    assert_eq!(t.value(s).data()[0], 0.0);
    // u jumps by 1 across a vertical line: H differences of 1, over H W pixels.
    let e = constant(
        &mut t,
        flow_field(|x, _| (if x < 10.0 { 0.0 } else { 1.0 }, 0.0)),
    );
    let s = smoothness(&mut t, e, Smoothness::FirstOrder).unwrap();
    assert!((t.value(s).data()[0] - H as f32 / (H * W) as f32).abs() < 1e-6);
    // A linear ramp has no second-order variation.
    let r = constant(&mut t, flow_field(|x, y| (0.1 * x, 0.2 * y)));
    let s2 = smoothness(&mut t, r, Smoothness::SecondOrder).unwrap();
    assert!(t.value(s2).data()[0].abs() < 1e-5);
}

#[test]
fn composing_translations_sums_them_and_rotations_add_angles() {
    let mut t = Tape::no_grad();
    let a = constant(&mut t, flow_field(|_, _| (1.25, -0.5)));
    let b = constant(&mut t, flow_field(|_, _| (0.5, 2.0)));
    let c = compose(&mut t, &[a, b]).unwrap().unwrap();
    let v = t.value(c).data();
    // Interior pixel: (1.75, 1.5).
    let k = 10 * W + 10;
    assert!((v[k] - 1.75).abs() < 1e-5 && (v[H * W + k] - 1.5).abs() < 1e-5);
    // Rotations about the centre: flow of R(θ) is R(θ) p - p; composing θ1 then θ2 is θ1 + θ2.
    let (cx, cy) = (W as f32 / 2.0, H as f32 / 2.0);
    let rot = |th: f32| {
        move |x: f32, y: f32| {
            let (dx, dy) = (x - cx, y - cy);
            let (s, co) = th.sin_cos();
            (co * dx - s * dy - dx, s * dx + co * dy - dy)
        }
    };
    let r1 = constant(&mut t, flow_field(rot(0.05)));
    let r2 = constant(&mut t, flow_field(rot(0.08)));
    let rc = compose(&mut t, &[r1, r2]).unwrap().unwrap();
    let want = flow_field(rot(0.13));
    let got = t.value(rc).data();
    let mut worst = 0f32;
    for y in 4..H - 4 {
        for x in 4..W - 4 {
            for ch in 0..2 {
                let k = ch * H * W + y * W + x;
                worst = worst.max((got[k] - want.data()[k]).abs());
            }
        }
    }
    assert!(worst < 1e-3, "composed rotation differs by {worst} px");
    assert!(compose(&mut t, &[]).unwrap().is_none());
}

#[test]
fn multiscale_weights_each_scale() {
    let (i0, i1) = (pattern(0.0, 0.0), pattern(1.0, 0.0));
    let d = downsample(&i0, 2).unwrap();
    assert_eq!(d.shape(), &[1, 1, H / 2, W / 2]);
    assert!(
        (d.data()[0] - (i0.data()[0] + i0.data()[1] + i0.data()[W] + i0.data()[W + 1]) / 4.0).abs()
            < 1e-6
    );
    assert!(downsample(&i0, 5).is_err());
    let cfg = LossConfig::default();
    let mut t = Tape::no_grad();
    let full = constant(&mut t, flow_field(|_, _| (1.0, 0.0)));
    let half = constant(
        &mut t,
        Tensor::new(
            &[1, 2, H / 2, W / 2],
            [vec![0.5f32; H * W / 4], vec![0.0; H * W / 4]].concat(),
        )
        .unwrap(),
    );
    let both = multiscale(&mut t, &i0, &i1, &[(full, 1.0), (half, 0.5)], &cfg)
        .unwrap()
        .unwrap();
    let only_full = multiscale(&mut t, &i0, &i1, &[(full, 1.0)], &cfg)
        .unwrap()
        .unwrap();
    let (a0, b0) = (
        constant(&mut t, downsample(&i0, 2).unwrap()),
        constant(&mut t, downsample(&i1, 2).unwrap()),
    );
    let half_alone = total(&mut t, a0, b0, half, &cfg).unwrap().total;
    let want = t.value(only_full).data()[0] + 0.5 * t.value(half_alone).data()[0];
    assert!((t.value(both).data()[0] - want).abs() < 1e-4 * want.abs().max(1.0));
}

#[test]
fn ground_truth_l1_is_the_mean_distance_at_valid_entries_and_its_gradient_the_sign() {
    let flow = flow_field(|x, y| (0.1 * x - 1.0, 0.05 * y + 0.3));
    let gt = flow_field(|x, _| (0.2, -0.4 + 0.02 * x));
    // Half the pixels invalid (their ground truth unknown).
    let valid = flow_field(|x, _| {
        if (x as usize).is_multiple_of(2) {
            (1.0, 1.0)
        } else {
            (0.0, 0.0)
        }
    });
    let mut want = 0.0f64;
    let mut n = 0usize;
    for i in 0..flow.len() {
        if valid.data()[i] > 0.0 {
            want += (flow.data()[i] - gt.data()[i]).abs() as f64;
            n += 1;
        }
    }
    want /= n as f64;
    let eval = |f: &Tensor| -> f64 {
        let mut t = Tape::no_grad();
        let (fv, g, m) = (
            t.leaf(f.clone(), false),
            constant(&mut t, gt.clone()),
            constant(&mut t, valid.clone()),
        );
        let l = ground_truth_l1(&mut t, fv, g, m).unwrap();
        t.value(l).data()[0] as f64
    };
    assert!(
        (eval(&flow) - want).abs() < 1e-5 * want,
        "{} vs {want}",
        eval(&flow)
    );
    // Zero at the ground truth itself, whatever the invalid entries hold.
    assert!(eval(&gt).abs() < 1e-7);
    let mut t = Tape::new();
    let fv = t.leaf(flow.clone(), true);
    let (g, m) = (
        constant(&mut t, gt.clone()),
        constant(&mut t, valid.clone()),
    );
    let l = ground_truth_l1(&mut t, fv, g, m).unwrap();
    let grads = t.backward(l).unwrap();
    let grad = grads.get(fv).unwrap();
    let eps = 1e-2f32;
    for i in (0..flow.len()).step_by(13) {
        if (flow.data()[i] - gt.data()[i]).abs() < 2.0 * eps {
            continue; // a finite difference across the kink says nothing
        }
        let (mut p, mut q) = (flow.clone(), flow.clone());
        p.data_mut()[i] += eps;
        q.data_mut()[i] -= eps;
        let fd = (eval(&p) - eval(&q)) / (2.0 * eps as f64);
        let an = grad.data()[i] as f64;
        assert!(
            (fd - an).abs() <= 1e-2 * (1.0 / n as f64 + fd.abs()),
            "flow[{i}]: finite difference {fd} vs backward {an}"
        );
        if valid.data()[i] == 0.0 {
            assert_eq!(an, 0.0, "an invalid entry got a gradient");
        }
    }
}

/// Events of 30 points moving by `(3, -2)` px over the window, each firing at ten times.
fn moving_events() -> std::sync::Arc<[stbp_autograd::WarpEvent]> {
    let mut s = 7u64;
    let mut next = move || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 40) as f32 / (1u64 << 24) as f32
    };
    let mut ev = Vec::new();
    for _ in 0..30 {
        let (x0, y0, positive) = (4.0 + 18.0 * next(), 6.0 + 14.0 * next(), next() < 0.5);
        for k in 0..10 {
            let t = (k as f32 + 0.5) / 10.0;
            let (x, y) = ((x0 + 3.0 * t).round(), (y0 - 2.0 * t).round());
            ev.push(stbp_autograd::WarpEvent {
                n: 0,
                x: x as u16,
                y: y as u16,
                t,
                positive,
            });
        }
    }
    ev.into()
}

#[test]
fn contrast_maximisation_is_lowest_at_the_true_flow() {
    let events = moving_events();
    let cm = |u: f32, v: f32| {
        let mut t = Tape::no_grad();
        let f = constant(&mut t, flow_field(|_, _| (u, v)));
        let l = contrast_maximisation(&mut t, f, events.clone()).unwrap();
        t.value(l).data()[0]
    };
    let at_true = cm(3.0, -2.0);
    for (u, v) in [
        (0.0, 0.0),
        (1.5, -1.0),
        (6.0, -4.0),
        (-3.0, 2.0),
        (3.0, 2.0),
    ] {
        // Normalised by the pixels hit, the loss is about the mean of T² there: 1/4 when
        // each pixel averages a point's whole track, 1/3 when its timestamps spread, so
        // the contrast between right and wrong flows is bounded near 0.75.
        assert!(
            at_true < 0.9 * cm(u, v),
            "true {at_true} vs ({u}, {v}) {}",
            cm(u, v)
        );
    }
    // The gradient at zero flow points toward the true flow (descent along -grad).
    let mut t = Tape::new();
    let f = t.leaf(flow_field(|_, _| (0.0, 0.0)), true);
    let l = contrast_maximisation(&mut t, f, events).unwrap();
    let g = t.backward(l).unwrap();
    let g = g.get(f).unwrap().data();
    let (gu, gv): (f32, f32) = (g[..H * W].iter().sum(), g[H * W..].iter().sum());
    assert!(gu < 0.0 && gv > 0.0, "summed gradient ({gu}, {gv})");
}

#[test]
fn box_blur_averages_the_window_inside_the_image() {
    let (h, w) = (9, 11);
    let constant = Tensor::new(&[2, 1, h, w], vec![0.3; 2 * h * w]).unwrap();
    let blurred = box_blur(&constant, 2).unwrap();
    assert!(blurred.data().iter().all(|v| (v - 0.3).abs() < 1e-6));
    // An impulse in the middle spreads evenly over the 5 x 5 window (whose pixels' own
    // windows lie inside the image).
    let mut d = vec![0f32; h * w];
    d[4 * w + 5] = 25.0;
    let b = box_blur(&Tensor::new(&[1, 1, h, w], d).unwrap(), 2).unwrap();
    for y in 0..h {
        for x in 0..w {
            let inside = y.abs_diff(4) <= 2 && x.abs_diff(5) <= 2;
            let want = if inside { 1.0 } else { 0.0 };
            assert!((b.data()[y * w + x] - want).abs() < 1e-5, "({x}, {y})");
        }
    }
    // At a corner the window is clipped to the image: a 2 x 2 image at radius 1 gives every
    // pixel the mean of all four.
    let small = Tensor::new(&[1, 1, 2, 2], vec![1.0, 2.0, 3.0, 6.0]).unwrap();
    let b = box_blur(&small, 1).unwrap();
    assert!(b.data().iter().all(|v| (v - 3.0).abs() < 1e-6));
    assert_eq!(box_blur(&small, 0).unwrap().data(), small.data());
    let flat = Tensor::new(&[4], vec![0.0; 4]).unwrap();
    assert!(box_blur(&flat, 1).is_err());
}
