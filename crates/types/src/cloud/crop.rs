//! Axis-aligned cropping of a cloud to a workspace box.

use super::PointCloud;
use crate::error::CloudError;

type Result<T> = std::result::Result<T, CloudError>;

/// An axis-aligned box `[min, max]` (metres, in the cloud's frame), bounds inclusive.
///
/// DP3's wrappers crop every cloud to such a box before sampling (docs/design.md §3), e.g.
/// MetaWorld's `min [−0.5, −1.5, −0.795], max [1, −0.4, 100]`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Aabb {
    /// Lower corner `(x, y, z)`.
    pub min: [f32; 3],
    /// Upper corner `(x, y, z)`.
    pub max: [f32; 3],
}

impl Aabb {
    /// A box from its corners; fails when a bound is not finite or `min > max` on some axis.
    pub fn new(min: [f32; 3], max: [f32; 3]) -> Result<Self> {
        let b = Self { min, max };
        b.validate()?;
        Ok(b)
    }

    /// Checks that the bounds are finite and ordered.
    pub fn validate(&self) -> Result<()> {
        for axis in 0..3 {
            let (lo, hi) = (self.min[axis], self.max[axis]);
            if !lo.is_finite() || !hi.is_finite() || lo > hi {
                return Err(CloudError::InvalidParameter {
                    what: "crop box",
                    reason: format!(
                        "axis {axis}: min {lo} and max {hi} must be finite with min ≤ max"
                    ),
                });
            }
        }
        Ok(())
    }

    /// Whether `p` lies inside the box (bounds included). NaN coordinates are never inside.
    pub fn contains(&self, p: &[f32; 3]) -> bool {
        (0..3).all(|a| p[a] >= self.min[a] && p[a] <= self.max[a])
    }
}

/// The points of `cloud` inside `bounds` (colours kept), in their original order.
///
/// Points with a NaN coordinate are dropped, so cropping also cleans a back-projected cloud.
///
/// ```
/// use poco_types::{crop, Aabb, PointCloud};
/// let cloud = PointCloud::from_points(vec![[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]]);
/// let inside = crop(&cloud, &Aabb::new([-1.0; 3], [1.0; 3]).unwrap()).unwrap();
/// assert_eq!(inside.points, vec![[0.0, 0.0, 0.0]]);
/// ```
pub fn crop(cloud: &PointCloud, bounds: &Aabb) -> Result<PointCloud> {
    bounds.validate()?;
    cloud.check_lengths()?;
    let keep: Vec<usize> = (0..cloud.len())
        .filter(|&i| bounds.contains(&cloud.points[i]))
        .collect();
    cloud.select(&keep)
}
