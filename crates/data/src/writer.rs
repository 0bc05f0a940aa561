//! Streaming writers: episodes (`poco collect`) and pose sequences (`poco collect-pose`) go to
//! the file one at a time, so memory holds one episode, not the data set.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::check::{Issue, check_episode, check_pose_sequence};
use crate::codec::{self, Time};
use crate::episode::{Episode, PoseSequence, SensorSettings};
use crate::error::{DataError, Location, Result};
use crate::sink::{ContainerOptions, McapSink};
use crate::{FileKind, topics};

/// How tactile images are stored.
///
/// [`Rgb8`](Self::Rgb8) (the default) quantises each channel to `q = round(clamp(v, 0, 1) · 255)`
/// and reads back `q / 255`: values inside `[0, 1]` come back within `1/510` (half a step) of what
/// was written; values outside are clipped to the range first. What is lost is sensor noise and
/// shading finer than 1/255, which is also all a real sensor's 8-bit camera delivers; SSIM contact
/// thresholds calibrated on float images may shift by about that much. In exchange the images are
/// a quarter of the size, compress better, and Foxglove shows them as ordinary colour images.
/// [`Float32`](Self::Float32) keeps every value bit for bit (`32FC3`, which Foxglove lists but
/// does not draw).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum TactileImageEncoding {
    /// 8 bits per channel, `rgb8`.
    #[default]
    Rgb8,
    /// 32-bit float per channel, `32FC3`, exact.
    Float32,
}

impl TactileImageEncoding {
    /// The RawImage encoding name (`"rgb8"` or `"32FC3"`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Rgb8 => codec::RGB8,
            Self::Float32 => codec::FLOAT_RGB,
        }
    }

    /// The encoding with that RawImage name.
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            codec::RGB8 => Some(Self::Rgb8),
            codec::FLOAT_RGB => Some(Self::Float32),
            _ => None,
        }
    }

    /// Largest difference between a value in `[0, 1]` written and the value read back.
    pub fn max_error(self) -> f32 {
        match self {
            Self::Rgb8 => 0.5 / 255.0,
            Self::Float32 => 0.0,
        }
    }
}

/// Options of [`EpisodeWriter`] and [`PoseSequenceWriter`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct WriterOptions {
    /// How tactile images are stored. Default [`TactileImageEncoding::Rgb8`].
    pub tactile_encoding: TactileImageEncoding,
    /// Target uncompressed size of an MCAP chunk, bytes. Default 4 MiB (larger chunks compress
    /// better; a reader holds one chunk at a time).
    pub chunk_size_bytes: u64,
    /// Whether chunks are zstd-compressed. Default true.
    pub compress: bool,
}

impl Default for WriterOptions {
    fn default() -> Self {
        Self {
            tactile_encoding: TactileImageEncoding::Rgb8,
            chunk_size_bytes: 4 << 20,
            compress: true,
        }
    }
}

/// What a finished writer produced.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct WriteReport {
    /// The final file.
    pub path: PathBuf,
    /// Episodes (or pose sequences) written.
    pub count: usize,
    /// File size, bytes.
    pub bytes: u64,
}

/// Gap on the file timeline between one episode's last step and the next episode's start.
const EPISODE_GAP_NS: u64 = 1_000_000_000;

fn file_metadata(kind: FileKind, encoding: TactileImageEncoding) -> BTreeMap<String, String> {
    BTreeMap::from([
        ("format".to_string(), kind.format_name().to_string()),
        (
            "format_version".to_string(),
            crate::FORMAT_VERSION.to_string(),
        ),
        (
            "poco_version".to_string(),
            env!("CARGO_PKG_VERSION").to_string(),
        ),
        (
            "tactile_image_encoding".to_string(),
            encoding.name().to_string(),
        ),
    ])
}

/// Shared machinery of the two writers: the sink, the timeline, JSON encoding.
struct Timeline {
    sink: McapSink,
    encoding: TactileImageEncoding,
    count: usize,
    next_start_ns: u64,
}

impl Timeline {
    fn create(path: &Path, kind: FileKind, options: WriterOptions) -> Result<Self> {
        let sink = McapSink::create(
            path,
            ContainerOptions {
                chunk_size_bytes: options.chunk_size_bytes,
                compress: options.compress,
            },
            file_metadata(kind, options.tactile_encoding),
        )?;
        Ok(Self {
            sink,
            encoding: options.tactile_encoding,
            count: 0,
            next_start_ns: 0,
        })
    }

