//! What the readers assemble from per-step messages, and what distinguishes episode files
//! from pose-sequence files (the [`Kind`] trait and its two implementations).

use serde::de::DeserializeOwned;

use poco_types::PointCloud;
use poco_types::{MarkerField, TactileFrame, TactileImage, TactileReading};

use crate::check::{
    Issue, check_episode, check_episode_meta, check_pose_meta, check_pose_sequence,
};
use crate::codec::{self, PerStep};
use crate::episode::{Episode, EpisodeMeta, PoseSequence, PoseSequenceMeta};
use crate::writer::TactileImageEncoding;
use crate::{FileKind, topics};
use poco_types::PoseSample;
use poco_types::{Action, Observation, Privileged, RgbImage, RobotState, Step, Wrench};

/// One decoded per-step message.
pub(super) enum Part {
    State(f64, RobotState),
    Wrench(Wrench),
    Action(Action),
    Points(PointCloud),
    RgbFront(RgbImage),
    RgbWrist(RgbImage),
    Image(usize, TactileImage),
    Markers(usize, MarkerField),
    Privileged(Privileged),
    Label(f64, [f32; 6], [bool; 2]),
}

/// Everything received so far for one step.
#[derive(Default)]
pub(super) struct Slot {
    state: Option<(f64, RobotState)>,
    wrench: Option<Wrench>,
    action: Option<Action>,
    points: Option<PointCloud>,
    rgb_front: Option<RgbImage>,
    rgb_wrist: Option<RgbImage>,
    images: [Option<TactileImage>; 2],
    markers: [Option<MarkerField>; 2],
    privileged: Option<Privileged>,
    label: Option<(f64, [f32; 6], [bool; 2])>,
}

fn put<T>(field: &mut Option<T>, value: T) -> Result<(), String> {
    if field.is_some() {
        return Err("a second message for the same step".into());
    }
    *field = Some(value);
    Ok(())
}

impl Slot {
    pub(super) fn put(&mut self, part: Part) -> Result<(), String> {
        match part {
            Part::State(t, s) => put(&mut self.state, (t, s)),
            Part::Wrench(w) => put(&mut self.wrench, w),
            Part::Action(a) => put(&mut self.action, a),
            Part::Points(p) => put(&mut self.points, p),
            Part::RgbFront(i) => put(&mut self.rgb_front, i),
            Part::RgbWrist(i) => put(&mut self.rgb_wrist, i),
            Part::Image(f, i) => put(&mut self.images[f], i),
            Part::Markers(f, m) => put(&mut self.markers[f], m),
            Part::Privileged(p) => put(&mut self.privileged, p),
            Part::Label(t, l, c) => put(&mut self.label, (t, l, c)),
        }
    }
}

fn missing(channel: &'static str, step: usize) -> Issue {
    Issue::new(channel, Some(step), "step has no message on this channel")
}

fn take_tactile(slot: &mut Slot, step: usize) -> Result<TactileFrame, Issue> {
    let mut reading = |f: usize, image_topic, marker_topic| -> Result<TactileReading, Issue> {
        Ok(TactileReading {
            image: slot.images[f]
                .take()
                .ok_or_else(|| missing(image_topic, step))?,
            markers: slot.markers[f]
                .take()
                .ok_or_else(|| missing(marker_topic, step))?,
        })
    };
    let left = reading(0, topics::TACTILE_LEFT_IMAGE, topics::TACTILE_LEFT_MARKERS)?;
    let right = reading(
        1,
        topics::TACTILE_RIGHT_IMAGE,
        topics::TACTILE_RIGHT_MARKERS,
    )?;
    Ok(TactileFrame { left, right })
}

pub(super) fn parse<T: DeserializeOwned>(data: &[u8]) -> Result<T, String> {
    serde_json::from_slice(data).map_err(|e| format!("cannot decode the JSON message: {e}"))
}

/// Parses a per-step message: `Err` when the JSON itself is bad (no indices known), otherwise
/// the indices and the decoded part (or why its content is bad).
pub(super) type Parsed = Result<(usize, usize, Result<Part, String>), String>;

fn per_step<T: DeserializeOwned + PerStep>(
    data: &[u8],
    decode: impl FnOnce(&T) -> Result<Part, String>,
) -> Parsed {
    let msg: T = parse(data)?;
    Ok((msg.episode_index(), msg.step_index(), decode(&msg)))
}

