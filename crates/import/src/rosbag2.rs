//! `poco import rosbag2`: ROS 2 bags (MCAP storage, CDR messages) to poco episodes.
//!
//! A [`RosbagMapping`] (TOML, unknown keys refused) says which topic is which poco field, how the
//! bags split into episodes (one bag per episode, a time gap, or a marker topic), the control
//! rate, and how messages are aligned by header stamp to the control ticks (nearest or
//! latest-before, within a tolerance).
//!
//! Two streaming passes over each bag keep memory bounded by the episodes being assembled, not
//! by the file: the first reads only each message's header stamp (12 bytes) and fixes the
//! episodes, the ticks and, per tick and topic, the one message it takes; the second decodes just
//! those messages and writes each episode as soon as all its steps are filled. The
//! [`SyncReport`] gives per topic the rate, gaps and out-of-tolerance ticks, and per episode the
//! ticks kept and dropped. An episode without messages on a mapped (required) topic is refused
//! with the topic's name, and nothing is written.
//!
//! Read message types: `geometry_msgs/msg/PoseStamped` (end-effector pose, state and action),
//! `sensor_msgs/msg/JointState` (a gripper joint by name), `std_msgs/msg/Float32MultiArray`
//! (a gripper value by index; tactile markers), `sensor_msgs/msg/PointCloud2` (float32 x, y, z at
//! any offsets, optional packed `rgb`), `sensor_msgs/msg/Image` (`rgb8`, `bgr8`, `mono8`) and
//! `sensor_msgs/msg/CompressedImage` (jpeg, png) for cameras and tactile gel images,
//! `geometry_msgs/msg/WrenchStamped` (wrist force/torque, rotated into the base frame's axes).

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{ErrorKind, Read};
use std::path::{Path, PathBuf};

use mcap::records::Record;
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use nalgebra::Isometry3;
use poco_data::{
    Action, CameraResolution, Episode, EpisodeMeta, EpisodeWriter, Observation, Privileged,
    RgbImage, RobotState, SensorSettings, Step,
};
use poco_types::{
    FpsStart, MarkerField, PointCloud, SensorSpec, TactileFrame, TactileImage, TactileReading,
    Wrench, farthest_point_sample, pad_with_zeros,
};
use serde::{Deserialize, Serialize};

use crate::cdr;
use crate::common::{
    EpisodeSection, FrameSection, PlaceholderTactile, check_output, identity_xyzw, provenance,
    read_mapping, rotation_from_6d, transform_point, transform_rotation, unit_quaternion,
};
use crate::error::{ImportError, Result, input};

/// The mapping of `poco import rosbag2` (docs/data.md, "Rosbag2 mapping").
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RosbagMapping {
    /// Metadata of every episode; `control_rate_hz` is the tick rate.
    pub episode: EpisodeSection,
    /// How the bags split into episodes.
    #[serde(default)]
    pub split: SplitSection,
    /// How messages are matched to ticks.
    #[serde(default)]
    pub align: AlignSection,
    /// The bag's frame → poco's base frame (poses and points).
    #[serde(default)]
    pub frame: FrameSection,
    /// The robot state.
    pub state: PoseGripperMap,
    /// The action.
    pub action: PoseGripperMap,
    /// The point cloud.
    pub point_cloud: CloudMap,
    /// The front camera.
    pub rgb_front: Option<ImageTopic>,
    /// The wrist camera.
    pub rgb_wrist: Option<ImageTopic>,
    /// The wrist force/torque sensor; left out: the episodes have no wrench.
    pub wrench: Option<WrenchMap>,
    /// The fingertip sensors; left out: placeholder frames (as `poco import zarr`).
    pub tactile: Option<TactileMap>,
    /// Geometry of the placeholder frames when `[tactile]` is left out.
    #[serde(default)]
    pub placeholder_tactile: PlaceholderTactile,
}

/// How episodes are delimited.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SplitMode {
    /// Each input bag is one episode (default).
    #[default]
    Bag,
    /// A new episode starts where the state pose topic pauses longer than `gap_s`.
    Gap,
    /// A new episode starts at each message on `topic` (any type; its log time counts) and
    /// holds the messages stamped from there until the next one.
    Topic,
}

/// `[split]`.
#[derive(Clone, Debug, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields)]
pub struct SplitSection {
    /// The mode. Default `bag`.
    #[serde(default)]
    pub mode: SplitMode,
    /// The pause that separates episodes (`gap`), seconds.
    pub gap_s: Option<f64>,
    /// The marker topic (`topic`).
    pub topic: Option<String>,
}

/// Which message a tick takes.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum AlignMode {
    /// The message whose stamp is nearest the tick (default).
    #[default]
    Nearest,
    /// The newest message stamped at or before the tick (what a controller would have had).
    LatestBefore,
}

/// `[align]`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct AlignSection {
    /// The mode. Default `nearest`.
    #[serde(default)]
    pub mode: AlignMode,
    /// Largest distance between a tick and the stamp of the message it takes, seconds; a tick
    /// that cannot be served within it on some topic is dropped (and counted). Default 0.05.
    #[serde(default = "default_tolerance")]
    pub tolerance_s: f64,
}

fn default_tolerance() -> f64 {
    0.05
}

impl Default for AlignSection {
    fn default() -> Self {
        Self {
            mode: AlignMode::Nearest,
            tolerance_s: default_tolerance(),
        }
    }
}

/// `[state]` / `[action]`: a pose topic and an optional gripper source.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PoseGripperMap {
    /// A `geometry_msgs/msg/PoseStamped` topic: end-effector position and orientation.
    pub pose: String,
    /// The gripper (state: opening in metres; action: command in `[0, 1]`); left out: 0.
    pub gripper: Option<GripperMap>,
}

/// A gripper value: `scale · value + offset` of a `JointState` joint (`joint`) or of a
/// `Float32MultiArray` element (`index`).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct GripperMap {
    /// The topic.
    pub topic: String,
    /// The joint name (`sensor_msgs/msg/JointState`).
    pub joint: Option<String>,
    /// The element (`std_msgs/msg/Float32MultiArray`).
    pub index: Option<usize>,
    /// Factor. Default 1.
    #[serde(default = "unit")]
    pub scale: f64,
    /// Offset. Default 0.
    #[serde(default)]
    pub offset: f64,
}

fn unit() -> f64 {
    1.0
}

/// `[point_cloud]`: a `sensor_msgs/msg/PointCloud2` topic.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CloudMap {
    /// The topic.
    pub topic: String,
    /// Points per step: a cloud with more is reduced by farthest point sampling (poco's one
    /// FPS, from the first point), one with fewer is zero-padded (counted in the report), one
    /// with exactly this many is kept in order. Non-finite points are dropped first.
    pub points: usize,
    /// Whether to keep the packed `rgb` field as colour. Default false.
    #[serde(default)]
    pub colors: bool,
    /// Factor from the stored unit to metres. Default 1.
    #[serde(default = "unit")]
    pub scale: f64,
    /// The points' own frame → base (e.g. the camera's optical frame); default the mapping's
    /// `[frame]`.
    pub frame: Option<FrameSection>,
    /// Keep only points inside this base-frame box (before sampling).
    pub crop: Option<CropBox>,
    /// The topic is a depth image (`sensor_msgs/msg/Image`, `16UC1` or `32FC1`) back-projected
    /// through these pinhole intrinsics instead of a PointCloud2.
    pub depth: Option<DepthCamera>,
}

/// `point_cloud.crop`: an axis-aligned box in the base frame, metres.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CropBox {
    /// Lower corner.
    pub min: [f32; 3],
    /// Upper corner.
    pub max: [f32; 3],
}

/// `point_cloud.depth`: pinhole intrinsics of the depth camera (pixels) and the depth unit.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DepthCamera {
    /// Focal length along u.
    pub fx: f64,
    /// Focal length along v.
    pub fy: f64,
    /// Principal point u.
    pub cx: f64,
    /// Principal point v.
    pub cy: f64,
    /// Stored depth unit → metres. Default 0.001 for `16UC1` (millimetres) and 1 for `32FC1`.
    pub scale: Option<f64>,
}

