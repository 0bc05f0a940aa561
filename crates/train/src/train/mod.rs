//! `poco train`: AdamW + cosine-with-warm-up + EMA (+ optional gradient clipping) on the
//! generator's objective, with checkpoints every N epochs and on interruption, exact resume,
//! metrics as JSON lines, a loss-curve PNG and a JSON summary.
//!
//! Determinism and exact resume: the initial weights come from `config.seed`; the batches of
//! epoch `e` are a permutation drawn from `Rng::with_stream(seed, e)`, independent of
//! everything before it; the diffusion noise comes from one generator whose state every
//! checkpoint stores, with the optimiser moments, the EMA shadow and the position inside the
//! epoch. Stopping after any step and resuming gives the weights of an uninterrupted run bit for
//! bit (at the same thread count).

mod lock;
mod metrics;
mod shard;

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use poco_tensor::Rng;
use poco_tensor::optim::{AdamW, AdamWConfig, Ema, EmaConfig, LrSchedule};
use serde::Serialize;

use crate::config::{LrScheduleKind, PolicyConfig};
use crate::dataset::Dataset;
use crate::error::{EvalError, Result};
use crate::policy::{
    CHECKPOINT_DIR, CONFIG_FILE, CheckpointParts, CheckpointState, POSE_DIR, ParameterCounts,
    Policy, RUN_FILE, check_compatible, latest_checkpoint, load_training_state, read_run_config,
    save_checkpoint,
};
use crate::progress::{Progress, ProgressMode};
use poco_tactile::PoseFrontEnd;

pub use lock::{LOCK_FILE, RunLock};
pub use metrics::{EpochMetrics, METRICS_FILE, PLOT_FILE, SUMMARY_FILE, read_metrics};
pub use shard::batch_loss_and_gradients;

/// Salt of the diffusion-noise generator's seed.
const NOISE_STREAM: u64 = 0x006e_6f69_7365; // "noise"
/// Salt of the validation noise (fixed, so validation losses of different epochs compare).
const VALIDATION_STREAM: u64 = 0x0076_616c_6964; // "valid"

/// What to train.
#[derive(Clone, Debug)]
pub struct TrainOptions {
    /// The config (required for a new run; on resume, `None` takes the run's own).
    pub config: Option<PolicyConfig>,
    /// The demonstrations.
    pub data: PathBuf,
    /// The trained pose estimator (dual branch; on resume the run's copy is used).
    pub pose: Option<PathBuf>,
    /// The run directory.
    pub out: PathBuf,
    /// Continue the run in `out` from its newest checkpoint.
    pub resume: bool,
    /// Override of `training.epochs`.
    pub epochs: Option<usize>,
    /// Stop (with a checkpoint) after this many epochs of this invocation.
    pub stop_after: Option<usize>,
    /// Progress output.
    pub progress: ProgressMode,
    /// Set by a Ctrl-C handler: finish the current step, checkpoint, return.
    pub interrupt: Option<Arc<AtomicBool>>,
    /// Data-parallel shards per batch, each on a thread of its own (`None`: one per thread of the
    /// current pool, i.e. `RAYON_NUM_THREADS` or the machine's cores). Results are
    /// bit-reproducible for a given shard count; one shard is the unsharded step.
    pub shards: Option<usize>,
    /// Fault injection, for testing what a divergence does: the loss of these global steps is
    /// taken as NaN (the batch is computed as usual first). Empty in normal use.
    pub inject_nonfinite_loss: Vec<u64>,
}

impl TrainOptions {
    /// The shard count this invocation uses: `shards`, or one per rayon thread.
    pub fn shard_count(&self) -> usize {
        self.shards
            .unwrap_or_else(rayon::current_num_threads)
            .max(1)
    }
}

/// How a training invocation ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TrainOutcome {
    /// Every epoch is done.
    Finished,
    /// `stop_after` epochs were done; `--resume` continues.
    Stopped,
    /// Interrupted (Ctrl-C) after a step; `--resume` continues.
    Interrupted,
}

