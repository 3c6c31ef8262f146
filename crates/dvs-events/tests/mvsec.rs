//! MVSEC HDF5 layout: round trips and malformed files (feature `hdf5`).
#![cfg(feature = "hdf5")]
#![allow(clippy::unwrap_used)] // test helpers fail loudly

use dvs_events::gt_npz::GtOptions;
use dvs_events::mvsec::{Camera, MvsecReader, hdf5, read_gt_hdf5, write_gt_hdf5, write_mvsec_data};
use dvs_events::{
    Error, Event, EventBuffer, EventSource, FlowField, Frame, Location, Polarity, Recording,
    Resolution,
};
use ndarray::{Array2, Array3, arr2};
use std::path::Path;

fn sample(n: usize) -> EventBuffer {
    (0..n)
        .map(|i| Event {
            t: 1_506_117_890_000_000 + (i as i64) * 37,
            x: (i * 13 % 346) as u16,
            y: (i * 7 % 260) as u16,
            polarity: Polarity::from_bool(i % 3 == 0),
        })
        .collect()
}

#[test]
fn data_and_gt_round_trip_in_mvsec_layout() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("seq_data.hdf5");
    let ev = sample(70_000);
    let res = Resolution::DAVIS346;
    let frames: Vec<Frame> = (0..3)
        .map(|i| Frame {
            t: ev.timestamps()[i * 20_000],
            exposure: None,
            image: Array2::from_shape_fn((260, 346), |(y, x)| ((x + y + i) % 251) as u8),
        })
        .collect();
    write_mvsec_data(&p, Camera::Left, res, &ev, &frames, &[]).unwrap();
    let mut r = MvsecReader::open(&p, Camera::Left)
        .unwrap()
        .with_chunk_size(4096);
    assert_eq!(r.n_events(), 70_000);
    assert_eq!(r.resolution(), Some(res));
    assert_eq!(r.read_all().unwrap(), ev);
    assert_eq!(r.image_event_indices().unwrap(), vec![-1, 19_999, 39_999]);
    assert_eq!(r.load_frames().unwrap(), frames);

    let flows: Vec<FlowField> = (0..2)
        .map(|i| FlowField {
            t0: 1_506_117_890_000_000 + i * 50_000,
            t1: 1_506_117_890_050_000 + i * 50_000,
            u: Array2::from_elem((260, 346), 1.5 + i as f32),
            v: Array2::from_elem((260, 346), -0.25),
        })
        .collect();
    let g = d.path().join("seq_gt.hdf5");
    write_gt_hdf5(&g, Camera::Left, &flows).unwrap();
    assert_eq!(
        read_gt_hdf5(
            &g,
            Camera::Left,
            GtOptions {
                replace_first: false
            }
        )
        .unwrap(),
        flows
    );
    // Recording::open finds the GT file beside the data file.
    let rec = Recording::open(&p).unwrap();
    assert_eq!(rec.flow.len(), 2);
    assert_eq!(rec.events.len(), 70_000);
    let info = dvs_events::inspect(&p).unwrap();
    assert_eq!(info.n_events, 70_000);
    assert_eq!(info.frame_times.len(), 3);
    assert!(info.ground_truth.is_some());
}

fn write_events(path: &Path, rows: Array2<f64>) {
    let f = hdf5::File::create(path).unwrap();
    let g = f
        .create_group("davis")
        .unwrap()
        .create_group("left")
        .unwrap();
    g.new_dataset_builder()
        .with_data(&rows)
        .create("events")
        .unwrap();
}

fn read_err(path: &Path) -> Error {
    match MvsecReader::open(path, Camera::Left) {
        Err(e) => e,
        Ok(mut r) => r.read_all().unwrap_err(),
    }
}

#[test]
fn malformed_mvsec_files_are_errors_naming_file_and_row() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("bad_data.hdf5");
    write_events(&p, Array2::zeros((5, 3)));
    let e = read_err(&p);
    assert!(
        matches!(&e, Error::Shape { got, .. } if got == &vec![5, 3]),
        "{e}"
    );
    assert!(
        e.to_string().contains("bad_data.hdf5") && e.to_string().contains("davis/left/events"),
        "{e}"
    );

    write_events(
        &p,
        arr2(&[[1.0, 2.0, 0.5, 1.0], [1.0, f64::NAN, 0.6, -1.0]]),
    );
    assert!(matches!(
        read_err(&p),
        Error::NonFinite {
            at: Location::Row(1),
            ..
        }
    ));

    write_events(&p, arr2(&[[1.0, 2.0, 0.5, 1.0], [346.0, 2.0, 0.6, -1.0]]));
    assert!(matches!(
        read_err(&p),
        Error::OutOfBounds {
            at: Location::Row(1),
            x: 346,
            ..
        }
    ));

    write_events(&p, arr2(&[[1.0, 2.0, 0.5, 1.0], [3.0, 2.0, 0.4, -1.0]]));
    assert!(matches!(
        read_err(&p),
        Error::Unordered {
            at: Location::Row(1),
            ..
        }
    ));

    write_events(&p, arr2(&[[1.0, 2.0, 0.5, 3.0]]));
    assert!(matches!(
        read_err(&p),
        Error::Parse {
            at: Location::Row(0),
            ..
        }
    ));

    let f = hdf5::File::create(&p).unwrap();
    f.create_group("davis").unwrap();
    drop(f);
    assert!(matches!(read_err(&p), Error::Missing { .. }));

    // GT with the wrong rank.
    let g = d.path().join("bad_gt.hdf5");
    let f = hdf5::File::create(&g).unwrap();
    let grp = f
        .create_group("davis")
        .unwrap()
        .create_group("left")
        .unwrap();
    grp.new_dataset_builder()
        .with_data(&Array3::<f64>::zeros((2, 4, 5)))
        .create("flow_dist")
        .unwrap();
    drop(f);
    let e = read_gt_hdf5(&g, Camera::Left, GtOptions::default()).unwrap_err();
    assert!(
        matches!(&e, Error::Shape { got, .. } if got == &vec![2, 4, 5]),
        "{e}"
    );

    // Not HDF5 at all, but named like it.
    std::fs::write(&p, b"garbage").unwrap();
    assert!(matches!(read_err(&p), Error::Hdf5 { .. }));
}
