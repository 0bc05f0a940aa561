//! What one visuotactile fingertip sensor reports at one instant, and the sensor's geometry.
//!
//! Conventions (shared by the simulator, the data files and the encoders):
//! - the tactile image is `[3, h, w]` (channel-major, RGB) with values in `[0, 1]`;
//! - marker positions are in millimetres in the gel plane, `u` along the image width (left to
//!   right), `v` along the image height (top to bottom), origin at the gel's top-left corner;
//! - markers are stored row-major, `rows × cols` of them (11 × 11 in PoCoDP3).

/// Which finger of the two-finger gripper a sensor sits on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Finger {
    /// The left finger (as seen from behind the gripper, fingers pointing away).
    Left,
    /// The right finger.
    Right,
}

/// Geometry and resolution of one visuotactile sensor (serialised as-is into data files'
/// metadata and run directories).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SensorSpec {
    /// Width of the gel area seen by the camera, millimetres (along image `u`).
    pub gel_width_mm: f32,
    /// Height of the gel area seen by the camera, millimetres (along image `v`).
    pub gel_height_mm: f32,
    /// Image width in pixels.
    pub image_width: usize,
    /// Image height in pixels.
    pub image_height: usize,
    /// Marker rows (along `v`).
    pub marker_rows: usize,
    /// Marker columns (along `u`).
    pub marker_cols: usize,
}

impl SensorSpec {
    /// Markers per finger (`marker_rows · marker_cols`).
    pub fn markers(&self) -> usize {
        self.marker_rows * self.marker_cols
    }
}

/// A tactile image `[3, height, width]`, channel-major, values in `[0, 1]`.
#[derive(Clone, Debug, PartialEq)]
pub struct TactileImage {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `3 · height · width` values, channel-major (all of R, then G, then B), row-major inside.
    pub data: Vec<f32>,
}

impl TactileImage {
    /// An image of the given size filled with one grey value.
    pub fn filled(width: usize, height: usize, value: f32) -> Self {
        Self {
            width,
            height,
            data: vec![value; 3 * width * height],
        }
    }

    /// Whether `data` has exactly `3 · height · width` values.
    pub fn is_consistent(&self) -> bool {
        self.data.len() == 3 * self.width * self.height
    }
}

/// The marker array on one gel: each marker's undeformed (reference) and current position.
#[derive(Clone, Debug, PartialEq)]
pub struct MarkerField {
    /// Marker rows.
    pub rows: usize,
    /// Marker columns.
    pub cols: usize,
    /// Undeformed positions `(u, v)` in millimetres, row-major, `rows · cols` of them.
    pub reference: Vec<[f32; 2]>,
    /// Current (displaced) positions `(u, v)` in millimetres, same order as `reference`.
    pub current: Vec<[f32; 2]>,
}

impl MarkerField {
    /// Whether both position lists have exactly `rows · cols` entries.
    pub fn is_consistent(&self) -> bool {
        let n = self.rows * self.cols;
        self.reference.len() == n && self.current.len() == n
    }
}

/// One sensor's reading at one instant: the tactile image and the marker field.
#[derive(Clone, Debug, PartialEq)]
pub struct TactileReading {
    /// The tactile image.
    pub image: TactileImage,
    /// The marker field.
    pub markers: MarkerField,
}

/// Both fingertip sensors' readings at one instant.
#[derive(Clone, Debug, PartialEq)]
pub struct TactileFrame {
    /// The left finger's sensor.
    pub left: TactileReading,
    /// The right finger's sensor.
    pub right: TactileReading,
}

impl TactileFrame {
    /// The reading of one finger.
    pub fn finger(&self, finger: Finger) -> &TactileReading {
        match finger {
            Finger::Left => &self.left,
            Finger::Right => &self.right,
        }
    }
}
