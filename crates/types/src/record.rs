//! The observation, action and episode records that the simulator produces, MCAP files store and
//! the training pipeline reads.
//!
//! Frames: positions are metres in the robot's `base_link` frame unless a field says otherwise.
//! Rotations in states and actions use the continuous 6-D representation (the first two columns
//! of the rotation matrix, column-major: `[r00, r10, r20, r01, r11, r21]`), see docs/methods.md §5.

use crate::cloud::PointCloud;
use crate::tactile::TactileFrame;

/// Size of the action vector: target position (3), target rotation 6-D (6), gripper command (1).
pub const ACTION_DIM: usize = 10;
/// Size of the robot-state vector: end-effector position (3), rotation 6-D (6), gripper opening (1).
pub const STATE_DIM: usize = 10;

/// An 8-bit RGB image, row-major, interleaved (`height · width · 3` bytes).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RgbImage {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `height · width · 3` bytes, row-major, RGB interleaved.
    pub data: Vec<u8>,
}

impl RgbImage {
    /// Whether `data` has exactly `height · width · 3` bytes.
    pub fn is_consistent(&self) -> bool {
        self.data.len() == self.width * self.height * 3
    }
}

/// Proprioception: where the gripper is and how far it is open.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RobotState {
    /// Tool-centre-point position, metres, base frame.
    pub ee_position: [f32; 3],
    /// Tool-centre-point orientation, continuous 6-D representation.
    pub ee_rotation_6d: [f32; 6],
    /// Gripper opening: distance between the finger pads, metres.
    pub gripper_opening: f32,
}

impl RobotState {
    /// The state as the flat vector the policy sees (`STATE_DIM` values).
    pub fn to_vector(&self) -> [f32; STATE_DIM] {
        let mut v = [0.0; STATE_DIM];
        v[..3].copy_from_slice(&self.ee_position);
        v[3..9].copy_from_slice(&self.ee_rotation_6d);
        v[9] = self.gripper_opening;
        v
    }
}

/// One control command (10 Hz): absolute end-effector target and gripper command.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Action {
    /// Target tool-centre-point position, metres, base frame.
    pub ee_position: [f32; 3],
    /// Target tool-centre-point orientation, continuous 6-D representation.
    pub ee_rotation_6d: [f32; 6],
    /// Gripper command in `[0, 1]`: 0 = fully open, 1 = closed (squeezing).
    pub gripper: f32,
}

impl Action {
    /// The action as the flat vector the policy predicts (`ACTION_DIM` values).
    pub fn to_vector(&self) -> [f32; ACTION_DIM] {
        let mut v = [0.0; ACTION_DIM];
        v[..3].copy_from_slice(&self.ee_position);
        v[3..9].copy_from_slice(&self.ee_rotation_6d);
        v[9] = self.gripper;
        v
    }

    /// The action from its flat vector form.
    pub fn from_vector(v: &[f32; ACTION_DIM]) -> Self {
        let mut a = Action::default();
        a.ee_position.copy_from_slice(&v[..3]);
        a.ee_rotation_6d.copy_from_slice(&v[3..9]);
        a.gripper = v[9];
        a
    }
}

/// Force and torque from a wrist force/torque sensor, both expressed in the robot's `base_link`
/// axes (a sensor-frame reading is rotated into them: `f_base = R · f_sensor`, `τ_base = R ·
/// τ_sensor`).
///
/// The torque is about the sensor's own measuring point: the reading is re-expressed in base
/// axes, not moved to the base origin (that would add `r × f`, which needs the lever arm `r`).
/// The simulator does not produce one; `poco import rosbag2` reads it from
/// `geometry_msgs/msg/WrenchStamped` (docs/data.md, "Force/torque").
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Wrench {
    /// Force `(x, y, z)`, newtons, base axes.
    pub force: [f32; 3],
    /// Torque `(x, y, z)`, newton-metres, base axes, about the sensor's measuring point.
    pub torque: [f32; 3],
}

/// A named rigid-body pose: position (metres, base frame) and unit quaternion `(x, y, z, w)`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ObjectPose {
    /// Object name as the task defines it (e.g. `"plug"`, `"socket"`).
    pub name: String,
    /// Position, metres, base frame.
    pub position: [f32; 3],
    /// Orientation as a unit quaternion `(x, y, z, w)`.
    pub orientation: [f32; 4],
}

/// State only the simulator knows: labels for the pose estimator and inputs for scripted experts.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Privileged {
    /// Poses of the task's objects.
    pub object_poses: Vec<ObjectPose>,
    /// Pose of the held object relative to the gripper TCP, expressed relative to the task's
    /// nominal grasp (`L = P · P_nom⁻¹` with `P = TCP⁻¹ · object`: identity for a grasp without
    /// offset, so the rotation stays far from the log map's discontinuity at π), as
    /// poco-tactile's 6-D vector `[translation (m); quaternion log map (rad)]` (paper eq. 3);
    /// zero when nothing is held. See docs/tasks.md, "In-hand pose labels".
    pub in_hand_pose: [f32; 6],
    /// Whether each finger pad (left, right) touches the held object.
    pub finger_contact: [bool; 2],
}

/// Everything observed at one control step.
#[derive(Clone, Debug, PartialEq)]
pub struct Observation {
    /// Simulated time of the observation, seconds since the episode began.
    pub time_s: f64,
    /// Cropped and sampled point cloud (base frame).
    pub point_cloud: PointCloud,
    /// Front RGB camera, when enabled.
    pub rgb_front: Option<RgbImage>,
    /// Wrist RGB camera, when enabled.
    pub rgb_wrist: Option<RgbImage>,
    /// Both fingertip sensors.
    pub tactile: TactileFrame,
    /// Proprioception.
    pub state: RobotState,
    /// Wrist force/torque, when a sensor records it (`None` in simulation).
    pub wrench: Option<Wrench>,
    /// Simulator-only state (labels, expert inputs).
    pub privileged: Privileged,
}

/// One recorded step: what was observed and the action then taken.
#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    /// The observation.
    pub observation: Observation,
    /// The action taken after it.
    pub action: Action,
}

/// One labelled tactile sample for the in-hand pose estimator (paper Sec. III-A-2).
#[derive(Clone, Debug, PartialEq)]
pub struct PoseSample {
    /// Simulated time, seconds since the sequence began.
    pub time_s: f64,
    /// Both fingertip sensors' readings.
    pub tactile: TactileFrame,
    /// Label: pose of the held object in the gripper frame, `[translation (m); quaternion log
    /// map (rad)]` as [`Privileged::in_hand_pose`] (the paper's `T`, eq. 3).
    pub in_hand_pose: [f32; 6],
    /// Label: whether each finger pad (left, right) touches the object.
    pub finger_contact: [bool; 2],
}
