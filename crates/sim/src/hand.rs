//! The two-finger gripper in the physics scene and the force-limited motion of its palm.
//!
//! Model (documented choice, issue 6: "grasping that holds objects under task forces without
//! jitter, and lets them rotate or slip in hand"): **pads that squeeze, plus a compliant
//! attachment while both pads hold the object.** The palm is kinematic (it follows the arm's
//! flange, as a UR5 under servo control does). Each finger is a dynamic body on a prismatic joint
//! driven by a force-based position motor; the two motors are coupled in software like a parallel
//! gripper's linkage: in free air both track the commanded half-opening (ramped at the finger
//! speed limit); once blocked by an object their target is latched `F_grip / k` inside the
//! contact, so each pad presses with about `F_grip` and an off-centre object meets a centring
//! stiffness `k`.
//!
//! A pure Coulomb friction grasp of the task parts (tall, thin grip faces held near one end) was
//! measured to build internal friction couples of ±10 N between the two pads within a second of
//! closing, tilting the part and creeping. So once both pads press the same object with at least
//! half the grip force, the grasp becomes a **compliant attachment**: a 6-DoF spring
//! (force-based joint motors, [`GripperConfig::attach_stiffness`]) from the palm to the object,
//! anchored at the in-hand pose reached when the grasp closed; the fingers hold their positions
//! and the pad–object contacts are switched off (the pads press with the commanded grip force,
//! which the tactile sensors report as the normal load). The spring is the
//! gel's compliance: its deflection gives the shear force and twist torque the sensors report.
//! Its force is capped at the friction limit `μ (F_left + F_right)` (torque at the twist limit);
//! past the cap the object **slips** — the anchor is moved so the spring stays at the cap — so
//! external contacts rotate or shift the object in hand as friction would. Opening the gripper
//! removes the attachment.
//!
//! Frames: the TCP frame has `z` along the fingers (the approach direction), `y` the closing
//! axis (left finger on `+y`, right on `−y`), `x = y × z`; its origin is midway between the two
//! pad centres.

use rapier3d::prelude::{
    ColliderHandle, GenericJointBuilder, ImpulseJointHandle, JointAxesMask, JointAxis, MotorModel,
    PrismaticJointBuilder, RigidBodyBuilder, RigidBodyHandle,
};

use crate::error::{Result, invalid};
use crate::math::{Pose, Quat, Vec3};
use crate::world::{BoxPart, Role, Scene};

/// Gripper geometry and drive settings.
#[derive(Clone, Debug, PartialEq)]
pub struct GripperConfig {
    /// Finger thickness along the closing axis, metres (default 0.008).
    pub finger_thickness: f32,
    /// Finger width along TCP `x`, metres (default 0.020).
    pub finger_width: f32,
    /// Finger length along TCP `z`, metres (default 0.045).
    pub finger_length: f32,
    /// How far the fingertip extends beyond the gel's lower edge, metres (default 0.0025).
    pub tip_margin: f32,
    /// Gel height along TCP `z` (must equal the tactile sensor's gel height), metres.
    pub gel_height: f32,
    /// Largest half-opening (pad to TCP plane), metres (default 0.0425: 85 mm stroke).
    pub max_half_opening: f32,
    /// Grip force per finger at full command, newtons (default 15).
    pub grip_force: f32,
    /// Motor stiffness, N/m (default 5000).
    pub motor_stiffness: f32,
    /// Motor damping, N·s/m (default 30).
    pub motor_damping: f32,
    /// Finger speed limit, m/s (default 0.08).
    pub finger_speed: f32,
    /// Mass of one finger, kg (default 0.05).
    pub finger_mass: f32,
    /// Friction coefficient of the gel pads (default 0.9).
    pub pad_friction: f32,
    /// Linear stiffness of the in-hand attachment (the gel's shear stiffness), N/m (default 10000).
    pub attach_stiffness: f32,
    /// Angular stiffness of the attachment about the closing axis (gel twist), N·m/rad (default 1).
    pub attach_twist_stiffness: f32,
    /// Angular stiffness of the attachment about the other two axes, N·m/rad (default 6).
    pub attach_tilt_stiffness: f32,
    /// Effective contact radius for the twist friction limit, metres (default 0.004).
    pub twist_radius: f32,
}

