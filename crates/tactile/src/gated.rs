//! Gated fusion of the two fingers' tactile features (PoCoDP3 eq. 1).

use poco_tensor::nn::{Linear, Module};
use poco_tensor::{Tensor, VarBuilder};

use crate::error::{Result, TactileError};

/// `g = σ(W_g [F_tac,l; F_tac,r] + b_g)` and
/// `F_tac,fused = g ⊙ F_tac,l + (1 − g) ⊙ F_tac,r` (eq. 1): a per-feature convex combination
/// of the left and right finger features, so each output lies between the two inputs.
///
/// Parameters `gate.weight` `[d, 2d]` and `gate.bias` `[d]`.
pub struct GatedFusion {
    gate: Linear,
    dim: usize,
}

impl GatedFusion {
    /// A gate for features of size `dim`.
    pub fn new(vb: &VarBuilder, dim: usize) -> Result<Self> {
        Ok(Self {
            gate: Linear::new(&vb.pp("gate"), 2 * dim, dim)?,
            dim,
        })
    }

    /// The gate `g` `[B, d]`, each value in `[0, 1]` (weight of the left finger; the right one
    /// gets `1 − g`).
    pub fn gate(&self, left: &Tensor, right: &Tensor) -> Result<Tensor> {
        let (dl, dr) = (left.dims(), right.dims());
        if dl != dr || dl.len() != 2 || dl[1] != self.dim {
            return Err(TactileError::InvalidParameter {
                what: "gated fusion input",
                reason: format!(
                    "left {dl:?} and right {dr:?} must both be [B, {}]",
                    self.dim
                ),
            });
        }
        Ok(self
            .gate
            .forward(&Tensor::concat(&[left, right], 1)?)?
            .sigmoid()?)
    }

    /// `(F_tac,fused, g)`.
    pub fn forward(&self, left: &Tensor, right: &Tensor) -> Result<(Tensor, Tensor)> {
        let g = self.gate(left, right)?;
        // g·l + (1 − g)·r = r + g·(l − r)
        let fused = right.add(&g.mul(&left.sub(right)?)?)?;
        Ok((fused, g))
    }
}
