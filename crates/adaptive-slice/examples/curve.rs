//! Similarity curves s(Δt) of single long slices (max length forced, no cutting) at a
//! slow and a fast moment of the speed-change preset (a development aid).
use adaptive_slice::dct::{Block, HashConfig};
use adaptive_slice::{Adaptive, AdaptiveConfig, Slicer};
fn main() {
    let res = dvs_events::Resolution::new(160, 120);
    let scene = dvs_sim::presets::preset("speed-change", 160, 120, 3).expect("preset");
    let sim = dvs_sim::Simulation::run(scene, &dvs_sim::SensorConfig::default(), 1.0).expect("sim");
    for (block, grid) in [(Block::Highest, None), (Block::Lowest, Some(32))] {
        for t0 in [200_000i64, 450_000] {
            // Samples larger than the slice: no interval, so the slice just grows.
            let cfg = AdaptiveConfig {
                hash: HashConfig { block, grid },
                samples: 1000,
                max_slice_us: 1_000_000,
                ..Default::default()
            };
            let mut a = Adaptive::new(res, cfg).expect("slicer");
            let mut out = Vec::new();
            // Warm the reference on the 30 ms before t0, then start a fresh slicer state by flushing.
            a.push(sim.events.time_range(t0 - 30_000, t0), &mut out)
                .expect("push");
            a.flush(&mut out).expect("flush");
            let refpx = a.reference_pixels();
            a.push(sim.events.time_range(t0, t0 + 30_000), &mut out)
                .expect("push");
            let s: Vec<String> = a.similarities().iter().map(|v| format!("{v:.2}")).collect();
            println!(
                "{block:?} {grid:?} t0 {t0}: reference {refpx} px; s = {}",
                s.join(" ")
            );
        }
    }
}
