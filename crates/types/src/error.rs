//! The error types of poco-types: one for point-cloud geometry, one for rotations.

/// What can go wrong with a point cloud, a depth image or a sampling request, naming what was
/// wrong and where.
#[derive(Debug, thiserror::Error)]
pub enum CloudError {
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
}

/// What can go wrong decoding a rotation or a pose vector.
#[derive(Debug, thiserror::Error)]
pub enum RotationError {
    /// A 6-D rotation cannot be orthonormalised.
    #[error("degenerate 6-D rotation {values:?}: {reason}")]
    DegenerateRotation {
        /// The six values (as f64).
        values: [f64; 6],
        /// Why they are degenerate.
        reason: &'static str,
    },
    /// A value is NaN or infinite.
    #[error("{what} is not finite at index {index}")]
    NonFinite {
        /// Which quantity.
        what: &'static str,
        /// Index of the first offending value.
        index: usize,
    },
}
