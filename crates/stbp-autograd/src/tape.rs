//! The tape: an arena of nodes in creation order; backward is one reverse scan.
//!
//! Gradients flow only into nodes that lead to a parameter (`requires_grad`), and each
//! intermediate gradient is dropped as soon as it has been passed to the node's parents.
//! In no-grad mode ([`Tape::no_grad`]) operations compute values and record nothing that
//! backward would need.

use crate::error::{Error, Result};
use crate::ops::Op;
use crate::tensor::Tensor;

/// A handle to a value on a tape.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Var(pub(crate) usize);

#[derive(Debug)]
pub(crate) struct Node {
    pub value: Tensor,
    pub op: Op,
    pub parents: Vec<usize>,
    pub requires_grad: bool,
}

#[derive(Debug, Default)]
pub struct Tape {
    pub(crate) nodes: Vec<Node>,
    no_grad: bool,
    /// The thread budget: ops run on this pool (none: the caller's thread only).
    pool: Option<std::sync::Arc<rayon::ThreadPool>>,
}

/// Gradients of the leaves that required them, by variable.
#[derive(Debug, Default)]
pub struct Grads(Vec<Option<Tensor>>);

impl Grads {
    pub fn get(&self, v: Var) -> Option<&Tensor> {
        self.0.get(v.0).and_then(|g| g.as_ref())
    }
}

impl Tape {
    pub fn new() -> Self {
        Tape::default()
    }
    /// A tape that records no backward information (inference).
    pub fn no_grad() -> Self {
        Tape {
            no_grad: true,
            ..Tape::default()
        }
    }
    /// Runs the ops of this tape on `threads` threads. Results do not depend on the
    /// number: work is split by sample and reduced in a fixed order.
    pub fn with_threads(mut self, threads: usize) -> Self {
        self.pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads.max(1))
            .build()
            .ok()
            .map(std::sync::Arc::new);
        self
    }
    /// Runs `f` inside the tape's pool (or on this thread without one).
    pub(crate) fn run<R: Send>(&self, f: impl FnOnce() -> R + Send) -> R {
        match &self.pool {
            Some(p) => p.install(f),
            None => f(),
        }
    }
    pub(crate) fn parallel(&self) -> bool {
        self.pool
            .as_ref()
            .is_some_and(|p| p.current_num_threads() > 1)
    }
    pub fn len(&self) -> usize {
        self.nodes.len()
    }
    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }
    /// An input (`requires_grad` false) or a parameter (true).
    pub fn leaf(&mut self, value: Tensor, requires_grad: bool) -> Var {
        self.nodes.push(Node {
            value,
            op: Op::Leaf,
            parents: Vec::new(),
            requires_grad: requires_grad && !self.no_grad,
        });
        Var(self.nodes.len() - 1)
    }
    pub fn value(&self, v: Var) -> &Tensor {
        &self.nodes[v.0].value
    }
    pub(crate) fn check(&self, v: Var, what: &str) -> Result<()> {
        if v.0 < self.nodes.len() {
            Ok(())
        } else {
            Err(Error::NotOnTape(what.into()))
        }
    }
    /// Records a result; in no-grad mode the op's saved state is dropped.
    pub(crate) fn push(&mut self, value: Tensor, op: Op, parents: Vec<usize>) -> Var {
        let requires_grad = !self.no_grad && parents.iter().any(|&p| self.nodes[p].requires_grad);
        let op = if requires_grad { op } else { Op::Leaf };
        self.nodes.push(Node {
            value,
            op,
            parents,
            requires_grad,
        });
        Var(self.nodes.len() - 1)
    }
    /// Gradients of the scalar `loss` with respect to every leaf that requires them.
    pub fn backward(&mut self, loss: Var) -> Result<Grads> {
        self.check(loss, "loss")?;
        if self.nodes[loss.0].value.len() != 1 {
            return Err(Error::NotScalar(self.nodes[loss.0].value.shape().to_vec()));
        }
        let mut grads: Vec<Option<Tensor>> = (0..self.nodes.len()).map(|_| None).collect();
        let shape = self.nodes[loss.0].value.shape().to_vec();
        grads[loss.0] = Some(Tensor::full(&shape, 1.0));
        let mut out: Vec<Option<Tensor>> = (0..self.nodes.len()).map(|_| None).collect();
        for i in (0..=loss.0).rev() {
            let Some(g) = grads[i].take() else { continue };
            let node = &self.nodes[i];
            if !node.requires_grad {
                continue;
            }
            if matches!(node.op, Op::Leaf) {
                out[i] = Some(g);
                continue;
            }
            let parent_vals: Vec<&Tensor> =
                node.parents.iter().map(|&p| &self.nodes[p].value).collect();
            let par = self.parallel();
            let pg = self.run(|| {
                crate::ops::with_parallel(par, || node.op.backward(&g, &parent_vals, &node.value))
            })?;
            for (&p, gp) in node.parents.iter().zip(pg) {
                if let Some(gp) = gp
                    && self.nodes[p].requires_grad
                {
                    match &mut grads[p] {
                        Some(acc) => acc.add_assign(&gp),
                        slot => *slot = Some(gp),
                    }
                }
            }
        }
        Ok(Grads(out))
    }
}
