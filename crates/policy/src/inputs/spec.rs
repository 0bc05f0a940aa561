//! What a policy reads from one observation ([`InputSpec`]) and the extraction of those streams
//! ([`StepInputs`]), shared by the data set (training) and the policy (inference) so both see
//! exactly the same numbers.
//!
//! Tactile images are kept as 8-bit values (`round(clamp(v, 0, 1) · 255)`), the resolution of
//! poco-data's default `rgb8` storage and of a real sensor's camera: images recorded in a file
//! and images straight from the simulator go through the same quantisation.

use serde::{Deserialize, Serialize};

use poco_data::{Observation, RgbImage, STATE_DIM};
use poco_tactile::{SensorSpec, marker_features};

use crate::config::{Camera, ImageEncoderKind, PolicyConfig};
use crate::error::{EvalError, Result};

/// The streams (and their sizes) a policy reads from each observation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InputSpec {
    /// Points per cloud (`None`: no point cloud).
    pub points: Option<usize>,
    /// Channels per point: 3 (XYZ) or 6 (XYZRGB, colours in [0, 1]).
    pub point_channels: usize,
    /// Whether the marker fields are read (contact branch).
    pub markers: bool,
    /// Tactile image size (`None`: images not read).
    pub tactile_image: Option<usize>,
    /// RGB cameras read, in condition order.
    pub cameras: Vec<Camera>,
    /// RGB image size.
    pub camera_size: usize,
    /// The fingertip sensors' geometry (gel size normalises marker positions).
    pub sensor: SensorSpec,
    /// Whether the privileged state follows the robot state (the state oracle).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub privileged: bool,
}

/// Values of the privileged state the state oracle appends to the robot state: the in-hand pose
/// label (6), the pads' contact flags (2), and position (3) and 6-D rotation (6) of the task's
/// first two bodies (the grasped object, then the fixture).
pub const PRIVILEGED_DIM: usize = 6 + 2 + 2 * 9;

/// The smallest range the normaliser gives each privileged dimension (robot-state dimensions
/// keep DP's limits): 1 cm for translations, 0.1 for log-map and 6-D rotation components, 1 for
/// the contact flags ([`super::AffineNormalizer::fit_with_min_range`]).
pub fn privileged_min_range() -> Vec<f32> {
    let mut r = Vec::with_capacity(PRIVILEGED_DIM);
    r.extend([0.01, 0.01, 0.01, 0.1, 0.1, 0.1]);
    r.extend([1.0, 1.0]);
    for _ in 0..2 {
        r.extend([0.01, 0.01, 0.01]);
        r.extend([0.1; 6]);
    }
    r
}

/// The privileged state of `obs` as the state oracle reads it ([`PRIVILEGED_DIM`] values).
pub fn privileged_vector(obs: &Observation) -> Result<Vec<f32>> {
    let p = &obs.privileged;
    if p.object_poses.len() < 2 {
        return Err(EvalError::Input {
            what: "observation",
            message: format!(
                "the state oracle needs the poses of the grasped object and the fixture, the                  privileged state has {} object poses",
                p.object_poses.len()
            ),
        });
    }
    let mut v = Vec::with_capacity(PRIVILEGED_DIM);
    v.extend_from_slice(&p.in_hand_pose);
    v.extend(p.finger_contact.iter().map(|&c| if c { 1.0 } else { 0.0 }));
    for pose in &p.object_poses[..2] {
        v.extend_from_slice(&pose.position);
        let [x, y, z, w] = pose.orientation;
        let q = poco_sim::math::Quat::from_xyzw(x, y, z, w).normalize();
        v.extend_from_slice(&poco_sim::math::rotation_to_6d(q));
    }
    Ok(v)
}

impl InputSpec {
    /// What `config` reads, for sensors described by `sensor` (from the data file): derived
    /// from the capabilities of its point-cloud and tactile encoders (a config that does not
    /// validate reads nothing from an encoder it cannot find).
    pub fn new(config: &PolicyConfig, sensor: &SensorSpec) -> Self {
        let pc = config.point_cloud.capabilities().unwrap_or_default();
        let t = config.tactile.capabilities().unwrap_or_default();
        Self {
            points: pc.points,
            point_channels: if pc.points.is_some() { pc.channels } else { 3 },
            markers: t.markers,
            tactile_image: t.reads_images().then_some(config.tactile.image_size),
            cameras: if config.image.encoder == ImageEncoderKind::Resnet18 {
                config.image.cameras.clone()
            } else {
                Vec::new()
            },
            camera_size: config.image.image_size,
            sensor: sensor.clone(),
            privileged: config.state.privileged,
        }
    }

