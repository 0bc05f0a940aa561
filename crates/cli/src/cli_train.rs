//! `poco train` and `poco train-pose`. Thin over poco-eval's `train` and `train_pose` modules.
//!
//! Ctrl-C (SIGINT), SIGTERM (what `timeout`, Docker and Slurm send) or SIGHUP during `poco train`
//! finishes the current optimiser step, writes a checkpoint and exits with status 130; `--resume`
//! continues exactly where it stopped. A second signal exits at once (the previous checkpoint
//! stays valid: checkpoints are written atomically). One process at a time trains into a run
//! directory (`train::RunLock`).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Args;
use poco_eval::PolicyConfig;
use poco_eval::progress::ProgressMode;
use poco_eval::train::{TrainOptions, TrainOutcome, train};
use poco_eval::train_pose::train_pose;

use crate::EXIT_INTERRUPTED;

/// Train a policy on recorded demonstrations.
#[derive(Args, Debug)]
pub struct TrainArgs {
    /// Policy config (TOML); optional with --resume (the run's own is used).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Demonstrations (MCAP from `poco collect`).
    #[arg(long, value_name = "FILE.mcap")]
    data: PathBuf,
    /// Trained pose estimator (`poco train-pose --out DIR`), for the dual-branch encoder.
    #[arg(long, value_name = "DIR")]
    pose: Option<PathBuf>,
    /// Run directory (checkpoints, metrics, loss curve, summary).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Continue the run in --out from its newest checkpoint.
    #[arg(long)]
    resume: bool,
    /// Override training.epochs.
    #[arg(long)]
    epochs: Option<usize>,
    /// Stop with a checkpoint after this many epochs of this invocation (continue with
    /// --resume).
    #[arg(long, value_name = "N", value_parser = crate::at_least_one)]
    stop_after: Option<usize>,
    /// Data-parallel shards per batch, each on a thread of its own (default: one per thread,
    /// `RAYON_NUM_THREADS` or the machine's cores). Results are bit-reproducible for a given
    /// shard count; 1 is the unsharded step (its ops use all threads).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..=1024))]
    shards: Option<u64>,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
}

/// Runs `poco train`.
pub fn run_train(args: TrainArgs) -> Result<ExitCode> {
    let config = match &args.config {
        Some(path) => Some(PolicyConfig::from_file(path)?),
        None => None,
    };
    let options = TrainOptions {
        config,
        data: args.data.clone(),
        pose: args.pose.clone(),
        out: args.out.clone(),
        resume: args.resume,
        epochs: args.epochs,
        stop_after: args.stop_after,
        progress: ProgressMode::Auto,
        interrupt: Some(crate::interrupt_flag(
            "interrupt (SIGINT/SIGTERM/SIGHUP): finishing the current step and writing a \
             checkpoint …",
            Some("second interrupt: exiting without a new checkpoint"),
        )?),
        shards: args.shards.map(|n| n as usize),
        inject_nonfinite_loss: Vec::new(),
    };
    let summary =
        train(&options).with_context(|| format!("poco train --out {}", args.out.display()))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        println!(
            "{} ({}): {:?} after {}/{} epochs, {} steps; train loss {}, validation loss {}; \
             {:.1} samples/s ({} shard{}); checkpoint {}",
            summary.name,
            summary.run_dir.display(),
            summary.outcome,
            summary.epochs[0],
            summary.epochs[1],
            summary.steps[0],
            fmt_loss(summary.final_train_loss),
            fmt_loss(summary.final_val_loss),
            summary.samples_per_second,
            summary.shards,
            if summary.shards == 1 { "" } else { "s" },
            summary.checkpoint.display()
        );
    }
    if summary.outcome == TrainOutcome::Interrupted {
        eprintln!(
            "interrupted: checkpoint {} written; continue with `poco train --data {} --out {} \
             --resume`",
            summary.checkpoint.display(),
            args.data.display(),
            args.out.display()
        );
    }
    Ok(match summary.outcome {
        TrainOutcome::Interrupted => ExitCode::from(EXIT_INTERRUPTED),
        TrainOutcome::Finished | TrainOutcome::Stopped => ExitCode::SUCCESS,
    })
}

fn fmt_loss(loss: Option<f32>) -> String {
    loss.map_or_else(|| "-".to_string(), |l| format!("{l:.5}"))
}

/// Train the in-hand pose estimator on labelled tactile samples.
#[derive(Args, Debug)]
pub struct TrainPoseArgs {
    /// Pose sequences (`poco collect-pose`) or demonstrations (`poco collect`).
    #[arg(long, value_name = "FILE.mcap")]
    data: PathBuf,
    /// Output directory (estimator, contact gate, metrics, report).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Policy config whose `[tactile]` section sets the estimator's architecture and whose
    /// `[pose_training]` section the training (default: paper-sized defaults).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Override pose_training.epochs.
    #[arg(long)]
    epochs: Option<usize>,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

/// Runs `poco train-pose`.
pub fn run_train_pose(args: TrainPoseArgs) -> Result<ExitCode> {
    let mut config = match &args.config {
        Some(path) => PolicyConfig::from_file(path)?,
        None => PolicyConfig::default(),
    };
    if let Some(e) = args.epochs {
        config.pose_training.epochs = e;
        config.validate()?;
    }
    let report = train_pose(&config, &args.data, &args.out, ProgressMode::Auto)
        .with_context(|| format!("poco train-pose --out {}", args.out.display()))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        let e = &report.errors;
        println!(
            "{}: {} error over {} samples: translation {:.2} mm mean ({:.2} median), rotation \
             {:.2}° mean ({:.2}° median); gate thresholds {:.4} / {:.4}",
            report.out.display(),
            report.evaluated_on,
            e.count,
            e.translation_mm_mean,
            e.translation_mm_median,
            e.rotation_deg_mean,
            e.rotation_deg_median,
            report.gate_thresholds[0],
            report.gate_thresholds[1]
        );
    }
    Ok(ExitCode::SUCCESS)
}
