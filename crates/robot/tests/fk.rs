//! Forward kinematics against poses worked by hand from the UR5 (CB3) DH parameters.

mod common;

use std::f64::consts::{FRAC_PI_2, PI};

use common::{SplitMix64, random_configuration};
use poco_robot::Robot;
use poco_robot::nalgebra::{Isometry3, Matrix3, Matrix4, Vector3};

const D1: f64 = 0.089159;
const A2: f64 = -0.425;
const A3: f64 = -0.39225;
const D4: f64 = 0.10915;
const D5: f64 = 0.09465;
const D6: f64 = 0.0823;

/// Standard DH forward kinematics of the UR5 flange in the DH base frame, written independently
/// of the URDF: A_i = Rz(θ_i) Tz(d_i) Tx(a_i) Rx(α_i).
fn dh_flange(q: &[f64]) -> Matrix4<f64> {
    let d = [D1, 0.0, 0.0, D4, D5, D6];
    let a = [0.0, A2, A3, 0.0, 0.0, 0.0];
    let alpha = [FRAC_PI_2, 0.0, 0.0, FRAC_PI_2, -FRAC_PI_2, 0.0];
    let mut t = Matrix4::identity();
    for i in 0..6 {
        let (st, ct) = q[i].sin_cos();
        let (sa, ca) = alpha[i].sin_cos();
        #[rustfmt::skip]
        let ai = Matrix4::new(
            ct, -st * ca, st * sa, a[i] * ct,
            st, ct * ca, -ct * sa, a[i] * st,
            0.0, sa, ca, d[i],
            0.0, 0.0, 0.0, 1.0,
        );
        t *= ai;
    }
    t
}

fn position(robot: &Robot, q: &[f64], link: &str) -> Vector3<f64> {
    let id = robot.link_id(link).expect("link exists");
    robot.link_pose(q, id).expect("valid q").translation.vector
}

/// Checks values printed to five decimals: every component within half a unit of the last digit.
fn assert_rounds_to(got: Vector3<f64>, printed: Vector3<f64>, what: &str) {
    let worst = (got - printed).amax();
    assert!(
        worst <= 5e-6,
        "{what}: {got:?} does not round to {printed:?} (off by {worst:.2e})"
    );
}

fn assert_close(got: Vector3<f64>, want: Vector3<f64>, tol: f64, what: &str) {
    assert!(
        (got - want).norm() <= tol,
        "{what}: got {got:?}, want {want:?} (|diff| = {:.3e} > {tol:e})",
        (got - want).norm()
    );
}

#[test]
fn embedded_assets_load_with_expected_joints() {
    let arm = Robot::ur5();
    assert_eq!(arm.dof(), 6);
    assert_eq!(arm.movable_joint_names(), poco_robot::UR5_JOINTS.to_vec());
    let full = Robot::ur5_with_gripper();
    assert_eq!(full.dof(), 8);
    let names = full.movable_joint_names();
    assert_eq!(names[..6], poco_robot::UR5_JOINTS);
    assert_eq!(names[6..], ["left_finger_joint", "right_finger_joint"]);
    for link in [
        "base_link",
        "base",
        "tool0",
        "ee_link",
        "tcp",
        "left_tactile_pad",
        "right_tactile_pad",
    ] {
        full.link_id(link).expect(link);
    }
}

#[test]
fn zero_pose_flange_is_the_hand_worked_dh_pose() {
    let robot = Robot::ur5();
    let q = [0.0; 6];
    // Hand-worked: x = -(a2 + a3), y = d4 + d6, z = d1 - d5 in base_link (DH base turned by π).
    let want = Vector3::new(-(A2 + A3), D4 + D6, D1 - D5);
    assert_close(position(&robot, &q, "tool0"), want, 1e-9, "tool0 at zero");
    assert_close(
        want,
        Vector3::new(0.81725, 0.19145, -0.005491),
        1e-12,
        "docs/design.md §9 value",
    );
    // Orientation: the flange (tool0 z) faces +y; tool0 x is -x, tool0 y is +z.
    let tool = robot.link_id("tool0").unwrap();
    let r = robot
        .link_pose(&q, tool)
        .unwrap()
        .rotation
        .to_rotation_matrix();
    let want_r = Matrix3::new(-1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0);
    assert!((r.matrix() - want_r).norm() < 1e-12, "tool0 rotation {r:?}");
}

