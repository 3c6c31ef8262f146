//! LIF dynamics against hand-computed cases for each reset mode, surrogate values, and
//! the event-driven convolution against the dense one.
#![allow(clippy::unwrap_used)]

use lif_core::conv::{ConvShape, SparseConv, SpikingConv, active, dense_conv};
use lif_core::stats::LayerStats;
use lif_core::{Lif, Reset, Surrogate};
use proptest::prelude::*;

fn close(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-5)
}

#[test]
fn two_neurons_three_steps_by_hand() {
    // Neuron 0 gets 0.6 each step, neuron 1 gets 1.0, 0.0, 0.5. τ = 0.5, V_th = 0.75.
    let x = [0.6, 1.0, 0.6, 0.0, 0.6, 0.5];
    let e = (-1.0f32 / 0.5).exp(); // f(1) / τ = e^{-1/τ}
    // Paper, eq. (8)-(9): u_t = u_{t-1} τ e^{-o/τ} + x_t.
    let p = Lif {
        reset: Reset::Paper,
        ..Lif::default()
    };
    let (u, o) = p.run(&x, 2);
    let u2_1 = 1.0 * 0.5 * e + 0.0;
    let u1_0 = 0.6 * 0.5 + 0.6; // 0.9: spikes at step 1
    let u2_0 = u1_0 * 0.5 * e + 0.6;
    let u3_1 = u2_1 * 0.5 + 0.5;
    assert!(close(&u, &[0.6, 1.0, u1_0, u2_1, u2_0, u3_1]), "{u:?}");
    assert_eq!(o, vec![0.0, 1.0, 1.0, 0.0, 0.0, 0.0]);
    // Hard reset (STBP code): u_t = τ u_{t-1} (1 - o_{t-1}) + x_t.
    let h = Lif {
        reset: Reset::Hard,
        ..Lif::default()
    };
    let (u, o) = h.run(&x, 2);
    assert!(close(&u, &[0.6, 1.0, 0.9, 0.0, 0.6, 0.5]), "{u:?}");
    assert_eq!(o, vec![0.0, 1.0, 1.0, 0.0, 0.0, 0.0]);
    // Soft reset: u_t = τ (u_{t-1} - V_th o_{t-1}) + x_t.
    let s = Lif {
        reset: Reset::Soft,
        ..Lif::default()
    };
    let (u, _) = s.run(&x, 2);
    assert!(close(&u, &[0.6, 1.0, 0.9, 0.125, 0.675, 0.5625]), "{u:?}");
}

#[test]
fn signed_neurons_count_their_summed_input_whatever_its_order() {
    // τ = 1, 8 steps of input in [-1.2, 1.2] (a fixed hash), then 16 empty steps: each
    // neuron's net count is floor(max(Σ x, 0) / V_th). The soft reset over-counts where a
    // later negative input takes back charge already fired.
    let (n, t_in, t) = (300usize, 8usize, 24usize);
    let x: Vec<f32> = (0..t * n)
        .map(|i| {
            if i >= t_in * n {
                return 0.0;
            }
            let h = (i as u64).wrapping_mul(2654435761) % 1000;
            (h as f32 / 1000.0 - 0.5) * 2.4
        })
        .collect();
    let signed = Lif {
        reset: Reset::Signed,
        tau: 1.0,
        ..Lif::default()
    };
    let soft = Lif {
        reset: Reset::Soft,
        ..signed
    };
    let (mut checked, mut soft_over, mut negative) = (0, 0, 0);
    let (o_signed, o_soft) = (signed.run(&x, n).1, soft.run(&x, n).1);
    for i in 0..n {
        let total: f32 = (0..t_in).map(|s| x[s * n + i]).sum();
        let want = (total.max(0.0) / signed.v_th).floor();
        let count = |o: &[f32]| (0..t).map(|s| o[s * n + i]).sum::<f32>();
        negative += (0..t).filter(|&s| o_signed[s * n + i] < 0.0).count();
        // Skip sums within rounding of a multiple of V_th (the neuron fires above it).
        if (total / signed.v_th - (total / signed.v_th).round()).abs() < 1e-4 {
            continue;
        }
        checked += 1;
        assert_eq!(count(&o_signed), want, "neuron {i}: sum {total}");
        soft_over += usize::from(count(&o_soft) > want);
    }
    assert!(checked > 250 && negative > 10, "{checked} {negative}");
    assert!(
        soft_over > 10,
        "the soft reset should over-count: {soft_over}"
    );
    // A neuron that never fired does not fire negatively.
    assert_eq!(signed.run(&[-1.0, -2.0], 1).1, vec![0.0, 0.0]);
    // With a cap of 2 the net count is min(floor(max(Σ x, 0) / V_th), 2); the 16 empty
    // steps leave time to fire it.
    let capped = Lif {
        max_spikes: Some(2),
        ..signed
    };
    let o_capped = capped.run(&x, n).1;
    let (mut at_cap, mut taken_back) = (0, 0);
    for i in 0..n {
        let total: f32 = (0..t_in).map(|s| x[s * n + i]).sum();
        if (total / signed.v_th - (total / signed.v_th).round()).abs() < 1e-4 {
            continue;
        }
        let want = (total.max(0.0) / signed.v_th).floor().min(2.0);
        let mut net = 0.0;
        for s in 0..t {
            net += o_capped[s * n + i];
            assert!(net <= 2.0, "neuron {i} above its cap at step {s}");
        }
        assert_eq!(net, want, "neuron {i}: sum {total}");
        at_cap += usize::from(want == 2.0);
        taken_back += usize::from(want < 2.0 && (0..t).any(|s| o_capped[s * n + i] < 0.0));
    }
    assert!(at_cap > 20 && taken_back > 10, "{at_cap} {taken_back}");
    // The cap is read by signed neurons alone.
    let soft_capped = Lif {
        max_spikes: Some(2),
        ..soft
    };
    assert_eq!(soft_capped.run(&x, n).1, o_soft);
}

