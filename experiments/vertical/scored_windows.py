"""The frame intervals `spikeflow eval` scores, with the truth and a network's flow at
their event pixels: shared by components.py and rotation_part.py."""
import csv

import numpy as np


def scored_windows(data, inf):
    """Yields (t0 in s, G, F, mask, event count) for each interval of INFER_DIR's
    slices.csv that has a ground-truth field within 2 ms of its start and at least 10
    scored pixels: G and F are the truth's and the network's flow `[2, pixels]` at the
    pixels with an event in the interval where the truth is finite and not zero (the
    AEE's protocol), `mask` those pixels `[H, W]`."""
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
        yield t0 / 1e6, g[:, mask], f[:, mask], mask, int(m.sum())
