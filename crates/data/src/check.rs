//! The checks an episode or pose sequence must pass before it is written and after it is read:
//! shapes against the metadata, finite values, increasing times. Both sides run the same code,
//! so a file the writer accepts is a file the reader accepts.

use poco_types::PointCloud;
use poco_types::{MarkerField, SensorSpec, TactileFrame, TactileImage};

use crate::episode::{
    CameraResolution, Episode, EpisodeMeta, PoseSequence, PoseSequenceMeta, SensorSettings,
};
use crate::topics;
use poco_types::{Observation, RgbImage, Wrench};

/// A problem found by a check, before the file name is attached.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Issue {
    pub channel: &'static str,
    pub step: Option<usize>,
    pub reason: String,
}

impl Issue {
    pub(crate) fn new(
        channel: &'static str,
        step: Option<usize>,
        reason: impl Into<String>,
    ) -> Self {
        Self {
            channel,
            step,
            reason: reason.into(),
        }
    }
}

/// Largest simulated time poco accepts (s): keeps nanosecond log times far from `u64` overflow.
pub(crate) const MAX_TIME_S: f64 = 1.0e9;

fn check_text(channel: &'static str, what: &str, s: &str) -> Result<(), Issue> {
    if s.is_empty() {
        return Err(Issue::new(channel, None, format!("{what} is empty")));
    }
    Ok(())
}

fn check_rate(channel: &'static str, what: &str, hz: f64) -> Result<(), Issue> {
    if !(hz.is_finite() && hz > 0.0) {
        return Err(Issue::new(
            channel,
            None,
            format!("{what} must be a positive finite number, got {hz}"),
        ));
    }
    Ok(())
}

pub(crate) fn check_sensor_spec(channel: &'static str, spec: &SensorSpec) -> Result<(), Issue> {
    let gel_ok = |v: f32| v.is_finite() && v > 0.0;
    if !(gel_ok(spec.gel_width_mm) && gel_ok(spec.gel_height_mm)) {
        return Err(Issue::new(
            channel,
            None,
            format!(
                "tactile gel size must be positive and finite, got {} x {} mm",
                spec.gel_width_mm, spec.gel_height_mm
            ),
        ));
    }
    if spec.image_width == 0 || spec.image_height == 0 {
        return Err(Issue::new(
            channel,
            None,
            format!(
                "tactile image size must be non-zero, got {}x{}",
                spec.image_width, spec.image_height
            ),
        ));
    }
    if spec.marker_rows == 0 || spec.marker_cols == 0 {
        return Err(Issue::new(
            channel,
            None,
            format!(
                "tactile marker grid must be non-empty, got {}x{}",
                spec.marker_rows, spec.marker_cols
            ),
        ));
    }
    Ok(())
}

pub(crate) fn check_episode_meta(meta: &EpisodeMeta) -> Result<(), Issue> {
    let ch = topics::EPISODE_BEGIN;
    check_text(ch, "task name", &meta.task)?;
    check_text(ch, "expert name", &meta.expert)?;
    check_rate(ch, "control rate", meta.control_rate_hz)?;
    for (name, cam) in [
        ("front", meta.sensors.rgb_front),
        ("wrist", meta.sensors.rgb_wrist),
    ] {
        if let Some(c) = cam
            && (c.width == 0 || c.height == 0)
        {
            return Err(Issue::new(
                ch,
                None,
                format!(
                    "{name} camera resolution must be non-zero, got {}x{}",
                    c.width, c.height
                ),
            ));
        }
    }
    check_sensor_spec(ch, &meta.sensors.tactile)
}

pub(crate) fn check_pose_meta(meta: &PoseSequenceMeta) -> Result<(), Issue> {
    let ch = topics::SEQUENCE_BEGIN;
    check_text(ch, "task name", &meta.task)?;
    check_text(ch, "object name", &meta.object)?;
    check_text(ch, "generator name", &meta.generator)?;
    check_rate(ch, "sample rate", meta.sample_rate_hz)?;
    check_sensor_spec(ch, &meta.tactile)
}

fn finite_all<'a>(values: impl IntoIterator<Item = &'a f32>) -> Option<(usize, f32)> {
    values
        .into_iter()
        .enumerate()
        .find(|(_, v)| !v.is_finite())
        .map(|(i, v)| (i, *v))
}

fn non_finite(
    channel: &'static str,
    step: usize,
    what: &str,
    found: Option<(usize, f32)>,
) -> Result<(), Issue> {
    match found {
        Some((i, v)) => Err(Issue::new(
            channel,
            Some(step),
            format!("{what} has a non-finite value {v} at index {i}"),
        )),
        None => Ok(()),
    }
}

