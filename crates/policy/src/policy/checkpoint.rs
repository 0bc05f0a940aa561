//! Run directories and checkpoints.
//!
//! ```text
//! RUN/config.toml                 the config the run trains (overrides applied)
//! RUN/run.json                    RunInfo: fingerprint, input spec, data file, parameter names
//! RUN/pose/                       copy of the frozen pose estimator and contact gate (dual branch)
//! RUN/checkpoints/latest          name of the newest complete checkpoint
//! RUN/checkpoints/step-00001234/  weights, ema, optimizer, normalizer (safetensors), state.json
//! RUN/metrics.jsonl, loss.png, summary.json   (written by training)
//! ```
//!
//! A checkpoint directory is written under a temporary name and renamed into place, then
//! `latest` is replaced atomically, then older checkpoints are removed: an interrupted write
//! leaves the previous checkpoint in charge.

use std::path::{Path, PathBuf};

use poco_tensor::{
    DeclaredTensor, ParamStore, load_tensors, load_tensors_checked, save_state, save_tensors,
};
use serde::{Deserialize, Serialize};

use super::Policy;
use crate::config::PolicyConfig;
use crate::error::{EvalError, Result};
use crate::inputs::{InputSpec, Normalizer};
use poco_tactile::{GATE_FILE, PoseFrontEnd};

/// The config file of a run.
pub const CONFIG_FILE: &str = "config.toml";
/// The run description.
pub const RUN_FILE: &str = "run.json";
/// The folder of checkpoints.
pub const CHECKPOINT_DIR: &str = "checkpoints";
/// The pointer to the newest checkpoint, inside [`CHECKPOINT_DIR`].
pub const LATEST_FILE: &str = "latest";
/// The frozen pose estimator's copy inside a run.
pub const POSE_DIR: &str = "pose";

const WEIGHTS: &str = "weights.safetensors";
const EMA: &str = "ema.safetensors";
const OPTIMIZER: &str = "optimizer.safetensors";
const NORMALIZER: &str = "normalizer.safetensors";
const STATE: &str = "state.json";
/// Per-file FNV-1a 64 checksums of a checkpoint (verified on load; older checkpoints without
/// it load unverified).
const CHECKSUMS: &str = "checksums.json";

/// Writes `CHECKSUMS` for every file of checkpoint directory `dir`.
fn write_checksums(dir: &Path) -> Result<()> {
    let mut sums = std::collections::BTreeMap::new();
    for name in [WEIGHTS, EMA, OPTIMIZER, NORMALIZER, STATE] {
        let file = dir.join(name);
        if file.is_file() {
            let bytes = std::fs::read(&file).map_err(io(&file, "read"))?;
            sums.insert(name, format!("{:016x}", crate::config::fnv1a(&bytes)));
        }
    }
    let json = serde_json::to_string_pretty(&sums)
        .map_err(|e| EvalError::checkpoint(dir, e.to_string()))?;
    write_atomic(&dir.join(CHECKSUMS), json.as_bytes())
}

/// Verifies checkpoint directory `dir` against its `CHECKSUMS` (if it has one): every listed
/// file that is present has its recorded checksum. A damaged file is named.
pub fn verify_checksums(dir: &Path) -> Result<()> {
    let list = dir.join(CHECKSUMS);
    let text = match std::fs::read_to_string(&list) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(EvalError::io(&list, "read", e)),
    };
    let sums: std::collections::BTreeMap<String, String> = serde_json::from_str(&text)
        .map_err(|e| EvalError::checkpoint(&list, format!("damaged: {e}")))?;
    for (name, expected) in &sums {
        if name.contains(['/', '\\']) || name.starts_with('.') {
            return Err(EvalError::checkpoint(
                &list,
                format!("bad file name `{name}`"),
            ));
        }
        let file = dir.join(name);
        // A file left out on purpose (a shipped model keeps only its EMA weights) is not
        // damage; the load that needs a missing file reports it.
        let bytes = match std::fs::read(&file) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(e) => return Err(EvalError::io(&file, "read", e)),
        };
        let actual = format!("{:016x}", crate::config::fnv1a(&bytes));
        if &actual != expected {
            return Err(EvalError::checkpoint(
                &file,
                format!("damaged: checksum {actual}, the checkpoint recorded {expected}"),
            ));
        }
    }
    Ok(())
}

