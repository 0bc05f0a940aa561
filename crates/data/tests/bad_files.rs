//! Damaged and forged files: every one is a `DataError` naming the file (and, for content, the
//! channel, episode and step), never a panic and never a silent wrong result.

mod common;

use std::path::{Path, PathBuf};

use common::{
    Edit, at, decode_f32, encode_f32, expect_invalid, read_all, rewrite, step, write_episodes,
    write_pose_sequence,
};
use poco_data::testing::{SyntheticSpec, synthetic_episode, synthetic_episode_with};
use poco_data::{DataError, EpisodeReader, Location, WriterOptions, inspect, topics};
use serde_json::Value;
use tempfile::TempDir;

/// Opens and reads the whole file; the error (there must be one) must name the file.
fn read_error(path: &Path) -> DataError {
    let err = match read_all(path) {
        Ok(episodes) => panic!(
            "{} read without error ({} episodes)",
            path.display(),
            episodes.len()
        ),
        Err(e) => e,
    };
    let name = path.file_name().unwrap().to_string_lossy().into_owned();
    assert!(
        err.to_string().contains(&name),
        "error does not name the file: {err}"
    );
    err
}

/// A good file (three synthetic episodes of four steps) in a temporary directory, and the path
/// its forged copies are written to.
struct Forge {
    _dir: TempDir,
    good: PathBuf,
    bad: PathBuf,
}

impl Forge {
    fn new() -> Self {
        Self::with_options(WriterOptions::default())
    }

    fn with_options(options: WriterOptions) -> Self {
        Self::of(&SyntheticSpec::default(), options)
    }

    /// The same three episodes with a wrist wrench on every step.
    fn with_wrench() -> Self {
        let spec = SyntheticSpec {
            wrench: true,
            ..SyntheticSpec::default()
        };
        Self::of(&spec, WriterOptions::default())
    }

    fn of(spec: &SyntheticSpec, options: WriterOptions) -> Self {
        let dir = tempfile::tempdir().unwrap();
        let good = dir.path().join("good.mcap");
        let episodes: Vec<_> = (0..3).map(|s| synthetic_episode_with(spec, s, 4)).collect();
        write_episodes(&good, &episodes, options);
        let bad = dir.path().join("bad.mcap");
        Self {
            _dir: dir,
            good,
            bad,
        }
    }

    /// Copies the good file to `bad` with `change` applied to every message, and returns the
    /// error that reading the copy gives (see [`read_error`]).
    fn changed(&self, mut change: impl FnMut(&str, &mut Value)) -> DataError {
        rewrite(&self.good, &self.bad, |t, v| {
            change(t, v);
            Edit::Keep
        });
        read_error(&self.bad)
    }

    /// Copies the good file to `bad` without the messages `drop` picks, and returns the error
    /// that reading the copy gives (see [`read_error`]).
    fn dropping(&self, mut drop: impl FnMut(&str, &Value) -> bool) -> DataError {
        rewrite(&self.good, &self.bad, |t, v| {
            if drop(t, v) { Edit::Drop } else { Edit::Keep }
        });
        read_error(&self.bad)
    }
}

/// Decodes the base64 `f32` array `field`, lets `change` edit it and encodes it back.
fn edit_f32(field: &mut Value, change: impl FnOnce(&mut Vec<f32>)) {
    let mut values = decode_f32(field.as_str().unwrap());
    change(&mut values);
    *field = encode_f32(&values).into();
}

#[test]
fn forged_copy_without_edits_reads_back_unchanged() {
    // The forging helper itself must produce valid files, or the tests below prove nothing.
    let forge = Forge::new();
    rewrite(&forge.good, &forge.bad, |_, _| Edit::Keep);
    assert_eq!(
        read_all(&forge.good).unwrap(),
        read_all(&forge.bad).unwrap()
    );
}

#[test]
fn truncated_file_is_an_error_naming_the_file_at_every_cut() {
    let forge = Forge::new();
    let bytes = std::fs::read(&forge.good).unwrap();
    let len = bytes.len();
    let mut cuts: Vec<usize> = (0..len).step_by((len / 200).max(1)).collect();
    cuts.extend([1, 8, 9, len - 37, len - 9, len - 8, len - 1]);
    for cut in cuts {
        std::fs::write(&forge.bad, &bytes[..cut]).unwrap();
        let err = read_error(&forge.bad);
        assert!(
            matches!(err, DataError::Truncated { .. }),
            "cut at {cut} of {len}: {err}"
        );
    }
}

