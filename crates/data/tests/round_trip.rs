//! Writing and reading back: exactness, determinism, atomic files, writer-side checks, inspect.

mod common;

use common::{
    assert_bit_identical, expect_invalid, read_all, step, write_episodes, write_pose_sequence,
};
use poco_data::testing::{
    SyntheticSpec, synthetic_episode, synthetic_episode_with, synthetic_pose_sequence,
};
use poco_data::{
    EpisodeReader, EpisodeWriter, FileKind, Location, PoseSequenceReader, PoseSequenceWriter,
    TactileImageEncoding, WriterOptions, inspect, topics,
};

fn float_options() -> WriterOptions {
    WriterOptions {
        tactile_encoding: TactileImageEncoding::Float32,
        ..WriterOptions::default()
    }
}

#[test]
fn float32_tactile_round_trip_is_bit_exact_for_every_field() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("exact.mcap");
    let episodes: Vec<_> = (0..3)
        .map(|s| synthetic_episode(s, 4 + s as usize))
        .collect();
    write_episodes(&path, &episodes, float_options());
    let back = read_all(&path).unwrap();
    assert_eq!(back.len(), episodes.len());
    for (a, b) in episodes.iter().zip(&back) {
        assert_bit_identical(a, b);
    }
}

#[test]
fn rgb8_tactile_round_trip_is_within_half_a_step_and_every_other_field_is_exact() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rgb8.mcap");
    let episodes: Vec<_> = (0..2).map(|s| synthetic_episode(s, 5)).collect();
    write_episodes(&path, &episodes, WriterOptions::default());
    let mut back = read_all(&path).unwrap();
    let bound = TactileImageEncoding::Rgb8.max_error() + 6.0e-8;
    let mut worst = 0.0f32;
    for (a, b) in episodes.iter().zip(back.iter_mut()) {
        for (sa, sb) in a.steps.iter().zip(b.steps.iter_mut()) {
            for (ra, rb) in [
                (
                    &sa.observation.tactile.left,
                    &mut sb.observation.tactile.left,
                ),
                (
                    &sa.observation.tactile.right,
                    &mut sb.observation.tactile.right,
                ),
            ] {
                assert_eq!(ra.image.data.len(), rb.image.data.len());
                for (x, y) in ra.image.data.iter().zip(&rb.image.data) {
                    worst = worst.max((x - y).abs());
                }
                // With the lossy stream set aside, the rest must be bit-exact.
                rb.image = ra.image.clone();
            }
        }
        assert_bit_identical(a, b);
    }
    assert!(worst <= bound, "worst tactile error {worst} > {bound}");
    assert!(
        worst > 0.0,
        "random intensities must show some quantisation"
    );
}

#[test]
fn episodes_without_cameras_or_colours_round_trip_and_declare_no_camera_channels() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("nocam.mcap");
    let spec = SyntheticSpec {
        point_colors: false,
        cameras: None,
        ..SyntheticSpec::default()
    };
    let episodes = vec![synthetic_episode_with(&spec, 7, 3)];
    write_episodes(&path, &episodes, float_options());
    assert_bit_identical(&episodes, &read_all(&path).unwrap());
    let summary = inspect(&path).unwrap();
    assert!(summary.channels.iter().all(|c| !c.topic.contains("rgb")));
}

/// The tiny synthetic spec with a wrist wrench on every step.
fn wrench_spec() -> SyntheticSpec {
    SyntheticSpec {
        wrench: true,
        ..SyntheticSpec::default()
    }
}

