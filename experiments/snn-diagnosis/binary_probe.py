"""Is it time or the spike? A one-pass ablation of the spiking U-Net's failure to learn flow.

The spiking networks here (ours, and the PyTorch probe in ../shared/tools) do not learn flow
where the same layers without spikes do. Spiking differs from the non-spiking network in two
ways at once: the activations are binary (a Heaviside trained through a surrogate gradient),
and the network runs over time steps (membranes, leak, reset, BPTT). This script takes time
out: every network sees the same input, the frame interval's events in `--bins` temporal bins
per polarity as channels, in ONE pass. `--act leaky-relu` is the non-spiking reference;
`--act binary` is the same network with each activation a Heaviside at `--theta` trained
through the arctan surrogate 1 / (1 + (pi (v - theta) / width)^2): a spiking network with
one time step and no membrane.

Every `--eval-every` steps it prints the AEE, as a multiple of zero flow's, on the test
worlds, on the test worlds seen in a mirror (left and right swapped, the horizontal flow
negated) and on the first training world. A network that reads motion from the events
scores alike on a world and its mirror image; one that predicts the training worlds'
prevailing motion scores well on one and badly on the other. Every 50 steps it prints each
layer's weight-gradient norm and the spiking layers' activity.

Options that tell explanations apart:
  --norm bn            batch normalisation before each activation
  --lr, --schedule     a lower or decaying learning rate
  --act count          up to --levels spikes per neuron (a graded code), one surrogate per threshold
  --act anneal         a sigmoid spike whose steepness grows to --beta-end (scored with hard spikes)
  --sg-width           a wider surrogate
  --feature-lr         the layers before the readout at a fraction of the learning rate
  --ema                also score an exponential average of the weights
  --width              channels of enc0 (the others follow)
  --time T             T time steps of LIF neurons (decay --decay, --reset soft or hard) from
                       rest, each seeing the whole input (--time-input repeat) or its share
                       of the bins (split); the last decoder layer's current averaged over them
  --detach-time        no gradient through the membranes across steps (BPTT against spatial only)
  --spiking-readout    the last decoder layer spikes too (as flow-net's dec3)

Supervised by the simulator's exact flow (L1 at the pixels with events, the AEE's mask), the
fastest signal; batch 8 of 64 x 64 crops, each batch flipped left-right with probability 0.5.

    python binary_probe.py --act binary --train DIR... --test DIR...

Each DIR is a `spikeflow simulate --preset indoor-flying --width 128 --height 128` RPG folder
(events.txt, images.txt, flow_gt.npz); the binned events are cached beside it. Needs
`pip install torch numpy`. Results: docs/experiments.md, 2026-12-18.
"""

import argparse
import math
import os
import time

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F


def parse():
    ap = argparse.ArgumentParser()
    ap.add_argument("--act", choices=["leaky-relu", "binary", "count", "anneal"], default="binary")
    ap.add_argument("--beta-end", type=float, default=50.0, help="--act anneal: the sigmoid's final steepness")
    ap.add_argument("--levels", type=int, default=4, help="--act count: the most spikes per neuron")
    ap.add_argument("--norm", choices=["none", "bn"], default="none")
    ap.add_argument("--schedule", choices=["const", "cosine"], default="const")
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--feature-lr", type=float, default=1.0,
                    help="learning rate of the layers before the readout (enc0..dec1), times --lr")
    ap.add_argument("--ema", type=float, default=0.0, help="also score an average of the weights with this decay")
    ap.add_argument("--width", type=int, default=16)
    ap.add_argument("--bins", type=int, default=10)
    ap.add_argument("--theta", type=float, default=0.5)
    ap.add_argument("--sg-width", type=float, default=1.0, help="the surrogate's width: 1 / (1 + (pi v / width)^2)")
    ap.add_argument("--gain", type=float, default=4.0, help="on the binary net's initial conv weights")
    ap.add_argument("--time", type=int, default=1,
                    help="--act binary: time steps per pass, LIF membranes carried over them")
    ap.add_argument("--time-input", choices=["repeat", "split"], default="repeat",
                    help="every step sees all bins (repeat) or step t its share of them (split)")
    ap.add_argument("--decay", type=float, default=0.9, help="--time: the membranes' decay per step")
    ap.add_argument("--reset", choices=["soft", "hard"], default="soft")
    ap.add_argument("--detach-time", action="store_true",
                    help="--time: no gradient through the membranes across steps (spatial only)")
    ap.add_argument("--spiking-readout", action="store_true",
                    help="the last decoder layer spikes too (as flow-net's dec3), the head reads its spikes")
    ap.add_argument("--eval-every", type=int, default=150)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--train", nargs="+", required=True)
    ap.add_argument("--test", nargs="+", required=True)
    return ap.parse_args()


