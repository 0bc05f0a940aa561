//! The ablation file: which variants (policy configs), tasks, training seeds, data and
//! evaluation budget a `poco ablate` grid runs. TOML with `deny_unknown_fields` at every level;
//! every problem is reported with its key before any work starts.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::collect::SensorSizes;
use crate::config::{ImageEncoderKind, PolicyConfig};
use crate::error::{EvalError, Result};
use crate::evaluate::DEFAULT_EVAL_SEED;

/// A `poco ablate` grid: variants × tasks × training seeds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AblationConfig {
    /// Name for reports.
    pub name: String,
    /// What the grid reproduces and at what size (free text, copied into the report).
    #[serde(default)]
    pub description: String,
    /// Tasks (poco-sim names).
    pub tasks: Vec<String>,
    /// Training seeds (each variant's `seed` is replaced by each of them in turn).
    pub seeds: Vec<u64>,
    /// Demonstrations per task.
    pub data: DataSection,
    /// The pose estimator of the dual-branch variants.
    #[serde(default)]
    pub pose: PoseSection,
    /// Training overrides for every variant.
    #[serde(default)]
    pub training: TrainingSection,
    /// Evaluation budget.
    pub eval: EvalSection,
    /// Job settings for `poco ablate --slurm` (ignored by the local run).
    #[serde(default)]
    pub slurm: SlurmSection,
    /// The methods compared (rows of the table).
    #[serde(rename = "variant")]
    pub variants: Vec<Variant>,
}

/// `[slurm]`: what `poco ablate --slurm` asks `sbatch` for, per array task (docs/cluster.md).
/// Flags of the same names override each key.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SlurmSection {
    /// `--partition`; the cluster's default partition when absent.
    #[serde(default)]
    pub partition: Option<String>,
    /// `--account`; none when absent.
    #[serde(default)]
    pub account: Option<String>,
    /// `--cpus-per-task`, also the training's thread (and data-parallel shard) count.
    #[serde(default = "two")]
    pub cpus_per_task: usize,
    /// `--mem` (Slurm's syntax, e.g. `"8G"`).
    #[serde(default = "default_mem")]
    pub mem: String,
    /// `--time` limit of a cell (Slurm's syntax, e.g. `"04:00:00"`).
    #[serde(default = "default_time")]
    pub time: String,
    /// `--time` limit of a data / pose-estimator job.
    #[serde(default = "default_time")]
    pub prep_time: String,
    /// Further `#SBATCH` lines, verbatim (e.g. `"--qos=normal"`).
    #[serde(default)]
    pub extra: Vec<String>,
}

fn default_mem() -> String {
    "8G".into()
}
fn default_time() -> String {
    "04:00:00".into()
}

impl Default for SlurmSection {
    fn default() -> Self {
        Self {
            partition: None,
            account: None,
            cpus_per_task: two(),
            mem: default_mem(),
            time: default_time(),
            prep_time: default_time(),
            extra: Vec::new(),
        }
    }
}

impl SlurmSection {
    /// Checks the values (`slurm.*` keys named in errors).
    pub fn validate(&self) -> Result<()> {
        if self.cpus_per_task == 0 {
            return Err(bad("slurm.cpus_per_task", "must be at least 1"));
        }
        let plain = |key: &str, v: &str| {
            if v.is_empty()
                || v.chars()
                    .any(|c| c.is_whitespace() || c == '\'' || c == '"')
            {
                Err(bad(
                    key.to_string(),
                    format!("`{v}` must be one word without quotes"),
                ))
            } else {
                Ok(())
            }
        };
        plain("slurm.mem", &self.mem)?;
        plain("slurm.time", &self.time)?;
        plain("slurm.prep_time", &self.prep_time)?;
        if let Some(p) = &self.partition {
            plain("slurm.partition", p)?;
        }
        if let Some(a) = &self.account {
            plain("slurm.account", a)?;
        }
        for (i, e) in self.extra.iter().enumerate() {
            if !e.starts_with("--") || e.contains('\n') {
                return Err(bad(
                    format!("slurm.extra[{i}]"),
                    format!("`{e}` must be one sbatch option starting with `--`"),
                ));
            }
        }
        Ok(())
    }
}

