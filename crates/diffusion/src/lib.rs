//! # poco-diffusion
//!
//! Turns an observation condition into an action chunk `[H, Da]`: the denoising networks and the
//! four interchangeable action generators of the PoCoDP3 study (docs/methods.md §1–2).
//!
//! ## The two core traits
//!
//! - [`Denoiser`]: `(noisy actions [B, H, Da], time per entry, condition [B, C]) → [B, H, Dout]`.
//!   Implemented by the conditional 1-D U-Net of Diffusion Policy / DP3
//!   ([`unet::ConditionalUnet1D`], trainable, Diffusion Policy's parameter names; and
//!   [`unet::PackedUnet`], the same function packed for fast inference), by a small
//!   [`MlpDenoiser`] for toy problems, and by [`DenoiserPair`] (two networks side by side).
//! - [`ActionGenerator`]: an objective and its sampler — `training_loss(denoiser, A0, condition,
//!   rng)` and `sample(denoiser, condition, steps, rng)`, the step count chosen at sampling time:
//!   - [`Ddpm`]: ε- or sample-prediction, squared-cosine or linear β, ancestral sampling with the
//!     posterior variance (Diffusion Policy);
//!   - [`Ddim`]: the same trained model, deterministic (η = 0) or stochastic sampling on any
//!     sub-grid, "leading" (the baselines' diffusers) or trailing spacing;
//!   - [`ReferenceGuided`]: the paper's reference-guided diffusion (Sec. III-C, eqs. 9–14): two
//!     heads `[Â_ref, ε̂]`, loss λ_ref‖A_ref − Â_ref‖² + λ_ε‖ε − ε̂‖², exact few-step sampler;
//!   - [`FlowMatching`]: straight noise→data path, velocity prediction, Euler steps.
//!
//! ## One sampling loop
//!
//! Every sampler is a [`Scheduler`], a step object as in diffusers: the time grid for a step
//! count ([`Scheduler::timesteps`]), the starting state, and how the denoiser's prediction at
//! one grid point becomes the state at the next ([`Scheduler::step`], returning a
//! [`SchedulerStep`] with the clean estimate and, for the reference-guided sampler, the heads'
//! disagreement). One generic loop, [`sample_with`], does the rest for all of them — the input
//! checks, the noise draws, the denoiser calls and the trace — and each generator's
//! `sample_traced` is that loop. The step math is also public on plain slices
//! ([`ddpm::ddpm_step`], [`ddim::ddim_step`], [`reference_guided::reference_step`] (eqs. 11–12),
//! [`flow_matching::euler_step`]). Sampling can record every intermediate state
//! ([`SamplingTrace`], with the paper's distance-to-target and update-cosine analyses) and
//! many samples can be summarised ([`DiversityStats`], [`ModeCoverage`]).
//!
//! ## Configs and the generator registry
//!
//! [`GeneratorConfig`] picks a generator by `kind` from a config file. Generators defined
//! outside this crate join the built-in four with [`register_generator`]: a config naming the
//! registered kind parses into [`GeneratorConfig::Registered`] and
//! [`GeneratorConfig::build`] calls the registered factory with the rest of the table.
//! [`GeneratorConfig::default_steps`] and [`GeneratorConfig::max_steps`] give the step count a
//! generator samples with by default and the most it can take.
//!
//! ## Example: train a reference-guided MLP for a step, then sample with 5 steps
//!
//! ```
//! use poco_diffusion::{
//!     ActionGenerator, ChunkShape, MlpDenoiser, MlpDenoiserConfig, ReferenceGuided,
//!     ReferenceGuidedConfig, SamplingTrace,
//! };
//! use poco_tensor::{ParamStore, Rng, Tensor};
//!
//! let chunk = ChunkShape::new(4, 2)?; // H = 4 steps of Da = 2
//! let generator = ReferenceGuided::new(ReferenceGuidedConfig::default(), chunk)?;
//! let store = ParamStore::new(0);
//! let denoiser = MlpDenoiser::new(&store.root().pp("denoiser"), MlpDenoiserConfig {
//!     horizon: 4, action_dim: 2, output_dim: generator.denoiser_output_dim(),
//!     condition_dim: 3, hidden: vec![32, 32], time_embed_dim: 16,
//! })?;
//!
//! let mut rng = Rng::new(1);
//! let actions = Tensor::rand_uniform(&[8, 4, 2], -1.0, 1.0, &mut rng)?;
//! let condition = Tensor::randn(&[8, 3], &mut rng)?;
//! let loss = generator.training_loss(&denoiser, &actions, &condition, &mut rng)?;
//! let grads = loss.backward()?;
//! assert!(grads.len() > 0);
//!
//! let mut trace = SamplingTrace::default();
//! let chunks = generator.sample_traced(&denoiser, &condition, 5, &mut rng, Some(&mut trace))?;
//! assert_eq!(chunks.dims(), &[8, 4, 2]);
//! assert_eq!(trace.steps(), 5); // states at t = 100, 80, 60, 40, 20 and the clean 0
//! # Ok::<(), poco_diffusion::DiffusionError>(())
//! ```
#![deny(missing_docs)]

mod chunk;
pub mod ddim;
pub mod ddpm;
mod ddpm_objective;
mod denoiser;
mod diversity;
mod error;
pub mod flow_matching;
mod generator;
mod generator_config;
mod mlp_denoiser;
mod noise_schedule;
pub mod reference_guided;
mod reference_schedule;
mod sampler;
#[cfg(test)]
mod test_support;
mod timesteps;
pub mod toy;
mod trace;
pub mod unet;

pub use chunk::{ChunkShape, StepOutput};
pub use ddim::{Ddim, DdimConfig, SampleDirection};
pub use ddpm::{Ddpm, DdpmConfig};
pub use ddpm_objective::{BetaScheduleConfig, DiffusionConfig, Prediction, training_pair};
pub use denoiser::{Denoiser, DenoiserPair};
pub use diversity::{DiversityStats, ModeCoverage};
pub use error::{DiffusionError, Result};
pub use flow_matching::{FlowMatching, FlowMatchingConfig};
pub use generator::ActionGenerator;
pub use generator_config::{
    BUILT_IN_GENERATORS, GeneratorConfig, GeneratorFactory, register_generator,
    registered_generators,
};
pub use mlp_denoiser::{MlpDenoiser, MlpDenoiserConfig};
pub use noise_schedule::{BetaSchedule, NoiseSchedule, SQUAREDCOS_MAX_BETA};
pub use reference_guided::{ReferenceGuided, ReferenceGuidedConfig, ReferenceObjective};
pub use reference_schedule::{CoefficientShape, ReferenceSchedule, ReferenceScheduleConfig};
pub use sampler::{Sampler, Scheduler, SchedulerStep, sample_with};
pub use timesteps::{TimestepSpacing, ddim_timesteps, reference_timesteps};
pub use trace::SamplingTrace;
