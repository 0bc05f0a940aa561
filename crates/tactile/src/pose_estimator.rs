//! The in-hand pose estimator (PoCoDP3 Sec. III-A, eqs. 1–2): tactile images of both fingers →
//! the object's 6-D pose in the gripper frame, `T̂_obj = [t; log q]`.

use std::path::{Path, PathBuf};

use poco_tensor::nn::{Linear, Mode, Module};
use poco_tensor::{Param, ParamKind, ParamStore, Tensor, VarBuilder, no_grad};

use crate::error::{Result, TactileError};
use crate::image_encoder::{TactileImageEncoder, TactileImageEncoderConfig};

/// File names of a saved estimator inside its directory.
pub const WEIGHTS_FILE: &str = "pose_estimator.safetensors";
/// The configuration file beside the weights.
pub const CONFIG_FILE: &str = "pose_estimator.json";

/// How labels are scaled before the regression loss, so that metres and radians weigh
/// comparably: `scaled = [t · translation_per_metre; log q · rotation_per_radian]`.
///
/// Defaults 100 per metre and 10 per radian of the log map: 1 cm of translation weighs as much
/// as 0.1 of log map, i.e. a rotation of 0.2 rad (11.5°, full angle); 1 mm as 1.15°.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PoseLabelScale {
    /// Multiplier of the translation (metres) (default 100).
    pub translation_per_metre: f32,
    /// Multiplier of the log map (radians, half angle) (default 10).
    pub rotation_per_radian: f32,
}

impl Default for PoseLabelScale {
    fn default() -> Self {
        Self {
            translation_per_metre: 100.0,
            rotation_per_radian: 10.0,
        }
    }
}

impl PoseLabelScale {
    fn factors(&self) -> [f32; 6] {
        let (t, r) = (self.translation_per_metre, self.rotation_per_radian);
        [t, t, t, r, r, r]
    }

    /// A pose vector in label units.
    pub fn scale(&self, pose: &[f32; 6]) -> [f32; 6] {
        let f = self.factors();
        std::array::from_fn(|k| pose[k] * f[k])
    }

    /// A label back in metres and radians.
    pub fn unscale(&self, label: &[f32; 6]) -> [f32; 6] {
        let f = self.factors();
        std::array::from_fn(|k| label[k] / f[k])
    }

    fn validate(&self) -> Result<()> {
        let ok = |v: f32| v.is_finite() && v > 0.0;
        if ok(self.translation_per_metre) && ok(self.rotation_per_radian) {
            Ok(())
        } else {
            Err(TactileError::InvalidParameter {
                what: "pose label scale",
                reason: format!("both factors must be finite and > 0, got {self:?}"),
            })
        }
    }
}

/// Configuration of a [`PoseEstimator`].
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PoseEstimatorConfig {
    /// The image encoder (ResNet-18 + attention pooling + gated fusion).
    pub image: TactileImageEncoderConfig,
    /// Hidden width of the regression head `f_pose` (default 64).
    pub head_hidden: usize,
    /// Label scaling.
    pub label_scale: PoseLabelScale,
}

impl Default for PoseEstimatorConfig {
    fn default() -> Self {
        Self {
            image: TactileImageEncoderConfig::default(),
            head_hidden: 64,
            label_scale: PoseLabelScale::default(),
        }
    }
}

/// One supervised batch: both fingers' images, the true pose (metres and radians, the 6-D
/// vector `[t; log q]` of [`crate::pose_to_vector`]) and a mask of the samples that count
/// (1 = in contact, 0 = ignored, as the pose is only estimated under contact).
#[derive(Clone, Debug)]
pub struct PoseBatch {
    /// Left images `[B, 3, H, W]`.
    pub left: Tensor,
    /// Right images `[B, 3, H, W]`.
    pub right: Tensor,
    /// True poses `[B, 6]`, metres and radians.
    pub target: Tensor,
    /// Sample mask `[B, 1]` of zeros and ones.
    pub mask: Tensor,
}

/// The estimator: [`TactileImageEncoder`] → `F_tac,fused` → regression head
/// `Linear(d, hidden) → ReLU → Linear(hidden, 6)` → `T̂_obj` in label units (eq. 2).
///
/// Parameters `encoder.*` and `head.0.*`, `head.2.*` under the builder's prefix. Trained on its
/// own ([`crate::PoseTrainer`]), saved with [`PoseEstimator::save`] and loaded frozen inside the
/// policy ([`PoseEstimator::load`] + [`PoseEstimator::freeze`]).
pub struct PoseEstimator {
    encoder: TactileImageEncoder,
    head_hidden: Linear,
    head_out: Linear,
    config: PoseEstimatorConfig,
    store: ParamStore,
    prefix: String,
}

