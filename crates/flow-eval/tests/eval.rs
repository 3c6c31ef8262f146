//! flow-eval against hand-computed cases, the paper's operation count, and the
//! simulator's exact flow.
#![allow(clippy::unwrap_used)]

use dvs_events::{Event, EventBuffer, FlowField, Polarity};
use flow_eval::energy::{Layer, energy};
use flow_eval::gt::{NoGt, gt_for_window};
use flow_eval::metrics::WindowAccumulator;
use flow_eval::protocol::{EvalConfig, Evaluator};
use ndarray::Array2;

fn field(t0: i64, t1: i64, h: usize, w: usize, u: f32, v: f32) -> FlowField {
    FlowField {
        t0,
        t1,
        u: Array2::from_elem((h, w), u),
        v: Array2::from_elem((h, w), v),
    }
}

#[test]
fn metrics_of_a_hand_computed_window() {
    let mut a = WindowAccumulator::default();
    a.add(0.0, 0.0, 0.0, 0.5); // EE 0.5
    a.add(3.0, 4.0, 0.0, 0.0); // EE 5: > 3 px, > 5 % of |GT| = 0: outlier
    a.add(10.0, 0.0, 12.0, 0.0); // EE 2
    a.add(100.0, 0.0, 0.0, 0.0); // EE 100: outlier
    let m = a.finish().unwrap();
    assert!((m.aee - 107.5 / 4.0).abs() < 1e-12);
    assert_eq!(m.outliers, 0.5);
    assert_eq!((m.acc1, m.acc3, m.acc5), (0.25, 0.5, 0.5));
    // EE 4 on |GT| 100: above 3 px but below 5 % of the magnitude: not an outlier.
    let mut b = WindowAccumulator::default();
    b.add(104.0, 0.0, 100.0, 0.0);
    assert_eq!(b.finish().unwrap().outliers, 0.0);
    assert!(WindowAccumulator::default().finish().is_none());
}

#[test]
fn gt_dt1_scales_one_frame_and_dt4_propagates_through_several() {
    let gt: Vec<FlowField> = (0..6)
        .map(|i| field(i * 50_000, (i + 1) * 50_000, 20, 30, 1.0, -0.5))
        .collect();
    // dt = 1 case: a 20 ms window in frame 1 gets 20/50 of it, even crossing into frame 2.
    let (u, v) = gt_for_window(&gt, 60_000, 80_000).unwrap().unwrap();
    assert!((u[[5, 5]] - 0.4).abs() < 1e-6 && (v[[5, 5]] + 0.2).abs() < 1e-6);
    let (u, _) = gt_for_window(&gt, 90_000, 110_000).unwrap().unwrap();
    assert!((u[[5, 5]] - 0.4).abs() < 1e-6);
    // dt = 4: from 25 ms to 225 ms: 0.5 + 1 + 1 + 1 + 0.5 = 4 intervals of (1, -0.5).
    let (u, v) = gt_for_window(&gt, 25_000, 225_000).unwrap().unwrap();
    assert!(
        (u[[10, 10]] - 4.0).abs() < 1e-5 && (v[[10, 10]] + 2.0).abs() < 1e-5,
        "{} {}",
        u[[10, 10]],
        v[[10, 10]]
    );
    // Points that leave the image are masked: the top rows move out (v < 0).
    assert_eq!(v[[0, 10]], 0.0);
    // Before the first GT timestamp: skipped.
    assert_eq!(
        gt_for_window(&gt, -1, 10_000).unwrap().unwrap_err(),
        NoGt::BeforeFirst
    );
    assert_eq!(
        gt_for_window(&gt, 250_000, 400_000).unwrap().unwrap_err(),
        NoGt::AfterLast
    );
    assert!(gt_for_window(&gt, 10, 10).is_err());
}

#[test]
fn zero_flow_components_are_masked_separately_as_in_ev_flownet() {
    let mut gt: Vec<FlowField> = (0..6)
        .map(|i| field(i * 50_000, (i + 1) * 50_000, 10, 10, 1.0, 0.0))
        .collect();
    gt[2].v[[4, 4]] = 0.0;
    let (u, v) = gt_for_window(&gt, 0, 150_000).unwrap().unwrap();
    // v is zero everywhere, so every y component is masked; x survives.
    assert!(v.iter().all(|&a| a == 0.0));
    assert!((u[[4, 2]] - 3.0).abs() < 1e-6);
}

fn events_everywhere(h: u16, w: u16, t: i64) -> EventBuffer {
    (0..h)
        .flat_map(|y| {
            (0..w).map(move |x| Event {
                t,
                x,
                y,
                polarity: Polarity::On,
            })
        })
        .collect()
}

