//! `poco eval`: closed-loop evaluation of a trained run in simulation. Thin over poco-eval's
//! `evaluate` module.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use poco_diffusion::TimestepSpacing;
use poco_eval::evaluate::{DEFAULT_EVAL_SEED, EvalOptions, default_workers, evaluate, markdown};
use poco_eval::policy::WeightsChoice;
use poco_eval::progress::ProgressMode;

/// Evaluate a trained policy in simulation (receding horizon: execute Ta of H, re-plan).
#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Run directory (`poco train --out DIR`); its newest checkpoint is evaluated.
    #[arg(long, value_name = "DIR")]
    run: PathBuf,
    /// Episodes (environment initialisations).
    #[arg(long, default_value_t = 50)]
    episodes: usize,
    /// Seed of the first episode; episode k uses seed + k. The default is held out from
    /// training data (`poco collect` seeds start at 0).
    #[arg(long, default_value_t = DEFAULT_EVAL_SEED)]
    seed: u64,
    /// Sampling steps (default: the config's; paper Fig. 7a sweeps them).
    #[arg(long)]
    steps: Option<usize>,
    /// Task (default: the config's).
    #[arg(long)]
    task: Option<String>,
    /// Episodes run in parallel (results are identical to one worker).
    #[arg(long, default_value_t = default_workers(), value_parser = crate::at_least_one)]
    workers: usize,
    /// Evaluate the live weights instead of the EMA.
    #[arg(long)]
    live_weights: bool,
    /// Evaluate this checkpoint (`step-…` under RUN/checkpoints/; runs trained with
    /// `training.keep_checkpoints = true` keep them all) instead of the newest.
    #[arg(long, value_name = "NAME")]
    checkpoint: Option<String>,
    /// Cut episodes after this many control steps (default: the task's limit).
    #[arg(long)]
    max_steps: Option<usize>,
    /// Actions executed per sampled chunk, Ta (default: the config's `horizon.action_steps`;
    /// 1 … H − To + 1)
    #[arg(long)]
    action_steps: Option<usize>,
    /// Temporal ensembling (ACT): sample a chunk every control step and execute the mean of every
    /// chunk's prediction for it, weighted exp(−M·i) from the oldest (M = 0: plain mean; ACT
    /// uses 0.01). Replaces the receding horizon's Ta.
    #[arg(long, value_name = "M", conflicts_with = "action_steps")]
    temporal_ensemble: Option<f32>,
    /// DDIM / DDPM timestep grid: `leading` (diffusers 0.11's, which DP and DP3 pin) or
    /// `trailing` (starts at the noisiest training step; default: the config's).
    #[arg(long, value_parser = parse_spacing)]
    spacing: Option<TimestepSpacing>,
    /// The inference U-Net's weights: `f32` (default) or `bf16` (rounded to bfloat16 and
    /// widened exactly in the kernels: faster at batch 1, outputs within the weights' rounding;
    /// docs/benchmarks.md). Reports of `bf16` carry `_bf16` in their file names.
    #[arg(long, value_name = "f32|bf16", default_value = "f32", action = clap::ArgAction::Set, value_parser = crate::parse_unet_weights)]
    unet_weights: bool,
    /// Print the report as JSON (it is written to RUN/eval/ as JSON and Markdown either way).
    #[arg(long)]
    json: bool,
}

fn parse_spacing(text: &str) -> std::result::Result<TimestepSpacing, String> {
    match text {
        "leading" => Ok(TimestepSpacing::Leading),
        "trailing" => Ok(TimestepSpacing::Trailing),
        other => Err(format!("`{other}`: expected `leading` or `trailing`")),
    }
}

/// Runs `poco eval`.
pub fn run(args: EvalArgs) -> Result<()> {
    let options = EvalOptions {
        run_dir: args.run.clone(),
        episodes: args.episodes,
        seed: args.seed,
        steps: args.steps,
        task: args.task.clone(),
        workers: args.workers,
        weights: if args.live_weights {
            WeightsChoice::Live
        } else {
            WeightsChoice::Ema
        },
        checkpoint: args.checkpoint.clone(),
        max_steps: args.max_steps,
        action_steps: args.action_steps,
        temporal_ensemble: args.temporal_ensemble,
        spacing: args.spacing,
        bf16_unet: args.unet_weights,
        write: true,
        progress: ProgressMode::Auto,
    };
    let report =
        evaluate(&options).with_context(|| format!("poco eval --run {}", args.run.display()))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!("{}", markdown(&report));
        for f in &report.files {
            println!("written: {}", f.display());
        }
    }
    Ok(())
}
