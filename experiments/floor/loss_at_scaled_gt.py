"""The training loss at alpha times the exact flow, over every third frame pair of one
simulated recording: where is its minimum? (photometric term averaged over valid pixels,
the blurred frames r = 2, 4, lambda 0.02 smoothness; the terms of xtask/torch_parity.py.)

Usage: python3 loss_at_scaled_gt.py DATA_DIR   (needs torch, numpy, pillow)
"""
import os, sys
import numpy as np, torch, torch.nn.functional as F
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', '..', 'xtask'))
from torch_parity import photometric
from PIL import Image
setup = {"eta": 1e-3, "r": 0.45, "photometric_mean": True}
data = sys.argv[1]
gt = np.load(f'{data}/flow_gt.npz')
names = [l.split()[1] for l in open(f'{data}/images.txt')]
alphas = [0.0, 0.4, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.25]
tot = {a: np.zeros(4) for a in alphas}
for k in range(0, len(gt['timestamps']) - 1, 3):
    i0 = torch.tensor(np.asarray(Image.open(f'{data}/{names[k]}'), dtype=np.float32) / 255.0)[None, None]
    i1 = torch.tensor(np.asarray(Image.open(f'{data}/{names[k+1]}'), dtype=np.float32) / 255.0)[None, None]
    g = torch.tensor(np.stack([gt['x_flow_dist'][k], gt['y_flow_dist'][k]]))[None].float()
    g = torch.nan_to_num(g)
    for a in alphas:
        f = a * g
        p = photometric(i0, i1, f, setup).item()
        b = sum(photometric(F.avg_pool2d(i0, 2*r+1, 1, r, count_include_pad=False), F.avg_pool2d(i1, 2*r+1, 1, r, count_include_pad=False), f, setup).item() for r in (2, 4))
        h, w = f.shape[2:]
        s = ((f[:, :, 1:] - f[:, :, :-1]).abs().sum() + (f[:, :, :, 1:] - f[:, :, :, :-1]).abs().sum()).item() / (h * w)
        tot[a] += [p, b, s, 1]
print(data)
for a in alphas:
    p, b, s, n = tot[a]
    print(f'alpha {a:4.2f}: photometric {p/n:.5f}  blurred {b/n:.5f}  smooth {s/n:.4f}  loss(no blur) {(p+0.02*s)/n:.5f}  loss(blurs) {(p+b+0.02*s)/n:.5f}')
