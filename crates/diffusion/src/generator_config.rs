//! [`GeneratorConfig`]: a generator as a config file names it, and the registry through which
//! generators defined outside this crate join the four built-in ones.

use std::sync::Arc;

use poco_tensor::registry::Registry;

use serde::de::{Error as _, Unexpected};
use serde::ser::SerializeMap;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::chunk::ChunkShape;
use crate::ddim::{Ddim, DdimConfig};
use crate::ddpm::{Ddpm, DdpmConfig};
use crate::error::{DiffusionError, Result};
use crate::flow_matching::{FlowMatching, FlowMatchingConfig};
use crate::generator::ActionGenerator;
use crate::reference_guided::{ReferenceGuided, ReferenceGuidedConfig};

/// The `kind`s of the four built-in generators, in the order error messages list them.
pub const BUILT_IN_GENERATORS: [&str; 4] = ["ddpm", "ddim", "reference_guided", "flow_matching"];

/// Any generator, as a config file names it (`kind = "ddim"` plus that generator's fields).
///
/// A config names its generator by `kind`, the rest of the table being that generator's
/// fields. The four built-in kinds (`"ddpm"`, `"ddim"`, `"reference_guided"`,
/// `"flow_matching"`) parse into their typed configs, and serialise exactly as a
/// `#[serde(tag = "kind")]` enum of them does. Any other kind must have been registered with
/// [`register_generator`] before the config is parsed: it parses into
/// [`GeneratorConfig::Registered`] (the kind and the rest of the table, unchecked), and
/// [`GeneratorConfig::build`] hands the table to the registered factory.
///
/// Serialised, the built-in variants are a table tagged with `kind` (exactly what
/// `#[serde(tag = "kind", rename_all = "snake_case")]` over them writes, so saved configs and
/// fingerprints do not change); [`GeneratorConfig::Registered`] writes `kind` followed by its
/// parameters. Parsing reads the table generically first, so errors in a built-in kind's fields
/// name the field but not its line.
#[derive(Clone, Debug, PartialEq)]
pub enum GeneratorConfig {
    /// DDPM ([`DdpmConfig`]).
    Ddpm(DdpmConfig),
    /// DDIM ([`DdimConfig`]).
    Ddim(DdimConfig),
    /// Reference-guided diffusion ([`ReferenceGuidedConfig`]).
    ReferenceGuided(ReferenceGuidedConfig),
    /// Flow matching ([`FlowMatchingConfig`]).
    FlowMatching(FlowMatchingConfig),
    /// A generator added with [`register_generator`]: its kind and the rest of its config table,
    /// which only its factory interprets (at [`GeneratorConfig::build`]).
    Registered {
        /// The kind it was registered under.
        kind: String,
        /// The config table without `kind` (a `kind` key in it is ignored when serialising).
        params: toml::Table,
    },
}

/// The built-in variants with serde's derived, internally tagged format: what
/// [`GeneratorConfig`] reads and writes for them.
#[derive(Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
enum BuiltIn {
    Ddpm(DdpmConfig),
    Ddim(DdimConfig),
    ReferenceGuided(ReferenceGuidedConfig),
    FlowMatching(FlowMatchingConfig),
}

impl From<BuiltIn> for GeneratorConfig {
    fn from(config: BuiltIn) -> Self {
        match config {
            BuiltIn::Ddpm(c) => Self::Ddpm(c),
            BuiltIn::Ddim(c) => Self::Ddim(c),
            BuiltIn::ReferenceGuided(c) => Self::ReferenceGuided(c),
            BuiltIn::FlowMatching(c) => Self::FlowMatching(c),
        }
    }
}

/// What [`register_generator`] stores: builds a generator from its config table (without
/// `kind`) for chunks of the given shape, rejecting parameters it does not accept.
pub type GeneratorFactory =
    dyn Fn(&toml::Table, ChunkShape) -> Result<Box<dyn ActionGenerator>> + Send + Sync;

/// The registered generators by kind (process-wide).
static REGISTRY: Registry<GeneratorFactory> = Registry::new("generator kind");