impl Default for GripperConfig {
    fn default() -> Self {
        Self {
            finger_thickness: 0.008,
            finger_width: 0.020,
            finger_length: 0.045,
            tip_margin: 0.0025,
            gel_height: 0.015,
            max_half_opening: 0.0425,
            grip_force: 15.0,
            motor_stiffness: 5000.0,
            motor_damping: 30.0,
            finger_speed: 0.08,
            finger_mass: 0.05,
            pad_friction: 0.9,
            attach_stiffness: 10000.0,
            attach_twist_stiffness: 1.0,
            attach_tilt_stiffness: 6.0,
            twist_radius: 0.004,
        }
    }
}

impl GripperConfig {
    /// Checks the ranges.
    pub fn validate(&self) -> Result<()> {
        let pos = [
            ("gripper.finger_thickness", self.finger_thickness),
            ("gripper.finger_width", self.finger_width),
            ("gripper.finger_length", self.finger_length),
            ("gripper.gel_height", self.gel_height),
            ("gripper.max_half_opening", self.max_half_opening),
            ("gripper.grip_force", self.grip_force),
            ("gripper.motor_stiffness", self.motor_stiffness),
            ("gripper.motor_damping", self.motor_damping),
            ("gripper.finger_speed", self.finger_speed),
            ("gripper.finger_mass", self.finger_mass),
            ("gripper.pad_friction", self.pad_friction),
            ("gripper.attach_stiffness", self.attach_stiffness),
            (
                "gripper.attach_twist_stiffness",
                self.attach_twist_stiffness,
            ),
            ("gripper.attach_tilt_stiffness", self.attach_tilt_stiffness),
            ("gripper.twist_radius", self.twist_radius),
        ];
        for (name, v) in pos {
            if !(v.is_finite() && v > 0.0) {
                return Err(invalid(
                    name,
                    format!("must be positive and finite, got {v}"),
                ));
            }
        }
        if !(self.tip_margin.is_finite() && self.tip_margin >= 0.0) {
            return Err(invalid("gripper.tip_margin", "must be ≥ 0"));
        }
        if self.finger_length < self.gel_height + self.tip_margin {
            return Err(invalid(
                "gripper.finger_length",
                "must be at least gel_height + tip_margin",
            ));
        }
        Ok(())
    }

    /// Fingertip position along TCP `z` (metres beyond the TCP).
    pub fn tip_z(&self) -> f32 {
        0.5 * self.gel_height + self.tip_margin
    }
}

/// Which side a finger is on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Side {
    /// `+y` of the TCP frame.
    Left,
    /// `−y` of the TCP frame.
    Right,
}

impl Side {
    /// `+1` for left, `−1` for right.
    pub fn sign(self) -> f32 {
        match self {
            Side::Left => 1.0,
            Side::Right => -1.0,
        }
    }
}

/// The gripper's bodies in a scene and its drive state.
pub struct Gripper {
    /// Settings.
    pub config: GripperConfig,
    /// The kinematic palm (its body frame is the TCP frame).
    pub palm: RigidBodyHandle,
    /// The palm's collider.
    pub palm_collider: ColliderHandle,
    /// Finger bodies (left, right); each body frame sits at its pad centre, TCP-aligned.
    pub fingers: [RigidBodyHandle; 2],
    /// Finger colliders (their inner face is the gel).
    pub finger_colliders: [ColliderHandle; 2],
    joints: [ImpulseJointHandle; 2],
    command: f32,
    ramped_half_opening: f32,
    /// Grip force used now (the configured force times the current force scale).
    grip_force: f32,
    latched: Option<f32>,
    attachment: Option<Attachment>,
    held_half_openings: Option<[f32; 2]>,
}

