//! # poco-policy
//!
//! A policy composed from a TOML config — the plug board of poco's components. It holds what
//! a trained policy needs at inference time and nothing of training or evaluation:
//!
//! - [`PolicyConfig`] ([`config`]): the policy's own sections (horizons, actions, the DP image
//!   encoder, the state encoder, sampling, training hyper-parameters) beside the components'
//!   sections, which their crates own (`[point_cloud]` poco-pointcloud, `[tactile]`
//!   poco-tactile, `[fusion]` poco-fusion, `[denoiser]` and `[generator]` poco-diffusion). Each
//!   component's kind names an entry of its crate's registry, so code outside poco adds a
//!   component by registering it. Unknown keys and bad values fail before any work, naming the
//!   key path and the allowed values.
//! - [`inputs`]: what a policy reads from each observation ([`inputs::InputSpec`], derived from
//!   the encoders' capabilities), its batches and the min–max [`inputs::Normalizer`].
//! - [`Policy`] ([`policy`]): the observation encoder (trait objects built by the component
//!   sections: point-cloud encoder, tactile encoder, fusion; the DP image encoder; the state
//!   MLP) → condition → conditional U-Net → action generator. [`Policy::predict`] samples one
//!   chunk with the packed inference U-Net; [`Policy::load`] reads a run directory.
//! - [`sensors`]: what the simulator must render for a policy.
//!
//! Training lives in poco-train, evaluation in poco-eval, the command line in poco-cli.
//!
//! ```
//! use poco_policy::PolicyConfig;
//! use poco_policy::inputs::{AffineNormalizer, InputSpec, Normalizer};
//! use poco_policy::policy::Policy;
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
//! let spec = InputSpec::new(&config, &poco_policy::testing::sane_sensor());
//! let identity = |d: usize| AffineNormalizer::from_limits(vec![-1.0; d], vec![1.0; d]);
//! let normalizer =
//!     Normalizer { action: identity(10), state: identity(10), points: Some(identity(3)) };
//! let policy = Policy::new(config, spec, normalizer, None)?;
//! assert_eq!(policy.encoder().condition_dim(), 2 * (64 + 64)); // To × [F_pc; state]
//! # Ok::<(), poco_policy::EvalError>(())
//! ```
#![deny(missing_docs)]

pub mod config;
pub mod error;
pub mod inputs;
pub mod policy;
pub mod sensors;
pub mod testing;

pub use config::PolicyConfig;
pub use error::{EvalError, Result};
pub use policy::{Policy, Prediction};