/// The summary written to `summary.json` and printed.
#[derive(Clone, Debug, Serialize)]
pub struct TrainSummary {
    /// How it ended.
    pub outcome: TrainOutcome,
    /// Config name.
    pub name: String,
    /// Architecture fingerprint.
    pub fingerprint: String,
    /// Run directory.
    pub run_dir: PathBuf,
    /// Data file.
    pub data_file: PathBuf,
    /// Training / validation episodes.
    pub episodes: [usize; 2],
    /// Training / validation windows.
    pub windows: [usize; 2],
    /// Bytes the data set holds in memory.
    pub dataset_bytes: usize,
    /// Epochs completed / configured.
    pub epochs: [usize; 2],
    /// Optimiser steps taken / planned.
    pub steps: [u64; 2],
    /// Batch size.
    pub batch_size: usize,
    /// Data-parallel shards per batch in this invocation.
    pub shards: usize,
    /// The last epoch's mean training loss.
    pub final_train_loss: Option<f32>,
    /// The last validation loss.
    pub final_val_loss: Option<f32>,
    /// The lowest validation loss seen.
    pub best_val_loss: Option<f32>,
    /// Training windows processed per second in this invocation.
    pub samples_per_second: f64,
    /// Wall time of this invocation, seconds.
    pub wall_s: f64,
    /// Total training wall time over all invocations, seconds.
    pub total_train_s: f64,
    /// Batches skipped for a non-finite loss or gradient over all invocations
    /// (`training.skip_nonfinite_batches`); absent while zero.
    #[serde(skip_serializing_if = "is_zero")]
    pub skipped_batches: u64,
    /// Parameter counts.
    pub parameters: ParameterCounts,
    /// The newest checkpoint.
    pub checkpoint: PathBuf,
}

fn is_zero(v: &u64) -> bool {
    *v == 0
}

