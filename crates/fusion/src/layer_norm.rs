//! LayerNorm over the last axis, composed from poco-tensor ops (poco-tensor has no LayerNorm
//! layer yet): `y = (x − mean) / √(var + 1e-5) · weight + bias`, PyTorch's `nn.LayerNorm(d)`
//! with parameters `weight` (ones) and `bias` (zeros).

use poco_tensor::{Init, Param, Result, Tensor, VarBuilder};

/// PyTorch's `nn.LayerNorm(dim)` (eps 1e-5, biased variance).
#[derive(Clone, Debug)]
pub(crate) struct LayerNorm {
    weight: Param,
    bias: Param,
}

impl LayerNorm {
    pub(crate) fn new(vb: &VarBuilder, dim: usize) -> Result<Self> {
        Ok(Self {
            weight: vb.param("weight", &[dim], Init::Ones)?,
            bias: vb.param("bias", &[dim], Init::Zeros)?,
        })
    }

    pub(crate) fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let axis = x.rank().saturating_sub(1);
        let centred = x.sub(&x.mean(&[axis], true)?)?;
        let var = centred.square()?.mean(&[axis], true)?;
        let normed = centred.div(&var.add_scalar(1e-5)?.sqrt()?)?;
        normed.mul(&self.weight.value())?.add(&self.bias.value())
    }
}
