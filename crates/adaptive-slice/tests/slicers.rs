//! Slicers: tiling (no event lost or counted twice) under any chunking, defined behaviour
//! on degenerate streams, and the adaptive slicer's response to speed.
#![allow(clippy::unwrap_used)]

use adaptive_slice::*;
use dvs_events::{Event, EventBuffer, Polarity, Resolution};
use proptest::prelude::*;

const RES: Resolution = Resolution::new(40, 30);

fn all(res: Resolution) -> Vec<Box<dyn Slicer>> {
    vec![
        Box::new(AtTimes::new((0..40).map(|k| 500 + k * k * 300).collect()).unwrap()),
        Box::new(ConstantTime::new(3000).unwrap()),
        Box::new(ConstantCount::new(37).unwrap()),
        Box::new(AreaEventNumber::new(res, 8, 20).unwrap()),
        Box::new(
            Atsltd::new(
                res,
                AtsltdConfig {
                    samples: 3,
                    ..Default::default()
                },
            )
            .unwrap(),
        ),
        Box::new(
            Adaptive::new(
                res,
                AdaptiveConfig {
                    samples: 3,
                    ..Default::default()
                },
            )
            .unwrap(),
        ),
        Box::new(Motion::new(res, MotionConfig::default()).unwrap()),
    ]
}

fn check_tiling(slices: &[Slice], n: usize) {
    let mut next = 0;
    for s in slices {
        assert_eq!(s.start, next, "gap or overlap at {s:?}");
        assert!(s.end > s.start, "empty slice {s:?}");
        assert!(s.t1 > s.t0, "no duration {s:?}");
        next = s.end;
    }
    assert_eq!(next, n);
}

