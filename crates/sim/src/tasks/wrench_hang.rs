//! `wrench-hang` (the paper's W-Hang): pick a wrench and hang it by its ring hole on a hook;
//! letting go before the hole is over the hook's tip drops it.
//!
//! Geometry (wrench frame: origin at the ring centre, bottom face, z up, handle along +x):
//! ring of 8 boxes, hole Ø 12 mm (across the flats), outer Ø 34 mm, 6 mm thick; handle 134 × 12 × 6 mm; a grip
//! sleeve 6 mm along the handle × 18 mm across × 10 mm tall at 70 mm from the ring centre (near
//! the centre of mass); 80 g, μ 0.8. Hook: an 80 × 80 × 6 mm plate, a 16 × 16 mm post 200 mm
//! tall, an arm 8 mm wide × 6 mm thick running 70 mm along +y from the post top, and an upward
//! tip 6 × 6 × 14 mm at the arm's end.
//!
//! Randomisation: wrench at x ∈ [0.50, 0.56] m, y ∈ [−0.16, −0.08] m, yaw 180° ± 25° (handle
//! toward the robot); hook tip at x ∈ [0.50, 0.56] m, y ∈ [0.08, 0.14] m; grasp offset along the
//! handle ±7 mm, depth [−1, 2] mm, tilt about the closing axis ±8°.
//!
//! Success: the hook's centre line (arm or tip) passes through the ring's hole (within the hole
//! radius less the hook's half width), the wrench's lowest point is more than 5 mm above the
//! table, no finger touches it, and it moves slower than 3 cm/s. Step limit 250 (25 s).

use super::{
    ExpertPlan, Layout, NamedBody, OffsetRange, Task, add_table, body_pose, fingers_touch,
};
use crate::error::Result;
use crate::hand::Gripper;
use crate::math::{Pose, Quat, Vec3, tcp_down, yaw};
use crate::rng::SimRng;
use crate::world::{BoxPart, Scene};

/// Ring hole radius (apothem of the octagonal hole), metres: 3 mm of clearance around the
/// 6 mm hook tip, as a hanging hole is sized to its hook.
pub const HOLE_RADIUS: f32 = 0.006;
/// Ring outer radius, metres.
pub const RING_RADIUS: f32 = 0.017;
/// Ring thickness, metres.
pub const RING_THICKNESS: f32 = 0.006;
/// Height of the hook arm's top face, metres.
pub const ARM_TOP: f32 = 0.206;
/// Length of the hook arm, metres.
pub const ARM_LENGTH: f32 = 0.070;
/// Height of the hook tip above the arm top, metres.
pub const TIP_HEIGHT: f32 = 0.014;

/// The wrench-hanging task.
pub struct WrenchHang;

/// A wrench's ring in its frame: 8 boxes around the origin, an octagonal hole of apothem
/// `hole_radius`, outer radius `ring_radius`, bottom face at z = 0, `thickness` tall.
pub fn ring_parts(hole_radius: f32, ring_radius: f32, thickness: f32) -> Vec<BoxPart> {
    let mid = 0.5 * (hole_radius + ring_radius);
    let radial = 0.5 * (ring_radius - hole_radius);
    let tangential = mid * (std::f32::consts::PI / 8.0).tan() + 0.0015;
    (0..8)
        .map(|k| {
            let a = k as f32 * std::f32::consts::FRAC_PI_4;
            BoxPart {
                half: Vec3::new(radial, tangential, 0.5 * thickness),
                pose: Pose::from_parts(
                    Vec3::new(mid * a.cos(), mid * a.sin(), 0.5 * thickness),
                    Quat::from_rotation_z(a),
                ),
            }
        })
        .collect()
}

/// Whether a vertical hook tip, the segment from `base` to `top` in the hook's frame, passes
/// through the hole (apothem `hole_radius`, `thickness` tall) of a ring at `ring`: the segment
/// crosses the ring's mid-plane within `hole_radius − 2 mm` of its centre.
pub fn tip_through_ring(
    hook: &Pose,
    segment: (Vec3, Vec3),
    ring: &Pose,
    hole_radius: f32,
    thickness: f32,
) -> bool {
    let to_ring = ring.inverse() * *hook;
    let pa = to_ring * segment.0;
    let pb = to_ring * segment.1;
    let mid_z = 0.5 * thickness;
    let (za, zb) = (pa.z - mid_z, pb.z - mid_z);
    if za * zb > 0.0 || (za - zb).abs() < 1e-9 {
        return false;
    }
    let s = za / (za - zb);
    let p = pa + (pb - pa) * s;
    (p.x * p.x + p.y * p.y).sqrt() < hole_radius - 0.002
}

impl WrenchHang {
    /// The wrench's boxes in its frame.
    pub fn wrench_parts() -> Vec<BoxPart> {
        let mut parts = ring_parts(HOLE_RADIUS, RING_RADIUS, RING_THICKNESS);
        parts.push(BoxPart::at(
            Vec3::new(0.067, 0.006, 0.003),
            Vec3::new(0.084, 0.0, 0.003),
        ));
        parts.push(BoxPart::at(
            Vec3::new(0.003, 0.009, 0.005),
            Vec3::new(0.070, 0.0, 0.005),
        ));
        parts
    }

