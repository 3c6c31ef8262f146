//! Evaluation of a network on a [`Sequence`]: per frame pair, the flows of its slices
//! (event-driven or dense) composed over the window and scored by `flow-eval`'s protocol
//! against the ground truth (AEE, outliers, n-px accuracies; SNN paper Table 1), beside
//! zero flow; the photometric error of the predicted vs zero flow on the frames (the check
//! that needs no ground truth), for the dense flow and for the flow kept at the pixels
//! with events, where the AEE reads it; spike activity per layer and the energy analysis
//! (Table 2); inference time per slice.

use crate::config::Kind;
use crate::data::{Sample, Sequence};
use crate::error::Result;
use crate::event::EventNet;
use crate::model::FlowNet;
use crate::progress::Progress;
use dvs_events::FlowField;
use flow_eval::baseline::{HpfLk, LkConfig};
use flow_eval::energy::EnergyReport;
use flow_eval::metrics::Aggregate;
use flow_eval::protocol::{EvalConfig, Evaluator};
use ndarray::Array2;
use serde::{Deserialize, Serialize};
use stbp_autograd::{Tape, Tensor};
use std::time::Instant;

/// Which inference path runs the spiking network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Engine {
    /// Spike scattering, cost proportional to the spikes (the default).
    #[default]
    EventDriven,
    /// The training tape's dense convolutions.
    Dense,
}

impl Engine {
    /// This engine where it can run `net`, else the dense one (the analog twin has no
    /// event-driven path).
    pub fn for_network(self, net: &FlowNet) -> Engine {
        match self {
            Engine::EventDriven if net.config.runs_event_driven() => Engine::EventDriven,
            _ => Engine::Dense,
        }
    }
}

/// Predicts composed flows for samples of one sequence size.
#[derive(Debug)]
pub struct Predictor<'a> {
    pub net: &'a FlowNet,
    pub engine: Engine,
    event: Option<EventNet>,
    h: usize,
    w: usize,
    /// Per layer: spikes entering it, summed over all slices run.
    pub input_spikes: Vec<f64>,
    pub output_spikes: Vec<f64>,
    /// Per spiking layer, per output channel: spikes emitted over all slices run.
    pub channel_spikes: Vec<Vec<f64>>,
    pub steps: u64,
    pub slices: u64,
    pub slice_seconds: f64,
    pub slice_duration_us: i64,
    /// A network that carries its state (`Spiking::carry_intervals`): the dense path's
    /// state after the last slice run (the event-driven engine keeps its own).
    carried: Option<crate::model::Membranes>,
    /// The end of the last sample [`Predictor::sample_in`] ran: a sample that begins
    /// there continues from its state.
    carried_to: Option<i64>,
}

impl<'a> Predictor<'a> {
    pub fn new(net: &'a FlowNet, engine: Engine, h: usize, w: usize) -> Result<Self> {
        let event = match (net.config.kind(), engine) {
            (Kind::Spiking, Engine::EventDriven) => Some(EventNet::new(net, h, w)?),
            _ => None,
        };
        let layers = net.layers();
        let n = layers.len();
        let channel_spikes = layers
            .iter()
            .filter(|l| l.role == crate::topology::Role::Neurons)
            .map(|l| vec![0.0; l.c_out])
            .collect();
        Ok(Predictor {
            net,
            engine,
            event,
            h,
            w,
            input_spikes: vec![0.0; n],
            output_spikes: vec![0.0; n - 1],
            channel_spikes,
            steps: 0,
            slices: 0,
            slice_seconds: 0.0,
            slice_duration_us: 0,
            carried: None,
            carried_to: None,
        })
    }

    /// Back to rest, for a network that carries its state from slice to slice (a no-op
    /// for the others, which start every slice from rest).
    pub fn reset_state(&mut self) {
        self.carried = None;
        self.carried_to = None;
        if let Some(ev) = &mut self.event {
            ev.reset();
        }
    }

