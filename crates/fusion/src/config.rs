//! The `[fusion]` section of a policy config and the registry of fusions it names.
//!
//! A fusion is picked by `kind`; the built-ins are `contact_attention` (PoCoDP3, eqs. 5–8),
//! `concat` (`[F_pc; F_pose]`, the paper's "w/o Attn"), `concat_contact`
//! (`[F_pc; F_pose; F_contact]`, or `[F_pc; F_contact]` without `F_pose`) and `none` (the
//! vision feature alone: DP3, DP). Code outside this crate adds its own with
//! [`register_fusion`]; its keys go in a `[fusion.params]` table, which the factory reads.
//!
//! Before anything is built, a policy describes what its encoders produce as
//! [`FusionInputs`] (derived from their capabilities), and [`FusionConfig::check`] asks the
//! fusion whether it can combine them; errors name the config key to change.

use std::sync::{Arc, LazyLock};

use poco_tensor::VarBuilder;
use poco_tensor::registry::Registry;
use serde::{Deserialize, Serialize};

use crate::error::{FusionError, Result};
use crate::{ConcatFusion, ContactAttention, FeatureKind, Features, Fusion, FusionOutput};

/// What the encoders of a policy give a fusion, known from their capabilities before any
/// parameter exists.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FusionInputs {
    /// Size of the vision feature (`F_pc`, or the camera features of the image baseline); 0
    /// without vision (the state oracle).
    pub vision_dim: usize,
    /// Whether the vision feature is a point-cloud feature `F_pc` (the touch fusions need
    /// one).
    pub point_cloud: bool,
    /// Size of `F_pose` and `F_contact` (the tactile encoder's feature size).
    pub tactile_dim: usize,
    /// Whether the tactile encoder gives `F_pose`.
    pub pose: bool,
    /// Whether it gives `F_contact`.
    pub contact: bool,
    /// The tactile encoder's config name, for messages.
    pub tactile_encoder: String,
    /// The tactile encoders that give `F_pose`, for messages.
    pub pose_encoders: Vec<String>,
}

impl FusionInputs {
    fn fail(key: &'static str, message: impl Into<String>) -> FusionError {
        FusionError::Unfit {
            key,
            message: message.into(),
        }
    }

    /// Fails unless there is a point-cloud feature.
    pub fn require_point_cloud(&self) -> Result<()> {
        if self.point_cloud {
            Ok(())
        } else {
            Err(Self::fail(
                "fusion.kind",
                "needs F_pc: set point_cloud.encoder = \"dp3\" (or fusion.kind = \"none\")",
            ))
        }
    }

    /// Fails unless the tactile encoder gives `F_pose`.
    pub fn require_pose(&self) -> Result<()> {
        if self.pose {
            return Ok(());
        }
        let choices: Vec<String> = self
            .pose_encoders
            .iter()
            .map(|n| format!("\"{n}\""))
            .collect();
        Err(Self::fail(
            "fusion.kind",
            format!(
                "needs F_pose, which tactile.encoder = \"{}\" does not give; use {}",
                self.tactile_encoder,
                choices.join(" or ")
            ),
        ))
    }

    /// Fails unless the tactile encoder gives `F_contact` (`fusion` names the fusion).
    pub fn require_contact(&self, fusion: &str) -> Result<()> {
        if self.contact {
            Ok(())
        } else {
            Err(Self::fail(
                "fusion.kind",
                format!(
                    "{fusion} needs F_contact: tactile.encoder = \"{}\" does not give it",
                    self.tactile_encoder
                ),
            ))
        }
    }

    /// Fails unless `F_pc` and the tactile features have one size (fusions that combine
    /// them need it).
    pub fn require_equal_dims(&self) -> Result<()> {
        if self.tactile_dim == self.vision_dim {
            Ok(())
        } else {
            Err(Self::fail(
                "tactile.feature_dim",
                format!(
                    "= {} must equal point_cloud.out_dim = {} (the fusion combines them)",
                    self.tactile_dim, self.vision_dim
                ),
            ))
        }
    }
}

