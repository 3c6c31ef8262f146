//! `spikeflow`: the command-line front of the workspace. Parses arguments, moves files,
//! reports; the algorithms live in the library crates.

mod bars;
mod demo;
mod infer;
#[cfg(feature = "mpi")]
mod mpi_world;
mod net;
mod slicing;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand, ValueEnum};
use dvs_events::aedat::{Compression, write_aedat};
use dvs_events::repr::{self, HighPassFilter, LeakyIntegrator, SpikeMode, VoxelTime};
use dvs_events::{Recording, Resolution, png, rpg, synthetic};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Parser)]
#[command(
    name = "spikeflow",
    version,
    about = "Event-camera optical flow with spiking networks"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Clone, Copy, ValueEnum)]
enum OutFormat {
    Rpg,
    Aedat4,
    Npz,
    Mvsec,
    /// Prophesee RAW, EVT 3.0 words (events only).
    Evt3,
    /// Prophesee RAW, EVT 2.0 words (events only).
    Evt2,
    /// Prophesee DAT (events only).
    Dat,
}

#[derive(Subcommand)]
enum Cmd {
    /// Cut a recording into slices; writes slices.csv (and virtual frames with --png).
    Slice(SliceArgs),
    /// Print a recording's resolution, duration, event count and rate, frames, IMU, GT.
    Info {
        /// An RPG directory, an AEDAT 4, Prophesee RAW or DAT, npz or MVSEC `_data.hdf5` file.
        path: PathBuf,
        /// The sensor size where the recording stores none (an RPG folder without images).
        #[arg(long, value_parser = parse_resolution)]
        resolution: Option<Resolution>,
    },
    /// List the temporary files a killed or failed run left in DIR (`.<name>.tmp-<pid>-<n>`
    /// whose process is gone); `--remove` deletes them.
    Temps {
        dir: PathBuf,
        #[arg(long)]
        remove: bool,
    },
    /// Convert a recording to another format.
    Convert(ConvertArgs),
    /// Simulate an event camera on a scene preset (or a scene TOML) with exact ground truth.
    Simulate(SimulateArgs),
    /// Train the flow network (self-supervised, on datasets.toml names).
    Train(net::TrainArgs),
    /// Evaluate a checkpoint: AEE, outliers, n-px accuracy vs ground truth (Table 1).
    Eval(net::EvalArgs),
    /// The energy analysis of a checkpoint on datasets (Table 2).
    Energy(net::EvalArgs),
    /// Flow per slice of a recording as .npy plus colour PNGs.
    Infer(infer::InferArgs),
    /// A spike-count twin's checkpoint as integrate-and-fire neurons (ANN-to-SNN conversion).
    ToSpiking(net::ToSpikingArgs),
    /// Run the embedded demo: no downloads, no data from outside the repository.
    Demo {
        #[arg(long, default_value = "spikeflow-demo")]
        out: PathBuf,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Train a network for a short budget instead of loading the shipped weights.
        #[arg(long)]
        train: bool,
        /// The older data-layer tour: formats round trip and event representations.
        #[arg(long)]
        formats: bool,
    },
}

/// The arguments of `spikeflow slice`.
#[derive(clap::Args)]
struct SliceArgs {
    path: PathBuf,
    #[command(flatten)]
    slicer: slicing::SlicerArgs,
    /// Write each slice's virtual frame as a PNG (at most this many).
    #[arg(long)]
    png: Option<usize>,
    #[arg(long)]
    out: PathBuf,
}

/// The arguments of `spikeflow convert`.
#[derive(clap::Args)]
struct ConvertArgs {
    input: PathBuf,
    #[arg(long, value_enum)]
    to: OutFormat,
    output: PathBuf,
    /// Sort decreasing timestamps instead of rejecting them.
    #[arg(long)]
    sort: bool,
    /// Replace a non-empty output folder (swapped in once written; without it such a
    /// folder is refused). The input itself, or a folder holding it, is always refused.
    #[arg(long)]
    force: bool,
    /// The sensor size where the input stores none (an RPG folder without images);
    /// without it, the events' largest coordinates + 1.
    #[arg(long, value_parser = parse_resolution)]
    resolution: Option<Resolution>,
}

