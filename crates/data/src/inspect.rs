//! What is inside a poco file: the summary `poco inspect` prints (as text or JSON).

use std::fmt;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::episode::{EpisodeMeta, PoseSequenceMeta};
use crate::error::Result;
use crate::reader::{EpisodeReader, FileInfo, PoseSequenceReader};
use crate::source::SummaryInfo;
use crate::writer::TactileImageEncoding;
use crate::{FileKind, topics};

/// One channel: topic, schema, message count and what each message holds.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ChannelSummary {
    /// MCAP topic.
    pub topic: String,
    /// Schema name.
    pub schema: String,
    /// Messages on the channel.
    pub messages: u64,
    /// What one message holds, e.g. `"512 points x (x, y, z) f32"`; empty for channels poco does
    /// not know.
    pub shape: String,
}

/// One episode (or pose sequence).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EpisodeSummary {
    /// Index in the file.
    pub index: usize,
    /// Task name.
    pub task: String,
    /// Seed.
    pub seed: u64,
    /// Whether the task succeeded (`None` for pose sequences, which have no success check).
    pub success: Option<bool>,
    /// Steps (or samples).
    pub steps: usize,
    /// Simulated duration from the first to the last step, seconds.
    pub duration_s: f64,
    /// Expert (episodes) or generator (pose sequences) that produced it.
    pub source: String,
}

/// Everything `poco inspect` reports about a file. Building it reads and checks the whole file.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FileSummary {
    /// The file.
    pub path: PathBuf,
    /// Episodes or pose sequences.
    pub kind: FileKind,
    /// Format version.
    pub format_version: u32,
    /// Version of poco that wrote it.
    pub poco_version: String,
    /// Tactile image storage (`"rgb8"` or `"32FC3"`).
    pub tactile_encoding: String,
    /// File size, bytes.
    pub bytes: u64,
    /// MCAP chunks.
    pub chunks: u32,
    /// Channels in the order the file declares them.
    pub channels: Vec<ChannelSummary>,
    /// Episodes (or sequences) in file order.
    pub episodes: Vec<EpisodeSummary>,
}

impl FileSummary {
    /// Steps over all episodes.
    pub fn total_steps(&self) -> usize {
        self.episodes.iter().map(|e| e.steps).sum()
    }

    /// Episodes whose success flag is set.
    pub fn successes(&self) -> usize {
        self.episodes
            .iter()
            .filter(|e| e.success == Some(true))
            .count()
    }
}

fn tactile_shapes(
    topic: &str,
    spec: &poco_types::SensorSpec,
    encoding: TactileImageEncoding,
) -> Option<String> {
    Some(match topic {
        topics::TACTILE_LEFT_IMAGE | topics::TACTILE_RIGHT_IMAGE => format!(
            "[3, {}, {}] image stored as {}",
            spec.image_height,
            spec.image_width,
            match encoding {
                TactileImageEncoding::Rgb8 => "rgb8 (8-bit)",
                TactileImageEncoding::Float32 => "32FC3 (f32)",
            }
        ),
        topics::TACTILE_LEFT_MARKERS | topics::TACTILE_RIGHT_MARKERS => format!(
            "{}x{} markers x (reference, current) x (u, v) f32 mm",
            spec.marker_rows, spec.marker_cols
        ),
        _ => return None,
    })
}

fn episode_shape(topic: &str, meta: &EpisodeMeta, encoding: TactileImageEncoding) -> String {
    let s = &meta.sensors;
    let camera = |r: Option<crate::CameraResolution>| match r {
        Some(r) => format!("{}x{} rgb8", r.width, r.height),
        None => String::new(),
    };
    match topic {
        topics::EPISODE_BEGIN => "episode metadata".into(),
        topics::EPISODE_END => "episode step count".into(),
        topics::POINTS => format!(
            "{} points x (x, y, z{}) f32",
            s.num_points,
            if s.point_colors { ", r, g, b" } else { "" }
        ),
        topics::RGB_FRONT => camera(s.rgb_front),
        topics::RGB_WRIST => camera(s.rgb_wrist),
        topics::ROBOT_STATE => "10 f32 (position 3, rotation 6-D, gripper opening) + time".into(),
        topics::WRENCH => "6 f32 (force 3 N, torque 3 N·m), base-frame axes".into(),
        topics::ACTION => "10 f32 (target position 3, rotation 6-D, gripper command)".into(),
        topics::PRIVILEGED => "in-hand pose 6 f32, finger contact 2, object poses".into(),
        _ => {
            let shape = tactile_shapes(topic, &s.tactile, encoding).unwrap_or_default();
            // Importers of data without touch (`poco import zarr`) write placeholder frames and
            // say so in the metadata; the channel table says it too.
            if !shape.is_empty()
                && meta
                    .extra
                    .get("tactile")
                    .is_some_and(|t| t == "placeholder")
            {
                format!("{shape} (placeholder: the source has no touch)")
            } else {
                shape
            }
        }
    }
}

fn pose_shape(topic: &str, meta: &PoseSequenceMeta, encoding: TactileImageEncoding) -> String {
    match topic {
        topics::SEQUENCE_BEGIN => "sequence metadata".into(),
        topics::SEQUENCE_END => "sequence sample count".into(),
        topics::POSE_LABEL => "in-hand pose 6 f32, finger contact 2 + time".into(),
        _ => tactile_shapes(topic, &meta.tactile, encoding).unwrap_or_default(),
    }
}

fn channels(summary: &SummaryInfo, shape: impl Fn(&str) -> String) -> Vec<ChannelSummary> {
    summary
        .channels
        .iter()
        .map(|c| ChannelSummary {
            topic: c.topic.clone(),
            schema: c.schema_name.clone(),
            messages: summary.message_counts.get(&c.topic).copied().unwrap_or(0),
            shape: shape(&c.topic),
        })
        .collect()
}

