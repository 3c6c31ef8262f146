"""spikeflow: optical flow from event cameras with a spiking network trained by STBP.

Events are NumPy structured arrays with the fields ``t`` (µs, int64), ``x``, ``y``
(uint16) and ``p`` (bool, True for ON), the layout tonic uses, so they pass between the
two libraries as they are. Sensor sizes are ``(width, height)``.

- ``read(path)``: a whole recording (events, gray frames, IMU, ground-truth flow);
  ``EventReader(path)`` streams its events in chunks.
- ``slices(events, size, method, **options)``: a slicer's index ranges and times.
- ``count_images``, ``timestamp_image``, ``voxel_grid``, ``spike_tensor``, ``high_pass``,
  ``leaky``: the representations of the thesis and the SNN paper.
- ``simulate(preset, ...)``: simulator recordings with exact ground truth.
- ``FlowNet.load(checkpoint)`` / ``FlowNet.shipped("default")`` and ``.predict(events, size)``.
- ``flow_metrics`` (AEE, outliers, n-px accuracies; ``event_pixels`` for eval's mask)
  and ``warp_quality`` (FWL, RSAT).

Every error of the Rust core is raised as ``SpikeflowError`` (a ``ValueError``) with the
core's message; a missing file raises ``FileNotFoundError``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator, Optional, Sequence, Tuple, Union

import numpy as np

from . import _core
from ._core import SpikeflowError

__all__ = [
    "EVENT_DTYPE",
    "EventReader",
    "FlowNet",
    "Recording",
    "SpikeflowError",
    "count_images",
    "event_pixels",
    "events_from_arrays",
    "flow_metrics",
    "high_pass",
    "leaky",
    "read",
    "simulate",
    "slices",
    "spike_tensor",
    "timestamp_image",
    "voxel_grid",
    "warp_quality",
]

__version__ = _core.version()

#: The structured dtype of an event array.
EVENT_DTYPE = np.dtype([("t", "<i8"), ("x", "<u2"), ("y", "<u2"), ("p", "?")])

Size = Tuple[int, int]


def events_from_arrays(t, x, y, p) -> np.ndarray:
    """A structured event array from four parallel arrays (copied into one record each)."""
    t = np.asarray(t)
    out = np.empty(len(t), dtype=EVENT_DTYPE)
    out["t"] = t
    out["x"] = x
    out["y"] = y
    out["p"] = np.asarray(p).astype(bool)
    return out


def _fields(events) -> tuple:
    """Contiguous ``t, x, y, p`` arrays of the core's types, from a structured array (any
    field order and integer types, as tonic's) or a mapping with those keys."""
    names = events.dtype.names if isinstance(events, np.ndarray) else tuple(events.keys())
    missing = [k for k in "txyp" if k not in (names or ())]
    if missing:
        raise SpikeflowError(
            f"events need the fields t, x, y and p; missing {', '.join(missing)}"
        )

    def field(k, dtype):
        a = np.asarray(events[k])
        if a.dtype != dtype:
            a = a.astype(dtype)
        return np.ascontiguousarray(a)

    return (
        field("t", np.int64),
        field("x", np.uint16),
        field("y", np.uint16),
        field("p", np.bool_),
    )


@dataclass
class Recording:
    """Everything a recording holds. ``frames`` is ``(N, H, W)`` uint8 at ``frame_times``;
    ``imu`` is ``(M, 6)`` float32 (accelerometer xyz, gyroscope xyz, in the source's
    units) at ``imu_t``; ``flow`` is the ground truth ``(K, 2, H, W)`` float32 (u, v in
    pixels from ``flow_t[:, 0]`` to ``flow_t[:, 1]``; NaN where undefined), empty where
    the recording has none."""

    path: str
    format: str
    size: Size
    events: np.ndarray
    frame_times: np.ndarray
    frames: np.ndarray
    imu_t: np.ndarray
    imu: np.ndarray
    flow_t: np.ndarray
    flow: np.ndarray


def _recording(d: dict) -> Recording:
    events = events_from_arrays(d.pop("t"), d.pop("x"), d.pop("y"), d.pop("p"))
    return Recording(events=events, **d)