#[test]
fn upright_pose_flange_is_the_hand_worked_dh_pose() {
    // q = (0, -π/2, 0, 0, π/2, 0): the arm points straight up, the flange faces up.
    let robot = Robot::ur5();
    let q = [0.0, -FRAC_PI_2, 0.0, 0.0, FRAC_PI_2, 0.0];
    let want = Vector3::new(D5, D4, D1 - A2 - A3 + D6); // (0.09465, 0.10915, 0.988709)
    assert_close(position(&robot, &q, "tool0"), want, 1e-9, "tool0 upright");
    // docs/design.md §9 lists this pose to five decimals: (0.09465, 0.10915, 0.98871).
    assert_rounds_to(
        want,
        Vector3::new(0.09465, 0.10915, 0.98871),
        "docs/design.md §9 value",
    );
}

#[test]
fn ur_kinematics_self_test_pose_matches_research_value() {
    // ur_kin.cpp's self-test pose q = (0, 0, 1, 0, 1, 0); docs/design.md §9 lists the flange at
    // (0.59471, 0.15362, -0.35032) in base_link, to five decimals.
    let robot = Robot::ur5();
    let q = [0.0, 0.0, 1.0, 0.0, 1.0, 0.0];
    let got = position(&robot, &q, "tool0");
    assert_rounds_to(
        got,
        Vector3::new(0.59471, 0.15362, -0.35032),
        "tool0 ur_kin pose",
    );
    // And the independent DH chain gives it to 1e-9 (DH base = base_link turned by π).
    let dh = dh_flange(&q);
    let dh_p = Vector3::new(-dh[(0, 3)], -dh[(1, 3)], dh[(2, 3)]);
    assert_close(got, dh_p, 1e-9, "tool0 vs DH");
}

#[test]
fn urdf_chain_matches_independent_dh_chain_at_random_configurations() {
    let robot = Robot::ur5();
    let tool = robot.link_id("tool0").unwrap();
    let base = robot.link_id("base").unwrap();
    let mut rng = SplitMix64::new(11);
    let mut first_offset: Option<Matrix3<f64>> = None;
    for _ in 0..200 {
        let q = random_configuration(&robot, &mut rng);
        // tool0 in the DH base frame (the `base` link).
        let pose: Isometry3<f64> =
            robot.link_pose(&q, base).unwrap().inverse() * robot.link_pose(&q, tool).unwrap();
        let dh = dh_flange(&q);
        let dh_p = Vector3::new(dh[(0, 3)], dh[(1, 3)], dh[(2, 3)]);
        assert_close(
            pose.translation.vector,
            dh_p,
            1e-9,
            "tool0 in base vs DH flange",
        );
        // The frames differ by one constant rotation (the URDF's tool0 axes vs DH frame 6).
        let r_dh: Matrix3<f64> = dh.fixed_view::<3, 3>(0, 0).into();
        let offset = r_dh.transpose() * pose.rotation.to_rotation_matrix().matrix();
        match &first_offset {
            None => first_offset = Some(offset),
            Some(o) => assert!((o - offset).norm() < 1e-9, "rotation offset varies"),
        }
    }
    // tool0 z (approach) is DH frame 6's z.
    let o = first_offset.unwrap();
    assert!((o.column(2) - Vector3::z()).norm() < 1e-9, "offset {o:?}");
}

