//! # poco-train
//!
//! Everything that makes a trained policy out of demonstrations:
//!
//! - [`collect`]: scripted-expert demonstrations and pose data from poco-sim into MCAP;
//! - [`dataset::Dataset`]: episodes → windows of To observations and H actions (Diffusion
//!   Policy's sampler, padding To−1 before and Ta−1 after), split by episode, min–max
//!   normalised; observations stored once, windows as indices; the frozen pose front end's
//!   `[T̂; c]` cached per observation;
//! - [`train::train`]: AdamW, cosine schedule with warm-up, EMA, data-parallel shards that are
//!   bit-reproducible, checkpoints that resume exactly, a run lock, metrics and a loss curve;
//! - [`train_pose::train_pose`]: the in-hand pose estimator and its contact gate;
//! - [`progress`] and [`plot`]: progress lines and PNG curves.
//!
//! The policy itself (config, encoders, checkpoints) is poco-policy's.
#![deny(missing_docs)]

pub mod collect;
pub mod dataset;
pub mod plot;
pub mod progress;
pub mod train;
pub mod train_pose;

// The policy crate's modules, by the names this crate's code uses for them.
#[cfg(test)]
use poco_policy::testing;
use poco_policy::{config, error, policy};
