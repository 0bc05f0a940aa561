//! # poco-pointcloud
//!
//! Point clouds for 3D policies: cropping to a workspace box, farthest point sampling, depth-image
//! back-projection, normalisation, and the DP3 point-cloud encoder behind the `PointCloudEncoder`
//! trait (PoCoDP3 paper, Sec. III-A).
#![deny(missing_docs)]

mod cloud;

pub use cloud::PointCloud;