/// Builds one kind of fusion: what a registry entry is.
pub trait FusionFactory: Send + Sync {
    /// Checks, before anything is built, that `inputs` carry what this fusion combines and that
    /// `params` (the `[fusion.params]` table) are valid.
    fn check(&self, inputs: &FusionInputs, params: &toml::Table) -> Result<()>;

    /// Builds the fusion, its parameters (if any) under `vb`.
    fn build(
        &self,
        inputs: &FusionInputs,
        params: &toml::Table,
        vb: &VarBuilder,
    ) -> Result<Box<dyn Fusion>>;
}

fn no_params(kind: &str, params: &toml::Table) -> Result<()> {
    match params.keys().next() {
        None => Ok(()),
        Some(key) => Err(FusionError::Unfit {
            key: "fusion.params",
            message: format!("the built-in fusion `{kind}` takes no parameters (got `{key}`)"),
        }),
    }
}

/// A built-in fusion: its check and its constructor (built-ins take no parameters).
struct BuiltIn {
    kind: &'static str,
    check: fn(&FusionInputs) -> Result<()>,
    build: fn(&FusionInputs, &VarBuilder) -> Result<Box<dyn Fusion>>,
}

impl FusionFactory for BuiltIn {
    fn check(&self, inputs: &FusionInputs, params: &toml::Table) -> Result<()> {
        no_params(self.kind, params)?;
        (self.check)(inputs)
    }

    fn build(
        &self,
        inputs: &FusionInputs,
        _: &toml::Table,
        vb: &VarBuilder,
    ) -> Result<Box<dyn Fusion>> {
        (self.build)(inputs, vb)
    }
}

fn check_contact_attention(inputs: &FusionInputs) -> Result<()> {
    inputs.require_point_cloud()?;
    inputs.require_pose()?;
    inputs.require_contact("contact_attention")?;
    inputs.require_equal_dims()
}

fn build_contact_attention(inputs: &FusionInputs, vb: &VarBuilder) -> Result<Box<dyn Fusion>> {
    Ok(Box::new(ContactAttention::new(vb, inputs.tactile_dim)?))
}

fn check_concat(inputs: &FusionInputs) -> Result<()> {
    inputs.require_point_cloud()?;
    inputs.require_pose()?;
    inputs.require_equal_dims()
}

fn build_concat(inputs: &FusionInputs, _: &VarBuilder) -> Result<Box<dyn Fusion>> {
    Ok(Box::new(ConcatFusion::without_attention(
        inputs.tactile_dim,
    )?))
}

fn check_concat_contact(inputs: &FusionInputs) -> Result<()> {
    inputs.require_point_cloud()?;
    inputs.require_contact("concat_contact")?;
    inputs.require_equal_dims()
}

fn build_concat_contact(inputs: &FusionInputs, _: &VarBuilder) -> Result<Box<dyn Fusion>> {
    let mut parts = vec![FeatureKind::PointCloud];
    if inputs.pose {
        parts.push(FeatureKind::Pose);
    }
    parts.push(FeatureKind::Contact);
    Ok(Box::new(ConcatFusion::new(parts, inputs.tactile_dim)?))
}

/// The `none` fusion: the vision feature alone, unchanged (DP3's `F_pc`; the DP baseline's
/// camera features). Without any vision feature (the state oracle) the policy skips fusion.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct VisionOnly {
    dim: usize,
}

impl VisionOnly {
    /// Passes through a vision feature of size `dim`.
    pub fn new(dim: usize) -> Self {
        Self { dim }
    }
}

impl Fusion for VisionOnly {
    fn fuse(&self, features: &Features<'_>) -> Result<FusionOutput> {
        crate::check_shape("none", "F_pc", features.f_pc, self.dim, None)?;
        Ok(FusionOutput {
            fused: features.f_pc.clone(),
            attention: None,
        })
    }

