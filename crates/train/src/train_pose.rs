//! `poco train-pose`: supervised training of the in-hand pose estimator (paper Sec. III-A,
//! IV-A) on labelled tactile samples — a pose-sequence file (`poco collect-pose`) or the steps of
//! an episode file — with the contact gate calibrated on the same data. The model, its loss, the
//! optimisation step and the error metrics are poco-tactile's ([`PoseEstimator`],
//! [`PoseTrainer`], [`evaluate_pose`]); this wraps them with data loading, the split, the
//! schedule, progress, checkpoints and reports.
//!
//! Samples: tactile images quantised to 8 bits exactly as the policy sees them at run time;
//! only samples with both fingers in contact train and evaluate the estimator (the pose is used
//! only where `c = 1`); samples without contact on a finger calibrate that finger's gate.

use std::path::{Path, PathBuf};
use std::time::Instant;

use poco_data::{DataError, EpisodeReader, PoseSequenceReader};
use poco_tactile::{
    PoseBatch, PoseErrors, PoseEstimator, PoseTrainer, TactileFrame, TactileImage, evaluate_pose,
};
use poco_tensor::optim::{AdamWConfig, LrSchedule};
use poco_tensor::{ParamStore, Rng, Tensor};
use serde::Serialize;

use crate::config::PolicyConfig;
use crate::dataset::{quantize_unit, split_episodes};
use crate::error::{EvalError, Result};
use crate::plot::loss_curve_png;
use crate::policy::write_atomic;
use crate::progress::{Progress, ProgressMode};
use poco_tactile::{GATE_FILE, calibrate_gate, save_gate};

/// The report file of a pose-estimator run.
pub const POSE_REPORT_FILE: &str = "report.json";

/// Labelled samples of one sequence, images already 8-bit.
struct Sequence {
    /// `[2, 3, s, s]` bytes per sample.
    images: Vec<u8>,
    labels: Vec<[f32; 6]>,
    contact: Vec<[bool; 2]>,
}

/// What `poco train-pose` reports.
#[derive(Clone, Debug, Serialize)]
pub struct PoseReport {
    /// Output directory.
    pub out: PathBuf,
    /// Data file.
    pub data_file: PathBuf,
    /// Sequences used for training / validation.
    pub sequences: [usize; 2],
    /// In-contact samples used for training / validation.
    pub samples: [usize; 2],
    /// Epochs.
    pub epochs: usize,
    /// Optimiser steps.
    pub steps: u64,
    /// Mean training loss of the last epoch (label units).
    pub final_train_loss: f32,
    /// Validation errors in millimetres and degrees (on the training samples when there is no
    /// validation sequence, flagged by `evaluated_on`).
    pub errors: PoseErrors,
    /// `"validation"` or `"training"`.
    pub evaluated_on: &'static str,
    /// Contact-gate thresholds (left, right SSIM).
    pub gate_thresholds: [f64; 2],
    /// Trainable parameters of the estimator.
    pub parameters: usize,
    /// Wall time, seconds.
    pub wall_s: f64,
}

/// One line of the pose run's `metrics.jsonl`.
#[derive(Clone, Debug, Serialize)]
struct PoseEpoch {
    epoch: usize,
    step: u64,
    train_loss: f32,
    val_translation_mm: Option<f64>,
    val_rotation_deg: Option<f64>,
    lr: f64,
    elapsed_s: f64,
}

fn frame_bytes(frame: &TactileFrame, size: usize, out: &mut Vec<u8>) -> Result<()> {
    for (name, reading) in [("left", &frame.left), ("right", &frame.right)] {
        let im = &reading.image;
        if im.width != size || im.height != size || !im.is_consistent() {
            return Err(EvalError::Input {
                what: "tactile image",
                message: format!(
                    "{name} image is {}×{}, the estimator takes {size}×{size} (tactile.image_size)",
                    im.width, im.height
                ),
            });
        }
        if im.data.iter().any(|v| !v.is_finite()) {
            return Err(EvalError::Input {
                what: "tactile image",
                message: format!("{name} image holds a non-finite value"),
            });
        }
        out.extend(im.data.iter().map(|&v| quantize_unit(v)));
    }
    Ok(())
}

