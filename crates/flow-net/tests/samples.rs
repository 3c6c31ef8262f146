//! Samples from recordings: slices inside frame windows, pixel dropout, the ground
//! truth against the frames, and a sample's flow alone and in a batch.
#![allow(clippy::unwrap_used)]

use dvs_events::Resolution;
use flow_net::data::{DataConfig, Sequence, Slicing, View};
use flow_net::eval::protocol_for;
use flow_net::train::Trainer;
use flow_net::{FlowNet, Kind};

mod common;
use common::*;

#[test]
fn sequences_cut_slices_inside_frame_windows() {
    let rec = recording(11, 0.3);
    let seq = Sequence::from_recording("t", &rec, DataConfig::default()).unwrap();
    assert_eq!((seq.height, seq.width), (40, 48));
    assert_eq!(seq.samples.len(), rec.frames.len() - 1);
    assert_eq!(seq.gt.len(), rec.flow.len());
    let mut n = 0;
    for s in &seq.samples {
        for c in &s.slices {
            assert!(c.t0 >= s.t0 && c.t1 <= s.t1 && c.t1 > c.t0);
            assert!(c.steps <= 40 && c.steps as i64 >= (c.t1 - c.t0) / 1000);
            assert!(
                c.active
                    .iter()
                    .all(|&a| (a as usize) < c.steps * 2 * 40 * 48)
            );
            assert!(c.active.windows(2).all(|w| w[0] < w[1]));
            n += c.active.len();
        }
    }
    assert!(n > 0);
    let per_frame = Sequence::from_recording(
        "t",
        &rec,
        DataConfig {
            slicing: Slicing::PerFrame,
            ..DataConfig::default()
        },
    )
    .unwrap();
    assert!(per_frame.samples.iter().all(|s| s.slices.len() <= 1));
    assert!(seq.slice_stats().0 >= per_frame.slice_stats().0);
    // Over two frame intervals per sample, per-frame slicing cuts at the middle frame.
    let two = Sequence::from_recording(
        "t",
        &rec,
        DataConfig {
            slicing: Slicing::PerFrame,
            dt_frames: 2,
            ..DataConfig::default()
        },
    )
    .unwrap();
    for s in two.samples.iter().filter(|s| s.slices.len() == 2) {
        let mid = rec.frames[s.frame + 1].t;
        assert_eq!(
            (
                s.slices[0].t0,
                s.slices[0].t1,
                s.slices[1].t0,
                s.slices[1].t1
            ),
            (s.t0, mid, mid, s.t1)
        );
    }
    assert!(two.samples.iter().any(|s| s.slices.len() == 2));
    // With a lookback of one interval, each slice begins an interval early, ends at its
    // frame and holds the earlier events too; the window's events stay the interval's.
    let lookback = |max_steps| {
        Sequence::from_recording(
            "t",
            &rec,
            DataConfig {
                slicing: Slicing::PerFrame,
                lookback_frames: 1,
                max_steps,
                ..DataConfig::default()
            },
        )
    };
    let back = lookback(200).unwrap();
    let mut longer = 0;
    for (b, p) in back.samples.iter().zip(&per_frame.samples) {
        assert_eq!(
            (b.t0, b.t1, b.events.clone()),
            (p.t0, p.t1, p.events.clone())
        );
        let (Some(bs), Some(ps)) = (b.slices.first(), p.slices.first()) else {
            continue;
        };
        assert_eq!((bs.t0, bs.t1), (2 * p.t0 - p.t1, p.t1));
        assert!(bs.steps > ps.steps);
        longer += usize::from(bs.active.len() > ps.active.len());
    }
    assert!(longer > 0, "the earlier events are in");
    // Where the lookback would outgrow `max_steps`, it is shortened to fit.
    let short = lookback(40).unwrap();
    for (b, p) in short.samples.iter().zip(&per_frame.samples) {
        if let (Some(bs), Some(_)) = (b.slices.first(), p.slices.first()) {
            let want = (2 * p.t0 - p.t1).max(p.t1 - 40_000).min(p.t0);
            assert_eq!((bs.t0, bs.t1), (want, p.t1));
            assert_eq!(b.slices.len(), 1, "one network input per interval");
        }
    }
    assert!(
        short
            .samples
            .iter()
            .any(|s| s.slices.first().is_some_and(|c| c.t0 > 2 * s.t0 - s.t1))
    );
    // A stream slicer's slices get the lookback too: each begins one of its own lengths
    // early, as streaming inference begins it.
    let timed = |lookback_frames| {
        Sequence::from_recording(
            "t",
            &rec,
            DataConfig {
                slicing: Slicing::ConstantTime { dt_us: 7_000 },
                lookback_frames,
                max_steps: 200,
                ..DataConfig::default()
            },
        )
        .unwrap()
    };
    let (plain, early) = (timed(0), timed(1));
    let mut pieces = 0;
    for (e, p) in early.samples.iter().zip(&plain.samples) {
        assert_eq!(e.slices.len(), p.slices.len());
        for (es, ps) in e.slices.iter().zip(&p.slices) {
            assert_eq!((es.t0, es.t1), (2 * ps.t0 - ps.t1, ps.t1));
            pieces += usize::from(ps.t1 - ps.t0 < 7_000);
        }
    }
    assert!(
        pieces > 0,
        "slices cut at frame times look back their own length"
    );
    // A view's events: the window's, mapped like the spikes, times scaled to [0, 1].
    let s = &per_frame.samples[3];
    let flipped = View {
        flip_x: true,
        ..View::full(&per_frame)
    };
    let ev = flipped.events(&per_frame, s, 5);
    assert_eq!(ev.len(), s.events.len());
    let first = per_frame.events.as_slice().get(s.events.start).unwrap();
    assert_eq!(
        (ev[0].n, ev[0].x, ev[0].y, ev[0].positive),
        (5, 47 - first.x, first.y, first.polarity.is_on())
    );
    assert!(ev.iter().all(|e| (0.0..=1.0).contains(&e.t)));
    assert!(ev.windows(2).all(|w| w[0].t <= w[1].t) && ev.last().unwrap().t > 0.5);
    // A crop outside the sensor is refused.
    let bad = DataConfig {
        crop: Some(flow_net::data::Crop {
            r0: 0,
            r1: 48,
            c0: 0,
            c1: 48,
        }),
        ..DataConfig::default()
    };
    assert!(Sequence::from_recording("t", &rec, bad).is_err());
    // A frame of another size than the sensor is refused, naming it.
    let mut odd = rec.clone();
    odd.frames[2].image = ndarray::Array2::zeros((10, 10));
    let e = Sequence::from_recording("t", &odd, DataConfig::default()).unwrap_err();
    assert!(e.to_string().contains("frame 2"), "{e}");
    // A flipped view maps spikes and frames consistently.
    let s = seq.samples.iter().find(|s| !s.slices.is_empty()).unwrap();
    let v = View {
        flip_x: true,
        ..View::full(&seq)
    };
    let sp = v.spikes(&s.slices[0], 40, 48, 0);
    assert_eq!(sp.len(), s.slices[0].active.len());
    let f = v.frame(&s.i0, 48);
    assert_eq!(f[0], s.i0[47]);
    // A transposed view of a square crop: frame pixel (y, x) comes from (x, y), and so do
    // the spikes; with flip_x as well it is a 90° rotation.
    let sq = View {
        h: 40,
        w: 40,
        transpose: true,
        ..View::full(&seq)
    };
    let (fs, plane) = (sq.frame(&s.i0, 48), 40 * 40);
    for (y, x) in [(0, 5), (7, 31), (39, 0)] {
        assert_eq!(fs[y * 40 + x], s.i0[x * 48 + y]);
    }
    let inside: Vec<u32> = s.slices[0]
        .active
        .iter()
        .copied()
        .filter(|&a| (a as usize % (40 * 48)) % 48 < 40)
        .collect();
    let mut want: Vec<u32> = inside
        .iter()
        .map(|&a| {
            let (tc, p) = (a as usize / (40 * 48), a as usize % (40 * 48));
            (tc * plane + (p % 48) * 40 + p / 48) as u32
        })
        .collect();
    let mut got = sq.spikes(&s.slices[0], 40, 48, 0);
    want.sort_unstable();
    got.sort_unstable();
    assert_eq!(got, want);
    let rot = View { flip_x: true, ..sq };
    let fr = rot.frame(&s.i0, 48);
    assert_eq!(fr[3 * 40 + 10], s.i0[10 * 48 + (39 - 3)]);
    assert_eq!(Resolution::new(48, 40), rec.resolution);
}

