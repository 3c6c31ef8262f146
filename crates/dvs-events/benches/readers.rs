//! Reader throughput (events/s, median of repeated runs, one thread) on the real DAVIS346
//! recording and on a large generated stream. Each row also gives the ratio to a
//! reference measured in the same run: for text, scanning the file's lines with
//! `str::split_whitespace` + `f64`/`u16` parsing (the obvious implementation); for
//! binary formats, reading the file's bytes (I/O bound).
//!
//! `cargo bench -p dvs-events --bench readers [--features hdf5]`
//!
//! Issue 34's bar: the EVT 3.0 reader at 100 M events/s or more on one thread.

mod common;
use common::{median_s, report, shared_data};
use dvs_events::aedat::{AedatReader, Compression, write_aedat};
use dvs_events::rpg::{RpgReader, write_rpg};
use dvs_events::{EventBuffer, EventSource, Resolution, synthetic};
use std::path::Path;

fn read_all(src: &mut dyn EventSource) -> usize {
    let mut b = EventBuffer::new();
    let mut n = 0;
    while let Ok(k) = src.read_chunk(&mut b) {
        if k == 0 {
            break;
        }
        n += k;
    }
    n
}

fn naive_text(path: &Path) -> usize {
    let s = std::fs::read_to_string(path).unwrap_or_default();
    let mut n = 0usize;
    for l in s.lines() {
        let mut it = l.split_whitespace();
        let t: f64 = it.next().and_then(|v| v.parse().ok()).unwrap_or(0.0);
        let x: u16 = it.next().and_then(|v| v.parse().ok()).unwrap_or(0);
        let y: u16 = it.next().and_then(|v| v.parse().ok()).unwrap_or(0);
        let p: i8 = it.next().and_then(|v| v.parse().ok()).unwrap_or(0);
        std::hint::black_box((t, x, y, p));
        n += 1;
    }
    n
}

