//! `threading` (MimicGen's Threading D0): pick a needle from the table and thread its tip
//! through a ring held up by a fixed stand.
//!
//! Geometry (needle frame: origin at the bottom centre of the needle's base, where it leaves
//! the handle; x from the handle toward the tip, z up): needle 120 × 10 × 10 mm (the original's
//! 1 × 12 × 1 cm); handle 40 mm long behind it, 16 mm across, 24 mm tall, with a grip sleeve
//! 8 mm long and 20 mm across at its middle (the grip face, smaller than the gel); 30 g, μ 0.8.
//! Stand (ring frame: origin at the ring's centre, x along the threading direction): a square
//! ring of 6 mm bars, opening 24 × 24 mm (the 12 mm half-size), 6 mm thick, its centre 100 mm
//! above the table on a 10 × 10 mm post and a 60 × 60 mm base plate (the original's tripod).
//!
//! Randomisation: needle at x ∈ [0.45, 0.51] m, y ∈ [0.05, 0.11] m, yaw ∈ [−120°, −60°] (as
//! in D0: the tip points away from the robot's side of the table, toward the stand); the stand
//! fixed with the ring centre at (0.48, −0.13, 0.10) m, threading along −y; grasp offset along
//! the handle ±3 mm, depth ±2.5 mm around 5 mm below the handle top, tilt about the closing
//! axis ±10°. The tilt pitches the needle in its vertical plane: 140 mm from the grasp, 3° of
//! it moves the tip by the 7 mm the ring leaves around the needle.
//!
//! Success: the tip at least 10 mm past the ring's plane, the needle's base not yet through
//! it, and the needle's axis crossing the ring's plane within the ring's 12 mm half-size of its
//! centre. Step limit 200 (20 s).

use super::{ExpertPlan, Layout, NamedBody, OffsetRange, Task, add_table, body_pose};
use crate::error::Result;
use crate::hand::Gripper;
use crate::math::{Pose, Vec3, tcp_down, yaw};
use crate::rng::SimRng;
use crate::world::{BoxPart, Scene};

/// Length of the needle from its base to its tip, metres.
pub const NEEDLE_LENGTH: f32 = 0.120;
/// Half of the needle's square cross-section, metres.
pub const NEEDLE_HALF: f32 = 0.005;
/// Half-size of the ring's square opening, metres.
pub const RING_HALF: f32 = 0.012;
/// Width of the ring's bars (and their thickness along the threading axis), metres.
pub const RING_BAR: f32 = 0.006;
/// Height of the ring's centre above the table, metres.
pub const RING_HEIGHT: f32 = 0.100;
/// The ring centre's fixed position (x, y), metres; the threading direction is −y.
pub const RING_XY: [f32; 2] = [0.48, -0.13];
/// Range of the needle's x position, metres.
pub const NEEDLE_X: (f32, f32) = (0.45, 0.51);
/// Range of the needle's y position, metres.
pub const NEEDLE_Y: (f32, f32) = (0.05, 0.11);
/// Range of the needle's yaw, degrees (D0's [−2π/3, −π/3]).
pub const NEEDLE_YAW_DEG: (f32, f32) = (-120.0, -60.0);
/// How far past the ring's plane the expert carries the tip, metres.
pub const GOAL_DEPTH: f32 = 0.025;
/// How far past the ring's plane the tip must be for success, metres.
pub const SUCCESS_DEPTH: f32 = 0.010;

/// The needle-threading task.
pub struct Threading;

impl Threading {
    /// The needle's boxes in its frame: handle, grip sleeve, needle.
    pub fn needle_parts() -> Vec<BoxPart> {
        vec![
            BoxPart::at(
                Vec3::new(0.020, 0.008, 0.012),
                Vec3::new(-0.020, 0.0, 0.012),
            ),
            BoxPart::at(
                Vec3::new(0.004, 0.010, 0.011),
                Vec3::new(-0.020, 0.0, 0.013),
            ),
            BoxPart::at(
                Vec3::new(0.5 * NEEDLE_LENGTH, NEEDLE_HALF, NEEDLE_HALF),
                Vec3::new(0.5 * NEEDLE_LENGTH, 0.0, NEEDLE_HALF),
            ),
        ]
    }

