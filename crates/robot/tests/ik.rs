//! Inverse kinematics: the round trip over random reachable poses, and each failure reported as
//! its own error.

mod common;

use common::{SplitMix64, random_configuration, round_trip_targets};
use poco_robot::nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use poco_robot::{
    IkError, IkSolver, QpIk, QpIkSettings, RateLimitedIk, Robot, UR5_HOME, pose_error,
};

/// Verifies a claimed solution independently with forward kinematics.
fn assert_solution_reaches(
    robot: &Robot,
    link: poco_robot::LinkId,
    q: &[f64],
    target: &Isometry3<f64>,
) {
    let reached = robot.link_pose(q, link).unwrap();
    let e = pose_error(&reached, target);
    assert!(e.fixed_rows::<3>(0).norm() <= 1e-4, "position error {e:?}");
    assert!(e.fixed_rows::<3>(3).norm() <= 1e-3, "rotation error {e:?}");
    for (value, limits) in q.iter().zip(robot.movable_joint_limits()) {
        assert!(limits.contains(*value), "{value} outside {limits:?}");
    }
}

#[test]
fn round_trip_over_1000_random_poses_succeeds_from_the_home_seed() {
    let robot = Robot::ur5();
    let tool = robot.link_id("tool0").unwrap();
    let ik = QpIk::default();
    let targets = round_trip_targets(&robot, tool, 1000, 7);
    let mut solved = 0;
    for (_, target) in &targets {
        match ik.solve(&robot, tool, target, &UR5_HOME) {
            Ok(solution) => {
                assert_solution_reaches(&robot, tool, &solution.q, target);
                assert!(solution.position_error <= 1e-4 && solution.rotation_error <= 1e-3);
                solved += 1;
            }
            Err(
                IkError::NotConverged { position_error, .. }
                | IkError::JointLimits { position_error, .. },
            ) => {
                assert!(position_error > 0.0);
            }
            Err(other) => panic!("unexpected error for a reachable target: {other}"),
        }
    }
    println!("solved {solved} of {}", targets.len());
    assert!(
        solved >= 990,
        "only {solved} of 1000 reachable poses solved"
    );
}

#[test]
fn round_trip_for_the_tcp_moves_only_the_arm() {
    let robot = Robot::ur5_with_gripper();
    let tcp = robot.link_id("tcp").unwrap();
    let ik = QpIk::default();
    let mut seed = robot.zero_configuration();
    seed[..6].copy_from_slice(&UR5_HOME);
    seed[6] = 0.01;
    seed[7] = 0.02;
    let targets = round_trip_targets(&robot, tcp, 200, 8);
    let mut solved = 0;
    for (_, target) in &targets {
        if let Ok(solution) = ik.solve(&robot, tcp, target, &seed) {
            assert_solution_reaches(&robot, tcp, &solution.q, target);
            assert_eq!(solution.q[6..], seed[6..], "fingers moved");
            solved += 1;
        }
    }
    assert!(solved >= 198, "only {solved} of 200 solved");
}

#[test]
fn pad_target_moves_the_arm_and_keeps_the_fingers() {
    let robot = Robot::ur5_with_gripper();
    let pad = robot.link_id("left_tactile_pad").unwrap();
    let mut seed = robot.zero_configuration();
    seed[..6].copy_from_slice(&UR5_HOME);
    seed[6] = 0.03;
    let mut goal_q = seed.clone();
    goal_q[..6].copy_from_slice(&[0.4, -1.3, 1.7, -1.9, -1.4, 0.5]);
    let target = robot.link_pose(&goal_q, pad).unwrap();
    let solution = QpIk::default().solve(&robot, pad, &target, &seed).unwrap();
    assert_solution_reaches(&robot, pad, &solution.q, &target);
    assert_eq!(solution.q[6..], seed[6..]);
}

#[test]
fn targets_beyond_reach_are_unreachable_before_iterating() {
    let robot = Robot::ur5();
    let tool = robot.link_id("tool0").unwrap();
    let shoulder = Vector3::new(0.0, 0.0, 0.089159);
    let mut rng = SplitMix64::new(4);
    for distance in [1.0, 1.2, 2.0, 10.0] {
        for _ in 0..10 {
            let dir = Vector3::new(
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
            )
            .normalize();
            let target = Isometry3::from_parts(
                Translation3::from(shoulder + dir * distance),
                UnitQuaternion::identity(),
            );
            let (result, stats) =
                QpIk::default().solve_with_stats(&robot, tool, &target, &UR5_HOME);
            match result {
                Err(IkError::Unreachable {
                    distance: d, reach, ..
                }) => {
                    assert!((d - distance).abs() < 1e-9 && reach < d);
                }
                other => panic!("{distance} m: expected Unreachable, got {other:?}"),
            }
            assert_eq!(stats.iterations, 0);
        }
    }
}