fn duration<T>(items: &[T], time: impl Fn(&T) -> f64) -> f64 {
    match (items.first(), items.last()) {
        (Some(a), Some(b)) => time(b) - time(a),
        _ => 0.0,
    }
}

/// Reads and checks a whole episode or pose-sequence file (one episode in memory at a time)
/// and summarises it. Fails with the first problem, like the readers.
pub fn inspect(path: impl AsRef<Path>) -> Result<FileSummary> {
    let path = path.as_ref();
    let kind = crate::reader::file_kind(path)?;
    let (info, summary, episodes, channel_list) = match kind {
        FileKind::Episodes => {
            let mut reader = EpisodeReader::open(path)?;
            let info: FileInfo = reader.info().clone();
            let summary = reader.summary().clone();
            let mut episodes = Vec::new();
            let mut first: Option<EpisodeMeta> = None;
            for (index, episode) in reader.by_ref().enumerate() {
                let episode = episode?;
                episodes.push(EpisodeSummary {
                    index,
                    task: episode.meta.task.clone(),
                    seed: episode.meta.seed,
                    success: Some(episode.meta.success),
                    steps: episode.step_count(),
                    duration_s: duration(&episode.steps, |s| s.observation.time_s),
                    source: episode.meta.expert.clone(),
                });
                first.get_or_insert(episode.meta);
            }
            let list = channels(&summary, |t| match &first {
                Some(meta) => episode_shape(t, meta, info.tactile_encoding),
                None => String::new(),
            });
            (info, summary, episodes, list)
        }
        FileKind::PoseSequences => {
            let mut reader = PoseSequenceReader::open(path)?;
            let info: FileInfo = reader.info().clone();
            let summary = reader.summary().clone();
            let mut episodes = Vec::new();
            let mut first: Option<PoseSequenceMeta> = None;
            for (index, sequence) in reader.by_ref().enumerate() {
                let sequence = sequence?;
                episodes.push(EpisodeSummary {
                    index,
                    task: sequence.meta.task.clone(),
                    seed: sequence.meta.seed,
                    success: None,
                    steps: sequence.samples.len(),
                    duration_s: duration(&sequence.samples, |s| s.time_s),
                    source: sequence.meta.generator.clone(),
                });
                first.get_or_insert(sequence.meta);
            }
            let list = channels(&summary, |t| match &first {
                Some(meta) => pose_shape(t, meta, info.tactile_encoding),
                None => String::new(),
            });
            (info, summary, episodes, list)
        }
    };
    Ok(FileSummary {
        path: path.to_path_buf(),
        kind: info.kind,
        format_version: info.format_version,
        poco_version: info.poco_version,
        tactile_encoding: info.tactile_encoding.name().into(),
        bytes: summary.file_size,
        chunks: summary.chunk_count,
        channels: channel_list,
        episodes,
    })
}

impl fmt::Display for FileSummary {
    /// A plain-text report: file line, totals, a channel table and an episode table.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let unit = self.kind.unit();
        writeln!(
            f,
            "{}: poco {unit} file, format {} (written by poco {}), {:.2} MiB in {} chunks",
            self.path.display(),
            self.format_version,
            self.poco_version,
            self.bytes as f64 / (1u64 << 20) as f64,
            self.chunks
        )?;
        let steps: Vec<usize> = self.episodes.iter().map(|e| e.steps).collect();
        write!(f, "{} {unit}s", self.episodes.len())?;
        if self.kind == FileKind::Episodes {
            write!(f, " ({} successful)", self.successes())?;
        }
        write!(f, ", {} steps", self.total_steps())?;
        if let (Some(min), Some(max)) = (steps.iter().min(), steps.iter().max()) {
            let mean = self.total_steps() as f64 / steps.len() as f64;
            write!(f, " (per {unit}: min {min}, mean {mean:.1}, max {max})")?;
        }
        writeln!(f)?;
        writeln!(f, "tactile images stored as {}", self.tactile_encoding)?;
        writeln!(f)?;
        let topic_w = self
            .channels
            .iter()
            .map(|c| c.topic.len())
            .max()
            .unwrap_or(0)
            .max(7);
        let schema_w = self
            .channels
            .iter()
            .map(|c| c.schema.len())
            .max()
            .unwrap_or(0)
            .max(6);
        writeln!(
            f,
            "{:topic_w$}  {:schema_w$}  {:>8}  shape",
            "channel", "schema", "messages"
        )?;
        for c in &self.channels {
            writeln!(
                f,
                "{:topic_w$}  {:schema_w$}  {:>8}  {}",
                c.topic, c.schema, c.messages, c.shape
            )?;
        }
        writeln!(f)?;
        let task_w = self
            .episodes
            .iter()
            .map(|e| e.task.len())
            .max()
            .unwrap_or(0)
            .max(4);
        writeln!(
            f,
            "{:>7}  {:task_w$}  {:>20}  {:>7}  {:>6}  {:>10}  source",
            unit.split(' ').next_back().unwrap_or(unit),
            "task",
            "seed",
            "success",
            "steps",
            "duration"
        )?;
        for e in &self.episodes {
            let success = match e.success {
                Some(true) => "yes",
                Some(false) => "no",
                None => "-",
            };
            writeln!(
                f,
                "{:>7}  {:task_w$}  {:>20}  {:>7}  {:>6}  {:>8.2} s  {}",
                e.index, e.task, e.seed, success, e.steps, e.duration_s, e.source
            )?;
        }
        Ok(())
    }
}
