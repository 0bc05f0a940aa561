//! `nut-square` (robomimic's Square): pick a square nut by its handle and place it over a square
//! peg with 1 mm clearance per side.
//!
//! Geometry (nut frame: origin at the ring centre, bottom face, z up, handle along +x): square
//! ring 40 × 40 × 10 mm with a 22 × 22 mm hole; handle bar 36 × 8 × 8 mm; grip tab at the
//! handle's end 6 mm along the handle × 18 mm across × 14 mm tall (its centre 59 mm from the
//! ring centre); 60 g, μ 0.8. Peg: 20 × 20 × 50 mm on an 80 × 80 × 6 mm plate.
//!
//! Randomisation: nut at x ∈ [0.42, 0.50] m, y ∈ [−0.17, −0.09] m, yaw ±30°; peg at
//! x ∈ [0.44, 0.52] m, y ∈ [0.06, 0.14] m, yaw ±30°; grasp offset along the handle ±6 mm,
//! depth [−1.5, 2.5] mm around the tab's top edge, tilt about the closing axis ±8°.
//!
//! Success: the nut's ring centre within 2.5 mm of the peg axis, its bottom less than 15 mm above
//! the plate, within 15° of level, and no finger touching it. Step limit 250 (25 s).

use super::{
    ExpertPlan, Layout, NamedBody, OffsetRange, Task, add_table, body_pose, fingers_touch, tilt_of,
};
use crate::error::Result;
use crate::hand::Gripper;
use crate::math::{Pose, Quat, Vec3, tcp_down, yaw};
use crate::rng::SimRng;
use crate::world::{BoxPart, Scene};

/// Height of the peg plate's top face, metres.
pub const PLATE_TOP: f32 = 0.006;
/// Height of the peg's top face, metres.
pub const PEG_TOP: f32 = 0.056;

/// The square-nut task.
pub struct NutSquare;

impl NutSquare {
    /// The nut's boxes in its frame.
    pub fn nut_parts() -> Vec<BoxPart> {
        vec![
            BoxPart::at(
                Vec3::new(0.020, 0.0045, 0.005),
                Vec3::new(0.0, 0.0155, 0.005),
            ),
            BoxPart::at(
                Vec3::new(0.020, 0.0045, 0.005),
                Vec3::new(0.0, -0.0155, 0.005),
            ),
            BoxPart::at(
                Vec3::new(0.0045, 0.011, 0.005),
                Vec3::new(0.0155, 0.0, 0.005),
            ),
            BoxPart::at(
                Vec3::new(0.0045, 0.011, 0.005),
                Vec3::new(-0.0155, 0.0, 0.005),
            ),
            BoxPart::at(Vec3::new(0.018, 0.004, 0.004), Vec3::new(0.038, 0.0, 0.004)),
            BoxPart::at(Vec3::new(0.003, 0.009, 0.007), Vec3::new(0.059, 0.0, 0.007)),
        ]
    }

    /// The peg fixture's boxes in its frame.
    pub fn peg_parts() -> Vec<BoxPart> {
        vec![
            BoxPart::at(
                Vec3::new(0.040, 0.040, 0.5 * PLATE_TOP),
                Vec3::new(0.0, 0.0, 0.5 * PLATE_TOP),
            ),
            BoxPart::at(
                Vec3::new(0.010, 0.010, 0.5 * (PEG_TOP - PLATE_TOP)),
                Vec3::new(0.0, 0.0, 0.5 * (PEG_TOP + PLATE_TOP)),
            ),
        ]
    }

    /// Nominal TCP pose in the nut frame: on the grip tab, its top edge at the gel centre,
    /// closing across the handle.
    pub fn nominal_grasp() -> Pose {
        Pose::from_parts(
            Vec3::new(0.059, 0.0, 0.014),
            tcp_down(std::f32::consts::FRAC_PI_2),
        )
    }

    /// Success test on poses (exposed for near-miss tests); `touching` says whether a finger
    /// still touches the nut.
    pub fn placed(peg: &Pose, nut: &Pose, touching: bool) -> bool {
        let rel = peg.inverse() * *nut;
        let t = rel.translation;
        !touching
            && (t.x * t.x + t.y * t.y).sqrt() <= 0.0025
            && t.z <= PLATE_TOP + 0.015
            && t.z >= PLATE_TOP - 0.003
            && tilt_of(nut.rotation) <= 15f32.to_radians()
    }
}

impl Task for NutSquare {
    fn name(&self) -> &'static str {
        "nut-square"
    }

    fn description(&self) -> &'static str {
        "pick a square nut by its handle and place it over a square peg (1 mm clearance per side)"
    }

    fn max_steps(&self) -> usize {
        250
    }

    fn grasp_offset_range(&self) -> OffsetRange {
        OffsetRange {
            along: 0.006,
            depth: (-0.0015, 0.0025),
            tilt: 8f32.to_radians(),
        }
    }

    fn setup(&self, scene: &mut Scene, rng: &mut SimRng) -> Result<Layout> {
        add_table(scene);
        let nut_pose = Pose::from_parts(
            Vec3::new(rng.range(0.42, 0.50), rng.range(-0.17, -0.09), 0.0),
            yaw(rng.symmetric(30f32.to_radians())),
        );
        let peg_pose = Pose::from_parts(
            Vec3::new(rng.range(0.44, 0.52), rng.range(0.06, 0.14), 0.0),
            yaw(rng.symmetric(30f32.to_radians())),
        );
        let offset = self.grasp_offset_range().sample(rng);
        let nut = scene.add_object(
            nut_pose,
            &Self::nut_parts(),
            0.060,
            [0.85, 0.65, 0.15],
            0.8,
            1,
        );
        let peg = scene.add_fixed(peg_pose, &Self::peg_parts(), [0.30, 0.55, 0.30], 0.5);
        let nominal = Self::nominal_grasp();
        let grasp_tcp = nut_pose * nominal * offset.pose();
        let nut_yaw = super::yaw_of(nut_pose.rotation);
        let peg_yaw = super::yaw_of(peg_pose.rotation);
        let quarter = std::f32::consts::FRAC_PI_2;
        let goal_yaw = peg_yaw + ((nut_yaw - peg_yaw) / quarter).round() * quarter;
        // The expert lets go with the nut's bottom 20 mm above the plate, around the peg.
        let goal = Pose::from_parts(
            peg_pose * Vec3::new(0.0, 0.0, PLATE_TOP + 0.020),
            Quat::from_rotation_z(goal_yaw),
        );
        Ok(Layout {
            bodies: vec![
                NamedBody {
                    name: "nut".into(),
                    body: nut,
                },
                NamedBody {
                    name: "peg".into(),
                    body: peg,
                },
            ],
            target: nut,
            fixture: peg,
            offset,
            plan: ExpertPlan {
                grasp_tcp,
                nominal_in_hand: nominal.inverse(),
                goal,
                insert_axis: -Vec3::Z,
                approach_height: PEG_TOP - PLATE_TOP - 0.020 + 0.012,
                overshoot: 0.0,
                insert_speed: 0.03,
                release: true,
                lift_height: 0.09,
                object: 0,
                goal_on: None,
                then: None,
            },
        })
    }

    fn success(&self, layout: &Layout, scene: &Scene, gripper: &Gripper) -> bool {
        let touching = fingers_touch(scene, gripper, layout.target);
        Self::placed(
            &body_pose(scene, layout.fixture),
            &body_pose(scene, layout.target),
            touching,
        )
    }
}
