//! Supervised training and evaluation of the in-hand pose estimator (PoCoDP3 Sec. IV-A).

use nalgebra::Vector3;
use poco_tensor::nn::Mode;
use poco_tensor::optim::{AdamW, AdamWConfig};

use crate::error::{Result, TactileError};
use crate::pose_estimator::{PoseBatch, PoseEstimator};
use poco_types::rotation::quat_exp;

/// Trains a [`PoseEstimator`] with AdamW on the masked, scaled MSE of
/// [`PoseEstimator::loss`].
pub struct PoseTrainer {
    optimizer: AdamW,
    max_grad_norm: Option<f32>,
}

impl PoseTrainer {
    /// A trainer over the estimator's trainable parameters. `max_grad_norm` clips the global
    /// gradient norm when given.
    pub fn new(
        estimator: &PoseEstimator,
        config: AdamWConfig,
        max_grad_norm: Option<f32>,
    ) -> Result<Self> {
        Ok(Self {
            optimizer: AdamW::new(estimator.trainable(), config)?,
            max_grad_norm,
        })
    }

    /// One optimisation step on `batch` (BatchNorm in training mode); returns the loss before
    /// the step.
    pub fn step(&mut self, estimator: &PoseEstimator, batch: &PoseBatch) -> Result<f32> {
        let loss = estimator.loss(batch, Mode::Train)?;
        let value = loss.item()?;
        let mut grads = loss.backward()?;
        if let Some(max) = self.max_grad_norm {
            grads.clip_global_norm(max)?;
        }
        self.optimizer.step(&grads)?;
        Ok(value)
    }

    /// Steps taken so far.
    pub fn steps(&self) -> u64 {
        self.optimizer.steps()
    }

    /// Sets the learning rate (for a schedule).
    pub fn set_lr(&mut self, lr: f64) -> Result<()> {
        Ok(self.optimizer.set_lr(lr)?)
    }
}

/// Pose errors over the unmasked samples of some batches.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct PoseErrors {
    /// Samples evaluated.
    pub count: usize,
    /// Mean translation error, millimetres.
    pub translation_mm_mean: f64,
    /// Median translation error, millimetres.
    pub translation_mm_median: f64,
    /// Mean rotation error (angle of `R̂ Rᵀ`), degrees.
    pub rotation_deg_mean: f64,
    /// Median rotation error, degrees.
    pub rotation_deg_median: f64,
}

/// Translation error (mm) and rotation error (degrees, the angle between the rotations the two
/// log maps stand for) of one prediction against its target, both `[t; log q]` in metres and
/// radians.
pub fn pose_error(pred: &[f32; 6], target: &[f32; 6]) -> (f64, f64) {
    let v = |a: &[f32; 6], k: usize| Vector3::new(a[k] as f64, a[k + 1] as f64, a[k + 2] as f64);
    let dt = (v(pred, 0) - v(target, 0)).norm() * 1000.0;
    let (qp, qt) = (quat_exp(&v(pred, 3)), quat_exp(&v(target, 3)));
    (dt, qp.angle_to(&qt).to_degrees())
}

/// Evaluates the estimator (evaluation mode) on batches, over their unmasked samples.
pub fn evaluate_pose(estimator: &PoseEstimator, batches: &[PoseBatch]) -> Result<PoseErrors> {
    let mut trans = Vec::new();
    let mut rot = Vec::new();
    for batch in batches {
        let pred = estimator.predict(&batch.left, &batch.right)?;
        let (p, t, m) = (pred.data(), batch.target.data(), batch.mask.data());
        if t.len() != p.len() || m.len() * 6 != p.len() {
            return Err(TactileError::InvalidParameter {
                what: "pose evaluation batch",
                reason: format!(
                    "prediction {:?}, target {:?}, mask {:?} disagree",
                    pred.dims(),
                    batch.target.dims(),
                    batch.mask.dims()
                ),
            });
        }
        for (i, &mi) in m.iter().enumerate() {
            if mi > 0.5 {
                let row = |x: &[f32]| -> [f32; 6] { std::array::from_fn(|k| x[6 * i + k]) };
                let (dt, dr) = pose_error(&row(p), &row(t));
                trans.push(dt);
                rot.push(dr);
            }
        }
    }
    if trans.is_empty() {
        return Err(TactileError::EmptyBatch {
            what: "pose evaluation",
            reason: "no unmasked sample",
        });
    }
    Ok(PoseErrors {
        count: trans.len(),
        translation_mm_mean: mean(&trans),
        translation_mm_median: median(&mut trans),
        rotation_deg_mean: mean(&rot),
        rotation_deg_median: median(&mut rot),
    })
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}
