//! # poco-fusion
//!
//! Fusion of the point-cloud feature `F_pc`, the pose-aware feature `F_pose` and the
//! contact-aware feature `F_contact` into one condition vector per observation step, behind
//! the [`Fusion`] trait (PoCoDP3 paper, Sec. III-B, eqs. 5–8; docs/methods.md §6):
//!
//! - [`ContactAttention`]: contact-driven cross-modal attention; `F_contact` is the query, the
//!   two modality tokens are keys and values, and the weights `(α_pc, α_pose)` are returned;
//! - [`ConcatFusion`]: concatenation, as the "w/o Attn" ablation (`[F_pc; F_pose]`), the
//!   variant that keeps `F_contact`, or any other list of features.
//!
//! [`FusionConfig`] (the `[fusion]` section of a policy config) picks one by name from the
//! registry [`fusions`], so an ablation is a config change, and code outside poco adds a
//! fusion with [`register_fusion`] (a [`FusionFactory`]) without editing the crates that
//! compose a policy.
//!
//! ```
//! use poco_fusion::{Features, Fusion, FusionConfig, FusionInputs};
//! use poco_tensor::{ParamStore, Tensor};
//!
//! // What PoCoDP3's encoders give: F_pc, F_pose and F_contact, 64 values each.
//! let inputs = FusionInputs {
//!     vision_dim: 64,
//!     point_cloud: true,
//!     tactile_dim: 64,
//!     pose: true,
//!     contact: true,
//!     tactile_encoder: "dual_branch".into(),
//!     pose_encoders: vec!["dual_branch".into()],
//! };
//! let store = ParamStore::new(0);
//! let fusion = FusionConfig::default().build(&inputs, &store.root().pp("fusion"))?; // contact attention
//! let f = Tensor::ones(&[2, 64])?;
//! let out = fusion.fuse(&Features { f_pc: &f, f_pose: Some(&f), f_contact: Some(&f) })?;
//! assert_eq!(out.fused.dims(), &[2, 64]);
//! let alpha = out.attention.expect("attention reports its weights");
//! assert_eq!(alpha.dims(), &[2, 2]); // (α_pc, α_pose) per sample, summing to 1
//! # Ok::<(), poco_fusion::FusionError>(())
//! ```
#![deny(missing_docs)]

mod attention;
mod concat;
mod config;
mod error;

pub use attention::ContactAttention;
pub use concat::{ConcatFusion, FeatureKind};
pub use config::{FusionConfig, FusionFactory, FusionInputs, VisionOnly, fusions, register_fusion};
pub use error::{FusionError, Result};

use poco_tensor::Tensor;

/// The features of one batch of observation steps, each `[B, d]`. `F_pose` and `F_contact`
/// are optional because some tactile encoders (and plain DP3) do not produce them; a fusion
/// that needs a missing one fails with [`FusionError::MissingFeature`].
#[derive(Clone, Copy, Debug)]
pub struct Features<'a> {
    /// The point-cloud feature `F_pc`.
    pub f_pc: &'a Tensor,
    /// The pose-aware feature `F_pose`.
    pub f_pose: Option<&'a Tensor>,
    /// The contact-aware feature `F_contact`.
    pub f_contact: Option<&'a Tensor>,
}

/// What a fusion returns.
#[derive(Clone, Debug)]
pub struct FusionOutput {
    /// The fused feature `[B, out_dim]` (`F_fus` for attention).
    pub fused: Tensor,
    /// The attention weights `[B, 2]` (`α_pc`, `α_pose`) when the fusion has them.
    pub attention: Option<Tensor>,
}

/// Combines `F_pc`, `F_pose` and `F_contact` into one feature per sample.
pub trait Fusion: Send + Sync {
    /// Fuses one batch.
    fn fuse(&self, features: &Features<'_>) -> Result<FusionOutput>;
    /// Size of the fused feature.
    fn out_dim(&self) -> usize;
    /// The config name of this fusion.
    fn name(&self) -> &'static str;
}

pub(crate) fn require<'a>(
    fusion: &'static str,
    feature: &'static str,
    t: Option<&'a Tensor>,
) -> Result<&'a Tensor> {
    t.ok_or(FusionError::MissingFeature { fusion, feature })
}

/// Checks `t` is `[B, dim]` (with `B = batch` when given) and returns `B`.
pub(crate) fn check_shape(
    fusion: &'static str,
    feature: &'static str,
    t: &Tensor,
    dim: usize,
    batch: Option<usize>,
) -> Result<usize> {
    let d = t.dims();
    let ok = d.len() == 2 && d[1] == dim && batch.is_none_or(|b| b == d[0]);
    if ok {
        Ok(d[0])
    } else {
        Err(FusionError::FeatureShape {
            fusion,
            feature,
            expected: dim,
            got: d.to_vec(),
        })
    }
}
