//! The training data set: recorded episodes turned into windows of `To` observations and `H`
//! actions (Diffusion Policy's sampler, [`windows`]), split by episode, with the min–max
//! [`Normalizer`] fitted on the training episodes.
//!
//! Memory: every observation is kept once, and only the streams the config reads
//! ([`InputSpec`]) — for the dual-branch encoder not even the tactile images, only the frozen
//! estimator's `[T̂; c]` (7 numbers); windows are (episode, start) pairs. At paper size an
//! observation of PoCoDP3 takes 10.1 kB (512 × 3 points 6.1 kB, 2 × 121 markers × 4 values
//! 3.9 kB, state, action, `[T̂; c]`), so 200 episodes of 150 steps take about 300 MB; the DP
//! baseline's two 84×84 RGB views add 42 kB per observation (8-bit), 1.3 GB for the same set.

use std::path::{Path, PathBuf};

use poco_data::{ACTION_DIM, EpisodeReader};

const _: () = assert!(
    poco_data::STATE_DIM == ACTION_DIM,
    "rotation_floor indexes the robot state with the action layout"
);

use crate::config::PolicyConfig;
use crate::error::{EvalError, Result};
use poco_tactile::{POSE_INPUT_DIM, PoseFrontEnd};

// What a policy reads from an observation, and its batches and normaliser, live with the policy
// (poco-policy's `inputs`), so inference never goes through the training data set; re-exported
// here beside the data set that fills them.
pub use poco_policy::inputs::relative;
pub use poco_policy::inputs::windows;
pub use poco_policy::inputs::{AffineNormalizer, Normalizer, RANGE_EPS};
pub use poco_policy::inputs::{Batch, ObsBatch, StepView};
pub use poco_policy::inputs::{
    InputSpec, PRIVILEGED_DIM, StepInputs, privileged_vector, quantize_unit,
};
pub use poco_policy::inputs::{Window, episode_windows, split_episodes};

/// One episode of the data set.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeInfo {
    /// Index of its first observation in the columns.
    pub first: usize,
    /// Steps.
    pub len: usize,
    /// The seed it was recorded with.
    pub seed: u64,
    /// Whether the task succeeded.
    pub success: bool,
}

/// Every observation's streams, column by column.
#[derive(Clone, Debug, Default)]
struct Columns {
    points: Vec<f32>,
    state: Vec<f32>,
    markers: Vec<f32>,
    pose_input: Vec<f32>,
    tactile: Vec<u8>,
    rgb: Vec<u8>,
    actions: Vec<f32>,
}

/// Windows over the episodes of one MCAP file, for one policy config.
#[derive(Clone, Debug)]
pub struct Dataset {
    file: PathBuf,
    spec: InputSpec,
    obs_steps: usize,
    horizon: usize,
    pose: bool,
    relative: bool,
    episodes: Vec<EpisodeInfo>,
    train_episodes: Vec<usize>,
    val_episodes: Vec<usize>,
    train_windows: Vec<Window>,
    val_windows: Vec<Window>,
    normalizer: Normalizer,
    columns: Columns,
}

