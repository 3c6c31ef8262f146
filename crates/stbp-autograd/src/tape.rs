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

/// Time spent per op, forward and backward: seconds and calls by op name.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Profile {
    pub forward: std::collections::BTreeMap<&'static str, (f64, u64)>,
    pub backward: std::collections::BTreeMap<&'static str, (f64, u64)>,
}

impl Profile {
    /// Adds another profile's times to this one.
    pub fn merge(&mut self, other: &Profile) {
        for (mine, theirs) in [
            (&mut self.forward, &other.forward),
            (&mut self.backward, &other.backward),
        ] {
            for (k, (t, n)) in theirs {
                let e = mine.entry(k).or_insert((0.0, 0));
                e.0 += t;
                e.1 += n;
            }
        }
    }
    pub fn total(&self) -> f64 {
        self.forward
            .values()
            .chain(self.backward.values())
            .map(|v| v.0)
            .sum()
    }
    /// Rows of (op, forward s, backward s, share of the total), largest first.
    pub fn rows(&self) -> Vec<(&'static str, f64, f64, f64)> {
        let mut names: Vec<&'static str> = self
            .forward
            .keys()
            .chain(self.backward.keys())
            .copied()
            .collect();
        names.sort_unstable();
        names.dedup();
        let total = self.total().max(1e-12);
        let mut rows: Vec<_> = names
            .into_iter()
            .map(|n| {
                let f = self.forward.get(n).map_or(0.0, |v| v.0);
                let b = self.backward.get(n).map_or(0.0, |v| v.0);
                (n, f, b, (f + b) / total)
            })
            .collect();
        rows.sort_by(|a, b| b.3.total_cmp(&a.3));
        rows
    }
}

#[derive(Debug)]
struct Clock {
    last: std::time::Instant,
    profile: Profile,
}

#[derive(Debug, Default)]
pub struct Tape {
    pub(crate) nodes: Vec<Node>,
    no_grad: bool,
    /// With profiling on: the time of the last recorded node, and the times so far. Each
    /// op's forward time is the time since the node before it was recorded.
    clock: Option<Box<Clock>>,
    /// The thread budget: ops run on this pool (none: the caller's thread only).
    pool: Option<std::sync::Arc<rayon::ThreadPool>>,
}

/// The process's pool of `threads` threads, built on first use (none if the system
/// refuses the threads: ops then run on the caller's thread).
fn shared_pool(threads: usize) -> Option<std::sync::Arc<rayon::ThreadPool>> {
    use std::collections::HashMap;
    use std::sync::{Arc, Mutex, OnceLock};
    static POOLS: OnceLock<Mutex<HashMap<usize, Arc<rayon::ThreadPool>>>> = OnceLock::new();
    let mut pools = POOLS
        .get_or_init(Mutex::default)
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    if let Some(p) = pools.get(&threads) {
        return Some(Arc::clone(p));
    }
    let pool = Arc::new(
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .ok()?,
    );
    pools.insert(threads, Arc::clone(&pool));
    Some(pool)
}

/// Gradients of the leaves that required them, by variable.
#[derive(Debug, Default)]
pub struct Grads(Vec<Option<Tensor>>);

impl Grads {
    pub fn get(&self, v: Var) -> Option<&Tensor> {
        self.0.get(v.0).and_then(|g| g.as_ref())
    }
    /// Moves `v`'s gradient out (a second take gives `None`).
    pub fn take(&mut self, v: Var) -> Option<Tensor> {
        self.0.get_mut(v.0).and_then(Option::take)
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
    /// number: work is split by sample and reduced in a fixed order. The pool is built
    /// once per thread count and held for the process, so a training run that makes a
    /// tape per batch does not start new threads for each.
    pub fn with_threads(mut self, threads: usize) -> Self {
        self.pool = shared_pool(threads.max(1));
        self
    }
    /// Records the time each op takes (forward: since the previous node; backward: its
    /// gradient computation); read it with [`Tape::profile`].
    pub fn with_profile(mut self) -> Self {
        self.clock = Some(Box::new(Clock {
            last: std::time::Instant::now(),
            profile: Profile::default(),
        }));
        self
    }
    pub fn profile(&self) -> Option<&Profile> {
        self.clock.as_ref().map(|c| &c.profile)
    }
    fn tick(&mut self, name: &'static str) {
        if let Some(c) = &mut self.clock {
            let now = std::time::Instant::now();
            let e = c.profile.forward.entry(name).or_insert((0.0, 0));
            e.0 += (now - c.last).as_secs_f64();
            e.1 += 1;
            c.last = now;
        }
    }
    /// Runs `f` inside the tape's pool (or on this thread without one).
    pub(crate) fn run<R: Send>(&self, f: impl FnOnce() -> R + Send) -> R {
        match &self.pool {
            Some(p) => p.install(f),
            None => f(),
        }
    }
    /// The threads this tape's ops run on ([`Tape::with_threads`]; 1 without a pool).
    pub fn threads(&self) -> usize {
        self.pool.as_ref().map_or(1, |p| p.current_num_threads())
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
        self.tick("leaf");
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
        self.tick(op.name());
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
            let started = self.clock.is_some().then(std::time::Instant::now);
            let pg = self.run(|| {
                crate::ops::with_parallel(par, || node.op.backward(&g, &parent_vals, &node.value))
            })?;
            let name = node.op.name();
            if let (Some(c), Some(t)) = (&mut self.clock, started) {
                let e = c.profile.backward.entry(name).or_insert((0.0, 0));
                e.0 += t.elapsed().as_secs_f64();
                e.1 += 1;
            }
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

#[cfg(test)]
mod pool_tests {
    use super::*;

    #[test]
    fn tapes_of_one_thread_count_share_one_pool() {
        let (a, b) = (Tape::new().with_threads(2), Tape::no_grad().with_threads(2));
        let (Some(a), Some(b)) = (a.pool, b.pool) else {
            panic!("no pool of 2 threads");
        };
        assert!(std::sync::Arc::ptr_eq(&a, &b));
        assert_eq!(a.current_num_threads(), 2);
        let c = Tape::new()
            .with_threads(3)
            .pool
            .expect("a pool of 3 threads");
        assert!(!std::sync::Arc::ptr_eq(&a, &c));
        assert_eq!(c.current_num_threads(), 3);
    }
}
