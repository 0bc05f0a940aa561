//! `poco ablate`: train and evaluate a grid of variants × tasks × seeds and write Table I.
//! Thin over poco-eval's `ablate` module.
//!
//! Ctrl-C (or SIGTERM) lets the current training step finish and checkpoint (or the current
//! evaluation finish), then stops with status 130; the same command continues the grid, and a
//! `--cell` run again resumes its cell.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::Args;
use poco_eval::ablate::{
    AblateOptions, Ablation, CellOutcome, CellState, SlurmOverrides, ablate, load_grid, run_cell,
    run_prep, status, status_markdown, submit, table_markdown, write_slurm,
};
use poco_eval::progress::ProgressMode;

use crate::EXIT_INTERRUPTED;

/// Train and evaluate an ablation grid (variants × tasks × training seeds); resumable. Also
/// runs it on Slurm as job arrays (`--slurm [--submit]`), one cell or task's data per process
/// (`--cell I`, `--prep T`), and reports on an output folder (`--status DIR`, `--collect DIR`).
#[derive(Args, Debug)]
pub struct AblateArgs {
    /// Ablation file (e.g. configs/ablations/sim-table.toml); optional with --status /
    /// --collect (the output folder records it).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Output folder (data, runs, cell records, tables); rerun to continue.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Only rebuild the tables from the finished cells.
    #[arg(long)]
    table_only: bool,
    /// Print the table (or status) as JSON.
    #[arg(long)]
    json: bool,
    /// Write Slurm job arrays for the grid under OUT/slurm/ (prep: one task's data and pose
    /// estimators per index; cells: one cell per index, after the prep array succeeded).
    #[arg(long)]
    slurm: bool,
    /// With --slurm: submit both arrays with sbatch and record their job ids.
    #[arg(long, requires = "slurm")]
    submit: bool,
    /// Run one cell (what each array task of the cells job runs); idempotent and resumable.
    #[arg(long, value_name = "I", conflicts_with_all = ["slurm", "prep", "table_only"])]
    cell: Option<usize>,
    /// Make one task's data and pose estimators (what each prep array task runs).
    #[arg(long, value_name = "T", conflicts_with_all = ["slurm", "table_only"])]
    prep: Option<usize>,
    /// Show done / running / failed / pending per cell of the grid in DIR.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["out", "slurm", "cell", "prep", "collect"])]
    status: Option<PathBuf>,
    /// Assemble the table from the finished cells in DIR; list the missing and failed ones.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["out", "slurm", "cell", "prep"])]
    collect: Option<PathBuf>,
    /// Slurm partition (over the file's `[slurm] partition`).
    #[arg(long, requires = "slurm")]
    partition: Option<String>,
    /// Slurm account (over `[slurm] account`).
    #[arg(long, requires = "slurm")]
    account: Option<String>,
    /// CPUs per array task, also the training thread count (over `[slurm] cpus_per_task`).
    #[arg(long, requires = "slurm")]
    cpus_per_task: Option<usize>,
    /// Memory per array task, Slurm syntax (over `[slurm] mem`).
    #[arg(long, requires = "slurm")]
    mem: Option<String>,
    /// Time limit per cell, Slurm syntax (over `[slurm] time`).
    #[arg(long, requires = "slurm")]
    time: Option<String>,
}

fn interrupt() -> Result<std::sync::Arc<std::sync::atomic::AtomicBool>> {
    crate::interrupt_flag(
        "interrupt: stopping after the current step (rerun the command to continue) …",
        Some("second interrupt: exiting now (finished cells and checkpoints are kept)"),
    )
}

