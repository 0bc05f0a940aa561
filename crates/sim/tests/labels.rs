//! The in-hand pose label (eq. 3) is continuous over each task's whole grasp-offset range and
//! round-trips to the true in-hand pose; in simulation it equals the drawn offset's inverse.

use poco_sim::env::{in_hand_from_label, in_hand_label};
use poco_sim::math::{Pose, pose_from_vector, pose_to_vector, rotation_angle};
use poco_sim::rng::SimRng;
use poco_sim::tasks::{ExpertPlan, GraspOffset, task_by_name};
use poco_sim::world::{PhysicsConfig, Scene};
use poco_sim::{Env, EnvConfig, Expert, InHandKnowledge, ScriptedExpert, SimEnv};

/// Each task's grasp-offset ranges as its `setup` draws them: (along ±, depth [lo, hi], tilt ± rad).
fn offset_range(task: &str) -> (f32, (f32, f32), f32) {
    let r = task_by_name(task).unwrap().grasp_offset_range();
    (r.along, r.depth, r.tilt)
}

#[test]
fn offset_ranges_are_the_documented_ones() {
    // docs/tasks.md's table, per task: along ±, depth [lo, hi], tilt ± (degrees).
    for (task, along, depth, tilt) in [
        ("plug-insert", 0.003, (-0.0025, 0.0025), 10.0f32),
        ("wrench-hang", 0.007, (-0.001, 0.002), 8.0),
        ("nut-square", 0.006, (-0.0015, 0.0025), 8.0),
        ("tool-hang", 0.003, (-0.0025, 0.0025), 10.0),
        ("threading", 0.003, (-0.0025, 0.0025), 10.0),
        ("toothbrush-insert", 0.003, (-0.0025, 0.0025), 10.0),
    ] {
        assert_eq!(
            offset_range(task),
            (along, depth, tilt.to_radians()),
            "{task}"
        );
    }
}

fn plan_of(task: &str) -> ExpertPlan {
    let task = task_by_name(task).unwrap();
    let mut scene = Scene::new(PhysicsConfig::default()).unwrap();
    task.setup(&mut scene, &mut SimRng::new(0)).unwrap().plan
}

/// The in-hand pose of a rigid grasp at `offset`: TCP = object · nominal · offset.
fn in_hand_at(plan: &ExpertPlan, offset: &GraspOffset) -> Pose {
    (plan.nominal_in_hand.inverse() * offset.pose()).inverse()
}