/// A `sensor_msgs/msg/Image` topic (`rgb8`, `bgr8` or `mono8`).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ImageTopic {
    /// The topic.
    pub topic: String,
}

/// `[wrench]`: a `geometry_msgs/msg/WrenchStamped` topic, stored as each step's
/// [`poco_types::Wrench`] (force in N, torque in N·m, base-frame axes):
/// `f = R_axes · R_mount · force_scale · f_msg`, `τ = R_axes · R_mount · torque_scale · τ_msg`,
/// with `R_mount` from `rotation_xyzw` and `R_axes` chosen by `axes`. Only rotations apply: the
/// torque stays about the sensor's measuring point (see [`poco_types::Wrench`]), so a
/// translation (of `[frame]` or of the mounting) does not enter.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct WrenchMap {
    /// The topic.
    pub topic: String,
    /// Which frame the message's axes are those of, after `rotation_xyzw`. Default `bag`.
    #[serde(default)]
    pub axes: WrenchAxes,
    /// `R_mount`: the message's own axes → the axes `axes` names, a unit quaternion
    /// `(x, y, z, w)` (normalised on load), e.g. how the sensor is mounted on the flange.
    /// Default identity.
    #[serde(default = "identity_xyzw")]
    pub rotation_xyzw: [f64; 4],
    /// Factor from the stored force unit to newtons. Default 1.
    #[serde(default = "unit")]
    pub force_scale: f64,
    /// Factor from the stored torque unit to newton-metres (0.001 for N·mm). Default 1.
    #[serde(default = "unit")]
    pub torque_scale: f64,
}

/// Whose axes a wrench message is expressed in (after the mounting rotation).
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum WrenchAxes {
    /// The bag's frame, the one the poses are in: `R_axes` is `[frame]`'s rotation (default;
    /// a driver that publishes the wrench in the robot's base frame).
    #[default]
    Bag,
    /// The end effector's frame, which turns with the hand (a wrist-mounted sensor publishing
    /// in its own frame): `R_axes` is the orientation of the state pose (in the base frame) at
    /// the same tick.
    EndEffector,
}

/// `[tactile]`: both fingertip sensors.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TactileMap {
    /// Gel width seen by the camera, millimetres.
    pub gel_width_mm: f32,
    /// Gel height, millimetres.
    pub gel_height_mm: f32,
    /// Left gel image (`sensor_msgs/msg/Image`).
    pub left_image: String,
    /// Left markers: a `std_msgs/msg/Float32MultiArray` with dims `[rows, cols, 4]` (per marker
    /// reference u, v, then current u, v, millimetres), or an organized
    /// `sensor_msgs/msg/PointCloud2` (height = rows, width = cols) with float32 `x`, `y` (current
    /// u, v) and optionally `x0`, `y0` (reference; without them the episode's first step is the
    /// reference).
    pub left_markers: String,
    /// Right gel image.
    pub right_image: String,
    /// Right markers.
    pub right_markers: String,
}

impl RosbagMapping {
    /// Reads a mapping file; unknown keys, missing sections and bad values are refused by name.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let mapping: Self = read_mapping(path)?;
        mapping.check(path)?;
        Ok(mapping)
    }

    /// Parses a mapping from TOML text (`file` names it in errors).
    pub fn from_toml(text: &str, file: impl AsRef<Path>) -> Result<Self> {
        let file = file.as_ref();
        let mapping: Self = toml::from_str(text).map_err(|e| ImportError::Mapping {
            file: file.to_path_buf(),
            message: format!("invalid mapping: {e}"),
        })?;
        mapping.check(file)?;
        Ok(mapping)
    }

    fn check(&self, file: &Path) -> Result<()> {
        let bad = |message: String| ImportError::Mapping {
            file: file.to_path_buf(),
            message,
        };
        self.episode.check(file)?;
        self.frame.isometry(file)?;
        self.placeholder_tactile.check(file)?;
        let tol = self.align.tolerance_s;
        if !(tol.is_finite() && tol >= 0.0) {
            return Err(bad(format!(
                "align.tolerance_s must be finite and >= 0, got {tol}"
            )));
        }
        match self.split.mode {
            SplitMode::Gap => match self.split.gap_s {
                Some(g) if g.is_finite() && g > 0.0 => {}
                other => {
                    return Err(bad(format!(
                        "split.mode = \"gap\" needs split.gap_s > 0, got {other:?}"
                    )));
                }
            },
            SplitMode::Topic if self.split.topic.as_deref().is_none_or(str::is_empty) => {
                return Err(bad("split.mode = \"topic\" needs split.topic".into()));
            }
            _ => {}
        }
        for (section, map) in [("state", &self.state), ("action", &self.action)] {
            if let Some(g) = &map.gripper {
                if g.joint.is_some() == g.index.is_some() {
                    return Err(bad(format!(
                        "{section}.gripper needs exactly one of `joint` (JointState) and \
                         `index` (Float32MultiArray)"
                    )));
                }
                if !(g.scale.is_finite() && g.offset.is_finite()) {
                    return Err(bad(format!(
                        "{section}.gripper: scale and offset must be finite"
                    )));
                }
            }
        }
        if self.point_cloud.points == 0 {
            return Err(bad("point_cloud.points must be at least 1".into()));
        }
        if !(self.point_cloud.scale.is_finite() && self.point_cloud.scale > 0.0) {
            return Err(bad(format!(
                "point_cloud.scale must be positive and finite, got {}",
                self.point_cloud.scale
            )));
        }
        self.roles().map_err(bad)?;
        if let Some(f) = &self.point_cloud.frame {
            f.isometry(file)?;
        }
        if let Some(c) = &self.point_cloud.crop {
            poco_types::Aabb::new(c.min, c.max)
                .map_err(|e| bad(format!("point_cloud.crop: {e}")))?;
        }
        if let Some(d) = &self.point_cloud.depth {
            let ok = |v: f64| v.is_finite() && v > 0.0;
            if !(ok(d.fx) && ok(d.fy) && d.cx.is_finite() && d.cy.is_finite())
                || d.scale.is_some_and(|s| !ok(s))
            {
                return Err(bad(
                    "point_cloud.depth: fx, fy (and scale) must be positive and finite, cx, cy \
                     finite"
                        .into(),
                ));
            }
        }
        if let Some(w) = &self.wrench {
            unit_quaternion(w.rotation_xyzw)
                .map_err(|e| bad(format!("wrench.rotation_xyzw: {e}")))?;
            for (key, s) in [
                ("force_scale", w.force_scale),
                ("torque_scale", w.torque_scale),
            ] {
                if !(s.is_finite() && s != 0.0) {
                    return Err(bad(format!(
                        "wrench.{key} must be finite and non-zero, got {s}"
                    )));
                }
            }
        }
        if let Some(t) = &self.tactile {
            let ok = |v: f32| v.is_finite() && v > 0.0;
            if !(ok(t.gel_width_mm) && ok(t.gel_height_mm)) {
                return Err(bad(
                    "tactile.gel_width_mm and gel_height_mm must be positive".into(),
                ));
            }
        }
        Ok(())
    }

    /// The mapped topics, merged where one topic feeds several fields (one JointState for both
    /// grippers), or why a topic is mapped as two types.
    fn roles(&self) -> std::result::Result<Vec<TopicRole>, String> {
        let mut roles: Vec<TopicRole> = Vec::new();
        for r in self.topics() {
            match roles.iter_mut().find(|x| x.topic == r.topic) {
                Some(x) if x.msg_type == r.msg_type => x.fields.extend(r.fields),
                Some(x) => {
                    return Err(format!(
                        "topic {} is mapped both as {} and as {}",
                        r.topic, x.msg_type, r.msg_type
                    ));
                }
                None => roles.push(r),
            }
        }
        Ok(roles)
    }

    /// Every mapped topic with the message type it must carry and the field it feeds.
    fn topics(&self) -> Vec<TopicRole> {
        let mut roles = vec![
            TopicRole::new(&self.state.pose, POSE, Field::StatePose),
            TopicRole::new(&self.action.pose, POSE, Field::ActionPose),
            TopicRole::new(
                &self.point_cloud.topic,
                if self.point_cloud.depth.is_some() {
                    IMAGE
                } else {
                    CLOUD
                },
                Field::Cloud,
            ),
        ];
        for (map, field) in [
            (&self.state.gripper, Field::StateGripper),
            (&self.action.gripper, Field::ActionGripper),
        ] {
            if let Some(g) = map {
                let ty = if g.joint.is_some() { JOINTS } else { ARRAY };
                roles.push(TopicRole::new(&g.topic, ty, field));
            }
        }
        for (map, field) in [
            (&self.rgb_front, Field::RgbFront),
            (&self.rgb_wrist, Field::RgbWrist),
        ] {
            if let Some(m) = map {
                roles.push(TopicRole::new(&m.topic, IMAGE, field));
            }
        }
        if let Some(t) = &self.tactile {
            roles.push(TopicRole::new(&t.left_image, IMAGE, Field::TactileImage(0)));
            roles.push(TopicRole::new(&t.left_markers, ARRAY, Field::Markers(0)));
            roles.push(TopicRole::new(
                &t.right_image,
                IMAGE,
                Field::TactileImage(1),
            ));
            roles.push(TopicRole::new(&t.right_markers, ARRAY, Field::Markers(1)));
        }
        if let Some(w) = &self.wrench {
            roles.push(TopicRole::new(&w.topic, WRENCH, Field::Wrench));
        }
        roles
    }
}

