//! Helpers shared by poco-data's integration tests.
#![allow(dead_code)]

use std::borrow::Cow;
use std::path::Path;

use poco_data::{DataError, Episode, EpisodeWriter, Location, WriterOptions};

pub fn write_episodes(path: &Path, episodes: &[Episode], options: WriterOptions) {
    let mut writer = EpisodeWriter::create_with_options(path, options).unwrap();
    for e in episodes {
        writer.write_episode(e).unwrap();
    }
    writer.finish().unwrap();
}

/// Writes a pose file holding `synthetic_pose_sequence(0, 2)`.
pub fn write_pose_sequence(path: &Path) {
    let mut writer = poco_data::PoseSequenceWriter::create(path).unwrap();
    writer
        .write_sequence(&poco_data::testing::synthetic_pose_sequence(0, 2))
        .unwrap();
    writer.finish().unwrap();
}

/// Bit-exact equality: `Debug` prints every f32 in its shortest round-trip form and tells `-0.0`
/// from `0.0`, which `PartialEq` does not.
pub fn assert_bit_identical<T: std::fmt::Debug>(a: &T, b: &T) {
    let (a, b) = (format!("{a:?}"), format!("{b:?}"));
    assert!(a == b, "values differ:\n{a}\n---\n{b}");
}

/// Asserts that `err` is [`DataError::Invalid`] on `channel` at `location`, its reason
/// containing `needle` and its message naming the channel.
pub fn expect_invalid(err: DataError, channel: &str, location: Location, needle: &str) {
    let text = err.to_string();
    assert!(text.contains(channel), "{text}");
    match err {
        DataError::Invalid {
            channel: c,
            location: l,
            reason,
            ..
        } => {
            assert_eq!(c, channel, "{text}");
            assert_eq!(l, location, "{text}");
            assert!(reason.contains(needle), "{text}");
        }
        other => panic!("expected Invalid on {channel}, got: {other}"),
    }
}

/// The location of step `step` of episode `episode`.
pub fn step(episode: usize, step: usize) -> Location {
    Location::Step { episode, step }
}

/// What to do with one message when rewriting a file.
pub enum Edit {
    Keep,
    Drop,
}

/// Copies a poco file message by message with the plain `mcap` crate (not poco's writer),
/// letting `edit` change each message's JSON or drop it: how the tests forge damaged files.
/// Channels whose messages are all dropped are not declared in the copy.
pub fn rewrite(src: &Path, dst: &Path, mut edit: impl FnMut(&str, &mut serde_json::Value) -> Edit) {
    let bytes = std::fs::read(src).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let file = std::io::BufWriter::new(std::fs::File::create(dst).unwrap());
    let mut writer = mcap::WriteOptions::new().create(file).unwrap();
    for index in &summary.metadata_indexes {
        let m = mcap::read::metadata(&bytes, index).unwrap();
        writer.write_metadata(&m).unwrap();
    }
    for message in mcap::MessageStream::new(&bytes).unwrap() {
        let mut message = message.unwrap();
        let mut value: serde_json::Value = serde_json::from_slice(&message.data).unwrap();
        match edit(&message.channel.topic, &mut value) {
            Edit::Drop => continue,
            Edit::Keep => {
                message.data = Cow::Owned(serde_json::to_vec(&value).unwrap());
                writer.write(&message).unwrap();
            }
        }
    }
    writer.finish().unwrap();
}

/// Whether a JSON message belongs to `episode` step `step`.
pub fn at(value: &serde_json::Value, episode: u64, step: u64) -> bool {
    value["episode_index"] == episode && value["step_index"] == step
}

/// Reads every episode, returning the first error.
pub fn read_all(path: &Path) -> poco_data::Result<Vec<Episode>> {
    poco_data::EpisodeReader::open(path)?.collect()
}

pub fn decode_f32(text: &str) -> Vec<f32> {
    use base64::Engine;
    base64::engine::general_purpose::STANDARD
        .decode(text)
        .unwrap()
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

pub fn encode_f32(values: &[f32]) -> String {
    use base64::Engine;
    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    base64::engine::general_purpose::STANDARD.encode(bytes)
}
