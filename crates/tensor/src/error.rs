//! The crate's error type.

use std::path::PathBuf;

/// Everything that can go wrong in poco-tensor.
///
/// Shape errors name the op and the shapes involved, e.g.
/// `matmul: [2, 3] × [4, 5]: inner dimensions 3 and 4 differ`.
#[derive(Debug, thiserror::Error)]
pub enum TensorError {
    /// The shapes given to an op do not fit together.
    #[error("{op}: {msg}")]
    Shape {
        /// The op that refused its inputs.
        op: &'static str,
        /// What was wrong, with the shapes.
        msg: String,
    },
    /// An argument other than a shape is out of range (an axis, a probability, a step size…).
    #[error("{op}: {msg}")]
    InvalidArgument {
        /// The op or function that refused the argument.
        op: &'static str,
        /// What was wrong.
        msg: String,
    },
    /// A parameter store operation failed (duplicate or unknown name, wrong shape…).
    #[error("parameter `{name}`: {msg}")]
    Param {
        /// The full dotted parameter name.
        name: String,
        /// What was wrong.
        msg: String,
    },
    /// Automatic differentiation could not run.
    #[error("backward: {0}")]
    Autograd(String),
    /// A checkpoint file could not be written or read, or does not match the model.
    #[error("checkpoint {}: {msg}", path.display())]
    Checkpoint {
        /// The checkpoint file.
        path: PathBuf,
        /// What was wrong, naming the tensor where one is involved.
        msg: String,
    },
    /// An I/O error on a named file.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file being read or written.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
}

/// Shorthand for `Result<T, TensorError>`.
pub type Result<T> = std::result::Result<T, TensorError>;

pub(crate) fn shape_err<T>(op: &'static str, msg: impl Into<String>) -> Result<T> {
    Err(TensorError::Shape {
        op,
        msg: msg.into(),
    })
}

pub(crate) fn arg_err<T>(op: &'static str, msg: impl Into<String>) -> Result<T> {
    Err(TensorError::InvalidArgument {
        op,
        msg: msg.into(),
    })
}
