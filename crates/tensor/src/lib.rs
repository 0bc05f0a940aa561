//! # poco-tensor
//!
//! n-dimensional `f32` tensors with reverse-mode automatic differentiation, the neural-network
//! layers poco is built from (with PyTorch-compatible parameter names), optimisers, learning-rate
//! schedules, parameter EMA and safetensors checkpoints. Every other learning crate of poco
//! computes through this one.
#![deny(missing_docs)]