impl Dataset {
    /// Reads `path` (checking it), keeps what `config` needs, splits by episode
    /// (`training.val_fraction`, `training.split_seed`) and fits the normaliser on the training
    /// episodes. The dual-branch encoder needs its `pose` front end (the frozen estimator and
    /// gate) to turn tactile images into `[T̂; c]`. `progress(done, total)` is called after each
    /// episode.
    pub fn load(
        path: impl AsRef<Path>,
        config: &PolicyConfig,
        pose: Option<&PoseFrontEnd>,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<Self> {
        let path = path.as_ref();
        let dual = config.needs_pose_front_end();
        if dual && pose.is_none() {
            return Err(EvalError::config(
                "tactile.encoder",
                "\"dual_branch\" needs the trained pose estimator: pass --pose DIR \
                 (written by `poco train-pose`)",
            ));
        }
        let reader = EpisodeReader::open(path)?;
        let total = reader.episode_count();
        let mut spec: Option<InputSpec> = None;
        let mut columns = Columns::default();
        let mut episodes = Vec::new();
        let mut observations = 0usize;
        for (index, episode) in reader.enumerate() {
            let episode = episode?;
            let settings = &episode.meta.sensors;
            let spec = match &spec {
                Some(s) => s,
                None => {
                    let s = InputSpec::new(config, &settings.tactile);
                    check_settings(path, config, settings, &s, pose)?;
                    spec.insert(s)
                }
            };
            let mut tactile = Vec::new();
            for (step_index, step) in episode.steps.iter().enumerate() {
                let inputs = StepInputs::extract(&step.observation, spec).map_err(|e| {
                    EvalError::data(path, format!("episode {index} step {step_index}: {e}"))
                })?;
                columns.points.extend_from_slice(&inputs.points);
                columns.state.extend_from_slice(&inputs.state);
                columns.markers.extend_from_slice(&inputs.markers);
                if dual {
                    tactile.extend_from_slice(&inputs.tactile);
                } else {
                    columns.tactile.extend_from_slice(&inputs.tactile);
                }
                columns.rgb.extend_from_slice(&inputs.rgb);
                let action = step.action.to_vector();
                if let Some(i) = action.iter().position(|v| !v.is_finite()) {
                    return Err(EvalError::data(
                        path,
                        format!(
                            "episode {index} step {step_index}: action value {i} is not finite"
                        ),
                    ));
                }
                let robot = step.observation.state.to_vector();
                for (what, values) in [("action", &action), ("robot state", &robot)] {
                    if let Some(problem) = out_of_bounds(values) {
                        return Err(EvalError::data(
                            path,
                            format!("episode {index} step {step_index}: {what} {problem}"),
                        ));
                    }
                }
                if let Some(i) = inputs
                    .points
                    .iter()
                    .position(|v| v.abs() > MAX_COORDINATE_M)
                {
                    return Err(EvalError::data(
                        path,
                        format!(
                            "episode {index} step {step_index}: point value {i} is {} (beyond \
                             ±{MAX_COORDINATE_M} m: not a workspace coordinate)",
                            inputs.points[i]
                        ),
                    ));
                }
                columns.actions.extend_from_slice(&action);
            }
            if let Some(front) = pose.filter(|_| dual) {
                columns
                    .pose_input
                    .extend(front.pose_inputs_u8(&tactile, episode.steps.len())?);
            }
            episodes.push(EpisodeInfo {
                first: observations,
                len: episode.steps.len(),
                seed: episode.meta.seed,
                success: episode.meta.success,
            });
            observations += episode.steps.len();
            progress(index + 1, total);
        }
        let Some(spec) = spec else {
            return Err(EvalError::data(path, "the file holds no episodes"));
        };
        let t = &config.training;
        let (train_episodes, val_episodes) =
            split_episodes(episodes.len(), t.val_fraction, t.split_seed);
        let h = &config.horizon;
        let windows_of = |list: &[usize]| -> Vec<Window> {
            list.iter()
                .flat_map(|&e| {
                    episode_windows(
                        e,
                        episodes[e].len,
                        h.prediction,
                        h.obs_steps - 1,
                        h.action_steps - 1,
                    )
                })
                .collect()
        };
        let train_windows = windows_of(&train_episodes);
        let val_windows = windows_of(&val_episodes);
        if train_windows.is_empty() {
            return Err(EvalError::data(
                path,
                format!(
                    "no training window: the {} training episodes are shorter than H − (To − 1) \
                     − (Ta − 1) = {} steps",
                    train_episodes.len(),
                    h.prediction as isize - h.obs_steps as isize - h.action_steps as isize + 2
                ),
            ));
        }
        let normalizer = fit_normalizer(
            &spec,
            &columns,
            &episodes,
            &train_episodes,
            t.rotation_min_range,
        )?;
        let mut dataset = Self {
            file: path.to_path_buf(),
            obs_steps: h.obs_steps,
            horizon: h.prediction,
            pose: dual,
            relative: config.action.is_relative(),
            spec,
            episodes,
            train_episodes,
            val_episodes,
            train_windows,
            val_windows,
            normalizer,
            columns,
        };
        if dataset.relative {
            // Relative chunks: one min–max map per (chunk index, dimension), fitted on every
            // training window's chunk.
            let mut chunks =
                Vec::with_capacity(dataset.train_windows.len() * dataset.horizon * ACTION_DIM);
            for w in &dataset.train_windows {
                chunks.extend(dataset.chunk(w)?);
            }
            let floor = rotation_floor(t.rotation_min_range).repeat(dataset.horizon);
            dataset.normalizer.action = AffineNormalizer::fit_with_min_range(
                "relative action chunks",
                &chunks,
                dataset.horizon * ACTION_DIM,
                &floor,
            )?;
        }
        Ok(dataset)
    }

    /// The data file.
    pub fn file(&self) -> &Path {
        &self.file
    }

    /// What is read from each observation.
    pub fn spec(&self) -> &InputSpec {
        &self.spec
    }

    /// Every episode.
    pub fn episodes(&self) -> &[EpisodeInfo] {
        &self.episodes
    }

    /// Indices of the training episodes.
    pub fn train_episodes(&self) -> &[usize] {
        &self.train_episodes
    }

    /// Indices of the validation episodes.
    pub fn val_episodes(&self) -> &[usize] {
        &self.val_episodes
    }

    /// Training windows.
    pub fn train_windows(&self) -> &[Window] {
        &self.train_windows
    }

    /// Validation windows.
    pub fn val_windows(&self) -> &[Window] {
        &self.val_windows
    }

    /// The normaliser fitted on the training episodes.
    pub fn normalizer(&self) -> &Normalizer {
        &self.normalizer
    }

    /// Observations held.
    pub fn observations(&self) -> usize {
        self.columns.state.len() / self.spec.state_dim()
    }

    /// Bytes held by the columns.
    pub fn memory_bytes(&self) -> usize {
        let c = &self.columns;
        4 * (c.points.len()
            + c.state.len()
            + c.markers.len()
            + c.pose_input.len()
            + c.actions.len())
            + c.tactile.len()
            + c.rgb.len()
    }

    /// The streams of observation `i` (global index).
    fn view(&self, i: usize) -> StepView<'_> {
        let c = &self.columns;
        let s = &self.spec;
        let pose_len = if self.pose { POSE_INPUT_DIM } else { 0 };
        let tactile_len = if self.pose { 0 } else { s.tactile_len() };
        StepView {
            points: row(&c.points, i, s.point_len()),
            state: row(&c.state, i, s.state_dim()),
            markers: row(&c.markers, i, s.marker_len()),
            pose_input: row(&c.pose_input, i, pose_len),
            tactile: if tactile_len == 0 {
                &[]
            } else {
                &c.tactile[i * tactile_len..(i + 1) * tactile_len]
            },
            rgb: if s.rgb_len() == 0 {
                &[]
            } else {
                &c.rgb[i * s.rgb_len()..(i + 1) * s.rgb_len()]
            },
        }
    }

