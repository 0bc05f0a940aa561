//! The simulated environment: one task in one physics scene, stepped at the control rate.

use poco_types::Aabb;
use poco_types::TactileFrame;
use poco_types::{Action, ObjectPose, Observation, Privileged, RobotState};

use crate::arm::{Arm, ArmConfig, ArmModel, ArmTracking, lerp_joints};
use crate::camera::{CameraConfig, point_cloud, render_rgb};
use crate::error::{Result, SimError, invalid};
use crate::hand::{
    Gripper, GripperConfig, MotionConfig, Side, force_scale, interpolate, rate_limited,
};
use crate::math::{
    Pose, Vec3, arr, pose_to_vector, quat_arr, rotation_from_6d, rotation_to_6d, tcp_down,
};
use crate::rng::SimRng;
use crate::tactile::{TactileConfig, TactileSample, TactileSensor};
use crate::tasks::{ExpertPlan, Layout, Task, task_by_name};
use crate::world::{PhysicsConfig, Scene};
use crate::{Env, StepInfo};
use rapier3d::prelude::RigidBodyHandle;

/// The most points a rendered cloud may have (`EnvConfig::num_points`, `poco collect --points`).
pub const MAX_POINTS: usize = 100_000;

/// Everything that configures a [`SimEnv`].
///
/// [`EnvConfig::default`] is the CPU configuration: every sensor PoCoDP3 reads is on at a size
/// that keeps a control step well inside its 100 ms period on one core — 32 × 32 tactile images,
/// a 64 × 64 depth camera cropped and farthest-point sampled to `Np = 512`, and no RGB cameras
/// (only the image baseline reads them; a config that needs them sets `rgb_front`/`rgb_wrist`).
/// [`EnvConfig::paper`] is the paper's simulation resolution: 84 × 84 tactile and RGB (front and
/// wrist), a 128 × 128 depth camera, 512 points.
#[derive(Clone, Debug, PartialEq)]
pub struct EnvConfig {
    /// Control rate, Hz (default 10).
    pub control_hz: f32,
    /// Physics settings.
    pub physics: PhysicsConfig,
    /// Gripper settings.
    pub gripper: GripperConfig,
    /// TCP motion limits.
    pub motion: MotionConfig,
    /// The UR5 arm carrying the gripper.
    pub arm: ArmConfig,
    /// Tactile sensor settings (both fingers; default 32 × 32 pixels).
    pub tactile: TactileConfig,
    /// The depth camera behind the point cloud (default 64 × 64).
    pub depth_camera: CameraConfig,
    /// Points per cloud, `Np` (default 512).
    pub num_points: usize,
    /// Front RGB camera, `None` to skip it (default `None`).
    pub rgb_front: Option<CameraConfig>,
    /// Wrist RGB camera (pose in the TCP frame), `None` to skip it (default `None`).
    pub rgb_wrist: Option<CameraConfig>,
    /// Override of the task's step limit.
    pub max_steps: Option<usize>,
    /// Override of the floor of the task's point-cloud crop box (z, metres; the tasks start it
    /// [`crate::tasks::TABLE_CLEARANCE`] above the table top; `Some(-0.005)` keeps the table).
    pub crop_floor: Option<f32>,
}

/// Tactile image side of the default (CPU) configuration, pixels.
pub const DEFAULT_TACTILE_SIZE: usize = 32;
/// Depth image side of the default (CPU) configuration, pixels.
pub const DEFAULT_DEPTH_SIZE: usize = 64;

impl Default for EnvConfig {
    fn default() -> Self {
        Self {
            control_hz: 10.0,
            physics: PhysicsConfig::default(),
            gripper: GripperConfig::default(),
            motion: MotionConfig::default(),
            arm: ArmConfig::default(),
            tactile: TactileConfig::default().with_resolution(DEFAULT_TACTILE_SIZE),
            depth_camera: CameraConfig::front(DEFAULT_DEPTH_SIZE, DEFAULT_DEPTH_SIZE),
            num_points: 512,
            rgb_front: None,
            rgb_wrist: None,
            max_steps: None,
            crop_floor: None,
        }
    }
}

impl EnvConfig {
    /// The paper's simulated sensors (Sec. V "Implementation Details"): 84 × 84 tactile images
    /// and front and wrist RGB cameras, 512 points (from a 128 × 128 depth camera).
    pub fn paper() -> Self {
        Self {
            tactile: TactileConfig::default(),
            depth_camera: CameraConfig::front(128, 128),
            rgb_front: Some(CameraConfig::front(84, 84)),
            rgb_wrist: Some(CameraConfig::wrist(84, 84)),
            ..Self::default()
        }
    }
}

