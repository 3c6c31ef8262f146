"""The best linear head on what the flow head reads, against the network's own head.

Usage: python3 head_probe.py FIT.f32 [TEST.f32 ...]
  each file from `cargo run --release -p flow-net --example head_features -- CHECKPOINT
  SUITE OUT [layer=NAME]` (OUT.f32 beside OUT.shape): rows of the head's input channels
  (or another layer's spikes), then GT u, v, network u, v.

Fits u and v by least squares on [channels, 1] of FIT (what a 1x1 head could at best
read from these decoder spikes; a small ridge keeps dead channels harmless) and prints,
on FIT and on each TEST, the mean |error| of u and v of the network's head, of the fit,
and of zero flow, and the network's mean |u|, |v| and its v's correlation with the
truth's. If the fit's v error is far below the network's, the spikes carry the
vertical flow and the head has not learnt to read it; if not, the decoder does not
carry it.
"""
import sys

import numpy as np


def load(path):
    rows, width = map(int, open(path[: -len(".f32")] + ".shape").read().split())
    return np.fromfile(path, dtype="<f4").reshape(rows, width)


def design(x):
    return np.hstack([x, np.ones((len(x), 1), x.dtype)]).astype(np.float64)


def report(name, rows, coef):
    x, g, f = rows[:, :-4], rows[:, -4:-2], rows[:, -2:]
    fit = design(x) @ coef
    e = lambda p: np.abs(p - g).mean(0)
    aee = lambda p: np.sqrt(((p - g) ** 2).sum(1)).mean()
    print(f"{name}: {len(rows)} pixels, truth mean |u|, |v| {np.abs(g).mean(0).round(3)}")
    for label, p in (("network's head", f), ("best linear head", fit), ("zero flow", 0 * g)):
        eu, ev = e(p)
        print(f"  {label:17s} |error| u {eu:.3f}, v {ev:.3f}; AEE {aee(p):.3f}")
    mu, mv = np.abs(f).mean(0)
    corr = np.corrcoef(f[:, 1], g[:, 1])[0, 1] if f[:, 1].std() > 0 else float("nan")
    print(f"  network's mean |u|, |v| {mu:.3f}, {mv:.3f}; its v's correlation with the truth's {corr:.3f}")


def main(fit_path, *tests):
    rows = load(fit_path)
    a = design(rows[:, :-4])
    ridge = 1e-3 * len(a) * np.eye(a.shape[1])
    coef = np.linalg.solve(a.T @ a + ridge, a.T @ rows[:, -4:-2].astype(np.float64))
    print(f"best linear head fitted on {fit_path}; |coef| over u {np.abs(coef[:-1, 0]).sum():.3f}, over v {np.abs(coef[:-1, 1]).sum():.3f}")
    report(fit_path, rows, coef)
    for t in tests:
        report(t, load(t), coef)


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(*sys.argv[1:])
