//! `cargo xtask ablation-slicing --quality`: the slicing paper's Tables 1-3 for every
//! slicer, on the real DAVIS346 recording and on simulated `shapes`, `street` and
//! `speed-change` (where precision / recall / F1 against the simulator's edge maps are
//! added), with the entropy-difference curves as a PNG. As in the paper, the
//! constant-count and constant-time baselines take the adaptive slices' mean count and
//! mean duration on the same recording.

use adaptive_slice::quality::{self, edge_score, entropy_differences};
use adaptive_slice::*;
use anyhow::{Context, Result};
use dvs_events::{EventBuffer, Frame, Recording, Resolution};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Debug, Serialize)]
pub struct Row {
    pub recording: String,
    pub slicer: String,
    pub slices: usize,
    pub mean_ms: f64,
    pub sd_ms: f64,
    pub entropy_diff: Option<f64>,
    pub precision: Option<f64>,
    pub recall: Option<f64>,
    pub f1: Option<f64>,
    /// Spearman's rank correlation of slice duration and ground-truth speed (simulated).
    pub spearman: Option<f64>,
    /// Mean duration of the fast slices over the slow ones' (`quality::Adaptation`).
    pub fast_over_slow: Option<f64>,
    /// (slice mid-time in s, entropy difference), for the plot.
    #[serde(skip)]
    pub curve: Vec<(f64, f64)>,
    /// (duration ms, ground-truth mean speed px/s) of the scored slices, for the plot.
    #[serde(skip)]
    pub speeds: Vec<(f64, f64)>,
}

struct Input {
    name: String,
    events: EventBuffer,
    frames: Vec<Frame>,
    res: Resolution,
    renderer: Option<dvs_sim::World>,
}

fn inputs(root: &Path, quick: bool) -> Result<Vec<Input>> {
    let mut v = Vec::new();
    let real = root.join("../shared/data/davis346-street");
    if real.is_dir() {
        let rec = Recording::open(&real).with_context(|| format!("opening {}", real.display()))?;
        v.push(Input {
            name: "real DAVIS346 street".into(),
            events: rec.events,
            frames: rec.frames,
            res: rec.resolution,
            renderer: None,
        });
    } else {
        println!("SKIPPED the real recording: {} not found", real.display());
    }
    let dur = if quick { 1.0 } else { 3.0 };
    // The 3-D camera turning ever faster in a room (20 to 227 degrees/s over 5 s).
    let sim = dvs_sim::Simulation::preset("rotation", 346, 260, 1, dur + 2.0, |_| {})?;
    v.push(Input {
        name: "simulated rotation (3-D)".into(),
        res: sim.resolution(),
        events: sim.events,
        frames: sim.frames,
        renderer: Some(sim.renderer),
    });
    for p in ["shapes", "street", "speed-change"] {
        let scene = dvs_sim::presets::preset(p, 346, 260, 1)?;
        let sim = dvs_sim::Simulation::run(scene, &dvs_sim::SensorConfig::default(), dur)?;
        v.push(Input {
            name: format!("simulated {p}"),
            res: sim.resolution(),
            events: sim.events,
            frames: sim.frames,
            renderer: Some(sim.renderer),
        });
    }
    Ok(v)
}

fn stats(slices: &[Slice]) -> (f64, f64) {
    let d: Vec<f64> = slices
        .iter()
        .map(|s| s.duration_us() as f64 / 1000.0)
        .collect();
    let m = d.iter().sum::<f64>() / d.len().max(1) as f64;
    let sd = (d.iter().map(|x| (x - m).powi(2)).sum::<f64>() / d.len().max(1) as f64).sqrt();
    (m, sd)
}

