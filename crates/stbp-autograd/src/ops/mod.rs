//! The differentiable operations; each module holds its forward (a method on [`Tape`]),
//! its backward and its tests.

mod conv2d;
mod conv_transpose2d;
mod elementwise;
mod event_warp;
mod lif;
mod reduce;
mod shape_ops;
mod upconv;
mod warp;

pub use conv_transpose2d::ConvTransposeSpec;
pub use conv2d::Conv2dSpec;
pub use event_warp::WarpEvent;
pub use lif::LifState;

use crate::error::Result;
use crate::tensor::Tensor;

thread_local! {
    static PARALLEL: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Runs `f` with the ops' parallel mode set (kernels split work by sample when it is on).
pub(crate) fn with_parallel<R>(on: bool, f: impl FnOnce() -> R) -> R {
    let old = PARALLEL.with(|p| p.replace(on));
    let r = f();
    PARALLEL.with(|p| p.set(old));
    r
}

pub(crate) fn parallel() -> bool {
    PARALLEL.with(|p| p.get())
}

/// Runs `f(scratch, n, block)` for each `chunk`-long block `n` of `data`: [`per_task`]
/// over the blocks. Results come back in block order.
pub(crate) fn per_sample<T: Send>(
    par: bool,
    data: &mut [f32],
    chunk: usize,
    scratch: usize,
    f: impl Fn(&mut [f32], usize, &mut [f32]) -> T + Sync + Send,
) -> Vec<T> {
    let blocks: Vec<_> = data.chunks_mut(chunk.max(1)).enumerate().collect();
    per_task(par, blocks, scratch, |s, (n, b)| f(s, n, b))
}

/// Runs `f(scratch, task)` for each task, in parallel when `par` is on, with one reused
/// `scratch` buffer of `scratch` floats per thread (fresh multi-megabyte buffers per task
/// cost page faults that serialise the threads). Results come back in task order.
pub(crate) fn per_task<T: Send, R: Send>(
    par: bool,
    tasks: Vec<T>,
    scratch: usize,
    f: impl Fn(&mut [f32], T) -> R + Sync + Send,
) -> Vec<R> {
    use rayon::prelude::*;
    if par {
        tasks
            .into_par_iter()
            .map_init(|| vec![0f32; scratch], |s, t| f(s, t))
            .collect()
    } else {
        let mut s = vec![0f32; scratch];
        tasks.into_iter().map(|t| f(&mut s, t)).collect()
    }
}

/// What a node computed, with what its backward needs.
#[derive(Debug)]
pub(crate) enum Op {
    Leaf,
    Add,
    Sub,
    Mul,
    Scale(f32),
    AddScalar,
    Abs,
    Tanh,
    LeakyRelu(f32),
    SliceT { start: usize },
    PadT,
    Diff { axis: usize },
    Powf(f32),
    Relu,
    SpikeCount { v_th: f32, max: f32 },
    Concat { c1: usize },
    Upsample2,
    ChannelBias,
    PlaneMean,
    PlaneOffset,
    Reshape,
    SumSteps,
    LeakySumSteps { decay: f32 },
    Warp,
    Sum,
    Mean,
    Conv2d(conv2d::Saved),
    UpConv(upconv::Saved),
    ConvTranspose2d(conv_transpose2d::Saved),
    UpsampleBilinear { factor: usize },
    Lif(lif::Saved),
    EventWarp(event_warp::Saved),
}

impl Op {
    /// The op's name in profiles.
    pub(crate) fn name(&self) -> &'static str {
        match self {
            Op::Leaf => "leaf",
            Op::Add => "add",
            Op::Sub => "sub",
            Op::Mul => "mul",
            Op::Scale(..) => "scale",
            Op::AddScalar => "add_scalar",
            Op::Abs => "abs",
            Op::Tanh => "tanh",
            Op::LeakyRelu(..) => "leaky_relu",
            Op::SliceT { .. } => "slice_t",
            Op::PadT => "pad_t",
            Op::Diff { .. } => "diff",
            Op::Powf(..) => "powf",
            Op::Relu => "relu",
            Op::SpikeCount { .. } => "spike_count",
            Op::Concat { .. } => "concat",
            Op::Upsample2 => "upsample2",
            Op::ChannelBias => "add_channel_bias",
            Op::PlaneMean => "plane_mean",
            Op::PlaneOffset => "add_plane_offset",
            Op::Reshape => "reshape",
            Op::SumSteps => "sum_steps",
            Op::LeakySumSteps { .. } => "leaky_sum_steps",
            Op::Warp => "warp",
            Op::Sum => "sum",
            Op::Mean => "mean",
            Op::Conv2d(..) => "conv2d",
            Op::UpConv(..) => "conv2d_up_skip",
            Op::ConvTranspose2d(..) => "conv_transpose2d",
            Op::UpsampleBilinear { .. } => "upsample_bilinear",
            Op::Lif(..) => "lif",
            Op::EventWarp(..) => "warped_timestamps",
        }
    }

    /// Gradients for the parents, given the output gradient `g`.
    pub(crate) fn backward(
        &self,
        g: &Tensor,
        parents: &[&Tensor],
        out: &Tensor,
    ) -> Result<Vec<Option<Tensor>>> {
        match self {
            Op::Leaf => Ok(vec![]),
            Op::Add
            | Op::Sub
            | Op::Mul
            | Op::Scale(_)
            | Op::AddScalar
            | Op::Abs
            | Op::Tanh
            | Op::LeakyRelu(_)
            | Op::Powf(_)
            | Op::SpikeCount { .. }
            | Op::Relu => elementwise::backward(self, g, parents, out),
            Op::Concat { .. }
            | Op::Upsample2
            | Op::ChannelBias
            | Op::PlaneMean
            | Op::PlaneOffset
            | Op::Reshape
            | Op::SumSteps
            | Op::LeakySumSteps { .. }
            | Op::UpsampleBilinear { .. }
            | Op::Diff { .. }
            | Op::SliceT { .. }
            | Op::PadT => shape_ops::backward(self, g, parents),
            Op::Warp => warp::backward(g, parents),
            Op::Sum | Op::Mean => reduce::backward(self, g, parents),
            Op::Conv2d(s) => conv2d::backward(s, g, parents),
            Op::UpConv(s) => upconv::backward(s, g, parents),
            Op::ConvTranspose2d(s) => conv_transpose2d::backward(s, g, parents),
            Op::Lif(s) => lif::backward(s, g, out),
            Op::EventWarp(s) => event_warp::backward(s, g, parents, out),
        }
    }
}
