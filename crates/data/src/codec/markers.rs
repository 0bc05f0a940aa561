//! Marker fields as `poco.MarkerField`: reference and current positions, float32 base64.

use base64::Engine;
use base64::engine::general_purpose::STANDARD as BASE64;
use serde::{Deserialize, Serialize};

use poco_types::MarkerField;

use super::{PerStep, Time, decode_base64, f32_bytes, f32_values, pairs};

#[derive(Serialize, Deserialize)]
pub(crate) struct MarkerFieldMsg {
    pub timestamp: Time,
    pub frame_id: String,
    pub rows: usize,
    pub cols: usize,
    pub reference: String,
    pub current: String,
    pub episode_index: usize,
    pub step_index: usize,
}
per_step!(MarkerFieldMsg);

pub(crate) fn encode_markers(
    markers: &MarkerField,
    frame_id: &str,
    time: Time,
    episode_index: usize,
    step_index: usize,
) -> MarkerFieldMsg {
    MarkerFieldMsg {
        timestamp: time,
        frame_id: frame_id.into(),
        rows: markers.rows,
        cols: markers.cols,
        reference: BASE64.encode(f32_bytes(markers.reference.iter().flatten())),
        current: BASE64.encode(f32_bytes(markers.current.iter().flatten())),
        episode_index,
        step_index,
    }
}

pub(crate) fn decode_markers(msg: &MarkerFieldMsg) -> Result<MarkerField, String> {
    let expected = msg
        .rows
        .checked_mul(msg.cols)
        .ok_or_else(|| format!("marker grid {}x{} is too large", msg.rows, msg.cols))?;
    let mut lists = Vec::with_capacity(2);
    for (field, text) in [("reference", &msg.reference), ("current", &msg.current)] {
        let values = f32_values(field, &decode_base64(field, text)?)?;
        if values.len() != 2 * expected {
            return Err(format!(
                "field `{field}` holds {} values, rows x cols = {}x{} markers need {}",
                values.len(),
                msg.rows,
                msg.cols,
                2 * expected
            ));
        }
        lists.push(pairs(&values));
    }
    let current = lists.pop().unwrap_or_default();
    let reference = lists.pop().unwrap_or_default();
    Ok(MarkerField {
        rows: msg.rows,
        cols: msg.cols,
        reference,
        current,
    })
}
