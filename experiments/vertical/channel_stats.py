"""How many of a layer's channels a network uses, from head_features dumps.

Usage: python3 channel_stats.py OUT.f32 [OUT.f32 ...]
  each file from `cargo run --release -p flow-net --example head_features -- CHECKPOINT
  SUITE OUT layer=NAME` (OUT.f32 beside OUT.shape).

Prints per file: the channels, the share of non-zero values (spikes) over the event
pixels, the channels that never fire there ("silent") and those that fire at under 1 %
of them, and the participation ratio (sum of the covariance's eigenvalues squared over
the sum of their squares: about how many independent directions the layer's output
spans) with the number of components that hold 90 % of its variance. A spiking layer
with most of its channels silent has the width of its live ones.
"""
import sys

import numpy as np

from head_probe import load


def stats(path):
    x = load(path)[:, :-4].astype(np.float64)
    rows = len(x)
    firing = (x != 0).mean(0)
    ev = np.clip(np.linalg.eigvalsh(np.cov(x.T))[::-1], 0, None)
    pr = ev.sum() ** 2 / max((ev**2).sum(), 1e-30)
    k90 = int(np.searchsorted(np.cumsum(ev) / max(ev.sum(), 1e-30), 0.9)) + 1
    return x.shape[1], rows, 100 * (x != 0).mean(), (firing == 0).sum(), (firing < 0.01).sum(), pr, k90


def main(*paths):
    print("| file | channels | pixels | non-zero % | silent | under 1 % | participation ratio | 90 % of variance |")
    print("|---|---|---|---|---|---|---|---|")
    for p in paths:
        c, n, nz, silent, rare, pr, k90 = stats(p)
        print(f"| {p} | {c} | {n} | {nz:.1f} | {silent} | {rare} | {pr:.1f} | {k90} |")


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(*sys.argv[1:])
