//! The error type of poco-pointcloud.

/// Everything that can go wrong in poco-pointcloud, each naming what was wrong and where.
#[derive(Debug, thiserror::Error)]
pub enum PointCloudError {
    /// A config key does not fit the encoder; `key` is the policy-config key to change.
    #[error("{key}: {message}")]
    Unfit {
        /// The config key (`point_cloud.widths`).
        key: String,
        /// What is wrong.
        message: String,
    },
    /// A parameter (box, intrinsics, sample count, …) is invalid.
    #[error("invalid {what}: {reason}")]
    InvalidParameter {
        /// Which parameter.
        what: &'static str,
        /// Why it is invalid.
        reason: String,
    },
    /// A normaliser was fitted on no points at all.
    #[error("cannot fit a normaliser on an empty set of points")]
    EmptyFit,
    /// A point-cloud geometry error (lengths, non-finite points, indices, image shapes).
    #[error(transparent)]
    Cloud(#[from] poco_types::CloudError),
    /// An error from poco-tensor (shapes inside a network, checkpoints).
    #[error(transparent)]
    Tensor(#[from] poco_tensor::TensorError),
}

/// Result alias of poco-pointcloud.
pub type Result<T> = std::result::Result<T, PointCloudError>;