/// One parameter's name and shape.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ParamRecord {
    /// Full dotted name.
    pub name: String,
    /// Shape.
    pub shape: Vec<usize>,
}

/// What `run.json` records about a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunInfo {
    /// poco version that wrote it.
    pub poco_version: String,
    /// The config's name.
    pub name: String,
    /// [`PolicyConfig::architecture_fingerprint`].
    pub fingerprint: String,
    /// What the policy reads from each observation.
    pub spec: InputSpec,
    /// The data file trained on.
    pub data_file: PathBuf,
    /// Whether `pose/` holds the frozen pose estimator.
    pub has_pose: bool,
    /// Every parameter and buffer of the policy.
    pub parameters: Vec<ParamRecord>,
    /// The architecture sections of the config trained (so a later mismatch can name the
    /// sections that differ even when `config.toml` itself was edited).
    #[serde(default)]
    pub architecture: serde_json::Value,
}

/// Where training stood when a checkpoint was written.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CheckpointState {
    /// Epochs completed (the next epoch to run, counted from 0).
    pub epoch: usize,
    /// Batches of epoch `epoch` already done (non-zero after an interruption mid-epoch).
    pub batch_in_epoch: usize,
    /// Optimiser steps taken.
    pub step: u64,
    /// State of the noise generator (xoshiro256** words and the cached normal).
    pub rng: ([u64; 4], Option<f64>),
    /// Training wall time so far, seconds.
    pub elapsed_s: f64,
    /// The last completed epoch's mean training loss.
    pub train_loss: Option<f32>,
    /// The last validation loss.
    pub val_loss: Option<f32>,
    /// Batches skipped so far for a non-finite loss or gradient
    /// (`training.skip_nonfinite_batches`); absent from the file while zero.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub skipped_batches: u64,
}

fn is_zero(v: &u64) -> bool {
    *v == 0
}

/// Which weights [`Policy::load_with`] takes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WeightsChoice {
    /// The exponential moving average (what Diffusion Policy evaluates), when the run keeps one.
    Ema,
    /// The weights as trained.
    Live,
}

fn io<'a>(path: &'a Path, action: &'static str) -> impl FnOnce(std::io::Error) -> EvalError + 'a {
    move |e| EvalError::io(path, action, e)
}

/// Writes `bytes` to `path` through a temporary file and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension(format!(
        "{}.tmp-{}",
        path.extension().and_then(|e| e.to_str()).unwrap_or(""),
        std::process::id()
    ));
    std::fs::write(&tmp, bytes).map_err(io(&tmp, "write"))?;
    std::fs::rename(&tmp, path).map_err(io(path, "rename into place"))
}

/// Reads a run's `run.json`.
pub fn read_run_info(run_dir: &Path) -> Result<RunInfo> {
    let path = run_dir.join(RUN_FILE);
    let text = std::fs::read_to_string(&path).map_err(|e| {
        EvalError::checkpoint(
            &path,
            format!("not a poco run directory (cannot read {RUN_FILE}: {e})"),
        )
    })?;
    serde_json::from_str(&text)
        .map_err(|e| EvalError::checkpoint(&path, format!("damaged run description: {e}")))
}

/// The newest complete checkpoint of a run.
pub fn latest_checkpoint(run_dir: &Path) -> Result<PathBuf> {
    let pointer = run_dir.join(CHECKPOINT_DIR).join(LATEST_FILE);
    let name = std::fs::read_to_string(&pointer).map_err(|e| {
        EvalError::checkpoint(&pointer, format!("no checkpoint in this run yet ({e})"))
    })?;
    let name = name.trim();
    if name.is_empty() || name.contains(['/', '\\']) || name.starts_with('.') {
        return Err(EvalError::checkpoint(
            &pointer,
            format!("damaged pointer `{name}`"),
        ));
    }
    let dir = run_dir.join(CHECKPOINT_DIR).join(name);
    if !dir.is_dir() {
        return Err(EvalError::checkpoint(
            &dir,
            "the checkpoint named by `latest` is missing",
        ));
    }
    Ok(dir)
}

