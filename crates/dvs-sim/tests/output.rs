//! Written simulations: readable by `dvs-events`, ground truth included, byte-identical
//! for the same seed.
#![allow(clippy::unwrap_used)]

use dvs_events::{Overwrite, Recording};
use dvs_sim::output::{OutFormat, write};
use dvs_sim::{SensorConfig, Simulation};
use std::path::Path;

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((
                    p.strip_prefix(dir).unwrap().display().to_string(),
                    std::fs::read(&p).unwrap(),
                ));
            }
        }
    }
    out.sort();
    out
}

fn run(seed: u64) -> Simulation {
    let sc = dvs_sim::presets::preset("street", 64, 48, seed).unwrap();
    Simulation::run(
        sc,
        &SensorConfig {
            seed,
            ..SensorConfig::default()
        },
        0.3,
    )
    .unwrap()
}

#[test]
fn same_seed_gives_byte_identical_files() {
    let d = tempfile::tempdir().unwrap();
    for fmt in [OutFormat::Rpg, OutFormat::Aedat4, OutFormat::Npz] {
        write(&run(5), &d.path().join("a"), fmt, Overwrite::Replace).unwrap();
        write(&run(5), &d.path().join("b"), fmt, Overwrite::Replace).unwrap();
        let (a, b) = (files(&d.path().join("a")), files(&d.path().join("b")));
        assert!(a.len() >= 6);
        assert_eq!(a, b, "{fmt:?}");
        write(&run(6), &d.path().join("c"), fmt, Overwrite::Replace).unwrap();
        assert_ne!(files(&d.path().join("c")), a);
    }
}

#[test]
fn written_recordings_open_with_their_ground_truth() {
    let sim = run(2);
    let d = tempfile::tempdir().unwrap();
    for fmt in [OutFormat::Rpg, OutFormat::Aedat4, OutFormat::Npz] {
        let p = write(
            &sim,
            &d.path().join(format!("{fmt:?}")),
            fmt,
            Overwrite::Refuse,
        )
        .unwrap();
        let rec = Recording::open(&p).unwrap();
        assert_eq!(rec.events, sim.events);
        assert_eq!(rec.frames.len(), sim.frames.len());
        assert_eq!(rec.imu.len(), sim.imu.len());
        let gt = sim.frame_flows(1);
        assert_eq!(rec.flow.len(), gt.len());
        assert_eq!(rec.flow.len(), sim.frames.len() - 1);
        // NaN marks invalid pixels; compare bit patterns.
        let bits = |f: &dvs_events::FlowField| f.u.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&rec.flow[3]), bits(&gt[3]));
        assert_eq!(
            (rec.flow[3].t0, rec.flow[3].t1),
            (sim.frames[3].t, sim.frames[4].t)
        );
    }
    let dt4 = dvs_events::gt_npz::read_gt_npz(
        &d.path().join("Rpg/flow_gt_dt4.npz"),
        dvs_events::gt_npz::GtOptions {
            replace_first: false,
        },
    )
    .unwrap();
    assert_eq!(dt4.len(), sim.frames.len() - 4);
    assert_eq!((dt4[0].t0, dt4[0].t1), (sim.frames[0].t, sim.frames[4].t));
}

#[cfg(feature = "hdf5")]
#[test]
fn mvsec_layout_output_opens_with_its_hdf5_ground_truth() {
    let sim = run(4);
    let d = tempfile::tempdir().unwrap();
    let p = write(
        &sim,
        &d.path().join("street4"),
        OutFormat::Mvsec,
        Overwrite::Refuse,
    )
    .unwrap();
    assert!(p.ends_with("street4_data.hdf5"));
    let rec = Recording::open(&p).unwrap();
    assert_eq!(rec.events, sim.events);
    assert_eq!(rec.frames.len(), sim.frames.len());
    // MVSEC's reader rule replaces GT frame 0 by frame 1 for MVSEC files.
    let gt = sim.frame_flows(1);
    assert_eq!(rec.flow.len(), gt.len());
    let bits = |f: &dvs_events::FlowField| f.v.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&rec.flow[2]), bits(&gt[2]));
    assert_eq!(bits(&rec.flow[0]), bits(&gt[1]));
}
