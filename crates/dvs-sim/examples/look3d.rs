//! Renders each 3-D preset at a few times to PNG and simulates it, printing its event
//! rate (render cost per preset: the `render_cost` example):
//! `cargo run --release -p dvs-sim --example look3d -- OUT_DIR [WIDTH HEIGHT SECS]`.
use dvs_sim::{SensorConfig, Simulation, World};
use std::path::PathBuf;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let out = PathBuf::from(args.get(1).map_or("look3d", String::as_str));
    let num = |i: usize, d: f64| args.get(i).and_then(|s| s.parse().ok()).unwrap_or(d);
    let (w, h, secs) = (num(2, 346.0) as u16, num(3, 260.0) as u16, num(4, 1.0));
    std::fs::create_dir_all(&out).expect("out dir");
    for name in dvs_sim::world3d::presets::PRESETS {
        let world = World::preset(name, w, h, 1).expect("preset");
        for t in [0.0, secs / 2.0, secs] {
            let img = world
                .render(t)
                .mapv(|v| (v * 255.0).round().clamp(0.0, 255.0) as u8);
            dvs_events::png::save_gray8(&out.join(format!("{name}-{t:.2}.png")), &img)
                .expect("png");
        }
        let start = std::time::Instant::now();
        let cfg = SensorConfig::default();
        let sim = Simulation::run_world(world, &cfg, secs, |_| {}).expect("sim");
        let wall = start.elapsed().as_secs_f64();
        println!(
            "{name:<16} {:>8.3} M events/s of sensor time, {} steps, {:.2} M events/s simulated, {:.1} ms/step",
            sim.events.len() as f64 / secs / 1e6,
            sim.steps,
            sim.events.len() as f64 / wall / 1e6,
            wall / sim.steps as f64 * 1e3
        );
    }
}
