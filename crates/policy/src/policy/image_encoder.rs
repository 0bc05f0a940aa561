//! The Diffusion Policy baseline's image encoder: robomimic's `VisualCore` per camera —
//! ResNet-18 with GroupNorm and no pooling head → spatial softmax (32 keypoints) → Linear to 64
//! — with robomimic's crop randomiser (a random crop while training, the centred one at
//! inference; docs/configs.md, `[image]`).

use poco_tensor::nn::{Linear, Mode, Module, ResNet18, ResNetConfig, ResNetNorm, SpatialSoftmax};
use poco_tensor::{Tensor, VarBuilder};

use crate::error::Result;

/// robomimic's `VisualCore` for one camera: ResNet-18 (GroupNorm) → spatial softmax → Linear.
pub struct DpImageEncoder {
    backbone: ResNet18,
    pool: SpatialSoftmax,
    linear: Linear,
    keypoints: usize,
}

/// Crops `[N, 3, s, s]` images to `[N, 3, c, c]` at `offsets[n]` (row, column) per image.
pub fn crop_images(images: &Tensor, crop: usize, offsets: &[(usize, usize)]) -> Result<Tensor> {
    let d = images.dims();
    let (n, s) = (d[0], d[2]);
    let data = images.data();
    let mut out = Vec::with_capacity(n * 3 * crop * crop);
    for (i, &(r0, c0)) in offsets.iter().enumerate().take(n) {
        for ch in 0..3 {
            let plane = &data[(i * 3 + ch) * s * s..(i * 3 + ch + 1) * s * s];
            for r in r0..r0 + crop {
                out.extend_from_slice(&plane[r * s + c0..r * s + c0 + crop]);
            }
        }
    }
    Ok(Tensor::from_vec(out, &[n, 3, crop, crop])?)
}

impl DpImageEncoder {
    /// Builds the encoder's parameters under `vb` (`backbone.*`, `pool.*`, `linear.*`).
    pub fn new(vb: &VarBuilder, config: &crate::config::ImageConfig) -> Result<Self> {
        let backbone = ResNet18::new(
            &vb.pp("backbone"),
            ResNetConfig {
                in_channels: 3,
                base_width: config.resnet_width,
                norm: ResNetNorm::GroupNorm {
                    channels_per_group: config.group_channels,
                },
                num_classes: None,
            },
        )?;
        let input = config.crop.unwrap_or(config.image_size);
        let (h, w) = ResNet18::feature_map_size(input, input);
        let pool = SpatialSoftmax::new(
            &vb.pp("pool"),
            backbone.out_channels(),
            h,
            w,
            config.keypoints,
            1.0,
            false,
        )?;
        let linear = Linear::new(&vb.pp("linear"), 2 * config.keypoints, config.feature_dim)?;
        Ok(Self {
            backbone,
            pool,
            linear,
            keypoints: config.keypoints,
        })
    }

    /// `[N, 3, s, s]` images in `[−1, 1]` → `[N, feature_dim]` features (`mode` drives
    /// nothing here: GroupNorm has no running statistics).
    pub fn forward(&self, images: &Tensor, mode: Mode) -> Result<Tensor> {
        let n = images.dims()[0];
        let maps = self.backbone.features(images, mode)?;
        let kp = self
            .pool
            .forward(&maps)?
            .reshape(&[n, 2 * self.keypoints])?;
        Ok(self.linear.forward(&kp)?)
    }
}