    /// The hook's boxes in its frame (origin below the tip, on the table).
    pub fn hook_parts() -> Vec<BoxPart> {
        let post_y = -ARM_LENGTH;
        let arm_z = ARM_TOP - 0.003;
        vec![
            BoxPart::at(
                Vec3::new(0.040, 0.040, 0.003),
                Vec3::new(0.0, post_y, 0.003),
            ),
            BoxPart::at(
                Vec3::new(0.008, 0.008, 0.5 * ARM_TOP),
                Vec3::new(0.0, post_y, 0.5 * ARM_TOP),
            ),
            BoxPart::at(
                Vec3::new(0.004, 0.5 * ARM_LENGTH, 0.003),
                Vec3::new(0.0, -0.5 * ARM_LENGTH, arm_z),
            ),
            BoxPart::at(
                Vec3::new(0.003, 0.003, 0.5 * TIP_HEIGHT),
                Vec3::new(0.0, -0.003, ARM_TOP + 0.5 * TIP_HEIGHT),
            ),
        ]
    }

    /// Nominal TCP pose in the wrench frame: on the sleeve, 14 mm above the table.
    pub fn nominal_grasp() -> Pose {
        Pose::from_parts(
            Vec3::new(0.070, 0.0, 0.014),
            tcp_down(std::f32::consts::FRAC_PI_2),
        )
    }

    /// Whether the hook's centre line passes through the ring's hole.
    pub fn encircled(hook: &Pose, wrench: &Pose) -> bool {
        let tip_axis_x = -0.003;
        let segments = [
            // Arm axis, from the post to the tip.
            (
                Vec3::new(0.0, -ARM_LENGTH, ARM_TOP - 0.003),
                Vec3::new(0.0, 0.0, ARM_TOP - 0.003),
            ),
            // Tip axis.
            (
                Vec3::new(0.0, tip_axis_x, ARM_TOP - 0.006),
                Vec3::new(0.0, tip_axis_x, ARM_TOP + TIP_HEIGHT),
            ),
        ];
        segments
            .into_iter()
            .any(|seg| tip_through_ring(hook, seg, wrench, HOLE_RADIUS, RING_THICKNESS))
    }

    /// Success test on poses and state (exposed for near-miss tests).
    pub fn hung(hook: &Pose, wrench: &Pose, lowest_z: f32, speed: f32, touching: bool) -> bool {
        !touching && lowest_z > 0.005 && speed < 0.03 && Self::encircled(hook, wrench)
    }
}

impl Task for WrenchHang {
    fn name(&self) -> &'static str {
        "wrench-hang"
    }

    fn description(&self) -> &'static str {
        "pick a wrench and hang it by its ring hole on a hook"
    }

    fn max_steps(&self) -> usize {
        250
    }

    fn workspace(&self) -> ([f32; 3], [f32; 3]) {
        ([0.30, -0.25, super::TABLE_CLEARANCE], [0.70, 0.25, 0.32])
    }

    fn grasp_offset_range(&self) -> OffsetRange {
        OffsetRange {
            along: 0.007,
            depth: (-0.001, 0.002),
            tilt: 8f32.to_radians(),
        }
    }

    fn setup(&self, scene: &mut Scene, rng: &mut SimRng) -> Result<Layout> {
        add_table(scene);
        let wrench_pose = Pose::from_parts(
            Vec3::new(rng.range(0.50, 0.56), rng.range(-0.16, -0.08), 0.0),
            yaw(std::f32::consts::PI + rng.symmetric(25f32.to_radians())),
        );
        let hook_pose =
            Pose::from_translation(Vec3::new(rng.range(0.50, 0.56), rng.range(0.08, 0.14), 0.0));
        let offset = self.grasp_offset_range().sample(rng);
        let wrench = scene.add_object(
            wrench_pose,
            &Self::wrench_parts(),
            0.080,
            [0.62, 0.64, 0.70],
            0.8,
            1,
        );
        let hook = scene.add_fixed(hook_pose, &Self::hook_parts(), [0.35, 0.25, 0.15], 0.5);
        let nominal = Self::nominal_grasp();
        let grasp_tcp = wrench_pose * nominal * offset.pose();
        // Goal: ring centred on the tip, handle toward the robot, ring bottom 2 mm above the arm.
        let goal = Pose::from_parts(
            hook_pose * Vec3::new(0.0, -0.003, ARM_TOP + 0.002),
            Quat::from_rotation_z(std::f32::consts::PI),
        );
        Ok(Layout {
            bodies: vec![
                NamedBody {
                    name: "wrench".into(),
                    body: wrench,
                },
                NamedBody {
                    name: "hook".into(),
                    body: hook,
                },
            ],
            target: wrench,
            fixture: hook,
            offset,
            plan: ExpertPlan {
                grasp_tcp,
                nominal_in_hand: nominal.inverse(),
                goal,
                insert_axis: -Vec3::Z,
                approach_height: TIP_HEIGHT + 0.012,
                overshoot: 0.0,
                insert_speed: 0.03,
                release: true,
                lift_height: 0.25,
                object: 0,
                goal_on: None,
                then: None,
            },
        })
    }

    fn success(&self, layout: &Layout, scene: &Scene, gripper: &Gripper) -> bool {
        let Some(body) = scene.world.bodies.get(layout.target) else {
            return false;
        };
        let mut lowest = f32::INFINITY;
        for &c in body.colliders() {
            if let Some(col) = scene.world.colliders.get(c) {
                lowest = lowest.min(col.compute_aabb().mins.z);
            }
        }
        let touching = fingers_touch(scene, gripper, layout.target);
        Self::hung(
            &body_pose(scene, layout.fixture),
            body.position(),
            lowest,
            body.linvel().length(),
            touching,
        )
    }
}