    /// The windows as one training batch, normalised with `normalizer` (the data set's own, or
    /// a checkpoint's when resuming).
    pub fn batch(&self, windows: &[Window], normalizer: &Normalizer) -> Result<Batch> {
        let b = windows.len();
        let mut views = Vec::with_capacity(b * self.obs_steps);
        let mut actions = Vec::with_capacity(b * self.horizon * ACTION_DIM);
        for w in windows {
            let e = self.episode_of(w)?;
            for k in 0..self.obs_steps {
                views.push(self.view(e.first + w.step(k, e.len)));
            }
            actions.extend(self.chunk(w)?);
        }
        normalizer.action.normalize_in_place(&mut actions);
        let obs = ObsBatch::build(&views, b, self.obs_steps, &self.spec, normalizer, self.pose)?;
        Ok(Batch {
            obs,
            actions: poco_tensor::Tensor::from_vec(actions, &[b, self.horizon, ACTION_DIM])?,
        })
    }

    fn episode_of(&self, w: &Window) -> Result<&EpisodeInfo> {
        self.episodes
            .get(w.episode)
            .ok_or_else(|| EvalError::Input {
                what: "window",
                message: format!("episode {} does not exist", w.episode),
            })
    }

    /// The unnormalised action chunk of a window (`[H·ACTION_DIM]`): absolute, or relative to
    /// the TCP pose of the window's newest observation (`action.representation`).
    pub fn chunk(&self, w: &Window) -> Result<Vec<f32>> {
        let e = self.episode_of(w)?;
        let mut out = Vec::with_capacity(self.horizon * ACTION_DIM);
        for k in 0..self.horizon {
            let i = e.first + w.step(k, e.len);
            out.extend_from_slice(&self.columns.actions[i * ACTION_DIM..(i + 1) * ACTION_DIM]);
        }
        if self.relative {
            let i = e.first + w.step(self.obs_steps - 1, e.len);
            let d = self.spec.state_dim();
            relative::to_relative(&mut out, &self.columns.state[i * d..(i + 1) * d])?;
        }
        Ok(out)
    }

