"""Where a network's flow error is, on one simulated recording.

Usage: python3 error_structure.py DATA_DIR INFER_DIR
  DATA_DIR   a simulator folder (events.txt, flow_gt.npz), e.g. data/sim3d-unseen-room_flying1
  INFER_DIR  `spikeflow infer --checkpoint RUN/best --out INFER_DIR DATA_DIR` (per-frame)

Per frame interval, at the pixels with an event (the AEE's protocol, averaged over the
windows as `spikeflow eval` does), it prints the AEE of:
  net            the network's flow;
  zero           zero flow;
  gt-constant    the ground truth's median flow, the same at every pixel;
  gt-affine      the least-squares affine fit of the ground truth (x, y -> flow);
  net-affine     the least-squares affine fit of the network's flow;
and, over all scored pixels, the network's error along the true flow (signed: < 0 is too
slow) and across it, by true speed; the windows' AEE over zero flow's by fifths of their
event counts; and the error at isolated event pixels (fewer than 3 others in the 5 x 5
window).
"""
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "vertical"))
from scored_windows import scored_windows  # noqa: E402


def main(data, inf):
    h, w = np.load(f"{data}/flow_gt.npz")["x_flow_dist"].shape[1:]
    yy, xx = np.mgrid[:h, :w]
    scores = {k: [] for k in ("net", "zero", "gt-constant", "gt-affine", "net-affine")}
    speed, along, across = [], [], []
    per_window, isolated = [], []
    for win in scored_windows(data, inf):
        G, F, mask, hit = win.G.T, win.F.T, win.mask, win.hit
        A = np.stack([np.ones(mask.sum()), xx[mask], yy[mask]], 1)

        def aee(P):
            return float(np.sqrt(((P - G) ** 2).sum(1)).mean())

        def affine(V):
            return A @ np.linalg.lstsq(A, V, rcond=None)[0]

        scores["net"].append(aee(F))
        scores["zero"].append(aee(0 * G))
        scores["gt-constant"].append(aee(np.median(G, 0)[None]))
        scores["gt-affine"].append(aee(affine(G)))
        scores["net-affine"].append(aee(affine(F)))
        per_window.append((win.events, aee(F), aee(0 * G)))
        near = np.lib.stride_tricks.sliding_window_view(np.pad(hit, 2), (5, 5)).sum((2, 3)) - 1
        isolated.append((near[mask] < 3, np.sqrt(((F - G) ** 2).sum(1)), np.sqrt((G ** 2).sum(1))))
        s = np.sqrt((G ** 2).sum(1))
        u = G / s[:, None]
        d = F - G
        speed.append(s)
        along.append((d * u).sum(1))
        across.append(d[:, 0] * -u[:, 1] + d[:, 1] * u[:, 0])
    print(f"{data}: {len(scores['net'])} windows")
    for k, v in scores.items():
        print(f"  {k:12s} AEE {np.mean(v):.3f}")
    speed, along, across = (np.concatenate(a) for a in (speed, along, across))
    print("  true speed (px)  share   along (signed)  |across|")
    for lo, hi in [(0, 0.5), (0.5, 1), (1, 2), (2, 3), (3, 5), (5, np.inf)]:
        s = (speed >= lo) & (speed < hi)
        if s.any():
            print(f"  [{lo}, {hi})  {s.mean():6.2f}   {along[s].mean():+.3f}          {np.abs(across[s]).mean():.3f}")


    per_window = np.array(per_window)
    print("  events per window   AEE / zero flow")
    for idx in np.array_split(np.argsort(per_window[:, 0]), 5):
        w = per_window[idx]
        print(f"  {w[:, 0].min():6.0f}-{w[:, 0].max():6.0f}      {w[:, 1].mean():.3f} / {w[:, 2].mean():.3f}")
    lone, err, zero = (np.concatenate(a) for a in zip(*isolated))
    print(f"  isolated event pixels: {lone.mean():.2f} of the pixels, {err[lone].sum() / err.sum():.2f} of the error, "
          f"AEE {err[lone].mean():.3f} / zero flow {zero[lone].mean():.3f}")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
