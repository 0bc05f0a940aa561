//! The point-cloud type shared by the simulator, the data files and the encoders.

/// A point cloud: `N` points in metres, in whatever frame the producer states (poco's cameras
/// produce clouds in the robot's `base_link` frame), optionally with an RGB colour per point.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointCloud {
    /// XYZ coordinates of each point, metres.
    pub points: Vec<[f32; 3]>,
    /// RGB colour of each point in `[0, 1]`, when the producer has colour; same length as `points`.
    pub colors: Option<Vec<[f32; 3]>>,
}

impl PointCloud {
    /// A cloud of XYZ points without colour.
    pub fn from_points(points: Vec<[f32; 3]>) -> Self {
        Self {
            points,
            colors: None,
        }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether the cloud has no points.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
}