fn max_abs_diff(a: &[f32; 6], b: &[f32; 6]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

#[test]
fn labels_are_continuous_and_round_trip_over_the_whole_offset_range() {
    for task in poco_sim::TASK_NAMES {
        let plan = plan_of(task);
        let (along, (lo, hi), tilt) = offset_range(task);
        let n = 41;
        let at =
            |i: usize, span: (f32, f32)| span.0 + (span.1 - span.0) * i as f32 / (n - 1) as f32;
        let mut largest_rotation = 0.0f32;
        for ia in 0..n {
            for id in 0..n {
                let mut previous: Option<[f32; 6]> = None;
                for it in 0..n {
                    let offset = GraspOffset {
                        along: at(ia, (-along, along)),
                        depth: at(id, (lo, hi)),
                        tilt: at(it, (-tilt, tilt)),
                    };
                    let truth = in_hand_at(&plan, &offset);
                    let label = in_hand_label(&truth, &plan);
                    let v = pose_to_vector(&label);
                    // The label is the offset's inverse: its rotation is the tilt alone.
                    let angle = rotation_angle(label.rotation);
                    assert!(
                        (angle - offset.tilt.abs()).abs() < 1e-4,
                        "{task}: label rotation {angle} for tilt {}",
                        offset.tilt
                    );
                    largest_rotation = largest_rotation.max(angle);
                    // Round trip through the stored 6-D vector.
                    let back = in_hand_from_label(&pose_from_vector(&v), &plan);
                    assert!(
                        (back.translation - truth.translation).length() < 1e-6,
                        "{task}: translation round trip"
                    );
                    let dr = rotation_angle((back.rotation * truth.rotation.inverse()).normalize());
                    assert!(dr < 1e-3, "{task}: rotation round trip off by {dr} rad");
                    // Bounded change per tilt step (0.5° here): the log map's half angle moves by
                    // half the tilt step, the translation by the lever arm times the step.
                    if let Some(p) = previous {
                        let step = 2.0 * tilt / (n - 1) as f32;
                        let d = max_abs_diff(&p, &v);
                        assert!(
                            d <= 0.6 * step + 1e-5,
                            "{task}: label jumps by {d} for a tilt step of {step} rad"
                        );
                    }
                    previous = Some(v);
                }
            }
        }
        assert!(largest_rotation < tilt + 1e-4);
    }
}

#[test]
fn the_raw_in_hand_pose_would_jump_near_the_half_turn() {
    // What the label replaced: TCP⁻¹·object is a half-turn plus the tilt, and its log map flips
    // sign between neighbouring tilts. The relative label does not.
    let plan = plan_of("plug-insert");
    let mut raw_jump = 0.0f32;
    let mut label_jump = 0.0f32;
    let mut previous: Option<([f32; 6], [f32; 6])> = None;
    for i in 0..=200 {
        let tilt = (-10.0 + 0.1 * i as f32).to_radians();
        let offset = GraspOffset {
            along: 0.0,
            depth: 0.0,
            tilt,
        };
        let truth = in_hand_at(&plan, &offset);
        let raw = pose_to_vector(&truth);
        let label = pose_to_vector(&in_hand_label(&truth, &plan));
        if let Some((r, l)) = previous {
            raw_jump = raw_jump.max(max_abs_diff(&r, &raw));
            label_jump = label_jump.max(max_abs_diff(&l, &label));
        }
        previous = Some((raw, label));
    }
    assert!(raw_jump > 1.0, "raw pose jump {raw_jump}");
    assert!(label_jump < 1e-3, "label jump {label_jump}");
}

#[test]
fn simulated_labels_match_the_drawn_offset() {
    // Run the expert until it carries the object; the privileged label then equals the inverse
    // of the grasp offset it drew, up to the grasp's compliance and slip: the compliant
    // attachment sags under the object's weight, most for the wrench (80 g on a 134 mm handle;
    // measured 3.1 mm / 2.4° on these seeds, the plug 0.13 mm / 0.11°, the nut 0.8 mm / 0.7°,
    // the toothbrush 1.4 mm / 1.1°). The light needle (30 g) is pushed 2.5 mm along the closing
    // axis by the first pad before the second touches (3.2 mm / 0.3° in all). tool-hang's
    // frame leans in its rack before the grasp (4.8 mm / 4.7° on these seeds).
    for (task, max_dt, max_dr) in [
        ("plug-insert", 0.0005, 0.5f32),
        ("nut-square", 0.0015, 1.5),
        ("wrench-hang", 0.004, 3.5),
        ("tool-hang", 0.006, 6.0),
        ("threading", 0.004, 0.5),
        ("toothbrush-insert", 0.002, 1.5),
    ] {
        for seed in [3, 4] {
            let mut env = SimEnv::new(task, EnvConfig::default()).unwrap();
            let mut obs = env.reset(seed).unwrap();
            let layout = env.layout().unwrap().clone();
            let mut expert = ScriptedExpert::new(layout.plan.clone(), InHandKnowledge::Measured);
            let mut checked = 0;
            for _ in 0..120 {
                let action = expert.act(&obs);
                let (o, info) = env.step(&action).unwrap();
                obs = o;
                if expert.phase_name() == "carry" && obs.privileged.finger_contact == [true; 2] {
                    let label = pose_from_vector(&obs.privileged.in_hand_pose);
                    let expected = layout.offset.pose().inverse();
                    let dt = (label.translation - expected.translation).length();
                    let dr =
                        rotation_angle((label.rotation * expected.rotation.inverse()).normalize());
                    assert!(
                        dt < max_dt && dr < max_dr.to_radians(),
                        "{task} seed {seed}: label {dt} m and {} deg from the offset",
                        dr.to_degrees()
                    );
                    checked += 1;
                }
                if info.done {
                    break;
                }
            }
            assert!(checked > 0, "{task} seed {seed}: never carried");
        }
    }
}