/// The directory of checkpoint `name` of a run, checked.
pub fn named_checkpoint(run_dir: &Path, name: &str) -> Result<PathBuf> {
    let root = run_dir.join(CHECKPOINT_DIR);
    if name.is_empty() || name.contains(['/', '\\']) || name.starts_with('.') {
        return Err(EvalError::checkpoint(
            &root,
            format!("bad checkpoint name `{name}`"),
        ));
    }
    let dir = root.join(name);
    if !dir.is_dir() {
        let mut known: Vec<String> = std::fs::read_dir(&root)
            .map(|entries| {
                entries
                    .flatten()
                    .map(|e| e.file_name().to_string_lossy().to_string())
                    .filter(|n| n.starts_with("step-"))
                    .collect()
            })
            .unwrap_or_default();
        known.sort();
        return Err(EvalError::checkpoint(
            &dir,
            format!("no such checkpoint (the run has: {})", known.join(", ")),
        ));
    }
    Ok(dir)
}

fn parameter_records(store: &ParamStore) -> Vec<ParamRecord> {
    store
        .all()
        .iter()
        .map(|p| ParamRecord {
            name: p.name().to_string(),
            shape: p.shape().dims().to_vec(),
        })
        .collect()
}

/// Sets every parameter of `store` from `tensors` (extra names starting with `__` ignored),
/// failing — before changing anything — on a missing, unexpected or differently shaped tensor.
/// Loads `file` into `store`: every parameter present with its shape and finite, nothing else.
/// Names and shapes are checked on the file's header, before any tensor data is read, so a file
/// that claims other (or gigantic) tensors is refused without allocating for them.
fn load_named(store: &ParamStore, file: &Path) -> Result<()> {
    let params = store.all();
    let refuse = |mut problems: Vec<String>| {
        let n = problems.len();
        problems.truncate(4);
        EvalError::checkpoint(
            file,
            format!(
                "does not fit this policy ({n} problems: {}{}) — is it from another config?",
                problems.join("; "),
                if n > 4 { "; …" } else { "" }
            ),
        )
    };
    let tensors = load_tensors_checked(file, |declared: &[DeclaredTensor]| {
        let mut problems = Vec::new();
        for p in &params {
            match declared.iter().find(|d| d.name == p.name()) {
                None => problems.push(format!("`{}` missing", p.name())),
                Some(d) if d.shape.as_slice() != p.shape().dims() => problems.push(format!(
                    "`{}` is {:?} in the checkpoint, {:?} in this policy",
                    p.name(),
                    d.shape,
                    p.shape().dims()
                )),
                Some(_) => {}
            }
        }
        for d in declared {
            if !d.name.starts_with("__") && store.get(&d.name).is_none() {
                problems.push(format!("unexpected `{}`", d.name));
            }
        }
        if problems.is_empty() {
            Ok(())
        } else {
            Err(refuse(problems))
        }
    })?;
    let mut values = Vec::with_capacity(params.len());
    let mut problems = Vec::new();
    for p in &params {
        if let Some((_, t)) = tensors.iter().find(|(n, _)| n == p.name()) {
            if !t.all_finite() {
                problems.push(format!("`{}` holds non-finite values", p.name()));
            }
            values.push((p, t));
        }
    }
    if !problems.is_empty() {
        return Err(refuse(problems));
    }
    for (p, t) in values {
        p.set(t)?;
    }
    Ok(())
}

/// The config sections whose values differ (for mismatch messages).
/// The config sections that fix the architecture.
const ARCHITECTURE_SECTIONS: [&str; 8] = [
    "horizon",
    "point_cloud",
    "tactile",
    "image",
    "state",
    "fusion",
    "denoiser",
    "generator",
];

/// The architecture sections of `config` as one JSON object.
fn architecture_sections(config: &PolicyConfig) -> serde_json::Value {
    let Ok(all) = serde_json::to_value(config) else {
        return serde_json::Value::Null;
    };
    let picked = ARCHITECTURE_SECTIONS
        .iter()
        .filter_map(|k| all.get(*k).map(|v| (k.to_string(), v.clone())))
        .collect();
    serde_json::Value::Object(picked)
}