def interval_bins(folder, bins):
    """Events of each GT interval as [N, 2 bins, H, W] counts, and the GT flow [N, 2, H, W]."""
    cache = os.path.join(folder, f"binary_probe_{bins}.npz")
    if os.path.exists(cache):
        z = np.load(cache)
        return z["x"], z["y"]
    ev = np.loadtxt(os.path.join(folder, "events.txt"), ndmin=2)
    gt = np.load(os.path.join(folder, "flow_gt.npz"))
    with open(os.path.join(folder, "images.txt")) as f:
        first_frame = float(f.readline().split()[0])
    t = ev[:, 0] + (gt["timestamps"][0] - first_frame)  # events on the GT's clock
    h, w = gt["x_flow_dist"].shape[1:]
    xs = []
    for a, b in zip(gt["timestamps"], gt["end_timestamps"]):
        sel = (t >= a) & (t < b)
        k = np.clip(((t[sel] - a) / (b - a) * bins).astype(int), 0, bins - 1)
        e = ev[sel]
        x = np.zeros((2 * bins, h, w), np.float32)
        np.add.at(x, (e[:, 3].astype(int) * bins + k, e[:, 2].astype(int), e[:, 1].astype(int)), 1.0)
        xs.append(x)
    x, y = np.stack(xs), np.stack([gt["x_flow_dist"], gt["y_flow_dist"]], 1).astype(np.float32)
    np.savez(cache, x=x, y=y)
    return x, y


def load(folders, bins):
    parts = [interval_bins(f, bins) for f in folders]
    return (torch.from_numpy(np.concatenate([p[i] for p in parts])) for i in (0, 1))


class Heaviside(torch.autograd.Function):
    """A spike: 1 where v > 0; backward, the arctan surrogate 1 / (1 + (pi v / width)^2)
    (unit area at width 1)."""

    @staticmethod
    def forward(ctx, v, width):
        ctx.save_for_backward(v)
        ctx.width = width
        return (v > 0).to(v.dtype)

    @staticmethod
    def backward(ctx, g):
        (v,) = ctx.saved_tensors
        return g / (1 + (math.pi * v / ctx.width) ** 2), None


class SpikeCount(torch.autograd.Function):
    """min(floor(v / theta), K) spikes: what an integrate-and-fire neuron that may fire K
    times passes on; backward, the Heaviside's arctan surrogate at each of the thresholds
    theta, 2 theta, ..., K theta (K = 1 is the Heaviside exactly)."""

    @staticmethod
    def forward(ctx, v, theta, k):
        ctx.save_for_backward(v)
        ctx.theta, ctx.k = theta, k
        return (v / theta).floor().clamp(0, k)

    @staticmethod
    def backward(ctx, g):
        (v,) = ctx.saved_tensors
        levels = ctx.theta * torch.arange(1, ctx.k + 1, dtype=v.dtype).view(-1, *[1] * v.dim())
        return g * (1 / (1 + (math.pi * (v - levels)) ** 2)).sum(0), None, None


