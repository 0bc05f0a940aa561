//! Contact-driven attention fusion (PoCoDP3 Sec. III-B, eqs. 5–8; docs/methods.md §6).

use poco_tensor::nn::{LayerNorm, Linear, Module};
use poco_tensor::{Init, Param, Tensor, VarBuilder};

use crate::error::Result;
use crate::{Features, Fusion, FusionOutput, check_shape, require};

/// Contact-driven cross-modal attention: the contact feature asks which modality to trust.
///
/// - eq. 5: `F̂_pc = LayerNorm(F_pc + E_pc)`, `F̂_pose = LayerNorm(F_pose + E_pose)`, with
///   learnable modality embeddings `E` and one LayerNorm per modality;
/// - eq. 6: `Q = F_contact W_Q` (one token), `K = [F̂_pc, F̂_pose] W_K`,
///   `V = [F̂_pc, F̂_pose] W_V` (two stacked tokens), no biases;
/// - eq. 7: `(α_pc, α_pose) = softmax(Q Kᵀ / √d_k)` over the two tokens, `d_k = d` (one head);
/// - eq. 8: `F_fus = α_pc V_pc + α_pose V_pose` (no output projection).
///
/// Parameters: `embed_pc`, `embed_pose` (`[d]`, normal σ = 0.02), `norm_pc.{weight,bias}`,
/// `norm_pose.{weight,bias}`, `w_q.weight`, `w_k.weight`, `w_v.weight` (`[d, d]`).
/// The attention weights `[B, 2]` (`α_pc`, `α_pose`) are returned for logging.
pub struct ContactAttention {
    embed_pc: Param,
    embed_pose: Param,
    norm_pc: LayerNorm,
    norm_pose: LayerNorm,
    w_q: Linear,
    w_k: Linear,
    w_v: Linear,
    dim: usize,
}

impl ContactAttention {
    /// Builds the fusion for features of size `dim` (64 in the paper).
    pub fn new(vb: &VarBuilder, dim: usize) -> Result<Self> {
        if dim == 0 {
            return Err(crate::FusionError::InvalidConfig(
                "contact attention needs dim > 0".into(),
            ));
        }
        let init = Init::Normal {
            mean: 0.0,
            std: 0.02,
        };
        Ok(Self {
            embed_pc: vb.param("embed_pc", &[dim], init)?,
            embed_pose: vb.param("embed_pose", &[dim], init)?,
            norm_pc: LayerNorm::new(&vb.pp("norm_pc"), dim)?,
            norm_pose: LayerNorm::new(&vb.pp("norm_pose"), dim)?,
            w_q: Linear::with_bias(&vb.pp("w_q"), dim, dim, false)?,
            w_k: Linear::with_bias(&vb.pp("w_k"), dim, dim, false)?,
            w_v: Linear::with_bias(&vb.pp("w_v"), dim, dim, false)?,
            dim,
        })
    }
}

impl Fusion for ContactAttention {
    fn fuse(&self, features: &Features<'_>) -> Result<FusionOutput> {
        const NAME: &str = "contact attention";
        let batch = check_shape(NAME, "F_pc", features.f_pc, self.dim, None)?;
        let f_pose = require(NAME, "F_pose", features.f_pose)?;
        let f_contact = require(NAME, "F_contact", features.f_contact)?;
        check_shape(NAME, "F_pose", f_pose, self.dim, Some(batch))?;
        check_shape(NAME, "F_contact", f_contact, self.dim, Some(batch))?;
        let tok_pc = self
            .norm_pc
            .forward(&features.f_pc.add(&self.embed_pc.value())?)?;
        let tok_pose = self
            .norm_pose
            .forward(&f_pose.add(&self.embed_pose.value())?)?;
        let q = self.w_q.forward(f_contact)?;
        let (k_pc, k_pose) = (self.w_k.forward(&tok_pc)?, self.w_k.forward(&tok_pose)?);
        let (v_pc, v_pose) = (self.w_v.forward(&tok_pc)?, self.w_v.forward(&tok_pose)?);
        let scale = 1.0 / (self.dim as f32).sqrt();
        let s_pc = q.mul(&k_pc)?.sum(&[1], true)?;
        let s_pose = q.mul(&k_pose)?.sum(&[1], true)?;
        let alpha = Tensor::concat(&[&s_pc, &s_pose], 1)?
            .mul_scalar(scale)?
            .softmax(1)?;
        let a_pc = alpha.narrow(1, 0, 1)?;
        let a_pose = alpha.narrow(1, 1, 1)?;
        let fused = a_pc.mul(&v_pc)?.add(&a_pose.mul(&v_pose)?)?;
        Ok(FusionOutput {
            fused,
            attention: Some(alpha),
        })
    }

    fn out_dim(&self) -> usize {
        self.dim
    }

    fn name(&self) -> &'static str {
        "contact_attention"
    }
}
