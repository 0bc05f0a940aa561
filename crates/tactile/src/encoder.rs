//! The [`TactileEncoder`] trait and its three implementations: PoCoDP3's dual-branch encoder,
//! the "w/o PoseEst" ablation, and contact only.

use std::path::PathBuf;

use poco_tensor::nn::Mode;
use poco_tensor::{Tensor, VarBuilder, no_grad};

use crate::error::{Result, TactileError};
use crate::image_encoder::{BackboneNorm, TactileImageEncoder, TactileImageEncoderConfig};
use crate::markers::ContactBranch;
use crate::pose_branch::PoseBranch;
use crate::pose_estimator::PoseEstimator;

/// One batch of tactile observations (`B` = batch × observation steps), already tensors.
#[derive(Clone, Copy, Debug)]
pub struct TactileInput<'a> {
    /// Left finger images `[B, 3, H, W]` in `[0, 1]`.
    pub left_image: &'a Tensor,
    /// Right finger images `[B, 3, H, W]`.
    pub right_image: &'a Tensor,
    /// Left marker inputs `[B, M, 4]` ([`crate::markers_to_tensor`]).
    pub left_markers: &'a Tensor,
    /// Right marker inputs `[B, M, 4]`.
    pub right_markers: &'a Tensor,
    /// The contact indicator `c` of eq. 4 `[B, 1]`, from the SSIM gate ([`crate::ContactGate`]),
    /// computed per frame outside the network (it is not differentiable).
    pub contact: &'a Tensor,
}

/// What a tactile encoder produces.
#[derive(Clone, Debug)]
pub struct TactileFeatures {
    /// The pose-aware feature `F_pose` `[B, d]` (or the image feature in its place).
    pub f_pose: Option<Tensor>,
    /// The contact-aware feature `F_contact` `[B, d]`.
    pub f_contact: Option<Tensor>,
    /// The estimated pose `T̂_obj` `[B, 6]` in metres and radians, zero where `c = 0`
    /// (dual-branch only; for logging).
    pub pose: Option<Tensor>,
}

/// Encodes both fingers' tactile observations into `F_pose` and/or `F_contact`.
pub trait TactileEncoder: Send + Sync {
    /// Encodes one batch; `mode` drives BatchNorm in trainable parts.
    fn encode(&self, input: &TactileInput<'_>, mode: Mode) -> Result<TactileFeatures>;
    /// Size of each feature.
    fn feature_dim(&self) -> usize;
    /// The config name of this encoder.
    fn name(&self) -> &'static str;
}

/// PoCoDP3's dual-branch tactile encoder (Fig. 2b):
/// - contact-aware: markers → [`ContactBranch`] → `F_contact`;
/// - pose-aware: images → frozen [`PoseEstimator`] → `T̂_obj` (label units), zeroed where
///   `c = 0` → `[T̂; c]` → [`PoseBranch`] → `F_pose`.
///
/// The estimator always runs in evaluation mode without gradient (it is trained on its own and
/// frozen); the two branches' MLPs train with the policy. Parameters: `contact.*`,
/// `pose_estimator.*` (frozen), `pose.*`.
pub struct DualBranchEncoder {
    contact: ContactBranch,
    estimator: PoseEstimator,
    pose: PoseBranch,
    dim: usize,
}

impl DualBranchEncoder {
    /// Builds the encoder around an estimator already built under `vb.pp("pose_estimator")`
    /// (fresh or loaded), and freezes the estimator.
    pub fn new(vb: &VarBuilder, dim: usize, estimator: PoseEstimator) -> Result<Self> {
        estimator.freeze()?;
        Ok(Self {
            contact: ContactBranch::new(&vb.pp("contact"), dim)?,
            estimator,
            pose: PoseBranch::new(&vb.pp("pose"), dim)?,
            dim,
        })
    }

    /// Builds the encoder and loads the trained estimator saved in `dir`
    /// ([`PoseEstimator::save`]).
    pub fn with_checkpoint(vb: &VarBuilder, dim: usize, dir: &std::path::Path) -> Result<Self> {
        let estimator = PoseEstimator::load(dir, &vb.pp("pose_estimator"))?;
        Self::new(vb, dim, estimator)
    }

    /// The frozen estimator.
    pub fn estimator(&self) -> &PoseEstimator {
        &self.estimator
    }
}

impl TactileEncoder for DualBranchEncoder {
    fn encode(&self, input: &TactileInput<'_>, _mode: Mode) -> Result<TactileFeatures> {
        let f_contact = self
            .contact
            .forward(input.left_markers, input.right_markers)?;
        let scaled = no_grad(|| {
            self.estimator
                .forward_scaled(input.left_image, input.right_image, Mode::Eval)
        })?
        .detach();
        let f_pose = self.pose.forward(&scaled, input.contact)?;
        let unscale: Vec<f32> = self
            .estimator
            .config()
            .label_scale
            .unscale(&[1.0; 6])
            .to_vec();
        let pose = scaled
            .mul(input.contact)?
            .mul(&Tensor::from_vec(unscale, &[1, 6])?)?;
        Ok(TactileFeatures {
            f_pose: Some(f_pose),
            f_contact: Some(f_contact),
            pose: Some(pose),
        })
    }

