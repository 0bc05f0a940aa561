//! Back-projection of a depth image through a pinhole camera into a point cloud in the robot's
//! base frame.
//!
//! Camera convention (OpenCV's optical frame): `x` to the right of the image, `y` down the
//! image, `z` forward along the optical axis. Pixel `(u, v)` is column `u`, row `v`, and integer
//! coordinates are pixel centres, so the ray of pixel `(u, v)` passes through
//! `((u − cx)/fx, (v − cy)/fy, 1)` in the camera frame.

use nalgebra::{Isometry3, Point3, Vector3};

use super::PointCloud;
use crate::error::CloudError;

type Result<T> = std::result::Result<T, CloudError>;

/// Pinhole intrinsics in pixels.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PinholeIntrinsics {
    /// Focal length along `u`, pixels.
    pub fx: f64,
    /// Focal length along `v`, pixels.
    pub fy: f64,
    /// Principal point `u`, pixels.
    pub cx: f64,
    /// Principal point `v`, pixels.
    pub cy: f64,
}

impl PinholeIntrinsics {
    /// Intrinsics of an ideal camera of `width × height` pixels and vertical field of view
    /// `fov_y` (radians), square pixels, principal point at the image centre
    /// (`cx = (width − 1)/2`, `cy = (height − 1)/2` under the pixel-centre convention).
    pub fn from_fov(width: usize, height: usize, fov_y: f64) -> Result<Self> {
        if width == 0 || height == 0 || !(fov_y > 0.0 && fov_y < std::f64::consts::PI) {
            return Err(CloudError::InvalidParameter {
                what: "camera",
                reason: format!(
                    "need a non-empty image and 0 < fov_y < π, got {width}×{height}, fov_y {fov_y}"
                ),
            });
        }
        let f = 0.5 * height as f64 / (0.5 * fov_y).tan();
        Ok(Self {
            fx: f,
            fy: f,
            cx: 0.5 * (width as f64 - 1.0),
            cy: 0.5 * (height as f64 - 1.0),
        })
    }

    /// Checks that all values are finite and the focal lengths positive.
    pub fn validate(&self) -> Result<()> {
        let ok = [self.fx, self.fy, self.cx, self.cy]
            .iter()
            .all(|x| x.is_finite())
            && self.fx > 0.0
            && self.fy > 0.0;
        if ok {
            Ok(())
        } else {
            Err(CloudError::InvalidParameter {
                what: "pinhole intrinsics",
                reason: format!("need finite values and fx, fy > 0, got {self:?}"),
            })
        }
    }
}

/// What a depth value measures.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DepthKind {
    /// Distance along the optical axis (`z` in the camera frame), as RGB-D cameras report.
    #[default]
    ZDepth,
    /// Distance from the camera centre along the pixel's ray, as a ray caster returns.
    RayDistance,
}

/// A depth image, row-major, metres. Values that are zero, negative or not finite mean
/// "no return" and produce no point.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthImage {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `width · height` depth values, row after row.
    pub depth: Vec<f32>,
    /// What each value measures.
    pub kind: DepthKind,
}

/// A pinhole camera placed in the robot's base frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PinholeCamera {
    /// Intrinsics in pixels.
    pub intrinsics: PinholeIntrinsics,
    /// Pose of the camera's optical frame in the base frame (maps camera coordinates to base
    /// coordinates).
    pub camera_to_base: Isometry3<f64>,
}

