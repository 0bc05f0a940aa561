//! The pose-aware branch's feature MLP (PoCoDP3 Sec. III-A): `[T̂_obj; c]` → `F_pose`.

use poco_tensor::nn::{Linear, Module};
use poco_tensor::{Tensor, VarBuilder};

use crate::error::{Result, TactileError};

/// `T̃_obj = [T̂_obj; c]` (7 values: the 6-D pose, zeroed where `c = 0`, and the contact
/// indicator) → three-layer MLP `7→64→64→64` with ReLU between layers (none after the last) →
/// `F_pose`.
///
/// Parameters `pose_mlp.0`, `pose_mlp.2`, `pose_mlp.4` (`weight`, `bias`).
pub struct PoseBranch {
    layers: [Linear; 3],
}

impl PoseBranch {
    /// The branch with hidden and output size `dim` (64 in the paper).
    pub fn new(vb: &VarBuilder, dim: usize) -> Result<Self> {
        let mlp = vb.pp("pose_mlp");
        Ok(Self {
            layers: [
                Linear::new(&mlp.pp(0), 7, dim)?,
                Linear::new(&mlp.pp(2), dim, dim)?,
                Linear::new(&mlp.pp(4), dim, dim)?,
            ],
        })
    }

    /// `F_pose` from the estimated pose `[B, 6]` and the contact indicator `[B, 1]` (0 or 1):
    /// the pose is multiplied by `c` first, so it is the zero vector without contact.
    pub fn forward(&self, pose: &Tensor, contact: &Tensor) -> Result<Tensor> {
        let (dp, dc) = (pose.dims(), contact.dims());
        if dp.len() != 2 || dp[1] != 6 || dc != [dp[0], 1] {
            return Err(TactileError::InvalidParameter {
                what: "pose branch input",
                reason: format!("expected pose [B, 6] and contact [B, 1], got {dp:?} and {dc:?}"),
            });
        }
        let gated = pose.mul(contact)?;
        let mut h = Tensor::concat(&[&gated, contact], 1)?;
        h = self.layers[0].forward(&h)?.relu()?;
        h = self.layers[1].forward(&h)?.relu()?;
        Ok(self.layers[2].forward(&h)?)
    }
}