    /// Flow `[2, H, W]` of one slice (flat `[steps, 2, H, W]` spike indices). A network
    /// that carries its state starts from where the last slice run ended.
    pub fn slice(&mut self, active: &[u32], steps: usize, duration_us: i64) -> Result<Vec<f32>> {
        let start = Instant::now();
        let flow = match &mut self.event {
            Some(ev) => {
                let f = ev.run(active, steps)?;
                for (a, b) in self.input_spikes.iter_mut().zip(&ev.input_spikes) {
                    *a += *b as f64;
                }
                for (a, b) in self.output_spikes.iter_mut().zip(&ev.output_spikes) {
                    *a += *b as f64;
                }
                for (a, b) in self.channel_spikes.iter_mut().zip(&ev.channel_spikes) {
                    a.iter_mut().zip(b).for_each(|(a, b)| *a += *b as f64);
                }
                f
            }
            None => {
                let (h, w) = (self.h, self.w);
                let mut dense = vec![0f32; steps * 2 * h * w];
                for &a in active {
                    if let Some(c) = dense.get_mut(a as usize) {
                        *c = 1.0;
                    }
                }
                let from = self.carried.take();
                let out = self
                    .net
                    .infer_dense_from(&dense, steps, h, w, from.as_ref())?;
                if self.net.config.carry_intervals().is_some() {
                    self.carried = Some(out.membranes);
                }
                for (a, b) in self.input_spikes.iter_mut().zip(&out.input_spikes) {
                    *a += b;
                }
                for (a, b) in self.output_spikes.iter_mut().zip(&out.output_spikes) {
                    *a += b;
                }
                for (a, b) in self.channel_spikes.iter_mut().zip(&out.channel_spikes) {
                    a.iter_mut().zip(b).for_each(|(a, b)| *a += b);
                }
                out.flow
            }
        };
        self.slice_seconds += start.elapsed().as_secs_f64();
        self.slices += 1;
        // The network's steps with `slice_steps` (as the event-driven engine counts them),
        // else the spike tensor's.
        let slice_steps = self.net.config.spiking().and_then(|s| s.slice_steps);
        let run = slice_steps.unwrap_or(steps);
        self.steps += (run + self.net.config.drain_steps()) as u64;
        self.slice_duration_us += duration_us;
        Ok(flow)
    }

    /// `seq`'s sample `s` ([`Predictor::sample`]). A network that carries its state
    /// continues from the last sample run when that one ended where `s` begins; else it
    /// starts from rest and first runs (without counting them in its figures) the
    /// `carry_intervals` samples before `s`, as training does.
    pub fn sample_in(&mut self, seq: &Sequence, s: &Sample) -> Result<Vec<f32>> {
        if let Some(m) = self.net.config.carry_intervals()
            && self.carried_to != Some(s.t0)
        {
            self.reset_state();
            let figures = self.figures();
            for j in seq.preceding(s, m) {
                self.sample(&seq.samples[j])?;
            }
            self.restore(figures);
        }
        let flow = self.sample(s)?;
        self.carried_to = Some(s.t1);
        Ok(flow)
    }

    /// The figures [`Predictor::slice`] adds to, to be put back by [`Predictor::restore`].
    fn figures(&self) -> Figures {
        Figures {
            input_spikes: self.input_spikes.clone(),
            output_spikes: self.output_spikes.clone(),
            channel_spikes: self.channel_spikes.clone(),
            counters: (
                self.steps,
                self.slices,
                self.slice_seconds,
                self.slice_duration_us,
            ),
        }
    }

    fn restore(&mut self, f: Figures) {
        self.input_spikes = f.input_spikes;
        self.output_spikes = f.output_spikes;
        self.channel_spikes = f.channel_spikes;
        (
            self.steps,
            self.slices,
            self.slice_seconds,
            self.slice_duration_us,
        ) = f.counters;
    }

    /// The sample's slices' flows composed over its window, `[2, H, W]`.
    pub fn sample(&mut self, s: &Sample) -> Result<Vec<f32>> {
        let (h, w) = (self.h, self.w);
        let mut flows = Vec::with_capacity(s.slices.len());
        for c in &s.slices {
            flows.push(self.slice(&c.active, c.steps, c.own_us(s.t0))?);
        }
        compose(&flows, h, w)
    }