pub(super) fn parse_part(
    topic: &str,
    data: &[u8],
    encoding: TactileImageEncoding,
) -> Option<Parsed> {
    let finger = |t: &str| usize::from(t.starts_with("/tactile/right"));
    Some(match topic {
        topics::ROBOT_STATE => per_step(data, |m: &codec::RobotStateMsg| {
            Ok(Part::State(m.time_s, m.state()))
        }),
        topics::WRENCH => per_step(data, |m: &codec::WrenchMsg| Ok(Part::Wrench(m.wrench()))),
        topics::ACTION => per_step(data, |m: &codec::ActionMsg| Ok(Part::Action(m.action()))),
        topics::POINTS => per_step(data, |m| codec::decode_point_cloud(m).map(Part::Points)),
        topics::RGB_FRONT => per_step(data, |m| codec::decode_rgb(m).map(Part::RgbFront)),
        topics::RGB_WRIST => per_step(data, |m| codec::decode_rgb(m).map(Part::RgbWrist)),
        topics::TACTILE_LEFT_IMAGE | topics::TACTILE_RIGHT_IMAGE => per_step(data, |m| {
            codec::decode_tactile(m, encoding).map(|i| Part::Image(finger(topic), i))
        }),
        topics::TACTILE_LEFT_MARKERS | topics::TACTILE_RIGHT_MARKERS => per_step(data, |m| {
            codec::decode_markers(m).map(|f| Part::Markers(finger(topic), f))
        }),
        topics::PRIVILEGED => per_step(data, |m: &codec::PrivilegedMsg| {
            Ok(Part::Privileged(m.privileged()))
        }),
        topics::POSE_LABEL => per_step(data, |m: &codec::PoseLabelMsg| {
            Ok(Part::Label(m.time_s, m.label(), m.finger_contact))
        }),
        _ => return None,
    })
}

/// A begin-boundary message, parsed.
pub(super) struct Begin<M> {
    pub index: usize,
    pub count: usize,
    pub meta: M,
}

/// What distinguishes episode files from pose-sequence files.
pub(super) trait Kind {
    const KIND: FileKind;
    const BEGIN: &'static str;
    const END: &'static str;
    /// The stream every step has: named when a whole step is missing.
    const PRIMARY: &'static str;
    /// Channels every non-empty file of this kind has.
    const REQUIRED: &'static [&'static str];
    type Meta: Clone;
    type Item;
    fn is_step_topic(topic: &str) -> bool;
    fn parse_begin(data: &[u8]) -> Result<Begin<Self::Meta>, String>;
    fn parse_end(data: &[u8]) -> Result<(usize, usize), String>;
    /// Checks the metadata alone and against the file's first one.
    fn check_meta(meta: &Self::Meta, first: Option<&Self::Meta>) -> Result<(), Issue>;
    /// Channels this metadata needs beyond [`Self::REQUIRED`], with the reason.
    fn layout_channels(meta: &Self::Meta) -> Vec<(&'static str, &'static str)>;
    fn assemble(meta: Self::Meta, slots: Vec<Slot>) -> Result<Self::Item, Issue>;
}

pub(super) struct Episodes;

impl Kind for Episodes {
    const KIND: FileKind = FileKind::Episodes;
    const BEGIN: &'static str = topics::EPISODE_BEGIN;
    const END: &'static str = topics::EPISODE_END;
    const PRIMARY: &'static str = topics::ROBOT_STATE;
    const REQUIRED: &'static [&'static str] = &[
        topics::EPISODE_BEGIN,
        topics::EPISODE_END,
        topics::ROBOT_STATE,
        topics::ACTION,
        topics::POINTS,
        topics::TACTILE_LEFT_IMAGE,
        topics::TACTILE_RIGHT_IMAGE,
        topics::TACTILE_LEFT_MARKERS,
        topics::TACTILE_RIGHT_MARKERS,
        topics::PRIVILEGED,
    ];
    type Meta = EpisodeMeta;
    type Item = Episode;

    fn is_step_topic(topic: &str) -> bool {
        matches!(
            topic,
            topics::ROBOT_STATE
                | topics::WRENCH
                | topics::ACTION
                | topics::POINTS
                | topics::RGB_FRONT
                | topics::RGB_WRIST
                | topics::TACTILE_LEFT_IMAGE
                | topics::TACTILE_RIGHT_IMAGE
                | topics::TACTILE_LEFT_MARKERS
                | topics::TACTILE_RIGHT_MARKERS
                | topics::PRIVILEGED
        )
    }

    fn parse_begin(data: &[u8]) -> Result<Begin<EpisodeMeta>, String> {
        let m: codec::EpisodeBeginMsg = parse(data)?;
        Ok(Begin {
            index: m.episode_index,
            count: m.step_count,
            meta: m.meta(),
        })
    }

    fn parse_end(data: &[u8]) -> Result<(usize, usize), String> {
        let m: codec::EpisodeEndMsg = parse(data)?;
        Ok((m.episode_index, m.step_count))
    }

    fn check_meta(meta: &EpisodeMeta, first: Option<&EpisodeMeta>) -> Result<(), Issue> {
        check_episode_meta(meta)?;
        match first {
            Some(first) if first.sensors != meta.sensors => Err(Issue::new(
                topics::EPISODE_BEGIN,
                None,
                format!(
                    "sensor settings {:?} differ from the file's first episode {:?}",
                    meta.sensors, first.sensors
                ),
            )),
            _ => Ok(()),
        }
    }

    fn layout_channels(meta: &EpisodeMeta) -> Vec<(&'static str, &'static str)> {
        let mut v = Vec::new();
        if meta.sensors.rgb_front.is_some() {
            v.push((
                topics::RGB_FRONT,
                "the episode metadata says the front camera is recorded",
            ));
        }
        if meta.sensors.rgb_wrist.is_some() {
            v.push((
                topics::RGB_WRIST,
                "the episode metadata says the wrist camera is recorded",
            ));
        }
        if meta.sensors.wrench {
            v.push((
                topics::WRENCH,
                "the episode metadata says the wrench is recorded",
            ));
        }
        v
    }

    fn assemble(meta: EpisodeMeta, slots: Vec<Slot>) -> Result<Episode, Issue> {
        let mut steps = Vec::with_capacity(slots.len());
        for (i, mut slot) in slots.into_iter().enumerate() {
            let (time_s, state) = slot
                .state
                .take()
                .ok_or_else(|| missing(topics::ROBOT_STATE, i))?;
            let action = slot
                .action
                .take()
                .ok_or_else(|| missing(topics::ACTION, i))?;
            let point_cloud = slot
                .points
                .take()
                .ok_or_else(|| missing(topics::POINTS, i))?;
            if meta.sensors.rgb_front.is_some() && slot.rgb_front.is_none() {
                return Err(missing(topics::RGB_FRONT, i));
            }
            if meta.sensors.rgb_wrist.is_some() && slot.rgb_wrist.is_none() {
                return Err(missing(topics::RGB_WRIST, i));
            }
            if meta.sensors.wrench && slot.wrench.is_none() {
                return Err(missing(topics::WRENCH, i));
            }
            let tactile = take_tactile(&mut slot, i)?;
            let privileged = slot
                .privileged
                .take()
                .ok_or_else(|| missing(topics::PRIVILEGED, i))?;
            steps.push(Step {
                observation: Observation {
                    time_s,
                    point_cloud,
                    rgb_front: slot.rgb_front.take(),
                    rgb_wrist: slot.rgb_wrist.take(),
                    tactile,
                    state,
                    wrench: slot.wrench.take(),
                    privileged,
                },
                action,
            });
        }
        let episode = Episode { meta, steps };
        check_episode(&episode)?;
        Ok(episode)
    }
}

