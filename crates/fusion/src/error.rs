//! The error type of poco-fusion.

use poco_tensor::TensorError;

/// Everything that can go wrong in poco-fusion.
#[derive(Debug, thiserror::Error)]
pub enum FusionError {
    /// A fusion needs a feature the tactile encoder did not produce.
    #[error("{fusion} fusion needs {feature}, which was not given")]
    MissingFeature {
        /// The fusion's name.
        fusion: &'static str,
        /// The missing feature (`F_pose` or `F_contact`).
        feature: &'static str,
    },
    /// A feature has the wrong shape.
    #[error(
        "{fusion} fusion: {feature} must be [B, {expected}] with the batch of F_pc, got {got:?}"
    )]
    FeatureShape {
        /// The fusion's name.
        fusion: &'static str,
        /// Which feature.
        feature: &'static str,
        /// Expected feature size.
        expected: usize,
        /// The shape given.
        got: Vec<usize>,
    },
    /// An invalid configuration.
    #[error("invalid fusion config: {0}")]
    InvalidConfig(String),
    /// The policy's encoders do not give what the configured fusion combines, or its
    /// parameters are wrong; `key` is the policy-config key to change.
    #[error("{key}: {message}")]
    Unfit {
        /// The config key (`fusion.kind`, `fusion.params`, `tactile.feature_dim`).
        key: &'static str,
        /// What is wrong.
        message: String,
    },
    /// An error from poco-tensor.
    #[error(transparent)]
    Tensor(#[from] TensorError),
}

/// Result alias of poco-fusion.
pub type Result<T> = std::result::Result<T, FusionError>;