/// Trains (or resumes) a policy. Errors come before any work where they can: config, data,
/// pose directory, run directory.
pub fn train(options: &TrainOptions) -> Result<TrainSummary> {
    let started = Instant::now();
    let out = &options.out;
    let existed = out.exists();
    let _lock = RunLock::acquire(out)?;
    // A run stopped before its first checkpoint holds nothing to continue: `--resume` starts it
    // over (with its own config unless one is given).
    // What writers killed mid-save left behind (`.step-N.tmp-PID` checkpoints, staged files):
    // the lock says no live process of this run owns them.
    for dir in [out.clone(), out.join(CHECKPOINT_DIR)] {
        poco_data::stale::sweep_abandoned(&dir, poco_data::stale::temp_writer);
    }
    // With a config given, `--resume` also starts a run whose directory a kill left before
    // run.json was written, so "train --resume" is always the way to continue.
    let restart = options.resume
        && !any_checkpoint(out)
        && (out.join(RUN_FILE).is_file() || (out.is_dir() && options.config.is_some()));
    let resume = options.resume && !restart;
    if restart {
        Progress::new(options.progress, "train", 0).println(&format!(
            "{} has no checkpoint yet: starting the run over",
            out.display()
        ));
    }
    let mut config = match resolve_config(options, restart) {
        Ok(c) => c,
        Err(e) => {
            if !existed {
                // Leave nothing behind for a refused new run (best effort: the error matters).
                let _ = std::fs::remove_dir_all(out);
            }
            return Err(e);
        }
    };
    if let Some(e) = options.epochs {
        if resume && e != config.training.epochs {
            // Recorded, so config.toml keeps describing the run.
            config.training.epochs = e;
            config.validate()?;
            crate::policy::write_atomic(
                &out.join(CONFIG_FILE),
                config.to_toml_string()?.as_bytes(),
            )?;
        }
        config.training.epochs = e;
        config.validate()?;
    }
    if resume {
        check_same_data(out, &options.data)?;
    }
    let pose_dir = if (resume || (restart && options.pose.is_none())) && out.join(POSE_DIR).is_dir()
    {
        Some(out.join(POSE_DIR))
    } else {
        options.pose.clone()
    };
    let pose = match &pose_dir {
        Some(dir) if config.needs_pose_front_end() => Some(PoseFrontEnd::load(dir)?),
        _ => None,
    };
    let mut progress = Progress::new(options.progress, "load data", 0);
    let dataset = Dataset::load(&options.data, &config, pose.as_ref(), &mut |done, total| {
        progress.set_length(total as u64);
        progress.set(done as u64, "episodes");
    })?;
    progress.finish(&format!(
        "{} episodes, {} windows, {:.1} MB",
        dataset.episodes().len(),
        dataset.train_windows().len(),
        dataset.memory_bytes() as f64 / 1e6
    ));
    let mut policy = Policy::new(
        config.clone(),
        dataset.spec().clone(),
        dataset.normalizer().clone(),
        pose,
    )?;
    let t = config.training.clone();
    let shards = options.shard_count().min(t.batch_size);
    let batches_per_epoch = dataset.train_windows().len().div_ceil(t.batch_size);
    let total_steps = (batches_per_epoch * t.epochs) as u64;
    let warmup = t.warmup_steps.min(total_steps);
    let schedule = match t.lr_schedule {
        LrScheduleKind::Cosine => LrSchedule::cosine_with_warmup(t.lr, warmup, total_steps)?,
        LrScheduleKind::Constant => LrSchedule::ConstantWithWarmup { lr: t.lr, warmup },
    };
    let mut optimizer = AdamW::new(
        policy.store().trainable(),
        AdamWConfig {
            lr: t.lr,
            beta1: t.betas[0],
            beta2: t.betas[1],
            eps: t.eps,
            weight_decay: t.weight_decay,
        },
    )?;
    let mut ema = if t.ema {
        Some(Ema::new(
            policy.store(),
            EmaConfig {
                power: t.ema_power,
                inv_gamma: t.ema_inv_gamma,
                update_after_step: 0,
                min_value: 0.0,
                max_value: t.ema_max_decay,
            },
        )?)
    } else {
        None
    };
    let mut state = if resume {
        let (state, note) = load_training_state(out, &mut policy, ema.as_mut(), &mut optimizer)?;
        if let Some(note) = note {
            Progress::new(options.progress, "train", 0).println(&note);
        }
        check_resume_state(out, &state, batches_per_epoch, t.epochs)?;
        state
    } else {
        policy.write_run(out, &options.data)?;
        metrics::reset(out)?;
        CheckpointState {
            epoch: 0,
            batch_in_epoch: 0,
            step: 0,
            rng: Rng::with_stream(config.seed, NOISE_STREAM).state(),
            elapsed_s: 0.0,
            train_loss: None,
            val_loss: None,
            skipped_batches: 0,
        }
    };
    let mut history = if resume {
        metrics::truncate(out, state.epoch)?
    } else {
        Vec::new()
    };
    let mut noise = Rng::from_state(state.rng.0, state.rng.1);
    let mut progress = Progress::new(options.progress, "train", total_steps);
    progress.set(state.step, "");
    let mut samples = 0usize;
    let loop_started = Instant::now();
    let elapsed_before = state.elapsed_s;
    let mut epochs_this_run = 0usize;
    let mut outcome = TrainOutcome::Finished;
    let interrupted = || {
        options
            .interrupt
            .as_ref()
            .is_some_and(|f| f.load(Ordering::SeqCst))
    };
    let save = |policy: &Policy,
                ema: Option<&Ema>,
                optimizer: &AdamW,
                state: &CheckpointState|
     -> Result<PathBuf> {
        // Never checkpoint non-finite weights over the last good state.
        if let Some(p) = policy
            .store()
            .all()
            .iter()
            .find(|p| !p.detached().all_finite())
        {
            return Err(EvalError::Diverged {
                epoch: state.epoch,
                step: state.step,
                loss: f32::NAN,
                batch: format!("(parameter `{}` is no longer finite)", p.name()),
            });
        }
        save_checkpoint(
            out,
            &CheckpointParts {
                policy,
                ema,
                optimizer,
                state,
            },
        )
    };
    'epochs: while state.epoch < t.epochs {
        let epoch = state.epoch;
        let order =
            Rng::with_stream(config.seed, epoch as u64).permutation(dataset.train_windows().len());
        let epoch_started = Instant::now();
        let mut loss_sum = 0.0f64;
        let mut loss_count = 0usize;
        let mut epoch_skipped = 0u64;
        for (bi, chunk) in order
            .chunks(t.batch_size)
            .enumerate()
            .skip(state.batch_in_epoch)
        {
            let windows: Vec<_> = chunk.iter().map(|&i| dataset.train_windows()[i]).collect();
            optimizer.set_lr(schedule.lr(state.step))?;
            let (value, mut grads) = match shard::batch_loss_and_gradients(
                &policy, &dataset, &windows, shards, &mut noise,
            ) {
                Ok(pair) => pair,
                // The previous update left non-finite weights (a finite but huge step).
                Err(EvalError::Diffusion(poco_diffusion::DiffusionError::NonFinite { .. })) => {
                    return Err(EvalError::Diverged {
                        epoch,
                        step: state.step,
                        loss: f32::NAN,
                        batch: describe_batch(&dataset, &windows),
                    });
                }
                Err(e) => return Err(e),
            };
            let value = if options.inject_nonfinite_loss.contains(&state.step) {
                f32::NAN
            } else {
                value
            };
            if !value.is_finite() || !grads.all_finite() {
                let batch = describe_batch(&dataset, &windows);
                if state.skipped_batches >= t.skip_nonfinite_batches {
                    return Err(EvalError::Diverged {
                        epoch,
                        step: state.step,
                        loss: value,
                        batch: if t.skip_nonfinite_batches > 0 {
                            format!(
                                "{batch} (after skipping {} batches, the limit of \
                                 training.skip_nonfinite_batches)",
                                state.skipped_batches
                            )
                        } else {
                            batch
                        },
                    });
                }
                // Skip: no update, but the step and the batch order go on.
                state.skipped_batches += 1;
                epoch_skipped += 1;
                progress.println(&format!(
                    "skipped the batch at epoch {epoch}, step {}: {} on the batch from {batch} \
                     ({} of {} skips used)",
                    state.step,
                    if value.is_finite() {
                        format!("a gradient is not finite (loss {value})")
                    } else {
                        format!("loss is {value}")
                    },
                    state.skipped_batches,
                    t.skip_nonfinite_batches
                ));
                state.step += 1;
                state.batch_in_epoch = bi + 1;
                continue;
            }
            if let Some(clip) = t.grad_clip {
                grads.clip_global_norm(clip)?;
            }
            optimizer.step(&grads)?;
            if let Some(ema) = ema.as_mut() {
                ema.step()?;
            }
            state.step += 1;
            state.batch_in_epoch = bi + 1;
            loss_sum += f64::from(value);
            loss_count += 1;
            samples += windows.len();
            progress.set(
                state.step,
                &format!(
                    "epoch {}/{} loss {:.4} lr {:.2e}",
                    epoch + 1,
                    t.epochs,
                    loss_sum / loss_count as f64,
                    schedule.lr(state.step.saturating_sub(1))
                ),
            );
            // Interrupted mid-epoch: checkpoint here. After the epoch's last batch, fall through
            // to the end-of-epoch bookkeeping (metrics, then the checkpoint below), so a resume
            // never starts with an epoch that has no batches left.
            if interrupted() && bi + 1 < batches_per_epoch {
                state.rng = noise.state();
                state.elapsed_s = elapsed_before + loop_started.elapsed().as_secs_f64();
                let dir = save(&policy, ema.as_ref(), &optimizer, &state)?;
                progress.println(&format!(
                    "interrupted after step {}: checkpoint {} (continue with --resume)",
                    state.step,
                    dir.display()
                ));
                outcome = TrainOutcome::Interrupted;
                break 'epochs;
            }
        }
        // The epoch is complete.
        state.epoch = epoch + 1;
        state.batch_in_epoch = 0;
        state.rng = noise.state();
        if loss_count > 0 {
            state.train_loss = Some((loss_sum / loss_count as f64) as f32);
        }
        let due_val = t.val_every > 0
            && !dataset.val_windows().is_empty()
            && (state.epoch.is_multiple_of(t.val_every) || state.epoch == t.epochs);
        let val_loss = if due_val {
            Some(validation_loss(
                &policy,
                &dataset,
                t.batch_size,
                config.seed,
            )?)
        } else {
            None
        };
        if val_loss.is_some() {
            state.val_loss = val_loss;
        }
        state.elapsed_s = elapsed_before + loop_started.elapsed().as_secs_f64();
        let line = EpochMetrics {
            epoch: state.epoch,
            step: state.step,
            train_loss: state.train_loss,
            val_loss,
            lr: schedule.lr(state.step.saturating_sub(1)),
            epoch_s: epoch_started.elapsed().as_secs_f64(),
            elapsed_s: state.elapsed_s,
            samples_per_s: if epoch_started.elapsed().as_secs_f64() > 0.0 {
                (loss_count * t.batch_size).min(dataset.train_windows().len()) as f64
                    / epoch_started.elapsed().as_secs_f64()
            } else {
                0.0
            },
            skipped_batches: epoch_skipped,
        };
        metrics::append(out, &line)?;
        history.push(line);
        epochs_this_run += 1;
        let stop =
            options.stop_after.is_some_and(|n| epochs_this_run >= n) && state.epoch < t.epochs;
        if state.epoch.is_multiple_of(t.checkpoint_every) || state.epoch == t.epochs || stop {
            save(&policy, ema.as_ref(), &optimizer, &state)?;
            metrics::plot(out, &history, &config.name)?;
        }
        if stop {
            outcome = TrainOutcome::Stopped;
            break;
        }
        if interrupted() {
            save(&policy, ema.as_ref(), &optimizer, &state)?;
            outcome = TrainOutcome::Interrupted;
            break;
        }
    }
    progress.finish(&format!("{outcome:?} at step {}", state.step));
    let wall_s = started.elapsed().as_secs_f64();
    let loop_s = loop_started.elapsed().as_secs_f64();
    let summary = TrainSummary {
        outcome,
        name: config.name.clone(),
        fingerprint: config.architecture_fingerprint(),
        run_dir: out.clone(),
        data_file: options.data.clone(),
        episodes: [dataset.train_episodes().len(), dataset.val_episodes().len()],
        windows: [dataset.train_windows().len(), dataset.val_windows().len()],
        dataset_bytes: dataset.memory_bytes(),
        epochs: [state.epoch, t.epochs],
        steps: [state.step, total_steps],
        batch_size: t.batch_size,
        shards,
        final_train_loss: state.train_loss,
        final_val_loss: state.val_loss,
        best_val_loss: history
            .iter()
            .filter_map(|m| m.val_loss)
            .fold(None, |best: Option<f32>, v| {
                Some(best.map_or(v, |b| b.min(v)))
            }),
        samples_per_second: if loop_s > 0.0 {
            samples as f64 / loop_s
        } else {
            0.0
        },
        wall_s,
        total_train_s: state.elapsed_s,
        skipped_batches: state.skipped_batches,
        parameters: policy.parameter_counts(),
        checkpoint: latest_checkpoint(out)?,
    };
    metrics::write_summary(out, &summary)?;
    Ok(summary)
}

