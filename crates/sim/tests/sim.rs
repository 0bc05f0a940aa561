//! Flows of poco-sim: experts, success checks, sensors, determinism.

use poco_sim::camera::CameraConfig;
use poco_sim::math::{Pose, Quat, Vec3};
use poco_sim::tasks::{NutSquare, PlugInsert, Threading, ToolHang, ToothbrushInsert, WrenchHang};
use poco_sim::{Env, EnvConfig, Expert, InHandKnowledge, ScriptedExpert, SimEnv};
use poco_tactile::{ContactCalibration, ContactGate, TactileFrame};
use poco_types::Observation;

/// The default (CPU) configuration: every PoCoDP3 sensor on, no RGB.
fn fast_config() -> EnvConfig {
    EnvConfig::default()
}

/// Runs the measured-pose expert; calls `inspect` after every step.
fn run_expert(
    task: &str,
    seed: u64,
    config: EnvConfig,
    inspect: impl FnMut(&SimEnv, &Observation, &ScriptedExpert),
) -> bool {
    run_expert_knowing(task, seed, config, InHandKnowledge::Measured, inspect)
}

/// Runs the expert with the given knowledge of the in-hand pose.
fn run_expert_knowing(
    task: &str,
    seed: u64,
    config: EnvConfig,
    knowledge: InHandKnowledge,
    mut inspect: impl FnMut(&SimEnv, &Observation, &ScriptedExpert),
) -> bool {
    let mut env = SimEnv::new(task, config).unwrap();
    let mut obs = env.reset(seed).unwrap();
    let plan = env.layout().unwrap().plan.clone();
    let mut expert = ScriptedExpert::new(plan, knowledge);
    loop {
        let action = expert.act(&obs);
        let (o, info) = env.step(&action).unwrap();
        obs = o;
        inspect(&env, &obs, &expert);
        if info.done {
            return info.success;
        }
    }
}

#[test]
fn experts_succeed_on_fixed_seeds() {
    for task in poco_sim::TASK_NAMES {
        for seed in [11, 12] {
            assert!(
                run_expert(task, seed, fast_config(), |_, _, _| {}),
                "{task} seed {seed} failed"
            );
        }
    }
}

/// Touch matters in every task: on seed 1 (grasp tilts of 5–10°, docs/tasks.md) the expert
/// that knows the in-hand pose succeeds and the same expert assuming the nominal grasp fails.
#[test]
fn nominal_experts_fail_where_the_grasp_offset_matters() {
    for task in poco_sim::TASK_NAMES {
        let nominal = |_: &SimEnv, _: &Observation, _: &ScriptedExpert| {};
        assert!(
            run_expert_knowing(task, 1, fast_config(), InHandKnowledge::Measured, nominal),
            "{task}: the measured-pose expert failed on seed 1"
        );
        assert!(
            !run_expert_knowing(task, 1, fast_config(), InHandKnowledge::Nominal, nominal),
            "{task}: the nominal-pose expert succeeded on seed 1"
        );
    }
}

/// The expert is a state-feedback controller: after the executed command is knocked 15 mm
/// sideways while carrying, its next command is one bounded step from the *measured* TCP (an
/// integrated target would still sit where the unperturbed motion left it), and it recovers.
#[test]
fn expert_commands_from_the_measured_pose_and_recovers_from_a_push() {
    for task in ["plug-insert", "nut-square"] {
        let mut env = SimEnv::new(task, fast_config()).unwrap();
        let mut obs = env.reset(3).unwrap();
        let plan = env.layout().unwrap().plan.clone();
        let mut expert = ScriptedExpert::new(plan, InHandKnowledge::Measured);
        let (mut pushes, mut checked) = (0, 0);
        let success = loop {
            let mut action = expert.act(&obs);
            if pushes > 0 && checked < pushes {
                // The command right after a push: within one carry step (0.15 m/s · 0.1 s) of
                // where the TCP is, plus the rate limiter's slack.
                let p = Vec3::from(obs.state.ee_position);
                let c = Vec3::from(action.ee_position);
                assert!(
                    (c - p).length() <= 0.015 + 1e-3,
                    "{task}: command {c:?} is {:.1} mm from the measured TCP {p:?}",
                    (c - p).length() * 1e3
                );
                checked += 1;
            }
            if expert.phase_name() == "carry" && pushes < 3 {
                action.ee_position[0] += 0.015;
                pushes += 1;
            }
            let (o, info) = env.step(&action).unwrap();
            obs = o;
            if info.done {
                break info.success;
            }
        };
        assert_eq!((pushes, checked), (3, 3), "{task}");
        assert!(
            success,
            "{task}: the expert did not recover from the pushes"
        );
    }
}

