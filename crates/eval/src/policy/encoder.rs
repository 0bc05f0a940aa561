//! The observation encoder: each observation step → one feature vector, flattened over the `To`
//! steps into the denoiser's condition (docs/methods.md §6).
//!
//! Per step: point cloud → `F_pc` (DP3 PointNet); tactile → `F_pose` and/or `F_contact`;
//! fusion → `F_fus` (plus the attention weights α for contact attention); state → 64 (DP3's MLP)
//! or the normalised state itself (DP); the DP baseline replaces points and touch by one
//! robomimic image encoder per camera. The step feature is `[fused; state]`, and the condition
//! `[step_0; …; step_{To−1}]` (256 for PoCoDP3 and DP3: To = 2 × (64 + 64)).
//!
//! Parameter names follow DP3's policy where DP3 has the part (`obs_encoder.extractor.*`,
//! `obs_encoder.state_mlp.*`); the rest sit beside them (`obs_encoder.tactile.*`,
//! `obs_encoder.fusion.*`, `obs_encoder.rgb.{front,wrist}.*`).

use poco_fusion::{FeatureKind, Features, Fusion, FusionConfig as FusionBuild};
use poco_pointcloud::{
    PointCloudEncoder, PointNetConfig, PointNetEncoder, PointNetVariant, StateMlp,
};
use poco_tactile::{
    BackboneNorm, ContactBranch, PoseBranch, TactileImageEncoder, TactileImageEncoderConfig,
};
use poco_tensor::nn::{Linear, Mode, Module, ResNet18, ResNetConfig, ResNetNorm, SpatialSoftmax};
use poco_tensor::{Tensor, VarBuilder};

use crate::config::{
    Camera, FusionKind, ImageEncoderKind, NormKind, PointCloudEncoderKind, PolicyConfig,
    StateEncoderKind, TactileEncoderKind,
};
use crate::dataset::ObsBatch;
use crate::error::{EvalError, Result};

/// The tactile part, as the config picks it (one per policy, so variant sizes do not matter).
#[allow(clippy::large_enum_variant)]
enum TactileStack {
    /// Marker branch + pose MLP on the (precomputed) frozen estimator's `[T̂; c]`.
    DualBranch {
        contact: ContactBranch,
        pose: PoseBranch,
    },
    /// Marker branch + a fresh image encoder in place of `F_pose`.
    WoPoseEst {
        contact: ContactBranch,
        image: TactileImageEncoder,
    },
    /// Marker branch only.
    ContactOnly { contact: ContactBranch },
    /// No touch.
    None,
}

/// robomimic's `VisualCore` for one camera: ResNet-18 (GroupNorm) → spatial softmax → Linear.
struct ImageEncoder {
    backbone: ResNet18,
    pool: SpatialSoftmax,
    linear: Linear,
    keypoints: usize,
}

