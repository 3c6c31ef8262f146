//! conv2d and conv_transpose2d forward and forward+backward in GFLOP/s (2 FLOP per
//! multiply-accumulate) on the SNN's layer shapes at 256 x 256, batch 8 (T folded into N),
//! with 1 and 2 threads, next to PyTorch on the same shapes measured in the same run by
//! `benches/torch_reference.py` (Python from `$TORCH_PYTHON`, default `python3`; skipped
//! with a printed reason when torch is missing). The machine's f32 peak on 2 AVX-512
//! cores is about 330 GFLOP/s. Then the fused LIF op in neuron-steps per second.
//!
//! `cargo bench -p stbp-autograd --bench autograd`

use lif_core::Lif;
use stbp_autograd::{Conv2dSpec, ConvTransposeSpec, Tape, Tensor};
use std::time::Instant;

fn median(runs: usize, mut f: impl FnMut()) -> f64 {
    f();
    let mut v: Vec<f64> = (0..runs)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .collect();
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// One layer: transposed or not, input channels, output channels, input size, kernel,
/// stride, padding, output padding.
#[derive(Clone, Copy)]
struct Layer {
    name: &'static str,
    transposed: bool,
    c: usize,
    co: usize,
    hw: usize,
    k: usize,
    stride: usize,
    pad: usize,
    output_pad: usize,
}

impl Layer {
    fn out_hw(&self) -> usize {
        if self.transposed {
            (self.hw - 1) * self.stride + self.k + self.output_pad - 2 * self.pad
        } else {
            (self.hw + 2 * self.pad - self.k) / self.stride + 1
        }
    }
    /// Forward FLOP for batch `n`: 2 per multiply-accumulate of the direct form.
    fn flop(&self, n: usize) -> f64 {
        let pixels = if self.transposed {
            self.hw * self.hw
        } else {
            self.out_hw() * self.out_hw()
        };
        2.0 * (n * self.c * self.co * self.k * self.k * pixels) as f64
    }
}

/// (forward, forward+backward) median seconds of our op.
fn ours(l: &Layer, n: usize, threads: usize) -> (f64, f64) {
    let x = Tensor::full(&[n, l.c, l.hw, l.hw], 0.5);
    let w = if l.transposed {
        Tensor::full(&[l.c, l.co, l.k, l.k], 0.01)
    } else {
        Tensor::full(&[l.co, l.c, l.k, l.k], 0.01)
    };
    let run = |t: &mut Tape, xv, wv| {
        if l.transposed {
            let spec = ConvTransposeSpec {
                stride: l.stride,
                pad: l.pad,
                output_pad: l.output_pad,
            };
            t.conv_transpose2d(xv, wv, spec)
        } else {
            t.conv2d(
                xv,
                wv,
                Conv2dSpec {
                    stride: l.stride,
                    pad: l.pad,
                },
            )
        }
    };
    let fwd = median(3, || {
        let mut t = Tape::no_grad().with_threads(threads);
        let (xv, wv) = (t.leaf(x.clone(), false), t.leaf(w.clone(), false));
        let _ = run(&mut t, xv, wv);
    });
    let both = median(3, || {
        let mut t = Tape::new().with_threads(threads);
        let (xv, wv) = (t.leaf(x.clone(), true), t.leaf(w.clone(), true));
        if let Ok(y) = run(&mut t, xv, wv) {
            let l = t.sum(y);
            let _ = t.backward(l);
        }
    });
    (fwd, both)
}

/// PyTorch's (forward, forward+backward) per layer, or why there are none.
fn torch(layers: &[Layer], n: usize, threads: usize) -> Result<Vec<(f64, f64)>, String> {
    let python = std::env::var("TORCH_PYTHON").unwrap_or_else(|_| "python3".into());
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/benches/torch_reference.py");
    let spec: Vec<serde_json::Value> = layers
        .iter()
        .map(|l| {
            serde_json::json!({"kind": if l.transposed {"convT"} else {"conv"}, "n": n, "c": l.c,
                "co": l.co, "hw": l.hw, "k": l.k, "stride": l.stride, "pad": l.pad,
                "output_pad": l.output_pad})
        })
        .collect();
    let arg = serde_json::json!({"threads": threads, "layers": spec}).to_string();
    let out = std::process::Command::new(&python)
        .arg(script)
        .arg(arg)
        .output()
        .map_err(|e| format!("{python}: {e}"))?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        return Err(format!(
            "{python} {script} failed: {}",
            err.lines().last().unwrap_or("")
        ));
    }
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|line| {
            let v: serde_json::Value = serde_json::from_str(line).map_err(|e| e.to_string())?;
            Ok((
                v["forward"].as_f64().unwrap_or(f64::NAN),
                v["both"].as_f64().unwrap_or(f64::NAN),
            ))
        })
        .collect()
}