/// The in-hand attachment while both pads hold an object.
#[derive(Clone, Copy, Debug)]
pub struct Attachment {
    /// The held object.
    pub object: RigidBodyHandle,
    /// The joint carrying the load.
    joint: ImpulseJointHandle,
    /// Anchor: the object's rest pose in the TCP frame.
    pub anchor: Pose,
}

/// The load the attachment carries: what the held object exerts on the hand, TCP frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct AttachmentLoad {
    /// Force, newtons, TCP frame.
    pub force: Vec3,
    /// Torque about the anchor, N·m, TCP frame.
    pub torque: Vec3,
}

impl Gripper {
    /// Builds the gripper open, with its TCP at `tcp`.
    pub fn build(scene: &mut Scene, config: GripperConfig, tcp: Pose) -> Result<Self> {
        config.validate()?;
        let c = &config;
        let palm = scene
            .world
            .insert_body(RigidBodyBuilder::kinematic_position_based().pose(tcp));
        let finger_top = c.tip_z() - c.finger_length;
        let palm_half = Vec3::new(
            0.022,
            c.max_half_opening + c.finger_thickness + 0.004,
            0.0125,
        );
        let palm_part = BoxPart::at(palm_half, Vec3::new(0.0, 0.0, finger_top - palm_half.z));
        let palm_collider = scene.attach_box(
            palm,
            &palm_part,
            Role::Palm,
            [0.25, 0.25, 0.28],
            0.5,
            0.0,
            0,
        );
        let mut fingers = Vec::new();
        let mut colliders = Vec::new();
        let mut joints = Vec::new();
        for side in [Side::Left, Side::Right] {
            let s = side.sign();
            let offset = Vec3::new(0.0, s * c.max_half_opening, 0.0);
            let body = scene.world.insert_body(
                RigidBodyBuilder::dynamic()
                    .pose(tcp * Pose::from_translation(offset))
                    .can_sleep(false)
                    .gravity_scale(1.0),
            );
            let half = Vec3::new(
                0.5 * c.finger_width,
                0.5 * c.finger_thickness,
                0.5 * c.finger_length,
            );
            let part = BoxPart::at(half, Vec3::new(0.0, s * half.y, c.tip_z() - half.z));
            let volume = 8.0 * half.x * half.y * half.z;
            let col = scene.attach_box(
                body,
                &part,
                Role::Finger,
                [0.75, 0.75, 0.78],
                c.pad_friction,
                c.finger_mass / volume,
                0,
            );
            let joint = PrismaticJointBuilder::new(Vec3::new(0.0, s, 0.0))
                .local_anchor1(Vec3::ZERO)
                .local_anchor2(Vec3::ZERO)
                .limits([0.0, c.max_half_opening])
                .motor_model(MotorModel::ForceBased)
                .motor_position(c.max_half_opening, c.motor_stiffness, c.motor_damping)
                .motor_max_force(1.5 * c.grip_force)
                .contacts_enabled(false);
            let j = scene.world.insert_impulse_joint(palm, body, joint);
            fingers.push(body);
            colliders.push(col);
            joints.push(j);
        }
        let max = c.max_half_opening;
        let grip = c.grip_force;
        Ok(Self {
            config,
            palm,
            palm_collider,
            fingers: [fingers[0], fingers[1]],
            finger_colliders: [colliders[0], colliders[1]],
            joints: [joints[0], joints[1]],
            command: 0.0,
            ramped_half_opening: max,
            grip_force: grip,
            latched: None,
            attachment: None,
            held_half_openings: None,
        })
    }