pub(crate) fn check_point_cloud(
    sensors: &SensorSettings,
    step: usize,
    cloud: &PointCloud,
) -> Result<(), Issue> {
    let ch = topics::POINTS;
    if cloud.points.len() != sensors.num_points {
        return Err(Issue::new(
            ch,
            Some(step),
            format!(
                "point cloud has {} points, the episode metadata says {}",
                cloud.points.len(),
                sensors.num_points
            ),
        ));
    }
    non_finite(
        ch,
        step,
        "point cloud",
        finite_all(cloud.points.iter().flatten()),
    )?;
    match (&cloud.colors, sensors.point_colors) {
        (None, false) => Ok(()),
        (Some(c), true) => {
            if c.len() != cloud.points.len() {
                return Err(Issue::new(
                    ch,
                    Some(step),
                    format!(
                        "point cloud has {} colours for {} points",
                        c.len(),
                        cloud.points.len()
                    ),
                ));
            }
            non_finite(ch, step, "point colours", finite_all(c.iter().flatten()))
        }
        (None, true) => Err(Issue::new(
            ch,
            Some(step),
            "point cloud has no colours, the episode metadata says it has",
        )),
        (Some(_), false) => Err(Issue::new(
            ch,
            Some(step),
            "point cloud has colours, the episode metadata says it has none",
        )),
    }
}

pub(crate) fn check_rgb(
    channel: &'static str,
    expected: Option<CameraResolution>,
    step: usize,
    image: Option<&RgbImage>,
) -> Result<(), Issue> {
    match (expected, image) {
        (None, None) => Ok(()),
        (Some(res), Some(img)) => {
            if img.width != res.width || img.height != res.height {
                return Err(Issue::new(
                    channel,
                    Some(step),
                    format!(
                        "image is {}x{}, the episode metadata says {}x{}",
                        img.width, img.height, res.width, res.height
                    ),
                ));
            }
            if !img.is_consistent() {
                return Err(Issue::new(
                    channel,
                    Some(step),
                    format!(
                        "image has {} bytes, {}x{} rgb8 needs {}",
                        img.data.len(),
                        img.width,
                        img.height,
                        img.width * img.height * 3
                    ),
                ));
            }
            Ok(())
        }
        (Some(_), None) => Err(Issue::new(
            channel,
            Some(step),
            "step has no image, the episode metadata says this camera is recorded",
        )),
        (None, Some(_)) => Err(Issue::new(
            channel,
            Some(step),
            "step has an image, the episode metadata says this camera is not recorded",
        )),
    }
}

pub(crate) fn check_wrench(
    recorded: bool,
    step: usize,
    wrench: Option<&Wrench>,
) -> Result<(), Issue> {
    let ch = topics::WRENCH;
    match (recorded, wrench) {
        (false, None) => Ok(()),
        (true, Some(w)) => {
            non_finite(ch, step, "force", finite_all(&w.force))?;
            non_finite(ch, step, "torque", finite_all(&w.torque))
        }
        (true, None) => Err(Issue::new(
            ch,
            Some(step),
            "step has no wrench, the episode metadata says the wrench is recorded",
        )),
        (false, Some(_)) => Err(Issue::new(
            ch,
            Some(step),
            "step has a wrench, the episode metadata says no wrench is recorded",
        )),
    }
}

pub(crate) fn check_tactile_image(
    channel: &'static str,
    spec: &SensorSpec,
    step: usize,
    image: &TactileImage,
) -> Result<(), Issue> {
    if image.width != spec.image_width || image.height != spec.image_height {
        return Err(Issue::new(
            channel,
            Some(step),
            format!(
                "tactile image is {}x{}, the sensor settings say {}x{}",
                image.width, image.height, spec.image_width, spec.image_height
            ),
        ));
    }
    if !image.is_consistent() {
        return Err(Issue::new(
            channel,
            Some(step),
            format!(
                "tactile image has {} values, [3, {}, {}] needs {}",
                image.data.len(),
                image.height,
                image.width,
                3 * image.width * image.height
            ),
        ));
    }
    non_finite(channel, step, "tactile image", finite_all(&image.data))
}

pub(crate) fn check_markers(
    channel: &'static str,
    spec: &SensorSpec,
    step: usize,
    markers: &MarkerField,
) -> Result<(), Issue> {
    if markers.rows != spec.marker_rows || markers.cols != spec.marker_cols {
        return Err(Issue::new(
            channel,
            Some(step),
            format!(
                "marker grid is {}x{}, the sensor settings say {}x{}",
                markers.rows, markers.cols, spec.marker_rows, spec.marker_cols
            ),
        ));
    }
    if !markers.is_consistent() {
        return Err(Issue::new(
            channel,
            Some(step),
            format!(
                "marker field has {} reference and {} current positions, rows x cols = {}",
                markers.reference.len(),
                markers.current.len(),
                markers.rows * markers.cols
            ),
        ));
    }
    non_finite(
        channel,
        step,
        "marker reference positions",
        finite_all(markers.reference.iter().flatten()),
    )?;
    non_finite(
        channel,
        step,
        "marker current positions",
        finite_all(markers.current.iter().flatten()),
    )
}

