//! FWL and RSAT rank flows on simulated events with exact ground truth: the exact flow
//! above zero flow, and above wrong flows.
#![allow(clippy::unwrap_used)]

use dvs_events::FlowField;
use flow_eval::warp::{WarpQuality, warp_quality};
use ndarray::Array2;

fn quality(f: &FlowField, sim: &dvs_sim::Simulation) -> WarpQuality {
    let ev = sim.events.time_range(f.t0, f.t1 + 1);
    warp_quality(f, ev).unwrap().expect("events in the window")
}

fn mapped(f: &FlowField, g: impl Fn(f32, f32) -> (f32, f32)) -> FlowField {
    let mut out = f.clone();
    for ((u, v), (a, b)) in out
        .u
        .iter_mut()
        .zip(out.v.iter_mut())
        .zip(f.u.iter().zip(f.v.iter()))
    {
        (*u, *v) = g(*a, *b);
    }
    out
}

/// On a room and a street (dt = 4 frames: flows of several pixels), over the presets' first 0.36 s, where
/// the camera's velocity is constant (a warp along straight lines is what the metrics
/// assume; where the velocity changes inside a window, or the flow is below a pixel, the
/// exact flow scores about 1): the exact flow scores FWL above zero flow's 1 and RSAT below
/// it, and beats the reversed, the turned, and the halved or 1.5 x flow on both.
#[test]
fn exact_flow_warps_sharper_than_zero_and_wrong_flows() {
    for (preset, gap) in [("room-flying", 4), ("street-driving", 4)] {
        let sim = dvs_sim::Simulation::preset(preset, 128, 96, 31, 0.36, |_| {}).unwrap();
        let gts = sim.frame_flows(gap);
        assert!(gts.len() >= 4, "{preset}: {} windows", gts.len());
        for gt in &gts {
            let exact = quality(gt, &sim);
            let keep_holes = |a: f32, b: f32| {
                if a.is_finite() && b.is_finite() {
                    (0.0, 0.0)
                } else {
                    (a, b)
                }
            };
            let zero = quality(&mapped(gt, keep_holes), &sim);
            assert!((zero.fwl - 1.0).abs() < 1e-12 && (zero.rsat - 1.0).abs() < 1e-12);
            assert!(exact.fwl > 1.05, "{preset}: exact flow {exact:?}");
            assert!(exact.rsat < 0.95, "{preset}: exact flow {exact:?}");
            let wrong = [
                mapped(gt, |a, b| (-a, -b)),
                mapped(gt, |a, b| (-b, a)),
                mapped(gt, |a, b| (0.5 * a, 0.5 * b)),
                mapped(gt, |a, b| (1.5 * a, 1.5 * b)),
            ];
            for (k, f) in wrong.iter().enumerate() {
                let q = quality(f, &sim);
                assert!(
                    exact.fwl > q.fwl,
                    "{preset}, wrong flow {k}: {exact:?} against {q:?}"
                );
                assert!(
                    exact.rsat < q.rsat,
                    "{preset}, wrong flow {k}: {exact:?} against {q:?}"
                );
            }
        }
    }
}

#[test]
fn windows_without_events_or_with_bad_shapes() {
    let f = FlowField {
        t0: 0,
        t1: 1000,
        u: Array2::zeros((4, 5)),
        v: Array2::zeros((4, 5)),
    };
    let empty = dvs_events::EventBuffer::new();
    assert_eq!(warp_quality(&f, empty.as_slice()).unwrap(), None);
    let bad = FlowField {
        v: Array2::zeros((5, 4)),
        ..f.clone()
    };
    assert!(warp_quality(&bad, empty.as_slice()).is_err());
    let backwards = FlowField { t1: 0, ..f };
    let msg = warp_quality(&backwards, empty.as_slice())
        .unwrap_err()
        .to_string();
    assert!(msg.contains("empty"), "{msg}");
}
