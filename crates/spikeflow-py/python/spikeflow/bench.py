"""Speed of spikeflow's frames and voxel grids against tonic and plain NumPy, on the same
events in the same run: the real DAVIS346 recording, and the same events tiled 20 times
(shifted in time) for a stream of 1.6 M events.

    python -m spikeflow.bench [--data ../shared/data] [--repeats 7]

Prints events per second (median of the repeats) and each reference's time over ours.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

import numpy as np

import spikeflow

SIZE = (346, 260)


def median_s(f, repeats):
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        f()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def numpy_frames(ev, tw):
    """Plain NumPy: one bincount per window over polarity, row and column."""
    t = ev["t"]
    k = (t - t[0]) // tw
    n = int(k[-1]) + 1
    idx = ((k * 2 + (~ev["p"]).astype(np.int64)) * SIZE[1] + ev["y"]) * SIZE[0] + ev["x"]
    return np.bincount(idx, minlength=n * 2 * SIZE[0] * SIZE[1]).reshape(n, 2, SIZE[1], SIZE[0])


def numpy_voxel(ev, bins):
    """Plain NumPy: the same bilinear voxel grid with np.add.at."""
    t = ev["t"].astype(np.float64)
    ts = bins * (t - t[0]) / (t[-1] - t[0])
    lo = ts.astype(np.int64)
    frac = ts - lo
    pol = np.where(ev["p"], 1.0, -1.0)
    grid = np.zeros(bins * SIZE[0] * SIZE[1])
    px = ev["y"].astype(np.int64) * SIZE[0] + ev["x"]
    ok = lo < bins
    np.add.at(grid, lo[ok] * SIZE[0] * SIZE[1] + px[ok], (pol * (1 - frac))[ok])
    ok = lo + 1 < bins
    np.add.at(grid, (lo[ok] + 1) * SIZE[0] * SIZE[1] + px[ok], (pol * frac)[ok])
    return grid.reshape(bins, SIZE[1], SIZE[0])


def tonic_events(ev):
    out = np.empty(len(ev), dtype=[("x", int), ("y", int), ("t", int), ("p", int)])
    for k in "xyt":
        out[k] = ev[k]
    out["p"] = ev["p"]
    return out


def rows(name, ev, repeats):
    try:
        import tonic
    except ImportError:
        tonic = None
    tw, bins = 10_000, 5
    n = len(ev)

    def ours_frames(dtype=np.float32):
        cut = spikeflow.slices(ev, SIZE, "constant-time", interval_us=tw)
        return spikeflow.count_images(ev, SIZE, cut, dtype=dtype)

    to_frame = tonic and (lambda te=tonic_events(ev): tonic.transforms.ToFrame(
        sensor_size=(*SIZE, 2), time_window=tw, include_incomplete=True)(te))
    cases = [
        ("frames, 10 ms, float32", ours_frames, lambda: numpy_frames(ev, tw), to_frame),
        ("frames, 10 ms, int16", lambda: ours_frames(np.int16), lambda: numpy_frames(ev, tw),
         to_frame),
        ("voxel grid, 5 bins", lambda: spikeflow.voxel_grid(ev, SIZE, bins, time="tonic"),
         lambda: numpy_voxel(ev, bins),
         tonic and (lambda te=tonic_events(ev): tonic.transforms.ToVoxelGrid(
             sensor_size=(*SIZE, 2), n_time_bins=bins)(te.copy()))),
    ]
    for what, ours, plain, theirs in cases:
        t_ours = median_s(ours, repeats)
        t_np = median_s(plain, repeats)
        line = (f"{name:<24} {what:<22} spikeflow {n / t_ours / 1e6:8.1f} M ev/s | "
                f"NumPy {n / t_np / 1e6:7.1f} M ev/s ({t_np / t_ours:6.1f}x ours)")
        if theirs:
            t_tonic = median_s(theirs, repeats)
            line += f" | tonic {n / t_tonic / 1e6:7.1f} M ev/s ({t_tonic / t_ours:6.1f}x ours)"
        else:
            line += " | tonic not installed"
        print(line)
    # Where a voxel-grid call's time goes: NumPy's split of the structured array into
    # contiguous fields, and the Rust core on them.
    fields = spikeflow._fields(ev)
    t_split = median_s(lambda: spikeflow._fields(ev), repeats)
    t_core = median_s(lambda: spikeflow._core.voxel_grid(fields, SIZE, bins, "tonic"), repeats)
    print(f"{name:<24} voxel grid per call: field split {t_split * 1e3:.3f} ms, "
          f"core {t_core * 1e3:.3f} ms")


def main():
    default = os.environ.get("SPIKEFLOW_SHARED_DATA", "../shared/data")
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path(default))
    ap.add_argument("--repeats", type=int, default=7)
    a = ap.parse_args()
    rec_path = a.data / "davis346-street"
    if not rec_path.exists():
        raise SystemExit(f"{rec_path} not found: give --data, the folder of the real recording")
    ev = spikeflow.read(rec_path).events
    span = int(ev["t"][-1] - ev["t"][0]) + 1
    tiled = np.concatenate([ev.copy() for _ in range(20)])
    tiled["t"] += np.repeat(np.arange(20) * span, len(ev))
    rows(f"real ({len(ev):,} ev)", ev, a.repeats)
    rows(f"tiled x20 ({len(tiled):,} ev)", tiled, max(3, a.repeats // 2))


if __name__ == "__main__":
    main()
