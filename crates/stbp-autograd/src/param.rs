//! Named parameters, their initialisers, Adam, and checkpoints.
//!
//! - Initialisers: Kaiming normal (`std = sqrt(2 / fan_in)`) and Spike-FlowNet's
//!   `N(0, sqrt(3 / fan_in))`, seeded.
//! - [`Adam`] (Kingma & Ba) with optional L2 weight decay added to the gradient, and
//!   [`Adam::set_lr`] as the hook for a learning-rate schedule.
//! - Checkpoints: weights as safetensors (`<stem>.safetensors`, loadable by PyTorch),
//!   the optimizer moments as `<stem>.optim.safetensors`, and a TOML (`<stem>.toml`) with
//!   the caller's configuration and the optimizer's scalars; each written atomically, so
//!   training resumes bit for bit.

use crate::error::{Error, Result};
use crate::tape::{Grads, Tape, Var};
use crate::tensor::Tensor;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use safetensors::tensor::{Dtype, TensorView};
use std::path::{Path, PathBuf};

/// How to draw initial weights of shape `[C_out, C_in, K, K]` (fan-in `C_in K K`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Init {
    Zeros,
    /// `N(0, sqrt(2 / fan_in))`.
    Kaiming,
    /// Spike-FlowNet's `N(0, sqrt(3 / fan_in))`.
    SpikeFlowNet,
}

/// Parameters by name, in insertion order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Params {
    names: Vec<String>,
    values: Vec<Tensor>,
}

impl Params {
    pub fn new() -> Self {
        Params::default()
    }
    /// Adds a parameter drawn from `init` with `seed`; returns its index.
    pub fn add(&mut self, name: &str, shape: &[usize], init: Init, seed: u64) -> usize {
        let fan_in: usize = shape.iter().skip(1).product::<usize>().max(1);
        let std = match init {
            Init::Zeros => 0.0,
            Init::Kaiming => (2.0 / fan_in as f64).sqrt(),
            Init::SpikeFlowNet => (3.0 / fan_in as f64).sqrt(),
        };
        let n: usize = shape.iter().product();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let data = match Normal::new(0.0, std.max(1e-30)) {
            Ok(d) if std > 0.0 => (0..n).map(|_| d.sample(&mut rng) as f32).collect(),
            _ => vec![0.0; n],
        };
        self.insert(name, Tensor::zeros(shape).with_data(data))
    }
    /// Adds a given tensor; returns its index.
    pub fn insert(&mut self, name: &str, t: Tensor) -> usize {
        self.names.push(name.to_string());
        self.values.push(t);
        self.values.len() - 1
    }
    pub fn len(&self) -> usize {
        self.values.len()
    }
    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }
    pub fn name(&self, i: usize) -> &str {
        &self.names[i]
    }
    /// The names, in order.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.names.iter().map(String::as_str)
    }
    pub fn get(&self, i: usize) -> &Tensor {
        &self.values[i]
    }
    /// The index of parameter `name`, checked to have `shape` (as candle's `VarBuilder`
    /// looks weights up): an error names the parameter and both shapes, or the known
    /// names when it is absent.
    pub fn lookup(&self, name: &str, shape: &[usize]) -> Result<usize> {
        let Some(i) = self.names.iter().position(|n| n == name) else {
            return Err(Error::UnknownParam {
                name: name.to_string(),
                known: self.names.join(", "),
            });
        };
        if self.values[i].shape() != shape {
            return Err(Error::ShapeMismatch {
                op: "parameter lookup",
                expected: format!("`{name}` of shape {shape:?}"),
                got: self.values[i].shape().to_vec(),
            });
        }
        Ok(i)
    }
    /// The `i`-th parameter's values, to rescale or overwrite in place (its shape stays).
    pub fn data_mut(&mut self, i: usize) -> &mut [f32] {
        self.values[i].data_mut()
    }
    /// Moves every value toward `other`'s (same names and shapes): `decay * self +
    /// (1 - decay) * other`, one step of an exponential moving average.
    pub fn average_toward(&mut self, other: &Params, decay: f32) -> Result<()> {
        if self.names != other.names {
            return Err(Error::Domain {
                op: "average_toward",
                reason: format!("parameters {:?} against {:?}", self.names, other.names),
            });
        }
        for (a, b) in self.values.iter_mut().zip(&other.values) {
            if a.shape() != b.shape() {
                return Err(Error::ShapeMismatch {
                    op: "average_toward",
                    expected: format!("{:?}", a.shape()),
                    got: b.shape().to_vec(),
                });
            }
            for (x, &y) in a.data_mut().iter_mut().zip(b.data()) {
                *x = decay * *x + (1.0 - decay) * y;
            }
        }
        Ok(())
    }

    /// Puts every parameter on `tape` as a leaf that requires a gradient.
    pub fn bind(&self, tape: &mut Tape) -> Vec<Var> {
        self.values
            .iter()
            .map(|t| tape.leaf(t.clone(), true))
            .collect()
    }
    /// Number of scalars.
    pub fn count(&self) -> usize {
        self.values.iter().map(Tensor::len).sum()
    }
}