#[test]
fn surrogates() {
    let r = Surrogate::Rectangle { width: 0.5 };
    assert_eq!(r.grad(0.75, 0.75), 2.0);
    assert_eq!(r.grad(0.99, 0.75), 2.0);
    assert_eq!(r.grad(1.01, 0.75), 0.0);
    assert_eq!(Surrogate::default().grad(0.3, 0.75), 1.0); // STBP: width 1, height 1
    let f = Surrogate::FastSigmoid { slope: 2.0 };
    assert_eq!(f.grad(0.75, 0.75), 1.0);
    assert!((f.grad(1.25, 0.75) - 0.25).abs() < 1e-6);
}

#[test]
fn spike_statistics() {
    let mut s = LayerStats::new("enc1", 4);
    s.record(0, &[1.0, 0.0, 0.0, 0.0]);
    s.record(0, &[1.0, 1.0, 0.0, 0.0]);
    s.record(1, &[0.0, 0.0, 0.0, 0.0]);
    assert_eq!(s.rate_at(0), 3.0 / 8.0);
    assert_eq!(s.rate_at(1), 0.0);
    assert_eq!(s.rate(), 3.0 / 12.0);
}

fn lcg(seed: &mut u64) -> f32 {
    *seed = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    ((*seed >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(40))]
    #[test]
    fn sparse_conv_equals_dense(c_in in 1usize..4, c_out in 1usize..5, k in 1usize..4, stride in 1usize..3,
                                pad in 0usize..2, h in 4usize..11, w in 4usize..11, density in 0.0f64..0.5, seed in any::<u64>()) {
        let s = ConvShape { c_in, c_out, k, stride, pad, h_in: h, w_in: w };
        prop_assume!(s.validate().is_ok());
        let mut sd = seed;
        let wts: Vec<f32> = (0..c_out * c_in * k * k).map(|_| lcg(&mut sd)).collect();
        let x: Vec<f32> = (0..c_in * h * w).map(|_| if (lcg(&mut sd) as f64 + 1.0) / 2.0 < density { 1.0 } else { 0.0 }).collect();
        let (ho, wo) = (s.h_out(), s.w_out());
        let mut dense = vec![0f32; c_out * ho * wo];
        dense_conv(&s, &wts, &x, &mut dense).unwrap();
        let sc = SparseConv::new(s, &wts).unwrap();
        let mut hwc = vec![0f32; ho * wo * c_out];
        let ops = sc.scatter(&active(&x), &mut hwc).unwrap();
        for c in 0..c_out {
            for p in 0..ho * wo {
                prop_assert!((dense[c * ho * wo + p] - hwc[p * c_out + c]).abs() < 1e-4);
            }
        }
        prop_assert!(ops <= (active(&x).len() * k * k * c_out) as u64);
    }
}

