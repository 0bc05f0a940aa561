//! [`PolicyConfig`]: a typed TOML file naming every component and size of a policy, its
//! sampler and its training. Unknown keys and bad values fail before any work starts, with the
//! dotted key path and the allowed values in the message.
//!
//! Every section has `#[serde(default, deny_unknown_fields)]`: a key left out takes the default
//! documented on its field (the defaults are PoCoDP3 at paper size), a key that does not exist is
//! an error. `docs/configs.md` lists every key.
//!
//! ```
//! use poco_policy::PolicyConfig;
//! let config = PolicyConfig::from_toml_str(
//!     "[denoiser]\ndown_dims = [64, 128, 256]\n[training]\nepochs = 3\n",
//! )?;
//! assert_eq!(config.training.epochs, 3);
//! assert_eq!(config.horizon.prediction, 16); // default
//! let bad = PolicyConfig::from_toml_str("[training]\nlearning_rate = 1e-4\n").unwrap_err();
//! assert!(bad.to_string().contains("training.learning_rate"), "{bad}");
//! # Ok::<(), poco_policy::EvalError>(())
//! ```

mod sections;
mod training;
pub(crate) mod validate;

use std::path::Path;

use serde::{Deserialize, Serialize};

use poco_diffusion::{GeneratorConfig, ReferenceGuidedConfig};

use crate::error::{EvalError, Result};

// The components' own sections, re-exported so a config's types are in one place.
pub use poco_diffusion::unet::{DenoiserConfig, HeadNetworks};
pub use poco_fusion::FusionConfig;
pub use poco_pointcloud::PointCloudConfig;
pub use poco_tactile::{NormKind, TactileConfig};
pub use sections::{
    ActionConfig, ActionRepresentation, Camera, HorizonConfig, ImageConfig, ImageEncoderKind,
    SamplingConfig, StateConfig, StateEncoderKind,
};
pub use training::{LrScheduleKind, PoseTrainingConfig, TrainingConfig};

/// Everything that defines a policy and how it is trained. Defaults: PoCoDP3 at paper size
/// (DP3's U-Net, 512 points, 84×84 tactile images, ResNet-18 width 64, reference-guided
/// sampling in 5 steps, 1000 epochs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PolicyConfig {
    /// A short name for reports (default `"pocodp3"`).
    pub name: String,
    /// The simulated task the policy is for (default `"plug-insert"`; one of poco-sim's
    /// `TASK_NAMES`).
    pub task: String,
    /// Seed of the parameter initialisation, the batch order and the diffusion noise (default 0).
    pub seed: u64,
    /// To, H, Ta.
    pub horizon: HorizonConfig,
    /// How actions are expressed (absolute by default; left out of saved configs then).
    #[serde(skip_serializing_if = "ActionConfig::is_default")]
    pub action: ActionConfig,
    /// Point-cloud encoder.
    pub point_cloud: PointCloudConfig,
    /// Tactile encoder (and the pose estimator's architecture).
    pub tactile: TactileConfig,
    /// RGB image encoder (DP baseline).
    pub image: ImageConfig,
    /// Robot-state encoder.
    pub state: StateConfig,
    /// Fusion of the modality features.
    pub fusion: FusionConfig,
    /// The U-Net.
    pub denoiser: DenoiserConfig,
    /// Objective and sampler: poco-diffusion's `GeneratorConfig` (`kind = "ddpm" | "ddim" |
    /// "reference_guided" | "flow_matching"` plus that generator's keys; default
    /// reference-guided with its defaults).
    pub generator: GeneratorConfig,
    /// Sampling steps.
    pub sampling: SamplingConfig,
    /// Policy training.
    pub training: TrainingConfig,
    /// Pose-estimator training (`poco train-pose`).
    pub pose_training: PoseTrainingConfig,
}

impl Default for PolicyConfig {
    fn default() -> Self {
        Self {
            name: "pocodp3".into(),
            task: "plug-insert".into(),
            seed: 0,
            horizon: HorizonConfig::default(),
            action: ActionConfig::default(),
            point_cloud: PointCloudConfig::default(),
            tactile: TactileConfig::default(),
            image: ImageConfig::default(),
            state: StateConfig::default(),
            fusion: FusionConfig::default(),
            denoiser: DenoiserConfig::default(),
            generator: GeneratorConfig::ReferenceGuided(ReferenceGuidedConfig::default()),
            sampling: SamplingConfig::default(),
            training: TrainingConfig::default(),
            pose_training: PoseTrainingConfig::default(),
        }
    }
}

impl PolicyConfig {
    /// Parses and validates a config from TOML text.
    pub fn from_toml_str(text: &str) -> Result<Self> {
        let deserializer = toml::Deserializer::parse(text)
            .map_err(|e| EvalError::config("", one_line(&e.to_string())))?;
        let config: PolicyConfig = serde_path_to_error::deserialize(deserializer).map_err(|e| {
            let key = e.path().to_string();
            let key = if key == "." { String::new() } else { key };
            EvalError::config(key, one_line(&e.into_inner().to_string()))
        })?;
        config.validate()?;
        Ok(config)
    }

