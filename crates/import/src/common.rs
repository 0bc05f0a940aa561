//! What both importers share: the `[episode]` and `[frame]` mapping sections, the placeholder
//! tactile frame of data without touch, reading a mapping file, and the output rules.

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion};
use poco_types::{MarkerField, SensorSpec, TactileFrame, TactileImage, TactileReading};
use serde::Deserialize;

use crate::error::{ImportError, Result};

/// `[episode]`: the metadata every imported episode carries.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct EpisodeSection {
    /// Task name written into each episode (`poco train` does not check it against a config).
    pub task: String,
    /// Who produced the actions. Default `"imported"`.
    #[serde(default = "default_expert")]
    pub expert: String,
    /// Control rate, steps per second: step `i` of an episode is at `i / control_rate_hz`
    /// seconds (zarr), or the ticks bag messages are aligned to (rosbag2).
    pub control_rate_hz: f64,
    /// Whether the episodes are successes. Default true (replay buffers hold demonstrations).
    #[serde(default = "default_true")]
    pub success: bool,
    /// Episode `k` of the output gets seed `first_seed + k`. Default 0.
    #[serde(default)]
    pub first_seed: u64,
}

fn default_expert() -> String {
    "imported".to_string()
}

fn default_true() -> bool {
    true
}

impl EpisodeSection {
    pub(crate) fn check(&self, file: &Path) -> Result<()> {
        let bad = |message: String| ImportError::Mapping {
            file: file.to_path_buf(),
            message,
        };
        if self.task.is_empty() {
            return Err(bad("episode.task is empty".into()));
        }
        if self.expert.is_empty() {
            return Err(bad("episode.expert is empty".into()));
        }
        if !(self.control_rate_hz.is_finite() && self.control_rate_hz > 0.0) {
            return Err(bad(format!(
                "episode.control_rate_hz must be positive and finite, got {}",
                self.control_rate_hz
            )));
        }
        Ok(())
    }
}

/// `[frame]`: the rigid transform from the input's frame to poco's `base_link`, applied to
/// point clouds and to end-effector positions and rotations: `p_base = R · p + t`,
/// `R_base = R · R_input`. Default identity.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct FrameSection {
    /// Translation `t`, metres (applied after any unit scale).
    #[serde(default)]
    pub translation: [f64; 3],
    /// Rotation `R` as a unit quaternion `(x, y, z, w)` (normalised on load).
    #[serde(default = "identity_xyzw")]
    pub rotation_xyzw: [f64; 4],
}

pub(crate) fn identity_xyzw() -> [f64; 4] {
    [0.0, 0.0, 0.0, 1.0]
}

impl Default for FrameSection {
    fn default() -> Self {
        Self {
            translation: [0.0; 3],
            rotation_xyzw: identity_xyzw(),
        }
    }
}

impl FrameSection {
    /// The transform, or an error naming the bad key.
    pub(crate) fn isometry(&self, file: &Path) -> Result<Isometry3<f64>> {
        let bad = |message: String| ImportError::Mapping {
            file: file.to_path_buf(),
            message,
        };
        let [x, y, z, w] = self.rotation_xyzw;
        let norm = (x * x + y * y + z * z + w * w).sqrt();
        if !(norm.is_finite() && norm > 1e-9) {
            return Err(bad(format!(
                "frame.rotation_xyzw must be a non-zero finite quaternion, got {:?}",
                self.rotation_xyzw
            )));
        }
        if self.translation.iter().any(|v| !v.is_finite()) {
            return Err(bad(format!(
                "frame.translation must be finite, got {:?}",
                self.translation
            )));
        }
        let q = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
        let [tx, ty, tz] = self.translation;
        Ok(Isometry3::from_parts(Translation3::new(tx, ty, tz), q))
    }
}

/// Applies the frame to a point (f32 in, f32 out, computed in f64).
pub(crate) fn transform_point(frame: &Isometry3<f64>, p: [f64; 3]) -> [f32; 3] {
    let q = frame * Point3::new(p[0], p[1], p[2]);
    [q.x as f32, q.y as f32, q.z as f32]
}

/// Applies the frame's rotation to an orientation and returns poco's 6-D representation.
pub(crate) fn transform_rotation(frame: &Isometry3<f64>, q: &UnitQuaternion<f64>) -> [f32; 6] {
    poco_types::rotation::quat_to_6d(&(frame.rotation * q)).map(|v| v as f32)
}

/// The 6-D representation of the identity rotation.
pub(crate) const IDENTITY_6D: [f32; 6] = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0];

