//! `poco ablate`: trains and evaluates a grid of variants × tasks × training seeds from an
//! ablation file ([`AblationConfig`]) and writes a table shaped like the paper's Table I —
//! inference time and success per task, mean ± 95 % CI over seeds, best checkpoint and average
//! over checkpoints separately — as Markdown, JSON and a bar chart; with a sampling-step sweep,
//! also success against steps (Fig. 7a).
//!
//! ## Output folder
//!
//! ```text
//! OUT/ablation.toml                       copy of the ablation file
//! OUT/data/<task>/demos.mcap              scripted-expert demonstrations (shared by all variants)
//! OUT/data/<task>/pose-<hash>/            pose estimator per tactile architecture (dual branch)
//! OUT/runs/<variant>/<task>/seed-<s>/     training run; its eval/ holds every evaluation report
//! OUT/cells/<variant>__<task>__seed-<s>.json   what the cell has done (evaluations so far)
//! OUT/table.md, table.json, table.png     Table I
//! OUT/grid.json                           where the ablation file is (for --status / --collect)
//! OUT/slurm/, OUT/logs/                   job scripts, job ids, per-process state, job logs
//! OUT/steps.md, steps.json, steps.png     success vs sampling steps (with a sweep)
//! ```
//!
//! ## Resuming
//!
//! Every artefact is written atomically and checked before it is (re)made: an existing data file
//! or pose estimator is kept, a finished cell is skipped, a cell interrupted during training
//! resumes from its newest checkpoint (`poco train --resume`, exact), and an evaluation already
//! recorded in the cell file is not repeated. Rerunning the same command continues the grid.
//!
//! ## On a cluster
//!
//! The same grid runs as separate processes — one per task for the data and pose estimators
//! (`--prep T`), one per cell (`--cell I`) — and as Slurm job arrays of them (`--slurm`,
//! `--submit`); see the `cluster` functions ([`run_cell`], [`write_slurm`], [`status`]) and
//! docs/cluster.md.

mod cluster;
mod config;
mod table;

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use serde::{Deserialize, Serialize};

pub use cluster::{
    CellOutcome, CellRef, CellState, CellStatus, GRID_FILE, SlurmJobs, SlurmOverrides, SlurmPlan,
    WorkState, load_grid, record_grid, run_cell, run_prep, status, status_markdown, submit,
    write_slurm,
};
pub use config::{
    Ablation, AblationConfig, DataSection, EvalSection, PoseSection, PoseSource, ResolvedVariant,
    SlurmSection, TrainingSection, Variant, slug,
};
pub use table::{
    AblationTable, MethodRow, StepsPoint, TaskResult, build_table, steps_markdown, table_markdown,
    write_tables,
};

use crate::collect::{CollectOptions, CollectPoseOptions, SensorSizes, collect, collect_pose};
use crate::config::{PolicyConfig, fnv1a};
use crate::error::{EvalError, Result};
use crate::evaluate::{EvalOptions, EvalReport, evaluate};
use crate::policy::{CheckpointState, RUN_FILE, WeightsChoice, latest_checkpoint, write_atomic};
use crate::progress::ProgressMode;
use crate::stats::Interval;
use crate::train::{TrainOptions, TrainOutcome, train};
use crate::train_pose::{POSE_REPORT_FILE, train_pose};

/// What `poco ablate` does.
#[derive(Clone, Debug)]
pub struct AblateOptions {
    /// The ablation file.
    pub config: PathBuf,
    /// Output folder.
    pub out: PathBuf,
    /// Only rebuild the tables from the cells recorded so far (no training, no rollouts).
    pub table_only: bool,
    /// Progress output.
    pub progress: ProgressMode,
    /// Set by a Ctrl-C handler: training checkpoints and the grid stops between steps.
    pub interrupt: Option<Arc<AtomicBool>>,
}

/// One evaluation of one cell.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CellEval {
    /// Epochs trained when evaluated.
    pub epoch: usize,
    /// Checkpoint directory name.
    pub checkpoint: String,
    /// Sampling steps.
    pub steps: usize,
    /// Whether `steps` is the config's own step count.
    pub default_steps: bool,
    /// Successful episodes.
    pub successes: usize,
    /// Episodes.
    pub episodes: usize,
    /// Success rate.
    pub success_rate: f64,
    /// 95 % Wilson interval.
    pub success_ci95: Interval,
    /// Median inference latency per chunk (encoders + denoising), seconds.
    pub latency_s: f64,
    /// Median encoder time per chunk, seconds.
    pub encode_s: f64,
    /// Median denoising time per chunk, seconds.
    pub denoise_s: f64,
    /// Mean episode length, steps.
    pub mean_length: f64,
    /// The full report.
    pub report: PathBuf,
}

