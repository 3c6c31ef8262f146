//! Adaptive slice durations in slow and fast phases of the speed-change preset, for each
//! hash reading (a development aid: `cargo run --release -p adaptive-slice --example trace`).
use adaptive_slice::dct::{Block, HashConfig};
use adaptive_slice::{Adaptive, AdaptiveConfig, slice_all};
fn main() {
    let res = dvs_events::Resolution::new(160, 120);
    let scene = dvs_sim::presets::preset("speed-change", 160, 120, 3).expect("preset");
    let sim = dvs_sim::Simulation::run(scene, &dvs_sim::SensorConfig::default(), 1.0).expect("sim");
    for (fit, refw) in [(30_000, 30_000), (200_000, 50_000), (500_000, 100_000)] {
        for (block, grid) in [
            (Block::Highest, None),
            (Block::Lowest, Some(32)),
            (Block::Lowest, Some(16)),
        ] {
            {
                let cfg = AdaptiveConfig {
                    hash: HashConfig { block, grid },
                    fit_window_us: fit,
                    reference_window_us: refw,
                    ..Default::default()
                };
                let mut a = Adaptive::new(res, cfg).expect("slicer");
                let out = slice_all(&mut a, sim.events.as_slice()).expect("slices");
                let mean = |lo: i64, hi: i64| {
                    let d: Vec<f64> = out
                        .iter()
                        .filter(|s| s.t0 >= lo && s.t1 <= hi)
                        .map(|s| s.duration_us() as f64)
                        .collect();
                    d.iter().sum::<f64>() / d.len().max(1) as f64 / 1000.0
                };
                println!(
                    "fit {fit} ref {refw} {block:?} grid {grid:?}: {} slices, slow {:.1} ms, fast {:.1} ms, slow again {:.1} ms, updates {}",
                    out.len(),
                    mean(100_000, 380_000),
                    mean(420_000, 580_000),
                    mean(620_000, 980_000),
                    a.interval_updates
                );
            }
        }
    }
}
