//! `toothbrush-insert` (the paper's T-Ins): take a toothbrush standing in a rack, grasped by
//! its handle from the side, and insert it head-up into a holder cup with a narrow slot.
//!
//! Geometry (brush frame: origin at the handle's bottom end, z along the brush to the head):
//! handle 150 mm long, 10 mm across the closing axis × 12 mm; a flat head 30 mm long, 12 × 6 mm,
//! with a 10 × 10 × 24 mm bristle block on its +y face, so the brush is 180 mm long; a grip
//! sleeve 8 mm tall, 14 × 14 mm, 90 mm up the handle (the grip face, smaller than the gel); 20 g,
//! μ 0.8. Rack: a 40 × 40 × 30 mm block with a 13 × 15 mm hole 25 mm deep the brush starts in
//! (1.5 mm clearance per side). Holder: a 50 × 50 × 55 mm cup with a 13 × 15 mm slot 45 mm deep
//! (floor at 10 mm).
//!
//! The gripper grasps the standing brush from the side (TCP `z` horizontal along +y, the
//! closing axis along x, so the front camera looks along the closing axis and the front finger
//! hides the sleeve), 90 mm above the brush's end: the fingers stay above the holder's rim with
//! the brush seated. The grasp offset's tilt leans the brush in the plane of the approach: 90 mm
//! below the grasp, 1° of it moves the end by the slot's 1.5 mm clearance.
//!
//! Randomisation: rack at x ∈ [0.45, 0.49] m, y ∈ [−0.13, −0.09] m, yaw ±10°; the holder fixed
//! at (0.47, 0.08) m, yaw 0; grasp offset along the handle (vertical) ±3 mm, depth (toward the
//! fingertips) ±2.5 mm, tilt about the closing axis ±10°.
//!
//! Success: the brush's end within 3 mm of the slot's axis, at least 30 mm below the holder's
//! rim, the brush within 10° of vertical (head up), released and not touched. Step limit 250
//! (25 s).

use super::{
    ExpertPlan, Layout, NamedBody, OffsetRange, Task, add_table, body_pose, fingers_touch, tilt_of,
};
use crate::error::Result;
use crate::hand::Gripper;
use crate::math::{Mat3, Pose, Quat, Vec3, yaw};
use crate::rng::SimRng;
use crate::world::{BoxPart, Scene};

/// Length of the handle, metres.
pub const HANDLE_LENGTH: f32 = 0.150;
/// Height of the grip sleeve's centre above the brush's end, metres.
pub const GRIP_HEIGHT: f32 = 0.090;
/// Half widths of the slot (and the rack's hole) across x and y, metres.
pub const SLOT_HALF: [f32; 2] = [0.0065, 0.0075];
/// Height of the holder's rim above its base, metres.
pub const HOLDER_TOP: f32 = 0.055;
/// Height of the holder's slot floor above its base, metres.
pub const HOLDER_FLOOR: f32 = 0.010;
/// Height of the rack's top, metres.
pub const RACK_TOP: f32 = 0.030;
/// Height of the rack's hole floor, metres.
pub const RACK_FLOOR: f32 = 0.005;
/// How deep below the rim the brush's end must be, metres.
pub const MIN_DEPTH: f32 = 0.030;
/// Range of the rack's x position, metres.
pub const RACK_X: (f32, f32) = (0.45, 0.49);
/// Range of the rack's y position, metres.
pub const RACK_Y: (f32, f32) = (-0.13, -0.09);
/// Half range of the rack's yaw, degrees.
pub const RACK_YAW_DEG: f32 = 10.0;
/// The holder's fixed position (x, y), metres; its yaw is 0.
pub const HOLDER_XY: [f32; 2] = [0.47, 0.08];

/// The toothbrush-insertion task.
pub struct ToothbrushInsert;

/// A block with a rectangular hole of half widths [`SLOT_HALF`] from `floor` to `top`, outer
/// half width `outer`.
fn cup_parts(outer: f32, floor: f32, top: f32) -> Vec<BoxPart> {
    let [hx, hy] = SLOT_HALF;
    let wall_h = 0.5 * (top - floor);
    let wall_z = floor + wall_h;
    let side_x = 0.5 * (outer - hx);
    let side_y = 0.5 * (outer - hy);
    vec![
        BoxPart::at(
            Vec3::new(outer, outer, 0.5 * floor),
            Vec3::new(0.0, 0.0, 0.5 * floor),
        ),
        BoxPart::at(
            Vec3::new(outer, side_y, wall_h),
            Vec3::new(0.0, hy + side_y, wall_z),
        ),
        BoxPart::at(
            Vec3::new(outer, side_y, wall_h),
            Vec3::new(0.0, -hy - side_y, wall_z),
        ),
        BoxPart::at(
            Vec3::new(side_x, hy, wall_h),
            Vec3::new(hx + side_x, 0.0, wall_z),
        ),
        BoxPart::at(
            Vec3::new(side_x, hy, wall_h),
            Vec3::new(-hx - side_x, 0.0, wall_z),
        ),
    ]
}

