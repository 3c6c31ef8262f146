//! Streaming inference: chunk by chunk it gives what the whole-recording path gives.
#![allow(clippy::unwrap_used)]

use adaptive_slice::{AtTimes, ConstantCount};
use dvs_events::Recording;
use flow_net::data::{Crop, DataConfig, Sequence};
use flow_net::eval::{Engine, Predictor};
use flow_net::stream::{SliceFlow, StreamInference};
use flow_net::train::Trainer;

fn shipped() -> Trainer {
    let stem = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../weights/default");
    Trainer::resume(&stem).unwrap()
}

fn recording() -> Recording {
    let sim = dvs_sim::Simulation::preset("driving", 48, 40, 23, 0.4, |_| {}).unwrap();
    sim.to_recording("sim-23")
}

/// Streams `rec`'s events in chunks of `chunk` through `s`; every slice's flow.
fn stream(rec: &Recording, mut s: StreamInference<'_>, chunk: usize) -> Vec<SliceFlow> {
    let mut out = Vec::new();
    for i in (0..rec.events.len()).step_by(chunk) {
        let end = (i + chunk).min(rec.events.len());
        let ev = rec.events.get_range(i..end).unwrap();
        s.push(ev, |f| {
            out.push(f);
            Ok(())
        })
        .unwrap();
    }
    s.finish(|f| {
        out.push(f);
        Ok(())
    })
    .unwrap();
    out
}

#[test]
fn per_frame_streaming_gives_the_sequences_flows_whatever_the_chunks() {
    let t = shipped();
    // Without a lookback and with one (the shipped network's), each slice's input
    // begins at its start, or an interval early, in both.
    let mut data = t.config.data;
    data.lookback_frames = 0;
    let plain = streams_as_the_sequence(&t, data);
    data.lookback_frames = 1;
    data.max_steps = 200;
    let early = streams_as_the_sequence(&t, data);
    assert_ne!(plain, early, "the earlier events move the flow");
}

/// Per-frame streaming of the test recording under `data` gives the flows of its
/// `Sequence`, whatever the chunks; returns the flows.
fn streams_as_the_sequence(t: &Trainer, data: DataConfig) -> Vec<Vec<f32>> {
    let rec = recording();
    let seq = Sequence::from_recording("t", &rec, data).unwrap();
    let crop = Crop::centred(rec.resolution);
    let (h, w) = (crop.height(), crop.width());
    let mut pred = Predictor::new(&t.net, Engine::EventDriven, h, w).unwrap();
    let expected: Vec<(i64, i64, Vec<f32>)> = seq
        .samples
        .iter()
        .filter(|s| !s.slices.is_empty())
        .map(|s| (s.t0, s.t1, pred.sample(s).unwrap()))
        .collect();
    assert!(expected.len() >= 8);
    let times: Vec<i64> = rec.frames.iter().map(|f| f.t).collect();
    let (first, last) = (times[0], *times.last().unwrap());
    let mut runs = Vec::new();
    for chunk in [rec.events.len(), 777, 50] {
        let slicer = Box::new(AtTimes::new(times.clone()).unwrap());
        let s = StreamInference::new(&t.net, Engine::EventDriven, crop, data, slicer)
            .unwrap()
            .only_within(first, last);
        let got = stream(&rec, s, chunk);
        assert_eq!(got.len(), expected.len(), "chunk {chunk}");
        for (g, (t0, t1, f)) in got.iter().zip(&expected) {
            assert_eq!((g.t0, g.t1), (*t0, *t1));
            let off = g
                .flow
                .iter()
                .zip(f)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f32::max);
            assert!(off <= 1e-5, "slice [{t0}, {t1}]: {off}");
        }
        runs.push(got);
    }
    for r in &runs[1..] {
        for (a, b) in r.iter().zip(&runs[0]) {
            assert_eq!(a.flow, b.flow);
            assert_eq!(a.quality, b.quality);
            assert_eq!(a.events, b.events);
        }
    }
    runs.swap_remove(0).into_iter().map(|s| s.flow).collect()
}