    fn feature_dim(&self) -> usize {
        self.dim
    }

    fn name(&self) -> &'static str {
        "dual_branch"
    }
}

/// The "w/o PoseEst" ablation ("replaces the pose features with ResNet-encoded tactile image
/// features"): a fresh [`TactileImageEncoder`] (ResNet-18, attention pooling, gated fusion)
/// whose fused feature takes the place of `F_pose`, trained end to end with the policy, with
/// no pose supervision and no contact gate; the contact branch is unchanged.
/// Parameters: `contact.*`, `image.*`.
pub struct ImageFeatureEncoder {
    contact: ContactBranch,
    image: TactileImageEncoder,
    dim: usize,
}

impl ImageFeatureEncoder {
    /// Builds the encoder; `image.feature_dim` must equal `dim`.
    pub fn new(vb: &VarBuilder, dim: usize, image: TactileImageEncoderConfig) -> Result<Self> {
        if image.feature_dim != dim {
            return Err(TactileError::InvalidParameter {
                what: "w/o PoseEst encoder",
                reason: format!(
                    "image feature size {} must equal the feature size {dim}",
                    image.feature_dim
                ),
            });
        }
        Ok(Self {
            contact: ContactBranch::new(&vb.pp("contact"), dim)?,
            image: TactileImageEncoder::new(&vb.pp("image"), image)?,
            dim,
        })
    }
}

impl TactileEncoder for ImageFeatureEncoder {
    fn encode(&self, input: &TactileInput<'_>, mode: Mode) -> Result<TactileFeatures> {
        let f_contact = self
            .contact
            .forward(input.left_markers, input.right_markers)?;
        let (f_image, _gate) = self
            .image
            .forward(input.left_image, input.right_image, mode)?;
        Ok(TactileFeatures {
            f_pose: Some(f_image),
            f_contact: Some(f_contact),
            pose: None,
        })
    }

    fn feature_dim(&self) -> usize {
        self.dim
    }

    fn name(&self) -> &'static str {
        "without_pose_estimator"
    }
}

/// Only the contact-aware branch: `F_contact`, no `F_pose`. Parameters `contact.*`.
pub struct ContactOnlyEncoder {
    contact: ContactBranch,
    dim: usize,
}

impl ContactOnlyEncoder {
    /// Builds the encoder.
    pub fn new(vb: &VarBuilder, dim: usize) -> Result<Self> {
        Ok(Self {
            contact: ContactBranch::new(&vb.pp("contact"), dim)?,
            dim,
        })
    }
}

impl TactileEncoder for ContactOnlyEncoder {
    fn encode(&self, input: &TactileInput<'_>, _mode: Mode) -> Result<TactileFeatures> {
        Ok(TactileFeatures {
            f_pose: None,
            f_contact: Some(
                self.contact
                    .forward(input.left_markers, input.right_markers)?,
            ),
            pose: None,
        })
    }

    fn feature_dim(&self) -> usize {
        self.dim
    }

    fn name(&self) -> &'static str {
        "contact_only"
    }
}

/// Which tactile encoder to build, by name.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, tag = "kind", rename_all = "snake_case")]
pub enum TactileEncoderConfig {
    /// [`DualBranchEncoder`] with the trained estimator saved in `pose_checkpoint`.
    DualBranch {
        /// Feature size (default 64).
        #[serde(default = "default_dim")]
        dim: usize,
        /// Directory written by [`PoseEstimator::save`] (`poco train-pose --out`).
        pose_checkpoint: PathBuf,
    },
    /// [`ImageFeatureEncoder`] ("w/o PoseEst").
    WithoutPoseEstimator {
        /// Feature size (default 64).
        #[serde(default = "default_dim")]
        dim: usize,
        /// The image encoder (default: ResNet-18 at 84 px with GroupNorm, 16 channels per
        /// group, as Diffusion Policy uses for image encoders trained end to end).
        #[serde(default = "default_end_to_end_image")]
        image: TactileImageEncoderConfig,
    },
    /// [`ContactOnlyEncoder`].
    ContactOnly {
        /// Feature size (default 64).
        #[serde(default = "default_dim")]
        dim: usize,
    },
}

fn default_dim() -> usize {
    64
}

fn default_end_to_end_image() -> TactileImageEncoderConfig {
    TactileImageEncoderConfig {
        norm: BackboneNorm::GroupNorm {
            channels_per_group: 16,
        },
        ..TactileImageEncoderConfig::default()
    }
}

impl TactileEncoderConfig {
    /// Builds the encoder under `vb` (loading the pose checkpoint for the dual branch).
    pub fn build(&self, vb: &VarBuilder) -> Result<Box<dyn TactileEncoder>> {
        Ok(match self {
            TactileEncoderConfig::DualBranch {
                dim,
                pose_checkpoint,
            } => Box::new(DualBranchEncoder::with_checkpoint(
                vb,
                *dim,
                pose_checkpoint,
            )?),
            TactileEncoderConfig::WithoutPoseEstimator { dim, image } => {
                Box::new(ImageFeatureEncoder::new(vb, *dim, image.clone())?)
            }
            TactileEncoderConfig::ContactOnly { dim } => {
                Box::new(ContactOnlyEncoder::new(vb, *dim)?)
            }
        })
    }
}