/// Refuses a checkpoint whose counters do not describe this run (a hand-edited or foreign
/// state.json): the step must be the epochs and batches done at this data set's batches per
/// epoch, and no more epochs done than planned.
fn check_resume_state(
    out: &Path,
    state: &CheckpointState,
    batches_per_epoch: usize,
    epochs: usize,
) -> Result<()> {
    let file = latest_checkpoint(out)?.join("state.json");
    let expected = (state.epoch as u64)
        .checked_mul(batches_per_epoch as u64)
        .and_then(|s| s.checked_add(state.batch_in_epoch as u64));
    if state.batch_in_epoch >= batches_per_epoch.max(1) || expected != Some(state.step) {
        return Err(EvalError::checkpoint(
            &file,
            format!(
                "epoch {}, batch {} and step {} do not fit this run ({batches_per_epoch} batches \
                 per epoch: step should be epoch × batches + batch)",
                state.epoch, state.batch_in_epoch, state.step
            ),
        ));
    }
    if state.epoch > epochs {
        return Err(EvalError::checkpoint(
            &file,
            format!(
                "the run has trained {} epochs, more than the {epochs} planned; pass `--epochs` \
                 of at least {} to go on",
                state.epoch, state.epoch
            ),
        ));
    }
    Ok(())
}