impl EnvConfig {
    /// Checks every field before any work starts.
    pub fn validate(&self) -> Result<()> {
        if !(self.control_hz.is_finite() && self.control_hz > 0.0 && self.control_hz <= 100.0) {
            return Err(invalid("control_hz", "must be in (0, 100]"));
        }
        self.physics.validate()?;
        let ratio = self.physics.physics_hz / self.control_hz;
        if (ratio - ratio.round()).abs() > 1e-3 || ratio < 1.0 {
            return Err(invalid(
                "physics.physics_hz",
                format!(
                    "must be a whole multiple of control_hz, got {} / {}",
                    self.physics.physics_hz, self.control_hz
                ),
            ));
        }
        self.gripper.validate()?;
        self.motion.validate()?;
        self.arm.validate()?;
        self.tactile.validate()?;
        if (self.tactile.gel_height_mm * 1e-3 - self.gripper.gel_height).abs() > 1e-6 {
            return Err(invalid(
                "gripper.gel_height",
                "must equal tactile.gel_height_mm / 1000",
            ));
        }
        self.depth_camera.validate("depth_camera")?;
        if let Some(c) = &self.rgb_front {
            c.validate("rgb_front")?;
        }
        if let Some(c) = &self.rgb_wrist {
            c.validate("rgb_wrist")?;
        }
        if self.num_points == 0 || self.num_points > MAX_POINTS {
            return Err(invalid(
                "num_points",
                format!("must be in 1..={MAX_POINTS}"),
            ));
        }
        if let Some(z) = self.crop_floor
            && !(z.is_finite() && z < 0.30)
        {
            return Err(invalid(
                "crop_floor",
                "must be finite and below the crop box top",
            ));
        }
        if self.max_steps == Some(0) {
            return Err(invalid("max_steps", "must be positive"));
        }
        Ok(())
    }

    /// Physics steps per control step.
    pub fn substeps_per_control(&self) -> usize {
        (self.physics.physics_hz / self.control_hz).round() as usize
    }
}

/// The TCP pose the gripper starts each episode at.
pub fn home_pose() -> Pose {
    Pose::from_parts(Vec3::new(0.42, 0.0, 0.25), tcp_down(0.0))
}

/// A running episode's state.
struct Episode {
    scene: Scene,
    gripper: Gripper,
    layout: Layout,
    sensors: [TactileSensor; 2],
    noise: SimRng,
    seed: u64,
    steps: usize,
    done: bool,
    success: bool,
    external_force: Vec3,
    last_tactile: Option<[TactileSample; 2]>,
    arm: Option<Arm>,
    tracking: ArmTracking,
}

/// A poco task in rapier3d with all of poco's sensors.
pub struct SimEnv {
    config: EnvConfig,
    task: Box<dyn Task>,
    workspace: Aabb,
    arm_model: Option<ArmModel>,
    episode: Option<Episode>,
}

