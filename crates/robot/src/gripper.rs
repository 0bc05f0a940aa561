//! The two-finger parallel gripper of [`Robot::ur5_with_gripper`] and its tactile pads.
//!
//! # Geometry (all in the `gripper_base_link` frame, which coincides with `tool0`)
//! - z is the approach direction, pointing out of the gripper; the palm face is at z = 80 mm.
//! - Two **independent prismatic joints** (`left_finger_joint`, `right_finger_joint`; no mimic
//!   joint — command both, e.g. with [`Gripper::set_opening`]). Each finger slides along the
//!   gripper's y axis, the left finger on the +y side, the right on the −y side. Joint value
//!   `q ∈ [0, 42.5 mm]` is the distance from the centre plane y = 0 to that finger's gel surface:
//!   q = 0 closes the gripper (the two gels touch), 42.5 mm opens it fully, so the opening
//!   between the gels is `q_left + q_right` ∈ [0, 85 mm]. Velocity limit 0.1 m/s, effort 100 N.
//!   The right finger's frame is the left one turned by π about z, so both fingers share one
//!   description and both open with positive q.
//! - Each finger is a 20 × 8 × 60 mm box (x × y × z) whose inner face is recessed 4 mm behind the
//!   gel; the gel pad is a flat 12 × 16 × 4 mm box on the inside of the fingertip, its centre
//!   50 mm beyond the palm (z = 130 mm), 10 mm from the fingertip.
//! - `tcp` sits between the two gel centres: (0, 0, 130 mm), axes as `tool0`.
//!
//! # Tactile pad frames (`left_tactile_pad`, `right_tactile_pad`)
//! The frame of the sensor's camera image, at the centre of the gel surface:
//! - **z**: the outward normal of the gel surface, pointing towards the other finger (the
//!   direction the sensor's camera looks). A point of an object pressed into the gel has z < 0;
//!   its indentation depth is −z. The gel body occupies −4 mm ≤ z ≤ 0 (the pad's collision box).
//! - **x = image u** (along the image width, left to right) and **y = image v** (along the image
//!   height, top to bottom), a right-handed camera frame (x right, y down, z forward). v points
//!   along the finger towards the fingertip (gripper +z); u is gripper +x on the left pad and
//!   gripper −x on the right pad (the two sensors face each other).
//! - The gel is FOTS-sized: 12 mm along u × 16 mm along v (FOTS images 240 × 320 px at
//!   19.58 px/mm, i.e. 12.26 × 16.34 mm). poco-tactile's marker coordinates (millimetres from
//!   the gel's top-left corner) map to pad coordinates as x = u − 6 mm, y = v − 8 mm.

use crate::error::RobotError;
use crate::model::{JointId, LinkId};
use crate::robot::Robot;

/// Name of the left finger's prismatic joint.
pub const LEFT_FINGER_JOINT: &str = "left_finger_joint";
/// Name of the right finger's prismatic joint.
pub const RIGHT_FINGER_JOINT: &str = "right_finger_joint";
/// Name of the tool-centre-point frame between the gels.
pub const TCP_LINK: &str = "tcp";
/// Name of the left tactile pad frame.
pub const LEFT_PAD_LINK: &str = "left_tactile_pad";
/// Name of the right tactile pad frame.
pub const RIGHT_PAD_LINK: &str = "right_tactile_pad";
/// Name of the gripper body link (fixed to `tool0`).
pub const GRIPPER_BASE_LINK: &str = "gripper_base_link";

/// Travel of each finger, m (joint range `[0, FINGER_STROKE]`).
pub const FINGER_STROKE: f64 = 0.0425;
/// Widest opening between the two gels, m.
pub const MAX_OPENING: f64 = 2.0 * FINGER_STROKE;
/// Gel width along the image u axis (pad x), m.
pub const GEL_WIDTH: f64 = 0.012;
/// Gel height along the image v axis (pad y), m.
pub const GEL_HEIGHT: f64 = 0.016;
/// Gel thickness along the pad normal, m.
pub const GEL_THICKNESS: f64 = 0.004;
/// Distance from `tool0` to `tcp` along the approach axis, m.
pub const TCP_OFFSET: f64 = 0.13;

/// Handles to the gripper's joints and frames in a robot that carries it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Gripper {
    /// The left finger joint.
    pub left_finger: JointId,
    /// The right finger joint.
    pub right_finger: JointId,
    /// Configuration index of the left finger.
    pub left_index: usize,
    /// Configuration index of the right finger.
    pub right_index: usize,
    /// The `tcp` frame.
    pub tcp: LinkId,
    /// The `left_tactile_pad` frame.
    pub left_pad: LinkId,
    /// The `right_tactile_pad` frame.
    pub right_pad: LinkId,
}

impl Gripper {
    /// Finds the gripper's joints and frames by their names in `robot`.
    pub fn find(robot: &Robot) -> Result<Gripper, RobotError> {
        let left_finger = robot.joint_id(LEFT_FINGER_JOINT)?;
        let right_finger = robot.joint_id(RIGHT_FINGER_JOINT)?;
        Ok(Gripper {
            left_finger,
            right_finger,
            left_index: robot.dof_index(left_finger)?,
            right_index: robot.dof_index(right_finger)?,
            tcp: robot.link_id(TCP_LINK)?,
            left_pad: robot.link_id(LEFT_PAD_LINK)?,
            right_pad: robot.link_id(RIGHT_PAD_LINK)?,
        })
    }

    /// Sets both fingers symmetrically so the gels are `opening` metres apart.
    pub fn set_opening(&self, q: &mut [f64], opening: f64) -> Result<(), RobotError> {
        if !(0.0..=MAX_OPENING).contains(&opening) {
            return Err(RobotError::OpeningOutOfRange {
                opening,
                max: MAX_OPENING,
            });
        }
        let needed = self.left_index.max(self.right_index) + 1;
        if q.len() < needed {
            return Err(RobotError::ConfigurationLength {
                expected: needed,
                got: q.len(),
                joints: vec![
                    LEFT_FINGER_JOINT.to_string(),
                    RIGHT_FINGER_JOINT.to_string(),
                ],
            });
        }
        q[self.left_index] = opening / 2.0;
        q[self.right_index] = opening / 2.0;
        Ok(())
    }

    /// The distance between the gels in configuration `q`, m (`q_left + q_right`); `None` if `q`
    /// is too short.
    pub fn opening(&self, q: &[f64]) -> Option<f64> {
        Some(q.get(self.left_index)? + q.get(self.right_index)?)
    }
}
