//! `poco`: the command-line tool of the poco visual-tactile imitation-learning framework.
//!
//! A thin dispatcher: each subcommand lives in its own `cli_*.rs` module.

mod cli_data;
mod cli_robot;
mod cli_train;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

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
    /// Show what is inside a poco MCAP file.
    Inspect(cli_data::InspectArgs),
    /// Train a policy from a TOML config on recorded demonstrations.
    Train(cli_train::TrainArgs),
    /// Train the in-hand pose estimator on labelled tactile samples.
    TrainPose(cli_train::TrainPoseArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Robot(args) => cli_robot::run(args).map(|()| ExitCode::SUCCESS),
        Command::Collect(args) => cli_data::run_collect(args).map(|()| ExitCode::SUCCESS),
        Command::CollectPose(args) => cli_data::run_collect_pose(args).map(|()| ExitCode::SUCCESS),
        Command::Inspect(args) => cli_data::run_inspect(args).map(|()| ExitCode::SUCCESS),
        Command::Train(args) => cli_train::run_train(args),
        Command::TrainPose(args) => cli_train::run_train_pose(args),
    };
    match result {
        Ok(code) => code,
        Err(error) => {
            // One line: the error and its causes joined by ": ".
            eprintln!("error: {error:#}");
            ExitCode::FAILURE
        }
    }
}
