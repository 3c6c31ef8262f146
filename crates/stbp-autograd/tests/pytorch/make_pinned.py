"""Values of stbp-autograd's key ops computed by PyTorch, for `tests/pinned.rs`.

Run from this folder with a Python that has torch (`pip install torch`):

    python make_pinned.py        # writes pinned.json

Each case holds its inputs, an upstream gradient `r` (the loss is sum(y * r)), the
forward output `y` and the input gradients, all as flat row-major lists with shapes.
torch is the independent implementation: convolutions by `F.conv2d` and
`F.conv_transpose2d`, upsampling by `F.interpolate`, the warp by `F.grid_sample`
(align_corners=True, flows kept inside the image, where our warp and grid_sample agree)
and the LIF neuron unrolled in time from elementary torch ops with a rectangle surrogate
as a custom autograd function, the STBP reference code's way (a ternary neuron's -1 as
the same function of -u).
"""

import json

import torch
import torch.nn.functional as F

torch.manual_seed(20261213)
torch.set_default_dtype(torch.float64)


def flat(t):
    return {"shape": list(t.shape), "data": [float(v) for v in t.detach().flatten()]}


def case(name, inputs, fn, params):
    leaves = {k: v.clone().requires_grad_(True) for k, v in inputs.items()}
    y = fn(**leaves)
    r = torch.randn_like(y)
    (y * r).sum().backward()
    return {
        "name": name,
        "params": params,
        "inputs": {k: flat(v) for k, v in inputs.items()},
        "r": flat(r),
        "y": flat(y),
        "grads": {k: flat(v.grad) for k, v in leaves.items()},
    }


class Spike(torch.autograd.Function):
    """Heaviside forward; rectangle of width a (height 1/a) around the threshold backward."""

    @staticmethod
    def forward(ctx, u, v_th, a):
        ctx.save_for_backward(u)
        ctx.v_th, ctx.a = v_th, a
        return (u > v_th).to(u.dtype)

    @staticmethod
    def backward(ctx, g):
        (u,) = ctx.saved_tensors
        return g * ((u - ctx.v_th).abs() < ctx.a / 2).to(u.dtype) / ctx.a, None, None


def lif(x, reset, tau, v_th, a):
    u = torch.zeros_like(x[0])
    o = torch.zeros_like(x[0])
    out = []
    for t in range(x.shape[0]):
        if reset == "paper":
            carry = u * tau * torch.exp(-o / tau)
        elif reset == "hard":
            carry = tau * u * (1 - o)
        else:
            carry = tau * (u - v_th * o)
        u = carry + x[t]
        o = Spike.apply(u, v_th, a)
        if reset == "ternary":
            # -1 below -V_th: the same Heaviside on -u, its surrogate by autograd.
            o = o - Spike.apply(-u, v_th, a)
        out.append(o)
    return torch.stack(out)


cases = []
for stride, pad in [(1, 1), (2, 1), (2, 0)]:
    cases.append(
        case(
            f"conv2d_s{stride}_p{pad}",
            {"x": torch.randn(2, 3, 7, 7), "w": torch.randn(4, 3, 3, 3)},
            lambda x, w: F.conv2d(x, w, stride=stride, padding=pad),
            {"stride": stride, "pad": pad},
        )
    )
for k, stride, pad, op in [(4, 2, 1, 0), (3, 2, 1, 1), (3, 1, 1, 0)]:
    cases.append(
        case(
            f"conv_transpose2d_k{k}_s{stride}_p{pad}_op{op}",
            {"x": torch.randn(2, 3, 4, 5), "w": torch.randn(3, 2, k, k)},
            lambda x, w: F.conv_transpose2d(x, w, stride=stride, padding=pad, output_padding=op),
            {"stride": stride, "pad": pad, "output_pad": op},
        )
    )
for f in [2, 4]:
    cases.append(
        case(
            f"upsample_bilinear_x{f}",
            {"x": torch.randn(1, 2, 3, 5)},
            lambda x: F.interpolate(x, scale_factor=f, mode="bilinear", align_corners=False),
            {"factor": f},
        )
    )

n, c, h, w = 2, 2, 6, 7
ys, xs = torch.meshgrid(torch.arange(h), torch.arange(w), indexing="ij")
# Targets strictly inside [0.3, w - 1.3] x [0.3, h - 1.3], off the integer grid.
tx = 0.3 + torch.rand(n, h, w) * (w - 1.6)
ty = 0.3 + torch.rand(n, h, w) * (h - 1.6)
flow = torch.stack([tx - xs, ty - ys], dim=1)


def warp(img, flow):
    gx = (xs + flow[:, 0]) / (w - 1) * 2 - 1
    gy = (ys + flow[:, 1]) / (h - 1) * 2 - 1
    grid = torch.stack([gx, gy], dim=-1)
    return F.grid_sample(img, grid, mode="bilinear", padding_mode="zeros", align_corners=True)


cases.append(case("warp", {"img": torch.randn(n, c, h, w), "flow": flow}, warp, {}))

for reset in ["paper", "hard", "soft"]:
    tau, v_th, a = 0.5, 0.75, 1.0
    x = torch.rand(6, 10) * 1.2
    cases.append(
        case(
            f"lif_{reset}",
            {"x": x},
            lambda x: lif(x, reset, tau, v_th, a),
            {"reset": reset, "tau": tau, "v_th": v_th, "width": a},
        )
    )

# Ternary neurons (soft reset, -1 below -V_th) on signed input; drawn after the cases
# above, which keep their values.
x = torch.rand(6, 10) * 2.4 - 1.2
cases.append(
    case(
        "lif_ternary",
        {"x": x},
        lambda x: lif(x, "ternary", 0.5, 0.75, 1.0),
        {"reset": "ternary", "tau": 0.5, "v_th": 0.75, "width": 1.0},
    )
)

with open("pinned.json", "w") as fh:
    json.dump({"torch": torch.__version__, "cases": cases}, fh, indent=None)
    fh.write("\n")
print(f"wrote {len(cases)} cases with torch {torch.__version__}")
