//! The one error type of poco-import.

use std::path::PathBuf;

/// Everything that can go wrong while importing. Every variant names the input (store, bag or
/// mapping file) and, for content problems, the array or topic, so the message alone says where
/// to look.
#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    /// The mapping file cannot be read or does not parse (unknown keys are named by the TOML
    /// parser's message).
    #[error("{file}: {message}")]
    Mapping {
        /// The mapping file.
        file: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The input's content does not fit: a missing array or topic, a wrong dtype or shape,
    /// mismatched lengths, non-finite values, bad episode boundaries.
    #[error("{input}: {what}: {message}")]
    Input {
        /// The store or bag.
        input: PathBuf,
        /// The array (`data/state`) or topic (`/joint_states`) the problem is in.
        what: String,
        /// What is wrong.
        message: String,
    },
    /// The output exists (pass `overwrite` to replace it) or cannot be written.
    #[error("{file}: {message}")]
    Output {
        /// The output file.
        file: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// poco-data refused an episode or could not write the file.
    #[error(transparent)]
    Data(#[from] poco_data::DataError),
}

/// `Result` with [`ImportError`].
pub type Result<T, E = ImportError> = std::result::Result<T, E>;

/// An [`ImportError::Input`].
pub(crate) fn input(
    input: impl Into<PathBuf>,
    what: impl Into<String>,
    message: impl Into<String>,
) -> ImportError {
    ImportError::Input {
        input: input.into(),
        what: what.into(),
        message: message.into(),
    }
}