/// The episodes (with their recording seeds) a batch of windows came from, for messages.
fn describe_batch(dataset: &Dataset, windows: &[crate::dataset::Window]) -> String {
    let mut episodes: Vec<usize> = windows.iter().map(|w| w.episode).collect();
    episodes.sort_unstable();
    episodes.dedup();
    let list = |v: Vec<String>| v.join(", ");
    format!(
        "episodes {} (recorded with seeds {})",
        list(episodes.iter().map(|e| e.to_string()).collect()),
        list(
            episodes
                .iter()
                .map(|&e| dataset.episodes()[e].seed.to_string())
                .collect()
        )
    )
}

/// Whether the run has any checkpoint directory (complete or not) — a damaged `latest`
/// pointer beside checkpoints is an error to report, not a run to start over.
fn any_checkpoint(out: &Path) -> bool {
    std::fs::read_dir(out.join(CHECKPOINT_DIR)).is_ok_and(|entries| {
        entries
            .filter_map(|e| e.ok())
            .any(|e| e.file_name().to_string_lossy().starts_with("step-"))
    })
}

/// Refuses to resume a run on other demonstrations than it was trained on (run.json's
/// `data_file`): the normaliser, windows and batches would silently change.
fn check_same_data(out: &Path, data: &Path) -> Result<()> {
    let info = crate::policy::read_run_info(out)?;
    let same = info.data_file == data
        || matches!(
            (info.data_file.canonicalize(), data.canonicalize()),
            (Ok(a), Ok(b)) if a == b
        );
    if same {
        return Ok(());
    }
    Err(EvalError::checkpoint(
        out,
        format!(
            "--resume --data {}: the run was trained on {}; resume with that file or start a new \
             run",
            data.display(),
            info.data_file.display()
        ),
    ))
}