    fn out_dim(&self) -> usize {
        self.dim
    }

    fn name(&self) -> &'static str {
        "none"
    }
}

fn check_none(inputs: &FusionInputs) -> Result<()> {
    if inputs.pose || inputs.contact {
        let touch: Vec<String> = fusions()
            .names()
            .into_iter()
            .filter(|n| n != "none")
            .collect();
        return Err(FusionError::Unfit {
            key: "fusion.kind",
            message: format!(
                "\"none\" keeps only the vision feature but tactile.encoder = \"{}\"; \
                 allowed with touch: {}",
                inputs.tactile_encoder,
                touch.join(", ")
            ),
        });
    }
    Ok(())
}

fn build_none(inputs: &FusionInputs, _: &VarBuilder) -> Result<Box<dyn Fusion>> {
    Ok(Box::new(VisionOnly::new(inputs.vision_dim)))
}

static FUSIONS: LazyLock<Registry<dyn FusionFactory>> = LazyLock::new(|| {
    let registry: Registry<dyn FusionFactory> = Registry::new("fusion");
    let built_in = [
        BuiltIn {
            kind: "contact_attention",
            check: check_contact_attention,
            build: build_contact_attention,
        },
        BuiltIn {
            kind: "concat",
            check: check_concat,
            build: build_concat,
        },
        BuiltIn {
            kind: "concat_contact",
            check: check_concat_contact,
            build: build_concat_contact,
        },
        BuiltIn {
            kind: "none",
            check: check_none,
            build: build_none,
        },
    ];
    for factory in built_in {
        // The built-in names are distinct and valid.
        let _ = registry.register(factory.kind, Arc::new(factory));
    }
    registry
});

/// The registry of fusions: the four built-ins, then whatever [`register_fusion`] added.
pub fn fusions() -> &'static Registry<dyn FusionFactory> {
    &FUSIONS
}

/// Registers a fusion that configs can name as `[fusion] kind = "name"` (its keys under
/// `[fusion.params]`). Refused when the name is taken or malformed.
pub fn register_fusion(name: &str, factory: Arc<dyn FusionFactory>) -> Result<()> {
    fusions()
        .register(name, factory)
        .map_err(FusionError::InvalidConfig)
}

/// The `[fusion]` section: which fusion combines the modality features (docs/configs.md).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FusionConfig {
    /// A registered fusion: `contact_attention` (default), `concat`, `concat_contact`, `none`,
    /// or one added by [`register_fusion`].
    pub kind: String,
    /// Keys of a registered fusion (the built-ins take none); left out of saved configs when
    /// empty.
    #[serde(skip_serializing_if = "toml::Table::is_empty")]
    pub params: toml::Table,
}

impl Default for FusionConfig {
    fn default() -> Self {
        Self::of_kind("contact_attention")
    }
}

impl FusionConfig {
    /// The section naming `kind`, without parameters.
    pub fn of_kind(kind: &str) -> Self {
        Self {
            kind: kind.to_string(),
            params: toml::Table::new(),
        }
    }

    /// The registered factory of `kind` (an error listing the registered kinds otherwise).
    pub fn factory(&self) -> Result<Arc<dyn FusionFactory>> {
        fusions().get(&self.kind).ok_or_else(|| FusionError::Unfit {
            key: "fusion.kind",
            message: fusions().unknown(&self.kind),
        })
    }

    /// Whether the fusion can combine `inputs` (see [`FusionFactory::check`]).
    pub fn check(&self, inputs: &FusionInputs) -> Result<()> {
        self.factory()?.check(inputs, &self.params)
    }

    /// Checks, then builds the fusion under `vb`.
    pub fn build(&self, inputs: &FusionInputs, vb: &VarBuilder) -> Result<Box<dyn Fusion>> {
        let factory = self.factory()?;
        factory.check(inputs, &self.params)?;
        let fusion = factory.build(inputs, &self.params, vb)?;
        Ok(fusion)
    }
}
