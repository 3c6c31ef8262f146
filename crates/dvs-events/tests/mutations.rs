//! Seeded mutation campaign over the binary formats (issue 30): thousands of corrupted
//! copies of small valid AEDAT 4 (uncompressed, LZ4, zstd) and npz recordings, each opened
//! with `inspect` (the streaming path of `spikeflow info`) and `Recording::open` (the whole
//! load). Every one must give `Ok` or an `Err`: no panic, no abort. Prints the campaign's
//! outcomes, slowest input and peak memory.
#![allow(clippy::unwrap_used)]

use dvs_events::aedat::{Compression, write_aedat};
use dvs_events::{Event, EventBuffer, Frame, ImuSample, Polarity, Recording, Resolution};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;
use std::time::{Duration, Instant};

const RES: Resolution = Resolution::new(40, 30);
const MUTANTS: usize = 2000;

fn valid_inputs(dir: &Path) -> Vec<(&'static str, std::path::PathBuf)> {
    let ev: EventBuffer = (0..3000)
        .map(|i| Event {
            t: i * 7,
            x: (i % 40) as u16,
            y: (i / 40 % 30) as u16,
            polarity: if i % 3 == 0 {
                Polarity::On
            } else {
                Polarity::Off
            },
        })
        .collect();
    let frames: Vec<Frame> = (0..3)
        .map(|k| Frame {
            t: k * 7000,
            exposure: Some((k * 7000 - 100, k * 7000)),
            image: ndarray::Array2::from_shape_fn((30, 40), |(y, x)| {
                (x * 5 + y * 3 + k as usize) as u8
            }),
        })
        .collect();
    let imu: Vec<ImuSample> = (0..10)
        .map(|k| ImuSample {
            t: k * 2000,
            accel: [0.1, 0.2, 9.8],
            gyro: [0.01, 0.0, -0.02],
        })
        .collect();
    let mut out = Vec::new();
    for (name, c) in [
        ("aedat4 uncompressed", Compression::None),
        ("aedat4 lz4", Compression::Lz4),
        ("aedat4 zstd", Compression::Zstd),
    ] {
        let p = dir.join(format!("{}.aedat4", name.replace(' ', "-")));
        write_aedat(&p, RES, c, &ev, &frames, &imu).unwrap();
        out.push((name, p));
    }
    let p = dir.join("rec.npz");
    dvs_events::npz_rec::write_npz_recording(&p, RES, &ev, &frames, &imu).unwrap();
    out.push(("npz", p));
    out
}

/// One seeded corruption of `good`: byte flips, a truncation, an extreme 4- or 8-byte
/// field, inserted or duplicated bytes.
fn mutate(good: &[u8], rng: &mut ChaCha8Rng) -> Vec<u8> {
    let mut b = good.to_vec();
    for _ in 0..rng.random_range(1..=3) {
        let at = rng.random_range(0..b.len().max(1));
        match rng.random_range(0..6) {
            0 => {
                for _ in 0..rng.random_range(1..=8) {
                    let i = rng.random_range(0..b.len().max(1));
                    if let Some(v) = b.get_mut(i) {
                        *v ^= rng.random::<u8>() | 1;
                    }
                }
            }
            1 => b.truncate(at),
            2 => {
                let v: u32 = [
                    0,
                    1,
                    11,
                    12,
                    0x7FFF_FFFF,
                    0x8000_0000,
                    u32::MAX,
                    rng.random(),
                ][rng.random_range(0..8)];
                for (k, byte) in v.to_le_bytes().into_iter().enumerate() {
                    if let Some(x) = b.get_mut(at + k) {
                        *x = byte;
                    }
                }
            }
            3 => {
                let v: i64 = [i64::MAX, i64::MIN, -1, 1 << 62][rng.random_range(0..4)];
                for (k, byte) in v.to_le_bytes().into_iter().enumerate() {
                    if let Some(x) = b.get_mut(at + k) {
                        *x = byte;
                    }
                }
            }
            4 => {
                let n = rng.random_range(1..64);
                let junk: Vec<u8> = (0..n).map(|_| rng.random()).collect();
                b.splice(at.min(b.len())..at.min(b.len()), junk);
            }
            _ => {
                let end = (at + rng.random_range(1..256)).min(b.len());
                let chunk = b[at.min(end)..end].to_vec();
                b.splice(end..end, chunk);
            }
        }
    }
    b
}

#[test]
fn thousands_of_corrupt_recordings_give_errors_never_panics() {
    let d = tempfile::tempdir().unwrap();
    // A panic inside a reader is caught and counted; keep its message off the output.
    std::panic::set_hook(Box::new(|_| {}));
    let (mut report, mut failed) = (Vec::new(), Vec::new());
    for (name, path) in valid_inputs(d.path()) {
        let good = std::fs::read(&path).unwrap();
        let ext = path.extension().unwrap().to_string_lossy().to_string();
        let target = d.path().join(format!("mutant.{ext}"));
        let mut rng = ChaCha8Rng::seed_from_u64(0x5eed ^ good.len() as u64);
        let (mut ok, mut err, mut panics) = (0, 0, Vec::new());
        let mut slowest = Duration::ZERO;
        for m in 0..MUTANTS {
            std::fs::write(&target, mutate(&good, &mut rng)).unwrap();
            let start = Instant::now();
            let run = std::panic::catch_unwind(|| {
                let a = dvs_events::inspect(&target).map(|_| ());
                let b = Recording::open(&target).map(|_| ());
                a.and(b)
            });
            slowest = slowest.max(start.elapsed());
            match run {
                Ok(Ok(())) => ok += 1,
                Ok(Err(_)) => err += 1,
                Err(_) => panics.push(m),
            }
        }
        report.push(format!(
            "{name}: {MUTANTS} mutants of {} bytes: {ok} read, {err} errors, {} panics; slowest {:.1} ms",
            good.len(),
            panics.len(),
            slowest.as_secs_f64() * 1e3
        ));
        if !panics.is_empty() {
            failed.push(format!("{name}: mutants {panics:?} panicked"));
        }
    }
    let _ = std::panic::take_hook();
    let peak = std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM"))
                .map(str::to_string)
        })
        .unwrap_or_default();
    println!("{}\npeak memory {peak}", report.join("\n"));
    assert!(failed.is_empty(), "{}", failed.join("\n"));
}