impl ToothbrushInsert {
    /// The brush's boxes in its frame: handle, grip sleeve, head, bristles.
    pub fn brush_parts() -> Vec<BoxPart> {
        vec![
            BoxPart::at(
                Vec3::new(0.005, 0.006, 0.5 * HANDLE_LENGTH),
                Vec3::new(0.0, 0.0, 0.5 * HANDLE_LENGTH),
            ),
            BoxPart::at(
                Vec3::new(0.007, 0.007, 0.004),
                Vec3::new(0.0, 0.0, GRIP_HEIGHT),
            ),
            BoxPart::at(
                Vec3::new(0.006, 0.003, 0.015),
                Vec3::new(0.0, 0.0, HANDLE_LENGTH + 0.015),
            ),
            BoxPart::at(
                Vec3::new(0.005, 0.005, 0.012),
                Vec3::new(0.0, 0.008, HANDLE_LENGTH + 0.015),
            ),
        ]
    }

    /// The rack's boxes in its frame (origin at its base centre).
    pub fn rack_parts() -> Vec<BoxPart> {
        cup_parts(0.020, RACK_FLOOR, RACK_TOP)
    }

    /// The holder's boxes in its frame (origin at its base centre).
    pub fn holder_parts() -> Vec<BoxPart> {
        cup_parts(0.025, HOLDER_FLOOR, HOLDER_TOP)
    }

    /// Nominal TCP pose in the brush frame: a side grasp of the sleeve, TCP `x` up the brush,
    /// the closing axis along the brush's x, approaching along its +y with the sleeve's near
    /// face 5 mm before the pad centre.
    pub fn nominal_grasp() -> Pose {
        Pose::from_parts(
            Vec3::new(0.0, -0.002, GRIP_HEIGHT),
            Quat::from_mat3(&Mat3::from_cols(Vec3::Z, Vec3::X, Vec3::Y)).normalize(),
        )
    }

    /// Success test on the brush pose relative to the holder (exposed for near-miss tests).
    pub fn inserted(holder: &Pose, brush: &Pose, touched: bool) -> bool {
        let rel = holder.inverse() * *brush;
        let t = rel.translation;
        !touched
            && (t.x * t.x + t.y * t.y).sqrt() <= 0.003
            && t.z <= HOLDER_TOP - MIN_DEPTH
            && t.z >= HOLDER_FLOOR - 0.002
            && tilt_of(brush.rotation) <= 10f32.to_radians()
    }
}

impl Task for ToothbrushInsert {
    fn name(&self) -> &'static str {
        "toothbrush-insert"
    }

    fn description(&self) -> &'static str {
        "take a toothbrush from a rack and insert it head-up into a holder's narrow slot"
    }

    fn max_steps(&self) -> usize {
        250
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
        let rack_pose = Pose::from_parts(
            Vec3::new(
                rng.range(RACK_X.0, RACK_X.1),
                rng.range(RACK_Y.0, RACK_Y.1),
                0.0,
            ),
            yaw(rng.symmetric(RACK_YAW_DEG.to_radians())),
        );
        let offset = self.grasp_offset_range().sample(rng);
        let brush_pose = rack_pose * Pose::from_translation(Vec3::new(0.0, 0.0, RACK_FLOOR));
        let brush = scene.add_object(
            brush_pose,
            &Self::brush_parts(),
            0.020,
            [0.20, 0.70, 0.85],
            0.8,
            1,
        );
        let holder_pose = Pose::from_parts(Vec3::new(HOLDER_XY[0], HOLDER_XY[1], 0.0), yaw(0.0));
        let holder = scene.add_fixed(holder_pose, &Self::holder_parts(), [0.85, 0.85, 0.80], 0.5);
        let rack = scene.add_fixed(rack_pose, &Self::rack_parts(), [0.55, 0.45, 0.35], 0.5);
        let nominal = Self::nominal_grasp();
        let grasp_tcp = brush_pose * nominal * offset.pose();
        // Goal: upright on the slot's floor, the holder's yaw.
        let goal = holder_pose * Pose::from_translation(Vec3::new(0.0, 0.0, HOLDER_FLOOR));
        Ok(Layout {
            bodies: vec![
                NamedBody {
                    name: "toothbrush".into(),
                    body: brush,
                },
                NamedBody {
                    name: "holder".into(),
                    body: holder,
                },
                NamedBody {
                    name: "rack".into(),
                    body: rack,
                },
            ],
            target: brush,
            fixture: holder,
            offset,
            plan: ExpertPlan {
                grasp_tcp,
                nominal_in_hand: nominal.inverse(),
                goal,
                insert_axis: -Vec3::Z,
                approach_height: 0.060,
                overshoot: 0.003,
                insert_speed: 0.02,
                release: true,
                lift_height: 0.08,
                object: 0,
                goal_on: None,
                then: None,
            },
        })
    }

    fn success(&self, layout: &Layout, scene: &Scene, gripper: &Gripper) -> bool {
        let touched = fingers_touch(scene, gripper, layout.target);
        Self::inserted(
            &body_pose(scene, layout.fixture),
            &body_pose(scene, layout.target),
            touched,
        )
    }
}