/// Flips one bit at about 800 places spread through the file (bit `i % 8` of byte `i`) and at
/// every byte of the last 400 (summary and footer); each copy must fail to read.
fn flip_through(options: WriterOptions) -> usize {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("good.mcap");
    let episodes: Vec<_> = (0..2).map(|s| synthetic_episode(s, 2)).collect();
    write_episodes(&good, &episodes, options);
    let bytes = std::fs::read(&good).unwrap();
    let bad = dir.path().join("flipped.mcap");
    let len = bytes.len();
    let stride = (len / 800).max(1) | 1; // odd, so the flipped bit rotates through all eight
    let mut positions: Vec<usize> = (0..len).step_by(stride).collect();
    positions.extend(len.saturating_sub(400)..len);
    for &i in &positions {
        let mut damaged = bytes.clone();
        damaged[i] ^= 1 << (i % 8);
        std::fs::write(&bad, &damaged).unwrap();
        let err = read_error(&bad);
        assert!(
            matches!(
                err,
                DataError::Corrupt { .. }
                    | DataError::Truncated { .. }
                    | DataError::WrongKind { .. }
                    | DataError::Invalid { .. }
                    | DataError::MissingChannel { .. }
            ),
            "flip at {i}: {err}"
        );
    }
    positions.len()
}

#[test]
fn bit_flip_anywhere_in_a_compressed_file_is_an_error() {
    assert!(flip_through(WriterOptions::default()) > 1000);
}

#[test]
fn bit_flip_anywhere_in_an_uncompressed_file_is_an_error() {
    // Uncompressed chunks expose the JSON text itself: the chunk CRC must catch each flip.
    let options = WriterOptions {
        compress: false,
        ..WriterOptions::default()
    };
    assert!(flip_through(options) > 1000);
}

#[test]
fn corrupt_chunk_is_reported_after_the_episodes_before_it_were_streamed() {
    // One message per chunk: damage in the last episode must not stop the first from arriving,
    // which shows the reader works through the file instead of loading it whole.
    let forge = Forge::with_options(WriterOptions {
        chunk_size_bytes: 1,
        ..WriterOptions::default()
    });
    let bytes = std::fs::read(&forge.good).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    // A chunk near the end: one of the last step's messages of the last episode.
    let last = summary.chunk_indexes.iter().rev().nth(3).unwrap();
    let mut damaged = bytes.clone();
    let inside = (last.chunk_start_offset + last.chunk_length - 3) as usize;
    damaged[inside] ^= 0x10;
    std::fs::write(&forge.bad, &damaged).unwrap();
    let mut reader = EpisodeReader::open(&forge.bad).unwrap();
    assert_eq!(reader.next().unwrap().unwrap().meta.seed, 0);
    assert_eq!(reader.next().unwrap().unwrap().meta.seed, 1);
    let err = reader.next().unwrap().unwrap_err();
    assert!(matches!(err, DataError::Corrupt { .. }), "{err}");
    assert!(err.to_string().contains("bad.mcap"), "{err}");
    assert!(reader.next().is_none(), "iteration ends after an error");
}

#[test]
fn missing_channel_is_named() {
    let forge = Forge::new();
    for topic in [
        topics::TACTILE_LEFT_MARKERS,
        topics::ACTION,
        topics::EPISODE_END,
    ] {
        rewrite(&forge.good, &forge.bad, |t, _| {
            if t == topic { Edit::Drop } else { Edit::Keep }
        });
        let err = EpisodeReader::open(&forge.bad).err().unwrap();
        assert!(err.to_string().contains("bad.mcap"), "{err}");
        match err {
            DataError::MissingChannel { channel, .. } => assert_eq!(channel, topic),
            other => panic!("expected MissingChannel {topic}, got {other}"),
        }
    }
    // A camera channel is required only because the metadata says the camera is recorded.
    match forge.dropping(|t, _| t == topics::RGB_FRONT) {
        DataError::MissingChannel {
            channel, reason, ..
        } => {
            assert_eq!(channel, topics::RGB_FRONT);
            assert!(reason.contains("front camera"), "{reason}");
        }
        other => panic!("expected MissingChannel, got {other}"),
    }
}

#[test]
fn point_cloud_size_disagreeing_with_metadata_is_named() {
    let err = Forge::new().changed(|t, v| {
        if t == topics::POINTS && at(v, 1, 2) {
            // One point (x, y, z, r, g, b) fewer.
            edit_f32(&mut v["data"], |values| values.truncate(values.len() - 6));
        }
    });
    let needle = "15 points, the episode metadata says 16";
    expect_invalid(err, topics::POINTS, step(1, 2), needle);
}

