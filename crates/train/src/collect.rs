//! Demonstrations and pose-estimator data from the simulator, written as MCAP (`poco collect`,
//! `poco collect-pose`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Serialize;

use poco_data::{
    CameraResolution, Episode, EpisodeMeta, EpisodeWriter, PoseSequence, PoseSequenceMeta,
    PoseSequenceWriter, SensorSettings, Step,
};
use poco_sim::camera::CameraConfig;
use poco_sim::pose_data::{PoseCollection, collect_pose_sequences};
use poco_sim::{ActionNoise, Env, EnvConfig, Expert, InHandKnowledge, ScriptedExpert, SimEnv};

use crate::config::Camera;
// What a policy needs rendered is the policy's; re-exported for `poco collect`.
use crate::error::{EvalError, Result};
use crate::progress::{Progress, ProgressMode};
pub use poco_policy::sensors::{SensorSizes, env_config_for};

/// The scripted experts `--expert` can name.
pub const EXPERT_NAMES: [&str; 2] = ["scripted", "scripted-nominal"];

/// The sensor settings every episode recorded in `env` carries.
fn sensor_settings(env: &EnvConfig) -> SensorSettings {
    let res = |c: &Option<CameraConfig>| {
        c.as_ref().map(|c| CameraResolution {
            width: c.width,
            height: c.height,
        })
    };
    SensorSettings {
        num_points: env.num_points,
        point_colors: false,
        rgb_front: res(&env.rgb_front),
        rgb_wrist: res(&env.rgb_wrist),
        tactile: env.tactile.spec(),
        // The simulator has no force/torque sensor.
        wrench: false,
    }
}

/// What `poco collect` does.
#[derive(Clone, Debug)]
pub struct CollectOptions {
    /// Task name.
    pub task: String,
    /// Successful episodes wanted.
    pub episodes: usize,
    /// First seed; attempt k uses `seed + k`.
    pub seed: u64,
    /// Expert name (one of [`EXPERT_NAMES`]).
    pub expert: String,
    /// Sensor sizes.
    pub sizes: SensorSizes,
    /// Attempts at most (failed episodes are dropped); default 3 × episodes.
    pub max_attempts: usize,
    /// Output file.
    pub out: PathBuf,
    /// DART-style perturbation of the executed commands (`None`: execute the expert's own).
    pub action_noise: Option<ActionNoiseSpec>,
}

/// Settings of the executed-command perturbation of `poco collect --action-noise-mm`
/// ([`ActionNoise`]: the environment executes the expert's command plus a correlated TCP offset,
/// the file records the clean command).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ActionNoiseSpec {
    /// Stationary standard deviation of the TCP-target offset per axis, metres.
    pub position_std: f32,
    /// Correlation time of the offset, control steps.
    pub correlation_steps: f32,
}

impl ActionNoiseSpec {
    /// Checks the settings: finite, deviation ≥ 0 and ≤ 2 cm, correlation time in [1, 1000].
    pub fn validate(&self) -> Result<()> {
        if !self.position_std.is_finite() || !(0.0..=0.02).contains(&self.position_std) {
            return Err(EvalError::Input {
                what: "--action-noise-mm",
                message: format!("{} mm is outside [0, 20] mm", self.position_std * 1000.0),
            });
        }
        if !self.correlation_steps.is_finite() || !(1.0..=1000.0).contains(&self.correlation_steps)
        {
            return Err(EvalError::Input {
                what: "--noise-correlation",
                message: format!(
                    "{} control steps is outside [1, 1000]",
                    self.correlation_steps
                ),
            });
        }
        Ok(())
    }
}

/// What `poco collect` did.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CollectReport {
    /// The file written.
    pub file: PathBuf,
    /// Task.
    pub task: String,
    /// Expert.
    pub expert: String,
    /// Episodes kept (successful).
    pub kept: usize,
    /// Episodes that failed and were dropped.
    pub failed: usize,
    /// Seeds of the failed episodes.
    pub failed_seeds: Vec<u64>,
    /// Steps written.
    pub steps: usize,
    /// File size, bytes.
    pub bytes: u64,
    /// Wall time, seconds.
    pub seconds: f64,
}

/// The scripted expert for the task `env` was last reset to.
pub fn scripted_expert(env: &SimEnv, knowledge: InHandKnowledge) -> Result<ScriptedExpert> {
    let plan = env
        .layout()
        .map(|l| l.plan.clone())
        .ok_or_else(|| EvalError::Input {
            what: "simulator",
            message: "no task layout after reset".into(),
        })?;
    Ok(ScriptedExpert::new(plan, knowledge))
}

