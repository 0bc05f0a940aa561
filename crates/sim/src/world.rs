//! The physics scene: a rapier3d world set up as measured to work for
//! millimetre-clearance insertion and friction grasps, plus the bookkeeping the sensors need
//! (what each collider is and what colour it renders in) and contact-force read-outs;
//! docs/methods.md §7 has the settings and why rapier's defaults do not serve.

use rapier3d::prelude::{
    CoefficientCombineRule, ColliderBuilder, ColliderHandle, FrictionModel, Group,
    InteractionGroups, InteractionTestMode, PairContacts, PhysicsWorld, RigidBodyBuilder,
    RigidBodyHandle, SpringCoefficients,
};

use crate::error::{Result, invalid};
use crate::math::{Pose, Vec3};

/// Physics settings. Defaults are the measured settings of docs/methods.md §7.
#[derive(Clone, Debug, PartialEq)]
pub struct PhysicsConfig {
    /// Physics steps per second (≥ 250 required by the issue; default 250).
    pub physics_hz: f32,
    /// Solver substeps per physics step (rapier's `num_solver_iterations`; default 4).
    pub substeps: usize,
    /// Contact softness natural frequency, Hz (default 1000: stiff contacts; rapier's 30 Hz
    /// default lets a 20 N squeeze push pads through objects).
    pub contact_frequency_hz: f32,
    /// Contact softness damping ratio (default 10).
    pub contact_damping_ratio: f32,
    /// Rapier's `length_unit` (default 0.02: millimetre-scale slop and prediction distance).
    pub length_unit: f32,
}

impl Default for PhysicsConfig {
    fn default() -> Self {
        Self {
            physics_hz: 250.0,
            substeps: 4,
            contact_frequency_hz: 1000.0,
            contact_damping_ratio: 10.0,
            length_unit: 0.02,
        }
    }
}

impl PhysicsConfig {
    /// Checks the ranges.
    pub fn validate(&self) -> Result<()> {
        if !(self.physics_hz.is_finite() && self.physics_hz >= 250.0 && self.physics_hz <= 5000.0) {
            return Err(invalid(
                "physics.physics_hz",
                format!("must be in [250, 5000], got {}", self.physics_hz),
            ));
        }
        if self.substeps == 0 || self.substeps > 32 {
            return Err(invalid(
                "physics.substeps",
                format!("must be in 1..=32, got {}", self.substeps),
            ));
        }
        if !(self.contact_frequency_hz > 0.0 && self.contact_frequency_hz.is_finite()) {
            return Err(invalid("physics.contact_frequency_hz", "must be positive"));
        }
        if !(self.contact_damping_ratio > 0.0 && self.contact_damping_ratio.is_finite()) {
            return Err(invalid("physics.contact_damping_ratio", "must be positive"));
        }
        if !(self.length_unit > 0.0 && self.length_unit.is_finite()) {
            return Err(invalid("physics.length_unit", "must be positive"));
        }
        Ok(())
    }

    /// Seconds per physics step.
    pub fn dt(&self) -> f32 {
        1.0 / self.physics_hz
    }
}

/// What a collider is, for sensors and contact bookkeeping.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    /// Table and fixtures (fixed bodies).
    Fixture,
    /// A task object (dynamic).
    Object,
    /// The gripper palm.
    Palm,
    /// A finger (its inner face carries the gel).
    Finger,
    /// A link of the arm (kinematic, for cameras and collisions with objects).
    Arm,
}

impl Role {
    fn code(self) -> u128 {
        match self {
            Role::Fixture => 0,
            Role::Object => 1,
            Role::Palm => 2,
            Role::Finger => 3,
            Role::Arm => 4,
        }
    }

    fn from_code(c: u128) -> Role {
        match c {
            1 => Role::Object,
            2 => Role::Palm,
            3 => Role::Finger,
            4 => Role::Arm,
            _ => Role::Fixture,
        }
    }

    /// Collision groups of an object held by the compliant attachment: like an object's, minus
    /// the hand.
    pub fn groups_without_hand(self) -> InteractionGroups {
        InteractionGroups::new(
            Group::GROUP_2,
            Group::GROUP_1 | Group::GROUP_2 | Group::GROUP_4,
            InteractionTestMode::And,
        )
    }

