//! Per-axis min–max normalisation of point coordinates to `[−1, 1]`, as DP3's
//! `LinearNormalizer` in `limits` mode does for `point_cloud` (one scale per x/y/z over all
//! points of all training clouds).

use crate::error::{PointCloudError, Result};
use poco_types::PointCloud;

/// Axes whose range is below this are only shifted, not scaled (DP's `range_eps`).
pub const RANGE_EPS: f32 = 1e-4;

/// An affine map per axis, `normalised = raw · scale + offset`.
///
/// Fitted with [`AxisNormalizer::fit`]: each axis's `[min, max]` maps to `[−1, 1]`; an axis whose
/// range is below [`RANGE_EPS`] gets `scale = 1` and `offset = −min` (so its constant value maps
/// to 0), exactly as DP/DP3's normaliser.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxisNormalizer {
    /// Multiplier per axis.
    pub scale: [f32; 3],
    /// Offset per axis, added after scaling.
    pub offset: [f32; 3],
}

impl AxisNormalizer {
    /// Fits the per-axis limits over every point of every cloud given.
    ///
    /// ```
    /// use poco_pointcloud::{AxisNormalizer, PointCloud};
    /// let cloud = PointCloud::from_points(vec![[0.0, 2.0, 5.0], [1.0, 4.0, 5.0]]);
    /// let norm = AxisNormalizer::fit([&cloud]).unwrap();
    /// assert_eq!(norm.apply(&[1.0, 3.0, 5.0]), [1.0, 0.0, 0.0]);
    /// ```
    pub fn fit<'a, I>(clouds: I) -> Result<Self>
    where
        I: IntoIterator<Item = &'a PointCloud>,
    {
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        let mut any = false;
        for cloud in clouds {
            cloud.validate()?;
            for p in &cloud.points {
                any = true;
                for a in 0..3 {
                    lo[a] = lo[a].min(p[a]);
                    hi[a] = hi[a].max(p[a]);
                }
            }
        }
        if !any {
            return Err(PointCloudError::EmptyFit);
        }
        let mut scale = [1.0; 3];
        let mut offset = [0.0; 3];
        for a in 0..3 {
            let range = hi[a] - lo[a];
            if range < RANGE_EPS {
                scale[a] = 1.0;
                offset[a] = -lo[a];
            } else {
                scale[a] = 2.0 / range;
                offset[a] = -1.0 - scale[a] * lo[a];
            }
        }
        Ok(Self { scale, offset })
    }

    /// Normalises one point.
    pub fn apply(&self, p: &[f32; 3]) -> [f32; 3] {
        std::array::from_fn(|a| p[a] * self.scale[a] + self.offset[a])
    }

    /// Undoes [`AxisNormalizer::apply`].
    pub fn invert(&self, p: &[f32; 3]) -> [f32; 3] {
        std::array::from_fn(|a| (p[a] - self.offset[a]) / self.scale[a])
    }

    /// Normalises every point of a cloud in place (colours untouched).
    pub fn apply_cloud(&self, cloud: &mut PointCloud) {
        for p in &mut cloud.points {
            *p = self.apply(p);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalizer_maps_limits_to_unit_interval_and_inverts() {
        let a = PointCloud::from_points(vec![[-2.0, 0.5, 1.0], [0.0, 0.5, 3.0]]);
        let b = PointCloud::from_points(vec![[2.0, 0.5, 2.0]]);
        let n = AxisNormalizer::fit([&a, &b]).unwrap();
        assert_eq!(n.apply(&[-2.0, 0.5, 1.0]), [-1.0, 0.0, -1.0]);
        assert_eq!(n.apply(&[2.0, 0.5, 3.0]), [1.0, 0.0, 1.0]);
        // The constant y axis is only shifted: scale 1.
        assert_eq!(n.scale[1], 1.0);
        assert_eq!(n.apply(&[0.0, 0.75, 2.0]), [0.0, 0.25, 0.0]);
        let p = [0.3, 0.7, 2.9];
        let back = n.invert(&n.apply(&p));
        for k in 0..3 {
            assert!((back[k] - p[k]).abs() < 1e-6);
        }
        let mut c = b.clone();
        n.apply_cloud(&mut c);
        assert_eq!(c.points[0], [1.0, 0.0, 0.0]);
    }

    #[test]
    fn normalizer_rejects_empty_and_nonfinite() {
        assert!(matches!(
            AxisNormalizer::fit([&PointCloud::default()]),
            Err(PointCloudError::EmptyFit)
        ));
        let bad = PointCloud::from_points(vec![[f32::INFINITY, 0.0, 0.0]]);
        assert!(AxisNormalizer::fit([&bad]).is_err());
    }
}