#[test]
fn wrench_round_trips_bit_exact_and_inspect_shows_its_channel() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("wrench.mcap");
    let episodes: Vec<_> = (0..2)
        .map(|s| synthetic_episode_with(&wrench_spec(), s, 3 + s as usize))
        .collect();
    assert!(episodes[0].meta.sensors.wrench);
    assert!(
        episodes
            .iter()
            .flat_map(|e| &e.steps)
            .all(|s| s.observation.wrench.is_some())
    );
    write_episodes(&path, &episodes, float_options());
    let back = read_all(&path).unwrap();
    assert!(back[0].meta.sensors.wrench);
    // Debug prints every f32 of force and torque: -0.0, subnormals and near-MAX values included.
    assert_bit_identical(&episodes, &back);
    let s = inspect(&path).unwrap();
    let wrench = s
        .channels
        .iter()
        .find(|c| c.topic == topics::WRENCH)
        .expect("inspect lists the wrench channel");
    assert_eq!(wrench.schema, "poco.Wrench");
    assert_eq!(wrench.messages, 3 + 4);
    assert!(wrench.shape.contains("force 3 N"), "{}", wrench.shape);
    let text = s.to_string();
    assert!(text.contains("/robot/wrench"), "{text}");
    assert!(text.contains("poco.Wrench"), "{text}");
}

#[test]
fn a_file_written_before_the_wrench_channel_reads_unchanged() {
    // Written by poco-data before the wrench existed (tests/fixtures/README.md): it has no
    // `sensors.wrench` key and no wrench channel, and reads as the same episodes, bit for bit.
    let old = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/pre-wrench-episodes.mcap");
    let back = read_all(&old).unwrap();
    let expected = vec![synthetic_episode(0, 2), synthetic_episode(1, 3)];
    assert_bit_identical(&expected, &back);
    assert!(back.iter().all(|e| !e.meta.sensors.wrench));
    assert!(
        back.iter()
            .flat_map(|e| &e.steps)
            .all(|s| s.observation.wrench.is_none())
    );
    let s = inspect(&old).unwrap();
    assert!(s.channels.iter().all(|c| c.topic != topics::WRENCH));
    assert_eq!(s.total_steps(), 5);
}

#[test]
fn an_episode_without_a_wrench_is_written_as_before_the_wrench_existed() {
    // No `wrench` key in the sensors metadata and no wrench channel: every message is the one
    // the writer produced before the wrench existed (the fixture of the test above).
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("plain.mcap");
    let episodes = vec![synthetic_episode(0, 2), synthetic_episode(1, 3)];
    write_episodes(&path, &episodes, float_options());
    let messages = |file: &std::path::Path| -> Vec<(String, u64, Vec<u8>)> {
        let bytes = std::fs::read(file).unwrap();
        mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(|m| {
                let m = m.unwrap();
                (m.channel.topic.clone(), m.log_time, m.data.into_owned())
            })
            .collect()
    };
    let old = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/pre-wrench-episodes.mcap");
    let new = messages(&path);
    assert_eq!(new, messages(&old));
    let begin: serde_json::Value = serde_json::from_slice(&new[0].2).unwrap();
    assert_eq!(new[0].0, topics::EPISODE_BEGIN);
    assert!(begin["sensors"].get("wrench").is_none(), "{begin}");
}

#[test]
fn same_episodes_give_identical_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let episodes: Vec<_> = (0..3).map(|s| synthetic_episode(s, 6)).collect();
    let (a, b, c) = (
        dir.path().join("a.mcap"),
        dir.path().join("b.mcap"),
        dir.path().join("c.mcap"),
    );
    write_episodes(&a, &episodes, WriterOptions::default());
    write_episodes(&b, &episodes, WriterOptions::default());
    let other: Vec<_> = (1..4).map(|s| synthetic_episode(s, 6)).collect();
    write_episodes(&c, &other, WriterOptions::default());
    let (a, b, c) = (
        std::fs::read(a).unwrap(),
        std::fs::read(b).unwrap(),
        std::fs::read(c).unwrap(),
    );
    assert_eq!(a, b);
    assert_ne!(a, c);
}

#[test]
fn unfinished_writer_leaves_nothing_under_the_final_name() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("interrupted.mcap");
    {
        let mut writer = EpisodeWriter::create(&path).unwrap();
        writer.write_episode(&synthetic_episode(0, 3)).unwrap();
        assert!(!path.exists(), "the final name appears only on finish");
        // Dropped here without finish: an interrupted collection.
    }
    assert!(!path.exists());
    let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert!(left.is_empty(), "temporary file not cleaned up: {left:?}");
}

