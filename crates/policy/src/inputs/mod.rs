//! What a policy reads from each observation and how it becomes tensors: the [`InputSpec`]
//! (derived from the encoders' capabilities), the extraction of those streams
//! ([`StepInputs`]), the observation and training batches ([`ObsBatch`], [`Batch`]), the
//! min–max [`Normalizer`], relative actions ([`relative`]), and the windows of To observations
//! and H actions cut from an episode ([`windows`]). Shared by the training data set
//! (poco-train) and inference ([`crate::Policy::predict`]), so both see exactly the same
//! numbers.

mod batch;
mod normalizer;
pub mod relative;
mod spec;
pub mod windows;

pub use batch::{Batch, ObsBatch, StepView};
pub use normalizer::{AffineNormalizer, Normalizer, RANGE_EPS};
pub use spec::{
    InputSpec, PRIVILEGED_DIM, StepInputs, privileged_min_range, privileged_vector, quantize_unit,
    snap_unit,
};
pub use windows::{Window, episode_windows, split_episodes};
