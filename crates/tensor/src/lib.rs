//! # poco-tensor
//!
//! n-dimensional `f32` tensors with reverse-mode automatic differentiation, the neural-network
//! layers poco is built from (with PyTorch-compatible parameter names and initialisation),
//! optimisers, learning-rate schedules, parameter EMA and safetensors checkpoints. Every
//! learning crate of poco computes through this one, on the CPU.
//!
//! ## The pieces
//!
//! - [`Tensor`]: immutable row-major `f32` data behind an `Arc` (cheap clones) with a
//!   [`Shape`]. Ops are methods returning `Result<Tensor, TensorError>`; shape errors name the
//!   op and both shapes.
//! - Autodiff without a global tape: an op records a backward closure only when one of its
//!   inputs tracks gradients and grad mode is on ([`no_grad`] switches it off). Inference is a
//!   plain forward pass. [`Tensor::backward`] returns [`Gradients`], looked up by [`Param`].
//! - [`ParamStore`] / [`VarBuilder`] / [`Param`]: named parameters and buffers with dotted
//!   PyTorch state-dict names (`vb.pp("layer1").pp(0)` → `layer1.0.…`), freezing by prefix.
//! - [`nn`]: the [`Module`](nn::Module) and [`ModuleT`](nn::ModuleT) traits (the latter takes
//!   an explicit [`Mode`](nn::Mode) for BatchNorm and Dropout) and the layers.
//! - [`optim`]: [`AdamW`](optim::AdamW) (PyTorch semantics), [`LrSchedule`](optim::LrSchedule)
//!   and [`Ema`](optim::Ema) (Diffusion Policy's schedule).
//! - [`Rng`]: the one seeded generator of poco (xoshiro256**).
//!
//! ## Example: a 2-layer MLP learns y = 2x − 1
//!
//! ```
//! use poco_tensor::{ParamStore, Rng, Tensor, nn::{Linear, Module}, optim::{AdamW, AdamWConfig}};
//!
//! # fn main() -> Result<(), poco_tensor::TensorError> {
//! let store = ParamStore::new(0);
//! let vb = store.root();
//! let l1 = Linear::new(&vb.pp("l1"), 1, 16)?;
//! let l2 = Linear::new(&vb.pp("l2"), 16, 1)?;
//! let mut opt = AdamW::new(store.trainable(), AdamWConfig { lr: 1e-2, weight_decay: 0.0, ..Default::default() })?;
//!
//! let mut rng = Rng::new(1);
//! let x = Tensor::rand_uniform(&[64, 1], -1.0, 1.0, &mut rng)?;
//! let y = x.affine(2.0, -1.0)?;
//! let mut losses = Vec::new();
//! for _ in 0..200 {
//!     let pred = l2.forward(&l1.forward(&x)?.relu()?)?;
//!     let loss = pred.mse_loss(&y)?;
//!     losses.push(loss.item()?);
//!     let grads = loss.backward()?;
//!     opt.step(&grads)?;
//! }
//! assert!(losses[199] < losses[0] / 50.0, "{} → {}", losses[0], losses[199]);
//! # Ok(())
//! # }
//! ```
#![deny(missing_docs)]

mod autograd;
mod checkpoint;
mod error;
mod gemm;
mod ops;
mod param;
mod rng;
mod shape;
mod tensor;

pub mod gradcheck;
pub mod nn;
pub mod optim;

pub use autograd::{Gradients, is_grad_enabled, no_grad};
pub use checkpoint::{load_tensors, save_state, save_tensors};
pub use error::{Result, TensorError};
pub use ops::norm::BatchNormOutput;
pub use param::{Init, Param, ParamKind, ParamStore, VarBuilder};
pub use rng::Rng;
pub use shape::{MAX_RANK, Shape};
pub use tensor::Tensor;

#[cfg(test)]
mod tests;