/// The architecture sections in which `trained` (as [`architecture_sections`] recorded it)
/// and `config` differ.
fn differing_sections(trained: &serde_json::Value, config: &PolicyConfig) -> Vec<String> {
    let now = architecture_sections(config);
    ARCHITECTURE_SECTIONS
        .iter()
        .filter(|k| trained.get(**k) != now.get(**k))
        .map(|k| k.to_string())
        .collect()
}

/// Reads a run's `config.toml`.
pub fn read_run_config(run_dir: &Path) -> Result<PolicyConfig> {
    PolicyConfig::from_file(run_dir.join(CONFIG_FILE))
}

/// Fails unless `config` has the architecture the run in `run_dir` was trained with.
pub fn check_compatible(run_dir: &Path, config: &PolicyConfig) -> Result<RunInfo> {
    let info = read_run_info(run_dir)?;
    if info.fingerprint != config.architecture_fingerprint()
        && info.fingerprint != config.legacy_architecture_fingerprint()
    {
        let differing = if info.architecture.is_object() {
            differing_sections(&info.architecture, config)
        } else {
            Vec::new()
        };
        return Err(EvalError::checkpoint(
            run_dir,
            format!(
                "was trained with another config (`{}`, architecture fingerprint {}; this one \
                 `{}` has {}){}",
                info.name,
                info.fingerprint,
                config.name,
                config.architecture_fingerprint(),
                if differing.is_empty() {
                    String::new()
                } else {
                    format!(": sections differ: {}", differing.join(", "))
                }
            ),
        ));
    }
    Ok(info)
}

impl Policy {
    /// Writes `config.toml`, `run.json` and (dual branch) the pose copy into a new run directory.
    pub fn write_run(&self, run_dir: &Path, data_file: &Path) -> Result<RunInfo> {
        std::fs::create_dir_all(run_dir.join(CHECKPOINT_DIR))
            .map_err(io(run_dir, "create the run directory"))?;
        write_atomic(
            &run_dir.join(CONFIG_FILE),
            self.config.to_toml_string()?.as_bytes(),
        )?;
        let has_pose = match &self.pose {
            Some(front) => {
                copy_pose_dir(front.dir(), &run_dir.join(POSE_DIR))?;
                true
            }
            None => false,
        };
        let info = RunInfo {
            poco_version: env!("CARGO_PKG_VERSION").to_string(),
            name: self.config.name.clone(),
            fingerprint: self.config.architecture_fingerprint(),
            spec: self.spec.clone(),
            data_file: data_file.to_path_buf(),
            has_pose,
            parameters: parameter_records(&self.store),
            architecture: architecture_sections(&self.config),
        };
        let json = serde_json::to_string_pretty(&info)
            .map_err(|e| EvalError::checkpoint(run_dir, e.to_string()))?;
        write_atomic(&run_dir.join(RUN_FILE), json.as_bytes())?;
        Ok(info)
    }

    /// Loads the run's newest checkpoint for inference, with the EMA weights when the run keeps
    /// them.
    pub fn load(run_dir: impl AsRef<Path>) -> Result<Policy> {
        Self::load_with(run_dir, WeightsChoice::Ema)
    }

    /// Loads the run's newest checkpoint with the chosen weights.
    pub fn load_with(run_dir: impl AsRef<Path>, weights: WeightsChoice) -> Result<Policy> {
        Self::load_checkpoint(run_dir, None, weights)
    }

    /// Loads the named checkpoint (`step-…` under `checkpoints/`; `None`: the newest) with the
    /// chosen weights.
    pub fn load_checkpoint(
        run_dir: impl AsRef<Path>,
        name: Option<&str>,
        weights: WeightsChoice,
    ) -> Result<Policy> {
        let run_dir = run_dir.as_ref();
        let config = read_run_config(run_dir)?;
        let info = check_compatible(run_dir, &config)?;
        let checkpoint = match name {
            Some(name) => named_checkpoint(run_dir, name)?,
            None => latest_checkpoint(run_dir)?,
        };
        verify_checksums(&checkpoint)?;
        let mut policy = Self::from_run_parts(run_dir, config, &info, &checkpoint)?;
        let ema = checkpoint.join(EMA);
        let file = match weights {
            WeightsChoice::Ema if ema.is_file() => ema,
            _ => checkpoint.join(WEIGHTS),
        };
        load_named(&policy.store, &file)?;
        policy.prepare_inference()?;
        Ok(policy)
    }

