//! The tactile image encoder of the pose-aware branch (PoCoDP3 Sec. III-A, Fig. 2c): a shared
//! ResNet-18 backbone, attention pooling to one vector per finger, and the gated fusion of eq. 1.

use poco_tensor::nn::{AttentionPool2d, Mode, Module, ResNet18, ResNetConfig, ResNetNorm};
use poco_tensor::{Tensor, VarBuilder};

use crate::error::{Result, TactileError};
use crate::gated::GatedFusion;

/// Normalisation inside the ResNet backbone.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, rename_all = "snake_case", tag = "kind")]
pub enum BackboneNorm {
    /// BatchNorm (torchvision's ResNet-18).
    BatchNorm,
    /// GroupNorm with `channels_per_group` channels per group (Diffusion Policy's choice for
    /// image encoders trained end to end: 16).
    GroupNorm {
        /// Channels per group.
        channels_per_group: usize,
    },
}

/// Configuration of a [`TactileImageEncoder`].
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TactileImageEncoderConfig {
    /// Input image height and width in pixels (default 84 × 84, the simulated sensor; 224
    /// for the real one). The attention pooling's positional embedding depends on it.
    pub image_size: [usize; 2],
    /// Channels of the ResNet's first stage (default 64, ResNet-18's; the last feature map
    /// has 8× as many: 512).
    pub base_width: usize,
    /// Backbone normalisation (default BatchNorm).
    pub norm: BackboneNorm,
    /// Attention-pooling heads; `None` (default) for one head per 64 channels (8 at width 64).
    pub heads: Option<usize>,
    /// Size of each finger's feature `F_tac` and of the fused feature (default 64).
    pub feature_dim: usize,
}

impl Default for TactileImageEncoderConfig {
    fn default() -> Self {
        Self {
            image_size: [84, 84],
            base_width: 64,
            norm: BackboneNorm::BatchNorm,
            heads: None,
            feature_dim: 64,
        }
    }
}

impl TactileImageEncoderConfig {
    /// The attention heads in effect.
    pub fn heads_in_effect(&self) -> usize {
        self.heads.unwrap_or((8 * self.base_width / 64).max(1))
    }
}

/// Both fingers' tactile images → one fused feature `F_tac,fused` (eq. 1).
///
/// Each image `[B, 3, H, W]` goes through the same ResNet-18 (trained from scratch) to a
/// feature map `[B, 8w, H/32, W/32]` (512 × 3 × 3 at 84 px, 512 × 7 × 7 at 224 px), which
/// attention pooling (CLIP's `AttentionPool2d`: the mean token queries all positions) turns
/// into `F_tac,l`, `F_tac,r` `[B, d]`; the gated fusion mixes them.
///
/// Parameters: `backbone.*` (torchvision names: `conv1`, `bn1`, `layer1.0.conv1`, …),
/// `pool.*` (`positional_embedding`, `q_proj`, `k_proj`, `v_proj`, `c_proj`), `fusion.gate.*`.
pub struct TactileImageEncoder {
    backbone: ResNet18,
    pool: AttentionPool2d,
    fusion: GatedFusion,
    config: TactileImageEncoderConfig,
}

