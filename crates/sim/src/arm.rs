//! The UR5 under the gripper: poco-robot's [`Robot::ur5_with_gripper`] placed in the scene as
//! kinematic link bodies, driven toward the commanded TCP pose by [`RateLimitedIk`] once per
//! control tick — a UR5 under servo control: position-controlled, kinematic links following IK at
//! the control rate (docs/tasks.md).
//!
//! Each control tick takes one damped least-squares QP step from the current joint
//! configuration `q₀` toward the tick's TCP target, bounded by the joints' position limits and
//! velocity limits (`|Δqᵢ| ≤ s · vᵢ · Δt`, `s` = [`ArmConfig::velocity_scale`]), giving `q₁`. The
//! physics substeps then move every link along the straight joint-space path
//! `q(σ) = q₀ + σ (q₁ − q₀)` with `set_next_kinematic_position`, and the gripper's palm follows
//! the forward kinematics of the robot's `tcp` frame, so the TCP moves as the joints allow, not
//! in a straight Cartesian line. The environment may stop short of `σ = 1` (force-limited
//! motion); the configuration reached is kept.
//!
//! An IK step that fails (clarabel does not solve its QP) holds the configuration; a target the
//! arm cannot reach is approached as far as the limits allow. Both are reported in
//! [`ArmTracking`], never raised.
//!
//! Collisions: the links are [`Role::Arm`] colliders that touch task objects (free or held) but
//! not the table, fixtures or the gripper, and not each other (no self-collision), so the arm
//! can knock a part over or jam a held part against its wrist as a real one would, and the
//! cameras see (and are occluded by) it. The finger links of the URDF are left out: poco-sim's
//! own force-controlled fingers ([`crate::hand`]) take their place at the same frames (the
//! robot's `tcp` is the simulated gripper's TCP). The URDF's collision cylinders become capsules
//! of the same radius and overall length (a sphere where the cylinder is shorter than its
//! diameter), whose ray casts are closed-form.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use poco_robot::{Geometry, IkSolver, LinkId, QpIk, RateLimitedIk, RateLimitedIkSettings, Robot};
use rapier3d::prelude::{ColliderBuilder, RigidBodyBuilder, RigidBodyHandle};

use crate::error::{Result, SimError, invalid};
use crate::math::{Pose, Quat, Vec3};
use crate::world::{Role, Scene};

/// Where the arm stands and how it moves.
#[derive(Clone, Debug, PartialEq)]
pub struct ArmConfig {
    /// Whether the UR5 is in the scene (default `true`). Without it the palm is a free-floating
    /// kinematic body that moves in straight Cartesian lines.
    pub enabled: bool,
    /// Position of the UR5's `base_link` in the world, metres (default `[0, 0, 0]`: at the back
    /// edge of the table, 0.42–0.56 m behind the parts).
    pub base_position: [f32; 3],
    /// Rotation of `base_link` about the world vertical, radians (default 0: the arm reaches
    /// along +x at zero joint angles).
    pub base_yaw: f32,
    /// Fraction of the URDF joint velocity limits (π rad/s) the servo may use, in (0, 1]
    /// (default 1).
    pub velocity_scale: f64,
    /// Whether the links collide with task objects (default `true`).
    pub collide_with_objects: bool,
}

impl Default for ArmConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            base_position: [0.0, 0.0, 0.0],
            base_yaw: 0.0,
            velocity_scale: 1.0,
            collide_with_objects: true,
        }
    }
}

impl ArmConfig {
    /// Checks the ranges.
    pub fn validate(&self) -> Result<()> {
        if self.base_position.iter().any(|v| !v.is_finite()) || !self.base_yaw.is_finite() {
            return Err(invalid("arm.base_position/base_yaw", "must be finite"));
        }
        if !(self.velocity_scale > 0.0 && self.velocity_scale <= 1.0) {
            return Err(invalid(
                "arm.velocity_scale",
                format!("must be in (0, 1], got {}", self.velocity_scale),
            ));
        }
        Ok(())
    }

    /// The pose of `base_link` in the world.
    pub fn base_pose(&self) -> Pose {
        Pose::from_parts(
            Vec3::from(self.base_position),
            Quat::from_rotation_z(self.base_yaw),
        )
    }
}

/// How well the arm followed the last control tick's TCP target.
///
/// Each tick the environment rate-limits the commanded TCP pose (the action) to the tick's
/// target (at most [`MotionConfig::max_speed`](crate::hand::MotionConfig) away); the servo
/// normally reaches it to within micrometres. A `position_error` of millimetres or more means a
/// joint limit, the arm's reach or the force limit stopped it; `target_error` says how far the
/// action's pose still is.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ArmTracking {
    /// Distance from the TCP the joints reached to the tick's (rate-limited) target, metres.
    pub position_error: f32,
    /// Angle between the reached and the tick's target TCP orientation, radians.
    pub rotation_error: f32,
    /// Distance from the TCP the joints reached to the action's commanded position, metres.
    pub target_error: f32,
    /// Whether a joint velocity or position limit bounded the step.
    pub limited: bool,
    /// Why the IK step failed, if it did; the arm then held its configuration.
    pub failure: Option<String>,
    /// Whether any arm link touches a task object.
    pub contact: bool,
}

