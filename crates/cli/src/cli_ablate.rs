//! `poco ablate`: train and evaluate a grid of variants × tasks × seeds and write Table I.
//! Thin over poco-eval's `ablate` module.
//!
//! Ctrl-C lets the current training step finish and checkpoint (or the current evaluation
//! finish), then stops with status 130; the same command continues the grid.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Args;
use poco_eval::ablate::{AblateOptions, ablate, table_markdown};
use poco_eval::progress::ProgressMode;

use crate::EXIT_INTERRUPTED;

/// Train and evaluate an ablation grid (variants × tasks × training seeds); resumable.
#[derive(Args, Debug)]
pub struct AblateArgs {
    /// Ablation file (e.g. configs/ablations/sim-table-cpu.toml).
    #[arg(long, value_name = "FILE")]
    config: PathBuf,
    /// Output folder (data, runs, cell records, tables); rerun to continue.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Only rebuild the tables from the finished cells.
    #[arg(long)]
    table_only: bool,
    /// Print the table as JSON.
    #[arg(long)]
    json: bool,
}

/// Runs `poco ablate`.
pub fn run(args: AblateArgs) -> Result<ExitCode> {
    let summary = ablate(&AblateOptions {
        config: args.config.clone(),
        out: args.out.clone(),
        table_only: args.table_only,
        progress: ProgressMode::Auto,
        interrupt: Some(crate::interrupt_flag(
            "interrupt: stopping after the current step (rerun the command to continue) …",
            Some("second interrupt: exiting now (finished cells and checkpoints are kept)"),
        )?),
    })
    .with_context(|| format!("poco ablate --config {}", args.config.display()))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary.table)?);
    } else {
        println!("{}", table_markdown(&summary.table));
        println!(
            "{}/{} cells complete ({} this run){}",
            summary.complete,
            summary.cells,
            summary.ran,
            if summary.interrupted {
                "; interrupted — rerun to continue"
            } else {
                ""
            }
        );
        for f in &summary.files {
            println!("written: {}", f.display());
        }
    }
    Ok(if summary.interrupted {
        ExitCode::from(EXIT_INTERRUPTED)
    } else {
        ExitCode::SUCCESS
    })
}
