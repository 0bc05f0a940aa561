//! URDF parsing: origins, axes, limits, inertias and collisions are read as written, and bad
//! files give errors (never panics) that name what is wrong.

use std::f64::consts::PI;

use poco_robot::nalgebra::{Matrix3, Rotation3, Vector3};
use poco_robot::{Geometry, JointKind, Robot, RobotError};

fn two_links(joint: &str) -> String {
    format!(r#"<robot name="t"><link name="a"/><link name="b"/>{joint}</robot>"#)
}

fn err(urdf: &str) -> RobotError {
    match Robot::from_urdf_str(urdf) {
        Ok(_) => panic!("expected an error for:\n{urdf}"),
        Err(e) => e,
    }
}

#[test]
fn omitted_axis_defaults_to_x_and_axes_are_normalised() {
    let r = Robot::from_urdf_str(&two_links(
        r#"<joint name="j" type="continuous"><parent link="a"/><child link="b"/></joint>"#,
    ))
    .unwrap();
    let JointKind::Continuous { axis } = &r.joints()[0].kind else {
        panic!("continuous")
    };
    assert_eq!(axis.into_inner(), Vector3::x());
    let r = Robot::from_urdf_str(&two_links(
        r#"<joint name="j" type="continuous"><parent link="a"/><child link="b"/><axis xyz="0 0 2"/></joint>"#,
    ))
    .unwrap();
    assert_eq!(
        r.joints()[0].kind.axis().unwrap().into_inner(),
        Vector3::z()
    );
}

#[test]
fn origin_rpy_is_fixed_axis_roll_pitch_yaw() {
    let r = Robot::from_urdf_str(&two_links(
        r#"<joint name="j" type="fixed"><parent link="a"/><child link="b"/>
           <origin xyz="0.1 -0.2 0.3" rpy="0.4 -0.5 0.6"/></joint>"#,
    ))
    .unwrap();
    let origin = r.joints()[0].origin;
    assert_eq!(origin.translation.vector, Vector3::new(0.1, -0.2, 0.3));
    // URDF: R = Rz(yaw) · Ry(pitch) · Rx(roll), built here from elementary rotations.
    let want = Rotation3::from_axis_angle(&Vector3::z_axis(), 0.6)
        * Rotation3::from_axis_angle(&Vector3::y_axis(), -0.5)
        * Rotation3::from_axis_angle(&Vector3::x_axis(), 0.4);
    let got = origin.rotation.to_rotation_matrix();
    assert!(
        (got.matrix() - want.matrix()).norm() < 1e-12,
        "{got:?} vs {want:?}"
    );
    // Omitted origin = identity.
    let r = Robot::from_urdf_str(&two_links(
        r#"<joint name="j" type="fixed"><parent link="a"/><child link="b"/></joint>"#,
    ))
    .unwrap();
    assert_eq!(
        r.joints()[0].origin,
        poco_robot::nalgebra::Isometry3::identity()
    );
}

#[test]
fn limits_are_read_and_missing_rates_mean_unlimited() {
    let r = Robot::from_urdf_str(&two_links(
        r#"<joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 1 0"/>
           <limit lower="-1.5" upper="2.5" effort="12" velocity="3.5"/></joint>"#,
    ))
    .unwrap();
    let l = r.joints()[0].limits;
    assert_eq!(
        (l.lower, l.upper, l.effort, l.velocity),
        (-1.5, 2.5, 12.0, 3.5)
    );
    let r = Robot::from_urdf_str(&two_links(
        r#"<joint name="j" type="prismatic"><parent link="a"/><child link="b"/>
           <limit lower="0" upper="0.04" velocity="0"/></joint>"#,
    ))
    .unwrap();
    let l = r.joints()[0].limits;
    assert_eq!((l.lower, l.upper), (0.0, 0.04));
    assert!(l.velocity.is_infinite() && l.effort.is_infinite());
    let r = Robot::from_urdf_str(&two_links(
        r#"<joint name="j" type="continuous"><parent link="a"/><child link="b"/></joint>"#,
    ))
    .unwrap();
    let l = r.joints()[0].limits;
    assert!(l.lower == f64::NEG_INFINITY && l.upper == f64::INFINITY);
}

#[test]
fn inertial_and_collision_primitives_are_read() {
    let urdf = r#"<robot name="t"><link name="a">
        <inertial><origin xyz="0 0 0.1" rpy="0 0 0"/><mass value="2.5"/>
          <inertia ixx="0.1" ixy="0.01" ixz="0.02" iyy="0.2" iyz="0.03" izz="0.3"/></inertial>
        <collision name="box"><origin xyz="0.1 0 0" rpy="0 0 0"/><geometry><box size="0.1 0.2 0.3"/></geometry></collision>
        <collision><geometry><cylinder radius="0.05" length="0.4"/></geometry></collision>
        <collision><geometry><sphere radius="0.07"/></geometry></collision>
        <collision><geometry><capsule radius="0.02" length="0.1"/></geometry></collision>
        <visual><geometry><mesh filename="ignored.dae"/></geometry></visual>
      </link></robot>"#;
    let r = Robot::from_urdf_str(urdf).unwrap();
    let link = &r.links()[0];
    let inertial = link.inertial.as_ref().unwrap();
    assert_eq!(inertial.mass, 2.5);
    assert_eq!(
        inertial.origin.translation.vector,
        Vector3::new(0.0, 0.0, 0.1)
    );
    assert_eq!(
        inertial.inertia,
        Matrix3::new(0.1, 0.01, 0.02, 0.01, 0.2, 0.03, 0.02, 0.03, 0.3)
    );
    let c = r.collisions(r.root()).unwrap();
    assert_eq!(c.len(), 4);
    assert_eq!(c[0].name.as_deref(), Some("box"));
    assert_eq!(c[0].origin.translation.vector, Vector3::new(0.1, 0.0, 0.0));
    assert_eq!(
        c[0].geometry,
        Geometry::Box {
            size: Vector3::new(0.1, 0.2, 0.3)
        }
    );
    assert_eq!(
        c[1].geometry,
        Geometry::Cylinder {
            radius: 0.05,
            length: 0.4
        }
    );
    assert_eq!(c[2].geometry, Geometry::Sphere { radius: 0.07 });
    assert_eq!(
        c[3].geometry,
        Geometry::Capsule {
            radius: 0.02,
            length: 0.1
        }
    );
}

#[test]
fn mesh_collision_is_reported_as_unsupported_naming_link_and_file() {
    let urdf = r#"<robot name="t"><link name="a"/><link name="hand">
        <collision><geometry><mesh filename="package://x/hand.stl"/></geometry></collision></link>
        <joint name="j" type="continuous"><parent link="a"/><child link="hand"/></joint></robot>"#;
    let r = Robot::from_urdf_str(urdf).unwrap();
    let hand = r.link_id("hand").unwrap();
    let e = r.collisions(hand).unwrap_err();
    let text = e.to_string();
    assert!(matches!(e, RobotError::UnsupportedGeometry { .. }));
    assert!(
        text.contains("hand") && text.contains("package://x/hand.stl"),
        "{text}"
    );
    // Kinematics still work.
    assert!(r.link_pose(&[0.3], hand).is_ok());
}

#[test]
fn missing_parent_link_is_an_error() {
    let e = err(&two_links(
        r#"<joint name="j" type="fixed"><parent link="nowhere"/><child link="b"/></joint>"#,
    ));
    assert!(
        matches!(&e, RobotError::MissingLink { role: "parent", link, .. } if link == "nowhere"),
        "{e}"
    );
    let e = err(&two_links(
        r#"<joint name="j" type="fixed"><parent link="a"/><child link="ghost"/></joint>"#,
    ));
    assert!(
        matches!(&e, RobotError::MissingLink { role: "child", .. }),
        "{e}"
    );
}

#[test]
fn cycles_are_errors() {
    // No root at all.
    let e = err(&two_links(
        r#"<joint name="ab" type="fixed"><parent link="a"/><child link="b"/></joint>
           <joint name="ba" type="fixed"><parent link="b"/><child link="a"/></joint>"#,
    ));
    assert!(matches!(e, RobotError::Cycle(_)), "{e}");
    // A root plus a detached loop.
    let e = err(
        r#"<robot name="t"><link name="root"/><link name="a"/><link name="b"/>
        <joint name="ab" type="fixed"><parent link="a"/><child link="b"/></joint>
        <joint name="ba" type="fixed"><parent link="b"/><child link="a"/></joint></robot>"#,
    );
    let RobotError::Cycle(path) = &e else {
        panic!("{e}")
    };
    assert!(
        path.contains(&"a".to_string()) && path.contains(&"b".to_string()),
        "{e}"
    );
    // A link that is its own parent.
    let e = err(r#"<robot name="t"><link name="root"/><link name="a"/>
        <joint name="aa" type="fixed"><parent link="a"/><child link="a"/></joint></robot>"#);
    assert!(matches!(e, RobotError::Cycle(_)), "{e}");
}

#[test]
fn tree_shape_errors_are_reported() {
    let e = err(
        r#"<robot name="t"><link name="a"/><link name="b"/><link name="c"/>
        <joint name="j1" type="fixed"><parent link="a"/><child link="c"/></joint>
        <joint name="j2" type="fixed"><parent link="b"/><child link="c"/></joint></robot>"#,
    );
    assert!(matches!(e, RobotError::TwoParents { .. }), "{e}");
    let e = err(r#"<robot name="t"><link name="a"/><link name="b"/></robot>"#);
    assert!(matches!(e, RobotError::MultipleRoots(_)), "{e}");
    let e = err(r#"<robot name="t"><link name="a"/><link name="a"/></robot>"#);
    assert!(matches!(e, RobotError::DuplicateLink(_)), "{e}");
    let e = err(
        r#"<robot name="t"><link name="a"/><link name="b"/><link name="c"/>
        <joint name="j" type="fixed"><parent link="a"/><child link="b"/></joint>
        <joint name="j" type="fixed"><parent link="a"/><child link="c"/></joint></robot>"#,
    );
    assert!(matches!(e, RobotError::DuplicateJoint(_)), "{e}");
    let e = err(r#"<robot name="t"></robot>"#);
    assert!(matches!(e, RobotError::NoLinks), "{e}");
}

#[test]
fn bad_numbers_are_errors_not_panics() {
    let joint = |attrs: &str| {
        two_links(&format!(
            r#"<joint name="j" type="revolute"><parent link="a"/><child link="b"/>{attrs}</joint>"#
        ))
    };
    let limit = r#"<limit lower="-1" upper="1" effort="1" velocity="1"/>"#;
    // Unparsable text: reported by the XML layer.
    for bad in [
        format!(r#"<origin xyz="0 abc 0"/>{limit}"#),
        format!(r#"<origin xyz="0 0"/>{limit}"#),
        r#"<limit lower="x" upper="1" effort="1" velocity="1"/>"#.to_string(),
        r#"<limit lower="-1" upper="1" effort="1"/>"#.to_string(),
    ] {
        let e = err(&joint(&bad));
        assert!(matches!(e, RobotError::Urdf { .. }), "{bad}: {e}");
    }
    // Parsable but not finite / out of range.
    for (bad, field) in [
        (format!(r#"<origin xyz="0 nan 0"/>{limit}"#), "origin xyz"),
        (format!(r#"<origin rpy="0 inf 0"/>{limit}"#), "origin rpy"),
        (format!(r#"<axis xyz="0 NaN 1"/>{limit}"#), "axis xyz"),
        (
            r#"<limit lower="-1" upper="1" effort="1" velocity="-2"/>"#.to_string(),
            "limit velocity",
        ),
        (
            r#"<limit lower="nan" upper="1" effort="1" velocity="1"/>"#.to_string(),
            "limit lower/upper",
        ),
    ] {
        let e = err(&joint(&bad));
        assert!(
            matches!(&e, RobotError::BadNumber { field: f, .. } if *f == field),
            "{bad}: {e}"
        );
        assert!(e.to_string().contains("joint 'j'"), "{e}");
    }
    let e = err(&joint(
        r#"<axis xyz="0 0 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/>"#,
    ));
    assert!(matches!(e, RobotError::ZeroAxis(_)), "{e}");
    let e = err(&joint(
        r#"<limit lower="1" upper="-1" effort="1" velocity="1"/>"#,
    ));
    assert!(matches!(e, RobotError::BadLimits { .. }), "{e}");
    // A revolute joint without <limit> reads as [0, 0].
    let e = err(&joint(""));
    assert!(matches!(e, RobotError::BadLimits { .. }), "{e}");
    let link = |body: &str| format!(r#"<robot name="t"><link name="a">{body}</link></robot>"#);
    for body in [
        r#"<inertial><mass value="-1"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>"#,
        r#"<inertial><mass value="1"/><inertia ixx="inf" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>"#,
        r#"<collision><geometry><box size="0.1 -0.2 0.3"/></geometry></collision>"#,
        r#"<collision><geometry><sphere radius="inf"/></geometry></collision>"#,
        r#"<collision><geometry><cylinder radius="0.1" length="0"/></geometry></collision>"#,
    ] {
        let e = err(&link(body));
        assert!(matches!(e, RobotError::BadNumber { .. }), "{body}: {e}");
    }
}

#[test]
fn malformed_documents_and_unsupported_joints_are_errors() {
    for text in [
        "",
        "not xml at all",
        "<robot name='t'><link name='a'>",
        "<html/>",
    ] {
        let e = err(text);
        assert!(
            matches!(e, RobotError::Urdf { .. } | RobotError::NoLinks),
            "{text:?}: {e}"
        );
    }
    let e = err(&two_links(
        r#"<joint name="free" type="floating"><parent link="a"/><child link="b"/></joint>"#,
    ));
    assert!(matches!(e, RobotError::UnsupportedJoint { .. }), "{e}");
    assert!(e.to_string().contains("floating"), "{e}");
}

#[test]
fn reading_a_missing_file_names_the_file() {
    let e = Robot::from_urdf_file("/nonexistent/robot.urdf").unwrap_err();
    assert!(matches!(e, RobotError::Io { .. }));
    assert!(e.to_string().contains("/nonexistent/robot.urdf"), "{e}");
}

#[test]
fn unknown_names_are_errors_listing_what_exists() {
    let r = Robot::ur5();
    let e = r.link_id("wrist_4_link").unwrap_err();
    assert!(
        e.to_string().contains("wrist_4_link") && e.to_string().contains("tool0"),
        "{e}"
    );
    assert!(r.joint_id("nope").is_err());
    assert!(matches!(
        r.link(poco_robot::LinkId(999)),
        Err(RobotError::BadLinkId(999))
    ));
    let e = r.forward_kinematics(&[0.0; 5]).unwrap_err();
    assert!(
        matches!(
            e,
            RobotError::ConfigurationLength {
                expected: 6,
                got: 5,
                ..
            }
        ),
        "{e}"
    );
    let e = r
        .forward_kinematics(&[0.0, f64::NAN, 0.0, 0.0, 0.0, 0.0])
        .unwrap_err();
    assert!(e.to_string().contains("shoulder_lift_joint"), "{e}");
}

#[test]
fn gripper_asset_carries_the_same_arm_as_the_ur5_asset() {
    let arm = Robot::ur5();
    let full = Robot::ur5_with_gripper();
    for joint in arm.joints() {
        let other = full.joint(full.joint_id(&joint.name).unwrap()).unwrap();
        assert_eq!(joint.kind, other.kind, "{}", joint.name);
        assert_eq!(joint.origin, other.origin, "{}", joint.name);
        assert_eq!(joint.limits, other.limits, "{}", joint.name);
    }
    for link in arm.links() {
        let other = full.link(full.link_id(&link.name).unwrap()).unwrap();
        assert_eq!(link.inertial, other.inertial, "{}", link.name);
        assert_eq!(link.collisions, other.collisions, "{}", link.name);
    }
}

#[test]
fn ur5_limits_and_masses_are_the_published_ones() {
    let r = Robot::ur5();
    for (i, l) in r.movable_joint_limits().iter().enumerate() {
        let range = if i == 2 { PI } else { 2.0 * PI };
        assert_eq!((l.lower, l.upper), (-range, range), "joint {i}");
        assert_eq!(l.velocity, PI);
        assert_eq!(l.effort, if i < 3 { 150.0 } else { 28.0 });
    }
    let masses: Vec<(String, f64)> = r
        .links()
        .iter()
        .filter_map(|l| Some((l.name.clone(), l.inertial.as_ref()?.mass)))
        .collect();
    let want = [
        ("base_link", 4.0),
        ("shoulder_link", 3.7),
        ("upper_arm_link", 8.393),
        ("forearm_link", 2.275),
        ("wrist_1_link", 1.219),
        ("wrist_2_link", 1.219),
        ("wrist_3_link", 0.1879),
    ];
    assert_eq!(masses.len(), want.len());
    for (name, mass) in want {
        assert!(masses.contains(&(name.to_string(), mass)), "{name}");
    }
}

#[test]
fn ur5_inertias_are_solid_cylinders_filling_the_main_collision() {
    let r = Robot::ur5();
    for link in r.links() {
        let Some(inertial) = &link.inertial else {
            continue;
        };
        let main = &link.collisions[0];
        let Geometry::Cylinder { radius, length } = main.geometry else {
            panic!("{}", link.name)
        };
        let m = inertial.mass;
        let side = m * (3.0 * radius * radius + length * length) / 12.0;
        let axial = m * radius * radius / 2.0;
        let want = Matrix3::from_diagonal(&Vector3::new(side, side, axial));
        assert!((inertial.inertia - want).norm() < 1e-15, "{}", link.name);
        assert_eq!(inertial.origin, main.origin, "{}", link.name);
    }
}

#[test]
fn gripper_pads_and_fingers_have_the_documented_collision_boxes() {
    use poco_robot::gripper::{GEL_HEIGHT, GEL_THICKNESS, GEL_WIDTH};
    let r = Robot::ur5_with_gripper();
    for pad in ["left_tactile_pad", "right_tactile_pad"] {
        let c = r.collisions(r.link_id(pad).unwrap()).unwrap();
        assert_eq!(c.len(), 1);
        assert_eq!(
            c[0].geometry,
            Geometry::Box {
                size: Vector3::new(GEL_WIDTH, GEL_HEIGHT, GEL_THICKNESS)
            }
        );
        // The gel body lies behind the surface: −thickness ≤ z ≤ 0.
        assert!(
            (c[0].origin.translation.vector - Vector3::new(0.0, 0.0, -GEL_THICKNESS / 2.0)).norm()
                < 1e-15
        );
    }
    for finger in ["left_finger_link", "right_finger_link", "gripper_base_link"] {
        let c = r.collisions(r.link_id(finger).unwrap()).unwrap();
        assert!(matches!(c[0].geometry, Geometry::Box { .. }), "{finger}");
    }
    let g = poco_robot::Gripper::find(&r).unwrap();
    for j in [g.left_finger, g.right_finger] {
        let joint = r.joint(j).unwrap();
        assert!(matches!(joint.kind, JointKind::Prismatic { .. }));
        assert_eq!(
            (joint.limits.lower, joint.limits.upper),
            (0.0, poco_robot::gripper::FINGER_STROKE)
        );
        assert!(r.is_ik_excluded(j).unwrap());
    }
}

#[test]
fn a_model_error_in_a_file_names_the_file() {
    // Found by tests/fuzz.rs: a joint naming an undefined link was reported without the file.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("broken.urdf");
    std::fs::write(
        &path,
        r#"<robot name="r"><link name="a"/><joint name="j" type="fixed"><parent link="a"/><child link="ghost"/></joint></robot>"#,
    )
    .unwrap();
    let e = Robot::from_urdf_file(&path).unwrap_err();
    let RobotError::InFile { source, .. } = &e else {
        panic!("{e:?}")
    };
    assert!(
        matches!(**source, RobotError::MissingLink { .. }),
        "{source:?}"
    );
    let text = e.to_string();
    assert!(
        text.contains("broken.urdf") && text.contains("ghost"),
        "{text}"
    );
}