/// The arguments of `spikeflow simulate`.
#[derive(clap::Args)]
struct SimulateArgs {
    /// 2-D: shapes, street, indoor-flying, driving, driving-foe, speed-change, random;
    /// 3-D (a pinhole camera among textured planes and boxes): room-flying,
    /// room-flying-agile (climbs, dives and pitching; training worlds),
    /// street-driving, rotation, speed-change-3d.
    #[arg(long, default_value = "shapes")]
    preset: String,
    /// A scene TOML instead of a preset (2-D, or 3-D when it has a `trajectory`).
    #[arg(long)]
    scene: Option<PathBuf>,
    /// A sensor TOML (fields of dvs_sim::SensorConfig; missing ones take defaults).
    #[arg(long)]
    sensor: Option<PathBuf>,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Seconds of sensor time.
    #[arg(long, default_value_t = 2.0)]
    duration: f64,
    #[arg(long, default_value_t = 346)]
    width: u16,
    #[arg(long, default_value_t = 260)]
    height: u16,
    #[arg(long, value_enum, default_value = "rpg")]
    format: OutFormat,
    #[arg(long)]
    out: PathBuf,
    /// Replace a non-empty output folder (swapped in once written; without it such a
    /// folder is refused).
    #[arg(long)]
    force: bool,
}

/// Refuses to train as one of several processes an MPI launcher started when this build
/// cannot talk to the others: each would train alone into the same folder.
#[cfg(not(feature = "mpi"))]
fn refuse_launcher_without_mpi() -> Result<()> {
    let ranks = ["OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_SIZE"]
        .iter()
        .find_map(|k| std::env::var(k).ok()?.parse::<usize>().ok());
    if let Some(n) = ranks.filter(|&n| n > 1) {
        bail!(
            "started as one of {n} MPI processes, but this spikeflow was built without MPI: \
             build it with `cargo build --release -p flow-cli --features mpi`"
        );
    }
    Ok(())
}

fn main() -> Result<()> {
    match Cli::parse().cmd {
        #[cfg(feature = "mpi")]
        Cmd::Train(a) => mpi_world::train(a)?,
        #[cfg(not(feature = "mpi"))]
        Cmd::Train(a) => {
            refuse_launcher_without_mpi()?;
            net::train(a, &flow_net::parallel::OneProcess)?
        }
        Cmd::Eval(a) => net::eval_cmd(a)?,
        Cmd::Energy(a) => net::energy_cmd(a)?,
        Cmd::Infer(a) => infer::infer(a)?,
        Cmd::ToSpiking(a) => net::to_spiking(a)?,
        Cmd::Info { path, resolution } => info(&path, resolution)?,
        Cmd::Temps { dir, remove } => temps(&dir, remove)?,
        Cmd::Convert(a) => convert(a)?,
        Cmd::Demo {
            out,
            seed,
            train,
            formats,
        } => {
            if formats {
                demo(&out, seed)?
            } else {
                demo::run(&out, seed, train)?
            }
        }
        Cmd::Slice(a) => slice(a)?,
        Cmd::Simulate(a) => simulate(a)?,
    }
    Ok(())
}

/// `spikeflow slice`.
fn slice(args: SliceArgs) -> Result<()> {
    let SliceArgs {
        path,
        slicer,
        png: png_max,
        out,
    } = args;
    use adaptive_slice as asl;
    let rec = Recording::open(&path)?;
    let res = rec.resolution;
    let frame_times: Vec<i64> = rec.frames.iter().map(|f| f.t).collect();
    let mut slicer = slicer.build(
        slicer.method.unwrap_or(slicing::SliceMethod::Adaptive),
        res,
        &frame_times,
        slicer
            .interval_us
            .unwrap_or(adaptive_slice::SlicerOptions::default().interval_us),
    )?;
    let t0 = Instant::now();
    let slices = asl::slice_all(slicer.as_mut(), rec.events.as_slice())?;
    let secs = t0.elapsed().as_secs_f64();
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let mut csv = String::from("index,start,end,t0_us,t1_us,events\n");
    for (i, s) in slices.iter().enumerate() {
        csv.push_str(&format!(
            "{i},{},{},{},{},{}\n",
            s.start,
            s.end,
            s.t0,
            s.t1,
            s.len()
        ));
    }
    dvs_events::write_file(&out.join("slices.csv"), |w| {
        std::io::Write::write_all(w, csv.as_bytes())
    })?;
    if let Some(k) = png_max {
        for (i, s) in slices.iter().take(k).enumerate() {
            if let Some(ev) = rec.events.get_range(s.start..s.end) {
                let vf = repr::virtual_frame(ev, res)?;
                png::save_magnitude_gray(&out.join(format!("slice_{i:06}.png")), vf.view())?;
            }
        }
    }
    let durs: Vec<f64> = slices
        .iter()
        .map(|s| s.duration_us() as f64 / 1000.0)
        .collect();
    let mean = durs.iter().sum::<f64>() / durs.len().max(1) as f64;
    let sd =
        (durs.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / durs.len().max(1) as f64).sqrt();
    println!(
        "{}: {} slices of {} events, duration {:.2} ± {:.2} ms, {:.1} M events/s; wrote {}",
        slicer.name(),
        slices.len(),
        rec.events.len(),
        mean,
        sd,
        rec.events.len() as f64 / secs.max(1e-9) / 1e6,
        out.join("slices.csv").display()
    );
    Ok(())
}

