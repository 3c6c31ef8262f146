"""PyTorch reference for the training step of `cargo bench -p flow-net --bench network`.

The same network as flow-net's model.rs, written from torch ops: four bias-free conv
encoders (stride 1, 2, 2, 2), a decoder at 1/8 and three on the nearest x2 upsampling of
the layer below concatenated with the skip, each conv followed
by the LIF neuron unrolled over the slice's steps (the paper's reset, rectangle
surrogate), and a 1x1 head on the last decoder's spikes summed over the steps. One
training step on one sample: every slice through the network, the slices' flows composed
(each later flow sampled where the earlier ones carried the pixel), the photometric loss
(Charbonnier r = 0.45 averaged over valid pixels) plus lambda times first-order
smoothness, backward, and an Adam update, as `Trainer::step` does.

Input: one JSON argument {"threads", "h", "w", "widths", "kernel", "steps": [T per slice],
"density", "runs", "v_th", "tau", "surrogate_width", "lambda"}. Output: one JSON line
{"step": median seconds}.
"""

import json
import sys
import time

import torch
import torch.nn.functional as F


class Spike(torch.autograd.Function):
    @staticmethod
    def forward(ctx, u, v_th, a):
        ctx.save_for_backward(u)
        ctx.v_th, ctx.a = v_th, a
        return (u > v_th).to(u.dtype)

    @staticmethod
    def backward(ctx, g):
        (u,) = ctx.saved_tensors
        return g * ((u - ctx.v_th).abs() < ctx.a / 2).to(u.dtype) / ctx.a, None, None


def lif(y, steps, tau, v_th, a):
    x = y.reshape(steps, -1, *y.shape[1:])
    u = torch.zeros_like(x[0])
    o = torch.zeros_like(x[0])
    out = []
    for t in range(steps):
        u = u * tau * torch.exp(-o / tau) + x[t]
        o = Spike.apply(u, v_th, a)
        out.append(o)
    return torch.stack(out).reshape(y.shape)


def grid(flow):
    n, _, h, w = flow.shape
    ys, xs = torch.meshgrid(torch.arange(h), torch.arange(w), indexing="ij")
    gx = (xs + flow[:, 0]) / (w - 1) * 2 - 1
    gy = (ys + flow[:, 1]) / (h - 1) * 2 - 1
    return torch.stack([gx, gy], dim=-1)


def warp(img, flow):
    return F.grid_sample(img, grid(flow), mode="bilinear", align_corners=True)


def main():
    cfg = json.loads(sys.argv[1])
    torch.set_num_threads(cfg["threads"])
    torch.manual_seed(0)
    h, w, k = cfg["h"], cfg["w"], cfg["kernel"]
    w0, w1, w2, w3 = cfg["widths"]
    shapes = [
        (w0, 2), (w1, w0), (w2, w1), (w3, w2),
        (w3, w3), (w2, w3 + w2), (w1, w2 + w1), (w0, w1 + w0),
    ]
    params = [torch.randn(co, ci, k, k) * (2.0 / (ci * k * k)) ** 0.5 for co, ci in shapes]
    params.append(torch.randn(2, w0, 1, 1) * 0.01)
    for p in params:
        p.requires_grad_(True)
    opt = torch.optim.Adam(params, lr=1e-3)
    tau, v_th, a = cfg["tau"], cfg["v_th"], cfg["surrogate_width"]
    slices = [(torch.rand(t, 2, h, w) < cfg["density"]).float() for t in cfg["steps"]]
    i0, i1 = torch.rand(1, 1, h, w), torch.rand(1, 1, h, w)

    def net(x, steps):
        def layer(i, x, stride):
            return lif(F.conv2d(x, params[i], stride=stride, padding=k // 2), steps, tau, v_th, a)

        e0 = layer(0, x, 1)
        e1 = layer(1, e0, 2)
        e2 = layer(2, e1, 2)
        e3 = layer(3, e2, 2)
        d = layer(4, e3, 1)
        for i, skip in [(5, e2), (6, e1), (7, e0)]:
            up = F.interpolate(d, scale_factor=2, mode="nearest")
            d = layer(i, torch.cat([up, skip], dim=1), 1)
        summed = d.reshape(steps, -1, *d.shape[1:]).sum(0)
        return F.conv2d(summed, params[8])

    def step():
        opt.zero_grad()
        flow = None
        for s in slices:
            f = net(s, s.shape[0])
            flow = f if flow is None else flow + warp(f, flow)
        warped = warp(i1, flow)
        g = grid(flow)
        valid = ((g.abs() <= 1).all(dim=-1)).float().unsqueeze(1)
        rho = ((i0 - warped) ** 2 + 1e-6) ** 0.45
        photo = (rho * valid).sum() / valid.sum().clamp(min=1)
        smooth = (flow[:, :, 1:] - flow[:, :, :-1]).abs().sum() + (
            flow[:, :, :, 1:] - flow[:, :, :, :-1]
        ).abs().sum()
        loss = photo + cfg["lambda"] * smooth / (h * w)
        loss.backward()
        opt.step()

    step()
    times = []
    for _ in range(cfg["runs"]):
        t = time.perf_counter()
        step()
        times.append(time.perf_counter() - t)
    times.sort()
    print(json.dumps({"step": times[len(times) // 2]}), flush=True)


if __name__ == "__main__":
    main()