    /// Reads, parses and validates a config file; errors name the file and the key.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text =
            std::fs::read_to_string(path).map_err(|e| EvalError::io(path, "read the config", e))?;
        Self::from_toml_str(&text).map_err(|e| e.in_file(path))
    }

    /// The config as TOML text (what a run directory stores).
    pub fn to_toml_string(&self) -> Result<String> {
        toml::to_string(self).map_err(|e| EvalError::config("", e.to_string()))
    }

    /// Checks every value and every rule across sections (see `docs/configs.md`), naming the key.
    pub fn validate(&self) -> Result<()> {
        validate::validate(self)
    }

    /// Whether the policy runs the frozen pose front end (the trained estimator and the
    /// contact gate: `poco train-pose`), as its tactile encoder's capabilities say.
    pub fn needs_pose_front_end(&self) -> bool {
        self.tactile.capabilities().is_ok_and(|c| c.pose_front_end)
    }

    /// What the encoders give the fusion, from their capabilities.
    pub fn fusion_inputs(&self) -> Result<poco_fusion::FusionInputs> {
        validate::fusion_inputs(self)
    }

    /// Values per row of the action normaliser: one action (`ACTION_DIM`), or a whole chunk
    /// (`H · ACTION_DIM`) for relative actions, which are normalised per chunk index.
    pub fn action_normalizer_dim(&self) -> usize {
        if self.action.is_relative() {
            self.horizon.prediction * poco_data::ACTION_DIM
        } else {
            poco_data::ACTION_DIM
        }
    }

    /// The sampling steps in effect: `sampling.steps` or the generator's paper default.
    pub fn sampling_steps(&self) -> usize {
        self.sampling
            .steps
            .unwrap_or_else(|| default_steps(&self.generator))
    }

    /// A 64-bit FNV-1a hash of everything that fixes the network's architecture and the meaning
    /// of its outputs (observation and prediction horizons, encoders, fusion, denoiser,
    /// generator) — not the training hyper-parameters, seeds, sampling steps or how chunks are
    /// executed (`horizon.action_steps` and `horizon.temporal_ensemble`, execution choices:
    /// `poco eval --action-steps` / `--temporal-ensemble` change them on a trained policy). A checkpoint records it; loading it into
    /// a policy with another fingerprint is refused.
    pub fn architecture_fingerprint(&self) -> String {
        self.fingerprint_of(false)
    }

    /// The fingerprint runs written before 2026-12-18 recorded: the same sections with
    /// `horizon.action_steps` included. Loading accepts it too, so those runs stay usable.
    pub fn legacy_architecture_fingerprint(&self) -> String {
        self.fingerprint_of(true)
    }

    fn fingerprint_of(&self, with_action_steps: bool) -> String {
        #[derive(Serialize)]
        struct Horizon {
            obs_steps: usize,
            prediction: usize,
            #[serde(skip_serializing_if = "Option::is_none")]
            action_steps: Option<usize>,
        }
        #[derive(Serialize)]
        struct Architecture<'a> {
            horizon: Horizon,
            #[serde(skip_serializing_if = "Option::is_none")]
            action: Option<&'a ActionConfig>,
            point_cloud: &'a PointCloudConfig,
            tactile: &'a TactileConfig,
            image: &'a ImageConfig,
            state: &'a StateConfig,
            fusion: &'a FusionConfig,
            denoiser: &'a DenoiserConfig,
            generator: &'a GeneratorConfig,
        }
        let text = serde_json::to_string(&Architecture {
            horizon: Horizon {
                obs_steps: self.horizon.obs_steps,
                prediction: self.horizon.prediction,
                action_steps: with_action_steps.then_some(self.horizon.action_steps),
            },
            action: (!self.action.is_default()).then_some(&self.action),
            point_cloud: &self.point_cloud,
            tactile: &self.tactile,
            image: &self.image,
            state: &self.state,
            fusion: &self.fusion,
            denoiser: &self.denoiser,
            generator: &self.generator,
        })
        .unwrap_or_default();
        format!("{:016x}", fnv1a(text.as_bytes()))
    }
}

/// The paper's step count per generator (Sec. IV-B: DDIM 15, reference-guided 5, FM 5; DDPM
/// samples with all its training steps).
pub fn default_steps(generator: &GeneratorConfig) -> usize {
    // Only a registered generator whose factory rejects its parameters fails here; `validate`
    // reports that under `generator`, and 0 steps are refused by every sampler.
    generator.default_steps().unwrap_or(0)
}

/// FNV-1a, 64 bits: a stable hash (std's `DefaultHasher` may change between releases).
pub fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

fn one_line(text: &str) -> String {
    text.split('\n')
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join(" ")
}

#[cfg(test)]
mod tests;