    /// Spike activity per spiking layer (an analog readout's layer, which fires nothing,
    /// left out): spikes per neuron per time step. For the analog
    /// twin, which runs once per slice: the share of non-zero activations per slice.
    pub fn layer_activity(&self) -> Vec<(String, f64)> {
        let passes = if self.net.config.kind() == Kind::Spiking {
            self.steps
        } else {
            self.slices
        };
        let passes = passes.max(1) as f64;
        let readout = self.net.readout_layer();
        self.net
            .layers()
            .iter()
            .zip(&self.output_spikes)
            .filter(|(l, _)| Some(l.name) != readout)
            .map(|(l, s)| {
                let neurons = l.neurons(self.h, self.w) as f64;
                (l.name.to_string(), s / (neurons * passes))
            })
            .collect()
    }

    /// Per spiking layer: its name, its channels that have not fired in any slice run so
    /// far (the analog twin: whose activation has been zero throughout), and its
    /// channels. A channel silent over a whole recording gets no surrogate gradient
    /// from it either: the layer works at the width of its live channels.
    pub fn silent_channels(&self) -> Vec<(String, usize, usize)> {
        let readout = self.net.readout_layer();
        self.net
            .layers()
            .iter()
            .filter(|l| l.role == crate::topology::Role::Neurons)
            .zip(&self.channel_spikes)
            .filter(|(l, _)| Some(l.name) != readout)
            .map(|(l, c)| {
                let silent = c.iter().filter(|s| **s == 0.0).count();
                (l.name.to_string(), silent, c.len())
            })
            .collect()
    }

    /// Table 2 figures for the slices run so far (spiking networks).
    pub fn energy(&self) -> Option<EnergyReport> {
        if self.net.config.kind() != Kind::Spiking || self.steps == 0 {
            return None;
        }
        let per_step: Vec<f64> = self
            .input_spikes
            .iter()
            .map(|s| s / self.steps as f64)
            .collect();
        Some(flow_eval::energy::energy(
            &self.net.energy_layers(self.h, self.w),
            &per_step,
        ))
    }
}

/// A [`Predictor`]'s figures at one moment.
#[derive(Debug)]
struct Figures {
    input_spikes: Vec<f64>,
    output_spikes: Vec<f64>,
    channel_spikes: Vec<Vec<f64>>,
    counters: (u64, u64, f64, i64),
}

/// `f = f_1 + f_2 ∘ (id + f_1) + ...` of `[2, H, W]` flows (no gradient).
pub fn compose(flows: &[Vec<f32>], h: usize, w: usize) -> Result<Vec<f32>> {
    let mut tape = Tape::no_grad();
    let vars = flows
        .iter()
        .map(|f| Ok(tape.leaf(Tensor::new(&[1, 2, h, w], f.clone())?, false)))
        .collect::<Result<Vec<_>>>()?;
    Ok(match flow_losses::compose(&mut tape, &vars)? {
        Some(v) => tape.value(v).data().to_vec(),
        None => vec![0.0; 2 * h * w],
    })
}

/// Mean Charbonnier photometric error `ρ(I_0 - I_1(x + f))` over the pixels whose flowed
/// position stays inside, for `flow` and for zero flow on the same pixels.
pub fn photometric_errors(
    i0: &[f32],
    i1: &[f32],
    flow: &[f32],
    h: usize,
    w: usize,
) -> Result<(f64, f64)> {
    let mut tape = Tape::no_grad();
    let img = tape.leaf(Tensor::new(&[1, 1, h, w], i1.to_vec())?, false);
    let f = tape.leaf(Tensor::new(&[1, 2, h, w], flow.to_vec())?, false);
    let warped = tape.warp(img, f)?;
    let mask = tape.warp_mask(f)?;
    let rho = |d: f32| ((d * d + 1e-6) as f64).powf(0.45);
    let (mut p, mut z, mut n) = (0.0, 0.0, 0usize);
    for (k, m) in mask.data().iter().enumerate() {
        if *m > 0.0 {
            p += rho(i0[k] - tape.value(warped).data()[k]);
            z += rho(i0[k] - i1[k]);
            n += 1;
        }
    }
    let n = n.max(1) as f64;
    Ok((p / n, z / n))
}

/// `flow` (`[2, H, W]`) kept at the pixels where `events` has an event and set to zero
/// elsewhere: the sparse flow that the AEE scores (at event pixels only). Events outside
/// `H x W` are ignored.
pub fn event_masked(
    flow: &[f32],
    events: dvs_events::EventSlice<'_>,
    h: usize,
    w: usize,
) -> Vec<f32> {
    let fired = flow_eval::protocol::event_pixels(events, h, w);
    flow.iter()
        .zip(fired.iter().cycle())
        .map(|(&v, &f)| if f { v } else { 0.0 })
        .collect()
}