#[test]
fn plug_success_check_rejects_near_misses() {
    let socket = Pose::from_parts(Vec3::new(0.45, 0.1, 0.0), Quat::from_rotation_z(0.3));
    let at = |x: f32, y: f32, z: f32, tilt: f32| {
        socket * Pose::from_parts(Vec3::new(x, y, z), Quat::from_rotation_x(tilt))
    };
    assert!(PlugInsert::inserted(&socket, &at(0.0, 0.0, 0.008, 0.0)));
    assert!(PlugInsert::inserted(&socket, &at(0.001, 0.0, 0.014, 0.0)));
    // Resting on the rim, only 8 mm in, 3 mm off the axis, tilted 10°.
    assert!(!PlugInsert::inserted(&socket, &at(0.0, 0.0, 0.030, 0.0)));
    assert!(!PlugInsert::inserted(&socket, &at(0.0, 0.0, 0.022, 0.0)));
    assert!(!PlugInsert::inserted(&socket, &at(0.003, 0.0, 0.008, 0.0)));
    assert!(!PlugInsert::inserted(
        &socket,
        &at(0.0, 0.0, 0.008, 10f32.to_radians())
    ));
}

#[test]
fn nut_success_check_rejects_near_misses() {
    let peg = Pose::from_parts(Vec3::new(0.48, 0.1, 0.0), Quat::from_rotation_z(-0.2));
    let at = |x: f32, z: f32| peg * Pose::from_translation(Vec3::new(x, 0.0, z));
    assert!(NutSquare::placed(&peg, &at(0.0, 0.006), false));
    // Still held, sitting on top of the peg, beside the peg on the plate.
    assert!(!NutSquare::placed(&peg, &at(0.0, 0.006), true));
    assert!(!NutSquare::placed(&peg, &at(0.0, 0.056), false));
    assert!(!NutSquare::placed(&peg, &at(0.03, 0.006), false));
    assert!(!NutSquare::placed(&peg, &at(0.004, 0.006), false));
}

#[test]
fn wrench_success_check_rejects_near_misses() {
    let hook = Pose::from_translation(Vec3::new(0.53, 0.1, 0.0));
    let flat_on_tip = |dx: f32, dz: f32| {
        hook * Pose::from_parts(
            Vec3::new(dx, -0.003, poco_sim::tasks::wrench_hang::ARM_TOP + dz),
            Quat::from_rotation_z(std::f32::consts::PI),
        )
    };
    assert!(WrenchHang::hung(
        &hook,
        &flat_on_tip(0.0, 0.001),
        0.15,
        0.0,
        false
    ));
    // Hanging down from the arm: ring plane vertical, the hole's top flat on the arm's top
    // face, so its centre is one hole radius (6 mm) below that face, 3 mm below the arm axis.
    let hanging = hook
        * Pose::from_parts(
            Vec3::new(
                0.0,
                -0.033,
                poco_sim::tasks::wrench_hang::ARM_TOP - poco_sim::tasks::wrench_hang::HOLE_RADIUS,
            ),
            Quat::from_rotation_x(-std::f32::consts::FRAC_PI_2),
        );
    assert!(WrenchHang::hung(&hook, &hanging, 0.05, 0.0, false));
    // Released 5 mm beside the tip: the 6 mm tip cannot be inside the 12 mm hole.
    assert!(!WrenchHang::hung(
        &hook,
        &flat_on_tip(0.005, 0.001),
        0.15,
        0.0,
        false
    ));
    // Released 12 mm beside the tip: the tip is not in the hole.
    assert!(!WrenchHang::hung(
        &hook,
        &flat_on_tip(0.012, 0.001),
        0.15,
        0.0,
        false
    ));
    // Hole over the tip but still held, or still swinging, or on the table.
    assert!(!WrenchHang::hung(
        &hook,
        &flat_on_tip(0.0, 0.001),
        0.15,
        0.0,
        true
    ));
    assert!(!WrenchHang::hung(
        &hook,
        &flat_on_tip(0.0, 0.001),
        0.15,
        0.2,
        false
    ));
    assert!(!WrenchHang::hung(
        &hook,
        &flat_on_tip(0.0, 0.001),
        0.001,
        0.0,
        false
    ));
    // Resting on top of the tip (ring above the tip's end).
    assert!(!WrenchHang::hung(
        &hook,
        &flat_on_tip(0.0, 0.016),
        0.15,
        0.0,
        false
    ));
}