/// `[data]`: the scripted-expert demonstrations recorded per task.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataSection {
    /// Successful episodes per task (the paper: 200).
    pub episodes: usize,
    /// First collection seed (default 0; attempt k uses seed + k).
    #[serde(default)]
    pub seed: u64,
    /// Attempts at most (default 3 × episodes).
    #[serde(default)]
    pub max_attempts: Option<usize>,
    /// DART-style demonstrations: standard deviation (mm per axis) of the correlated offset
    /// added to each executed command; the clean command is recorded (default: none).
    #[serde(default)]
    pub action_noise_mm: Option<f32>,
    /// Correlation time of that offset, control steps (default 5).
    #[serde(default)]
    pub noise_correlation: Option<f32>,
}

impl DataSection {
    /// The collection's executed-command perturbation, if any.
    pub fn action_noise(&self) -> Option<crate::collect::ActionNoiseSpec> {
        self.action_noise_mm
            .map(|mm| crate::collect::ActionNoiseSpec {
                position_std: mm / 1000.0,
                correlation_steps: self.noise_correlation.unwrap_or(5.0),
            })
    }
}

/// Where the pose estimator's training samples come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum PoseSource {
    /// The in-contact steps of the demonstrations (no extra collection).
    #[default]
    Demos,
    /// A separate pose data set of grasp-and-shake sequences (paper Sec. IV-A).
    Sequences,
}

/// `[pose]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseSection {
    /// `"demos"` (default) or `"sequences"`.
    #[serde(default)]
    pub source: PoseSource,
    /// Sequences to record when `source = "sequences"` (default 40).
    #[serde(default = "default_sequences")]
    pub sequences: usize,
    /// Override of `pose_training.epochs`.
    #[serde(default)]
    pub epochs: Option<usize>,
}

fn default_sequences() -> usize {
    40
}

impl Default for PoseSection {
    fn default() -> Self {
        Self {
            source: PoseSource::Demos,
            sequences: default_sequences(),
            epochs: None,
        }
    }
}

/// `[training]`: overrides applied to every variant.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainingSection {
    /// Override of `training.epochs`.
    #[serde(default)]
    pub epochs: Option<usize>,
}

/// `[eval]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvalSection {
    /// Environment initialisations per evaluation (the paper: 50).
    pub episodes: usize,
    /// First evaluation seed (default 100 000, held out from the demonstrations).
    #[serde(default = "default_eval_seed")]
    pub seed: u64,
    /// Checkpoints evaluated per training run, evenly spaced over the epochs (the last is the
    /// final one; the paper: 10). With more than one, the table reports the best checkpoint and
    /// the average over checkpoints separately (default 1).
    #[serde(default = "one")]
    pub checkpoints: usize,
    /// Sampling-step sweep of the final checkpoint (Fig. 7a); empty: only each config's own
    /// steps (default empty).
    #[serde(default)]
    pub steps: Vec<usize>,
    /// Worker threads for rollouts (default 2).
    #[serde(default = "two")]
    pub workers: usize,
    /// Override of the tasks' step limits (quick looks only).
    #[serde(default)]
    pub max_steps: Option<usize>,
}

fn default_eval_seed() -> u64 {
    DEFAULT_EVAL_SEED
}
fn one() -> usize {
    1
}
fn two() -> usize {
    2
}

/// `[[variant]]`: one row of the table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Variant {
    /// Row label (`"PoCoDP3 (w/o Ref)"`).
    pub label: String,
    /// Policy config, relative to the ablation file.
    pub config: PathBuf,
    /// Sampling-step sweep of this variant (overrides `eval.steps`).
    #[serde(default)]
    pub steps: Option<Vec<usize>>,
}

