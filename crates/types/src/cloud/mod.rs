//! The point-cloud type shared by the simulator, the data files and the encoders, and its
//! geometry: depth back-projection, cropping and sampling.

pub(crate) mod crop;
pub(crate) mod depth;
mod fps;
pub(crate) mod sampling;

use crate::error::CloudError;

type Result<T> = std::result::Result<T, CloudError>;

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

    /// A cloud of XYZ points with one RGB colour each.
    ///
    /// ```
    /// use poco_types::PointCloud;
    /// let cloud = PointCloud::with_colors(vec![[0.0; 3]], vec![[1.0, 0.0, 0.0]]).unwrap();
    /// assert_eq!(cloud.len(), 1);
    /// assert!(PointCloud::with_colors(vec![[0.0; 3]], vec![]).is_err());
    /// ```
    pub fn with_colors(points: Vec<[f32; 3]>, colors: Vec<[f32; 3]>) -> Result<Self> {
        let cloud = Self {
            points,
            colors: Some(colors),
        };
        cloud.check_lengths()?;
        Ok(cloud)
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether the cloud has no points.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Whether the cloud carries a colour per point.
    pub fn has_colors(&self) -> bool {
        self.colors.is_some()
    }

    /// Checks that the colour list (if any) has one entry per point.
    pub fn check_lengths(&self) -> Result<()> {
        if let Some(colors) = &self.colors
            && colors.len() != self.points.len()
        {
            return Err(CloudError::LengthMismatch {
                what: "colors",
                expected: self.points.len(),
                got: colors.len(),
            });
        }
        Ok(())
    }

    /// Checks lengths and that every coordinate and colour is finite.
    pub fn validate(&self) -> Result<()> {
        self.check_lengths()?;
        if let Some(index) = self
            .points
            .iter()
            .position(|p| !p.iter().all(|x| x.is_finite()))
        {
            return Err(CloudError::NonFinite {
                what: "point",
                index,
                value: self.points[index],
            });
        }
        if let Some(colors) = &self.colors
            && let Some(index) = colors.iter().position(|c| !c.iter().all(|x| x.is_finite()))
        {
            return Err(CloudError::NonFinite {
                what: "colour",
                index,
                value: colors[index],
            });
        }
        Ok(())
    }

    /// The points at `indices`, in that order (colours follow their points).
    pub fn select(&self, indices: &[usize]) -> Result<Self> {
        self.check_lengths()?;
        if let Some(&index) = indices.iter().find(|&&i| i >= self.points.len()) {
            return Err(CloudError::IndexOutOfRange {
                what: "selection",
                index,
                len: self.points.len(),
            });
        }
        Ok(Self {
            points: indices.iter().map(|&i| self.points[i]).collect(),
            colors: self
                .colors
                .as_ref()
                .map(|c| indices.iter().map(|&i| c[i]).collect()),
        })
    }

    /// The coordinates as one row-major `[N, 3]` buffer, the layout the encoders take.
    pub fn xyz_flat(&self) -> Vec<f32> {
        self.points.iter().flatten().copied().collect()
    }

    /// Coordinates and colours as one row-major `[N, 6]` buffer (`x y z r g b` per point);
    /// `None` when the cloud has no colours or their count is wrong.
    pub fn xyzrgb_flat(&self) -> Option<Vec<f32>> {
        let colors = self.colors.as_ref()?;
        if colors.len() != self.points.len() {
            return None;
        }
        let mut out = Vec::with_capacity(6 * self.points.len());
        for (p, c) in self.points.iter().zip(colors) {
            out.extend_from_slice(p);
            out.extend_from_slice(c);
        }
        Some(out)
    }
}
