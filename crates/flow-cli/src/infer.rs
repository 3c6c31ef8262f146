//! `spikeflow infer`: flow per slice of any recording, streamed in bounded memory, on
//! events alone. Frames, where the recording has them, serve only per-frame slicing.

use crate::net::{EngineArg, GateArg, engine_for, load_checkpoint, parse_gate, with_gate};
use crate::slicing::{SliceMethod, SlicerArgs};
use anyhow::{Context, Result, bail};
use clap::Args;
use dvs_events::{EventBuffer, Resolution};
use flow_net::data::{Crop, Slicing};
use flow_net::stream::{FRAMELESS_SLICE_US, SliceFlow, StreamInference};
use std::cell::RefCell;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::rc::Rc;

#[derive(Args)]
pub struct InferArgs {
    #[arg(long)]
    checkpoint: PathBuf,
    /// A recording: RPG folder, AEDAT 4, Prophesee RAW or DAT, MVSEC `_data.hdf5`, .npz.
    /// Events suffice; gray frames are used only for per-frame slicing.
    recording: PathBuf,
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    slicer: SlicerArgs,
    #[arg(long, value_enum, default_value = "event-driven")]
    engine: EngineArg,
    /// At most this many slices.
    #[arg(long)]
    max_slices: Option<usize>,
    /// Write the .npy and PNG of every Nth slice only (slices.csv lists them all), for
    /// recordings hours long.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    write_every: u64,
    /// As `eval --event-gate`.
    #[arg(long, value_parser = parse_gate)]
    event_gate: Option<GateArg>,
    /// The sensor size where the recording stores none (RPG folders without images, DAT).
    #[arg(long, value_parser = crate::parse_resolution)]
    resolution: Option<Resolution>,
    /// Frames of the animated preview (preview.gif), spread evenly over the recording; 0
    /// writes none.
    #[arg(long, default_value_t = 300)]
    preview_frames: usize,
}

/// What `infer` slices by: the method asked for, else the checkpoint's; the checkpoint's
/// per-frame slicing falls back to constant time on a recording without frames (asked
/// for, it is refused there).
fn choose_slicing(a: &SlicerArgs, trained: Slicing, frames: usize) -> (SliceMethod, i64, String) {
    let (trained_method, trained_interval) = match trained {
        Slicing::PerFrame => (SliceMethod::PerFrame, FRAMELESS_SLICE_US),
        Slicing::Adaptive => (SliceMethod::Adaptive, FRAMELESS_SLICE_US),
        Slicing::ConstantTime { dt_us } => (SliceMethod::ConstantTime, dt_us),
        Slicing::Motion { .. } => (SliceMethod::Motion, FRAMELESS_SLICE_US),
    };
    let method = a.method.unwrap_or(trained_method);
    let interval = a.interval_us.unwrap_or(trained_interval);
    if a.method.is_none() && method == SliceMethod::PerFrame && frames < 2 {
        let note = format!(
            "no gray frames: constant-time slices of {:.1} ms stand in for the network's \
             per-frame slicing (--method, --interval-us choose others)",
            interval as f64 / 1e3
        );
        return (SliceMethod::ConstantTime, interval, note);
    }
    (method, interval, String::new())
}

