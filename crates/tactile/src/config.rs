//! The `[tactile]` section of a policy config, the capabilities of each tactile encoder, and the
//! registry of encoders it names.
//!
//! The built-in encoders are `dual_branch` (PoCoDP3: the marker branch `F_contact` and the
//! pose-aware branch `F_pose` on the frozen estimator's `[T̂; c]`), `wo_pose_est` (the "w/o
//! PoseEst" ablation: a ResNet-18 on the tactile images in place of `F_pose`), `contact_only`
//! and `none`. Code outside this crate adds its own with [`register_tactile_encoder`]; its keys
//! go in `[tactile.params]`.
//!
//! What an encoder reads and gives is a [`TactileCapabilities`]: the policy derives from it which
//! streams the data set keeps, whether the frozen pose front end runs, and which fusions fit —
//! nothing above this crate compares encoder names.

use std::sync::{Arc, LazyLock};

use poco_tensor::VarBuilder;
use poco_tensor::registry::Registry;
use serde::{Deserialize, Serialize};

use crate::TactileEncoder;
use crate::encoder::{
    ContactOnlyEncoder, DualBranchEncoder, ImageFeatureEncoder, NoTactileEncoder,
};
use crate::error::{Result, TactileError};
use crate::image_encoder::{BackboneNorm, TactileImageEncoderConfig};
use crate::pose_estimator::{PoseEstimatorConfig, PoseLabelScale};

/// What a tactile encoder reads from each observation and which features it gives.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TactileCapabilities {
    /// Reads both fingers' marker fields (the contact branch).
    pub markers: bool,
    /// Reads both fingers' tactile images and encodes them itself (trained with the policy).
    pub images: bool,
    /// Reads `[T̂; c]` from the frozen pose front end ([`crate::PoseFrontEnd`]: the trained
    /// estimator and the SSIM contact gate, run on the images outside the network).
    pub pose_front_end: bool,
    /// Gives `F_pose` (or a feature in its place).
    pub pose_feature: bool,
    /// Gives `F_contact`.
    pub contact_feature: bool,
}

impl TactileCapabilities {
    /// PoCoDP3's dual-branch encoder: markers and the pose front end's `[T̂; c]` → `F_pose`,
    /// `F_contact`.
    pub const DUAL_BRANCH: Self = Self {
        markers: true,
        images: false,
        pose_front_end: true,
        pose_feature: true,
        contact_feature: true,
    };

    /// "w/o PoseEst": markers and the images (its own ResNet-18) → `F_pose`, `F_contact`.
    pub const WO_POSE_EST: Self = Self {
        markers: true,
        images: true,
        pose_front_end: false,
        pose_feature: true,
        contact_feature: true,
    };

    /// The marker branch only → `F_contact`.
    pub const CONTACT_ONLY: Self = Self {
        markers: true,
        images: false,
        pose_front_end: false,
        pose_feature: false,
        contact_feature: true,
    };

    /// No touch: reads and gives nothing.
    pub const NONE: Self = Self {
        markers: false,
        images: false,
        pose_front_end: false,
        pose_feature: false,
        contact_feature: false,
    };

    /// Whether the tactile images are read at all (by the encoder or by the front end).
    pub fn reads_images(&self) -> bool {
        self.images || self.pose_front_end
    }

    /// Whether the encoder gives any feature.
    pub fn gives_features(&self) -> bool {
        self.pose_feature || self.contact_feature
    }
}

/// Builds one kind of tactile encoder: what a registry entry is.
pub trait TactileEncoderFactory: Send + Sync {
    /// What the encoder built from `config` reads and gives.
    fn capabilities(&self, config: &TactileConfig) -> TactileCapabilities;

    /// Checks the encoder's own keys (`config.params` for a registered encoder) before
    /// anything is built; the shared keys are checked by [`TactileConfig::validate`].
    fn check(&self, config: &TactileConfig) -> Result<()> {
        no_params(config)
    }

    /// Builds the encoder, its parameters under `vb`.
    fn build(&self, config: &TactileConfig, vb: &VarBuilder) -> Result<Box<dyn TactileEncoder>>;
}