    /// Sets the gripper command in `[0, 1]` (0 open, 1 closed with the full grip force).
    ///
    /// A command that starts a new close (from below ½ to ½ or more) drops the squeeze latch:
    /// opening from a grasp winds the latch up to just inside the fully open fingers (the ramp
    /// restarts from where the blocked fingers' target had wound down to), and a latch kept
    /// from there stopped the next close 3 mm inside the stroke — every re-grasp after a
    /// release missed (found with `tool-hang`'s second grasp).
    pub fn set_command(&mut self, command: f32) {
        let command = command.clamp(0.0, 1.0);
        if command >= 0.5 && self.command < 0.5 {
            self.latched = None;
        }
        self.command = command;
    }

    /// The current command.
    pub fn command(&self) -> f32 {
        self.command
    }

    /// Scales the grip force (pose-data collection varies it per grasp); `1` is the configured force.
    pub fn set_force_scale(&mut self, scale: f32) {
        self.grip_force = self.config.grip_force * scale.clamp(0.1, 3.0);
    }

    /// The current palm (TCP) pose.
    pub fn tcp_pose(&self, scene: &Scene) -> Pose {
        scene
            .world
            .bodies
            .get(self.palm)
            .map(|b| *b.position())
            .unwrap_or(Pose::IDENTITY)
    }

    /// Each finger's half-opening (pad to TCP plane), metres.
    pub fn half_openings(&self, scene: &Scene) -> [f32; 2] {
        let tcp = self.tcp_pose(scene);
        let mut q = [0.0; 2];
        for (i, side) in [Side::Left, Side::Right].into_iter().enumerate() {
            if let Some(b) = scene.world.bodies.get(self.fingers[i]) {
                q[i] = side.sign() * tcp.inverse_transform_point(b.translation()).y;
            }
        }
        q
    }

    /// Distance between the pads, metres.
    pub fn opening(&self, scene: &Scene) -> f32 {
        let q = self.half_openings(scene);
        q[0] + q[1]
    }

    /// Pose of a pad (gel) centre: body frame of the finger (TCP-aligned).
    pub fn pad_pose(&self, scene: &Scene, side: Side) -> Pose {
        let i = match side {
            Side::Left => 0,
            Side::Right => 1,
        };
        scene
            .world
            .bodies
            .get(self.fingers[i])
            .map(|b| *b.position())
            .unwrap_or(Pose::IDENTITY)
    }

    /// The grip force each pad presses with now, newtons.
    pub fn grip_force(&self) -> f32 {
        self.grip_force
    }

    /// The current attachment, if both pads hold an object.
    pub fn attachment(&self) -> Option<&Attachment> {
        self.attachment.as_ref()
    }

    /// The load the attachment carries now (zero when nothing is attached): the spring force
    /// the held object exerts on the hand, from the deflection of the object from its anchor.
    pub fn attachment_load(&self, scene: &Scene) -> AttachmentLoad {
        let Some(a) = self.attachment else {
            return AttachmentLoad::default();
        };
        let Some(obj) = scene.world.bodies.get(a.object) else {
            return AttachmentLoad::default();
        };
        let rel = self.tcp_pose(scene).inverse() * *obj.position();
        let dt = rel.translation - a.anchor.translation;
        let dq = (rel.rotation * a.anchor.rotation.inverse()).normalize();
        let (axis, angle) = dq.to_axis_angle();
        let rv = if angle.is_finite() {
            axis * angle
        } else {
            Vec3::ZERO
        };
        let (kl, cap) = (self.config.attach_stiffness, self.slip_force());
        let mut force = dt * kl;
        if force.length() > cap {
            force = force * (cap / force.length());
        }
        let torque = Vec3::new(
            rv.x * self.config.attach_tilt_stiffness,
            rv.y * self.config.attach_twist_stiffness,
            rv.z * self.config.attach_tilt_stiffness,
        );
        AttachmentLoad { force, torque }
    }