/// Evaluation of one sequence.
#[derive(Debug, Clone, Serialize)]
pub struct SeqReport {
    pub name: String,
    pub kind: Kind,
    /// The network's event gate (`NetConfig::event_gate`), if it has one.
    pub event_gate: Option<crate::config::EventGate>,
    pub engine: Engine,
    pub slicing: String,
    pub samples: usize,
    pub protocol: String,
    /// Against ground truth (absent without GT).
    pub metrics: Option<Aggregate>,
    pub zero_flow: Option<Aggregate>,
    /// Mean photometric error with the predicted and with zero flow.
    pub photometric: f64,
    pub photometric_zero: f64,
    /// Mean photometric error with the predicted flow kept at the event pixels
    /// ([`event_masked`]; zero flow elsewhere), and with zero flow on the same pixels
    /// (those whose masked flow stays inside the frame).
    pub photometric_events: f64,
    pub photometric_events_zero: f64,
    /// Mean FWL and RSAT of the prediction and of the ground truth (see [`Scores`]).
    pub warp: Option<(f64, f64)>,
    pub warp_gt: Option<(f64, f64)>,
    pub layer_activity: Vec<(String, f64)>,
    /// [`Predictor::silent_channels`] over the sequence.
    pub silent_channels: Vec<(String, usize, usize)>,
    pub energy: Option<EnergyReport>,
    pub slices: u64,
    pub mean_steps: f64,
    pub ms_per_slice: f64,
    pub mean_slice_ms: f64,
    pub seconds: f64,
}

/// Scores of one predictor on a sequence.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Scores {
    pub samples: usize,
    pub metrics: Option<Aggregate>,
    pub zero_flow: Option<Aggregate>,
    pub photometric: f64,
    pub photometric_zero: f64,
    /// With the flow kept at the event pixels ([`event_masked`]), and zero flow's on the
    /// same pixels.
    pub photometric_events: f64,
    pub photometric_events_zero: f64,
    /// Mean FWL and RSAT over the windows ([`flow_eval::warp`]; zero flow scores 1 and 1),
    /// of the prediction and of the ground truth.
    pub warp: Option<(f64, f64)>,
    pub warp_gt: Option<(f64, f64)>,
}

/// The samples an evaluation of at most `max` samples uses: evenly spread, in order.
pub fn chosen(seq: &Sequence, max: Option<usize>) -> Vec<usize> {
    let total = seq.samples.len();
    let take = max.unwrap_or(total).min(total);
    (0..take).map(|i| i * total / take.max(1)).collect()
}

/// Scores the classical baseline, HPF + Lucas-Kanade ([`flow_eval::baseline`]), with
/// its default settings on the samples `chosen` of `seq`, as [`score`] scores a network.
pub fn score_lucas_kanade(
    seq: &Sequence,
    cfg: &EvalConfig,
    chosen: &[usize],
    progress: &dyn Progress,
) -> Result<Scores> {
    let res = dvs_events::Resolution::new(seq.width as u16, seq.height as u16);
    let t_start = seq.events.timestamps().first().copied().unwrap_or(0);
    let mut lk = HpfLk::new(res, t_start, LkConfig::default());
    score(seq, cfg, chosen, progress, |s| {
        Ok(lk.predict(seq.events.as_slice(), s.t0, s.t1)?)
    })
}

