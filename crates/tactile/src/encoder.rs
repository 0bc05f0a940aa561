//! The [`TactileEncoder`] trait and its built-in implementations: PoCoDP3's dual-branch
//! encoder, the "w/o PoseEst" ablation, contact only, and none. [`crate::TactileConfig`] picks
//! one by name from the registry ([`crate::tactile_encoders`]).

use poco_tensor::nn::Mode;
use poco_tensor::{Tensor, VarBuilder};

use crate::config::TactileCapabilities;
use crate::error::{Result, TactileError};
use crate::image_encoder::{TactileImageEncoder, TactileImageEncoderConfig};
use crate::markers::ContactBranch;
use crate::pose_branch::PoseBranch;

/// One batch of tactile observations (`B` = batch × observation steps), already tensors. Each
/// encoder reads what its [`TactileCapabilities`] name; the rest may be absent.
#[derive(Clone, Copy, Debug, Default)]
pub struct TactileInput<'a> {
    /// Marker inputs, left and right, `[B, M, 4]` each ([`crate::markers_to_tensor`]).
    pub markers: Option<(&'a Tensor, &'a Tensor)>,
    /// Tactile images in `[0, 1]`, left and right, `[B, 3, H, W]` each.
    pub images: Option<(&'a Tensor, &'a Tensor)>,
    /// The frozen pose front end's output ([`crate::PoseFrontEnd::pose_inputs`]): `T̂` in the
    /// estimator's label units `[B, 6]` (not yet masked) and the contact indicator `c` of
    /// eq. 4 `[B, 1]`.
    pub pose: Option<(&'a Tensor, &'a Tensor)>,
}

impl<'a> TactileInput<'a> {
    fn missing(encoder: &'static str, input: &'static str) -> TactileError {
        TactileError::MissingInput { encoder, input }
    }

    /// The marker inputs, or an error naming `encoder`.
    pub fn require_markers(&self, encoder: &'static str) -> Result<(&'a Tensor, &'a Tensor)> {
        self.markers
            .ok_or_else(|| Self::missing(encoder, "marker inputs"))
    }

    /// The tactile images, or an error naming `encoder`.
    pub fn require_images(&self, encoder: &'static str) -> Result<(&'a Tensor, &'a Tensor)> {
        self.images
            .ok_or_else(|| Self::missing(encoder, "tactile images"))
    }

    /// The pose front end's `[T̂; c]`, or an error naming `encoder`.
    pub fn require_pose(&self, encoder: &'static str) -> Result<(&'a Tensor, &'a Tensor)> {
        self.pose
            .ok_or_else(|| Self::missing(encoder, "pose inputs"))
    }
}

/// What a tactile encoder produces.
#[derive(Clone, Debug)]
pub struct TactileFeatures {
    /// The pose-aware feature `F_pose` `[B, d]` (or the image feature in its place).
    pub f_pose: Option<Tensor>,
    /// The contact-aware feature `F_contact` `[B, d]`.
    pub f_contact: Option<Tensor>,
}

/// Encodes both fingers' tactile observations into `F_pose` and/or `F_contact`.
pub trait TactileEncoder: Send + Sync {
    /// Encodes one batch; `mode` drives BatchNorm in trainable parts.
    fn encode(&self, input: &TactileInput<'_>, mode: Mode) -> Result<TactileFeatures>;
    /// Size of each feature.
    fn feature_dim(&self) -> usize;
    /// The config name of this encoder.
    fn name(&self) -> &'static str;
    /// What it reads and gives.
    fn capabilities(&self) -> TactileCapabilities;
}

/// PoCoDP3's dual-branch tactile encoder (Fig. 2b):
/// - contact-aware: markers → [`ContactBranch`] → `F_contact`;
/// - pose-aware: `[T̂; c]` from the frozen pose front end ([`crate::PoseFrontEnd`]: the trained
///   estimator of eqs. 1–2 on the images, the SSIM gate of eq. 4), `T̂` zeroed where `c = 0`
///   → [`PoseBranch`] → `F_pose`.
///
/// The estimator is trained on its own and frozen, so it runs outside the network, once per
/// observation (the data set caches its output); the two branches' MLPs train with the policy.
/// Parameters: `contact.*`, `pose.*`.
pub struct DualBranchEncoder {
    contact: ContactBranch,
    pose: PoseBranch,
    dim: usize,
}

impl DualBranchEncoder {
    /// Builds both branches (`widths`: the per-marker layers; `None` = `[64, 128, 256]`).
    pub fn new(vb: &VarBuilder, dim: usize, widths: Option<Vec<usize>>) -> Result<Self> {
        Ok(Self {
            contact: ContactBranch::with_widths(&vb.pp("contact"), dim, widths)?,
            pose: PoseBranch::new(&vb.pp("pose"), dim)?,
            dim,
        })
    }
}

impl TactileEncoder for DualBranchEncoder {
    fn encode(&self, input: &TactileInput<'_>, _mode: Mode) -> Result<TactileFeatures> {
        const NAME: &str = "dual_branch";
        let (l, r) = input.require_markers(NAME)?;
        let (t_hat, c) = input.require_pose(NAME)?;
        Ok(TactileFeatures {
            f_pose: Some(self.pose.forward(t_hat, c)?),
            f_contact: Some(self.contact.forward(l, r)?),
        })
    }