fn main() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let res = Resolution::DAVIS346;
    // A large stream: 20 s of bars with noise at 346 x 260 (about 5 M events).
    let big = synthetic::moving_bars(res, 20_000_000, 2.0, 40_000, 3);
    println!("generated stream: {} events", big.events.len());

    if let Some(d) = shared_data() {
        let dir = d.join("davis346-street");
        let n = read_all(&mut RpgReader::open(&dir, None).expect("open"));
        let ours = median_s(15, || {
            read_all(&mut RpgReader::open(&dir, None).expect("open"))
        });
        let refr = median_s(15, || naive_text(&dir.join("events.txt")));
        report(
            "RPG text, real DAVIS346 (78,830 ev)",
            n,
            ours,
            Some(("naive split+parse", refr)),
        );
        let f = d.join("davis346-street-1200ms.aedat4");
        let n = read_all(&mut AedatReader::open(&f).expect("open"));
        let ours = median_s(15, || read_all(&mut AedatReader::open(&f).expect("open")));
        let refr = median_s(15, || std::fs::read(&f).map(|b| b.len()).unwrap_or(0));
        report(
            "AEDAT 4 LZ4, real DAVIS346 (41,309 ev)",
            n,
            ours,
            Some(("file read", refr)),
        );
    } else {
        println!("SKIPPED real-data rows: ../shared/data not found");
    }

    let rdir = tmp.path().join("big-rpg");
    write_rpg(&rdir, &big.events, &[], &[], dvs_events::Overwrite::Replace).expect("write rpg");
    let n = big.events.len();
    let ours = median_s(5, || {
        read_all(&mut RpgReader::open(&rdir, Some(res)).expect("open"))
    });
    let refr = median_s(5, || naive_text(&rdir.join("events.txt")));
    report(
        "RPG text, generated",
        n,
        ours,
        Some(("naive split+parse", refr)),
    );

    for (c, name) in [
        (Compression::Lz4, "LZ4"),
        (Compression::Zstd, "zstd"),
        (Compression::None, "none"),
    ] {
        let f = tmp.path().join(format!("big-{name}.aedat4"));
        write_aedat(&f, res, c, &big.events, &[], &[]).expect("write aedat");
        let ours = median_s(5, || read_all(&mut AedatReader::open(&f).expect("open")));
        let refr = median_s(5, || std::fs::read(&f).map(|b| b.len()).unwrap_or(0));
        report(
            &format!("AEDAT 4 {name}, generated"),
            n,
            ours,
            Some(("file read", refr)),
        );
    }

    // Prophesee RAW and DAT of the same stream, beside the AEDAT 4 rows above.
    use dvs_events::prophesee::{DatReader, Encoding, RawReader, write_dat, write_raw};
    for (enc, name) in [(Encoding::Evt3, "EVT 3.0"), (Encoding::Evt2, "EVT 2.0")] {
        let f = tmp.path().join(format!("big-{name}.raw").replace(' ', ""));
        write_raw(&f, enc, res, big.events.as_slice()).expect("write raw");
        let ours = median_s(5, || read_all(&mut RawReader::open(&f).expect("open")));
        let refr = median_s(5, || std::fs::read(&f).map(|b| b.len()).unwrap_or(0));
        report(
            &format!("Prophesee RAW {name}, generated"),
            n,
            ours,
            Some(("file read", refr)),
        );
    }
    let f = tmp.path().join("big.dat");
    write_dat(&f, res, big.events.as_slice()).expect("write dat");
    let ours = median_s(5, || {
        read_all(&mut DatReader::open(&f, None).expect("open"))
    });
    let refr = median_s(5, || std::fs::read(&f).map(|b| b.len()).unwrap_or(0));
    report(
        "Prophesee DAT, generated",
        n,
        ours,
        Some(("file read", refr)),
    );

    #[cfg(feature = "hdf5")]
    {
        use dvs_events::mvsec::{Camera, MvsecReader, hdf5, write_mvsec_data};
        let f = tmp.path().join("big_data.hdf5");
        write_mvsec_data(&f, Camera::Left, res, &big.events, &[], &[]).expect("write mvsec");
        let ours = median_s(5, || {
            read_all(&mut MvsecReader::open(&f, Camera::Left).expect("open"))
        });
        let refr = median_s(5, || {
            let file = hdf5::File::open(&f).expect("open");
            let d = file.dataset("davis/left/events").expect("events");
            d.read_raw::<f64>().map(|v| v.len()).unwrap_or(0)
        });
        report(
            "MVSEC HDF5, generated",
            n,
            ours,
            Some(("raw HDF5 read of (N,4) f64", refr)),
        );
        // The same rows read by 2^18-row hyperslabs instead of the default 2^16.
        let big_slabs = median_s(5, || {
            read_all(
                &mut MvsecReader::open(&f, Camera::Left)
                    .expect("open")
                    .with_chunk_size(1 << 18),
            )
        });
        report(
            "MVSEC HDF5, generated, 2^18-row hyperslabs",
            n,
            big_slabs,
            Some(("raw HDF5 read", refr)),
        );
        // Reference split: the hyperslab reads alone, without conversion.
        let slabs_only = median_s(5, || {
            let file = hdf5::File::open(&f).expect("open");
            let d = file.dataset("davis/left/events").expect("events");
            let total = d.shape()[0];
            let mut k = 0;
            let mut sum = 0usize;
            while k < total {
                let e = (k + (1 << 16)).min(total);
                let a: ndarray::Array2<f64> = d.read_slice_2d(ndarray::s![k..e, ..]).expect("slab");
                sum += a.len();
                k = e;
            }
            sum
        });
        report(
            "  hyperslab reads alone (2^16 rows)",
            n,
            slabs_only,
            Some(("raw HDF5 read", refr)),
        );
    }
    #[cfg(not(feature = "hdf5"))]
    println!("SKIPPED MVSEC row: build with --features hdf5");
}
