//! `tool-hang` (robomimic ToolHang), two stages: insert a hook frame into a stand's mount hole,
//! then hang a wrench by its ring on the frame's hook.
//!
//! Geometry. Frame (frame's frame: origin at the post's bottom end, z up): a post 180 mm tall,
//! 10 mm across the closing axis × 7.5 mm (the original's 0.75 cm thickness), an arm 95 mm along
//! +y from its top, and an upward hook tip 7.5 × 7.5 × 12 mm at the arm's end (the 1.2 cm hook);
//! a grip sleeve 14 × 14 × 8 mm 70 mm up the post; 40 g, μ 0.8. It starts standing in a rack
//! (a 40 × 40 × 30 mm block, a 12 × 9.5 mm hole 25 mm deep). Stand: a 140 × 120 × 10 mm base and
//! a 40 × 40 mm column to 160 mm, with a 12 × 9.5 mm mount hole 30 mm deep in its top (1 mm
//! clearance per side). Wrench (its frame as in `wrench-hang`: origin at the ring centre, bottom
//! face, handle along +x): a ring with a 21 mm hole across the flats and 44 mm outside, 6 mm
//! thick, a 165 mm handle 12 × 6 mm, a grip sleeve at 85 mm; 80 g, μ 0.8.
//!
//! Stage 1 grasps the standing frame from the side, as `toothbrush-insert` grasps its brush,
//! and inserts the post into the mount hole; stage 2 grasps the wrench lying on the table from
//! above, as `wrench-hang`, and lowers its ring over the hook tip, wherever stage 1 left the
//! frame (the frame leans up to ≈ 4° in its hole, which moves the tip by up to 12 mm).
//!
//! Randomisation: rack at x ∈ [0.40, 0.44] m, y ∈ [−0.06, −0.02] m, yaw ±10°; wrench at
//! x ∈ [0.53, 0.57] m, y ∈ [−0.17, −0.12] m, yaw 180° ± 20° (handle toward the robot); the
//! stand fixed at (0.50, 0.06) m, yaw 0. Both grasps draw an offset from the same range:
//! along ±3 mm, depth ±2.5 mm, tilt about the closing axis ±10°; [`Layout::offset`] is the
//! frame's (stage 1).
//!
//! Success: the frame seated (its post's end within 3 mm of the hole's axis and at least 20 mm
//! below the column's top) and within 10° of vertical; the hook (arm or tip) through the
//! wrench's ring hole with the ring hanging from the arm (its centre ≥ 5 mm below the arm's top
//! face); the wrench released and not touched. Step limit 500 (50 s).

use super::wrench_hang::{ring_parts, tip_through_ring};
use super::{
    ExpertPlan, GraspOffset, Layout, NamedBody, OffsetRange, Task, add_table, body_pose,
    fingers_touch, tilt_of,
};
use crate::error::Result;
use crate::hand::Gripper;
use crate::math::{Mat3, Pose, Quat, Vec3, tcp_down, yaw};
use crate::rng::SimRng;
use crate::world::{BoxPart, Scene};

/// Height of the frame's post, metres.
pub const POST_HEIGHT: f32 = 0.180;
/// Half widths of the post (x across the closing axis, y), metres.
pub const POST_HALF: [f32; 2] = [0.005, 0.00375];
/// Length of the frame's arm from the post, metres.
pub const ARM_LENGTH: f32 = 0.095;
/// Height of the hook tip above the arm's top, metres.
pub const TIP_HEIGHT: f32 = 0.012;
/// Half width of the (square) hook tip and of the arm, metres.
pub const TIP_HALF: f32 = 0.00375;
/// Height of the grip sleeve's centre on the post, metres.
pub const GRIP_HEIGHT: f32 = 0.070;
/// Clearance of the mount hole around the post, per side, metres.
pub const HOLE_CLEARANCE: f32 = 0.001;
/// Clearance of the rack's hole around the post, per side, metres.
pub const RACK_CLEARANCE: f32 = 0.001;
/// Height of the stand's column top above the table, metres.
pub const STAND_TOP: f32 = 0.080;
/// Depth of the mount hole, metres.
pub const MOUNT_DEPTH: f32 = 0.030;
/// How far below the column's top the post's end must be, metres.
pub const MIN_SEAT: f32 = 0.020;
/// Apothem of the wrench's octagonal hole, metres (21 mm across the flats).
pub const HOLE_RADIUS: f32 = 0.0105;
/// Outer radius of the wrench's ring, metres.
pub const RING_RADIUS: f32 = 0.022;
/// Thickness of the wrench's ring, metres.
pub const RING_THICKNESS: f32 = 0.006;
/// Length of the wrench's handle beyond the ring, metres.
pub const HANDLE_LENGTH: f32 = 0.165;
/// Distance of the wrench's grip sleeve from the ring centre, metres.
pub const SLEEVE_X: f32 = 0.085;
/// Mass of the frame, kg.
pub const FRAME_MASS: f32 = 0.120;
/// The stand's fixed position (x, y), metres.
pub const STAND_XY: [f32; 2] = [0.50, 0.06];