impl CellEval {
    fn from_report(epoch: usize, default_steps: bool, r: &EvalReport) -> Self {
        Self {
            epoch,
            checkpoint: r.checkpoint.clone(),
            steps: r.sampling_steps,
            default_steps,
            successes: r.successes,
            episodes: r.episodes,
            success_rate: r.success_rate,
            success_ci95: r.success_ci95,
            latency_s: r.latency.total.median_ms / 1e3,
            encode_s: r.latency.encode.median_ms / 1e3,
            denoise_s: r.latency.denoise.median_ms / 1e3,
            mean_length: r.episode_length.mean,
            report: r.files.first().cloned().unwrap_or_default(),
        }
    }
}

/// What a cell (variant × task × seed) has done: `OUT/cells/<id>.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CellRecord {
    /// Variant identifier.
    pub variant: String,
    /// Variant label.
    pub label: String,
    /// Task.
    pub task: String,
    /// Training seed.
    pub seed: u64,
    /// The run directory.
    pub run_dir: PathBuf,
    /// Epochs the run trains.
    pub epochs: usize,
    /// Every evaluation so far.
    pub evaluations: Vec<CellEval>,
    /// Whether every planned evaluation is done.
    pub complete: bool,
}

/// What `poco ablate` did.
#[derive(Clone, Debug, Serialize)]
pub struct AblateSummary {
    /// Cells in the grid.
    pub cells: usize,
    /// Cells complete now.
    pub complete: usize,
    /// Cells finished by this invocation.
    pub ran: usize,
    /// Whether it stopped early on an interrupt.
    pub interrupted: bool,
    /// Files written (tables, charts).
    pub files: Vec<PathBuf>,
    /// The table.
    pub table: AblationTable,
}

/// The cell file of (variant, task, seed).
pub fn cell_file(out: &Path, variant: &str, task: &str, seed: u64) -> PathBuf {
    out.join("cells")
        .join(format!("{variant}__{task}__seed-{seed}.json"))
}

/// Reads a cell file, `None` when absent.
pub fn read_cell(path: &Path) -> Result<Option<CellRecord>> {
    match std::fs::read_to_string(path) {
        Ok(text) => serde_json::from_str(&text)
            .map(Some)
            .map_err(|e| EvalError::checkpoint(path, format!("damaged cell record: {e}"))),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(EvalError::io(path, "read", e)),
    }
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| EvalError::io(dir, "create", e))?;
    }
    let json = serde_json::to_string_pretty(value)
        .map_err(|e| EvalError::checkpoint(path, e.to_string()))?;
    write_atomic(path, json.as_bytes())
}

/// Epochs completed by the run in `run_dir`, `None` when there is no checkpoint yet.
fn trained_epochs(run_dir: &Path) -> Result<Option<usize>> {
    if !run_dir.join(RUN_FILE).is_file() {
        return Ok(None);
    }
    let Ok(checkpoint) = latest_checkpoint(run_dir) else {
        return Ok(None);
    };
    // `state.json` is written into every checkpoint by `poco train` (policy::checkpoint).
    let path = checkpoint.join("state.json");
    let text = std::fs::read_to_string(&path).map_err(|e| EvalError::io(&path, "read", e))?;
    let state: CheckpointState = serde_json::from_str(&text)
        .map_err(|e| EvalError::checkpoint(&path, format!("damaged: {e}")))?;
    // `epoch` counts completed epochs (a mid-epoch checkpoint after an interrupt is inside the
    // next one, which `--resume` finishes).
    Ok(Some(state.epoch))
}

/// The pose directory of a tactile architecture on a task: the hash covers the `[tactile]` and
/// `[pose_training]` sections, so variants that share them share one estimator.
fn pose_dir(out: &Path, task: &str, config: &PolicyConfig) -> PathBuf {
    let key = serde_json::to_string(&(&config.tactile, &config.pose_training)).unwrap_or_default();
    out.join("data")
        .join(task)
        .join(format!("pose-{:08x}", fnv1a(key.as_bytes()) as u32))
}

struct Grid<'a> {
    ablation: &'a Ablation,
    options: &'a AblateOptions,
    sizes: SensorSizes,
}