const POSE: &str = "geometry_msgs/msg/PoseStamped";
const JOINTS: &str = "sensor_msgs/msg/JointState";
const ARRAY: &str = "std_msgs/msg/Float32MultiArray";
const CLOUD: &str = "sensor_msgs/msg/PointCloud2";
const IMAGE: &str = "sensor_msgs/msg/Image";
const COMPRESSED: &str = "sensor_msgs/msg/CompressedImage";
const WRENCH: &str = "geometry_msgs/msg/WrenchStamped";

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Field {
    StatePose,
    StateGripper,
    ActionPose,
    ActionGripper,
    Cloud,
    RgbFront,
    RgbWrist,
    TactileImage(usize),
    Markers(usize),
    Wrench,
}

/// One topic's role; a topic may feed several fields (e.g. one JointState for both grippers).
#[derive(Clone, Debug)]
struct TopicRole {
    topic: String,
    msg_type: &'static str,
    fields: Vec<Field>,
}

impl TopicRole {
    fn new(topic: &str, msg_type: &'static str, field: Field) -> Self {
        Self {
            topic: topic.to_string(),
            msg_type,
            fields: vec![field],
        }
    }
}

/// Options of [`import_rosbag2`].
#[derive(Clone, Debug)]
pub struct RosbagImportOptions {
    /// The bags: rosbag2 directories (their `.mcap` files in name order) or `.mcap` files.
    pub bags: Vec<PathBuf>,
    /// The mapping.
    pub mapping: RosbagMapping,
    /// The poco episode file to write.
    pub out: PathBuf,
    /// Replace `out` if it exists.
    pub overwrite: bool,
}

/// Per topic, over all bags.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TopicSync {
    /// The topic.
    pub topic: String,
    /// Its message type.
    pub msg_type: String,
    /// Messages inside episodes.
    pub messages: usize,
    /// Mean rate inside episodes, messages per second.
    pub rate_hz: f64,
    /// Longest interval between consecutive stamps inside an episode, seconds.
    pub max_gap_s: f64,
    /// Intervals longer than 1.5 times the median interval.
    pub gaps: usize,
    /// Ticks at which this topic had no message within the tolerance.
    pub out_of_tolerance_ticks: usize,
}

/// Per episode.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EpisodeSync {
    /// The bag it came from.
    pub bag: PathBuf,
    /// Ticks between the first and last instants every topic covers.
    pub ticks: usize,
    /// Ticks dropped because some topic had no message within the tolerance.
    pub dropped_ticks: usize,
    /// Steps written (`ticks − dropped_ticks`).
    pub steps: usize,
    /// Point clouds that had fewer points than `point_cloud.points` and were zero-padded.
    pub padded_clouds: usize,
}

/// The sync report `poco import rosbag2` prints.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SyncReport {
    /// The file written.
    pub out: PathBuf,
    /// File size, bytes.
    pub bytes: u64,
    /// The alignment used.
    pub align: AlignMode,
    /// Its tolerance, seconds.
    pub tolerance_s: f64,
    /// Per topic.
    pub topics: Vec<TopicSync>,
    /// Per episode, in output order.
    pub episodes: Vec<EpisodeSync>,
}

impl std::fmt::Display for SyncReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let steps: usize = self.episodes.iter().map(|e| e.steps).sum();
        writeln!(
            f,
            "{}: {} episodes, {} steps; {:.2} MB; alignment {:?} within {} s",
            self.out.display(),
            self.episodes.len(),
            steps,
            self.bytes as f64 / 1e6,
            self.align,
            self.tolerance_s
        )?;
        let w = self
            .topics
            .iter()
            .map(|t| t.topic.len())
            .max()
            .unwrap_or(5)
            .max(5);
        writeln!(
            f,
            "{:w$}  {:>8}  {:>8}  {:>9}  {:>5}  {:>16}  type",
            "topic", "messages", "rate Hz", "max gap s", "gaps", "out-of-tolerance"
        )?;
        for t in &self.topics {
            writeln!(
                f,
                "{:w$}  {:>8}  {:>8.2}  {:>9.3}  {:>5}  {:>16}  {}",
                t.topic,
                t.messages,
                t.rate_hz,
                t.max_gap_s,
                t.gaps,
                t.out_of_tolerance_ticks,
                t.msg_type
            )?;
        }
        writeln!(f, "episode  ticks  dropped  steps  padded clouds  bag")?;
        for (i, e) in self.episodes.iter().enumerate() {
            writeln!(
                f,
                "{:>7}  {:>5}  {:>7}  {:>5}  {:>13}  {}",
                i,
                e.ticks,
                e.dropped_ticks,
                e.steps,
                e.padded_clouds,
                e.bag.display()
            )?;
        }
        Ok(())
    }
}

/// The `.mcap` files of a bag argument.
fn bag_files(bag: &Path) -> Result<Vec<PathBuf>> {
    if bag.is_dir() {
        let mut files: Vec<PathBuf> = std::fs::read_dir(bag)
            .map_err(|e| input(bag, "bag", format!("cannot list the directory: {e}")))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
            .collect();
        files.sort();
        if files.is_empty() {
            let hint = if bag.join("metadata.yaml").exists() {
                " (an sqlite3 bag? only MCAP storage is read: `ros2 bag convert` it)"
            } else {
                ""
            };
            return Err(input(bag, "bag", format!("has no .mcap file{hint}")));
        }
        Ok(files)
    } else if bag.is_file() {
        Ok(vec![bag.to_path_buf()])
    } else {
        Err(input(bag, "bag", "does not exist"))
    }
}

/// A message as the streaming reader hands it over.
struct RawMessage<'a> {
    topic: &'a str,
    schema: &'a str,
    encoding: &'a str,
    log_time: u64,
    data: &'a [u8],
}

/// Streams every message of an MCAP file, one chunk in memory at a time, CRCs checked.
fn for_each_message(path: &Path, mut f: impl FnMut(RawMessage<'_>) -> Result<()>) -> Result<()> {
    let err = |m: String| input(path, "mcap", m);
    let mut file = File::open(path).map_err(|e| err(format!("cannot open: {e}")))?;
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_validate_data_section_crc(true)
            .with_validate_summary_section_crc(true),
    );
    let mut schemas: HashMap<u16, String> = HashMap::new();
    let mut channels: HashMap<u16, (String, String, String)> = HashMap::new();
    while let Some(event) = reader.next_event() {
        let event = event.map_err(|e| err(format!("corrupt MCAP: {e}")))?;
        match event {
            LinearReadEvent::ReadRequest(n) => {
                let buf = reader.insert(n);
                let read = loop {
                    match file.read(buf) {
                        Ok(k) => break k,
                        Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                        Err(e) => return Err(err(format!("cannot read: {e}"))),
                    }
                };
                reader.notify_read(read);
            }
            LinearReadEvent::Record { opcode, data } => {
                let record = mcap::parse_record(opcode, data)
                    .map_err(|e| err(format!("undecodable record (opcode {opcode:#04x}): {e}")))?;
                match record {
                    Record::Schema { header, .. } => {
                        schemas.insert(header.id, header.name);
                    }
                    Record::Channel(c) => {
                        let schema = schemas.get(&c.schema_id).cloned().unwrap_or_default();
                        channels.insert(c.id, (c.topic, schema, c.message_encoding));
                    }
                    Record::Message { header, data } => {
                        let Some((topic, schema, encoding)) = channels.get(&header.channel_id)
                        else {
                            return Err(err(format!(
                                "message on undeclared channel id {}",
                                header.channel_id
                            )));
                        };
                        f(RawMessage {
                            topic,
                            schema,
                            encoding,
                            log_time: header.log_time,
                            data: &data,
                        })?;
                    }
                    _ => {}
                }
            }
        }
    }
    Ok(())
}

