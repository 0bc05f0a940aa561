//! The one error type of poco-eval's library.

use std::path::PathBuf;

/// Everything that can go wrong while composing, training or running a policy.
///
/// Messages name what was wrong and where: the config key path (`training.lr`), the file, the
/// checkpoint tensor, the episode and step.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A config file could not be parsed or holds a bad value. `key` is the dotted path of the
    /// offending key (`denoiser.down_dims`), empty for the whole file.
    #[error("{}{}: {message}", source_prefix(file), key_or_file(key))]
    Config {
        /// The file, when the config came from one.
        file: Option<PathBuf>,
        /// Dotted key path.
        key: String,
        /// What is wrong and which values are allowed.
        message: String,
    },
    /// The data set does not fit the config (sizes, missing streams, too few episodes).
    #[error("{file}: {message}", file = file.display())]
    Data {
        /// The data file.
        file: PathBuf,
        /// What does not fit.
        message: String,
    },
    /// A checkpoint or run directory is missing, damaged, or belongs to another config.
    #[error("{path}: {message}", path = path.display())]
    Checkpoint {
        /// The checkpoint file or run directory.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A value fed to the policy at run time is unusable (wrong shape, not finite).
    #[error("{what}: {message}")]
    Input {
        /// What was fed (e.g. "observation history").
        what: &'static str,
        /// What is wrong.
        message: String,
    },
    /// Training produced a non-finite loss or gradient; nothing of that step was applied, so
    /// the run's last checkpoint is the last good state.
    #[error(
        "training diverged at epoch {epoch}, step {step}: {}{}; the last checkpoint is \
         the last good state",
        if loss.is_finite() { format!("a gradient is not finite (loss {loss})") } else { format!("loss is {loss}") },
        if batch.is_empty() { String::new() } else { format!(" on the batch from {batch}") }
    )]
    Diverged {
        /// Epoch (from 0).
        epoch: usize,
        /// Global optimiser step.
        step: u64,
        /// The loss value (finite when a gradient was the non-finite part).
        loss: f32,
        /// What the offending batch held (e.g. "episodes 3, 17 (seeds 3, 17)"), empty where
        /// not known.
        batch: String,
    },
    /// An I/O operation failed.
    #[error("{path}: cannot {action}: {cause}", path = path.display())]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// What was being done.
        action: &'static str,
        /// The underlying error (in the message, not chained: `{:#}` would print it twice).
        cause: std::io::Error,
    },
    /// From poco-data (MCAP reading and writing).
    #[error(transparent)]
    DataFile(#[from] poco_data::DataError),
    /// From poco-tensor.
    #[error(transparent)]
    Tensor(#[from] poco_tensor::TensorError),
    /// From poco-diffusion.
    #[error(transparent)]
    Diffusion(#[from] poco_diffusion::DiffusionError),
    /// From poco-pointcloud.
    #[error(transparent)]
    PointCloud(#[from] poco_pointcloud::PointCloudError),
    /// From poco-tactile.
    #[error(transparent)]
    Tactile(#[from] poco_tactile::TactileError),
    /// From poco-fusion.
    #[error(transparent)]
    Fusion(#[from] poco_fusion::FusionError),
    /// From poco-sim.
    #[error(transparent)]
    Sim(#[from] poco_sim::SimError),
}

fn source_prefix(file: &Option<PathBuf>) -> String {
    match file {
        Some(f) => format!("{}: ", f.display()),
        None => String::new(),
    }
}

fn key_or_file(key: &str) -> String {
    if key.is_empty() {
        "config".to_string()
    } else {
        format!("config key `{key}`")
    }
}

/// `Result` with [`EvalError`].
pub type Result<T, E = EvalError> = std::result::Result<T, E>;

impl EvalError {
    /// A config error at `key` (no file yet; [`EvalError::in_file`] adds it).
    pub fn config(key: impl Into<String>, message: impl Into<String>) -> Self {
        EvalError::Config {
            file: None,
            key: key.into(),
            message: message.into(),
        }
    }

    /// Attaches the config file to a config error; other errors pass unchanged.
    pub fn in_file(self, path: &std::path::Path) -> Self {
        match self {
            EvalError::Config { key, message, .. } => EvalError::Config {
                file: Some(path.to_path_buf()),
                key,
                message,
            },
            other => other,
        }
    }

    /// An I/O error with the path and the action.
    pub fn io(path: impl Into<PathBuf>, action: &'static str, source: std::io::Error) -> Self {
        EvalError::Io {
            path: path.into(),
            action,
            cause: source,
        }
    }

    /// A checkpoint error.
    pub fn checkpoint(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        EvalError::Checkpoint {
            path: path.into(),
            message: message.into(),
        }
    }

    /// A data-set error.
    pub fn data(file: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        EvalError::Data {
            file: file.into(),
            message: message.into(),
        }
    }
}
