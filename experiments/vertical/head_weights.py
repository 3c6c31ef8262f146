"""The flow head's weights per output component: sum of |w| over the u row and the v row
of `head.weight` ([2, C, 1, 1]) in each checkpoint. A network that never learnt one
component keeps that row near its small initial values. Also each row's sums of its
positive and of its negative weights: with one network step per slice every dec3 neuron
fires at most once, so they bound the flow the head can give that component at a pixel
(times `flow_gain`, 1 in every shipped config).

Usage: python3 head_weights.py CKPT...   (CKPT: a checkpoint stem, e.g. weights/default;
needs numpy and safetensors)
"""
import sys

import numpy as np
from safetensors.numpy import load_file

for stem in sys.argv[1:]:
    w = load_file(f"{stem}.safetensors")["head.weight"]
    print(f"{stem}: head |w| over u {np.abs(w[0]).sum():.3f}, over v {np.abs(w[1]).sum():.3f}")
    for name, row in (("u", w[0].ravel()), ("v", w[1].ravel())):
        print(f"  {name} weights sum to {row[row > 0].sum():+.3f} and {row[row < 0].sum():+.3f}")