    /// Fixes the file's sensor settings from its first unit (an episode or a pose sequence),
    /// opening the channels `channels` lists for them, or checks a later unit's `settings`
    /// against them; `mismatch(got, first)` words the error, reported on `topic`.
    fn admit<S: PartialEq + Clone>(
        &mut self,
        fixed: &mut Option<S>,
        settings: &S,
        topic: &'static str,
        mismatch: impl FnOnce(&S, &S) -> String,
        channels: impl FnOnce(&S) -> Vec<&'static str>,
    ) -> Result<()> {
        match fixed {
            Some(first) if first != settings => {
                Err(self.invalid(Issue::new(topic, None, mismatch(settings, first))))
            }
            Some(_) => Ok(()),
            None => {
                for topic in channels(settings) {
                    self.sink.add_channel(topic)?;
                }
                *fixed = Some(settings.clone());
                Ok(())
            }
        }
    }

    /// Writes the summary, syncs, and renames the file into place.
    fn finish(self) -> Result<WriteReport> {
        let count = self.count;
        let path = self.sink.path().to_path_buf();
        let bytes = self.sink.finish()?;
        Ok(WriteReport { path, count, bytes })
    }

    fn invalid(&self, issue: Issue) -> DataError {
        DataError::Invalid {
            file: self.sink.path().to_path_buf(),
            channel: issue.channel.into(),
            location: match issue.step {
                Some(step) => Location::Step {
                    episode: self.count,
                    step,
                },
                None => Location::Episode(self.count),
            },
            reason: issue.reason,
        }
    }

    /// Log times of each step on the file timeline, checked for overflow before anything is
    /// written.
    fn log_times(
        &self,
        times_s: impl Iterator<Item = f64>,
        channel: &'static str,
    ) -> Result<Vec<u64>> {
        let start = self.next_start_ns;
        times_s
            .enumerate()
            .map(|(i, t)| {
                // check_time bounds t to [0, 1e9] s, so the product fits in u64.
                let offset = (t * 1.0e9).round() as u64;
                start.checked_add(offset).ok_or_else(|| {
                    self.invalid(Issue::new(
                        channel,
                        Some(i),
                        "the file timeline overflows 64-bit nanoseconds",
                    ))
                })
            })
            .collect()
    }

    fn write_json<T: Serialize>(
        &mut self,
        topic: &'static str,
        log_time: u64,
        msg: &T,
    ) -> Result<()> {
        let bytes = serde_json::to_vec(msg).map_err(|e| {
            self.invalid(Issue::new(topic, None, format!("cannot encode JSON: {e}")))
        })?;
        self.sink.write(topic, log_time, &bytes)
    }

    fn encoded<T>(&self, topic: &'static str, step: usize, r: Result<T, String>) -> Result<T> {
        r.map_err(|reason| self.invalid(Issue::new(topic, Some(step), reason)))
    }

    fn write_tactile_frame(
        &mut self,
        frame: &poco_types::TactileFrame,
        time: Time,
        log_time: u64,
        step: usize,
    ) -> Result<()> {
        let e = self.count;
        for (image_topic, marker_topic, frame_id, reading) in [
            (
                topics::TACTILE_LEFT_IMAGE,
                topics::TACTILE_LEFT_MARKERS,
                "tactile_left",
                &frame.left,
            ),
            (
                topics::TACTILE_RIGHT_IMAGE,
                topics::TACTILE_RIGHT_MARKERS,
                "tactile_right",
                &frame.right,
            ),
        ] {
            let msg = codec::encode_tactile(&reading.image, self.encoding, frame_id, time, e, step);
            let msg = self.encoded(image_topic, step, msg)?;
            self.write_json(image_topic, log_time, &msg)?;
            let msg = codec::encode_markers(&reading.markers, frame_id, time, e, step);
            self.write_json(marker_topic, log_time, &msg)?;
        }
        Ok(())
    }

    /// Runs the writes of one episode; a failure part-way poisons the file (it would hold half
    /// an episode), a failure before the first write does not.
    fn guarded(&mut self, f: impl FnOnce(&mut Self) -> Result<u64>) -> Result<()> {
        match f(self) {
            Ok(last_ns) => {
                self.count += 1;
                self.next_start_ns = last_ns.saturating_add(EPISODE_GAP_NS);
                Ok(())
            }
            Err(e) => {
                self.sink.poison(&e.to_string());
                Err(e)
            }
        }
    }
}

