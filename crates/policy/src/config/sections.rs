//! The sections of a [`super::PolicyConfig`] that belong to the policy rather than to one
//! component: horizons, actions, the DP image encoder, the state encoder and sampling. The
//! components' own sections (`[point_cloud]`, `[tactile]`, `[fusion]`, `[denoiser]`,
//! `[generator]`) live in their crates. Every default lives in the section's `Default` impl.

use serde::{Deserialize, Serialize};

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
    /// poses: [`crate::inputs::PRIVILEGED_DIM`] values). The state-oracle config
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

/// Sampling at inference time.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SamplingConfig {
    /// Denoising steps per chunk; absent = the generator's paper default (100 DDPM, 15 DDIM,
    /// 5 reference-guided, 5 flow matching). `poco eval --steps` overrides it.
    pub steps: Option<usize>,
}