    /// Friction limit of the grasp: `μ (F_left + F_right)`, with the pads' normal forces taken as
    /// the commanded grip force.
    fn slip_force(&self) -> f32 {
        self.config.pad_friction * 2.0 * self.grip_force
    }

    /// Turns the contacts between the hand and an object's colliders on or off.
    fn set_object_contacts(&self, scene: &mut Scene, object: RigidBodyHandle, on: bool) {
        let colliders: Vec<ColliderHandle> = scene
            .world
            .bodies
            .get(object)
            .map(|b| b.colliders().to_vec())
            .unwrap_or_default();
        for c in colliders {
            if let Some(col) = scene.world.colliders.get_mut(c) {
                let groups = if on {
                    Role::Object.groups()
                } else {
                    Role::Object.groups_without_hand()
                };
                col.set_collision_groups(groups);
            }
        }
    }

    /// Attaches, slips or detaches the held object (call once per physics step, after
    /// [`Gripper::update_motors`]).
    pub fn update_attachment(&mut self, scene: &mut Scene) {
        let closing = self.command >= 0.5;
        if let Some(a) = self.attachment {
            let alive = scene.world.bodies.get(a.object).is_some();
            if !closing || !alive {
                scene.world.impulse_joints.remove(a.joint, true);
                self.attachment = None;
                self.held_half_openings = None;
                if alive {
                    self.set_object_contacts(scene, a.object, true);
                }
                return;
            }
            // Slip: keep the spring at its cap by moving the anchor toward the object.
            let tcp = self.tcp_pose(scene);
            let obj = scene
                .world
                .bodies
                .get(a.object)
                .map(|b| *b.position())
                .unwrap_or(tcp);
            let rel = tcp.inverse() * obj;
            let cap_lin = self.slip_force() / self.config.attach_stiffness;
            let d = rel.translation - a.anchor.translation;
            let mut anchor = a.anchor;
            let mut moved = false;
            if d.length() > cap_lin {
                anchor.translation = rel.translation - d * (cap_lin / d.length());
                moved = true;
            }
            let twist_cap =
                self.config.pad_friction * 2.0 * self.grip_force * self.config.twist_radius
                    / self.config.attach_twist_stiffness;
            let dq = (rel.rotation * anchor.rotation.inverse()).normalize();
            let (axis, angle) = dq.to_axis_angle();
            let twist = if angle.is_finite() {
                axis.y * angle
            } else {
                0.0
            };
            if twist.abs() > twist_cap {
                let excess = twist - twist_cap * twist.signum();
                anchor.rotation = (Quat::from_rotation_y(excess) * anchor.rotation).normalize();
                moved = true;
            }
            if moved {
                if let Some(j) = scene.world.impulse_joints.get_mut(a.joint, true) {
                    j.data.set_local_frame1(anchor);
                }
                if let Some(att) = self.attachment.as_mut() {
                    att.anchor = anchor;
                }
            }
            return;
        }
        if !closing {
            return;
        }
        // Attach when both pads press the same object with at least half the grip force.
        let mut pressed: [Option<(RigidBodyHandle, f32)>; 2] = [None, None];
        for (i, &f) in self.finger_colliders.iter().enumerate() {
            let mut best: Option<(RigidBodyHandle, f32)> = None;
            for c in scene.contacts_of(f) {
                let Some(other) = scene.world.colliders.get(c.other) else {
                    continue;
                };
                if crate::world::role_of(other.user_data) != Role::Object {
                    continue;
                }
                if let Some(p) = other.parent() {
                    let total = best.filter(|(b, _)| *b == p).map(|(_, v)| v).unwrap_or(0.0)
                        + c.normal_force;
                    if best.is_none_or(|(b, v)| b == p || total > v) {
                        best = Some((p, total));
                    }
                }
            }
            pressed[i] = best;
        }
        let (Some((a, fa)), Some((b, fb))) = (pressed[0], pressed[1]) else {
            return;
        };
        let need = 0.5 * self.grip_force;
        if a != b || fa < need || fb < need {
            return;
        }
        let tcp = self.tcp_pose(scene);
        let Some(obj) = scene.world.bodies.get(a).map(|body| *body.position()) else {
            return;
        };
        let anchor = tcp.inverse() * obj;
        let c = &self.config;
        let lin_c = 2.0 * (c.attach_stiffness * 0.05).sqrt();
        let cap = self.slip_force();
        let twist_cap = cap * c.twist_radius;
        let mut builder = GenericJointBuilder::new(JointAxesMask::empty())
            .local_frame1(anchor)
            .local_frame2(Pose::IDENTITY)
            .contacts_enabled(true);
        for axis in [JointAxis::LinX, JointAxis::LinY, JointAxis::LinZ] {
            builder = builder
                .motor_model(axis, MotorModel::ForceBased)
                .motor_position(axis, 0.0, c.attach_stiffness, lin_c)
                .motor_max_force(axis, cap);
        }
        for (axis, k, limit) in [
            (
                JointAxis::AngX,
                c.attach_tilt_stiffness,
                4.0 * twist_cap.max(0.05),
            ),
            (JointAxis::AngY, c.attach_twist_stiffness, twist_cap),
            (
                JointAxis::AngZ,
                c.attach_tilt_stiffness,
                4.0 * twist_cap.max(0.05),
            ),
        ] {
            builder = builder
                .motor_model(axis, MotorModel::ForceBased)
                .motor_position(axis, 0.0, k, 0.05 * k.sqrt())
                .motor_max_force(axis, limit);
        }
        let joint = scene.world.insert_impulse_joint(self.palm, a, builder);
        self.attachment = Some(Attachment {
            object: a,
            joint,
            anchor,
        });
        self.set_object_contacts(scene, a, false);
        self.held_half_openings = Some(self.half_openings(scene));
    }

