//! The error type of poco-tactile.

/// Everything that can go wrong in poco-tactile, each naming what was wrong and where.
#[derive(Debug, thiserror::Error)]
pub enum TactileError {
    /// An image buffer does not hold the number of values its size needs.
    #[error("{what} is {width}×{height} and needs {expected} values, got {got}")]
    ImageShape {
        /// Which image.
        what: &'static str,
        /// Stated width.
        width: usize,
        /// Stated height.
        height: usize,
        /// Values needed.
        expected: usize,
        /// Values present.
        got: usize,
    },
    /// Two images that must have the same size do not.
    #[error("{what}: sizes differ, {a_width}×{a_height} vs {b_width}×{b_height}")]
    SizeMismatch {
        /// What was being compared.
        what: &'static str,
        /// First width.
        a_width: usize,
        /// First height.
        a_height: usize,
        /// Second width.
        b_width: usize,
        /// Second height.
        b_height: usize,
    },
    /// An image is smaller than the SSIM window.
    #[error("{what} is {width}×{height}, smaller than the {window}×{window} SSIM window")]
    ImageTooSmall {
        /// Which image.
        what: &'static str,
        /// Width.
        width: usize,
        /// Height.
        height: usize,
        /// Window side.
        window: usize,
    },
    /// A value is NaN or infinite.
    #[error("{what} is not finite at index {index}")]
    NonFinite {
        /// Which quantity.
        what: &'static str,
        /// Index of the first offending value.
        index: usize,
    },
    /// A parameter or configuration field is invalid.
    #[error("invalid {what}: {reason}")]
    InvalidParameter {
        /// Which parameter or field.
        what: &'static str,
        /// Why.
        reason: String,
    },
    /// A rotation or pose vector cannot be decoded (a degenerate 6-D rotation, a non-finite
    /// value).
    #[error(transparent)]
    Rotation(#[from] poco_types::RotationError),
    /// Contact calibration was given no no-contact frames.
    #[error("contact calibration for the {finger} finger needs at least one no-contact frame")]
    NoCalibrationFrames {
        /// Which finger.
        finger: &'static str,
    },
    /// A pose-estimator checkpoint could not be written or read.
    #[error("pose-estimator checkpoint {path}: {reason}")]
    Checkpoint {
        /// The file or directory.
        path: String,
        /// What went wrong.
        reason: String,
    },
    /// A batch has no sample that may be used (e.g. no frame in contact).
    #[error("{what}: no usable sample in the batch ({reason})")]
    EmptyBatch {
        /// What was being computed.
        what: &'static str,
        /// Why.
        reason: &'static str,
    },
    /// An encoder was not given an input its capabilities name.
    #[error("the {encoder} tactile encoder needs {input}, which the batch does not have")]
    MissingInput {
        /// The encoder's config name.
        encoder: &'static str,
        /// The missing input.
        input: &'static str,
    },
    /// A config key does not fit the encoder; `key` is the policy-config key to change.
    #[error("{key}: {message}")]
    Unfit {
        /// The config key (`tactile.image_size`).
        key: String,
        /// What is wrong.
        message: String,
    },
    /// An error from poco-pointcloud (the shared PointNet).
    #[error(transparent)]
    PointCloud(#[from] poco_pointcloud::PointCloudError),
    /// An error from poco-tensor (shapes inside a network, checkpoints).
    #[error(transparent)]
    Tensor(#[from] poco_tensor::TensorError),
}

/// Result alias of poco-tactile.
pub type Result<T> = std::result::Result<T, TactileError>;