impl Tensor {
    fn with_data(mut self, data: Vec<f32>) -> Tensor {
        self.data_mut().copy_from_slice(&data);
        self
    }
}

/// Adam with optional weight decay.
#[derive(Debug, Clone, PartialEq)]
pub struct Adam {
    pub lr: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
    pub weight_decay: f32,
    pub step: u64,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
}

impl Adam {
    /// The SNN paper's setting: lr 1e-3, betas (0.9, 0.999), no weight decay.
    pub fn new(params: &Params, lr: f32) -> Self {
        let z = |p: &Params| p.values.iter().map(|t| Tensor::zeros(t.shape())).collect();
        Adam {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 0.0,
            step: 0,
            m: z(params),
            v: z(params),
        }
    }
    /// The schedule hook: set the learning rate before a step.
    pub fn set_lr(&mut self, lr: f32) {
        self.lr = lr;
    }
    /// One update of every parameter from its gradient (parameters bound as `vars`;
    /// a parameter without a gradient is left as it is).
    pub fn update(&mut self, params: &mut Params, vars: &[Var], grads: &Grads) -> Result<()> {
        self.check_count(params, vars.len())?;
        self.update_by(params, |i| grads.get(vars[i]))
    }

    /// [`Adam::update`] from gradients in the order of `params` (`None`: left as it is),
    /// as data-parallel training combines them.
    pub fn update_from(&mut self, params: &mut Params, gradients: &[Option<Tensor>]) -> Result<()> {
        self.check_count(params, gradients.len())?;
        self.update_by(params, |i| gradients[i].as_ref())
    }

    fn check_count(&self, params: &Params, given: usize) -> Result<()> {
        if given != params.len() || self.m.len() != params.len() {
            return Err(Error::ShapeMismatch {
                op: "adam",
                expected: format!("{} parameters", params.len()),
                got: vec![given],
            });
        }
        Ok(())
    }

    fn update_by<'g>(
        &mut self,
        params: &mut Params,
        grad: impl Fn(usize) -> Option<&'g Tensor>,
    ) -> Result<()> {
        self.step += 1;
        let t = self.step as i32;
        let (bc1, bc2) = (1.0 - self.beta1.powi(t), 1.0 - self.beta2.powi(t));
        for i in 0..params.len() {
            let Some(g) = grad(i) else { continue };
            if g.shape() != params.values[i].shape() {
                return Err(Error::ShapeMismatch {
                    op: "adam",
                    expected: format!("{:?}", params.values[i].shape()),
                    got: g.shape().to_vec(),
                });
            }
            let p = params.values[i].data_mut();
            let (m, s) = (self.m[i].data_mut(), self.v[i].data_mut());
            for k in 0..p.len() {
                let gk = g.data()[k] + self.weight_decay * p[k];
                m[k] = self.beta1 * m[k] + (1.0 - self.beta1) * gk;
                s[k] = self.beta2 * s[k] + (1.0 - self.beta2) * gk * gk;
                p[k] -= self.lr * (m[k] / bc1) / ((s[k] / bc2).sqrt() + self.eps);
            }
        }
        Ok(())
    }
}

