//! The MCAP topics (channels) of poco's files, and the schema each one uses.
//!
//! Every message is JSON (`message_encoding = "json"`) under a `jsonschema` schema. Streams that
//! Foxglove can display use Foxglove's own schemas (`foxglove.PointCloud`, `foxglove.RawImage`,
//! bytes as base64); the rest use `poco.*` schemas whose text is stored in the file, so any MCAP
//! tool can list them and any JSON reader can decode them. Every per-step message also carries
//! `episode_index` and `step_index` (in pose files: sequence and sample index), which is how the
//! reader assembles steps without trusting message order.
//!
//! Times: each episode runs on its own simulated clock from 0; the writer lays the episodes end to
//! end on one file timeline (the next episode starts 1 s after the previous one's last step), so
//! `log_time` (ns) increases through the file and tools such as Foxglove play it back in order.
//! The exact simulated time of each step is the `time_s` field of `/robot/state` (pose files:
//! `/pose/label`).

/// Episode boundary: the episode's metadata (`poco.EpisodeBegin`), before its steps.
pub const EPISODE_BEGIN: &str = "/episode/begin";
/// Episode boundary: the episode's step count (`poco.EpisodeEnd`), after its steps.
pub const EPISODE_END: &str = "/episode/end";
/// The cropped, sampled point cloud in the base frame (`foxglove.PointCloud`, float32 x, y, z
/// and optionally red, green, blue in `[0, 1]`).
pub const POINTS: &str = "/camera/points";
/// Front RGB camera (`foxglove.RawImage`, `rgb8`).
pub const RGB_FRONT: &str = "/camera/front/rgb";
/// Wrist RGB camera (`foxglove.RawImage`, `rgb8`).
pub const RGB_WRIST: &str = "/camera/wrist/rgb";
/// Left fingertip tactile image (`foxglove.RawImage`, `rgb8` or `32FC3`, see
/// [`crate::TactileImageEncoding`]).
pub const TACTILE_LEFT_IMAGE: &str = "/tactile/left/image";
/// Right fingertip tactile image.
pub const TACTILE_RIGHT_IMAGE: &str = "/tactile/right/image";
/// Left fingertip marker field (`poco.MarkerField`: reference and current positions, mm).
pub const TACTILE_LEFT_MARKERS: &str = "/tactile/left/markers";
/// Right fingertip marker field.
pub const TACTILE_RIGHT_MARKERS: &str = "/tactile/right/markers";
/// Proprioception and the step's exact simulated time (`poco.RobotState`).
pub const ROBOT_STATE: &str = "/robot/state";
/// Wrist force/torque (`poco.Wrench`: force in N, torque in N·m, base-frame axes), on every step
/// of a file whose sensor settings say `wrench = true` and on none otherwise.
pub const WRENCH: &str = "/robot/wrench";
/// The action taken after the observation (`poco.Action`).
pub const ACTION: &str = "/action";
/// Simulator-only state: object poses, in-hand pose label and finger contact flags
/// (`poco.Privileged`).
pub const PRIVILEGED: &str = "/privileged";
/// Pose-sequence boundary: the sequence's metadata (`poco.SequenceBegin`).
pub const SEQUENCE_BEGIN: &str = "/sequence/begin";
/// Pose-sequence boundary: the sequence's sample count (`poco.SequenceEnd`).
pub const SEQUENCE_END: &str = "/sequence/end";
/// Pose-sequence label: in-hand pose, contact flags and exact time (`poco.PoseLabel`).
pub const POSE_LABEL: &str = "/pose/label";

/// Schema name used by each topic.
pub fn schema_name(topic: &str) -> Option<&'static str> {
    Some(match topic {
        EPISODE_BEGIN => "poco.EpisodeBegin",
        EPISODE_END => "poco.EpisodeEnd",
        POINTS => "foxglove.PointCloud",
        RGB_FRONT | RGB_WRIST | TACTILE_LEFT_IMAGE | TACTILE_RIGHT_IMAGE => "foxglove.RawImage",
        TACTILE_LEFT_MARKERS | TACTILE_RIGHT_MARKERS => "poco.MarkerField",
        ROBOT_STATE => "poco.RobotState",
        WRENCH => "poco.Wrench",
        ACTION => "poco.Action",
        PRIVILEGED => "poco.Privileged",
        SEQUENCE_BEGIN => "poco.SequenceBegin",
        SEQUENCE_END => "poco.SequenceEnd",
        POSE_LABEL => "poco.PoseLabel",
        _ => return None,
    })
}
