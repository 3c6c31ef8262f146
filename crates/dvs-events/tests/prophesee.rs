//! Prophesee RAW (EVT 2.0, EVT 3.0) and DAT: exact round trips (time-base wraps, vectors,
//! the real DAVIS346 recording's events), headers, and a mutation campaign over
//! truncations and flipped bytes that must give errors naming the byte offset, never a
//! panic.
#![allow(clippy::unwrap_used)]

use dvs_events::prophesee::{Encoding, RawReader, parse_header, write_dat, write_raw};
use dvs_events::{EventBuffer, EventSource, Format, Recording, Resolution};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;

const RES: Resolution = Resolution::new(640, 480);

/// Events with gaps that cross EVT 3.0's 2^24 µs and EVT 2.0's 2^34 µs periods (once
/// more than one period at a time), and runs at one time and row that EVT 3.0 packs.
fn events(seed: u64, n: usize, max_t: i64) -> EventBuffer {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut t, mut x, mut y, mut on) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut now = rng.random_range(0..5000i64);
    while t.len() < n {
        match rng.random_range(0..100) {
            0 => now += 1 << 24,
            1 => now += 3 << 24,
            2 if max_t > 1 << 36 => now += 5 << 33,
            _ => now += rng.random_range(0..40),
        }
        now = now.min(max_t);
        let (ry, ron) = (rng.random_range(0..480u16), rng.random_bool(0.5));
        let run = if rng.random_bool(0.3) {
            rng.random_range(2..9)
        } else {
            1
        };
        let mut rx = rng.random_range(0..600u16);
        for _ in 0..run {
            t.push(now);
            x.push(rx);
            y.push(ry);
            on.push(ron);
            rx += rng.random_range(1..4);
        }
    }
    EventBuffer::from_arrays(t, x, y, on).unwrap()
}

fn read(path: &Path) -> (Format, EventBuffer) {
    let r = Recording::open(path).unwrap();
    assert_eq!(r.resolution, RES);
    (r.format, r.events)
}

#[test]
fn raw_and_dat_round_trip_exactly() {
    let d = tempfile::tempdir().unwrap();
    for (enc, name) in [(Encoding::Evt2, "a.raw"), (Encoding::Evt3, "b.raw")] {
        let ev = events(1, 20_000, dvs_events::MAX_TIME_US);
        let p = d.path().join(name);
        write_raw(&p, enc, RES, ev.as_slice()).unwrap();
        let (format, back) = read(&p);
        assert_eq!(format, Format::Raw);
        assert_eq!(back, ev, "{enc:?}");
        let r = RawReader::open(&p).unwrap();
        assert_eq!(r.encoding(), enc);
    }
    // EVT 3.0's vectors make it smaller than one word per event.
    let ev = events(2, 20_000, 1 << 30);
    let (p2, p3) = (d.path().join("v2.raw"), d.path().join("v3.raw"));
    write_raw(&p2, Encoding::Evt2, RES, ev.as_slice()).unwrap();
    write_raw(&p3, Encoding::Evt3, RES, ev.as_slice()).unwrap();
    let size = |p: &Path| std::fs::metadata(p).unwrap().len();
    assert!(
        size(&p3) < size(&p2) / 2 + 20_000 * 2,
        "{} {}",
        size(&p3),
        size(&p2)
    );
    // Reading in small chunks splits words across reads: the same events.
    let mut r = RawReader::open(&p3).unwrap().with_chunk_bytes(7);
    assert_eq!(r.read_all().unwrap(), ev);
    // 20,000 events within one time high period: runs of plain words longer than the
    // decoder's run of slots, cut by chunks too.
    let ev = events(4, 20_000, 4000);
    write_raw(&p3, Encoding::Evt3, RES, ev.as_slice()).unwrap();
    assert_eq!(read(&p3).1, ev);
    let mut r = RawReader::open(&p3).unwrap().with_chunk_bytes(7);
    assert_eq!(r.read_all().unwrap(), ev);
    let dat = d.path().join("c.dat");
    let ev = events(3, 20_000, i64::from(u32::MAX));
    write_dat(&dat, RES, ev.as_slice()).unwrap();
    let (format, back) = read(&dat);
    assert_eq!(format, Format::Dat);
    assert_eq!(back, ev);
    // What a format cannot hold is refused.
    let late = EventBuffer::from_arrays(vec![1 << 33], vec![0], vec![0], vec![true]).unwrap();
    assert!(write_dat(&d.path().join("late.dat"), RES, late.as_slice()).is_err());
    let off = EventBuffer::from_arrays(vec![0], vec![640], vec![0], vec![true]).unwrap();
    assert!(
        write_raw(
            &d.path().join("off.raw"),
            Encoding::Evt3,
            RES,
            off.as_slice()
        )
        .is_err()
    );
}