#[test]
fn threading_success_check_rejects_near_misses() {
    use poco_sim::tasks::threading::{NEEDLE_HALF, NEEDLE_LENGTH, RING_HALF};
    let ring = Threading::ring_pose();
    // The needle along the ring's axis with its tip `depth` past the plane, shifted by (dy, dz)
    // across it and pitched by `pitch` about the ring's y axis.
    let at = |depth: f32, dy: f32, dz: f32, pitch: f32| {
        ring * Pose::from_parts(Vec3::new(depth, dy, dz), Quat::from_rotation_y(pitch))
            * Pose::from_translation(-Vec3::new(NEEDLE_LENGTH, 0.0, NEEDLE_HALF))
    };
    assert!(Threading::threaded(&ring, &at(0.025, 0.0, 0.0, 0.0)));
    assert!(Threading::threaded(&ring, &at(0.012, 0.004, -0.003, 0.0)));
    assert!(Threading::threaded(
        &ring,
        &at(0.020, 0.0, 0.0, 5f32.to_radians())
    ));
    // The tip short of the plane or only 5 mm past it.
    assert!(!Threading::threaded(&ring, &at(-0.003, 0.0, 0.0, 0.0)));
    assert!(!Threading::threaded(&ring, &at(0.005, 0.0, 0.0, 0.0)));
    // Past the plane but beside, above or below the ring.
    assert!(!Threading::threaded(
        &ring,
        &at(0.020, RING_HALF + 0.008, 0.0, 0.0)
    ));
    assert!(!Threading::threaded(
        &ring,
        &at(0.020, 0.0, RING_HALF + 0.006, 0.0)
    ));
    assert!(!Threading::threaded(
        &ring,
        &at(0.020, 0.0, -RING_HALF - 0.006, 0.0)
    ));
    // The tip 12 mm past the plane and 6 mm below the opening, the needle pitched down toward
    // it: at 20° its axis crosses the plane 13.6 mm below the centre (rejected), at 45° 6 mm
    // below (inside: the check is on the crossing point, not the tip).
    let low = -RING_HALF - 0.006;
    assert!(!Threading::threaded(
        &ring,
        &at(0.012, 0.0, low, 20f32.to_radians())
    ));
    assert!(Threading::threaded(
        &ring,
        &at(0.012, 0.0, low, 45f32.to_radians())
    ));
    // Pushed all the way through (the base past the plane too).
    assert!(!Threading::threaded(
        &ring,
        &at(NEEDLE_LENGTH + 0.005, 0.0, 0.0, 0.0)
    ));
}

