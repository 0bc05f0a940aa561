//! The JSON messages of each channel, and their conversion to and from poco's records.
//!
//! Exactness: bulk `f32` data (points, colours, marker positions, float tactile images) is stored
//! as little-endian bytes in base64, so it round-trips bit for bit. Small vectors (state, action,
//! poses, labels) are JSON numbers so that tools can plot them: each `f32` is widened to `f64`
//! (exact), printed as the shortest `f64` that parses back to itself, and parsed with correctly
//! rounded `f64` parsing (serde_json's `float_roundtrip`), so the narrowing back to `f32` is exact
//! too. 8-bit tactile images are the one lossy stream: see [`crate::TactileImageEncoding`].

use std::collections::BTreeMap;

use base64::Engine;
use base64::engine::general_purpose::STANDARD as BASE64;
use serde::{Deserialize, Serialize};

use poco_pointcloud::PointCloud;
use poco_tactile::{MarkerField, SensorSpec, TactileImage};

use crate::episode::{CameraResolution, EpisodeMeta, PoseSequenceMeta, SensorSettings};
use crate::record::{Action, ObjectPose, Privileged, RgbImage, RobotState};
use crate::writer::TactileImageEncoding;

/// Foxglove's `time`: seconds and nanoseconds.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub(crate) struct Time {
    pub sec: u64,
    pub nsec: u32,
}

impl Time {
    pub fn from_ns(ns: u64) -> Self {
        Self {
            sec: ns / 1_000_000_000,
            nsec: (ns % 1_000_000_000) as u32,
        }
    }
}

/// Messages that belong to one step of one episode (or one sample of one pose sequence).
pub(crate) trait PerStep {
    fn episode_index(&self) -> usize;
    fn step_index(&self) -> usize;
}

macro_rules! per_step {
    ($($t:ty),*) => {$(
        impl PerStep for $t {
            fn episode_index(&self) -> usize { self.episode_index }
            fn step_index(&self) -> usize { self.step_index }
        }
    )*};
}

fn widen<const N: usize>(v: &[f32; N]) -> [f64; N] {
    v.map(f64::from)
}

/// Narrowing is exact for values the writer stored; a hand-edited number is rounded to the
/// nearest `f32` (and one beyond `f32` range becomes infinite, which the checks then reject).
fn narrow<const N: usize>(v: &[f64; N]) -> [f32; N] {
    v.map(|x| x as f32)
}

fn f32_bytes<'a>(values: impl IntoIterator<Item = &'a f32>) -> Vec<u8> {
    values.into_iter().flat_map(|v| v.to_le_bytes()).collect()
}

fn decode_base64(field: &str, text: &str) -> Result<Vec<u8>, String> {
    BASE64
        .decode(text)
        .map_err(|e| format!("field `{field}` is not valid base64: {e}"))
}

fn f32_values(field: &str, bytes: &[u8]) -> Result<Vec<f32>, String> {
    if !bytes.len().is_multiple_of(4) {
        return Err(format!(
            "field `{field}` has {} bytes, not a whole number of float32 values",
            bytes.len()
        ));
    }
    Ok(bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect())
}

fn pairs(values: &[f32]) -> Vec<[f32; 2]> {
    values.chunks_exact(2).map(|c| [c[0], c[1]]).collect()
}

fn triples(values: &[f32]) -> Vec<[f32; 3]> {
    values.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}

// ---------------------------------------------------------------------------------------------
// Point cloud: foxglove.PointCloud

#[derive(Serialize, Deserialize)]
pub(crate) struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

#[derive(Serialize, Deserialize)]
pub(crate) struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

#[derive(Serialize, Deserialize)]
pub(crate) struct Pose {
    pub position: Vector3,
    pub orientation: Quaternion,
}

#[derive(Serialize, Deserialize, PartialEq, Debug)]
pub(crate) struct PackedElementField {
    pub name: String,
    pub offset: u32,
    #[serde(rename = "type")]
    pub numeric_type: u8,
}

/// Foxglove's `NumericType.FLOAT32`.
const FLOAT32: u8 = 7;