/// Runs an event-driven layer and the dense dynamics side by side over `steps` random
/// binary inputs of `density` (every fourth step 0.2 with `bursts`), weights scaled by
/// `gain`; spikes and membranes must be equal bit for bit at every step. Signed neurons
/// get input spikes of both signs (`step_signed`). With `used` 1, 2 or 3 the layer first
/// runs and is reset (after sparse steps only, after a step stopped by a bad spike index,
/// after a dense step), so the comparison also checks that `reset` brings every state
/// back to rest. Returns the spikes seen (for signed neurons, the negative ones: they
/// must occur).
fn event_driven_against_dense(
    stride: usize,
    lif: Lif,
    density: f32,
    bursts: bool,
    gain: f32,
    steps: usize,
    used: usize,
) -> usize {
    let s = ConvShape {
        c_in: 2,
        c_out: 8,
        k: 3,
        stride,
        pad: 1,
        h_in: 32,
        w_in: 32,
    };
    let mut sd = 7u64;
    let wts: Vec<f32> = (0..8 * 2 * 9).map(|_| gain * lcg(&mut sd)).collect();
    let mut layer = SpikingConv::new(SparseConv::new(s, &wts).unwrap(), lif);
    let n = 8 * s.h_out() * s.w_out();
    let signed = lif.fires_negative();
    let mut some = |d: f32| -> Vec<u32> {
        let x = (0..2 * 32 * 32).map(|_| ((lcg(&mut sd) + 1.0) / 2.0 < d) as u8 as f32);
        active(&x.collect::<Vec<_>>())
    };
    match used {
        0 => {}
        1 => (0..5).for_each(|_| drop(layer.step_signed(&some(0.006), &[]).unwrap())),
        2 => {
            layer.step_signed(&some(0.006), &[]).unwrap();
            let mut bad = some(0.006);
            bad.push(2 * 32 * 32);
            assert!(layer.step_signed(&bad, &[]).is_err());
        }
        _ => drop(layer.step_signed(&some(0.3), &[]).unwrap()),
    }
    layer.reset();
    let (mut u, mut o, mut fired) = (vec![0f32; n], vec![0f32; n], vec![0f32; n]);
    let mut total_spikes = 0;
    for step in 0..steps {
        let d = if bursts && step % 4 == 3 {
            0.2
        } else {
            density
        };
        let x: Vec<f32> = (0..2 * 32 * 32)
            .map(|_| {
                let on = (lcg(&mut sd) + 1.0) / 2.0 < d;
                let sign = if signed && lcg(&mut sd) < -0.3 {
                    -1.0
                } else {
                    1.0
                };
                if on { sign } else { 0.0 }
            })
            .collect();
        let mut cur = vec![0f32; n];
        dense_conv(&s, &wts, &x, &mut cur).unwrap();
        let (mut dense_pos, mut dense_neg) = (Vec::new(), Vec::new());
        for i in 0..n {
            let (a, b) = lif.step(u[i], o[i], fired[i], cur[i]);
            u[i] = a;
            o[i] = b;
            fired[i] += b;
            if b > 0.0 {
                dense_pos.push(i as u32);
            } else if b < 0.0 {
                dense_neg.push(i as u32);
            }
        }
        if signed {
            let idx = |want: f32| -> Vec<u32> {
                let hits = x.iter().enumerate().filter(|(_, v)| **v == want);
                hits.map(|(i, _)| i as u32).collect()
            };
            let got = layer.step_signed(&idx(1.0), &idx(-1.0)).unwrap();
            total_spikes += got.neg.len();
            assert_eq!(got.pos, dense_pos, "{stride} {lif:?}");
            assert_eq!(got.neg, dense_neg, "{stride} {lif:?}");
        } else {
            let sparse_spikes = layer.step(&active(&x)).unwrap();
            total_spikes += sparse_spikes.len();
            assert_eq!(sparse_spikes, dense_pos, "{stride} {lif:?}");
            assert!(dense_neg.is_empty());
        }
        let m = layer.membranes();
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&m), bits(&u), "{stride} {lif:?}");
    }
    assert!(layer.ops > 0);
    total_spikes
}

#[test]
fn event_driven_layer_matches_dense_dynamics_over_time() {
    // Both strides (stride 1 takes the contiguous-row path), every reset (signed
    // neurons at τ = 1, as converted networks run them; the count returned is then of
    // -1 spikes, for signed and ternary neurons alike).
    for (stride, reset) in [
        (2, Reset::Paper),
        (1, Reset::Paper),
        (1, Reset::Hard),
        (2, Reset::Soft),
        (1, Reset::Signed),
        (2, Reset::Signed),
        (1, Reset::Ternary),
        (2, Reset::Ternary),
    ] {
        let tau = if reset == Reset::Signed { 1.0 } else { 0.5 };
        let lif = Lif {
            reset,
            tau,
            ..Lif::default()
        };
        let spikes = event_driven_against_dense(stride, lif, 0.2, false, 0.8, 12, 0);
        assert!(spikes > 50, "the test needs spikes: {spikes}");
    }
}