impl TactileImageEncoder {
    /// Builds the encoder under `vb`.
    pub fn new(vb: &VarBuilder, config: TactileImageEncoderConfig) -> Result<Self> {
        let [h, w] = config.image_size;
        if h == 0 || w == 0 || config.base_width == 0 || config.feature_dim == 0 {
            return Err(TactileError::InvalidParameter {
                what: "tactile image encoder config",
                reason: format!(
                    "image size {h}×{w}, base width {} and feature size {} must be positive",
                    config.base_width, config.feature_dim
                ),
            });
        }
        let norm = match config.norm {
            BackboneNorm::BatchNorm => ResNetNorm::BatchNorm,
            BackboneNorm::GroupNorm { channels_per_group } => {
                ResNetNorm::GroupNorm { channels_per_group }
            }
        };
        let backbone = ResNet18::new(
            &vb.pp("backbone"),
            ResNetConfig {
                in_channels: 3,
                base_width: config.base_width,
                norm,
                num_classes: None,
            },
        )?;
        let (fh, fw) = ResNet18::feature_map_size(h, w);
        let pool = AttentionPool2d::new(
            &vb.pp("pool"),
            backbone.out_channels(),
            fh,
            fw,
            config.heads_in_effect(),
            config.feature_dim,
        )?;
        let fusion = GatedFusion::new(&vb.pp("fusion"), config.feature_dim)?;
        Ok(Self {
            backbone,
            pool,
            fusion,
            config,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &TactileImageEncoderConfig {
        &self.config
    }

    fn check(&self, what: &'static str, x: &Tensor) -> Result<()> {
        let [h, w] = self.config.image_size;
        let d = x.dims();
        if d.len() != 4 || d[1] != 3 || d[2] != h || d[3] != w {
            return Err(TactileError::InvalidParameter {
                what,
                reason: format!("expected [B, 3, {h}, {w}] images, got {d:?}"),
            });
        }
        Ok(())
    }

    /// Per-finger features `(F_tac,l, F_tac,r)`, `[B, d]` each. Both fingers run through the
    /// shared backbone as one batch of `2B` images.
    pub fn finger_features(
        &self,
        left: &Tensor,
        right: &Tensor,
        mode: Mode,
    ) -> Result<(Tensor, Tensor)> {
        self.check("left tactile images", left)?;
        self.check("right tactile images", right)?;
        if left.dims() != right.dims() {
            return Err(TactileError::InvalidParameter {
                what: "tactile images",
                reason: format!("left {:?} and right {:?} differ", left.dims(), right.dims()),
            });
        }
        let b = left.dims()[0];
        let maps = self
            .backbone
            .features(&Tensor::concat(&[left, right], 0)?, mode)?;
        let pooled = self.pool.forward(&maps)?;
        Ok((pooled.narrow(0, 0, b)?, pooled.narrow(0, b, b)?))
    }

    /// `(F_tac,fused, g)`: the fused feature `[B, d]` and the gate `[B, d]` of eq. 1.
    pub fn forward(&self, left: &Tensor, right: &Tensor, mode: Mode) -> Result<(Tensor, Tensor)> {
        let (fl, fr) = self.finger_features(left, right, mode)?;
        self.fusion.forward(&fl, &fr)
    }
}

/// Stacks tactile images of one size into `[B, 3, H, W]` (their channel-major layout is already
/// the tensor's), checking sizes and values.
pub fn images_to_tensor(images: &[&poco_types::TactileImage]) -> Result<Tensor> {
    let Some(first) = images.first() else {
        return Err(TactileError::InvalidParameter {
            what: "tactile image batch",
            reason: "no images given".into(),
        });
    };
    let (w, h) = (first.width, first.height);
    let mut data = Vec::with_capacity(images.len() * 3 * w * h);
    for (i, img) in images.iter().enumerate() {
        if !img.is_consistent() || img.width != w || img.height != h {
            return Err(TactileError::InvalidParameter {
                what: "tactile image batch",
                reason: format!(
                    "image {i} is {}×{} with {} values; the batch is {w}×{h} (3·{w}·{h} values)",
                    img.width,
                    img.height,
                    img.data.len()
                ),
            });
        }
        if let Some(index) = img.data.iter().position(|v| !v.is_finite()) {
            return Err(TactileError::NonFinite {
                what: "tactile image",
                index,
            });
        }
        data.extend_from_slice(&img.data);
    }
    Ok(Tensor::from_vec(data, &[images.len(), 3, h, w])?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use poco_types::TactileImage;

    #[test]
    fn images_stack_channel_major_and_mismatches_are_named() {
        let a = TactileImage::filled(4, 2, 0.25);
        let mut b = TactileImage::filled(4, 2, 0.0);
        b.data[3 * 4 * 2 - 1] = 1.0; // last blue pixel
        let t = images_to_tensor(&[&a, &b]).unwrap();
        assert_eq!(t.dims(), &[2, 3, 2, 4]);
        assert_eq!(t.data()[47], 1.0);
        assert_eq!(t.data()[0], 0.25);
        let c = TactileImage::filled(3, 2, 0.0);
        assert!(images_to_tensor(&[&a, &c]).is_err());
        assert!(images_to_tensor(&[]).is_err());
    }
}