#[test]
fn toothbrush_success_check_rejects_near_misses() {
    use poco_sim::tasks::toothbrush_insert::{HOLDER_FLOOR, HOLDER_TOP};
    let holder = Pose::from_parts(Vec3::new(0.47, 0.08, 0.0), Quat::from_rotation_z(0.2));
    let at = |x: f32, y: f32, z: f32, tilt: f32| {
        holder * Pose::from_parts(Vec3::new(x, y, z), Quat::from_rotation_x(tilt))
    };
    assert!(ToothbrushInsert::inserted(
        &holder,
        &at(0.0, 0.0, HOLDER_FLOOR, 0.0),
        false
    ));
    assert!(ToothbrushInsert::inserted(
        &holder,
        &at(0.001, -0.002, HOLDER_FLOOR + 0.010, 4f32.to_radians()),
        false
    ));
    // Still held; on the rim; only 20 mm in; 4 mm off the slot's axis; tilted 12°; head down.
    assert!(!ToothbrushInsert::inserted(
        &holder,
        &at(0.0, 0.0, HOLDER_FLOOR, 0.0),
        true
    ));
    assert!(!ToothbrushInsert::inserted(
        &holder,
        &at(0.0, 0.0, HOLDER_TOP, 0.0),
        false
    ));
    assert!(!ToothbrushInsert::inserted(
        &holder,
        &at(0.0, 0.0, HOLDER_TOP - 0.020, 0.0),
        false
    ));
    assert!(!ToothbrushInsert::inserted(
        &holder,
        &at(0.004, 0.0, HOLDER_FLOOR, 0.0),
        false
    ));
    assert!(!ToothbrushInsert::inserted(
        &holder,
        &at(0.0, 0.0, HOLDER_FLOOR, 12f32.to_radians()),
        false
    ));
    assert!(!ToothbrushInsert::inserted(
        &holder,
        &at(0.0, 0.0, HOLDER_FLOOR, std::f32::consts::PI),
        false
    ));
}

#[test]
fn tool_hang_success_check_rejects_near_misses() {
    use poco_sim::tasks::tool_hang::{HOLE_RADIUS, MOUNT_DEPTH, POST_HEIGHT, STAND_TOP};
    let stand = Pose::from_translation(Vec3::new(0.50, 0.06, 0.0));
    let seat = |dx: f32, dz: f32, tilt: f32| {
        stand
            * Pose::from_parts(
                Vec3::new(dx, 0.0, STAND_TOP - MOUNT_DEPTH + dz),
                Quat::from_rotation_x(tilt),
            )
    };
    let frame = seat(0.0, 0.0, 0.0);
    let (tip, _) = ToolHang::tip_axis();
    // Hanging from the arm next to the tip: ring plane vertical across the arm, the hole's top
    // flat on the arm's top face, so its centre one hole radius below it.
    let hanging = |frame: &Pose, dy: f32| {
        // Ring axis (wrench z) along the arm (frame y), handle (wrench x) hanging down; the
        // wrench's origin is 3 mm before the ring's mid-plane.
        *frame
            * Pose::from_parts(
                Vec3::new(0.0, tip.y - 0.012 - 0.003 + dy, POST_HEIGHT - HOLE_RADIUS),
                Quat::from_rotation_y(std::f32::consts::FRAC_PI_2)
                    * Quat::from_rotation_x(-std::f32::consts::FRAC_PI_2),
            )
    };
    assert!(ToolHang::seated(&stand, &frame));
    assert!(ToolHang::hung(&stand, &frame, &hanging(&frame, 0.0), false));
    // The same with the frame leaning 4° in its hole.
    let leaning = seat(0.0005, 0.0, 4f32.to_radians());
    assert!(ToolHang::hung(
        &stand,
        &leaning,
        &hanging(&leaning, 0.0),
        false
    ));
    // Frame not seated: 15 mm up in the hole (only 15 mm in), 4 mm off the hole's axis, tilted
    // 12°, or lying on the table beside the stand.
    for bad in [
        seat(0.0, 0.015, 0.0),
        seat(0.004, 0.0, 0.0),
        seat(0.0, 0.0, 12f32.to_radians()),
        Pose::from_parts(
            Vec3::new(0.45, -0.1, 0.004),
            Quat::from_rotation_x(std::f32::consts::FRAC_PI_2),
        ),
    ] {
        assert!(!ToolHang::seated(&stand, &bad));
        assert!(!ToolHang::hung(&stand, &bad, &hanging(&bad, 0.0), false));
    }
    // Still held; lying flat with its hole around the tip but resting on the tip's end (centre
    // above the arm); released 30 mm beside the arm's end; on the table.
    assert!(!ToolHang::hung(&stand, &frame, &hanging(&frame, 0.0), true));
    let on_tip = frame * Pose::from_translation(Vec3::new(0.0, tip.y, POST_HEIGHT + 0.012));
    assert!(!ToolHang::hung(&stand, &frame, &on_tip, false));
    let beside = frame * Pose::from_translation(Vec3::new(0.0, tip.y + 0.030, POST_HEIGHT - 0.02));
    assert!(!ToolHang::hung(&stand, &frame, &beside, false));
    let on_table = Pose::from_translation(Vec3::new(0.55, -0.15, 0.0));
    assert!(!ToolHang::hung(&stand, &frame, &on_table, false));
}

