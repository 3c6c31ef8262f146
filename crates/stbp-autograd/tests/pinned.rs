//! conv2d, conv_transpose2d, bilinear upsampling, the warp and the fused LIF op pinned to
//! values PyTorch computed (`tests/pytorch/make_pinned.py` wrote `tests/pytorch/pinned.json`):
//! forward outputs and the gradients of `sum(y * r)` for a random upstream `r`.
#![allow(clippy::unwrap_used)]

use lif_core::{Lif, Reset, Surrogate};
use serde_json::Value;
use stbp_autograd::{Conv2dSpec, ConvTransposeSpec, Tape, Tensor, Var};

fn tensor(v: &Value) -> Tensor {
    let shape: Vec<usize> = v["shape"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_u64().unwrap() as usize)
        .collect();
    let data = v["data"]
        .as_array()
        .unwrap()
        .iter()
        .map(|d| d.as_f64().unwrap() as f32)
        .collect();
    Tensor::new(&shape, data).unwrap()
}

fn close(name: &str, what: &str, got: &Tensor, want: &Tensor, tol: f32) {
    assert_eq!(got.shape(), want.shape(), "{name} {what}: shape");
    for (i, (a, b)) in got.data().iter().zip(want.data()).enumerate() {
        assert!(
            (a - b).abs() <= tol * (1.0 + b.abs()),
            "{name} {what}[{i}]: ours {a}, PyTorch {b}"
        );
    }
}

#[test]
fn key_ops_match_pytorch() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/pytorch/pinned.json"
    ))
    .unwrap();
    let doc: Value = serde_json::from_str(&text).unwrap();
    let cases = doc["cases"].as_array().unwrap();
    assert_eq!(cases.len(), 13);
    for case in cases {
        let name = case["name"].as_str().unwrap();
        let p = &case["params"];
        let u = |k: &str| p[k].as_u64().unwrap() as usize;
        let mut tape = Tape::new();
        let mut names = Vec::new();
        let mut vars: Vec<Var> = Vec::new();
        for (k, v) in case["inputs"].as_object().unwrap() {
            names.push(k.clone());
            vars.push(tape.leaf(tensor(v), true));
        }
        let var = |k: &str| vars[names.iter().position(|n| n == k).unwrap()];
        let y = if name.starts_with("conv2d") {
            let spec = Conv2dSpec {
                stride: u("stride"),
                pad: u("pad"),
            };
            tape.conv2d(var("x"), var("w"), spec).unwrap()
        } else if name.starts_with("conv_transpose2d") {
            let spec = ConvTransposeSpec {
                stride: u("stride"),
                pad: u("pad"),
                output_pad: u("output_pad"),
            };
            tape.conv_transpose2d(var("x"), var("w"), spec).unwrap()
        } else if name.starts_with("upsample_bilinear") {
            tape.upsample_bilinear(var("x"), u("factor")).unwrap()
        } else if name == "warp" {
            tape.warp(var("img"), var("flow")).unwrap()
        } else if name.starts_with("lif") {
            let f = |k: &str| p[k].as_f64().unwrap() as f32;
            let reset = match p["reset"].as_str().unwrap() {
                "paper" => Reset::Paper,
                "hard" => Reset::Hard,
                "ternary" => Reset::Ternary,
                _ => Reset::Soft,
            };
            let lif = Lif {
                v_th: f("v_th"),
                tau: f("tau"),
                reset,
                surrogate: Surrogate::Rectangle { width: f("width") },
                max_spikes: None,
            };
            tape.lif(var("x"), lif).unwrap()
        } else {
            panic!("unknown case {name}");
        };
        close(name, "forward", tape.value(y), &tensor(&case["y"]), 1e-4);
        let r = tape.leaf(tensor(&case["r"]), false);
        let yr = tape.mul(y, r).unwrap();
        let loss = tape.sum(yr);
        let grads = tape.backward(loss).unwrap();
        for (k, v) in case["grads"].as_object().unwrap() {
            close(
                name,
                &format!("d/d{k}"),
                grads.get(var(k)).unwrap(),
                &tensor(v),
                1e-4,
            );
        }
    }
}