pub fn infer(a: InferArgs) -> Result<()> {
    let (net, cfg) = load_checkpoint(&a.checkpoint)?;
    let net = with_gate(net, a.event_gate);
    let info = dvs_events::inspect(&a.recording)?;
    let res = match (a.resolution, info.resolution, info.extent) {
        (Some(r), _, _) | (None, Some(r), _) => r,
        (None, None, Some(r)) => {
            eprintln!(
                "warning: {} stores no sensor size; using the events' extent {}x{} \
                 (give --resolution WxH)",
                a.recording.display(),
                r.width,
                r.height
            );
            r
        }
        (None, None, None) => bail!("{}: no events", a.recording.display()),
    };
    let crop = cfg.data.crop.unwrap_or_else(|| Crop::centred(res));
    crop.check_fits(res)
        .with_context(|| a.recording.display().to_string())?;
    let (h, w) = (crop.height(), crop.width());
    let (method, interval, note) =
        choose_slicing(&a.slicer, cfg.data.slicing, info.frame_times.len());
    if !note.is_empty() {
        eprintln!("{note}");
    }
    let crop_res = Resolution::new(w as u16, h as u16);
    let mut slicer_args = a.slicer.clone();
    if let Slicing::Motion { displacement_px } = cfg.data.slicing {
        slicer_args.displacement_px.get_or_insert(displacement_px);
    }
    let slicer = slicer_args.build(method, crop_res, &info.frame_times, interval)?;
    let engine = engine_for(a.engine, &net);
    let mut stream = StreamInference::new(&net, engine, crop, cfg.data, slicer)?;
    if let (SliceMethod::PerFrame, Some(first), Some(last)) =
        (method, info.frame_times.first(), info.frame_times.last())
    {
        stream = stream.only_within(*first, *last);
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let mut sink = Sink::new(
        &a.out,
        (h, w),
        a.max_slices,
        a.write_every as usize,
        &info,
        a.preview_frames,
    )?;
    let mut src = dvs_events::open_events(&a.recording, Some(res))?;
    let bar = indicatif::ProgressBar::new(info.n_events);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:40} {pos}/{len} events, {msg} [{elapsed} < {eta}]",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let mut chunk = EventBuffer::new();
    let mut ended = false;
    while !sink.full() {
        let n = src.read_chunk(&mut chunk)?;
        if n == 0 {
            stream.finish(|s| sink.add(s))?;
            ended = true;
            break;
        }
        stream.push(chunk.as_slice(), |s| sink.add(s))?;
        bar.inc(n as u64);
        bar.set_message(format!("{} slices", sink.slices));
    }
    bar.finish_and_clear();
    let slices = sink.slices;
    let (fwl, rsat, scored) = sink.finish()?;
    let p = stream.predictor();
    let per_slice_ms = p.slice_seconds * 1e3 / p.slices.max(1) as f64;
    let slice_ms = p.slice_duration_us as f64 / 1e3 / p.slices.max(1) as f64;
    let activity = p
        .energy()
        .map(|e| {
            format!(
                ", {:.2} % spikes per neuron per step",
                100.0 * e.spike_activity
            )
        })
        .unwrap_or_default();
    println!(
        "{slices} slices ({}{}) of {}: flow as .npy [2, {h}, {w}] (u, v in pixels over the slice), colour PNGs, slices.csv{} in {}",
        method_name(method, interval),
        if ended {
            ""
        } else {
            ", stopped at --max-slices"
        },
        a.recording.display(),
        if a.preview_frames > 0 {
            ", preview.gif"
        } else {
            ""
        },
        a.out.display()
    );
    println!(
        "{per_slice_ms:.2} ms per slice ({engine:?}) for slices of {slice_ms:.2} ms on average ({:.2}x real time){activity}",
        slice_ms / per_slice_ms.max(1e-9)
    );
    match (fwl, rsat) {
        (Some(f), Some(r)) => println!(
            "flow warp loss {f:.3}, RSAT {r:.3} (mean over {scored} slices; zero flow scores 1 and 1, higher FWL and lower RSAT are better)"
        ),
        _ => println!("no slice had events to score FWL and RSAT on"),
    }
    Ok(())
}

/// The slicing as the summary names it: the method's CLI name, with the interval for
/// constant time.
fn method_name(m: SliceMethod, interval_us: i64) -> String {
    let name = clap::ValueEnum::to_possible_value(&m)
        .map_or_else(String::new, |v| v.get_name().to_string());
    match m {
        SliceMethod::ConstantTime => format!("{name} {:.1} ms", interval_us as f64 / 1e3),
        _ => name,
    }
}

/// A `[2, H, W]` flow as colour (hue the direction, saturation the magnitude over the
/// slice's largest).
fn colour(flow: &ndarray::Array3<f32>) -> Vec<u8> {
    let u = flow.index_axis(ndarray::Axis(0), 0).to_owned();
    let v = flow.index_axis(ndarray::Axis(0), 1).to_owned();
    let max = u
        .iter()
        .zip(v.iter())
        .map(|(a, b)| a.hypot(*b))
        .fold(0.0f32, f32::max)
        .max(1e-3);
    flow_eval::colour::flow_to_rgb(&u, &v, max)
}

/// Where the slices' flows go: one `.npy` and PNG each, an index written as it grows,
/// and the preview. Every file appears atomically.
struct Sink {
    out: PathBuf,
    h: usize,
    w: usize,
    max: usize,
    every: usize,
    slices: usize,
    index: dvs_events::AtomicFile,
    preview: Option<Preview>,
    fwl: f64,
    rsat: f64,
    scored: usize,
}

impl Sink {
    fn new(
        out: &Path,
        (h, w): (usize, usize),
        max: Option<usize>,
        every: usize,
        info: &dvs_events::RecordingInfo,
        preview_frames: usize,
    ) -> Result<Self> {
        let mut index = dvs_events::AtomicFile::create(&out.join("slices.csv"))?;
        index.write_all(b"slice,t0_us,t1_us,events,steps,fwl,rsat,file\n")?;
        let preview = match (preview_frames, info.event_span) {
            (0, _) | (_, None) => None,
            (n, Some((t0, t1))) => Some(Preview::new(&out.join("preview.gif"), t0, t1, n)?),
        };
        Ok(Sink {
            out: out.to_path_buf(),
            h,
            w,
            max: max.unwrap_or(usize::MAX),
            every,
            slices: 0,
            index,
            preview,
            fwl: 0.0,
            rsat: 0.0,
            scored: 0,
        })
    }

    fn full(&self) -> bool {
        self.slices >= self.max
    }