#[test]
fn targets_just_inside_the_bound_but_out_of_reach_fail_without_a_wrong_answer() {
    // 0.99 of the bound along directions the arm cannot stretch into with that orientation: the
    // solver may not return Ok with a wrong pose (any Ok is checked by forward kinematics).
    let robot = Robot::ur5();
    let tool = robot.link_id("tool0").unwrap();
    let bound = robot.reach_bound(tool).unwrap().unwrap();
    let ik = QpIk::new(QpIkSettings {
        restarts: 2,
        ..QpIkSettings::default()
    })
    .unwrap();
    let mut rng = SplitMix64::new(12);
    for _ in 0..20 {
        let dir = Vector3::new(
            rng.range(-1.0, 1.0),
            rng.range(-1.0, 1.0),
            rng.range(-1.0, 1.0),
        )
        .normalize();
        let rot = UnitQuaternion::from_euler_angles(
            rng.range(-3.0, 3.0),
            rng.range(-1.5, 1.5),
            rng.range(-3.0, 3.0),
        );
        let target = Isometry3::from_parts(
            Translation3::from(bound.anchor.coords + dir * 0.99 * bound.radius),
            rot,
        );
        match ik.solve(&robot, tool, &target, &UR5_HOME) {
            Ok(solution) => assert_solution_reaches(&robot, tool, &solution.q, &target),
            Err(IkError::NotConverged {
                position_error,
                rotation_error,
                q,
                ..
            })
            | Err(IkError::JointLimits {
                position_error,
                rotation_error,
                q,
                ..
            }) => {
                assert!(position_error > 1e-4 || rotation_error > 1e-3);
                // The reported residual is the residual of the reported configuration.
                let e = pose_error(&robot.link_pose(&q, tool).unwrap(), &target);
                assert!((e.fixed_rows::<3>(0).norm() - position_error).abs() < 1e-12);
            }
            Err(other) => panic!("unexpected {other}"),
        }
    }
}

/// A planar two-link arm (1 m links, rotating about z) with joints limited to ±0.5 rad.
fn limited_planar_arm() -> Robot {
    Robot::from_urdf_str(
        r#"<robot name="planar"><link name="base"/><link name="l1"/><link name="l2"/><link name="tip"/>
        <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
          <limit lower="-0.5" upper="0.5" effort="1" velocity="1"/></joint>
        <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="1 0 0"/>
          <axis xyz="0 0 1"/><limit lower="-0.5" upper="0.5" effort="1" velocity="1"/></joint>
        <joint name="tip" type="fixed"><parent link="l2"/><child link="tip"/><origin xyz="1 0 0"/></joint>
        </robot>"#,
    )
    .unwrap()
}

#[test]
fn joint_limits_that_block_the_target_are_reported_with_the_joint() {
    let robot = limited_planar_arm();
    let tip = robot.link_id("tip").unwrap();
    // FK of (1.0, 0.2): tip at (0.903, 1.774), heading 1.2 rad. Within ±0.5 the closest the arm
    // gets is (0.5, 0.5) — tip (1.418, 1.321), heading 1.0 — and from there both joints still
    // want to turn further counter-clockwise, so both are blocked.
    let unlimited = Robot::from_urdf_str(&robot_text_without_limits()).unwrap();
    let target = unlimited
        .link_pose(&[1.0, 0.2], unlimited.link_id("tip").unwrap())
        .unwrap();
    match QpIk::default().solve(&robot, tip, &target, &[0.0, 0.0]) {
        Err(IkError::JointLimits {
            joints,
            position_error,
            q,
            ..
        }) => {
            assert_eq!(joints, ["j1", "j2"]);
            assert!(position_error > 0.1);
            assert_eq!(q, [0.5, 0.5]);
        }
        other => panic!("expected JointLimits, got {other:?}"),
    }
}

fn robot_text_without_limits() -> String {
    r#"<robot name="planar"><link name="base"/><link name="l1"/><link name="l2"/><link name="tip"/>
        <joint name="j1" type="continuous"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/></joint>
        <joint name="j2" type="continuous"><parent link="l1"/><child link="l2"/><origin xyz="1 0 0"/><axis xyz="0 0 1"/></joint>
        <joint name="tip" type="fixed"><parent link="l2"/><child link="tip"/><origin xyz="1 0 0"/></joint>
        </robot>"#
        .to_string()
}