    /// Values per observation of the state stream: the robot state, plus the privileged state
    /// for the state oracle.
    pub fn state_dim(&self) -> usize {
        STATE_DIM + if self.privileged { PRIVILEGED_DIM } else { 0 }
    }

    /// Floats of one cloud.
    pub fn point_len(&self) -> usize {
        self.points.unwrap_or(0) * self.point_channels
    }

    /// Floats of both fingers' marker inputs (`2 · M · 4`).
    pub fn marker_len(&self) -> usize {
        if self.markers {
            2 * self.sensor.markers() * poco_tactile::MARKER_CHANNELS
        } else {
            0
        }
    }

    /// Bytes of both fingers' tactile images (`2 · 3 · h · w`).
    pub fn tactile_len(&self) -> usize {
        self.tactile_image.map_or(0, |s| 2 * 3 * s * s)
    }

    /// Bytes of all cameras' images (`cameras · 3 · s · s`, channel-major).
    pub fn rgb_len(&self) -> usize {
        self.cameras.len() * 3 * self.camera_size * self.camera_size
    }
}

/// One observation's streams as the policy reads them (raw: not normalised).
#[derive(Clone, Debug, PartialEq)]
pub struct StepInputs {
    /// Points `[Np, C]` row-major (empty without a point cloud).
    pub points: Vec<f32>,
    /// Robot state (then the privileged state when [`InputSpec::privileged`]).
    pub state: Vec<f32>,
    /// Marker inputs `[2, M, 4]` (left, then right), positions normalised by the gel size.
    pub markers: Vec<f32>,
    /// Tactile images `[2, 3, h, w]` (left, then right), 8-bit.
    pub tactile: Vec<u8>,
    /// Camera images `[cameras, 3, s, s]`, channel-major, 8-bit.
    pub rgb: Vec<u8>,
}

/// Quantises a value in [0, 1] to 8 bits as poco-data's `rgb8` encoding does.
pub fn quantize_unit(v: f32) -> u8 {
    (v.clamp(0.0, 1.0) * 255.0).round() as u8
}

/// A value in [0, 1] snapped to the 8-bit grid, as a float: exactly
/// `f32::from(quantize_unit(v)) / 255.0` (the rounded value is an integer in 0 ..= 255, which
/// f32 holds exactly), without the byte in between — what inference feeds the pose front end,
/// so it sees the numbers training did.
pub fn snap_unit(v: f32) -> f32 {
    (v.clamp(0.0, 1.0) * 255.0).round() / 255.0
}