class UNet(nn.Module):
    """Encoder w, 2w, 4w, 4w (3x3, strides 1, 2, 2, 2); decoder of nearest x2 upsampling,
    skip concatenation and 3x3 conv; the last decoder layer stays linear (as the probe's
    integrating readout); a 1x1 head."""

    def __init__(self, cfg, c_in):
        super().__init__()
        w = [cfg.width, 2 * cfg.width, 4 * cfg.width, 4 * cfg.width]
        self.cfg = cfg
        enc = [(c_in, w[0], 1), (w[0], w[1], 2), (w[1], w[2], 2), (w[2], w[3], 2)]
        dec = [(w[3] + w[2], w[2]), (w[2] + w[1], w[1]), (w[1] + w[0], w[0])]
        self.enc = nn.ModuleList([nn.Conv2d(a, b, 3, s, 1, bias=False) for a, b, s in enc])
        self.dec = nn.ModuleList([nn.Conv2d(a, b, 3, 1, 1, bias=False) for a, b in dec])
        self.head = nn.Conv2d(w[0], 2, 1)
        widths = w + [w[2], w[1], w[0]]
        self.norms = nn.ModuleList(
            [nn.BatchNorm2d(c) if cfg.norm == "bn" else nn.Identity() for c in widths]
        )
        if cfg.act != "leaky-relu":
            with torch.no_grad():
                for m in list(self.enc) + list(self.dec):
                    m.weight.mul_(cfg.gain)
        self.rates = {}
        self.beta = 1.0

    def act(self, k, y):
        y = self.norms[k](y)
        if self.cfg.act == "leaky-relu":
            return F.leaky_relu(y, 0.1)
        if self.cfg.act == "anneal":
            # A sigmoid spike whose steepness grows geometrically from 1 to beta-end over the
            # run; evaluation (eval mode) always uses the hard spike it tends to.
            if not self.training:
                z = (y > self.cfg.theta).to(y.dtype)
            else:
                z = torch.sigmoid(self.beta * (y - self.cfg.theta))
            self.rates[k] = (z.detach() > 0.5).float().mean().item()
            return z
        if self.cfg.act == "count":
            z = SpikeCount.apply(y, self.cfg.theta, self.cfg.levels)
            self.rates[k] = (z.detach() > 0).float().mean().item()
            return z
        z = Heaviside.apply(y - self.cfg.theta, self.cfg.sg_width)
        self.rates[k] = z.detach().mean().item()
        return z

    def forward(self, x):
        if self.cfg.time > 1:
            return self.forward_lif(x)
        skips = []
        for k, conv in enumerate(self.enc):
            x = self.act(k, conv(x))
            skips.append(x)
        for k, conv in enumerate(self.dec):
            x = conv(torch.cat([F.interpolate(x, scale_factor=2, mode="nearest"), skips[2 - k]], 1))
            if k < 2 or self.cfg.spiking_readout:
                x = self.act(4 + k, x)
        return self.head(x)


    def lif(self, k, u, current):
        """One step of layer k's LIF neurons: u <- decay u + current; spike where u > theta;
        reset by subtraction (soft) or to zero (hard), the reset itself not differentiated."""
        cfg = self.cfg
        u = (u.detach() if cfg.detach_time and torch.is_tensor(u) else u) * cfg.decay + self.norms[k](current)
        s = Heaviside.apply(u - cfg.theta, cfg.sg_width)
        r = s.detach()
        u = u - cfg.theta * r if cfg.reset == "soft" else u * (1 - r)
        self.rates[k] = self.rates.get(k, 0.0) + r.mean().item() / cfg.time
        return u, s

    def forward_lif(self, x):
        """`--time` steps of LIF layers from rest; the last decoder layer's current (no spikes)
        averaged over the steps feeds the head (the probe's integrating readout)."""
        cfg = self.cfg
        if cfg.time_input == "split":
            b, c, h, w = x.shape
            steps = x.view(b, 2, cfg.time, c // (2 * cfg.time), h, w).unbind(2)
            steps = [s.reshape(b, -1, h, w) for s in steps]
        else:
            steps = [x] * cfg.time
        u = [0.0] * 7
        self.rates = {}
        out = 0.0
        for xt in steps:
            skips = []
            for k, conv in enumerate(self.enc):
                u[k], xt = self.lif(k, u[k], conv(xt))
                skips.append(xt)
            for k, conv in enumerate(self.dec):
                xt = conv(torch.cat([F.interpolate(xt, scale_factor=2, mode="nearest"), skips[2 - k]], 1))
                if k < 2 or cfg.spiking_readout:
                    u[4 + k], xt = self.lif(4 + k, u[4 + k], xt)
            out = out + xt / cfg.time
        return self.head(out)


def scored(x, y):
    """Pixels with an event in the interval and finite GT: the AEE's mask."""
    return (x.sum(1) > 0) & torch.isfinite(y).all(1)


def mirror(x, y):
    """The worlds seen in a mirror (left-right): what a network that reads the motion from
    the events scores as well on as on the worlds themselves, and a network that learnt the
    training worlds' prevailing motion does not."""
    y = y.flip(-1).clone()
    y[:, 0] = -y[:, 0]
    return x.flip(-1), y


def aee_ratio(net, x, y):
    net.eval()
    err, ref = [], []
    with torch.no_grad():
        for k in range(0, len(x), 16):
            xb, yb = x[k:k + 16], y[k:k + 16]
            m = scored(xb, yb)
            yb = torch.nan_to_num(yb)
            err.append(torch.linalg.norm(net(xb) - yb, dim=1)[m])
            ref.append(torch.linalg.norm(yb, dim=1)[m])
    net.train()
    return torch.cat(err).mean().item() / torch.cat(ref).mean().item()


def main():
    cfg = parse()
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    torch.set_num_threads(cfg.threads)
    xtr, ytr = load(cfg.train, cfg.bins)
    xte, yte = load(cfg.test, cfg.bins)
    world = len(xtr) // len(cfg.train)  # the first training world's intervals
    if cfg.time > 1 and (cfg.act != "binary" or (cfg.time_input == "split" and cfg.bins % cfg.time)):
        raise SystemExit("--time needs --act binary, and with --time-input split, --bins a multiple of it")
    c_in = 2 * cfg.bins // cfg.time if cfg.time_input == "split" else 2 * cfg.bins
    net = UNet(cfg, c_in)
    features = [p for m in list(net.enc) + list(net.dec[:2]) + list(net.norms[:6]) for p in m.parameters()]
    readout = [p for m in (net.dec[2], net.head) for p in m.parameters()]
    opt = torch.optim.Adam([{"params": features, "lr": cfg.lr * cfg.feature_lr},
                            {"params": readout, "lr": cfg.lr}])
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, cfg.steps) if cfg.schedule == "cosine" else None
    # A fixed batch of other training intervals (full frames): does a step that lowers its own
    # batch's loss also lower this one's? (the step's transfer)
    held = torch.from_numpy(rng.integers(0, len(xtr), 16))
    hx, hy = xtr[held], ytr[held]
    hm = scored(hx, hy)
    hy = torch.nan_to_num(hy)

    def held_loss():
        with torch.no_grad():
            return (((net(hx) - hy).abs().sum(1) * hm).sum() / hm.sum()).item()

    ema = torch.optim.swa_utils.AveragedModel(
        net, multi_avg_fn=torch.optim.swa_utils.get_ema_multi_avg_fn(cfg.ema)) if cfg.ema else None
    own, transfer = [], []
    start = time.time()
    for it in range(1, cfg.steps + 1):
        net.beta = cfg.beta_end ** (it / cfg.steps)
        idx = torch.from_numpy(rng.integers(0, len(xtr), cfg.batch))
        oy, ox = rng.integers(0, xtr.shape[-2] - 63), rng.integers(0, xtr.shape[-1] - 63)
        x, y = xtr[idx, :, oy:oy + 64, ox:ox + 64], ytr[idx, :, oy:oy + 64, ox:ox + 64].clone()
        if rng.random() < 0.5:
            x, y = x.flip(-1), y.flip(-1)
            y[:, 0] = -y[:, 0]
        m = scored(x, y)
        y = torch.nan_to_num(y)
        loss = ((net(x) - y).abs().sum(1) * m).sum() / m.sum().clamp(min=1)
        opt.zero_grad()
        loss.backward()
        if it % 50 == 0:
            names = [f"enc{k}" for k in range(4)] + [f"dec{k}" for k in range(3)]
            convs = list(net.enc) + list(net.dec)
            grads = " ".join(f"{n} {c.weight.grad.norm().item():.1e}" for n, c in zip(names, convs))
            rates = " ".join(f"{100 * r:.0f}%" for _, r in sorted(net.rates.items()))
            print(f"step {it}: L1 {loss.item():.3f}; grad {grads} head {net.head.weight.grad.norm().item():.1e}"
                  + (f"; rates {rates}" if rates else "") + f" ({time.time() - start:.0f} s)", flush=True)
        probe = it % 10 == 0
        if probe:
            h0 = held_loss()
        opt.step()
        if sched:
            sched.step()
        if ema is not None:
            ema.update_parameters(net)
        if probe:
            with torch.no_grad():
                after = ((net(x) - y).abs().sum(1) * m).sum() / m.sum().clamp(min=1)
            own.append(after.item() / loss.item() - 1)
            transfer.append(held_loss() / h0 - 1)
        if it % cfg.eval_every == 0 and own:
            print(f"step {it}: mean change of the loss per step, own batch {100 * np.mean(own):+.2f} %, "
                  f"held-out batch {100 * np.mean(transfer):+.2f} % (over {len(own)} steps)", flush=True)
            own, transfer = [], []
        if it % cfg.eval_every == 0 or it == cfg.steps:
            test = aee_ratio(net, xte, yte)
            mirrored = aee_ratio(net, *mirror(xte, yte))
            train = aee_ratio(net, xtr[:world], ytr[:world])
            avg = f", weight average {aee_ratio(ema.module, xte, yte):.2f}" if ema is not None else ""
            print(f"step {it}: AEE / zero flow: test {test:.2f}, test mirrored {mirrored:.2f}, "
                  f"training world {train:.2f}{avg}", flush=True)
    print(f"{cfg.act} norm {cfg.norm} schedule {cfg.schedule} width {cfg.width} lr {cfg.lr}: "
          f"test {aee_ratio(net, xte, yte):.2f} x zero flow after {cfg.steps} steps ({time.time() - start:.0f} s)")


if __name__ == "__main__":
    main()
