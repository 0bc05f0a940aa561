//! Linear (fully connected) layer.

use crate::error::Result;
use crate::nn::Module;
use crate::param::{Init, Param, VarBuilder};
use crate::tensor::Tensor;

/// `y = x·Wᵀ + b` (PyTorch `nn.Linear`): input `[…, in]`, output `[…, out]`.
///
/// Parameters `weight` `[out, in]` and `bias` `[out]`, initialised as PyTorch does:
/// weight by `kaiming_uniform_(a = √5)` (uniform ±1/√in), bias uniform ±1/√in.
///
/// ```
/// use poco_tensor::{ParamStore, Tensor, nn::{Linear, Module}};
/// let store = ParamStore::new(0);
/// let fc = Linear::new(&store.root().pp("fc"), 4, 2).unwrap();
/// let y = fc.forward(&Tensor::ones(&[3, 4]).unwrap()).unwrap();
/// assert_eq!(y.dims(), &[3, 2]);
/// assert_eq!(fc.weight().name(), "fc.weight");
/// ```
#[derive(Clone, Debug)]
pub struct Linear {
    weight: Param,
    bias: Option<Param>,
}

impl Linear {
    /// A Linear layer with bias.
    pub fn new(vb: &VarBuilder, in_features: usize, out_features: usize) -> Result<Linear> {
        Linear::with_bias(vb, in_features, out_features, true)
    }

    /// A Linear layer, with or without bias.
    pub fn with_bias(
        vb: &VarBuilder,
        in_features: usize,
        out_features: usize,
        bias: bool,
    ) -> Result<Linear> {
        let weight = vb.param(
            "weight",
            &[out_features, in_features],
            Init::KaimingUniformDefault {
                fan_in: in_features,
            },
        )?;
        let bias = if bias {
            let b = if in_features == 0 {
                0.0
            } else {
                1.0 / (in_features as f32).sqrt()
            };
            Some(vb.param("bias", &[out_features], Init::Uniform { lo: -b, hi: b })?)
        } else {
            None
        };
        Ok(Linear { weight, bias })
    }

    /// The weight `[out, in]`.
    pub fn weight(&self) -> &Param {
        &self.weight
    }

    /// The bias `[out]`, if any.
    pub fn bias(&self) -> Option<&Param> {
        self.bias.as_ref()
    }

    /// Input features.
    pub fn in_features(&self) -> usize {
        self.weight.shape()[1]
    }

    /// Output features.
    pub fn out_features(&self) -> usize {
        self.weight.shape()[0]
    }
}

impl Module for Linear {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let b = self.bias.as_ref().map(|b| b.value());
        x.linear(&self.weight.value(), b.as_ref())
    }
}
