//! End to end on the real DAVIS346 recording: every format carries it losslessly, and the
//! SNN's spike tensor of a real slice agrees with a direct count of its events, and the
//! shipped network runs on it.
#![allow(clippy::unwrap_used)]

use dvs_events::aedat::{Compression, write_aedat};
use dvs_events::repr::{SpikeMode, bins_for, spike_tensor};
use dvs_events::{Recording, rpg};
use std::collections::HashSet;
use std::path::PathBuf;

fn street() -> Option<PathBuf> {
    let d = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/davis346-street");
    if d.is_dir() {
        Some(d)
    } else {
        eprintln!("SKIPPED: real data not found at {}", d.display());
        None
    }
}

#[test]
fn rpg_to_aedat_to_rpg_is_lossless_and_spikes_match_events() {
    let Some(d) = street() else { return };
    let rec = Recording::open(&d).unwrap();
    assert_eq!(
        (rec.events.len(), rec.frames.len(), rec.imu.len()),
        (78_830, 59, 2_363)
    );
    let tmp = tempfile::tempdir().unwrap();
    let a = tmp.path().join("street.aedat4");
    write_aedat(
        &a,
        rec.resolution,
        Compression::Zstd,
        &rec.events,
        &rec.frames,
        &rec.imu,
    )
    .unwrap();
    let back = Recording::open(&a).unwrap();
    let r2 = tmp.path().join("street-rpg");
    rpg::write_rpg(
        &r2,
        &back.events,
        &back.frames,
        &back.imu,
        dvs_events::Overwrite::Refuse,
    )
    .unwrap();
    let again = Recording::open(&r2).unwrap();
    assert_eq!(again.events, rec.events);
    assert_eq!(again.frames, rec.frames);
    assert_eq!(again.imu, rec.imu);

    // A 30 ms slice in the middle of the recording, in 1 ms bins.
    let (t0, t1) = (1_000_000, 1_030_000);
    let s = rec.events.time_range(t0, t1);
    assert!(s.len() > 100);
    let n_bins = bins_for(t0, t1, 1000);
    let spikes = spike_tensor(s, rec.resolution, t0, n_bins, 1000, SpikeMode::Binary).unwrap();
    let distinct: HashSet<_> = s
        .iter()
        .map(|e| ((e.t - t0) / 1000, e.polarity, e.x, e.y))
        .collect();
    assert_eq!(spikes.sum() as usize, distinct.len());
    let counts = spike_tensor(s, rec.resolution, t0, n_bins, 1000, SpikeMode::Count).unwrap();
    assert_eq!(counts.sum() as usize, s.len());
}

#[test]
fn the_shipped_network_runs_on_the_real_recording() {
    // The real DAVIS346 recording has no ground truth: what can be checked is that the
    // pipeline (AEDAT frames, centred 344 x 256 crop, adaptive slices, event-driven
    // inference) runs and gives finite flow and photometric errors for each frame pair.
    let Some(d) = street() else { return };
    let rec = dvs_events::Recording::open(
        &d.with_extension("")
            .with_file_name("davis346-street-1200ms.aedat4"),
    )
    .unwrap();
    let t = flow_net::train::Trainer::resume(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../weights/default"),
    )
    .unwrap();
    let seq = flow_net::data::Sequence::from_recording("street", &rec, t.config.data).unwrap();
    assert_eq!((seq.height, seq.width), (256, 344));
    assert!(seq.gt.is_empty());
    let protocol = flow_net::eval::protocol_for("real", "street", 1);
    let r = flow_net::eval::evaluate(
        &t.net,
        &seq,
        flow_net::eval::Engine::EventDriven,
        &protocol,
        Some(4),
        &flow_net::progress::Quiet,
    )
    .unwrap();
    assert!(r.metrics.is_none());
    assert_eq!(r.samples, 4);
    assert!(r.slices > 0);
    assert!(r.photometric.is_finite() && r.photometric > 0.0);
    assert!(r.photometric_zero.is_finite() && r.photometric_zero > 0.0);
    eprintln!(
        "photometric error, predicted {:.4} vs zero flow {:.4}",
        r.photometric, r.photometric_zero
    );
}
