"""Per-frame flow errors of a network's `spikeflow infer` output against a simulated
suite's exact flow, at the pixels with an event in the frame interval (the AEE's pixels):
AEE, median angular error, the mean GT and predicted flow, and the AEE with the predicted
flow scaled by 1.2 / 1.4 / 1.6 and averaged over the event pixels of a 15 x 15 window
(does the network shorten, mis-direct or scatter the flow?).

    spikeflow infer --checkpoint RUN/best --event-gate 1:1 --out OUT data/SUITE
    python3 experiments/motion-coverage/direction_errors.py data/SUITE OUT [every=6]
"""

import glob
import sys

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view


def box_sum(a, k):
    p = k // 2
    return sliding_window_view(np.pad(a, p), (k, k)).sum((2, 3))


def frames(suite, out, smooth=True):
    gt = np.load(f"{suite}/flow_gt.npz")
    ev = np.loadtxt(f"{suite}/events.txt", ndmin=2)
    u, v = gt["x_flow_dist"], gt["y_flow_dist"]
    h, w = u.shape[1:]
    files = sorted(glob.glob(f"{out}/flow_*.npy"))
    for i, f in enumerate(files[: len(gt["timestamps"])]):
        t = (ev[:, 0] >= gt["timestamps"][i]) & (ev[:, 0] < gt["end_timestamps"][i])
        mask = np.zeros((h, w), bool)
        mask[ev[t, 2].astype(int), ev[t, 1].astype(int)] = True
        g = np.stack([u[i], v[i]])
        valid = mask & np.isfinite(g).all(0) & (np.abs(g).sum(0) > 0)
        if valid.any():
            flow = np.load(f)
            averaged = None
            if smooth:
                # The flow averaged over the event pixels of a 15 x 15 window.
                n = box_sum(mask.astype(float), 15) + 1e-9
                box = np.stack([box_sum(flow[c] * mask, 15) / n for c in range(2)])
                averaged = box[:, valid]
            yield i, flow[:, valid], g[:, valid], averaged, int(t.sum())


def angle(p, g):
    cos = (p * g).sum(0) / (np.linalg.norm(p, axis=0) * np.linalg.norm(g, axis=0) + 1e-9)
    return np.degrees(np.arccos(np.clip(np.median(cos), -1, 1)))


def main():
    suite, out = sys.argv[1], sys.argv[2]
    every = int(sys.argv[3].split("=")[1]) if len(sys.argv) > 3 else 6
    rows = list(frames(suite, out))
    aee = lambda s: np.mean([np.linalg.norm(s * p - g, axis=0).mean() for _, p, g, _, _ in rows])
    smoothed = np.mean([np.linalg.norm(q - g, axis=0).mean() for _, _, g, q, _ in rows])
    p = np.concatenate([r[1] for r in rows], 1)
    g = np.concatenate([r[2] for r in rows], 1)
    print(f"{suite}: {len(rows)} frames, AEE {aee(1.0):.3f}, scaled x1.2 / 1.4 / 1.6: "
          f"{aee(1.2):.3f} / {aee(1.4):.3f} / {aee(1.6):.3f}, averaged 15 x 15: {smoothed:.3f}, median angular error "
          f"{angle(p, g):.1f} deg, |pred| / |GT| {np.linalg.norm(p, axis=0).mean() / np.linalg.norm(g, axis=0).mean():.2f}")
    for i, p, g, _, _ in rows[::every]:
        gm, pm = g.mean(1), p.mean(1)
        print(f"  frame {i:3d}: AEE {np.linalg.norm(p - g, axis=0).mean():.2f}, angle {angle(p, g):5.1f} deg, "
              f"GT ({gm[0]:+.2f}, {gm[1]:+.2f}), predicted ({pm[0]:+.2f}, {pm[1]:+.2f})")


if __name__ == "__main__":
    main()