/// Reads labelled samples from a pose-sequence file, or from an episode file's steps.
fn read_sequences(path: &Path, size: usize, stride: usize) -> Result<Vec<Sequence>> {
    let mut out = Vec::new();
    let push = |samples: &mut dyn Iterator<Item = poco_data::PoseSample>| -> Result<Sequence> {
        let mut seq = Sequence {
            images: Vec::new(),
            labels: Vec::new(),
            contact: Vec::new(),
        };
        for s in samples.step_by(stride.max(1)) {
            if s.in_hand_pose.iter().any(|v| !v.is_finite()) {
                return Err(EvalError::data(path, "an in-hand pose label is not finite"));
            }
            frame_bytes(&s.tactile, size, &mut seq.images)
                .map_err(|e| EvalError::data(path, e.to_string()))?;
            seq.labels.push(s.in_hand_pose);
            seq.contact.push(s.finger_contact);
        }
        Ok(seq)
    };
    match PoseSequenceReader::open(path) {
        Ok(reader) => {
            for sequence in reader {
                let sequence = sequence?;
                out.push(push(&mut sequence.samples.into_iter())?);
            }
        }
        Err(DataError::WrongKind { .. }) => {
            for episode in EpisodeReader::open(path)? {
                let episode = episode?;
                let samples: Vec<_> = episode.pose_samples().collect();
                out.push(push(&mut samples.into_iter())?);
            }
        }
        Err(e) => return Err(e.into()),
    }
    if out.is_empty() {
        return Err(EvalError::data(path, "holds no sequence"));
    }
    Ok(out)
}

/// Builds batches from (sequence, sample) pairs of in-contact samples.
fn batches(
    sequences: &[Sequence],
    picks: &[(usize, usize)],
    size: usize,
    batch_size: usize,
) -> Result<Vec<PoseBatch>> {
    let per = 3 * size * size;
    let mut out = Vec::new();
    for chunk in picks.chunks(batch_size) {
        let n = chunk.len();
        let (mut left, mut right, mut target) = (
            Vec::with_capacity(n * per),
            Vec::with_capacity(n * per),
            Vec::with_capacity(n * 6),
        );
        for &(s, i) in chunk {
            let bytes = &sequences[s].images[i * 2 * per..(i + 1) * 2 * per];
            left.extend(bytes[..per].iter().map(|&q| f32::from(q) / 255.0));
            right.extend(bytes[per..].iter().map(|&q| f32::from(q) / 255.0));
            target.extend_from_slice(&sequences[s].labels[i]);
        }
        out.push(PoseBatch {
            left: Tensor::from_vec(left, &[n, 3, size, size])?,
            right: Tensor::from_vec(right, &[n, 3, size, size])?,
            target: Tensor::from_vec(target, &[n, 6])?,
            mask: Tensor::ones(&[n, 1])?,
        });
    }
    Ok(out)
}

fn in_contact(sequences: &[Sequence], which: &[usize]) -> Vec<(usize, usize)> {
    which
        .iter()
        .flat_map(|&s| {
            sequences[s]
                .contact
                .iter()
                .enumerate()
                .filter(|(_, c)| c[0] && c[1])
                .map(move |(i, _)| (s, i))
        })
        .collect()
}