/// A re-grasp after a release closes the fingers fully: the squeeze latch wound up by the
/// opening once stopped every later close 3 mm inside the stroke (found with `tool-hang`).
#[test]
fn gripper_closes_fully_again_after_a_release() {
    let mut env = SimEnv::new("plug-insert", fast_config()).unwrap();
    let mut obs = env.reset(2).unwrap();
    let plan = env.layout().unwrap().plan.clone();
    let mut expert = ScriptedExpert::new(plan, InHandKnowledge::Measured);
    while expert.phase_name() != "carry" {
        let action = expert.act(&obs);
        obs = env.step(&action).unwrap().0;
    }
    let held = obs.state.gripper_opening;
    assert!(held < 0.025, "grasped at {held} m");
    let hold = |gripper: f32, obs: &Observation| poco_types::Action {
        ee_position: obs.state.ee_position,
        ee_rotation_6d: obs.state.ee_rotation_6d,
        gripper,
    };
    for _ in 0..10 {
        let action = hold(0.0, &obs);
        obs = env.step(&action).unwrap().0;
    }
    assert!(
        obs.state.gripper_opening > 0.08,
        "opened to {}",
        obs.state.gripper_opening
    );
    for _ in 0..12 {
        let action = hold(1.0, &obs);
        obs = env.step(&action).unwrap().0;
    }
    assert!(
        obs.state.gripper_opening < 0.025,
        "closed again only to {} m (held the plug at {held} m)",
        obs.state.gripper_opening
    );
}

#[test]
fn point_cloud_lies_in_the_crop_box_with_np_points() {
    // The paper's 128 × 128 depth camera leaves more than 256 points above the table (363 on
    // this seed; the default 64 × 64 one about 90, which the cloud then repeats).
    let config = EnvConfig {
        depth_camera: EnvConfig::paper().depth_camera,
        num_points: 256,
        ..fast_config()
    };
    let mut env = SimEnv::new("plug-insert", config).unwrap();
    let obs = env.reset(3).unwrap();
    let cloud = &obs.point_cloud;
    let scene = env.scene().unwrap();
    let cam = &env.config().depth_camera;
    let depth = poco_sim::camera::render_depth(scene, cam, &cam.local_pose(), 4.0).unwrap();
    let full = poco_sim::camera::pinhole(cam, &cam.local_pose())
        .unwrap()
        .backproject(&depth)
        .unwrap();
    let inside = poco_types::crop(&full, env.workspace()).unwrap();
    assert!(
        inside.len() > 256,
        "only {} of {} points in the crop box",
        inside.len(),
        full.len()
    );
    assert_eq!(cloud.len(), 256);
    // The camera's cloud is poco-pointcloud's farthest point sample of the cropped points.
    let reference =
        poco_types::farthest_point_sample(&inside, 256, poco_types::FpsStart::First).unwrap();
    assert_eq!(cloud.points, reference.cloud.points);
    let ws = *env.workspace();
    assert!(
        cloud.points.iter().all(|p| ws.contains(p)),
        "a point lies outside the crop box (or was zero-padded)"
    );
    // The plug and the socket are both in view: points above 2 cm exist on both sides.
    assert!(cloud.points.iter().any(|p| p[2] > 0.02 && p[1] < -0.03));
    assert!(cloud.points.iter().any(|p| p[2] > 0.02 && p[1] > 0.03));
    // The table is cropped out: nothing at or below its top.
    assert!(cloud.points.iter().all(|p| p[2] > 0.0));
}