    fn feature_dim(&self) -> usize {
        self.dim
    }

    fn name(&self) -> &'static str {
        "dual_branch"
    }

    fn capabilities(&self) -> TactileCapabilities {
        TactileCapabilities::DUAL_BRANCH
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
    pub fn new(
        vb: &VarBuilder,
        dim: usize,
        widths: Option<Vec<usize>>,
        image: TactileImageEncoderConfig,
    ) -> Result<Self> {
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
            contact: ContactBranch::with_widths(&vb.pp("contact"), dim, widths)?,
            image: TactileImageEncoder::new(&vb.pp("image"), image)?,
            dim,
        })
    }
}

impl TactileEncoder for ImageFeatureEncoder {
    fn encode(&self, input: &TactileInput<'_>, mode: Mode) -> Result<TactileFeatures> {
        const NAME: &str = "wo_pose_est";
        let (l, r) = input.require_markers(NAME)?;
        let (li, ri) = input.require_images(NAME)?;
        let (f_image, _gate) = self.image.forward(li, ri, mode)?;
        Ok(TactileFeatures {
            f_pose: Some(f_image),
            f_contact: Some(self.contact.forward(l, r)?),
        })
    }

    fn feature_dim(&self) -> usize {
        self.dim
    }

    fn name(&self) -> &'static str {
        "wo_pose_est"
    }

    fn capabilities(&self) -> TactileCapabilities {
        TactileCapabilities::WO_POSE_EST
    }
}

/// Only the contact-aware branch: `F_contact`, no `F_pose`. Parameters `contact.*`.
pub struct ContactOnlyEncoder {
    contact: ContactBranch,
    dim: usize,
}

impl ContactOnlyEncoder {
    /// Builds the encoder.
    pub fn new(vb: &VarBuilder, dim: usize, widths: Option<Vec<usize>>) -> Result<Self> {
        Ok(Self {
            contact: ContactBranch::with_widths(&vb.pp("contact"), dim, widths)?,
            dim,
        })
    }
}

impl TactileEncoder for ContactOnlyEncoder {
    fn encode(&self, input: &TactileInput<'_>, _mode: Mode) -> Result<TactileFeatures> {
        let (l, r) = input.require_markers("contact_only")?;
        Ok(TactileFeatures {
            f_pose: None,
            f_contact: Some(self.contact.forward(l, r)?),
        })
    }

    fn feature_dim(&self) -> usize {
        self.dim
    }

    fn name(&self) -> &'static str {
        "contact_only"
    }

    fn capabilities(&self) -> TactileCapabilities {
        TactileCapabilities::CONTACT_ONLY
    }
}

/// No touch (DP3 and the DP baseline): reads nothing, gives nothing, has no parameters.
pub struct NoTactileEncoder {
    dim: usize,
}

impl NoTactileEncoder {
    /// The empty encoder (`dim` is the section's feature size, reported but unused).
    pub fn new(dim: usize) -> Self {
        Self { dim }
    }
}

impl TactileEncoder for NoTactileEncoder {
    fn encode(&self, _: &TactileInput<'_>, _: Mode) -> Result<TactileFeatures> {
        Ok(TactileFeatures {
            f_pose: None,
            f_contact: None,
        })
    }

    fn feature_dim(&self) -> usize {
        self.dim
    }

    fn name(&self) -> &'static str {
        "none"
    }

    fn capabilities(&self) -> TactileCapabilities {
        TactileCapabilities::NONE
    }
}
