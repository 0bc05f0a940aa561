//! [`Policy`]: observation encoder + conditional U-Net + action generator, built from a
//! [`PolicyConfig`], trained end to end (except the frozen pose estimator) and run at control
//! rate ([`Policy::predict`]).

mod checkpoint;
mod encoder;
mod history;
mod image_encoder;

use std::time::Instant;

use poco_data::{ACTION_DIM, Action, Observation};
use poco_diffusion::unet::{ConditionalUnet1D, PackedUnet};
use poco_diffusion::{
    ActionGenerator, ChunkShape, Denoiser, DenoiserPair, GeneratorConfig, TimestepSpacing,
};
use poco_tensor::nn::Mode;
use poco_tensor::{ParamStore, Rng, Tensor, no_grad};
use serde::{Deserialize, Serialize};

use crate::config::{HeadNetworks, PolicyConfig};
use crate::error::{EvalError, Result};
use crate::inputs::{Batch, InputSpec, Normalizer, ObsBatch, StepInputs, StepView, snap_unit};
use poco_tactile::PoseFrontEnd;

pub use checkpoint::{
    CHECKPOINT_DIR, CONFIG_FILE, CheckpointState, LATEST_FILE, POSE_DIR, ParamRecord, RUN_FILE,
    RunInfo, WeightsChoice, check_compatible, latest_checkpoint, named_checkpoint, read_run_info,
};
pub use checkpoint::{
    CheckpointParts, load_training_state, read_run_config, save_checkpoint, write_atomic,
};
pub use encoder::{EncodedObs, ObservationEncoder};
pub use history::ObservationHistory;
pub use image_encoder::{DpImageEncoder, crop_images};

/// The denoiser: one U-Net, or the reference-guided method's two (`A_ref^θ`, `ε_θ`).
#[allow(clippy::large_enum_variant)] // one per policy
enum UnetDenoiser {
    One(ConditionalUnet1D),
    Two(DenoiserPair<ConditionalUnet1D, ConditionalUnet1D>),
}

impl UnetDenoiser {
    fn as_dyn(&self) -> &dyn Denoiser {
        match self {
            UnetDenoiser::One(u) => u,
            UnetDenoiser::Two(p) => p,
        }
    }

    /// The packed inference U-Net(s), streaming bfloat16 weights at batch 1 if `bf16`.
    fn pack(&self, bf16: bool) -> Result<Box<dyn Denoiser>> {
        let pack = |u: &ConditionalUnet1D| -> Result<PackedUnet> {
            let packed = u.pack()?;
            Ok(if bf16 {
                packed.with_bf16_weights()
            } else {
                packed
            })
        };
        Ok(match self {
            UnetDenoiser::One(u) => Box::new(pack(u)?),
            UnetDenoiser::Two(p) => {
                Box::new(DenoiserPair::new(pack(p.first())?, pack(p.second())?)?)
            }
        })
    }

    fn parameter_count(&self) -> usize {
        match self {
            UnetDenoiser::One(u) => u.summary().total,
            UnetDenoiser::Two(p) => p.first().summary().total + p.second().summary().total,
        }
    }
}

/// Wall time of one [`Policy::predict`], seconds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct PredictionTiming {
    /// Extracting the observations, the frozen pose estimator and the observation encoder.
    pub encode_s: f64,
    /// All denoiser calls of the sampler.
    pub denoise_s: f64,
}

/// One action chunk.
#[derive(Clone, Debug, PartialEq)]
pub struct Prediction {
    /// All H predicted actions (unnormalised).
    pub chunk: Vec<Action>,
    /// The Ta actions to execute: predicted indices To−1 … To+Ta−2.
    pub executed: Vec<Action>,
    /// Time spent.
    pub timing: PredictionTiming,
    /// Contact-attention weights `[α_pc, α_pose]` per observation step (oldest first), for
    /// policies with contact attention.
    pub attention: Option<Vec<[f32; 2]>>,
    /// Sampling steps used.
    pub steps: usize,
}

/// Parameter counts of a policy.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ParameterCounts {
    /// Trainable elements of the encoders and fusion.
    pub encoder: usize,
    /// Elements of the U-Net(s).
    pub denoiser: usize,
    /// Elements of the frozen pose estimator (not trained with the policy).
    pub frozen_pose_estimator: usize,
}

/// A policy: encoders, fusion, denoiser and generator, with its normaliser.
pub struct Policy {
    config: PolicyConfig,
    store: ParamStore,
    encoder: ObservationEncoder,
    denoiser: UnetDenoiser,
    generator: Box<dyn ActionGenerator>,
    normalizer: Normalizer,
    spec: InputSpec,
    pose: Option<PoseFrontEnd>,
    packed: Option<Box<dyn Denoiser>>,
    bf16_unet: bool,
}

