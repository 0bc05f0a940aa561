//! `poco bench`: batch-1 inference latency per configuration and sampler step count, no
//! simulator in the loop. Thin over poco-eval's `bench` module.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;
use poco_eval::PolicyConfig;
use poco_eval::bench::{BenchOptions, bench, markdown, toml_files};
use poco_eval::demo::{DP3_TOML, POCODP3_TOML};
use poco_eval::progress::ProgressMode;

/// Time policy inference (encoders + denoising) at batch 1.
#[derive(Args, Debug)]
pub struct BenchArgs {
    /// Policy config (repeatable). Default: every configs/cpu/*.toml under the current
    /// directory, or the demo's embedded configs when there is none.
    #[arg(long, value_name = "FILE")]
    config: Vec<PathBuf>,
    /// Every .toml file of this folder (repeatable), e.g. configs/paper.
    #[arg(long, value_name = "DIR")]
    dir: Vec<PathBuf>,
    /// Sampling steps (repeatable; default: each config's own).
    #[arg(long)]
    steps: Vec<usize>,
    /// Timed calls per row.
    #[arg(long, default_value_t = 20)]
    repeat: usize,
    /// Untimed calls first.
    #[arg(long, default_value_t = 3)]
    warmup: usize,
    /// The inference U-Net's weights: `f32` (default) or `bf16` (see `poco eval --help`).
    #[arg(long, value_name = "f32|bf16", default_value = "f32", action = clap::ArgAction::Set, value_parser = crate::parse_unet_weights)]
    unet_weights: bool,
    /// Print JSON instead of a Markdown table.
    #[arg(long)]
    json: bool,
}

fn load(path: &Path) -> Result<(String, PolicyConfig)> {
    Ok((path.display().to_string(), PolicyConfig::from_file(path)?))
}

/// Runs `poco bench`.
pub fn run(args: BenchArgs) -> Result<()> {
    let mut configs = Vec::new();
    for path in &args.config {
        configs.push(load(path)?);
    }
    for dir in &args.dir {
        let files = toml_files(dir)?;
        if files.is_empty() {
            bail!("{}: no .toml config in this folder", dir.display());
        }
        for f in files {
            configs.push(load(&f)?);
        }
    }
    if configs.is_empty() {
        let cpu = Path::new("configs/cpu");
        if cpu.is_dir() {
            for f in toml_files(cpu)? {
                configs.push(load(&f)?);
            }
        } else {
            for (name, text) in [
                ("demo/pocodp3 (embedded)", POCODP3_TOML),
                ("demo/dp3 (embedded)", DP3_TOML),
            ] {
                configs.push((name.to_string(), PolicyConfig::from_toml_str(text)?));
            }
        }
    }
    let report = bench(&BenchOptions {
        configs,
        steps: args.steps.clone(),
        repeat: args.repeat,
        warmup: args.warmup,
        bf16_unet: args.unet_weights,
        progress: ProgressMode::Auto,
    })
    .context("poco bench")?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!("{}", markdown(&report));
    }
    Ok(())
}