impl Grid<'_> {
    fn say(&self, line: &str) {
        if self.options.progress == ProgressMode::Auto {
            eprintln!("{line}");
        }
    }

    fn interrupted(&self) -> bool {
        self.options
            .interrupt
            .as_ref()
            .is_some_and(|f| f.load(Ordering::SeqCst))
    }

    fn demos(&self, task: &str) -> Result<PathBuf> {
        let dir = self.options.out.join("data").join(task);
        let file = dir.join("demos.mcap");
        if file.is_file() {
            return Ok(file);
        }
        std::fs::create_dir_all(&dir).map_err(|e| EvalError::io(&dir, "create", e))?;
        let d = &self.ablation.config.data;
        self.say(&format!(
            "[{task}] collecting {} demonstrations → {}",
            d.episodes,
            file.display()
        ));
        let report = collect(
            &CollectOptions {
                task: task.to_string(),
                episodes: d.episodes,
                seed: d.seed,
                expert: "scripted".into(),
                sizes: self.sizes.clone(),
                max_attempts: d.max_attempts.unwrap_or(3 * d.episodes),
                out: file.clone(),
                action_noise: d.action_noise(),
            },
            self.options.progress,
        )?;
        write_json(&dir.join("demos.json"), &report)?;
        Ok(file)
    }

    fn pose(&self, task: &str, demos: &Path, config: &PolicyConfig) -> Result<PathBuf> {
        let dir = pose_dir(&self.options.out, task, config);
        if dir.join(POSE_REPORT_FILE).is_file() {
            return Ok(dir);
        }
        let p = &self.ablation.config.pose;
        let data = match p.source {
            PoseSource::Demos => demos.to_path_buf(),
            PoseSource::Sequences => {
                let file = self.options.out.join("data").join(task).join("pose.mcap");
                if !file.is_file() {
                    self.say(&format!(
                        "[{task}] collecting {} pose sequences",
                        p.sequences
                    ));
                    collect_pose(
                        &CollectPoseOptions {
                            task: task.to_string(),
                            sequences: p.sequences,
                            seed: 1_000_000,
                            tactile_size: config.tactile.image_size,
                            seconds_per_grasp: 10.0,
                            out: file.clone(),
                        },
                        self.options.progress,
                    )?;
                }
                file
            }
        };
        self.say(&format!(
            "[{task}] training the pose estimator → {}",
            dir.display()
        ));
        let report = train_pose(config, &data, &dir, self.options.progress)?;
        self.say(&format!(
            "[{task}] pose estimator: {:.2} mm, {:.2}° mean error ({})",
            report.errors.translation_mm_mean, report.errors.rotation_deg_mean, report.evaluated_on
        ));
        Ok(dir)
    }

    /// Runs one cell to completion (or to an interrupt); returns its record.
    fn cell(
        &self,
        variant: &ResolvedVariant,
        task: &str,
        seed: u64,
        demos: &Path,
        pose: Option<&Path>,
    ) -> Result<CellRecord> {
        let out = &self.options.out;
        let file = cell_file(out, &variant.id, task, seed);
        let run_dir = out
            .join("runs")
            .join(&variant.id)
            .join(task)
            .join(format!("seed-{seed}"));
        let mut config = variant.config.clone();
        config.seed = seed;
        config.task = task.to_string();
        let mut record = read_cell(&file)?.unwrap_or(CellRecord {
            variant: variant.id.clone(),
            label: variant.variant.label.clone(),
            task: task.to_string(),
            seed,
            run_dir: run_dir.clone(),
            epochs: config.training.epochs,
            evaluations: Vec::new(),
            complete: false,
        });
        record.label = variant.variant.label.clone();
        let stages = self.ablation.checkpoint_epochs(variant);
        let last = *stages.last().unwrap_or(&config.training.epochs);
        let default_steps = config.sampling_steps();
        for &epoch in &stages {
            let steps_here = if epoch == last {
                self.ablation.final_steps(variant)
            } else {
                vec![default_steps]
            };
            let pending: Vec<usize> = steps_here
                .iter()
                .copied()
                .filter(|&k| {
                    !record
                        .evaluations
                        .iter()
                        .any(|e| e.epoch == epoch && e.steps == k)
                })
                .collect();
            if pending.is_empty() {
                continue;
            }
            // Train up to `epoch`.
            let mut done = trained_epochs(&run_dir)?;
            if done.is_none() && run_dir.join(RUN_FILE).is_file() {
                // A run that never wrote a checkpoint: start it again.
                std::fs::remove_dir_all(&run_dir)
                    .map_err(|e| EvalError::io(&run_dir, "remove", e))?;
            }
            if done.is_none_or(|d| d < epoch) {
                let from = done.unwrap_or(0);
                self.say(&format!(
                    "[{} | {task} | seed {seed}] training epochs {}–{epoch} of {}",
                    variant.variant.label,
                    from + 1,
                    config.training.epochs
                ));
                let summary = train(&TrainOptions {
                    config: Some(config.clone()),
                    data: demos.to_path_buf(),
                    pose: pose.map(Path::to_path_buf),
                    out: run_dir.clone(),
                    resume: done.is_some(),
                    epochs: None,
                    stop_after: Some(epoch - from),
                    progress: self.options.progress,
                    interrupt: self.options.interrupt.clone(),
                    shards: None,
                    inject_nonfinite_loss: Vec::new(),
                })?;
                if summary.outcome == TrainOutcome::Interrupted {
                    return Ok(record);
                }
                done = trained_epochs(&run_dir)?;
            }
            if done != Some(epoch) {
                return Err(EvalError::checkpoint(
                    &run_dir,
                    format!(
                        "expected a checkpoint after epoch {epoch}, found {done:?} (a run trained \
                         further than this grid's plan; remove it or the cell file to redo it)"
                    ),
                ));
            }
            for steps in pending {
                if self.interrupted() {
                    return Ok(record);
                }
                let e = &self.ablation.config.eval;
                self.say(&format!(
                    "[{} | {task} | seed {seed}] evaluating epoch {epoch}, {steps} steps, {} episodes",
                    variant.variant.label, e.episodes
                ));
                let report = evaluate(&EvalOptions {
                    run_dir: run_dir.clone(),
                    episodes: e.episodes,
                    seed: e.seed,
                    steps: Some(steps),
                    task: Some(task.to_string()),
                    workers: e.workers,
                    weights: WeightsChoice::Ema,
                    checkpoint: None,
                    max_steps: e.max_steps,
                    action_steps: None,
                    temporal_ensemble: None,
                    spacing: None,
                    bf16_unet: false,
                    write: true,
                    progress: self.options.progress,
                })?;
                record.evaluations.push(CellEval::from_report(
                    epoch,
                    steps == default_steps,
                    &report,
                ));
                write_json(&file, &record)?;
            }
        }
        record.complete = true;
        write_json(&file, &record)?;
        Ok(record)
    }
}