#[test]
fn point_data_that_is_not_whole_points_is_named() {
    let err = Forge::new().changed(|t, v| {
        if t == topics::POINTS && at(v, 0, 0) {
            edit_f32(&mut v["data"], |values| {
                values.pop();
            });
        }
    });
    expect_invalid(err, topics::POINTS, step(0, 0), "whole number");
}

#[test]
fn marker_count_not_rows_times_cols_is_named() {
    let err = Forge::new().changed(|t, v| {
        if t == topics::TACTILE_RIGHT_MARKERS && at(v, 0, 1) {
            v["rows"] = 4.into(); // 4 x 4 = 16 markers, the data holds 12
        }
    });
    let channel = topics::TACTILE_RIGHT_MARKERS;
    expect_invalid(err, channel, step(0, 1), "rows x cols = 4x4");
}

#[test]
fn marker_grid_disagreeing_with_sensor_settings_is_named() {
    let err = Forge::new().changed(|t, v| {
        if t == topics::TACTILE_LEFT_MARKERS && at(v, 2, 3) {
            v["rows"] = 4.into(); // 4 x 3: same count, wrong grid
            v["cols"] = 3.into();
        }
    });
    let needle = "marker grid is 4x3, the sensor settings say 3x4";
    expect_invalid(err, topics::TACTILE_LEFT_MARKERS, step(2, 3), needle);
}

#[test]
fn tactile_and_camera_images_of_the_wrong_size_are_named() {
    let forge = Forge::new();
    let err = forge.changed(|t, v| {
        if t == topics::TACTILE_LEFT_IMAGE && at(v, 1, 0) {
            // 6x5 -> 5x6: same byte count, wrong shape.
            v["width"] = 5.into();
            v["height"] = 6.into();
            v["step"] = 15.into();
        }
    });
    let needle = "tactile image is 5x6, the sensor settings say 6x5";
    expect_invalid(err, topics::TACTILE_LEFT_IMAGE, step(1, 0), needle);
    let err = forge.changed(|t, v| {
        if t == topics::RGB_WRIST && at(v, 0, 3) {
            v["height"] = 3.into(); // data still holds 4 rows
        }
    });
    expect_invalid(
        err,
        topics::RGB_WRIST,
        step(0, 3),
        "image data has 60 bytes",
    );
}

#[test]
fn non_finite_values_are_rejected_with_their_channel() {
    let forge = Forge::new();
    let err = forge.changed(|t, v| {
        if t == topics::POINTS && at(v, 0, 2) {
            edit_f32(&mut v["data"], |values| values[7] = f32::NAN);
        }
    });
    expect_invalid(err, topics::POINTS, step(0, 2), "non-finite");
    // A number beyond f32 range becomes infinite when narrowed: rejected, not stored.
    let err = forge.changed(|t, v| {
        if t == topics::ROBOT_STATE && at(v, 2, 1) {
            v["ee_position"][1] = 1.0e300.into();
        }
    });
    expect_invalid(err, topics::ROBOT_STATE, step(2, 1), "non-finite");
    // JSON has no NaN; a null where a number belongs is a decode error on that channel.
    let err = forge.changed(|t, v| {
        if t == topics::ACTION && at(v, 1, 1) {
            v["gripper"] = Value::Null;
        }
    });
    expect_invalid(err, topics::ACTION, Location::Episode(1), "JSON");
    let err = forge.changed(|t, v| {
        if t == topics::TACTILE_RIGHT_MARKERS && at(v, 1, 3) {
            edit_f32(&mut v["current"], |values| values[0] = f32::INFINITY);
        }
    });
    expect_invalid(err, topics::TACTILE_RIGHT_MARKERS, step(1, 3), "non-finite");
}

