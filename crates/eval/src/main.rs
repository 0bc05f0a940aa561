//! `poco`: the command-line tool of the poco visual-tactile imitation-learning framework.

use clap::Parser;

/// poco — visual-tactile imitation learning (PoCoDP3, Diffusion Policy, DP3) on a CPU.
#[derive(Parser, Debug)]
#[command(name = "poco", version)]
struct Cli {}

fn main() -> anyhow::Result<()> {
    let _cli = Cli::parse();
    Ok(())
}