    /// Drives the finger motors for the next physics step (call once per physics step).
    pub fn update_motors(&mut self, scene: &mut Scene) {
        let c = &self.config;
        let dt = scene.config.dt();
        let q_cmd = (1.0 - self.command) * c.max_half_opening;
        let max_step = c.finger_speed * dt;
        let d = (q_cmd - self.ramped_half_opening).clamp(-max_step, max_step);
        self.ramped_half_opening += d;
        let q = self.half_openings(scene);
        let mean = 0.5 * (q[0] + q[1]);
        let squeeze_offset = self.grip_force / c.motor_stiffness;
        // Latch the squeeze target once the fingers are blocked by an object (they lag the
        // ramped command by the squeeze offset); a fixed target keeps the grasp centred and
        // free of the creep a moving target causes. Opening past the latch releases it.
        if let Some(l) = self.latched
            && (q_cmd > l + squeeze_offset || self.ramped_half_opening > l + squeeze_offset)
        {
            self.latched = None;
        }
        if self.latched.is_none() && mean - self.ramped_half_opening > squeeze_offset {
            self.latched = Some(mean - squeeze_offset);
        }
        let target = match self.latched {
            Some(l) => l.max(q_cmd),
            None => self.ramped_half_opening,
        };
        let targets = match self.held_half_openings {
            Some(h) => h,
            None => [target, target],
        };
        for (j, target) in self.joints.into_iter().zip(targets) {
            if let Some(joint) = scene.world.impulse_joints.get_mut(j, false) {
                joint.data.set_motor_position(
                    JointAxis::LinX,
                    target,
                    c.motor_stiffness,
                    c.motor_damping,
                );
                joint
                    .data
                    .set_motor_max_force(JointAxis::LinX, 1.5 * self.grip_force);
            }
        }
    }

    /// Moves the kinematic palm to `pose` at the end of the next physics step.
    pub fn drive_palm(&self, scene: &mut Scene, pose: Pose) {
        if let Some(b) = scene.world.bodies.get_mut(self.palm) {
            b.set_next_kinematic_position(pose);
        }
    }

