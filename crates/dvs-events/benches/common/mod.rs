//! Timing helpers shared by the bench binaries: medians of repeated runs.
#![allow(dead_code)]

use std::time::Instant;

/// Median wall time in seconds of `runs` calls of `f` (after one warm-up call).
pub fn median_s<T>(runs: usize, mut f: impl FnMut() -> T) -> f64 {
    std::hint::black_box(f());
    let mut v: Vec<f64> = (0..runs.max(1))
        .map(|_| {
            let t = Instant::now();
            std::hint::black_box(f());
            t.elapsed().as_secs_f64()
        })
        .collect();
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Prints one row: name, items/s, and the ratio to a reference measured in the same run.
pub fn report(name: &str, items: usize, secs: f64, reference: Option<(&str, f64)>) {
    let rate = items as f64 / secs;
    match reference {
        Some((rn, rs)) => println!(
            "{name:<44} {:>9.2} M events/s   ({:.2}x of {rn}: {:.2} M/s)",
            rate / 1e6,
            rs / secs,
            items as f64 / rs / 1e6
        ),
        None => println!("{name:<44} {:>9.2} M events/s", rate / 1e6),
    }
}

pub fn shared_data() -> Option<std::path::PathBuf> {
    let d = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data");
    d.join("davis346-street/events.txt").exists().then_some(d)
}
