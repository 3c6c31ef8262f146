//! Simulates one second of each preset at 346 x 260 and prints event counts and speed.
//! `cargo run --release -p dvs-sim --example presets`
fn main() {
    let only = std::env::args().nth(1);
    for name in dvs_sim::presets::PRESETS
        .into_iter()
        .filter(|n| only.as_deref().is_none_or(|o| o == *n))
    {
        let scene = dvs_sim::presets::preset(name, 346, 260, 1).expect("preset");
        let t = std::time::Instant::now();
        let sim =
            dvs_sim::Simulation::run(scene, &dvs_sim::SensorConfig::default(), 1.0).expect("sim");
        let s = t.elapsed().as_secs_f64();
        println!(
            "{name:<14} {:>9} events {:>5} steps {:>3} frames {:>6.2} s  {:>6.2} M ev/s  ON {:.2}",
            sim.events.len(),
            sim.steps,
            sim.frames.len(),
            s,
            sim.events.len() as f64 / s / 1e6,
            sim.events.as_slice().count_on() as f64 / sim.events.len().max(1) as f64
        );
    }
}
