//! Neural-network layers with PyTorch parameter names and default initialisation.
//!
//! Layers are built from a [`VarBuilder`](crate::VarBuilder) (which fixes their parameter
//! names) and run through one of two traits:
//!
//! - [`Module`]: `forward(&self, x)` for layers that behave the same in training and
//!   evaluation (Linear, convolutions, LayerNorm, GroupNorm, activations);
//! - [`ModuleT`]: `forward_t(&self, x, mode)` for layers whose behaviour depends on the
//!   [`Mode`] (BatchNorm uses batch statistics and updates its running statistics in
//!   [`Mode::Train`]; Dropout is the identity in [`Mode::Eval`]). Every `Module` is also a
//!   `ModuleT` that ignores the mode.
//!
//! The mode is an explicit argument rather than a flag stored in the layer: a frozen sub-model
//! (the pose estimator inside the policy) is simply called with `Mode::Eval` while the rest
//! trains, and nothing has to be toggled and restored.

mod activation;
mod attention_pool;
mod conv;
mod dropout;
mod linear;
mod norm;
mod resnet;
mod sequential;
mod spatial_softmax;

pub use activation::Activation;
pub use attention_pool::AttentionPool2d;
pub use conv::{Conv1d, Conv2d, ConvConfig, ConvTranspose1d};
pub use dropout::Dropout;
pub use linear::Linear;
pub use norm::{BatchNorm2d, GroupNorm, LayerNorm, running_stats_enabled, without_running_stats};
pub use resnet::{ResNet18, ResNetConfig, ResNetNorm};
pub use sequential::Sequential;
pub use spatial_softmax::SpatialSoftmax;

use crate::error::Result;
use crate::tensor::Tensor;

/// Training or evaluation behaviour for [`ModuleT`] layers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum Mode {
    /// Training: BatchNorm normalises with batch statistics and updates its running
    /// statistics; Dropout drops.
    Train,
    /// Evaluation: BatchNorm uses its running statistics; Dropout is the identity.
    #[default]
    Eval,
}

impl Mode {
    /// Whether this is [`Mode::Train`].
    pub fn is_train(self) -> bool {
        self == Mode::Train
    }
}

/// A layer whose forward pass does not depend on train/eval mode.
pub trait Module: Send + Sync {
    /// Applies the layer.
    fn forward(&self, x: &Tensor) -> Result<Tensor>;
}

/// A layer whose forward pass may depend on train/eval mode (BatchNorm, Dropout, and
/// anything containing them).
pub trait ModuleT: Send + Sync {
    /// Applies the layer in the given mode.
    fn forward_t(&self, x: &Tensor, mode: Mode) -> Result<Tensor>;
}

impl<M: Module + ?Sized> ModuleT for M {
    fn forward_t(&self, x: &Tensor, _mode: Mode) -> Result<Tensor> {
        self.forward(x)
    }
}
