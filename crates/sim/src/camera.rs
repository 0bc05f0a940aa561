//! Cameras rendered by ray casting the scene's colliders: a depth camera whose image becomes the
//! policy's point cloud (back-projected, cropped, farthest-point sampled with poco-pointcloud)
//! and RGB cameras with simple Lambertian shading for the image baseline.
//!
//! Camera frame: OpenCV's optical frame (`x` right, `y` down, `z` forward), as poco-pointcloud's
//! [`PinholeCamera`] expects.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use poco_types::RgbImage;
use poco_types::{
    Aabb, DepthImage, DepthKind, FpsStart, PinholeCamera, PinholeIntrinsics, PointCloud, crop,
};
use rapier3d::prelude::{QueryFilter, Ray};

use crate::error::{Result, invalid};
use crate::math::{Mat3, Pose, Quat, Vec3};
use crate::world::{Scene, color_of};

/// A pinhole camera's resolution, field of view and placement.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraConfig {
    /// Image width, pixels.
    pub width: usize,
    /// Image height, pixels.
    pub height: usize,
    /// Vertical field of view, degrees.
    pub fov_y_deg: f32,
    /// Eye position, metres (base frame, or TCP frame for a wrist camera).
    pub eye: [f32; 3],
    /// Point looked at (same frame as `eye`).
    pub target: [f32; 3],
    /// Up direction (same frame).
    pub up: [f32; 3],
}

impl CameraConfig {
    /// The front camera: in front of the workspace, looking back at it from above.
    pub fn front(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            fov_y_deg: 40.0,
            eye: [1.02, 0.0, 0.42],
            target: [0.47, 0.0, 0.04],
            up: [0.0, 0.0, 1.0],
        }
    }

    /// The wrist camera: on the palm, looking along the fingers (TCP frame).
    pub fn wrist(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            fov_y_deg: 75.0,
            eye: [0.055, 0.0, -0.085],
            target: [0.0, 0.0, 0.03],
            up: [1.0, 0.0, 0.0],
        }
    }

    /// Checks the ranges.
    pub fn validate(&self, field: &str) -> Result<()> {
        if self.width == 0 || self.height == 0 || self.width > 2048 || self.height > 2048 {
            return Err(invalid(
                &format!("{field}.width/height"),
                format!("must be in 1..=2048, got {}×{}", self.width, self.height),
            ));
        }
        if !(self.fov_y_deg > 1.0 && self.fov_y_deg < 170.0) {
            return Err(invalid(
                &format!("{field}.fov_y_deg"),
                "must be in (1, 170)",
            ));
        }
        let eye = Vec3::from(self.eye);
        let fwd = Vec3::from(self.target) - eye;
        if !eye.is_finite() || !fwd.is_finite() || fwd.length() < 1e-6 {
            return Err(invalid(
                &format!("{field}.eye/target"),
                "must be finite and distinct",
            ));
        }
        if fwd.normalize().cross(Vec3::from(self.up)).length() < 1e-4 {
            return Err(invalid(
                &format!("{field}.up"),
                "must not be parallel to the view direction",
            ));
        }
        Ok(())
    }

    /// The camera's optical-frame pose in the frame `eye` is given in.
    pub fn local_pose(&self) -> Pose {
        let eye = Vec3::from(self.eye);
        let z = (Vec3::from(self.target) - eye).normalize();
        let x = z.cross(Vec3::from(self.up)).normalize();
        let y = z.cross(x);
        Pose::from_parts(eye, Quat::from_mat3(&Mat3::from_cols(x, y, z)).normalize())
    }

    /// Pinhole intrinsics (square pixels, centred principal point).
    pub fn intrinsics(&self) -> Result<PinholeIntrinsics> {
        Ok(PinholeIntrinsics::from_fov(
            self.width,
            self.height,
            (self.fov_y_deg as f64).to_radians(),
        )?)
    }
}

/// poco-pointcloud's camera for a pose (base frame).
pub fn pinhole(config: &CameraConfig, pose: &Pose) -> Result<PinholeCamera> {
    let q = pose.rotation;
    let t = pose.translation;
    Ok(PinholeCamera {
        intrinsics: config.intrinsics()?,
        camera_to_base: Isometry3::from_parts(
            Translation3::new(t.x as f64, t.y as f64, t.z as f64),
            UnitQuaternion::from_quaternion(Quaternion::new(
                q.w as f64, q.x as f64, q.y as f64, q.z as f64,
            )),
        ),
    })
}

fn pixel_ray(k: &PinholeIntrinsics, pose: &Pose, u: usize, v: usize) -> Ray {
    let d = Vec3::new(
        ((u as f64 - k.cx) / k.fx) as f32,
        ((v as f64 - k.cy) / k.fy) as f32,
        1.0,
    )
    .normalize();
    Ray::new(pose.translation, pose.rotation * d)
}