/// First pass, one bag: per mapped topic `(stamp, sequence)` of every message; marker times.
struct Stamps {
    per_topic: Vec<Vec<(i64, usize)>>,
    markers: Vec<i64>,
}

fn scan(
    bag: &Path,
    files: &[PathBuf],
    roles: &[TopicRole],
    marker: Option<&str>,
) -> Result<Stamps> {
    let index: HashMap<&str, usize> = roles
        .iter()
        .enumerate()
        .map(|(i, r)| (r.topic.as_str(), i))
        .collect();
    let mut per_topic = vec![Vec::new(); roles.len()];
    let mut markers = Vec::new();
    let mut counters = vec![0usize; roles.len()];
    for file in files {
        for_each_message(file, |m| {
            if Some(m.topic) == marker {
                markers.push(m.log_time as i64);
            }
            let Some(&i) = index.get(m.topic) else {
                return Ok(());
            };
            let role = &roles[i];
            // An image topic may carry raw or compressed images, a marker topic a
            // Float32MultiArray or a PointCloud2.
            let compressed_ok = role.msg_type == IMAGE && m.schema == COMPRESSED;
            let marker_cloud_ok =
                m.schema == CLOUD && role.fields.iter().all(|f| matches!(f, Field::Markers(_)));
            if m.schema != role.msg_type && !compressed_ok && !marker_cloud_ok {
                return Err(input(
                    bag,
                    m.topic,
                    format!(
                        "carries {} but the mapping reads it as {}",
                        m.schema, role.msg_type
                    ),
                ));
            }
            if m.encoding != "cdr" {
                return Err(input(
                    bag,
                    m.topic,
                    format!("message encoding is `{}`, not `cdr`", m.encoding),
                ));
            }
            // Float32MultiArray has no header: its log time stands for the stamp.
            let stamp = if m.schema == ARRAY {
                m.log_time as i64
            } else {
                cdr::header_stamp(m.data)
                    .map_err(|e| input(bag, m.topic, format!("message {}: {e}", counters[i])))?
            };
            per_topic[i].push((stamp, counters[i]));
            counters[i] += 1;
            Ok(())
        })?;
    }
    for v in &mut per_topic {
        v.sort_unstable();
    }
    markers.sort_unstable();
    Ok(Stamps { per_topic, markers })
}

/// One planned episode: per tick kept, per topic, the message sequence number it takes.
struct Plan {
    /// `picks[step][topic]`.
    picks: Vec<Vec<usize>>,
    times_s: Vec<f64>,
}

/// Episode spans `[start, end]` (ns) of one bag.
fn spans(bag: &Path, m: &RosbagMapping, stamps: &Stamps) -> Result<Vec<(i64, i64)>> {
    let all: Vec<i64> = stamps.per_topic.iter().flatten().map(|s| s.0).collect();
    let (Some(&lo), Some(&hi)) = (all.iter().min(), all.iter().max()) else {
        return Err(input(bag, "bag", "has no message on any mapped topic"));
    };
    Ok(match m.split.mode {
        SplitMode::Bag => vec![(lo, hi)],
        SplitMode::Gap => {
            let gap = (m.split.gap_s.unwrap_or(1.0) * 1e9) as i64;
            let reference = &stamps.per_topic[0];
            let mut out = Vec::new();
            let mut start = reference.first().map_or(lo, |s| s.0);
            for w in reference.windows(2) {
                if w[1].0 - w[0].0 > gap {
                    out.push((start, w[0].0));
                    start = w[1].0;
                }
            }
            out.push((start, reference.last().map_or(hi, |s| s.0)));
            out
        }
        SplitMode::Topic => {
            let topic = m.split.topic.as_deref().unwrap_or_default();
            if stamps.markers.is_empty() {
                return Err(input(
                    bag,
                    topic,
                    "split.topic has no messages: no episode starts",
                ));
            }
            let mut out = Vec::new();
            for (k, &start) in stamps.markers.iter().enumerate() {
                let end = stamps.markers.get(k + 1).map_or(hi, |&next| next - 1);
                out.push((start, end));
            }
            out
        }
    })
}

/// Messages of a sorted stamp list inside `[a, b]`.
fn within(stamps: &[(i64, usize)], a: i64, b: i64) -> &[(i64, usize)] {
    let lo = stamps.partition_point(|s| s.0 < a);
    let hi = stamps.partition_point(|s| s.0 <= b);
    &stamps[lo..hi]
}

/// The message a tick takes on one topic, and its distance to the tick (ns).
fn pick(stamps: &[(i64, usize)], tick: i64, mode: AlignMode) -> Option<(usize, i64)> {
    let after = stamps.partition_point(|s| s.0 <= tick);
    let before = after.checked_sub(1).map(|i| stamps[i]);
    match mode {
        AlignMode::LatestBefore => before.map(|s| (s.1, tick - s.0)),
        AlignMode::Nearest => {
            let next = stamps.get(after).copied();
            match (before, next) {
                (Some(b), Some(n)) if n.0 - tick < tick - b.0 => Some((n.1, n.0 - tick)),
                (Some(b), _) => Some((b.1, tick - b.0)),
                (None, Some(n)) => Some((n.1, n.0 - tick)),
                (None, None) => None,
            }
        }
    }
}

/// Gap statistics of one topic inside one episode: (messages, span ns, max gap ns, gaps).
fn gap_stats(stamps: &[(i64, usize)]) -> (usize, i64, i64, usize) {
    let intervals: Vec<i64> = stamps.windows(2).map(|w| w[1].0 - w[0].0).collect();
    let span = match (stamps.first(), stamps.last()) {
        (Some(a), Some(b)) => b.0 - a.0,
        _ => 0,
    };
    let max = intervals.iter().copied().max().unwrap_or(0);
    let mut sorted = intervals.clone();
    sorted.sort_unstable();
    let median = sorted.get(sorted.len() / 2).copied().unwrap_or(0);
    let gaps = intervals
        .iter()
        .filter(|&&d| median > 0 && 2 * d > 3 * median)
        .count();
    (stamps.len(), span, max, gaps)
}

/// The decoded content a step takes from one message.
#[derive(Clone, Debug)]
enum Value {
    Pose([f32; 3], [f32; 6]),
    Scalar(f32),
    Cloud(PointCloud, bool),
    Rgb(RgbImage),
    Tactile(TactileImage),
    /// The markers, and whether the message carried their reference positions.
    Markers(MarkerField, bool),
    /// Force and torque, scaled and rotated: into the base frame's axes for `axes = "bag"`,
    /// into the hand's for `axes = "end_effector"` (the hand's orientation at the tick is
    /// applied when the step is built).
    Wrench(Wrench),
}

