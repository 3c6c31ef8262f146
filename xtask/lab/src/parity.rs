//! `cargo xtask torch-parity`: our STBP trainer beside an independent PyTorch one
//! (`xtask/torch_parity.py`), which tells a bug in our training from a recipe that cannot
//! learn (issue 35).
//!
//! For each preset (`small`, the `[net]` of the paper's recipe, `configs/paper.toml`;
//! `wide`, the same at widths 16, 32, 64, 64; `shipped`, the recipe of
//! `configs/default.toml` with its activity regulariser on from the first step, whose fresh
//! start fires in few layers; `shipped-trained`, the same from the shipped weights
//! `weights/default`, every layer firing, with a fresh Adam; `blurred-trained`, the same
//! with the photometric terms on frames blurred with radii 2 and 4) it exports the initial weights
//! (`init.safetensors`), draws `--steps` training batches of the
//! preset's configuration from one training world (augmented views and its slicing: the
//! network inputs of each slice position and the two gray frames, `batches.safetensors`),
//! and takes one training step per batch with our trainer. The script trains the same weights on the
//! same batches with the same loss (photometric + smoothness + activity regulariser) and
//! torch's Adam. Then, per parameter, the relative L2 distance of the two step-0
//! gradients must be at most 1e-4, and each step's loss must agree within 2 %.
//! Without torch it is skipped with the reason printed.

use anyhow::{Context, Result, bail};
use flow_net::FlowNet;
use flow_net::data::{Batch, BatchItem, Sample, Sequence, batch};
use flow_net::datasets::{self, Manifest};
use flow_net::train::{TrainConfig, Trainer, random_view};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use safetensors::tensor::{Dtype, TensorView};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;
use std::time::Instant;

/// The training world the paper recipe's batches are drawn from (simulated when absent);
/// the shipped recipe's come from its first training world.
const WORLD: &str = "sim-indoor_flying-train";
/// Step 0: each parameter's gradient, relative L2 distance to torch's.
const GRAD_TOLERANCE: f64 = 1e-4;
/// Every step: relative distance of the two losses.
const LOSS_TOLERANCE: f64 = 0.02;
/// Every step from our weights: how much further from float64 our gradient may be than
/// PyTorch's float32 one.
const TEACHER_FACTOR: f64 = 10.0;

/// One training step as each side logs it.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct StepLog {
    total: f64,
    photometric: f64,
    smoothness: f64,
    /// L2 norm of each parameter's gradient, by name.
    grad_norms: BTreeMap<String, f64>,
    seconds: f64,
}

/// What the script writes: its steps, its step-0 gradients (flat, by name) and the
/// teacher-forced comparison.
#[derive(Debug, Deserialize)]
struct TorchRun {
    steps: Vec<StepLog>,
    grad0: BTreeMap<String, Vec<f32>>,
    #[serde(default)]
    teacher: Vec<TeacherStep>,
}

/// Step `step` recomputed by the script at our weights before it: each parameter's
/// relative L2 distance to PyTorch's float64 gradient, of ours and of PyTorch's float32.
#[derive(Debug, Deserialize)]
struct TeacherStep {
    step: usize,
    ours: BTreeMap<String, f64>,
    torch32: BTreeMap<String, f64>,
}

/// What the script needs beyond the weights and batches.
#[derive(Debug, Serialize)]
struct Setup<'a> {
    net: &'a flow_net::NetConfig,
    lr: f32,
    weight_decay: f32,
    lambda: f32,
    r: f32,
    eta: f32,
    photometric_mean: bool,
    /// Radii of the photometric terms on box-blurred frames (`TrainConfig::photometric_blurs`).
    photometric_blurs: &'a [usize],
    /// The regulariser's weight at the parity's steps (`TrainConfig::objective_at(0)`).
    activity: f32,
    activity_weighting: flow_net::train::ActivityWeighting,
    /// The rate below which the regulariser is zero (`TrainConfig::activity_target`).
    activity_target: f32,
    /// Each named layer's factor in the regulariser (`TrainConfig::activity_scales`).
    activity_scales: &'a std::collections::BTreeMap<String, f32>,
    /// How often the energy analysis counts each layer's spikes (`Topology::reads`), for
    /// `activity_weighting = "energy"`.
    activity_reads: std::collections::BTreeMap<String, f32>,
    steps: usize,
    threads: usize,
}

