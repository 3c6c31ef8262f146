"""PyTorch reference timings for `cargo bench -p stbp-autograd --bench autograd`.

The bench runs this script in the same run (Python from $TORCH_PYTHON, default python3)
with one JSON argument: {"threads": n, "layers": [{"kind": "conv"|"convT", "n", "c",
"co", "hw", "k", "stride", "pad", "output_pad"}]}. For each layer it prints one JSON line
with the median seconds of the forward and of forward+backward (gradients of the input
and the weights, loss = sum of the output), as the Rust side measures them.
"""

import json
import sys
import time

import torch
import torch.nn.functional as F


def median(runs, f):
    f()
    ts = []
    for _ in range(runs):
        t = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t)
    ts.sort()
    return ts[len(ts) // 2]


def main():
    cfg = json.loads(sys.argv[1])
    torch.set_num_threads(cfg["threads"])
    for l in cfg["layers"]:
        if l["kind"] == "conv":
            x = torch.full((l["n"], l["c"], l["hw"], l["hw"]), 0.5)
            w = torch.full((l["co"], l["c"], l["k"], l["k"]), 0.01)
            op = lambda x, w: F.conv2d(x, w, stride=l["stride"], padding=l["pad"])
        else:
            x = torch.full((l["n"], l["c"], l["hw"], l["hw"]), 0.5)
            w = torch.full((l["c"], l["co"], l["k"], l["k"]), 0.01)
            op = lambda x, w: F.conv_transpose2d(
                x, w, stride=l["stride"], padding=l["pad"], output_padding=l["output_pad"]
            )

        def fwd():
            with torch.no_grad():
                op(x, w)

        def both():
            xg = x.clone().requires_grad_(True)
            wg = w.clone().requires_grad_(True)
            op(xg, wg).sum().backward()

        print(json.dumps({"forward": median(3, fwd), "both": median(3, both)}), flush=True)


if __name__ == "__main__":
    main()