    /// Collision groups of a collider of this role.
    pub fn groups(self) -> InteractionGroups {
        let (member, filter) = match self {
            Role::Fixture => (Group::GROUP_1, Group::GROUP_2 | Group::GROUP_3),
            Role::Object => (
                Group::GROUP_2,
                Group::GROUP_1 | Group::GROUP_2 | Group::GROUP_3 | Group::GROUP_4,
            ),
            Role::Palm | Role::Finger => (Group::GROUP_3, Group::GROUP_1 | Group::GROUP_2),
            Role::Arm => (Group::GROUP_4, Group::GROUP_2),
        };
        InteractionGroups::new(member, filter, InteractionTestMode::And)
    }
}

/// Packs a role, a colour and an object index into collider user data.
fn user_data(role: Role, color: [f32; 3], object: u8) -> u128 {
    let c = |v: f32| (v.clamp(0.0, 1.0) * 255.0).round() as u128;
    c(color[0])
        | (c(color[1]) << 8)
        | (c(color[2]) << 16)
        | (role.code() << 24)
        | ((object as u128) << 32)
}

/// The role of a collider from its user data.
pub fn role_of(data: u128) -> Role {
    Role::from_code((data >> 24) & 0xff)
}

/// The render colour of a collider from its user data, RGB in `[0, 1]`.
pub fn color_of(data: u128) -> [f32; 3] {
    let f = |s: u32| ((data >> s) & 0xff) as f32 / 255.0;
    [f(0), f(8), f(16)]
}

/// One box of a compound body: half extents and pose in the body frame.
#[derive(Clone, Copy, Debug)]
pub struct BoxPart {
    /// Half extents, metres.
    pub half: Vec3,
    /// Pose in the body frame.
    pub pose: Pose,
}

impl BoxPart {
    /// A box of half extents `half` centred at `center` (body frame), axis-aligned.
    pub fn at(half: Vec3, center: Vec3) -> Self {
        Self {
            half,
            pose: Pose::from_translation(center),
        }
    }
}

/// The physics world with poco's settings and collider bookkeeping.
pub struct Scene {
    /// The rapier world (public: sensors and tasks read it directly).
    pub world: PhysicsWorld,
    /// Settings it was built with.
    pub config: PhysicsConfig,
    /// Simulated time, seconds.
    pub time: f64,
}

impl Scene {
    /// An empty world: gravity −Z, the probe's contact settings.
    pub fn new(config: PhysicsConfig) -> Result<Self> {
        config.validate()?;
        let mut world = PhysicsWorld::new();
        world.gravity = Vec3::new(0.0, 0.0, -9.81);
        let p = &mut world.integration_parameters;
        p.dt = config.dt();
        p.num_solver_iterations = config.substeps;
        p.length_unit = config.length_unit;
        p.contact_recycling = false;
        p.friction_model = FrictionModel::Coulomb;
        let soft =
            SpringCoefficients::new(config.contact_frequency_hz, config.contact_damping_ratio);
        p.contact_softness = soft;
        p.static_contact_softness = soft;
        Ok(Self {
            world,
            config,
            time: 0.0,
        })
    }

    /// Adds a fixed body made of boxes (table, fixtures); returns the body.
    pub fn add_fixed(
        &mut self,
        pose: Pose,
        parts: &[BoxPart],
        color: [f32; 3],
        friction: f32,
    ) -> RigidBodyHandle {
        let body = self.world.insert_body(RigidBodyBuilder::fixed().pose(pose));
        for part in parts {
            self.attach_box(body, part, Role::Fixture, color, friction, 0.0, 0);
        }
        body
    }

    /// Adds a dynamic object made of boxes with the given total mass (kg), spread over the
    /// parts in proportion to their volume; `index` is the task's object index.
    #[allow(clippy::too_many_arguments)]
    pub fn add_object(
        &mut self,
        pose: Pose,
        parts: &[BoxPart],
        mass: f32,
        color: [f32; 3],
        friction: f32,
        index: u8,
    ) -> RigidBodyHandle {
        let body = self.world.insert_body(
            RigidBodyBuilder::dynamic()
                .pose(pose)
                .can_sleep(false)
                .linear_damping(0.1)
                .angular_damping(0.2),
        );
        let volume: f32 = parts
            .iter()
            .map(|p| 8.0 * p.half.x * p.half.y * p.half.z)
            .sum();
        let density = if volume > 0.0 { mass / volume } else { 1000.0 };
        for part in parts {
            self.attach_box(body, part, Role::Object, color, friction, density, index);
        }
        body
    }

