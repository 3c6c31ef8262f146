//! Representation building throughput (events/s, median, one thread) on a generated
//! 346 x 260 stream cut in 50 ms windows; the reference is one pass over the same events
//! accumulating a count image with no polarity or time logic (a memory-bound floor).
//!
//! `cargo bench -p dvs-events --bench representations`

mod common;
use common::{median_s, report};
use dvs_events::repr::{self, SpikeMode, VoxelTime};
use dvs_events::{Resolution, synthetic};

/// Median time of building `f` over every window.
fn timed(runs: usize, windows: &[(i64, i64)], f: impl Fn(i64, i64) -> f32) -> f64 {
    median_s(runs, || windows.iter().map(|&(a, b)| f(a, b)).sum::<f32>())
}

fn main() {
    let res = Resolution::DAVIS346;
    let s = synthetic::moving_bars(res, 20_000_000, 2.0, 40_000, 5);
    let ev = &s.events;
    let n = ev.len();
    println!("generated stream: {n} events, windows of 50 ms");
    let all_windows: Vec<(i64, i64)> = (0..400).map(|k| (k * 50_000, (k + 1) * 50_000)).collect();
    let windows = &all_windows;
    let floor = median_s(7, || {
        let mut img = vec![0u32; res.pixels()];
        let sl = ev.as_slice();
        for i in 0..sl.len() {
            img[sl.y[i] as usize * res.width as usize + sl.x[i] as usize] += 1;
        }
        img[0]
    });
    let spikes = |a, b| {
        let w = ev.time_range(a, b);
        repr::spike_tensor(w, res, a, 50, 1000, SpikeMode::Binary).map_or(0.0, |t| t[[0, 0, 0, 0]])
    };
    let r = ("count-image floor", floor);
    report(
        "spike tensor [50, 2, 260, 346] per window",
        n,
        timed(5, windows, spikes),
        Some(r),
    );
    let voxel = |a, b| {
        let w = ev.time_range(a, b);
        repr::voxel_grid(w, res, 5, VoxelTime::Window { t0: a, t1: b })
            .map_or(0.0, |t| t[[0, 0, 0]])
    };
    report(
        "voxel grid [5, 260, 346] per window",
        n,
        timed(7, windows, voxel),
        Some(r),
    );
    // One grid over the whole stream: the accumulation itself, without a fresh grid's
    // page faults every 50 ms.
    let whole = median_s(7, || {
        repr::voxel_grid(ev.as_slice(), res, 5, VoxelTime::EventSpan).map_or(0.0, |t| t[[0, 0, 0]])
    });
    report("voxel grid [5, 260, 346], whole stream", n, whole, Some(r));
    let counts = |a, b| repr::count_image(ev.time_range(a, b), res).map_or(0.0, |t| t[[0, 0, 0]]);
    report(
        "count image [2, 260, 346] per window",
        n,
        timed(7, windows, counts),
        Some(r),
    );
    // The allocating form above pays page faults for a fresh 36 MB tensor per window;
    // a loop over slices reuses one tensor: fill, use, clear the touched cells.
    let mut buf = ndarray::Array4::<f32>::zeros((50, 2, res.height as usize, res.width as usize));
    let reuse = median_s(7, || {
        let mut acc = 0.0;
        for &(a, b) in windows {
            let w = ev.time_range(a, b);
            let _ = repr::spike_tensor_into(&mut buf, w, a, 1000, SpikeMode::Binary);
            acc += buf[[0, 0, 0, 0]];
            let _ = repr::spike_tensor_clear(&mut buf, w, a, 1000);
        }
        acc
    });
    report(
        "spike tensor, reused buffer (fill + clear)",
        n,
        reuse,
        Some(r),
    );
    let mut hpf = repr::HighPassFilter::new(res, 20.0, 0);
    let t = median_s(7, || hpf.update(ev.as_slice()).is_ok());
    report("high-pass filter update", n, t, Some(r));
}