#[test]
fn objects_get_points_at_the_first_step() {
    // The default (CPU) sensors, 256 points as the CPU configs read: with the table cropped,
    // each task's grasped object and goal fixture get a share of the cloud (measured minima
    // over seeds 0–3: plug 30 / socket 154, wrench 32 / hook 191, nut 44 / peg 154; means:
    // needle 81 / stand 124, toothbrush 66 / holder 101; with the table kept the plug got 2–3
    // and the socket 9–10).
    let config = EnvConfig {
        num_points: 256,
        ..fast_config()
    };
    for (task, min_target, min_fixture) in [
        ("plug-insert", 20, 100),
        ("wrench-hang", 20, 100),
        ("nut-square", 20, 100),
        ("tool-hang", 20, 60),
        ("threading", 20, 60),
        ("toothbrush-insert", 20, 60),
    ] {
        let mut env = SimEnv::new(task, config.clone()).unwrap();
        for seed in 0..4 {
            let obs = env.reset(seed).unwrap();
            let layout = env.layout().unwrap();
            let counts = poco_sim::camera::points_on_bodies(
                env.scene().unwrap(),
                &obs.point_cloud.points,
                &[layout.target, layout.fixture],
                0.002,
            );
            assert!(
                counts[0] >= min_target && counts[1] >= min_fixture,
                "{task} seed {seed}: {counts:?} points on object and fixture"
            );
        }
    }
}

#[test]
fn short_clouds_are_padded_by_repeating_points() {
    let mut points = vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]];
    poco_sim::camera::pad_by_repeating(&mut points, 5);
    assert_eq!(
        points,
        vec![
            [1.0, 2.0, 3.0],
            [4.0, 5.0, 6.0],
            [1.0, 2.0, 3.0],
            [4.0, 5.0, 6.0],
            [1.0, 2.0, 3.0]
        ]
    );
    let mut empty = Vec::new();
    poco_sim::camera::pad_by_repeating(&mut empty, 2);
    assert_eq!(empty, vec![[0.0; 3]; 2]);
}

#[test]
fn tactile_image_equals_reference_when_untouched() {
    let mut config = fast_config();
    config.tactile.noise_std = 0.0;
    let mut env = SimEnv::new("nut-square", config).unwrap();
    let obs = env.reset(5).unwrap();
    let refs = env.reference_images().unwrap();
    assert_eq!(obs.tactile.left.image, refs[0]);
    assert_eq!(obs.tactile.right.image, refs[1]);
    assert_eq!(
        obs.tactile.left.markers.current,
        obs.tactile.left.markers.reference
    );
    // With noise the image differs from the reference by about the noise level only.
    let mut env = SimEnv::new("nut-square", fast_config()).unwrap();
    let obs = env.reset(5).unwrap();
    let refs = env.reference_images().unwrap();
    let n = refs[0].data.len() as f32;
    let rms = (obs
        .tactile
        .left
        .image
        .data
        .iter()
        .zip(&refs[0].data)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f32>()
        / n)
        .sqrt();
    assert!(rms > 0.005 && rms < 0.015, "rms {rms}");
}

fn max_marker_shift(frame: &TactileFrame) -> f32 {
    [&frame.left, &frame.right]
        .iter()
        .flat_map(|r| r.markers.reference.iter().zip(&r.markers.current))
        .map(|(a, b)| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt())
        .fold(0.0, f32::max)
}

