//! The geometric Jacobian against central finite differences of forward kinematics.

mod common;

use common::{SplitMix64, random_configuration};
use poco_robot::Robot;
use poco_robot::nalgebra::{Matrix6xX, Vector3};

/// Central differences of FK: linear rows from the position, angular rows from the rotation
/// vector of R(q + h e_i) R(q − h e_i)ᵀ, both divided by 2h.
fn finite_difference_jacobian(
    robot: &Robot,
    q: &[f64],
    link: poco_robot::LinkId,
) -> Matrix6xX<f64> {
    let h = 1e-6;
    let mut jac = Matrix6xX::zeros(robot.dof());
    for i in 0..robot.dof() {
        let mut plus = q.to_vec();
        let mut minus = q.to_vec();
        plus[i] += h;
        minus[i] -= h;
        let a = robot.link_pose(&plus, link).unwrap();
        let b = robot.link_pose(&minus, link).unwrap();
        let dp: Vector3<f64> = (a.translation.vector - b.translation.vector) / (2.0 * h);
        let dr: Vector3<f64> = (a.rotation * b.rotation.inverse()).scaled_axis() / (2.0 * h);
        jac.fixed_view_mut::<3, 1>(0, i).copy_from(&dp);
        jac.fixed_view_mut::<3, 1>(3, i).copy_from(&dr);
    }
    jac
}

fn check_robot(robot: &Robot, links: &[&str], seed: u64) {
    let mut rng = SplitMix64::new(seed);
    for _ in 0..25 {
        let q = random_configuration(robot, &mut rng);
        for name in links {
            let link = robot.link_id(name).unwrap();
            let analytic = robot.jacobian(&q, link).unwrap();
            let numeric = finite_difference_jacobian(robot, &q, link);
            let worst = (&analytic - &numeric).amax();
            assert!(
                worst < 1e-7,
                "{name} at {q:?}: analytic and finite-difference Jacobians differ by {worst:.2e}\n{analytic}\n{numeric}"
            );
        }
    }
}

#[test]
fn ur5_jacobian_matches_finite_differences_at_random_configurations() {
    let robot = Robot::ur5_with_gripper();
    check_robot(
        &robot,
        &[
            "wrist_2_link",
            "tool0",
            "tcp",
            "left_tactile_pad",
            "right_tactile_pad",
        ],
        21,
    );
}

#[test]
fn jacobian_matches_finite_differences_for_skew_axes_prismatic_and_continuous_joints() {
    let urdf = r#"<robot name="mixed">
      <link name="a"/><link name="b"/><link name="c"/><link name="d"/><link name="e"/>
      <joint name="j1" type="continuous"><parent link="a"/><child link="b"/>
        <origin xyz="0.1 -0.2 0.3" rpy="0.4 -0.5 0.6"/><axis xyz="0.3 0.5 -0.8"/></joint>
      <joint name="j2" type="prismatic"><parent link="b"/><child link="c"/>
        <origin xyz="0.2 0 0.1" rpy="1.0 0.2 -0.3"/><axis xyz="1 1 0"/>
        <limit lower="-0.5" upper="0.5" effort="10" velocity="1"/></joint>
      <joint name="j3" type="revolute"><parent link="c"/><child link="d"/>
        <origin xyz="0 0.3 0" rpy="0 0 0"/><axis xyz="0 0 -1"/>
        <limit lower="-3" upper="3" effort="10" velocity="1"/></joint>
      <joint name="fixed" type="fixed"><parent link="d"/><child link="e"/>
        <origin xyz="0.05 0.1 -0.2" rpy="0.3 0.2 0.1"/></joint>
    </robot>"#;
    let robot = Robot::from_urdf_str(urdf).unwrap();
    check_robot(&robot, &["b", "c", "d", "e"], 5);
}

#[test]
fn jacobian_columns_of_joints_off_the_chain_are_zero() {
    let robot = Robot::ur5_with_gripper();
    let q = robot.zero_configuration();
    let tcp = robot.jacobian(&q, robot.link_id("tcp").unwrap()).unwrap();
    assert_eq!(tcp.column(6).amax(), 0.0);
    assert_eq!(tcp.column(7).amax(), 0.0);
    let left = robot
        .jacobian(&q, robot.link_id("left_tactile_pad").unwrap())
        .unwrap();
    assert!(
        left.column(6).amax() > 0.5,
        "the left finger moves the left pad"
    );
    assert_eq!(left.column(7).amax(), 0.0, "the right finger does not");
}
