//! Slice durations against the ground-truth speed on a simulated preset, for slicers:
//! `cargo run --release -p adaptive-slice --example slice_motion -- PRESET SECONDS SPEC...`
//! with SPEC `adaptive`, `count:N` or
//! `motion[:PX[:MIN_FIT[:pol|both[:FITS[:FIT_WINDOW_US[:WINDOW_FACTOR|fixed]]]]]]`, each
//! field left out taking `MotionConfig::default()`'s value (`fixed`: no following window).
//! `SM_RES=WxH` simulates another sensor than 346 x 260. Prints per slicer the slice count,
//! Spearman's rho of duration and GT mean speed (at the slice's event pixels, over the
//! slices covering 300 evenly spread times) and the fast / slow duration ratio
//! (`quality::adaptation`).
use adaptive_slice::{
    Adaptive, AdaptiveConfig, ConstantCount, Motion, MotionConfig, Slicer, quality, slice_all,
};

fn slicer(spec: &str, res: dvs_events::Resolution) -> adaptive_slice::Result<Box<dyn Slicer>> {
    let f: Vec<&str> = spec.split(':').collect();
    let num = |i: usize, d: f64| f.get(i).and_then(|s| s.parse().ok()).unwrap_or(d);
    match f[0] {
        "adaptive" => Ok(Box::new(Adaptive::new(res, AdaptiveConfig::default())?)),
        "count" => Ok(Box::new(ConstantCount::new(num(1, 300.0) as usize)?)),
        _ => {
            let d = MotionConfig::default();
            let window_factor = match f.get(6) {
                Some(&"fixed") => None,
                Some(s) => s.parse().ok().or(d.window_factor),
                None => d.window_factor,
            };
            let cfg = MotionConfig {
                displacement_px: num(1, d.displacement_px),
                min_fit: num(2, d.min_fit as f64) as usize,
                per_polarity: f.get(3) == Some(&"pol"),
                fits: num(4, d.fits as f64) as usize,
                fit_window_us: num(5, d.fit_window_us as f64) as i64,
                window_factor,
                ..d
            };
            Ok(Box::new(Motion::new(res, cfg)?))
        }
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let preset = args.get(1).map_or("rotation", |s| s.as_str());
    let secs: f64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(3.0);
    let (w, h) = std::env::var("SM_RES")
        .ok()
        .and_then(|s| {
            let (a, b) = s.split_once('x')?;
            Some((a.parse().ok()?, b.parse().ok()?))
        })
        .unwrap_or((346, 260));
    let sim = dvs_sim::Simulation::preset(preset, w, h, 1, secs, |_| {})?;
    let res = sim.resolution();
    let ev = sim.events.as_slice();
    println!("{preset}: {} events over {secs} s", ev.len());
    for spec in &args[3..] {
        let start = std::time::Instant::now();
        let slices = slice_all(slicer(spec, res)?.as_mut(), ev)?;
        let rate = ev.len() as f64 / start.elapsed().as_secs_f64() / 1e6;
        let mut pairs = Vec::new();
        for sl in quality::spread_in_time(&slices, 300) {
            let f = sim.renderer.flow(sl.t0 as f64 * 1e-6, sl.t1 as f64 * 1e-6);
            if let Some(speed) = quality::mean_speed(&sim.events, res, sl, &f) {
                pairs.push((sl.duration_us() as f64 * 1e-3, speed));
            }
        }
        let a = quality::adaptation(&pairs);
        println!(
            "{spec}: {} slices, mean {:.2} ms, rho {:?}, fast/slow {:?}, {rate:.1} M events/s",
            slices.len(),
            secs * 1e3 / slices.len().max(1) as f64,
            a.map(|a| (a.spearman * 100.0).round() / 100.0),
            a.and_then(|a| a.fast_over_slow)
                .map(|r| (r * 100.0).round() / 100.0)
        );
    }
    Ok(())
}
