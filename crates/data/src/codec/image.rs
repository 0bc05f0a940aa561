//! Camera and tactile images as `foxglove.RawImage` (`rgb8`, `32FC3`), and tactile quantisation.

use base64::Engine;
use base64::engine::general_purpose::STANDARD as BASE64;
use serde::{Deserialize, Serialize};

use poco_types::TactileImage;

use super::{PerStep, Time, decode_base64, f32_values};
use crate::writer::TactileImageEncoding;
use poco_types::RgbImage;

#[derive(Serialize, Deserialize)]
pub(crate) struct RawImageMsg {
    pub timestamp: Time,
    pub frame_id: String,
    pub width: u32,
    pub height: u32,
    pub encoding: String,
    pub step: u32,
    pub data: String,
    pub episode_index: usize,
    pub step_index: usize,
}
per_step!(RawImageMsg);

/// Encoding name of 8-bit RGB images.
pub(crate) const RGB8: &str = "rgb8";
/// Encoding name of float RGB images (3 interleaved float32 channels).
pub(crate) const FLOAT_RGB: &str = "32FC3";

fn dims(width: usize, height: usize) -> Result<(u32, u32), String> {
    match (u32::try_from(width), u32::try_from(height)) {
        (Ok(w), Ok(h)) => Ok((w, h)),
        _ => Err(format!(
            "image size {width}x{height} does not fit the format"
        )),
    }
}

pub(crate) fn encode_rgb(
    image: &RgbImage,
    frame_id: &str,
    time: Time,
    episode_index: usize,
    step_index: usize,
) -> Result<RawImageMsg, String> {
    let (width, height) = dims(image.width, image.height)?;
    let step = width
        .checked_mul(3)
        .ok_or_else(|| format!("image width {width} is too large"))?;
    Ok(RawImageMsg {
        timestamp: time,
        frame_id: frame_id.into(),
        width,
        height,
        encoding: RGB8.into(),
        step,
        data: BASE64.encode(&image.data),
        episode_index,
        step_index,
    })
}

/// The image's rows without padding, after checking `step` and the data length.
fn image_rows(msg: &RawImageMsg, bytes_per_pixel: usize) -> Result<Vec<u8>, String> {
    let (width, height, step) = (msg.width as usize, msg.height as usize, msg.step as usize);
    let row = width
        .checked_mul(bytes_per_pixel)
        .ok_or_else(|| format!("image width {width} is too large"))?;
    if step < row {
        return Err(format!(
            "row step {step} bytes is less than width {width} x {bytes_per_pixel} bytes"
        ));
    }
    let bytes = decode_base64("data", &msg.data)?;
    let expected = step
        .checked_mul(height)
        .ok_or_else(|| format!("image size {width}x{height} is too large"))?;
    if bytes.len() != expected {
        return Err(format!(
            "image data has {} bytes, {}x{} with row step {step} needs {expected}",
            bytes.len(),
            width,
            height
        ));
    }
    if step == row {
        return Ok(bytes);
    }
    Ok(bytes
        .chunks_exact(step)
        .flat_map(|r| r[..row].iter().copied())
        .collect())
}

pub(crate) fn decode_rgb(msg: &RawImageMsg) -> Result<RgbImage, String> {
    if msg.encoding != RGB8 {
        return Err(format!(
            "camera image encoding is `{}`, poco stores `{RGB8}`",
            msg.encoding
        ));
    }
    Ok(RgbImage {
        width: msg.width as usize,
        height: msg.height as usize,
        data: image_rows(msg, 3)?,
    })
}

/// 8-bit code of a tactile intensity: `round(clamp(v, 0, 1) · 255)`.
pub(crate) fn quantize(v: f32) -> u8 {
    (v.clamp(0.0, 1.0) * 255.0).round() as u8
}

/// Intensity of an 8-bit code: `q / 255`.
pub(crate) fn dequantize(q: u8) -> f32 {
    f32::from(q) / 255.0
}

