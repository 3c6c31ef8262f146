//! `FlowNet`: a trained network, from a checkpoint or shipped by name, predicting the flow
//! of each slice of an event stream as `spikeflow infer` does
//! (`flow_net::stream::StreamInference`: crop, slicing, event gate and engine alike).

use crate::{EventArrays, array3, err, event_slice, resolution, slicers};
use adaptive_slice::Slicer;
use dvs_events::Resolution;
use flow_net::config::EventGate;
use flow_net::data::{Crop, DataConfig, Slicing};
use flow_net::eval::Engine;
use flow_net::stream::{FRAMELESS_SLICE_US, StreamInference};
use flow_net::train::{Trainer, resolve_checkpoint};
use numpy::PyReadonlyArray1;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use std::borrow::Cow;
use std::path::PathBuf;

/// A trained flow network.
#[pyclass(module = "spikeflow")]
#[derive(Debug)]
pub struct FlowNet {
    net: flow_net::FlowNet,
    data: DataConfig,
    source: String,
}

impl FlowNet {
    fn from_trainer(t: Trainer, source: String) -> Self {
        FlowNet {
            net: t.net,
            data: t.config.data,
            source,
        }
    }

    /// The slicer `predict` uses: `method` with `options` if given, else the network's
    /// slicing; per-frame slicing cuts at `frame_times`, or without them at constant
    /// time of one training frame interval, as `spikeflow infer` does.
    fn slicer(
        &self,
        res: Resolution,
        method: Option<&str>,
        options: Option<&Bound<'_, PyDict>>,
        frame_times: Option<&[i64]>,
    ) -> PyResult<Box<dyn Slicer>> {
        if let Some(m) = method {
            let s: Box<dyn Slicer> = slicers::build(m, res, options)?;
            return Ok(s);
        }
        match (self.data.slicing, frame_times) {
            (Slicing::PerFrame, Some(times)) => Ok(Box::new(
                adaptive_slice::AtTimes::new(times.to_vec()).map_err(err)?,
            )),
            (Slicing::PerFrame, None) => Ok(Box::new(
                adaptive_slice::ConstantTime::new(FRAMELESS_SLICE_US).map_err(err)?,
            )),
            (s, _) => s
                .stream_slicer(res)
                .map_err(err)?
                .ok_or_else(|| err("the network's slicing has no streaming slicer")),
        }
    }
}

#[pymethods]
impl FlowNet {
    /// Loads a checkpoint: a run folder (its `best`) or a checkpoint stem.
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        let stem = resolve_checkpoint(&path);
        let t = Trainer::resume(&stem).map_err(err)?;
        Ok(Self::from_trainer(t, stem.display().to_string()))
    }

    /// A network shipped with spikeflow: "default" (STBP from fresh weights) or
    /// "converted" (trained without spikes, run in spiking neurons).
    #[staticmethod]
    fn shipped(name: &str) -> PyResult<Self> {
        let shipped = flow_net::shipped::by_name(name).map_err(err)?;
        let dir = tempfile::tempdir().map_err(err)?;
        let t = shipped.unpack(dir.path()).map_err(err)?;
        Ok(Self::from_trainer(t, format!("shipped:{name}")))
    }

    /// Where the network came from.
    #[getter]
    fn source(&self) -> &str {
        &self.source
    }

    /// The rows `r0..r1` and columns `c0..c1` of a sensor of `size` the network sees (its
    /// training crop, or the sensor's centre cut to multiples of 8): `(r0, r1, c0, c1)`.
    fn crop(&self, size: (u32, u32)) -> PyResult<(usize, usize, usize, usize)> {
        let res = resolution(size)?;
        let c = self.data.crop.unwrap_or_else(|| Crop::centred(res));
        Ok((c.r0, c.r1, c.c0, c.c1))
    }

    /// The slicing the network was trained on.
    #[getter]
    fn slicing(&self) -> String {
        self.data.slicing.name()
    }

    /// The flow of every slice of the events: a list of dicts with `t0`, `t1`, `events`
    /// and `flow` `(2, H, W)` float32 (u, v in pixels over the slice, on the crop).
    /// `frame_times` serve per-frame slicing; `method` and `options` choose another
    /// slicer, as `spikeflow.slices` names them; `event_gate` is "RADIUS:EVENTS" or
    /// "none"; `engine` "event-driven" or "dense".
    #[pyo3(signature = (events, size, frame_times=None, method=None, event_gate=None, engine="event-driven", **options))]
    #[allow(clippy::too_many_arguments)] // Python's keyword arguments
    fn predict<'py>(
        &self,
        py: Python<'py>,
        events: EventArrays<'py>,
        size: (u32, u32),
        frame_times: Option<PyReadonlyArray1<'py, i64>>,
        method: Option<&str>,
        event_gate: Option<&str>,
        engine: &str,
        options: Option<&Bound<'py, PyDict>>,
    ) -> PyResult<Bound<'py, PyList>> {
        let res = resolution(size)?;
        let ev = event_slice(&events)?;
        let crop = self.data.crop.unwrap_or_else(|| Crop::centred(res));
        crop.check_fits(res).map_err(err)?;
        // The network is copied only to give it another event gate.
        let net = match event_gate {
            None => Cow::Borrowed(&self.net),
            Some(g) => {
                let mut net = self.net.clone();
                net.config.event_gate = EventGate::parse(g).map_err(err)?;
                Cow::Owned(net)
            }
        };
        let engine = match engine {
            "event-driven" => Engine::EventDriven,
            "dense" => Engine::Dense,
            other => {
                return Err(err(format!(
                    "engine {other:?}: expected \"event-driven\" or \"dense\""
                )));
            }
        }
        .for_network(&net);
        let times = frame_times
            .as_ref()
            .map(|f| {
                f.as_slice()
                    .map_err(|_| err("frame_times is not contiguous"))
            })
            .transpose()?;
        let crop_res = Resolution::new(crop.width() as u16, crop.height() as u16);
        let slicer = self.slicer(crop_res, method, options, times)?;
        let per_frame = method.is_none() && self.data.slicing == Slicing::PerFrame;
        let mut stream =
            StreamInference::new(&net, engine, crop, self.data, slicer).map_err(err)?;
        if let (true, Some(times)) = (per_frame, times)
            && let (Some(first), Some(last)) = (times.first(), times.last())
        {
            stream = stream.only_within(*first, *last);
        }
        let mut flows = Vec::new();
        let mut keep = |s| {
            flows.push(s);
            Ok(())
        };
        stream.push(ev, &mut keep).map_err(err)?;
        stream.finish(&mut keep).map_err(err)?;
        let out = PyList::empty(py);
        let (h, w) = (crop.height(), crop.width());
        for s in flows {
            let d = PyDict::new(py);
            d.set_item("t0", s.t0)?;
            d.set_item("t1", s.t1)?;
            d.set_item("events", s.events)?;
            d.set_item("flow", array3(py, s.flow, (2, h, w))?)?;
            out.append(d)?;
        }
        Ok(out)
    }

    fn __repr__(&self) -> String {
        format!(
            "FlowNet({}, slicing {}, widths {:?})",
            self.source,
            self.data.slicing.name(),
            self.net.config.widths
        )
    }
}
