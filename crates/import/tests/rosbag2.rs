//! `poco import rosbag2` against bags written by the Python `rosbags` package
//! (bench/interop/write_rosbag2.py): a poco episode exported as a bag, imported, compared field
//! by field; alignment, the sync report, episode splitting, and refusals.
//!
//! Python comes from `poco_data::testing::interop_python` (docs/data.md, "Interop tests"): a
//! missing interpreter or package fails the test; only `POCO_SKIP_INTEROP=1` skips it.

use std::path::{Path, PathBuf};
use std::process::Command;

use nalgebra::{UnitQuaternion, Vector3};
use poco_data::testing::{SyntheticSpec, interop_python, synthetic_episode_with};
use poco_data::{CameraResolution, Episode, EpisodeReader, Wrench};
use poco_import::rosbag2::{RosbagImportOptions, RosbagMapping, SyncReport, import_rosbag2};
use serde_json::json;

fn python() -> Option<PathBuf> {
    interop_python(&["rosbags.rosbag2", "rosbags.typesys", "numpy"])
        .unwrap_or_else(|e| panic!("{e}"))
}

/// A poco episode with physically valid rotations and 8-bit tactile values (what a bag can
/// carry exactly): synthetic point clouds, images and markers, poses from known quaternions, a
/// wrist wrench of a few newtons.
fn episode(seed: u64, steps: usize) -> (Episode, Vec<[[f64; 4]; 2]>) {
    let spec = SyntheticSpec {
        num_points: 12,
        point_colors: false,
        cameras: Some(CameraResolution {
            width: 5,
            height: 4,
        }),
        wrench: true,
        ..SyntheticSpec::default()
    };
    let mut e = synthetic_episode_with(&spec, seed, steps);
    let mut quats = Vec::new();
    for (i, step) in e.steps.iter_mut().enumerate() {
        let o = &mut step.observation;
        o.rgb_wrist = None;
        for r in [&mut o.tactile.left, &mut o.tactile.right] {
            for v in &mut r.image.data {
                *v = (*v * 255.0).round() / 255.0;
            }
        }
        let qs = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.1 * i as f64 + seed as f64);
        let qa = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.2 * i as f64 - 0.3);
        o.state.ee_rotation_6d = poco_types::rotation::quat_to_6d(&qs).map(|v| v as f32);
        step.action.ee_rotation_6d = poco_types::rotation::quat_to_6d(&qa).map(|v| v as f32);
        o.state.ee_position = [0.1 * i as f32, -0.2, 0.3 + seed as f32];
        step.action.ee_position = [0.1 * i as f32 + 0.01, -0.19, 0.31];
        o.state.gripper_opening = 0.04 - 0.001 * i as f32;
        step.action.gripper = (i % 2) as f32 * 0.75;
        let t = i as f32;
        o.wrench = Some(Wrench {
            force: [0.5 * t - 1.0, 2.0 + seed as f32, -9.81 + 0.01 * t],
            torque: [0.01 * t, -0.02, 0.003 * seed as f32 - 0.1],
        });
        let xyzw = |q: &UnitQuaternion<f64>| [q.i, q.j, q.k, q.w];
        quats.push([xyzw(&qs), xyzw(&qa)]);
    }
    e.meta.sensors.rgb_wrist = None;
    (e, quats)
}

