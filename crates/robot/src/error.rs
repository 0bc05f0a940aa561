//! Error types: [`RobotError`] for models and kinematics, [`IkError`] for inverse kinematics.

use std::path::PathBuf;

/// What went wrong loading a robot model or evaluating its kinematics.
#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    /// The URDF file could not be read.
    #[error("cannot read URDF file {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying I/O error.
        source: std::io::Error,
    },
    /// The text is not valid URDF XML (reported by urdf-rs).
    #[error("malformed URDF{}: {message}", .origin.as_ref().map(|p| format!(" in {}", p.display())).unwrap_or_default())]
    Urdf {
        /// The file, when loaded from one.
        origin: Option<PathBuf>,
        /// The parser's message.
        message: String,
    },
    /// A URDF file parsed as XML but does not describe a valid robot (the model error, with
    /// the file it is in).
    #[error("URDF {path}: {source}")]
    InFile {
        /// The file.
        path: PathBuf,
        /// What is wrong with the model it describes.
        source: Box<RobotError>,
    },
    /// The URDF defines no links.
    #[error("the URDF defines no links")]
    NoLinks,
    /// Two links share a name.
    #[error("link '{0}' is defined twice")]
    DuplicateLink(String),
    /// Two joints share a name.
    #[error("joint '{0}' is defined twice")]
    DuplicateJoint(String),
    /// A joint names a parent or child link that the URDF does not define.
    #[error("joint '{joint}' names {role} link '{link}', which is not defined")]
    MissingLink {
        /// The joint.
        joint: String,
        /// `"parent"` or `"child"`.
        role: &'static str,
        /// The missing link's name.
        link: String,
    },
    /// A link is the child of two joints.
    #[error("link '{link}' is the child of two joints, '{first}' and '{second}'")]
    TwoParents {
        /// The link.
        link: String,
        /// The first joint naming it as child.
        first: String,
        /// The second joint naming it as child.
        second: String,
    },
    /// Several links have no parent joint, so the model is not one tree.
    #[error("the model has several root links ({}); a URDF must form a single tree", .0.join(", "))]
    MultipleRoots(Vec<String>),
    /// The joints form a cycle (which leaves no root, or links unreachable from the root).
    #[error("the joints form a cycle through links {}", .0.join(" -> "))]
    Cycle(Vec<String>),
    /// A number is not finite, or out of its allowed range.
    #[error("{place}: {field} = {value} is invalid ({reason})")]
    BadNumber {
        /// The element, e.g. `joint 'elbow'` or `link 'base' collision 0`.
        place: String,
        /// The attribute, e.g. `origin xyz`.
        field: &'static str,
        /// The offending value.
        value: f64,
        /// Why it is rejected.
        reason: &'static str,
    },
    /// A moving joint has a zero axis.
    #[error("joint '{0}' has a zero axis")]
    ZeroAxis(String),
    /// A revolute or prismatic joint's limits are out of order or empty.
    #[error(
        "joint '{joint}' has position limits [{lower}, {upper}]: lower must be below upper (is <limit> missing?)"
    )]
    BadLimits {
        /// The joint.
        joint: String,
        /// Its lower limit.
        lower: f64,
        /// Its upper limit.
        upper: f64,
    },
    /// The joint type is not supported (floating, planar).
    #[error(
        "joint '{joint}' has type '{kind}', which poco-robot does not support (use revolute, continuous, prismatic or fixed)"
    )]
    UnsupportedJoint {
        /// The joint.
        joint: String,
        /// Its URDF type.
        kind: String,
    },
    /// A link's collision shape is a mesh, which poco-robot does not load.
    #[error(
        "link '{link}' has a mesh collision shape '{file}', which is unsupported (use box, cylinder, capsule or sphere primitives)"
    )]
    UnsupportedGeometry {
        /// The link.
        link: String,
        /// The mesh file name.
        file: String,
    },
    /// No link has this name.
    #[error("no link named '{name}' (links: {})", .known.join(", "))]
    UnknownLink {
        /// The name asked for.
        name: String,
        /// The links the robot has.
        known: Vec<String>,
    },
    /// No joint has this name.
    #[error("no joint named '{name}' (joints: {})", .known.join(", "))]
    UnknownJoint {
        /// The name asked for.
        name: String,
        /// The joints the robot has.
        known: Vec<String>,
    },
    /// A link id from another robot (out of range).
    #[error("link id {0} is out of range for this robot")]
    BadLinkId(usize),
    /// A joint id from another robot (out of range).
    #[error("joint id {0} is out of range for this robot")]
    BadJointId(usize),
    /// A configuration vector has the wrong length.
    #[error("configuration has {got} values but the robot has {expected} movable joints ({})", .joints.join(", "))]
    ConfigurationLength {
        /// `Robot::dof()`.
        expected: usize,
        /// The length given.
        got: usize,
        /// Names of the movable joints, in configuration order.
        joints: Vec<String>,
    },
    /// A configuration value is NaN or infinite.
    #[error("joint '{joint}' position is {value}, which is not finite")]
    NonFiniteConfiguration {
        /// The joint.
        joint: String,
        /// The value.
        value: f64,
    },
    /// A joint is not movable where a movable one is needed.
    #[error("joint '{0}' is fixed; it has no position")]
    FixedJoint(String),
    /// A requested gripper opening is out of range.
    #[error("gripper opening {opening} m is outside [0, {max}] m")]
    OpeningOutOfRange {
        /// The requested opening (distance between the gels).
        opening: f64,
        /// The widest opening.
        max: f64,
    },
}

