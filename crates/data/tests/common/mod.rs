//! Helpers shared by poco-data's integration tests.
#![allow(dead_code)]

use std::borrow::Cow;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use poco_data::{Episode, EpisodeWriter, WriterOptions};

/// A directory under the system temp dir, removed when dropped.
pub struct TempDir(pub PathBuf);

impl TempDir {
    pub fn new(label: &str) -> Self {
        static COUNTER: AtomicUsize = AtomicUsize::new(0);
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let dir =
            std::env::temp_dir().join(format!("poco-data-{label}-{}-{n}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }

    pub fn path(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

pub fn write_episodes(path: &Path, episodes: &[Episode], options: WriterOptions) {
    let mut writer = EpisodeWriter::create_with_options(path, options).unwrap();
    for e in episodes {
        writer.write_episode(e).unwrap();
    }
    writer.finish().unwrap();
}

/// Bit-exact equality: `Debug` prints every f32 in its shortest round-trip form and tells `-0.0`
/// from `0.0`, which `PartialEq` does not.
pub fn assert_bit_identical<T: std::fmt::Debug>(a: &T, b: &T) {
    let (a, b) = (format!("{a:?}"), format!("{b:?}"));
    assert!(a == b, "values differ:\n{a}\n---\n{b}");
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