/// `spikeflow convert`.
fn convert(args: ConvertArgs) -> Result<()> {
    let ConvertArgs {
        input,
        to,
        output,
        sort,
        force,
        resolution,
    } = args;
    refuse_input_as_output(&input, &output)?;
    let opts = dvs_events::OpenOptions {
        order: if sort {
            dvs_events::TimeOrder::Sort
        } else {
            dvs_events::TimeOrder::Error
        },
        resolution,
        ..Default::default()
    };
    let rec = Recording::open_with(&input, &opts)?;
    write(&rec, to, &output, overwrite(force))?;
    let frames = match to {
        OutFormat::Evt3 | OutFormat::Evt2 | OutFormat::Dat => 0,
        _ => rec.frames.len(),
    };
    println!(
        "wrote {} ({} events, {frames} frames)",
        output.display(),
        rec.events.len(),
    );
    Ok(())
}

/// `spikeflow simulate`.
fn simulate(args: SimulateArgs) -> Result<()> {
    let SimulateArgs {
        preset,
        scene,
        sensor,
        seed,
        duration,
        width,
        height,
        format,
        out,
        force,
    } = args;
    let world = match scene {
        Some(p) => dvs_sim::World::from_toml(
            &std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?,
        )
        .with_context(|| format!("scene {}", p.display()))?,
        None => dvs_sim::World::preset(&preset, width, height, seed)?,
    };
    let mut cfg: dvs_sim::SensorConfig = match sensor {
        Some(p) => toml::from_str(
            &std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?,
        )
        .with_context(|| format!("parsing {}", p.display()))?,
        None => dvs_sim::SensorConfig::default(),
    };
    cfg.seed = seed;
    let bar = indicatif::ProgressBar::new(1000);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "simulating {bar:40} {percent:>3}% {elapsed} eta {eta}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let t0 = Instant::now();
    let sim = dvs_sim::Simulation::run_world(world, &cfg, duration, |f| {
        bar.set_position((f * 1000.0) as u64)
    })?;
    bar.finish_and_clear();
    let fmt = match format {
        OutFormat::Rpg => dvs_sim::output::OutFormat::Rpg,
        OutFormat::Aedat4 => dvs_sim::output::OutFormat::Aedat4,
        OutFormat::Npz => dvs_sim::output::OutFormat::Npz,
        OutFormat::Mvsec => dvs_sim::output::OutFormat::Mvsec,
        OutFormat::Evt3 | OutFormat::Evt2 | OutFormat::Dat => bail!(
            "simulate writes rpg, aedat4, npz or mvsec (with frames, IMU and ground truth); `spikeflow convert` turns its output into Prophesee RAW or DAT"
        ),
    };
    let open = dvs_sim::output::write(&sim, &out, fmt, overwrite(force))?;
    let secs = t0.elapsed().as_secs_f64();
    println!(
        "{} events, {} frames, {} IMU samples in {:.1} s ({:.2} M events/s); open {}",
        sim.events.len(),
        sim.frames.len(),
        sim.imu.len(),
        secs,
        sim.events.len() as f64 / secs / 1e6,
        open.display()
    );
    Ok(())
}

/// `spikeflow info`.
fn info(path: &Path, resolution: Option<Resolution>) -> Result<()> {
    let mut info = dvs_events::inspect(path)?;
    if info.resolution.is_none() {
        info.resolution = resolution;
    }
    println!("{}", path.display());
    println!("{info}");
    print_truth(path, info.ground_truth.as_deref())?;
    Ok(())
}

