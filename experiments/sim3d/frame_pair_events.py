"""Events per APS frame pair of RPG recordings (issue 27: "no frame pair has fewer than a
quarter of the median pair's events"): median, fewest, their ratio, and the event rate.

    python3 experiments/sim3d/frame_pair_events.py data/sim3d-street_driving1 ...
"""
import sys

import numpy as np

for d in sys.argv[1:]:
    t = np.loadtxt(f"{d}/events.txt", usecols=0)
    frames = np.loadtxt(f"{d}/images.txt", usecols=0)
    counts = np.diff(np.searchsorted(t, frames))
    med = np.median(counts)
    print(f"{d}: median {med:.0f}, fewest {counts.min()}, fewest / median {counts.min() / med:.2f}, "
          f"{len(t) / (t[-1] - t[0]):.0f} events/s")