/// Scores `predict` (a flow `[2, H, W]` per sample, called in time order) on the
/// samples `chosen` of `seq` against GT and zero flow.
pub fn score(
    seq: &Sequence,
    cfg: &EvalConfig,
    chosen: &[usize],
    progress: &dyn Progress,
    mut predict: impl FnMut(&Sample) -> Result<Vec<f32>>,
) -> Result<Scores> {
    let (h, w) = (seq.height, seq.width);
    let mut ev = Evaluator::new(cfg.clone());
    let mut zero = Evaluator::new(cfg.clone());
    progress.begin(&format!("evaluating {}", seq.name), chosen.len() as u64);

    let (mut photo, mut photo0, mut np) = (0.0, 0.0, 0usize);
    let (mut photo_ev, mut photo_ev0) = (0.0, 0.0);
    let (mut warp, mut warp_gt) = (Vec::new(), Vec::new());
    let zeros = Array2::<f32>::zeros((h, w));
    for (done, &k) in chosen.iter().enumerate() {
        let s = &seq.samples[k];
        let f = predict(s)?;
        let (p, z) = photometric_errors(&s.i0, &s.i1, &f, h, w)?;
        let events = seq
            .events
            .as_slice()
            .get_range(s.events.clone())
            .unwrap_or_else(|| dvs_events::EventSlice::empty());
        let (pe, ze) = photometric_errors(&s.i0, &s.i1, &event_masked(&f, events, h, w), h, w)?;
        photo += p;
        photo0 += z;
        photo_ev += pe;
        photo_ev0 += ze;
        np += 1;
        let plane = |c: usize| {
            Array2::from_shape_vec((h, w), f[c * h * w..(c + 1) * h * w].to_vec())
                .map_err(|e| crate::Error::Data(e.to_string()))
        };
        let field = FlowField {
            t0: s.t0,
            t1: s.t1,
            u: plane(0)?,
            v: plane(1)?,
        };
        warp.extend(flow_eval::warp::warp_quality(&field, events)?);
        if !seq.gt.is_empty() {
            if let Ok((u, v)) = flow_eval::gt::gt_for_window(&seq.gt, s.t0, s.t1)? {
                let truth = FlowField {
                    u,
                    v,
                    ..field.clone()
                };
                warp_gt.extend(flow_eval::warp::warp_quality(&truth, events)?);
            }
            ev.add(&field, events, &seq.gt)?;
            let zf = FlowField {
                t0: s.t0,
                t1: s.t1,
                u: zeros.clone(),
                v: zeros.clone(),
            };
            zero.add(&zf, events, &seq.gt)?;
        }
        progress.at(done as u64 + 1, "");
    }
    progress.end();
    // Blank frames give no photometric error.
    let n = if seq.frameless {
        f64::NAN
    } else {
        np.max(1) as f64
    };
    Ok(Scores {
        samples: np,
        metrics: ev.aggregate(),
        zero_flow: zero.aggregate(),
        photometric: photo / n,
        photometric_zero: photo0 / n,
        photometric_events: photo_ev / n,
        photometric_events_zero: photo_ev0 / n,
        warp: flow_eval::warp::mean_quality(&warp),
        warp_gt: flow_eval::warp::mean_quality(&warp_gt),
    })
}

