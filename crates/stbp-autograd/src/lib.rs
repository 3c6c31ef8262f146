//! # stbp-autograd
//!
//! A CPU autograd for spiking networks trained by spatio-temporal backpropagation (SNN
//! paper section 2.5). Values are f32 [`Tensor`]s; a [`Tape`] records operations in
//! creation order and `backward` is one reverse scan that keeps gradients only for nodes
//! leading to a parameter and frees each as soon as it is used; [`Tape::no_grad`] records
//! nothing for inference. Operations: add, sub, mul, scale, add_scalar, powf, ReLU, the
//! spike-count quantiser `spike_count` (straight-through backward), sum,
//! mean, concat along channels, nearest x2 and bilinear upsampling, `warp` (bilinear sampling at
//! flowed positions, the photometric loss's eq. 11), `warped_timestamps` (events moved along
//! the flow and splatted into per-polarity images of average timestamps, the
//! contrast-maximisation loss), `conv2d` (im2col + faer product, time
//! folded into the batch), its adjoint `conv_transpose2d` and the fused multi-step `lif` whose backward is STBP's
//! (eq. 14-15) with the surrogate of eq. (16)-(17).
//!
//! ```
//! use stbp_autograd::{Tape, Tensor};
//! let mut tape = Tape::new();
//! let x = tape.leaf(Tensor::new(&[3], vec![1.0, 2.0, 3.0]).unwrap(), true);
//! let y = tape.mul(x, x).unwrap();
//! let l = tape.sum(y);
//! let g = tape.backward(l).unwrap();
//! assert_eq!(g.get(x).unwrap().data(), &[2.0, 4.0, 6.0]);
//! ```

mod error;
pub mod ops;
pub mod param;
mod tape;
mod tensor;

pub use error::{Error, Result};
pub use ops::{Conv2dSpec, ConvTransposeSpec, LifState, WarpEvent};
pub use param::{Adam, Init, Params, load_checkpoint, load_params, save_checkpoint, save_params};
pub use tape::{Grads, Profile, Tape, Var};
pub use tensor::Tensor;