pub(crate) fn encode_tactile(
    image: &TactileImage,
    encoding: TactileImageEncoding,
    frame_id: &str,
    time: Time,
    episode_index: usize,
    step_index: usize,
) -> Result<RawImageMsg, String> {
    let (width, height) = dims(image.width, image.height)?;
    let plane = image.width * image.height;
    let channel = |c: usize| image.data.get(c * plane..(c + 1) * plane).unwrap_or(&[]);
    let (r, g, b) = (channel(0), channel(1), channel(2));
    // Channel-major [3, h, w] to interleaved pixels, as RawImage (and every viewer) expects.
    let pixels = r.iter().zip(g).zip(b).map(|((r, g), b)| [*r, *g, *b]);
    let (data, bytes_per_pixel, name) = match encoding {
        TactileImageEncoding::Rgb8 => {
            let mut data = Vec::with_capacity(3 * plane);
            for px in pixels {
                data.extend(px.map(quantize));
            }
            (data, 3u32, RGB8)
        }
        TactileImageEncoding::Float32 => {
            let mut data = Vec::with_capacity(12 * plane);
            for px in pixels {
                for v in px {
                    data.extend_from_slice(&v.to_le_bytes());
                }
            }
            (data, 12u32, FLOAT_RGB)
        }
    };
    let step = width
        .checked_mul(bytes_per_pixel)
        .ok_or_else(|| format!("tactile image width {width} is too large"))?;
    Ok(RawImageMsg {
        timestamp: time,
        frame_id: frame_id.into(),
        width,
        height,
        encoding: name.into(),
        step,
        data: BASE64.encode(data),
        episode_index,
        step_index,
    })
}

pub(crate) fn decode_tactile(
    msg: &RawImageMsg,
    expected: TactileImageEncoding,
) -> Result<TactileImage, String> {
    if msg.encoding != expected.name() {
        return Err(format!(
            "tactile image encoding is `{}`, the file declares `{}`",
            msg.encoding,
            expected.name()
        ));
    }
    let (width, height) = (msg.width as usize, msg.height as usize);
    let interleaved: Vec<f32> = match expected {
        TactileImageEncoding::Rgb8 => image_rows(msg, 3)?.into_iter().map(dequantize).collect(),
        TactileImageEncoding::Float32 => f32_values("data", &image_rows(msg, 12)?)?,
    };
    // image_rows checked the size against the data, so this is width · height.
    let plane = interleaved.len() / 3;
    let mut data = vec![0.0; 3 * plane];
    for (i, px) in interleaved.chunks_exact(3).enumerate() {
        for c in 0..3 {
            data[c * plane + i] = px[c];
        }
    }
    Ok(TactileImage {
        width,
        height,
        data,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::Time;

    #[test]
    fn quantisation_error_is_at_most_half_a_step_in_range() {
        // Every f32 on a fine grid of [0, 1] plus the ends: |q/255 − v| ≤ 1/510 (+ f32 rounding
        // of the division, ≤ 2^-24 relative).
        let n = 1_000_000;
        for i in 0..=n {
            let v = i as f32 / n as f32;
            let err = (dequantize(quantize(v)) - v).abs();
            assert!(err <= 0.5 / 255.0 + 6.0e-8, "v = {v}: error {err}");
        }
    }

    #[test]
    fn quantisation_is_idempotent_on_codes_and_clamps_outside_range() {
        for q in 0..=255u8 {
            assert_eq!(quantize(dequantize(q)), q);
        }
        assert_eq!(quantize(-0.3), 0);
        assert_eq!(quantize(1.7), 255);
        assert_eq!(quantize(0.5 / 255.0 - 1e-4), 0);
        assert_eq!(quantize(0.5 / 255.0 + 1e-4), 1);
    }

    #[test]
    fn tactile_float_encoding_round_trips_bit_exact_and_interleaves_channels() {
        let (w, h) = (3, 2);
        let data: Vec<f32> = (0..3 * w * h).map(|i| i as f32 * 0.037 - 0.01).collect();
        let image = TactileImage {
            width: w,
            height: h,
            data,
        };
        let msg = encode_tactile(
            &image,
            TactileImageEncoding::Float32,
            "left",
            Time::from_ns(5),
            0,
            0,
        )
        .unwrap();
        assert_eq!(msg.step, 36);
        let bytes = BASE64.decode(&msg.data).unwrap();
        // First pixel = (R[0], G[0], B[0]) = data[0], data[6], data[12].
        let first: Vec<f32> = f32_values("data", &bytes[..12]).unwrap();
        assert_eq!(first, vec![image.data[0], image.data[6], image.data[12]]);
        let back = decode_tactile(&msg, TactileImageEncoding::Float32).unwrap();
        assert_eq!(back, image);
    }

    #[test]
    fn padded_image_rows_are_stripped() {
        let msg = RawImageMsg {
            timestamp: Time::from_ns(0),
            frame_id: String::new(),
            width: 1,
            height: 2,
            encoding: RGB8.into(),
            step: 4,
            data: BASE64.encode([1u8, 2, 3, 99, 4, 5, 6, 99]),
            episode_index: 0,
            step_index: 0,
        };
        let img = decode_rgb(&msg).unwrap();
        assert_eq!(img.data, vec![1, 2, 3, 4, 5, 6]);
    }
}