/// `spikeflow temps`.
fn temps(dir: &Path, remove: bool) -> Result<()> {
    let stale = dvs_events::stale_temps(dir)?;
    for p in &stale {
        let bytes = std::fs::metadata(p).map_or(0, |m| m.len());
        if remove {
            std::fs::remove_file(p)
                .or_else(|_| std::fs::remove_dir_all(p))
                .with_context(|| format!("removing {}", p.display()))?;
        }
        println!(
            "{}{} ({bytes} bytes)",
            if remove { "removed " } else { "" },
            p.display()
        );
    }
    if stale.is_empty() {
        println!("no stale temporary files in {}", dir.display());
    }
    Ok(())
}

/// `WxH` (or `W x H`) as a sensor size.
fn parse_resolution(s: &str) -> std::result::Result<Resolution, String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("`{s}`: expected WxH, e.g. 346x260"))?;
    let side = |v: &str| v.trim().parse::<u64>().map_err(|e| format!("`{s}`: {e}"));
    Resolution::checked(side(w)?, side(h)?)
        .ok_or_else(|| format!("`{s}`: sides must lie in 1..={}", Resolution::MAX_SIDE))
}

/// `--force`: replace a non-empty output folder; without it, refuse one.
fn overwrite(force: bool) -> dvs_events::Overwrite {
    if force {
        dvs_events::Overwrite::Replace
    } else {
        dvs_events::Overwrite::Refuse
    }
}

/// Refuses an output that is the input or a folder holding it: writing it would destroy
/// the recording being read.
fn refuse_input_as_output(input: &Path, output: &Path) -> Result<()> {
    // An output that does not exist yet is resolved through its parent.
    let resolve = |p: &Path| -> Option<PathBuf> {
        p.canonicalize().ok().or_else(|| {
            let parent = match p.parent() {
                Some(d) if !d.as_os_str().is_empty() => d,
                _ => Path::new("."),
            };
            Some(parent.canonicalize().ok()?.join(p.file_name()?))
        })
    };
    if let (Some(i), Some(o)) = (resolve(input), resolve(output))
        && i.starts_with(&o)
    {
        bail!(
            "the output {} is the input {} or holds it; choose another output",
            output.display(),
            input.display()
        );
    }
    Ok(())
}

/// Where the ground truth goes beside an output of format `to` at `out`, so that the
/// readers find it again (`dvs_events::ground_truth_path`); `None` where no name works.
fn gt_beside(to: OutFormat, out: &Path) -> Option<PathBuf> {
    match to {
        OutFormat::Rpg => Some(out.join("flow_gt.npz")),
        OutFormat::Aedat4 | OutFormat::Npz | OutFormat::Evt3 | OutFormat::Evt2 | OutFormat::Dat => {
            Some(out.with_file_name("flow_gt.npz"))
        }
        // MVSEC's reader replaces GT frame 0 by frame 1 (its files' rule), so a ground
        // truth written beside an MVSEC output would not read back as it was.
        OutFormat::Mvsec => None,
    }
}

/// Writes `rec` as `to` at `out`, its ground truth beside it (refused, before anything is
/// written, where a file of that name exists and `overwrite` does not replace), and says
/// what the target format cannot hold.
fn write(
    rec: &Recording,
    to: OutFormat,
    out: &Path,
    overwrite: dvs_events::Overwrite,
) -> Result<()> {
    let gt = if rec.flow.is_empty() {
        None
    } else {
        match gt_beside(to, out) {
            Some(p) => {
                // Inside an RPG folder the folder's own policy decides.
                if !matches!(to, OutFormat::Rpg)
                    && p.exists()
                    && overwrite == dvs_events::Overwrite::Refuse
                {
                    bail!(
                        "{} exists: the ground truth of {} goes there; --force replaces it",
                        p.display(),
                        rec.path.display()
                    );
                }
                Some(p)
            }
            None => {
                eprintln!(
                    "note: the ground truth ({} flow fields) is not written: MVSEC's reader \
                     applies its own rule to GT beside an MVSEC file (frame 0 replaced by frame 1)",
                    rec.flow.len()
                );
                None
            }
        }
    };
    let exposed = rec.frames.iter().filter(|f| f.exposure.is_some()).count();
    if exposed > 0 && matches!(to, OutFormat::Rpg | OutFormat::Npz | OutFormat::Mvsec) {
        eprintln!(
            "note: the exposure times of {exposed} frames are dropped: this layout has no field for them (AEDAT 4 keeps them)"
        );
    }
    if matches!(to, OutFormat::Evt3 | OutFormat::Evt2 | OutFormat::Dat) {
        return write_prophesee(rec, to, out, gt);
    }
    match to {
        OutFormat::Rpg => rpg::write_rpg(out, &rec.events, &rec.frames, &rec.imu, overwrite)?,
        OutFormat::Npz => dvs_events::npz_rec::write_npz_recording(
            out,
            rec.resolution,
            &rec.events,
            &rec.frames,
            &rec.imu,
        )?,
        OutFormat::Aedat4 => write_aedat(
            out,
            rec.resolution,
            Compression::Lz4,
            &rec.events,
            &rec.frames,
            &rec.imu,
        )?,
        #[cfg(feature = "hdf5")]
        OutFormat::Mvsec => dvs_events::mvsec::write_mvsec_data(
            out,
            dvs_events::mvsec::Camera::Left,
            rec.resolution,
            &rec.events,
            &rec.frames,
            &rec.imu,
        )?,
        #[cfg(not(feature = "hdf5"))]
        OutFormat::Mvsec => bail!("MVSEC output needs spikeflow built with `--features hdf5`"),
        OutFormat::Evt3 | OutFormat::Evt2 | OutFormat::Dat => {}
    }
    if let Some(p) = gt {
        dvs_events::gt_npz::write_gt_npz(&p, &rec.flow)?;
    }
    Ok(())
}