fn evaluate(inp: &Input, name: &str, slices: &[Slice]) -> Row {
    let (mean_ms, sd_ms) = stats(slices);
    let ent = entropy_differences(&inp.events, inp.res, slices, &inp.frames);
    let entropy_diff =
        (!ent.is_empty()).then(|| ent.iter().map(|r| r.diff).sum::<f64>() / ent.len() as f64);
    let curve = ent.iter().map(|r| (r.t as f64 * 1e-6, r.diff)).collect();
    let (mut p, mut r, mut f, mut n) = (0.0, 0.0, 0.0, 0usize);
    let mut speeds = Vec::new();
    if let Some(rend) = &inp.renderer {
        // At most 150 slices, spread over the recording: each needs a render.
        let step = (slices.len() / 150).max(1);
        for s in slices.iter().step_by(step) {
            let edges = rend.edge_map(s.t1 as f64 * 1e-6, 0.2);
            if let Some(sc) = edge_score(&inp.events, s, &edges, 1) {
                p += sc.precision;
                r += sc.recall;
                f += sc.f1;
                n += 1;
            }
        }
        for s in quality::spread_in_time(slices, 300) {
            if let Some(v) = mean_speed(inp, rend, s) {
                speeds.push((s.duration_us() as f64 / 1000.0, v));
            }
        }
    }
    let adaptation = quality::adaptation(&speeds);
    let avg = |v: f64| (n > 0).then(|| v / n as f64);
    Row {
        recording: inp.name.clone(),
        slicer: name.into(),
        slices: slices.len(),
        mean_ms,
        sd_ms,
        entropy_diff,
        precision: avg(p),
        recall: avg(r),
        f1: avg(f),
        spearman: adaptation.map(|a| a.spearman),
        fast_over_slow: adaptation.and_then(|a| a.fast_over_slow),
        curve,
        speeds,
    }
}

/// The ground-truth mean speed (px/s) over slice `s` (`quality::mean_speed`).
fn mean_speed(inp: &Input, rend: &dvs_sim::World, s: &Slice) -> Option<f64> {
    let flow = rend.flow(s.t0 as f64 * 1e-6, s.t1 as f64 * 1e-6);
    quality::mean_speed(&inp.events, inp.res, s, &flow)
}

fn rows_for(inp: &Input) -> Result<Vec<Row>> {
    let ev = inp.events.as_slice();
    let mut adaptive = Adaptive::new(inp.res, AdaptiveConfig::default())?;
    let a = slice_all(&mut adaptive, ev)?;
    let mean_count = (inp.events.len() / a.len().max(1)).max(1);
    let (mean_ms, _) = stats(&a);
    let mut rows = vec![evaluate(inp, "adaptive (paper hash)", &a)];
    let phash = AdaptiveConfig {
        hash: adaptive_slice::dct::HashConfig {
            block: adaptive_slice::dct::Block::Lowest,
            grid: Some(32),
        },
        ..Default::default()
    };
    rows.push(evaluate(
        inp,
        "adaptive (pHash option)",
        &slice_all(&mut Adaptive::new(inp.res, phash)?, ev)?,
    ));
    let dt = ((mean_ms * 1000.0).round() as i64).max(1);
    rows.push(evaluate(
        inp,
        "constant time",
        &slice_all(&mut ConstantTime::new(dt)?, ev)?,
    ));
    rows.push(evaluate(
        inp,
        "constant count",
        &slice_all(&mut ConstantCount::new(mean_count)?, ev)?,
    ));
    rows.push(evaluate(
        inp,
        "motion (ours, 1 px)",
        &slice_all(&mut Motion::new(inp.res, MotionConfig::default())?, ev)?,
    ));
    rows.push(evaluate(
        inp,
        "ATSLTD",
        &slice_all(&mut Atsltd::new(inp.res, AtsltdConfig::default())?, ev)?,
    ));
    rows.push(evaluate(
        inp,
        "AreaEventNumber (32 px, k 700)",
        &slice_all(&mut AreaEventNumber::new(inp.res, 32, 700)?, ev)?,
    ));
    Ok(rows)
}

const COLOURS: [[u8; 3]; 7] = [
    [220, 30, 30],
    [240, 140, 0],
    [30, 90, 220],
    [20, 160, 60],
    [0, 180, 190],
    [140, 40, 170],
    [90, 90, 90],
];