#[test]
fn existing_file_is_replaced_only_when_the_new_one_is_finished() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("data.mcap");
    write_episodes(&path, &[synthetic_episode(0, 2)], WriterOptions::default());
    let old = std::fs::read(&path).unwrap();
    let mut writer = EpisodeWriter::create(&path).unwrap();
    writer.write_episode(&synthetic_episode(5, 3)).unwrap();
    assert_eq!(std::fs::read(&path).unwrap(), old);
    let report = writer.finish().unwrap();
    assert_eq!(report.count, 1);
    assert_eq!(report.bytes, std::fs::metadata(&path).unwrap().len());
    let back = read_all(&path).unwrap();
    assert_eq!(back[0].meta.seed, 5);
}

#[test]
fn writer_rejects_bad_episodes_naming_the_channel_and_stays_usable() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("checked.mcap");
    let mut writer = EpisodeWriter::create(&path).unwrap();

    let mut e = synthetic_episode(0, 4);
    e.steps[2].observation.point_cloud.points.pop();
    let err = writer.write_episode(&e).unwrap_err();
    assert!(err.to_string().contains("checked.mcap"), "{err}");
    expect_invalid(err, topics::POINTS, step(0, 2), "points");

    let mut e = synthetic_episode(0, 4);
    e.steps[1].action.gripper = f32::NAN;
    let err = writer.write_episode(&e).unwrap_err();
    expect_invalid(err, topics::ACTION, step(0, 1), "non-finite");

    let mut e = synthetic_episode(0, 4);
    e.steps[3].observation.tactile.right.markers.current.pop();
    let err = writer.write_episode(&e).unwrap_err();
    expect_invalid(
        err,
        topics::TACTILE_RIGHT_MARKERS,
        step(0, 3),
        "rows x cols",
    );

    let mut e = synthetic_episode(0, 4);
    e.steps[2].observation.time_s = e.steps[1].observation.time_s;
    let err = writer.write_episode(&e).unwrap_err();
    expect_invalid(err, topics::ROBOT_STATE, step(0, 2), "after");

    let mut e = synthetic_episode(0, 4);
    e.steps[0].observation.rgb_wrist = None;
    let err = writer.write_episode(&e).unwrap_err();
    expect_invalid(err, topics::RGB_WRIST, step(0, 0), "no image");

    let mut e = synthetic_episode(0, 0);
    e.meta.task.clear();
    let err = writer.write_episode(&e).unwrap_err();
    expect_invalid(err, topics::EPISODE_BEGIN, Location::Episode(0), "task");

    writer.write_episode(&synthetic_episode(1, 3)).unwrap();
    let spec = SyntheticSpec {
        num_points: 8,
        ..SyntheticSpec::default()
    };
    let err = writer
        .write_episode(&synthetic_episode_with(&spec, 2, 3))
        .unwrap_err();
    expect_invalid(
        err,
        topics::EPISODE_BEGIN,
        Location::Episode(1),
        "first episode",
    );
    writer.write_episode(&synthetic_episode(3, 2)).unwrap();
    assert_eq!(writer.finish().unwrap().count, 2);

    let seeds: Vec<u64> = read_all(&path)
        .unwrap()
        .iter()
        .map(|e| e.meta.seed)
        .collect();
    assert_eq!(seeds, vec![1, 3]);
}

