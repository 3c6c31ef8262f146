//! Writer → reader round trips for every format (property tests on random streams), and
//! one test per reader error: each must be an `Err` naming the file and the place.
#![allow(clippy::unwrap_used)] // test helpers fail loudly

use dvs_events::aedat::{AedatReader, Compression, write_aedat};
use dvs_events::gt_npz::{GtOptions, read_gt_npz, write_gt_npz};
use dvs_events::rpg::{RpgReader, write_rpg};
use dvs_events::{
    Error, Event, EventBuffer, EventSource, FlowField, Frame, ImuSample, Location, OpenOptions,
    Polarity, Recording, Resolution, TimeOrder,
};
use ndarray::Array2;
use proptest::prelude::*;
use std::path::Path;

const RES: Resolution = Resolution::new(40, 30);

fn stream() -> impl Strategy<Value = EventBuffer> {
    (
        proptest::collection::vec((0i64..5_000, 0u16..40, 0u16..30, any::<bool>()), 0..600),
        -2_000_000i64..1_600_000_000_000_000,
    )
        .prop_map(|(mut v, base)| {
            let mut t = base;
            v.iter_mut().for_each(|e| {
                t += e.0 % 50; // non-decreasing, with repeats
                e.0 = t;
            });
            v.into_iter()
                .map(|(t, x, y, on)| Event {
                    t,
                    x,
                    y,
                    polarity: Polarity::from_bool(on),
                })
                .collect()
        })
}

fn frames(n: usize, t0: i64) -> Vec<Frame> {
    (0..n)
        .map(|i| Frame {
            t: t0 + i as i64 * 40_000,
            exposure: None,
            image: Array2::from_shape_fn((30, 40), |(y, x)| ((x * 7 + y * 3 + i) % 256) as u8),
        })
        .collect()
}

fn imu(n: usize, t0: i64) -> Vec<ImuSample> {
    (0..n)
        .map(|i| ImuSample {
            t: t0 + i as i64 * 1000,
            accel: [0.5, -1.0, i as f32 * 0.25],
            gyro: [1.5, 0.0, -2.0],
        })
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn rpg_round_trip(ev in stream(), chunk in 1usize..300) {
        let d = tempfile::tempdir().unwrap();
        let dir = d.path().join("rec");
        let t0 = ev.timestamps().first().copied().unwrap_or(0);
        let (fr, im) = (frames(3, t0), imu(5, t0));
        write_rpg(&dir, &ev, &fr, &im, dvs_events::Overwrite::Replace).unwrap();
        let mut r = RpgReader::open(&dir, None).unwrap().with_chunk_size(chunk);
        prop_assert_eq!(r.resolution(), Some(RES));
        prop_assert_eq!(r.read_all().unwrap(), ev.clone());
        prop_assert_eq!(r.load_frames().unwrap(), fr);
        prop_assert_eq!(r.load_imu().unwrap(), im);
    }

    #[test]
    fn aedat_round_trip(ev in stream(), chunk in 1usize..5000, c in 0usize..3) {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("rec.aedat4");
        let comp = [Compression::None, Compression::Lz4, Compression::Zstd][c];
        let t0 = ev.timestamps().first().copied().unwrap_or(0);
        let (fr, im) = (frames(2, t0 + 1), imu(7, t0));
        write_aedat(&p, RES, comp, &ev, &fr, &im).unwrap();
        let mut r = AedatReader::open(&p).unwrap().with_chunk_size(chunk);
        prop_assert_eq!(r.compression(), comp);
        prop_assert_eq!(r.read_all().unwrap(), ev.clone());
        let rec = Recording::open(&p).unwrap();
        prop_assert_eq!(rec.resolution, RES);
        prop_assert_eq!(rec.frames, fr);
        prop_assert_eq!(rec.imu, im);
        prop_assert_eq!(rec.events, ev);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(16))]

    #[test]
    fn npz_recording_round_trip(ev in stream()) {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("rec.npz");
        let t0 = ev.timestamps().first().copied().unwrap_or(0);
        let (fr, im) = (frames(2, t0), imu(4, t0));
        dvs_events::npz_rec::write_npz_recording(&p, RES, &ev, &fr, &im).unwrap();
        prop_assert_eq!(dvs_events::detect(&p).unwrap(), dvs_events::Format::Npz);
        let rec = Recording::open(&p).unwrap();
        prop_assert_eq!(rec.resolution, RES);
        prop_assert_eq!(rec.events, ev);
        prop_assert_eq!(rec.frames, fr);
        prop_assert_eq!(rec.imu, im);
    }
}

