//! `poco`: the command-line tool of the poco visual-tactile imitation-learning framework.
//!
//! A thin dispatcher: each subcommand lives in its own `cli_*.rs` module.

mod cli_ablate;
mod cli_analyze;
mod cli_bench;
mod cli_data;
mod cli_demo;
mod cli_eval;
mod cli_import;
mod cli_robot;
mod cli_sim;
mod cli_train;

use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::Context;
use clap::{Parser, Subcommand};

/// Exit status after an interrupt.
pub(crate) const EXIT_INTERRUPTED: u8 = 130;

/// Installs the Ctrl-C (SIGINT, SIGTERM, SIGHUP) handler of a long command: the first signal
/// prints `first` and raises the returned flag, which the command polls to stop cleanly; a
/// second one prints `second` (if any) and exits at once with [`EXIT_INTERRUPTED`].
pub(crate) fn interrupt_flag(
    first: &'static str,
    second: Option<&'static str>,
) -> anyhow::Result<Arc<AtomicBool>> {
    let flag = Arc::new(AtomicBool::new(false));
    let handler_flag = flag.clone();
    ctrlc::set_handler(move || {
        if handler_flag.swap(true, Ordering::SeqCst) {
            if let Some(second) = second {
                eprintln!("{second}");
            }
            std::process::exit(i32::from(EXIT_INTERRUPTED));
        }
        eprintln!("{first}");
    })
    .context("cannot install the Ctrl-C handler")?;
    Ok(flag)
}

/// A count that must be at least 1 (`--workers`, `--stop-after`, `--max-attempts`): 0 is
/// refused by name instead of being silently read as 1 or ignored.
pub(crate) fn at_least_one(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(0) => Err("must be at least 1".to_string()),
        Ok(n) => Ok(n),
        Err(e) => Err(e.to_string()),
    }
}

/// `--unet-weights`: `f32` → false, `bf16` → true (the inference U-Net on bfloat16 weights).
pub(crate) fn parse_unet_weights(s: &str) -> Result<bool, String> {
    match s {
        "f32" => Ok(false),
        "bf16" => Ok(true),
        other => Err(format!("`{other}`: expected `f32` or `bf16`")),
    }
}

/// poco — visual-tactile imitation learning (PoCoDP3, Diffusion Policy, DP3) on a CPU.
#[derive(Parser, Debug)]
#[command(name = "poco", version)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Robot model tools: links and limits, forward and inverse kinematics.
    Robot(cli_robot::RobotArgs),
    /// Record scripted-expert demonstrations in simulation (MCAP).
    Collect(cli_data::CollectArgs),
    /// Record the pose estimator's data set in simulation (MCAP).
    CollectPose(cli_data::CollectPoseArgs),
    /// Import other tools' recordings (ROS 2 bags, DP3 / Diffusion Policy zarr) as poco episodes.
    Import(cli_import::ImportArgs),
    /// Show what is inside a poco MCAP file.
    Inspect(cli_data::InspectArgs),
    /// Train a policy from a TOML config on recorded demonstrations.
    Train(cli_train::TrainArgs),
    /// Train the in-hand pose estimator on labelled tactile samples.
    TrainPose(cli_train::TrainPoseArgs),
    /// Evaluate a trained policy in simulation: success rate with a 95 % interval, latency.
    Eval(cli_eval::EvalArgs),
    /// Train and evaluate a grid of variants × tasks × seeds (Table I); resumable.
    Ablate(cli_ablate::AblateArgs),
    /// How trained policies denoise (Figs. 7b, 7c, 8): directionality, few-step paths, diversity.
    Analyze(cli_analyze::AnalyzeArgs),
    /// Batch-1 inference latency per configuration and sampler steps (no simulator).
    Bench(cli_bench::BenchArgs),
    /// The whole loop in minutes on embedded defaults: collect, train, evaluate, compare.
    Demo(cli_demo::DemoArgs),
    /// One picture of a simulated episode: RGB views, point cloud, tactile images, state.
    Render(cli_sim::RenderArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // Keep freed activation buffers for reuse instead of faulting in fresh pages every op
    // (docs/benchmarks.md, "Training throughput").
    poco_tensor::profile::tune_allocator_for_training();
    let result = match cli.command {
        Command::Robot(args) => cli_robot::run(args).map(|()| ExitCode::SUCCESS),
        Command::Collect(args) => cli_data::run_collect(args).map(|()| ExitCode::SUCCESS),
        Command::CollectPose(args) => cli_data::run_collect_pose(args).map(|()| ExitCode::SUCCESS),
        Command::Import(args) => cli_import::run(args).map(|()| ExitCode::SUCCESS),
        Command::Inspect(args) => cli_data::run_inspect(args).map(|()| ExitCode::SUCCESS),
        Command::Train(args) => cli_train::run_train(args),
        Command::TrainPose(args) => cli_train::run_train_pose(args),
        Command::Eval(args) => cli_eval::run(args).map(|()| ExitCode::SUCCESS),
        Command::Ablate(args) => cli_ablate::run(args),
        Command::Analyze(args) => cli_analyze::run(args).map(|()| ExitCode::SUCCESS),
        Command::Bench(args) => cli_bench::run(args).map(|()| ExitCode::SUCCESS),
        Command::Demo(args) => cli_demo::run(args),
        Command::Render(args) => cli_sim::run(args).map(|()| ExitCode::SUCCESS),
    };
    match result {
        Ok(code) => code,
        Err(error) => {
            eprintln!("error: {}", one_line(&error));
            ExitCode::FAILURE
        }
    }
}

/// The error and its causes joined by ": ", leaving out a cause whose text the message
/// already ends with (error types that print their source would show an OS error twice).
fn one_line(error: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in error.chain() {
        let text = cause.to_string();
        if out.ends_with(&text) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&text);
    }
    out
}
