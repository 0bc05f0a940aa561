//! Episode and sequence boundaries, carrying their metadata.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use poco_types::SensorSpec;

use super::Time;
use crate::episode::{CameraResolution, EpisodeMeta, PoseSequenceMeta, SensorSettings};

#[derive(Serialize, Deserialize)]
pub(crate) struct SensorSpecMsg {
    pub gel_width_mm: f64,
    pub gel_height_mm: f64,
    pub image_width: usize,
    pub image_height: usize,
    pub marker_rows: usize,
    pub marker_cols: usize,
}

impl SensorSpecMsg {
    pub fn new(s: &SensorSpec) -> Self {
        Self {
            gel_width_mm: f64::from(s.gel_width_mm),
            gel_height_mm: f64::from(s.gel_height_mm),
            image_width: s.image_width,
            image_height: s.image_height,
            marker_rows: s.marker_rows,
            marker_cols: s.marker_cols,
        }
    }

    pub fn spec(&self) -> SensorSpec {
        SensorSpec {
            gel_width_mm: self.gel_width_mm as f32,
            gel_height_mm: self.gel_height_mm as f32,
            image_width: self.image_width,
            image_height: self.image_height,
            marker_rows: self.marker_rows,
            marker_cols: self.marker_cols,
        }
    }
}

#[derive(Serialize, Deserialize)]
pub(crate) struct ResolutionMsg {
    pub width: usize,
    pub height: usize,
}

#[derive(Serialize, Deserialize)]
pub(crate) struct SensorsMsg {
    pub num_points: usize,
    pub point_colors: bool,
    pub rgb_front: Option<ResolutionMsg>,
    pub rgb_wrist: Option<ResolutionMsg>,
    pub tactile: SensorSpecMsg,
    /// Absent in files written before it existed (they have no wrench), and left out when
    /// false, so a file without a wrench keeps the layout those files have.
    #[serde(default, skip_serializing_if = "is_false")]
    pub wrench: bool,
}

fn is_false(b: &bool) -> bool {
    !*b
}

fn resolution_msg(r: Option<CameraResolution>) -> Option<ResolutionMsg> {
    r.map(|r| ResolutionMsg {
        width: r.width,
        height: r.height,
    })
}

fn resolution(r: &Option<ResolutionMsg>) -> Option<CameraResolution> {
    r.as_ref().map(|r| CameraResolution {
        width: r.width,
        height: r.height,
    })
}

#[derive(Serialize, Deserialize)]
pub(crate) struct EpisodeBeginMsg {
    pub timestamp: Time,
    pub episode_index: usize,
    pub task: String,
    pub seed: u64,
    pub success: bool,
    pub step_count: usize,
    pub control_rate_hz: f64,
    pub expert: String,
    pub sensors: SensorsMsg,
    pub extra: BTreeMap<String, String>,
}

impl EpisodeBeginMsg {
    pub fn new(meta: &EpisodeMeta, step_count: usize, time: Time, episode_index: usize) -> Self {
        let s = &meta.sensors;
        Self {
            timestamp: time,
            episode_index,
            task: meta.task.clone(),
            seed: meta.seed,
            success: meta.success,
            step_count,
            control_rate_hz: meta.control_rate_hz,
            expert: meta.expert.clone(),
            sensors: SensorsMsg {
                num_points: s.num_points,
                point_colors: s.point_colors,
                rgb_front: resolution_msg(s.rgb_front),
                rgb_wrist: resolution_msg(s.rgb_wrist),
                tactile: SensorSpecMsg::new(&s.tactile),
                wrench: s.wrench,
            },
            extra: meta.extra.clone(),
        }
    }

    pub fn meta(&self) -> EpisodeMeta {
        let s = &self.sensors;
        EpisodeMeta {
            task: self.task.clone(),
            seed: self.seed,
            success: self.success,
            control_rate_hz: self.control_rate_hz,
            expert: self.expert.clone(),
            sensors: SensorSettings {
                num_points: s.num_points,
                point_colors: s.point_colors,
                rgb_front: resolution(&s.rgb_front),
                rgb_wrist: resolution(&s.rgb_wrist),
                tactile: s.tactile.spec(),
                wrench: s.wrench,
            },
            extra: self.extra.clone(),
        }
    }
}

#[derive(Serialize, Deserialize)]
pub(crate) struct EpisodeEndMsg {
    pub timestamp: Time,
    pub episode_index: usize,
    pub step_count: usize,
}

#[derive(Serialize, Deserialize)]
pub(crate) struct SequenceBeginMsg {
    pub timestamp: Time,
    pub sequence_index: usize,
    pub task: String,
    pub seed: u64,
    pub object: String,
    pub sample_rate_hz: f64,
    pub generator: String,
    pub sample_count: usize,
    pub tactile: SensorSpecMsg,
    pub extra: BTreeMap<String, String>,
}

impl SequenceBeginMsg {
    pub fn new(
        meta: &PoseSequenceMeta,
        sample_count: usize,
        time: Time,
        sequence_index: usize,
    ) -> Self {
        Self {
            timestamp: time,
            sequence_index,
            task: meta.task.clone(),
            seed: meta.seed,
            object: meta.object.clone(),
            sample_rate_hz: meta.sample_rate_hz,
            generator: meta.generator.clone(),
            sample_count,
            tactile: SensorSpecMsg::new(&meta.tactile),
            extra: meta.extra.clone(),
        }
    }

    pub fn meta(&self) -> PoseSequenceMeta {
        PoseSequenceMeta {
            task: self.task.clone(),
            seed: self.seed,
            object: self.object.clone(),
            sample_rate_hz: self.sample_rate_hz,
            generator: self.generator.clone(),
            tactile: self.tactile.spec(),
            extra: self.extra.clone(),
        }
    }
}

#[derive(Serialize, Deserialize)]
pub(crate) struct SequenceEndMsg {
    pub timestamp: Time,
    pub sequence_index: usize,
    pub sample_count: usize,
}