#[test]
fn writer_rejects_a_wrench_that_disagrees_with_the_metadata_or_is_not_finite() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("wrench-checked.mcap");
    let mut writer = EpisodeWriter::create_with_options(&path, float_options()).unwrap();

    let mut e = synthetic_episode_with(&wrench_spec(), 0, 4);
    e.steps[2].observation.wrench = None;
    let err = writer.write_episode(&e).unwrap_err();
    expect_invalid(err, topics::WRENCH, step(0, 2), "no wrench");

    let mut e = synthetic_episode(0, 4);
    e.steps[1].observation.wrench = Some(poco_data::Wrench::default());
    let err = writer.write_episode(&e).unwrap_err();
    expect_invalid(err, topics::WRENCH, step(0, 1), "no wrench is recorded");

    let mut e = synthetic_episode_with(&wrench_spec(), 0, 4);
    e.steps[3].observation.wrench.as_mut().unwrap().force[1] = f32::NAN;
    let err = writer.write_episode(&e).unwrap_err();
    expect_invalid(
        err,
        topics::WRENCH,
        step(0, 3),
        "force has a non-finite value NaN",
    );

    let mut e = synthetic_episode_with(&wrench_spec(), 0, 4);
    e.steps[0].observation.wrench.as_mut().unwrap().torque[2] = f32::INFINITY;
    let err = writer.write_episode(&e).unwrap_err();
    expect_invalid(
        err,
        topics::WRENCH,
        step(0, 0),
        "torque has a non-finite value",
    );

    // Nothing was written by the refused episodes; a good one still goes in.
    let good = synthetic_episode_with(&wrench_spec(), 5, 2);
    writer.write_episode(&good).unwrap();
    assert_eq!(writer.finish().unwrap().count, 1);
    assert_bit_identical(&vec![good], &read_all(&path).unwrap());
}

#[test]
fn inspect_reports_episodes_steps_channels_shapes_and_success() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("inspect.mcap");
    let episodes = vec![
        synthetic_episode(0, 4),
        synthetic_episode(1, 2),
        synthetic_episode(2, 3),
    ];
    write_episodes(&path, &episodes, WriterOptions::default());
    assert_eq!(EpisodeReader::open(&path).unwrap().episode_count(), 3);
    let s = inspect(&path).unwrap();
    assert_eq!(s.kind, FileKind::Episodes);
    assert_eq!(s.format_version, poco_data::FORMAT_VERSION);
    assert_eq!(s.tactile_encoding, "rgb8");
    assert_eq!(s.bytes, std::fs::metadata(&path).unwrap().len());
    let steps: Vec<usize> = s.episodes.iter().map(|e| e.steps).collect();
    assert_eq!(steps, vec![4, 2, 3]);
    let success: Vec<Option<bool>> = s.episodes.iter().map(|e| e.success).collect();
    assert_eq!(success, vec![Some(true), Some(true), Some(false)]);
    assert_eq!((s.total_steps(), s.successes()), (9, 2));
    assert!((s.episodes[0].duration_s - 0.3).abs() < 1e-12);
    let count = |t: &str| {
        s.channels
            .iter()
            .find(|c| c.topic == t)
            .map(|c| c.messages)
            .unwrap()
    };
    assert_eq!(count(topics::EPISODE_BEGIN), 3);
    assert_eq!(count(topics::POINTS), 9);
    assert_eq!(count(topics::TACTILE_RIGHT_MARKERS), 9);
    let points = s
        .channels
        .iter()
        .find(|c| c.topic == topics::POINTS)
        .unwrap();
    assert_eq!(points.schema, "foxglove.PointCloud");
    assert!(points.shape.starts_with("16 points"), "{}", points.shape);
    let markers = s
        .channels
        .iter()
        .find(|c| c.topic == topics::TACTILE_LEFT_MARKERS)
        .unwrap();
    assert!(
        markers.shape.starts_with("3x4 markers"),
        "{}",
        markers.shape
    );
    let text = s.to_string();
    assert!(
        text.contains("3 episodes (2 successful), 9 steps"),
        "{text}"
    );
    assert!(text.contains("/tactile/left/image"), "{text}");
    let json = serde_json::to_value(&s).unwrap();
    assert_eq!(json["kind"], "episodes");
    assert_eq!(json["episodes"][2]["success"], false);
}

