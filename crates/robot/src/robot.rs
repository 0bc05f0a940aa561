//! [`Robot`]: a validated kinematic tree loaded from URDF.

use std::collections::HashMap;
use std::path::Path;

use crate::error::RobotError;
use crate::model::{Collision, Joint, JointId, JointLimits, Link, LinkId};
use crate::reach::ReachBound;

/// A robot as a kinematic tree of links connected by joints.
///
/// Built from URDF ([`Robot::from_urdf_str`], [`Robot::from_urdf_file`]) or from the embedded
/// assets ([`Robot::ur5`], [`Robot::ur5_with_gripper`]). Links are stored root first in
/// depth-first order (children in the order their joints appear in the file); joint `i` is the
/// parent joint of link `i + 1`.
///
/// A configuration `q` has one value per movable (revolute, continuous or prismatic) joint, in
/// [`Robot::movable_joints`] order, which is also the order of the joints in the tree. For the
/// UR5: `shoulder_pan_joint, shoulder_lift_joint, elbow_joint, wrist_1_joint, wrist_2_joint,
/// wrist_3_joint`, then, with the gripper, `left_finger_joint, right_finger_joint`.
#[derive(Clone, Debug)]
pub struct Robot {
    pub(crate) name: String,
    pub(crate) links: Vec<Link>,
    pub(crate) joints: Vec<Joint>,
    pub(crate) movable: Vec<JointId>,
    pub(crate) link_names: HashMap<String, LinkId>,
    pub(crate) joint_names: HashMap<String, JointId>,
    pub(crate) ik_excluded: Vec<bool>,
    pub(crate) reach: Vec<Option<ReachBound>>,
}

impl Robot {
    /// Parses a URDF document. See [`crate::urdf`] for what is read and what is rejected.
    pub fn from_urdf_str(urdf: &str) -> Result<Robot, RobotError> {
        crate::urdf::parse(urdf, None)
    }