#[derive(Serialize, Deserialize)]
pub(crate) struct PointCloudMsg {
    pub timestamp: Time,
    pub frame_id: String,
    pub pose: Pose,
    pub point_stride: u32,
    pub fields: Vec<PackedElementField>,
    pub data: String,
    pub episode_index: usize,
    pub step_index: usize,
}
per_step!(PointCloudMsg);

/// Field names in storage order; clouds without colour use the first three.
const FIELD_NAMES: [&str; 6] = ["x", "y", "z", "red", "green", "blue"];

fn cloud_fields(colors: bool) -> Vec<PackedElementField> {
    let n = if colors { 6 } else { 3 };
    FIELD_NAMES[..n]
        .iter()
        .enumerate()
        .map(|(i, name)| PackedElementField {
            name: (*name).to_string(),
            offset: 4 * i as u32,
            numeric_type: FLOAT32,
        })
        .collect()
}

pub(crate) fn encode_point_cloud(
    cloud: &PointCloud,
    time: Time,
    episode_index: usize,
    step_index: usize,
) -> PointCloudMsg {
    let colors = cloud.colors.as_ref();
    let stride = if colors.is_some() { 24 } else { 12 };
    let mut bytes = Vec::with_capacity(stride * cloud.points.len());
    for (i, p) in cloud.points.iter().enumerate() {
        bytes.extend(f32_bytes(p));
        if let Some(c) = colors.and_then(|c| c.get(i)) {
            bytes.extend(f32_bytes(c));
        }
    }
    PointCloudMsg {
        timestamp: time,
        frame_id: "base_link".into(),
        pose: Pose {
            position: Vector3 {
                x: 0.0,
                y: 0.0,
                z: 0.0,
            },
            orientation: Quaternion {
                x: 0.0,
                y: 0.0,
                z: 0.0,
                w: 1.0,
            },
        },
        point_stride: stride as u32,
        fields: cloud_fields(colors.is_some()),
        data: BASE64.encode(bytes),
        episode_index,
        step_index,
    }
}

pub(crate) fn decode_point_cloud(msg: &PointCloudMsg) -> Result<PointCloud, String> {
    let colors = match msg.fields.len() {
        3 => false,
        6 => true,
        n => {
            return Err(format!(
                "point cloud has {n} fields; poco stores x, y, z (and optionally red, green, blue) \
                 as float32"
            ));
        }
    };
    if msg.fields != cloud_fields(colors) {
        return Err(format!(
            "point cloud fields {:?} are not poco's float32 layout {:?}",
            msg.fields,
            cloud_fields(colors)
        ));
    }
    let stride = if colors { 24 } else { 12 };
    if msg.point_stride != stride {
        return Err(format!(
            "point_stride is {}, the fields need {stride}",
            msg.point_stride
        ));
    }
    let bytes = decode_base64("data", &msg.data)?;
    if !bytes.len().is_multiple_of(stride as usize) {
        return Err(format!(
            "point data has {} bytes, not a whole number of {stride}-byte points",
            bytes.len()
        ));
    }
    let values = f32_values("data", &bytes)?;
    if colors {
        let (points, rgb): (Vec<[f32; 3]>, Vec<[f32; 3]>) = values
            .chunks_exact(6)
            .map(|c| ([c[0], c[1], c[2]], [c[3], c[4], c[5]]))
            .unzip();
        Ok(PointCloud {
            points,
            colors: Some(rgb),
        })
    } else {
        Ok(PointCloud::from_points(triples(&values)))
    }
}

// ---------------------------------------------------------------------------------------------
// Images: foxglove.RawImage

#[derive(Serialize, Deserialize)]
pub(crate) struct RawImageMsg {
    pub timestamp: Time,
    pub frame_id: String,
    pub width: u32,
    pub height: u32,
    pub encoding: String,
    pub step: u32,
    pub data: String,
    pub episode_index: usize,
    pub step_index: usize,
}
per_step!(RawImageMsg);

/// Encoding name of 8-bit RGB images.
pub(crate) const RGB8: &str = "rgb8";
/// Encoding name of float RGB images (3 interleaved float32 channels).
pub(crate) const FLOAT_RGB: &str = "32FC3";

fn dims(width: usize, height: usize) -> Result<(u32, u32), String> {
    match (u32::try_from(width), u32::try_from(height)) {
        (Ok(w), Ok(h)) => Ok((w, h)),
        _ => Err(format!(
            "image size {width}x{height} does not fit the format"
        )),
    }
}