def read(path, size: Optional[Size] = None) -> Recording:
    """Reads a whole recording: an RPG folder, AEDAT 4, Prophesee RAW (EVT 2.0 / 3.0) or
    DAT, MVSEC ``_data.hdf5`` (where the core was built with hdf5), or a spikeflow .npz.
    ``size`` gives the sensor for formats that store none. Ground truth beside it
    (``flow_gt.npz``, MVSEC's) is read too."""
    return _recording(_core.read(str(path), size))


class EventReader:
    """A recording's events in chunks (structured arrays), in bounded memory::

        for chunk in spikeflow.EventReader("recording.raw"):
            ...
    """

    def __init__(self, path, size: Optional[Size] = None):
        self._inner = _core.EventReader(str(path), size)

    @property
    def size(self) -> Optional[Size]:
        """The sensor size, ``None`` where the file stores none."""
        return self._inner.size

    def __iter__(self) -> Iterator[np.ndarray]:
        for d in self._inner:
            yield events_from_arrays(d["t"], d["x"], d["y"], d["p"])


def slices(events, size: Size, method: str = "adaptive", **options) -> np.ndarray:
    """Cuts events into slices: an ``(n, 4)`` int64 array of rows ``start, end, t0, t1``
    (event indices ``[start, end)``, times ``[t0, t1)`` in µs).

    Methods and options (defaults as ``spikeflow slice``): ``"constant-time"``
    (``interval_us=10000``), ``"constant-count"`` (``count=5000``), ``"area-event-number"``
    (``area=32, area_k=700``), ``"adaptive"`` (the slicing paper; ``samples=10,
    hash="paper"|"phash"``), ``"atsltd"`` (``samples=10``), ``"motion"`` (ours:
    ``displacement_px=1.0``) and ``"at-times"`` (``times=[...]``, e.g. frame times)."""
    return _core.slices(_fields(events), size, method, **options)


def count_images(events, size: Size, ranges, dtype=np.float32) -> np.ndarray:
    """Events per pixel and polarity of each slice: ``(n, 2, H, W)``, channel 0 ON, 1
    OFF. ``ranges`` is ``(n, 2)`` event index ranges ``[start, end)``, or the rows of
    ``slices``. ``dtype`` is float32 (the network's input) or int16 (tonic's ``ToFrame``
    type, half the memory; counts saturate at 32767). tonic orders the channels OFF, ON."""
    r = np.ascontiguousarray(np.asarray(ranges, dtype=np.int64)[:, :2])
    return _core.count_images(_fields(events), size, r.ravel(), np.dtype(dtype).name)


def timestamp_image(events, size: Size, t0: int, t1: int) -> np.ndarray:
    """Latest event time per pixel and polarity, ``(t - t0) / (t1 - t0)``, 0 where none:
    ``(2, H, W)`` float32."""
    return _core.timestamp_image(_fields(events), size, int(t0), int(t1))


def voxel_grid(
    events, size: Size, bins: int, time: Union[str, Tuple[int, int]] = "span"
) -> np.ndarray:
    """Voxel grid ``(bins, H, W)`` float32 (thesis eq. 2.6), polarity ±1 split linearly
    between the two nearest bins. ``time="span"`` maps the first event to bin 0 and the
    last to bin B - 1; ``"tonic"`` maps the last to B, as tonic's ``ToVoxelGrid`` does (so
    the last event falls outside); ``(t0, t1)`` maps a window to ``[0, B - 1]``."""
    return _core.voxel_grid(_fields(events), size, int(bins), time)


def spike_tensor(
    events, size: Size, t0: int, bins: int, bin_us: int, count: bool = False
) -> np.ndarray:
    """The network's ON/OFF spike input ``(bins, 2, H, W)`` float32 for
    ``[t0, t0 + bins * bin_us)``: 1 where a pixel had an event of that polarity in a bin
    (the event count with ``count=True``)."""
    return _core.spike_tensor(
        _fields(events), size, int(t0), int(bins), int(bin_us), count
    )


def high_pass(events, size: Size, alpha: float, at: int, contrast: float = 1.0) -> np.ndarray:
    """High-pass filter reconstruction at time ``at`` (thesis eq. 4.1; cut-off ``alpha``
    in rad/s): ``(H, W)`` float32."""
    return _core.high_pass(_fields(events), size, float(alpha), int(at), float(contrast))


def leaky(events, size: Size, beta: float) -> np.ndarray:
    """Leaky integrator reconstruction (thesis eq. 4.2, ``L <- beta L + p``): ``(H, W)``
    float32."""
    return _core.leaky(_fields(events), size, float(beta))