fn episode_json(e: &Episode, quats: &[[[f64; 4]; 2]]) -> serde_json::Value {
    let interleave = |img: &poco_types::TactileImage| -> Vec<u8> {
        let plane = img.width * img.height;
        (0..plane)
            .flat_map(|i| (0..3).map(move |c| (img.data[c * plane + i] * 255.0).round() as u8))
            .collect()
    };
    let steps: Vec<_> = e
        .steps
        .iter()
        .zip(quats)
        .map(|(s, q)| {
            let o = &s.observation;
            let rgb = o.rgb_front.as_ref().unwrap();
            let tactile: Vec<_> = [&o.tactile.left, &o.tactile.right]
                .iter()
                .map(|r| json!({"width": r.image.width, "height": r.image.height, "data": interleave(&r.image)}))
                .collect();
            let markers: Vec<_> = [&o.tactile.left.markers, &o.tactile.right.markers]
                .iter()
                .map(|m| {
                    let values: Vec<f32> = m.reference.iter().zip(&m.current).flat_map(|(r, c)| [r[0], r[1], c[0], c[1]]).collect();
                    json!({"rows": m.rows, "cols": m.cols, "values": values})
                })
                .collect();
            let wrench = o.wrench.as_ref().unwrap();
            json!({
                "wrench": {"force": wrench.force, "torque": wrench.torque},
                "state_pos": o.state.ee_position, "state_quat": q[0],
                "state_gripper": o.state.gripper_opening,
                "action_pos": s.action.ee_position, "action_quat": q[1],
                "action_gripper": s.action.gripper,
                "points": o.point_cloud.points,
                "rgb": {"width": rgb.width, "height": rgb.height, "data": rgb.data},
                "tactile": tactile,
                "markers": markers,
            })
        })
        .collect();
    json!({"dt": 1.0 / e.meta.control_rate_hz, "steps": steps})
}

fn write_bag(
    python: &Path,
    dir: &Path,
    name: &str,
    episodes: &[serde_json::Value],
    args: &[&str],
) -> PathBuf {
    let script =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../bench/interop/write_rosbag2.py");
    let json_path = dir.join(format!("{name}.json"));
    std::fs::write(
        &json_path,
        serde_json::to_vec(&json!({"episodes": episodes})).unwrap(),
    )
    .unwrap();
    let bag = dir.join(name);
    let out = Command::new(python)
        .arg(&script)
        .arg(&json_path)
        .arg(&bag)
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    bag
}

const MAPPING: &str = r#"
[episode]
task = "bag-round-trip"
expert = "teleop"
control_rate_hz = 10.0

[split]
mode = "gap"
gap_s = 1.0

[align]
mode = "nearest"
tolerance_s = 0.02

[state]
pose = "/robot/ee_pose"
gripper = { topic = "/joint_states", joint = "finger_joint" }

[action]
pose = "/robot/ee_target"
gripper = { topic = "/gripper/command", index = 0 }

[point_cloud]
topic = "/camera/points"
points = 12

[rgb_front]
topic = "/camera/image"

[wrench]
topic = "/ft_sensor"

[tactile]
gel_width_mm = 18.0
gel_height_mm = 14.0
left_image = "/tactile/left/image"
left_markers = "/tactile/left/markers"
right_image = "/tactile/right/image"
right_markers = "/tactile/right/markers"
"#;

fn import(bag: &Path, out: &Path, mapping: &str) -> poco_import::Result<SyncReport> {
    import_rosbag2(&RosbagImportOptions {
        bags: vec![bag.to_path_buf()],
        mapping: RosbagMapping::from_toml(mapping, "mapping.toml").unwrap(),
        out: out.to_path_buf(),
        overwrite: false,
    })
}

fn close6(a: [f32; 6], b: [f32; 6]) -> bool {
    a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-6)
}