#[test]
fn protocol_crop_masks_and_skips() {
    let gt: Vec<FlowField> = (1..4)
        .map(|i| field(i * 50_000, (i + 1) * 50_000, 260, 346, 2.0, 0.0))
        .collect();
    let ev = events_everywhere(260, 346, 60_000);
    let pred = field(60_000, 100_000, 260, 346, 0.0, 0.0);
    let mut indoor = Evaluator::new(EvalConfig::mvsec(false, 1));
    let m = indoor.add(&pred, ev.as_slice(), &gt).unwrap().unwrap();
    assert_eq!(m.pixels, 256 * 256);
    assert!((m.aee - 1.6).abs() < 1e-6); // 2 px * 40/50
    let mut outdoor = Evaluator::new(EvalConfig::mvsec(true, 1));
    assert_eq!(
        outdoor
            .add(&pred, ev.as_slice(), &gt)
            .unwrap()
            .unwrap()
            .pixels,
        256 * 190
    );
    // Event mask: only the pixels that saw events.
    let few: EventBuffer = [(50u16, 60u16), (100, 100), (0, 0)]
        .into_iter()
        .map(|(x, y)| Event {
            t: 60_000,
            x,
            y,
            polarity: Polarity::Off,
        })
        .collect();
    assert_eq!(
        indoor
            .add(&pred, few.as_slice(), &gt)
            .unwrap()
            .unwrap()
            .pixels,
        2
    ); // (0, 0) is outside the crop
    // Windows before the first GT timestamp are skipped and counted.
    let early = field(10_000, 40_000, 260, 346, 0.0, 0.0);
    assert!(indoor.add(&early, ev.as_slice(), &gt).unwrap().is_none());
    assert_eq!(indoor.skipped_before_gt, 1);
    assert_eq!(indoor.aggregate().unwrap().windows, 2);
    assert!(
        indoor
            .config
            .describe()
            .contains("rows 2..258 cols 45..301")
    );
}

#[test]
fn operation_count_of_the_worked_example_matches_protocol() {
    // PROTOCOL.md's worked example: 6.99e9 multiply-accumulates per step at 256 x 256.
    let l = |c_in, c_out, k, stride, hw| Layer {
        c_in,
        c_out,
        k_h: k,
        k_w: k,
        stride,
        h_out: hw,
        w_out: hw,
    };
    let layers = [
        l(2, 32, 3, 1, 256),
        l(32, 64, 3, 2, 128),
        l(64, 128, 3, 2, 64),
        l(128, 256, 3, 2, 32),
        l(256, 256, 3, 1, 32),
        l(384, 128, 3, 1, 64),
        l(192, 64, 3, 1, 128),
        l(96, 32, 3, 1, 256),
        l(32, 2, 1, 1, 256),
    ];
    let total: u64 = layers.iter().map(|l| l.macs()).sum();
    assert!((total as f64 / 6.99e9 - 1.0).abs() < 0.005, "{total}");
    // With 0.5 % of every layer's inputs spiking, the SNN needs far fewer operations.
    let spikes: Vec<f64> = layers.iter().map(|l| 0.005 * l.inputs() as f64).collect();
    let e = energy(&layers, &spikes);
    assert!((e.spike_activity - 0.005).abs() < 1e-12);
    assert!(e.snn_ops < 0.01 * e.cnn_ops);
    assert!((e.benefit - e.cnn_energy_pj / e.snn_energy_pj).abs() < 1e-9 && e.reduction > 0.99);
    assert_eq!(e.cnn_energy_pj, total as f64 * 4.6);
}

#[test]
fn dt4_gt_from_consecutive_frames_matches_the_simulators_direct_flow() {
    // Two independent computations of the flow over four frames: EV-FlowNet's propagation
    // through the simulator's dt = 1 frames, and the simulator's exact flow t0 -> t4.
    let scene = dvs_sim::presets::preset("indoor-flying", 128, 96, 5).unwrap();
    let mut cfg = dvs_sim::SensorConfig::ideal();
    cfg.frame_rate_hz = 30.0;
    let sim = dvs_sim::Simulation::run(scene, &cfg, 0.4).unwrap();
    let dt1 = sim.frame_flows(1);
    let (t0, t4) = (sim.frames[2].t, sim.frames[6].t);
    let (u, v) = gt_for_window(&dt1, t0, t4).unwrap().unwrap();
    let direct = sim.renderer.flow(t0 as f64 * 1e-6, t4 as f64 * 1e-6);
    let (mut err, mut n) = (0f64, 0usize);
    for ((a, b), (c, d)) in u
        .iter()
        .zip(v.iter())
        .zip(direct.u.iter().zip(direct.v.iter()))
    {
        if c.is_finite() && a.is_finite() && b.is_finite() && (*a != 0.0 || *b != 0.0) {
            err += ((a - c) as f64).hypot((b - d) as f64);
            n += 1;
        }
    }
    let aee = err / n as f64;
    let mag = direct
        .u
        .iter()
        .zip(direct.v.iter())
        .filter(|(a, _)| a.is_finite())
        .map(|(a, b)| (a * a + b * b).sqrt() as f64)
        .sum::<f64>()
        / n as f64;
    assert!(n > 5000 && mag > 3.0, "n {n}, mean |flow| {mag}");
    eprintln!("propagated vs direct: AEE {aee:.3} px over {n} px, mean |flow| {mag:.2} px");
    assert!(
        aee < 0.8,
        "propagated vs direct AEE {aee} px (mean |flow| {mag} px)"
    );
}

#[test]
fn colour_pictures() {
    let u = ndarray::arr2(&[[0.0f32, 1.0, f32::NAN]]);
    let v = ndarray::arr2(&[[0.0f32, 0.0, 0.0]]);
    let rgb = flow_eval::colour::flow_to_rgb(&u, &v, 1.0);
    assert_eq!(&rgb[0..3], &[255, 255, 255]);
    assert_eq!(&rgb[6..9], &[0, 0, 0]);
    assert!(
        rgb[3] > 200 && rgb[4] < 60,
        "rightward flow is red: {:?}",
        &rgb[3..6]
    );
    let g = flow_eval::colour::error_to_gray(&ndarray::arr2(&[[0.0f32, 5.0, 10.0]]), 10.0);
    assert_eq!(g.as_slice().unwrap(), &[0, 128, 255]);
}