    /// Whether chunks are relative to the newest observation's TCP pose.
    pub fn relative_actions(&self) -> bool {
        self.relative
    }

    /// The raw (unnormalised) action of observation `step` of episode `episode`.
    pub fn action(&self, episode: usize, step: usize) -> Option<[f32; ACTION_DIM]> {
        let e = self.episodes.get(episode)?;
        if step >= e.len {
            return None;
        }
        let i = (e.first + step) * ACTION_DIM;
        let mut a = [0.0; ACTION_DIM];
        a.copy_from_slice(&self.columns.actions[i..i + ACTION_DIM]);
        Some(a)
    }
}

/// Row `i` of a column with `len` values per row (empty when `len` is 0).
fn row(column: &[f32], i: usize, len: usize) -> &[f32] {
    if len == 0 {
        &[]
    } else {
        &column[i * len..(i + 1) * len]
    }
}

/// Checks that the file's sensors give what the config reads.
fn check_settings(
    path: &Path,
    config: &PolicyConfig,
    settings: &poco_data::SensorSettings,
    spec: &InputSpec,
    pose: Option<&PoseFrontEnd>,
) -> Result<()> {
    let fail = |message: String| Err(EvalError::data(path, message));
    if let Some(np) = spec.points {
        if settings.num_points != np {
            return fail(format!(
                "clouds have {} points but point_cloud.points = {np}; record with \
                 `poco collect --points {np}` or change the config",
                settings.num_points
            ));
        }
        if spec.point_channels == 6 && !settings.point_colors {
            return fail("point_cloud.color = true but the clouds have no colours".into());
        }
    }
    if let Some(s) = spec.tactile_image {
        let t = &settings.tactile;
        if t.image_width != s || t.image_height != s {
            return fail(format!(
                "tactile images are {}×{} but tactile.image_size = {s}; record with \
                 `poco collect --tactile-size {s}`",
                t.image_width, t.image_height
            ));
        }
        if let Some(front) = pose
            && config.needs_pose_front_end()
            && front.image_size() != s
        {
            return Err(EvalError::checkpoint(
                front.dir(),
                format!(
                    "the pose estimator takes {0}×{0} images, the data has {s}×{s}",
                    front.image_size()
                ),
            ));
        }
    }
    for camera in &spec.cameras {
        let (name, res) = match camera {
            crate::config::Camera::Front => ("front", settings.rgb_front),
            crate::config::Camera::Wrist => ("wrist", settings.rgb_wrist),
        };
        match res {
            None => {
                return fail(format!(
                    "image.cameras names the {name} camera but the file has no {name} images; \
                     record with `poco collect --camera-size {}`",
                    spec.camera_size
                ));
            }
            Some(r) if r.width != spec.camera_size || r.height != spec.camera_size => {
                return fail(format!(
                    "{name} images are {}×{} but image.image_size = {}",
                    r.width, r.height, spec.camera_size
                ));
            }
            Some(_) => {}
        }
    }
    Ok(())
}