/// A variant with its parsed config.
#[derive(Clone, Debug)]
pub struct ResolvedVariant {
    /// The variant as written.
    pub variant: Variant,
    /// File-system–safe identifier from the label.
    pub id: String,
    /// The config file, resolved.
    pub config_file: PathBuf,
    /// The parsed config (training overrides applied).
    pub config: PolicyConfig,
}

/// An ablation file with every variant's config parsed and checked.
#[derive(Clone, Debug)]
pub struct Ablation {
    /// The file.
    pub file: PathBuf,
    /// Its text (copied into the output).
    pub text: String,
    /// Parsed.
    pub config: AblationConfig,
    /// Variants in order.
    pub variants: Vec<ResolvedVariant>,
}

/// `label` as an identifier: lower-case ASCII letters and digits, other runs as `-`.
pub fn slug(label: &str) -> String {
    let mut out = String::new();
    for c in label.chars() {
        if c.is_ascii_alphanumeric() {
            out.push(c.to_ascii_lowercase());
        } else if !out.ends_with('-') && !out.is_empty() {
            out.push('-');
        }
    }
    while out.ends_with('-') {
        out.pop();
    }
    out
}

/// Records `value` in `slot` unless another variant put a different one there.
fn agree<'a>(
    slot: &mut Option<(usize, &'a str)>,
    value: usize,
    what: &str,
    label: &'a str,
) -> Result<()> {
    match *slot {
        Some((other, who)) if other != value => Err(bad(
            "variant",
            format!(
                "`{who}` reads {what} {other} and `{label}` {value}: one data set per task \
                 serves every variant, so they must agree"
            ),
        )),
        _ => {
            *slot = Some((value, label));
            Ok(())
        }
    }
}

fn bad(key: impl Into<String>, message: impl Into<String>) -> EvalError {
    EvalError::config(key, message)
}

impl AblationConfig {
    /// Parses (not yet checking the variants' files) TOML text.
    pub fn from_toml_str(text: &str) -> Result<Self> {
        let deserializer = toml::Deserializer::parse(text)
            .map_err(|e| bad("", e.to_string().replace('\n', " ")))?;
        serde_path_to_error::deserialize(deserializer).map_err(|e| {
            let key = e.path().to_string();
            let key = if key == "." { String::new() } else { key };
            bad(key, e.into_inner().to_string().replace('\n', " "))
        })
    }

