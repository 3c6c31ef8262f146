"""The figures of the budget runs' table in docs/experiments.md ("A spike budget instead of
a fixed weight") from each run's `train_log.csv`: the mean validation AEE over epochs
251-300, the mean training activity over epochs 51-100, 101-200 and 201-300, and the
regulariser's weight (least, greatest and last from epoch 51 on).

Usage: python3 budget_log.py runs/A runs/B ...
"""
import csv
import sys


def mean(rows, key, lo, hi):
    v = [float(r[key]) for r in rows if lo <= int(r["epoch"]) <= hi and r.get(key)]
    return sum(v) / len(v) if v else float("nan")


def main(runs):
    print("run | val mean 251-300 | activity 51-100 / 101-200 / 201-300 | weight min / max / end")
    for run in runs:
        with open(f"{run}/train_log.csv") as f:
            rows = list(csv.DictReader(f))
        acts = [mean(rows, "train_activity", lo, hi) for lo, hi in [(51, 100), (101, 200), (201, 300)]]
        acts = " / ".join(f"{100 * a:.2f}" for a in acts) + " %" if acts[0] == acts[0] else "- (not logged)"
        w = [float(r["activity_weight"]) for r in rows if r.get("activity_weight")]
        weights = f"{min(w):.3f} / {max(w):.3f} / {w[-1]:.3f}" if w else "-"
        name = run.rstrip("/").split("/")[-1]
        print(f"{name} | {mean(rows, 'val_aee', 251, 300):.3f} | {acts} | {weights}")


if __name__ == "__main__":
    main(sys.argv[1:])