#[test]
fn event_driven_layer_is_exact_on_sparse_input_and_strong_weights() {
    // Sparse input (about 12 spikes per step: the layer updates only the pixels reached)
    // with a dense step every fourth (every neuron updated, after the decays the sparse
    // steps left pending) leaves most pixels without input for several steps, strong weights make the
    // paper's reset fire again without input (u > V_th / (τ e^{-1/τ})), and τ goes to 1
    // and beyond: the membranes stay those of the dense dynamics bit for bit.
    // Signed neurons, with and without a cap on their count, too. Layers used and reset
    // give the same.
    for tau in [0.5, 0.9, 1.0, 1.2] {
        for (reset, max_spikes) in [
            (Reset::Paper, None),
            (Reset::Hard, None),
            (Reset::Soft, None),
            (Reset::Signed, None),
            (Reset::Signed, Some(2)),
            (Reset::Ternary, None),
        ] {
            let lif = Lif {
                reset,
                tau,
                max_spikes,
                ..Lif::default()
            };
            for used in 0..4 {
                let spikes = event_driven_against_dense(1, lif, 0.006, true, 30.0, 30, used);
                assert!(spikes > 20, "the test needs spikes: {spikes} {lif:?}");
            }
        }
    }
}

#[test]
fn bad_shapes_are_errors() {
    let s = ConvShape {
        c_in: 1,
        c_out: 1,
        k: 5,
        stride: 1,
        pad: 0,
        h_in: 3,
        w_in: 3,
    };
    assert!(s.validate().is_err());
    let s = ConvShape {
        c_in: 1,
        c_out: 1,
        k: 3,
        stride: 1,
        pad: 1,
        h_in: 3,
        w_in: 3,
    };
    assert!(SparseConv::new(s, &[0.0; 4]).is_err());
    let sc = SparseConv::new(s, &[0.0; 9]).unwrap();
    assert!(sc.scatter(&[9], &mut [0.0; 9]).is_err());
    assert!(sc.scatter(&[0], &mut [0.0; 8]).is_err());
    // Signed neurons fire -1 spikes too, which `step` would drop: they take `step_signed`.
    let signed = Lif {
        reset: Reset::Signed,
        ..Lif::default()
    };
    let mut layer = SpikingConv::new(sc, signed);
    let err = layer.step(&[0]).unwrap_err();
    assert!(err.to_string().contains("step_signed"), "{err}");
    assert!(layer.step_signed(&[0], &[9]).is_err());
}

/// A bias current per output channel, the same at every pixel: with a zero bias the step
/// is the unbiased one; with a bias above threshold on one channel, that channel fires at
/// every pixel of a silent input and the other not at all.
#[test]
fn a_biased_step_adds_its_current_to_every_neuron_of_its_channel() {
    let s = ConvShape {
        c_in: 2,
        c_out: 2,
        k: 3,
        stride: 1,
        pad: 1,
        h_in: 6,
        w_in: 5,
    };
    let mut sd = 11u64;
    let wts: Vec<f32> = (0..2 * 2 * 9).map(|_| lcg(&mut sd)).collect();
    let lif = Lif {
        reset: Reset::Paper,
        ..Lif::default()
    };
    let conv = || SparseConv::new(s, &wts).unwrap();
    let (mut plain, mut biased) = (SpikingConv::new(conv(), lif), SpikingConv::new(conv(), lif));
    let input = [0u32, 7, 13, 30 + 4, 30 + 22];
    for _ in 0..3 {
        let a = plain.step_signed(&input, &[]).unwrap();
        let b = biased.step_biased(&input, &[], &[0.0, 0.0]).unwrap();
        assert_eq!(a, b);
        assert!(close(&plain.membranes(), &biased.membranes()));
    }
    let mut layer = SpikingConv::new(conv(), lif);
    let out = layer
        .step_biased(&[], &[], &[lif.v_th + 0.1, lif.v_th - 0.1])
        .unwrap();
    assert_eq!(
        out.pos,
        (0..30).collect::<Vec<u32>>(),
        "channel 0 everywhere"
    );
    assert!(
        layer.step_biased(&[], &[], &[1.0]).is_err(),
        "one value for two channels"
    );
}