/// Renders a ray-distance depth image (zero where nothing is hit within `max_range`).
pub fn render_depth(
    scene: &Scene,
    config: &CameraConfig,
    pose: &Pose,
    max_range: f32,
) -> Result<DepthImage> {
    let k = config.intrinsics()?;
    let qp = scene
        .world
        .query_pipeline_with_filter(QueryFilter::default());
    let mut depth = vec![0.0f32; config.width * config.height];
    for v in 0..config.height {
        for u in 0..config.width {
            let ray = pixel_ray(&k, pose, u, v);
            if let Some((_, toi)) = qp.cast_ray(&ray, max_range, true) {
                depth[v * config.width + u] = toi;
            }
        }
    }
    Ok(DepthImage {
        width: config.width,
        height: config.height,
        depth,
        kind: DepthKind::RayDistance,
    })
}

/// Renders an RGB image: each collider's colour under a key light plus ambient, a grey
/// backdrop where nothing is hit.
pub fn render_rgb(scene: &Scene, config: &CameraConfig, pose: &Pose) -> Result<RgbImage> {
    let k = config.intrinsics()?;
    let qp = scene
        .world
        .query_pipeline_with_filter(QueryFilter::default());
    let light = Vec3::new(0.4, -0.3, 0.87).normalize();
    let mut data = vec![0u8; config.width * config.height * 3];
    for v in 0..config.height {
        for u in 0..config.width {
            let ray = pixel_ray(&k, pose, u, v);
            let rgb = match qp.cast_ray_and_get_normal(&ray, 4.0, true) {
                Some((h, hit)) => {
                    let base = scene
                        .world
                        .colliders
                        .get(h)
                        .map(|c| color_of(c.user_data))
                        .unwrap_or([0.5; 3]);
                    let n = hit.normal;
                    let shade = 0.35 + 0.65 * n.dot(light).abs();
                    [base[0] * shade, base[1] * shade, base[2] * shade]
                }
                None => [0.78, 0.80, 0.84],
            };
            let i = (v * config.width + u) * 3;
            for c in 0..3 {
                data[i + c] = (rgb[c].clamp(0.0, 1.0) * 255.0).round() as u8;
            }
        }
    }
    Ok(RgbImage {
        width: config.width,
        height: config.height,
        data,
    })
}

/// How many points of `points` lie on (within `tolerance` metres of) each of `bodies`' colliders:
/// the census behind docs/tasks.md's points-per-object table. A point nearest to a collider of
/// no listed body (the table, the gripper) counts for none.
pub fn points_on_bodies(
    scene: &Scene,
    points: &[[f32; 3]],
    bodies: &[rapier3d::prelude::RigidBodyHandle],
    tolerance: f32,
) -> Vec<usize> {
    let qp = scene
        .world
        .query_pipeline_with_filter(QueryFilter::default());
    let mut counts = vec![0usize; bodies.len()];
    for p in points {
        let Some((handle, _)) = qp.project_point(Vec3::from(*p), tolerance, true) else {
            continue;
        };
        let parent = scene.world.colliders.get(handle).and_then(|c| c.parent());
        if let Some(i) = bodies.iter().position(|b| Some(*b) == parent) {
            counts[i] += 1;
        }
    }
    counts
}

/// Fills `points` up to `n` by repeating its points in order (a max-pooled encoder sees the same
/// set); an empty cloud becomes `n` points at the origin.
pub fn pad_by_repeating(points: &mut Vec<[f32; 3]>, n: usize) {
    let have = points.len();
    if have == 0 {
        points.resize(n, [0.0; 3]);
        return;
    }
    for i in have..n {
        let p = points[i % have];
        points.push(p);
    }
}

/// Depth render → back-projection → crop to `workspace` → farthest point sampling to `n`
/// points ([`poco_types::farthest_point_indices`]), padded by repeating points when
/// fewer remain ([`pad_by_repeating`]).
pub fn point_cloud(
    scene: &Scene,
    config: &CameraConfig,
    pose: &Pose,
    workspace: &Aabb,
    n: usize,
) -> Result<PointCloud> {
    let depth = render_depth(scene, config, pose, 4.0)?;
    let cloud = pinhole(config, pose)?.backproject(&depth)?;
    let inside = crop(&cloud, workspace)?;
    inside.validate()?;
    let take = n.min(inside.points.len());
    let indices = poco_types::farthest_point_indices(&inside.points, take, FpsStart::First)?;
    let mut points: Vec<[f32; 3]> = indices.iter().map(|&i| inside.points[i]).collect();
    pad_by_repeating(&mut points, n);
    Ok(PointCloud::from_points(points))
}
