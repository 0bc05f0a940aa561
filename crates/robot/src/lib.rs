//! # poco-robot
//!
//! Robots described in URDF: kinematic trees, forward kinematics, geometric Jacobians and inverse
//! kinematics solved as a small quadratic programme per iteration (clarabel), with a UR5 (CB3) and a
//! two-finger gripper carrying visuotactile pads shipped as assets.
#![deny(missing_docs)]
