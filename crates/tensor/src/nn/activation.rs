//! Activation functions as layers.

use crate::error::Result;
use crate::nn::Module;
use crate::tensor::Tensor;

/// An element-wise activation, usable as a layer in a [`Sequential`](crate::nn::Sequential)
/// and selectable by name from a config.
///
/// ```
/// use poco_tensor::{Tensor, nn::{Activation, Module}};
/// let x = Tensor::from_vec(vec![-1.0, 2.0], &[2]).unwrap();
/// assert_eq!(Activation::Relu.forward(&x).unwrap().to_vec(), vec![0.0, 2.0]);
/// assert_eq!("mish".parse::<Activation>().unwrap(), Activation::Mish);
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Activation {
    /// max(x, 0).
    Relu,
    /// x·tanh(softplus(x)).
    Mish,
    /// 1/(1 + e⁻ˣ).
    Sigmoid,
    /// tanh(x).
    Tanh,
    /// x·σ(x).
    Silu,
    /// The identity.
    Identity,
}

impl Module for Activation {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        match self {
            Activation::Relu => x.relu(),
            Activation::Mish => x.mish(),
            Activation::Sigmoid => x.sigmoid(),
            Activation::Tanh => x.tanh(),
            Activation::Silu => x.silu(),
            Activation::Identity => Ok(x.clone()),
        }
    }
}

impl std::str::FromStr for Activation {
    type Err = crate::TensorError;
    fn from_str(s: &str) -> Result<Activation> {
        Ok(match s.to_ascii_lowercase().as_str() {
            "relu" => Activation::Relu,
            "mish" => Activation::Mish,
            "sigmoid" => Activation::Sigmoid,
            "tanh" => Activation::Tanh,
            "silu" | "swish" => Activation::Silu,
            "identity" | "none" => Activation::Identity,
            _ => {
                return crate::error::arg_err(
                    "activation",
                    format!("unknown activation `{s}` (relu, mish, sigmoid, tanh, silu, identity)"),
                );
            }
        })
    }
}
