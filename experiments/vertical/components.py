"""How much of each flow component a network predicts, on one simulated recording.

Usage: python3 components.py DATA_DIR INFER_DIR [every=N]
  DATA_DIR   a simulator folder (events.txt, flow_gt.npz), e.g. data/sim3d-fresh-room_flying1
  INFER_DIR  `spikeflow infer --checkpoint CKPT --event-gate 1:1 --out INFER_DIR DATA_DIR`

At the pixels with an event in each frame interval (the AEE's protocol), it prints:
- the mean |u| and |v| of the truth and of the network, and the network's largest |v|
  anywhere in those frames;
- the mean absolute error of each component;
- the spread of each over a window's pixels (its standard deviation: the depth-dependent
  part of the flow; a flow of one camera rotation has almost none);
- the correlation of network and truth over a window's pixels once each window's mean is
  taken out (whether the network follows the flow's variation inside a window);
- the windows' AEE over zero flow's, split by whether the truth's median vertical flow
  there is at least 0.5 px;
- with every=N, also every N-th window's median flow, truth beside network.
"""
import sys

import numpy as np
from scored_windows import scored_windows


def main(data, inf, every=None):
    acc = {k: [] for k in ("gu", "gv", "fu", "fv", "eu", "ev")}
    spread, local = [], []
    windows = []
    largest_v = 0.0
    for i, win in enumerate(scored_windows(data, inf)):
        t0, G, F = win.t0, win.G, win.F
        largest_v = max(largest_v, float(np.abs(win.flow[1]).max()))
        for key, val in zip(acc, (G[0], G[1], F[0], F[1], F[0] - G[0], F[1] - G[1])):
            acc[key].append(np.abs(val))
        gm, fm = np.median(G, 1), np.median(F, 1)
        spread.append((G.std(1), F.std(1)))
        dg, df = G - G.mean(1, keepdims=True), F - F.mean(1, keepdims=True)
        den = np.sqrt((dg ** 2).sum(1) * (df ** 2).sum(1))
        local.append(np.where(den > 0, (dg * df).sum(1) / np.maximum(den, 1e-12), 0.0))
        aee = float(np.sqrt(((F - G) ** 2).sum(0)).mean())
        zero = float(np.sqrt((G ** 2).sum(0)).mean())
        windows.append((t0, aee, zero, *gm, *fm))
        if every and i % every == 0:
            print(f"  t {t0:5.2f} s  truth ({gm[0]:+.2f}, {gm[1]:+.2f})  network ({fm[0]:+.2f}, {fm[1]:+.2f})  AEE {aee:.2f} / zero {zero:.2f}")
    mean = {k: float(np.concatenate(v).mean()) for k, v in acc.items()}
    print(f"{data}: {len(windows)} windows")
    print(f"  mean |u|, |v|: truth {mean['gu']:.3f}, {mean['gv']:.3f}; network {mean['fu']:.3f}, {mean['fv']:.3f}")
    print(f"  mean |error| of u, v: {mean['eu']:.3f}, {mean['ev']:.3f}")
    print(f"  the network's largest |v| anywhere in a scored frame: {largest_v:.2f} px")
    sg, sf = (np.mean([x[i] for x in spread], 0) for i in (0, 1))
    print(f"  spread over a window's pixels (std of u, v): truth {sg[0]:.3f}, {sg[1]:.3f}; network {sf[0]:.3f}, {sf[1]:.3f}")
    lc = np.mean(local, 0)
    print(f"  correlation of network and truth over a window's pixels, its mean removed: u {lc[0]:.2f}, v {lc[1]:.2f}")
    wn = np.array(windows)
    vert = np.abs(wn[:, 4]) >= 0.5
    for name, sel in (("vertical (median |v| >= 0.5 px)", vert), ("the others", ~vert)):
        if sel.any():
            print(f"  {name}: {sel.sum()} windows, AEE {wn[sel, 1].mean():.3f} / zero flow {wn[sel, 2].mean():.3f}")


if __name__ == "__main__":
    opts = dict(a.split("=") for a in sys.argv[3:])
    main(sys.argv[1], sys.argv[2], int(opts["every"]) if "every" in opts else None)