/// One link body of the arm.
struct LinkBody {
    link: LinkId,
    body: RigidBodyHandle,
}

/// The UR5's kinematics, servo and link bodies in one scene.
pub struct Arm {
    robot: Robot,
    tcp: LinkId,
    servo: RateLimitedIk,
    base: Isometry3<f64>,
    q: Vec<f64>,
    links: Vec<LinkBody>,
}

/// The robot model, its `tcp` frame, the servo and the home configuration for `tcp_home`
/// (world), solved once per environment.
pub struct ArmModel {
    robot: Robot,
    tcp: LinkId,
    servo: RateLimitedIk,
    base: Isometry3<f64>,
    home: Vec<f64>,
}

impl ArmModel {
    /// Loads the UR5 with its gripper and solves the configuration that puts its `tcp` at
    /// `tcp_home` (world), from poco-robot's nominal seed.
    pub fn new(config: &ArmConfig, tcp_home: &Pose) -> Result<Self> {
        config.validate()?;
        let robot = Robot::ur5_with_gripper();
        let tcp = robot
            .link_id(poco_robot::gripper::TCP_LINK)
            .map_err(|e| SimError::Arm(e.to_string()))?;
        let servo = RateLimitedIk::new(RateLimitedIkSettings {
            velocity_scale: config.velocity_scale,
            ..RateLimitedIkSettings::default()
        })
        .map_err(|e| SimError::Arm(e.to_string()))?;
        let base = to_isometry(&config.base_pose());
        let mut seed = robot.zero_configuration();
        seed[..6].copy_from_slice(&poco_robot::UR5_HOME);
        let target = base.inverse() * to_isometry(tcp_home);
        let home = QpIk::default()
            .solve(&robot, tcp, &target, &seed)
            .map_err(|e| {
                SimError::Arm(format!("the home TCP pose is out of the arm's reach: {e}"))
            })?
            .q;
        Ok(Self {
            robot,
            tcp,
            servo,
            base,
            home,
        })
    }

    /// The home joint configuration (all movable joints of the robot, fingers at zero).
    pub fn home(&self) -> &[f64] {
        &self.home
    }

    /// Builds the arm's link bodies in `scene` at the home configuration.
    pub fn build(&self, scene: &mut Scene, config: &ArmConfig) -> Result<Arm> {
        let poses = self
            .robot
            .forward_kinematics(&self.home)
            .map_err(|e| SimError::Arm(e.to_string()))?;
        let finger_joints: Vec<_> = [
            poco_robot::gripper::LEFT_FINGER_JOINT,
            poco_robot::gripper::RIGHT_FINGER_JOINT,
        ]
        .iter()
        .filter_map(|n| self.robot.joint_id(n).ok())
        .collect();
        let mut links = Vec::new();
        for (i, link) in self.robot.links().iter().enumerate() {
            let id = LinkId(i);
            if link.collisions.is_empty() {
                continue;
            }
            let chain = self
                .robot
                .chain(id)
                .map_err(|e| SimError::Arm(e.to_string()))?;
            if chain.iter().any(|j| finger_joints.contains(j)) {
                continue;
            }
            let pose = from_isometry(&(self.base * poses[i]));
            let body = scene
                .world
                .insert_body(RigidBodyBuilder::kinematic_position_based().pose(pose));
            for c in &link.collisions {
                let shape = match c.geometry {
                    Geometry::Box { size } => ColliderBuilder::cuboid(
                        0.5 * size.x as f32,
                        0.5 * size.y as f32,
                        0.5 * size.z as f32,
                    ),
                    // A capsule of the cylinder's radius and overall length: its ray cast is
                    // closed-form, the cylinder's an iterative GJK that took over a quarter of
                    // a control step in the depth camera (measured with perf).
                    Geometry::Cylinder { radius, length } => ColliderBuilder::capsule_y(
                        (0.5 * length - radius).max(0.0) as f32,
                        radius as f32,
                    ),
                    Geometry::Capsule { radius, length } => {
                        ColliderBuilder::capsule_y(0.5 * length as f32, radius as f32)
                    }
                    Geometry::Sphere { radius } => ColliderBuilder::ball(radius as f32),
                };
                // rapier's capsules run along y, URDF's cylinders and capsules along z.
                let along_z = match c.geometry {
                    Geometry::Cylinder { .. } | Geometry::Capsule { .. } => {
                        Quat::from_rotation_x(std::f32::consts::FRAC_PI_2)
                    }
                    _ => Quat::IDENTITY,
                };
                let origin = from_isometry(&c.origin);
                let local =
                    Pose::from_parts(origin.translation, (origin.rotation * along_z).normalize());
                let color = if link.name.contains("wrist") || link.name == "shoulder_link" {
                    [0.32, 0.50, 0.72]
                } else {
                    [0.78, 0.79, 0.80]
                };
                scene.attach_collider(
                    body,
                    shape.position(local),
                    Role::Arm,
                    color,
                    config.collide_with_objects,
                );
            }
            links.push(LinkBody { link: id, body });
        }
        Ok(Arm {
            robot: self.robot.clone(),
            tcp: self.tcp,
            servo: self.servo.clone(),
            base: self.base,
            q: self.home.clone(),
            links,
        })
    }
}