#[test]
fn any_slicer_streams_and_each_slice_gets_its_events_and_a_warp_score() {
    let t = shipped();
    let rec = recording();
    let crop = Crop::centred(rec.resolution);
    let make = || {
        let slicer = Box::new(ConstantCount::new(400).unwrap());
        StreamInference::new(&t.net, Engine::EventDriven, crop, t.config.data, slicer).unwrap()
    };
    let whole = stream(&rec, make(), rec.events.len());
    let chunked = stream(&rec, make(), 97);
    assert_eq!(whole.len(), chunked.len());
    for (a, b) in whole.iter().zip(&chunked) {
        assert_eq!((a.t0, a.t1, a.events), (b.t0, b.t1, b.events));
        assert_eq!(a.flow, b.flow);
    }
    // Every event inside the crop is in exactly one slice: 400 each but the last.
    let mut inside = dvs_events::EventBuffer::new();
    crop.append_events(rec.events.as_slice(), &mut inside);
    assert_eq!(whole.iter().map(|s| s.events).sum::<usize>(), inside.len());
    assert!(whole[..whole.len() - 1].iter().all(|s| s.events == 400));
    assert!(
        whole
            .iter()
            .all(|s| s.flow.len() == 2 * crop.height() * crop.width())
    );
    assert!(whole.iter().filter(|s| s.quality.is_some()).count() * 2 > whole.len());
    // The streaming readers feed it as well: the same recording written and read back.
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("rec.aedat4");
    dvs_events::aedat::write_aedat(
        &p,
        rec.resolution,
        dvs_events::aedat::Compression::Lz4,
        &rec.events,
        &[],
        &[],
    )
    .unwrap();
    let mut src = dvs_events::open_events(&p, None).unwrap();
    assert_eq!(src.resolution(), Some(rec.resolution));
    let mut s = make();
    let (mut buf, mut got) = (dvs_events::EventBuffer::new(), Vec::new());
    while src.read_chunk(&mut buf).unwrap() > 0 {
        s.push(buf.as_slice(), |f| {
            got.push(f);
            Ok(())
        })
        .unwrap();
    }
    s.finish(|f| {
        got.push(f);
        Ok(())
    })
    .unwrap();
    assert_eq!(got.len(), whole.len());
    assert!(got.iter().zip(&whole).all(|(a, b)| a.flow == b.flow));
}

#[test]
fn a_recording_without_frames_is_cut_at_windows_with_blank_frames_and_scored_without_photometry() {
    let t = shipped();
    let mut rec = recording();
    let with_frames = Sequence::from_recording("f", &rec, t.config.data).unwrap();
    assert!(!with_frames.frameless);
    rec.frames.clear();
    let seq = Sequence::from_recording("events", &rec, t.config.data).unwrap();
    assert!(seq.frameless);
    let step = flow_net::data::FRAMELESS_SLICE_US;
    let (a, b) = rec.events.as_slice().time_span().unwrap();
    assert_eq!(seq.samples[0].t0, a);
    assert!(seq.samples.iter().all(|s| s.t1 - s.t0 == step));
    assert!(
        seq.samples.last().unwrap().t1 > b,
        "the last event is in a window"
    );
    assert!(seq.samples.iter().all(|s| s.i0.iter().all(|v| *v == 0.0)));
    let windowed: usize = seq.samples.iter().map(|s| s.events.len()).sum();
    assert_eq!(
        windowed,
        seq.events.len(),
        "every cropped event in one window"
    );
    let protocol = flow_net::eval::protocol_for("recording", "events", 1);
    let r = flow_net::eval::evaluate(
        &t.net,
        &seq,
        Engine::EventDriven,
        &protocol,
        None,
        &flow_net::progress::Quiet,
    )
    .unwrap();
    assert!(r.photometric.is_nan() && r.slicing.contains("no frames"));
    assert!(
        r.metrics.is_some(),
        "the ground truth still scores the windows"
    );
    assert!(r.warp.is_some());
    let table = flow_net::eval::table1_markdown(&[r]);
    assert!(table.contains("- / -"), "{table}");
}