#[test]
fn pixel_dropout_drops_whole_pixels_at_its_rate_and_a_bad_rate_is_refused() {
    let rec = recording(12, 0.5);
    let seq = Sequence::from_recording("t", &rec, DataConfig::default()).unwrap();
    let plane = seq.height * seq.width;
    let full = View::full(&seq);
    let with = |rate: f32, seed: u64| View {
        drop: Some(flow_net::data::PixelDrop { seed, rate }),
        ..full
    };
    // Pixels with events over the sequence, and the cells each view keeps.
    let (mut fired, mut kept_a, mut kept_b) = (
        std::collections::BTreeSet::new(),
        std::collections::BTreeSet::new(),
        std::collections::BTreeSet::new(),
    );
    for s in &seq.samples {
        for c in &s.slices {
            let all = full.spikes(c, seq.height, seq.width, 0);
            assert_eq!(with(0.0, 3).spikes(c, seq.height, seq.width, 0), all);
            let a = with(0.5, 3).spikes(c, seq.height, seq.width, 0);
            // What is kept is a part of the cells, in their order.
            let want: Vec<u32> = all.iter().copied().filter(|x| a.contains(x)).collect();
            assert_eq!(a, want);
            fired.extend(all.iter().map(|&x| x as usize % plane));
            kept_a.extend(a.iter().map(|&x| x as usize % plane));
            kept_b.extend(
                with(0.5, 4)
                    .spikes(c, seq.height, seq.width, 0)
                    .iter()
                    .map(|&x| x as usize % plane),
            );
        }
    }
    // A pixel is kept in every slice or in none: no kept pixel lost a cell elsewhere.
    for s in &seq.samples {
        for c in &s.slices {
            let a = with(0.5, 3).spikes(c, seq.height, seq.width, 0);
            for x in full.spikes(c, seq.height, seq.width, 0) {
                assert_eq!(a.contains(&x), kept_a.contains(&(x as usize % plane)));
            }
        }
    }
    let share = kept_a.len() as f64 / fired.len() as f64;
    eprintln!(
        "{} pixels fired, {} kept at rate 0.5",
        fired.len(),
        kept_a.len()
    );
    assert!(
        fired.len() > 500 && (0.45..0.55).contains(&share),
        "kept {share}"
    );
    assert_ne!(kept_a, kept_b, "another seed drops other pixels");
    let mut cfg = train_config();
    cfg.event_dropout = 1.0;
    let e = Trainer::new(cfg).unwrap_err();
    assert!(e.to_string().contains("event_dropout"), "{e}");
}