impl SimEnv {
    /// An environment for the named task.
    pub fn new(task: &str, config: EnvConfig) -> Result<Self> {
        config.validate()?;
        let task = task_by_name(task)?;
        let (mut lo, hi) = task.workspace();
        if let Some(z) = config.crop_floor {
            lo[2] = z;
        }
        let workspace = Aabb::new(lo, hi)?;
        let arm_model = if config.arm.enabled {
            Some(ArmModel::new(&config.arm, &home_pose())?)
        } else {
            None
        };
        Ok(Self {
            config,
            task,
            workspace,
            arm_model,
            episode: None,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &EnvConfig {
        &self.config
    }

    /// The task.
    pub fn task(&self) -> &dyn Task {
        self.task.as_ref()
    }

    /// The workspace crop box of the point cloud.
    pub fn workspace(&self) -> &Aabb {
        &self.workspace
    }

    /// The episode's layout (objects, grasp offset, expert plan), once reset.
    pub fn layout(&self) -> Option<&Layout> {
        self.episode.as_ref().map(|e| &e.layout)
    }

    /// The physics scene, once reset.
    pub fn scene(&self) -> Option<&Scene> {
        self.episode.as_ref().map(|e| &e.scene)
    }

    /// The physics scene, mutably (tests push objects with it).
    pub fn scene_mut(&mut self) -> Option<&mut Scene> {
        self.episode.as_mut().map(|e| &mut e.scene)
    }

    /// The arm, once reset (`None` when [`ArmConfig::enabled`] is off).
    pub fn arm(&self) -> Option<&Arm> {
        self.episode.as_ref().and_then(|e| e.arm.as_ref())
    }

    /// The gripper, once reset.
    pub fn gripper(&self) -> Option<&Gripper> {
        self.episode.as_ref().map(|e| &e.gripper)
    }

    /// The last tactile samples (left, right) with their physical quantities.
    pub fn last_tactile(&self) -> Option<&[TactileSample; 2]> {
        self.episode.as_ref().and_then(|e| e.last_tactile.as_ref())
    }

    /// The no-contact reference images (left, right), noise-free.
    pub fn reference_images(&self) -> Option<[poco_types::TactileImage; 2]> {
        self.episode.as_ref().map(|e| {
            [
                e.sensors[0].reference_image().clone(),
                e.sensors[1].reference_image().clone(),
            ]
        })
    }

    /// The seed of the running episode.
    pub fn seed(&self) -> Option<u64> {
        self.episode.as_ref().map(|e| e.seed)
    }

    /// Sets the gripper's grip-force scale (pose-data collection varies it per grasp).
    pub fn set_grip_force_scale(&mut self, scale: f32) {
        if let Some(e) = self.episode.as_mut() {
            e.gripper.set_force_scale(scale);
        }
    }

    fn running(&mut self) -> Result<&mut Episode> {
        self.episode
            .as_mut()
            .ok_or_else(|| SimError::NotRunning("call reset(seed) first".into()))
    }

    /// The observation of the current state.
    pub fn observe(&mut self) -> Result<Observation> {
        let config = self.config.clone();
        let workspace = self.workspace;
        let e = self.running()?;
        let tcp = e.gripper.tcp_pose(&e.scene);
        let cloud = point_cloud(
            &e.scene,
            &config.depth_camera,
            &config.depth_camera.local_pose(),
            &workspace,
            config.num_points,
        )?;
        let rgb_front = match &config.rgb_front {
            Some(c) => Some(render_rgb(&e.scene, c, &c.local_pose())?),
            None => None,
        };
        let rgb_wrist = match &config.rgb_wrist {
            Some(c) => Some(render_rgb(&e.scene, c, &(tcp * c.local_pose()))?),
            None => None,
        };
        let left = e.sensors[0].sample(&e.scene, &e.gripper, &mut e.noise);
        let right = e.sensors[1].sample(&e.scene, &e.gripper, &mut e.noise);
        let tactile = TactileFrame {
            left: left.reading.clone(),
            right: right.reading.clone(),
        };
        let privileged = privileged_state(&e.scene, &e.gripper, &e.layout, [&left, &right]);
        e.last_tactile = Some([left, right]);
        Ok(Observation {
            time_s: e.scene.time,
            point_cloud: cloud,
            rgb_front,
            rgb_wrist,
            tactile,
            state: RobotState {
                ee_position: arr(tcp.translation),
                ee_rotation_6d: rotation_to_6d(tcp.rotation),
                gripper_opening: e.gripper.opening(&e.scene),
            },
            // No force/torque sensor is simulated.
            wrench: None,
            privileged,
        })
    }
}

/// Object poses, the in-hand pose of the grasped object and the pads' contact flags.
fn privileged_state(
    scene: &Scene,
    gripper: &Gripper,
    layout: &Layout,
    tactile: [&TactileSample; 2],
) -> Privileged {
    let object_poses = layout
        .bodies
        .iter()
        .filter_map(|nb| {
            scene.world.bodies.get(nb.body).map(|b| ObjectPose {
                name: nb.name.clone(),
                position: arr(b.translation()),
                orientation: quat_arr(*b.rotation()),
            })
        })
        .collect();
    // The stage whose object a pad presses (the layout's target for one-stage tasks); the
    // contact flags and the label are that object's, relative to that stage's nominal grasp.
    let presses = |k: usize, body: RigidBodyHandle| {
        tactile[k].wrench.object == Some(body) && tactile[k].wrench.normal_force > 0.1
    };
    let stage_object = |i: usize, stage: &ExpertPlan| {
        if i == 0 {
            Some(layout.target)
        } else {
            layout.bodies.get(stage.object).map(|b| b.body)
        }
    };
    let (plan, object) = layout
        .plan
        .stages()
        .enumerate()
        .filter_map(|(i, stage)| stage_object(i, stage).map(|b| (stage, b)))
        .find(|&(_, b)| presses(0, b) || presses(1, b))
        .unwrap_or((&layout.plan, layout.target));
    let finger_contact = [presses(0, object), presses(1, object)];
    let in_hand_pose = if finger_contact[0] && finger_contact[1] {
        let tcp = gripper.tcp_pose(scene);
        let obj = crate::tasks::body_pose(scene, object);
        pose_to_vector(&in_hand_label(&(tcp.inverse() * obj), plan))
    } else {
        [0.0; 6]
    };
    Privileged {
        object_poses,
        in_hand_pose,
        finger_contact,
    }
}

/// The in-hand pose label of eq. 3: the in-hand pose `P = TCP⁻¹ · object` relative to the task's
/// nominal grasp, `L = P · P_nom⁻¹` (identity for a grasp without offset).
///
/// `P` itself is a half-turn plus the grasp tilt (the TCP points down, object frames up), where
/// the log map's sign flips between nearby grasps; `L` is the grasp offset's inverse expressed in
/// the TCP frame, a rotation of at most the task's tilt range, well inside the log map's smooth
/// range. [`in_hand_from_label`] inverts it.
pub fn in_hand_label(in_hand: &Pose, plan: &ExpertPlan) -> Pose {
    *in_hand * plan.nominal_in_hand.inverse()
}

/// The in-hand pose `P = L · P_nom` from its label (the inverse of [`in_hand_label`]).
pub fn in_hand_from_label(label: &Pose, plan: &ExpertPlan) -> Pose {
    *label * plan.nominal_in_hand
}

/// External force on the hand and what it holds: contacts of the hand's colliders with
/// anything else, plus contacts of held objects with anything but the hand (newtons, world).
fn external_force(scene: &Scene, gripper: &Gripper) -> Vec3 {
    let mut held = Vec::new();
    if let Some(a) = gripper.attachment() {
        held.push(a.object);
    }
    for &f in &gripper.finger_colliders {
        for c in scene.contacts_of(f) {
            if let Some(p) = scene
                .world
                .colliders
                .get(c.other)
                .and_then(|co| co.parent())
                && !held.contains(&p)
            {
                held.push(p);
            }
        }
    }
    let is_inside = |h: rapier3d::prelude::ColliderHandle| {
        gripper.owns(h)
            || scene
                .world
                .colliders
                .get(h)
                .and_then(|c| c.parent())
                .is_some_and(|p| held.contains(&p))
    };
    let mut total = Vec3::ZERO;
    let mut colliders: Vec<rapier3d::prelude::ColliderHandle> = vec![gripper.palm_collider];
    colliders.extend(gripper.finger_colliders);
    for &b in &held {
        if let Some(body) = scene.world.bodies.get(b) {
            colliders.extend(body.colliders().iter().copied());
        }
    }
    for c in colliders {
        for p in scene.contacts_of(c) {
            if !is_inside(p.other) {
                total += p.force;
            }
        }
    }
    total
}

fn action_pose(action: &Action) -> Result<(Pose, f32)> {
    if action.ee_position.iter().any(|v| !v.is_finite()) {
        return Err(SimError::InvalidAction(format!(
            "ee_position not finite: {:?}",
            action.ee_position
        )));
    }
    let Some(rot) = rotation_from_6d(&action.ee_rotation_6d) else {
        return Err(SimError::InvalidAction(format!(
            "ee_rotation_6d is not finite or its columns are parallel: {:?}",
            action.ee_rotation_6d
        )));
    };
    if !(action.gripper.is_finite() && (-1e-3..=1.0 + 1e-3).contains(&action.gripper)) {
        return Err(SimError::InvalidAction(format!(
            "gripper must be in [0, 1], got {}",
            action.gripper
        )));
    }
    Ok((
        Pose::from_parts(Vec3::from(action.ee_position), rot),
        action.gripper.clamp(0.0, 1.0),
    ))
}

impl Env for SimEnv {
    fn reset(&mut self, seed: u64) -> Result<Observation> {
        let mut rng = SimRng::new(seed);
        let mut scene = Scene::new(self.config.physics.clone())?;
        let layout = self.task.setup(&mut scene, &mut rng)?;
        let gripper = Gripper::build(&mut scene, self.config.gripper.clone(), home_pose())?;
        let arm = match &self.arm_model {
            Some(model) => Some(model.build(&mut scene, &self.config.arm)?),
            None => None,
        };
        let sensors = [
            TactileSensor::new(self.config.tactile.clone(), Side::Left)?,
            TactileSensor::new(self.config.tactile.clone(), Side::Right)?,
        ];
        let noise = rng.fork(0x7AC7);
        let mut episode = Episode {
            scene,
            gripper,
            layout,
            sensors,
            noise,
            seed,
            steps: 0,
            done: false,
            success: false,
            external_force: Vec3::ZERO,
            last_tactile: None,
            arm,
            tracking: ArmTracking::default(),
        };
        // Let the objects settle on the table (0.2 s).
        let home = home_pose();
        for _ in 0..(0.2 * self.config.physics.physics_hz) as usize {
            episode.gripper.drive_palm(&mut episode.scene, home);
            episode.gripper.update_motors(&mut episode.scene);
            episode.scene.step();
        }
        episode.scene.time = 0.0;
        self.episode = Some(episode);
        self.observe()
    }

    fn step(&mut self, action: &Action) -> Result<(Observation, StepInfo)> {
        let (target, grip) = action_pose(action)?;
        let config = self.config.clone();
        let n = config.substeps_per_control();
        let max_steps = config.max_steps.unwrap_or_else(|| self.task.max_steps());
        let task = &self.task;
        let Some(e) = self.episode.as_mut() else {
            return Err(SimError::NotRunning("call reset(seed) first".into()));
        };
        if e.done {
            return Err(SimError::NotRunning(
                "the episode is done; call reset(seed)".into(),
            ));
        }
        let control_dt = 1.0 / config.control_hz;
        let start = e.gripper.tcp_pose(&e.scene);
        let goal = rate_limited(&start, &target, &config.motion, control_dt);
        e.gripper.set_command(grip);
        // The arm's servo plans the tick's joint motion toward the goal; without an arm the
        // palm moves along the straight Cartesian path to it.
        let plan = e.arm.as_ref().map(|arm| {
            (
                arm.joints().to_vec(),
                arm.plan_tick(&goal, control_dt as f64),
            )
        });
        let pose_at = |arm: Option<&Arm>, s: f32| -> Result<Pose> {
            match (arm, &plan) {
                (Some(arm), Some((q0, (q1, _)))) => arm.tcp_at(&lerp_joints(q0, q1, s as f64)),
                _ => Ok(interpolate(&start, &goal, s)),
            }
        };
        let mut progress = 0.0f32;
        let mut current = start;
        for _ in 0..n {
            let next_full = pose_at(e.arm.as_ref(), (progress + 1.0 / n as f32).min(1.0))?;
            let motion = next_full.translation - current.translation;
            let scale = force_scale(e.external_force, motion, config.motion.force_limit);
            progress = (progress + scale / n as f32).min(1.0);
            current = match (e.arm.as_mut(), &plan) {
                (Some(arm), Some((q0, (q1, _)))) => {
                    arm.drive(&mut e.scene, &lerp_joints(q0, q1, progress as f64))?
                }
                _ => interpolate(&start, &goal, progress),
            };
            e.gripper.drive_palm(&mut e.scene, current);
            e.gripper.update_motors(&mut e.scene);
            e.scene.step();
            e.gripper.update_attachment(&mut e.scene);
            e.external_force = external_force(&e.scene, &e.gripper);
        }
        e.tracking = match (&e.arm, plan) {
            (Some(arm), Some((_, (_, mut tracking)))) => {
                // Measured at the configuration reached (the force limit may stop it early).
                let reached = arm.tcp_at(arm.joints())?;
                tracking.position_error = (reached.translation - goal.translation).length();
                tracking.rotation_error = crate::math::rotation_angle(
                    (reached.rotation * goal.rotation.inverse()).normalize(),
                );
                tracking.target_error = (reached.translation - target.translation).length();
                tracking.contact = arm.touches_object(&e.scene);
                tracking
            }
            _ => ArmTracking::default(),
        };
        if !e.scene.is_finite() {
            return Err(SimError::Diverged(format!(
                "non-finite body state at step {}",
                e.steps
            )));
        }
        e.steps += 1;
        e.success = task.success(&e.layout, &e.scene, &e.gripper);
        e.done = e.success || e.steps >= max_steps;
        let (steps, success, done, force) = (e.steps, e.success, e.done, e.external_force);
        let arm = e.tracking.clone();
        let obs = self.observe()?;
        let info = StepInfo {
            step: steps,
            success,
            done,
            finger_contact: obs.privileged.finger_contact,
            external_force: arr(force),
            arm,
        };
        Ok((obs, info))
    }
}