fn stream() -> impl Strategy<Value = EventBuffer> {
    proptest::collection::vec(
        (0i64..3000, 0u16..40, 0u16..30, any::<bool>(), 0u8..40),
        0..800,
    )
    .prop_map(|v| {
        let mut t = 0i64;
        v.into_iter()
            .map(|(dt, x, y, on, gap)| {
                t += if gap == 0 { 2_000_000 } else { dt % 400 };
                Event {
                    t,
                    x,
                    y,
                    polarity: Polarity::from_bool(on),
                }
            })
            .collect()
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]
    #[test]
    fn every_slicer_tiles_the_stream_whatever_the_chunks(ev in stream(), chunk in 1usize..200) {
        for mut s in all(RES) {
            let mut out = Vec::new();
            let mut i = 0;
            while i < ev.len() {
                let j = (i + chunk).min(ev.len());
                s.push(ev.get_range(i..j).unwrap(), &mut out).unwrap();
                i = j;
            }
            s.flush(&mut out).unwrap();
            check_tiling(&out, ev.len());
            // Time ranges hold their events and do not overlap.
            for w in out.windows(2) {
                prop_assert!(w[0].t1 <= w[1].t0 || w[0].t1 <= ev.timestamps()[w[1].start] + 1, "{} {:?}", s.name(), w);
            }
            for sl in &out {
                let ts = &ev.timestamps()[sl.start..sl.end];
                prop_assert!(ts[0] >= sl.t0 && *ts.last().unwrap() < sl.t1, "{} {:?} {:?}", s.name(), sl, (ts[0], ts.last()));
            }
            // Chunking does not change the result.
            let mut whole = all(RES).into_iter().find(|x| x.name() == s.name()).unwrap();
            prop_assert_eq!(slice_all(whole.as_mut(), ev.as_slice()).unwrap(), out);
        }
    }
}

fn ev(t: i64, x: u16, y: u16) -> Event {
    Event {
        t,
        x,
        y,
        polarity: Polarity::On,
    }
}

#[test]
fn degenerate_streams_have_defined_results() {
    for mut s in all(RES) {
        let name = s.name();
        // Empty.
        assert!(
            slice_all(s.as_mut(), EventBuffer::new().as_slice())
                .unwrap()
                .is_empty(),
            "{name}"
        );
    }
    for mut s in all(RES) {
        // A single event: one slice.
        let b: EventBuffer = [ev(5, 1, 1)].into_iter().collect();
        let out = slice_all(s.as_mut(), b.as_slice()).unwrap();
        assert_eq!(out.len(), 1, "{}", s.name());
        check_tiling(&out, 1);
    }
    for mut s in all(RES) {
        // All events at one timestamp.
        let b: EventBuffer = (0..500)
            .map(|i| ev(1000, (i % 40) as u16, (i % 30) as u16))
            .collect();
        let out = slice_all(s.as_mut(), b.as_slice()).unwrap();
        check_tiling(&out, 500);
    }
    for mut s in all(RES) {
        // A gap of seconds: bounded work, slices tile, none spans the gap but the fixed-length ones.
        let mut b: EventBuffer = (0..200).map(|i| ev(i * 100, (i % 40) as u16, 3)).collect();
        for i in 0..200 {
            b.push(ev(30_000_000 + i * 100, (i % 40) as u16, 5));
        }
        let out = slice_all(s.as_mut(), b.as_slice()).unwrap();
        check_tiling(&out, 400);
        if !matches!(
            s.name(),
            "constant-count" | "area-event-number" | "at-times"
        ) {
            assert!(
                out.iter().all(|sl| sl.duration_us() < 1_000_000),
                "{} {:?}",
                s.name(),
                out
            );
        }
    }
    for mut s in all(RES) {
        // Out of order: an error naming the event.
        let b: EventBuffer = [ev(5, 1, 1), ev(9, 1, 1), ev(7, 1, 1)]
            .into_iter()
            .collect();
        let e = slice_all(s.as_mut(), b.as_slice()).unwrap_err();
        assert!(
            matches!(
                e,
                Error::Unordered {
                    index: 2,
                    prev: 9,
                    t: 7
                }
            ),
            "{} {e}",
            s.name()
        );
    }
    // A timestamp beyond 2^60 us (i64::MAX, or a saturated conversion) is an error naming
    // the event, where it made the slicers' time steps wrap and loop forever.
    for t in [i64::MAX, i64::MIN, dvs_events::MAX_TIME_US + 1] {
        for mut s in all(RES) {
            let b: EventBuffer = [ev(5, 1, 1), ev(t, 1, 1)].into_iter().collect();
            let e = slice_all(s.as_mut(), b.as_slice()).unwrap_err();
            assert!(
                matches!(e, Error::TimeOutOfRange { index: 1, .. }),
                "{} {e}",
                s.name()
            );
        }
    }
    for mut s in all(RES) {
        // The range's two ends, one after the other: slices tile, each ends after it starts.
        let m = dvs_events::MAX_TIME_US;
        let b: EventBuffer = [ev(-m, 1, 1), ev(-m + 7, 2, 1), ev(m, 3, 1)]
            .into_iter()
            .collect();
        let out = slice_all(s.as_mut(), b.as_slice()).unwrap();
        check_tiling(&out, 3);
        assert!(out.iter().all(|sl| sl.t1 >= sl.t0), "{} {out:?}", s.name());
    }
    assert!(ConstantTime::new(0).is_err() && ConstantCount::new(0).is_err());
    assert!(ConstantTime::new(i64::MAX).is_err());
    assert!(AreaEventNumber::new(RES, 0, 5).is_err());
    assert!(Adaptive::new(Resolution::new(4, 4), AdaptiveConfig::default()).is_err());
    for bad in [
        MotionConfig {
            displacement_px: 0.0,
            ..Default::default()
        },
        MotionConfig {
            min_fit: 9,
            ..Default::default()
        },
        MotionConfig {
            window_factor: Some(f64::NAN),
            ..Default::default()
        },
        MotionConfig {
            fits: 0,
            ..Default::default()
        },
        MotionConfig {
            min_slice_us: 200_000,
            ..Default::default()
        },
    ] {
        assert!(Motion::new(RES, bad).is_err());
    }
    let b: EventBuffer = [ev(5, 45, 1)].into_iter().collect();
    let mut a = Adaptive::new(RES, AdaptiveConfig::default()).unwrap();
    assert!(matches!(
        slice_all(&mut a, b.as_slice()),
        Err(Error::OutOfBounds { x: 45, .. })
    ));
}

#[test]
fn baselines_cut_where_they_say() {
    let b: EventBuffer = (0..100).map(|i| ev(i * 250, 0, 0)).collect(); // 25 ms
    let out = slice_all(&mut ConstantTime::new(5000).unwrap(), b.as_slice()).unwrap();
    assert_eq!(out.len(), 5);
    assert!(out.iter().all(|s| s.len() == 20 && s.duration_us() == 5000));
    let out = slice_all(&mut ConstantCount::new(30).unwrap(), b.as_slice()).unwrap();
    assert_eq!(
        out.iter().map(|s| s.len()).collect::<Vec<_>>(),
        vec![30, 30, 30, 10]
    );
    // All events in one 8 x 8 area: a slice every k = 20 events.
    let out = slice_all(&mut AreaEventNumber::new(RES, 8, 20).unwrap(), b.as_slice()).unwrap();
    assert_eq!(out.len(), 5);
    // Frame times 2, 7, 8, 12 ms: events before the first and after the last get slices
    // of their own.
    let out = slice_all(
        &mut AtTimes::new(vec![2000, 7000, 8000, 12_000]).unwrap(),
        b.as_slice(),
    )
    .unwrap();
    let cuts: Vec<_> = out.iter().map(|s| (s.start, s.end, s.t0, s.t1)).collect();
    assert_eq!(
        cuts,
        vec![
            (0, 8, 0, 2000),
            (8, 28, 2000, 7000),
            (28, 32, 7000, 8000),
            (32, 48, 8000, 12_000),
            (48, 100, 12_000, 24_751),
        ]
    );
    // An interval without events gives no slice; boundaries must increase.
    let sparse: EventBuffer = [ev(100, 0, 0), ev(9000, 0, 0)].into_iter().collect();
    let out = slice_all(
        &mut AtTimes::new(vec![0, 3000, 6000]).unwrap(),
        sparse.as_slice(),
    )
    .unwrap();
    assert_eq!(
        out.iter().map(|s| (s.t0, s.t1)).collect::<Vec<_>>(),
        vec![(0, 3000), (6000, 9001)]
    );
    assert!(AtTimes::new(vec![0, 3000, 3000]).is_err());
}

#[test]
fn reference_frame_keeps_thin_edges_and_drops_isolated_noise() {
    // A bar edge moving 100 px/s: over 30 ms its events cover a band about 3 px wide;
    // past-event removal keeps about the latest pixel of it.
    let res = Resolution::new(96, 64);
    let ev = dvs_events::synthetic::moving_bars(res, 300_000, 0.0, 40_000, 9).events;
    let mut a = Adaptive::new(res, AdaptiveConfig::default()).unwrap();
    let mut out = Vec::new();
    a.push(ev.time_range(0, 200_000), &mut out).unwrap();
    let window = ev.time_range(200_000 - 30_000, 200_000);
    let mut px: Vec<(u16, u16)> = window.iter().map(|e| (e.x, e.y)).collect();
    px.sort_unstable();
    px.dedup();
    let kept = a.reference_pixels();
    assert!(kept > 0, "empty reference");
    assert!(
        (kept as f64) < 0.7 * px.len() as f64,
        "reference {kept} px vs {} accumulated",
        px.len()
    );
    // Isolated random events (no 8 active neighbours) never enter the reference.
    let noise: EventBuffer = (0..2000u64)
        .map(|i| {
            let h = i.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 20;
            ev_xy(i as i64 * 50, (h % 96) as u16, ((h >> 8) % 64) as u16)
        })
        .collect();
    let mut b = Adaptive::new(res, AdaptiveConfig::default()).unwrap();
    b.push(noise.as_slice(), &mut out).unwrap();
    assert!(
        b.reference_pixels() < 5,
        "{} noise pixels kept",
        b.reference_pixels()
    );
}

fn ev_xy(t: i64, x: u16, y: u16) -> Event {
    Event {
        t,
        x,
        y,
        polarity: Polarity::Off,
    }
}

#[test]
fn student_t_critical_values_follow_the_t_table_and_slicing_still_tiles() {
    // Two-sided 95 %: t(3) = 3.182, t(9) = 2.262, t(120) = 1.980 (tables); the paper's 1.984
    // is t at about 100 degrees of freedom.
    let t = ZValue::StudentT { confidence: 0.95 };
    for (n, want) in [(4usize, 3.182), (10, 2.262), (121, 1.980)] {
        assert!(
            (t.value(n) - want).abs() < 2e-3,
            "n = {n}: {} vs {want}",
            t.value(n)
        );
    }
    assert_eq!(ZValue::Fixed(1.984).value(4), 1.984);
    // With few samples the t interval is wider than the paper's fixed one.
    assert!(t.value(4) > ZValue::Fixed(1.984).value(4));
    let res = Resolution::new(64, 48);
    let ev = dvs_events::synthetic::moving_bars(res, 300_000, 0.5, 40_000, 2).events;
    for z in [ZValue::Fixed(1.984), t] {
        let mut a = Adaptive::new(
            res,
            AdaptiveConfig {
                z,
                samples: 4,
                ..Default::default()
            },
        )
        .unwrap();
        let out = slice_all(&mut a, ev.as_slice()).unwrap();
        check_tiling(&out, ev.len());
        let (lo, hi) = a.interval().unwrap();
        assert!(hi > lo, "interval [{lo}, {hi}] is empty");
    }
}

/// An edge sweeping the sensor column by column, `us_per_px[k]` apart for column `k + 1`,
/// after one event at every pixel at t < 1 ms (so no neighbour is missing, eq. 7), the
/// sweep starting at 200 ms. Returns the events and each column's time.
fn sweep(us_per_px: &[i64]) -> (EventBuffer, Vec<i64>) {
    let mut events: Vec<Event> = (0..RES.pixels())
        .map(|p| ev(p as i64, (p % 40) as u16, (p / 40) as u16))
        .collect();
    let mut t = 200_000;
    let mut times = Vec::new();
    for (k, dt) in us_per_px.iter().enumerate() {
        t += dt;
        times.push(t);
        for y in 0..RES.height {
            events.push(ev(t, k as u16 + 1, y));
        }
    }
    (events.into_iter().collect(), times)
}

#[test]
fn motion_slices_last_as_long_as_the_edge_takes_to_move_the_displacement() {
    // 10 ms per pixel over columns 1-18, then 2.5 ms (four times as fast) over 19-38.
    let speeds: Vec<i64> = (0..38)
        .map(|k| if k < 18 { 10_000 } else { 2_500 })
        .collect();
    let (b, times) = sweep(&speeds);
    for (px, slow_ms) in [(1.0, 10.0), (2.0, 20.0)] {
        let cfg = MotionConfig {
            displacement_px: px,
            fits: 60,
            ..Default::default()
        };
        let mut motion = Motion::new(RES, cfg).unwrap();
        let out = slice_all(&mut motion, b.as_slice()).unwrap();
        check_tiling(&out, b.len());
        // The length it ends on: the fast phase's displacement.
        let last = motion.slice_us() as f64 / 1000.0;
        assert!(
            (last - slow_ms / 4.0).abs() < 0.2 * slow_ms / 4.0,
            "{px} px: ends at {last} ms"
        );
        let mean = |lo: i64, hi: i64| {
            let d: Vec<f64> = out
                .iter()
                .filter(|s| s.t0 >= lo && s.t1 <= hi)
                .map(|s| s.duration_us() as f64 / 1000.0)
                .collect();
            assert!(d.len() >= 3, "{px} px: {out:?}");
            d.iter().sum::<f64>() / d.len() as f64
        };
        // Each phase once the 60 latest fits (about two columns) hold only its speed.
        let slow = mean(times[4], times[17]);
        let fast = mean(times[24], times[37]);
        assert!(
            (slow - slow_ms).abs() < 0.2 * slow_ms,
            "{px} px: slow slices {slow} ms, expected {slow_ms}"
        );
        assert!(
            (fast / slow - 0.25).abs() < 0.08,
            "{px} px: fast {fast} ms over slow {slow} ms"
        );
    }
}

#[test]
fn adaptation_reads_the_rank_correlation_and_the_phase_ratio() {
    // Durations halve as speed doubles: a perfect negative rank correlation; the slices at
    // 4x the slowest quartile's bound last a quarter as long.
    let pairs: Vec<(f64, f64)> = (0..16)
        .map(|k| {
            let speed = 2f64.powi(k / 4);
            (8.0 / speed, speed)
        })
        .collect();
    let a = quality::adaptation(&pairs).unwrap();
    assert!((a.spearman + 1.0).abs() < 1e-12, "{a:?}");
    assert!((a.fast_over_slow.unwrap() - 0.1875).abs() < 1e-12, "{a:?}");
    assert!(quality::adaptation(&pairs[..2]).is_none());
    assert!(quality::spearman(&[1.0, 1.0, 1.0], &[1.0, 2.0, 3.0]).is_none());
    let r = quality::spearman(&[1.0, 2.0, 3.0, 4.0], &[10.0, 20.0, 40.0, 30.0]).unwrap();
    assert!((r - 0.8).abs() < 1e-12, "{r}");
}

#[test]
fn mean_speed_averages_the_flow_at_the_slice_pixels_once_each() {
    // Flow (3, 4) px over a 10 ms slice: 500 px/s; a NaN pixel and repeats count nothing.
    let (h, w) = (RES.height as usize, RES.width as usize);
    let mut u = ndarray::Array2::from_elem((h, w), 3.0f32);
    let v = ndarray::Array2::from_elem((h, w), 4.0f32);
    u[[2, 2]] = f32::NAN;
    u[[1, 1]] = 0.0; // (0, 4) here: 400 px/s
    let flow = dvs_events::FlowField {
        t0: 0,
        t1: 10_000,
        u,
        v,
    };
    let b: EventBuffer = [
        ev(0, 5, 5),
        ev(1, 5, 5),
        ev(2, 2, 2),
        ev(3, 1, 1),
        ev(4, 7, 3),
    ]
    .into_iter()
    .collect();
    let s = Slice {
        start: 0,
        end: 5,
        t0: 0,
        t1: 10_000,
    };
    let speed = quality::mean_speed(&b, RES, &s, &flow).unwrap();
    assert!((speed - 1400.0 / 3.0).abs() < 1e-9, "{speed}");
    let only_nan = Slice {
        start: 2,
        end: 3,
        ..s
    };
    assert!(quality::mean_speed(&b, RES, &only_nan, &flow).is_none());
}

#[test]
fn spread_in_time_takes_each_phase_by_its_duration() {
    // Ten 1-ms slices, then one of 90 ms: 10 of 100 evenly spread times fall in the short
    // ones, each short slice once, and the other 90 in the long slice, taken once.
    let mut slices: Vec<Slice> = (0..10)
        .map(|k| Slice {
            start: k,
            end: k + 1,
            t0: k as i64 * 1000,
            t1: (k as i64 + 1) * 1000,
        })
        .collect();
    slices.push(Slice {
        start: 10,
        end: 11,
        t0: 10_000,
        t1: 100_000,
    });
    let chosen = quality::spread_in_time(&slices, 100);
    assert_eq!(chosen.len(), 11);
    // Times 10, 30, 50, 70, 90 ms: all in the long slice.
    let few = quality::spread_in_time(&slices, 5);
    assert_eq!(few.len(), 1);
    assert_eq!(few[0].t0, 10_000);
    assert!(quality::spread_in_time(&[], 5).is_empty());
}