/// The config of this invocation: `options.config` for a new run (or a `restart` of one that
/// never checkpointed, which falls back to the run's own); for a resume the run's own, or
/// `options.config` if it is the same config (only `training.epochs` may differ: `--epochs`
/// extends a run, recorded in its config.toml).
fn resolve_config(options: &TrainOptions, restart: bool) -> Result<PolicyConfig> {
    let out = &options.out;
    if restart {
        return match &options.config {
            Some(c) => Ok(c.clone()),
            None => read_run_config(out),
        };
    }
    if options.resume {
        if !out.join(RUN_FILE).is_file() {
            return Err(EvalError::checkpoint(
                out,
                "--resume: not a run directory (no run.json); start a run without --resume",
            ));
        }
        let own = read_run_config(out)?;
        return match &options.config {
            Some(c) => {
                check_compatible(out, c)?;
                let differing = differing_config_sections(&own, c);
                if !differing.is_empty() {
                    return Err(EvalError::config(
                        "--config",
                        format!(
                            "differs from the config {} was trained with in {} — resuming would \
                             change the run; resume without --config (or with `--epochs N` to \
                             extend it), or start a new run",
                            out.display(),
                            differing.join(", ")
                        ),
                    ));
                }
                Ok(c.clone())
            }
            None => Ok(own),
        };
    }
    let Some(config) = options.config.clone() else {
        return Err(EvalError::config("", "a new run needs --config FILE"));
    };
    if out.join(RUN_FILE).is_file() {
        return Err(EvalError::checkpoint(
            out,
            if any_checkpoint(out) {
                "already holds a run: pass --resume to continue it, or choose another --out"
            } else {
                "already holds a run that stopped before its first checkpoint: pass --resume to \
                 start it over, or choose another --out"
            },
        ));
    }
    Ok(config)
}

/// The keys (`name`, `training.lr`, `horizon`, …) in which `b` differs from `a`, ignoring
/// `training.epochs`.
fn differing_config_sections(a: &PolicyConfig, b: &PolicyConfig) -> Vec<String> {
    let mut b = b.clone();
    b.training.epochs = a.training.epochs;
    let (Ok(a), Ok(b)) = (serde_json::to_value(a), serde_json::to_value(&b)) else {
        return vec!["(unserialisable config)".into()];
    };
    let mut out = Vec::new();
    if let (Some(a), Some(b)) = (a.as_object(), b.as_object()) {
        for (key, va) in a {
            let vb = b.get(key);
            if vb == Some(va) {
                continue;
            }
            match (va.as_object(), vb.and_then(|v| v.as_object())) {
                (Some(sa), Some(sb)) => {
                    for (k, x) in sa {
                        if sb.get(k) != Some(x) {
                            out.push(format!("{key}.{k}"));
                        }
                    }
                    for k in sb.keys().filter(|k| !sa.contains_key(*k)) {
                        out.push(format!("{key}.{k}"));
                    }
                }
                _ => out.push(key.clone()),
            }
        }
    }
    out
}

/// The mean validation loss over every validation window, with fixed noise.
fn validation_loss(
    policy: &Policy,
    dataset: &Dataset,
    batch_size: usize,
    seed: u64,
) -> Result<f32> {
    let mut rng = Rng::with_stream(seed, VALIDATION_STREAM);
    let (mut sum, mut n) = (0.0f64, 0usize);
    for chunk in dataset.val_windows().chunks(batch_size) {
        let batch = dataset.batch(chunk, policy.normalizer())?;
        sum += f64::from(policy.validation_loss(&batch, &mut rng)?) * chunk.len() as f64;
        n += chunk.len();
    }
    Ok((sum / n.max(1) as f64) as f32)
}

/// Whether a run directory exists and has a checkpoint.
pub fn has_checkpoint(run_dir: &Path) -> bool {
    latest_checkpoint(run_dir).is_ok()
}
