//! # poco-robot
//!
//! Robots described in URDF: kinematic trees, forward kinematics, geometric Jacobians and inverse
//! kinematics solved as a small quadratic programme per iteration (clarabel), with a UR5 (CB3) and a
//! two-finger gripper carrying visuotactile pads shipped as assets. The simulator (poco-sim) drives
//! the arm's links with [`RateLimitedIk`] and places its tactile sensors at the pad frames.
//!
//! - [`Robot`]: a validated kinematic tree ([`Robot::from_urdf_str`], [`Robot::from_urdf_file`],
//!   [`Robot::ur5`], [`Robot::ur5_with_gripper`]); links, joints, limits, inertias and collision
//!   primitives ([`model`]), forward kinematics and Jacobians ([`kinematics`]).
//! - [`IkSolver`]: the inverse-kinematics trait; [`QpIk`] implements it by iterated damped
//!   least-squares QPs, [`RateLimitedIk`] takes one such step per control tick ([`ik`]).
//! - [`gripper`]: stroke, frames and tactile-pad conventions of the gripper; [`assets`]: the
//!   embedded URDFs and the UR5's frames.
//!
//! ```
//! use poco_robot::{IkSolver, QpIk, Robot, UR5_HOME};
//!
//! let robot = Robot::ur5_with_gripper();
//! let tcp = robot.link_id("tcp")?;
//! let mut q = robot.zero_configuration();
//! q[..6].copy_from_slice(&UR5_HOME);
//!
//! // Forward kinematics: the tcp 10 cm lower is the target.
//! let mut target = robot.link_pose(&q, tcp)?;
//! target.translation.vector.z -= 0.1;
//!
//! // Inverse kinematics moves the arm's six joints only (fingers are excluded).
//! let solution = QpIk::default().solve(&robot, tcp, &target, &q)?;
//! assert!(solution.position_error <= 1e-4);
//! assert_eq!(solution.q[6..], q[6..]);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

pub mod assets;
mod error;
pub mod gripper;
pub mod ik;
pub mod kinematics;
pub mod model;
mod reach;
mod robot;
pub mod urdf;

pub use assets::{UR5_HOME, UR5_JOINTS};
pub use error::{IkError, RobotError};
pub use gripper::Gripper;
pub use ik::{
    ControlStep, IkSolution, QpIk, QpIkSettings, QpIkSettingsBuilder, RateLimitedIk,
    RateLimitedIkSettings, SolveStats, pose_error,
};
pub use model::{
    Collision, Geometry, Inertial, Joint, JointId, JointKind, JointLimits, Link, LinkId,
};
pub use nalgebra;
pub use reach::ReachBound;
pub use robot::Robot;

use nalgebra::Isometry3;

/// Inverse kinematics: a configuration that places `link` at `target`.
///
/// `target` is the desired pose of `link` in the base (root link) frame; `seed` is a full
/// configuration ([`Robot::dof`] values) to start from — joints the solver does not move keep
/// the seed's values. A solver returns a solution within its tolerance or an [`IkError`] saying
/// why not (unreachable, blocked by limits, not converged, QP failure), never a wrong answer.
pub trait IkSolver {
    /// Solves for `link` reaching `target` from `seed`.
    fn solve(
        &self,
        robot: &Robot,
        link: LinkId,
        target: &Isometry3<f64>,
        seed: &[f64],
    ) -> Result<IkSolution, IkError>;
}
