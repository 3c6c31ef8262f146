//! Times one render of each preset, 2-D and 3-D, at 346 x 260 on one thread (median of
//! 41 renders): `cargo run --release -p dvs-sim --example render_cost`.
fn main() {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool");
    for name in dvs_sim::preset_names() {
        let world = dvs_sim::World::preset(name, 346, 260, 1).expect("preset");
        let mut out = vec![0f32; 346 * 260];
        let mut times: Vec<f64> = (0..41)
            .map(|i| {
                let t = std::time::Instant::now();
                pool.install(|| world.render_into(0.3 + i as f64 * 1e-2, &mut out));
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        times.sort_by(f64::total_cmp);
        println!("{name:<16} {:.3} ms per render", times[20]);
    }
}
