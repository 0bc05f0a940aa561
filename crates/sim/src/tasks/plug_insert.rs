//! `plug-insert` (the paper's P-Ins): pick a plug from the table and insert its square prong
//! into a socket with 1 mm clearance per side.
//!
//! Geometry (plug frame: origin at the prong's bottom centre, z up): prong 14 × 14 × 24 mm;
//! handle (grip face) 20 mm across the closing axis × 8 mm × 36 mm on top, top at 60 mm;
//! 40 g, μ 0.8. Socket: 60 × 60 × 30 mm block with a 16 × 16 mm hole 22 mm deep (floor at
//! 8 mm).
//!
//! Randomisation: plug at x ∈ [0.455, 0.485] m, y ∈ [−0.125, −0.095] m, yaw 0; the socket
//! fixed at (0.47, 0.05) m, yaw 0; grasp offset along the handle's thin side ±3 mm, depth
//! ±2.5 mm around 5 mm below the handle top, tilt about the closing axis ±10°. The grasp offset,
//! which only touch reveals, keeps its whole range; the object placement was narrowed twice
//! (docs/tasks.md, "plug-insert's randomisation", has the measurements behind each step): until
//! 2026-12 the plug ranged over 10 × 10 cm and ±30° and the socket likewise; then the socket was
//! fixed at (0.47, 0.11) and the plug ranged over 6 × 6 cm and ±15°, where a state oracle still
//! failed 41 of 50 times, on the grasp (it closed 2–5 mm beside the handle and knocked the plug
//! over); then the plug ranged over 3 × 3 cm and ±10° with the socket 6 cm nearer; now the
//! plug's yaw is fixed too (point-cloud policies grasped up to 14° off in yaw, the fingers turned
//! the plug a few degrees in the hand, and a turned square prong jams in the 1 mm clearance).
//!
//! Success: the prong's bottom centre within 2 mm of the hole axis, at least 15 mm below the
//! socket top, and the plug within 6° of vertical. Step limit 200 (20 s).

use super::{ExpertPlan, Layout, NamedBody, OffsetRange, Task, add_table, body_pose, tilt_of};
use crate::error::Result;
use crate::hand::Gripper;
use crate::math::{Pose, Quat, Vec3, tcp_down, yaw};
use crate::rng::SimRng;
use crate::world::{BoxPart, Scene};

/// Depth of the socket's top face above its base, metres.
pub const SOCKET_TOP: f32 = 0.030;
/// Height of the socket's hole floor above its base, metres.
pub const SOCKET_FLOOR: f32 = 0.008;
/// Half width of the socket hole, metres.
pub const HOLE_HALF: f32 = 0.008;
/// Half width of the prong, metres.
pub const PRONG_HALF: f32 = 0.007;

/// Range of the plug's x position, metres.
pub const PLUG_X: (f32, f32) = (0.455, 0.485);
/// Range of the plug's y position, metres.
pub const PLUG_Y: (f32, f32) = (-0.125, -0.095);
/// Half range of the plug's yaw, degrees (0: fixed; still drawn, so the other draws of a seed
/// do not move; docs/tasks.md, "The plug's yaw is fixed").
pub const PLUG_YAW_DEG: f32 = 0.0;
/// The socket's fixed position (x, y), metres; its yaw is 0.
pub const SOCKET_XY: [f32; 2] = [0.47, 0.05];

/// The plug-insertion task.
pub struct PlugInsert;

impl PlugInsert {
    /// The plug's boxes in its frame.
    pub fn plug_parts() -> Vec<BoxPart> {
        vec![
            BoxPart::at(
                Vec3::new(PRONG_HALF, PRONG_HALF, 0.012),
                Vec3::new(0.0, 0.0, 0.012),
            ),
            BoxPart::at(Vec3::new(0.010, 0.004, 0.018), Vec3::new(0.0, 0.0, 0.042)),
        ]
    }