#[test]
fn running_out_of_iterations_is_not_converged_with_the_residual() {
    let robot = Robot::ur5();
    let tool = robot.link_id("tool0").unwrap();
    let target = robot
        .link_pose(&[2.0, -0.5, 1.0, 0.3, 1.2, -2.0], tool)
        .unwrap();
    let ik = QpIk::new(QpIkSettings {
        max_iterations: 2,
        restarts: 0,
        ..QpIkSettings::default()
    })
    .unwrap();
    match ik.solve(&robot, tool, &target, &UR5_HOME) {
        Err(IkError::NotConverged {
            iterations,
            position_error,
            q,
            ..
        }) => {
            assert_eq!(iterations, 2);
            assert!(position_error > 1e-3);
            assert_eq!(q.len(), 6);
        }
        other => panic!("expected NotConverged, got {other:?}"),
    }
}

#[test]
fn bad_inputs_are_errors() {
    let robot = Robot::ur5();
    let tool = robot.link_id("tool0").unwrap();
    let ik = QpIk::default();
    let good = robot.link_pose(&UR5_HOME, tool).unwrap();
    let mut nan_target = good;
    nan_target.translation.vector.x = f64::NAN;
    assert!(matches!(
        ik.solve(&robot, tool, &nan_target, &UR5_HOME),
        Err(IkError::NonFiniteTarget)
    ));
    assert!(matches!(
        ik.solve(&robot, tool, &good, &[0.0; 5]),
        Err(IkError::Robot(_))
    ));
    let mut nan_seed = UR5_HOME;
    nan_seed[3] = f64::NAN;
    assert!(matches!(
        ik.solve(&robot, tool, &good, &nan_seed),
        Err(IkError::Robot(_))
    ));
    let mut outside = UR5_HOME;
    outside[2] = 4.0; // elbow limit is ±π
    let e = ik.solve(&robot, tool, &good, &outside).unwrap_err();
    assert!(
        matches!(e, IkError::SeedOutsideLimits { .. }) && e.to_string().contains("elbow_joint"),
        "{e}"
    );
    let base = robot.link_id("base").unwrap();
    assert!(matches!(
        ik.solve(&robot, base, &good, &UR5_HOME),
        Err(IkError::NoMovableJoints(_))
    ));
    assert!(matches!(
        ik.solve(&robot, poco_robot::LinkId(77), &good, &UR5_HOME),
        Err(IkError::Robot(_))
    ));
}

#[test]
fn settings_are_validated() {
    assert!(
        QpIkSettings::builder()
            .position_tolerance(-1.0)
            .build()
            .is_err()
    );
    assert!(QpIkSettings::builder().max_iterations(0).build().is_err());
    assert!(
        QpIkSettings::builder()
            .rotation_weight(f64::NAN)
            .build()
            .is_err()
    );
    assert!(
        QpIkSettings::builder()
            .error_clamp_position(f64::INFINITY)
            .build()
            .is_ok()
    );
    let s = QpIkSettings::builder()
        .restarts(3)
        .max_step(0.2)
        .build()
        .unwrap();
    assert_eq!((s.restarts, s.max_step), (3, 0.2));
    assert!(
        QpIk::new(QpIkSettings {
            damping: 0.0,
            ..QpIkSettings::default()
        })
        .is_err()
    );
}

#[test]
fn same_inputs_give_bit_identical_solutions() {
    let robot = Robot::ur5();
    let tool = robot.link_id("tool0").unwrap();
    let ik = QpIk::default();
    for (_, target) in round_trip_targets(&robot, tool, 30, 21) {
        let a = ik.solve(&robot, tool, &target, &UR5_HOME);
        let b = ik.solve(&robot, tool, &target, &UR5_HOME);
        match (a, b) {
            (Ok(a), Ok(b)) => {
                let bits = |q: &[f64]| q.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&a.q), bits(&b.q));
                assert_eq!(a.iterations, b.iterations);
            }
            (Err(a), Err(b)) => assert_eq!(a.to_string(), b.to_string()),
            (a, b) => panic!("differ: {a:?} vs {b:?}"),
        }
    }
}

#[test]
fn clarabel_only_solver_converges_like_the_shortcut() {
    // With the shortcut off every step goes through clarabel; both must solve the same targets.
    let robot = Robot::ur5();
    let tool = robot.link_id("tool0").unwrap();
    let fast = QpIk::default();
    let qp_only = QpIk::new(QpIkSettings {
        active_set_shortcut: false,
        ..QpIkSettings::default()
    })
    .unwrap();
    let mut both = 0;
    for (_, target) in round_trip_targets(&robot, tool, 60, 31) {
        let (a, sa) = fast.solve_with_stats(&robot, tool, &target, &UR5_HOME);
        let (b, sb) = qp_only.solve_with_stats(&robot, tool, &target, &UR5_HOME);
        assert_eq!(
            sb.qp_solves, sb.iterations,
            "every step should use clarabel"
        );
        assert!(sa.qp_solves <= sa.iterations);
        if let (Ok(a), Ok(b)) = (&a, &b) {
            assert_solution_reaches(&robot, tool, &a.q, &target);
            assert_solution_reaches(&robot, tool, &b.q, &target);
            both += 1;
        }
    }
    assert!(both >= 59, "only {both} of 60 solved by both");
}