#[test]
fn markers_move_when_pressed_and_more_under_external_force() {
    let mut env = SimEnv::new("plug-insert", fast_config()).unwrap();
    let mut obs = env.reset(11).unwrap();
    assert_eq!(
        max_marker_shift(&obs.tactile),
        0.0,
        "no contact, no marker motion"
    );
    let plan = env.layout().unwrap().plan.clone();
    let target = env.layout().unwrap().target;
    let mut expert = ScriptedExpert::new(plan, InHandKnowledge::Measured);
    let mut action = expert.act(&obs);
    while expert.phase_name() != "carry" {
        obs = env.step(&action).unwrap().0;
        action = expert.act(&obs);
    }
    let held = max_marker_shift(&obs.tactile);
    assert!(held > 0.05, "pressing dilates the marker field: {held} mm");
    // Hold still and push the plug sideways with 6 N: the gel shears, markers move further.
    let hold = env.gripper().unwrap().tcp_pose(env.scene().unwrap());
    let still = poco_types::Action {
        ee_position: [hold.translation.x, hold.translation.y, hold.translation.z],
        ee_rotation_6d: poco_sim::math::rotation_to_6d(hold.rotation),
        gripper: 1.0,
    };
    obs = env.step(&still).unwrap().0;
    let before = obs.tactile.left.markers.current.clone();
    env.scene_mut()
        .unwrap()
        .world
        .bodies
        .get_mut(target)
        .unwrap()
        .add_force(Vec3::new(6.0, 0.0, 0.0), true);
    obs = env.step(&still).unwrap().0;
    let after = &obs.tactile.left.markers.current;
    let moved = before
        .iter()
        .zip(after)
        .map(|(a, b)| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt())
        .fold(0.0, f32::max);
    assert!(
        moved > 0.1,
        "an external force shears the gel: markers moved {moved} mm"
    );
    assert!(
        obs.privileged.finger_contact == [true, true],
        "the grasp held"
    );
}

#[test]
fn contact_gate_fires_on_grasp() {
    let mut env = SimEnv::new("plug-insert", fast_config()).unwrap();
    let mut obs = env.reset(12).unwrap();
    let refs = env.reference_images().unwrap();
    let plan = env.layout().unwrap().plan.clone();
    let mut expert = ScriptedExpert::new(plan, InHandKnowledge::Measured);
    let mut free = vec![obs.tactile.clone()];
    let mut grasped = Vec::new();
    for _ in 0..60 {
        let action = expert.act(&obs);
        obs = env.step(&action).unwrap().0;
        if obs.privileged.finger_contact == [true, true] {
            grasped.push(obs.tactile.clone());
        } else if expert.phase_name() == "reach" || expert.phase_name() == "descend" {
            free.push(obs.tactile.clone());
        }
    }
    assert!(free.len() > 5 && grasped.len() > 5);
    let (calibrate, check) = free.split_at(free.len() / 2);
    let gate = ContactGate::calibrate(
        &refs[0],
        &refs[1],
        calibrate,
        &ContactCalibration::default(),
    )
    .unwrap();
    for f in check {
        assert!(!gate.evaluate(f).unwrap().c(), "gate fired without contact");
    }
    for f in &grasped {
        assert!(gate.evaluate(f).unwrap().c(), "gate missed a grasp");
    }
}

#[test]
fn same_seed_gives_bit_identical_episodes() {
    let run = || {
        let mut frames = Vec::new();
        let config = EnvConfig {
            rgb_front: Some(CameraConfig::front(32, 32)),
            rgb_wrist: Some(CameraConfig::wrist(32, 32)),
            ..EnvConfig::default()
        };
        run_expert("wrench-hang", 7, config, |_, obs, _| {
            if frames.len() < 60 {
                frames.push(obs.clone());
            }
        });
        frames
    };
    let a = run();
    let b = run();
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x, y);
    }
}
