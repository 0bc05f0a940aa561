//! The observation encoder: each observation step → one feature vector, flattened over the `To`
//! steps into the denoiser's condition (docs/methods.md §6).
//!
//! Per step: vision → `F_pc` (a [`PointCloudEncoder`] from `[point_cloud]`; or, for the DP
//! baseline, one [`DpImageEncoder`] per camera); touch → `F_pose` and/or `F_contact` (a
//! [`TactileEncoder`] from `[tactile]`); a [`Fusion`] from `[fusion]` → `F_fus` (plus the
//! attention weights α for contact attention); state → 64 (DP3's MLP) or the normalised state
//! itself (DP). The step feature is `[fused; state]`, and the condition
//! `[step_0; …; step_{To−1}]` (256 for PoCoDP3 and DP3: To = 2 × (64 + 64)).
//!
//! Every component is a trait object built by its own crate's config section; sizes come from
//! the traits ([`Fusion::out_dim`]), what each reads from its capabilities.
//!
//! Parameter names follow DP3's policy where DP3 has the part (`obs_encoder.extractor.*`,
//! `obs_encoder.state_mlp.*`); the rest sit beside them (`obs_encoder.tactile.*`,
//! `obs_encoder.fusion.*`, `obs_encoder.rgb.{front,wrist}.*`).

use poco_fusion::{Features, Fusion};
use poco_pointcloud::{PointCloudEncoder, StateMlp};
use poco_tactile::{TactileEncoder, TactileInput};
use poco_tensor::nn::Mode;
use poco_tensor::{Tensor, VarBuilder};

use super::image_encoder::{DpImageEncoder, crop_images};
use crate::config::validate::config_error;
use crate::config::{Camera, ImageEncoderKind, PolicyConfig, StateEncoderKind};
use crate::error::{EvalError, Result};
use crate::inputs::ObsBatch;

enum StateEncoder {
    Mlp(StateMlp),
    Identity,
}

impl StateEncoder {
    fn forward(&self, state: &Tensor) -> Result<Tensor> {
        Ok(match self {
            StateEncoder::Mlp(mlp) => mlp.forward(state)?,
            StateEncoder::Identity => state.clone(),
        })
    }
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
    point_cloud: Option<Box<dyn PointCloudEncoder>>,
    tactile: Box<dyn TactileEncoder>,
    cameras: Vec<DpImageEncoder>,
    crop: Option<usize>,
    state: StateEncoder,
    /// `None` only without any vision feature (the state oracle: the state alone).
    fusion: Option<Box<dyn Fusion>>,
    step_dim: usize,
    obs_steps: usize,
}

impl ObservationEncoder {
    /// Builds every part's parameters under `vb` (`obs_encoder.*`).
    pub fn new(vb: &VarBuilder, config: &PolicyConfig) -> Result<Self> {
        let point_cloud = config
            .point_cloud
            .build(&vb.pp("extractor"))
            .map_err(config_error)?;
        let tactile = config
            .tactile
            .build(&vb.pp("tactile"))
            .map_err(config_error)?;
        let mut cameras = Vec::new();
        if config.image.encoder == ImageEncoderKind::Resnet18 {
            for camera in &config.image.cameras {
                let name = match camera {
                    Camera::Front => "front",
                    Camera::Wrist => "wrist",
                };
                cameras.push(DpImageEncoder::new(&vb.pp("rgb").pp(name), &config.image)?);
            }
        }
        let state_in = poco_data::STATE_DIM
            + if config.state.privileged {
                crate::inputs::PRIVILEGED_DIM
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
        let inputs = config.fusion_inputs()?;
        let fusion = if inputs.vision_dim == 0 {
            None
        } else {
            Some(
                config
                    .fusion
                    .build(&inputs, &vb.pp("fusion"))
                    .map_err(config_error)?,
            )
        };
        let fused_dim = fusion.as_ref().map_or(0, |f| f.out_dim());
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

    /// The tactile encoder.
    pub fn tactile(&self) -> &dyn TactileEncoder {
        self.tactile.as_ref()
    }

    /// The fusion (`None` for a policy without vision, which conditions on the state alone).
    pub fn fusion(&self) -> Option<&dyn Fusion> {
        self.fusion.as_deref()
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

    /// The cameras' features side by side (the DP baseline's vision feature).
    fn camera_features(
        &self,
        obs: &ObsBatch,
        mode: Mode,
        mut crop_rng: Option<&mut poco_tensor::Rng>,
    ) -> Result<Tensor> {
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
                            .map(|_| (rng.int_range(0, room + 1), rng.int_range(0, room + 1)))
                            .collect(),
                        None => vec![(room / 2, room / 2); n],
                    };
                    crop_images(images, c, &offsets)?
                }
            };
            feats.push(enc.forward(&input, mode)?);
        }
        let refs: Vec<&Tensor> = feats.iter().collect();
        Ok(Tensor::concat(&refs, 1)?)
    }

    fn encode_with(
        &self,
        obs: &ObsBatch,
        mode: Mode,
        crop_rng: Option<&mut poco_tensor::Rng>,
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
        let Some(fusion) = &self.fusion else {
            // The state oracle: no vision at all, the (privileged) state alone.
            let state = self.state.forward(&obs.state)?;
            let condition = state.reshape(&[obs.batch, self.obs_steps * self.step_dim])?;
            return Ok(EncodedObs {
                condition,
                attention: None,
            });
        };
        let vision = match &self.point_cloud {
            Some(net) => net.encode(obs.points.as_ref().ok_or_else(|| missing("points"))?)?,
            None => self.camera_features(obs, mode, crop_rng)?,
        };
        let input = TactileInput {
            markers: obs.markers.as_ref().map(|(l, r)| (l, r)),
            images: obs.tactile_images.as_ref().map(|(l, r)| (l, r)),
            pose: obs.pose.as_ref().map(|(t, c)| (t, c)),
        };
        let touch = self.tactile.encode(&input, mode)?;
        let out = fusion.fuse(&Features {
            f_pc: &vision,
            f_pose: touch.f_pose.as_ref(),
            f_contact: touch.f_contact.as_ref(),
        })?;
        let state = self.state.forward(&obs.state)?;
        let step = Tensor::concat(&[&out.fused, &state], 1)?;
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
            attention: out.attention,
        })
    }
}

fn missing(what: &str) -> EvalError {
    EvalError::Input {
        what: "observation batch",
        message: format!("{what} missing from the batch"),
    }
}