pub(crate) fn encode_rgb(
    image: &RgbImage,
    frame_id: &str,
    time: Time,
    episode_index: usize,
    step_index: usize,
) -> Result<RawImageMsg, String> {
    let (width, height) = dims(image.width, image.height)?;
    let step = width
        .checked_mul(3)
        .ok_or_else(|| format!("image width {width} is too large"))?;
    Ok(RawImageMsg {
        timestamp: time,
        frame_id: frame_id.into(),
        width,
        height,
        encoding: RGB8.into(),
        step,
        data: BASE64.encode(&image.data),
        episode_index,
        step_index,
    })
}

/// The image's rows without padding, after checking `step` and the data length.
fn image_rows(msg: &RawImageMsg, bytes_per_pixel: usize) -> Result<Vec<u8>, String> {
    let (width, height, step) = (msg.width as usize, msg.height as usize, msg.step as usize);
    let row = width
        .checked_mul(bytes_per_pixel)
        .ok_or_else(|| format!("image width {width} is too large"))?;
    if step < row {
        return Err(format!(
            "row step {step} bytes is less than width {width} x {bytes_per_pixel} bytes"
        ));
    }
    let bytes = decode_base64("data", &msg.data)?;
    let expected = step
        .checked_mul(height)
        .ok_or_else(|| format!("image size {width}x{height} is too large"))?;
    if bytes.len() != expected {
        return Err(format!(
            "image data has {} bytes, {}x{} with row step {step} needs {expected}",
            bytes.len(),
            width,
            height
        ));
    }
    if step == row {
        return Ok(bytes);
    }
    Ok(bytes
        .chunks_exact(step)
        .flat_map(|r| r[..row].iter().copied())
        .collect())
}

pub(crate) fn decode_rgb(msg: &RawImageMsg) -> Result<RgbImage, String> {
    if msg.encoding != RGB8 {
        return Err(format!(
            "camera image encoding is `{}`, poco stores `{RGB8}`",
            msg.encoding
        ));
    }
    Ok(RgbImage {
        width: msg.width as usize,
        height: msg.height as usize,
        data: image_rows(msg, 3)?,
    })
}

/// 8-bit code of a tactile intensity: `round(clamp(v, 0, 1) · 255)`.
pub(crate) fn quantize(v: f32) -> u8 {
    (v.clamp(0.0, 1.0) * 255.0).round() as u8
}

/// Intensity of an 8-bit code: `q / 255`.
pub(crate) fn dequantize(q: u8) -> f32 {
    f32::from(q) / 255.0
}

pub(crate) fn encode_tactile(
    image: &TactileImage,
    encoding: TactileImageEncoding,
    frame_id: &str,
    time: Time,
    episode_index: usize,
    step_index: usize,
) -> Result<RawImageMsg, String> {
    let (width, height) = dims(image.width, image.height)?;
    let plane = image.width * image.height;
    let channel = |c: usize| image.data.get(c * plane..(c + 1) * plane).unwrap_or(&[]);
    let (r, g, b) = (channel(0), channel(1), channel(2));
    // Channel-major [3, h, w] to interleaved pixels, as RawImage (and every viewer) expects.
    let pixels = r.iter().zip(g).zip(b).map(|((r, g), b)| [*r, *g, *b]);
    let (data, bytes_per_pixel, name) = match encoding {
        TactileImageEncoding::Rgb8 => {
            let mut data = Vec::with_capacity(3 * plane);
            for px in pixels {
                data.extend(px.map(quantize));
            }
            (data, 3u32, RGB8)
        }
        TactileImageEncoding::Float32 => {
            let mut data = Vec::with_capacity(12 * plane);
            for px in pixels {
                for v in px {
                    data.extend_from_slice(&v.to_le_bytes());
                }
            }
            (data, 12u32, FLOAT_RGB)
        }
    };
    let step = width
        .checked_mul(bytes_per_pixel)
        .ok_or_else(|| format!("tactile image width {width} is too large"))?;
    Ok(RawImageMsg {
        timestamp: time,
        frame_id: frame_id.into(),
        width,
        height,
        encoding: name.into(),
        step,
        data: BASE64.encode(data),
        episode_index,
        step_index,
    })
}