/// The two-stage tool-hanging task.
pub struct ToolHang;

/// A block `outer` half wide with a hole of half widths `hole` from `floor` to `top`.
fn block_with_hole(outer: [f32; 2], hole: [f32; 2], floor: f32, top: f32) -> Vec<BoxPart> {
    let [ox, oy] = outer;
    let [hx, hy] = hole;
    let wall_h = 0.5 * (top - floor);
    let wall_z = floor + wall_h;
    let side_x = 0.5 * (ox - hx);
    let side_y = 0.5 * (oy - hy);
    vec![
        BoxPart::at(
            Vec3::new(ox, oy, 0.5 * floor),
            Vec3::new(0.0, 0.0, 0.5 * floor),
        ),
        BoxPart::at(
            Vec3::new(ox, side_y, wall_h),
            Vec3::new(0.0, hy + side_y, wall_z),
        ),
        BoxPart::at(
            Vec3::new(ox, side_y, wall_h),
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

fn hole_half() -> [f32; 2] {
    [POST_HALF[0] + HOLE_CLEARANCE, POST_HALF[1] + HOLE_CLEARANCE]
}

impl ToolHang {
    /// The frame's boxes in its frame: post, grip sleeve, arm, hook tip.
    pub fn frame_parts() -> Vec<BoxPart> {
        let top = POST_HEIGHT;
        vec![
            BoxPart::at(
                Vec3::new(POST_HALF[0], POST_HALF[1], 0.5 * top),
                Vec3::new(0.0, 0.0, 0.5 * top),
            ),
            BoxPart::at(
                Vec3::new(0.007, 0.007, 0.004),
                Vec3::new(0.0, 0.0, GRIP_HEIGHT),
            ),
            BoxPart::at(
                Vec3::new(TIP_HALF, 0.5 * ARM_LENGTH, TIP_HALF),
                Vec3::new(0.0, 0.5 * ARM_LENGTH, top - TIP_HALF),
            ),
            BoxPart::at(
                Vec3::new(TIP_HALF, TIP_HALF, 0.5 * TIP_HEIGHT),
                Vec3::new(0.0, ARM_LENGTH - TIP_HALF, top + 0.5 * TIP_HEIGHT),
            ),
        ]
    }

    /// The hook tip's axis in the frame's frame, from the arm's bottom face to the tip's top.
    pub fn tip_axis() -> (Vec3, Vec3) {
        let y = ARM_LENGTH - TIP_HALF;
        (
            Vec3::new(0.0, y, POST_HEIGHT - 2.0 * TIP_HALF),
            Vec3::new(0.0, y, POST_HEIGHT + TIP_HEIGHT),
        )
    }

    /// The stand's boxes in its frame (origin on the table below the column's centre).
    pub fn stand_parts() -> Vec<BoxPart> {
        let mut parts = vec![BoxPart::at(
            Vec3::new(0.070, 0.060, 0.005),
            Vec3::new(0.0, 0.0, 0.005),
        )];
        parts.extend(block_with_hole(
            [0.020, 0.020],
            hole_half(),
            STAND_TOP - MOUNT_DEPTH,
            STAND_TOP,
        ));
        parts
    }

    /// The rack's boxes in its frame (origin at its base centre). Its hole leaves 1 mm per
    /// side, so the frame (its arm puts the centre of mass 13 mm off the post) leans up to
    /// ≈ 4.5° before the grasp; with 0.3 mm the expert's lift jammed the post in 5 of 6 seeds.
    pub fn rack_parts() -> Vec<BoxPart> {
        let hole = [POST_HALF[0] + RACK_CLEARANCE, POST_HALF[1] + RACK_CLEARANCE];
        block_with_hole([0.020, 0.020], hole, 0.005, 0.030)
    }

    /// The wrench's boxes in its frame: ring, handle, grip sleeve.
    pub fn wrench_parts() -> Vec<BoxPart> {
        let mut parts = ring_parts(HOLE_RADIUS, RING_RADIUS, RING_THICKNESS);
        let handle_half = 0.5 * (HANDLE_LENGTH - RING_RADIUS + 0.004);
        parts.push(BoxPart::at(
            Vec3::new(handle_half, 0.006, 0.003),
            Vec3::new(RING_RADIUS - 0.004 + handle_half, 0.0, 0.003),
        ));
        parts.push(BoxPart::at(
            Vec3::new(0.003, 0.009, 0.005),
            Vec3::new(SLEEVE_X, 0.0, 0.005),
        ));
        parts
    }

    /// Nominal TCP pose in the frame's frame: a side grasp of the sleeve (TCP `x` up the post,
    /// closing across its x, approaching along its +y, the sleeve's near face 5 mm before the
    /// pad centre).
    pub fn nominal_frame_grasp() -> Pose {
        Pose::from_parts(
            Vec3::new(0.0, -0.002, GRIP_HEIGHT),
            Quat::from_mat3(&Mat3::from_cols(Vec3::Z, Vec3::X, Vec3::Y)).normalize(),
        )
    }

    /// Nominal TCP pose in the wrench frame: on the sleeve, 14 mm above the table.
    pub fn nominal_wrench_grasp() -> Pose {
        Pose::from_parts(
            Vec3::new(SLEEVE_X, 0.0, 0.014),
            tcp_down(std::f32::consts::FRAC_PI_2),
        )
    }

    /// Whether the frame's post is seated in the stand's mount hole, upright.
    pub fn seated(stand: &Pose, frame: &Pose) -> bool {
        let t = (stand.inverse() * *frame).translation;
        (t.x * t.x + t.y * t.y).sqrt() <= 0.003
            && t.z <= STAND_TOP - MIN_SEAT
            && t.z >= STAND_TOP - MOUNT_DEPTH - 0.002
            && tilt_of(frame.rotation) <= 10f32.to_radians()
    }

    /// The arm's axis in the frame's frame, from the post to the arm's end.
    pub fn arm_axis() -> (Vec3, Vec3) {
        let z = POST_HEIGHT - TIP_HALF;
        (Vec3::new(0.0, 0.0, z), Vec3::new(0.0, ARM_LENGTH, z))
    }

    /// Success test on poses and state (exposed for near-miss tests): the frame seated, the
    /// hook (arm or tip axis) through the wrench's hole, the ring's centre at least 5 mm below
    /// the arm's top face (hanging from it, not lying on the tip's end or still being lowered),
    /// and the wrench released and not touched.
    ///
    /// There is no speed condition as in `wrench-hang`: the frame stands loose in its hole, and
    /// with the wrench on it the two rattle at 5–10 cm/s in the simulation long after the swing
    /// has died out; the hanging-depth condition excludes a wrench released over the tip and
    /// still falling onto it.
    pub fn hung(stand: &Pose, frame: &Pose, wrench: &Pose, wrench_touched: bool) -> bool {
        let ring = (frame.inverse() * *wrench).translation;
        Self::seated(stand, frame)
            && !wrench_touched
            && ring.z <= POST_HEIGHT - 0.005
            && [Self::arm_axis(), Self::tip_axis()]
                .into_iter()
                .any(|axis| tip_through_ring(frame, axis, wrench, HOLE_RADIUS, RING_THICKNESS))
    }
}

impl Task for ToolHang {
    fn name(&self) -> &'static str {
        "tool-hang"
    }

    fn description(&self) -> &'static str {
        "insert a hook frame into a stand, then hang a wrench on the frame's hook"
    }

    fn max_steps(&self) -> usize {
        500
    }

    fn workspace(&self) -> ([f32; 3], [f32; 3]) {
        ([0.30, -0.25, super::TABLE_CLEARANCE], [0.70, 0.25, 0.40])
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
            Vec3::new(rng.range(0.40, 0.44), rng.range(-0.06, -0.02), 0.0),
            yaw(rng.symmetric(10f32.to_radians())),
        );
        let wrench_pose = Pose::from_parts(
            Vec3::new(rng.range(0.53, 0.57), rng.range(-0.17, -0.12), 0.0),
            yaw(std::f32::consts::PI + rng.symmetric(20f32.to_radians())),
        );
        let range = self.grasp_offset_range();
        let frame_offset = range.sample(rng);
        let wrench_offset: GraspOffset = range.sample(rng);
        let frame_pose = rack_pose * Pose::from_translation(Vec3::new(0.0, 0.0, 0.005));
        let frame = scene.add_object(
            frame_pose,
            &Self::frame_parts(),
            FRAME_MASS,
            [0.75, 0.55, 0.20],
            0.8,
            1,
        );
        let wrench = scene.add_object(
            wrench_pose,
            &Self::wrench_parts(),
            0.080,
            [0.62, 0.64, 0.70],
            0.8,
            2,
        );
        let stand_pose = Pose::from_parts(Vec3::new(STAND_XY[0], STAND_XY[1], 0.0), yaw(0.0));
        let stand = scene.add_fixed(stand_pose, &Self::stand_parts(), [0.30, 0.30, 0.35], 0.5);
        let rack = scene.add_fixed(rack_pose, &Self::rack_parts(), [0.55, 0.45, 0.35], 0.5);
        let frame_nominal = Self::nominal_frame_grasp();
        let wrench_nominal = Self::nominal_wrench_grasp();
        // Stage 2: the ring centred on the tip, 2 mm above the arm's top, handle toward the
        // robot — relative to the frame, wherever stage 1 left it (body 0).
        let (tip_base, _) = Self::tip_axis();
        let ring_goal = Pose::from_parts(
            Vec3::new(tip_base.x, tip_base.y, POST_HEIGHT + 0.002),
            Quat::from_rotation_z(std::f32::consts::PI),
        );
        let hang = ExpertPlan {
            grasp_tcp: wrench_pose * wrench_nominal * wrench_offset.pose(),
            nominal_in_hand: wrench_nominal.inverse(),
            goal: ring_goal,
            insert_axis: -Vec3::Z,
            approach_height: TIP_HEIGHT + 0.012,
            overshoot: 0.0,
            insert_speed: 0.03,
            release: true,
            lift_height: 0.22,
            object: 1,
            goal_on: Some(0),
            then: None,
        };
        // Stage 1: the post's end on the mount hole's floor, upright, the stand's yaw.
        let seat =
            stand_pose * Pose::from_translation(Vec3::new(0.0, 0.0, STAND_TOP - MOUNT_DEPTH));
        let insert = ExpertPlan {
            grasp_tcp: frame_pose * frame_nominal * frame_offset.pose(),
            nominal_in_hand: frame_nominal.inverse(),
            goal: seat,
            insert_axis: -Vec3::Z,
            approach_height: 0.060,
            overshoot: 0.003,
            insert_speed: 0.02,
            release: true,
            lift_height: 0.20,
            object: 0,
            goal_on: None,
            then: Some(Box::new(hang)),
        };
        Ok(Layout {
            bodies: vec![
                NamedBody {
                    name: "frame".into(),
                    body: frame,
                },
                NamedBody {
                    name: "wrench".into(),
                    body: wrench,
                },
                NamedBody {
                    name: "stand".into(),
                    body: stand,
                },
                NamedBody {
                    name: "rack".into(),
                    body: rack,
                },
            ],
            target: frame,
            fixture: stand,
            offset: frame_offset,
            plan: insert,
        })
    }

    fn success(&self, layout: &Layout, scene: &Scene, gripper: &Gripper) -> bool {
        let Some(wrench) = layout
            .bodies
            .get(1)
            .and_then(|b| scene.world.bodies.get(b.body))
        else {
            return false;
        };
        let touched = fingers_touch(scene, gripper, layout.bodies[1].body);
        Self::hung(
            &body_pose(scene, layout.fixture),
            &body_pose(scene, layout.target),
            wrench.position(),
            touched,
        )
    }
}
