//! The UR5 in the scene: the palm follows the arm's forward kinematics, joint motion respects
//! the velocity limits, an unreachable target is held and reported, the cameras see the arm.

use poco_sim::arm::ArmConfig;
use poco_sim::math::{Pose, Vec3, rotation_to_6d, tcp_down};
use poco_sim::world::{Role, role_of};
use poco_sim::{Env, EnvConfig, Expert, InHandKnowledge, ScriptedExpert, SimEnv};
use poco_types::Action;
use rapier3d::prelude::{QueryFilter, Ray};

fn action_at(pose: &Pose, gripper: f32) -> Action {
    Action {
        ee_position: [pose.translation.x, pose.translation.y, pose.translation.z],
        ee_rotation_6d: rotation_to_6d(pose.rotation),
        gripper,
    }
}

#[test]
fn palm_follows_the_arm_and_joints_respect_velocity_limits() {
    let mut env = SimEnv::new("plug-insert", EnvConfig::default()).unwrap();
    let mut obs = env.reset(4).unwrap();
    let plan = env.layout().unwrap().plan.clone();
    let mut expert = ScriptedExpert::new(plan, InHandKnowledge::Measured);
    let max_step = std::f64::consts::PI * 0.1 + 1e-9;
    let home = env.arm().unwrap().joints().to_vec();
    let mut previous = home.clone();
    let mut largest_joint_step = 0.0f64;
    let mut worst_tracking = 0.0f32;
    for _ in 0..120 {
        let action = expert.act(&obs);
        let (o, info) = env.step(&action).unwrap();
        obs = o;
        let arm = env.arm().unwrap();
        let tcp = arm.tcp_at(arm.joints()).unwrap();
        let palm = env.gripper().unwrap().tcp_pose(env.scene().unwrap());
        assert!(
            (tcp.translation - palm.translation).length() < 1e-5,
            "the palm sits at the arm's tcp frame"
        );
        for (a, b) in arm.joints().iter().zip(&previous) {
            largest_joint_step = largest_joint_step.max((a - b).abs());
            assert!(
                (a - b).abs() <= max_step,
                "joint moved {} rad in 0.1 s",
                a - b
            );
        }
        assert!(info.arm.failure.is_none(), "{:?}", info.arm.failure);
        worst_tracking = worst_tracking.max(info.arm.position_error);
        previous = arm.joints().to_vec();
        if info.done {
            break;
        }
    }
    assert!(largest_joint_step > 0.01, "the arm moved");
    assert!(
        worst_tracking < 2e-3,
        "the servo tracks the rate-limited target within 2 mm, worst {worst_tracking} m"
    );
}

#[test]
fn unreachable_target_is_held_and_reported() {
    let mut env = SimEnv::new("nut-square", EnvConfig::default()).unwrap();
    env.reset(1).unwrap();
    let far = Pose::from_parts(Vec3::new(1.6, 0.0, 0.3), tcp_down(0.0));
    let mut last = None;
    for _ in 0..80 {
        let (_, info) = env.step(&action_at(&far, 0.0)).unwrap();
        last = Some(info);
    }
    let info = last.unwrap();
    assert!(
        info.arm.target_error > 0.3,
        "the arm stops at its reach and reports the remaining distance ({} m)",
        info.arm.target_error
    );
    assert!(
        info.arm.position_error > 0.01,
        "it cannot follow even the rate-limited target ({} m)",
        info.arm.position_error
    );
    let arm = env.arm().unwrap();
    let limits = poco_robot::Robot::ur5_with_gripper().movable_joint_limits();
    for (q, limit) in arm.joints().iter().zip(limits) {
        assert!(
            q >= &limit.lower && q <= &limit.upper,
            "{q} outside {limit:?}"
        );
    }
    let reached = arm.tcp_at(arm.joints()).unwrap();
    assert!(
        reached.translation.x > 0.75,
        "it reached out toward the target"
    );
    // Back to a reachable pose: the servo recovers.
    let home = poco_sim::env::home_pose();
    for _ in 0..80 {
        env.step(&action_at(&home, 0.0)).unwrap();
    }
    let (_, info) = env.step(&action_at(&home, 0.0)).unwrap();
    assert!(info.arm.target_error < 1e-3, "{}", info.arm.target_error);
}

#[test]
fn slower_servo_limits_each_joint_step() {
    let config = EnvConfig {
        arm: ArmConfig {
            velocity_scale: 0.1,
            ..ArmConfig::default()
        },
        ..EnvConfig::default()
    };
    let mut env = SimEnv::new("plug-insert", config).unwrap();
    env.reset(2).unwrap();
    let start = env.arm().unwrap().joints().to_vec();
    // Turn the gripper by 90° about the vertical: mostly the last wrist joint.
    let target = Pose::from_parts(
        poco_sim::env::home_pose().translation,
        tcp_down(std::f32::consts::FRAC_PI_2),
    );
    let (_, info) = env.step(&action_at(&target, 0.0)).unwrap();
    let moved = env.arm().unwrap().joints().to_vec();
    let bound = 0.1 * std::f64::consts::PI * 0.1 + 1e-9;
    let largest = start
        .iter()
        .zip(&moved)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(largest <= bound, "{largest} > {bound}");
    assert!(
        largest > 0.5 * bound,
        "the wrist turned at its limit: {largest}"
    );
    assert!(info.arm.limited, "the velocity limit was active");
}

#[test]
fn front_camera_sees_the_arm() {
    let mut env = SimEnv::new("wrench-hang", EnvConfig::default()).unwrap();
    env.reset(0).unwrap();
    let scene = env.scene().unwrap();
    let cam = poco_sim::camera::CameraConfig::front(48, 48);
    let pose = cam.local_pose();
    let k = cam.intrinsics().unwrap();
    let qp = scene
        .world
        .query_pipeline_with_filter(QueryFilter::default());
    let mut arm_pixels = 0;
    for v in 0..cam.height {
        for u in 0..cam.width {
            let d = Vec3::new(
                ((u as f64 - k.cx) / k.fx) as f32,
                ((v as f64 - k.cy) / k.fy) as f32,
                1.0,
            )
            .normalize();
            let ray = Ray::new(pose.translation, pose.rotation * d);
            if let Some((h, _)) = qp.cast_ray(&ray, 4.0, true) {
                let c = scene.world.colliders.get(h).unwrap();
                if role_of(c.user_data) == Role::Arm {
                    arm_pixels += 1;
                }
            }
        }
    }
    assert!(arm_pixels > 20, "only {arm_pixels} pixels show the arm");
}

#[test]
fn arm_collides_with_objects_only() {
    let arm = Role::Arm.groups();
    assert!(arm.test(Role::Object.groups()));
    assert!(arm.test(Role::Object.groups_without_hand()));
    assert!(!arm.test(Role::Fixture.groups()));
    assert!(!arm.test(Role::Finger.groups()));
    assert!(!arm.test(Role::Palm.groups()));
    assert!(!arm.test(Role::Arm.groups()));
}

#[test]
fn arm_can_be_left_out() {
    let config = EnvConfig {
        arm: ArmConfig {
            enabled: false,
            ..ArmConfig::default()
        },
        ..EnvConfig::default()
    };
    let mut env = SimEnv::new("plug-insert", config).unwrap();
    env.reset(0).unwrap();
    assert!(env.arm().is_none());
    let (_, info) = env
        .step(&action_at(&poco_sim::env::home_pose(), 0.0))
        .unwrap();
    assert_eq!(info.arm, poco_sim::arm::ArmTracking::default());
}