#[test]
fn a_poco_episode_exported_as_a_bag_comes_back_field_by_field() {
    let Some(python) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let originals: Vec<_> = (0..2).map(|s| episode(s, 6 + s as usize)).collect();
    let json: Vec<_> = originals.iter().map(|(e, q)| episode_json(e, q)).collect();
    let bag = write_bag(&python, dir.path(), "round_trip", &json, &[]);
    let out = dir.path().join("imported.mcap");
    let report = import(&bag, &out, MAPPING).unwrap();
    println!("{report}");
    assert_eq!(report.episodes.len(), 2);
    assert_eq!(
        report
            .episodes
            .iter()
            .map(|e| (e.ticks, e.dropped_ticks, e.steps))
            .collect::<Vec<_>>(),
        [(6, 0, 6), (7, 0, 7)]
    );
    let cloud = report
        .topics
        .iter()
        .find(|t| t.topic == "/camera/points")
        .unwrap();
    assert_eq!(cloud.messages, 13);
    assert!((cloud.rate_hz - 10.0).abs() < 1e-6, "{}", cloud.rate_hz);
    assert_eq!((cloud.gaps, cloud.out_of_tolerance_ticks), (0, 0));
    let wrench = report
        .topics
        .iter()
        .find(|t| t.topic == "/ft_sensor")
        .expect("the sync report lists the wrench topic");
    assert_eq!(wrench.msg_type, "geometry_msgs/msg/WrenchStamped");
    assert_eq!(wrench.messages, 13);
    assert!((wrench.rate_hz - 10.0).abs() < 1e-6, "{}", wrench.rate_hz);
    assert_eq!((wrench.gaps, wrench.out_of_tolerance_ticks), (0, 0));
    assert!(report.to_string().contains("/ft_sensor"), "{report}");

    let imported: Vec<_> = EpisodeReader::open(&out)
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    assert_eq!(imported.len(), 2);
    for ((orig, _), got) in originals.iter().zip(&imported) {
        assert_eq!(got.meta.task, "bag-round-trip");
        assert_eq!(got.meta.sensors.num_points, 12);
        assert_eq!(got.meta.sensors.tactile, orig.meta.sensors.tactile);
        assert_eq!(got.meta.sensors.rgb_front, orig.meta.sensors.rgb_front);
        assert!(got.meta.sensors.wrench, "[wrench] is mapped");
        assert!(
            !got.meta.extra.contains_key("tactile"),
            "real touch, not a placeholder"
        );
        assert_eq!(got.steps.len(), orig.steps.len());
        for (i, (a, b)) in orig.steps.iter().zip(&got.steps).enumerate() {
            let (oa, ob) = (&a.observation, &b.observation);
            assert!(
                (ob.time_s - i as f64 * 0.1).abs() < 1e-9,
                "step {i} time {}",
                ob.time_s
            );
            assert_eq!(ob.state.ee_position, oa.state.ee_position, "step {i}");
            assert!(
                close6(ob.state.ee_rotation_6d, oa.state.ee_rotation_6d),
                "step {i}"
            );
            assert_eq!(ob.state.gripper_opening, oa.state.gripper_opening);
            assert_eq!(b.action.ee_position, a.action.ee_position);
            assert!(close6(b.action.ee_rotation_6d, a.action.ee_rotation_6d));
            assert_eq!(b.action.gripper, a.action.gripper);
            assert_eq!(
                ob.point_cloud, oa.point_cloud,
                "step {i}: points in order, bit-exact"
            );
            assert_eq!(ob.rgb_front, oa.rgb_front, "step {i}: bgr8 back to rgb");
            assert_eq!(ob.tactile, oa.tactile, "step {i}: gel images and markers");
            assert!(ob.wrench.is_some(), "step {i}");
            assert_eq!(
                ob.wrench, oa.wrench,
                "step {i}: force and torque, bit-exact"
            );
        }
    }
    // The camera as sensor_msgs/msg/CompressedImage (png): the same pixels.
    let png_bag = write_bag(&python, dir.path(), "png", &json, &["--png-camera"]);
    let png_out = dir.path().join("png.mcap");
    import(&png_bag, &png_out, MAPPING).unwrap();
    let from_png: Vec<_> = EpisodeReader::open(&png_out)
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    for (a, b) in imported
        .iter()
        .flat_map(|e| &e.steps)
        .zip(from_png.iter().flat_map(|e| &e.steps))
    {
        assert_eq!(a.observation.rgb_front, b.observation.rgb_front);
    }
    // Markers as PointCloud2: with x0, y0 the same fields; with x, y only, the reference is the
    // episode's first step's current positions.
    for (variant, with_reference) in [("full", true), ("current", false)] {
        let bag = write_bag(
            &python,
            dir.path(),
            variant,
            &json,
            &["--cloud-markers", variant],
        );
        let out = dir.path().join(format!("{variant}.mcap"));
        import(&bag, &out, MAPPING).unwrap();
        let got: Vec<_> = EpisodeReader::open(&out)
            .unwrap()
            .collect::<Result<_, _>>()
            .unwrap();
        for (a, b) in imported.iter().zip(&got) {
            let first = &a.steps[0].observation.tactile;
            for (sa, sb) in a.steps.iter().zip(&b.steps) {
                let (ta, tb) = (&sa.observation.tactile, &sb.observation.tactile);
                for (ra, rb, f) in [
                    (&ta.left, &tb.left, &first.left),
                    (&ta.right, &tb.right, &first.right),
                ] {
                    assert_eq!(rb.markers.current, ra.markers.current, "{variant}");
                    let want = if with_reference {
                        &ra.markers.reference
                    } else {
                        &f.markers.current
                    };
                    assert_eq!(&rb.markers.reference, want, "{variant}");
                }
            }
        }
    }
    // Deterministic.
    let again = dir.path().join("again.mcap");
    import(&bag, &again, MAPPING).unwrap();
    assert_eq!(std::fs::read(&out).unwrap(), std::fs::read(&again).unwrap());
}

