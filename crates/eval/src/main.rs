//! `poco`: the command-line tool of the poco visual-tactile imitation-learning framework.
//!
//! A thin dispatcher: each subcommand lives in its own `cli_*.rs` module.

mod cli_robot;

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
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Robot(args) => cli_robot::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            // One line: the error and its causes joined by ": ".
            eprintln!("error: {error:#}");
            ExitCode::FAILURE
        }
    }
}
