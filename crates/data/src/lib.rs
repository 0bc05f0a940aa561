//! # poco-data
//!
//! Episode storage: demonstrations and pose-estimation sequences written to and read from MCAP
//! (the ROS 2 default bag format), one channel per stream, validated on reading.
#![deny(missing_docs)]