/// Runs both trainers for `steps` steps on each preset into `out/<preset>`; an error
/// names every check that failed.
pub fn run(root: &Path, steps: usize, out: &Path, python: &str, only: Option<&str>) -> Result<()> {
    if !has_torch(python) {
        println!(
            "torch-parity: skipped: `{python} -c 'import torch, numpy'` failed \
             (pip install torch numpy, or name a Python that has them in TORCH_PYTHON)"
        );
        return Ok(());
    }
    let m = Manifest::repository()?;
    let script = root.join("xtask/torch_parity.py");
    let mut failures = Vec::new();
    let presets = presets(root)?;
    if let Some(p) = only.filter(|p| !presets.iter().any(|s| s.name == *p)) {
        bail!(
            "torch-parity: no preset {p} (small, wide, shipped, shipped-trained, blurred-trained)"
        );
    }
    for p in presets {
        if only.is_some_and(|o| o != p.name) {
            continue;
        }
        let (seq, _) = datasets::sequence(&m, &p.world, &m.data_dir(None), p.config.data)?;
        let dir = out.join(p.name);
        failures.extend(preset(&p, &seq, steps, &dir, &script, python)?);
    }
    if failures.is_empty() {
        println!("torch-parity: passed");
        Ok(())
    } else {
        bail!("torch-parity failed:\n  {}", failures.join("\n  "))
    }
}

/// A parity run: its configuration, the world its batches come from and the checkpoint
/// its weights start from (`None`: the configuration's fresh initialisation).
struct Preset {
    name: &'static str,
    config: TrainConfig,
    world: String,
    init: Option<std::path::PathBuf>,
}

/// The presets, by name.
fn presets(root: &Path) -> Result<Vec<Preset>> {
    let small = crate::repro::paper_config(root)?;
    let mut wide = small.clone();
    wide.net.widths = [16, 32, 64, 64];
    let mut shipped = crate::repro::default_config(root)?;
    // The regulariser (on from epoch 50 in training) is part of what is checked.
    shipped.activity_from = 0;
    let world = shipped
        .train
        .first()
        .cloned()
        .context("configs/default.toml trains on no world")?;
    let preset = |name, config, world: &str, init| Preset {
        name,
        config,
        world: world.to_string(),
        init,
    };
    Ok(vec![
        preset("small", small, WORLD, None),
        preset("wide", wide, WORLD, None),
        preset("shipped", shipped.clone(), &world, None),
        preset(
            "shipped-trained",
            shipped.clone(),
            &world,
            Some(root.join("weights/default")),
        ),
        // The photometric terms on blurred frames (`photometric_blurs`) beside the sharp one.
        preset(
            "blurred-trained",
            TrainConfig {
                photometric_blurs: vec![2, 4],
                ..shipped
            },
            &world,
            Some(root.join("weights/default")),
        ),
    ])
}

fn has_torch(python: &str) -> bool {
    Command::new(python)
        .args(["-c", "import torch, numpy"])
        .output()
        .is_ok_and(|o| o.status.success())
}