pub(crate) fn decode_tactile(
    msg: &RawImageMsg,
    expected: TactileImageEncoding,
) -> Result<TactileImage, String> {
    if msg.encoding != expected.name() {
        return Err(format!(
            "tactile image encoding is `{}`, the file declares `{}`",
            msg.encoding,
            expected.name()
        ));
    }
    let (width, height) = (msg.width as usize, msg.height as usize);
    let interleaved: Vec<f32> = match expected {
        TactileImageEncoding::Rgb8 => image_rows(msg, 3)?.into_iter().map(dequantize).collect(),
        TactileImageEncoding::Float32 => f32_values("data", &image_rows(msg, 12)?)?,
    };
    // image_rows checked the size against the data, so this is width · height.
    let plane = interleaved.len() / 3;
    let mut data = vec![0.0; 3 * plane];
    for (i, px) in interleaved.chunks_exact(3).enumerate() {
        for c in 0..3 {
            data[c * plane + i] = px[c];
        }
    }
    Ok(TactileImage {
        width,
        height,
        data,
    })
}

// ---------------------------------------------------------------------------------------------
// Marker fields: poco.MarkerField

#[derive(Serialize, Deserialize)]
pub(crate) struct MarkerFieldMsg {
    pub timestamp: Time,
    pub frame_id: String,
    pub rows: usize,
    pub cols: usize,
    pub reference: String,
    pub current: String,
    pub episode_index: usize,
    pub step_index: usize,
}
per_step!(MarkerFieldMsg);

pub(crate) fn encode_markers(
    markers: &MarkerField,
    frame_id: &str,
    time: Time,
    episode_index: usize,
    step_index: usize,
) -> MarkerFieldMsg {
    MarkerFieldMsg {
        timestamp: time,
        frame_id: frame_id.into(),
        rows: markers.rows,
        cols: markers.cols,
        reference: BASE64.encode(f32_bytes(markers.reference.iter().flatten())),
        current: BASE64.encode(f32_bytes(markers.current.iter().flatten())),
        episode_index,
        step_index,
    }
}

pub(crate) fn decode_markers(msg: &MarkerFieldMsg) -> Result<MarkerField, String> {
    let expected = msg
        .rows
        .checked_mul(msg.cols)
        .ok_or_else(|| format!("marker grid {}x{} is too large", msg.rows, msg.cols))?;
    let mut lists = Vec::with_capacity(2);
    for (field, text) in [("reference", &msg.reference), ("current", &msg.current)] {
        let values = f32_values(field, &decode_base64(field, text)?)?;
        if values.len() != 2 * expected {
            return Err(format!(
                "field `{field}` holds {} values, rows x cols = {}x{} markers need {}",
                values.len(),
                msg.rows,
                msg.cols,
                2 * expected
            ));
        }
        lists.push(pairs(&values));
    }
    let current = lists.pop().unwrap_or_default();
    let reference = lists.pop().unwrap_or_default();
    Ok(MarkerField {
        rows: msg.rows,
        cols: msg.cols,
        reference,
        current,
    })
}

// ---------------------------------------------------------------------------------------------
// State, action, privileged: small JSON-number messages

#[derive(Serialize, Deserialize)]
pub(crate) struct RobotStateMsg {
    pub timestamp: Time,
    pub time_s: f64,
    pub frame_id: String,
    pub ee_position: [f64; 3],
    pub ee_rotation_6d: [f64; 6],
    pub gripper_opening: f64,
    pub episode_index: usize,
    pub step_index: usize,
}
per_step!(RobotStateMsg);

impl RobotStateMsg {
    pub fn new(
        state: &RobotState,
        time_s: f64,
        time: Time,
        episode_index: usize,
        step_index: usize,
    ) -> Self {
        Self {
            timestamp: time,
            time_s,
            frame_id: "base_link".into(),
            ee_position: widen(&state.ee_position),
            ee_rotation_6d: widen(&state.ee_rotation_6d),
            gripper_opening: f64::from(state.gripper_opening),
            episode_index,
            step_index,
        }
    }

    pub fn state(&self) -> RobotState {
        RobotState {
            ee_position: narrow(&self.ee_position),
            ee_rotation_6d: narrow(&self.ee_rotation_6d),
            gripper_opening: self.gripper_opening as f32,
        }
    }
}