fn no_params(config: &TactileConfig) -> Result<()> {
    match config.params.keys().next() {
        None => Ok(()),
        Some(key) => Err(unfit(
            "tactile.params",
            format!(
                "the built-in encoder `{}` takes no parameters (got `{key}`)",
                config.encoder
            ),
        )),
    }
}

fn unfit(key: &str, message: impl Into<String>) -> TactileError {
    TactileError::Unfit {
        key: key.to_string(),
        message: message.into(),
    }
}

/// A built-in encoder: fixed capabilities and its constructor (built-ins take no parameters).
struct BuiltIn {
    name: &'static str,
    capabilities: TactileCapabilities,
    build: fn(&TactileConfig, &VarBuilder) -> Result<Box<dyn TactileEncoder>>,
}

impl TactileEncoderFactory for BuiltIn {
    fn capabilities(&self, _: &TactileConfig) -> TactileCapabilities {
        self.capabilities
    }

    fn build(&self, config: &TactileConfig, vb: &VarBuilder) -> Result<Box<dyn TactileEncoder>> {
        (self.build)(config, vb)
    }
}

fn build_dual_branch(config: &TactileConfig, vb: &VarBuilder) -> Result<Box<dyn TactileEncoder>> {
    let widths = config.marker_widths.clone();
    Ok(Box::new(DualBranchEncoder::new(
        vb,
        config.feature_dim,
        widths,
    )?))
}

fn build_wo_pose_est(config: &TactileConfig, vb: &VarBuilder) -> Result<Box<dyn TactileEncoder>> {
    let (dim, widths) = (config.feature_dim, config.marker_widths.clone());
    Ok(Box::new(ImageFeatureEncoder::new(
        vb,
        dim,
        widths,
        config.image_encoder(),
    )?))
}

fn build_contact_only(config: &TactileConfig, vb: &VarBuilder) -> Result<Box<dyn TactileEncoder>> {
    let widths = config.marker_widths.clone();
    Ok(Box::new(ContactOnlyEncoder::new(
        vb,
        config.feature_dim,
        widths,
    )?))
}

fn build_none(config: &TactileConfig, _: &VarBuilder) -> Result<Box<dyn TactileEncoder>> {
    Ok(Box::new(NoTactileEncoder::new(config.feature_dim)))
}

static ENCODERS: LazyLock<Registry<dyn TactileEncoderFactory>> = LazyLock::new(|| {
    let registry: Registry<dyn TactileEncoderFactory> = Registry::new("tactile encoder");
    let built_in = [
        BuiltIn {
            name: "dual_branch",
            capabilities: TactileCapabilities::DUAL_BRANCH,
            build: build_dual_branch,
        },
        BuiltIn {
            name: "wo_pose_est",
            capabilities: TactileCapabilities::WO_POSE_EST,
            build: build_wo_pose_est,
        },
        BuiltIn {
            name: "contact_only",
            capabilities: TactileCapabilities::CONTACT_ONLY,
            build: build_contact_only,
        },
        BuiltIn {
            name: "none",
            capabilities: TactileCapabilities::NONE,
            build: build_none,
        },
    ];
    for factory in built_in {
        // The built-in names are distinct and valid.
        let _ = registry.register(factory.name, Arc::new(factory));
    }
    registry
});

/// The registry of tactile encoders: the four built-ins, then whatever
/// [`register_tactile_encoder`] added.
pub fn tactile_encoders() -> &'static Registry<dyn TactileEncoderFactory> {
    &ENCODERS
}

/// Registers a tactile encoder that configs can name as `[tactile] encoder = "name"`.
pub fn register_tactile_encoder(name: &str, factory: Arc<dyn TactileEncoderFactory>) -> Result<()> {
    tactile_encoders()
        .register(name, factory)
        .map_err(|reason| TactileError::InvalidParameter {
            what: "tactile encoder registration",
            reason,
        })
}

/// Normalisation inside a ResNet-18.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NormKind {
    /// BatchNorm (torchvision).
    BatchNorm,
    /// GroupNorm with `group_channels` channels per group (robomimic / Diffusion Policy).
    GroupNorm,
}

