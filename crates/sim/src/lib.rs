//! # poco-sim
//!
//! Contact-rich manipulation tasks simulated with a rigid-body engine (rapier3d 0.36, set up as
//! docs/methods.md §7 measured: contact recycling off, `length_unit` 0.02, stiff contacts
//! at 1000 Hz / ζ 10, Coulomb friction, 250 Hz physics with 4 substeps), with the gripper on a
//! UR5 whose kinematic links follow poco-robot's rate-limited IK at the control rate ([`arm`]),
//! seen through the sensors
//! PoCoDP3 uses: a ray-cast depth camera turned into an `Np`-point cloud with poco-pointcloud,
//! front and wrist RGB cameras, and a FOTS-style visuotactile sensor on each finger pad
//! ([`tactile`]). The in-hand pose of the grasped part is hidden from the cameras by the fingers
//! but shows in the tactile contact patch.
//!
//! Traits: [`Env`] (`reset(seed)`, `step(action)`), [`Expert`] (scripted demonstrators on
//! privileged state) and [`Task`] (layout, randomisation, exact success check), with a registry
//! by name ([`task_by_name`], [`TASK_NAMES`]: `plug-insert`, `wrench-hang`, `nut-square`,
//! `threading`, `toothbrush-insert`).
//! [`pose_data`] collects the pose-estimator data of paper Sec. IV-A.
//!
//! ```
//! use poco_sim::{Env, EnvConfig, Expert, InHandKnowledge, ScriptedExpert, SimEnv};
//!
//! // The CPU configuration: 32 × 32 tactile images, 512 points, no RGB.
//! let mut env = SimEnv::new("plug-insert", EnvConfig::default())?;
//! let mut obs = env.reset(0)?;
//! assert_eq!(obs.point_cloud.len(), 512);
//! let plan = env.layout().unwrap().plan.clone();
//! let mut expert = ScriptedExpert::new(plan, InHandKnowledge::Measured);
//! for _ in 0..30 {
//!     let (next, info) = env.step(&expert.act(&obs))?;
//!     obs = next;
//!     if info.done { break; }
//! }
//! // After 3 s the plug is in hand: both pads touch it and its in-hand pose is known.
//! assert_eq!(obs.privileged.finger_contact, [true, true]);
//! # Ok::<(), poco_sim::SimError>(())
//! ```
#![deny(missing_docs)]

pub mod arm;
pub mod camera;
pub mod env;
pub mod error;
pub mod expert;
pub mod hand;
pub mod math;
pub mod pose_data;
pub mod rng;
pub mod tactile;
pub mod tasks;
pub mod world;

pub use env::{EnvConfig, MAX_POINTS, SimEnv};
pub use error::{Result, SimError};
pub use expert::{ActionNoise, InHandKnowledge, ScriptedExpert};
pub use tasks::{TASK_NAMES, Task, task_by_name};

use poco_types::{Action, Observation};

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
    /// How the arm followed the tick's TCP target (IK residual, limits, failure, contact with
    /// objects); all zero without an arm.
    pub arm: arm::ArmTracking,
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
