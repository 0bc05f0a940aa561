//! Forward kinematics and geometric Jacobians.
//!
//! A joint at position `q` places its child link at `T_child = T_parent · T_origin · M(q)`, where
//! `T_origin` is the URDF `<origin>` and `M(q)` is a rotation by `q` about the joint axis
//! (revolute, continuous) or a translation by `q` along it (prismatic).
//!
//! The geometric Jacobian of a link's origin `p` is 6 × dof, in the base (root link) frame, rows
//! **linear velocity first (ṗ, 3 rows), then angular velocity (ω, 3 rows)**, one column per entry
//! of the configuration vector. For a revolute joint with world axis `a` through the point `o`:
//! column = `[a × (p − o); a]`; for a prismatic joint: `[a; 0]`; joints not on the chain from the
//! root to the link give zero columns.

use nalgebra::{Isometry3, Matrix6xX, Point3, Translation3, UnitQuaternion, Vector3};

use crate::error::RobotError;
use crate::model::{Joint, JointId, JointKind, LinkId};
use crate::robot::Robot;

/// The transform a joint adds at position `q` (the `M(q)` above).
pub(crate) fn joint_motion(kind: &JointKind, q: f64) -> Isometry3<f64> {
    match kind {
        JointKind::Fixed => Isometry3::identity(),
        JointKind::Revolute { axis } | JointKind::Continuous { axis } => Isometry3::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_axis_angle(axis, q),
        ),
        JointKind::Prismatic { axis } => Isometry3::from_parts(
            Translation3::from(axis.into_inner() * q),
            UnitQuaternion::identity(),
        ),
    }
}

/// The child link's pose in the parent link's frame at joint position `q`.
pub(crate) fn joint_transform(joint: &Joint, q: &[f64]) -> Isometry3<f64> {
    match joint.dof_index {
        Some(i) => joint.origin * joint_motion(&joint.kind, q[i]),
        None => joint.origin,
    }
}

impl Robot {
    /// Poses of every link in the base (root link) frame at configuration `q`, indexed by
    /// [`LinkId`].
    pub fn forward_kinematics(&self, q: &[f64]) -> Result<Vec<Isometry3<f64>>, RobotError> {
        self.check_configuration(q)?;
        let mut poses = Vec::with_capacity(self.links.len());
        poses.push(Isometry3::identity());
        // Links are in topological order and joint i is the parent joint of link i + 1.
        for joint in &self.joints {
            let pose = poses[joint.parent.0] * joint_transform(joint, q);
            poses.push(pose);
        }
        Ok(poses)
    }

    /// Pose of one link in the base frame at configuration `q` (walks only the link's chain).
    pub fn link_pose(&self, q: &[f64], link: LinkId) -> Result<Isometry3<f64>, RobotError> {
        self.check_configuration(q)?;
        let chain = self.chain(link)?;
        Ok(chain_pose(self, &chain, q))
    }

    /// Geometric Jacobian of `link`'s origin in the base frame: 6 × dof, rows linear then angular
    /// (see the [module docs](crate::kinematics)).
    pub fn jacobian(&self, q: &[f64], link: LinkId) -> Result<Matrix6xX<f64>, RobotError> {
        self.check_configuration(q)?;
        let chain = self.chain(link)?;
        let mut jac = Matrix6xX::zeros(self.dof());
        let frames = chain_joint_frames(self, &chain, q);
        let p = frames.end.translation.vector;
        for (joint_id, frame) in chain.iter().zip(&frames.joint_frames) {
            let joint = &self.joints[joint_id.0];
            if let Some(col) = joint.dof_index {
                let (linear, angular) = jacobian_column(&joint.kind, frame, &p);
                jac.fixed_view_mut::<3, 1>(0, col).copy_from(&linear);
                jac.fixed_view_mut::<3, 1>(3, col).copy_from(&angular);
            }
        }
        Ok(jac)
    }

    /// Position of a link's origin in the base frame (convenience over [`Robot::link_pose`]).
    pub fn link_position(&self, q: &[f64], link: LinkId) -> Result<Point3<f64>, RobotError> {
        Ok(Point3::from(self.link_pose(q, link)?.translation.vector))
    }
}

/// Composes the transforms along `chain` (no validation: the caller checked `q`).
pub(crate) fn chain_pose(robot: &Robot, chain: &[JointId], q: &[f64]) -> Isometry3<f64> {
    let mut pose = Isometry3::identity();
    for j in chain {
        pose *= joint_transform(&robot.joints[j.0], q);
    }
    pose
}

/// World frames of each joint on a chain (parent pose · origin, before the joint's motion) and the
/// end link's pose.
pub(crate) struct ChainFrames {
    pub(crate) joint_frames: Vec<Isometry3<f64>>,
    pub(crate) end: Isometry3<f64>,
}

pub(crate) fn chain_joint_frames(robot: &Robot, chain: &[JointId], q: &[f64]) -> ChainFrames {
    let mut pose = Isometry3::identity();
    let mut joint_frames = Vec::with_capacity(chain.len());
    for j in chain {
        let joint = &robot.joints[j.0];
        let frame = pose * joint.origin;
        joint_frames.push(frame);
        pose = match joint.dof_index {
            Some(i) => frame * joint_motion(&joint.kind, q[i]),
            None => frame,
        };
    }
    ChainFrames {
        joint_frames,
        end: pose,
    }
}

/// One Jacobian column: (linear, angular) velocity of point `p` per unit joint velocity.
pub(crate) fn jacobian_column(
    kind: &JointKind,
    joint_frame: &Isometry3<f64>,
    p: &Vector3<f64>,
) -> (Vector3<f64>, Vector3<f64>) {
    match kind {
        JointKind::Fixed => (Vector3::zeros(), Vector3::zeros()),
        JointKind::Revolute { axis } | JointKind::Continuous { axis } => {
            let a = joint_frame.rotation * axis.into_inner();
            let o = joint_frame.translation.vector;
            (a.cross(&(p - o)), a)
        }
        JointKind::Prismatic { axis } => {
            (joint_frame.rotation * axis.into_inner(), Vector3::zeros())
        }
    }
}