#[allow(clippy::too_many_arguments)]
fn decode(
    bag: &Path,
    role: &TopicRole,
    field: Field,
    m: &RosbagMapping,
    frame: &Isometry3<f64>,
    schema: &str,
    data: &[u8],
    seq: usize,
) -> Result<Value> {
    let err = |message: String| {
        input(
            bag,
            role.topic.as_str(),
            format!("message {seq}: {message}"),
        )
    };
    Ok(match field {
        Field::StatePose | Field::ActionPose => {
            let p = cdr::pose_stamped(data).map_err(err)?;
            if p.position
                .iter()
                .chain(&p.orientation)
                .any(|v| !v.is_finite())
            {
                return Err(err("pose has a non-finite value".into()));
            }
            let q = unit_quaternion(p.orientation).map_err(err)?;
            Value::Pose(
                transform_point(frame, p.position),
                transform_rotation(frame, &q),
            )
        }
        Field::StateGripper | Field::ActionGripper => {
            let g = if field == Field::StateGripper {
                m.state.gripper.as_ref()
            } else {
                m.action.gripper.as_ref()
            }
            .expect("a gripper topic has a gripper map");
            let raw = if let Some(joint) = &g.joint {
                let js = cdr::joint_state(data).map_err(err)?;
                let k = js.name.iter().position(|n| n == joint).ok_or_else(|| {
                    err(format!(
                        "no joint `{joint}` (joints: {})",
                        js.name.join(", ")
                    ))
                })?;
                *js.position.get(k).ok_or_else(|| {
                    err(format!(
                        "joint `{joint}` has no position ({} positions)",
                        js.position.len()
                    ))
                })?
            } else {
                let k = g.index.unwrap_or(0);
                let a = cdr::float32_multi_array(data).map_err(err)?;
                f64::from(
                    *a.data
                        .get(k)
                        .ok_or_else(|| err(format!("no element {k} ({} values)", a.data.len())))?,
                )
            };
            let v = g.scale * raw + g.offset;
            if !v.is_finite() {
                return Err(err(format!("gripper value {raw} is not finite")));
            }
            Value::Scalar(v as f32)
        }
        Field::Cloud if m.point_cloud.depth.is_some() => {
            let cloud = depth_cloud(m, frame, data).map_err(err)?;
            sample_cloud(m, cloud).map_err(err)?
        }
        Field::Cloud => {
            let frame = &cloud_frame(m, frame);
            let pc = cdr::point_cloud2(data).map_err(err)?;
            let n = pc.point_count().map_err(err)?;
            let offsets = ["x", "y", "z"].map(|a| pc.float_field(a).map_err(err));
            let mut xyz = [0usize; 3];
            for (k, o) in offsets.into_iter().enumerate() {
                xyz[k] = o?.ok_or_else(|| err(format!("has no `{}` field", ["x", "y", "z"][k])))?;
            }
            let rgb =
                if m.point_cloud.colors {
                    Some(pc.float_field("rgb").map_err(err)?.ok_or_else(|| {
                        err("has no `rgb` field (point_cloud.colors = true)".into())
                    })?)
                } else {
                    None
                };
            let s = m.point_cloud.scale;
            let mut points = Vec::with_capacity(n.min(m.point_cloud.points * 4));
            let mut colors = rgb.map(|_| Vec::new());
            for i in 0..n {
                let p = xyz.map(|o| pc.float_at(i, o));
                if p.iter().any(|v| !v.is_finite()) {
                    continue; // not dense: invalid returns
                }
                points.push(transform_point(frame, p.map(|v| f64::from(v) * s)));
                if let (Some(o), Some(c)) = (rgb, &mut colors) {
                    let bits = pc.float_at(i, o).to_bits();
                    c.push(
                        [(bits >> 16) & 0xFF, (bits >> 8) & 0xFF, bits & 0xFF]
                            .map(|b| b as f32 / 255.0),
                    );
                }
            }
            sample_cloud(m, PointCloud { points, colors }).map_err(err)?
        }
        Field::RgbFront | Field::RgbWrist => Value::Rgb(any_image(schema, data).map_err(err)?),
        Field::TactileImage(_) => {
            let rgb = any_image(schema, data).map_err(err)?;
            let plane = rgb.width * rgb.height;
            let mut values = vec![0.0f32; 3 * plane];
            for (i, px) in rgb.data.chunks_exact(3).enumerate() {
                for c in 0..3 {
                    values[c * plane + i] = f32::from(px[c]) / 255.0;
                }
            }
            Value::Tactile(TactileImage {
                width: rgb.width,
                height: rgb.height,
                data: values,
            })
        }
        Field::Markers(_) if schema == CLOUD => {
            let pc = cdr::point_cloud2(data).map_err(err)?;
            let n = pc.point_count().map_err(err)?;
            let (rows, cols) = (pc.height as usize, pc.width as usize);
            let field = |name: &str| pc.float_field(name).map_err(|e| err(e.clone()));
            let (Some(x), Some(y)) = (field("x")?, field("y")?) else {
                return Err(err(
                    "marker cloud needs float32 `x` and `y` (current u, v in mm)".into(),
                ));
            };
            let reference = match (field("x0")?, field("y0")?) {
                (Some(x0), Some(y0)) => Some((x0, y0)),
                _ => None,
            };
            let current: Vec<[f32; 2]> = (0..n)
                .map(|i| [pc.float_at(i, x), pc.float_at(i, y)])
                .collect();
            let has_reference = reference.is_some();
            let reference = match reference {
                Some((x0, y0)) => (0..n)
                    .map(|i| [pc.float_at(i, x0), pc.float_at(i, y0)])
                    .collect(),
                None => current.clone(),
            };
            Value::Markers(
                MarkerField {
                    rows,
                    cols,
                    reference,
                    current,
                },
                has_reference,
            )
        }
        Field::Wrench => {
            let w = m.wrench.as_ref().expect("a wrench topic has a wrench map");
            let msg = cdr::wrench_stamped(data).map_err(err)?;
            if msg.force.iter().chain(&msg.torque).any(|v| !v.is_finite()) {
                return Err(err(format!(
                    "wrench has a non-finite value (force {:?}, torque {:?})",
                    msg.force, msg.torque
                )));
            }
            let mount = unit_quaternion(w.rotation_xyzw).map_err(err)?;
            let rotation = match w.axes {
                WrenchAxes::Bag => frame.rotation * mount,
                WrenchAxes::EndEffector => mount,
            };
            let force = rotate(&rotation, msg.force, w.force_scale);
            let torque = rotate(&rotation, msg.torque, w.torque_scale);
            if force.iter().chain(&torque).any(|v| !v.is_finite()) {
                return Err(err(format!(
                    "wrench (force {:?}, torque {:?}) is beyond float32 range once scaled",
                    msg.force, msg.torque
                )));
            }
            Value::Wrench(Wrench { force, torque })
        }
        Field::Markers(_) => {
            let a = cdr::float32_multi_array(data).map_err(err)?;
            let [(_, rows, _), (_, cols, _), (_, four, _)] = a.dims.as_slice() else {
                return Err(err(format!(
                    "markers need 3 dimensions [rows, cols, 4], got {}",
                    a.dims.len()
                )));
            };
            let (rows, cols) = (*rows as usize, *cols as usize);
            let start = a.data_offset as usize;
            let end = rows
                .checked_mul(cols)
                .and_then(|n| n.checked_mul(4))
                .and_then(|n| n.checked_add(start));
            if *four != 4 || end.is_none_or(|end| a.data.len() < end) {
                return Err(err(format!(
                    "markers need [rows, cols, 4] values (reference u, v, current u, v), got \
                     dims {:?} and {} values",
                    a.dims.iter().map(|d| d.1).collect::<Vec<_>>(),
                    a.data.len()
                )));
            }
            let v = &a.data[start..start + rows * cols * 4];
            Value::Markers(
                MarkerField {
                    rows,
                    cols,
                    reference: v.chunks_exact(4).map(|c| [c[0], c[1]]).collect(),
                    current: v.chunks_exact(4).map(|c| [c[2], c[3]]).collect(),
                },
                true,
            )
        }
    })
}

/// `R · (scale · v)`, narrowed to f32 (computed in f64).
fn rotate(r: &nalgebra::UnitQuaternion<f64>, v: [f64; 3], scale: f64) -> [f32; 3] {
    let v = r * nalgebra::Vector3::new(v[0], v[1], v[2]) * scale;
    [v.x as f32, v.y as f32, v.z as f32]
}

/// The points' frame: `point_cloud.frame`, else the mapping's `[frame]`.
fn cloud_frame(m: &RosbagMapping, frame: &Isometry3<f64>) -> Isometry3<f64> {
    match &m.point_cloud.frame {
        // Checked when the mapping was read.
        Some(f) => f.isometry(Path::new("mapping")).unwrap_or(*frame),
        None => *frame,
    }
}

