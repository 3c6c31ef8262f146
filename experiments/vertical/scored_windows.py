"""The frame intervals `spikeflow eval` scores, with the truth and a network's flow at
their event pixels: shared by components.py here and ../floor/error_structure.py."""
import csv
from typing import NamedTuple

import numpy as np


class Window(NamedTuple):
    t0: float  # start, s
    G: np.ndarray  # the truth's flow at the scored pixels, [2, pixels]
    F: np.ndarray  # the network's flow there, [2, pixels]
    mask: np.ndarray  # the scored pixels, [H, W]
    hit: np.ndarray  # every pixel with an event in the interval, [H, W]
    flow: np.ndarray  # the network's whole flow, [2, H, W]
    events: int  # the interval's events


def scored_windows(data, inf):
    """Yields a Window for each interval of INFER_DIR's slices.csv that has a
    ground-truth field within 2 ms of its start and at least 10 scored pixels: those with
    an event in the interval where the truth is finite and not zero (the AEE's
    protocol)."""
    gt = np.load(f"{data}/flow_gt.npz")
    ts = gt["timestamps"] * 1e6
    ev = np.loadtxt(f"{data}/events.txt")
    t_us = ev[:, 0] * 1e6
    h, w = gt["x_flow_dist"].shape[1:]
    for r in csv.DictReader(open(f"{inf}/slices.csv")):
        t0, t1 = int(r["t0_us"]), int(r["t1_us"])
        k = int(np.argmin(np.abs(ts - t0)))
        if abs(ts[k] - t0) > 2000:
            continue
        f = np.load(f"{inf}/{r['file']}")
        g = np.stack([gt["x_flow_dist"][k], gt["y_flow_dist"][k]])
        m = (t_us >= t0) & (t_us < t1)
        hit = np.zeros((h, w), bool)
        hit[ev[m, 2].astype(int), ev[m, 1].astype(int)] = True
        mask = hit & np.isfinite(g).all(0) & ((g ** 2).sum(0) > 0)
        if mask.sum() < 10:
            continue
        yield Window(t0 / 1e6, g[:, mask], f[:, mask], mask, hit, f, int(m.sum()))
