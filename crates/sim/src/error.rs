//! Errors of poco-sim.

use thiserror::Error;

/// Everything that can go wrong building or stepping a simulated task.
#[derive(Debug, Error)]
pub enum SimError {
    /// A configuration value is out of its allowed range.
    #[error("invalid config `{field}`: {reason}")]
    InvalidConfig {
        /// The config field, dotted path.
        field: String,
        /// What is wrong and what is allowed.
        reason: String,
    },
    /// An action is malformed (not finite, degenerate rotation, gripper outside [0, 1]).
    #[error("invalid action: {0}")]
    InvalidAction(String),
    /// No task of that name is registered.
    #[error("unknown task `{name}`; known tasks: {known}")]
    UnknownTask {
        /// The name asked for.
        name: String,
        /// The registered names, comma separated.
        known: String,
    },
    /// `step` was called before `reset`, or after the episode ended.
    #[error("episode not running: {0}")]
    NotRunning(String),
    /// The physics produced a non-finite state (a body was quarantined by rapier).
    #[error("physics diverged: {0}")]
    Diverged(String),
    /// The arm model or its inverse kinematics could not be set up (e.g. the home pose is out
    /// of reach of the configured base).
    #[error("arm: {0}")]
    Arm(String),
    /// A point-cloud operation failed.
    #[error("point cloud: {0}")]
    PointCloud(#[from] poco_types::CloudError),
    /// Writing an image failed.
    #[error("image output `{path}`: {reason}")]
    Image {
        /// The file.
        path: String,
        /// What went wrong.
        reason: String,
    },
}

/// Result with [`SimError`].
pub type Result<T> = std::result::Result<T, SimError>;

pub(crate) fn invalid(field: &str, reason: impl Into<String>) -> SimError {
    SimError::InvalidConfig {
        field: field.to_string(),
        reason: reason.into(),
    }
}
