//! Task definitions and the registry by name.
//!
//! A task places its fixtures and objects (randomised within documented ranges), draws the
//! randomised grasp offset, says what the scripted expert should do (an [`ExpertPlan`]) and
//! judges success exactly. Every grasped part has a grip face smaller than the gel, so the
//! contact patch's position and angle in the tactile image reveal the in-hand pose, while the
//! fingers hide the same part from the cameras.

pub mod nut_square;
pub mod plug_insert;
pub mod threading;
pub mod tool_hang;
pub mod toothbrush_insert;
pub mod wrench_hang;

pub use nut_square::NutSquare;
pub use plug_insert::PlugInsert;
pub use threading::Threading;
pub use tool_hang::ToolHang;
pub use toothbrush_insert::ToothbrushInsert;
pub use wrench_hang::WrenchHang;

use rapier3d::prelude::RigidBodyHandle;

use crate::error::{Result, SimError};
use crate::hand::Gripper;
use crate::math::{Pose, Quat, Vec3};
use crate::rng::SimRng;
use crate::world::Scene;

/// The randomised grasp offset, applied in the TCP frame to the nominal grasp.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GraspOffset {
    /// Shift along TCP `x` (along the grip face, image `u`), metres.
    pub along: f32,
    /// Shift along TCP `z` (deeper or shallower grasp, image `v`), metres.
    pub depth: f32,
    /// Tilt about the closing axis (TCP `y`), radians.
    pub tilt: f32,
}

/// The range a task draws its [`GraspOffset`] from: uniform in `±along`, `[depth.0, depth.1]`
/// and `±tilt`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OffsetRange {
    /// Half range of the shift along TCP `x`, metres.
    pub along: f32,
    /// Range of the shift along TCP `z`, metres (`lo`, `hi`).
    pub depth: (f32, f32),
    /// Half range of the tilt about the closing axis, radians.
    pub tilt: f32,
}

impl OffsetRange {
    /// Draws an offset (along, then depth, then tilt from `rng`).
    pub fn sample(&self, rng: &mut SimRng) -> GraspOffset {
        GraspOffset::sample(rng, self.along, self.depth, self.tilt)
    }
}

impl GraspOffset {
    /// Draws an offset uniformly within `±ranges` (`depth` within `[depth_lo, depth_hi]`).
    pub fn sample(rng: &mut SimRng, along: f32, depth: (f32, f32), tilt: f32) -> Self {
        Self {
            along: rng.symmetric(along),
            depth: rng.range(depth.0, depth.1),
            tilt: rng.symmetric(tilt),
        }
    }

    /// The offset as a pose in the TCP frame.
    pub fn pose(&self) -> Pose {
        Pose::from_parts(
            Vec3::new(self.along, 0.0, self.depth),
            Quat::from_rotation_y(self.tilt),
        )
    }
}

/// What the scripted expert needs to know about an episode (privileged).
#[derive(Clone, Debug)]
pub struct ExpertPlan {
    /// TCP pose to grasp at, world (nominal grasp composed with the random offset).
    pub grasp_tcp: Pose,
    /// The in-hand pose (object in TCP frame) a grasp without offset would give: what an expert
    /// that ignores the offset assumes.
    pub nominal_in_hand: Pose,
    /// Goal pose of the grasped object (its body frame), world.
    pub goal: Pose,
    /// Direction the object moves in the contact phase, world, unit length: `−Z` for the tasks
    /// that insert, hang or place from above, horizontal for `threading`.
    pub insert_axis: Vec3,
    /// Distance of the pre-goal pose before the goal along [`insert_axis`](Self::insert_axis)
    /// (its height above the goal for a vertical insertion), metres.
    pub approach_height: f32,
    /// How far past the goal (along the insertion axis) the expert pushes, metres.
    pub overshoot: f32,
    /// Speed of the final contact motion, m/s.
    pub insert_speed: f32,
    /// Whether the expert opens the gripper at the goal (hanging and placing tasks).
    pub release: bool,
    /// Height of the lift after grasping, metres.
    pub lift_height: f32,
    /// Index in [`Layout::bodies`] of the object this plan moves (0, the layout's target, for
    /// one-stage tasks).
    pub object: usize,
    /// `Some(i)`: [`goal`](Self::goal) is relative to body `i` of [`Layout::bodies`], wherever
    /// that body is when the expert acts (a fixture placed by an earlier stage); `None`: world.
    pub goal_on: Option<usize>,
    /// The next stage, begun after this one has released and retracted (`tool-hang`).
    pub then: Option<Box<ExpertPlan>>,
}

impl ExpertPlan {
    /// This plan and the stages after it, in order.
    pub fn stages(&self) -> impl Iterator<Item = &ExpertPlan> {
        std::iter::successors(Some(self), |p| p.then.as_deref())
    }
}

