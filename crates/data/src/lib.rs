//! # poco-data
//!
//! The observation, action and episode records shared by the simulator and the training
//! pipeline, and their storage in MCAP (the ROS 2 default bag format; docs/architecture.md).
//!
//! - Records: [`Step`] = [`Observation`] + [`Action`]; an [`Episode`] is steps plus
//!   [`EpisodeMeta`] (task, seed, success, control rate, expert, [`SensorSettings`]). The pose
//!   estimator's data set is made of [`PoseSequence`]s of [`PoseSample`]s (tactile frame, in-hand
//!   pose label, contact flags).
//! - Writing: [`EpisodeWriter`] and [`PoseSequenceWriter`] stream one episode at a time into a
//!   zstd-chunked MCAP file with one channel per stream ([`topics`]), Foxglove schemas for the
//!   point cloud and images, simulated-time nanosecond timestamps, and an atomic finish
//!   (temporary file, then rename). Same input → same bytes.
//! - Reading: [`EpisodeReader`] and [`PoseSequenceReader`] iterate the file one episode at a
//!   time and check everything — CRCs, truncation, kind and version, channels, every shape against
//!   the metadata, finiteness, missing or duplicate steps — failing with a [`DataError`] that
//!   names the file, the channel, the episode and the step.
//! - Inspecting: [`inspect`] gives the [`FileSummary`] `poco inspect` prints.
//!
//! The files are ordinary MCAP: `mcap info`, Foxglove and the Python `mcap` package read them
//! (`bench/mcap_interop.py` checks the latter).
//!
//! ```
//! use poco_data::{EpisodeReader, EpisodeWriter, inspect};
//! # let tmp = tempfile::tempdir()?;
//! # let dir = tmp.path();
//! let path = dir.join("demo.mcap");
//! let episode = poco_data::testing::synthetic_episode(0, 3);
//!
//! let mut writer = EpisodeWriter::create(&path)?;
//! writer.write_episode(&episode)?;
//! let report = writer.finish()?;
//! assert_eq!(report.count, 1);
//!
//! let episodes: Vec<_> = EpisodeReader::open(&path)?.collect::<Result<_, _>>()?;
//! assert_eq!(episodes[0].steps.len(), 3);
//! assert_eq!(episodes[0].steps[0].action, episode.steps[0].action); // f32 fields: bit-exact
//!
//! let summary = inspect(&path)?;
//! assert_eq!(summary.total_steps(), 3);
//! println!("{summary}");
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

mod check;
mod codec;
mod episode;
mod error;
mod inspect;
mod lengths;
mod reader;
mod schemas;
mod sink;
mod source;
pub mod stale;
pub mod testing;
pub mod topics;
mod writer;

pub use episode::{
    CameraResolution, Episode, EpisodeMeta, PoseSequence, PoseSequenceMeta, SensorSettings,
};
pub use error::{DataError, Location, Result};
pub use inspect::{ChannelSummary, EpisodeSummary, FileSummary, inspect};
pub use reader::{EpisodeReader, FileInfo, PoseSequenceReader};
// The records live in poco-types (the simulator produces them without depending on the file
// format); re-exported so `poco_data::Observation` names the same type.
pub use poco_types::{
    ACTION_DIM, Action, ObjectPose, Observation, PoseSample, Privileged, RgbImage, RobotState,
    STATE_DIM, Step, Wrench,
};
pub use writer::{
    EpisodeWriter, PoseSequenceWriter, TactileImageEncoding, WriteReport, WriterOptions,
};

/// Version of poco's MCAP layout, stored in every file's `poco` metadata record. Readers refuse
/// other versions rather than guess.
pub const FORMAT_VERSION: u32 = 1;

/// Name of the file-level MCAP metadata record (`mcap list metadata` shows it): format, format
/// version, poco version, tactile image encoding.
pub const FILE_METADATA_NAME: &str = "poco";

/// The two kinds of poco file.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum FileKind {
    /// Demonstrations: episodes of steps (`poco collect`).
    Episodes,
    /// Pose-estimator data: sequences of labelled tactile samples (`poco collect-pose`).
    PoseSequences,
}

impl FileKind {
    /// The `format` value in the file's metadata record.
    pub fn format_name(self) -> &'static str {
        match self {
            Self::Episodes => "poco-episodes",
            Self::PoseSequences => "poco-pose-sequences",
        }
    }

    /// The kind with that `format` value.
    pub fn from_format_name(name: &str) -> Option<Self> {
        match name {
            "poco-episodes" => Some(Self::Episodes),
            "poco-pose-sequences" => Some(Self::PoseSequences),
            _ => None,
        }
    }

    /// What one unit of the file is called in messages ("episode", "pose sequence").
    pub fn unit(self) -> &'static str {
        match self {
            Self::Episodes => "episode",
            Self::PoseSequences => "pose sequence",
        }
    }
}