#[derive(Serialize, Deserialize)]
pub(crate) struct ActionMsg {
    pub timestamp: Time,
    pub frame_id: String,
    pub ee_position: [f64; 3],
    pub ee_rotation_6d: [f64; 6],
    pub gripper: f64,
    pub episode_index: usize,
    pub step_index: usize,
}
per_step!(ActionMsg);

impl ActionMsg {
    pub fn new(action: &Action, time: Time, episode_index: usize, step_index: usize) -> Self {
        Self {
            timestamp: time,
            frame_id: "base_link".into(),
            ee_position: widen(&action.ee_position),
            ee_rotation_6d: widen(&action.ee_rotation_6d),
            gripper: f64::from(action.gripper),
            episode_index,
            step_index,
        }
    }

    pub fn action(&self) -> Action {
        Action {
            ee_position: narrow(&self.ee_position),
            ee_rotation_6d: narrow(&self.ee_rotation_6d),
            gripper: self.gripper as f32,
        }
    }
}

#[derive(Serialize, Deserialize)]
pub(crate) struct ObjectPoseMsg {
    pub name: String,
    pub position: [f64; 3],
    pub orientation: [f64; 4],
}

#[derive(Serialize, Deserialize)]
pub(crate) struct PrivilegedMsg {
    pub timestamp: Time,
    pub object_poses: Vec<ObjectPoseMsg>,
    pub in_hand_pose: [f64; 6],
    pub finger_contact: [bool; 2],
    pub episode_index: usize,
    pub step_index: usize,
}
per_step!(PrivilegedMsg);

impl PrivilegedMsg {
    pub fn new(p: &Privileged, time: Time, episode_index: usize, step_index: usize) -> Self {
        Self {
            timestamp: time,
            object_poses: p
                .object_poses
                .iter()
                .map(|o| ObjectPoseMsg {
                    name: o.name.clone(),
                    position: widen(&o.position),
                    orientation: widen(&o.orientation),
                })
                .collect(),
            in_hand_pose: widen(&p.in_hand_pose),
            finger_contact: p.finger_contact,
            episode_index,
            step_index,
        }
    }

    pub fn privileged(&self) -> Privileged {
        Privileged {
            object_poses: self
                .object_poses
                .iter()
                .map(|o| ObjectPose {
                    name: o.name.clone(),
                    position: narrow(&o.position),
                    orientation: narrow(&o.orientation),
                })
                .collect(),
            in_hand_pose: narrow(&self.in_hand_pose),
            finger_contact: self.finger_contact,
        }
    }
}

#[derive(Serialize, Deserialize)]
pub(crate) struct PoseLabelMsg {
    pub timestamp: Time,
    pub time_s: f64,
    pub in_hand_pose: [f64; 6],
    pub finger_contact: [bool; 2],
    pub episode_index: usize,
    pub step_index: usize,
}
per_step!(PoseLabelMsg);

impl PoseLabelMsg {
    pub fn label(&self) -> [f32; 6] {
        narrow(&self.in_hand_pose)
    }