    fn add(&mut self, s: SliceFlow) -> flow_net::Result<()> {
        if self.full() {
            return Ok(());
        }
        self.write(s).map_err(|e| flow_net::Error::File {
            path: self.out.clone(),
            reason: format!("{e:#}"),
        })
    }

    fn write(&mut self, s: SliceFlow) -> Result<()> {
        let (h, w) = (self.h, self.w);
        let i = self.slices;
        let to_file = i.is_multiple_of(self.every);
        let to_preview = self.preview.as_ref().is_some_and(|p| p.wants(s.t1));
        let mut file = String::new();
        if to_file || to_preview {
            let arr = ndarray::Array3::from_shape_vec((2, h, w), s.flow)?;
            let rgb = colour(&arr);
            if to_file {
                let name = format!("flow_{i:05}");
                let npy = self.out.join(format!("{name}.npy"));
                let tmp = dvs_events::temp_sibling(&npy);
                ndarray_npy::write_npy(&tmp, &arr)
                    .with_context(|| format!("writing {}", npy.display()))?;
                std::fs::rename(&tmp, &npy)
                    .with_context(|| format!("writing {}", npy.display()))?;
                let png = self.out.join(format!("{name}.png"));
                dvs_events::png::save_rgb(&png, w as u32, h as u32, &rgb)?;
                file = format!("{name}.npy");
            }
            if let Some(p) = self.preview.as_mut().filter(|_| to_preview) {
                p.add(s.t0, s.t1, w as u32, h as u32, &rgb)?;
            }
        }
        let (fwl, rsat) = match s.quality {
            Some(q) => {
                self.fwl += q.fwl;
                self.rsat += q.rsat;
                self.scored += 1;
                (format!("{:.5}", q.fwl), format!("{:.5}", q.rsat))
            }
            None => (String::new(), String::new()),
        };
        writeln!(
            self.index,
            "{i},{},{},{},{},{fwl},{rsat},{file}",
            s.t0, s.t1, s.events, s.steps
        )?;
        self.slices += 1;
        Ok(())
    }

    /// Closes the index and the preview; the mean FWL and RSAT over scored slices.
    fn finish(self) -> Result<(Option<f64>, Option<f64>, usize)> {
        self.index.commit()?;
        if let Some(p) = self.preview {
            p.finish()?;
        }
        let n = self.scored;
        let mean = |s: f64| (n > 0).then(|| s / n as f64);
        Ok((mean(self.fwl), mean(self.rsat), n))
    }
}

/// The preview's file, shared with the GIF encoder, which cannot hand its writer back:
/// once the encoder is dropped (writing the GIF trailer) the file is committed.
#[derive(Clone)]
struct SharedFile(Rc<RefCell<dvs_events::AtomicFile>>);

impl Write for SharedFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.borrow_mut().write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.0.borrow_mut().flush()
    }
}

/// An animated GIF of the flow, one frame per slice at evenly spread times, written as
/// it goes (bounded memory) and renamed into place at the end.
struct Preview {
    encoder: image::codecs::gif::GifEncoder<SharedFile>,
    file: SharedFile,
    next_t: f64,
    step_us: f64,
}

impl Preview {
    fn new(path: &Path, t0: i64, t1: i64, frames: usize) -> Result<Self> {
        let file = SharedFile(Rc::new(RefCell::new(dvs_events::AtomicFile::create(path)?)));
        let mut encoder = image::codecs::gif::GifEncoder::new_with_speed(file.clone(), 10);
        encoder.set_repeat(image::codecs::gif::Repeat::Infinite)?;
        Ok(Preview {
            encoder,
            file,
            next_t: t0 as f64,
            step_us: (t1 - t0).max(1) as f64 / frames as f64,
        })
    }

    /// Whether a slice ending at `t1` has reached the preview's clock.
    fn wants(&self, t1: i64) -> bool {
        (t1 as f64) > self.next_t
    }

    /// Adds the slice `[t0, t1)` as a frame and moves the clock past it.
    fn add(&mut self, t0: i64, t1: i64, w: u32, h: u32, rgb: &[u8]) -> Result<()> {
        while self.next_t < t1 as f64 {
            self.next_t += self.step_us;
        }
        let rgba: Vec<u8> = rgb
            .chunks_exact(3)
            .flat_map(|p| [p[0], p[1], p[2], 255])
            .collect();
        let img =
            image::RgbaImage::from_raw(w, h, rgba).context("preview frame of the wrong size")?;
        let ms = ((t1 - t0) as f64 / 1e3).clamp(20.0, 500.0) as u32;
        let delay = image::Delay::from_numer_denom_ms(ms, 1);
        self.encoder
            .encode_frame(image::Frame::from_parts(img, 0, 0, delay))?;
        Ok(())
    }

    fn finish(self) -> Result<()> {
        let Preview { encoder, file, .. } = self;
        drop(encoder);
        let file = Rc::try_unwrap(file.0)
            .map_err(|_| anyhow::anyhow!("the preview's file is still shared"))?
            .into_inner();
        file.commit()?;
        Ok(())
    }
}