/// Slice duration against ground-truth speed, both on log axes (0.1-100 ms, 1-10^4 px/s):
/// one panel per simulated recording, a dot per scored slice, colours as in `plot`.
fn plot_speeds(rows: &[Row], recordings: &[String], path: &Path) -> Result<()> {
    let side = 240usize;
    let recordings: Vec<&String> = recordings
        .iter()
        .filter(|r| {
            rows.iter()
                .any(|x| &x.recording == *r && !x.speeds.is_empty())
        })
        .collect();
    let (w, h) = (side * recordings.len().max(1), side);
    let mut img = vec![255u8; w * h * 3];
    let at = |v: f64, lo: f64, hi: f64| ((v.max(1e-12).log10() - lo) / (hi - lo)).clamp(0.0, 1.0);
    for (k, rec) in recordings.iter().enumerate() {
        let x0 = k * side;
        for y in 0..h {
            let o = (y * w + x0) * 3;
            img[o..o + 3].copy_from_slice(&[180, 180, 180]);
        }
        let these = rows.iter().filter(|r| &r.recording == *rec);
        for (i, r) in these.enumerate() {
            for &(ms, speed) in &r.speeds {
                let px = x0 + 2 + (at(speed, 0.0, 4.0) * (side - 5) as f64) as usize;
                let py = h - 3 - (at(ms, -1.0, 2.0) * (h - 5) as f64) as usize;
                for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                    let o = ((py + dy).min(h - 1) * w + (px + dx).min(w - 1)) * 3;
                    img[o..o + 3].copy_from_slice(&COLOURS[i % COLOURS.len()]);
                }
            }
        }
    }
    dvs_events::png::save_rgb(path, w as u32, h as u32, &img)?;
    Ok(())
}

/// One panel per recording, a line per slicer (colours in the Markdown's legend).
fn plot(rows: &[Row], recordings: &[String], path: &Path) -> Result<()> {
    let (pw, ph) = (600usize, 180usize);
    let (w, h) = (pw, ph * recordings.len().max(1));
    let mut img = vec![255u8; w * h * 3];
    for (k, rec) in recordings.iter().enumerate() {
        let these: Vec<&Row> = rows.iter().filter(|r| &r.recording == rec).collect();
        let tmax = these
            .iter()
            .flat_map(|r| r.curve.iter().map(|c| c.0))
            .fold(1e-9, f64::max);
        let tmin = these
            .iter()
            .flat_map(|r| r.curve.iter().map(|c| c.0))
            .fold(tmax, f64::min);
        let ymax = these
            .iter()
            .flat_map(|r| r.curve.iter().map(|c| c.1))
            .fold(1e-9, f64::max);
        let y0 = k * ph;
        for x in 0..w {
            for y in [y0, y0 + ph - 1] {
                img[(y * w + x) * 3..(y * w + x) * 3 + 3].copy_from_slice(&[180, 180, 180]);
            }
        }
        for (i, r) in these.iter().enumerate() {
            let c = COLOURS[i % COLOURS.len()];
            let pts: Vec<(usize, usize)> = r
                .curve
                .iter()
                .map(|&(t, d)| {
                    let x =
                        (5.0 + (pw as f64 - 10.0) * (t - tmin) / (tmax - tmin).max(1e-9)) as usize;
                    let y = y0 + ph - 5 - ((ph as f64 - 10.0) * d / ymax) as usize;
                    (x.min(w - 1), y.min(h - 1))
                })
                .collect();
            for seg in pts.windows(2) {
                let ((x0, yy0), (x1, yy1)) = (seg[0], seg[1]);
                let n = x1.abs_diff(x0).max(yy1.abs_diff(yy0)).max(1);
                for s in 0..=n {
                    let x = x0 as f64 + (x1 as f64 - x0 as f64) * s as f64 / n as f64;
                    let y = yy0 as f64 + (yy1 as f64 - yy0 as f64) * s as f64 / n as f64;
                    let o = (y as usize * w + x as usize) * 3;
                    img[o..o + 3].copy_from_slice(&c);
                }
            }
        }
    }
    dvs_events::png::save_rgb(path, w as u32, h as u32, &img)?;
    Ok(())
}

fn fmt(v: Option<f64>, d: usize) -> String {
    v.map_or("–".into(), |x| format!("{x:.d$}"))
}

