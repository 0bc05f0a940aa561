//! The training sections of a [`super::PolicyConfig`]: the policy's (`[training]`) and the pose
//! estimator's (`[pose_training]`). Defaults are Diffusion Policy / DP3's recipe
//! (docs/configs.md) and the paper's 1000 epochs.

use serde::{Deserialize, Serialize};

/// Learning-rate schedule, stepped every batch.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LrScheduleKind {
    /// Linear warm-up, then cosine decay to 0 at the last step (diffusers' `cosine`).
    Cosine,
    /// Linear warm-up, then constant.
    Constant,
}

/// Policy training hyper-parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainingConfig {
    /// Windows per batch (default 128, DP3's).
    pub batch_size: usize,
    /// Passes over the training windows (default 1000, the paper's).
    pub epochs: usize,
    /// AdamW learning rate (default 1e-4).
    pub lr: f64,
    /// AdamW β₁, β₂ (default `[0.95, 0.999]`).
    pub betas: [f64; 2],
    /// AdamW decoupled weight decay (default 1e-6).
    pub weight_decay: f64,
    /// AdamW ε (default 1e-8).
    pub eps: f64,
    /// `cosine` or `constant` after warm-up (default `cosine`).
    pub lr_schedule: LrScheduleKind,
    /// Linear warm-up steps (default 500); capped at the run's total steps.
    pub warmup_steps: u64,
    /// Keep an exponential moving average of the weights and evaluate with it (default true).
    pub ema: bool,
    /// EMA power: decay = 1 − (1 + step/inv_gamma)^(−power) (default 0.75).
    pub ema_power: f64,
    /// EMA inv_gamma (default 1).
    pub ema_inv_gamma: f64,
    /// Largest EMA decay (default 0.9999).
    pub ema_max_decay: f64,
    /// Clip the global gradient norm to this value; absent = no clipping (default).
    pub grad_clip: Option<f32>,
    /// Write a checkpoint every this many epochs (default 50); the last epoch always writes one.
    pub checkpoint_every: usize,
    /// Keep every checkpoint instead of only the newest (default false), so that `poco eval
    /// --checkpoint` can compare them (best against last).
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub keep_checkpoints: bool,
    /// Without `keep_checkpoints`: how many of the newest checkpoints to keep (default 2, so a
    /// damaged newest one has a fallback on `--resume`); the best by validation loss is kept
    /// too.
    pub keep_last: usize,
    /// Fraction of episodes held out for validation (default 0.02, DP's; at least one episode
    /// when > 0 and at least one stays for training).
    pub val_fraction: f64,
    /// Compute the validation loss every this many epochs (default 10; 0 = never).
    pub val_every: usize,
    /// Seed of the train/validation split (default 42, DP's).
    pub split_seed: u64,
    /// The smallest range the normaliser gives each 6-D rotation entry of the actions and the
    /// robot state (default 0: Diffusion Policy's plain limits). An entry that barely moves in
    /// the demonstrations (the TCP's residual tilt wobble, ±0.002) is otherwise scaled by
    /// ≈ 460 into [−1, 1], so the denoiser spends its loss on that wobble and the conditioning
    /// amplifies it into an episode fingerprint; with a floor of 0.1 it is scaled by at most 20
    /// and an entry that does move (the ±10° tilt compensation, range 0.35) keeps its limits
    /// ([`crate::inputs::AffineNormalizer::fit_with_min_range`], docs/configs.md). A fit-time
    /// choice stored with the checkpoint's normaliser, so not part of the fingerprint.
    #[serde(skip_serializing_if = "is_zero")]
    pub rotation_min_range: f32,
    /// How many batches with a non-finite loss or gradient training may skip before it stops
    /// as diverged (default 0: stop at the first). A skipped batch changes nothing — no
    /// optimiser or EMA update — but counts as a step (the schedule and the batch order go on);
    /// each skip is printed with the batch's episodes and counted in metrics.jsonl,
    /// summary.json and the checkpoint's state (docs/reliability.md). Weights that are no
    /// longer finite are never skipped past: they stop the run at once.
    #[serde(skip_serializing_if = "is_zero_count")]
    pub skip_nonfinite_batches: u64,
}

fn is_zero(v: &f32) -> bool {
    *v == 0.0
}

fn is_zero_count(v: &u64) -> bool {
    *v == 0
}

impl Default for TrainingConfig {
    fn default() -> Self {
        Self {
            batch_size: 128,
            epochs: 1000,
            lr: 1e-4,
            betas: [0.95, 0.999],
            weight_decay: 1e-6,
            eps: 1e-8,
            lr_schedule: LrScheduleKind::Cosine,
            warmup_steps: 500,
            ema: true,
            ema_power: 0.75,
            ema_inv_gamma: 1.0,
            ema_max_decay: 0.9999,
            grad_clip: None,
            checkpoint_every: 50,
            keep_checkpoints: false,
            keep_last: 2,
            val_fraction: 0.02,
            val_every: 10,
            split_seed: 42,
            rotation_min_range: 0.0,
            skip_nonfinite_batches: 0,
        }
    }
}

/// Pose-estimator training hyper-parameters (`poco train-pose`; the paper gives none).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PoseTrainingConfig {
    /// Samples per batch (default 64).
    pub batch_size: usize,
    /// Passes over the training samples (default 100).
    pub epochs: usize,
    /// AdamW learning rate (default 1e-3).
    pub lr: f64,
    /// AdamW weight decay (default 1e-6).
    pub weight_decay: f64,
    /// Linear warm-up steps before the cosine decay (default 100; capped at the total).
    pub warmup_steps: u64,
    /// Clip the global gradient norm; absent = no clipping (default).
    pub grad_clip: Option<f32>,
    /// Fraction of sequences (or episodes) held out for validation (default 0.1).
    pub val_fraction: f64,
    /// Write a checkpoint every this many epochs (default 10); the last epoch always writes one.
    pub checkpoint_every: usize,
    /// Use only every k-th sample of a sequence (default 1: all); neighbouring samples are
    /// nearly identical.
    pub sample_stride: usize,
    /// Seed of the split, the initialisation and the batch order (default 0).
    pub seed: u64,
}

impl Default for PoseTrainingConfig {
    fn default() -> Self {
        Self {
            batch_size: 64,
            epochs: 100,
            lr: 1e-3,
            weight_decay: 1e-6,
            warmup_steps: 100,
            grad_clip: None,
            val_fraction: 0.1,
            checkpoint_every: 10,
            sample_stride: 1,
            seed: 0,
        }
    }
}
