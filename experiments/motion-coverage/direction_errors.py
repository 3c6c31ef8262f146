"""Per-frame flow errors of a network's `spikeflow infer` output against a simulated
suite's exact flow, at the pixels with an event in the frame interval (the AEE's pixels):
AEE, median angular error, the mean GT and predicted flow, and the AEE with the predicted
flow scaled by 1.2 / 1.4 / 1.6 (does the network under- or mis-direct the flow?).

    spikeflow infer --checkpoint RUN/best --event-gate 1:1 --out OUT data/SUITE
    python3 experiments/motion-coverage/direction_errors.py data/SUITE OUT [every=6]
"""

import glob
import sys

import numpy as np


def frames(suite, out):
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
            yield i, np.load(f)[:, valid], g[:, valid]


def angle(p, g):
    cos = (p * g).sum(0) / (np.linalg.norm(p, axis=0) * np.linalg.norm(g, axis=0) + 1e-9)
    return np.degrees(np.arccos(np.clip(np.median(cos), -1, 1)))


def main():
    suite, out = sys.argv[1], sys.argv[2]
    every = int(sys.argv[3].split("=")[1]) if len(sys.argv) > 3 else 6
    rows = list(frames(suite, out))
    aee = lambda s: np.mean([np.linalg.norm(s * p - g, axis=0).mean() for _, p, g in rows])
    p = np.concatenate([r[1] for r in rows], 1)
    g = np.concatenate([r[2] for r in rows], 1)
    print(f"{suite}: {len(rows)} frames, AEE {aee(1.0):.3f}, scaled x1.2 / 1.4 / 1.6: "
          f"{aee(1.2):.3f} / {aee(1.4):.3f} / {aee(1.6):.3f}, median angular error "
          f"{angle(p, g):.1f} deg, |pred| / |GT| {np.linalg.norm(p, axis=0).mean() / np.linalg.norm(g, axis=0).mean():.2f}")
    for i, p, g in rows[::every]:
        gm, pm = g.mean(1), p.mean(1)
        print(f"  frame {i:3d}: AEE {np.linalg.norm(p - g, axis=0).mean():.2f}, angle {angle(p, g):5.1f} deg, "
              f"GT ({gm[0]:+.2f}, {gm[1]:+.2f}), predicted ({pm[0]:+.2f}, {pm[1]:+.2f})")


if __name__ == "__main__":
    main()