def simulate(
    preset: str, duration: float = 1.0, size: Size = (128, 128), seed: int = 1
) -> Recording:
    """Simulates ``duration`` seconds of a preset (3-D: ``"room-flying"``,
    ``"street-driving"``, ``"rotation"``; 2-D: ``"indoor-flying"``, ``"driving"``,
    ``"street"``, ``"speed-change"``, ...) with exact ground-truth flow between
    consecutive frames. Deterministic per seed."""
    return _recording(_core.simulate(preset, float(duration), size, int(seed)))


class FlowNet:
    """A trained flow network: ``FlowNet.load(checkpoint)`` or ``FlowNet.shipped(name)``."""

    def __init__(self, inner):
        self._inner = inner

    @staticmethod
    def load(path) -> "FlowNet":
        """Loads a checkpoint: a run folder (its ``best``) or a checkpoint stem."""
        return FlowNet(_core.FlowNet.load(str(path)))

    @staticmethod
    def shipped(name: str = "default") -> "FlowNet":
        """A shipped network: ``"default"`` (the spiking network trained by STBP from
        fresh weights) or ``"converted"`` (trained without spikes, run in spiking
        neurons)."""
        return FlowNet(_core.FlowNet.shipped(name))

    @property
    def slicing(self) -> str:
        """The slicing the network was trained on."""
        return self._inner.slicing

    def crop(self, size: Size) -> Tuple[int, int, int, int]:
        """The rows ``r0:r1`` and columns ``c0:c1`` of a sensor of ``size`` the network
        sees (its flow's extent): ``(r0, r1, c0, c1)``."""
        return self._inner.crop(size)

    def predict(
        self,
        events,
        size: Size,
        frame_times: Optional[Sequence[int]] = None,
        method: Optional[str] = None,
        event_gate: Optional[str] = None,
        engine: str = "event-driven",
        **options,
    ) -> list:
        """The flow of every slice, as ``spikeflow infer`` computes it: a list of dicts
        with ``t0``, ``t1``, ``events`` and ``flow`` ``(2, H, W)`` float32 (u, v in pixels
        over the slice, on the network's crop of the sensor). A network trained per
        frame cuts at ``frame_times`` (only the slices between the first and last), or
        without them at 33.3 ms; ``method`` and ``options`` choose another slicer as
        ``slices`` names them. ``event_gate`` is ``"RADIUS:EVENTS"`` or ``"none"``."""
        ft = None if frame_times is None else np.ascontiguousarray(frame_times, dtype=np.int64)
        return self._inner.predict(
            _fields(events),
            size,
            frame_times=ft,
            method=method,
            event_gate=event_gate,
            engine=engine,
            **options,
        )

    def __repr__(self) -> str:
        return repr(self._inner)


def flow_metrics(flow, truth, mask=None) -> Optional[dict]:
    """AEE, outlier share (EE > 3 px and > 5 % of the truth) and 1 / 3 / 5 px accuracies
    of a flow ``(2, H, W)`` against the truth, over the pixels ``spikeflow eval`` scores:
    the truth finite and not zero (MVSEC marks missing truth by zero flow), and ``mask``
    true (``event_pixels`` gives eval's event mask); ``None`` when no pixel is scored."""
    m = None if mask is None else np.ascontiguousarray(mask, dtype=bool)
    return _core.flow_metrics(
        np.ascontiguousarray(flow, dtype=np.float32),
        np.ascontiguousarray(truth, dtype=np.float32),
        m,
    )


def event_pixels(events, size: Size) -> np.ndarray:
    """The pixels with at least one of the events, ``(H, W)`` bool: the mask ``spikeflow
    eval`` scores a window's flow over (events off the sensor are ignored)."""
    return _core.event_pixels(_fields(events), size)


def warp_quality(events, flow, t0: int, t1: int) -> Optional[Tuple[float, float]]:
    """Flow quality without ground truth over a window's events: ``(fwl, rsat)``, the
    flow warp loss (Stoffregen et al. 2020, higher is better) and the ratio of squared
    average timestamps (Hagenaars et al. 2021, lower is better); ``None`` where
    undefined. Zero flow scores 1 and 1."""
    return _core.warp_quality(
        _fields(events), np.ascontiguousarray(flow, dtype=np.float32), int(t0), int(t1)
    )