    /// A policy for a run's config and spec with the checkpoint's normaliser and fresh weights.
    pub fn from_run_parts(
        run_dir: &Path,
        config: PolicyConfig,
        info: &RunInfo,
        checkpoint: &Path,
    ) -> Result<Policy> {
        let pose = if config.needs_pose_front_end() {
            if !info.has_pose {
                return Err(EvalError::checkpoint(
                    run_dir,
                    "dual-branch run without its pose estimator copy (pose/)",
                ));
            }
            Some(PoseFrontEnd::load(run_dir.join(POSE_DIR))?)
        } else {
            None
        };
        let file = checkpoint.join(NORMALIZER);
        let normalizer = Normalizer::from_tensors_with_dims(
            &load_tensors(&file)?,
            if info.spec.points.is_some() {
                info.spec.point_channels
            } else {
                0
            },
            info.spec.state_dim(),
            config.action_normalizer_dim(),
            &file,
        )?;
        let policy = Policy::new(config, info.spec.clone(), normalizer, pose)?;
        let expected = parameter_records(&policy.store);
        if expected != info.parameters {
            return Err(EvalError::checkpoint(
                run_dir.join(RUN_FILE),
                "the parameters recorded for this run differ from what its config builds \
                 (written by another poco version?)",
            ));
        }
        Ok(policy)
    }
}

/// Copies a pose directory's three files.
fn copy_pose_dir(from: &Path, to: &Path) -> Result<()> {
    if from == to {
        return Ok(());
    }
    std::fs::create_dir_all(to).map_err(io(to, "create"))?;
    for name in [
        poco_tactile::WEIGHTS_FILE,
        poco_tactile::CONFIG_FILE,
        GATE_FILE,
    ] {
        let src = from.join(name);
        let dst = to.join(name);
        let bytes = std::fs::read(&src).map_err(io(&src, "read"))?;
        write_atomic(&dst, &bytes)?;
    }
    Ok(())
}

/// Everything training writes into a checkpoint.
pub struct CheckpointParts<'a> {
    /// The policy (its live weights and normaliser).
    pub policy: &'a Policy,
    /// The EMA of the weights, when training keeps one.
    pub ema: Option<&'a poco_tensor::optim::Ema>,
    /// The optimiser state.
    pub optimizer: &'a poco_tensor::optim::AdamW,
    /// Where training stands.
    pub state: &'a CheckpointState,
}

/// Writes a checkpoint and makes it the run's newest; returns its directory.
pub fn save_checkpoint(run_dir: &Path, parts: &CheckpointParts<'_>) -> Result<PathBuf> {
    let root = run_dir.join(CHECKPOINT_DIR);
    std::fs::create_dir_all(&root).map_err(io(&root, "create"))?;
    let name = format!("step-{:010}", parts.state.step);
    let tmp = root.join(format!(".{name}.tmp-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(io(&tmp, "create"))?;
    parts.policy.store.save(tmp.join(WEIGHTS))?;
    if let Some(ema) = parts.ema {
        save_state(tmp.join(EMA), &ema.state_tensors())?;
    }
    save_state(tmp.join(OPTIMIZER), &parts.optimizer.state_tensors())?;
    save_tensors(tmp.join(NORMALIZER), &parts.policy.normalizer.to_tensors()?)?;
    let json = serde_json::to_string_pretty(parts.state)
        .map_err(|e| EvalError::checkpoint(&tmp, e.to_string()))?;
    write_atomic(&tmp.join(STATE), json.as_bytes())?;
    write_checksums(&tmp)?;
    let dir = root.join(&name);
    if dir.exists() {
        std::fs::remove_dir_all(&dir).map_err(io(&dir, "replace"))?;
    }
    std::fs::rename(&tmp, &dir).map_err(io(&dir, "rename into place"))?;
    write_atomic(&root.join(LATEST_FILE), name.as_bytes())?;
    // Older checkpoints go once the new one is in charge, except the newest `keep_last` and
    // the best by validation loss (unless the config keeps them all).
    let t = &parts.policy.config.training;
    if t.keep_checkpoints {
        return Ok(dir);
    }
    let mut steps = checkpoint_dirs(run_dir);
    steps.reverse(); // newest first
    let best = steps
        .iter()
        .filter_map(|d| {
            read_state(d)
                .ok()
                .and_then(|s| s.val_loss)
                .map(|v| (v, d.clone()))
        })
        .filter(|(v, _)| v.is_finite())
        .min_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, d)| d);
    for (i, d) in steps.iter().enumerate() {
        if i >= t.keep_last.max(1) && Some(d) != best.as_ref() && *d != dir {
            let _ = std::fs::remove_dir_all(d);
        }
    }
    Ok(dir)
}

