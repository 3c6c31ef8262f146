"""The PyTorch side of `cargo xtask torch-parity` (xtask/src/parity.rs).

    python torch_parity.py DIR

DIR holds what the xtask exported: `setup.json` (the network and loss configuration),
`init.safetensors` (the initial weights, PyTorch's layout) and `batches.safetensors` (per
training step, each slice position's network input as the indices and values of its
non-zero entries with its shape [steps, N, C, H, W], and the two gray frames). This script
trains the same network on them, written from torch ops and independent of our code:

- the encoder-decoder of flow-net's model.rs: four bias-free convs (stride 1, 2, 2, 2), a
  decoder conv at 1/8 and three on the nearest x2 upsampling of the layer below
  concatenated with the skip, a 1x1 head on the last decoder's spikes summed over the
  steps, times `flow_gain`;
- each conv followed by LIF neurons unrolled over the steps (SNN paper eq. 8-9; resets
  "paper", "hard", "soft"), spikes where u > V_th, the rectangle surrogate of width a
  (eq. 16-17), the reset path differentiated (as the STBP code);
- the slices' flows composed (f = f1 + f2(x + f1) ...), each later flow sampled bilinearly
  where the earlier ones carried the pixel, 0 (and no gradient) where any of the four
  neighbours leaves the image: our warp, written with gathers, since grid_sample treats
  the border differently;
- the loss: the photometric penalty (x^2 + eta^2)^r at the pixels whose four neighbours
  stay inside, averaged over them (or summed per sample), plus lambda times the
  first-order smoothness (1/(N H W)) sum |grad f|, plus `activity` times the spiking
  layers' rate over every slice position: the mean of the layers' rates, or all spikes
  over all neurons (`activity_weighting` "neurons"), each layer's share times its
  `activity_scales` factor, above `activity_target`, plus the photometric penalty again on
  both frames box-blurred with each of `photometric_blurs`' radii (the mean over the
  window's pixels inside the image: avg_pool2d without the padding counted);
- torch.optim.Adam at the configuration's rate.

Writes DIR/torch.json: per step the loss terms, each parameter's gradient norm and the
step's seconds, and the step-0 gradients (flat). Needs `pip install torch numpy`.

    python torch_parity.py DIR --perturb EPS

instead trains from the initial weights times (1 + EPS n), n standard normal (seed 0), and
writes DIR/torch-perturbed.json: how far two PyTorch runs drift apart over the steps when
their starts differ by float rounding, against which the two implementations' drift reads.
It then prints the largest and the median relative loss difference of that run against
torch.json, and of ours.json against torch.json.
"""

import json
import os
import struct
import sys
import time

import numpy as np
import torch
import torch.nn.functional as F

LAYERS = ["enc0", "enc1", "enc2", "enc3", "dec0", "dec1", "dec2", "dec3", "head"]


def layer_names(net):
    """The weights' names (without `.weight`): the layers', and with `global_context`
    each decoder layer's context weight."""
    context = [f"dec{i}.context" for i in range(4)] if net.get("global_context", False) else []
    return LAYERS + context
# The teacher-forced comparison recomputes every TEACHER_EVERY-th step (and the last) in
# float32 and float64; float64 convolutions are slow on a CPU.
TEACHER_EVERY = 5
DTYPES = {"F32": np.float32, "I32": np.int32}


def read_safetensors(path):
    """The tensors of a safetensors file as NumPy arrays (the format: an 8-byte header
    length, a JSON header, the raw little-endian data)."""
    with open(path, "rb") as f:
        (n,) = struct.unpack("<Q", f.read(8))
        header = json.loads(f.read(n))
        data = f.read()
    out = {}
    for name, meta in header.items():
        if name == "__metadata__":
            continue
        a, b = meta["data_offsets"]
        out[name] = np.frombuffer(data[a:b], DTYPES[meta["dtype"]]).reshape(meta["shape"])
    return out


class Spike(torch.autograd.Function):
    """1 where u > v_th; backward the rectangle 1/a on |u - v_th| < a/2."""

    @staticmethod
    def forward(ctx, u, v_th, a):
        ctx.save_for_backward(u)
        ctx.v_th, ctx.a = v_th, a
        return (u > v_th).to(u.dtype)

    @staticmethod
    def backward(ctx, g):
        (u,) = ctx.saved_tensors
        return g * ((u - ctx.v_th).abs() < ctx.a / 2).to(u.dtype) / ctx.a, None, None