pub(crate) fn check_tactile_frame(
    spec: &SensorSpec,
    step: usize,
    frame: &TactileFrame,
) -> Result<(), Issue> {
    check_tactile_image(topics::TACTILE_LEFT_IMAGE, spec, step, &frame.left.image)?;
    check_tactile_image(topics::TACTILE_RIGHT_IMAGE, spec, step, &frame.right.image)?;
    check_markers(
        topics::TACTILE_LEFT_MARKERS,
        spec,
        step,
        &frame.left.markers,
    )?;
    check_markers(
        topics::TACTILE_RIGHT_MARKERS,
        spec,
        step,
        &frame.right.markers,
    )
}

/// Times must be finite, non-negative, below [`MAX_TIME_S`] and strictly increasing, so that
/// nanosecond log times keep the steps in order for any MCAP tool that sorts by time.
pub(crate) fn check_time(
    channel: &'static str,
    step: usize,
    time_s: f64,
    previous: Option<f64>,
) -> Result<(), Issue> {
    if !(time_s.is_finite() && (0.0..=MAX_TIME_S).contains(&time_s)) {
        return Err(Issue::new(
            channel,
            Some(step),
            format!("time {time_s} s is not a finite time in [0, {MAX_TIME_S}] s"),
        ));
    }
    if let Some(prev) = previous
        && time_s <= prev
    {
        return Err(Issue::new(
            channel,
            Some(step),
            format!("time {time_s} s does not come after the previous step's {prev} s"),
        ));
    }
    Ok(())
}

fn check_observation(
    sensors: &SensorSettings,
    step: usize,
    obs: &Observation,
    previous_time: Option<f64>,
) -> Result<(), Issue> {
    check_time(topics::ROBOT_STATE, step, obs.time_s, previous_time)?;
    check_point_cloud(sensors, step, &obs.point_cloud)?;
    check_rgb(
        topics::RGB_FRONT,
        sensors.rgb_front,
        step,
        obs.rgb_front.as_ref(),
    )?;
    check_rgb(
        topics::RGB_WRIST,
        sensors.rgb_wrist,
        step,
        obs.rgb_wrist.as_ref(),
    )?;
    check_tactile_frame(&sensors.tactile, step, &obs.tactile)?;
    non_finite(
        topics::ROBOT_STATE,
        step,
        "robot state",
        finite_all(&obs.state.to_vector()),
    )?;
    check_wrench(sensors.wrench, step, obs.wrench.as_ref())?;
    let p = &obs.privileged;
    non_finite(
        topics::PRIVILEGED,
        step,
        "in-hand pose",
        finite_all(&p.in_hand_pose),
    )?;
    for pose in &p.object_poses {
        if pose.name.is_empty() {
            return Err(Issue::new(
                topics::PRIVILEGED,
                Some(step),
                "an object pose has an empty name",
            ));
        }
        let what = format!("pose of object `{}`", pose.name);
        non_finite(
            topics::PRIVILEGED,
            step,
            &what,
            finite_all(pose.position.iter().chain(&pose.orientation)),
        )?;
    }
    Ok(())
}

/// Everything a file of episodes promises about one episode.
pub(crate) fn check_episode(episode: &Episode) -> Result<(), Issue> {
    check_episode_meta(&episode.meta)?;
    if episode.steps.is_empty() {
        return Err(Issue::new(
            topics::EPISODE_BEGIN,
            None,
            "episode has no steps",
        ));
    }
    let mut previous_time = None;
    for (i, step) in episode.steps.iter().enumerate() {
        check_observation(&episode.meta.sensors, i, &step.observation, previous_time)?;
        non_finite(
            topics::ACTION,
            i,
            "action",
            finite_all(&step.action.to_vector()),
        )?;
        previous_time = Some(step.observation.time_s);
    }
    Ok(())
}

/// Everything a file of pose sequences promises about one sequence.
pub(crate) fn check_pose_sequence(seq: &PoseSequence) -> Result<(), Issue> {
    check_pose_meta(&seq.meta)?;
    if seq.samples.is_empty() {
        return Err(Issue::new(
            topics::SEQUENCE_BEGIN,
            None,
            "pose sequence has no samples",
        ));
    }
    let mut previous_time = None;
    for (i, s) in seq.samples.iter().enumerate() {
        check_time(topics::POSE_LABEL, i, s.time_s, previous_time)?;
        check_tactile_frame(&seq.meta.tactile, i, &s.tactile)?;
        non_finite(
            topics::POSE_LABEL,
            i,
            "in-hand pose label",
            finite_all(&s.in_hand_pose),
        )?;
        previous_time = Some(s.time_s);
    }
    Ok(())
}
