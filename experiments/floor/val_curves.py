"""Validation AEE of training runs side by side, averaged over 25-epoch windows (`*`:
a window the run did not finish), from each run's `train_log.csv`; then each run's best
epoch.

Usage: python3 val_curves.py [column=val_activity] [upto=N] runs/A runs/B ...
  column=NAME  average that column of the log instead (val_activity: the validation
               pass's spike activity, printed in %)
  upto=N       the best epoch among the first N (default: every epoch)
"""
import csv
import sys


def curve(run, column):
    with open(f"{run}/train_log.csv") as f:
        return {int(r["epoch"]): float(r[column]) for r in csv.DictReader(f) if r.get(column)}


def main(args):
    opts = dict(a.split("=", 1) for a in args if "=" in a)
    runs = [a for a in args if "=" not in a]
    column = opts.get("column", "val_aee")
    scale = 100.0 if column.endswith("activity") else 1.0
    upto = int(opts["upto"]) if "upto" in opts else None
    curves = [curve(r, column) for r in runs]
    print("epochs    " + "  ".join(f"{r.rstrip('/').split('/')[-1][:22]:>22s}" for r in runs))
    last = max(max(c, default=0) for c in curves)
    for lo in range(0, last, 25):
        cells = []
        for c in curves:
            v = [scale * c[e] for e in range(lo + 1, lo + 26) if e in c]
            cells.append(f"{sum(v) / len(v):21.3f}{'*' if len(v) < 25 else ' '}" if v else f"{'':22s}")
        print(f"{lo + 1:3d}-{lo + 25:3d}   " + "  ".join(cells))
    aee = [curve(r, "val_aee") for r in runs]
    cells = []
    for c in aee:
        kept = {e: v for e, v in c.items() if upto is None or e <= upto}
        best = min(kept, key=kept.get) if kept else None
        cells.append(f"{kept[best]:15.4f} ({best:4d})" if best else f"{'':22s}")
    print(f"best AEE{'' if upto is None else f' <= {upto}':8s}" + "  ".join(cells))


if __name__ == "__main__":
    main(sys.argv[1:])