/// Makes `kind` a generator configs can name: from now on a config table with this `kind`
/// parses into [`GeneratorConfig::Registered`], and [`GeneratorConfig::build`] calls `factory`
/// with the rest of the table and the chunk shape. The registry is process-wide; registering a
/// kind again replaces its factory.
///
/// Register before parsing the configs that use the kind (a config naming an unregistered kind
/// fails to parse). Fails for an empty kind, for the built-in kinds ([`BUILT_IN_GENERATORS`]),
/// which cannot be replaced, and for a kind that is not `snake_case`-like (`[a-z0-9_-]`, as
/// every registry of poco's components asks).
///
/// ```
/// use poco_diffusion::{
///     ActionGenerator, ChunkShape, DiffusionError, FlowMatching, FlowMatchingConfig,
///     GeneratorConfig, register_generator,
/// };
///
/// // Flow matching under another name, its time scale read as `scale`.
/// register_generator("doc_scaled_flow", |params, chunk| {
///     let scale = params.get("scale").and_then(|v| v.as_float()).unwrap_or(100.0);
///     let config = FlowMatchingConfig { time_scale: scale as f32 };
///     Ok(Box::new(FlowMatching::new(config, chunk)?) as Box<dyn ActionGenerator>)
/// })?;
///
/// let config: GeneratorConfig = toml::from_str("kind = \"doc_scaled_flow\"\nscale = 10.0").unwrap();
/// assert_eq!(config.kind(), "doc_scaled_flow");
/// let generator = config.build(ChunkShape::new(16, 10)?)?;
/// assert_eq!((generator.name(), generator.default_steps()), ("flow_matching", 5));
/// assert_eq!(toml::to_string(&config).unwrap(), "kind = \"doc_scaled_flow\"\nscale = 10.0\n");
///
/// // Kinds nobody registered are refused, listing the ones that exist.
/// let err = toml::from_str::<GeneratorConfig>("kind = \"consistency\"").unwrap_err();
/// assert!(err.to_string().contains("`reference_guided`"));
/// assert!(err.to_string().contains("`doc_scaled_flow`"));
/// # Ok::<(), DiffusionError>(())
/// ```
pub fn register_generator<F>(kind: &str, factory: F) -> Result<()>
where
    F: Fn(&toml::Table, ChunkShape) -> Result<Box<dyn ActionGenerator>> + Send + Sync + 'static,
{
    if kind.is_empty() || BUILT_IN_GENERATORS.contains(&kind) {
        return Err(DiffusionError::InvalidConfig {
            what: "register_generator",
            reason: format!(
                "kind {kind:?} must be non-empty and not a built-in kind ({})",
                BUILT_IN_GENERATORS.join(", ")
            ),
        });
    }
    REGISTRY
        .replace(kind, Arc::new(factory))
        .map_err(|reason| DiffusionError::InvalidConfig {
            what: "register_generator",
            reason,
        })
}

/// The kinds registered with [`register_generator`], sorted.
pub fn registered_generators() -> Vec<String> {
    let mut kinds = REGISTRY.names();
    kinds.sort();
    kinds
}

fn factory(kind: &str) -> Option<Arc<GeneratorFactory>> {
    REGISTRY.get(kind)
}

/// The chunk a registered generator is built for when only its step counts are asked for.
const PROBE_CHUNK: ChunkShape = ChunkShape {
    horizon: 1,
    action_dim: 1,
};

impl GeneratorConfig {
    /// The `kind` a config file names it by (`"ddpm"`, `"ddim"`, `"reference_guided"`,
    /// `"flow_matching"`, or a registered kind).
    pub fn kind(&self) -> &str {
        match self {
            GeneratorConfig::Ddpm(_) => "ddpm",
            GeneratorConfig::Ddim(_) => "ddim",
            GeneratorConfig::ReferenceGuided(_) => "reference_guided",
            GeneratorConfig::FlowMatching(_) => "flow_matching",
            GeneratorConfig::Registered { kind, .. } => kind,
        }
    }

    /// Every kind a config may name now: the built-in ones, then the registered ones (sorted).
    pub fn allowed_kinds() -> Vec<String> {
        BUILT_IN_GENERATORS
            .iter()
            .map(|k| k.to_string())
            .chain(registered_generators())
            .collect()
    }

    /// Builds the generator for chunks of shape `chunk`; a registered kind through its factory
    /// (an error naming the kind if it is not registered now).
    pub fn build(&self, chunk: ChunkShape) -> Result<Box<dyn ActionGenerator>> {
        Ok(match self {
            GeneratorConfig::Ddpm(c) => Box::new(Ddpm::new(*c, chunk)?),
            GeneratorConfig::Ddim(c) => Box::new(Ddim::new(*c, chunk)?),
            GeneratorConfig::ReferenceGuided(c) => Box::new(ReferenceGuided::new(*c, chunk)?),
            GeneratorConfig::FlowMatching(c) => Box::new(FlowMatching::new(*c, chunk)?),
            GeneratorConfig::Registered { kind, params } => {
                let Some(factory) = factory(kind) else {
                    return Err(DiffusionError::InvalidConfig {
                        what: "GeneratorConfig",
                        reason: format!(
                            "no generator of kind `{kind}` is registered (known: {})",
                            GeneratorConfig::allowed_kinds().join(", ")
                        ),
                    });
                };
                factory(params, chunk)?
            }
        })
    }