#[test]
fn dropped_messages_and_latest_before_alignment_show_in_the_sync_report() {
    let Some(python) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let (e, q) = episode(3, 10);
    let bag = write_bag(
        &python,
        dir.path(),
        "drops",
        &[episode_json(&e, &q)],
        &["--drop-clouds", "0:3,0:7"],
    );
    let out = dir.path().join("drops.mcap");
    let report = import(&bag, &out, MAPPING).unwrap();
    println!("{report}");
    let cloud = report
        .topics
        .iter()
        .find(|t| t.topic == "/camera/points")
        .unwrap();
    assert_eq!(cloud.messages, 8);
    assert_eq!(cloud.out_of_tolerance_ticks, 2);
    assert_eq!(
        cloud.gaps, 2,
        "two intervals of 0.2 s, longer than 1.5 × the median 0.1 s"
    );
    assert!((cloud.max_gap_s - 0.2).abs() < 1e-9);
    assert_eq!(
        (
            report.episodes[0].ticks,
            report.episodes[0].dropped_ticks,
            report.episodes[0].steps
        ),
        (10, 2, 8)
    );
    let imported: Vec<_> = EpisodeReader::open(&out)
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    let times: Vec<f64> = imported[0]
        .steps
        .iter()
        .map(|s| (s.observation.time_s * 10.0).round())
        .collect();
    assert_eq!(times, [0.0, 1.0, 2.0, 4.0, 5.0, 6.0, 8.0, 9.0]);

    // latest_before: the clouds are stamped 3 ms after their tick, so each tick takes the
    // previous one (100 − 3 ms earlier: out of a 20 ms tolerance) ...
    let latest = MAPPING.replace("mode = \"nearest\"", "mode = \"latest_before\"");
    let err = import(&bag, &dir.path().join("l.mcap"), &latest)
        .unwrap_err()
        .to_string();
    assert!(err.contains("all 9 ticks dropped"), "{err}");
    // ... with 0.15 s the ticks after the two dropped clouds (0.197 s after the cloud before)
    // are still dropped, and with 0.25 s every tick is served.
    let report = import(
        &bag,
        &dir.path().join("l2.mcap"),
        &latest.replace("tolerance_s = 0.02", "tolerance_s = 0.15"),
    )
    .unwrap();
    assert_eq!(
        (report.episodes[0].ticks, report.episodes[0].dropped_ticks),
        (9, 2)
    );
    let report = import(
        &bag,
        &dir.path().join("l3.mcap"),
        &latest.replace("tolerance_s = 0.02", "tolerance_s = 0.25"),
    )
    .unwrap();
    assert_eq!(
        (report.episodes[0].ticks, report.episodes[0].dropped_ticks),
        (9, 0)
    );
    // Without [tactile], placeholder frames (and the episodes say so).
    let untouched = &MAPPING[..MAPPING.find("[tactile]").unwrap()];
    import(&bag, &dir.path().join("p.mcap"), untouched).unwrap();
    let imported: Vec<_> = EpisodeReader::open(dir.path().join("p.mcap"))
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    assert_eq!(imported[0].meta.extra["tactile"], "placeholder");
}

