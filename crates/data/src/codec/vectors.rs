//! State, wrench, action, privileged state and pose labels: small messages of JSON numbers.

use serde::{Deserialize, Serialize};

use super::{PerStep, Time, narrow, widen};
use poco_types::{Action, ObjectPose, Privileged, RobotState, Wrench};

#[derive(Serialize, Deserialize)]
pub(crate) struct RobotStateMsg {
    pub timestamp: Time,
    pub time_s: f64,
    pub frame_id: String,
    pub ee_position: [f64; 3],
    pub ee_rotation_6d: [f64; 6],
    pub gripper_opening: f64,
    pub episode_index: usize,
    pub step_index: usize,
}
per_step!(RobotStateMsg);

impl RobotStateMsg {
    pub fn new(
        state: &RobotState,
        time_s: f64,
        time: Time,
        episode_index: usize,
        step_index: usize,
    ) -> Self {
        Self {
            timestamp: time,
            time_s,
            frame_id: "base_link".into(),
            ee_position: widen(&state.ee_position),
            ee_rotation_6d: widen(&state.ee_rotation_6d),
            gripper_opening: f64::from(state.gripper_opening),
            episode_index,
            step_index,
        }
    }

    pub fn state(&self) -> RobotState {
        RobotState {
            ee_position: narrow(&self.ee_position),
            ee_rotation_6d: narrow(&self.ee_rotation_6d),
            gripper_opening: self.gripper_opening as f32,
        }
    }
}

#[derive(Serialize, Deserialize)]
pub(crate) struct ActionMsg {
    pub timestamp: Time,
    pub frame_id: String,
    pub ee_position: [f64; 3],
    pub ee_rotation_6d: [f64; 6],
    pub gripper: f64,
    pub episode_index: usize,
    pub step_index: usize,
}
per_step!(ActionMsg);

impl ActionMsg {
    pub fn new(action: &Action, time: Time, episode_index: usize, step_index: usize) -> Self {
        Self {
            timestamp: time,
            frame_id: "base_link".into(),
            ee_position: widen(&action.ee_position),
            ee_rotation_6d: widen(&action.ee_rotation_6d),
            gripper: f64::from(action.gripper),
            episode_index,
            step_index,
        }
    }

    pub fn action(&self) -> Action {
        Action {
            ee_position: narrow(&self.ee_position),
            ee_rotation_6d: narrow(&self.ee_rotation_6d),
            gripper: self.gripper as f32,
        }
    }
}

#[derive(Serialize, Deserialize)]
pub(crate) struct WrenchMsg {
    pub timestamp: Time,
    pub frame_id: String,
    pub force: [f64; 3],
    pub torque: [f64; 3],
    pub episode_index: usize,
    pub step_index: usize,
}
per_step!(WrenchMsg);

impl WrenchMsg {
    pub fn new(wrench: &Wrench, time: Time, episode_index: usize, step_index: usize) -> Self {
        Self {
            timestamp: time,
            frame_id: "base_link".into(),
            force: widen(&wrench.force),
            torque: widen(&wrench.torque),
            episode_index,
            step_index,
        }
    }

    pub fn wrench(&self) -> Wrench {
        Wrench {
            force: narrow(&self.force),
            torque: narrow(&self.torque),
        }
    }
}

#[derive(Serialize, Deserialize)]
pub(crate) struct ObjectPoseMsg {
    pub name: String,
    pub position: [f64; 3],
    pub orientation: [f64; 4],
}

#[derive(Serialize, Deserialize)]
pub(crate) struct PrivilegedMsg {
    pub timestamp: Time,
    pub object_poses: Vec<ObjectPoseMsg>,
    pub in_hand_pose: [f64; 6],
    pub finger_contact: [bool; 2],
    pub episode_index: usize,
    pub step_index: usize,
}
per_step!(PrivilegedMsg);

impl PrivilegedMsg {
    pub fn new(p: &Privileged, time: Time, episode_index: usize, step_index: usize) -> Self {
        Self {
            timestamp: time,
            object_poses: p
                .object_poses
                .iter()
                .map(|o| ObjectPoseMsg {
                    name: o.name.clone(),
                    position: widen(&o.position),
                    orientation: widen(&o.orientation),
                })
                .collect(),
            in_hand_pose: widen(&p.in_hand_pose),
            finger_contact: p.finger_contact,
            episode_index,
            step_index,
        }
    }

    pub fn privileged(&self) -> Privileged {
        Privileged {
            object_poses: self
                .object_poses
                .iter()
                .map(|o| ObjectPose {
                    name: o.name.clone(),
                    position: narrow(&o.position),
                    orientation: narrow(&o.orientation),
                })
                .collect(),
            in_hand_pose: narrow(&self.in_hand_pose),
            finger_contact: self.finger_contact,
        }
    }
}

#[derive(Serialize, Deserialize)]
pub(crate) struct PoseLabelMsg {
    pub timestamp: Time,
    pub time_s: f64,
    pub in_hand_pose: [f64; 6],
    pub finger_contact: [bool; 2],
    pub episode_index: usize,
    pub step_index: usize,
}
per_step!(PoseLabelMsg);

impl PoseLabelMsg {
    pub fn label(&self) -> [f32; 6] {
        narrow(&self.in_hand_pose)
    }

    pub fn new(
        time_s: f64,
        in_hand_pose: &[f32; 6],
        finger_contact: [bool; 2],
        time: Time,
        episode_index: usize,
        step_index: usize,
    ) -> Self {
        Self {
            timestamp: time,
            time_s,
            in_hand_pose: widen(in_hand_pose),
            finger_contact,
            episode_index,
            step_index,
        }
    }
}