impl Arm {
    /// The current joint configuration (the UR5's six joints, then the two finger joints, which
    /// poco-sim's own fingers replace and which stay at zero).
    pub fn joints(&self) -> &[f64] {
        &self.q
    }

    /// The world pose of the TCP at configuration `q`.
    pub fn tcp_at(&self, q: &[f64]) -> Result<Pose> {
        let p = self
            .robot
            .link_pose(q, self.tcp)
            .map_err(|e| SimError::Arm(e.to_string()))?;
        Ok(from_isometry(&(self.base * p)))
    }

    /// One servo tick of `dt` seconds toward the TCP pose `target` (world): the configuration
    /// to reach by the end of the tick and how close it gets. A failed step returns the current
    /// configuration with the failure recorded.
    pub fn plan_tick(&self, target: &Pose, dt: f64) -> (Vec<f64>, ArmTracking) {
        let goal = self.base.inverse() * to_isometry(target);
        match self.servo.step(&self.robot, self.tcp, &goal, &self.q, dt) {
            Ok(step) => (
                step.q,
                ArmTracking {
                    position_error: step.position_error as f32,
                    rotation_error: step.rotation_error as f32,
                    target_error: 0.0,
                    limited: step.limited,
                    failure: None,
                    contact: false,
                },
            ),
            Err(e) => {
                let reached = self.tcp_at(&self.q).unwrap_or(*target);
                (
                    self.q.clone(),
                    ArmTracking {
                        position_error: (reached.translation - target.translation).length(),
                        rotation_error: crate::math::rotation_angle(
                            (reached.rotation * target.rotation.inverse()).normalize(),
                        ),
                        target_error: 0.0,
                        limited: false,
                        failure: Some(e.to_string()),
                        contact: false,
                    },
                )
            }
        }
    }

    /// Moves every link body to its pose at `q` by the end of the next physics step and makes
    /// `q` the current configuration; returns the TCP's world pose there.
    pub fn drive(&mut self, scene: &mut Scene, q: &[f64]) -> Result<Pose> {
        let poses = self
            .robot
            .forward_kinematics(q)
            .map_err(|e| SimError::Arm(e.to_string()))?;
        for l in &self.links {
            if let Some(b) = scene.world.bodies.get_mut(l.body) {
                b.set_next_kinematic_position(from_isometry(&(self.base * poses[l.link.0])));
            }
        }
        self.q.clear();
        self.q.extend_from_slice(q);
        Ok(from_isometry(&(self.base * poses[self.tcp.0])))
    }

    /// Whether any link touches a task object now.
    pub fn touches_object(&self, scene: &Scene) -> bool {
        self.links.iter().any(|l| {
            scene.world.bodies.get(l.body).is_some_and(|b| {
                b.colliders().iter().any(|&c| {
                    scene.contacts_of(c).iter().any(|p| {
                        scene
                            .world
                            .colliders
                            .get(p.other)
                            .is_some_and(|o| crate::world::role_of(o.user_data) == Role::Object)
                    })
                })
            })
        })
    }
}

/// The configuration a fraction `s` of the way from `a` to `b`.
pub fn lerp_joints(a: &[f64], b: &[f64], s: f64) -> Vec<f64> {
    a.iter().zip(b).map(|(x, y)| x + s * (y - x)).collect()
}

/// A glam pose as a nalgebra isometry (f64).
pub fn to_isometry(p: &Pose) -> Isometry3<f64> {
    let (t, q) = (p.translation, p.rotation);
    Isometry3::from_parts(
        Translation3::new(t.x as f64, t.y as f64, t.z as f64),
        UnitQuaternion::from_quaternion(Quaternion::new(
            q.w as f64, q.x as f64, q.y as f64, q.z as f64,
        )),
    )
}

/// A nalgebra isometry (f64) as a glam pose.
pub fn from_isometry(p: &Isometry3<f64>) -> Pose {
    let t = p.translation.vector;
    let q = p.rotation.quaternion();
    Pose::from_parts(
        Vec3::new(t.x as f32, t.y as f32, t.z as f32),
        Quat::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32).normalize(),
    )
}