#[test]
fn npz_recording_bad_input_names_file_and_array() {
    use ndarray::Array1;
    use ndarray_npy::NpzWriter;
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("bad.npz");
    let write = |t: Vec<i64>, x: Vec<u16>, p_: Vec<u8>| {
        let mut z = NpzWriter::new(std::fs::File::create(&p).unwrap());
        z.add_array("resolution", &Array1::from(vec![40u16, 30]))
            .unwrap();
        z.add_array("t", &Array1::from(t)).unwrap();
        z.add_array("x", &Array1::from(x.clone())).unwrap();
        z.add_array("y", &Array1::from(vec![0u16; x.len()]))
            .unwrap();
        z.add_array("p", &Array1::from(p_)).unwrap();
        z.finish().unwrap();
    };
    let read = || dvs_events::npz_rec::read_npz_recording(&p).unwrap_err();
    write(vec![1, 2], vec![1], vec![0, 1]);
    let e = read();
    assert!(
        matches!(&e, Error::Shape { dataset, .. } if dataset == "x"),
        "{e}"
    );
    assert!(e.to_string().contains("bad.npz"), "{e}");
    write(vec![1, 2], vec![1, 41], vec![0, 1]);
    assert!(matches!(
        read(),
        Error::OutOfBounds {
            at: Location::Event(1),
            x: 41,
            ..
        }
    ));
    write(vec![5, 2], vec![1, 2], vec![0, 1]);
    assert!(matches!(
        read(),
        Error::Unordered {
            at: Location::Event(1),
            ..
        }
    ));
    write(vec![1, 2], vec![1, 2], vec![0, 3]);
    assert!(matches!(
        read(),
        Error::Parse {
            at: Location::Event(1),
            ..
        }
    ));
    // frames missing from the layout.
    write(vec![1, 2], vec![1, 2], vec![0, 1]);
    let e = read();
    assert!(
        matches!(&e, Error::Missing { what, .. } if what.contains("frames")),
        "{e}"
    );
    // A zip that is no npz recording is not detected as one.
    let g = d.path().join("gt.npz");
    dvs_events::gt_npz::write_gt_npz(&g, &[]).unwrap();
    assert!(dvs_events::detect(&g).is_err());
}

#[test]
fn npz_ground_truth_round_trip_and_first_frame_rule() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("seq_gt_flow_dist.npz");
    let flows: Vec<FlowField> = (0..3)
        .map(|i| FlowField {
            t0: 1_000_000 + i * 50_000,
            t1: 1_050_000 + i * 50_000,
            u: Array2::from_elem((4, 5), i as f32 + 0.5),
            v: Array2::from_elem((4, 5), -(i as f32)),
        })
        .collect();
    write_gt_npz(&p, &flows).unwrap();
    let raw = read_gt_npz(
        &p,
        GtOptions {
            replace_first: false,
        },
    )
    .unwrap();
    assert_eq!(raw, flows);
    let mvsec_rule = read_gt_npz(&p, GtOptions::default()).unwrap();
    assert_eq!(mvsec_rule[0].u, flows[1].u);
    assert_eq!(mvsec_rule[0].t0, flows[0].t0);
}

fn write(dir: &Path, name: &str, text: &str) {
    std::fs::write(dir.join(name), text).unwrap();
}

