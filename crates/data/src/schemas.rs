//! JSON Schema texts stored in each file, one per schema name of [`crate::topics`].
//!
//! `foxglove.*` follow Foxglove's published message definitions (field names, base64 `bytes`,
//! `{sec, nsec}` times, `NumericType` codes) so Foxglove renders those channels; the `poco.*`
//! schemas describe poco's own messages. All of them list poco's two extra per-step fields.

use serde_json::{Value, json};

fn time(description: &str) -> Value {
    json!({
        "type": "object",
        "title": "time",
        "description": description,
        "properties": {
            "sec": {"type": "integer", "minimum": 0},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}
        },
        "required": ["sec", "nsec"]
    })
}

fn index_fields(props: &mut serde_json::Map<String, Value>) {
    props.insert(
        "episode_index".into(),
        json!({"type": "integer", "minimum": 0,
               "description": "poco: episode index in the file, from 0 (pose files: sequence index)"}),
    );
    props.insert(
        "step_index".into(),
        json!({"type": "integer", "minimum": 0,
               "description": "poco: step index in the episode, from 0 (pose files: sample index)"}),
    );
}

fn floats(n: usize, description: &str) -> Value {
    json!({"type": "array", "items": {"type": "number"}, "minItems": n, "maxItems": n,
           "description": description})
}

/// An end-effector orientation as the 6-D representation (robot state and action).
fn rotation_6d() -> Value {
    floats(6, "first two rotation-matrix columns, column-major")
}

/// The in-hand pose label (privileged state and pose files).
fn in_hand_pose() -> Value {
    floats(
        6,
        "held object in the gripper frame: translation (m), quaternion log map (rad)",
    )
}

/// The per-finger contact flags (privileged state and pose files).
fn finger_contact() -> Value {
    json!({"type": "array", "items": {"type": "boolean"},
           "minItems": 2, "maxItems": 2, "description": "left, right"})
}

fn object(
    title: &str,
    description: &str,
    mut props: serde_json::Map<String, Value>,
    per_step: bool,
) -> Value {
    if per_step {
        index_fields(&mut props);
    }
    let required: Vec<Value> = props.keys().map(|k| Value::String(k.clone())).collect();
    json!({
        "title": title,
        "description": description,
        "type": "object",
        "properties": props,
        "required": required
    })
}

fn props(pairs: Vec<(&str, Value)>) -> serde_json::Map<String, Value> {
    pairs.into_iter().map(|(k, v)| (k.to_string(), v)).collect()
}

fn sensor_spec() -> Value {
    json!({
        "type": "object",
        "description": "Fingertip sensor geometry (both fingers)",
        "properties": {
            "gel_width_mm": {"type": "number"},
            "gel_height_mm": {"type": "number"},
            "image_width": {"type": "integer", "minimum": 1},
            "image_height": {"type": "integer", "minimum": 1},
            "marker_rows": {"type": "integer", "minimum": 1},
            "marker_cols": {"type": "integer", "minimum": 1}
        },
        "required": ["gel_width_mm", "gel_height_mm", "image_width", "image_height",
                     "marker_rows", "marker_cols"]
    })
}

fn resolution() -> Value {
    json!({
        "type": ["object", "null"],
        "description": "Camera resolution in pixels, null when the camera is not recorded",
        "properties": {
            "width": {"type": "integer", "minimum": 1},
            "height": {"type": "integer", "minimum": 1}
        }
    })
}

fn extra() -> Value {
    json!({"type": "object", "additionalProperties": {"type": "string"},
           "description": "Free-form settings"})
}