/// One preset: export, train ours, run the script, compare; returns the failed checks.
fn preset(
    p: &Preset,
    seq: &Sequence,
    steps: usize,
    dir: &Path,
    script: &Path,
    python: &str,
) -> Result<Vec<String>> {
    let (name, cfg) = (p.name, &p.config);
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut trainer = Trainer::new(cfg.clone())?;
    if let Some(init) = &p.init {
        let from =
            Trainer::resume(init).with_context(|| format!("{name}: loading {}", init.display()))?;
        if !from.net.params.names().eq(trainer.net.params.names()) {
            bail!("{name}: {} holds other parameters", init.display());
        }
        trainer.net.params = from.net.params;
    }
    trainer.save(&dir.join("init"))?;
    let samples: Vec<&Sample> = seq
        .samples
        .iter()
        .filter(|s| !s.slices.is_empty())
        .collect();
    if samples.is_empty() {
        bail!("{}: no sample has events", seq.name);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let (mut exported, mut trajectory) = (Vec::new(), Vec::new());
    let (mut ours, mut grad0) = (Vec::with_capacity(steps), Vec::new());
    for k in 0..steps {
        let items: Vec<BatchItem<'_>> = (0..cfg.batch)
            .map(|_| {
                let s = samples[rng.random_range(0..samples.len())];
                BatchItem::new(seq, s, random_view(seq, cfg, &mut rng))
            })
            .collect();
        export_batch(&trainer.net, &items, k, &mut exported)?;
        export_params(&trainer.net, &format!("w{k}"), &mut trajectory);
        let start = Instant::now();
        let (loss, grads) = trainer
            .step_with_gradients(&items)?
            .context("a batch without slices")?;
        let seconds = start.elapsed().as_secs_f64();
        let grad_norms = trainer
            .net
            .params
            .names()
            .zip(&grads)
            .map(|(n, g)| {
                let norm = g.as_ref().map_or(0.0, |g| l2(g.data()));
                (n.to_string(), norm)
            })
            .collect();
        for (i, (n, g)) in trainer.net.params.names().zip(&grads).enumerate() {
            let values = g.as_ref().map_or_else(
                || vec![0.0; trainer.net.params.get(i).len()],
                |g| g.data().to_vec(),
            );
            trajectory.push(tensor_f32(format!("g{k}.{n}"), &[values.len()], &values));
        }
        if k == 0 {
            grad0 = grads;
        }
        ours.push(StepLog {
            total: loss.total,
            photometric: loss.photometric,
            smoothness: loss.smoothness,
            grad_norms,
            seconds,
        });
    }
    write_safetensors(&dir.join("batches.safetensors"), &exported)?;
    write_safetensors(&dir.join("trajectory.safetensors"), &trajectory)?;
    let loss_config = cfg.loss();
    let setup = Setup {
        net: &cfg.net,
        lr: cfg.lr,
        weight_decay: cfg.weight_decay,
        lambda: cfg.lambda,
        r: loss_config.r,
        eta: loss_config.eta,
        photometric_mean: cfg.photometric_mean,
        photometric_blurs: &cfg.photometric_blurs,
        activity: cfg.objective_at(0).activity,
        activity_weighting: cfg.activity_weighting,
        activity_target: cfg.activity_target,
        activity_scales: &cfg.activity_scales,
        activity_reads: activity_reads(&cfg.net),
        steps,
        threads: cfg.threads,
    };
    write_json(&dir.join("setup.json"), &setup)?;
    write_json(&dir.join("ours.json"), &ours)?;
    let status = Command::new(python)
        .arg(script)
        .arg(dir)
        .status()
        .with_context(|| format!("running {python} {}", script.display()))?;
    if !status.success() {
        bail!("{} {} failed ({status})", python, script.display());
    }
    let torch_path = dir.join("torch.json");
    let text = std::fs::read_to_string(&torch_path)
        .with_context(|| format!("reading {}", torch_path.display()))?;
    let torch: TorchRun =
        serde_json::from_str(&text).with_context(|| format!("parsing {}", torch_path.display()))?;
    let names: Vec<String> = trainer.net.params.names().map(String::from).collect();
    let report = compare(name, &names, &ours, &grad0, &torch)?;
    println!("{}", report.text);
    let md = dir.join("report.md");
    dvs_events::write_file(&md, |w| {
        std::io::Write::write_all(w, report.text.as_bytes())
    })?;
    Ok(report.failures)
}

/// `net`'s inputs for batch `k` (the network input of every slice position, as flat
/// indices and values of its non-zero entries with its shape `[steps, N, C, H, W]`, and
/// the frames `[N, 1, H, W]`), appended to `out` as named tensors.
fn export_batch(
    net: &FlowNet,
    items: &[BatchItem<'_>],
    k: usize,
    out: &mut Vec<(String, Dtype, Vec<usize>, Vec<u8>)>,
) -> Result<()> {
    let (h, w) = items.first().map_or((0, 0), |x| (x.view.h, x.view.w));
    let Batch {
        slots,
        first_frames: i0,
        second_frames: i1,
    } = batch(items);
    let n = items.len();
    for (j, slot) in slots.iter().enumerate() {
        let x = net.input(&slot.spikes, slot.steps, &slot.lengths, h, w)?;
        // The network's steps: the slot's, or `slice_steps` where the input is grouped.
        let (steps, c) = (x.shape()[0] / n.max(1), x.shape()[1]);
        let (index, value): (Vec<i32>, Vec<f32>) = x
            .data()
            .iter()
            .enumerate()
            .filter(|(_, v)| **v != 0.0)
            .map(|(i, v)| (i as i32, *v))
            .unzip();
        let shape = [steps, n, c, h, w].map(|d| d as i32);
        let key = |what: &str| format!("b{k}.s{j}.{what}");
        out.push(tensor_i32(key("index"), &index));
        out.push(tensor_f32(key("value"), &[value.len()], &value));
        out.push(tensor_i32(key("shape"), &shape));
    }
    out.push(tensor_i32(format!("b{k}.slots"), &[slots.len() as i32]));
    out.push(tensor_f32(format!("b{k}.i0"), &[n, 1, h, w], &i0));
    out.push(tensor_f32(format!("b{k}.i1"), &[n, 1, h, w], &i1));
    Ok(())
}

/// `net`'s parameters, flat, as `{prefix}.{name}`.
fn export_params(net: &FlowNet, prefix: &str, out: &mut Vec<(String, Dtype, Vec<usize>, Vec<u8>)>) {
    for (i, name) in net.params.names().enumerate() {
        let values = net.params.get(i).data();
        out.push(tensor_f32(
            format!("{prefix}.{name}"),
            &[values.len()],
            values,
        ));
    }
}

fn tensor_i32(name: String, v: &[i32]) -> (String, Dtype, Vec<usize>, Vec<u8>) {
    let bytes = v.iter().flat_map(|x| x.to_le_bytes()).collect();
    (name, Dtype::I32, vec![v.len()], bytes)
}

fn tensor_f32(name: String, shape: &[usize], v: &[f32]) -> (String, Dtype, Vec<usize>, Vec<u8>) {
    let bytes = v.iter().flat_map(|x| x.to_le_bytes()).collect();
    (name, Dtype::F32, shape.to_vec(), bytes)
}

fn write_safetensors(path: &Path, tensors: &[(String, Dtype, Vec<usize>, Vec<u8>)]) -> Result<()> {
    let views = tensors
        .iter()
        .map(|(n, d, s, b)| Ok((n.clone(), TensorView::new(*d, s.clone(), b)?)))
        .collect::<Result<Vec<_>>>()?;
    let bytes = safetensors::serialize(views, None)?;
    dvs_events::write_file(path, |w| std::io::Write::write_all(w, &bytes))?;
    Ok(())
}

fn write_json(path: &Path, v: &impl Serialize) -> Result<()> {
    let text = serde_json::to_string_pretty(v)?;
    dvs_events::write_file(path, |w| std::io::Write::write_all(w, text.as_bytes()))?;
    Ok(())
}

fn l2(v: &[f32]) -> f64 {
    v.iter().map(|x| f64::from(*x).powi(2)).sum::<f64>().sqrt()
}

/// `|a - b| / |b|` in L2 (`|a|` when `b` is 0).
fn relative(a: &[f32], b: &[f32]) -> f64 {
    let d: f64 = a
        .iter()
        .zip(b)
        .map(|(x, y)| (f64::from(*x) - f64::from(*y)).powi(2))
        .sum::<f64>()
        .sqrt();
    let r = l2(b);
    if r > 0.0 { d / r } else { d }
}

struct Report {
    text: String,
    failures: Vec<String>,
}

/// How often the energy analysis counts each spiking layer's spikes, by name.
fn activity_reads(net: &flow_net::NetConfig) -> std::collections::BTreeMap<String, f32> {
    let reads = flow_net::topology::Topology::of(net).spike_reads();
    flow_net::topology::LAYER_NAMES
        .iter()
        .zip(reads)
        .map(|(n, r)| (n.to_string(), r))
        .collect()
}

/// The side-by-side report of one preset and the checks it failed.
fn compare(
    preset: &str,
    names: &[String],
    ours: &[StepLog],
    grad0: &[Option<stbp_autograd::Tensor>],
    torch: &TorchRun,
) -> Result<Report> {
    use std::fmt::Write;
    if torch.steps.len() != ours.len() {
        bail!(
            "{preset}: the script took {} steps, ours {}",
            torch.steps.len(),
            ours.len()
        );
    }
    let mut failures = Vec::new();
    let mut t = String::new();
    writeln!(t, "## torch-parity: `{preset}`\n")?;
    writeln!(
        t,
        "Step 0, each parameter's gradient (L2 norm; relative L2 distance):\n"
    )?;
    writeln!(t, "| parameter | ours | PyTorch | distance |")?;
    writeln!(t, "|---|---|---|---|")?;
    for (name, g) in names.iter().zip(grad0) {
        let ours_g: &[f32] = g.as_ref().map_or(&[], |g| g.data());
        let theirs = torch
            .grad0
            .get(name)
            .with_context(|| format!("{preset}: the script has no gradient for {name}"))?;
        let zeros = vec![0f32; theirs.len()];
        let ours_g = if ours_g.is_empty() {
            &zeros[..]
        } else {
            ours_g
        };
        if ours_g.len() != theirs.len() {
            bail!(
                "{preset}: {name} has {} and {} values",
                ours_g.len(),
                theirs.len()
            );
        }
        let d = relative(ours_g, theirs);
        writeln!(
            t,
            "| {name} | {:.4e} | {:.4e} | {d:.1e} |",
            l2(ours_g),
            l2(theirs)
        )?;
        if d.is_nan() || d > GRAD_TOLERANCE {
            failures.push(format!(
                "{preset}: step-0 gradient of {name} differs by {d:.1e} (at most {GRAD_TOLERANCE:.0e})"
            ));
        }
    }
    writeln!(
        t,
        "\nLoss per step (total = photometric + λ smoothness + activity):\n"
    )?;
    writeln!(t, "| step | ours | PyTorch | relative |")?;
    writeln!(t, "|---|---|---|---|")?;
    let mut worst = (0usize, 0f64);
    for (k, (a, b)) in ours.iter().zip(&torch.steps).enumerate() {
        let d = (a.total - b.total).abs() / b.total.abs().max(1e-12);
        if d > worst.1 || d.is_nan() {
            worst = (k, d);
        }
        let last = ours.len() - 1;
        if k < 3 || k % 10 == 9 || k == last {
            writeln!(t, "| {k} | {:.5} | {:.5} | {d:.1e} |", a.total, b.total)?;
        }
    }
    writeln!(
        t,
        "\nLargest loss difference: {:.2e} at step {}.",
        worst.1, worst.0
    )?;
    if worst.1.is_nan() || worst.1 > LOSS_TOLERANCE {
        failures.push(format!(
            "{preset}: the losses differ by {:.1e} at step {} (at most {LOSS_TOLERANCE})",
            worst.1, worst.0
        ));
    }
    if let (Some(a), Some(b)) = (ours.last(), torch.steps.last()) {
        writeln!(t, "\nLast step's gradient norms, ours / PyTorch:\n")?;
        for name in names {
            let (x, y) = (a.grad_norms.get(name), b.grad_norms.get(name));
            writeln!(
                t,
                "- {name}: {:.3e} / {:.3e}",
                x.copied().unwrap_or(f64::NAN),
                y.copied().unwrap_or(f64::NAN)
            )?;
        }
    }
    failures.extend(teacher_section(preset, &torch.teacher, &mut t)?);
    let median = |v: &[StepLog]| {
        let mut s: Vec<f64> = v.iter().map(|l| l.seconds).collect();
        s.sort_by(f64::total_cmp);
        s.get(s.len() / 2).copied().unwrap_or(f64::NAN)
    };
    let (a, b) = (median(ours), median(&torch.steps));
    writeln!(
        t,
        "\nMedian step: ours {a:.3} s, PyTorch {b:.3} s ({:.2}x PyTorch's time).",
        a / b
    )?;
    Ok(Report { text: t, failures })
}

/// The teacher-forced table: at every step the script recomputed (every fifth), from our
/// weights, the largest distance of a
/// parameter's gradient to PyTorch's float64 one, ours against PyTorch's float32. Fails a
/// step where ours is further than `TEACHER_FACTOR` times float32's and than
/// `GRAD_TOLERANCE`: a path our gradient gets wrong that the first batch does not reach.
fn teacher_section(preset: &str, teacher: &[TeacherStep], t: &mut String) -> Result<Vec<String>> {
    use std::fmt::Write;
    if teacher.is_empty() {
        return Ok(Vec::new());
    }
    let worst = |m: &BTreeMap<String, f64>| m.values().copied().fold(0.0, f64::max);
    writeln!(
        t,
        "\nEvery fifth step from our weights before it (teacher-forced): the largest \
         relative L2 distance of a parameter's gradient to PyTorch's float64 gradient:\n"
    )?;
    writeln!(t, "| step | ours | PyTorch float32 |")?;
    writeln!(t, "|---|---|---|")?;
    let mut failures = Vec::new();
    let (mut ours_all, mut torch_all) = (Vec::new(), Vec::new());
    for step in teacher {
        let (k, a, b) = (step.step, worst(&step.ours), worst(&step.torch32));
        ours_all.push(a);
        torch_all.push(b);
        writeln!(t, "| {k} | {a:.1e} | {b:.1e} |")?;
        if a.is_nan() || a > GRAD_TOLERANCE.max(TEACHER_FACTOR * b) {
            failures.push(format!(
                "{preset}: at step {k} from our weights our gradient is {a:.1e} from float64's, \
                 PyTorch's float32 {b:.1e}"
            ));
        }
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let max = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
    writeln!(
        t,
        "\nLargest over the steps: ours {:.1e}, PyTorch float32 {:.1e}; median: {:.1e}, {:.1e}.",
        max(&ours_all),
        max(&torch_all),
        median(ours_all),
        median(torch_all)
    )?;
    Ok(failures)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn step(total: f64) -> StepLog {
        StepLog {
            total,
            photometric: total,
            smoothness: 0.0,
            grad_norms: BTreeMap::new(),
            seconds: 1.0,
        }
    }

    #[test]
    fn compare_fails_a_gradient_or_a_loss_beyond_its_tolerance() {
        let names = vec!["enc0.weight".to_string()];
        let g = vec![1.0f32, -2.0, 3.0];
        let ours_g = vec![Some(stbp_autograd::Tensor::new(&[3], g.clone()).unwrap())];
        let ours = vec![step(1.0), step(0.5)];
        let run = |grad: Vec<f32>, last: f64| TorchRun {
            steps: vec![step(1.0), step(last)],
            grad0: BTreeMap::from([("enc0.weight".to_string(), grad)]),
            teacher: Vec::new(),
        };
        let same = compare("p", &names, &ours, &ours_g, &run(g.clone(), 0.5)).unwrap();
        assert!(same.failures.is_empty(), "{:?}", same.failures);
        let off = vec![1.0f32, -2.0, 3.001];
        let r = compare("p", &names, &ours, &ours_g, &run(off, 0.5)).unwrap();
        assert_eq!(r.failures.len(), 1, "{:?}", r.failures);
        assert!(r.failures[0].contains("enc0.weight"));
        let r = compare("p", &names, &ours, &ours_g, &run(g, 0.52)).unwrap();
        assert_eq!(r.failures.len(), 1, "{:?}", r.failures);
        assert!(r.failures[0].contains("step 1"), "{:?}", r.failures);
    }
}