/// A unit quaternion from `(x, y, z, w)` values, or why not.
pub(crate) fn unit_quaternion(xyzw: [f64; 4]) -> Result<UnitQuaternion<f64>, String> {
    let [x, y, z, w] = xyzw;
    let norm = (x * x + y * y + z * z + w * w).sqrt();
    if !(norm.is_finite() && norm > 1e-6) {
        return Err(format!("quaternion {xyzw:?} is zero or not finite"));
    }
    Ok(UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)))
}

/// A rotation from poco's 6-D representation (Gram–Schmidt), or why not.
pub(crate) fn rotation_from_6d(d: [f64; 6]) -> Result<UnitQuaternion<f64>, String> {
    poco_types::rotation::quat_from_6d(&d).map_err(|e| e.to_string())
}

/// `[tactile]` for inputs without touch: the geometry of the placeholder frames written in place
/// of tactile readings (every image a constant grey, every marker at rest), so the episodes fit
/// poco's format. Policies that read touch must not be trained on them; the episodes carry
/// `extra.tactile = "placeholder"` and `poco inspect` shows it. Defaults: a 1 × 1 image and one
/// marker on a 1 × 1 mm gel.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PlaceholderTactile {
    /// Image width and height, pixels. Default 1.
    #[serde(default = "one")]
    pub image_size: usize,
    /// Marker rows and columns. Default 1.
    #[serde(default = "one")]
    pub markers: usize,
    /// Grey value of the images, in `[0, 1]`. Default 0.
    #[serde(default)]
    pub value: f32,
}

fn one() -> usize {
    1
}

impl Default for PlaceholderTactile {
    fn default() -> Self {
        Self {
            image_size: 1,
            markers: 1,
            value: 0.0,
        }
    }
}

impl PlaceholderTactile {
    pub(crate) fn check(&self, file: &Path) -> Result<()> {
        if self.image_size == 0 || self.markers == 0 || !(0.0..=1.0).contains(&self.value) {
            return Err(ImportError::Mapping {
                file: file.to_path_buf(),
                message: format!(
                    "tactile: image_size and markers must be at least 1 and value in [0, 1], \
                     got {}, {}, {}",
                    self.image_size, self.markers, self.value
                ),
            });
        }
        Ok(())
    }

    /// The sensor geometry.
    pub(crate) fn spec(&self) -> SensorSpec {
        SensorSpec {
            gel_width_mm: self.markers as f32,
            gel_height_mm: self.markers as f32,
            image_width: self.image_size,
            image_height: self.image_size,
            marker_rows: self.markers,
            marker_cols: self.markers,
        }
    }

    /// One placeholder frame.
    pub(crate) fn frame(&self) -> TactileFrame {
        let spec = self.spec();
        let reference: Vec<[f32; 2]> = (0..spec.markers())
            .map(|k| {
                let (r, c) = (k / spec.marker_cols, k % spec.marker_cols);
                [c as f32 + 0.5, r as f32 + 0.5]
            })
            .collect();
        let reading = TactileReading {
            image: TactileImage::filled(spec.image_width, spec.image_height, self.value),
            markers: MarkerField {
                rows: spec.marker_rows,
                cols: spec.marker_cols,
                current: reference.clone(),
                reference,
            },
        };
        TactileFrame {
            left: reading.clone(),
            right: reading,
        }
    }
}

/// Reads and parses a mapping file; the TOML parser's message names an unknown key.
pub(crate) fn read_mapping<T: serde::de::DeserializeOwned>(file: &Path) -> Result<T> {
    let text = std::fs::read_to_string(file).map_err(|e| ImportError::Mapping {
        file: file.to_path_buf(),
        message: format!("cannot read the mapping: {e}"),
    })?;
    toml::from_str(&text).map_err(|e| ImportError::Mapping {
        file: file.to_path_buf(),
        message: format!("invalid mapping: {e}"),
    })
}

/// Refuses an existing output unless `overwrite` (the writer replaces it atomically at the end).
pub(crate) fn check_output(out: &Path, overwrite: bool) -> Result<()> {
    if out.exists() && !overwrite {
        return Err(ImportError::Output {
            file: out.to_path_buf(),
            message: "exists; pass --overwrite to replace it".into(),
        });
    }
    Ok(())
}

/// The `extra` map of imported episodes: where they came from.
pub(crate) fn provenance(
    importer: &str,
    input: &Path,
    placeholder_tactile: bool,
) -> BTreeMap<String, String> {
    let mut extra = BTreeMap::from([
        ("imported_by".to_string(), format!("poco import {importer}")),
        (
            "imported_from".to_string(),
            input
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
        ),
    ]);
    if placeholder_tactile {
        extra.insert("tactile".to_string(), "placeholder".to_string());
    }
    extra
}
