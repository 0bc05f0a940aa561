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
//! - Checkpoints: [`ParamStore::save`] / [`ParamStore::load`] (strict, atomic safetensors;
//!   `save_under` / `load_under` for a sub-model), [`save_tensors`] / [`load_tensors`] for
//!   optimiser and EMA state.
//! - [`gradcheck`]: finite-difference gradient checks for layers built on this crate.
//! - `testing` (feature `testing`, for other crates' tests): PyTorch fixture loading and a
//!   kink-aware gradient check.
//!
//! ## Cheat-sheet
//!
//! ```
//! use poco_tensor::{ParamStore, Tensor, no_grad, nn::{Conv1d, ConvConfig, GroupNorm, Linear, Mode, Module, ModuleT}};
//! use poco_tensor::optim::{AdamW, AdamWConfig, Ema, EmaConfig, LrSchedule};
//! # fn main() -> poco_tensor::Result<()> {
//! let store = ParamStore::new(42);                          // seed of every initialiser
//! let vb = store.root().pp("down_modules").pp(0);           // prefix "down_modules.0"
//! let conv = Conv1d::new(&vb.pp("conv"), 4, 8, 5, ConvConfig { padding: 2, ..Default::default() })?;
//! let norm = GroupNorm::new(&vb.pp("norm"), 2, 8)?;         // → down_modules.0.norm.weight
//! let head = Linear::new(&store.root().pp("head"), 8, 1)?;
//!
//! let x = Tensor::zeros(&[2, 4, 16])?;
//! let h = norm.forward(&conv.forward(&x)?)?.mish()?;        // [2, 8, 16]
//! let y = head.forward(&h.mean(&[2], false)?)?;            // [2, 1]
//! let loss = y.mse_loss(&Tensor::ones(&[2, 1])?)?;
//!
//! let mut opt = AdamW::new(store.trainable(), AdamWConfig { lr: 1e-4, beta1: 0.95, weight_decay: 1e-6, ..Default::default() })?;
//! let sched = LrSchedule::cosine_with_warmup(1e-4, 500, 10_000)?;
//! let mut ema = Ema::new(&store, EmaConfig::default())?;
//! let mut grads = loss.backward()?;                         // Gradients, by Param
//! assert!(grads.get(conv.weight()).is_some());
//! grads.clip_global_norm(1.0)?;
//! opt.set_lr(sched.lr(opt.steps()))?;
//! opt.step(&grads)?;
//! ema.step()?;
//!
//! store.freeze("down_modules")?;                           // no gradients below this prefix
//! let inference = no_grad(|| head.forward_t(&h.mean(&[2], false)?, Mode::Eval))?;
//! assert!(!inference.tracks_grad());
//! # let tmp = tempfile::tempdir().unwrap();
//! # let dir = tmp.path();
//! store.save(dir.join("model.safetensors"))?;             // atomic; names = PyTorch state dict
//! store.load(dir.join("model.safetensors"))?;             // checks every name and shape
//! # Ok(())
//! # }
//! ```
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
use poco_types::rng;
mod shape;
mod tensor;

pub mod gradcheck;
pub mod huge_pages;
pub mod nn;
pub mod optim;
pub mod profile;
pub mod registry;
pub mod simd;
pub mod spin;
#[cfg(any(test, feature = "testing"))]
pub mod testing;

pub use autograd::{Gradients, is_grad_enabled, no_grad};
pub use checkpoint::{
    DeclaredTensor, declared_tensors, load_tensors, load_tensors_checked, save_state, save_tensors,
};
pub use error::{Result, TensorError};
pub use ops::conv2d_winograd::{conv2d_winograd, set_conv2d_winograd};
pub use ops::norm::BatchNormOutput;
pub use param::{Init, Param, ParamKind, ParamStore, VarBuilder};
pub use poco_types::Rng;
pub use shape::{MAX_RANK, Shape};
pub use tensor::Tensor;

#[cfg(test)]
mod tests;
