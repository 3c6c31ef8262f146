"""Does the photometric loss see each flow component? PyTorch's form of the training
terms (xtask/torch_parity.py's photometric, mean over valid pixels, on the frames and on
both frames box-blurred with radius 2 and 4) at the exact flow with its components scaled,
over every other frame pair whose median vertical flow is at least 0.5 px.

Usage: python3 loss_components.py DATA_DIR   (needs torch, numpy, pillow)
"""
import os
import sys

import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "xtask"))
from torch_parity import photometric  # noqa: E402

SETUP = {"eta": 1e-3, "r": 0.45, "photometric_mean": True}
CASES = {"zero": (0, 0), "u only": (1, 0), "v only": (0, 1), "exact": (1, 1), "v negated": (1, -1), "v x0.5": (1, 0.5)}


def frame(path):
    return torch.tensor(np.asarray(Image.open(path), dtype=np.float32) / 255.0)[None, None]


def blurred(i, r):
    return F.avg_pool2d(i, 2 * r + 1, 1, r, count_include_pad=False)


def main(data):
    gt = np.load(f"{data}/flow_gt.npz")
    names = [line.split()[1] for line in open(f"{data}/images.txt")]
    tot = {c: np.zeros(3) for c in CASES}
    for k in range(0, len(gt["timestamps"]) - 1, 2):
        g = np.stack([gt["x_flow_dist"][k], gt["y_flow_dist"][k]])
        g = torch.nan_to_num(torch.tensor(g)[None].float())
        if g[0, 1].abs().median() < 0.5:
            continue
        i0, i1 = frame(f"{data}/{names[k]}"), frame(f"{data}/{names[k + 1]}")
        for c, (a, b) in CASES.items():
            f = g * torch.tensor([a, b], dtype=torch.float32)[None, :, None, None]
            p = photometric(i0, i1, f, SETUP).item()
            bl = sum(photometric(blurred(i0, r), blurred(i1, r), f, SETUP).item() for r in (2, 4))
            tot[c] += [p, bl, 1]
    print(f"{data}: {int(tot['zero'][2])} frame pairs with median |v| >= 0.5 px")
    for c, (p, b, n) in tot.items():
        if n:
            print(f"  {c:10s} photometric {p / n:.5f}  blurred (r = 2 + 4) {b / n:.5f}")


if __name__ == "__main__":
    main(sys.argv[1])
