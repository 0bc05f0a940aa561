//! The crate's error type.

/// Everything that can go wrong in poco-diffusion: invalid configurations, mismatched shapes,
/// non-finite values and failures reported by the tensor layer underneath.
#[derive(Debug, thiserror::Error)]
pub enum DiffusionError {
    /// A configuration value is out of its allowed range.
    #[error("{what}: invalid configuration: {reason}")]
    InvalidConfig {
        /// The configuration (or field) that was rejected, e.g. `"DdimConfig.eta"`.
        what: &'static str,
        /// Why, naming the allowed values.
        reason: String,
    },
    /// An input does not have the shape an operation needs.
    #[error("{op}: shape mismatch: expected {expected}, got {got}")]
    Shape {
        /// The operation that checked the shape.
        op: &'static str,
        /// The expected shape, in words or as `[B, H, Da]`.
        expected: String,
        /// The shape it received.
        got: String,
    },
    /// A sampling request that cannot be served (e.g. more steps than training steps).
    #[error("{what}: invalid sampling request: {reason}")]
    InvalidSampling {
        /// The sampler.
        what: &'static str,
        /// Why, naming the allowed values.
        reason: String,
    },
    /// A NaN or infinity where finite numbers are required.
    #[error("{what}: non-finite value {value} at flat index {index}")]
    NonFinite {
        /// The input that held it.
        what: &'static str,
        /// The offending value.
        value: f32,
        /// Its flat index.
        index: usize,
    },
    /// A parameter is missing from, or has the wrong shape in, a set of named weights.
    #[error("weights: {0}")]
    Weights(String),
    /// An error reported by poco-tensor.
    #[error(transparent)]
    Tensor(#[from] poco_tensor::TensorError),
}

/// Shorthand for results in this crate.
pub type Result<T> = std::result::Result<T, DiffusionError>;

/// Fails with [`DiffusionError::NonFinite`] at the first NaN or infinity in `values`.
pub(crate) fn check_finite(what: &'static str, values: &[f32]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(DiffusionError::NonFinite {
            what,
            value: values[index],
            index,
        }),
        None => Ok(()),
    }
}