/// The run's checkpoint directories (`step-…`), oldest first.
pub fn checkpoint_dirs(run_dir: &Path) -> Vec<PathBuf> {
    let mut out: Vec<PathBuf> = std::fs::read_dir(run_dir.join(CHECKPOINT_DIR))
        .map(|entries| {
            entries
                .flatten()
                .filter(|e| e.file_name().to_string_lossy().starts_with("step-"))
                .filter(|e| e.path().is_dir())
                .map(|e| e.path())
                .collect()
        })
        .unwrap_or_default();
    out.sort();
    out
}

fn read_state(dir: &Path) -> Result<CheckpointState> {
    let state_file = dir.join(STATE);
    let text = std::fs::read_to_string(&state_file).map_err(io(&state_file, "read"))?;
    serde_json::from_str(&text)
        .map_err(|e| EvalError::checkpoint(&state_file, format!("damaged: {e}")))
}

/// Restores the training state of the run's newest intact checkpoint into `policy`, `ema`
/// and `optimizer`; returns where training stood and, when the newest was damaged (a checksum
/// or a file that does not load) and an older kept one was used instead, why — the `latest`
/// pointer then names the one used.
pub fn load_training_state(
    run_dir: &Path,
    policy: &mut Policy,
    mut ema: Option<&mut poco_tensor::optim::Ema>,
    optimizer: &mut poco_tensor::optim::AdamW,
) -> Result<(CheckpointState, Option<String>)> {
    let newest = latest_checkpoint(run_dir)?;
    let first = match load_training_state_from(&newest, policy, ema.as_deref_mut(), optimizer) {
        Ok(state) => return Ok((state, None)),
        Err(e) => e,
    };
    for older in checkpoint_dirs(run_dir).into_iter().rev() {
        if older == newest {
            continue;
        }
        if let Ok(state) = load_training_state_from(&older, policy, ema.as_deref_mut(), optimizer) {
            let name = older
                .file_name()
                .map(|n| n.to_string_lossy().to_string())
                .unwrap_or_default();
            write_atomic(
                &run_dir.join(CHECKPOINT_DIR).join(LATEST_FILE),
                name.as_bytes(),
            )?;
            return Ok((
                state,
                Some(format!(
                    "the newest checkpoint is damaged ({first}); resuming from {name}"
                )),
            ));
        }
    }
    Err(first)
}

fn load_training_state_from(
    dir: &Path,
    policy: &mut Policy,
    ema: Option<&mut poco_tensor::optim::Ema>,
    optimizer: &mut poco_tensor::optim::AdamW,
) -> Result<CheckpointState> {
    let dir = dir.to_path_buf();
    verify_checksums(&dir)?;
    let weights = dir.join(WEIGHTS);
    load_named(&policy.store, &weights)?;
    let norm_file = dir.join(NORMALIZER);
    let channels = if policy.spec.points.is_some() {
        policy.spec.point_channels
    } else {
        0
    };
    policy.normalizer = Normalizer::from_tensors_with_dims(
        &load_tensors(&norm_file)?,
        channels,
        policy.spec.state_dim(),
        policy.config.action_normalizer_dim(),
        &norm_file,
    )?;
    let opt_file = dir.join(OPTIMIZER);
    optimizer.load_state_tensors(&load_tensors(&opt_file)?)?;
    if let Some(ema) = ema {
        let ema_file = dir.join(EMA);
        ema.load_state_tensors(&load_tensors(&ema_file)?)?;
    }
    let state = read_state(&dir)?;
    policy.invalidate_inference();
    Ok(state)
}