#[test]
fn pose_sequences_round_trip_bit_exact_and_inspect_as_pose_files() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("pose.mcap");
    let sequences: Vec<_> = (0..3)
        .map(|s| synthetic_pose_sequence(s, 3 + s as usize))
        .collect();
    let mut writer = PoseSequenceWriter::create_with_options(&path, float_options()).unwrap();
    for s in &sequences {
        writer.write_sequence(s).unwrap();
    }
    assert_eq!(writer.finish().unwrap().count, 3);
    let reader = PoseSequenceReader::open(&path).unwrap();
    assert_eq!(reader.sequence_count(), 3);
    let back: Vec<_> = reader.collect::<Result<_, _>>().unwrap();
    assert_bit_identical(&sequences, &back);
    let s = inspect(&path).unwrap();
    assert_eq!(s.kind, FileKind::PoseSequences);
    assert_eq!(s.total_steps(), 3 + 4 + 5);
    assert!(s.episodes.iter().all(|e| e.success.is_none()));
}

#[test]
fn episode_pose_samples_carry_the_privileged_labels() {
    let e = synthetic_episode(4, 3);
    let samples: Vec<_> = e.pose_samples().collect();
    assert_eq!(samples.len(), 3);
    for (s, step) in samples.iter().zip(&e.steps) {
        assert_eq!(s.in_hand_pose, step.observation.privileged.in_hand_pose);
        assert_eq!(s.finger_contact, step.observation.privileged.finger_contact);
        assert_eq!(s.tactile, step.observation.tactile);
    }
}

#[test]
fn paper_sized_episode_round_trips() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("paper.mcap");
    let episodes = vec![synthetic_episode_with(&SyntheticSpec::paper(), 11, 3)];
    write_episodes(&path, &episodes, float_options());
    assert_bit_identical(&episodes, &read_all(&path).unwrap());
}

#[test]
fn file_with_no_episodes_reads_as_empty() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("empty.mcap");
    let report = EpisodeWriter::create(&path).unwrap().finish().unwrap();
    assert_eq!(report.count, 0);
    assert!(read_all(&path).unwrap().is_empty());
    let s = inspect(&path).unwrap();
    assert_eq!((s.episodes.len(), s.channels.len()), (0, 0));
}

#[test]
fn every_message_has_exactly_the_fields_its_stored_schema_lists() {
    // Keeps the JSON Schemas stored in the file honest about the messages next to them.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("schemas.mcap");
    write_episodes(&path, &[synthetic_episode(0, 2)], WriterOptions::default());
    let pose = dir.path().join("pose.mcap");
    write_pose_sequence(&pose);
    let wrench = dir.path().join("wrench.mcap");
    let with_wrench = synthetic_episode_with(&wrench_spec(), 0, 2);
    write_episodes(&wrench, &[with_wrench], WriterOptions::default());
    let mut seen = std::collections::BTreeSet::new();
    for file in [path, pose, wrench] {
        let bytes = std::fs::read(file).unwrap();
        for message in mcap::MessageStream::new(&bytes).unwrap() {
            let message = message.unwrap();
            let schema = message.channel.schema.as_ref().unwrap();
            assert_eq!(schema.encoding, "jsonschema");
            let schema_json: serde_json::Value = serde_json::from_slice(&schema.data).unwrap();
            assert_eq!(schema_json["title"], schema.name.as_str());
            let properties: std::collections::BTreeSet<&str> = schema_json["properties"]
                .as_object()
                .unwrap()
                .keys()
                .map(String::as_str)
                .collect();
            let required: std::collections::BTreeSet<&str> = schema_json["required"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_str().unwrap())
                .collect();
            let msg: serde_json::Value = serde_json::from_slice(&message.data).unwrap();
            let keys: std::collections::BTreeSet<&str> = msg
                .as_object()
                .unwrap()
                .keys()
                .map(String::as_str)
                .collect();
            assert_eq!(keys, properties, "{}", message.channel.topic);
            assert!(required.is_subset(&keys), "{}", message.channel.topic);
            seen.insert(message.channel.topic.clone());
        }
    }
    assert_eq!(seen.len(), 16, "every topic checked: {seen:?}");
}
