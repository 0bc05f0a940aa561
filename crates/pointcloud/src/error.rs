//! The error type of poco-pointcloud.

/// Everything that can go wrong in poco-pointcloud, each naming what was wrong and where.
#[derive(Debug, thiserror::Error)]
pub enum PointCloudError {
    /// A per-point list (colours) does not have one entry per point.
    #[error("{what} has {got} entries but the cloud has {expected} points")]
    LengthMismatch {
        /// Which list is wrong.
        what: &'static str,
        /// Number of points in the cloud.
        expected: usize,
        /// Number of entries in the list.
        got: usize,
    },
    /// A coordinate or colour is NaN or infinite.
    #[error("{what} at index {index} is not finite: {value:?}")]
    NonFinite {
        /// Which quantity (e.g. "point", "colour").
        what: &'static str,
        /// Index of the offending point.
        index: usize,
        /// The offending value.
        value: [f32; 3],
    },
    /// An index into the cloud is out of range.
    #[error("{what} index {index} is out of range for a cloud of {len} points")]
    IndexOutOfRange {
        /// Which index (e.g. "FPS start").
        what: &'static str,
        /// The index given.
        index: usize,
        /// Number of points in the cloud.
        len: usize,
    },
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
    /// An image buffer has the wrong number of values for its stated size.
    #[error("{what} is {width}×{height} and needs {expected} values, got {got}")]
    ImageShape {
        /// Which image.
        what: &'static str,
        /// Stated width in pixels.
        width: usize,
        /// Stated height in pixels.
        height: usize,
        /// Values needed.
        expected: usize,
        /// Values present.
        got: usize,
    },
    /// A normaliser was fitted on no points at all.
    #[error("cannot fit a normaliser on an empty set of points")]
    EmptyFit,
    /// An error from poco-tensor (shapes inside a network, checkpoints).
    #[error(transparent)]
    Tensor(#[from] poco_tensor::TensorError),
}

/// Result alias of poco-pointcloud.
pub type Result<T> = std::result::Result<T, PointCloudError>;