impl Policy {
    /// A freshly initialised policy (`config.seed` draws the initial weights) for observations
    /// described by `spec`, normalised by `normalizer`. The dual-branch encoder needs the
    /// trained pose front end.
    pub fn new(
        config: PolicyConfig,
        spec: InputSpec,
        normalizer: Normalizer,
        pose: Option<PoseFrontEnd>,
    ) -> Result<Self> {
        config.validate()?;
        let action_dim = config.action_normalizer_dim();
        if normalizer.action.dim() != action_dim {
            return Err(EvalError::Input {
                what: "action normaliser",
                message: format!(
                    "maps {} values per row; `action.representation = {:?}` with H = {} needs {}",
                    normalizer.action.dim(),
                    config.action.representation,
                    config.horizon.prediction,
                    action_dim
                ),
            });
        }
        if config.needs_pose_front_end() && pose.is_none() {
            return Err(EvalError::config(
                "tactile.encoder",
                "\"dual_branch\" needs the trained pose estimator (--pose DIR)",
            ));
        }
        let store = ParamStore::new(config.seed);
        let root = store.root();
        let encoder = ObservationEncoder::new(&root.pp("obs_encoder"), &config)?;
        let chunk = ChunkShape::new(config.horizon.prediction, ACTION_DIM)?;
        let generator = config.generator.build(chunk)?;
        let d = &config.denoiser;
        let unet = |multiplier: usize| d.unet(ACTION_DIM, encoder.condition_dim(), multiplier);
        let outputs = generator.denoiser_output_dim();
        let denoiser = match d.networks {
            HeadNetworks::One => {
                if !outputs.is_multiple_of(ACTION_DIM) {
                    return Err(EvalError::config(
                        "generator",
                        format!("needs {outputs} outputs per step, not a multiple of {ACTION_DIM}"),
                    ));
                }
                UnetDenoiser::One(ConditionalUnet1D::new(
                    &root.pp("model"),
                    unet(outputs / ACTION_DIM),
                )?)
            }
            HeadNetworks::Two => UnetDenoiser::Two(DenoiserPair::new(
                ConditionalUnet1D::new(&root.pp("model").pp("reference"), unet(1))?,
                ConditionalUnet1D::new(&root.pp("model").pp("noise"), unet(1))?,
            )?),
        };
        Ok(Self {
            config,
            store,
            encoder,
            denoiser,
            generator,
            normalizer,
            spec,
            pose,
            packed: None,
            bf16_unet: false,
        })
    }

    /// The config.
    pub fn config(&self) -> &PolicyConfig {
        &self.config
    }

    /// The simulator settings that render this policy's inputs: the config's sensor sizes
    /// ([`crate::sensors::env_config_for`]) at the tactile resolution the run was trained on
    /// (tactile-free configs still read markers).
    pub fn env_config(&self) -> poco_sim::EnvConfig {
        let mut env_config = crate::sensors::env_config_for(&self.config);
        let sensor = &self.spec.sensor;
        env_config.tactile.image_width = sensor.image_width;
        env_config.tactile.image_height = sensor.image_height;
        env_config
    }

    /// Executes `ta` actions of every sampled chunk from now on (Diffusion Policy's action
    /// horizon; the network is unchanged: it still predicts `H`). Refused unless
    /// `1 ≤ ta ≤ H − To + 1`, naming `horizon.action_steps`.
    pub fn set_action_steps(&mut self, ta: usize) -> Result<()> {
        let mut config = self.config.clone();
        config.horizon.action_steps = ta;
        config.validate()?;
        self.config = config;
        Ok(())
    }

    /// Sets how chunks are executed: temporally ensembled with weight decay `m`
    /// (`horizon.temporal_ensemble`), or, with `None`, Ta actions per chunk. An execution
    /// choice; the network is unchanged.
    pub fn set_temporal_ensemble(&mut self, m: Option<f32>) -> Result<()> {
        let mut config = self.config.clone();
        config.horizon.temporal_ensemble = m;
        config.validate()?;
        self.config = config;
        Ok(())
    }