#[test]
fn ground_truth_flow_explains_the_simulated_frames() {
    // The self-supervised signal and the GT agree on conventions: warping the second
    // frame by the GT flow brings it closer to the first than zero flow does.
    let rec = recording(14, 0.4);
    let seq = Sequence::from_recording("t", &rec, DataConfig::default()).unwrap();
    let (h, w) = (seq.height, seq.width);
    let (mut gt_err, mut zero_err) = (0.0, 0.0);
    for s in &seq.samples {
        let Ok((u, v)) = flow_eval::gt::gt_for_window(&seq.gt, s.t0, s.t1).unwrap() else {
            continue;
        };
        let mut f: Vec<f32> = u.iter().chain(v.iter()).copied().collect();
        f.iter_mut()
            .filter(|x| !x.is_finite())
            .for_each(|x| *x = 0.0);
        let (p, z) = flow_net::eval::photometric_errors(&s.i0, &s.i1, &f, h, w).unwrap();
        gt_err += p;
        zero_err += z;
    }
    eprintln!("photometric error: GT flow {gt_err:.4}, zero flow {zero_err:.4}");
    assert!(gt_err < 0.8 * zero_err, "GT {gt_err} vs zero {zero_err}");
}

#[test]
fn the_sparse_photometric_check_keeps_the_flow_at_event_pixels_only() {
    // `event_masked` keeps a flow where the window has an event (both components) and
    // zeroes it elsewhere; events outside the frame are ignored.
    let events = dvs_events::EventBuffer::from_arrays(
        vec![0, 1, 2, 3],
        vec![1, 3, 1, 9],
        vec![0, 2, 0, 0],
        vec![true, false, false, true],
    )
    .unwrap();
    let (h, w) = (3, 4);
    let flow: Vec<f32> = (0..2 * h * w).map(|i| i as f32 + 1.0).collect();
    let kept = flow_net::eval::event_masked(&flow, events.as_slice(), h, w);
    for (i, (&k, &f)) in kept.iter().zip(&flow).enumerate() {
        let p = i % (h * w);
        let fired = p == 1 || p == 2 * w + 3;
        assert_eq!(k, if fired { f } else { 0.0 }, "element {i}");
    }
    // `score` reports the sparse check beside the dense one: with the GT for prediction
    // both beat zero flow and differ (the mask is applied); with zero flow all three agree.
    let rec = recording(14, 0.4);
    let seq = Sequence::from_recording("t", &rec, DataConfig::default()).unwrap();
    let (h, w) = (seq.height, seq.width);
    let cfg = protocol_for("synthetic", "t", 1);
    let picked: Vec<usize> = (0..seq.samples.len()).collect();
    let gt = |s: &flow_net::data::Sample| {
        let (u, v) = flow_eval::gt::gt_for_window(&seq.gt, s.t0, s.t1)
            .unwrap()
            .map_or_else(
                |_| (vec![0.0; h * w], vec![0.0; h * w]),
                |(u, v)| (u.iter().copied().collect(), v.iter().copied().collect()),
            );
        let f: Vec<f32> = u
            .into_iter()
            .chain(v)
            .map(|x| if x.is_finite() { x } else { 0.0 })
            .collect();
        Ok(f)
    };
    let sc = flow_net::eval::score(&seq, &cfg, &picked, &flow_net::progress::Quiet, gt).unwrap();
    eprintln!(
        "photometric: GT {:.5}, GT at events {:.5}, zero {:.5}",
        sc.photometric, sc.photometric_events, sc.photometric_zero
    );
    assert!(sc.photometric_events < sc.photometric_events_zero);
    assert!(sc.photometric < sc.photometric_events);
    let zero = flow_net::eval::score(&seq, &cfg, &picked, &flow_net::progress::Quiet, |_| {
        Ok(vec![0.0; 2 * h * w])
    })
    .unwrap();
    assert_eq!(zero.photometric, zero.photometric_zero);
    assert_eq!(zero.photometric_events, zero.photometric_zero);
    assert_eq!(zero.photometric_events_zero, zero.photometric_zero);
}