    /// Checks the values that do not need the variants' files.
    pub fn validate(&self) -> Result<()> {
        if self.tasks.is_empty() {
            return Err(bad("tasks", "needs at least one task"));
        }
        for (i, t) in self.tasks.iter().enumerate() {
            if !poco_sim::TASK_NAMES.contains(&t.as_str()) {
                return Err(bad(
                    format!("tasks[{i}]"),
                    format!(
                        "unknown task `{t}`; allowed: {}",
                        poco_sim::TASK_NAMES.join(", ")
                    ),
                ));
            }
            if self.tasks[..i].contains(t) {
                return Err(bad(format!("tasks[{i}]"), format!("`{t}` is listed twice")));
            }
        }
        if self.seeds.is_empty() {
            return Err(bad("seeds", "needs at least one training seed"));
        }
        for (i, s) in self.seeds.iter().enumerate() {
            if self.seeds[..i].contains(s) {
                return Err(bad(
                    format!("seeds[{i}]"),
                    format!("seed {s} is listed twice"),
                ));
            }
        }
        if self.data.episodes == 0 {
            return Err(bad("data.episodes", "must be at least 1"));
        }
        self.slurm.validate()?;
        if self.data.max_attempts == Some(0) {
            return Err(bad("data.max_attempts", "must be at least 1"));
        }
        if self.data.noise_correlation.is_some() && self.data.action_noise_mm.is_none() {
            return Err(bad("data.noise_correlation", "needs data.action_noise_mm"));
        }
        if let Some(n) = self.data.action_noise() {
            n.validate()
                .map_err(|e| bad("data.action_noise_mm", e.to_string()))?;
        }
        if self.pose.source == PoseSource::Sequences && self.pose.sequences == 0 {
            return Err(bad("pose.sequences", "must be at least 1"));
        }
        if self.pose.epochs == Some(0) {
            return Err(bad("pose.epochs", "must be at least 1"));
        }
        if self.training.epochs == Some(0) {
            return Err(bad("training.epochs", "must be at least 1"));
        }
        let e = &self.eval;
        if e.episodes == 0 {
            return Err(bad("eval.episodes", "must be at least 1"));
        }
        if e.checkpoints == 0 {
            return Err(bad("eval.checkpoints", "must be at least 1"));
        }
        if e.workers == 0 {
            return Err(bad("eval.workers", "must be at least 1"));
        }
        if e.max_steps == Some(0) {
            return Err(bad("eval.max_steps", "must be at least 1"));
        }
        if e.seed < self.data.seed + self.data.max_attempts.unwrap_or(3 * self.data.episodes) as u64
            && e.seed + e.episodes as u64 > self.data.seed
        {
            return Err(bad(
                "eval.seed",
                format!(
                    "evaluation seeds {}.. overlap the demonstration seeds {}..; evaluate on \
                     held-out initialisations (default {DEFAULT_EVAL_SEED})",
                    e.seed, self.data.seed
                ),
            ));
        }
        if e.steps.contains(&0) {
            return Err(bad("eval.steps", "step counts must be at least 1"));
        }
        if self.variants.is_empty() {
            return Err(bad("variant", "needs at least one [[variant]]"));
        }
        for (i, v) in self.variants.iter().enumerate() {
            let id = slug(&v.label);
            if id.is_empty() {
                return Err(bad(
                    format!("variant[{i}].label"),
                    "needs a letter or digit",
                ));
            }
            if self.variants[..i].iter().any(|w| slug(&w.label) == id) {
                return Err(bad(
                    format!("variant[{i}].label"),
                    format!("`{}` collides with another variant's label", v.label),
                ));
            }
            if v.steps.as_ref().is_some_and(|s| s.contains(&0)) {
                return Err(bad(
                    format!("variant[{i}].steps"),
                    "step counts must be at least 1",
                ));
            }
        }
        Ok(())
    }
}

