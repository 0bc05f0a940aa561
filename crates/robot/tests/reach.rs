//! The reach bound holds for every configuration and is close to the sampled reach.

mod common;

use common::{SplitMix64, random_configuration};
use poco_robot::Robot;
use poco_robot::nalgebra::Vector3;

#[test]
fn reach_bound_contains_every_sampled_configuration_and_is_tight_for_the_arm() {
    let robot = Robot::ur5_with_gripper();
    let mut rng = SplitMix64::new(99);
    let links = [
        "upper_arm_link",
        "wrist_1_link",
        "tool0",
        "tcp",
        "left_tactile_pad",
        "right_tactile_pad",
    ];
    let bounds: Vec<_> = links
        .iter()
        .map(|l| {
            robot
                .reach_bound(robot.link_id(l).unwrap())
                .unwrap()
                .unwrap()
        })
        .collect();
    let mut farthest = vec![0.0f64; links.len()];
    for _ in 0..20_000 {
        let q = random_configuration(&robot, &mut rng);
        let poses = robot.forward_kinematics(&q).unwrap();
        for (k, l) in links.iter().enumerate() {
            let p = poses[robot.link_id(l).unwrap().0].translation.vector;
            let d = (p - bounds[k].anchor.coords).norm();
            assert!(
                d <= bounds[k].radius + 1e-12,
                "{l}: {d} > bound {}",
                bounds[k].radius
            );
            farthest[k] = farthest[k].max(d);
        }
    }
    for (k, l) in links.iter().enumerate() {
        println!(
            "{l}: bound {:.5} m, farthest sampled {:.5} m",
            bounds[k].radius, farthest[k]
        );
    }
    // Revolute-only chains: the bound is (nearly) attained. The pads' chains add the finger's
    // full travel on top, so theirs is looser by design.
    for (k, l) in links.iter().enumerate().take(4) {
        let gap = bounds[k].radius - farthest[k];
        assert!(
            gap < 5e-3,
            "{l}: bound {} is {gap} m above the sampled reach",
            bounds[k].radius
        );
    }
}

#[test]
fn ur5_reach_anchor_is_the_shoulder() {
    let robot = Robot::ur5();
    let tool = robot.link_id("tool0").unwrap();
    let bound = robot.reach_bound(tool).unwrap().unwrap();
    // The pan and lift axes cross at the shoulder, (0, 0, d1) in base_link.
    assert!(
        (bound.anchor.coords - Vector3::new(0.0, 0.0, 0.089159)).norm() < 1e-6,
        "{bound:?}"
    );
    // Below 1 m, so targets 1 m from the shoulder are rejected before iterating.
    assert!(bound.radius < 1.0, "{bound:?}");
}

#[test]
fn links_without_movable_joints_have_no_reach_bound() {
    let robot = Robot::ur5();
    assert_eq!(
        robot.reach_bound(robot.link_id("base").unwrap()).unwrap(),
        None
    );
    assert_eq!(robot.reach_bound(robot.root()).unwrap(), None);
}

/// A serial URDF of `n` links: every 7th joint prismatic (travel 0.05 m), every 5th fixed, the
/// rest revolute about alternating axes, 0.1 m apart.
fn long_chain_urdf(n: usize) -> String {
    let mut s = String::from("<robot name=\"chain\">\n<link name=\"l0\"/>\n");
    for i in 1..n {
        s.push_str(&format!("<link name=\"l{i}\"/>\n"));
        let kind = if i % 7 == 0 {
            "prismatic"
        } else if i % 5 == 0 {
            "fixed"
        } else {
            "revolute"
        };
        let axis = ["1 0 0", "0 1 0", "0 0 1"][i % 3];
        s.push_str(&format!(
            "<joint name=\"j{i}\" type=\"{kind}\"><parent link=\"l{}\"/><child link=\"l{i}\"/>\
             <origin xyz=\"0.1 0.02 0\" rpy=\"0 0.3 0\"/><axis xyz=\"{axis}\"/>\
             <limit lower=\"-0.05\" upper=\"0.05\" effort=\"1\" velocity=\"1\"/></joint>\n",
            i - 1
        ));
    }
    s.push_str("</robot>\n");
    s
}

#[test]
fn deep_chains_get_a_valid_bound_from_their_parents() {
    // 150 links: the first 64 joints get the tight bound, the rest extend their parent's.
    let robot = Robot::from_urdf_str(&long_chain_urdf(150)).unwrap();
    let mut rng = SplitMix64::new(7);
    let ids: Vec<_> = [10, 64, 65, 100, 149]
        .iter()
        .map(|i| robot.link_id(&format!("l{i}")).unwrap())
        .collect();
    let bounds: Vec<_> = ids
        .iter()
        .map(|&l| robot.reach_bound(l).unwrap().unwrap())
        .collect();
    // Deeper links never get a smaller bound than their ancestors on a straight chain, and
    // every bound shares the first movable joint's anchor.
    for w in bounds.windows(2) {
        assert!(w[1].radius >= w[0].radius - 1e-9, "{bounds:?}");
        assert!((w[1].anchor - w[0].anchor).norm() < 1e-9, "{bounds:?}");
    }
    for _ in 0..2000 {
        let q = random_configuration(&robot, &mut rng);
        let poses = robot.forward_kinematics(&q).unwrap();
        for (&l, b) in ids.iter().zip(&bounds) {
            let d = (poses[l.0].translation.vector - b.anchor.coords).norm();
            assert!(d <= b.radius + 1e-9, "link {l:?}: {d} > bound {}", b.radius);
        }
    }
}
