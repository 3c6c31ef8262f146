//! Event counts and time against the sub-step settings (they should barely move counts).
fn main() {
    for name in ["indoor-flying", "driving", "street"] {
        for (max_step, max_log) in [(1000.0, 0.5), (5000.0, 0.5), (5000.0, 0.3), (500.0, 0.2)] {
            let scene = dvs_sim::presets::preset(name, 346, 260, 1).expect("preset");
            let cfg = dvs_sim::SensorConfig {
                max_step_us: max_step,
                max_log_step: max_log,
                ..Default::default()
            };
            let t = std::time::Instant::now();
            let s = dvs_sim::Simulation::run(scene, &cfg, 0.5).expect("sim");
            println!(
                "{name:<14} max_step {max_step:>5} us, max_log {max_log}: {:>8} events {:>5} steps {:.2} s",
                s.events.len(),
                s.steps,
                t.elapsed().as_secs_f64()
            );
        }
    }
}