/// Why an inverse-kinematics solve or control step failed. Each failure carries the residual error
/// it ended with, so nothing is silently wrong.
#[derive(Debug, thiserror::Error)]
pub enum IkError {
    /// A model or configuration error (unknown link, wrong seed length, NaN in the seed, ...).
    #[error(transparent)]
    Robot(#[from] RobotError),
    /// The target pose contains NaN or infinite numbers.
    #[error("the target pose is not finite")]
    NonFiniteTarget,
    /// The seed puts a joint outside its position limits.
    #[error("seed puts joint '{joint}' at {value}, outside its limits [{lower}, {upper}]")]
    SeedOutsideLimits {
        /// The joint.
        joint: String,
        /// The seed value.
        value: f64,
        /// Lower limit.
        lower: f64,
        /// Upper limit.
        upper: f64,
    },
    /// No joint between the root and the target link can move.
    #[error("link '{0}' has no movable joint between it and the root")]
    NoMovableJoints(String),
    /// The target is farther from the chain's anchor than the chain can reach (detected before
    /// iterating, from [`Robot::reach_bound`](crate::Robot::reach_bound)).
    #[error(
        "target is unreachable for link '{link}': {distance:.4} m from the reach anchor (the shoulder of an arm), beyond the reach bound {reach:.4} m"
    )]
    Unreachable {
        /// The target link.
        link: String,
        /// Distance from the reach anchor to the target position, m.
        distance: f64,
        /// The reach bound, m.
        reach: f64,
    },
    /// The solver stopped on joint limits that keep it from the target.
    #[error(
        "joint limits block the target (joints at a limit: {}): residual {position_error:.2e} m, {rotation_error:.2e} rad",
        .joints.join(", ")
    )]
    JointLimits {
        /// Joints resting on a limit that the solver wanted to pass.
        joints: Vec<String>,
        /// Remaining position error, m.
        position_error: f64,
        /// Remaining rotation error, rad.
        rotation_error: f64,
        /// The closest configuration found.
        q: Vec<f64>,
    },
    /// The iterations ran out before the tolerance was met.
    #[error(
        "IK did not converge in {iterations} iterations: residual {position_error:.2e} m, {rotation_error:.2e} rad"
    )]
    NotConverged {
        /// Iterations used (over all attempts).
        iterations: usize,
        /// Remaining position error, m.
        position_error: f64,
        /// Remaining rotation error, rad.
        rotation_error: f64,
        /// The closest configuration found.
        q: Vec<f64>,
    },
    /// clarabel did not solve a step QP.
    #[error("the step QP failed at iteration {iteration}: clarabel status {status}")]
    QpFailed {
        /// The iteration whose QP failed.
        iteration: usize,
        /// clarabel's status (or setup error), as text.
        status: String,
    },
    /// A solver setting is out of range.
    #[error("IK setting {field} = {value} is invalid: {reason}")]
    InvalidSettings {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// The allowed range.
        reason: &'static str,
    },
    /// The control period is not a positive finite number.
    #[error("control period dt = {0} s must be positive and finite")]
    InvalidTimeStep(f64),
}