impl PinholeCamera {
    /// The unit ray direction of pixel `(u, v)` in the camera frame.
    pub fn ray_in_camera(&self, u: f64, v: f64) -> Vector3<f64> {
        let k = &self.intrinsics;
        Vector3::new((u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0).normalize()
    }

    /// The ray of pixel `(u, v)` in the base frame: `(origin, unit direction)`. A renderer that
    /// casts these rays and stores the hit distance produces a [`DepthKind::RayDistance`] image
    /// that [`PinholeCamera::backproject`] inverts exactly.
    pub fn ray_in_base(&self, u: f64, v: f64) -> (Point3<f64>, Vector3<f64>) {
        let origin = self.camera_to_base.transform_point(&Point3::origin());
        let dir = self
            .camera_to_base
            .transform_vector(&self.ray_in_camera(u, v));
        (origin, dir)
    }

    /// Back-projects every valid pixel of `depth` into the base frame. Points come in pixel
    /// order (row-major); invalid pixels are skipped.
    ///
    /// ```
    /// use nalgebra::Isometry3;
    /// use poco_types::{DepthImage, DepthKind, PinholeCamera, PinholeIntrinsics};
    /// let cam = PinholeCamera {
    ///     intrinsics: PinholeIntrinsics { fx: 1.0, fy: 1.0, cx: 0.0, cy: 0.0 },
    ///     camera_to_base: Isometry3::identity(),
    /// };
    /// let depth = DepthImage { width: 2, height: 1, depth: vec![2.0, 0.0], kind: DepthKind::ZDepth };
    /// let cloud = cam.backproject(&depth).unwrap();
    /// assert_eq!(cloud.points, vec![[0.0, 0.0, 2.0]]); // the zero pixel is "no return"
    /// ```
    pub fn backproject(&self, depth: &DepthImage) -> Result<PointCloud> {
        let (points, _) = self.backproject_pixels(depth)?;
        Ok(PointCloud::from_points(points))
    }

    /// Back-projects `depth` and attaches each pixel's colour from `rgb` (row-major, one RGB
    /// triple in `[0, 1]` per pixel, same size as the depth image).
    pub fn backproject_with_colors(
        &self,
        depth: &DepthImage,
        rgb: &[[f32; 3]],
    ) -> Result<PointCloud> {
        let n = depth.width * depth.height;
        if rgb.len() != n {
            return Err(CloudError::ImageShape {
                what: "colour image",
                width: depth.width,
                height: depth.height,
                expected: n,
                got: rgb.len(),
            });
        }
        let (points, pixels) = self.backproject_pixels(depth)?;
        let colors = pixels.iter().map(|&i| rgb[i]).collect();
        PointCloud::with_colors(points, colors)
    }

    fn backproject_pixels(&self, depth: &DepthImage) -> Result<(Vec<[f32; 3]>, Vec<usize>)> {
        self.intrinsics.validate()?;
        let n = depth.width * depth.height;
        if depth.depth.len() != n {
            return Err(CloudError::ImageShape {
                what: "depth image",
                width: depth.width,
                height: depth.height,
                expected: n,
                got: depth.depth.len(),
            });
        }
        let k = &self.intrinsics;
        let mut points = Vec::with_capacity(n);
        let mut pixels = Vec::with_capacity(n);
        for v in 0..depth.height {
            for u in 0..depth.width {
                let i = v * depth.width + u;
                let d = depth.depth[i];
                if !(d.is_finite() && d > 0.0) {
                    continue;
                }
                let x = (u as f64 - k.cx) / k.fx;
                let y = (v as f64 - k.cy) / k.fy;
                let z = match depth.kind {
                    DepthKind::ZDepth => d as f64,
                    DepthKind::RayDistance => d as f64 / (x * x + y * y + 1.0).sqrt(),
                };
                let p = self
                    .camera_to_base
                    .transform_point(&Point3::new(x * z, y * z, z));
                points.push([p.x as f32, p.y as f32, p.z as f32]);
                pixels.push(i);
            }
        }
        Ok((points, pixels))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    /// A camera with intrinsics `k` at `translation`, turned by the Euler angles `euler`.
    fn camera(k: PinholeIntrinsics, translation: [f64; 3], euler: [f64; 3]) -> PinholeCamera {
        PinholeCamera {
            intrinsics: k,
            camera_to_base: Isometry3::from_parts(
                Translation3::new(translation[0], translation[1], translation[2]),
                UnitQuaternion::from_euler_angles(euler[0], euler[1], euler[2]),
            ),
        }
    }

    /// A `width × height` image of `background` but for `value` at pixel `(u, v)`.
    fn one_pixel(
        (width, height): (usize, usize),
        background: f32,
        (u, v): (usize, usize),
        value: f32,
        kind: DepthKind,
    ) -> DepthImage {
        let mut depth = vec![background; width * height];
        depth[v * width + u] = value;
        DepthImage {
            width,
            height,
            depth,
            kind,
        }
    }

    /// Fails unless `p` lies within 1e-6 of `expected` on every axis.
    fn assert_near(p: [f32; 3], expected: Point3<f64>) {
        assert!((p[0] as f64 - expected.x).abs() < 1e-6);
        assert!((p[1] as f64 - expected.y).abs() < 1e-6);
        assert!((p[2] as f64 - expected.z).abs() < 1e-6);
    }

    #[test]
    fn backprojection_inverts_projection_with_extrinsic() {
        let k = PinholeIntrinsics {
            fx: 80.0,
            fy: 70.0,
            cx: 31.5,
            cy: 23.5,
        };
        let cam = camera(k, [0.4, -0.2, 0.9], [2.5, 0.1, -0.7]);
        // A base-frame point projected by hand into pixel (u, v) with depth z must come back.
        let (u, v, z) = (10usize, 7usize, 1.25f64);
        let cam_pt = Point3::new(
            (u as f64 - k.cx) / k.fx * z,
            (v as f64 - k.cy) / k.fy * z,
            z,
        );
        let expected = cam.camera_to_base.transform_point(&cam_pt);
        let img = one_pixel((64, 48), 0.0, (u, v), z as f32, DepthKind::ZDepth);
        let cloud = cam.backproject(&img).unwrap();
        assert_eq!(cloud.len(), 1);
        assert_near(cloud.points[0], expected);
    }

    #[test]
    fn ray_distance_depth_lands_on_the_cast_ray() {
        let k = PinholeIntrinsics::from_fov(32, 24, 1.0).unwrap();
        let cam = camera(k, [0.1, 0.2, 0.3], [0.3, -0.4, 1.1]);
        let (u, v, r) = (3usize, 20usize, 0.8f64);
        let (o, d) = cam.ray_in_base(u as f64, v as f64);
        let hit = o + d * r;
        let img = one_pixel((32, 24), f32::NAN, (u, v), r as f32, DepthKind::RayDistance);
        assert_near(cam.backproject(&img).unwrap().points[0], hit);
    }

    #[test]
    fn backprojection_keeps_colors_and_rejects_bad_shapes() {
        let cam = PinholeCamera {
            intrinsics: PinholeIntrinsics {
                fx: 1.0,
                fy: 1.0,
                cx: 0.0,
                cy: 0.0,
            },
            camera_to_base: Isometry3::identity(),
        };
        let img = DepthImage {
            width: 2,
            height: 1,
            depth: vec![0.0, 1.0],
            kind: DepthKind::ZDepth,
        };
        let c = cam
            .backproject_with_colors(&img, &[[0.1; 3], [0.9; 3]])
            .unwrap();
        assert_eq!(c.points, vec![[1.0, 0.0, 1.0]]);
        assert_eq!(c.colors.unwrap(), vec![[0.9; 3]]);
        assert!(cam.backproject_with_colors(&img, &[[0.1; 3]]).is_err());
        let bad = DepthImage {
            width: 3,
            height: 1,
            depth: vec![1.0],
            kind: DepthKind::ZDepth,
        };
        assert!(matches!(
            cam.backproject(&bad),
            Err(CloudError::ImageShape { .. })
        ));
        let bad_k = PinholeCamera {
            intrinsics: PinholeIntrinsics {
                fx: 0.0,
                fy: 1.0,
                cx: 0.0,
                cy: 0.0,
            },
            ..cam
        };
        assert!(bad_k.backproject(&img).is_err());
    }
}