    /// The stand's boxes in the ring frame: four bars, the post and the base plate.
    pub fn stand_parts() -> Vec<BoxPart> {
        let t = 0.5 * RING_BAR;
        let mid = RING_HALF + t;
        let outer = RING_HALF + RING_BAR;
        let post_half = 0.5 * (RING_HEIGHT - outer);
        vec![
            BoxPart::at(Vec3::new(t, outer, t), Vec3::new(0.0, 0.0, mid)),
            BoxPart::at(Vec3::new(t, outer, t), Vec3::new(0.0, 0.0, -mid)),
            BoxPart::at(Vec3::new(t, t, RING_HALF), Vec3::new(0.0, mid, 0.0)),
            BoxPart::at(Vec3::new(t, t, RING_HALF), Vec3::new(0.0, -mid, 0.0)),
            BoxPart::at(
                Vec3::new(0.005, 0.005, post_half),
                Vec3::new(0.0, 0.0, -outer - post_half),
            ),
            BoxPart::at(
                Vec3::new(0.030, 0.030, 0.003),
                Vec3::new(0.0, 0.0, 0.003 - RING_HEIGHT),
            ),
        ]
    }

    /// Nominal TCP pose in the needle frame: on the grip sleeve, 5 mm below the handle top,
    /// TCP `x` along the needle, closing across the handle.
    pub fn nominal_grasp() -> Pose {
        Pose::from_parts(
            Vec3::new(-0.020, 0.0, 0.019),
            tcp_down(-std::f32::consts::FRAC_PI_2),
        )
    }

    /// The ring's pose: centre at [`RING_XY`], [`RING_HEIGHT`], its x axis along −y.
    pub fn ring_pose() -> Pose {
        Pose::from_parts(
            Vec3::new(RING_XY[0], RING_XY[1], RING_HEIGHT),
            yaw(-std::f32::consts::FRAC_PI_2),
        )
    }

    /// The needle's tip and the centre of its base, in the needle frame.
    fn axis_ends() -> (Vec3, Vec3) {
        (
            Vec3::new(NEEDLE_LENGTH, 0.0, NEEDLE_HALF),
            Vec3::new(0.0, 0.0, NEEDLE_HALF),
        )
    }

    /// Success test on the needle pose relative to the ring (exposed for near-miss tests).
    pub fn threaded(ring: &Pose, needle: &Pose) -> bool {
        let (tip, base) = Self::axis_ends();
        let to_ring = ring.inverse() * *needle;
        let t = to_ring * tip;
        let b = to_ring * base;
        if t.x < SUCCESS_DEPTH || b.x >= 0.0 {
            return false;
        }
        // Where the axis crosses the ring's plane (x = 0).
        let s = -b.x / (t.x - b.x);
        let c = b + (t - b) * s;
        c.y.abs() <= RING_HALF && c.z.abs() <= RING_HALF
    }
}

impl Task for Threading {
    fn name(&self) -> &'static str {
        "threading"
    }

    fn description(&self) -> &'static str {
        "pick a needle and thread its tip through a ring on a fixed stand"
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
        let needle_pose = Pose::from_parts(
            Vec3::new(
                rng.range(NEEDLE_X.0, NEEDLE_X.1),
                rng.range(NEEDLE_Y.0, NEEDLE_Y.1),
                0.0,
            ),
            yaw(rng.range(NEEDLE_YAW_DEG.0, NEEDLE_YAW_DEG.1).to_radians()),
        );
        let offset = self.grasp_offset_range().sample(rng);
        let needle = scene.add_object(
            needle_pose,
            &Self::needle_parts(),
            0.030,
            [0.80, 0.75, 0.20],
            0.8,
            1,
        );
        let ring_pose = Self::ring_pose();
        let stand = scene.add_fixed(ring_pose, &Self::stand_parts(), [0.35, 0.35, 0.75], 0.5);
        let nominal = Self::nominal_grasp();
        let grasp_tcp = needle_pose * nominal * offset.pose();
        // Goal: the needle along the ring's axis, its tip GOAL_DEPTH past the ring's plane.
        let (tip, _) = Self::axis_ends();
        let goal = ring_pose * Pose::from_translation(Vec3::new(GOAL_DEPTH, 0.0, 0.0) - tip);
        Ok(Layout {
            bodies: vec![
                NamedBody {
                    name: "needle".into(),
                    body: needle,
                },
                NamedBody {
                    name: "stand".into(),
                    body: stand,
                },
            ],
            target: needle,
            fixture: stand,
            offset,
            plan: ExpertPlan {
                grasp_tcp,
                nominal_in_hand: nominal.inverse(),
                goal,
                insert_axis: ring_pose.rotation * Vec3::X,
                approach_height: 0.060,
                overshoot: 0.003,
                insert_speed: 0.03,
                release: false,
                lift_height: 0.10,
                object: 0,
                goal_on: None,
                then: None,
            },
        })
    }

    fn success(&self, layout: &Layout, scene: &Scene, _gripper: &Gripper) -> bool {
        Self::threaded(
            &body_pose(scene, layout.fixture),
            &body_pose(scene, layout.target),
        )
    }
}