    /// Teleports the whole gripper (palm and fingers, open) to `tcp`; for resets only.
    pub fn teleport(&mut self, scene: &mut Scene, tcp: Pose) {
        let max = self.config.max_half_opening;
        if let Some(b) = scene.world.bodies.get_mut(self.palm) {
            b.set_position(tcp, true);
            b.set_next_kinematic_position(tcp);
        }
        for (i, side) in [Side::Left, Side::Right].into_iter().enumerate() {
            if let Some(b) = scene.world.bodies.get_mut(self.fingers[i]) {
                b.set_position(
                    tcp * Pose::from_translation(Vec3::new(0.0, side.sign() * max, 0.0)),
                    true,
                );
                b.set_linvel(Vec3::ZERO, true);
                b.set_angvel(Vec3::ZERO, true);
            }
        }
        self.ramped_half_opening = max;
        self.command = 0.0;
        self.latched = None;
    }

    /// Whether a collider belongs to the gripper.
    pub fn owns(&self, c: ColliderHandle) -> bool {
        c == self.palm_collider || self.finger_colliders.contains(&c)
    }
}

/// Cartesian motion limits of the TCP (the arm's servo limits as seen at the tool).
#[derive(Clone, Debug, PartialEq)]
pub struct MotionConfig {
    /// Largest TCP speed, m/s (default 0.25).
    pub max_speed: f32,
    /// Largest TCP angular speed, rad/s (default 1.5).
    pub max_angular_speed: f32,
    /// External force at which motion into the contact stops, newtons (default 20).
    pub force_limit: f32,
}

impl Default for MotionConfig {
    fn default() -> Self {
        Self {
            max_speed: 0.25,
            max_angular_speed: 1.5,
            force_limit: 20.0,
        }
    }
}

impl MotionConfig {
    /// Checks the ranges.
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("motion.max_speed", self.max_speed),
            ("motion.max_angular_speed", self.max_angular_speed),
            ("motion.force_limit", self.force_limit),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(invalid(
                    name,
                    format!("must be positive and finite, got {v}"),
                ));
            }
        }
        Ok(())
    }
}

/// The pose a rate-limited servo reaches from `from` toward `to` within `dt` seconds.
pub fn rate_limited(from: &Pose, to: &Pose, config: &MotionConfig, dt: f32) -> Pose {
    let dp = to.translation - from.translation;
    let max_d = config.max_speed * dt;
    let len = dp.length();
    let t = if len > max_d { dp * (max_d / len) } else { dp };
    let dq = (to.rotation * from.rotation.inverse()).normalize();
    let angle = crate::math::rotation_angle(dq);
    let max_a = config.max_angular_speed * dt;
    let rotation = if angle > max_a {
        from.rotation.slerp(to.rotation, max_a / angle)
    } else {
        to.rotation
    };
    Pose::from_parts(from.translation + t, rotation.normalize())
}

/// Interpolates a pose (lerp of translation, slerp of rotation).
pub fn interpolate(a: &Pose, b: &Pose, s: f32) -> Pose {
    Pose::from_parts(
        a.translation.lerp(b.translation, s),
        a.rotation.slerp(b.rotation, s).normalize(),
    )
}

/// The progress scale of a force-limited servo: 1 while the external force opposing the motion
/// direction is below half the limit, falling linearly to 0 at the limit. Motion away from the
/// contact is never limited.
pub fn force_scale(external_force: Vec3, motion: Vec3, force_limit: f32) -> f32 {
    let len = motion.length();
    if len < 1e-9 {
        return 1.0;
    }
    let opposing = -external_force.dot(motion / len);
    if opposing <= 0.5 * force_limit {
        1.0
    } else {
        ((force_limit - opposing) / (0.5 * force_limit)).clamp(0.0, 1.0)
    }
}
