//! # poco-types
//!
//! The types every layer of poco shares, and the small geometry that goes with them, in one
//! crate with no numeric or simulation dependencies (nalgebra, serde and thiserror only), so
//! that the simulator and the data files depend on types, not on the learning crates:
//!
//! - the records ([`Observation`], [`Action`], [`RobotState`], [`Wrench`], [`Privileged`],
//!   [`ObjectPose`], [`RgbImage`], [`Step`], [`PoseSample`]) the simulator produces, MCAP files store and the
//!   training pipeline reads;
//! - the point cloud ([`PointCloud`]) and its geometry: depth-image back-projection through a
//!   pinhole camera ([`PinholeCamera::backproject`]), [`crop`] to a workspace box ([`Aabb`]),
//!   poco's one farthest point sampling ([`farthest_point_indices`], [`farthest_point_sample`]),
//!   seeded random sampling and reported zero-padding (PoCoDP3 paper, Sec. III-A; docs/tasks.md,
//!   "Point clouds");
//! - the tactile observation ([`TactileFrame`]: per finger a [`TactileImage`] `[3, h, w]` and a
//!   [`MarkerField`]) and the sensor geometry [`SensorSpec`] (serde);
//! - [`Rng`], poco's one seeded random number generator;
//! - [`rotation`]: poco's one set of rotation maps — the quaternion log map of eq. 3 (half
//!   angle), the continuous 6-D rotation representation, the 6-D pose vector `[t; log q]` and
//!   swing–twist removal (docs/methods.md §5).
//!
//! The crates above re-export what they use (`poco_pointcloud::PointCloud`,
//! `poco_tactile::TactileFrame`, `poco_data::Observation`, `poco_tensor::Rng`, …), so either
//! path names the same type.
//!
//! ```
//! use nalgebra::Isometry3;
//! use poco_types::*;
//!
//! let camera = PinholeCamera {
//!     intrinsics: PinholeIntrinsics::from_fov(8, 8, 1.0)?,
//!     camera_to_base: Isometry3::identity(),
//! };
//! let depth = DepthImage { width: 8, height: 8, depth: vec![1.0; 64], kind: DepthKind::ZDepth };
//! let cloud = camera.backproject(&depth)?;
//! let inside = crop(&cloud, &Aabb::new([-0.2, -0.2, 0.0], [0.2, 0.2, 2.0])?)?;
//! let sampled = farthest_point_sample(&inside, 16, FpsStart::First)?;
//! assert_eq!(sampled.cloud.len(), 16);
//! println!("padded {} points", sampled.padded); // never silent
//! # Ok::<(), CloudError>(())
//! ```
#![deny(missing_docs)]

mod cloud;
mod error;
mod record;
pub mod rng;
pub mod rotation;
mod tactile;

pub use cloud::PointCloud;
pub use cloud::crop::{Aabb, crop};
pub use cloud::depth::{DepthImage, DepthKind, PinholeCamera, PinholeIntrinsics};
pub use cloud::sampling::{
    FpsStart, Sampled, farthest_point_indices, farthest_point_sample, pad_with_zeros, random_sample,
};
pub use error::{CloudError, RotationError};
pub use record::{
    ACTION_DIM, Action, ObjectPose, Observation, PoseSample, Privileged, RgbImage, RobotState,
    STATE_DIM, Step, Wrench,
};
pub use rng::Rng;
pub use tactile::{Finger, MarkerField, SensorSpec, TactileFrame, TactileImage, TactileReading};