pub(super) struct PoseSequences;

impl Kind for PoseSequences {
    const KIND: FileKind = FileKind::PoseSequences;
    const BEGIN: &'static str = topics::SEQUENCE_BEGIN;
    const END: &'static str = topics::SEQUENCE_END;
    const PRIMARY: &'static str = topics::POSE_LABEL;
    const REQUIRED: &'static [&'static str] = &[
        topics::SEQUENCE_BEGIN,
        topics::SEQUENCE_END,
        topics::POSE_LABEL,
        topics::TACTILE_LEFT_IMAGE,
        topics::TACTILE_RIGHT_IMAGE,
        topics::TACTILE_LEFT_MARKERS,
        topics::TACTILE_RIGHT_MARKERS,
    ];
    type Meta = PoseSequenceMeta;
    type Item = PoseSequence;

    fn is_step_topic(topic: &str) -> bool {
        matches!(
            topic,
            topics::POSE_LABEL
                | topics::TACTILE_LEFT_IMAGE
                | topics::TACTILE_RIGHT_IMAGE
                | topics::TACTILE_LEFT_MARKERS
                | topics::TACTILE_RIGHT_MARKERS
        )
    }

    fn parse_begin(data: &[u8]) -> Result<Begin<PoseSequenceMeta>, String> {
        let m: codec::SequenceBeginMsg = parse(data)?;
        Ok(Begin {
            index: m.sequence_index,
            count: m.sample_count,
            meta: m.meta(),
        })
    }

    fn parse_end(data: &[u8]) -> Result<(usize, usize), String> {
        let m: codec::SequenceEndMsg = parse(data)?;
        Ok((m.sequence_index, m.sample_count))
    }

    fn check_meta(meta: &PoseSequenceMeta, first: Option<&PoseSequenceMeta>) -> Result<(), Issue> {
        check_pose_meta(meta)?;
        match first {
            Some(first) if first.tactile != meta.tactile => Err(Issue::new(
                topics::SEQUENCE_BEGIN,
                None,
                format!(
                    "tactile sensor spec {:?} differs from the file's first sequence {:?}",
                    meta.tactile, first.tactile
                ),
            )),
            _ => Ok(()),
        }
    }

    fn layout_channels(_: &PoseSequenceMeta) -> Vec<(&'static str, &'static str)> {
        Vec::new()
    }

    fn assemble(meta: PoseSequenceMeta, slots: Vec<Slot>) -> Result<PoseSequence, Issue> {
        let mut samples = Vec::with_capacity(slots.len());
        for (i, mut slot) in slots.into_iter().enumerate() {
            let (time_s, in_hand_pose, finger_contact) = slot
                .label
                .take()
                .ok_or_else(|| missing(topics::POSE_LABEL, i))?;
            let tactile = take_tactile(&mut slot, i)?;
            samples.push(PoseSample {
                time_s,
                tactile,
                in_hand_pose,
                finger_contact,
            });
        }
        let sequence = PoseSequence { meta, samples };
        check_pose_sequence(&sequence)?;
        Ok(sequence)
    }
}