fn rpg_err(events: &str) -> Error {
    let d = tempfile::tempdir().unwrap();
    write(d.path(), "events.txt", events);
    let mut r = RpgReader::open(d.path(), Some(RES)).unwrap();
    r.read_all().unwrap_err()
}

#[test]
fn rpg_bad_input_names_file_and_line() {
    let e = rpg_err("0.1 1 1 1\n0.2 40 1 0\n");
    assert!(
        matches!(
            e,
            Error::OutOfBounds {
                at: Location::Line(2),
                x: 40,
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("events.txt, line 2"), "{e}");
    let e = rpg_err("0.2 1 1 1\n0.1 1 1 1\n");
    assert!(
        matches!(
            e,
            Error::Unordered {
                at: Location::Line(2),
                prev: 200_000,
                t: 100_000,
                ..
            }
        ),
        "{e}"
    );
    let e = rpg_err("0.1 1 1 1\nnan 1 1 1\n");
    assert!(
        matches!(
            e,
            Error::Parse {
                at: Location::Line(2),
                ..
            }
        ),
        "{e}"
    );
    let e = rpg_err("0.1 1 1 2\n");
    assert!(e.to_string().contains("polarity"), "{e}");
    let e = rpg_err("0.1 1 1\n");
    assert!(
        matches!(
            e,
            Error::Parse {
                at: Location::Line(1),
                ..
            }
        ),
        "{e}"
    );
    let e = rpg_err("0.1 -3 1 1\n");
    assert!(matches!(e, Error::OutOfBounds { x: -3, .. }), "{e}");
    let e = rpg_err("0.1 1 1 1 7\n");
    assert!(e.to_string().contains("after polarity"), "{e}");
    // -1/+1 polarity, comments, blank lines, CRLF and a missing final newline are fine.
    let d = tempfile::tempdir().unwrap();
    write(
        d.path(),
        "events.txt",
        "# t x y p\n0.1 1 1 -1\r\n\n0.2 2 2 +1\n0.3 3 3 1",
    );
    let ev = RpgReader::open(d.path(), Some(RES))
        .unwrap()
        .read_all()
        .unwrap();
    assert_eq!(ev.as_slice().on, &[false, true, true]);
    assert_eq!(ev.timestamps(), &[100_000, 200_000, 300_000]);
    // Missing events.txt names the file.
    let d = tempfile::tempdir().unwrap();
    let e = RpgReader::open(d.path(), None).unwrap_err();
    assert!(e.to_string().contains("events.txt"), "{e}");
    // A broken IMU line.
    let d = tempfile::tempdir().unwrap();
    write(d.path(), "events.txt", "");
    write(d.path(), "imu.txt", "0.1 1 2 3 4 5 6\n0.2 1 2 inf 4 5 6\n");
    let e = RpgReader::open(d.path(), Some(RES))
        .unwrap()
        .load_imu()
        .unwrap_err();
    assert!(e.to_string().contains("imu.txt, line 2"), "{e}");
}

#[test]
fn sort_policy_is_explicit() {
    let d = tempfile::tempdir().unwrap();
    write(d.path(), "events.txt", "0.3 1 1 1\n0.1 2 1 0\n0.2 3 1 1\n");
    assert!(matches!(
        Recording::open(d.path()),
        Err(Error::Unordered { .. })
    ));
    let opts = OpenOptions {
        order: TimeOrder::Sort,
        resolution: Some(RES),
        ..Default::default()
    };
    let r = Recording::open_with(d.path(), &opts).unwrap();
    assert_eq!(r.events.timestamps(), &[100_000, 200_000, 300_000]);
    assert_eq!(r.events.as_slice().x, &[2, 3, 1]);
}

fn good_aedat(dir: &Path) -> Vec<u8> {
    let p = dir.join("ok.aedat4");
    let ev: EventBuffer = (0..5000)
        .map(|i| Event {
            t: i,
            x: (i % 40) as u16,
            y: (i % 30) as u16,
            polarity: Polarity::On,
        })
        .collect();
    write_aedat(&p, RES, Compression::Lz4, &ev, &frames(1, 10), &[]).unwrap();
    std::fs::read(p).unwrap()
}

fn aedat_err(dir: &Path, bytes: &[u8]) -> Error {
    let p = dir.join("bad.aedat4");
    std::fs::write(&p, bytes).unwrap();
    match AedatReader::open(&p) {
        Err(e) => e,
        Ok(mut r) => loop {
            match r.next_packet() {
                Err(e) => break e,
                Ok(None) => panic!("corrupt file read without error"),
                Ok(Some(_)) => {}
            }
        },
    }
}

#[test]
fn aedat_bad_input_names_file_and_offset() {
    let d = tempfile::tempdir().unwrap();
    let good = good_aedat(d.path());
    // Wrong magic.
    let mut b = good.clone();
    b[3] = b'X';
    let e = aedat_err(d.path(), &b);
    assert!(
        matches!(
            e,
            Error::Corrupt {
                at: Location::Byte(0),
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("bad.aedat4"), "{e}");
    // Truncated in the middle of a packet.
    let e = aedat_err(d.path(), &good[..good.len() - 100]);
    assert!(
        matches!(e, Error::Corrupt { .. }) && e.to_string().contains("truncated"),
        "{e}"
    );
    // Truncated inside the header.
    let e = aedat_err(d.path(), &good[..40]);
    assert!(
        matches!(
            e,
            Error::Corrupt {
                at: Location::Byte(14),
                ..
            }
        ),
        "{e}"
    );
    // A flipped byte inside the first packet's compressed payload.
    let hdr_len = u32::from_le_bytes([good[14], good[15], good[16], good[17]]) as usize;
    let first = 18 + hdr_len;
    let mut b = good.clone();
    for k in 0..16 {
        b[first + 8 + 20 + k] ^= 0x5A;
    }
    let e = aedat_err(d.path(), &b);
    assert!(
        matches!(e, Error::Corrupt { at: Location::Byte(o), .. } if o == first as u64),
        "{e}"
    );
    // Not AEDAT at all.
    let e = aedat_err(d.path(), b"hello");
    assert!(matches!(e, Error::Corrupt { .. }), "{e}");
}

#[test]
fn aedat_rejects_events_off_the_sensor_and_out_of_order() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("a.aedat4");
    let ev: EventBuffer = [(5, 1), (3, 2)]
        .into_iter()
        .map(|(t, x)| Event {
            t,
            x,
            y: 0,
            polarity: Polarity::Off,
        })
        .collect();
    write_aedat(&p, RES, Compression::None, &ev, &[], &[]).unwrap();
    let e = AedatReader::open(&p).unwrap().read_all().unwrap_err();
    assert!(
        matches!(
            e,
            Error::Unordered {
                at: Location::Event(1),
                ..
            }
        ),
        "{e}"
    );
    let ev: EventBuffer = [Event {
        t: 0,
        x: 45,
        y: 0,
        polarity: Polarity::On,
    }]
    .into_iter()
    .collect();
    write_aedat(&p, RES, Compression::Zstd, &ev, &[], &[]).unwrap();
    let e = AedatReader::open(&p).unwrap().read_all().unwrap_err();
    assert!(
        matches!(
            e,
            Error::OutOfBounds {
                x: 45,
                width: 40,
                ..
            }
        ),
        "{e}"
    );
}

#[test]
fn detect_rejects_unknown_files_by_name() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("x.bin");
    std::fs::write(&p, b"\x00\x01").unwrap();
    let e = dvs_events::detect(&p).unwrap_err().to_string();
    assert!(e.contains("x.bin") && e.contains("unknown format"), "{e}");
    assert!(dvs_events::detect(d.path()).is_err());
}

#[test]
fn timestamps_beyond_2_to_the_60_us_are_errors_naming_the_place() {
    // Text: exponents and digits that would saturate to i64::MAX (which made the slicers
    // loop forever) name the line.
    for t in ["1e300", "1e13", "9223372036854.775807", "-1e13"] {
        let e = rpg_err(&format!("0.1 1 1 1\n{t} 5 2 1\n"));
        assert!(
            matches!(
                e,
                Error::Parse {
                    at: Location::Line(2),
                    ..
                }
            ),
            "{t}: {e}"
        );
        assert!(e.to_string().contains("2^60"), "{t}: {e}");
    }
    // AEDAT 4 and npz: t = i64::MAX names the event.
    let d = tempfile::tempdir().unwrap();
    let far: EventBuffer = [0, i64::MAX]
        .into_iter()
        .map(|t| Event {
            t,
            x: 1,
            y: 1,
            polarity: Polarity::On,
        })
        .collect();
    let p = d.path().join("far.aedat4");
    write_aedat(&p, RES, Compression::None, &far, &[], &[]).unwrap();
    let e = AedatReader::open(&p).unwrap().read_all().unwrap_err();
    assert!(
        matches!(
            e,
            Error::TimeOutOfRange {
                at: Location::Event(1),
                t: i64::MAX,
                ..
            }
        ),
        "{e}"
    );
    let p = d.path().join("far.npz");
    dvs_events::npz_rec::write_npz_recording(&p, RES, &far, &frames(1, 0), &[]).unwrap();
    let e = dvs_events::npz_rec::read_npz_recording(&p).unwrap_err();
    assert!(
        matches!(
            e,
            Error::TimeOutOfRange {
                at: Location::Event(1),
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("far.npz"), "{e}");
}

/// `n` ON events along row 0 (one per microsecond) written as AEDAT 4 at `dir/ok.aedat4`
/// with `frames`: the file's bytes and the byte offset of its first packet.
fn aedat_with_row_events(dir: &Path, n: i64, c: Compression, frames: &[Frame]) -> (Vec<u8>, usize) {
    let p = dir.join("ok.aedat4");
    let ev: EventBuffer = (0..n)
        .map(|i| Event {
            t: i,
            x: (i % 40) as u16,
            y: 0,
            polarity: Polarity::On,
        })
        .collect();
    write_aedat(&p, RES, c, &ev, frames, &[]).unwrap();
    let good = std::fs::read(&p).unwrap();
    let first = 18 + u32::from_le_bytes([good[14], good[15], good[16], good[17]]) as usize;
    (good, first)
}

#[test]
fn aedat_buffers_too_short_for_a_flatbuffer_are_errors_not_panics() {
    let d = tempfile::tempdir().unwrap();
    let (good, first) = aedat_with_row_events(d.path(), 50, Compression::None, &frames(1, 10));
    for k in 0..12u32 {
        for fill in [0u8, 0xFF, 0x04] {
            // A header of k bytes.
            let mut b = good[..14].to_vec();
            b.extend_from_slice(&k.to_le_bytes());
            b.extend(std::iter::repeat_n(fill, k as usize));
            let e = aedat_err(d.path(), &b);
            assert!(matches!(e, Error::Corrupt { .. }), "header of {k}: {e}");
            // A packet of k bytes on each stream the file has (events 0, frames 1, IMU 2).
            for stream in 0..3i32 {
                let mut b = good[..first].to_vec();
                b.extend_from_slice(&stream.to_le_bytes());
                b.extend_from_slice(&k.to_le_bytes());
                b.extend(std::iter::repeat_n(fill, k as usize));
                let e = aedat_err(d.path(), &b);
                assert!(
                    matches!(e, Error::Corrupt { .. }),
                    "packet of {k} on stream {stream}: {e}"
                );
            }
        }
    }
}

#[test]
fn npz_shapes_that_overflow_or_outgrow_their_entry_are_errors_not_panics() {
    use std::io::Write;
    let d = tempfile::tempdir().unwrap();
    let good = d.path().join("good.npz");
    let ev: EventBuffer = (0..20)
        .map(|i| Event {
            t: i,
            x: 1,
            y: 1,
            polarity: Polarity::On,
        })
        .collect();
    dvs_events::npz_rec::write_npz_recording(&good, RES, &ev, &frames(1, 0), &[]).unwrap();
    // Rewrite the `t` array's header with each hostile shape, the rest as written.
    for shape in [
        "(0, 4611686018427387904, 4611686018427387904)",
        "(1000000000000,)",
        "(18446744073709551615, 2)",
    ] {
        let p = d.path().join("hostile.npz");
        let mut zin = zip::ZipArchive::new(std::fs::File::open(&good).unwrap()).unwrap();
        let mut zout = zip::ZipWriter::new(std::fs::File::create(&p).unwrap());
        for i in 0..zin.len() {
            let mut e = zin.by_index(i).unwrap();
            let name = e.name().to_string();
            let mut bytes = Vec::new();
            std::io::Read::read_to_end(&mut e, &mut bytes).unwrap();
            if name.starts_with("t.") {
                let dict =
                    format!("{{'descr': '<i8', 'fortran_order': False, 'shape': {shape}, }}\n");
                let mut h = b"\x93NUMPY\x01\x00".to_vec();
                h.extend_from_slice(&(dict.len() as u16).to_le_bytes());
                h.extend_from_slice(dict.as_bytes());
                // The data as written, none for the shape of no elements.
                if !shape.starts_with("(0,") {
                    h.extend_from_slice(
                        &bytes[10 + u16::from_le_bytes([bytes[8], bytes[9]]) as usize..],
                    );
                }
                bytes = h;
            }
            zout.start_file(name, zip::write::SimpleFileOptions::default())
                .unwrap();
            zout.write_all(&bytes).unwrap();
        }
        zout.finish().unwrap();
        let e = dvs_events::npz_rec::read_npz_recording(&p).unwrap_err();
        assert!(
            matches!(e, Error::Corrupt { .. })
                && e.to_string().contains("hostile.npz")
                && e.to_string().contains("shape"),
            "{shape}: {e}"
        );
    }
    assert!(dvs_events::npz_rec::read_npz_recording(&good).is_ok());
}

#[test]
fn aedat_packet_sizes_are_bounded_by_the_file_and_by_decompression() {
    let d = tempfile::tempdir().unwrap();
    for compression in [Compression::Zstd, Compression::Lz4] {
        let (good, first) = aedat_with_row_events(d.path(), 50, compression, &[]);
        let packet = |payload: &[u8], size: u32| {
            let mut b = good[..first].to_vec();
            b.extend_from_slice(&0i32.to_le_bytes());
            b.extend_from_slice(&size.to_le_bytes());
            b.extend_from_slice(payload);
            b
        };
        // A packet claiming 4 GiB in a file of a few hundred bytes: refused before any
        // allocation.
        let e = aedat_err(d.path(), &packet(&[0; 16], u32::MAX));
        assert!(e.to_string().contains("past the end of the file"), "{e}");
        // 200 MiB of zeros compressed to a few KB: refused at 64 MiB.
        let zeros = std::io::Read::take(std::io::repeat(0), 200 << 20);
        let bomb = match compression {
            Compression::Zstd => zstd::stream::encode_all(zeros, 3).unwrap(),
            _ => {
                let mut w = lz4_flex::frame::FrameEncoder::new(Vec::new());
                std::io::copy(&mut { zeros }, &mut w).unwrap();
                w.finish().unwrap()
            }
        };
        assert!(bomb.len() < 2 << 20, "{}", bomb.len());
        let e = aedat_err(d.path(), &packet(&bomb, bomb.len() as u32));
        assert!(e.to_string().contains("decompresses to more than"), "{e}");
    }
}

#[test]
fn aedat_packets_of_undeclared_streams_are_errors_not_dropped_events() {
    let d = tempfile::tempdir().unwrap();
    let (good, first) = aedat_with_row_events(d.path(), 3000, Compression::None, &[]);
    for id in [7i32, -1, 0x100] {
        let mut b = good.clone();
        b[first..first + 4].copy_from_slice(&id.to_le_bytes());
        let e = aedat_err(d.path(), &b);
        assert!(
            e.to_string()
                .contains(&format!("stream {id}, which the header does not declare")),
            "{id}: {e}"
        );
    }
}

#[test]
fn sensor_sizes_beyond_8192_px_are_refused_by_every_reader() {
    let d = tempfile::tempdir().unwrap();
    let max = Resolution::MAX_SIDE;
    // Events only, one at x = 60000: no sensor size to infer (it allocated 225 MB).
    let rpg = d.path().join("far");
    std::fs::create_dir_all(&rpg).unwrap();
    write(&rpg, "events.txt", "0.1 60000 2 1\n");
    let e = Recording::open(&rpg).unwrap_err();
    assert!(
        e.to_string().contains("60000") && e.to_string().contains("8192"),
        "{e}"
    );
    // An image 70000 px wide gives no sensor size (its width was cut to 16 bits).
    let wide = d.path().join("wide");
    std::fs::create_dir_all(wide.join("images")).unwrap();
    image::GrayImage::new(70_000, 1)
        .save(wide.join("images/0.png"))
        .unwrap();
    write(&wide, "images.txt", "0.0 images/0.png\n");
    write(&wide, "events.txt", "0.1 1 0 1\n");
    let e = Recording::open(&wide).unwrap_err();
    assert!(e.to_string().contains("70000 x 1"), "{e}");
    // AEDAT 4 and npz headers that declare a 40000 x 40000 sensor.
    let big = Resolution::new(40_000, 40_000);
    let ev: EventBuffer = [Event {
        t: 0,
        x: 1,
        y: 1,
        polarity: Polarity::On,
    }]
    .into_iter()
    .collect();
    let a = d.path().join("big.aedat4");
    write_aedat(&a, big, Compression::None, &ev, &[], &[]).unwrap();
    let e = AedatReader::open(&a).unwrap_err();
    assert!(e.to_string().contains("40000 x 40000"), "{e}");
    let z = d.path().join("big.npz");
    dvs_events::npz_rec::write_npz_recording(&z, big, &ev, &[], &[]).unwrap();
    let e = dvs_events::npz_rec::read_npz_recording(&z).unwrap_err();
    assert!(e.to_string().contains(&format!("1..={max}")), "{e}");
    // The largest accepted side reads back.
    assert_eq!(
        Resolution::checked(max.into(), 1),
        Some(Resolution::new(max, 1))
    );
    assert_eq!(Resolution::checked(0, 5), None);
}

#[test]
fn aedat_and_npz_frames_and_imu_are_checked_as_the_rpg_reader_checks_them() {
    let d = tempfile::tempdir().unwrap();
    let ev: EventBuffer = (0..100)
        .map(|i| Event {
            t: i * 10,
            x: 1,
            y: 1,
            polarity: Polarity::On,
        })
        .collect();
    let mut nan_imu = imu(3, 0);
    nan_imu[1].gyro[2] = f32::NAN;
    let mut late_first = frames(3, 0);
    late_first.swap(0, 2);
    let mut small = frames(2, 0);
    small[1].image = Array2::zeros((RES.height as usize - 1, RES.width as usize));
    // The npz writer itself refuses frames of another size than the sensor.
    let cases: [(&str, Vec<Frame>, Vec<ImuSample>, bool); 3] = [
        ("IMU value is not a finite", frames(2, 0), nan_imu, true),
        ("earlier than the previous", late_first, imu(3, 0), true),
        ("like the sensor", small, imu(3, 0), false),
    ];
    for (want, fr, im, npz_writes) in cases {
        let a = d.path().join("case.aedat4");
        write_aedat(&a, RES, Compression::None, &ev, &fr, &im).unwrap();
        let e = Recording::open(&a).unwrap_err().to_string();
        assert!(
            e.contains(want) && e.contains("case.aedat4"),
            "aedat, {want}: {e}"
        );
        let z = d.path().join("case.npz");
        let written = dvs_events::npz_rec::write_npz_recording(&z, RES, &ev, &fr, &im).is_ok();
        assert_eq!(written, npz_writes, "npz writer, {want}");
        if written {
            let e = Recording::open(&z).unwrap_err().to_string();
            assert!(
                e.contains(want) && e.contains("case.npz"),
                "npz, {want}: {e}"
            );
        }
    }
}

#[test]
fn aedat_event_counts_cut_below_the_packet_are_errors_not_dropped_events() {
    let d = tempfile::tempdir().unwrap();
    let (good, first) = aedat_with_row_events(d.path(), 3000, Compression::None, &[]);
    assert_eq!(
        Recording::open(&d.path().join("ok.aedat4"))
            .unwrap()
            .events
            .len(),
        3000
    );
    // The vector length word sits just before the first event (t = 0, x = 0): find it
    // by its value, the packet's event count.
    let size = u32::from_le_bytes(good[first + 4..first + 8].try_into().unwrap()) as usize;
    let payload = &good[first + 8..first + 8 + size];
    let n = (size - 32) / 16;
    let at = payload
        .windows(4)
        .position(|w| u32::from_le_bytes(w.try_into().unwrap()) as usize == n)
        .unwrap();
    for cut in [1557u32, 0] {
        let mut b = good.clone();
        b[first + 8 + at..first + 12 + at].copy_from_slice(&cut.to_le_bytes());
        let e = aedat_err(d.path(), &b);
        assert!(
            e.to_string().contains(&format!("declares {cut} events")),
            "{cut}: {e}"
        );
    }
}

#[test]
fn info_durations_are_never_negative_at_the_ends_of_the_time_range() {
    // Two events at -1e12 s and +1e12 s, within the 2^60 us range: their span does not
    // overflow (events near -2^63 and +2^63 us printed a negative duration).
    let d = tempfile::tempdir().unwrap();
    write(
        d.path(),
        "events.txt",
        "-1000000000000 1 1 1\n1000000000000 2 1 0\n",
    );
    let info = dvs_events::inspect(d.path()).unwrap();
    assert_eq!(info.duration_s(), 2e12);
    write(
        d.path(),
        "events.txt",
        "-9223372036854 1 1 1\n9223372036854 2 1 0\n",
    );
    assert!(dvs_events::inspect(d.path()).is_err());
}

#[test]
fn an_npz_that_expands_far_beyond_its_size_is_refused_before_it_is_read() {
    use std::io::Write;
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("bomb.npz");
    let n: u64 = 80 << 20; // 640 MiB of i64 zeros, a few hundred KB deflated
    let mut z = zip::ZipWriter::new(std::fs::File::create(&p).unwrap());
    let opts = zip::write::SimpleFileOptions::default().large_file(true);
    z.start_file("t.npy", opts).unwrap();
    let dict = format!("{{'descr': '<i8', 'fortran_order': False, 'shape': ({n},), }}\n");
    z.write_all(b"\x93NUMPY\x01\x00").unwrap();
    z.write_all(&(dict.len() as u16).to_le_bytes()).unwrap();
    z.write_all(dict.as_bytes()).unwrap();
    std::io::copy(&mut std::io::Read::take(std::io::repeat(0), 8 * n), &mut z).unwrap();
    z.finish().unwrap();
    assert!(std::fs::metadata(&p).unwrap().len() < 4 << 20);
    let e = dvs_events::npz_rec::read_npz_recording(&p).unwrap_err();
    assert!(e.to_string().contains("zip bomb"), "{e}");
    let e = read_gt_npz(&p, GtOptions::default()).unwrap_err();
    assert!(e.to_string().contains("zip bomb"), "{e}");
}