    /// The step count the generator samples with by default, its
    /// [`ActionGenerator::default_steps`]: the paper's (Sec. IV-B: DDIM 15, reference-guided 5,
    /// flow matching 5; DDPM all its training steps) for the built-in kinds, whatever their
    /// other fields; a registered generator's as its factory builds it (for a 1 × 1 chunk),
    /// failing where that build fails.
    pub fn default_steps(&self) -> Result<usize> {
        Ok(match self {
            GeneratorConfig::Ddpm(c) => c.objective.num_train_steps,
            GeneratorConfig::Ddim(_) => Ddim::DEFAULT_STEPS,
            GeneratorConfig::ReferenceGuided(_) => ReferenceGuided::DEFAULT_STEPS,
            GeneratorConfig::FlowMatching(_) => FlowMatching::DEFAULT_STEPS,
            GeneratorConfig::Registered { .. } => self.build(PROBE_CHUNK)?.default_steps(),
        })
    }

    /// The most sampling steps the generator takes, its [`ActionGenerator::max_steps`]: the
    /// training steps T for DDPM, DDIM and reference-guided diffusion, `None` (unbounded) for
    /// flow matching; a registered generator's as its factory builds it (for a 1 × 1 chunk),
    /// failing where that build fails.
    pub fn max_steps(&self) -> Result<Option<usize>> {
        Ok(match self {
            GeneratorConfig::Ddpm(c) => Some(c.objective.num_train_steps),
            GeneratorConfig::Ddim(c) => Some(c.objective.num_train_steps),
            GeneratorConfig::ReferenceGuided(c) => Some(c.num_train_steps),
            GeneratorConfig::FlowMatching(_) => None,
            GeneratorConfig::Registered { .. } => self.build(PROBE_CHUNK)?.max_steps(),
        })
    }
}

impl Serialize for GeneratorConfig {
    fn serialize<S: Serializer>(&self, serializer: S) -> std::result::Result<S::Ok, S::Error> {
        match self {
            GeneratorConfig::Ddpm(c) => BuiltIn::Ddpm(*c).serialize(serializer),
            GeneratorConfig::Ddim(c) => BuiltIn::Ddim(*c).serialize(serializer),
            GeneratorConfig::ReferenceGuided(c) => {
                BuiltIn::ReferenceGuided(*c).serialize(serializer)
            }
            GeneratorConfig::FlowMatching(c) => BuiltIn::FlowMatching(*c).serialize(serializer),
            GeneratorConfig::Registered { kind, params } => {
                let fields = params.len() - usize::from(params.contains_key("kind"));
                let mut map = serializer.serialize_map(Some(1 + fields))?;
                map.serialize_entry("kind", kind)?;
                for (key, value) in params {
                    if key != "kind" {
                        map.serialize_entry(key, value)?;
                    }
                }
                map.end()
            }
        }
    }
}

impl<'de> Deserialize<'de> for GeneratorConfig {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> std::result::Result<Self, D::Error> {
        let mut table = toml::Table::deserialize(deserializer)?;
        let kind = match table.get("kind") {
            None => return Err(D::Error::missing_field("kind")),
            Some(toml::Value::String(kind)) => kind.clone(),
            Some(other) => {
                return Err(D::Error::invalid_type(
                    unexpected(other),
                    &"a generator kind (a string)",
                ));
            }
        };
        if BUILT_IN_GENERATORS.contains(&kind.as_str()) {
            let config: BuiltIn = toml::Value::Table(table)
                .try_into()
                .map_err(|e: toml::de::Error| D::Error::custom(e.message()))?;
            return Ok(config.into());
        }
        if factory(&kind).is_some() {
            table.remove("kind");
            return Ok(GeneratorConfig::Registered {
                kind,
                params: table,
            });
        }
        // serde's own wording for an unknown variant, listing the registered kinds too.
        let allowed: Vec<String> = GeneratorConfig::allowed_kinds()
            .iter()
            .map(|k| format!("`{k}`"))
            .collect();
        Err(D::Error::custom(format!(
            "unknown variant `{kind}`, expected one of {}",
            allowed.join(", ")
        )))
    }
}

fn unexpected(value: &toml::Value) -> Unexpected<'_> {
    match value {
        toml::Value::String(s) => Unexpected::Str(s),
        toml::Value::Integer(i) => Unexpected::Signed(*i),
        toml::Value::Float(f) => Unexpected::Float(*f),
        toml::Value::Boolean(b) => Unexpected::Bool(*b),
        toml::Value::Array(_) => Unexpected::Seq,
        toml::Value::Table(_) => Unexpected::Map,
        toml::Value::Datetime(_) => Unexpected::Other("a datetime"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{DdimConfig, DdpmConfig, FlowMatchingConfig, ReferenceGuidedConfig};

    #[test]
    fn kind_is_the_config_files_tag() {
        for c in [
            GeneratorConfig::Ddpm(DdpmConfig::default()),
            GeneratorConfig::Ddim(DdimConfig::default()),
            GeneratorConfig::ReferenceGuided(ReferenceGuidedConfig::default()),
            GeneratorConfig::FlowMatching(FlowMatchingConfig::default()),
        ] {
            let v = serde_json::to_value(&c).unwrap();
            assert_eq!(v["kind"], c.kind());
        }
    }
}
