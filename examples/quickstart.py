"""spikeflow from Python in five steps: read a recording, slice it, predict flow with the
shipped spiking network, evaluate against exact ground truth, and plot.

    pip install ./crates/spikeflow-py matplotlib
    python examples/quickstart.py [--out quickstart] [--data ../shared/data]

Writes `quickstart.png` (events, predicted and true flow) into `--out`, and prints the
AEE of the shipped network and of zero flow on a simulated room, and the flow quality
(FWL, RSAT) on the real DAVIS346 recording when `--data` holds it.
"""

import argparse
import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import spikeflow  # noqa: E402


def flow_rgb(flow, scale):
    """Flow as colour: hue the direction, value the magnitude (up to `scale` px)."""
    u, v = flow
    hue = (np.arctan2(v, u) / (2 * np.pi)) % 1.0
    val = np.clip(np.hypot(u, v) / scale, 0, 1)
    hsv = np.stack([hue, np.ones_like(hue), val], axis=-1)
    return matplotlib.colors.hsv_to_rgb(np.nan_to_num(hsv))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("quickstart"))
    ap.add_argument("--data", type=Path,
                    default=Path(os.environ.get("SPIKEFLOW_SHARED_DATA", "../shared/data")))
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)

    # 1. Read: a simulated room with exact ground truth (the same dict-free Recording
    #    spikeflow.read gives for files).
    rec = spikeflow.simulate("room-flying", duration=1.0, size=(128, 128), seed=2024)
    print(f"{len(rec.events):,} events, {len(rec.frames)} frames, {len(rec.flow)} GT fields")

    # 2. Slice: the paper's adaptive slicer, beside the per-frame slices the network uses.
    adaptive = spikeflow.slices(rec.events, rec.size, "adaptive")
    print(f"adaptive slicer: {len(adaptive)} slices, median "
          f"{np.median(adaptive[:, 3] - adaptive[:, 2]) / 1e3:.1f} ms")

    # 3. Predict: the shipped STBP network, one slice per frame interval.
    net = spikeflow.FlowNet.shipped("default")
    flows = net.predict(rec.events, rec.size, frame_times=rec.frame_times)

    # 4. Evaluate: AEE against the exact flow of each frame interval at its event pixels,
    #    as spikeflow eval scores it, beside zero flow.
    ours, zero = [], []
    for f, truth in zip(flows, rec.flow):
        w = rec.events[(rec.events["t"] >= f["t0"]) & (rec.events["t"] < f["t1"])]
        mask = spikeflow.event_pixels(w, rec.size)
        ours.append(spikeflow.flow_metrics(f["flow"], truth, mask)["aee"])
        zero.append(spikeflow.flow_metrics(np.zeros_like(truth), truth, mask)["aee"])
    print(f"AEE over {len(ours)} frame pairs: shipped SNN {np.mean(ours):.3f}, "
          f"zero flow {np.mean(zero):.3f}")

    # 5. Plot one frame interval: its events, the prediction and the truth.
    k = len(flows) // 2
    t0, t1 = flows[k]["t0"], flows[k]["t1"]
    window = rec.events[(rec.events["t"] >= t0) & (rec.events["t"] < t1)]
    counts = spikeflow.count_images(window, rec.size, [[0, len(window)]])[0]
    scale = np.nanpercentile(np.hypot(*rec.flow[k]), 95) + 1e-6
    fig, axes = plt.subplots(1, 3, figsize=(12, 4))
    axes[0].imshow(counts[0] - counts[1], cmap="bwr", vmin=-2, vmax=2)
    axes[0].set_title("events (ON red, OFF blue)")
    axes[1].imshow(flow_rgb(flows[k]["flow"], scale))
    axes[1].set_title(f"predicted, AEE {ours[k]:.2f} px")
    axes[2].imshow(flow_rgb(rec.flow[k], scale))
    axes[2].set_title("ground truth")
    for ax in axes:
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(a.out / "quickstart.png", dpi=80)
    print(f"wrote {a.out / 'quickstart.png'}")

    # The real recording has no ground truth: flow quality without it (FWL, RSAT).
    real = a.data / "davis346-street"
    if real.exists():
        rec = spikeflow.read(real)
        flows = net.predict(rec.events, rec.size, frame_times=rec.frame_times, event_gate="1:1")
        r0, r1, c0, c1 = net.crop(rec.size)  # the part of the sensor the network sees
        scores = []
        for f in flows:
            w = rec.events[(rec.events["t"] >= f["t0"]) & (rec.events["t"] < f["t1"])]
            w = w[(w["y"] >= r0) & (w["y"] < r1) & (w["x"] >= c0) & (w["x"] < c1)].copy()
            w["y"] -= r0
            w["x"] -= c0
            q = spikeflow.warp_quality(w, f["flow"], f["t0"], f["t1"])
            if q:
                scores.append(q)
        fwl, rsat = np.mean(scores, axis=0)
        print(f"real recording: {len(flows)} slices, FWL {fwl:.3f}, RSAT {rsat:.3f} "
              "(zero flow 1 and 1; higher FWL, lower RSAT are better)")
    else:
        print(f"SKIPPED the real recording: {real} not found")


if __name__ == "__main__":
    main()