fn expert_knowledge(name: &str) -> Result<InHandKnowledge> {
    match name {
        "scripted" => Ok(InHandKnowledge::Measured),
        "scripted-nominal" => Ok(InHandKnowledge::Nominal),
        other => Err(EvalError::Input {
            what: "--expert",
            message: format!(
                "unknown expert `{other}`; allowed: {}",
                EXPERT_NAMES.join(", ")
            ),
        }),
    }
}

/// Runs one expert episode from `seed` and records it.
///
/// With `noise`, the environment executes each free-motion command (reach, descend, lift,
/// carry, retract) perturbed by an [`ActionNoise`] seeded by `seed`, and the episode records
/// the expert's clean command (DART-style recoveries).
pub fn record_episode(
    env: &mut SimEnv,
    seed: u64,
    expert_name: &str,
    noise: Option<&ActionNoiseSpec>,
) -> Result<Episode> {
    let knowledge = expert_knowledge(expert_name)?;
    let mut obs = env.reset(seed)?;
    let mut expert = scripted_expert(env, knowledge)?;
    let mut perturbation =
        noise.map(|n| ActionNoise::new(n.position_std, n.correlation_steps, seed));
    let mut steps = Vec::new();
    let success = loop {
        // The phase that computes this command (`act` may move to the next one).
        let free_motion = expert.in_free_motion();
        let action = expert.act(&obs);
        // Perturb free motions only (the contact phases execute the clean command; see
        // `ActionNoise`); the process advances every step either way.
        let executed = match perturbation.as_mut() {
            Some(p) if free_motion => p.perturb(&action),
            Some(p) => {
                p.perturb(&action);
                action
            }
            None => action,
        };
        let (next, info) = env.step(&executed)?;
        steps.push(Step {
            observation: std::mem::replace(&mut obs, next),
            action,
        });
        if info.done {
            break info.success;
        }
    };
    let config = env.config().clone();
    let mut extra = BTreeMap::new();
    extra.insert(
        "tactile_noise_std".into(),
        config.tactile.noise_std.to_string(),
    );
    extra.insert("physics_hz".into(), config.physics.physics_hz.to_string());
    if let Some(n) = noise {
        extra.insert("action_noise_std_m".into(), n.position_std.to_string());
        extra.insert(
            "action_noise_correlation_steps".into(),
            n.correlation_steps.to_string(),
        );
    }
    Ok(Episode {
        meta: EpisodeMeta {
            task: env.task().name().to_string(),
            seed,
            success,
            control_rate_hz: f64::from(config.control_hz),
            expert: expert_name.to_string(),
            sensors: sensor_settings(&config),
            extra,
        },
        steps,
    })
}

/// Refuses a first seed whose `count` consecutive seeds would pass `u64::MAX` (they would wrap
/// around to 0 and repeat the training seeds).
fn check_seed_range(seed: u64, count: usize) -> Result<()> {
    if seed.checked_add(count as u64).is_none() {
        return Err(EvalError::Input {
            what: "--seed",
            message: format!(
                "{seed} + {count} attempts passes the largest seed, {}",
                u64::MAX
            ),
        });
    }
    Ok(())
}

/// Refuses an output path that is a directory before any work is done.
fn check_out_file(out: &Path) -> Result<()> {
    if out.is_dir() {
        return Err(EvalError::Input {
            what: "--out",
            message: format!(
                "{} is a directory; give a file path (FILE.mcap)",
                out.display()
            ),
        });
    }
    Ok(())
}