/// Runs the ablation and writes `slicing-quality.{md,json,png}` into `out`.
pub fn run(root: &Path, out: &Path, quick: bool) -> Result<PathBuf> {
    let t0 = Instant::now();
    let ins = inputs(root, quick)?;
    let mut rows = Vec::new();
    for i in &ins {
        println!(
            "{}: {} events, {} frames",
            i.name,
            i.events.len(),
            i.frames.len()
        );
        rows.extend(rows_for(i)?);
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let names: Vec<String> = ins.iter().map(|i| i.name.clone()).collect();
    plot(&rows, &names, &out.join("slicing-quality.png"))?;
    plot_speeds(&rows, &names, &out.join("slice-duration-vs-speed.png"))?;
    let commit = std::process::Command::new("git")
        .args(["rev-parse", "--short", "HEAD"])
        .current_dir(root)
        .output()
        .ok()
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .unwrap_or_default();
    let mut md = format!(
        "# Slice quality (slicing paper, Tables 1-3)\n\nCommit {}, {} mode, wall time {:.1} s. Simulated recordings: \
         `dvs-sim` presets at 346 x 260, seed 1, default sensor, {} s each (the 3-D rotation 2 s more, to reach four times its starting speed). Entropy difference: mean over slices of \
         |H(virtual frame) − H(Sobel edges of the nearest APS frame)|, entropies of 8-bit images over 256 bins divided \
         by 8 (see `adaptive_slice::quality`). P / R / F1: slice event pixels against the simulator's edge map at the \
         slice end, 1 px tolerance, at most 150 slices per row. Constant time and constant count use the mean \
         duration and count of the adaptive (paper hash) slices. Published means (entropy difference): shapes data \
         constant count 0.0150, constant time 0.0390, ATSLTD 0.0186, adaptive 0.0064; own data 0.0061 / 0.0071.\n\n\
         Adaptation (simulated recordings, the same slices): ρ is Spearman's rank correlation of slice duration and \
         the ground-truth mean flow speed at the slice's event pixels; fast / slow is the mean duration of the slices \
         at least 4 x as fast as the slowest quartile's bound over that of the slowest quartile (issue 29 asks ρ ≤ -0.8 \
         and fast / slow ≤ 0.5).\n\n\
         | recording | slicer | slices | duration ms (mean ± sd) | entropy diff | precision | recall | F1 | ρ(duration, speed) | fast / slow |\n|---|---|---|---|---|---|---|---|---|---|\n",
        commit.trim(),
        if quick { "quick" } else { "full" },
        t0.elapsed().as_secs_f64(),
        if quick { 1.0 } else { 3.0 }
    );
    for r in &rows {
        md.push_str(&format!(
            "| {} | {} | {} | {:.2} ± {:.2} | {} | {} | {} | {} | {} | {} |\n",
            r.recording,
            r.slicer,
            r.slices,
            r.mean_ms,
            r.sd_ms,
            fmt(r.entropy_diff, 4),
            fmt(r.precision, 3),
            fmt(r.recall, 3),
            fmt(r.f1, 3),
            fmt(r.spearman, 2),
            fmt(r.fast_over_slow, 2)
        ));
    }
    md.push_str("\n`slicing-quality.png`: entropy difference over time, one panel per recording, top to bottom in table order; colours per slicer in table order: red, orange, blue, green, cyan, purple, gray. \
         `slice-duration-vs-speed.png`: per simulated recording (left to right, table order), each scored slice's \
         duration (up, 0.1-100 ms, log) against its ground-truth mean speed (right, 1-10^4 px/s, log), same colours.\n");
    dvs_events::write_file(&out.join("slicing-quality.md"), |w| {
        std::io::Write::write_all(w, md.as_bytes())
    })?;
    let json = serde_json::to_string_pretty(&serde_json::json!({
        "commit": commit.trim(),
        "quick": quick,
        "wall_time_s": t0.elapsed().as_secs_f64(),
        "rows": rows,
    }))?;
    dvs_events::write_file(&out.join("slicing-quality.json"), |w| {
        std::io::Write::write_all(w, json.as_bytes())
    })?;
    print!("{md}");
    Ok(out.join("slicing-quality.md"))
}
