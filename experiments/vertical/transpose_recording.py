"""A simulator recording seen transposed: x and y swapped in its events, frames and
ground-truth flow (whose components swap too), so the scene's vertical motion becomes
horizontal and the other way round. Square recordings only (the suites are 128 x 128).

Usage: python3 transpose_recording.py SRC_DIR DST_DIR   (needs numpy, pillow)

Trained on such copies, a network shows whether what it fails to learn goes with the
image axis (a fault of the network or the pipeline) or with the scene's motion (the
data): experiments/vertical/README.md.
"""
import os
import shutil
import sys

import numpy as np
from PIL import Image


def main(src, dst):
    os.makedirs(f"{dst}/images", exist_ok=True)
    with open(f"{src}/events.txt") as fin, open(f"{dst}/events.txt", "w") as fout:
        for line in fin:
            p = line.split()
            if len(p) == 4:
                fout.write(f"{p[0]} {p[2]} {p[1]} {p[3]}\n")
    for line in open(f"{src}/images.txt"):
        name = line.split()[1]
        img = np.asarray(Image.open(f"{src}/{name}"))
        if img.shape[0] != img.shape[1]:
            sys.exit(f"{src}/{name}: {img.shape[1]} x {img.shape[0]} is not square")
        Image.fromarray(img.T.copy()).save(f"{dst}/{name}")
    shutil.copy(f"{src}/images.txt", f"{dst}/images.txt")
    for name in ("flow_gt.npz", "flow_gt_dt4.npz"):
        g = dict(np.load(f"{src}/{name}"))
        u, v = g["x_flow_dist"], g["y_flow_dist"]
        g["x_flow_dist"] = v.transpose(0, 2, 1).copy()
        g["y_flow_dist"] = u.transpose(0, 2, 1).copy()
        np.savez(f"{dst}/{name}", **g)
    for name in ("imu.txt", "sensor.toml"):
        shutil.copy(f"{src}/{name}", f"{dst}/{name}")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
