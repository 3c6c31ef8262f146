"""Where a network's flow goes wrong on simulated suites: its error against the events of
each frame interval and against the speed of the ground truth, at the AEE's pixels (an
event in the interval, finite non-zero ground truth).

For each suite, from `spikeflow infer`'s per-frame flow:
- frames by events in the interval (quartiles over all suites): AEE / zero flow's AEE,
  the share of event pixels the network leaves at exactly zero flow;
- pixels by ground-truth speed: |predicted| / |GT| along the GT direction, the component
  across it, and the vertical component's ratio |v_pred| / |v_GT|.

    spikeflow infer --checkpoint weights/default --event-gate 1:1 --out OUT/N data/SUITE_N
    python3 experiments/fresh-seeds/failure_modes.py data/SUITE_ OUT/ 1 2 ... 20
"""

import importlib.util
import pathlib
import sys

import numpy as np

# The frames at the AEE's pixels, as `direction_errors.py` reads them.
_spec = importlib.util.spec_from_file_location(
    "direction_errors",
    pathlib.Path(__file__).parent.parent / "motion-coverage" / "direction_errors.py",
)
direction_errors = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(direction_errors)


def frames(suite, out):
    """(events in the interval, predicted (2, n), GT (2, n)) per frame with valid pixels."""
    for _, p, g, _, n in direction_errors.frames(suite, out, smooth=False):
        yield n, p, g


def main():
    prefix, out, ids = sys.argv[1], sys.argv[2], sys.argv[3:]
    rows = []
    for k in ids:
        for n, p, g in frames(f"{prefix}{k}", f"{out}{k}"):
            rows.append((k, n, p, g))
    counts = np.array([r[1] for r in rows])
    edges = np.quantile(counts, [0.25, 0.5, 0.75])
    print(f"{len(rows)} frames of {len(ids)} suites; events per frame interval: quartiles "
          f"{edges[0]:.0f} / {edges[1]:.0f} / {edges[2]:.0f}")
    err = sum(np.linalg.norm(p - g, axis=0).sum() for _, _, p, g in rows)
    norm = sum(np.linalg.norm(g, axis=0).sum() for _, _, _, g in rows)
    still = sum((np.abs(p).sum(0) == 0).sum() for _, _, p, _ in rows)
    total = sum(p.shape[1] for _, _, p, _ in rows)
    print(f"all frames, pooled over pixels: AEE / zero flow's {err / norm:.3f}, "
          f"{100 * still / total:.1f} % of event pixels at zero flow")
    print("| events in the interval | frames | AEE / zero flow's | event pixels at zero flow |")
    print("|---|---|---|---|")
    bins = np.digitize(counts, edges)
    for b in range(4):
        sel = [r for r, q in zip(rows, bins) if q == b]
        aee = sum(np.linalg.norm(p - g, axis=0).sum() for _, _, p, g in sel)
        zero = sum(np.linalg.norm(g, axis=0).sum() for _, _, _, g in sel)
        still = sum((np.abs(p).sum(0) == 0).sum() for _, _, p, _ in sel)
        n = sum(p.shape[1] for _, _, p, _ in sel)
        lo = 0 if b == 0 else edges[b - 1]
        hi = f"{edges[b]:.0f}" if b < 3 else "max"
        print(f"| {lo:.0f}-{hi} | {len(sel)} | {aee / zero:.3f} | {100 * still / n:.1f} % |")
    p = np.concatenate([r[2] for r in rows], 1)
    g = np.concatenate([r[3] for r in rows], 1)
    speed = np.linalg.norm(g, axis=0)
    unit = g / speed
    along = (p * unit).sum(0)
    across = np.abs(p[0] * unit[1] - p[1] * unit[0])
    print("\n| GT speed, px per interval | pixels | AEE / zero flow's | along GT / GT | across GT / GT | |v| pred / GT (|v_GT| > 0.5) |")
    print("|---|---|---|---|---|---|")
    for lo, hi in [(0, 0.5), (0.5, 1), (1, 2), (2, 3), (3, 5), (5, 1e9)]:
        s = (speed >= lo) & (speed < hi)
        if not s.any():
            continue
        err = np.linalg.norm(p[:, s] - g[:, s], axis=0).sum() / speed[s].sum()
        vert = s & (np.abs(g[1]) > 0.5)
        vr = np.abs(p[1, vert]).sum() / np.abs(g[1, vert]).sum() if vert.any() else float("nan")
        top = f"{hi:g}" if hi < 1e9 else "max"
        print(f"| {lo:g}-{top} | {s.sum()} | {err:.3f} | {along[s].sum() / speed[s].sum():.2f} | "
              f"{across[s].sum() / speed[s].sum():.2f} | {vr:.2f} |")


if __name__ == "__main__":
    main()