/// Collects `options.episodes` successful demonstrations into `options.out`.
pub fn collect(options: &CollectOptions, mode: ProgressMode) -> Result<CollectReport> {
    expert_knowledge(&options.expert)?;
    if let Some(n) = &options.action_noise {
        n.validate()?;
    }
    if options.episodes == 0 {
        return Err(EvalError::Input {
            what: "--episodes",
            message: "must be at least 1".into(),
        });
    }
    if options.max_attempts < options.episodes {
        return Err(EvalError::Input {
            what: "--max-attempts",
            message: format!(
                "{} attempts cannot record {} episodes; give at least as many attempts as episodes",
                options.max_attempts, options.episodes
            ),
        });
    }
    check_seed_range(options.seed, options.max_attempts)?;
    check_out_file(&options.out)?;
    let started = std::time::Instant::now();
    let mut env = SimEnv::new(&options.task, options.sizes.env_config())?;
    if let Some(dir) = options.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| EvalError::io(dir, "create", e))?;
    }
    // One writer per data file: a second collect into it is refused while this one runs.
    let _lock = crate::train::RunLock::acquire_for_file(&options.out)?;
    let mut writer = EpisodeWriter::create(&options.out)?;
    let mut progress = Progress::new(mode, "collect", options.episodes as u64);
    let (mut kept, mut steps) = (0usize, 0usize);
    let mut failed_seeds = Vec::new();
    let mut attempt = 0usize;
    while kept < options.episodes && attempt < options.max_attempts {
        let seed = options.seed + attempt as u64;
        attempt += 1;
        let episode = record_episode(
            &mut env,
            seed,
            &options.expert,
            options.action_noise.as_ref(),
        )?;
        if episode.meta.success {
            writer.write_episode(&episode)?;
            kept += 1;
            steps += episode.steps.len();
        } else {
            failed_seeds.push(seed);
        }
        progress.set(
            kept as u64,
            &format!("{} failed, seed {seed}", failed_seeds.len()),
        );
    }
    if kept == 0 {
        return Err(EvalError::Input {
            what: "poco collect",
            message: format!(
                "the {} expert failed all {attempt} episodes on {}; nothing written",
                options.expert, options.task
            ),
        });
    }
    let report = writer.finish()?;
    progress.finish(&format!("{kept} kept, {} failed", failed_seeds.len()));
    Ok(CollectReport {
        file: report.path,
        task: options.task.clone(),
        expert: options.expert.clone(),
        kept,
        failed: failed_seeds.len(),
        failed_seeds,
        steps,
        bytes: report.bytes,
        seconds: started.elapsed().as_secs_f64(),
    })
}

/// What `poco collect-pose` does.
#[derive(Clone, Debug)]
pub struct CollectPoseOptions {
    /// Task (and so object).
    pub task: String,
    /// Sequences (grasps) to record.
    pub sequences: usize,
    /// First seed.
    pub seed: u64,
    /// Tactile image size.
    pub tactile_size: usize,
    /// Seconds per grasp (paper: 10).
    pub seconds_per_grasp: f32,
    /// Output file.
    pub out: PathBuf,
}

/// What `poco collect-pose` did.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CollectPoseReport {
    /// The file written.
    pub file: PathBuf,
    /// Sequences written.
    pub sequences: usize,
    /// Samples written.
    pub samples: usize,
    /// Samples with both fingers in contact.
    pub in_contact: usize,
    /// File size, bytes.
    pub bytes: u64,
    /// Wall time, seconds.
    pub seconds: f64,
}

/// Records pose-estimator data: randomised grasps, shaking, re-grasps (paper Sec. IV-A).
pub fn collect_pose(options: &CollectPoseOptions, mode: ProgressMode) -> Result<CollectPoseReport> {
    if options.sequences == 0 {
        return Err(EvalError::Input {
            what: "--sequences",
            message: "must be at least 1".into(),
        });
    }
    if !(options.seconds_per_grasp.is_finite() && options.seconds_per_grasp > 0.0) {
        return Err(EvalError::Input {
            what: "--seconds",
            message: format!("must be > 0, got {}", options.seconds_per_grasp),
        });
    }
    check_seed_range(options.seed, options.sequences)?;
    check_out_file(&options.out)?;
    let started = std::time::Instant::now();
    let sizes = SensorSizes {
        points: 64,
        tactile_size: options.tactile_size,
        camera_size: None,
    };
    let env_config = sizes.env_config();
    let mut env = SimEnv::new(&options.task, env_config.clone())?;
    let settings = PoseCollection {
        regrasp_period_s: options.seconds_per_grasp,
        ..PoseCollection::default()
    };
    let _lock = crate::train::RunLock::acquire_for_file(&options.out)?;
    let mut writer = PoseSequenceWriter::create(&options.out)?;
    let mut progress = Progress::new(mode, "collect-pose", options.sequences as u64);
    let (mut samples, mut in_contact) = (0usize, 0usize);
    for k in 0..options.sequences {
        let seed = options.seed + k as u64;
        let mut recorded = collect_pose_sequences(&mut env, seed, 1, &settings)?;
        let Some(sequence) = recorded.pop() else {
            continue;
        };
        let object = env
            .layout()
            .and_then(|l| l.bodies.iter().find(|b| b.body == l.target))
            .map(|b| b.name.clone())
            .unwrap_or_else(|| "object".into());
        samples += sequence.len();
        in_contact += sequence
            .iter()
            .filter(|s| s.finger_contact[0] && s.finger_contact[1])
            .count();
        let mut extra = BTreeMap::new();
        extra.insert(
            "regrasp_period_s".into(),
            settings.regrasp_period_s.to_string(),
        );
        extra.insert(
            "tactile_noise_std".into(),
            env_config.tactile.noise_std.to_string(),
        );
        writer.write_sequence(&PoseSequence {
            meta: PoseSequenceMeta {
                task: options.task.clone(),
                seed,
                object,
                sample_rate_hz: f64::from(env_config.control_hz),
                generator: "poco-sim pose_data (grasp, shake, re-grasp)".into(),
                tactile: env_config.tactile.spec(),
                extra,
            },
            samples: sequence,
        })?;
        progress.set(k as u64 + 1, &format!("{samples} samples"));
    }
    let report = writer.finish()?;
    progress.finish(&format!("{samples} samples, {in_contact} in contact"));
    Ok(CollectPoseReport {
        file: report.path,
        sequences: report.count,
        samples,
        in_contact,
        bytes: report.bytes,
        seconds: started.elapsed().as_secs_f64(),
    })
}

