//! # poco-sim
//!
//! Contact-rich manipulation tasks simulated with a rigid-body engine: the UR5 and gripper of
//! poco-robot, task objects, a ray-cast depth camera, RGB cameras, FOTS-style visuotactile
//! sensors and scripted experts, behind the `Env` and `Expert` traits.
#![deny(missing_docs)]
