//! What the simulator must render for a policy: the sensor sizes its config reads and the
//! [`EnvConfig`] that renders them (for recording its demonstrations and for its rollouts).

use poco_sim::EnvConfig;
use poco_sim::camera::CameraConfig;
use serde::Serialize;

use crate::config::{ImageEncoderKind, PolicyConfig};

/// Sensor sizes of recorded data (what the simulator renders).
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct SensorSizes {
    /// Points per cloud (default 512).
    pub points: usize,
    /// Tactile image height and width (default 84).
    pub tactile_size: usize,
    /// RGB image size of the front and wrist cameras; `None` records no RGB (default 84).
    pub camera_size: Option<usize>,
}

impl Default for SensorSizes {
    fn default() -> Self {
        Self {
            points: 512,
            tactile_size: 84,
            camera_size: Some(84),
        }
    }
}

impl SensorSizes {
    /// The sizes a policy config reads (cameras only for the image baseline; point count and
    /// tactile size from its sections).
    pub fn for_config(config: &PolicyConfig) -> Self {
        let mut sizes = Self {
            points: config.point_cloud.points,
            tactile_size: config.tactile.image_size,
            camera_size: None,
        };
        if config.image.encoder == ImageEncoderKind::Resnet18 {
            sizes.camera_size = Some(config.image.image_size);
        }
        if config
            .point_cloud
            .capabilities()
            .is_ok_and(|p| p.points.is_none())
        {
            sizes.points = SensorSizes::default().points;
        }
        sizes
    }

    /// The simulator settings that render these sizes (everything else at poco-sim's defaults).
    pub fn env_config(&self) -> EnvConfig {
        let mut config = EnvConfig {
            num_points: self.points,
            rgb_front: self.camera_size.map(|s| CameraConfig::front(s, s)),
            rgb_wrist: self.camera_size.map(|s| CameraConfig::wrist(s, s)),
            ..EnvConfig::default()
        };
        config.tactile = config.tactile.with_resolution(self.tactile_size);
        // poco-sim's default 64 × 64 depth image leaves ≈ 90 distinct points above the table
        // (7.6 mm per pixel on the objects): enough for the small demo clouds. Clouds of 256
        // points or more take the paper setup's 128 × 128 camera (≈ 360 points, 3.8 mm per
        // pixel), so they are not padded and the grasp target is read to a few millimetres.
        if self.points >= 256 {
            config.depth_camera = EnvConfig::paper().depth_camera;
        }
        config
    }
}

/// An [`EnvConfig`] for a policy config: what `poco eval` rolls out in.
pub fn env_config_for(config: &PolicyConfig) -> EnvConfig {
    SensorSizes::for_config(config).env_config()
}