/// The file, checked to exist (for clear messages before long work).
pub fn existing_file(path: &Path, what: &str) -> Result<()> {
    if path.is_file() {
        Ok(())
    } else {
        Err(EvalError::data(path, format!("{what} not found")))
    }
}

/// The camera names of a config's image section.
pub fn camera_names(cameras: &[Camera]) -> Vec<&'static str> {
    cameras
        .iter()
        .map(|c| match c {
            Camera::Front => "front",
            Camera::Wrist => "wrist",
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small_env() -> SimEnv {
        let sizes = SensorSizes {
            points: 64,
            tactile_size: 32,
            camera_size: None,
        };
        SimEnv::new("plug-insert", sizes.env_config()).unwrap()
    }

    #[test]
    fn perturbed_episodes_record_the_clean_commands_of_another_trajectory() {
        let mut env = small_env();
        let clean = record_episode(&mut env, 3, "scripted", None).unwrap();
        let noise = ActionNoiseSpec {
            position_std: 0.003,
            correlation_steps: 5.0,
        };
        let noisy = record_episode(&mut env, 3, "scripted", Some(&noise)).unwrap();
        let again = record_episode(&mut env, 3, "scripted", Some(&noise)).unwrap();
        // Same seed and settings: the same episode.
        assert_eq!(noisy.steps.len(), again.steps.len());
        assert_eq!(noisy.steps[20].action, again.steps[20].action);
        // The perturbed run visits other states than the clean one…
        let moved = clean
            .steps
            .iter()
            .zip(&noisy.steps)
            .map(|(a, b)| {
                let (p, q) = (
                    a.observation.state.ee_position,
                    b.observation.state.ee_position,
                );
                ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
            })
            .fold(0.0f32, f32::max);
        assert!(moved > 1e-3, "largest TCP difference {moved} m");
        // …and records the expert's own commands there: replaying the recorded observations
        // through a fresh expert reproduces every recorded action exactly.
        let plan = {
            env.reset(3).unwrap();
            env.layout().unwrap().plan.clone()
        };
        let mut expert = ScriptedExpert::new(plan, InHandKnowledge::Measured);
        for (k, step) in noisy.steps.iter().enumerate() {
            assert_eq!(expert.act(&step.observation), step.action, "step {k}");
        }
        assert_eq!(noisy.meta.extra["action_noise_std_m"], "0.003");
        assert_eq!(noisy.meta.extra["action_noise_correlation_steps"], "5");
        assert!(!clean.meta.extra.contains_key("action_noise_std_m"));
    }

    #[test]
    fn bad_noise_settings_are_refused_by_name() {
        for (std, tau, key) in [
            (-0.001, 5.0, "--action-noise-mm"),
            (f32::NAN, 5.0, "--action-noise-mm"),
            (0.05, 5.0, "--action-noise-mm"),
            (0.001, 0.5, "--noise-correlation"),
            (0.001, f32::INFINITY, "--noise-correlation"),
        ] {
            let err = ActionNoiseSpec {
                position_std: std,
                correlation_steps: tau,
            }
            .validate()
            .unwrap_err()
            .to_string();
            assert!(err.contains(key), "{std} {tau}: {err}");
        }
    }
}
