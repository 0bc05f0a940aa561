//! `poco analyze`: the paper's denoising analyses (Figs. 7b, 7c, 8) of trained runs on the
//! observations of a data file. Thin over poco-eval's `analyze` module.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use poco_eval::analyze::{AnalyzeOptions, analyze, markdown};
use poco_eval::progress::ProgressMode;

/// Analyse how trained policies denoise: directionality, few-step paths, diversity.
#[derive(Args, Debug)]
pub struct AnalyzeArgs {
    /// Run directory or shipped model (repeat to compare samplers on the same observations).
    #[arg(long = "run", value_name = "DIR", required = true)]
    runs: Vec<PathBuf>,
    /// Episodes to take observations and demonstrated chunks from (held-out ones, e.g. from
    /// `poco collect --seed 1000`).
    #[arg(long, value_name = "FILE")]
    data: PathBuf,
    /// Output folder (analysis.json, analysis.md and four PNGs).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Observations averaged in the directionality curves.
    #[arg(long, default_value_t = 16, value_parser = crate::at_least_one)]
    observations: usize,
    /// Chunks drawn for one observation in the diversity analysis.
    #[arg(long, default_value_t = 100)]
    samples: usize,
    /// Step counts of the few-step paths.
    #[arg(long, value_delimiter = ',', default_value = "1,2,5")]
    few_steps: Vec<usize>,
    /// Seed of the observation draw and of the sampler noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print the report as JSON (it is written to OUT either way).
    #[arg(long)]
    json: bool,
}

/// Runs `poco analyze`.
pub fn run(args: AnalyzeArgs) -> Result<()> {
    let options = AnalyzeOptions {
        runs: args.runs.clone(),
        data: args.data.clone(),
        out: args.out.clone(),
        observations: args.observations,
        samples: args.samples,
        few_steps: args.few_steps.clone(),
        seed: args.seed,
        progress: ProgressMode::Auto,
    };
    let report = analyze(&options)
        .with_context(|| format!("poco analyze --data {}", args.data.display()))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!("{}", markdown(&report));
        println!("written: {}", args.out.display());
    }
    Ok(())
}
