//! Elementwise add, sub, mul, scale, ReLU and the spike-count quantiser (same shapes; no
//! broadcasting).

use super::Op;
use crate::error::{Error, Result};
use crate::tape::{Tape, Var};
use crate::tensor::Tensor;

fn zip(a: &Tensor, b: &Tensor, op: &'static str, f: impl Fn(f32, f32) -> f32) -> Result<Tensor> {
    if a.shape() != b.shape() {
        return Err(Error::ShapeMismatch {
            op,
            expected: format!("{:?}", a.shape()),
            got: b.shape().to_vec(),
        });
    }
    Tensor::new(
        a.shape(),
        a.data()
            .iter()
            .zip(b.data())
            .map(|(x, y)| f(*x, *y))
            .collect(),
    )
}

fn map(a: &Tensor, f: impl Fn(f32) -> f32) -> Tensor {
    let mut t = a.clone();
    t.data_mut().iter_mut().for_each(|v| *v = f(*v));
    t
}

impl Tape {
    pub fn add(&mut self, a: Var, b: Var) -> Result<Var> {
        let v = zip(self.value(a), self.value(b), "add", |x, y| x + y)?;
        Ok(self.push(v, Op::Add, vec![a.0, b.0]))
    }
    pub fn sub(&mut self, a: Var, b: Var) -> Result<Var> {
        let v = zip(self.value(a), self.value(b), "sub", |x, y| x - y)?;
        Ok(self.push(v, Op::Sub, vec![a.0, b.0]))
    }
    pub fn mul(&mut self, a: Var, b: Var) -> Result<Var> {
        let v = zip(self.value(a), self.value(b), "mul", |x, y| x * y)?;
        Ok(self.push(v, Op::Mul, vec![a.0, b.0]))
    }
    pub fn scale(&mut self, a: Var, s: f32) -> Var {
        let v = map(self.value(a), |x| x * s);
        self.push(v, Op::Scale(s), vec![a.0])
    }
    /// `a + c` elementwise.
    pub fn add_scalar(&mut self, a: Var, c: f32) -> Var {
        let v = map(self.value(a), |x| x + c);
        self.push(v, Op::AddScalar, vec![a.0])
    }
    /// `a^r` elementwise, for positive `a` (the Charbonnier penalty `(x² + η²)^r`).
    pub fn powf(&mut self, a: Var, r: f32) -> Result<Var> {
        if let Some(bad) = self.value(a).data().iter().find(|v| **v <= 0.0) {
            return Err(Error::Domain {
                op: "powf",
                reason: format!("needs positive values, got {bad}"),
            });
        }
        let v = map(self.value(a), |x| x.powf(r));
        Ok(self.push(v, Op::Powf(r), vec![a.0]))
    }
    /// `|a|` elementwise (subgradient 0 at 0).
    pub fn abs(&mut self, a: Var) -> Var {
        let v = map(self.value(a), f32::abs);
        self.push(v, Op::Abs, vec![a.0])
    }
    pub fn tanh(&mut self, a: Var) -> Var {
        let v = map(self.value(a), f32::tanh);
        self.push(v, Op::Tanh, vec![a.0])
    }
    /// `max(x, slope x)` for `0 <= slope < 1`.
    pub fn leaky_relu(&mut self, a: Var, slope: f32) -> Var {
        let v = map(self.value(a), |x| if x > 0.0 { x } else { slope * x });
        self.push(v, Op::LeakyRelu(slope), vec![a.0])
    }
    pub fn relu(&mut self, a: Var) -> Var {
        let v = map(self.value(a), |x| x.max(0.0));
        self.push(v, Op::Relu, vec![a.0])
    }
    /// `min(floor(max(a, 0) / v_th), max)`: the spikes an integrate-and-fire neuron with
    /// threshold `v_th` (no leak, reset by subtraction) fires for a total input `a` that
    /// arrives before it can fall, at most `max` of them (`f32::INFINITY`: no cap; a
    /// neuron that fires at most once per step fires at most as many spikes as it has
    /// steps). Backward straight through: the gradient of `max(a, 0) / v_th` below the
    /// cap, 0 at and above it (the staircase's own derivative, 0 almost everywhere, would
    /// pass nothing). `v_th` must be positive and finite, `max` positive.
    pub fn spike_count(&mut self, a: Var, v_th: f32, max: f32) -> Result<Var> {
        if !(v_th > 0.0 && v_th.is_finite()) {
            return Err(Error::Domain {
                op: "spike_count",
                reason: format!("threshold {v_th} must be positive and finite"),
            });
        }
        if max.is_nan() || max <= 0.0 {
            return Err(Error::Domain {
                op: "spike_count",
                reason: format!("cap {max} must be positive"),
            });
        }
        let v = map(self.value(a), |x| (x.max(0.0) / v_th).floor().min(max));
        Ok(self.push(v, Op::SpikeCount { v_th, max }, vec![a.0]))
    }
}

pub(super) fn backward(
    op: &Op,
    g: &Tensor,
    p: &[&Tensor],
    out: &Tensor,
) -> Result<Vec<Option<Tensor>>> {
    Ok(match op {
        Op::Add => vec![Some(g.clone()), Some(g.clone())],
        Op::Sub => vec![Some(g.clone()), Some(map(g, |x| -x))],
        Op::Mul => vec![
            Some(zip(g, p[1], "mul", |a, b| a * b)?),
            Some(zip(g, p[0], "mul", |a, b| a * b)?),
        ],
        Op::Scale(s) => vec![Some(map(g, |x| x * s))],
        Op::AddScalar => vec![Some(g.clone())],
        Op::Tanh => vec![Some(zip(g, out, "tanh", |a, y| a * (1.0 - y * y))?)],
        Op::LeakyRelu(s) => vec![Some(zip(g, p[0], "leaky_relu", |a, x| {
            if x > 0.0 { a } else { s * a }
        })?)],
        Op::Abs => vec![Some(zip(g, p[0], "abs", |a, x| {
            if x > 0.0 {
                a
            } else if x < 0.0 {
                -a
            } else {
                0.0
            }
        })?)],
        Op::Powf(r) => vec![Some(zip(g, p[0], "powf", |a, x| a * r * x.powf(r - 1.0))?)],
        Op::SpikeCount { v_th, max } => vec![Some(zip(g, p[0], "spike_count", |a, x| {
            if x > 0.0 && x < max * v_th {
                a / v_th
            } else {
                0.0
            }
        })?)],
        Op::Relu => vec![Some(zip(
            g,
            out,
            "relu",
            |a, o| if o > 0.0 { a } else { 0.0 },
        )?)],
        _ => vec![],
    })
}