fn main() {
    let n = 8;
    let conv = |name, c, co, stride, hw| Layer {
        name,
        transposed: false,
        c,
        co,
        hw,
        k: 3,
        stride,
        pad: 1,
        output_pad: 0,
    };
    let deconv = |name, c, co, hw| Layer {
        name,
        transposed: true,
        c,
        co,
        hw,
        k: 4,
        stride: 2,
        pad: 1,
        output_pad: 0,
    };
    let layers = [
        conv("conv 2->32, s1, 256", 2, 32, 1, 256),
        conv("conv 32->64, s2, 256->128", 32, 64, 2, 256),
        conv("conv 64->128, s2, 128->64", 64, 128, 2, 128),
        conv("conv 128->256, s2, 64->32", 128, 256, 2, 64),
        deconv("convT 256->128, 32->64", 256, 128, 32),
        deconv("convT 128->64, 64->128", 128, 64, 64),
        deconv("convT 64->32, 128->256", 64, 32, 128),
    ];
    println!(
        "batch {n}; GFLOP/s forward / forward+backward (3x the forward FLOP); ratio = ours / PyTorch"
    );
    for threads in [1usize, 2] {
        let reference = torch(&layers, n, threads);
        if let Err(why) = &reference {
            println!("PyTorch reference skipped: {why} (set TORCH_PYTHON to a Python with torch)");
        }
        for (i, l) in layers.iter().enumerate() {
            let (f, b) = ours(l, n, threads);
            let flop = l.flop(n);
            let mut line = format!(
                "{:<28} {threads} thread(s): ours {:>6.1} / {:>6.1}",
                l.name,
                flop / f / 1e9,
                3.0 * flop / b / 1e9
            );
            if let Ok(r) = &reference
                && let Some(&(tf, tb)) = r.get(i)
            {
                line += &format!(
                    "   PyTorch {:>6.1} / {:>6.1}   ratio {:.2} / {:.2}",
                    flop / tf / 1e9,
                    3.0 * flop / tb / 1e9,
                    tf / f,
                    tb / b
                );
            }
            println!("{line}");
        }
    }
    let (steps, neurons) = (10usize, 32 * 128 * 128);
    let x = Tensor::new(
        &[steps, neurons],
        (0..steps * neurons)
            .map(|i| ((i * 7919) % 1000) as f32 / 1000.0)
            .collect(),
    )
    .expect("tensor");
    // The paper's neurons, and signed ones (τ = 1, as converted networks run them),
    // whose forward pass also keeps each neuron's net count.
    let signed = Lif {
        reset: lif_core::Reset::Signed,
        tau: 1.0,
        ..Lif::default()
    };
    for (name, lif) in [("paper", Lif::default()), ("signed", signed)] {
        for threads in [1usize, 2] {
            let fwd = median(5, || {
                let mut t = Tape::no_grad().with_threads(threads);
                let xv = t.leaf(x.clone(), false);
                let _ = t.lif(xv, lif);
            });
            let both = median(5, || {
                let mut t = Tape::new().with_threads(threads);
                let xv = t.leaf(x.clone(), true);
                if let Ok(o) = t.lif(xv, lif) {
                    let l = t.sum(o);
                    let _ = t.backward(l);
                }
            });
            let ns = (steps * neurons) as f64;
            println!(
                "fused LIF ({name}), T={steps}, {neurons} neurons, {threads} thread(s): forward {:.0} M neuron-steps/s, forward+backward {:.0} M neuron-steps/s",
                ns / fwd / 1e6,
                ns / both / 1e6
            );
        }
    }
}