    /// Samples DDIM (or sub-grid DDPM) with the `spacing` grid from now on: `leading`
    /// (diffusers 0.11's, which DP and DP3 pin) or `trailing` (always starting at the noisiest
    /// training step T−1). A sampling choice: both generators train on every step of `0 … T−1`,
    /// so the network is unchanged. Refused for generators without a timestep grid
    /// (reference-guided, flow matching), naming the generator.
    pub fn set_timestep_spacing(&mut self, spacing: TimestepSpacing) -> Result<()> {
        let mut config = self.config.clone();
        match &mut config.generator {
            GeneratorConfig::Ddim(c) => c.spacing = spacing,
            GeneratorConfig::Ddpm(c) => c.spacing = spacing,
            other => {
                let kind = other.kind();
                return Err(EvalError::config(
                    "generator.spacing",
                    format!(
                        "only DDIM and DDPM sample on a timestep grid; this policy's generator \
                         is \"{kind}\""
                    ),
                ));
            }
        }
        config.validate()?;
        let chunk = ChunkShape::new(config.horizon.prediction, ACTION_DIM)?;
        self.generator = config.generator.build(chunk)?;
        self.config = config;
        Ok(())
    }

    /// Every trainable parameter (and buffer) of the policy, by name; the frozen pose estimator
    /// is not in it.
    pub fn store(&self) -> &ParamStore {
        &self.store
    }

    /// The normaliser.
    pub fn normalizer(&self) -> &Normalizer {
        &self.normalizer
    }

    /// Replaces the normaliser (e.g. with a checkpoint's).
    pub fn set_normalizer(&mut self, normalizer: Normalizer) {
        self.normalizer = normalizer;
    }

    /// What the policy reads from each observation.
    pub fn spec(&self) -> &InputSpec {
        &self.spec
    }

    /// The frozen pose front end, for the dual-branch encoder.
    pub fn pose_front_end(&self) -> Option<&PoseFrontEnd> {
        self.pose.as_ref()
    }

    /// The generator.
    pub fn generator(&self) -> &dyn ActionGenerator {
        self.generator.as_ref()
    }

    /// The trainable denoiser.
    pub fn denoiser(&self) -> &dyn Denoiser {
        self.denoiser.as_dyn()
    }

    /// The observation encoder.
    pub fn encoder(&self) -> &ObservationEncoder {
        &self.encoder
    }

    /// Parameter counts.
    pub fn parameter_counts(&self) -> ParameterCounts {
        let denoiser = self.denoiser.parameter_count();
        ParameterCounts {
            encoder: self.store.num_parameters().saturating_sub(denoiser),
            denoiser,
            frozen_pose_estimator: self.pose.as_ref().map_or(0, |p| {
                p.estimator().parameters().iter().map(|q| q.numel()).sum()
            }),
        }
    }

    /// The training loss of one batch (the generator's objective on the normalised actions),
    /// with gradients reaching every trainable parameter: U-Net, fusion and encoders.
    pub fn training_loss(&self, batch: &Batch, rng: &mut Rng) -> Result<Tensor> {
        let encoded = self.encoder.encode_train(&batch.obs, rng)?;
        Ok(self.generator.training_loss(
            self.denoiser.as_dyn(),
            &batch.actions,
            &encoded.condition,
            rng,
        )?)
    }

    /// The same loss without gradients, BatchNorm in evaluation mode (validation).
    pub fn validation_loss(&self, batch: &Batch, rng: &mut Rng) -> Result<f32> {
        no_grad(|| {
            let encoded = self.encoder.encode(&batch.obs, Mode::Eval)?;
            let loss = self.generator.training_loss(
                self.denoiser.as_dyn(),
                &batch.actions,
                &encoded.condition,
                rng,
            )?;
            Ok(loss.item()?)
        })
    }

    /// Packs the current weights into the inference U-Net (call after the weights change;
    /// [`Policy::predict`] packs on first use otherwise).
    pub fn prepare_inference(&mut self) -> Result<()> {
        self.packed = Some(self.denoiser.pack(self.bf16_unet)?);
        Ok(())
    }

    /// Whether [`Policy::predict`]'s U-Net streams bfloat16 weights
    /// ([`PackedUnet::with_bf16_weights`]: each weight rounded to 8 significant bits, f32
    /// arithmetic; faster at batch 1, outputs within the weights' rounding of the f32 path).
    /// Off by default; training never uses it. Repacks on the next prediction when changed.
    pub fn set_bf16_unet(&mut self, on: bool) {
        if on != self.bf16_unet {
            self.bf16_unet = on;
            self.packed = None;
        }
    }

    /// Whether the inference U-Net streams bfloat16 weights ([`Policy::set_bf16_unet`]).
    pub fn bf16_unet(&self) -> bool {
        self.bf16_unet
    }

    /// Drops the packed inference copy (the weights changed).
    pub fn invalidate_inference(&mut self) {
        self.packed = None;
    }