#[test]
fn missing_topics_wrong_types_and_bad_mappings_are_refused_by_name() {
    let Some(python) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let eps: Vec<_> = (0..2)
        .map(|s| {
            let (e, q) = episode(s, 5);
            episode_json(&e, &q)
        })
        .collect();
    let bag = write_bag(
        &python,
        dir.path(),
        "omit",
        &eps,
        &["--omit", "/gripper/command@1"],
    );
    let out = dir.path().join("omit.mcap");
    let err = import(&bag, &out, MAPPING).unwrap_err().to_string();
    assert!(
        err.contains("/gripper/command: episode 1 of this bag has no message on this topic"),
        "{err}"
    );
    assert!(!out.exists());

    let bag = write_bag(&python, dir.path(), "ok", &eps[..1], &[]);
    let wrong = MAPPING.replace("pose = \"/robot/ee_target\"", "pose = \"/joint_states\"");
    let err = RosbagMapping::from_toml(&wrong, "m.toml")
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("m.toml: topic /joint_states is mapped both as"),
        "{err}"
    );
    // A topic of another type than the mapping reads it as.
    let untouched = &MAPPING[..MAPPING.find("[tactile]").unwrap()];
    let wrong = untouched.replace(
        "topic = \"/camera/image\"",
        "topic = \"/tactile/left/markers\"",
    );
    let err = import(&bag, &dir.path().join("w.mcap"), &wrong)
        .unwrap_err()
        .to_string();
    assert!(err.contains("/tactile/left/markers: carries std_msgs/msg/Float32MultiArray but the mapping reads it as sensor_msgs/msg/Image"), "{err}");
    let missing = MAPPING.replace("/camera/points", "/camera/depth_points");
    let err = import(&bag, &dir.path().join("m.mcap"), &missing)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("/camera/depth_points: episode 0 of this bag has no message"),
        "{err}"
    );
    let wrong_joint = MAPPING.replace("joint = \"finger_joint\"", "joint = \"thumb\"");
    let err = import(&bag, &dir.path().join("j.mcap"), &wrong_joint)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains(
            "/joint_states: message 0: no joint `thumb` (joints: wrist_joint, finger_joint)"
        ),
        "{err}"
    );
    assert!(!dir.path().join("j.mcap").exists());

    let err = RosbagMapping::from_toml(&MAPPING.replace("tolerance_s", "tolerence_s"), "m.toml")
        .unwrap_err()
        .to_string();
    assert!(err.contains("unknown field `tolerence_s`"), "{err}");
    let err = import(
        &dir.path().join("nope"),
        &dir.path().join("n.mcap"),
        MAPPING,
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("does not exist"), "{err}");
}

