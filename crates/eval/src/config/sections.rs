//! The sections of a [`super::PolicyConfig`] that describe the model: horizons, encoders,
//! fusion, denoiser and sampling. Every default lives in the section's `Default` impl.

use serde::{Deserialize, Serialize};

use poco_diffusion::unet::FilmMode;

/// How the network's actions are expressed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActionRepresentation {
    /// Absolute TCP targets in the base frame, normalised per dimension over the whole data
    /// set (Diffusion Policy's; default).
    #[default]
    Absolute,
    /// Each chunk relative to the TCP pose of the newest observation — translation `p_k − p`
    /// in the base frame, rotation `R⁻¹ R_k` as 6-D, gripper as is — normalised per chunk
    /// index and dimension, so the next few actions (small motions) get the normaliser's
    /// whole range instead of a slice of the workspace (docs/configs.md, "Action
    /// representation").
    Relative,
}

/// The action section.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ActionConfig {
    /// `absolute` (default) or `relative`.
    pub representation: ActionRepresentation,
}

impl ActionConfig {
    /// Whether this is the default (absolute) section, which saved configs leave out.
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }

    /// Whether chunks are relative to the newest observation's TCP pose.
    pub fn is_relative(&self) -> bool {
        self.representation == ActionRepresentation::Relative
    }
}

/// Observation and action horizons (docs/configs.md `[horizon]`: To = 2, H = 16, Ta = 8).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HorizonConfig {
    /// To, observation steps the policy conditions on (default 2).
    pub obs_steps: usize,
    /// H, predicted actions per chunk (default 16).
    pub prediction: usize,
    /// Ta, actions executed per chunk (default 8): predicted indices To−1 … To+Ta−2.
    pub action_steps: usize,
    /// Temporal ensembling (ACT) with this weight decay `m ≥ 0` instead of the receding
    /// horizon: a chunk is sampled at every control step and the executed action is the
    /// `exp(−m·i)`-weighted mean of every stored chunk's prediction for that step
    /// (`poco_eval::rollout::TemporalEnsemble`; docs/configs.md). Default: none (execute Ta
    /// actions per chunk). An execution choice like Ta: not part of the architecture.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub temporal_ensemble: Option<f32>,
}

impl Default for HorizonConfig {
    fn default() -> Self {
        Self {
            obs_steps: 2,
            prediction: 16,
            action_steps: 8,
            temporal_ensemble: None,
        }
    }
}

/// Which point-cloud encoder to use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PointCloudEncoderKind {
    /// DP3's PointNet (per-point MLP with LayerNorm, max-pool, projection): `F_pc`.
    Dp3,
    /// No point cloud (the image baseline).
    None,
}

/// The point-cloud encoder (docs/configs.md `[point_cloud]`).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PointCloudConfig {
    /// `dp3` or `none` (default `dp3`).
    pub encoder: PointCloudEncoderKind,
    /// Np, points per cloud; the data must have exactly this many (default 512).
    pub points: usize,
    /// Feed the RGB colour of each point too (DP3's XYZRGB encoder; default false).
    pub color: bool,
    /// Size of `F_pc` (default 64).
    pub out_dim: usize,
    /// Widths of the per-point layers; absent = DP3's (`[64, 128, 256]`, XYZRGB adds 512).
    pub widths: Option<Vec<usize>>,
}

impl Default for PointCloudConfig {
    fn default() -> Self {
        Self {
            encoder: PointCloudEncoderKind::Dp3,
            points: 512,
            color: false,
            out_dim: 64,
            widths: None,
        }
    }
}

/// Which tactile encoder to use (docs/methods.md §4–5).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TactileEncoderKind {
    /// PoCoDP3: contact-aware marker branch (`F_contact`) and pose-aware branch (frozen pose
    /// estimator → `[T̂; c]` → MLP → `F_pose`).
    DualBranch,
    /// Ablation "w/o PoseEst": a fresh ResNet-18 on the tactile images (attention pooling,
    /// gated fusion) in place of `F_pose`, trained end to end; the marker branch stays.
    WoPoseEst,
    /// The marker branch only (`F_contact`).
    ContactOnly,
    /// No touch (DP3 and DP baselines).
    None,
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

/// The tactile encoder and, for `dual_branch`, the pose estimator it loads (`poco train-pose`
/// builds the estimator from these keys).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TactileConfig {
    /// `dual_branch`, `wo_pose_est`, `contact_only` or `none` (default `dual_branch`).
    pub encoder: TactileEncoderKind,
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
}

impl Default for TactileConfig {
    fn default() -> Self {
        Self {
            encoder: TactileEncoderKind::DualBranch,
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
        }
    }
}

impl TactileConfig {
    /// Whether this encoder uses the tactile images.
    pub fn uses_images(&self) -> bool {
        matches!(
            self.encoder,
            TactileEncoderKind::DualBranch | TactileEncoderKind::WoPoseEst
        )
    }

    /// Whether this encoder produces `F_pose` (or the image feature in its place).
    pub fn has_pose_feature(&self) -> bool {
        self.uses_images()
    }

    /// Whether this encoder produces `F_contact`.
    pub fn has_contact_feature(&self) -> bool {
        self.encoder != TactileEncoderKind::None
    }
}

/// Which image encoder to use (the Diffusion Policy baseline).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ImageEncoderKind {
    /// robomimic's ResNet-18 (GroupNorm, no pooling head) → spatial softmax → Linear, per camera.
    Resnet18,
    /// No RGB images (default).
    None,
}

