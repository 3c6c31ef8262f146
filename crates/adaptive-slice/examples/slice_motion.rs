//! Slice durations against the ground-truth speed on a simulated preset, for slicers:
//! `cargo run --release -p adaptive-slice --example slice_motion -- PRESET SECONDS SPEC...`
//! with SPEC `adaptive`, `count:N` or `motion:PX:MIN_FIT[:pol|both[:FITS[:FIT_WINDOW_US[:WINDOW_FACTOR]]]]`. Prints per slicer the
//! slice count, Spearman's rho of duration and GT mean speed (at the slice's event pixels,
//! up to 300 slices) and the fast / slow duration ratio (`quality::adaptation`).
use adaptive_slice::{
    Adaptive, AdaptiveConfig, ConstantCount, Motion, MotionConfig, Slicer, quality, slice_all,
};

fn slicer(spec: &str, res: dvs_events::Resolution) -> adaptive_slice::Result<Box<dyn Slicer>> {
    let f: Vec<&str> = spec.split(':').collect();
    let num = |i: usize, d: f64| f.get(i).and_then(|s| s.parse().ok()).unwrap_or(d);
    match f[0] {
        "adaptive" => Ok(Box::new(Adaptive::new(res, AdaptiveConfig::default())?)),
        "count" => Ok(Box::new(ConstantCount::new(num(1, 300.0) as usize)?)),
        _ => Ok(Box::new(Motion::new(
            res,
            MotionConfig {
                displacement_px: num(1, 1.0),
                min_fit: num(2, 3.0) as usize,
                per_polarity: f.get(3) == Some(&"pol"),
                fits: num(4, 2000.0) as usize,
                fit_window_us: num(5, 300_000.0) as i64,
                window_factor: f.get(6).and_then(|s| s.parse().ok()),
                ..Default::default()
            },
        )?)),
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let preset = args.get(1).map_or("rotation", |s| s.as_str());
    let secs: f64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(3.0);
    // SM_RES=WxH: another sensor size than 346 x 260.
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
        // The slices covering 300 times spread evenly over the recording, each once.
        let (first, last) = (ev.t[0], ev.t[ev.len() - 1]);
        let mut chosen: Vec<usize> = (0..300)
            .map(|k| first + (last - first) * (2 * k + 1) / 600)
            .map(|t| slices.partition_point(|s| s.t1 <= t).min(slices.len() - 1))
            .collect();
        chosen.dedup();
        for sl in chosen.iter().map(|&i| &slices[i]) {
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
