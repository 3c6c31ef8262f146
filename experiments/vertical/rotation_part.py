"""How much of the camera's rotation and how much of the rest (the translation's,
depth-dependent flow) a network predicts, on one simulated recording.

Usage: python3 rotation_part.py DATA_DIR INFER_DIR
  DATA_DIR   a 3-D simulator folder (events.txt, flow_gt.npz, scene.toml)
  INFER_DIR  `spikeflow infer --checkpoint CKPT --event-gate 1:1 --out INFER_DIR DATA_DIR`

Per frame interval, at the pixels with an event, the true flow is fitted by least squares
with the three flow fields of a small camera rotation about x, y and z (a pinhole of the
scene's fx, fy, cx, cy; independent of depth); the fit is the rotation's part R, and the
residual T = truth - R is the translation's. It prints the AEE of the network against
the truth, against R alone, and of R itself (what a network that reads only the rotation
would score), and the share of T's magnitude the network reproduces (the mean of
(F - R) . T / |T|^2 over the pixels, 1 when it predicts the translation's part exactly,
0 when not at all).
"""
import sys
import tomllib

import numpy as np
from scored_windows import scored_windows


def basis(h, w, cam):
    y, x = np.mgrid[:h, :w].astype(float)
    xn, yn = (x - cam["cx"]) / cam["fx"], (y - cam["cy"]) / cam["fy"]
    fx, fy = cam["fx"], cam["fy"]
    # Image motion of a rotation about the camera's x, y and z axes (x right, y down).
    return [
        (fx * xn * yn, fy * (1 + yn ** 2)),
        (-fx * (1 + xn ** 2), -fy * xn * yn),
        (fx * yn, -fy * xn),
    ]


def main(data, inf):
    cam = tomllib.load(open(f"{data}/scene.toml", "rb"))["camera"]
    h, w = np.load(f"{data}/flow_gt.npz")["x_flow_dist"].shape[1:]
    B = basis(h, w, cam)
    rows = {k: [] for k in ("net", "net-vs-R", "R", "share")}
    for _, G, F, mask, _ in scored_windows(data, inf):
        A = np.stack([np.concatenate([b[0][mask], b[1][mask]]) for b in B], 1)
        coef = np.linalg.lstsq(A, np.concatenate([G[0], G[1]]), rcond=None)[0]
        R = (A @ coef).reshape(2, -1)
        T = G - R
        aee = lambda P, Q: float(np.sqrt(((P - Q) ** 2).sum(0)).mean())
        rows["net"].append(aee(F, G))
        rows["net-vs-R"].append(aee(F, R))
        rows["R"].append(aee(R, G))
        t2 = (T ** 2).sum(0)
        rows["share"].append(float(((F - R) * T).sum() / max(t2.sum(), 1e-9)))
    print(f"{data}: {len(rows['net'])} windows")
    print(f"  network against the truth {np.mean(rows['net']):.3f}, against the rotation's part {np.mean(rows['net-vs-R']):.3f}")
    print(f"  the rotation's part alone against the truth {np.mean(rows['R']):.3f}")
    print(f"  share of the translation's part the network reproduces {np.mean(rows['share']):.2f}")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