    pub fn new(
        time_s: f64,
        in_hand_pose: &[f32; 6],
        finger_contact: [bool; 2],
        time: Time,
        episode_index: usize,
        step_index: usize,
    ) -> Self {
        Self {
            timestamp: time,
            time_s,
            in_hand_pose: widen(in_hand_pose),
            finger_contact,
            episode_index,
            step_index,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Boundaries and metadata

#[derive(Serialize, Deserialize)]
pub(crate) struct SensorSpecMsg {
    pub gel_width_mm: f64,
    pub gel_height_mm: f64,
    pub image_width: usize,
    pub image_height: usize,
    pub marker_rows: usize,
    pub marker_cols: usize,
}

impl SensorSpecMsg {
    pub fn new(s: &SensorSpec) -> Self {
        Self {
            gel_width_mm: f64::from(s.gel_width_mm),
            gel_height_mm: f64::from(s.gel_height_mm),
            image_width: s.image_width,
            image_height: s.image_height,
            marker_rows: s.marker_rows,
            marker_cols: s.marker_cols,
        }
    }

    pub fn spec(&self) -> SensorSpec {
        SensorSpec {
            gel_width_mm: self.gel_width_mm as f32,
            gel_height_mm: self.gel_height_mm as f32,
            image_width: self.image_width,
            image_height: self.image_height,
            marker_rows: self.marker_rows,
            marker_cols: self.marker_cols,
        }
    }
}

#[derive(Serialize, Deserialize)]
pub(crate) struct ResolutionMsg {
    pub width: usize,
    pub height: usize,
}

#[derive(Serialize, Deserialize)]
pub(crate) struct SensorsMsg {
    pub num_points: usize,
    pub point_colors: bool,
    pub rgb_front: Option<ResolutionMsg>,
    pub rgb_wrist: Option<ResolutionMsg>,
    pub tactile: SensorSpecMsg,
}

fn resolution_msg(r: Option<CameraResolution>) -> Option<ResolutionMsg> {
    r.map(|r| ResolutionMsg {
        width: r.width,
        height: r.height,
    })
}

fn resolution(r: &Option<ResolutionMsg>) -> Option<CameraResolution> {
    r.as_ref().map(|r| CameraResolution {
        width: r.width,
        height: r.height,
    })
}

#[derive(Serialize, Deserialize)]
pub(crate) struct EpisodeBeginMsg {
    pub timestamp: Time,
    pub episode_index: usize,
    pub task: String,
    pub seed: u64,
    pub success: bool,
    pub step_count: usize,
    pub control_rate_hz: f64,
    pub expert: String,
    pub sensors: SensorsMsg,
    pub extra: BTreeMap<String, String>,
}

impl EpisodeBeginMsg {
    pub fn new(meta: &EpisodeMeta, step_count: usize, time: Time, episode_index: usize) -> Self {
        let s = &meta.sensors;
        Self {
            timestamp: time,
            episode_index,
            task: meta.task.clone(),
            seed: meta.seed,
            success: meta.success,
            step_count,
            control_rate_hz: meta.control_rate_hz,
            expert: meta.expert.clone(),
            sensors: SensorsMsg {
                num_points: s.num_points,
                point_colors: s.point_colors,
                rgb_front: resolution_msg(s.rgb_front),
                rgb_wrist: resolution_msg(s.rgb_wrist),
                tactile: SensorSpecMsg::new(&s.tactile),
            },
            extra: meta.extra.clone(),
        }
    }

    pub fn meta(&self) -> EpisodeMeta {
        let s = &self.sensors;
        EpisodeMeta {
            task: self.task.clone(),
            seed: self.seed,
            success: self.success,
            control_rate_hz: self.control_rate_hz,
            expert: self.expert.clone(),
            sensors: SensorSettings {
                num_points: s.num_points,
                point_colors: s.point_colors,
                rgb_front: resolution(&s.rgb_front),
                rgb_wrist: resolution(&s.rgb_wrist),
                tactile: s.tactile.spec(),
            },
            extra: self.extra.clone(),
        }
    }
}

#[derive(Serialize, Deserialize)]
pub(crate) struct EpisodeEndMsg {
    pub timestamp: Time,
    pub episode_index: usize,
    pub step_count: usize,
}

#[derive(Serialize, Deserialize)]
pub(crate) struct SequenceBeginMsg {
    pub timestamp: Time,
    pub sequence_index: usize,
    pub task: String,
    pub seed: u64,
    pub object: String,
    pub sample_rate_hz: f64,
    pub generator: String,
    pub sample_count: usize,
    pub tactile: SensorSpecMsg,
    pub extra: BTreeMap<String, String>,
}

impl SequenceBeginMsg {
    pub fn new(
        meta: &PoseSequenceMeta,
        sample_count: usize,
        time: Time,
        sequence_index: usize,
    ) -> Self {
        Self {
            timestamp: time,
            sequence_index,
            task: meta.task.clone(),
            seed: meta.seed,
            object: meta.object.clone(),
            sample_rate_hz: meta.sample_rate_hz,
            generator: meta.generator.clone(),
            sample_count,
            tactile: SensorSpecMsg::new(&meta.tactile),
            extra: meta.extra.clone(),
        }
    }

    pub fn meta(&self) -> PoseSequenceMeta {
        PoseSequenceMeta {
            task: self.task.clone(),
            seed: self.seed,
            object: self.object.clone(),
            sample_rate_hz: self.sample_rate_hz,
            generator: self.generator.clone(),
            tactile: self.tactile.spec(),
            extra: self.extra.clone(),
        }
    }
}

#[derive(Serialize, Deserialize)]
pub(crate) struct SequenceEndMsg {
    pub timestamp: Time,
    pub sequence_index: usize,
    pub sample_count: usize,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantisation_error_is_at_most_half_a_step_in_range() {
        // Every f32 on a fine grid of [0, 1] plus the ends: |q/255 − v| ≤ 1/510 (+ f32 rounding
        // of the division, ≤ 2^-24 relative).
        let n = 1_000_000;
        for i in 0..=n {
            let v = i as f32 / n as f32;
            let err = (dequantize(quantize(v)) - v).abs();
            assert!(err <= 0.5 / 255.0 + 6.0e-8, "v = {v}: error {err}");
        }
    }

    #[test]
    fn quantisation_is_idempotent_on_codes_and_clamps_outside_range() {
        for q in 0..=255u8 {
            assert_eq!(quantize(dequantize(q)), q);
        }
        assert_eq!(quantize(-0.3), 0);
        assert_eq!(quantize(1.7), 255);
        assert_eq!(quantize(0.5 / 255.0 - 1e-4), 0);
        assert_eq!(quantize(0.5 / 255.0 + 1e-4), 1);
    }

    #[test]
    fn f32_through_json_numbers_is_bit_exact() {
        // The claim behind storing small vectors as JSON numbers: widen, print, parse, narrow
        // returns the same bits, for random bit patterns and the awkward cases.
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        let mut values = vec![
            0.0f32,
            -0.0,
            f32::MIN_POSITIVE,
            -f32::MIN_POSITIVE,
            f32::MAX,
            f32::MIN,
            f32::EPSILON,
            1.0e-45,
            0.1,
            1.0 / 3.0,
            16_777_217.0,
        ];
        for _ in 0..200_000 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let v = f32::from_bits((x >> 32) as u32);
            if v.is_finite() {
                values.push(v);
            }
        }
        let widened: Vec<f64> = values.iter().map(|&v| f64::from(v)).collect();
        let text = serde_json::to_string(&widened).unwrap();
        let parsed: Vec<f64> = serde_json::from_str(&text).unwrap();
        for (v, p) in values.iter().zip(&parsed) {
            assert_eq!(v.to_bits(), (*p as f32).to_bits(), "value {v:e}");
        }
    }

    #[test]
    fn tactile_float_encoding_round_trips_bit_exact_and_interleaves_channels() {
        let (w, h) = (3, 2);
        let data: Vec<f32> = (0..3 * w * h).map(|i| i as f32 * 0.037 - 0.01).collect();
        let image = TactileImage {
            width: w,
            height: h,
            data,
        };
        let msg = encode_tactile(
            &image,
            TactileImageEncoding::Float32,
            "left",
            Time::from_ns(5),
            0,
            0,
        )
        .unwrap();
        assert_eq!(msg.step, 36);
        let bytes = BASE64.decode(&msg.data).unwrap();
        // First pixel = (R[0], G[0], B[0]) = data[0], data[6], data[12].
        let first: Vec<f32> = f32_values("data", &bytes[..12]).unwrap();
        assert_eq!(first, vec![image.data[0], image.data[6], image.data[12]]);
        let back = decode_tactile(&msg, TactileImageEncoding::Float32).unwrap();
        assert_eq!(back, image);
    }

    #[test]
    fn padded_image_rows_are_stripped() {
        let msg = RawImageMsg {
            timestamp: Time::from_ns(0),
            frame_id: String::new(),
            width: 1,
            height: 2,
            encoding: RGB8.into(),
            step: 4,
            data: BASE64.encode([1u8, 2, 3, 99, 4, 5, 6, 99]),
            episode_index: 0,
            step_index: 0,
        };
        let img = decode_rgb(&msg).unwrap();
        assert_eq!(img.data, vec![1, 2, 3, 4, 5, 6]);
    }

    #[test]
    fn time_splits_nanoseconds_into_seconds_and_remainder() {
        assert_eq!(
            Time::from_ns(12_345_678_901),
            Time {
                sec: 12,
                nsec: 345_678_901
            }
        );
    }
}