/// `carry`'s partials against finite differences: in u always, in o where the form is
/// linear in it (`o_exact`, else the paper form's `-u e^{-o/τ}`, given).
fn check_partials(
    name: &str,
    c: impl lif_core::Carry,
    d_o_exact: Option<&dyn Fn(f32, f32) -> f32>,
) {
    let h = 1e-2f32;
    for &u in &[-0.4f32, 0.3, 1.2] {
        for &o in &[0.0f32, 1.0] {
            let (du, d_o) = c.partials(u, o);
            let fd_u = (c.carry(u + h, o) - c.carry(u - h, o)) / (2.0 * h);
            assert!(
                (du - fd_u).abs() < 1e-3,
                "{name}: ∂g/∂u {du} against {fd_u} at ({u}, {o})"
            );
            let want_o = match d_o_exact {
                Some(f) => f(u, o),
                None => (c.carry(u, o + h) - c.carry(u, o - h)) / (2.0 * h),
            };
            assert!(
                (d_o - want_o).abs() < 1e-3,
                "{name}: ∂g/∂o {d_o} against {want_o} at ({u}, {o})"
            );
        }
    }
}

/// Each reset form's carry is its eq. (8)-(9) formula, its partials are the carry's
/// derivatives, and `Lif::carry` is the same recurrence bit for bit.
#[test]
fn each_reset_forms_partials_are_its_carrys_derivatives() {
    use lif_core::{Carry, HardCarry, PaperCarry, SoftCarry};
    let (tau, v_th) = (0.6f32, 0.75f32);
    let (paper, hard, soft) = (
        PaperCarry::new(tau),
        HardCarry { tau },
        SoftCarry { tau, v_th },
    );
    check_partials("paper", paper, Some(&|u, o| -u * (-o / tau).exp()));
    check_partials("hard", hard, None);
    check_partials("soft", soft, None);
    for &(u, o) in &[(0.3f32, 0.0f32), (1.2, 1.0), (-0.4, 1.0)] {
        assert!((paper.carry(u, o) - u * tau * (-o / tau).exp()).abs() < 1e-6);
        assert_eq!(hard.carry(u, o), tau * u * (1.0 - o));
        assert_eq!(soft.carry(u, o), tau * (u - v_th * o));
        let want = [
            (Reset::Paper, paper.carry(u, o)),
            (Reset::Hard, hard.carry(u, o)),
            (Reset::Soft, soft.carry(u, o)),
            (Reset::Signed, soft.carry(u, o)),
            (Reset::Ternary, soft.carry(u, o)),
        ];
        for (reset, want) in want {
            let lif = Lif {
                tau,
                v_th,
                reset,
                ..Lif::default()
            };
            assert_eq!(
                lif.carry(u, o).to_bits(),
                want.to_bits(),
                "{reset:?} at ({u}, {o})"
            );
        }
    }
}

#[test]
fn ternary_neurons_fire_minus_one_below_minus_threshold_whatever_they_fired() {
    let ternary = Lif {
        reset: Reset::Ternary,
        ..Lif::default()
    };
    let signed = Lif {
        reset: Reset::Signed,
        ..Lif::default()
    };
    // (membrane, net count so far): the ternary spike, the signed one.
    for (u, fired, t, s) in [
        (0.8f32, 0.0f32, 1.0f32, 1.0f32),
        (0.5, 0.0, 0.0, 0.0),
        (-0.5, 1.0, 0.0, -1.0),
        (-0.8, 0.0, -1.0, 0.0),
        (-0.8, 2.0, -1.0, -1.0),
    ] {
        assert_eq!(ternary.fire(u, fired), t, "ternary at {u}, {fired}");
        assert_eq!(signed.fire(u, fired), s, "signed at {u}, {fired}");
    }
    // A -1 spike gives V_th back: from -1.0 with x = 0, tau 0.5: 0.5 (-1.0 + 0.75).
    let (u, o) = ternary.step(-1.0, -1.0, 0.0, 0.0);
    assert_eq!((u, o), (-0.125, 0.0));
    assert!(ternary.fires_negative() && signed.fires_negative());
    assert!(!Lif::default().fires_negative());
    // The layer refuses to drop them.
    let s = ConvShape {
        c_in: 1,
        c_out: 1,
        k: 1,
        stride: 1,
        pad: 0,
        h_in: 2,
        w_in: 2,
    };
    let mut layer = SpikingConv::new(SparseConv::new(s, &[1.0]).unwrap(), ternary);
    assert!(layer.step(&[0]).is_err());
}
