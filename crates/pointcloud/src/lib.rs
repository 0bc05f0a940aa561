//! # poco-pointcloud
//!
//! Point clouds for 3D policies (PoCoDP3 paper, Sec. III-A; docs/tasks.md, "Point clouds"):
//! the geometry of poco-types re-exported (cropping to a workspace box, farthest point
//! sampling, seeded random downsampling, zero-padding that is reported, depth-image
//! back-projection through a pinhole camera), per-axis normalisation, and the DP3 point-cloud
//! encoder [`PointNetEncoder`] (XYZ and XYZRGB, DP3's parameter names)
//! behind the [`PointCloudEncoder`] trait, with DP3's [`StateMlp`].
//!
//! The camera pipeline of poco's simulator is: depth image → [`PinholeCamera::backproject`] →
//! [`crop`] to the workspace → [`farthest_point_sample`] to `Np` points.
//!
//! ```
//! use nalgebra::Isometry3;
//! use poco_pointcloud::*;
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
//! # Ok::<(), PointCloudError>(())
//! ```
#![deny(missing_docs)]

mod config;
mod encoder;
mod error;
mod normalize;

pub use config::{
    PointCloudCapabilities, PointCloudConfig, PointCloudEncoderFactory, point_cloud_encoders,
    register_point_cloud_encoder,
};
pub use encoder::{
    PointCloudEncoder, PointNetConfig, PointNetEncoder, PointNetVariant, StateMlp, clouds_to_tensor,
};
pub use error::{PointCloudError, Result};
pub use normalize::{AxisNormalizer, RANGE_EPS};
// The point cloud and its geometry live in poco-types (the simulator and the data files use
// them without the encoders); re-exported so `poco_pointcloud::PointCloud` names the same type.
pub use poco_types::{
    Aabb, CloudError, DepthImage, DepthKind, FpsStart, PinholeCamera, PinholeIntrinsics,
    PointCloud, Sampled, crop, farthest_point_indices, farthest_point_sample, pad_with_zeros,
    random_sample,
};
