//! Simulator throughput, 2-D and 3-D presets: events generated per second of wall time at 346 x 260, single
//! thread and on the rayon pool (all cores), median of runs. Also: the speed against
//! sensor time (x real time), and the same run's render-only time (the renders the pixel
//! model needed, without the pixel model) as the reference the model's overhead is read
//! against.
//!
//! `cargo bench -p dvs-sim --bench simulate`

use dvs_sim::{SensorConfig, Simulation, World};
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let dur = 0.5;
    let cfg = SensorConfig::default();
    for name in [
        "driving",
        "indoor-flying",
        "street",
        "room-flying",
        "street-driving",
        "rotation",
    ] {
        let world = World::preset(name, 346, 260, 1).expect("preset");
        for threads in [1usize, rayon::current_num_threads()] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("pool");
            let (times, n, steps) = pool.install(|| {
                let mut times = Vec::new();
                let (mut n, mut steps) = (0, 0);
                for _ in 0..3 {
                    let t = Instant::now();
                    let s = Simulation::run_world(world.clone(), &cfg, dur, |_| {}).expect("sim");
                    times.push(t.elapsed().as_secs_f64());
                    n = s.events.len();
                    steps = s.steps;
                }
                (times, n, steps)
            });
            let t = median(times);
            let r = &world;
            let mut buf = vec![0f32; 346 * 260];
            let render = pool.install(|| {
                let t0 = Instant::now();
                for k in 0..steps {
                    r.render_into(k as f64 * dur / steps as f64, &mut buf);
                }
                t0.elapsed().as_secs_f64()
            });
            println!(
                "{name:<14} {threads} thread(s): {:>6.2} M events/s  ({n} events, {steps} steps, {:.2}x real time; renders alone {:.0} % of the time)",
                n as f64 / t / 1e6,
                dur / t,
                100.0 * render / t
            );
        }
    }
}
