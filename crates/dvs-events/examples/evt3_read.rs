//! Reads the reader bench's generated stream (3.9 M events of moving bars at 346 x 260)
//! as an EVT 3.0 RAW file, N times (default 1), and prints events per second: a fixed
//! workload for counting the decoder's instructions,
//!
//! `cargo build --release -p dvs-events --example evt3_read &&
//!  valgrind --tool=callgrind target/release/examples/evt3_read`
//!
//! (the stream is written before the reads and counted with them).

use dvs_events::prophesee::{Encoding, RawReader, write_raw};
use dvs_events::{EventBuffer, EventSource, Resolution, synthetic};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let reps: usize = std::env::args().nth(1).map_or(Ok(1), |s| s.parse())?;
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("bars.raw");
    let res = Resolution::DAVIS346;
    let big = synthetic::moving_bars(res, 20_000_000, 2.0, 40_000, 3);
    write_raw(&path, Encoding::Evt3, res, big.events.as_slice())?;
    for _ in 0..reps {
        let t0 = std::time::Instant::now();
        let mut r = RawReader::open(&path)?;
        let mut buf = EventBuffer::new();
        let mut n = 0;
        loop {
            let k = r.read_chunk(&mut buf)?;
            if k == 0 {
                break;
            }
            n += k;
        }
        let s = t0.elapsed().as_secs_f64();
        println!(
            "{n} events in {s:.4} s: {:.1} M events/s",
            n as f64 / s / 1e6
        );
    }
    Ok(())
}