/// Writes `rec`'s events as Prophesee RAW or DAT, whose clocks count from 0: times (and
/// the ground truth's, written to `gt`) shift by the first event's; frames and IMU, which
/// these formats cannot hold, are dropped. Each loss is said.
fn write_prophesee(rec: &Recording, to: OutFormat, out: &Path, gt: Option<PathBuf>) -> Result<()> {
    let t0 = rec.events.timestamps().first().copied().unwrap_or(0);
    let s = rec.events.as_slice();
    let shifted: Vec<i64> = s.t.iter().map(|t| t - t0).collect();
    let events =
        dvs_events::EventBuffer::from_arrays(shifted, s.x.to_vec(), s.y.to_vec(), s.on.to_vec())?;
    if t0 != 0 {
        eprintln!(
            "note: times are shifted by {} us so that they count from 0, as this format's clock does",
            -t0
        );
    }
    if !rec.frames.is_empty() || !rec.imu.is_empty() {
        eprintln!(
            "note: {} frames and {} IMU samples are dropped: this format holds events only",
            rec.frames.len(),
            rec.imu.len()
        );
    }
    use dvs_events::prophesee::{Encoding, write_dat, write_raw};
    match to {
        OutFormat::Evt2 => write_raw(out, Encoding::Evt2, rec.resolution, events.as_slice())?,
        OutFormat::Dat => write_dat(out, rec.resolution, events.as_slice())?,
        _ => write_raw(out, Encoding::Evt3, rec.resolution, events.as_slice())?,
    }
    if let Some(p) = gt {
        let flow: Vec<_> = rec
            .flow
            .iter()
            .map(|f| dvs_events::FlowField {
                t0: f.t0 - t0,
                t1: f.t1 - t0,
                ..f.clone()
            })
            .collect();
        dvs_events::gt_npz::write_gt_npz(&p, &flow)?;
    }
    Ok(())
}