/// Crops (when asked) and samples a base-frame cloud to `point_cloud.points`: more points →
/// farthest point sampling, fewer → zero padding (reported), exactly as many → kept in order.
fn sample_cloud(m: &RosbagMapping, cloud: PointCloud) -> Result<Value, String> {
    let cloud = match &m.point_cloud.crop {
        Some(c) => {
            let bounds = poco_types::Aabb::new(c.min, c.max).map_err(|e| e.to_string())?;
            poco_types::crop(&cloud, &bounds).map_err(|e| e.to_string())?
        }
        None => cloud,
    };
    let want = m.point_cloud.points;
    Ok(if cloud.points.len() == want {
        Value::Cloud(cloud, false)
    } else if cloud.points.len() > want {
        let s = farthest_point_sample(&cloud, want, FpsStart::First).map_err(|e| e.to_string())?;
        Value::Cloud(s.cloud, false)
    } else {
        let s = pad_with_zeros(&cloud, want).map_err(|e| e.to_string())?;
        let padded = s.padded > 0;
        Value::Cloud(s.cloud, padded)
    })
}

/// A `16UC1` or `32FC1` depth image back-projected through `point_cloud.depth` (z-depth) into
/// the base frame; zero, negative and non-finite depths are no points.
fn depth_cloud(
    m: &RosbagMapping,
    frame: &Isometry3<f64>,
    data: &[u8],
) -> Result<PointCloud, String> {
    let d = m.point_cloud.depth.as_ref().ok_or("no depth camera")?;
    let img = cdr::image(data)?;
    let (w, h) = (img.width as usize, img.height as usize);
    let (bytes, default_scale) = match img.encoding.as_str() {
        "16UC1" | "mono16" => (2, 0.001),
        "32FC1" => (4, 1.0),
        other => {
            return Err(format!(
                "point_cloud.depth reads 16UC1 or 32FC1 depth images, got `{other}`"
            ));
        }
    };
    let step = img.step as usize;
    if w == 0 || h == 0 || step < w * bytes || img.data.len() < step.saturating_mul(h) {
        return Err(format!(
            "{w}x{h} {} image with step {} does not fit its {} bytes",
            img.encoding,
            img.step,
            img.data.len()
        ));
    }
    let unit = d.scale.unwrap_or(default_scale) * m.point_cloud.scale;
    let mut depth = Vec::with_capacity(w * h);
    for r in 0..h {
        for c in 0..w {
            let at = r * step + c * bytes;
            let b = &img.data[at..at + bytes];
            let v = if bytes == 2 {
                let raw = [b[0], b[1]];
                f64::from(if img.is_bigendian {
                    u16::from_be_bytes(raw)
                } else {
                    u16::from_le_bytes(raw)
                })
            } else {
                let raw = [b[0], b[1], b[2], b[3]];
                f64::from(if img.is_bigendian {
                    f32::from_be_bytes(raw)
                } else {
                    f32::from_le_bytes(raw)
                })
            };
            depth.push((v * unit) as f32);
        }
    }
    let camera = poco_types::PinholeCamera {
        intrinsics: poco_types::PinholeIntrinsics {
            fx: d.fx,
            fy: d.fy,
            cx: d.cx,
            cy: d.cy,
        },
        camera_to_base: cloud_frame(m, frame),
    };
    camera
        .backproject(&poco_types::DepthImage {
            width: w,
            height: h,
            depth,
            kind: poco_types::DepthKind::ZDepth,
        })
        .map_err(|e| e.to_string())
}

/// A raw (`sensor_msgs/msg/Image`) or compressed (`sensor_msgs/msg/CompressedImage`, jpeg or
/// png) image as RGB bytes.
fn any_image(schema: &str, data: &[u8]) -> Result<RgbImage, String> {
    if schema != COMPRESSED {
        return rgb_of(&cdr::image(data)?);
    }
    let c = cdr::compressed_image(data)?;
    // `format` is "jpeg", "png", or image_transport's "bgr8; jpeg compressed bgr8": the
    // compressed stream itself says its colour order, so only the codec matters.
    let lower = c.format.to_ascii_lowercase();
    let codec = if lower.contains("jpeg") || lower.contains("jpg") {
        image::ImageFormat::Jpeg
    } else if lower.contains("png") {
        image::ImageFormat::Png
    } else {
        return Err(format!(
            "compressed image format `{}` is not read (jpeg, png)",
            c.format
        ));
    };
    let decoded = image::load_from_memory_with_format(c.data, codec)
        .map_err(|e| format!("cannot decode the {} image: {e}", c.format))?
        .to_rgb8();
    let (w, h) = decoded.dimensions();
    if w == 0 || h == 0 {
        return Err("image is empty".into());
    }
    Ok(RgbImage {
        width: w as usize,
        height: h as usize,
        data: decoded.into_raw(),
    })
}

/// An `rgb8`, `bgr8` or `mono8` image as RGB bytes.
fn rgb_of(img: &cdr::Image<'_>) -> Result<RgbImage, String> {
    let (w, h) = (img.width as usize, img.height as usize);
    let channels = match img.encoding.as_str() {
        "rgb8" | "bgr8" => 3,
        "mono8" => 1,
        "16UC1" | "32FC1" | "mono16" => {
            return Err(format!(
                "`{}` is a depth or 16-bit image, not a colour image: map an rgb8, bgr8 or \
                 mono8 topic",
                img.encoding
            ));
        }
        other => {
            return Err(format!(
                "image encoding `{other}` is not read (rgb8, bgr8, mono8)"
            ));
        }
    };
    if w == 0 || h == 0 {
        return Err("image is empty".into());
    }
    let step = img.step as usize;
    if step < w * channels || img.data.len() < step * h {
        return Err(format!(
            "{}x{} {} image needs {} bytes with step {}, has {}",
            w,
            h,
            img.encoding,
            step * h,
            img.step,
            img.data.len()
        ));
    }
    let mut data = Vec::with_capacity(w * h * 3);
    for r in 0..h {
        let row = &img.data[r * step..r * step + w * channels];
        match img.encoding.as_str() {
            "rgb8" => data.extend_from_slice(row),
            "bgr8" => data.extend(row.chunks_exact(3).flat_map(|p| [p[2], p[1], p[0]])),
            _ => data.extend(row.iter().flat_map(|&g| [g, g, g])),
        }
    }
    Ok(RgbImage {
        width: w,
        height: h,
        data,
    })
}

/// A step being assembled: one slot per field.
#[derive(Clone, Default)]
struct Slots {
    values: Vec<Option<Value>>,
}

