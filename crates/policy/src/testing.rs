//! Helpers for poco-eval's tests and the end-to-end tests under `tests/`: temporary
//! directories, physically sane synthetic episodes, the list of shipped configs.

use std::path::{Path, PathBuf};

use poco_data::testing::{SyntheticSpec, synthetic_episode_with};
use poco_data::{ACTION_DIM, Episode, STATE_DIM};
use poco_tactile::SensorSpec;

/// A directory under the system's temporary directory, removed on drop (a
/// [`tempfile::TempDir`] whose name says which test made it).
pub struct TempDir(tempfile::TempDir);

impl TempDir {
    /// A fresh, empty directory whose name starts with `poco-eval-{label}-`.
    pub fn new(label: &str) -> Self {
        match tempfile::Builder::new()
            .prefix(&format!("poco-eval-{label}-"))
            .tempdir()
        {
            Ok(dir) => Self(dir),
            Err(e) => panic!("cannot create a temporary directory for {label}: {e}"),
        }
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        self.0.path()
    }
}

/// The sensor geometry of [`sane_episode`]: 16×16 tactile images (the contact gate's SSIM
/// window is 11 pixels), 3×4 markers on a 16×12 mm gel.
pub fn sane_sensor() -> SensorSpec {
    SensorSpec {
        gel_width_mm: 16.0,
        gel_height_mm: 12.0,
        image_width: 16,
        image_height: 16,
        marker_rows: 3,
        marker_cols: 4,
    }
}

/// A synthetic episode of `len` steps with `points` points per cloud and no cameras, whose
/// numbers are ordinary (poco-data's synthetic episodes carry awkward floats on purpose):
/// `state[0]` and `action[0]` hold the step index, the other values smooth functions of the
/// step and the seed, points in a 10 cm box. Successful.
pub fn sane_episode(seed: u64, len: usize, points: usize) -> Episode {
    sane_episode_with(seed, len, points, &sane_sensor())
}

/// [`sane_episode`] with another tactile sensor geometry (image size, marker grid).
pub fn sane_episode_with(seed: u64, len: usize, points: usize, sensor: &SensorSpec) -> Episode {
    let spec = SyntheticSpec {
        num_points: points,
        point_colors: false,
        cameras: None,
        tactile: sensor.clone(),
        wrench: false,
    };
    let mut episode = synthetic_episode_with(&spec, seed, len);
    episode.meta.success = true;
    episode.meta.task = "plug-insert".into();
    let phase = seed as f32 * 0.37;
    for (i, step) in episode.steps.iter_mut().enumerate() {
        let t = i as f32;
        let mut state = [0.0f32; STATE_DIM];
        let mut action = [0.0f32; ACTION_DIM];
        state[0] = t;
        action[0] = t;
        for (k, s) in state.iter_mut().enumerate().skip(1) {
            *s = (0.1 * t * k as f32 + phase).sin();
        }
        for (k, a) in action.iter_mut().enumerate().skip(1) {
            *a = (0.13 * t * k as f32 + phase).cos();
        }
        let o = &mut step.observation;
        o.state.ee_position.copy_from_slice(&state[..3]);
        o.state.ee_rotation_6d.copy_from_slice(&state[3..9]);
        o.state.gripper_opening = state[9];
        step.action = poco_data::Action::from_vector(&action);
        for (j, p) in o.point_cloud.points.iter_mut().enumerate() {
            let u = j as f32 + t * 0.01 + phase;
            *p = [0.1 * u.sin(), 0.1 * (1.3 * u).cos(), 0.05 * (0.7 * u).sin()];
        }
        o.privileged.in_hand_pose = [0.0; 6];
    }
    episode
}

/// Every `.toml` file of `configs/cpu/` and `configs/paper/` under `root` (the policy configs;
/// other folders hold other kinds of config), sorted.
pub fn config_files(root: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for sub in ["cpu", "paper"] {
        let Ok(entries) = std::fs::read_dir(root.join(sub)) else {
            continue;
        };
        for entry in entries.flatten() {
            let path = entry.path();
            if path.extension().is_some_and(|e| e == "toml") {
                out.push(path);
            }
        }
    }
    out.sort();
    out
}

/// A tiny PoCoDP3 for tests on [`sane_episode`] data: 8 points, 16×16 tactile images, features
/// of 16, a two-level U-Net `[16, 32]`, batch 4; `extra` (TOML) is appended, so a later table
/// overrides these keys' sections only where it names them.
pub fn tiny_config(extra: &str) -> crate::PolicyConfig {
    let text = format!("name = \"tiny\"\n{extra}\n{}", tiny_sections(extra));
    match crate::PolicyConfig::from_toml_str(&text) {
        Ok(c) => c,
        Err(e) => panic!("tiny config: {e}\n{text}"),
    }
}

/// The tiny config's sections, each left out when `extra` defines it.
fn tiny_sections(extra: &str) -> String {
    let sections = [
        (
            "[point_cloud]",
            "points = 8\nout_dim = 16\nwidths = [8, 16]\n",
        ),
        (
            "[tactile]",
            "image_size = 16\nresnet_width = 8\nfeature_dim = 16\nmarker_widths = [8, 16]\n\
             pose_head_hidden = 16\n",
        ),
        ("[state]", "hidden = 16\nout_dim = 16\n"),
        (
            "[denoiser]",
            "down_dims = [16, 32]\nkernel_size = 3\nstep_embed_dim = 16\n",
        ),
        (
            "[training]",
            "batch_size = 4\nepochs = 2\nwarmup_steps = 2\nval_fraction = 0.0\n",
        ),
        (
            "[pose_training]",
            "batch_size = 8\nepochs = 2\nval_fraction = 0.0\n",
        ),
    ];
    let mut out = String::new();
    for (header, body) in sections {
        if !extra.contains(header) {
            out.push_str(header);
            out.push('\n');
            out.push_str(body);
        }
    }
    out
}

/// Writes an untrained pose estimator (the architecture of `config.tactile`, weights from
/// `seed`) and a contact gate (reference: every pixel 0.5, threshold 0.9) into `dir`, so
/// dual-branch policies can be built in tests without training one.
pub fn untrained_pose_dir(
    config: &crate::PolicyConfig,
    dir: &Path,
    seed: u64,
) -> crate::Result<()> {
    let store = poco_tensor::ParamStore::new(seed);
    let estimator = poco_tactile::PoseEstimator::new(
        &store.root().pp("pose_estimator"),
        config.tactile.pose_estimator(),
    )?;
    estimator.save(dir)?;
    let s = config.tactile.image_size;
    let reference = poco_tactile::TactileImage::filled(s, s, 0.5);
    let gate = poco_tactile::ContactGate {
        left: poco_tactile::FingerGate::new(&reference, 0.9)?,
        right: poco_tactile::FingerGate::new(&reference, 0.9)?,
    };
    Ok(poco_tactile::save_gate(
        &dir.join(poco_tactile::GATE_FILE),
        &gate,
    )?)
}