/// The data-layer tour (`demo --formats`): a synthetic stream written in every format,
/// read back and checked, summarised, and drawn in each representation.
fn demo(out: &Path, seed: u64) -> Result<()> {
    let t0 = Instant::now();
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let res = Resolution::DAVIS346;
    println!("[1/4] generating 1 s of moving bars at {res} (seed {seed})");
    let s = synthetic::moving_bars(res, 1_000_000, 0.2, 40_000, seed);
    println!("      {} events, {} frames", s.events.len(), s.frames.len());

    println!("[2/4] writing and re-reading each format");
    let rpg_dir = out.join("bars-rpg");
    // The tour's own folder: replaced on every run.
    rpg::write_rpg(
        &rpg_dir,
        &s.events,
        &s.frames,
        &[],
        dvs_events::Overwrite::Replace,
    )?;
    let aedat = out.join("bars.aedat4");
    write_aedat(&aedat, res, Compression::Lz4, &s.events, &s.frames, &[])?;
    let mut paths = vec![rpg_dir, aedat];
    #[cfg(feature = "hdf5")]
    {
        let p = out.join("bars_data.hdf5");
        dvs_events::mvsec::write_mvsec_data(
            &p,
            dvs_events::mvsec::Camera::Left,
            res,
            &s.events,
            &s.frames,
            &[],
        )?;
        paths.push(p);
    }
    for p in &paths {
        let rec = Recording::open(p)?;
        if rec.events != s.events || rec.frames.len() != s.frames.len() {
            bail!("{}: read back differs from what was written", p.display());
        }
        println!(
            "      {}: {} identical events, {} frames",
            rec.format,
            rec.events.len(),
            rec.frames.len()
        );
    }
    paths.truncate(1);
    let info = dvs_events::inspect(&paths[0])?;
    println!("{info}");

    println!("[3/4] building representations of the window 200-250 ms");
    let (a, b) = (200_000, 250_000);
    let w = s.events.time_range(a, b);
    let spikes = repr::spike_tensor(
        w,
        res,
        a,
        repr::bins_for(a, b, 1000),
        1000,
        SpikeMode::Binary,
    )?;
    let counts = repr::count_image(w, res)?;
    let voxel = repr::voxel_grid(w, res, 5, VoxelTime::Window { t0: a, t1: b })?;
    let mut hpf = HighPassFilter::new(res, 20.0, 0);
    hpf.update(s.events.time_range(0, b))?;
    let mut leaky = LeakyIntegrator::new(res, 0.9)?;
    leaky.update(s.events.time_range(0, b))?;
    let vf = repr::virtual_frame(w, res)?;
    println!(
        "      spike tensor {:?} with {} spikes ({:.3} % active)",
        spikes.dim(),
        spikes.sum(),
        100.0 * spikes.sum() / spikes.len() as f32
    );

    println!("[4/4] writing pictures to {}", out.display());
    png::save_polarity(&out.join("counts.png"), counts.view())?;
    png::save_signed_gray(
        &out.join("voxel-bin2.png"),
        voxel.index_axis(ndarray_axis0(), 2),
    )?;
    png::save_signed_gray(&out.join("high-pass.png"), hpf.image_at(b).view())?;
    png::save_signed_gray(&out.join("leaky.png"), leaky.image().view())?;
    png::save_magnitude_gray(&out.join("virtual-frame.png"), vf.view())?;
    if let Some(f) = s.frames.iter().find(|f| f.t >= a) {
        png::save_gray8(&out.join("aps-frame.png"), &f.image)?;
    }
    println!("done in {:.1} s", t0.elapsed().as_secs_f64());
    Ok(())
}

fn ndarray_axis0() -> dvs_events::ndarray::Axis {
    dvs_events::ndarray::Axis(0)
}

/// What `spikeflow info` says of a recording's ground truth: the flow fields (count,
/// span, share of valid pixels, mean magnitude) and the simulator's per-frame edge and
/// depth maps when `frame_truth.npz` lies beside it.
fn print_truth(path: &std::path::Path, gt: Option<&std::path::Path>) -> Result<()> {
    if let Some(gt) = gt.filter(|p| p.extension().is_some_and(|e| e == "npz")) {
        let flows = dvs_events::gt_npz::read_gt_npz(gt, Default::default())?;
        let (mut valid, mut all, mut sum) = (0usize, 0usize, 0f64);
        for f in &flows {
            for (u, v) in f.u.iter().zip(f.v.iter()) {
                all += 1;
                if u.is_finite() && v.is_finite() {
                    valid += 1;
                    sum += f64::from(u.hypot(*v));
                }
            }
        }
        if let (Some(a), Some(b)) = (flows.first(), flows.last()) {
            println!(
                "GT flow       {} fields from {:.3} to {:.3} s, {:.1} % of pixels valid, mean |flow| {:.3} px",
                flows.len(),
                a.t0 as f64 * 1e-6,
                b.t1 as f64 * 1e-6,
                100.0 * valid as f64 / all.max(1) as f64,
                sum / valid.max(1) as f64
            );
        }
    }
    let dir = if path.is_dir() {
        path
    } else {
        path.parent().unwrap_or(path)
    };
    let truth = dir.join("frame_truth.npz");
    if truth.is_file() {
        let t = dvs_sim::output::read_frame_truth(&truth)?;
        let depth = t.depth.map_or("no depth".to_string(), |d| {
            let finite = d.iter().copied().filter(|v| v.is_finite());
            let (lo, hi) = finite.fold((f32::INFINITY, 0f32), |(a, b), v| (a.min(v), b.max(v)));
            format!("depth {lo:.2}-{hi:.2} m")
        });
        println!("frame truth   edge maps for {} frames, {depth}", t.t.len());
    }
    Ok(())
}