/// Crops `[N, 3, s, s]` images to `[N, 3, c, c]` at `offsets[n]` (row, column) per image.
fn crop_images(images: &Tensor, crop: usize, offsets: &[(usize, usize)]) -> Result<Tensor> {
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

impl ImageEncoder {
    fn new(vb: &VarBuilder, config: &crate::config::ImageConfig) -> Result<Self> {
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

    fn forward(&self, images: &Tensor, mode: Mode) -> Result<Tensor> {
        let n = images.dims()[0];
        let maps = self.backbone.features(images, mode)?;
        let kp = self
            .pool
            .forward(&maps)?
            .reshape(&[n, 2 * self.keypoints])?;
        Ok(self.linear.forward(&kp)?)
    }
}

enum StateEncoder {
    Mlp(StateMlp),
    Identity,
}

/// What the encoder produces for one batch.
#[derive(Clone, Debug)]
pub struct EncodedObs {
    /// The denoiser's condition `[B, To · step_dim]`.
    pub condition: Tensor,
    /// The contact-attention weights `(α_pc, α_pose)` per observation step `[B·To, 2]`.
    pub attention: Option<Tensor>,
}

/// Observation steps → the denoiser's condition.
pub struct ObservationEncoder {
    point_cloud: Option<PointNetEncoder>,
    tactile: TactileStack,
    cameras: Vec<ImageEncoder>,
    crop: Option<usize>,
    state: StateEncoder,
    fusion: Option<Box<dyn Fusion>>,
    step_dim: usize,
    obs_steps: usize,
}

impl ObservationEncoder {
    /// Builds every part's parameters under `vb` (`obs_encoder.*`).
    pub fn new(vb: &VarBuilder, config: &PolicyConfig) -> Result<Self> {
        let pc = &config.point_cloud;
        let point_cloud = if pc.encoder == PointCloudEncoderKind::Dp3 {
            let mut net = if pc.color {
                PointNetConfig::xyzrgb()
            } else {
                PointNetConfig {
                    variant: PointNetVariant::Xyz,
                    ..PointNetConfig::default()
                }
            };
            net.out_dim = pc.out_dim;
            net.widths = pc.widths.clone();
            Some(PointNetEncoder::new(&vb.pp("extractor"), net)?)
        } else {
            None
        };
        let t = &config.tactile;
        let tv = vb.pp("tactile");
        let contact = || {
            ContactBranch::with_widths(&tv.pp("contact"), t.feature_dim, t.marker_widths.clone())
        };
        let tactile = match t.encoder {
            TactileEncoderKind::DualBranch => TactileStack::DualBranch {
                contact: contact()?,
                pose: PoseBranch::new(&tv.pp("pose"), t.feature_dim)?,
            },
            TactileEncoderKind::WoPoseEst => TactileStack::WoPoseEst {
                contact: contact()?,
                image: TactileImageEncoder::new(&tv.pp("image"), image_encoder_config(config))?,
            },
            TactileEncoderKind::ContactOnly => TactileStack::ContactOnly {
                contact: contact()?,
            },
            TactileEncoderKind::None => TactileStack::None,
        };
        let mut cameras = Vec::new();
        if config.image.encoder == ImageEncoderKind::Resnet18 {
            for camera in &config.image.cameras {
                let name = match camera {
                    Camera::Front => "front",
                    Camera::Wrist => "wrist",
                };
                cameras.push(ImageEncoder::new(&vb.pp("rgb").pp(name), &config.image)?);
            }
        }
        let state_in = poco_data::STATE_DIM
            + if config.state.privileged {
                crate::dataset::PRIVILEGED_DIM
            } else {
                0
            };
        let (state, state_dim) = match config.state.encoder {
            StateEncoderKind::Mlp => (
                StateEncoder::Mlp(StateMlp::new(
                    &vb.pp("state_mlp"),
                    state_in,
                    config.state.hidden,
                    config.state.out_dim,
                )?),
                config.state.out_dim,
            ),
            StateEncoderKind::Identity => (StateEncoder::Identity, state_in),
        };
        let d = t.feature_dim;
        let (fusion, fused_dim): (Option<Box<dyn Fusion>>, usize) = match config.fusion.kind {
            FusionKind::ContactAttention => {
                let f = FusionBuild::ContactAttention { dim: d }.build(&vb.pp("fusion"))?;
                let out = f.out_dim();
                (Some(f), out)
            }
            FusionKind::Concat => (
                Some(
                    FusionBuild::Concat {
                        dim: d,
                        parts: vec![FeatureKind::PointCloud, FeatureKind::Pose],
                    }
                    .build(&vb.pp("fusion"))?,
                ),
                2 * d,
            ),
            FusionKind::ConcatContact => {
                let parts = if t.has_pose_feature() {
                    vec![
                        FeatureKind::PointCloud,
                        FeatureKind::Pose,
                        FeatureKind::Contact,
                    ]
                } else {
                    vec![FeatureKind::PointCloud, FeatureKind::Contact]
                };
                let n = parts.len();
                (
                    Some(FusionBuild::Concat { dim: d, parts }.build(&vb.pp("fusion"))?),
                    n * d,
                )
            }
            FusionKind::None => {
                let vision = if point_cloud.is_some() {
                    pc.out_dim
                } else {
                    cameras.len() * config.image.feature_dim
                };
                (None, vision)
            }
        };
        Ok(Self {
            point_cloud,
            tactile,
            cameras,
            crop: config.image.crop,
            state,
            fusion,
            step_dim: fused_dim + state_dim,
            obs_steps: config.horizon.obs_steps,
        })
    }

    /// Size of one step's feature.
    pub fn step_dim(&self) -> usize {
        self.step_dim
    }

    /// Size of the condition: `To · step_dim`.
    pub fn condition_dim(&self) -> usize {
        self.obs_steps * self.step_dim
    }

    /// Encodes `B · To` observation steps (`mode` drives BatchNorm in trainable ResNets;
    /// camera images, when cropped, take the centred window).
    pub fn encode(&self, obs: &ObsBatch, mode: Mode) -> Result<EncodedObs> {
        self.encode_with(obs, mode, None)
    }

    /// [`ObservationEncoder::encode`] for training: camera images, when cropped, take a
    /// random window each, drawn from `rng`.
    pub fn encode_train(&self, obs: &ObsBatch, rng: &mut poco_tensor::Rng) -> Result<EncodedObs> {
        self.encode_with(obs, Mode::Train, Some(rng))
    }

    fn encode_with(
        &self,
        obs: &ObsBatch,
        mode: Mode,
        mut crop_rng: Option<&mut poco_tensor::Rng>,
    ) -> Result<EncodedObs> {
        if obs.steps != self.obs_steps {
            return Err(EvalError::Input {
                what: "observation batch",
                message: format!(
                    "{} observation steps, the policy takes {}",
                    obs.steps, self.obs_steps
                ),
            });
        }
        let missing = |what: &str| EvalError::Input {
            what: "observation batch",
            message: format!("{what} missing from the batch"),
        };
        let f_pc = match &self.point_cloud {
            Some(net) => Some(net.encode(obs.points.as_ref().ok_or_else(|| missing("points"))?)?),
            None => None,
        };
        let markers = || obs.markers.as_ref().ok_or_else(|| missing("marker inputs"));
        let (f_pose, f_contact) = match &self.tactile {
            TactileStack::DualBranch { contact, pose } => {
                let (l, r) = markers()?;
                let (t_hat, c) = obs.pose.as_ref().ok_or_else(|| missing("pose inputs"))?;
                (Some(pose.forward(t_hat, c)?), Some(contact.forward(l, r)?))
            }
            TactileStack::WoPoseEst { contact, image } => {
                let (l, r) = markers()?;
                let (li, ri) = obs
                    .tactile_images
                    .as_ref()
                    .ok_or_else(|| missing("tactile images"))?;
                let (f_image, _gate) = image.forward(li, ri, mode)?;
                (Some(f_image), Some(contact.forward(l, r)?))
            }
            TactileStack::ContactOnly { contact } => {
                let (l, r) = markers()?;
                (None, Some(contact.forward(l, r)?))
            }
            TactileStack::None => (None, None),
        };
        let (fused, attention) = match (&self.fusion, &f_pc) {
            (Some(fusion), Some(f_pc)) => {
                let out = fusion.fuse(&Features {
                    f_pc,
                    f_pose: f_pose.as_ref(),
                    f_contact: f_contact.as_ref(),
                })?;
                (out.fused, out.attention)
            }
            (None, Some(f_pc)) => (f_pc.clone(), None),
            (None, None) if self.cameras.is_empty() => {
                // The state oracle: no vision at all, the (privileged) state alone.
                let state = match &self.state {
                    StateEncoder::Mlp(mlp) => mlp.forward(&obs.state)?,
                    StateEncoder::Identity => obs.state.clone(),
                };
                let condition = state.reshape(&[obs.batch, self.obs_steps * self.step_dim])?;
                return Ok(EncodedObs {
                    condition,
                    attention: None,
                });
            }
            (None, None) => {
                if obs.cameras.len() != self.cameras.len() {
                    return Err(missing("camera images"));
                }
                let mut feats = Vec::with_capacity(self.cameras.len());
                for (enc, images) in self.cameras.iter().zip(&obs.cameras) {
                    let input = match self.crop {
                        None => images.clone(),
                        Some(c) => {
                            let n = images.dims()[0];
                            let room = images.dims()[2].saturating_sub(c);
                            let offsets: Vec<(usize, usize)> = match crop_rng.as_deref_mut() {
                                Some(rng) => (0..n)
                                    .map(|_| {
                                        (rng.int_range(0, room + 1), rng.int_range(0, room + 1))
                                    })
                                    .collect(),
                                None => vec![(room / 2, room / 2); n],
                            };
                            crop_images(images, c, &offsets)?
                        }
                    };
                    feats.push(enc.forward(&input, mode)?);
                }
                let refs: Vec<&Tensor> = feats.iter().collect();
                (Tensor::concat(&refs, 1)?, None)
            }
            (Some(_), None) => return Err(missing("points")),
        };
        let state = match &self.state {
            StateEncoder::Mlp(mlp) => mlp.forward(&obs.state)?,
            StateEncoder::Identity => obs.state.clone(),
        };
        let step = Tensor::concat(&[&fused, &state], 1)?;
        if step.dims()[1] != self.step_dim {
            return Err(EvalError::Input {
                what: "observation encoder",
                message: format!(
                    "step feature has {} values, expected {}",
                    step.dims()[1],
                    self.step_dim
                ),
            });
        }
        let condition = step.reshape(&[obs.batch, self.obs_steps * self.step_dim])?;
        Ok(EncodedObs {
            condition,
            attention,
        })
    }
}

/// The image-encoder settings of the tactile section (the pose estimator's and the
/// "w/o PoseEst" encoder's architecture).
pub fn image_encoder_config(config: &PolicyConfig) -> TactileImageEncoderConfig {
    let t = &config.tactile;
    TactileImageEncoderConfig {
        image_size: [t.image_size, t.image_size],
        base_width: t.resnet_width,
        norm: match t.resnet_norm {
            NormKind::BatchNorm => BackboneNorm::BatchNorm,
            NormKind::GroupNorm => BackboneNorm::GroupNorm {
                channels_per_group: t.group_channels,
            },
        },
        heads: t.attention_heads,
        feature_dim: t.feature_dim,
    }
}