/// The largest coordinate (metres, any axis) a demonstration may hold: a UR5 reaches 0.85 m, so
/// anything beyond 100 m is corrupt data, not a pose.
pub const MAX_COORDINATE_M: f32 = 100.0;

/// Why an action or robot-state vector (both `[position 3, 6-D rotation 6, gripper 1]`) is
/// out of its physical bounds, or `None`: positions within ±[`MAX_COORDINATE_M`], rotation
/// entries (entries of a rotation matrix) and the gripper (a command in [0, 1] or an opening in
/// metres) within ±1 up to rounding. The bounds catch corruption (an action of 3e38 would
/// otherwise become a normaliser scale of 1e-38), not implausible but valid demonstrations.
pub fn out_of_bounds(v: &[f32; ACTION_DIM]) -> Option<String> {
    let fields: [(&str, std::ops::Range<usize>, f32, f32); 3] = [
        ("position", 0..3, -MAX_COORDINATE_M, MAX_COORDINATE_M),
        ("6-D rotation", 3..9, -1.001, 1.001),
        ("gripper", 9..10, -1.001, 1.001),
    ];
    for (name, range, lo, hi) in fields {
        for i in range {
            if !(lo..=hi).contains(&v[i]) {
                return Some(format!(
                    "value {i} ({name}) is {} — outside [{lo}, {hi}]",
                    v[i]
                ));
            }
        }
    }
    None
}

/// The normaliser's range floor per action / robot-state dimension: `rotation_min_range` on
/// the six 6-D rotation entries (indices 3–8 of both layouts), none on positions and the gripper.
pub fn rotation_floor(rotation_min_range: f32) -> [f32; ACTION_DIM] {
    let mut floor = [0.0; ACTION_DIM];
    floor[3..9].fill(rotation_min_range);
    floor
}

/// Fits the action, state and point normalisers on the training episodes; the rotation entries
/// of actions and robot states get a range floor of `rotation_min_range` ([`rotation_floor`]).
fn fit_normalizer(
    spec: &InputSpec,
    columns: &Columns,
    episodes: &[EpisodeInfo],
    train: &[usize],
    rotation_min_range: f32,
) -> Result<Normalizer> {
    let gather = |column: &[f32], per_obs: usize| -> Vec<f32> {
        let mut out = Vec::new();
        for &e in train {
            let ep = &episodes[e];
            out.extend_from_slice(&column[ep.first * per_obs..(ep.first + ep.len) * per_obs]);
        }
        out
    };
    let floor = rotation_floor(rotation_min_range);
    Ok(Normalizer {
        action: AffineNormalizer::fit_with_min_range(
            "actions",
            &gather(&columns.actions, ACTION_DIM),
            ACTION_DIM,
            &floor,
        )?,
        state: if spec.privileged {
            // Robot state: the rotation floor; the privileged block: its floored ranges.
            let mut state_floor = floor.to_vec();
            state_floor.extend(poco_policy::inputs::privileged_min_range());
            AffineNormalizer::fit_with_min_range(
                "robot and privileged states",
                &gather(&columns.state, spec.state_dim()),
                spec.state_dim(),
                &state_floor,
            )?
        } else {
            AffineNormalizer::fit_with_min_range(
                "robot states",
                &gather(&columns.state, spec.state_dim()),
                spec.state_dim(),
                &floor,
            )?
        },
        points: if spec.points.is_some() {
            Some(AffineNormalizer::fit(
                "point clouds",
                &gather(&columns.points, spec.point_len()),
                spec.point_channels,
            )?)
        } else {
            None
        },
    })
}

#[cfg(test)]
mod tests;