/// Writes episodes to an MCAP file, one channel per stream (see [`crate::topics`]).
///
/// The file appears under its name only when [`finish`](Self::finish) succeeds; until then it is
/// `NAME.<pid>-<n>.partial` beside it, removed if the writer is dropped unfinished. Every episode is
/// checked first (shapes against its [`SensorSettings`], finite values, increasing times) and all
/// episodes of a file must share the same sensor settings; an episode that fails is not written
/// and the writer stays usable. Same episodes and options give byte-identical files.
pub struct EpisodeWriter {
    timeline: Timeline,
    sensors: Option<SensorSettings>,
}

impl EpisodeWriter {
    /// Starts a file with default [`WriterOptions`].
    pub fn create(path: impl AsRef<Path>) -> Result<Self> {
        Self::create_with_options(path, WriterOptions::default())
    }

    /// Starts a file with the given options.
    pub fn create_with_options(path: impl AsRef<Path>, options: WriterOptions) -> Result<Self> {
        Ok(Self {
            timeline: Timeline::create(path.as_ref(), FileKind::Episodes, options)?,
            sensors: None,
        })
    }

    /// The final path of the file.
    pub fn path(&self) -> &Path {
        self.timeline.sink.path()
    }

    /// Episodes written so far.
    pub fn episodes_written(&self) -> usize {
        self.timeline.count
    }

    /// Checks and appends one episode.
    pub fn write_episode(&mut self, episode: &Episode) -> Result<()> {
        let t = &mut self.timeline;
        check_episode(episode).map_err(|issue| t.invalid(issue))?;
        let log_times = t.log_times(
            episode.steps.iter().map(|s| s.observation.time_s),
            topics::ROBOT_STATE,
        )?;
        t.admit(
            &mut self.sensors,
            &episode.meta.sensors,
            topics::EPISODE_BEGIN,
            |got, first| {
                format!("sensor settings {got:?} differ from the file's first episode {first:?}")
            },
            |s| {
                let mut channels = vec![topics::EPISODE_BEGIN, topics::EPISODE_END];
                channels.extend([topics::ROBOT_STATE, topics::ACTION, topics::POINTS]);
                if s.wrench {
                    channels.push(topics::WRENCH);
                }
                if s.rgb_front.is_some() {
                    channels.push(topics::RGB_FRONT);
                }
                if s.rgb_wrist.is_some() {
                    channels.push(topics::RGB_WRIST);
                }
                channels.extend([
                    topics::TACTILE_LEFT_IMAGE,
                    topics::TACTILE_LEFT_MARKERS,
                    topics::TACTILE_RIGHT_IMAGE,
                    topics::TACTILE_RIGHT_MARKERS,
                    topics::PRIVILEGED,
                ]);
                channels
            },
        )?;
        t.guarded(|t| {
            let e = t.count;
            let start = t.next_start_ns;
            let begin = codec::EpisodeBeginMsg::new(
                &episode.meta,
                episode.steps.len(),
                Time::from_ns(start),
                e,
            );
            t.write_json(topics::EPISODE_BEGIN, start, &begin)?;
            let mut last = start;
            for (i, (step, &log_time)) in episode.steps.iter().zip(&log_times).enumerate() {
                let obs = &step.observation;
                let time = Time::from_ns(log_time);
                let state = codec::RobotStateMsg::new(&obs.state, obs.time_s, time, e, i);
                t.write_json(topics::ROBOT_STATE, log_time, &state)?;
                if let Some(wrench) = &obs.wrench {
                    let msg = codec::WrenchMsg::new(wrench, time, e, i);
                    t.write_json(topics::WRENCH, log_time, &msg)?;
                }
                let action = codec::ActionMsg::new(&step.action, time, e, i);
                t.write_json(topics::ACTION, log_time, &action)?;
                let cloud = codec::encode_point_cloud(&obs.point_cloud, time, e, i);
                t.write_json(topics::POINTS, log_time, &cloud)?;
                for (topic, frame_id, image) in [
                    (topics::RGB_FRONT, "camera_front", &obs.rgb_front),
                    (topics::RGB_WRIST, "camera_wrist", &obs.rgb_wrist),
                ] {
                    if let Some(image) = image {
                        let msg = codec::encode_rgb(image, frame_id, time, e, i);
                        let msg = t.encoded(topic, i, msg)?;
                        t.write_json(topic, log_time, &msg)?;
                    }
                }
                t.write_tactile_frame(&obs.tactile, time, log_time, i)?;
                let privileged = codec::PrivilegedMsg::new(&obs.privileged, time, e, i);
                t.write_json(topics::PRIVILEGED, log_time, &privileged)?;
                last = log_time;
            }
            let end = codec::EpisodeEndMsg {
                timestamp: Time::from_ns(last),
                episode_index: e,
                step_count: episode.steps.len(),
            };
            t.write_json(topics::EPISODE_END, last, &end)?;
            Ok(last)
        })
    }