/// Runs `poco ablate`.
pub fn run(args: AblateArgs) -> Result<ExitCode> {
    if let Some(dir) = &args.status {
        let ablation = load_grid(dir, args.config.as_deref())?;
        let rows = status(&ablation, dir)?;
        if args.json {
            println!("{}", serde_json::to_string_pretty(&rows)?);
        } else {
            print!("{}", status_markdown(&rows));
        }
        return Ok(ExitCode::SUCCESS);
    }
    if let Some(dir) = &args.collect {
        let ablation = load_grid(dir, args.config.as_deref())?;
        let summary = ablate(&AblateOptions {
            config: ablation.file.clone(),
            out: dir.clone(),
            table_only: true,
            progress: ProgressMode::Auto,
            interrupt: None,
        })?;
        let missing: Vec<_> = status(&ablation, dir)?
            .into_iter()
            .filter(|r| r.state != CellState::Done)
            .collect();
        if args.json {
            println!(
                "{}",
                serde_json::to_string_pretty(&serde_json::json!({
                    "table": summary.table,
                    "missing": missing,
                }))?
            );
        } else {
            println!("{}", table_markdown(&summary.table));
            println!("{}/{} cells complete", summary.complete, summary.cells);
            for r in &missing {
                println!(
                    "missing: cell {} ({} on {}, seed {}): {:?} — {} (log {})",
                    r.cell.index,
                    r.cell.label,
                    r.cell.task,
                    r.cell.seed,
                    r.state,
                    r.detail,
                    r.log.display()
                );
            }
            for f in &summary.files {
                println!("written: {}", f.display());
            }
        }
        return Ok(ExitCode::SUCCESS);
    }
    let (Some(config), Some(out)) = (args.config.clone(), args.out.clone()) else {
        bail!("poco ablate needs --config FILE and --out DIR (or --status DIR / --collect DIR)");
    };
    let options = |interrupt| AblateOptions {
        config: config.clone(),
        out: out.clone(),
        table_only: args.table_only,
        progress: ProgressMode::Auto,
        interrupt,
    };
    let context = || format!("poco ablate --config {}", config.display());
    if args.slurm {
        let ablation = Ablation::load(&config).with_context(context)?;
        let poco = std::env::current_exe().context("locating the poco binary")?;
        let mut plan = write_slurm(
            &ablation,
            &out,
            &SlurmOverrides {
                partition: args.partition.clone(),
                account: args.account.clone(),
                cpus_per_task: args.cpus_per_task,
                mem: args.mem.clone(),
                time: args.time.clone(),
            },
            &poco,
        )
        .with_context(context)?;
        if args.submit {
            let jobs = submit(&mut plan, &out).with_context(context)?;
            eprintln!(
                "submitted: prep array {} ({} tasks), cells array {} ({} cells, after the prep array succeeded); `poco ablate --status {}` shows progress",
                jobs.prep,
                plan.prep_tasks,
                jobs.cells,
                plan.cells,
                out.display()
            );
        }
        if args.json {
            println!("{}", serde_json::to_string_pretty(&plan)?);
        } else {
            for f in [&plan.prep_script, &plan.cells_script, &plan.submit_script] {
                println!("written: {}", f.display());
            }
            if !args.submit {
                println!("submit with: {}", plan.submit_script.display());
            }
        }
        return Ok(ExitCode::SUCCESS);
    }
    if let Some(index) = args.cell {
        let ablation = Ablation::load(&config).with_context(context)?;
        let outcome = run_cell(&ablation, &options(Some(interrupt()?)), index)
            .with_context(|| format!("poco ablate --cell {index}"))?;
        return Ok(match outcome {
            CellOutcome::Complete => {
                eprintln!("cell {index}: complete");
                ExitCode::SUCCESS
            }
            CellOutcome::Interrupted => {
                eprintln!("cell {index}: interrupted after a checkpoint; run it again to resume");
                ExitCode::from(EXIT_INTERRUPTED)
            }
        });
    }
    if let Some(task) = args.prep {
        let ablation = Ablation::load(&config).with_context(context)?;
        run_prep(&ablation, &options(None), task)
            .with_context(|| format!("poco ablate --prep {task}"))?;
        eprintln!("prep {task}: done");
        return Ok(ExitCode::SUCCESS);
    }
    let summary = ablate(&options(Some(interrupt()?))).with_context(context)?;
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