    /// Reads and parses a URDF file.
    pub fn from_urdf_file(path: impl AsRef<Path>) -> Result<Robot, RobotError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| RobotError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        crate::urdf::parse(&text, Some(path)).map_err(|e| match e {
            // Already names the file.
            RobotError::Urdf { .. } | RobotError::Io { .. } => e,
            model => RobotError::InFile {
                path: path.to_path_buf(),
                source: Box::new(model),
            },
        })
    }

    /// The robot's name (the URDF `<robot name=…>`).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// All links, indexed by [`LinkId`] (root first).
    pub fn links(&self) -> &[Link] {
        &self.links
    }

    /// All joints, indexed by [`JointId`].
    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }

    /// The root link (always `LinkId(0)`).
    pub fn root(&self) -> LinkId {
        LinkId(0)
    }

    /// Number of movable joints, i.e. the length of a configuration vector.
    pub fn dof(&self) -> usize {
        self.movable.len()
    }

    /// The movable joints in configuration order: `q[i]` is the position of `movable_joints()[i]`.
    pub fn movable_joints(&self) -> &[JointId] {
        &self.movable
    }

    /// Names of the movable joints, in configuration order.
    pub fn movable_joint_names(&self) -> Vec<String> {
        self.movable
            .iter()
            .map(|j| self.joints[j.0].name.clone())
            .collect()
    }

    /// Position limits, velocity limits and efforts of the movable joints, in configuration order.
    pub fn movable_joint_limits(&self) -> Vec<JointLimits> {
        self.movable
            .iter()
            .map(|j| self.joints[j.0].limits)
            .collect()
    }

    /// The link with this id.
    pub fn link(&self, id: LinkId) -> Result<&Link, RobotError> {
        self.links.get(id.0).ok_or(RobotError::BadLinkId(id.0))
    }

    /// The joint with this id.
    pub fn joint(&self, id: JointId) -> Result<&Joint, RobotError> {
        self.joints.get(id.0).ok_or(RobotError::BadJointId(id.0))
    }

    /// Looks a link up by name.
    pub fn link_id(&self, name: &str) -> Result<LinkId, RobotError> {
        self.link_names
            .get(name)
            .copied()
            .ok_or_else(|| RobotError::UnknownLink {
                name: name.to_string(),
                known: self.links.iter().map(|l| l.name.clone()).collect(),
            })
    }

    /// Looks a joint up by name.
    pub fn joint_id(&self, name: &str) -> Result<JointId, RobotError> {
        self.joint_names
            .get(name)
            .copied()
            .ok_or_else(|| RobotError::UnknownJoint {
                name: name.to_string(),
                known: self.joints.iter().map(|j| j.name.clone()).collect(),
            })
    }

    /// The index of a movable joint's value in a configuration vector.
    pub fn dof_index(&self, joint: JointId) -> Result<usize, RobotError> {
        let j = self.joint(joint)?;
        j.dof_index
            .ok_or_else(|| RobotError::FixedJoint(j.name.clone()))
    }

    /// The collision primitives of a link, in the link frame.
    ///
    /// A link whose URDF collision uses a mesh yields [`RobotError::UnsupportedGeometry`] naming
    /// the link and the file: meshes are not loaded, and silently dropping them would leave the
    /// simulator with a link that nothing can touch.
    pub fn collisions(&self, link: LinkId) -> Result<&[Collision], RobotError> {
        let l = self.link(link)?;
        if let Some(file) = l.unsupported_meshes.first() {
            return Err(RobotError::UnsupportedGeometry {
                link: l.name.clone(),
                file: file.clone(),
            });
        }
        Ok(&l.collisions)
    }

    /// All joints from the root to `link` (fixed ones included), root side first.
    pub fn chain(&self, link: LinkId) -> Result<Vec<JointId>, RobotError> {
        self.link(link)?;
        let mut chain = Vec::new();
        let mut current = link;
        while let Some(j) = self.links[current.0].parent_joint {
            chain.push(j);
            current = self.joints[j.0].parent;
        }
        chain.reverse();
        Ok(chain)
    }

    /// The joints inverse kinematics moves to place `link`: the movable joints on the chain from
    /// the root to `link` that are not excluded with [`Robot::set_ik_excluded`], root side first.
    pub fn ik_joints(&self, link: LinkId) -> Result<Vec<JointId>, RobotError> {
        Ok(self
            .chain(link)?
            .into_iter()
            .filter(|j| self.joints[j.0].kind.is_movable() && !self.ik_excluded[j.0])
            .collect())
    }

    /// Excludes a joint from (or returns it to) inverse kinematics: an excluded joint keeps the
    /// seed's value in every IK solve and control step. [`Robot::ur5_with_gripper`] excludes
    /// the two finger joints, so IK for a tactile pad moves only the arm.
    pub fn set_ik_excluded(&mut self, joint: JointId, excluded: bool) -> Result<(), RobotError> {
        self.joint(joint)?;
        self.ik_excluded[joint.0] = excluded;
        Ok(())
    }

    /// Whether inverse kinematics leaves this joint alone (see [`Robot::set_ik_excluded`]).
    pub fn is_ik_excluded(&self, joint: JointId) -> Result<bool, RobotError> {
        self.joint(joint)?;
        Ok(self.ik_excluded[joint.0])
    }

    /// A sphere that provably contains every position `link`'s origin can reach, or `None` when
    /// no joint moves the link or a prismatic joint on its chain has unbounded travel.
    ///
    /// See [`ReachBound`] for how it is computed. Inverse kinematics uses it to reject targets
    /// beyond reach before iterating.
    pub fn reach_bound(&self, link: LinkId) -> Result<Option<ReachBound>, RobotError> {
        self.link(link)?;
        Ok(self.reach[link.0])
    }

    /// The all-zero configuration, with each value clamped into its joint's position limits.
    pub fn zero_configuration(&self) -> Vec<f64> {
        self.movable
            .iter()
            .map(|j| {
                let l = self.joints[j.0].limits;
                0.0f64.clamp(l.lower, l.upper)
            })
            .collect()
    }

    /// Checks a configuration's length and that every value is finite.
    pub fn check_configuration(&self, q: &[f64]) -> Result<(), RobotError> {
        if q.len() != self.dof() {
            return Err(RobotError::ConfigurationLength {
                expected: self.dof(),
                got: q.len(),
                joints: self.movable_joint_names(),
            });
        }
        for (value, j) in q.iter().zip(&self.movable) {
            if !value.is_finite() {
                return Err(RobotError::NonFiniteConfiguration {
                    joint: self.joints[j.0].name.clone(),
                    value: *value,
                });
            }
        }
        Ok(())
    }
}