    /// Writes the summary, syncs, and renames the file into place.
    pub fn finish(self) -> Result<WriteReport> {
        self.timeline.finish()
    }
}

/// Writes pose sequences (the pose estimator's data set) to an MCAP file: tactile channels as in
/// episode files plus `/pose/label`, with `/sequence/begin` and `/sequence/end` boundaries.
///
/// Same guarantees as [`EpisodeWriter`]: atomic, checked, deterministic; all sequences of a file
/// share one tactile [`poco_types::SensorSpec`].
pub struct PoseSequenceWriter {
    timeline: Timeline,
    tactile: Option<poco_types::SensorSpec>,
}

impl PoseSequenceWriter {
    /// Starts a file with default [`WriterOptions`].
    pub fn create(path: impl AsRef<Path>) -> Result<Self> {
        Self::create_with_options(path, WriterOptions::default())
    }

    /// Starts a file with the given options.
    pub fn create_with_options(path: impl AsRef<Path>, options: WriterOptions) -> Result<Self> {
        Ok(Self {
            timeline: Timeline::create(path.as_ref(), FileKind::PoseSequences, options)?,
            tactile: None,
        })
    }

    /// The final path of the file.
    pub fn path(&self) -> &Path {
        self.timeline.sink.path()
    }

    /// Sequences written so far.
    pub fn sequences_written(&self) -> usize {
        self.timeline.count
    }

    /// Checks and appends one sequence.
    pub fn write_sequence(&mut self, sequence: &PoseSequence) -> Result<()> {
        let t = &mut self.timeline;
        check_pose_sequence(sequence).map_err(|issue| t.invalid(issue))?;
        let log_times = t.log_times(
            sequence.samples.iter().map(|s| s.time_s),
            topics::POSE_LABEL,
        )?;
        t.admit(
            &mut self.tactile,
            &sequence.meta.tactile,
            topics::SEQUENCE_BEGIN,
            |got, first| {
                format!(
                    "tactile sensor spec {got:?} differs from the file's first sequence {first:?}"
                )
            },
            |_| {
                vec![
                    topics::SEQUENCE_BEGIN,
                    topics::SEQUENCE_END,
                    topics::POSE_LABEL,
                    topics::TACTILE_LEFT_IMAGE,
                    topics::TACTILE_LEFT_MARKERS,
                    topics::TACTILE_RIGHT_IMAGE,
                    topics::TACTILE_RIGHT_MARKERS,
                ]
            },
        )?;
        t.guarded(|t| {
            let e = t.count;
            let start = t.next_start_ns;
            let begin = codec::SequenceBeginMsg::new(
                &sequence.meta,
                sequence.samples.len(),
                Time::from_ns(start),
                e,
            );
            t.write_json(topics::SEQUENCE_BEGIN, start, &begin)?;
            let mut last = start;
            for (i, (sample, &log_time)) in sequence.samples.iter().zip(&log_times).enumerate() {
                let time = Time::from_ns(log_time);
                let label = codec::PoseLabelMsg::new(
                    sample.time_s,
                    &sample.in_hand_pose,
                    sample.finger_contact,
                    time,
                    e,
                    i,
                );
                t.write_json(topics::POSE_LABEL, log_time, &label)?;
                t.write_tactile_frame(&sample.tactile, time, log_time, i)?;
                last = log_time;
            }
            let end = codec::SequenceEndMsg {
                timestamp: Time::from_ns(last),
                sequence_index: e,
                sample_count: sequence.samples.len(),
            };
            t.write_json(topics::SEQUENCE_END, last, &end)?;
            Ok(last)
        })
    }

    /// Writes the summary, syncs, and renames the file into place.
    pub fn finish(self) -> Result<WriteReport> {
        self.timeline.finish()
    }
}