/// Trains the estimator described by `config.tactile` with `config.pose_training` on `data`,
/// writing the estimator, the calibrated gate and the reports into `out`.
pub fn train_pose(
    config: &PolicyConfig,
    data: &Path,
    out: &Path,
    mode: ProgressMode,
) -> Result<PoseReport> {
    let started = Instant::now();
    let p = &config.pose_training;
    let size = config.tactile.image_size;
    let sequences = read_sequences(data, size, p.sample_stride)?;
    let (train_seq, val_seq) = split_episodes(sequences.len(), p.val_fraction, p.seed);
    let train_picks = in_contact(&sequences, &train_seq);
    let val_picks = in_contact(&sequences, &val_seq);
    if train_picks.is_empty() {
        return Err(EvalError::data(
            data,
            "no training sample has both fingers in contact: nothing to learn the pose from",
        ));
    }
    std::fs::create_dir_all(out).map_err(|e| EvalError::io(out, "create", e))?;

    // The gate, on the training sequences' frames without contact.
    let per = 3 * size * size;
    let mut frames = Vec::new();
    for &s in &train_seq {
        let seq = &sequences[s];
        for (i, flags) in seq.contact.iter().enumerate() {
            if flags[0] && flags[1] {
                continue;
            }
            let bytes = &seq.images[i * 2 * per..(i + 1) * 2 * per];
            let image = |b: &[u8]| TactileImage {
                width: size,
                height: size,
                data: b.iter().map(|&q| f32::from(q) / 255.0).collect(),
            };
            let reading = |b: &[u8]| poco_tactile::TactileReading {
                image: image(b),
                markers: poco_tactile::MarkerField {
                    rows: 0,
                    cols: 0,
                    reference: Vec::new(),
                    current: Vec::new(),
                },
            };
            frames.push((
                TactileFrame {
                    left: reading(&bytes[..per]),
                    right: reading(&bytes[per..]),
                },
                *flags,
            ));
        }
    }
    let refs: Vec<(&TactileFrame, [bool; 2])> = frames.iter().map(|(f, c)| (f, *c)).collect();
    let gate = calibrate_gate(&refs, config.tactile.contact_margin)
        .map_err(|e| EvalError::data(data, format!("contact-gate calibration: {e}")))?;
    drop(frames);
    save_gate(&out.join(GATE_FILE), &gate)?;

    let store = ParamStore::new(p.seed);
    let estimator = PoseEstimator::new(
        &store.root().pp("pose_estimator"),
        config.tactile.pose_estimator(),
    )?;
    let mut trainer = PoseTrainer::new(
        &estimator,
        AdamWConfig {
            lr: p.lr,
            weight_decay: p.weight_decay,
            ..AdamWConfig::default()
        },
        p.grad_clip,
    )?;
    let batches_per_epoch = train_picks.len().div_ceil(p.batch_size);
    let total = (batches_per_epoch * p.epochs) as u64;
    let schedule = LrSchedule::cosine_with_warmup(p.lr, p.warmup_steps.min(total), total)?;
    let val_batches = batches(&sequences, &val_picks, size, p.batch_size)?;
    let metrics_path = out.join("metrics.jsonl");
    let mut metrics = String::new();
    let mut curve: Vec<(f64, f64)> = Vec::new();
    let mut progress = Progress::new(mode, "train-pose", total);
    let mut last_loss = 0.0f32;
    for epoch in 0..p.epochs {
        let order = Rng::with_stream(p.seed, epoch as u64).permutation(train_picks.len());
        let picks: Vec<(usize, usize)> = order.iter().map(|&i| train_picks[i]).collect();
        let (mut sum, mut n) = (0.0f64, 0usize);
        for chunk in picks.chunks(p.batch_size) {
            let batch = batches(&sequences, chunk, size, p.batch_size)?;
            trainer.set_lr(schedule.lr(trainer.steps()))?;
            for b in &batch {
                let loss = trainer.step(&estimator, b)?;
                if !loss.is_finite() {
                    return Err(EvalError::Diverged {
                        epoch,
                        step: trainer.steps(),
                        loss,
                        batch: String::new(),
                    });
                }
                sum += f64::from(loss);
                n += 1;
            }
            progress.set(
                trainer.steps(),
                &format!(
                    "epoch {}/{} loss {:.4}",
                    epoch + 1,
                    p.epochs,
                    sum / n as f64
                ),
            );
        }
        last_loss = (sum / n.max(1) as f64) as f32;
        curve.push(((epoch + 1) as f64, f64::from(last_loss)));
        let last = epoch + 1 == p.epochs;
        let due = (epoch + 1).is_multiple_of(p.checkpoint_every) || last;
        let val = if due && !val_batches.is_empty() {
            Some(evaluate_pose(&estimator, &val_batches)?)
        } else {
            None
        };
        let line = PoseEpoch {
            epoch: epoch + 1,
            step: trainer.steps(),
            train_loss: last_loss,
            val_translation_mm: val.map(|e| e.translation_mm_mean),
            val_rotation_deg: val.map(|e| e.rotation_deg_mean),
            lr: schedule.lr(trainer.steps().saturating_sub(1)),
            elapsed_s: started.elapsed().as_secs_f64(),
        };
        metrics.push_str(&serde_json::to_string(&line).unwrap_or_default());
        metrics.push('\n');
        write_atomic(&metrics_path, metrics.as_bytes())?;
        if due {
            estimator.save(out)?;
        }
    }
    progress.finish(&format!("loss {last_loss:.4}"));
    let (errors, evaluated_on) = if val_batches.is_empty() {
        let train_batches = batches(&sequences, &train_picks, size, p.batch_size)?;
        (evaluate_pose(&estimator, &train_batches)?, "training")
    } else {
        (evaluate_pose(&estimator, &val_batches)?, "validation")
    };
    let title = "pose estimator: training loss (label units)";
    loss_curve_png(&out.join("loss.png"), title, &curve, None)?;
    let report = PoseReport {
        out: out.to_path_buf(),
        data_file: data.to_path_buf(),
        sequences: [train_seq.len(), val_seq.len()],
        samples: [train_picks.len(), val_picks.len()],
        epochs: p.epochs,
        steps: trainer.steps(),
        final_train_loss: last_loss,
        errors,
        evaluated_on,
        gate_thresholds: [gate.left.threshold(), gate.right.threshold()],
        parameters: estimator.trainable().iter().map(|q| q.numel()).sum(),
        wall_s: started.elapsed().as_secs_f64(),
    };
    let text = serde_json::to_string_pretty(&report)
        .map_err(|e| EvalError::checkpoint(out, e.to_string()))?;
    write_atomic(&out.join(POSE_REPORT_FILE), text.as_bytes())?;
    Ok(report)
}