    /// Attaches a box collider of a role to a body.
    #[allow(clippy::too_many_arguments)]
    pub fn attach_box(
        &mut self,
        body: RigidBodyHandle,
        part: &BoxPart,
        role: Role,
        color: [f32; 3],
        friction: f32,
        density: f32,
        index: u8,
    ) -> ColliderHandle {
        let collider = ColliderBuilder::cuboid(part.half.x, part.half.y, part.half.z)
            .position(part.pose)
            .friction(friction)
            .friction_combine_rule(CoefficientCombineRule::Max)
            .restitution(0.0)
            .density(density)
            .collision_groups(role.groups())
            .user_data(user_data(role, color, index));
        self.world.insert_collider(collider, Some(body))
    }

    /// Attaches a collider of any shape to a body with a role's collision groups (or, with
    /// `collides = false`, colliding with nothing: seen by the cameras only).
    pub fn attach_collider(
        &mut self,
        body: RigidBodyHandle,
        collider: ColliderBuilder,
        role: Role,
        color: [f32; 3],
        collides: bool,
    ) -> ColliderHandle {
        let groups = if collides {
            role.groups()
        } else {
            InteractionGroups::new(
                role.groups().memberships,
                Group::NONE,
                InteractionTestMode::And,
            )
        };
        let collider = collider
            .density(0.0)
            .collision_groups(groups)
            .user_data(user_data(role, color, 0));
        self.world.insert_collider(collider, Some(body))
    }

    /// One physics step.
    pub fn step(&mut self) {
        self.world.step();
        self.time += self.config.dt() as f64;
    }

    /// Whether every dynamic body is finite and none was quarantined.
    pub fn is_finite(&self) -> bool {
        self.world
            .bodies
            .iter()
            .all(|(_, b)| b.translation().is_finite() && b.rotation().is_finite())
    }

    /// The contacts of one collider with every other collider: `(other, force on this collider
    /// in world frame (N), contact point (world))` per solver contact point with a positive
    /// normal impulse. Friction is rapier's last-substep value (docs/methods.md §7).
    pub fn contacts_of(&self, collider: ColliderHandle) -> Vec<ContactPoint> {
        let dt = self.config.dt();
        let iters = self.config.substeps as f32;
        let mut out = Vec::new();
        for pair in self.world.narrow_phase.contact_pairs_with(collider) {
            let PairContacts::Rigid(rigid) = &pair.contacts else {
                continue;
            };
            let is_first = pair.collider1 == collider;
            let other = if is_first {
                pair.collider2
            } else {
                pair.collider1
            };
            let Some(c1) = self.world.colliders.get(pair.collider1) else {
                continue;
            };
            let pose1 = *c1.position();
            for manifold in rigid.solver_manifolds() {
                for point in &manifold.points {
                    if point.data.impulse <= 0.0 {
                        continue;
                    }
                    // Force applied on collider 1's body: the normal points from 1 to 2, so the
                    // push on body 1 is along −normal; friction as stored is on body 1.
                    let normal = -manifold.data.normal * (point.data.impulse / dt);
                    let friction = point.data.warmstart_tangent_world * (iters / dt);
                    let on_first = normal + friction;
                    let force = if is_first { on_first } else { -on_first };
                    let world_point = pose1 * point.local_p1;
                    out.push(ContactPoint {
                        other,
                        force,
                        point: world_point,
                        normal_force: point.data.impulse / dt,
                    });
                }
            }
        }
        out
    }
}

/// One solver contact point as seen from one collider.
#[derive(Clone, Copy, Debug)]
pub struct ContactPoint {
    /// The collider on the other side.
    pub other: ColliderHandle,
    /// Total contact force (normal + friction) on our collider, world frame, newtons.
    pub force: Vec3,
    /// Contact point, world frame.
    pub point: Vec3,
    /// Magnitude of the normal force, newtons.
    pub normal_force: f32,
}