def lif(y, steps, net):
    tau, v_th, a, reset = net["tau"], net["v_th"], net["surrogate_width"], net["reset"]
    x = y.reshape(steps, -1, *y.shape[1:])
    u, o, out = torch.zeros_like(x[0]), torch.zeros_like(x[0]), []
    for t in range(steps):
        if t > 0:
            if reset == "paper":
                u = u * tau * torch.exp(-o / tau)
            elif reset == "hard":
                u = tau * u * (1 - o)
            else:
                u = tau * (u - v_th * o)
        u = u + x[t]
        o = Spike.apply(u, v_th, a)
        out.append(o)
    return torch.stack(out).reshape(y.shape)


def forward(w, x, steps, net, rates):
    k = net["kernel"]

    def layer(name, x, stride, context=None):
        y = F.conv2d(x, w[name], stride=stride, padding=k // 2)
        if context is not None:
            # `global_context`: a 1x1 conv of the context's channel means, at every pixel.
            y = y + F.conv2d(context.mean(dim=(2, 3), keepdim=True), w[name + ".context"])
        if name == "dec3" and net.get("analog_readout", False):
            # `analog_readout`: dec3 passes its current to the head; it has no rate.
            return y
        o = lif(y, steps, net)
        rates.append((o.sum(), o.numel(), name))
        return o

    e0 = layer("enc0", x, 1)
    e1 = layer("enc1", e0, 2)
    e2 = layer("enc2", e1, 2)
    e3 = layer("enc3", e2, 2)
    ctx = e3 if net.get("global_context", False) else None
    d = layer("dec0", e3, 1, ctx)
    for name, skip in [("dec1", e2), ("dec2", e1), ("dec3", e0)]:
        up = F.interpolate(d, scale_factor=2, mode="nearest")
        d = layer(name, torch.cat([up, skip], dim=1), 1, ctx)
    summed = d.reshape(steps, -1, *d.shape[1:]).sum(0)
    return F.conv2d(summed, w["head"]) * net["flow_gain"]


def sample_at(img, flow):
    """img [N, C, H, W] sampled bilinearly at (x + u, y + v), and the mask [N, 1, H, W] of
    the positions whose four neighbours are inside (0 there, without gradient, outside)."""
    n, c, h, w = img.shape
    ys, xs = torch.meshgrid(torch.arange(h, dtype=flow.dtype), torch.arange(w, dtype=flow.dtype), indexing="ij")
    sx, sy = xs + flow[:, 0], ys + flow[:, 1]
    inside = ((sx >= 0) & (sy >= 0) & (sx <= w - 1) & (sy <= h - 1)).to(flow.dtype).unsqueeze(1)
    x0 = sx.detach().clamp(0, w - 1).floor().clamp(max=w - 2)
    y0 = sy.detach().clamp(0, h - 1).floor().clamp(max=h - 2)
    ax, ay = (sx - x0).unsqueeze(1), (sy - y0).unsqueeze(1)
    flat = img.reshape(n, c, h * w)

    def at(yy, xx):
        idx = (yy * w + xx).long().reshape(n, 1, h * w).expand(n, c, h * w)
        return flat.gather(2, idx).reshape(n, c, h, w)

    top = at(y0, x0) * (1 - ax) + at(y0, x0 + 1) * ax
    bot = at(y0 + 1, x0) * (1 - ax) + at(y0 + 1, x0 + 1) * ax
    return (top * (1 - ay) + bot * ay) * inside, inside


def loss_of(w, batch, setup, rates, inputs):
    net = setup["net"]
    flow = None
    for x, steps in batch["slots"]:
        inputs.append(x.numel())
        f = forward(w, x, steps, net, rates)
        flow = f if flow is None else flow + sample_at(f, flow)[0]
    i0, i1 = batch["i0"], batch["i1"]
    n, _, h, wd = i0.shape
    photo = photometric(i0, i1, flow, setup)
    smooth = ((flow[:, :, 1:] - flow[:, :, :-1]).abs().sum()
              + (flow[:, :, :, 1:] - flow[:, :, :, :-1]).abs().sum()) / (h * wd * n)
    total = photo + setup["lambda"] * smooth
    for r in setup.get("photometric_blurs", []):
        # The mean over the (2r + 1)^2 window's pixels inside the image.
        blur = lambda img: F.avg_pool2d(img, 2 * r + 1, stride=1, padding=r, count_include_pad=False)
        total = total + photometric(blur(i0), blur(i1), flow, setup)
    if setup["activity"] > 0:
        rate = activity(rates, inputs, setup)
        # Above `activity_target` only (0: the rate itself).
        total = total + setup["activity"] * (rate - setup.get("activity_target", 0.0)).clamp(min=0)
    return total, photo, smooth


def photometric(i0, i1, flow, setup):
    """The robust penalty of i0 against i1 sampled at the flowed positions, over the
    positions whose neighbours stay inside (averaged over them, or summed per sample)."""
    warped, mask = sample_at(i1, flow)
    rho = ((i0 - warped) ** 2 + setup["eta"] ** 2) ** setup["r"]
    s = (rho * mask).sum()
    return s / mask.sum().clamp(min=1) if setup["photometric_mean"] else s / i0.shape[0]


def activity(rates, inputs, setup):
    """The regulariser's rate from each (spike sum, neurons, layer) of every layer and
    slice position: the mean of their rates ("layers"), all spikes over all neurons
    ("neurons", each rate weighted by its neurons), or ("energy") each layer's spikes
    times `activity_reads[layer]` (how often later layers read them) over every layer's
    input neurons, the network's input (`inputs`, per slot) among them; each layer's share
    times its factor in `activity_scales` (1 where absent)."""
    weighting = setup.get("activity_weighting", "layers")
    scales, reads = setup.get("activity_scales", {}), setup["activity_reads"]
    f = lambda name: scales.get(name, 1.0)
    if weighting == "energy":
        den = sum(inputs) + sum(reads[m] * n for _, n, m in rates)
        return torch.stack([s * reads[m] * f(m) for s, _, m in rates]).sum() / den
    if weighting == "neurons":
        return torch.stack([s * f(m) for s, _, m in rates]).sum() / sum(n for _, n, _ in rates)
    return torch.stack([s / n * f(m) for s, n, m in rates]).mean()


def batches(path, steps):
    t = read_safetensors(path)
    for k in range(steps):
        slots = []
        for j in range(int(t[f"b{k}.slots"][0])):
            st, n, c, h, w = (int(v) for v in t[f"b{k}.s{j}.shape"])
            x = torch.zeros(st * n * c * h * w)
            x[torch.from_numpy(t[f"b{k}.s{j}.index"].astype(np.int64))] = torch.from_numpy(t[f"b{k}.s{j}.value"].copy())
            slots.append((x.reshape(st * n, c, h, w), st))
        yield {"slots": slots, "i0": torch.from_numpy(t[f"b{k}.i0"].copy()),
               "i1": torch.from_numpy(t[f"b{k}.i1"].copy())}


def loss_drift(folder, name):
    """Largest (with its step) and median relative difference of the losses of DIR/name
    against DIR/torch.json."""
    with open(os.path.join(folder, "torch.json")) as f:
        ref = json.load(f)["steps"]
    with open(os.path.join(folder, name)) as f:
        other = json.load(f)
    other = other["steps"] if isinstance(other, dict) else other
    d = [abs(a["total"] - b["total"]) / abs(b["total"]) for a, b in zip(other, ref)]
    k = max(range(len(d)), key=d.__getitem__)
    return d[k], k, sorted(d)[len(d) // 2]


def report_drift(folder):
    for name, what in [("torch-perturbed.json", "PyTorch from the perturbed start"), ("ours.json", "ours")]:
        worst, k, median = loss_drift(folder, name)
        print(f"{folder}: {what} against PyTorch: losses differ by {100 * worst:.2f} % at most "
              f"(step {k}), {100 * median:.2f} % median")


def teacher_forced(folder, setup, shapes):
    """Every TEACHER_EVERY-th step k, the loss and gradients at OUR weights before step k (trajectory.safetensors:
    w{k}.<name>, and our gradients g{k}.<name>) on batch k, in float32 and float64: each
    parameter's relative L2 distance of ours to float64's and of float32's to float64's.
    Ours as close to float64 as PyTorch's float32 is at every step means the loss curves
    part by float rounding amplified over the steps, not by a path our gradient gets wrong."""
    traj = read_safetensors(os.path.join(folder, "trajectory.safetensors"))
    out = []
    for k, batch in enumerate(batches(os.path.join(folder, "batches.safetensors"), setup["steps"])):
        if k % TEACHER_EVERY != 0 and k != setup["steps"] - 1:
            continue
        grads, totals = {}, {}
        for dtype in (torch.float32, torch.float64):
            w = {n: torch.from_numpy(traj[f"w{k}.{n}.weight"].copy()).reshape(shape).to(dtype).requires_grad_(True)
                 for n, shape in shapes.items()}
            b = {"slots": [(x.to(dtype), st) for x, st in batch["slots"]],
                 "i0": batch["i0"].to(dtype), "i1": batch["i1"].to(dtype)}
            total, _, _ = loss_of(w, b, setup, [], [])
            total.backward()
            grads[dtype] = {f"{n}.weight": p.grad.flatten().double() for n, p in w.items()}
            totals[dtype] = total.item()

        def distance(a, b):
            return ((a - b).norm() / b.norm().clamp(min=1e-30)).item()

        exact = grads[torch.float64]
        out.append({
            "step": k, "total32": totals[torch.float32], "total64": totals[torch.float64],
            "ours": {n: distance(torch.from_numpy(traj[f"g{k}.{n}"].astype(np.float64)), g) for n, g in exact.items()},
            "torch32": {n: distance(grads[torch.float32][n], g) for n, g in exact.items()},
        })
    return out


def main():
    folder = sys.argv[1]
    perturb = float(sys.argv[3]) if len(sys.argv) > 3 and sys.argv[2] == "--perturb" else None
    with open(os.path.join(folder, "setup.json")) as f:
        setup = json.load(f)
    net = setup["net"]
    unsupported = {key: net.get(key) for key in ("drain_steps", "event_gate", "head_decay", "side_heads")
                   if net.get(key) not in (None, 0)}
    if net["kind"] != "spiking" or net["reset"] not in ("paper", "hard", "soft") or unsupported:
        raise SystemExit(f"torch_parity.py: only spiking networks with the paper's, hard or soft "
                         f"reset and none of {sorted(unsupported)} are written here: {net}")
    torch.set_num_threads(setup["threads"])
    init = read_safetensors(os.path.join(folder, "init.safetensors"))
    w = {name: torch.from_numpy(init[f"{name}.weight"].copy()) for name in layer_names(net)}
    if perturb is not None:
        gen = torch.Generator().manual_seed(0)
        w = {n: p * (1 + perturb * torch.randn(p.shape, generator=gen)) for n, p in w.items()}
    w = {n: p.requires_grad_(True) for n, p in w.items()}
    opt = torch.optim.Adam(list(w.values()), lr=setup["lr"], weight_decay=setup["weight_decay"])
    steps, grad0 = [], {}
    for k, batch in enumerate(batches(os.path.join(folder, "batches.safetensors"), setup["steps"])):
        start = time.perf_counter()
        opt.zero_grad()
        total, photo, smooth = loss_of(w, batch, setup, [], [])
        total.backward()
        norms = {f"{n}.weight": p.grad.norm().item() for n, p in w.items()}
        if k == 0:
            grad0 = {f"{n}.weight": p.grad.flatten().tolist() for n, p in w.items()}
        opt.step()
        steps.append({"total": total.item(), "photometric": photo.item(), "smoothness": smooth.item(),
                      "grad_norms": norms, "seconds": time.perf_counter() - start})
    name = "torch.json" if perturb is None else "torch-perturbed.json"
    result = {"steps": steps, "grad0": grad0}
    if perturb is None and os.path.exists(os.path.join(folder, "trajectory.safetensors")):
        result["teacher"] = teacher_forced(folder, setup, {n: p.shape for n, p in w.items()})
    tmp = os.path.join(folder, name + ".tmp")
    with open(tmp, "w") as f:
        json.dump(result, f)
    os.replace(tmp, os.path.join(folder, name))
    if perturb is not None and os.path.exists(os.path.join(folder, "torch.json")):
        report_drift(folder)


if __name__ == "__main__":
    main()