#[test]
fn rate_limited_steps_respect_velocity_limits_and_reach_the_target() {
    let robot = Robot::ur5_with_gripper();
    let tcp = robot.link_id("tcp").unwrap();
    let tracker = RateLimitedIk::default();
    let dt = 0.01;
    let limits = robot.movable_joint_limits();
    let mut q = robot.zero_configuration();
    q[..6].copy_from_slice(&UR5_HOME);
    q[6] = 0.02;
    let mut goal = q.clone();
    goal[..6].copy_from_slice(&[0.6, -1.2, 1.3, -1.7, -1.3, 0.8]);
    let target = robot.link_pose(&goal, tcp).unwrap();
    let mut limited_ticks = 0;
    let mut converged_at = None;
    for tick in 0..500 {
        let step = tracker.step(&robot, tcp, &target, &q, dt).unwrap();
        for i in 0..robot.dof() {
            let dq = (step.q[i] - q[i]).abs();
            assert!(
                dq <= limits[i].velocity * dt + 1e-12,
                "joint {i} moved {dq} in one tick"
            );
            assert!(limits[i].contains(step.q[i]));
        }
        assert_eq!(step.q[6..], q[6..], "fingers moved");
        limited_ticks += usize::from(step.limited);
        q = step.q;
        if step.position_error < 1e-4 && step.rotation_error < 1e-3 {
            converged_at = Some(tick);
            break;
        }
    }
    let tick = converged_at.expect("tracker did not reach the target in 5 s");
    assert!(
        limited_ticks > 0,
        "a 0.6 rad pan move at π rad/s must saturate"
    );
    println!("reached after {tick} ticks, {limited_ticks} of them velocity-limited");
    // Once there it stays (the step from the target is within tolerance and tiny).
    let step = tracker.step(&robot, tcp, &target, &q, dt).unwrap();
    assert!(step.position_error < 1e-4);
    let moved: f64 = step.q.iter().zip(&q).map(|(a, b)| (a - b).abs()).sum();
    assert!(moved < 1e-3);
}

#[test]
fn rate_limited_tracker_approaches_an_unreachable_target_without_error() {
    let robot = Robot::ur5();
    let tool = robot.link_id("tool0").unwrap();
    let tracker = RateLimitedIk::default();
    let target =
        Isometry3::from_parts(Translation3::new(2.0, 0.0, 0.5), UnitQuaternion::identity());
    let mut q = UR5_HOME.to_vec();
    let mut last = f64::INFINITY;
    for _ in 0..300 {
        let step = tracker.step(&robot, tool, &target, &q, 0.02).unwrap();
        q = step.q;
        last = step.position_error;
    }
    let shoulder = Vector3::new(0.0, 0.0, 0.089159);
    let reached = robot.link_pose(&q, tool).unwrap().translation.vector;
    // It stretches towards the target: the residual is what is left beyond the arm's reach.
    assert!(
        last > 1.0 && (reached - shoulder).norm() > 0.9,
        "{last} {reached:?}"
    );
}

#[test]
fn rate_limited_inputs_are_validated() {
    let robot = Robot::ur5();
    let tool = robot.link_id("tool0").unwrap();
    let target = robot.link_pose(&UR5_HOME, tool).unwrap();
    let tracker = RateLimitedIk::default();
    for dt in [0.0, -0.01, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            tracker.step(&robot, tool, &target, &UR5_HOME, dt),
            Err(IkError::InvalidTimeStep(_))
        ));
    }
    assert!(
        tracker
            .step(&robot, tool, &target, &[0.0; 4], 0.01)
            .is_err()
    );
    let settings = poco_robot::RateLimitedIkSettings {
        velocity_scale: 1.5,
        ..Default::default()
    };
    assert!(RateLimitedIk::new(settings).is_err());
}

#[test]
fn random_seeds_solve_random_targets() {
    // Not only from home: from random seeds too.
    let robot = Robot::ur5();
    let tool = robot.link_id("tool0").unwrap();
    let ik = QpIk::default();
    let mut rng = SplitMix64::new(77);
    let mut solved = 0;
    for (_, target) in round_trip_targets(&robot, tool, 200, 78) {
        let seed = random_configuration(&robot, &mut rng);
        if let Ok(s) = ik.solve(&robot, tool, &target, &seed) {
            assert_solution_reaches(&robot, tool, &s.q, &target);
            solved += 1;
        }
    }
    assert!(solved >= 198, "{solved} of 200");
}
