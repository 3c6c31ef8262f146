"""Do the events carry the vertical motion? Each listed frame interval's events warped to
its end by the exact flow, with the vertical component as it is, zeroed and negated (and
the horizontal one zeroed, and both), scored by the variance of the image of warped
events (contrast maximisation's sharpness: higher is sharper).

Usage: python3 warped_sharpness.py DATA_DIR FRAME,FRAME,...   (needs numpy)
"""
import sys

import numpy as np


def main(data, frames):
    ev = np.loadtxt(f"{data}/events.txt")
    gt = np.load(f"{data}/flow_gt.npz")
    h, w = gt["x_flow_dist"].shape[1:]
    for k in frames:
        t0, t1 = gt["timestamps"][k], gt["end_timestamps"][k]
        e = ev[(ev[:, 0] >= t0) & (ev[:, 0] < t1)]
        u, v = np.nan_to_num(gt["x_flow_dist"][k]), np.nan_to_num(gt["y_flow_dist"][k])
        x, y = e[:, 1].astype(int), e[:, 2].astype(int)
        rest = 1 - (e[:, 0] - t0) / (t1 - t0)
        out = []
        for fu, fv in [(1, 1), (1, 0), (1, -1), (0, 1), (0, 0)]:
            xi = np.round(x + rest * fu * u[y, x]).astype(int)
            yi = np.round(y + rest * fv * v[y, x]).astype(int)
            ok = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
            img = np.zeros((h, w))
            np.add.at(img, (yi[ok], xi[ok]), 1)
            out.append(f"(u x{fu}, v x{fv}) {img.var():.3f}")
        print(f"frame {k}: median flow ({np.median(u):+.2f}, {np.median(v):+.2f}), {len(e)} events;", "  ".join(out))


if __name__ == "__main__":
    main(sys.argv[1], [int(k) for k in sys.argv[2].split(",")])
