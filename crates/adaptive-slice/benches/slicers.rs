//! Slicer throughput (events/s, median of runs, one thread) on the real DAVIS346 recording
//! and on a high-rate simulated stream (`driving` at 346 x 260). The adaptive slicer's
//! hashing is also measured the paper's way — a full rustdct 2-D DCT of the virtual frame
//! every millisecond — against the incremental 64-coefficient update it uses, on the same
//! events in the same run.
//!
//! `cargo bench -p adaptive-slice --bench slicers`

use adaptive_slice::dct::{HighFreqDct, full_dct_block, hash_of};
use adaptive_slice::*;
use dvs_events::{EventBuffer, Resolution};
use std::time::Instant;

fn median<T>(runs: usize, mut f: impl FnMut() -> T) -> f64 {
    std::hint::black_box(f());
    let mut v: Vec<f64> = (0..runs)
        .map(|_| {
            let t = Instant::now();
            std::hint::black_box(f());
            t.elapsed().as_secs_f64()
        })
        .collect();
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn slicers(res: Resolution) -> Vec<Box<dyn Slicer>> {
    let e = |r: Result<Box<dyn Slicer>>| r.expect("slicer");
    vec![
        e(ConstantTime::new(10_000).map(|s| Box::new(s) as Box<dyn Slicer>)),
        e(ConstantCount::new(5_000).map(|s| Box::new(s) as Box<dyn Slicer>)),
        e(AreaEventNumber::new(res, 32, 700).map(|s| Box::new(s) as Box<dyn Slicer>)),
        e(Atsltd::new(res, AtsltdConfig::default()).map(|s| Box::new(s) as Box<dyn Slicer>)),
        e(Adaptive::new(res, AdaptiveConfig::default()).map(|s| Box::new(s) as Box<dyn Slicer>)),
        e(Motion::new(res, MotionConfig::default()).map(|s| Box::new(s) as Box<dyn Slicer>)),
    ]
}

fn run(label: &str, ev: &EventBuffer, res: Resolution, rate: f64) {
    println!(
        "{label}: {} events, {:.2} M events/s of sensor time",
        ev.len(),
        rate / 1e6
    );
    for i in 0..slicers(res).len() {
        let t = median(5, || {
            let mut s = slicers(res).remove(i);
            slice_all(s.as_mut(), ev.as_slice())
                .map(|v| v.len())
                .unwrap_or(0)
        });
        let name = slicers(res)[i].name();
        println!(
            "  {name:<18} {:>8.2} M events/s  ({:.0}x real time)",
            ev.len() as f64 / t / 1e6,
            ev.len() as f64 / t / rate
        );
    }
    // Hashing: incremental 64 coefficients vs a full DCT of the frame every 1 ms step.
    let (t0, t1) = ev.as_slice().time_span().unwrap_or((0, 0));
    let steps = ((t1 - t0) / 1000 + 1).min(2000);
    let inc = median(3, || {
        let mut d = HighFreqDct::new(res).expect("dct");
        let mut acc = 0u64;
        for k in 0..steps {
            for e in ev.time_range(t0 + k * 1000, t0 + (k + 1) * 1000).iter() {
                d.add(e.x as usize, e.y as usize, 1.0);
            }
            acc ^= d.hash();
        }
        acc
    });
    let full = median(3, || {
        let mut frame = vec![0f32; res.pixels()];
        let mut acc = 0u64;
        for k in 0..steps {
            for e in ev.time_range(t0 + k * 1000, t0 + (k + 1) * 1000).iter() {
                frame[e.y as usize * res.width as usize + e.x as usize] += 1.0;
            }
            acc ^= hash_of(&full_dct_block(&frame, res));
        }
        acc
    });
    let n = ev.time_range(t0, t0 + steps * 1000).len() as f64;
    println!(
        "  hash per 1 ms step: incremental {:.2} M events/s, full rustdct {:.3} M events/s ({:.0}x faster incrementally)",
        n / inc / 1e6,
        n / full / 1e6,
        full / inc
    );
}

fn main() {
    let data = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/davis346-street");
    if data.is_dir() {
        let rec = dvs_events::Recording::open(&data).expect("real recording");
        let span = rec
            .events
            .as_slice()
            .time_span()
            .map_or(1.0, |(a, b)| (b - a) as f64 * 1e-6);
        run(
            "real DAVIS346 street",
            &rec.events,
            rec.resolution,
            rec.events.len() as f64 / span,
        );
    } else {
        println!("SKIPPED real-data rows: {} not found", data.display());
    }
    let res = Resolution::DAVIS346;
    let scene = dvs_sim::presets::preset("driving", 346, 260, 1).expect("preset");
    let sim = dvs_sim::Simulation::run(scene, &dvs_sim::SensorConfig::default(), 0.5).expect("sim");
    run(
        "simulated driving",
        &sim.events,
        res,
        sim.events.len() as f64 / 0.5,
    );
}