impl PoseEstimator {
    /// Builds a fresh (untrained) estimator under `vb`.
    pub fn new(vb: &VarBuilder, config: PoseEstimatorConfig) -> Result<Self> {
        config.label_scale.validate()?;
        if config.head_hidden == 0 {
            return Err(TactileError::InvalidParameter {
                what: "pose estimator config",
                reason: "head_hidden must be positive".into(),
            });
        }
        let encoder = TactileImageEncoder::new(&vb.pp("encoder"), config.image.clone())?;
        let d = config.image.feature_dim;
        let head = vb.pp("head");
        Ok(Self {
            encoder,
            head_hidden: Linear::new(&head.pp(0), d, config.head_hidden)?,
            head_out: Linear::new(&head.pp(2), config.head_hidden, 6)?,
            config,
            store: vb.store().clone(),
            prefix: vb.prefix().to_string(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &PoseEstimatorConfig {
        &self.config
    }

    /// Every parameter and buffer of the estimator.
    pub fn parameters(&self) -> Vec<Param> {
        self.store.under(&self.prefix)
    }

    /// The estimator's trainable, unfrozen parameters.
    pub fn trainable(&self) -> Vec<Param> {
        self.parameters()
            .into_iter()
            .filter(|p| p.kind() == ParamKind::Trainable && !p.is_frozen())
            .collect()
    }

    /// Freezes every parameter (as inside the policy); returns how many.
    pub fn freeze(&self) -> Result<usize> {
        let mut n = 0;
        for p in self.parameters() {
            if p.kind() == ParamKind::Trainable {
                p.set_frozen(true);
                n += 1;
            }
        }
        Ok(n)
    }

    /// `T̂_obj` in label units `[B, 6]` (differentiable; `mode` drives BatchNorm).
    pub fn forward_scaled(&self, left: &Tensor, right: &Tensor, mode: Mode) -> Result<Tensor> {
        let (fused, _gate) = self.encoder.forward(left, right, mode)?;
        Ok(self
            .head_out
            .forward(&self.head_hidden.forward(&fused)?.relu()?)?)
    }

    /// `T̂_obj` in metres and radians `[B, 6]`, evaluation mode, no gradient.
    pub fn predict(&self, left: &Tensor, right: &Tensor) -> Result<Tensor> {
        let scaled = no_grad(|| self.forward_scaled(left, right, Mode::Eval))?;
        let f = self.config.label_scale.factors().map(|v| 1.0 / v);
        Ok(scaled.mul(&Tensor::from_vec(f.to_vec(), &[1, 6])?)?)
    }

    /// Masked MSE in label units: `Σ_i m_i ‖ŝ_i − s_i‖² / (6 Σ_i m_i)`, with `s` the scaled
    /// target. Fails when no sample is unmasked.
    pub fn loss(&self, batch: &PoseBatch, mode: Mode) -> Result<Tensor> {
        let b = batch.left.dims().first().copied().unwrap_or(0);
        if batch.target.dims() != [b, 6] || batch.mask.dims() != [b, 1] {
            return Err(TactileError::InvalidParameter {
                what: "pose batch",
                reason: format!(
                    "{b} images need target [{b}, 6] and mask [{b}, 1], got {:?} and {:?}",
                    batch.target.dims(),
                    batch.mask.dims()
                ),
            });
        }
        let valid: f32 = batch.mask.data().iter().sum();
        if !batch.mask.all_finite() || valid <= 0.0 || !batch.target.all_finite() {
            return Err(TactileError::EmptyBatch {
                what: "pose loss",
                reason: "every sample is masked out, or a target or mask value is not finite",
            });
        }
        let factors = Tensor::from_vec(self.config.label_scale.factors().to_vec(), &[1, 6])?;
        let target = batch.target.mul(&factors)?;
        let pred = self.forward_scaled(&batch.left, &batch.right, mode)?;
        let sq = pred.sub(&target)?.square()?.mul(&batch.mask)?;
        Ok(sq.sum_all()?.mul_scalar(1.0 / (6.0 * valid))?)
    }

    /// Saves the weights and the configuration into `dir` (created if needed), each file
    /// written atomically.
    pub fn save(&self, dir: impl AsRef<Path>) -> Result<()> {
        let dir = dir.as_ref();
        std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
        self.store
            .save_under(dir.join(WEIGHTS_FILE), &self.prefix)?;
        let json =
            serde_json::to_string_pretty(&self.config).map_err(|e| TactileError::Checkpoint {
                path: dir.join(CONFIG_FILE).display().to_string(),
                reason: e.to_string(),
            })?;
        let path = dir.join(CONFIG_FILE);
        let tmp = dir.join(format!("{CONFIG_FILE}.tmp"));
        std::fs::write(&tmp, json).map_err(|e| io_err(&tmp, e))?;
        std::fs::rename(&tmp, &path).map_err(|e| io_err(&path, e))?;
        Ok(())
    }

    /// Builds an estimator under `vb` from the configuration saved in `dir` and loads its
    /// weights (strictly: every name and shape must match).
    pub fn load(dir: impl AsRef<Path>, vb: &VarBuilder) -> Result<Self> {
        let dir = dir.as_ref();
        let config_path = dir.join(CONFIG_FILE);
        let text = std::fs::read_to_string(&config_path).map_err(|e| io_err(&config_path, e))?;
        let config: PoseEstimatorConfig =
            serde_json::from_str(&text).map_err(|e| TactileError::Checkpoint {
                path: config_path.display().to_string(),
                reason: format!("invalid configuration: {e}"),
            })?;
        let estimator = Self::new(vb, config)?;
        estimator
            .store
            .load_under(dir.join(WEIGHTS_FILE), &estimator.prefix)?;
        Ok(estimator)
    }

    /// The directory layout: `(weights, config)` paths inside `dir`.
    pub fn files(dir: impl AsRef<Path>) -> (PathBuf, PathBuf) {
        let dir = dir.as_ref();
        (dir.join(WEIGHTS_FILE), dir.join(CONFIG_FILE))
    }
}

fn io_err(path: &Path, e: std::io::Error) -> TactileError {
    TactileError::Checkpoint {
        path: path.display().to_string(),
        reason: e.to_string(),
    }
}