impl StepInputs {
    /// Extracts what `spec` needs from `obs`, checking every size and value.
    pub fn extract(obs: &Observation, spec: &InputSpec) -> Result<Self> {
        let bad = |message: String| EvalError::Input {
            what: "observation",
            message,
        };
        let mut state = obs.state.to_vector().to_vec();
        if let Some(i) = state.iter().position(|v| !v.is_finite()) {
            return Err(bad(format!("robot state value {i} is {}", state[i])));
        }
        if spec.privileged {
            let p = privileged_vector(obs)?;
            if let Some(i) = p.iter().position(|v| !v.is_finite()) {
                return Err(bad(format!("privileged state value {i} is {}", p[i])));
            }
            state.extend(p);
        }
        let mut points = Vec::new();
        if let Some(np) = spec.points {
            let cloud = &obs.point_cloud;
            if cloud.len() != np {
                return Err(bad(format!(
                    "point cloud has {} points, the policy needs {np} (point_cloud.points)",
                    cloud.len()
                )));
            }
            points = if spec.point_channels == 6 {
                cloud.xyzrgb_flat().ok_or_else(|| {
                    bad("point cloud has no colours but point_cloud.color = true".into())
                })?
            } else {
                cloud.xyz_flat()
            };
            if let Some(i) = points.iter().position(|v| !v.is_finite()) {
                return Err(bad(format!(
                    "point {} is not finite",
                    i / spec.point_channels
                )));
            }
        }
        let mut markers = Vec::new();
        if spec.markers {
            let sensor = &spec.sensor;
            for (name, reading) in [("left", &obs.tactile.left), ("right", &obs.tactile.right)] {
                if reading.markers.rows * reading.markers.cols != spec.sensor.markers() {
                    return Err(bad(format!(
                        "{name} marker field has {}×{} markers, the policy was built for {}×{}",
                        reading.markers.rows,
                        reading.markers.cols,
                        spec.sensor.marker_rows,
                        spec.sensor.marker_cols
                    )));
                }
                markers.extend(marker_features(&reading.markers, sensor)?);
            }
        }
        let mut tactile = Vec::new();
        if let Some(size) = spec.tactile_image {
            for (name, reading) in [("left", &obs.tactile.left), ("right", &obs.tactile.right)] {
                let image = &reading.image;
                if image.width != size || image.height != size || !image.is_consistent() {
                    return Err(bad(format!(
                        "{name} tactile image is {}×{} ({} values), the policy needs {size}×{size} \
                         (tactile.image_size)",
                        image.width,
                        image.height,
                        image.data.len()
                    )));
                }
                if let Some(i) = image.data.iter().position(|v| !v.is_finite()) {
                    return Err(bad(format!("{name} tactile image value {i} is not finite")));
                }
                tactile.extend(image.data.iter().map(|&v| quantize_unit(v)));
            }
        }
        let mut rgb = Vec::with_capacity(spec.rgb_len());
        for camera in &spec.cameras {
            let (name, image) = match camera {
                Camera::Front => ("front", &obs.rgb_front),
                Camera::Wrist => ("wrist", &obs.rgb_wrist),
            };
            let image = image.as_ref().ok_or_else(|| {
                bad(format!(
                    "the {name} camera image is missing (image.cameras names it)"
                ))
            })?;
            push_chw(&mut rgb, image, spec.camera_size, name)?;
        }
        Ok(Self {
            points,
            state,
            markers,
            tactile,
            rgb,
        })
    }
}

/// Appends an interleaved HWC image as channel-major CHW.
fn push_chw(out: &mut Vec<u8>, image: &RgbImage, size: usize, name: &str) -> Result<()> {
    if image.width != size || image.height != size || !image.is_consistent() {
        return Err(EvalError::Input {
            what: "observation",
            message: format!(
                "the {name} camera image is {}×{}, the policy needs {size}×{size} \
                 (image.image_size)",
                image.width, image.height
            ),
        });
    }
    for c in 0..3 {
        out.extend(image.data.iter().skip(c).step_by(3));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn snapping_equals_quantising_then_decoding_for_every_input() {
        let mut v = -0.5f32;
        while v < 1.5 {
            assert_eq!(
                snap_unit(v).to_bits(),
                (f32::from(quantize_unit(v)) / 255.0).to_bits(),
                "{v}"
            );
            v += 1.0 / 4093.0;
        }
        for q in 0..=255u8 {
            let x = f32::from(q) / 255.0;
            assert_eq!(snap_unit(x), x, "grid values are fixed points");
        }
    }

    #[test]
    fn quantisation_matches_the_rgb8_encoding() {
        assert_eq!(quantize_unit(0.0), 0);
        assert_eq!(quantize_unit(1.0), 255);
        assert_eq!(quantize_unit(0.5), 128); // 127.5 rounds away from zero
        assert_eq!(quantize_unit(-0.2), 0);
        assert_eq!(quantize_unit(1.7), 255);
    }

    #[test]
    fn interleaved_image_becomes_channel_major() {
        let image = RgbImage {
            width: 2,
            height: 1,
            data: vec![1, 2, 3, 4, 5, 6],
        };
        let mut out = Vec::new();
        push_chw(&mut out, &image, 2, "front").unwrap_err();
        let image = RgbImage {
            width: 1,
            height: 1,
            data: vec![7, 8, 9],
        };
        push_chw(&mut out, &image, 1, "front").unwrap();
        assert_eq!(out, vec![7, 8, 9]);
        let square = RgbImage {
            width: 2,
            height: 2,
            data: (0..12).collect(),
        };
        let mut out = Vec::new();
        push_chw(&mut out, &square, 2, "front").unwrap();
        assert_eq!(out, vec![0, 3, 6, 9, 1, 4, 7, 10, 2, 5, 8, 11]);
    }
}