/// Runs (or continues) the grid and writes the tables (see the module docs).
pub fn ablate(options: &AblateOptions) -> Result<AblateSummary> {
    let ablation = Ablation::load(&options.config)?;
    let out = &options.out;
    std::fs::create_dir_all(out).map_err(|e| EvalError::io(out, "create", e))?;
    write_atomic(&out.join("ablation.toml"), ablation.text.as_bytes())?;
    record_grid(&ablation, out)?;
    let grid = Grid {
        ablation: &ablation,
        options,
        sizes: ablation.sensor_sizes()?,
    };
    let c = &ablation.config;
    let total = ablation.variants.len() * c.tasks.len() * c.seeds.len();
    let mut ran = 0usize;
    let mut interrupted = false;
    if !options.table_only {
        let mut index = 0usize;
        'grid: for task in &c.tasks {
            let pending = ablation.variants.iter().any(|v| {
                c.seeds.iter().any(|&s| {
                    read_cell(&cell_file(out, &v.id, task, s))
                        .ok()
                        .flatten()
                        .is_none_or(|r| !r.complete)
                })
            });
            if !pending {
                index += ablation.variants.len() * c.seeds.len();
                continue;
            }
            let prep_lock = cluster::lock_prep(out, task)?;
            let demos = grid.demos(task)?;
            let mut poses = Vec::new();
            for variant in &ablation.variants {
                poses.push(if variant.config.needs_pose_front_end() {
                    Some(grid.pose(task, &demos, &variant.config)?)
                } else {
                    None
                });
            }
            drop(prep_lock);
            for (variant, pose) in ablation.variants.iter().zip(poses) {
                for &seed in &c.seeds {
                    index += 1;
                    let file = cell_file(out, &variant.id, task, seed);
                    if read_cell(&file)?.is_some_and(|r| r.complete) {
                        continue;
                    }
                    let what = format!(
                        "cell {} ({} on {task}, seed {seed})",
                        index - 1,
                        variant.variant.label
                    );
                    let _cell_lock = cluster::lock_cell(out, &variant.id, task, seed, &what)?;
                    grid.say(&format!(
                        "cell {index}/{total}: {} on {task}, seed {seed}",
                        variant.variant.label
                    ));
                    let record = grid.cell(variant, task, seed, &demos, pose.as_deref())?;
                    if !record.complete || grid.interrupted() {
                        interrupted = true;
                        break 'grid;
                    }
                    ran += 1;
                }
            }
        }
    }
    let mut cells = Vec::new();
    for variant in &ablation.variants {
        for task in &c.tasks {
            for &seed in &c.seeds {
                if let Some(r) = read_cell(&cell_file(out, &variant.id, task, seed))? {
                    cells.push(r);
                }
            }
        }
    }
    let table = build_table(&ablation, &cells);
    let files = write_tables(out, &table)?;
    Ok(AblateSummary {
        cells: total,
        complete: cells.iter().filter(|r| r.complete).count(),
        ran,
        interrupted,
        files,
        table,
    })
}