#[test]
fn wrench_missing_extra_or_not_finite_is_named_with_its_channel_and_step() {
    let forge = Forge::with_wrench();
    rewrite(&forge.good, &forge.bad, |_, _| Edit::Keep);
    let back = read_all(&forge.bad).unwrap();
    assert!(back[2].steps[3].observation.wrench.is_some());
    // One step without its wrench message.
    let err = forge.dropping(|t, v| t == topics::WRENCH && at(v, 1, 2));
    expect_invalid(
        err,
        topics::WRENCH,
        step(1, 2),
        "no message on this channel",
    );
    // No wrench channel at all, while the metadata says it is recorded.
    match forge.dropping(|t, _| t == topics::WRENCH) {
        DataError::MissingChannel {
            channel, reason, ..
        } => {
            assert_eq!(channel, topics::WRENCH);
            assert!(reason.contains("wrench is recorded"), "{reason}");
        }
        other => panic!("expected MissingChannel, got {other}"),
    }
    // Wrench messages in a file whose metadata says there is none.
    let err = forge.changed(|t, v| {
        if t == topics::EPISODE_BEGIN {
            v["sensors"]["wrench"] = false.into();
        }
    });
    expect_invalid(err, topics::WRENCH, step(0, 0), "no wrench is recorded");
    // A force beyond f32 range: infinite once narrowed, rejected.
    let err = forge.changed(|t, v| {
        if t == topics::WRENCH && at(v, 2, 1) {
            v["force"][0] = 1.0e300.into();
        }
    });
    expect_invalid(
        err,
        topics::WRENCH,
        step(2, 1),
        "force has a non-finite value",
    );
    // What a NaN becomes in JSON (null): a decode error on the wrench channel.
    let err = forge.changed(|t, v| {
        if t == topics::WRENCH && at(v, 0, 3) {
            v["torque"][2] = Value::Null;
        }
    });
    expect_invalid(err, topics::WRENCH, Location::Episode(0), "JSON");
}

#[test]
fn step_missing_a_stream_is_named() {
    let err = Forge::new().dropping(|t, v| t == topics::ACTION && at(v, 0, 1));
    let needle = "no message on this channel";
    expect_invalid(err, topics::ACTION, step(0, 1), needle);
}

#[test]
fn whole_step_missing_is_named() {
    let forge = Forge::new();
    let err = forge.dropping(|_, v| at(v, 1, 1));
    expect_invalid(err, topics::ROBOT_STATE, step(1, 1), "no messages");
    // The last step missing: noticed at the end marker.
    let err = forge.dropping(|_, v| at(v, 2, 3));
    expect_invalid(err, topics::ROBOT_STATE, step(2, 3), "declares 4 steps");
}

#[test]
fn episode_without_its_end_marker_is_named() {
    let forge = Forge::new();
    let err = forge.dropping(|t, v| t == topics::EPISODE_END && v["episode_index"] == 2);
    assert!(matches!(err, DataError::Truncated { .. }), "{err}");
    assert!(err.to_string().contains("episode 2"), "{err}");
    let err = forge.dropping(|t, v| t == topics::EPISODE_END && v["episode_index"] == 0);
    let channel = topics::EPISODE_BEGIN;
    expect_invalid(err, channel, Location::Episode(0), "begins before");
}

#[test]
fn step_count_disagreeing_between_markers_is_named() {
    let err = Forge::new().changed(|t, v| {
        if t == topics::EPISODE_BEGIN && v["episode_index"] == 1 {
            v["step_count"] = 3.into();
        }
    });
    expect_invalid(err, topics::ROBOT_STATE, step(1, 3), "beyond the 3 steps");
}

#[test]
fn files_of_another_kind_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let pose = dir.path().join("pose.mcap");
    write_pose_sequence(&pose);
    let err = EpisodeReader::open(&pose).err().unwrap();
    assert!(matches!(err, DataError::WrongKind { .. }), "{err}");
    assert!(err.to_string().contains("pose sequence"), "{err}");

    // An MCAP file that poco did not write.
    let foreign = dir.path().join("foreign.mcap");
    {
        let file = std::io::BufWriter::new(std::fs::File::create(&foreign).unwrap());
        let mut w = mcap::Writer::new(file).unwrap();
        let ch = w
            .add_channel(0, "/chatter", "json", &Default::default())
            .unwrap();
        let header = mcap::records::MessageHeader {
            channel_id: ch,
            sequence: 0,
            log_time: 0,
            publish_time: 0,
        };
        w.write_to_known_channel(&header, b"{}").unwrap();
        w.finish().unwrap();
    }
    let err = EpisodeReader::open(&foreign).err().unwrap();
    assert!(matches!(err, DataError::WrongKind { .. }), "{err}");
    assert!(inspect(&foreign).is_err());

    // Not MCAP at all.
    let text = dir.path().join("notes.mcap");
    std::fs::write(&text, "episode notes, not a bag file\n".repeat(4)).unwrap();
    let err = EpisodeReader::open(&text).err().unwrap();
    assert!(matches!(err, DataError::WrongKind { .. }), "{err}");
    assert!(err.to_string().contains("magic"), "{err}");

    let err = EpisodeReader::open(dir.path().join("absent.mcap"))
        .err()
        .unwrap();
    assert!(matches!(err, DataError::Io { .. }), "{err}");
    assert!(err.to_string().contains("absent.mcap"), "{err}");
}