/// The `[tactile]` section: the tactile encoder and, for encoders that use it, the pose
/// estimator's architecture (`poco train-pose` builds the estimator from these keys;
/// docs/configs.md).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TactileConfig {
    /// A registered encoder: `dual_branch` (default), `wo_pose_est`, `contact_only`, `none`,
    /// or one added by [`register_tactile_encoder`].
    pub encoder: String,
    /// Tactile image height and width in pixels; the data must match (default 84).
    pub image_size: usize,
    /// Channels of the ResNet-18's first stage (default 64, torchvision's).
    pub resnet_width: usize,
    /// ResNet normalisation: `batch_norm` or `group_norm` (default `batch_norm`).
    pub resnet_norm: NormKind,
    /// Channels per group when `resnet_norm = "group_norm"` (default 16).
    pub group_channels: usize,
    /// Attention-pooling heads; absent = one per 64 channels of the last feature map.
    pub attention_heads: Option<usize>,
    /// Size of `F_pose`, `F_contact` and each finger's image feature (default 64).
    pub feature_dim: usize,
    /// Widths of the per-marker layers of the contact branch; absent = `[64, 128, 256]`.
    pub marker_widths: Option<Vec<usize>>,
    /// Hidden width of the pose estimator's regression head (default 64).
    pub pose_head_hidden: usize,
    /// Pose-label scale: multiplier of the translation in metres (default 100).
    pub pose_translation_scale: f32,
    /// Pose-label scale: multiplier of the log map in radians (default 10).
    pub pose_rotation_scale: f32,
    /// Contact-gate margin below the lowest no-contact SSIM (default 0.01).
    pub contact_margin: f64,
    /// Keys of a registered encoder (the built-ins take none); left out of saved configs when
    /// empty.
    #[serde(skip_serializing_if = "toml::Table::is_empty")]
    pub params: toml::Table,
}

impl Default for TactileConfig {
    fn default() -> Self {
        Self {
            encoder: "dual_branch".into(),
            image_size: 84,
            resnet_width: 64,
            resnet_norm: NormKind::BatchNorm,
            group_channels: 16,
            attention_heads: None,
            feature_dim: 64,
            marker_widths: None,
            pose_head_hidden: 64,
            pose_translation_scale: 100.0,
            pose_rotation_scale: 10.0,
            contact_margin: 0.01,
            params: toml::Table::new(),
        }
    }
}

fn positive(key: &str, value: usize) -> Result<()> {
    if value == 0 {
        return Err(unfit(key, "must be at least 1"));
    }
    Ok(())
}

fn finite_positive(key: &str, value: f64) -> Result<()> {
    if !(value.is_finite() && value > 0.0) {
        return Err(unfit(
            key,
            format!("= {value}: must be a finite number > 0"),
        ));
    }
    Ok(())
}

/// Checks a list of layer widths: at least one, all ≥ 1 (`key` names it in the error).
pub fn check_widths(key: &str, widths: &Option<Vec<usize>>) -> Result<()> {
    if let Some(w) = widths
        && (w.is_empty() || w.contains(&0))
    {
        return Err(unfit(
            key,
            format!("= {w:?}: needs at least one width, all ≥ 1"),
        ));
    }
    Ok(())
}

/// Checks a ResNet-18's width and GroupNorm grouping (`section.resnet_width`,
/// `section.group_channels`).
pub fn check_resnet(
    section: &str,
    width: usize,
    norm: NormKind,
    group_channels: usize,
) -> Result<()> {
    positive(&format!("{section}.resnet_width"), width)?;
    if norm == NormKind::GroupNorm && (group_channels == 0 || !width.is_multiple_of(group_channels))
    {
        return Err(unfit(
            &format!("{section}.group_channels"),
            format!(
                "= {group_channels}: must divide resnet_width = {width} (every stage has a \
                 multiple of it)"
            ),
        ));
    }
    Ok(())
}

impl TactileConfig {
    /// The section naming `encoder`, with every other key at its default.
    pub fn of_encoder(encoder: &str) -> Self {
        Self {
            encoder: encoder.into(),
            ..Self::default()
        }
    }