#[test]
fn episodes_split_by_bag_by_gap_and_by_a_marker_topic() {
    let Some(python) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let eps: Vec<_> = (0..3)
        .map(|s| {
            let (e, q) = episode(s, 4 + s as usize);
            episode_json(&e, &q)
        })
        .collect();
    let lengths = |out: &Path| -> Vec<usize> {
        EpisodeReader::open(out)
            .unwrap()
            .map(|e| e.unwrap().steps.len())
            .collect()
    };
    // One bag per episode: a bag directory and a bag's .mcap file.
    let a = write_bag(&python, dir.path(), "a", &eps[..1], &[]);
    let b = write_bag(&python, dir.path(), "b", &eps[1..2], &[]);
    let per_bag = MAPPING.replace("mode = \"gap\"", "mode = \"bag\"");
    let out = dir.path().join("bags.mcap");
    import_rosbag2(&RosbagImportOptions {
        bags: vec![a.clone(), b.join("b.mcap")],
        mapping: RosbagMapping::from_toml(&per_bag, "m.toml").unwrap(),
        out: out.clone(),
        overwrite: false,
    })
    .unwrap();
    assert_eq!(lengths(&out), [4, 5]);
    // A gap of 2 s between episodes: split by a 1 s gap, not by a 3 s one.
    let three = write_bag(&python, dir.path(), "three", &eps, &["--marker-topic"]);
    let out = dir.path().join("gap.mcap");
    import(&three, &out, MAPPING).unwrap();
    assert_eq!(lengths(&out), [4, 5, 6]);
    // With a 3 s gap the three are one episode whose ticks in the two 2 s pauses are dropped:
    // 4 + 19 + 5 + 19 + 6 ticks, 38 dropped.
    let report = import(
        &three,
        &dir.path().join("g3.mcap"),
        &MAPPING.replace("gap_s = 1.0", "gap_s = 3.0"),
    )
    .unwrap();
    assert_eq!(report.episodes.len(), 1);
    let e = &report.episodes[0];
    assert_eq!((e.ticks, e.dropped_ticks, e.steps), (53, 38, 15));
    let pose = &report.topics[0];
    assert_eq!((pose.topic.as_str(), pose.gaps), ("/robot/ee_pose", 2));
    assert!((pose.max_gap_s - 2.0).abs() < 1e-9, "{}", pose.max_gap_s);
    // A marker topic (std_msgs/msg/String on /episode/start) starts each episode.
    let by_topic = MAPPING.replace(
        "mode = \"gap\"\ngap_s = 1.0",
        "mode = \"topic\"\ntopic = \"/episode/start\"",
    );
    let out = dir.path().join("topic.mcap");
    import(&three, &out, &by_topic).unwrap();
    assert_eq!(lengths(&out), [4, 5, 6]);
    let err = import(&a, &dir.path().join("t.mcap"), &by_topic)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("/episode/start: split.topic has no messages"),
        "{err}"
    );
}

#[test]
fn depth_images_are_back_projected_cropped_and_sampled() {
    let Some(python) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let (e, q) = episode(0, 3);
    let json = [episode_json(&e, &q)];
    // The camera 1 m above the base looking straight down (optical z → base −z).
    let depth_mapping = |points: usize, crop: &str| {
        MAPPING.replace(
            "[point_cloud]\ntopic = \"/camera/points\"\npoints = 12",
            &format!(
                "[point_cloud]\ntopic = \"/camera/depth\"\npoints = {points}\n{crop}\
                 depth = {{ fx = 4.0, fy = 4.0, cx = 3.5, cy = 2.5 }}\n\
                 frame = {{ translation = [0.0, 0.0, 1.0], rotation_xyzw = [1.0, 0.0, 0.0, 0.0] }}"
            ),
        )
    };
    for encoding in ["16UC1", "32FC1"] {
        let bag = write_bag(&python, dir.path(), encoding, &json, &["--depth", encoding]);
        // 47 valid pixels → 47 points, in pixel order, on the plane z = 1 − 0.5.
        let out = dir.path().join(format!("{encoding}.mcap"));
        import(&bag, &out, &depth_mapping(47, "")).unwrap();
        let got: Vec<_> = EpisodeReader::open(&out)
            .unwrap()
            .collect::<Result<_, _>>()
            .unwrap();
        let cloud = &got[0].steps[0].observation.point_cloud;
        assert_eq!(cloud.points.len(), 47);
        assert!(
            cloud.points.iter().all(|p| (p[2] - 0.5).abs() < 1e-6),
            "{encoding}"
        );
        // Pixel (1, 0): u − cx = −2.5, v − cy = −2.5 → camera (−0.3125, −0.3125, 0.5) → base
        // (−0.3125, 0.3125, 0.5) under the half turn about x.
        let p = cloud.points[0];
        assert!(
            (p[0] + 0.3125).abs() < 1e-6 && (p[1] - 0.3125).abs() < 1e-6,
            "{p:?}"
        );
        // Cropped to x > 0 (the right half: 4 columns × 6 rows = 24 points), sampled to 10.
        let out = dir.path().join(format!("{encoding}-crop.mcap"));
        import(
            &bag,
            &out,
            &depth_mapping(
                10,
                "crop = { min = [0.0, -1.0, 0.0], max = [1.0, 1.0, 1.0] }\n",
            ),
        )
        .unwrap();
        let got: Vec<_> = EpisodeReader::open(&out)
            .unwrap()
            .collect::<Result<_, _>>()
            .unwrap();
        let cloud = &got[0].steps[0].observation.point_cloud;
        assert_eq!(cloud.points.len(), 10);
        assert!(cloud.points.iter().all(|p| p[0] > 0.0), "{encoding}");
    }
    // A depth image mapped as a camera is refused.
    let bag = dir.path().join("16UC1");
    let wrong = MAPPING.replace("topic = \"/camera/image\"", "topic = \"/camera/depth\"");
    let err = import(&bag, &dir.path().join("w.mcap"), &wrong)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("/camera/depth: message 0: `16UC1` is a depth or 16-bit image"),
        "{err}"
    );
}