/// Imports ROS 2 bags into a poco episode file and returns the sync report.
///
/// Fails — writing nothing — when a bag is missing or corrupt, a mapped topic carries another
/// type or a non-CDR encoding, an episode has no message on a mapped topic (the error names it),
/// a message does not decode or does not fit (image encodings, point fields, marker layout,
/// sizes that change within the file), or no tick survives the alignment.
pub fn import_rosbag2(options: &RosbagImportOptions) -> Result<SyncReport> {
    let m = &options.mapping;
    check_output(&options.out, options.overwrite)?;
    if options.bags.is_empty() {
        return Err(input(&options.out, "bags", "no input bag given"));
    }
    let frame = m.frame.isometry(Path::new("mapping"))?;
    let roles = m.roles().map_err(|message| ImportError::Mapping {
        file: PathBuf::from("mapping"),
        message,
    })?;
    let dt_ns = (1e9 / m.episode.control_rate_hz).round() as i64;
    let tol_ns = (m.align.tolerance_s * 1e9).round() as i64;
    let field_count = 10 + 2; // Field variants, TactileImage/Markers ×2
    let slot_of = |f: Field| match f {
        Field::StatePose => 0,
        Field::StateGripper => 1,
        Field::ActionPose => 2,
        Field::ActionGripper => 3,
        Field::Cloud => 4,
        Field::RgbFront => 5,
        Field::RgbWrist => 6,
        Field::TactileImage(k) => 7 + k,
        Field::Markers(k) => 9 + k,
        Field::Wrench => 11,
    };

    let mut topic_sync: Vec<TopicSync> = roles
        .iter()
        .map(|r| TopicSync {
            topic: r.topic.clone(),
            msg_type: r.msg_type.to_string(),
            messages: 0,
            rate_hz: 0.0,
            max_gap_s: 0.0,
            gaps: 0,
            out_of_tolerance_ticks: 0,
        })
        .collect();
    let mut spans_ns = vec![0i64; roles.len()];
    let mut intervals = vec![0usize; roles.len()];
    let mut episode_sync = Vec::new();
    let mut plans_per_bag: Vec<(Vec<PathBuf>, Vec<Plan>)> = Vec::new();

    // Pass 1: plan every episode of every bag.
    for bag in &options.bags {
        let files = bag_files(bag)?;
        let stamps = scan(
            bag,
            &files,
            &roles,
            m.split
                .topic
                .as_deref()
                .filter(|_| m.split.mode == SplitMode::Topic),
        )?;
        let mut plans = Vec::new();
        for (e, (a, z)) in spans(bag, m, &stamps)?.into_iter().enumerate() {
            // Gap episodes are delimited by the state pose's stamps: other topics' messages
            // within the tolerance outside still belong to them. Marker episodes end where the
            // next marker is, exactly.
            let slack = if m.split.mode == SplitMode::Gap {
                tol_ns
            } else {
                0
            };
            let inside: Vec<&[(i64, usize)]> = stamps
                .per_topic
                .iter()
                .map(|s| within(s, a - slack, z + slack))
                .collect();
            for (i, s) in inside.iter().enumerate() {
                if s.is_empty() {
                    return Err(input(
                        bag,
                        roles[i].topic.as_str(),
                        format!(
                            "episode {e} of this bag has no message on this topic, which the \
                             mapping requires ({})",
                            roles[i].msg_type
                        ),
                    ));
                }
            }
            // Ticks run on the state pose's clock (the control loop's): from its first stamp
            // at which every topic can serve a tick (nearest: a message within the tolerance
            // ahead; latest-before: a message at or before it) until every topic's last message
            // is more than the tolerance behind, and not past the state pose's last stamp.
            let first_all = inside.iter().map(|s| s[0].0).max().unwrap_or(a);
            let earliest = match m.align.mode {
                AlignMode::Nearest => first_all - tol_ns,
                AlignMode::LatestBefore => first_all,
            };
            let reference = inside[0];
            let t1 = (inside.iter().map(|s| s[s.len() - 1].0).min().unwrap_or(z) + tol_ns)
                .min(reference[reference.len() - 1].0);
            let t0 = reference[reference
                .partition_point(|s| s.0 < earliest)
                .min(reference.len() - 1)]
            .0;
            if t1 < t0 || t0 < earliest {
                return Err(input(
                    bag,
                    "bag",
                    format!("episode {e}: the mapped topics never overlap in time"),
                ));
            }
            let ticks = ((t1 - t0) / dt_ns + 1) as usize;
            let mut picks = Vec::new();
            let mut times_s = Vec::new();
            let mut dropped = 0;
            for k in 0..ticks {
                let tick = t0 + k as i64 * dt_ns;
                let mut row = Vec::with_capacity(roles.len());
                let mut ok = true;
                for (i, s) in inside.iter().enumerate() {
                    match pick(s, tick, m.align.mode) {
                        Some((seq, d)) if d <= tol_ns => row.push(seq),
                        _ => {
                            topic_sync[i].out_of_tolerance_ticks += 1;
                            ok = false;
                        }
                    }
                }
                if ok {
                    picks.push(row);
                    times_s.push((k as i64 * dt_ns) as f64 / 1e9);
                } else {
                    dropped += 1;
                }
            }
            if picks.is_empty() {
                return Err(input(
                    bag,
                    "bag",
                    format!(
                        "episode {e}: all {ticks} ticks dropped: no tick has a message within \
                         {} s on every topic (see align.tolerance_s)",
                        m.align.tolerance_s
                    ),
                ));
            }
            // Steps are at the kept ticks' times, from 0 at the first kept tick.
            let first = times_s[0];
            for t in &mut times_s {
                *t -= first;
            }
            for (i, s) in inside.iter().enumerate() {
                let (n, span, max, gaps) = gap_stats(s);
                topic_sync[i].messages += n;
                intervals[i] += n.saturating_sub(1);
                spans_ns[i] += span;
                topic_sync[i].max_gap_s = topic_sync[i].max_gap_s.max(max as f64 / 1e9);
                topic_sync[i].gaps += gaps;
            }
            episode_sync.push(EpisodeSync {
                bag: bag.clone(),
                ticks,
                dropped_ticks: dropped,
                steps: picks.len(),
                padded_clouds: 0,
            });
            plans.push(Plan { picks, times_s });
        }
        plans_per_bag.push((files, plans));
    }
    for ((t, span), n) in topic_sync.iter_mut().zip(&spans_ns).zip(&intervals) {
        t.rate_hz = if *span > 0 {
            *n as f64 / (*span as f64 / 1e9)
        } else {
            0.0
        };
    }

    // Pass 2: decode what the plans take, write episodes in order as they complete.
    let mut writer = EpisodeWriter::create(&options.out)?;
    let mut sensors: Option<SensorSettings> = None;
    let placeholder = m.tactile.is_none().then(|| m.placeholder_tactile.frame());
    let mut episode_index = 0usize;
    for (bag, (files, plans)) in options.bags.iter().zip(&plans_per_bag) {
        // (topic, seq) → every (episode-in-bag, step) that takes it.
        let mut wanted: HashMap<(usize, usize), Vec<(usize, usize)>> = HashMap::new();
        for (e, plan) in plans.iter().enumerate() {
            for (s, row) in plan.picks.iter().enumerate() {
                for (topic, &seq) in row.iter().enumerate() {
                    wanted.entry((topic, seq)).or_default().push((e, s));
                }
            }
        }
        let mut remaining: Vec<usize> = plans.iter().map(|p| p.picks.len() * roles.len()).collect();
        let mut slots: BTreeMap<usize, Vec<Slots>> = BTreeMap::new();
        let mut done: BTreeMap<usize, Vec<Slots>> = BTreeMap::new();
        let mut next_to_write = 0usize;
        let index: HashMap<&str, usize> = roles
            .iter()
            .enumerate()
            .map(|(i, r)| (r.topic.as_str(), i))
            .collect();
        let mut counters = vec![0usize; roles.len()];
        for file in files {
            for_each_message(file, |msg| {
                let Some(&t) = index.get(msg.topic) else {
                    return Ok(());
                };
                let seq = counters[t];
                counters[t] += 1;
                let Some(targets) = wanted.remove(&(t, seq)) else {
                    return Ok(());
                };
                let role = &roles[t];
                let values: Vec<(Field, Value)> = role
                    .fields
                    .iter()
                    .map(|&f| {
                        decode(bag, role, f, m, &frame, msg.schema, msg.data, seq).map(|v| (f, v))
                    })
                    .collect::<Result<_>>()?;
                for (e, s) in targets {
                    let steps = slots.entry(e).or_insert_with(|| {
                        vec![
                            Slots {
                                values: vec![None; field_count],
                            };
                            plans[e].picks.len()
                        ]
                    });
                    for (f, v) in &values {
                        steps[s].values[slot_of(*f)] = Some(v.clone());
                    }
                    remaining[e] -= 1;
                    if remaining[e] == 0
                        && let Some(full) = slots.remove(&e)
                    {
                        done.insert(e, full);
                    }
                }
                // Write completed episodes in order.
                while let Some(full) = done.remove(&next_to_write) {
                    let plan = &plans[next_to_write];
                    let sync = &mut episode_sync[episode_index];
                    let episode = build_episode(
                        bag,
                        m,
                        plan,
                        full,
                        &slot_of,
                        placeholder.as_ref(),
                        &mut sensors,
                        episode_index,
                        &mut sync.padded_clouds,
                    )?;
                    writer.write_episode(&episode)?;
                    next_to_write += 1;
                    episode_index += 1;
                }
                Ok(())
            })?;
        }
        if next_to_write != plans.len() {
            return Err(input(
                bag,
                "bag",
                "changed between the two passes (a planned message was not found)",
            ));
        }
    }
    let report = writer.finish()?;
    Ok(SyncReport {
        out: report.path,
        bytes: report.bytes,
        align: m.align.mode,
        tolerance_s: m.align.tolerance_s,
        topics: topic_sync,
        episodes: episode_sync,
    })
}