    /// The observation steps `history` (oldest first) as a batch of one: the last To of them,
    /// the first repeated in front when there are fewer (episode start).
    pub fn observation_batch(&self, history: &[Observation]) -> Result<ObsBatch> {
        let to = self.config.horizon.obs_steps;
        if history.is_empty() {
            return Err(EvalError::Input {
                what: "observation history",
                message: "needs at least one observation".into(),
            });
        }
        let skip = history.len().saturating_sub(to);
        let recent = &history[skip..];
        let pad = to - recent.len();
        let extracted = recent
            .iter()
            .map(|o| StepInputs::extract(o, &self.spec))
            .collect::<Result<Vec<_>>>()?;
        let front_end = self.config.needs_pose_front_end();
        let pose_inputs = match &self.pose {
            Some(front) if front_end => {
                // The front end reads the observation's images (their sizes checked by
                // `StepInputs::extract` above) on the 8-bit grid the data set stores them on,
                // so training and inference see the same numbers — as floats, no bytes between.
                let mut tactile = Vec::with_capacity(recent.len() * self.spec.tactile_len());
                for o in recent {
                    for reading in [&o.tactile.left, &o.tactile.right] {
                        tactile.extend(reading.image.data.iter().map(|&v| snap_unit(v)));
                    }
                }
                front.pose_inputs(&tactile, recent.len())?
            }
            _ => Vec::new(),
        };
        let pose_dim = if pose_inputs.is_empty() {
            0
        } else {
            poco_tactile::POSE_INPUT_DIM
        };
        let views: Vec<StepView<'_>> = (0..to)
            .map(|k| {
                let i = k.saturating_sub(pad);
                let s = &extracted[i];
                StepView {
                    points: &s.points,
                    state: &s.state,
                    markers: &s.markers,
                    pose_input: &pose_inputs[i * pose_dim..(i + 1) * pose_dim],
                    tactile: &s.tactile,
                    rgb: &s.rgb,
                }
            })
            .collect();
        ObsBatch::build(&views, 1, to, &self.spec, &self.normalizer, front_end)
    }

    /// A sampled chunk (`[H · ACTION_DIM]`, the sampler's normalised space) as absolute actions,
    /// in place: unnormalised, and for relative configs placed at the TCP of `newest` (the
    /// newest observation it was sampled for).
    pub fn chunk_to_absolute(&self, values: &mut [f32], newest: &Observation) -> Result<()> {
        self.normalizer.action.unnormalize_in_place(values);
        if self.config.action.is_relative() {
            crate::inputs::relative::to_absolute(values, &newest.state.to_vector())?;
        }
        Ok(())
    }

    /// One action chunk for the observation history (oldest first; see
    /// [`Policy::observation_batch`]), sampled with `steps` denoiser calls (default: the
    /// config's). Uses the packed inference U-Net.
    pub fn predict(
        &mut self,
        history: &[Observation],
        steps: Option<usize>,
        rng: &mut Rng,
    ) -> Result<Prediction> {
        if self.packed.is_none() {
            self.prepare_inference()?;
        }
        let steps = steps.unwrap_or_else(|| self.config.sampling_steps());
        if steps == 0 {
            return Err(EvalError::Input {
                what: "sampling steps",
                message: "must be at least 1".into(),
            });
        }
        let start = Instant::now();
        let obs = self.observation_batch(history)?;
        let encoded = no_grad(|| self.encoder.encode(&obs, Mode::Eval))?;
        let encode_s = start.elapsed().as_secs_f64();
        let start = Instant::now();
        let packed = self.packed.as_deref().ok_or_else(|| EvalError::Input {
            what: "policy",
            message: "inference U-Net not prepared".into(),
        })?;
        let sample = self
            .generator
            .sample(packed, &encoded.condition, steps, rng)?;
        let denoise_s = start.elapsed().as_secs_f64();
        let mut values = sample.to_vec();
        let newest = history.last().ok_or_else(|| EvalError::Input {
            what: "observation history",
            message: "no observation".into(),
        })?;
        self.chunk_to_absolute(&mut values, newest)?;
        let chunk: Vec<Action> = values
            .chunks_exact(ACTION_DIM)
            .map(|a| {
                let mut v = [0.0; ACTION_DIM];
                v.copy_from_slice(a);
                Action::from_vector(&v)
            })
            .collect();
        let h = &self.config.horizon;
        let executed = chunk[h.obs_steps - 1..h.obs_steps - 1 + h.action_steps].to_vec();
        let attention = encoded.attention.map(|a| {
            a.data()
                .chunks_exact(2)
                .map(|w| [w[0], w[1]])
                .collect::<Vec<_>>()
        });
        Ok(Prediction {
            chunk,
            executed,
            timing: PredictionTiming {
                encode_s,
                denoise_s,
            },
            attention,
            steps,
        })
    }
}

#[cfg(test)]
mod tests;
