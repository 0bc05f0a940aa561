//! # poco-eval
//!
//! Composes a policy from a TOML config, turns recorded demonstrations into training windows,
//! trains, and runs the result — the research loop on top of poco's other crates. It also holds
//! the `poco` command-line tool (a thin binary over this library).
//!
//! - [`PolicyConfig`] ([`config`]): every component and size by name; unknown keys and bad
//!   values fail before any work, naming the key path and the allowed values.
//! - [`dataset::Dataset`]: episodes → windows of To observations and H actions (Diffusion
//!   Policy's sampler, padding To−1 before and Ta−1 after), split by episode, min–max
//!   normalised; observations stored once, windows as indices.
//! - [`Policy`] ([`policy`]): observation encoder (DP3 point cloud, dual-branch tactile with the
//!   frozen pose estimator, contact-driven attention, state MLP; or the DP image baseline) →
//!   condition → conditional U-Net → action generator. [`Policy::predict`] samples one chunk
//!   with the packed inference U-Net; [`Policy::load`] reads a run directory (EMA weights).
//! - [`train::train`]: AdamW, cosine schedule with warm-up, EMA, checkpoints that resume
//!   exactly, metrics and a loss curve; [`train_pose::train_pose`] for the pose estimator.
//! - [`collect`]: scripted-expert demonstrations and pose data from poco-sim into MCAP.
//!
//! The traits live in the crates composed here: `PointCloudEncoder` (poco-pointcloud),
//! `TactileEncoder` pieces (poco-tactile), `Fusion` (poco-fusion), `Denoiser` and
//! `ActionGenerator` (poco-diffusion). An ablation is a config file, not code.
//!
//! ```
//! use poco_eval::PolicyConfig;
//! use poco_eval::dataset::{AffineNormalizer, InputSpec, Normalizer};
//! use poco_eval::policy::Policy;
//!
//! // DP3 in miniature: 16 points and the state, no touch, a small U-Net, DDIM.
//! let config = PolicyConfig::from_toml_str(r#"
//!     [point_cloud]
//!     points = 16
//!     [tactile]
//!     encoder = "none"
//!     [fusion]
//!     kind = "none"
//!     [denoiser]
//!     down_dims = [16, 32, 64]
//!     [generator]
//!     kind = "ddim"
//!     [sampling]
//!     steps = 3
//! "#)?;
//! let spec = InputSpec::new(&config, &poco_eval::testing::sane_sensor());
//! let identity = |d: usize| AffineNormalizer::from_limits(vec![-1.0; d], vec![1.0; d]);
//! let normalizer =
//!     Normalizer { action: identity(10), state: identity(10), points: Some(identity(3)) };
//! let policy = Policy::new(config, spec, normalizer, None)?;
//! assert_eq!(policy.encoder().condition_dim(), 2 * (64 + 64)); // To × [F_pc; state]
//! # Ok::<(), poco_eval::EvalError>(())
//! ```
#![deny(missing_docs)]

pub mod collect;
pub mod config;
pub mod dataset;
mod error;
pub mod plot;
pub mod policy;
pub mod progress;
pub mod testing;
pub mod train;
pub mod train_pose;
// Evaluation, ablations, benchmarks and the demo (rollouts in poco-sim and their reports).
pub mod ablate;
pub mod bench;
pub mod charts;
pub mod demo;
#[cfg(test)]
mod eval_testing;
pub mod evaluate;
pub mod rollout;
pub mod stats;

pub use config::PolicyConfig;
pub use error::{EvalError, Result};
pub use policy::{Policy, Prediction};