/// The schema text (JSON) for a schema name, or `None` for a name poco does not define.
pub(crate) fn schema_text(name: &str) -> Option<Vec<u8>> {
    let value = match name {
        "foxglove.PointCloud" => object(
            name,
            "A collection of N-dimensional points (poco: float32 x, y, z in metres, optionally \
             float32 red, green, blue in [0, 1])",
            props(vec![
                ("timestamp", time("Timestamp of the point cloud")),
                (
                    "frame_id",
                    json!({"type": "string", "description": "Frame of reference"}),
                ),
                (
                    "pose",
                    json!({
                        "title": "foxglove.Pose",
                        "type": "object",
                        "description": "Origin of the cloud in the frame of reference",
                        "properties": {
                            "position": {"title": "foxglove.Vector3", "type": "object",
                                "properties": {"x": {"type": "number"}, "y": {"type": "number"},
                                               "z": {"type": "number"}},
                                "required": ["x", "y", "z"]},
                            "orientation": {"title": "foxglove.Quaternion", "type": "object",
                                "properties": {"x": {"type": "number"}, "y": {"type": "number"},
                                               "z": {"type": "number"}, "w": {"type": "number"}},
                                "required": ["x", "y", "z", "w"]}
                        },
                        "required": ["position", "orientation"]
                    }),
                ),
                (
                    "point_stride",
                    json!({"type": "integer", "minimum": 0,
                    "description": "Bytes between points in data"}),
                ),
                (
                    "fields",
                    json!({
                        "type": "array",
                        "description": "Fields in data",
                        "items": {
                            "title": "foxglove.PackedElementField",
                            "type": "object",
                            "properties": {
                                "name": {"type": "string"},
                                "offset": {"type": "integer", "minimum": 0},
                                "type": {"title": "foxglove.NumericType", "type": "integer",
                                         "description": "UINT8=1, INT8=2, UINT16=3, INT16=4, \
                                             UINT32=5, INT32=6, FLOAT32=7, FLOAT64=8"}
                            },
                            "required": ["name", "offset", "type"]
                        }
                    }),
                ),
                (
                    "data",
                    json!({"type": "string", "contentEncoding": "base64",
                    "description": "Point data, little-endian, interpreted using fields"}),
                ),
            ]),
            true,
        ),
        "foxglove.RawImage" => object(
            name,
            "A raw image (poco: rgb8 for cameras and 8-bit tactile images, 32FC3 for float \
             tactile images, channels interleaved)",
            props(vec![
                ("timestamp", time("Timestamp of the image")),
                (
                    "frame_id",
                    json!({"type": "string", "description": "Frame of reference"}),
                ),
                ("width", json!({"type": "integer", "minimum": 0})),
                ("height", json!({"type": "integer", "minimum": 0})),
                ("encoding", json!({"type": "string"})),
                (
                    "step",
                    json!({"type": "integer", "minimum": 0,
                    "description": "Bytes per row"}),
                ),
                (
                    "data",
                    json!({"type": "string", "contentEncoding": "base64"}),
                ),
            ]),
            true,
        ),
        "poco.MarkerField" => object(
            name,
            "Marker array of one gel: undeformed and current (u, v) positions in millimetres, \
             row-major, rows x cols markers; u along the image width, v along its height",
            props(vec![
                ("timestamp", time("Timestamp")),
                ("frame_id", json!({"type": "string"})),
                ("rows", json!({"type": "integer", "minimum": 1})),
                ("cols", json!({"type": "integer", "minimum": 1})),
                (
                    "reference",
                    json!({"type": "string", "contentEncoding": "base64",
                    "description": "rows*cols (u, v) pairs, float32 little-endian, mm"}),
                ),
                (
                    "current",
                    json!({"type": "string", "contentEncoding": "base64",
                    "description": "rows*cols (u, v) pairs, float32 little-endian, mm"}),
                ),
            ]),
            true,
        ),
        "poco.RobotState" => object(
            name,
            "Proprioception: tool-centre-point pose in the base frame and gripper opening",
            props(vec![
                ("timestamp", time("Timestamp")),
                (
                    "time_s",
                    json!({"type": "number",
                    "description": "Exact simulated time, seconds since the episode began"}),
                ),
                ("frame_id", json!({"type": "string"})),
                ("ee_position", floats(3, "metres")),
                ("ee_rotation_6d", rotation_6d()),
                (
                    "gripper_opening",
                    json!({"type": "number", "description": "metres"}),
                ),
            ]),
            true,
        ),
        "poco.Wrench" => object(
            name,
            "Wrist force/torque in the base frame's axes; the torque is about the sensor's \
             measuring point",
            props(vec![
                ("timestamp", time("Timestamp")),
                ("frame_id", json!({"type": "string"})),
                ("force", floats(3, "x, y, z, newtons")),
                ("torque", floats(3, "x, y, z, newton-metres")),
            ]),
            true,
        ),
        "poco.Action" => object(
            name,
            "Absolute end-effector target and gripper command",
            props(vec![
                ("timestamp", time("Timestamp")),
                ("frame_id", json!({"type": "string"})),
                ("ee_position", floats(3, "metres")),
                ("ee_rotation_6d", rotation_6d()),
                (
                    "gripper",
                    json!({"type": "number", "description": "0 open, 1 closed"}),
                ),
            ]),
            true,
        ),
        "poco.Privileged" => object(
            name,
            "Simulator-only state: object poses, in-hand pose label, finger contact flags",
            props(vec![
                ("timestamp", time("Timestamp")),
                (
                    "object_poses",
                    json!({"type": "array", "items": {
                        "type": "object",
                        "properties": {
                            "name": {"type": "string"},
                            "position": {"type": "array", "items": {"type": "number"}},
                            "orientation": {"type": "array", "items": {"type": "number"},
                                            "description": "unit quaternion (x, y, z, w)"}
                        },
                        "required": ["name", "position", "orientation"]
                    }}),
                ),
                ("in_hand_pose", in_hand_pose()),
                ("finger_contact", finger_contact()),
            ]),
            true,
        ),
        "poco.EpisodeBegin" => object(
            name,
            "Start of an episode and its metadata",
            props(vec![
                ("timestamp", time("Timestamp")),
                ("episode_index", json!({"type": "integer", "minimum": 0})),
                ("task", json!({"type": "string"})),
                ("seed", json!({"type": "integer", "minimum": 0})),
                ("success", json!({"type": "boolean"})),
                ("step_count", json!({"type": "integer", "minimum": 1})),
                ("control_rate_hz", json!({"type": "number"})),
                ("expert", json!({"type": "string"})),
                (
                    "sensors",
                    json!({
                        "type": "object",
                        "properties": {
                            "num_points": {"type": "integer", "minimum": 0},
                            "point_colors": {"type": "boolean"},
                            "rgb_front": resolution(),
                            "rgb_wrist": resolution(),
                            "tactile": sensor_spec(),
                            "wrench": {"type": "boolean",
                                "description": "whether every step has a /robot/wrench message; \
                                    absent means false"}
                        },
                        "required": ["num_points", "point_colors", "rgb_front", "rgb_wrist", "tactile"]
                    }),
                ),
                ("extra", extra()),
            ]),
            false,
        ),
        "poco.EpisodeEnd" => object(
            name,
            "End of an episode",
            props(vec![
                ("timestamp", time("Timestamp")),
                ("episode_index", json!({"type": "integer", "minimum": 0})),
                ("step_count", json!({"type": "integer", "minimum": 1})),
            ]),
            false,
        ),
        "poco.SequenceBegin" => object(
            name,
            "Start of a pose-estimation sequence and its metadata",
            props(vec![
                ("timestamp", time("Timestamp")),
                ("sequence_index", json!({"type": "integer", "minimum": 0})),
                ("task", json!({"type": "string"})),
                ("seed", json!({"type": "integer", "minimum": 0})),
                ("object", json!({"type": "string"})),
                ("sample_rate_hz", json!({"type": "number"})),
                ("generator", json!({"type": "string"})),
                ("sample_count", json!({"type": "integer", "minimum": 1})),
                ("tactile", sensor_spec()),
                ("extra", extra()),
            ]),
            false,
        ),
        "poco.SequenceEnd" => object(
            name,
            "End of a pose-estimation sequence",
            props(vec![
                ("timestamp", time("Timestamp")),
                ("sequence_index", json!({"type": "integer", "minimum": 0})),
                ("sample_count", json!({"type": "integer", "minimum": 1})),
            ]),
            false,
        ),
        "poco.PoseLabel" => object(
            name,
            "In-hand pose label of one tactile sample",
            props(vec![
                ("timestamp", time("Timestamp")),
                (
                    "time_s",
                    json!({"type": "number",
                    "description": "Exact simulated time, seconds since the sequence began"}),
                ),
                ("in_hand_pose", in_hand_pose()),
                ("finger_contact", finger_contact()),
            ]),
            true,
        ),
        _ => return None,
    };
    serde_json::to_vec(&value).ok()
}