#[test]
fn a_sample_in_a_batch_gets_the_flow_it_gets_alone() {
    // Batching front-pads each slice position to the longest slice and gives samples with
    // fewer slices empty ones; neither may change a sample's flow.
    let rec = recording(15, 0.3);
    let seq = Sequence::from_recording("t", &rec, DataConfig::default()).unwrap();
    let mut with: Vec<_> = seq
        .samples
        .iter()
        .filter(|s| !s.slices.is_empty())
        .collect();
    with.sort_by_key(|s| s.slices.len());
    let (a, b) = (with[0], with[with.len() - 1]);
    assert!(
        a.slices.len() < b.slices.len()
            || a.slices
                .iter()
                .map(|c| c.steps)
                .ne(b.slices.iter().map(|c| c.steps))
    );
    let view = View {
        h: 40,
        w: 48,
        ..View::full(&seq)
    };
    // Temporal input channels go by each slice's own steps, not the padded slot's.
    for bins in [1, 3] {
        let mut cfg = tiny_net(Kind::Spiking);
        cfg.spiking_mut().unwrap().lif.v_th = 0.4;
        cfg.input_bins = bins;
        let net = FlowNet::new(cfg, 8).unwrap();
        let flow_of = |items: &[flow_net::data::BatchItem<'_>]| {
            let mut tape = stbp_autograd::Tape::no_grad();
            let vars = net.params.bind(&mut tape);
            let loss = flow_losses::LossConfig::default();
            let flow_net::train::BatchTerms { flow: f, .. } =
                flow_net::train::batch_loss(&net, &mut tape, &vars, items, &loss.into())
                    .unwrap()
                    .unwrap();
            tape.value(f).data().to_vec()
        };
        let alone = flow_of(&[flow_net::data::BatchItem::new(&seq, a, view)]);
        let together = flow_of(&[
            flow_net::data::BatchItem::new(&seq, a, view),
            flow_net::data::BatchItem::new(&seq, b, view),
        ]);
        assert!(alone.iter().any(|v| *v != 0.0));
        assert_eq!(alone, together[..alone.len()].to_vec(), "bins {bins}");
    }
}
