//! The pieces of a kinematic tree: links, joints, limits, inertias and collision shapes.
//!
//! These are plain data, validated when a [`Robot`](crate::Robot) is built: every number is
//! finite, axes are unit vectors, and limits are ordered.

use nalgebra::{Isometry3, Matrix3, Unit, Vector3};

/// Index of a link in [`Robot::links`](crate::Robot::links).
///
/// Links are stored in topological order (every parent before its children, the root first), so
/// `LinkId(0)` is always the root link. Ids are only meaningful for the robot that issued them.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct LinkId(pub usize);

/// Index of a joint in [`Robot::joints`](crate::Robot::joints).
///
/// Joint `i` is the joint whose child is link `i + 1` (every link but the root has exactly one
/// parent joint), so joints are in the same topological order as links.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct JointId(pub usize);

/// How a joint moves its child link relative to its parent.
#[derive(Clone, Debug, PartialEq)]
pub enum JointKind {
    /// Rigid connection; contributes no degree of freedom.
    Fixed,
    /// Rotation about `axis` (unit vector in the joint frame), bounded by the joint's limits.
    Revolute {
        /// Rotation axis in the joint frame.
        axis: Unit<Vector3<f64>>,
    },
    /// Unbounded rotation about `axis` (limits are ±∞).
    Continuous {
        /// Rotation axis in the joint frame.
        axis: Unit<Vector3<f64>>,
    },
    /// Translation along `axis` (unit vector in the joint frame), bounded by the joint's limits.
    Prismatic {
        /// Translation axis in the joint frame.
        axis: Unit<Vector3<f64>>,
    },
}

impl JointKind {
    /// Whether the joint has a degree of freedom (anything but [`JointKind::Fixed`]).
    pub fn is_movable(&self) -> bool {
        !matches!(self, JointKind::Fixed)
    }

    /// The motion axis in the joint frame, or `None` for a fixed joint.
    pub fn axis(&self) -> Option<&Unit<Vector3<f64>>> {
        match self {
            JointKind::Fixed => None,
            JointKind::Revolute { axis }
            | JointKind::Continuous { axis }
            | JointKind::Prismatic { axis } => Some(axis),
        }
    }

    /// Whether the joint rotates (revolute or continuous).
    pub fn is_rotational(&self) -> bool {
        matches!(
            self,
            JointKind::Revolute { .. } | JointKind::Continuous { .. }
        )
    }

    /// The URDF name of the joint type (`"fixed"`, `"revolute"`, ...).
    pub fn urdf_name(&self) -> &'static str {
        match self {
            JointKind::Fixed => "fixed",
            JointKind::Revolute { .. } => "revolute",
            JointKind::Continuous { .. } => "continuous",
            JointKind::Prismatic { .. } => "prismatic",
        }
    }
}

/// Limits of one joint, in joint units (radians or metres).
///
/// Unlimited quantities are `f64::INFINITY` (`lower` is `-INFINITY`): continuous joints have
/// infinite position limits, and a URDF velocity or effort limit of 0 (what an absent `<limit>`
/// reads as) is taken to mean "not given" and stored as infinity.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointLimits {
    /// Lowest position (rad or m).
    pub lower: f64,
    /// Highest position (rad or m).
    pub upper: f64,
    /// Largest speed (rad/s or m/s).
    pub velocity: f64,
    /// Largest torque or force (N·m or N).
    pub effort: f64,
}

impl JointLimits {
    /// No limit on anything.
    pub const UNLIMITED: JointLimits = JointLimits {
        lower: f64::NEG_INFINITY,
        upper: f64::INFINITY,
        velocity: f64::INFINITY,
        effort: f64::INFINITY,
    };

    /// Whether `position` lies within `[lower, upper]`.
    pub fn contains(&self, position: f64) -> bool {
        position >= self.lower && position <= self.upper
    }
}

/// One joint of the tree.
#[derive(Clone, Debug, PartialEq)]
pub struct Joint {
    /// Name from the URDF.
    pub name: String,
    /// Motion type and axis.
    pub kind: JointKind,
    /// Parent link.
    pub parent: LinkId,
    /// Child link.
    pub child: LinkId,
    /// Pose of the joint frame in the parent link frame (the URDF `<origin>`); at zero joint
    /// position the child link frame coincides with the joint frame.
    pub origin: Isometry3<f64>,
    /// Position, velocity and effort limits.
    pub limits: JointLimits,
    /// Index of this joint's coordinate in a configuration vector `q`, or `None` for a fixed joint.
    pub dof_index: Option<usize>,
}

/// Mass properties of a link (the URDF `<inertial>`).
#[derive(Clone, Debug, PartialEq)]
pub struct Inertial {
    /// Mass, kg.
    pub mass: f64,
    /// Pose of the centre-of-mass frame in the link frame.
    pub origin: Isometry3<f64>,
    /// Inertia tensor about the centre of mass, in the centre-of-mass frame, kg·m² (symmetric).
    pub inertia: Matrix3<f64>,
}

/// A collision primitive's shape, in its own frame.
#[derive(Clone, Debug, PartialEq)]
pub enum Geometry {
    /// Box centred on the frame origin with full side lengths `size` (x, y, z), metres.
    Box {
        /// Full side lengths along x, y, z, metres.
        size: Vector3<f64>,
    },
    /// Cylinder centred on the frame origin, axis along z.
    Cylinder {
        /// Radius, metres.
        radius: f64,
        /// Full length along z, metres.
        length: f64,
    },
    /// Capsule centred on the frame origin, axis along z (`length` excludes the end caps).
    Capsule {
        /// Radius, metres.
        radius: f64,
        /// Length of the cylindrical part along z, metres.
        length: f64,
    },
    /// Sphere centred on the frame origin.
    Sphere {
        /// Radius, metres.
        radius: f64,
    },
}

/// One collision primitive attached to a link.
#[derive(Clone, Debug, PartialEq)]
pub struct Collision {
    /// Name from the URDF (`<collision name=…>`), if any.
    pub name: Option<String>,
    /// Pose of the shape's frame in the link frame.
    pub origin: Isometry3<f64>,
    /// The shape.
    pub geometry: Geometry,
}

/// One link (rigid body) of the tree.
#[derive(Clone, Debug, PartialEq)]
pub struct Link {
    /// Name from the URDF.
    pub name: String,
    /// The joint connecting this link to its parent, `None` for the root.
    pub parent_joint: Option<JointId>,
    /// Joints whose parent is this link.
    pub child_joints: Vec<JointId>,
    /// Mass properties, `None` when the URDF gives no `<inertial>` (or a zero mass).
    pub inertial: Option<Inertial>,
    /// Collision primitives (boxes, cylinders, capsules, spheres).
    pub collisions: Vec<Collision>,
    /// File names of mesh collision shapes, which poco-robot does not load;
    /// [`Robot::collisions`](crate::Robot::collisions) reports them as an error.
    pub unsupported_meshes: Vec<String>,
}
