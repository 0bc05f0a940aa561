//! Episodes (a demonstration: steps plus metadata) and pose sequences (the pose estimator's
//! training data). The checks they must pass are in `check.rs`.

use std::collections::BTreeMap;

use poco_types::{PoseSample, SensorSpec, Step};

/// Width and height of an RGB camera, pixels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CameraResolution {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
}

/// What every step of an episode carries, and at which size. All episodes of one file share it:
/// it fixes the file's channels and the shapes the reader insists on.
#[derive(Clone, Debug, PartialEq)]
pub struct SensorSettings {
    /// Points per cloud (`Np`, 512 in the paper).
    pub num_points: usize,
    /// Whether clouds carry an RGB colour per point.
    pub point_colors: bool,
    /// The front RGB camera's resolution, `None` when it is not recorded.
    pub rgb_front: Option<CameraResolution>,
    /// The wrist RGB camera's resolution, `None` when it is not recorded.
    pub rgb_wrist: Option<CameraResolution>,
    /// Geometry of both fingertip sensors (PoCoDP3's gripper carries two identical sensors):
    /// image size, gel size and marker grid.
    pub tactile: SensorSpec,
    /// Whether every step carries a wrist force/torque reading ([`poco_types::Wrench`] in
    /// [`poco_types::Observation::wrench`], channel [`crate::topics::WRENCH`]). Files written
    /// before the flag existed have no such channel and read as `false`.
    pub wrench: bool,
}

/// Metadata of one episode.
///
/// The step count is not a field: it is `steps.len()` of the [`Episode`], and the writer stores
/// it in the file so a reader can tell a complete episode from a cut one.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeMeta {
    /// Task name as the simulator knows it (e.g. `"plug-insert"`).
    pub task: String,
    /// Seed that initialised the environment (object poses, grasp offsets).
    pub seed: u64,
    /// Whether the task's success check passed at the end.
    pub success: bool,
    /// Control rate, steps per second (10 in the paper's setting).
    pub control_rate_hz: f64,
    /// Name of the scripted expert (or teleoperator) that produced the actions.
    pub expert: String,
    /// What each step carries and at which size.
    pub sensors: SensorSettings,
    /// Free-form settings worth keeping with the data (noise levels, randomisation ranges, ...).
    pub extra: BTreeMap<String, String>,
}

/// One demonstration: its metadata and its steps in time order.
#[derive(Clone, Debug, PartialEq)]
pub struct Episode {
    /// Metadata.
    pub meta: EpisodeMeta,
    /// Steps, in time order.
    pub steps: Vec<Step>,
}

impl Episode {
    /// Number of steps.
    pub fn step_count(&self) -> usize {
        self.steps.len()
    }

    /// The episode as pose-estimator samples: each step's tactile frame with its privileged
    /// in-hand pose label and contact flags.
    pub fn pose_samples(&self) -> impl Iterator<Item = PoseSample> + '_ {
        self.steps.iter().map(|s| PoseSample {
            time_s: s.observation.time_s,
            tactile: s.observation.tactile.clone(),
            in_hand_pose: s.observation.privileged.in_hand_pose,
            finger_contact: s.observation.privileged.finger_contact,
        })
    }
}

/// Metadata of one pose sequence.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseSequenceMeta {
    /// Task (and so object) the sequence was recorded on.
    pub task: String,
    /// Seed of the sequence (object, grasp offset and motion).
    pub seed: u64,
    /// Name of the held object whose pose is the label.
    pub object: String,
    /// Samples per second.
    pub sample_rate_hz: f64,
    /// Name of the procedure that generated the grasps and motions.
    pub generator: String,
    /// Geometry of both fingertip sensors.
    pub tactile: SensorSpec,
    /// Free-form settings worth keeping with the data.
    pub extra: BTreeMap<String, String>,
}

/// A sequence of labelled tactile samples: the unit `poco collect-pose` writes.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseSequence {
    /// Metadata.
    pub meta: PoseSequenceMeta,
    /// Samples, in time order.
    pub samples: Vec<PoseSample>,
}
