//! Point clouds as `foxglove.PointCloud`: float32 x, y, z (and red, green, blue), base64.

use base64::Engine;
use base64::engine::general_purpose::STANDARD as BASE64;
use serde::{Deserialize, Serialize};

use poco_types::PointCloud;

use super::{PerStep, Time, decode_base64, f32_bytes, f32_values, triples};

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
