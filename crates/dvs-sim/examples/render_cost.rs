//! Times one render of each preset at 346 x 260 (single thread).
fn main() {
    for name in dvs_sim::presets::PRESETS {
        let r =
            dvs_sim::Renderer::new(dvs_sim::presets::preset(name, 346, 260, 1).expect("preset"));
        let mut out = vec![0f32; 346 * 260];
        let t = std::time::Instant::now();
        for i in 0..200 {
            r.render_into(i as f64 * 1e-3, &mut out);
        }
        println!(
            "{name:<14} {:.3} ms per render",
            t.elapsed().as_secs_f64() / 200.0 * 1e3
        );
    }
}