impl Ablation {
    /// Reads and checks an ablation file and every variant's config (paths relative to the
    /// file), before any work.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| EvalError::io(path, "read the ablation config", e))?;
        Self::from_text(path, text)
    }

    /// As [`Ablation::load`] from text already read; `path` resolves the variants' files.
    pub fn from_text(path: &Path, text: String) -> Result<Self> {
        let config = AblationConfig::from_toml_str(&text).map_err(|e| e.in_file(path))?;
        config.validate().map_err(|e| e.in_file(path))?;
        let base = path.parent().unwrap_or(Path::new("."));
        let mut variants = Vec::new();
        for (i, v) in config.variants.iter().enumerate() {
            let file = base.join(&v.config);
            let mut policy = PolicyConfig::from_file(&file).map_err(|e| match e {
                EvalError::Io { .. } => bad(
                    format!("variant[{i}].config"),
                    format!("cannot read {}: {e}", file.display()),
                )
                .in_file(path),
                other => other,
            })?;
            if let Some(epochs) = config.training.epochs {
                policy.training.epochs = epochs;
            }
            if let Some(epochs) = config.pose.epochs {
                policy.pose_training.epochs = epochs;
            }
            policy.validate().map_err(|e| e.in_file(&file))?;
            if config.eval.checkpoints > policy.training.epochs {
                return Err(bad(
                    "eval.checkpoints",
                    format!(
                        "{} checkpoints but `{}` trains {} epochs",
                        config.eval.checkpoints, v.label, policy.training.epochs
                    ),
                )
                .in_file(path));
            }
            variants.push(ResolvedVariant {
                variant: v.clone(),
                id: slug(&v.label),
                config_file: file,
                config: policy,
            });
        }
        let ablation = Self {
            file: path.to_path_buf(),
            text,
            config,
            variants,
        };
        ablation.sensor_sizes().map_err(|e| e.in_file(path))?;
        Ok(ablation)
    }

    /// The sensor sizes every task's demonstrations are recorded at: the point count of the
    /// point-cloud variants, the tactile image size of the image-reading tactile encoders, the
    /// camera size of the image baseline — which must agree across variants.
    pub fn sensor_sizes(&self) -> Result<SensorSizes> {
        let mut sizes = SensorSizes {
            camera_size: None,
            ..SensorSizes::default()
        };
        let mut points: Option<(usize, &str)> = None;
        let mut tactile: Option<(usize, &str)> = None;
        let mut camera: Option<(usize, &str)> = None;
        for v in &self.variants {
            let c = &v.config;
            let label = v.variant.label.as_str();
            if let Some(n) = c.point_cloud.capabilities().ok().and_then(|p| p.points) {
                agree(&mut points, n, "points", label)?;
            }
            if c.tactile.capabilities().is_ok_and(|t| t.reads_images()) {
                agree(
                    &mut tactile,
                    c.tactile.image_size,
                    "tactile images of size",
                    label,
                )?;
            }
            if c.image.encoder == ImageEncoderKind::Resnet18 {
                agree(
                    &mut camera,
                    c.image.image_size,
                    "camera images of size",
                    label,
                )?;
            }
        }
        if let Some((p, _)) = points {
            sizes.points = p;
        }
        if let Some((t, _)) = tactile {
            sizes.tactile_size = t;
        }
        sizes.camera_size = camera.map(|(c, _)| c);
        Ok(sizes)
    }

    /// Step counts evaluated on the final checkpoint of `variant`: its own default first, then
    /// the sweep (duplicates removed).
    pub fn final_steps(&self, variant: &ResolvedVariant) -> Vec<usize> {
        let mut out = vec![variant.config.sampling_steps()];
        let sweep = variant
            .variant
            .steps
            .as_ref()
            .unwrap_or(&self.config.eval.steps);
        for &s in sweep {
            if !out.contains(&s) {
                out.push(s);
            }
        }
        out
    }

    /// The epochs after which a run is evaluated: `⌈E·i/K⌉` for i = 1 … K.
    pub fn checkpoint_epochs(&self, variant: &ResolvedVariant) -> Vec<usize> {
        let e = variant.config.training.epochs;
        let k = self.config.eval.checkpoints;
        let mut out: Vec<usize> = (1..=k).map(|i| (e * i).div_ceil(k)).collect();
        out.dedup();
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = r#"
name = "t"
tasks = ["plug-insert"]
seeds = [0]
[data]
episodes = 2
[eval]
episodes = 1
[[variant]]
label = "DP3 (baseline)"
config = "dp3.toml"
"#;

    #[test]
    fn slug_keeps_letters_and_digits() {
        assert_eq!(slug("PoCoDP3 (w/o Ref)"), "pocodp3-w-o-ref");
        assert_eq!(slug("  DP3 "), "dp3");
        assert_eq!(slug("(()"), "");
    }

    #[test]
    fn unknown_keys_are_named_with_their_path() {
        let text = MINIMAL.replace("episodes = 1", "episodes = 1\nepisodez = 3");
        let err = AblationConfig::from_toml_str(&text)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("eval.episodez") || err.contains("episodez"),
            "{err}"
        );
        let text = MINIMAL.replace("label =", "lable = \"x\"\nlabel =");
        let err = AblationConfig::from_toml_str(&text)
            .unwrap_err()
            .to_string();
        assert!(err.contains("lable"), "{err}");
    }

    #[test]
    fn defaults_and_validation() {
        let c = AblationConfig::from_toml_str(MINIMAL).unwrap();
        c.validate().unwrap();
        assert_eq!(c.eval.seed, DEFAULT_EVAL_SEED);
        assert_eq!((c.eval.checkpoints, c.eval.workers), (1, 2));
        assert_eq!(c.pose.source, PoseSource::Demos);
        let bad_task =
            AblationConfig::from_toml_str(&MINIMAL.replace("plug-insert", "peg-juggle")).unwrap();
        let err = bad_task.validate().unwrap_err().to_string();
        assert!(
            err.contains("tasks[0]") && err.contains("peg-juggle"),
            "{err}"
        );
        let overlap = AblationConfig::from_toml_str(
            &MINIMAL.replace("episodes = 1", "episodes = 1\nseed = 3"),
        )
        .unwrap();
        let err = overlap.validate().unwrap_err().to_string();
        assert!(
            err.contains("eval.seed") && err.contains("overlap"),
            "{err}"
        );
    }

    #[test]
    fn variants_must_agree_on_sensor_sizes() {
        let dir = crate::testing::TempDir::new("ablate-cfg");
        let a = dir.path().join("a.toml");
        let b = dir.path().join("b.toml");
        std::fs::write(&a, "name = \"a\"\n[point_cloud]\npoints = 128\n[tactile]\nencoder = \"none\"\n[fusion]\nkind = \"none\"\n").unwrap();
        std::fs::write(&b, "name = \"b\"\n[point_cloud]\npoints = 256\n[tactile]\nencoder = \"none\"\n[fusion]\nkind = \"none\"\n").unwrap();
        let text = MINIMAL.replace("config = \"dp3.toml\"", "config = \"a.toml\"")
            + "[[variant]]\nlabel = \"B\"\nconfig = \"b.toml\"\n";
        let file = dir.path().join("abl.toml");
        let err = Ablation::from_text(&file, text).unwrap_err().to_string();
        assert!(err.contains("points 128") && err.contains("256"), "{err}");
    }

    #[test]
    fn missing_variant_config_names_the_variant() {
        let dir = crate::testing::TempDir::new("ablate-missing");
        let file = dir.path().join("abl.toml");
        let err = Ablation::from_text(&file, MINIMAL.to_string())
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("variant[0].config") && err.contains("dp3.toml"),
            "{err}"
        );
    }

    #[test]
    fn checkpoints_are_spread_evenly_and_end_at_the_last_epoch() {
        let dir = crate::testing::TempDir::new("ablate-ckpt");
        std::fs::write(
            dir.path().join("dp3.toml"),
            "[training]\nepochs = 10\n[tactile]\nencoder = \"none\"\n[fusion]\nkind = \"none\"\n",
        )
        .unwrap();
        let text = MINIMAL.replace(
            "episodes = 1",
            "episodes = 1\ncheckpoints = 3\nsteps = [2, 15]",
        );
        let ab = Ablation::from_text(&dir.path().join("abl.toml"), text).unwrap();
        assert_eq!(ab.checkpoint_epochs(&ab.variants[0]), [4, 7, 10]);
        // The default config samples reference-guided in 5 steps; the sweep follows.
        assert_eq!(ab.final_steps(&ab.variants[0]), [5, 2, 15]);
    }

    #[test]
    fn every_shipped_ablation_file_loads() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/ablations");
        let mut tasks = std::collections::BTreeSet::new();
        let mut found = 0;
        for entry in std::fs::read_dir(&root).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                let ab =
                    Ablation::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
                tasks.extend(ab.config.tasks.iter().cloned());
                found += 1;
            }
        }
        assert!(found >= 4, "{found} ablation files");
        // Table I's simulated tasks and Table II's real ones, on poco-sim's versions.
        for task in poco_sim::TASK_NAMES {
            assert!(tasks.contains(task), "no shipped grid runs {task}");
        }
    }
}
