//! # poco-sim
//!
//! Contact-rich manipulation tasks simulated with a rigid-body engine (rapier3d).
#![deny(missing_docs)]

pub mod camera;
pub mod env;
pub mod error;
pub mod expert;
pub mod hand;
pub mod math;
pub mod rng;
pub mod tactile;
pub mod tasks;
pub mod world;

pub use env::{EnvConfig, SimEnv};
pub use error::{Result, SimError};
pub use expert::{InHandKnowledge, ScriptedExpert};
pub use tasks::{TASK_NAMES, Task, task_by_name};

use poco_data::{Action, Observation};

/// What one control step reports besides the observation.
#[derive(Clone, Debug, PartialEq)]
pub struct StepInfo {
    /// Control steps taken in this episode.
    pub step: usize,
    /// Whether the task's success check holds now.
    pub success: bool,
    /// Whether the episode is over (success or step limit).
    pub done: bool,
    /// Whether each finger pad (left, right) touches the grasped object.
    pub finger_contact: [bool; 2],
    /// External force on the hand and what it holds, newtons, base frame.
    pub external_force: [f32; 3],
}

/// A simulated environment stepped at the control rate.
pub trait Env {
    /// Starts a new episode; the same seed gives a bit-identical episode.
    fn reset(&mut self, seed: u64) -> Result<Observation>;
    /// Applies one action (absolute TCP target and gripper command) for one control period.
    fn step(&mut self, action: &Action) -> Result<(Observation, StepInfo)>;
}

/// A policy that acts from (privileged) observations, e.g. a scripted demonstrator.
pub trait Expert {
    /// The action for this observation.
    fn act(&mut self, observation: &Observation) -> Action;
}
