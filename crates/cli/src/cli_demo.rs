//! `poco demo`: the research loop end to end on embedded defaults (collect, pose estimator,
//! PoCoDP3 and DP3, evaluation, comparison). Thin over poco-eval's `demo` module.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Args;
use poco_eval::demo::{DemoBudget, DemoOptions, demo, markdown};
use poco_eval::evaluate::default_workers;
use poco_eval::progress::ProgressMode;

use crate::EXIT_INTERRUPTED;

/// Collect demonstrations on plug-insert, train the pose estimator, PoCoDP3 and DP3, evaluate
/// both on held-out seeds and compare them (about ten minutes on two cores).
#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Output folder (default `poco-demo`, or `poco-demo-quick` with --quick); rerun to continue.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// A one-minute smoke run of every stage (tiny budget; the numbers mean nothing).
    #[arg(long)]
    quick: bool,
    /// Rollout worker threads.
    #[arg(long, default_value_t = default_workers(), value_parser = crate::at_least_one)]
    workers: usize,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
    /// Folder of shipped trained runs evaluated beside the demo's own (default `models`, when
    /// it exists).
    #[arg(long, value_name = "DIR")]
    models: Option<PathBuf>,
    /// Do not evaluate the shipped models.
    #[arg(long, conflicts_with = "models")]
    no_models: bool,
}

/// Runs `poco demo`.
pub fn run(args: DemoArgs) -> Result<ExitCode> {
    let (budget, default_out) = if args.quick {
        (DemoBudget::quick(), "poco-demo-quick")
    } else {
        (DemoBudget::full(), "poco-demo")
    };
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(default_out));
    let flag = crate::interrupt_flag(
        "interrupt: stopping after the current step (rerun to continue) …",
        None,
    )?;
    let mut options = DemoOptions::new(&out, budget);
    options.workers = args.workers;
    options.progress = ProgressMode::Auto;
    options.interrupt = Some(flag);
    options.shipped = if args.no_models {
        None
    } else {
        match args.models.clone() {
            Some(dir) if !dir.is_dir() => {
                anyhow::bail!("--models {}: not a directory", dir.display())
            }
            Some(dir) => Some(dir),
            None => Some(PathBuf::from(poco_eval::demo::SHIPPED_MODELS)).filter(|d| d.is_dir()),
        }
    };
    let report = demo(&options).with_context(|| format!("poco demo --out {}", out.display()))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!("{}", markdown(&report));
    }
    Ok(if report.interrupted {
        ExitCode::from(EXIT_INTERRUPTED)
    } else {
        ExitCode::SUCCESS
    })
}
