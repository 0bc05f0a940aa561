//! # poco-data
//!
//! The observation, action and episode records shared by the simulator and the training
//! pipeline, and their storage in MCAP (the ROS 2 default bag format): one channel per stream,
//! validated on reading.
#![deny(missing_docs)]

mod record;

pub use record::{
    ACTION_DIM, Action, ObjectPose, Observation, Privileged, RgbImage, RobotState, STATE_DIM, Step,
};