#[test]
fn all_link_poses_agree_with_single_link_queries() {
    let robot = Robot::ur5_with_gripper();
    let mut rng = SplitMix64::new(3);
    for _ in 0..20 {
        let q = random_configuration(&robot, &mut rng);
        let all = robot.forward_kinematics(&q).unwrap();
        for (i, pose) in all.iter().enumerate() {
            let single = robot.link_pose(&q, poco_robot::LinkId(i)).unwrap();
            assert!((pose.to_homogeneous() - single.to_homogeneous()).norm() < 1e-12);
        }
    }
}

#[test]
fn gripper_frames_follow_the_documented_convention() {
    let robot = Robot::ur5_with_gripper();
    let g = poco_robot::Gripper::find(&robot).unwrap();
    let mut q = robot.zero_configuration();
    q[..6].copy_from_slice(&[0.3, -1.1, 1.2, -0.4, 0.7, -0.2]);
    g.set_opening(&mut q, 0.05).unwrap();
    assert_eq!(g.opening(&q), Some(0.05));
    let tool = robot
        .link_pose(&q, robot.link_id("tool0").unwrap())
        .unwrap();
    let tcp = robot.link_pose(&q, g.tcp).unwrap();
    let left = robot.link_pose(&q, g.left_pad).unwrap();
    let right = robot.link_pose(&q, g.right_pad).unwrap();
    let in_tool = |p: &Isometry3<f64>| tool.inverse() * p;
    // tcp: 130 mm along tool0 z, same axes.
    assert_close(
        in_tool(&tcp).translation.vector,
        Vector3::new(0.0, 0.0, 0.13),
        1e-12,
        "tcp",
    );
    assert!(in_tool(&tcp).rotation.angle() < 1e-12);
    // Pads: gel centres 25 mm either side of the tcp along tool0 y.
    let (l, r) = (in_tool(&left), in_tool(&right));
    assert_close(
        l.translation.vector,
        Vector3::new(0.0, 0.025, 0.13),
        1e-12,
        "left pad",
    );
    assert_close(
        r.translation.vector,
        Vector3::new(0.0, -0.025, 0.13),
        1e-12,
        "right pad",
    );
    let axis = |p: &Isometry3<f64>, v: Vector3<f64>| p.rotation * v;
    // z: outward gel normal, towards the other finger.
    assert_close(axis(&l, Vector3::z()), -Vector3::y(), 1e-12, "left normal");
    assert_close(axis(&r, Vector3::z()), Vector3::y(), 1e-12, "right normal");
    // y = image v: along the finger towards the tip (tool0 +z).
    assert_close(axis(&l, Vector3::y()), Vector3::z(), 1e-12, "left v");
    assert_close(axis(&r, Vector3::y()), Vector3::z(), 1e-12, "right v");
    // x = image u: tool0 +x on the left pad, −x on the right pad.
    assert_close(axis(&l, Vector3::x()), Vector3::x(), 1e-12, "left u");
    assert_close(axis(&r, Vector3::x()), -Vector3::x(), 1e-12, "right u");
    // Closed gripper: the gels meet on the centre plane.
    g.set_opening(&mut q, 0.0).unwrap();
    let gap = robot.link_pose(&q, g.left_pad).unwrap().translation.vector
        - robot.link_pose(&q, g.right_pad).unwrap().translation.vector;
    assert!(gap.norm() < 1e-12);
    assert!(g.set_opening(&mut q, 0.09).is_err());
    let _ = PI;
}

#[test]
fn home_pose_points_the_flange_down_in_front_of_the_robot() {
    let robot = Robot::ur5();
    let tool = robot.link_id("tool0").unwrap();
    let pose = robot.link_pose(&poco_robot::UR5_HOME, tool).unwrap();
    // Upper arm up (d1 − a2), forearm forward (−a3), wrist 2 offset forward (d5), flange down (d6).
    let want = Vector3::new(-A3 + D5, D4, D1 - A2 - D6); // (0.4869, 0.10915, 0.431859)
    assert_close(pose.translation.vector, want, 1e-9, "tool0 at home");
    assert_close(
        pose.rotation * Vector3::z(),
        -Vector3::z(),
        1e-12,
        "flange normal",
    );
}