#[test]
fn the_real_recording_round_trips_through_raw_and_dat() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/davis346-street-1200ms.aedat4");
    if !src.exists() {
        eprintln!("skipped: {} is absent", src.display());
        return;
    }
    let rec = Recording::open(&src).unwrap();
    let t0 = rec.events.timestamps()[0];
    let shifted: Vec<i64> = rec.events.timestamps().iter().map(|t| t - t0).collect();
    let s = rec.events.as_slice();
    let ev = EventBuffer::from_arrays(shifted, s.x.to_vec(), s.y.to_vec(), s.on.to_vec()).unwrap();
    let d = tempfile::tempdir().unwrap();
    for enc in [Encoding::Evt2, Encoding::Evt3] {
        let p = d.path().join("real.raw");
        write_raw(&p, enc, rec.resolution, ev.as_slice()).unwrap();
        let back = Recording::open(&p).unwrap();
        assert_eq!(back.resolution, rec.resolution);
        assert_eq!(back.events, ev, "{enc:?}");
    }
    let p = d.path().join("real.dat");
    write_dat(&p, rec.resolution, ev.as_slice()).unwrap();
    assert_eq!(Recording::open(&p).unwrap().events, ev);
}

#[test]
fn headers_give_the_encoding_and_resolution() {
    let p = Path::new("h.raw");
    let h = parse_header(p, b"% camera_integrator_name Prophesee\n% evt 3.0\n% format EVT3;height=720;width=1280\n% end\n\x00\x80").unwrap();
    assert_eq!(h.encoding, Some(Encoding::Evt3));
    assert_eq!(h.resolution, Some(Resolution::new(1280, 720)));
    assert_eq!(&b"% camera_integrator_name Prophesee\n% evt 3.0\n% format EVT3;height=720;width=1280\n% end\n"[..].len(), &h.len);
    let h = parse_header(p, b"% evt 2.0\n% geometry 640x480\n\x00\x00\x00\x80").unwrap();
    assert_eq!(h.encoding, Some(Encoding::Evt2));
    assert_eq!(h.resolution, Some(RES));
    assert_eq!(h.len, 29);
    let h = parse_header(p, b"% Version 2\n% Height 240\n% Width 304\n\x0c\x08").unwrap();
    assert_eq!(
        (h.encoding, h.resolution),
        (None, Some(Resolution::new(304, 240)))
    );
    let e = parse_header(p, b"% geometry 99999x10\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("99999"), "{e}");
    // A RAW file whose header names no resolution, or no encoding, says what is missing.
    let d = tempfile::tempdir().unwrap();
    let q = d.path().join("nores.raw");
    std::fs::write(&q, b"% evt 3.0\n% end\n\x00\x80").unwrap();
    let e = Recording::open(&q).unwrap_err().to_string();
    assert!(e.contains("resolution"), "{e}");
    let q = d.path().join("noenc.raw");
    std::fs::write(&q, b"% geometry 10x10\n% end\n\x00\x80").unwrap();
    let e = Recording::open(&q).unwrap_err().to_string();
    assert!(e.contains("encoding"), "{e}");
}

#[test]
fn reserved_words_off_sensor_events_and_truncations_name_the_byte_offset() {
    let d = tempfile::tempdir().unwrap();
    let head = b"% evt 3.0\n% format EVT3;height=480;width=640\n% end\n";
    let case = |name: &str, words: &[u16]| {
        let p = d.path().join(name);
        let mut b = head.to_vec();
        for w in words {
            b.extend_from_slice(&w.to_le_bytes());
        }
        std::fs::write(&p, b).unwrap();
        Recording::open(&p).unwrap_err().to_string()
    };
    let at = |k: usize| format!("byte offset {}", head.len() + 2 * k);
    let e = case("reserved.raw", &[0x8000, 0x6000, 0x0001, 0xB000]);
    assert!(e.contains(&at(3)) && e.contains("reserved"), "{e}");
    let e = case("off.raw", &[0x8000, 0x6000, 0x0001, 0x2000 | 700]);
    assert!(e.contains(&at(3)) && e.contains("outside"), "{e}");
    let e = case("off-y.raw", &[0x8000, 0x6000, 500, 0x2001]);
    assert!(e.contains(&at(3)) && e.contains("outside"), "{e}");
    let p = d.path().join("odd.raw");
    let mut b = head.to_vec();
    b.extend_from_slice(&[0x00, 0x80, 0x01]);
    std::fs::write(&p, b).unwrap();
    let e = Recording::open(&p).unwrap_err().to_string();
    assert!(e.contains(&at(1)) && e.contains("trailing"), "{e}");
    // Events before the first time high word have no time base: skipped.
    let p = d.path().join("early.raw");
    let mut b = head.to_vec();
    for w in [0x0001u16, 0x2005, 0x8000, 0x6007, 0x2006] {
        b.extend_from_slice(&w.to_le_bytes());
    }
    std::fs::write(&p, b).unwrap();
    let mut r = RawReader::open(&p).unwrap();
    let ev = r.read_all().unwrap();
    assert_eq!(
        (ev.len(), ev.timestamps()[0], r.skipped_before_time()),
        (1, 7, 1)
    );
}

#[test]
fn mutated_raw_and_dat_files_give_errors_not_panics() {
    let d = tempfile::tempdir().unwrap();
    let ev = events(4, 3000, 1 << 28);
    let mut inputs = Vec::new();
    for (enc, name) in [(Encoding::Evt2, "m2.raw"), (Encoding::Evt3, "m3.raw")] {
        let p = d.path().join(name);
        write_raw(&p, enc, RES, ev.as_slice()).unwrap();
        inputs.push(p);
    }
    let p = d.path().join("m.dat");
    write_dat(&p, RES, ev.as_slice()).unwrap();
    inputs.push(p);
    let mut rng = ChaCha8Rng::seed_from_u64(30);
    let (mut ok, mut err) = (0usize, 0usize);
    for src in &inputs {
        let bytes = std::fs::read(src).unwrap();
        let mutant = src.with_extension(format!(
            "mutant.{}",
            src.extension().unwrap().to_str().unwrap()
        ));
        for k in 0..600 {
            let mut b = bytes.clone();
            if k % 3 == 0 {
                b.truncate(rng.random_range(0..bytes.len()));
            } else {
                for _ in 0..rng.random_range(1..6) {
                    let i = rng.random_range(0..b.len());
                    b[i] ^= 1 << rng.random_range(0..8);
                }
            }
            std::fs::write(&mutant, &b).unwrap();
            match Recording::open(&mutant) {
                Ok(_) => ok += 1,
                Err(e) => {
                    err += 1;
                    let _ = e.to_string();
                }
            }
            let _ = dvs_events::inspect(&mutant);
        }
    }
    eprintln!("prophesee mutants: {ok} opened, {err} refused");
    assert!(err > 100, "corruptions are caught: {err}");
}
