//! The JSON messages of each channel, and their conversion to and from poco's records.
//!
//! Exactness: bulk `f32` data (points, colours, marker positions, float tactile images) is stored
//! as little-endian bytes in base64, so it round-trips bit for bit. Small vectors (state, action,
//! poses, labels) are JSON numbers so that tools can plot them: each `f32` is widened to `f64`
//! (exact), printed as the shortest `f64` that parses back to itself, and parsed with correctly
//! rounded `f64` parsing (serde_json's `float_roundtrip`), so the narrowing back to `f32` is exact
//! too. 8-bit tactile images are the one lossy stream: see [`crate::TactileImageEncoding`].

use base64::Engine;
use base64::engine::general_purpose::STANDARD as BASE64;
use serde::{Deserialize, Serialize};

/// Foxglove's `time`: seconds and nanoseconds.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq)]
pub(crate) struct Time {
    pub sec: u64,
    pub nsec: u32,
}

impl Time {
    pub fn from_ns(ns: u64) -> Self {
        Self {
            sec: ns / 1_000_000_000,
            nsec: (ns % 1_000_000_000) as u32,
        }
    }
}

/// Messages that belong to one step of one episode (or one sample of one pose sequence).
pub(crate) trait PerStep {
    fn episode_index(&self) -> usize;
    fn step_index(&self) -> usize;
}

macro_rules! per_step {
    ($($t:ty),*) => {$(
        impl PerStep for $t {
            fn episode_index(&self) -> usize { self.episode_index }
            fn step_index(&self) -> usize { self.step_index }
        }
    )*};
}

fn widen<const N: usize>(v: &[f32; N]) -> [f64; N] {
    v.map(f64::from)
}

/// Narrowing is exact for values the writer stored; a hand-edited number is rounded to the
/// nearest `f32` (and one beyond `f32` range becomes infinite, which the checks then reject).
fn narrow<const N: usize>(v: &[f64; N]) -> [f32; N] {
    v.map(|x| x as f32)
}

fn f32_bytes<'a>(values: impl IntoIterator<Item = &'a f32>) -> Vec<u8> {
    values.into_iter().flat_map(|v| v.to_le_bytes()).collect()
}

fn decode_base64(field: &str, text: &str) -> Result<Vec<u8>, String> {
    BASE64
        .decode(text)
        .map_err(|e| format!("field `{field}` is not valid base64: {e}"))
}

fn f32_values(field: &str, bytes: &[u8]) -> Result<Vec<f32>, String> {
    if !bytes.len().is_multiple_of(4) {
        return Err(format!(
            "field `{field}` has {} bytes, not a whole number of float32 values",
            bytes.len()
        ));
    }
    Ok(bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect())
}

fn pairs(values: &[f32]) -> Vec<[f32; 2]> {
    values.chunks_exact(2).map(|c| [c[0], c[1]]).collect()
}

fn triples(values: &[f32]) -> Vec<[f32; 3]> {
    values.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}

mod boundary;
mod cloud;
mod image;
mod markers;
mod vectors;

pub(crate) use boundary::*;
pub(crate) use cloud::*;
pub(crate) use image::*;
pub(crate) use markers::*;
pub(crate) use vectors::*;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn f32_through_json_numbers_is_bit_exact() {
        // The claim behind storing small vectors as JSON numbers: widen, print, parse, narrow
        // returns the same bits, for random bit patterns and the awkward cases.
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        let mut values = vec![
            0.0f32,
            -0.0,
            f32::MIN_POSITIVE,
            -f32::MIN_POSITIVE,
            f32::MAX,
            f32::MIN,
            f32::EPSILON,
            1.0e-45,
            0.1,
            1.0 / 3.0,
            16_777_217.0,
        ];
        for _ in 0..200_000 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let v = f32::from_bits((x >> 32) as u32);
            if v.is_finite() {
                values.push(v);
            }
        }
        let widened: Vec<f64> = values.iter().map(|&v| f64::from(v)).collect();
        let text = serde_json::to_string(&widened).unwrap();
        let parsed: Vec<f64> = serde_json::from_str(&text).unwrap();
        for (v, p) in values.iter().zip(&parsed) {
            assert_eq!(v.to_bits(), (*p as f32).to_bits(), "value {v:e}");
        }
    }

    #[test]
    fn time_splits_nanoseconds_into_seconds_and_remainder() {
        assert_eq!(
            Time::from_ns(12_345_678_901),
            Time {
                sec: 12,
                nsec: 345_678_901
            }
        );
    }
}
