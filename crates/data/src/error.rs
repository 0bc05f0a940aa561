//! The one error type of poco-data.

use std::fmt;
use std::path::PathBuf;

/// Where in a file a problem was found: an episode (or pose sequence) and, when known, a step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Location {
    /// The file as a whole (its header, summary or metadata).
    File,
    /// One episode (pose files: one sequence), counted from 0 in file order.
    Episode(usize),
    /// One step (pose files: one sample) of one episode.
    Step {
        /// Episode (or sequence) index, from 0.
        episode: usize,
        /// Step (or sample) index inside it, from 0.
        step: usize,
    },
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Location::File => write!(f, "file level"),
            Location::Episode(e) => write!(f, "episode {e}"),
            Location::Step { episode, step } => write!(f, "episode {episode} step {step}"),
        }
    }
}

/// Everything that can go wrong while writing, reading or inspecting poco's MCAP files.
///
/// Every variant names the file; those about content also name the channel (MCAP topic) and the
/// episode and step, so a message alone says where to look.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// The operating system refused an operation on the file.
    #[error("{file}: cannot {action}: {source}")]
    Io {
        /// The file.
        file: PathBuf,
        /// What was being done ("open", "read", "rename the finished temporary file", ...).
        action: &'static str,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The file ends early: an interrupted write or an incomplete copy.
    #[error("{file}: truncated MCAP file: {detail}")]
    Truncated {
        /// The file.
        file: PathBuf,
        /// What was missing.
        detail: String,
    },
    /// The MCAP structure is damaged: a CRC mismatch, an undecodable record or chunk.
    #[error("{file}: corrupt MCAP file ({context}): {detail}")]
    Corrupt {
        /// The file.
        file: PathBuf,
        /// Where reading had got to, e.g. "after channel `/action` at episode 3 step 7".
        context: String,
        /// The MCAP library's description of the damage.
        detail: String,
    },
    /// The file is a valid MCAP file but not one poco wrote, or of another kind or version.
    #[error("{file}: not a poco {expected} file: {reason}")]
    WrongKind {
        /// The file.
        file: PathBuf,
        /// The kind the caller asked for ("episode", "pose-sequence").
        expected: &'static str,
        /// Why it is not one.
        reason: String,
    },
    /// A channel every episode needs is absent from the file.
    #[error("{file}: channel `{channel}` is missing: {reason}")]
    MissingChannel {
        /// The file.
        file: PathBuf,
        /// The MCAP topic that should be there.
        channel: String,
        /// Why it is required.
        reason: String,
    },
    /// A message, an episode or a step disagrees with the format or with the episode metadata
    /// (shapes, non-finite values, missing or duplicate steps). Also raised by the writers for an
    /// episode that would make such a file; then nothing of that episode has been written.
    #[error("{file}: channel `{channel}`, {location}: {reason}")]
    Invalid {
        /// The file.
        file: PathBuf,
        /// The MCAP topic of the stream at fault.
        channel: String,
        /// Episode and step.
        location: Location,
        /// What is wrong.
        reason: String,
    },
    /// The writer was used after an earlier write failed part-way.
    #[error("{file}: the writer failed earlier ({reason}) and cannot continue")]
    WriterPoisoned {
        /// The file.
        file: PathBuf,
        /// The earlier failure.
        reason: String,
    },
}

/// Result alias for poco-data.
pub type Result<T, E = DataError> = std::result::Result<T, E>;