/// An RGB camera of the simulator.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Camera {
    /// The front (agent-view) camera.
    Front,
    /// The wrist (eye-in-hand) camera.
    Wrist,
}

/// The RGB image encoder of the DP baseline (robomimic's `VisualCore`: ResNet-18 with GroupNorm,
/// spatial softmax with 32 keypoints, Linear to 64; one encoder per camera).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ImageConfig {
    /// `resnet18` or `none` (default `none`).
    pub encoder: ImageEncoderKind,
    /// Cameras, each with its own encoder (default `["front", "wrist"]`).
    pub cameras: Vec<Camera>,
    /// Image height and width in pixels; the data must match (default 84).
    pub image_size: usize,
    /// Crop size: a random `crop × crop` window of each image while training, the centred one
    /// at inference (robomimic's `CropRandomizer`; Diffusion Policy crops 84 → 76); absent = no
    /// crop (default).
    pub crop: Option<usize>,
    /// Channels of the ResNet-18's first stage (default 64).
    pub resnet_width: usize,
    /// GroupNorm channels per group (default 16: robomimic's C/16 groups).
    pub group_channels: usize,
    /// Spatial-softmax keypoints (default 32).
    pub keypoints: usize,
    /// Feature size per camera (default 64).
    pub feature_dim: usize,
}

impl Default for ImageConfig {
    fn default() -> Self {
        Self {
            encoder: ImageEncoderKind::None,
            cameras: vec![Camera::Front, Camera::Wrist],
            image_size: 84,
            crop: None,
            resnet_width: 64,
            group_channels: 16,
            keypoints: 32,
            feature_dim: 64,
        }
    }
}

/// How the robot state enters the condition.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StateEncoderKind {
    /// DP3's state MLP: Linear(state, hidden) → ReLU → Linear(hidden, out_dim).
    Mlp,
    /// The normalised state itself (Diffusion Policy's low-dimensional observations).
    Identity,
}

/// The robot-state encoder.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StateConfig {
    /// `mlp` or `identity` (default `mlp`).
    pub encoder: StateEncoderKind,
    /// Hidden width of the MLP (default 64).
    pub hidden: usize,
    /// Output size of the MLP (default 64).
    pub out_dim: usize,
    /// Diagnostic only: append the simulator's privileged state to the robot state (the true
    /// in-hand pose label, the pads' contact flags, and the grasped object's and the fixture's
    /// poses: [`crate::dataset::PRIVILEGED_DIM`] values). The state-oracle config
    /// (configs/diagnostic/state-oracle.toml) uses it to test the action side of the pipeline
    /// without perception (default false; left out of saved configs when false, so the
    /// fingerprints of configs without it are unchanged).
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub privileged: bool,
}

impl Default for StateConfig {
    fn default() -> Self {
        Self {
            encoder: StateEncoderKind::Mlp,
            hidden: 64,
            out_dim: 64,
            privileged: false,
        }
    }
}

/// How the modality features are fused (docs/methods.md §6).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FusionKind {
    /// Contact-driven attention (eqs. 5–8): `F_contact` queries `[F̂_pc, F̂_pose]` → `F_fus`.
    ContactAttention,
    /// Ablation "w/o Attn": `[F_pc; F_pose]` (drops `F_contact` too).
    Concat,
    /// `[F_pc; F_pose; F_contact]` (`[F_pc; F_contact]` for the contact-only encoder): separates
    /// the two changes of "w/o Attn".
    ConcatContact,
    /// No fusion: the vision feature alone (DP3: `F_pc`; DP: the camera features).
    None,
}

/// The fusion of the modality features.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FusionConfig {
    /// `contact_attention`, `concat`, `concat_contact` or `none` (default `contact_attention`).
    pub kind: FusionKind,
}

impl Default for FusionConfig {
    fn default() -> Self {
        Self {
            kind: FusionKind::ContactAttention,
        }
    }
}

/// How many networks the reference-guided generator's two heads use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HeadNetworks {
    /// One U-Net with 2·Da outputs (`[Â_ref, ε̂]`): half the cost.
    One,
    /// Two U-Nets, `A_ref^θ` and `ε_θ`, as the paper names them.
    Two,
}

/// The conditional 1-D U-Net (docs/methods.md §1).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DenoiserConfig {
    /// Channels per level (default DP3's `[512, 1024, 2048]`); H must be divisible by
    /// 2^(levels−1).
    pub down_dims: Vec<usize>,
    /// Convolution kernel size, odd (default 5).
    pub kernel_size: usize,
    /// Sinusoidal step-embedding size, even (default 128).
    pub step_embed_dim: usize,
    /// GroupNorm groups; every entry of `down_dims` must be divisible by it (default 8).
    pub n_groups: usize,
    /// FiLM: `scale_bias` (h·scale + bias) or `bias` (default `scale_bias`).
    pub film: FilmMode,
    /// Reference-guided only: `one` U-Net with 2·Da outputs or `two` networks (default `one`).
    pub networks: HeadNetworks,
}

impl Default for DenoiserConfig {
    fn default() -> Self {
        Self {
            down_dims: vec![512, 1024, 2048],
            kernel_size: 5,
            step_embed_dim: 128,
            n_groups: 8,
            film: FilmMode::ScaleBias,
            networks: HeadNetworks::One,
        }
    }
}

/// Sampling at inference time.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SamplingConfig {
    /// Denoising steps per chunk; absent = the generator's paper default (100 DDPM, 15 DDIM,
    /// 5 reference-guided, 5 flow matching). `poco eval --steps` overrides it.
    pub steps: Option<usize>,
}
