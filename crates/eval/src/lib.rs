//! # poco-eval
//!
//! Composes a policy from a TOML config (point-cloud encoder, tactile encoder, fusion, denoiser,
//! action generator), builds datasets from recorded episodes, trains, evaluates in simulation,
//! runs ablation grids and writes reports. It also holds the `poco` command-line tool.
#![deny(missing_docs)]
