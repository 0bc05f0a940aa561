//! # poco-diffusion
//!
//! Turns an observation condition into an action chunk `[H, Da]`: the conditional 1-D U-Net of
//! Diffusion Policy behind the `Denoiser` trait, and interchangeable action generators behind the
//! `ActionGenerator` trait — DDPM, DDIM, reference-guided diffusion (PoCoDP3 paper, Sec. III-C,
//! eqs. 9–14) and flow matching.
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
mod mlp_denoiser;
mod noise_schedule;
pub mod reference_guided;
mod reference_schedule;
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
pub use generator::{ActionGenerator, GeneratorConfig};
pub use mlp_denoiser::{MlpDenoiser, MlpDenoiserConfig};
pub use noise_schedule::{BetaSchedule, NoiseSchedule, SQUAREDCOS_MAX_BETA};
pub use reference_guided::{ReferenceGuided, ReferenceGuidedConfig};
pub use reference_schedule::{CoefficientShape, ReferenceSchedule, ReferenceScheduleConfig};
pub use timesteps::{TimestepSpacing, ddim_timesteps, reference_timesteps};
pub use trace::SamplingTrace;
