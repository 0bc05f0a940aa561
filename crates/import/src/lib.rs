//! # poco-import
//!
//! Importers that turn the data people already have into poco episode files (the format
//! `poco collect` writes and `poco train` reads; docs/data.md):
//!
//! - [`zarr`]: DP3 / Diffusion Policy replay buffers (zarr format 2: `data/point_cloud`,
//!   `data/state`, `data/action`, `data/img`, `meta/episode_ends`; blosc or zstd chunks),
//!   mapped by a [`zarr::ZarrMapping`] (`poco import zarr`);
//! - [`rosbag2`]: ROS 2 bags (MCAP storage, CDR messages: poses, joint states, point clouds,
//!   images, tactile gel images and markers, wrist force/torque), aligned by header stamp to the
//!   control ticks,
//!   mapped by a [`rosbag2::RosbagMapping`] (`poco import rosbag2`).
//!
//! Both importers refuse malformed input with an [`ImportError`] naming the array or topic and
//! the problem, and write nothing on failure: the output appears only when every episode was
//! converted and written (poco-data's writer renames a temporary file at the end).
#![deny(missing_docs)]

mod cdr;
mod common;
mod error;
pub mod rosbag2;
pub mod zarr;

pub use common::{EpisodeSection, FrameSection, PlaceholderTactile};
pub use error::{ImportError, Result};