/// One named body of a task, for privileged object poses.
#[derive(Clone, Debug)]
pub struct NamedBody {
    /// Name (e.g. `"plug"`, `"socket"`).
    pub name: String,
    /// Its rigid body.
    pub body: RigidBodyHandle,
}

/// One episode's placement of a task.
#[derive(Clone, Debug)]
pub struct Layout {
    /// The task's bodies, the grasped object first.
    pub bodies: Vec<NamedBody>,
    /// The object to grasp.
    pub target: RigidBodyHandle,
    /// The fixture the object goes onto or into.
    pub fixture: RigidBodyHandle,
    /// The drawn grasp offset.
    pub offset: GraspOffset,
    /// The expert's plan.
    pub plan: ExpertPlan,
}

/// A contact-rich task.
pub trait Task: Send + Sync {
    /// Registry name (`plug-insert`, …).
    fn name(&self) -> &'static str;
    /// One-line description.
    fn description(&self) -> &'static str;
    /// Episode step limit at 10 Hz.
    fn max_steps(&self) -> usize;
    /// Workspace crop box for the point cloud, `(min, max)` in the base frame.
    ///
    /// The box starts [`TABLE_CLEARANCE`] above the table top, as DP3 crops its clouds: the
    /// table plane would otherwise take most of the farthest-point-sampling budget (≈ 94 % of
    /// 512 points at the first step of `plug-insert`), leaving one or two points on the plug.
    fn workspace(&self) -> ([f32; 3], [f32; 3]) {
        ([0.30, -0.25, TABLE_CLEARANCE], [0.68, 0.25, 0.30])
    }
    /// The range [`setup`](Self::setup) draws the grasp offset from.
    fn grasp_offset_range(&self) -> OffsetRange;
    /// Places fixtures and objects, draws the grasp offset; `rng` is the episode's.
    fn setup(&self, scene: &mut Scene, rng: &mut SimRng) -> Result<Layout>;
    /// Whether the episode is solved now (exact check).
    fn success(&self, layout: &Layout, scene: &Scene, gripper: &Gripper) -> bool;
}

/// Height above the table top (z = 0) where the point-cloud crop box starts, metres.
pub const TABLE_CLEARANCE: f32 = 0.004;

/// Names of the registered tasks.
pub const TASK_NAMES: [&str; 6] = [
    "plug-insert",
    "wrench-hang",
    "nut-square",
    "tool-hang",
    "threading",
    "toothbrush-insert",
];

/// The task of that name.
pub fn task_by_name(name: &str) -> Result<Box<dyn Task>> {
    match name {
        "plug-insert" => Ok(Box::new(PlugInsert)),
        "wrench-hang" => Ok(Box::new(WrenchHang)),
        "nut-square" => Ok(Box::new(NutSquare)),
        "tool-hang" => Ok(Box::new(ToolHang)),
        "threading" => Ok(Box::new(Threading)),
        "toothbrush-insert" => Ok(Box::new(ToothbrushInsert)),
        _ => Err(SimError::UnknownTask {
            name: name.to_string(),
            known: TASK_NAMES.join(", "),
        }),
    }
}

/// Adds the table (top face at z = 0).
pub(crate) fn add_table(scene: &mut Scene) -> RigidBodyHandle {
    use crate::world::BoxPart;
    scene.add_fixed(
        Pose::from_translation(Vec3::new(0.45, 0.0, -0.02)),
        &[BoxPart::at(Vec3::new(0.45, 0.45, 0.02), Vec3::ZERO)],
        [0.55, 0.47, 0.38],
        0.6,
    )
}

/// Pose of `body`, identity if missing.
pub(crate) fn body_pose(scene: &Scene, body: RigidBodyHandle) -> Pose {
    scene
        .world
        .bodies
        .get(body)
        .map(|b| *b.position())
        .unwrap_or(Pose::IDENTITY)
}

/// Whether the gripper holds `body` (attached) or any finger touches it.
pub(crate) fn fingers_touch(scene: &Scene, gripper: &Gripper, body: RigidBodyHandle) -> bool {
    if gripper.attachment().is_some_and(|a| a.object == body) {
        return true;
    }
    gripper.finger_colliders.iter().any(|&f| {
        scene.contacts_of(f).iter().any(|c| {
            scene
                .world
                .colliders
                .get(c.other)
                .and_then(|co| co.parent())
                == Some(body)
        })
    })
}

/// The yaw (about world z) of the pose's x axis.
pub(crate) fn yaw_of(q: Quat) -> f32 {
    let x = q * Vec3::X;
    x.y.atan2(x.x)
}

/// Tilt of a body's z axis from the world vertical, radians.
pub(crate) fn tilt_of(q: Quat) -> f32 {
    (q * Vec3::Z).dot(Vec3::Z).clamp(-1.0, 1.0).acos()
}