    /// The socket's boxes in its frame.
    pub fn socket_parts() -> Vec<BoxPart> {
        let o = 0.030;
        let h = HOLE_HALF;
        let wall_h = 0.5 * (SOCKET_TOP - SOCKET_FLOOR);
        let wall_z = SOCKET_FLOOR + wall_h;
        let side = 0.5 * (o - h);
        vec![
            BoxPart::at(
                Vec3::new(o, o, 0.5 * SOCKET_FLOOR),
                Vec3::new(0.0, 0.0, 0.5 * SOCKET_FLOOR),
            ),
            BoxPart::at(Vec3::new(o, side, wall_h), Vec3::new(0.0, h + side, wall_z)),
            BoxPart::at(
                Vec3::new(o, side, wall_h),
                Vec3::new(0.0, -h - side, wall_z),
            ),
            BoxPart::at(Vec3::new(side, h, wall_h), Vec3::new(h + side, 0.0, wall_z)),
            BoxPart::at(
                Vec3::new(side, h, wall_h),
                Vec3::new(-h - side, 0.0, wall_z),
            ),
        ]
    }

    /// Nominal TCP pose in the plug frame: 5 mm below the handle top, closing across it.
    pub fn nominal_grasp() -> Pose {
        Pose::from_parts(Vec3::new(0.0, 0.0, 0.055), tcp_down(0.0))
    }

    /// Success test on the plug pose relative to the socket (exposed for near-miss tests).
    pub fn inserted(socket: &Pose, plug: &Pose) -> bool {
        let rel = socket.inverse() * *plug;
        let t = rel.translation;
        (t.x * t.x + t.y * t.y).sqrt() <= 0.002
            && t.z <= SOCKET_TOP - 0.015
            && t.z >= SOCKET_FLOOR - 0.002
            && tilt_of(plug.rotation) <= 6f32.to_radians()
    }
}

impl Task for PlugInsert {
    fn name(&self) -> &'static str {
        "plug-insert"
    }

    fn description(&self) -> &'static str {
        "pick a plug and insert its prong into a socket with 1 mm clearance per side"
    }

    fn max_steps(&self) -> usize {
        200
    }

    fn grasp_offset_range(&self) -> OffsetRange {
        OffsetRange {
            along: 0.003,
            depth: (-0.0025, 0.0025),
            tilt: 10f32.to_radians(),
        }
    }

    fn setup(&self, scene: &mut Scene, rng: &mut SimRng) -> Result<Layout> {
        add_table(scene);
        let plug_pose = Pose::from_parts(
            Vec3::new(
                rng.range(PLUG_X.0, PLUG_X.1),
                rng.range(PLUG_Y.0, PLUG_Y.1),
                0.0,
            ),
            yaw(rng.symmetric(PLUG_YAW_DEG.to_radians())),
        );
        let socket_pose = Pose::from_parts(Vec3::new(SOCKET_XY[0], SOCKET_XY[1], 0.0), yaw(0.0));
        let offset = self.grasp_offset_range().sample(rng);
        let plug = scene.add_object(
            plug_pose,
            &Self::plug_parts(),
            0.040,
            [0.85, 0.20, 0.15],
            0.8,
            1,
        );
        let socket = scene.add_fixed(socket_pose, &Self::socket_parts(), [0.15, 0.35, 0.75], 0.5);
        let nominal = Self::nominal_grasp();
        let grasp_tcp = plug_pose * nominal * offset.pose();
        // Goal: prong on the hole floor, yaw matched modulo the prong's 90° symmetry.
        let plug_yaw = super::yaw_of(plug_pose.rotation);
        let socket_yaw = super::yaw_of(socket_pose.rotation);
        let quarter = std::f32::consts::FRAC_PI_2;
        let goal_yaw = socket_yaw + ((plug_yaw - socket_yaw) / quarter).round() * quarter;
        let goal = Pose::from_parts(
            socket_pose * Vec3::new(0.0, 0.0, SOCKET_FLOOR),
            Quat::from_rotation_z(goal_yaw),
        );
        Ok(Layout {
            bodies: vec![
                NamedBody {
                    name: "plug".into(),
                    body: plug,
                },
                NamedBody {
                    name: "socket".into(),
                    body: socket,
                },
            ],
            target: plug,
            fixture: socket,
            offset,
            plan: ExpertPlan {
                grasp_tcp,
                nominal_in_hand: nominal.inverse(),
                goal,
                insert_axis: -Vec3::Z,
                approach_height: 0.045,
                overshoot: 0.003,
                insert_speed: 0.02,
                release: false,
                lift_height: 0.08,
                object: 0,
                goal_on: None,
                then: None,
            },
        })
    }

    fn success(&self, layout: &Layout, scene: &Scene, _gripper: &Gripper) -> bool {
        Self::inserted(
            &body_pose(scene, layout.fixture),
            &body_pose(scene, layout.target),
        )
    }
}