/// Evaluates `net` on (at most `max_samples`, evenly spread) samples of `seq`.
pub fn evaluate(
    net: &FlowNet,
    seq: &Sequence,
    engine: Engine,
    cfg: &EvalConfig,
    max_samples: Option<usize>,
    progress: &dyn Progress,
) -> Result<SeqReport> {
    let start = Instant::now();
    let mut pred = Predictor::new(net, engine, seq.height, seq.width)?;
    let sc = score(seq, cfg, &chosen(seq, max_samples), progress, |s| {
        pred.sample_in(seq, s)
    })?;
    Ok(SeqReport {
        name: seq.name.clone(),
        kind: net.config.kind(),
        event_gate: net.config.event_gate,
        engine,
        slicing: if seq.frameless {
            format!(
                "{} (no frames: {:.1} ms windows)",
                seq.config.slicing.name(),
                crate::data::FRAMELESS_SLICE_US as f64 / 1e3
            )
        } else {
            seq.config.slicing.name()
        },
        samples: sc.samples,
        protocol: cfg.describe(),
        metrics: sc.metrics,
        zero_flow: sc.zero_flow,
        photometric: sc.photometric,
        photometric_zero: sc.photometric_zero,
        photometric_events: sc.photometric_events,
        photometric_events_zero: sc.photometric_events_zero,
        warp: sc.warp,
        warp_gt: sc.warp_gt,
        layer_activity: pred.layer_activity(),
        silent_channels: pred.silent_channels(),
        energy: pred.energy(),
        slices: pred.slices,
        mean_steps: pred.steps as f64 / pred.slices.max(1) as f64,
        ms_per_slice: pred.slice_seconds * 1e3 / pred.slices.max(1) as f64,
        mean_slice_ms: pred.slice_duration_us as f64 / 1e3 / pred.slices.max(1) as f64,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// The protocol for a sequence of datasets.toml: MVSEC's (crop already applied by the
/// [`Sequence`], top 190 rows for outdoor), or every event pixel for the others.
pub fn protocol_for(kind: &str, name: &str, dt_frames: usize) -> EvalConfig {
    let mut c = EvalConfig::mvsec(name.starts_with("outdoor"), dt_frames);
    c.crop = None;
    if kind != "mvsec" {
        c.top_rows = None;
    }
    c
}

fn pct(v: f64) -> String {
    format!("{:.1}", 100.0 * v)
}

/// Table 1 as Markdown: per sequence, AEE / outliers / 1-px accuracy of the network and
/// of zero flow, the photometric errors, and FWL / RSAT (the ground truth's beside).
pub fn table1_markdown(reports: &[SeqReport]) -> String {
    let mut s = String::from(
        "| sequence | network | slicing | windows | AEE | outliers % | acc 1px % | zero-flow AEE | photometric (pred / zero) | at the event pixels (pred / zero) | FWL / RSAT (GT's) |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in reports {
        let (aee, out, a1, w) = r
            .metrics
            .map_or(("-".into(), "-".into(), "-".into(), 0), |m| {
                (
                    format!("{:.3}", m.aee),
                    pct(m.outliers),
                    pct(m.acc1),
                    m.windows,
                )
            });
        let z = r.zero_flow.map_or("-".into(), |m| format!("{:.3}", m.aee));
        let network = match r.event_gate {
            Some(g) => format!("{:?}, event gate {}:{}", r.kind, g.radius, g.events),
            None => format!("{:?}", r.kind),
        };
        s += &format!(
            "| {} | {network} | {} | {w} | {aee} | {out} | {a1} | {z} | {} / {} | {} / {} | {} |\n",
            r.name,
            r.slicing,
            num4(r.photometric),
            num4(r.photometric_zero),
            num4(r.photometric_events),
            num4(r.photometric_events_zero),
            warp_cell(r.warp, r.warp_gt),
        );
    }
    s
}

/// Four decimals, or `-` where the figure is undefined (NaN: no gray frames).
fn num4(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.4}")
    } else {
        "-".into()
    }
}

/// `FWL / RSAT (GT's FWL / RSAT)`, `-` where a window had no events.
fn warp_cell(pred: Option<(f64, f64)>, gt: Option<(f64, f64)>) -> String {
    let pair = |q: Option<(f64, f64)>| q.map_or("-".into(), |(f, r)| format!("{f:.3} / {r:.3}"));
    match gt {
        Some(_) => format!("{} ({})", pair(pred), pair(gt)),
        None => pair(pred),
    }
}

/// Table 2 as Markdown: spike activity, SNN accumulates, CNN multiply-accumulates per
/// step and the energy, with the layer activities below.
pub fn table2_markdown(reports: &[SeqReport]) -> String {
    let mut s = String::from(
        "| sequence | spike activity % | SNN ops / step | CNN ops / step | SNN energy (µJ / step) | CNN energy (µJ / step) | CNN / SNN |\n|---|---|---|---|---|---|---|\n",
    );
    for r in reports {
        if let Some(e) = r.energy {
            s += &format!(
                "| {} | {:.3} | {:.3e} | {:.3e} | {:.3} | {:.3} | {:.1} |\n",
                r.name,
                100.0 * e.spike_activity,
                e.snn_ops,
                e.cnn_ops,
                e.snn_energy_pj / 1e6,
                e.cnn_energy_pj / 1e6,
                e.benefit
            );
        }
    }
    if let Some(r) = reports.iter().find(|r| r.energy.is_some()) {
        s += "\nSpike activity per layer (spikes per neuron per step, first sequence): ";
        let parts: Vec<String> = r
            .layer_activity
            .iter()
            .map(|(n, a)| format!("{n} {:.3} %", 100.0 * a))
            .collect();
        s += &parts.join(", ");
        s += "\nSilent channels per layer (no spike over the first sequence): ";
        let parts: Vec<String> = r
            .silent_channels
            .iter()
            .map(|(n, silent, all)| format!("{n} {silent} of {all}"))
            .collect();
        s += &parts.join(", ");
        s += "\n";
    }
    s
}