fn ck(path: &Path, reason: impl std::fmt::Display) -> Error {
    Error::Checkpoint {
        path: path.to_path_buf(),
        reason: reason.to_string(),
    }
}

fn atomic_write(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension(format!("tmp-{}", std::process::id()));
    std::fs::write(&tmp, bytes)
        .and_then(|_| std::fs::rename(&tmp, path))
        .map_err(|e| {
            let _ = std::fs::remove_file(&tmp);
            ck(path, e)
        })
}

fn to_safetensors(names: &[String], ts: &[Tensor]) -> std::result::Result<Vec<u8>, String> {
    let bytes: Vec<Vec<u8>> = ts
        .iter()
        .map(|t| t.data().iter().flat_map(|v| v.to_le_bytes()).collect())
        .collect();
    let views: Vec<(String, TensorView<'_>)> = names
        .iter()
        .zip(ts)
        .zip(&bytes)
        .map(|((n, t), b)| {
            TensorView::new(Dtype::F32, t.shape().to_vec(), b)
                .map(|v| (n.clone(), v))
                .map_err(|e| e.to_string())
        })
        .collect::<std::result::Result<_, _>>()?;
    safetensors::serialize(views, None).map_err(|e| e.to_string())
}

fn from_safetensors(path: &Path) -> Result<(Vec<String>, Vec<Tensor>)> {
    let bytes = std::fs::read(path).map_err(|e| ck(path, e))?;
    let st = safetensors::SafeTensors::deserialize(&bytes).map_err(|e| ck(path, e))?;
    let mut out: Vec<(String, Tensor)> = Vec::new();
    for (name, view) in st.tensors() {
        if view.dtype() != Dtype::F32 {
            return Err(ck(
                path,
                format!("tensor {name} is {:?}, expected F32", view.dtype()),
            ));
        }
        let data: Vec<f32> = view
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        // A NaN or infinite weight is a corrupt checkpoint: the dense engine would give NaN
        // flow and the event-driven one zeros, both silently.
        if let Some(i) = data.iter().position(|v| !v.is_finite()) {
            return Err(ck(
                path,
                format!("tensor {name}, element {i}: {} is not finite", data[i]),
            ));
        }
        out.push((
            name.clone(),
            Tensor::new(view.shape(), data).map_err(|e| ck(path, e))?,
        ));
    }
    Ok(out.into_iter().unzip())
}

/// Writes `params` alone as one safetensors file, atomically.
pub fn save_params(path: &Path, params: &Params) -> Result<()> {
    atomic_write(
        path,
        &to_safetensors(&params.names, &params.values).map_err(|e| ck(path, e))?,
    )
}

/// Reads a file [`save_params`] wrote, in the order of `like`'s names and with its shapes.
pub fn load_params(path: &Path, like: &Params) -> Result<Params> {
    let (names, ts) = from_safetensors(path)?;
    let mut out = Params::new();
    for (n, want) in like.names.iter().zip(&like.values) {
        let i = names
            .iter()
            .position(|x| x == n)
            .ok_or_else(|| ck(path, format!("missing tensor {n}")))?;
        if ts[i].shape() != want.shape() {
            return Err(ck(
                path,
                format!(
                    "tensor {n} is {:?}, expected {:?}",
                    ts[i].shape(),
                    want.shape()
                ),
            ));
        }
        out.insert(n, ts[i].clone());
    }
    Ok(out)
}

/// The three files of checkpoint `stem`.
pub fn checkpoint_paths(stem: &Path) -> [PathBuf; 3] {
    let s = stem.to_string_lossy();
    [
        format!("{s}.safetensors").into(),
        format!("{s}.optim.safetensors").into(),
        format!("{s}.toml").into(),
    ]
}

/// Writes parameters, optimizer state and `config` (a TOML table the caller owns).
pub fn save_checkpoint(
    stem: &Path,
    params: &Params,
    adam: &Adam,
    config: &toml::Table,
) -> Result<()> {
    let [w, o, t] = checkpoint_paths(stem);
    atomic_write(
        &w,
        &to_safetensors(&params.names, &params.values).map_err(|e| ck(&w, e))?,
    )?;
    let mut names = Vec::new();
    let mut ts = Vec::new();
    for (i, n) in params.names.iter().enumerate() {
        names.push(format!("{n}.m"));
        ts.push(adam.m[i].clone());
        names.push(format!("{n}.v"));
        ts.push(adam.v[i].clone());
    }
    atomic_write(&o, &to_safetensors(&names, &ts).map_err(|e| ck(&o, e))?)?;
    let mut doc = toml::Table::new();
    doc.insert("config".into(), toml::Value::Table(config.clone()));
    let mut opt = toml::Table::new();
    opt.insert(
        "order".into(),
        toml::Value::Array(
            params
                .names
                .iter()
                .map(|n| toml::Value::String(n.clone()))
                .collect(),
        ),
    );
    for (k, v) in [
        ("lr", adam.lr),
        ("beta1", adam.beta1),
        ("beta2", adam.beta2),
        ("eps", adam.eps),
        ("weight_decay", adam.weight_decay),
    ] {
        // f32 bits, so the resumed optimizer is bit-identical.
        opt.insert(
            format!("{k}_bits"),
            toml::Value::Integer(v.to_bits() as i64),
        );
    }
    opt.insert("step".into(), toml::Value::Integer(adam.step as i64));
    doc.insert("optimizer".into(), toml::Value::Table(opt));
    atomic_write(&t, toml::to_string(&doc).map_err(|e| ck(&t, e))?.as_bytes())
}

/// Reads a checkpoint: parameters in their saved order, the optimizer, and the config.
pub fn load_checkpoint(stem: &Path) -> Result<(Params, Adam, toml::Table)> {
    let [w, o, t] = checkpoint_paths(stem);
    let text = std::fs::read_to_string(&t).map_err(|e| ck(&t, e))?;
    let doc: toml::Table = toml::from_str(&text).map_err(|e| ck(&t, e))?;
    let opt = doc
        .get("optimizer")
        .and_then(|v| v.as_table())
        .ok_or_else(|| ck(&t, "no [optimizer] table"))?;
    let order: Vec<String> = opt
        .get("order")
        .and_then(|v| v.as_array())
        .ok_or_else(|| ck(&t, "no optimizer.order"))?
        .iter()
        .filter_map(|v| v.as_str().map(String::from))
        .collect();
    let (wn, wt) = from_safetensors(&w)?;
    let (on, ot) = from_safetensors(&o)?;
    let find = |names: &[String], ts: &[Tensor], n: &str, p: &Path| -> Result<Tensor> {
        names
            .iter()
            .position(|x| x == n)
            .map(|i| ts[i].clone())
            .ok_or_else(|| ck(p, format!("missing tensor {n}")))
    };
    let mut params = Params::new();
    let (mut m, mut v) = (Vec::new(), Vec::new());
    for n in &order {
        params.insert(n, find(&wn, &wt, n, &w)?);
        m.push(find(&on, &ot, &format!("{n}.m"), &o)?);
        v.push(find(&on, &ot, &format!("{n}.v"), &o)?);
    }
    let f = |k: &str| -> Result<f32> {
        opt.get(&format!("{k}_bits"))
            .and_then(|v| v.as_integer())
            .map(|b| f32::from_bits(b as u32))
            .ok_or_else(|| ck(&t, format!("no optimizer.{k}_bits")))
    };
    let adam = Adam {
        lr: f("lr")?,
        beta1: f("beta1")?,
        beta2: f("beta2")?,
        eps: f("eps")?,
        weight_decay: f("weight_decay")?,
        step: opt
            .get("step")
            .and_then(|v| v.as_integer())
            .ok_or_else(|| ck(&t, "no optimizer.step"))? as u64,
        m,
        v,
    };
    let config = doc
        .get("config")
        .and_then(|v| v.as_table())
        .cloned()
        .unwrap_or_default();
    Ok((params, adam, config))
}
