"""Validation AEE of training runs side by side, averaged over 25-epoch windows (`*`:
a window the run did not finish), from each run's `train_log.csv`.

Usage: python3 val_curves.py runs/A runs/B ...
"""
import csv
import sys


def curve(run):
    with open(f"{run}/train_log.csv") as f:
        return {int(r["epoch"]): float(r["val_aee"]) for r in csv.DictReader(f) if r["val_aee"]}


def main(runs):
    curves = [curve(r) for r in runs]
    print("epochs    " + "  ".join(f"{r.rstrip('/').split('/')[-1][:22]:>22s}" for r in runs))
    last = max(max(c, default=0) for c in curves)
    for lo in range(0, last, 25):
        cells = []
        for c in curves:
            v = [c[e] for e in range(lo + 1, lo + 26) if e in c]
            cells.append(f"{sum(v) / len(v):21.3f}{'*' if len(v) < 25 else ' '}" if v else f"{'':22s}")
        print(f"{lo + 1:3d}-{lo + 25:3d}   " + "  ".join(cells))


if __name__ == "__main__":
    main(sys.argv[1:])
