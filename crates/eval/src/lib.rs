//! # poco-eval
//!
//! Runs trained poco policies in simulation and reports on them — the top of the research
//! loop:
//!
//! - [`rollout`]: a policy (or the scripted expert) driving poco-sim, with receding-horizon or
//!   temporally ensembled execution;
//! - [`evaluate`]: success over held-out initial states with Wilson intervals ([`stats`]),
//!   latency, per-episode rows, JSON and Markdown reports;
//! - [`ablate`]: an ablation grid from one TOML file (collection, pose estimators, trainings,
//!   evaluations per checkpoint), resumable, with its table and [`charts`];
//! - [`bench`](mod@bench): inference latency per action chunk; [`demo`]: the whole loop in minutes.
//!
//! It composes the crates below it: poco-policy (the policy), poco-train (collection and
//! training). Their modules are re-exported here under the names poco-eval always gave them
//! (`poco_eval::config`, `poco_eval::train`, …), so code written against the single crate keeps
//! compiling.
#![deny(missing_docs)]

pub mod ablate;
pub mod analyze;
pub mod bench;
pub mod charts;
pub mod demo;
#[cfg(test)]
mod eval_testing;
pub mod evaluate;
pub mod rollout;
pub mod stats;

pub use poco_policy::{EvalError, Policy, PolicyConfig, Prediction, Result};
pub use poco_policy::{config, inputs, policy, sensors, testing};
pub use poco_train::{collect, dataset, plot, progress, train, train_pose};

use poco_policy::error;
