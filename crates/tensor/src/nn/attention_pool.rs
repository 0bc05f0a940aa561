//! Attention pooling of a feature map (CLIP's `AttentionPool2d`).

use crate::error::{Result, arg_err, shape_err};
use crate::nn::{Linear, Module};
use crate::param::{Init, Param, VarBuilder};
use crate::tensor::Tensor;

/// Attention pooling `[B, C, H, W] → [B, D]`, the form of CLIP's `AttentionPool2d`
/// (Radford et al. 2021):
///
/// 1. tokens T = [mean over positions; the H·W position vectors] `[B, 1 + H·W, C]`, plus a
///    learned `positional_embedding` `[1 + H·W, C]` (init N(0, 1)/√C);
/// 2. one query from the mean token, q = `q_proj`(T₀); keys and values from all tokens,
///    k = `k_proj`(T), v = `v_proj`(T) (Linear C → C each);
/// 3. `num_heads` heads of C/heads dims: αₕ = softmax(qₕ·kₕᵀ/√(C/heads)) over the 1 + H·W
///    tokens, outₕ = αₕ·vₕ;
/// 4. the heads concatenated → `c_proj` (Linear C → D).
///
/// [`AttentionPool2d::forward_with_weights`] also returns α `[B, heads, 1 + H·W]`.
///
/// ```
/// use poco_tensor::{ParamStore, Tensor, nn::{AttentionPool2d, Module}};
/// let store = ParamStore::new(0);
/// let pool = AttentionPool2d::new(&store.root().pp("pool"), 32, 3, 3, 4, 64).unwrap();
/// assert_eq!(pool.forward(&Tensor::zeros(&[2, 32, 3, 3]).unwrap()).unwrap().dims(), &[2, 64]);
/// ```
#[derive(Clone, Debug)]
pub struct AttentionPool2d {
    positional_embedding: Param,
    q_proj: Linear,
    k_proj: Linear,
    v_proj: Linear,
    c_proj: Linear,
    heads: usize,
    c: usize,
    h: usize,
    w: usize,
}

impl AttentionPool2d {
    /// Pools `[B, channels, h, w]` maps to `[B, out_dim]` with `heads` attention heads
    /// (`channels` must be divisible by `heads`).
    pub fn new(
        vb: &VarBuilder,
        channels: usize,
        h: usize,
        w: usize,
        heads: usize,
        out_dim: usize,
    ) -> Result<AttentionPool2d> {
        if channels == 0 || h == 0 || w == 0 || out_dim == 0 {
            return arg_err(
                "AttentionPool2d",
                "channels, map size and output size must be positive",
            );
        }
        if heads == 0 || !channels.is_multiple_of(heads) {
            return arg_err(
                "AttentionPool2d",
                format!("{channels} channels do not split into {heads} heads"),
            );
        }
        let positional_embedding = vb.param(
            "positional_embedding",
            &[1 + h * w, channels],
            Init::Normal {
                mean: 0.0,
                std: 1.0 / (channels as f32).sqrt(),
            },
        )?;
        Ok(AttentionPool2d {
            positional_embedding,
            q_proj: Linear::new(&vb.pp("q_proj"), channels, channels)?,
            k_proj: Linear::new(&vb.pp("k_proj"), channels, channels)?,
            v_proj: Linear::new(&vb.pp("v_proj"), channels, channels)?,
            c_proj: Linear::new(&vb.pp("c_proj"), channels, out_dim)?,
            heads,
            c: channels,
            h,
            w,
        })
    }

    /// The pooled features `[B, D]` and the attention weights `[B, heads, 1 + H·W]`.
    pub fn forward_with_weights(&self, x: &Tensor) -> Result<(Tensor, Tensor)> {
        if x.rank() != 4 || x.dims()[1] != self.c || x.dims()[2] != self.h || x.dims()[3] != self.w
        {
            return shape_err(
                "AttentionPool2d",
                format!(
                    "expects [B, {}, {}, {}], got {}",
                    self.c,
                    self.h,
                    self.w,
                    x.shape()
                ),
            );
        }
        let (b, c, nh) = (x.dims()[0], self.c, self.heads);
        let hw = self.h * self.w;
        let dh = c / nh;
        let tokens = x.reshape(&[b, c, hw])?.transpose(1, 2)?; // [B, HW, C]
        let mean = tokens.mean(&[1], true)?; // [B, 1, C]
        let t = Tensor::concat(&[&mean, &tokens], 1)?.add(&self.positional_embedding.value())?;
        let q = self.q_proj.forward(&t.narrow(1, 0, 1)?)?; // [B, 1, C]
        let k = self.k_proj.forward(&t)?; // [B, T, C]
        let v = self.v_proj.forward(&t)?;
        let split = |z: &Tensor, n: usize| z.reshape(&[b, n, nh, dh])?.transpose(1, 2); // [B, h, n, dh]
        let (qh, kh, vh) = (split(&q, 1)?, split(&k, 1 + hw)?, split(&v, 1 + hw)?);
        let scores = qh
            .matmul(&kh.transpose(2, 3)?)?
            .mul_scalar(1.0 / (dh as f32).sqrt())?; // [B, h, 1, T]
        let alpha = scores.softmax(3)?;
        let out = alpha.matmul(&vh)?.reshape(&[b, c])?; // [B, h, 1, dh] → [B, C]
        let y = self.c_proj.forward(&out)?;
        Ok((y, alpha.reshape(&[b, nh, 1 + hw])?))
    }
}

impl Module for AttentionPool2d {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        Ok(self.forward_with_weights(x)?.0)
    }
}
