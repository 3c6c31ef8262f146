//! Sum and mean over all elements.

use super::Op;
use crate::error::Result;
use crate::tape::{Tape, Var};
use crate::tensor::Tensor;

impl Tape {
    pub fn sum(&mut self, a: Var) -> Var {
        let s: f64 = self.value(a).data().iter().map(|&v| v as f64).sum();
        self.push(Tensor::scalar(s as f32), Op::Sum, vec![a.0])
    }
    pub fn mean(&mut self, a: Var) -> Var {
        let t = self.value(a);
        let s: f64 = t.data().iter().map(|&v| v as f64).sum::<f64>() / t.len().max(1) as f64;
        self.push(Tensor::scalar(s as f32), Op::Mean, vec![a.0])
    }
}

pub(super) fn backward(op: &Op, g: &Tensor, p: &[&Tensor]) -> Result<Vec<Option<Tensor>>> {
    let n = p[0].len().max(1) as f32;
    let v = match op {
        Op::Mean => g.data()[0] / n,
        _ => g.data()[0],
    };
    Ok(vec![Some(Tensor::full(p[0].shape(), v))])
}