    /// The registered factory of the encoder (an error naming `tactile.encoder` and the
    /// registered encoders otherwise).
    pub fn factory(&self) -> Result<Arc<dyn TactileEncoderFactory>> {
        tactile_encoders()
            .get(&self.encoder)
            .ok_or_else(|| unfit("tactile.encoder", tactile_encoders().unknown(&self.encoder)))
    }

    /// What the configured encoder reads and gives.
    pub fn capabilities(&self) -> Result<TactileCapabilities> {
        Ok(self.factory()?.capabilities(self))
    }

    /// The registered encoders that give `F_pose` with this section's other keys.
    pub fn pose_feature_encoders(&self) -> Vec<String> {
        tactile_encoders()
            .entries()
            .into_iter()
            .filter(|(_, f)| f.capabilities(self).pose_feature)
            .map(|(n, _)| n)
            .collect()
    }

    /// Checks every key the configured encoder uses (by its capabilities), then the encoder's
    /// own ([`TactileEncoderFactory::check`]); errors name the key (`tactile.image_size`).
    pub fn validate(&self) -> Result<()> {
        let factory = self.factory()?;
        let caps = factory.capabilities(self);
        if caps.gives_features() {
            positive("tactile.feature_dim", self.feature_dim)?;
            check_widths("tactile.marker_widths", &self.marker_widths)?;
        }
        if caps.pose_front_end && self.image_size < 11 {
            return Err(unfit(
                "tactile.image_size",
                format!(
                    "= {}: the contact gate's SSIM needs at least 11×11 images (its Gaussian \
                     window)",
                    self.image_size
                ),
            ));
        }
        if caps.reads_images() {
            if self.image_size < 8 {
                return Err(unfit(
                    "tactile.image_size",
                    format!("= {}: must be at least 8 pixels", self.image_size),
                ));
            }
            check_resnet(
                "tactile",
                self.resnet_width,
                self.resnet_norm,
                self.group_channels,
            )?;
            let channels = 8 * self.resnet_width;
            let heads = self.attention_heads.unwrap_or((channels / 64).max(1));
            if heads == 0 || !channels.is_multiple_of(heads) {
                return Err(unfit(
                    "tactile.attention_heads",
                    format!(
                        "= {heads}: must divide the {channels} channels of the last feature map \
                         (8 × resnet_width)"
                    ),
                ));
            }
            positive("tactile.pose_head_hidden", self.pose_head_hidden)?;
            finite_positive(
                "tactile.pose_translation_scale",
                f64::from(self.pose_translation_scale),
            )?;
            finite_positive(
                "tactile.pose_rotation_scale",
                f64::from(self.pose_rotation_scale),
            )?;
            if !(self.contact_margin.is_finite() && self.contact_margin >= 0.0) {
                return Err(unfit(
                    "tactile.contact_margin",
                    format!("= {}: must be a finite number ≥ 0", self.contact_margin),
                ));
            }
        }
        factory.check(self)
    }

    /// Validates, then builds the encoder under `vb`.
    pub fn build(&self, vb: &VarBuilder) -> Result<Box<dyn TactileEncoder>> {
        self.validate()?;
        self.factory()?.build(self, vb)
    }

    /// The image encoder these keys describe: the pose estimator's and the "w/o PoseEst"
    /// encoder's architecture.
    pub fn image_encoder(&self) -> TactileImageEncoderConfig {
        TactileImageEncoderConfig {
            image_size: [self.image_size, self.image_size],
            base_width: self.resnet_width,
            norm: match self.resnet_norm {
                NormKind::BatchNorm => BackboneNorm::BatchNorm,
                NormKind::GroupNorm => BackboneNorm::GroupNorm {
                    channels_per_group: self.group_channels,
                },
            },
            heads: self.attention_heads,
            feature_dim: self.feature_dim,
        }
    }

    /// The pose estimator these keys describe (`poco train-pose`).
    pub fn pose_estimator(&self) -> PoseEstimatorConfig {
        PoseEstimatorConfig {
            image: self.image_encoder(),
            head_hidden: self.pose_head_hidden,
            label_scale: PoseLabelScale {
                translation_per_metre: self.pose_translation_scale,
                rotation_per_radian: self.pose_rotation_scale,
            },
        }
    }
}
