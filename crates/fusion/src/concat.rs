//! Concatenation fusions: the "w/o Attn" ablation and its variants (docs/methods.md §6).

use poco_tensor::Tensor;

use crate::error::{FusionError, Result};
use crate::{Features, Fusion, FusionOutput, check_shape, require};

/// One of the three features a fusion can take.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FeatureKind {
    /// The point-cloud feature `F_pc`.
    PointCloud,
    /// The pose-aware feature `F_pose` (or the "w/o PoseEst" image feature in its place).
    Pose,
    /// The contact-aware feature `F_contact`.
    Contact,
}

impl FeatureKind {
    fn label(self) -> &'static str {
        match self {
            FeatureKind::PointCloud => "F_pc",
            FeatureKind::Pose => "F_pose",
            FeatureKind::Contact => "F_contact",
        }
    }
}

/// Concatenates the listed features in order, without parameters.
///
/// - [`ConcatFusion::without_attention`]: `[F_pc; F_pose]`, the paper's "w/o Attn" ablation,
///   which drops `F_contact` as well as the attention;
/// - [`ConcatFusion::with_contact`]: `[F_pc; F_pose; F_contact]`, which keeps `F_contact` so
///   the two changes of that ablation can be measured apart;
/// - any other list, e.g. `[F_pc; F_contact]` for a contact-only tactile encoder, or `[F_pc]`
///   for plain DP3.
#[derive(Clone, Debug, PartialEq)]
pub struct ConcatFusion {
    parts: Vec<FeatureKind>,
    dim: usize,
}

impl ConcatFusion {
    /// Concatenation of `parts`, each `[B, dim]`; fails on an empty or repeating list.
    pub fn new(parts: Vec<FeatureKind>, dim: usize) -> Result<Self> {
        if parts.is_empty() || dim == 0 {
            return Err(FusionError::InvalidConfig(
                "concat fusion needs at least one feature and dim > 0".into(),
            ));
        }
        for (i, p) in parts.iter().enumerate() {
            if parts[..i].contains(p) {
                return Err(FusionError::InvalidConfig(format!(
                    "concat fusion lists {} twice",
                    p.label()
                )));
            }
        }
        Ok(Self { parts, dim })
    }

    /// `[F_pc; F_pose]` ("w/o Attn").
    pub fn without_attention(dim: usize) -> Result<Self> {
        Self::new(vec![FeatureKind::PointCloud, FeatureKind::Pose], dim)
    }

    /// `[F_pc; F_pose; F_contact]`.
    pub fn with_contact(dim: usize) -> Result<Self> {
        Self::new(
            vec![
                FeatureKind::PointCloud,
                FeatureKind::Pose,
                FeatureKind::Contact,
            ],
            dim,
        )
    }

    /// The features concatenated, in order.
    pub fn parts(&self) -> &[FeatureKind] {
        &self.parts
    }
}

impl Fusion for ConcatFusion {
    fn fuse(&self, features: &Features<'_>) -> Result<FusionOutput> {
        const NAME: &str = "concat";
        let batch = check_shape(NAME, "F_pc", features.f_pc, self.dim, None)?;
        let mut chosen: Vec<&Tensor> = Vec::with_capacity(self.parts.len());
        for &part in &self.parts {
            let t = match part {
                FeatureKind::PointCloud => features.f_pc,
                FeatureKind::Pose => require(NAME, "F_pose", features.f_pose)?,
                FeatureKind::Contact => require(NAME, "F_contact", features.f_contact)?,
            };
            check_shape(NAME, part.label(), t, self.dim, Some(batch))?;
            chosen.push(t);
        }
        let fused = if chosen.len() == 1 {
            chosen[0].clone()
        } else {
            Tensor::concat(&chosen, 1)?
        };
        Ok(FusionOutput {
            fused,
            attention: None,
        })
    }

    fn out_dim(&self) -> usize {
        self.dim * self.parts.len()
    }

    fn name(&self) -> &'static str {
        "concat"
    }
}