/// `R · v` for a unit quaternion `(x, y, z, w)`, in f64.
fn rotated(xyzw: [f64; 4], v: [f32; 3], scale: f64) -> [f64; 3] {
    let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        xyzw[3], xyzw[0], xyzw[1], xyzw[2],
    ));
    let r = q * Vector3::new(f64::from(v[0]), f64::from(v[1]), f64::from(v[2])) * scale;
    [r.x, r.y, r.z]
}

fn close3(got: [f32; 3], want: [f64; 3]) -> bool {
    got.iter()
        .zip(want)
        .all(|(g, w)| (f64::from(*g) - w).abs() <= 1e-5 * (1.0 + w.abs()))
}

#[test]
fn wrench_is_rotated_scaled_and_refused_by_topic_when_missing_or_malformed() {
    let Some(python) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let (e, q) = episode(1, 5);
    let json = [episode_json(&e, &q)];
    let bag = write_bag(&python, dir.path(), "wrench", &json, &[]);
    let read = |out: &Path| -> Vec<Wrench> {
        EpisodeReader::open(out)
            .unwrap()
            .flat_map(|e| e.unwrap().steps)
            .map(|s| s.observation.wrench.expect("every step has its wrench"))
            .collect()
    };
    let orig: Vec<Wrench> = e
        .steps
        .iter()
        .map(|s| s.observation.wrench.unwrap())
        .collect();

    // Axes of the bag's frame (default): `[frame]`'s rotation (a half turn about x) after the
    // mounting (a quarter turn about z), and the units: N·mm to N·m, a factor 2 on the force.
    let s = std::f64::consts::FRAC_1_SQRT_2;
    let mounted = MAPPING
        .replace(
            "[wrench]\ntopic = \"/ft_sensor\"",
            &format!(
                "[wrench]\ntopic = \"/ft_sensor\"\nrotation_xyzw = [0.0, 0.0, {s}, {s}]\n\
                 force_scale = 2.0\ntorque_scale = 0.001"
            ),
        )
        .replace(
            "[state]",
            "[frame]\nrotation_xyzw = [1.0, 0.0, 0.0, 0.0]\n\n[state]",
        );
    let out = dir.path().join("mounted.mcap");
    import(&bag, &out, &mounted).unwrap();
    let got = read(&out);
    assert_eq!(got.len(), orig.len());
    for (i, (g, o)) in got.iter().zip(&orig).enumerate() {
        // R_x(π) · R_z(π/2) · (x, y, z) = (−y, −x, −z).
        let want_f = [-o.force[1], -o.force[0], -o.force[2]].map(|v| 2.0 * f64::from(v));
        let want_t = [-o.torque[1], -o.torque[0], -o.torque[2]].map(|v| 1e-3 * f64::from(v));
        assert!(
            close3(g.force, want_f),
            "step {i}: {:?} vs {want_f:?}",
            g.force
        );
        assert!(
            close3(g.torque, want_t),
            "step {i}: {:?} vs {want_t:?}",
            g.torque
        );
    }

    // Axes of the end effector: each step's wrench turns with that step's state orientation.
    let in_hand = MAPPING.replace(
        "[wrench]\ntopic = \"/ft_sensor\"",
        "[wrench]\ntopic = \"/ft_sensor\"\naxes = \"end_effector\"",
    );
    let out = dir.path().join("in_hand.mcap");
    import(&bag, &out, &in_hand).unwrap();
    for (i, (g, o)) in read(&out).iter().zip(&orig).enumerate() {
        let want_f = rotated(q[i][0], o.force, 1.0);
        let want_t = rotated(q[i][0], o.torque, 1.0);
        assert!(
            close3(g.force, want_f),
            "step {i}: {:?} vs {want_f:?}",
            g.force
        );
        assert!(
            close3(g.torque, want_t),
            "step {i}: {:?} vs {want_t:?}",
            g.torque
        );
    }

    // Mapped but absent: refused by name, nothing written.
    let omitted = write_bag(
        &python,
        dir.path(),
        "no_ft",
        &json,
        &["--omit", "/ft_sensor@0"],
    );
    let out = dir.path().join("no_ft.mcap");
    let err = import(&omitted, &out, MAPPING).unwrap_err().to_string();
    assert!(
        err.contains(
            "/ft_sensor: episode 0 of this bag has no message on this topic, which the mapping \
             requires (geometry_msgs/msg/WrenchStamped)"
        ),
        "{err}"
    );
    assert!(!out.exists());
    // Not mapped: the bag's wrench is not read and the episodes have none.
    let without = MAPPING.replace("[wrench]\ntopic = \"/ft_sensor\"\n", "");
    let out = dir.path().join("unmapped.mcap");
    import(&omitted, &out, &without).unwrap();
    let episodes: Vec<_> = EpisodeReader::open(&out)
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    assert!(!episodes[0].meta.sensors.wrench);
    assert!(
        episodes[0]
            .steps
            .iter()
            .all(|s| s.observation.wrench.is_none())
    );

    // Malformed messages: named by topic and message, nothing written.
    for (damage, needle) in [
        ("0:2:truncate", "/ft_sensor: message 2: message truncated"),
        (
            "0:1:nan",
            "/ft_sensor: message 1: wrench has a non-finite value",
        ),
    ] {
        let name = damage.replace(':', "_");
        let bad = write_bag(
            &python,
            dir.path(),
            &name,
            &json,
            &["--damage-wrench", damage],
        );
        let out = dir.path().join(format!("{name}.mcap"));
        let err = import(&bad, &out, MAPPING).unwrap_err().to_string();
        assert!(err.contains(needle), "{damage}: {err}");
        assert!(!out.exists());
    }

    // A topic of another type, and bad mapping values, by name.
    let untouched = &MAPPING[..MAPPING.find("[tactile]").unwrap()];
    let wrong = untouched.replace(
        "topic = \"/ft_sensor\"",
        "topic = \"/tactile/left/markers\"",
    );
    let err = import(&bag, &dir.path().join("w.mcap"), &wrong)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains(
            "/tactile/left/markers: carries std_msgs/msg/Float32MultiArray but the mapping reads \
             it as geometry_msgs/msg/WrenchStamped"
        ),
        "{err}"
    );
    for (change, needle) in [
        (
            "rotation_xyzw = [0.0, 0.0, 0.0, 0.0]",
            "wrench.rotation_xyzw: quaternion",
        ),
        (
            "torque_scale = 0.0",
            "wrench.torque_scale must be finite and non-zero",
        ),
        (
            "force_scale = inf",
            "wrench.force_scale must be finite and non-zero",
        ),
        ("axes = \"sensor\"", "unknown variant `sensor`"),
        ("frame_id = \"ft\"", "unknown field `frame_id`"),
    ] {
        let bad = MAPPING.replace(
            "[wrench]\ntopic = \"/ft_sensor\"",
            &format!("[wrench]\ntopic = \"/ft_sensor\"\n{change}"),
        );
        let err = RosbagMapping::from_toml(&bad, "m.toml")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("m.toml") && err.contains(needle),
            "{change}: {err}"
        );
    }
}