#[allow(clippy::too_many_arguments)]
fn build_episode(
    bag: &Path,
    m: &RosbagMapping,
    plan: &Plan,
    steps: Vec<Slots>,
    slot_of: &dyn Fn(Field) -> usize,
    placeholder: Option<&TactileFrame>,
    sensors: &mut Option<SensorSettings>,
    episode_index: usize,
    padded_clouds: &mut usize,
) -> Result<Episode> {
    let mut out = Vec::with_capacity(steps.len());
    let mut first_markers: [Option<Vec<[f32; 2]>>; 2] = [None, None];
    for (i, slots) in steps.into_iter().enumerate() {
        let take = |f: Field| slots.values[slot_of(f)].clone();
        let (sp, sr) = match take(Field::StatePose) {
            Some(Value::Pose(p, r)) => (p, r),
            _ => unreachable!("every step has its state pose"),
        };
        let (ap, ar) = match take(Field::ActionPose) {
            Some(Value::Pose(p, r)) => (p, r),
            _ => unreachable!("every step has its action pose"),
        };
        let scalar = |v: Option<Value>| match v {
            Some(Value::Scalar(s)) => s,
            _ => 0.0,
        };
        let sg = scalar(take(Field::StateGripper));
        let ag = scalar(take(Field::ActionGripper));
        let cloud = match take(Field::Cloud) {
            Some(Value::Cloud(c, padded)) => {
                *padded_clouds += usize::from(padded);
                c
            }
            _ => unreachable!("every step has its cloud"),
        };
        let rgb = |v: Option<Value>| match v {
            Some(Value::Rgb(img)) => Some(img),
            _ => None,
        };
        let rgb_front = rgb(take(Field::RgbFront));
        let rgb_wrist = rgb(take(Field::RgbWrist));
        let wrench = match (take(Field::Wrench), &m.wrench) {
            (Some(Value::Wrench(w)), Some(map)) => Some(match map.axes {
                WrenchAxes::Bag => w,
                WrenchAxes::EndEffector => {
                    // The state orientation as stored (6-D, f32): a rotation the state pose
                    // decoded from a unit quaternion, so Gram–Schmidt recovers it.
                    let hand = rotation_from_6d(sr.map(f64::from)).map_err(|e| {
                        input(
                            bag,
                            m.state.pose.as_str(),
                            format!("episode {episode_index} step {i}: {e}"),
                        )
                    })?;
                    let f = w.force.map(f64::from);
                    let t = w.torque.map(f64::from);
                    Wrench {
                        force: rotate(&hand, f, 1.0),
                        torque: rotate(&hand, t, 1.0),
                    }
                }
            }),
            _ => None,
        };
        let tactile = match placeholder {
            Some(p) => p.clone(),
            None => {
                let mut readings = Vec::with_capacity(2);
                #[allow(clippy::needless_range_loop)]
                for k in 0..2 {
                    let image = match take(Field::TactileImage(k)) {
                        Some(Value::Tactile(t)) => t,
                        _ => unreachable!("mapped tactile image"),
                    };
                    let markers = match take(Field::Markers(k)) {
                        Some(Value::Markers(mut mk, has_reference)) => {
                            // Marker clouds without x0, y0: the gel is taken to be at rest at
                            // the episode's first step.
                            match &first_markers[k] {
                                None => first_markers[k] = Some(mk.current.clone()),
                                Some(first) if !has_reference => {
                                    if first.len() == mk.current.len() {
                                        mk.reference = first.clone();
                                    }
                                }
                                Some(_) => {}
                            }
                            mk
                        }
                        _ => unreachable!("mapped markers"),
                    };
                    readings.push(TactileReading { image, markers });
                }
                let right = readings.pop().expect("two readings");
                let left = readings.pop().expect("two readings");
                TactileFrame { left, right }
            }
        };
        let settings = SensorSettings {
            num_points: m.point_cloud.points,
            point_colors: m.point_cloud.colors,
            rgb_front: rgb_front.as_ref().map(|i| CameraResolution {
                width: i.width,
                height: i.height,
            }),
            rgb_wrist: rgb_wrist.as_ref().map(|i| CameraResolution {
                width: i.width,
                height: i.height,
            }),
            tactile: match &m.tactile {
                None => m.placeholder_tactile.spec(),
                Some(t) => SensorSpec {
                    gel_width_mm: t.gel_width_mm,
                    gel_height_mm: t.gel_height_mm,
                    image_width: tactile.left.image.width,
                    image_height: tactile.left.image.height,
                    marker_rows: tactile.left.markers.rows,
                    marker_cols: tactile.left.markers.cols,
                },
            },
            wrench: m.wrench.is_some(),
        };
        match sensors {
            None => *sensors = Some(settings),
            Some(first) if *first != settings => {
                return Err(input(
                    bag,
                    "bag",
                    format!(
                        "episode {episode_index} step {i}: sizes changed (cameras, tactile \
                         images or markers): {settings:?}, the first step had {first:?}"
                    ),
                ));
            }
            Some(_) => {}
        }
        out.push(Step {
            observation: Observation {
                time_s: plan.times_s[i],
                point_cloud: cloud,
                rgb_front,
                rgb_wrist,
                tactile,
                state: RobotState {
                    ee_position: sp,
                    ee_rotation_6d: sr,
                    gripper_opening: sg,
                },
                wrench,
                privileged: Privileged::default(),
            },
            action: Action {
                ee_position: ap,
                ee_rotation_6d: ar,
                gripper: ag,
            },
        });
    }
    Ok(Episode {
        meta: EpisodeMeta {
            task: m.episode.task.clone(),
            seed: m.episode.first_seed.wrapping_add(episode_index as u64),
            success: m.episode.success,
            control_rate_hz: m.episode.control_rate_hz,
            expert: m.episode.expert.clone(),
            sensors: sensors.clone().expect("set above"),
            extra: provenance("rosbag2", bag, m.tactile.is_none()),
        },
        steps: out,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A little-endian CDR `CompressedImage` around `bytes`.
    fn compressed(format: &str, bytes: &[u8]) -> Vec<u8> {
        let mut m = vec![0, 1, 0, 0];
        let string = |m: &mut Vec<u8>, s: &str| {
            while !(m.len() - 4).is_multiple_of(4) {
                m.push(0);
            }
            m.extend((s.len() as u32 + 1).to_le_bytes());
            m.extend(s.as_bytes());
            m.push(0);
        };
        m.extend(7i32.to_le_bytes());
        m.extend(9u32.to_le_bytes());
        string(&mut m, "camera");
        string(&mut m, format);
        while !(m.len() - 4).is_multiple_of(4) {
            m.push(0);
        }
        m.extend((bytes.len() as u32).to_le_bytes());
        m.extend(bytes);
        m
    }

    #[test]
    fn jpeg_compressed_images_decode_to_rgb() {
        // A flat colour survives JPEG up to rounding.
        let (w, h) = (16u32, 8u32);
        let img = image::RgbImage::from_pixel(w, h, image::Rgb([200, 40, 90]));
        let mut jpeg = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 95)
            .encode_image(&img)
            .unwrap();
        let msg = compressed("bgr8; jpeg compressed bgr8", &jpeg);
        assert_eq!(cdr::header_stamp(&msg).unwrap(), 7_000_000_009);
        let rgb = any_image(COMPRESSED, &msg).unwrap();
        assert_eq!((rgb.width, rgb.height), (16, 8));
        for px in rgb.data.chunks_exact(3) {
            for (got, want) in px.iter().zip([200u8, 40, 90]) {
                assert!(got.abs_diff(want) <= 3, "{px:?}");
            }
        }
        let e = any_image(COMPRESSED, &compressed("tiff", &jpeg)).unwrap_err();
        assert!(e.contains("format `tiff` is not read"), "{e}");
        let e = any_image(COMPRESSED, &compressed("jpeg", &jpeg[..40])).unwrap_err();
        assert!(e.contains("cannot decode the jpeg image"), "{e}");
    }
}
