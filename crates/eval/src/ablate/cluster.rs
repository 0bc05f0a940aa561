//! A grid's work as separate processes, for clusters: `poco ablate --prep T` (the data and
//! pose estimators of task `T`), `poco ablate --cell I` (one variant × task × seed), the Slurm
//! job arrays that run them (`--slurm`, `--submit`), and `--status` / `--collect` over the
//! output folder while or after they run (docs/cluster.md).
//!
//! Every process works in the same output folder as the local run and writes the same files,
//! atomically; what several processes share is locked:
//!
//! - the data and pose estimators of a task, by `OUT/data/<task>/.prep.lock` (a cell that
//!   finds them missing makes them itself, after waiting for whoever holds the lock);
//! - a cell, by `OUT/cells/.<cell>.lock`, held for the whole cell: a second process asked for
//!   the same cell is refused, naming the holder's pid.
//!
//! A cell interrupted by SIGTERM (Slurm's preemption, `scancel --signal=TERM`, the time limit
//! with `--signal`) checkpoints its training and exits with status 130; run again (Slurm's
//! `--requeue`, `scontrol requeue`) it resumes from that checkpoint, and its results are the
//! local run's bit for bit at the same thread count.

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::process::Command;

use serde::{Deserialize, Serialize};

use super::{AblateOptions, Ablation, Grid, cell_file, read_cell, write_json};
use crate::error::{EvalError, Result};

/// The grid's record of where its ablation file is: `OUT/grid.json`.
pub const GRID_FILE: &str = "grid.json";

/// One cell of the grid in the order every entry point numbers them: tasks in the file's
/// order, then variants, then seeds (`--cell I` and the Slurm array index).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct CellRef {
    /// Position in the grid (the array index).
    pub index: usize,
    /// Index of the task in `tasks`.
    pub task_index: usize,
    /// The task.
    pub task: String,
    /// Index of the variant.
    pub variant: usize,
    /// Variant identifier.
    pub variant_id: String,
    /// Variant label.
    pub label: String,
    /// Training seed.
    pub seed: u64,
}

impl Ablation {
    /// Every cell, numbered (see [`CellRef`]).
    pub fn cells(&self) -> Vec<CellRef> {
        let mut out = Vec::new();
        for (t, task) in self.config.tasks.iter().enumerate() {
            for (v, variant) in self.variants.iter().enumerate() {
                for &seed in &self.config.seeds {
                    out.push(CellRef {
                        index: out.len(),
                        task_index: t,
                        task: task.clone(),
                        variant: v,
                        variant_id: variant.id.clone(),
                        label: variant.variant.label.clone(),
                        seed,
                    });
                }
            }
        }
        out
    }
}

#[derive(Serialize, Deserialize)]
struct GridRecord {
    /// The ablation file, absolute.
    config: PathBuf,
    cells: usize,
    tasks: usize,
}

/// Writes `OUT/grid.json` (the ablation file's absolute path), so `--status DIR` and
/// `--collect DIR` find the grid without `--config`.
pub fn record_grid(ablation: &Ablation, out: &Path) -> Result<()> {
    let config = std::path::absolute(&ablation.file)
        .map_err(|e| EvalError::io(&ablation.file, "resolve", e))?;
    write_json(
        &out.join(GRID_FILE),
        &GridRecord {
            config,
            cells: ablation.cells().len(),
            tasks: ablation.config.tasks.len(),
        },
    )
}

/// The ablation of an output folder: `config` if given, else the file `OUT/grid.json` names.
pub fn load_grid(out: &Path, config: Option<&Path>) -> Result<Ablation> {
    if let Some(c) = config {
        return Ablation::load(c);
    }
    let path = out.join(GRID_FILE);
    let text = std::fs::read_to_string(&path).map_err(|e| {
        EvalError::io(
            &path,
            "read (is this a `poco ablate` output folder? else pass --config)",
            e,
        )
    })?;
    let record: GridRecord = serde_json::from_str(&text)
        .map_err(|e| EvalError::checkpoint(&path, format!("damaged grid record: {e}")))?;
    Ablation::load(&record.config)
}

/// An exclusive lock on `path` (created), held while the returned file lives.
/// `wait`: block until it is free; else fail at once naming the holder's pid.
fn lock(path: &Path, wait: bool, what: &str) -> Result<File> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| EvalError::io(dir, "create", e))?;
    }
    let mut file = OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(path)
        .map_err(|e| EvalError::io(path, "open", e))?;
    if wait {
        file.lock().map_err(|e| EvalError::io(path, "lock", e))?;
    } else {
        match file.try_lock() {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) => {
                let mut holder = String::new();
                // The pid is informative only.
                let _ = file.read_to_string(&mut holder);
                return Err(EvalError::Input {
                    what: "ablate",
                    message: format!(
                        "{what} is being run by another process (pid {}, lock {})",
                        holder.trim(),
                        path.display()
                    ),
                });
            }
            Err(TryLockError::Error(e)) => return Err(EvalError::io(path, "lock", e)),
        }
    }
    let pid = std::process::id().to_string();
    file.set_len(0)
        .and_then(|()| file.seek(SeekFrom::Start(0)))
        .and_then(|_| file.write_all(pid.as_bytes()))
        .map_err(|e| EvalError::io(path, "write", e))?;
    Ok(file)
}

/// Whether another process holds the lock at `path` now.
fn held(path: &Path) -> bool {
    let Ok(file) = OpenOptions::new().read(true).write(true).open(path) else {
        return false;
    };
    matches!(file.try_lock(), Err(TryLockError::WouldBlock))
}

fn cell_lock_path(out: &Path, cell: &CellRef) -> PathBuf {
    lock_path_of(out, &cell.variant_id, &cell.task, cell.seed)
}

fn lock_path_of(out: &Path, variant: &str, task: &str, seed: u64) -> PathBuf {
    out.join("cells")
        .join(format!(".{variant}__{task}__seed-{seed}.lock"))
}

/// The lock of cell (variant, task, seed), taken without waiting: the local grid takes it too,
/// so a `poco ablate` beside running `--cell` jobs refuses the cell instead of writing into it.
pub(super) fn lock_cell(
    out: &Path,
    variant: &str,
    task: &str,
    seed: u64,
    what: &str,
) -> Result<File> {
    lock(&lock_path_of(out, variant, task, seed), false, what)
}

/// The lock of a task's data and pose estimators, waited for.
pub(super) fn lock_prep(out: &Path, task: &str) -> Result<File> {
    lock(
        &out.join("data").join(task).join(".prep.lock"),
        true,
        "data",
    )
}

/// What a process did with its cell or task: `OUT/slurm/state/<name>.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WorkState {
    /// `running`, `done`, `interrupted` or `failed`.
    pub state: String,
    /// Process id.
    pub pid: u32,
    /// Slurm job and array index, when run by Slurm.
    #[serde(default)]
    pub slurm_job: Option<String>,
    /// The error, for `failed`.
    #[serde(default)]
    pub error: Option<String>,
}

fn state_file(out: &Path, name: &str) -> PathBuf {
    out.join("slurm").join("state").join(format!("{name}.json"))
}

fn write_state(out: &Path, name: &str, state: &str, error: Option<String>) -> Result<()> {
    let slurm_job = std::env::var("SLURM_ARRAY_JOB_ID")
        .ok()
        .map(|j| match std::env::var("SLURM_ARRAY_TASK_ID") {
            Ok(t) => format!("{j}_{t}"),
            Err(_) => j,
        })
        .or_else(|| std::env::var("SLURM_JOB_ID").ok());
    write_json(
        &state_file(out, name),
        &WorkState {
            state: state.into(),
            pid: std::process::id(),
            slurm_job,
            error,
        },
    )
}

fn read_state(out: &Path, name: &str) -> Option<WorkState> {
    let text = std::fs::read_to_string(state_file(out, name)).ok()?;
    serde_json::from_str(&text).ok()
}

/// Makes (or waits for, or finds) task `task_index`'s demonstrations and every pose estimator
/// its variants need; returns the demonstrations' file and each variant's pose directory.
fn prepare(grid: &Grid, task_index: usize) -> Result<(PathBuf, Vec<Option<PathBuf>>)> {
    let ablation = grid.ablation;
    let task = &ablation.config.tasks[task_index];
    let out = &grid.options.out;
    let _lock = lock_prep(out, task)?;
    let demos = grid.demos(task)?;
    let mut poses = Vec::new();
    for variant in &ablation.variants {
        poses.push(if variant.config.needs_pose_front_end() {
            Some(grid.pose(task, &demos, &variant.config)?)
        } else {
            None
        });
    }
    Ok((demos, poses))
}

fn grid_of<'a>(ablation: &'a Ablation, options: &'a AblateOptions) -> Result<Grid<'a>> {
    std::fs::create_dir_all(&options.out).map_err(|e| EvalError::io(&options.out, "create", e))?;
    record_grid(ablation, &options.out)?;
    Ok(Grid {
        ablation,
        options,
        sizes: ablation.sensor_sizes()?,
    })
}

/// `poco ablate --prep T`: task `T`'s data and pose estimators (what the Slurm prep array
/// runs before the cells).
pub fn run_prep(ablation: &Ablation, options: &AblateOptions, task_index: usize) -> Result<()> {
    let tasks = ablation.config.tasks.len();
    if task_index >= tasks {
        return Err(EvalError::Input {
            what: "--prep",
            message: format!("task index {task_index} is outside 0..{tasks}"),
        });
    }
    let grid = grid_of(ablation, options)?;
    let name = format!("prep-{task_index}");
    write_state(&options.out, &name, "running", None)?;
    match prepare(&grid, task_index) {
        Ok(_) => write_state(&options.out, &name, "done", None),
        Err(e) => {
            write_state(&options.out, &name, "failed", Some(e.to_string()))?;
            Err(e)
        }
    }
}

/// How a `--cell` run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CellOutcome {
    /// Every planned evaluation is recorded.
    Complete,
    /// Stopped by an interrupt (SIGTERM / Ctrl-C) after checkpointing; run it again to resume.
    Interrupted,
}

/// `poco ablate --cell I`: one cell, idempotently (a finished cell returns at once; a
/// half-finished one resumes).
pub fn run_cell(ablation: &Ablation, options: &AblateOptions, index: usize) -> Result<CellOutcome> {
    let cells = ablation.cells();
    let Some(cell) = cells.get(index) else {
        return Err(EvalError::Input {
            what: "--cell",
            message: format!("cell index {index} is outside 0..{}", cells.len()),
        });
    };
    let grid = grid_of(ablation, options)?;
    let out = &options.out;
    let what = format!(
        "cell {index} ({} on {}, seed {})",
        cell.label, cell.task, cell.seed
    );
    let _cell_lock = lock(&cell_lock_path(out, cell), false, &what)?;
    let name = format!("cell-{index}");
    if read_cell(&cell_file(out, &cell.variant_id, &cell.task, cell.seed))?
        .is_some_and(|r| r.complete)
    {
        write_state(out, &name, "done", None)?;
        return Ok(CellOutcome::Complete);
    }
    write_state(out, &name, "running", None)?;
    let result = prepare(&grid, cell.task_index).and_then(|(demos, poses)| {
        grid.cell(
            &ablation.variants[cell.variant],
            &cell.task,
            cell.seed,
            &demos,
            poses[cell.variant].as_deref(),
        )
    });
    match result {
        Ok(record) if record.complete => {
            write_state(out, &name, "done", None)?;
            Ok(CellOutcome::Complete)
        }
        Ok(_) => {
            write_state(out, &name, "interrupted", None)?;
            Ok(CellOutcome::Interrupted)
        }
        Err(e) => {
            write_state(out, &name, "failed", Some(e.to_string()))?;
            Err(e)
        }
    }
}

/// `--partition` etc. given on the command line, over the file's `[slurm]`.
#[derive(Clone, Debug, Default)]
pub struct SlurmOverrides {
    /// `--partition`.
    pub partition: Option<String>,
    /// `--account`.
    pub account: Option<String>,
    /// `--cpus-per-task`.
    pub cpus_per_task: Option<usize>,
    /// `--mem`.
    pub mem: Option<String>,
    /// `--time`.
    pub time: Option<String>,
}

/// The job scripts `--slurm` wrote.
#[derive(Clone, Debug, Serialize)]
pub struct SlurmPlan {
    /// The data / pose-estimator array (one task per index).
    pub prep_script: PathBuf,
    /// The cell array (one cell per index), depending on the prep array.
    pub cells_script: PathBuf,
    /// Submits both with the dependency (what `--submit` does).
    pub submit_script: PathBuf,
    /// Array sizes (tasks, cells).
    pub prep_tasks: usize,
    /// Cells.
    pub cells: usize,
    /// Job ids, when submitted.
    pub jobs: Option<SlurmJobs>,
}

/// Job ids of a submitted grid: `OUT/slurm/jobs.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SlurmJobs {
    /// The prep array's job id.
    pub prep: String,
    /// The cell array's job id.
    pub cells: String,
}

/// `'…'` for a shell.
fn quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', "'\\''"))
}

/// Writes `OUT/slurm/{prep,cells}.sbatch` and `submit.sh` for the grid; `poco` is the binary
/// the jobs run (this one, by default).
pub fn write_slurm(
    ablation: &Ablation,
    out: &Path,
    overrides: &SlurmOverrides,
    poco: &Path,
) -> Result<SlurmPlan> {
    let mut s = ablation.config.slurm.clone();
    if let Some(p) = &overrides.partition {
        s.partition = Some(p.clone());
    }
    if let Some(a) = &overrides.account {
        s.account = Some(a.clone());
    }
    if let Some(c) = overrides.cpus_per_task {
        s.cpus_per_task = c;
    }
    if let Some(m) = &overrides.mem {
        s.mem = m.clone();
    }
    if let Some(t) = &overrides.time {
        s.time = t.clone();
    }
    s.validate()?;
    std::fs::create_dir_all(out).map_err(|e| EvalError::io(out, "create", e))?;
    let out = std::path::absolute(out).map_err(|e| EvalError::io(out, "resolve", e))?;
    record_grid(ablation, &out)?;
    let config = std::path::absolute(&ablation.file)
        .map_err(|e| EvalError::io(&ablation.file, "resolve", e))?;
    let dir = out.join("slurm");
    let logs = out.join("logs");
    for d in [&dir, &logs] {
        std::fs::create_dir_all(d).map_err(|e| EvalError::io(d, "create", e))?;
    }
    let tasks = ablation.config.tasks.len();
    let cells = ablation.cells().len();
    let slug = super::slug(&ablation.config.name);
    let script = |kind: &str, n: usize, time: &str, flag: &str| {
        let mut lines = vec![
            "#!/bin/bash".to_string(),
            format!("# poco ablate: {} of {}", kind, ablation.config.name),
            format!("#SBATCH --job-name=poco-{slug}-{kind}"),
            format!("#SBATCH --array=0-{}", n - 1),
            format!("#SBATCH --cpus-per-task={}", s.cpus_per_task),
            format!("#SBATCH --mem={}", s.mem),
            format!("#SBATCH --time={time}"),
            format!(
                "#SBATCH --output={}",
                logs.join(format!("{kind}-%a.log")).display()
            ),
            "#SBATCH --open-mode=append".to_string(),
            "#SBATCH --requeue".to_string(),
            // SIGTERM two minutes before the time limit: the cell checkpoints and exits 130.
            "#SBATCH --signal=B:TERM@120".to_string(),
        ];
        if let Some(p) = &s.partition {
            lines.push(format!("#SBATCH --partition={p}"));
        }
        if let Some(a) = &s.account {
            lines.push(format!("#SBATCH --account={a}"));
        }
        for e in &s.extra {
            lines.push(format!("#SBATCH {e}"));
        }
        lines.push(String::new());
        lines.push(
            "# One thread per allocated CPU: training's data-parallel shards follow the thread \
             count, so a rerun anywhere with the same count gives the same results."
                .into(),
        );
        lines.push(format!(
            "export RAYON_NUM_THREADS=\"${{SLURM_CPUS_PER_TASK:-{}}}\"",
            s.cpus_per_task
        ));
        lines.push(
            "echo \"== $(date -u +%FT%TZ) $(hostname) job ${SLURM_ARRAY_JOB_ID}_${SLURM_ARRAY_TASK_ID} \
             (restart ${SLURM_RESTART_COUNT:-0})\""
                .to_string(),
        );
        lines.push(format!(
            "exec {} ablate --config {} --out {} {flag} \"$SLURM_ARRAY_TASK_ID\"",
            quote(&poco.display().to_string()),
            quote(&config.display().to_string()),
            quote(&out.display().to_string()),
        ));
        lines.join("\n") + "\n"
    };
    let prep_script = dir.join("prep.sbatch");
    let cells_script = dir.join("cells.sbatch");
    let submit_script = dir.join("submit.sh");
    let write = |path: &Path, text: String| -> Result<()> {
        crate::policy::write_atomic(path, text.as_bytes())?;
        set_executable(path)
    };
    write(&prep_script, script("prep", tasks, &s.prep_time, "--prep"))?;
    write(&cells_script, script("cell", cells, &s.time, "--cell"))?;
    write(
        &submit_script,
        format!(
            "#!/bin/bash\n# Submits the grid: the prep array, then the cells once it has succeeded.\n\
             set -euo pipefail\n\
             prep=$(sbatch --parsable {})\n\
             cells=$(sbatch --parsable --dependency=afterok:\"${{prep%%;*}}\" {})\n\
             echo \"prep ${{prep%%;*}} cells ${{cells%%;*}}\"\n",
            quote(&prep_script.display().to_string()),
            quote(&cells_script.display().to_string())
        ),
    )?;
    Ok(SlurmPlan {
        prep_script,
        cells_script,
        submit_script,
        prep_tasks: tasks,
        cells,
        jobs: None,
    })
}

#[cfg(unix)]
fn set_executable(path: &Path) -> Result<()> {
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o755))
        .map_err(|e| EvalError::io(path, "chmod", e))
}

#[cfg(not(unix))]
fn set_executable(_: &Path) -> Result<()> {
    Ok(())
}

fn sbatch(args: &[String]) -> Result<String> {
    let out = Command::new("sbatch")
        .arg("--parsable")
        .args(args)
        .output()
        .map_err(|e| EvalError::Input {
            what: "--submit",
            message: format!("cannot run sbatch ({e}); is Slurm installed and on PATH?"),
        })?;
    if !out.status.success() {
        return Err(EvalError::Input {
            what: "--submit",
            message: format!(
                "sbatch {} failed ({}): {}",
                args.join(" "),
                out.status,
                String::from_utf8_lossy(&out.stderr).trim()
            ),
        });
    }
    let id = String::from_utf8_lossy(&out.stdout);
    // `--parsable` prints `jobid[;cluster]`.
    Ok(id.trim().split(';').next().unwrap_or("").to_string())
}

/// Submits the plan's two arrays (`--dependency=afterok`) and records `OUT/slurm/jobs.json`.
pub fn submit(plan: &mut SlurmPlan, out: &Path) -> Result<SlurmJobs> {
    let prep = sbatch(&[plan.prep_script.display().to_string()])?;
    let cells = sbatch(&[
        format!("--dependency=afterok:{prep}"),
        plan.cells_script.display().to_string(),
    ])?;
    let jobs = SlurmJobs { prep, cells };
    write_json(&out.join("slurm").join("jobs.json"), &jobs)?;
    plan.jobs = Some(jobs.clone());
    Ok(jobs)
}

/// A cell's state for `--status`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum CellState {
    /// Every evaluation recorded.
    Done,
    /// A process runs it now (Slurm says so, or its lock is held).
    Running,
    /// Its last process failed, or stopped without finishing and nothing runs it.
    Failed,
    /// Not started, waiting in Slurm's queue, or interrupted and waiting to be run again.
    Pending,
}

/// One row of `--status`.
#[derive(Clone, Debug, Serialize)]
pub struct CellStatus {
    /// The cell.
    pub cell: CellRef,
    /// Its state.
    pub state: CellState,
    /// What the state is based on (Slurm's state, the record, the process's last word).
    pub detail: String,
    /// Its log under `OUT/logs/` (Slurm runs).
    pub log: PathBuf,
}

/// Array indices → Slurm states of a job, from `squeue` (empty without Slurm or the job).
fn squeue_states(job: &str) -> std::collections::BTreeMap<usize, String> {
    let mut map = std::collections::BTreeMap::new();
    let Ok(out) = Command::new("squeue")
        .args(["-h", "-r", "-j", job, "-o", "%i %T"])
        .output()
    else {
        return map;
    };
    for line in String::from_utf8_lossy(&out.stdout).lines() {
        let mut parts = line.split_whitespace();
        let (Some(id), Some(state)) = (parts.next(), parts.next()) else {
            continue;
        };
        if let Some(index) = id.rsplit('_').next().and_then(|i| i.parse().ok()) {
            map.insert(index, state.to_string());
        }
    }
    map
}

/// `poco ablate --status`: every cell's state, from the output folder and, for a submitted
/// grid, Slurm's queue.
pub fn status(ablation: &Ablation, out: &Path) -> Result<Vec<CellStatus>> {
    let jobs: Option<SlurmJobs> = std::fs::read_to_string(out.join("slurm").join("jobs.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok());
    let queue = jobs
        .as_ref()
        .map(|j| squeue_states(&j.cells))
        .unwrap_or_default();
    let mut rows = Vec::new();
    for cell in ablation.cells() {
        let record = read_cell(&cell_file(out, &cell.variant_id, &cell.task, cell.seed))?;
        let log = out.join("logs").join(format!("cell-{}.log", cell.index));
        let work = read_state(out, &format!("cell-{}", cell.index));
        let evaluations = record.as_ref().map_or(0, |r| r.evaluations.len());
        let (state, detail) = if record.as_ref().is_some_and(|r| r.complete) {
            (CellState::Done, format!("{evaluations} evaluations"))
        } else if let Some(q) = queue.get(&cell.index) {
            let state = match q.as_str() {
                "RUNNING" | "COMPLETING" | "CONFIGURING" => CellState::Running,
                _ => CellState::Pending,
            };
            (state, format!("Slurm: {q}"))
        } else if held(&cell_lock_path(out, &cell)) {
            (
                CellState::Running,
                format!("{evaluations} evaluations so far"),
            )
        } else {
            match work.as_ref().map(|w| w.state.as_str()) {
                Some("failed") => (
                    CellState::Failed,
                    work.and_then(|w| w.error).unwrap_or_default(),
                ),
                Some("running") => (
                    CellState::Failed,
                    "its process stopped without finishing (killed?); run it again to resume"
                        .into(),
                ),
                Some("interrupted") => (
                    CellState::Pending,
                    "interrupted after a checkpoint; run it again to resume".into(),
                ),
                _ => (CellState::Pending, "not started".into()),
            }
        };
        rows.push(CellStatus {
            cell,
            state,
            detail,
            log,
        });
    }
    Ok(rows)
}

/// `--status` as a Markdown table with a one-line summary.
pub fn status_markdown(rows: &[CellStatus]) -> String {
    let mut s = String::from("| cell | variant | task | seed | state | detail | log |\n");
    s.push_str("| ---: | --- | --- | ---: | --- | --- | --- |\n");
    for r in rows {
        s.push_str(&format!(
            "| {} | {} | {} | {} | {:?} | {} | {} |\n",
            r.cell.index,
            r.cell.label,
            r.cell.task,
            r.cell.seed,
            r.state,
            r.detail.replace('|', "/"),
            r.log.display()
        ));
    }
    let count = |st: CellState| rows.iter().filter(|r| r.state == st).count();
    s.push_str(&format!(
        "\n{} done, {} running, {} failed, {} pending of {} cells\n",
        count(CellState::Done),
        count(CellState::Running),
        count(CellState::Failed),
        count(CellState::Pending),
        rows.len()
    ));
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two tasks × two variants × two seeds, variant configs beside the file.
    fn grid(dir: &Path, extra: &str) -> Ablation {
        for (name, body) in [
            (
                "a.toml",
                "[tactile]\nencoder = \"none\"\n[fusion]\nkind = \"none\"\n",
            ),
            (
                "b.toml",
                "[training]\nepochs = 3\n[tactile]\nencoder = \"none\"\n[fusion]\nkind = \"none\"\n",
            ),
        ] {
            std::fs::write(dir.join(name), body).unwrap();
        }
        let text = format!(
            "name = \"My grid\"\ntasks = [\"plug-insert\", \"threading\"]\nseeds = [3, 4]\n\
             [data]\nepisodes = 2\n[eval]\nepisodes = 1\n{extra}\n\
             [[variant]]\nlabel = \"A\"\nconfig = \"a.toml\"\n\
             [[variant]]\nlabel = \"B\"\nconfig = \"b.toml\"\n"
        );
        let file = dir.join("grid.toml");
        std::fs::write(&file, &text).unwrap();
        Ablation::load(&file).unwrap()
    }

    #[test]
    fn cells_are_numbered_task_major_then_variant_then_seed() {
        let dir = crate::testing::TempDir::new("cluster-cells");
        let ab = grid(dir.path(), "");
        let cells = ab.cells();
        let keys: Vec<(usize, &str, &str, u64)> = cells
            .iter()
            .map(|c| (c.index, c.task.as_str(), c.label.as_str(), c.seed))
            .collect();
        assert_eq!(
            keys,
            [
                (0, "plug-insert", "A", 3),
                (1, "plug-insert", "A", 4),
                (2, "plug-insert", "B", 3),
                (3, "plug-insert", "B", 4),
                (4, "threading", "A", 3),
                (5, "threading", "A", 4),
                (6, "threading", "B", 3),
                (7, "threading", "B", 4),
            ]
        );
        assert!(
            cells
                .iter()
                .all(|c| c.task_index == usize::from(c.index >= 4))
        );
    }

    #[test]
    fn slurm_scripts_carry_the_settings_and_flags_override_them() {
        let dir = crate::testing::TempDir::new("cluster-scripts");
        let ab = grid(
            dir.path(),
            "[slurm]\npartition = \"cpu\"\naccount = \"lab\"\ncpus_per_task = 4\nmem = \"16G\"\n\
             extra = [\"--qos=long\"]\n",
        );
        let out = dir.path().join("out");
        let poco = Path::new("/opt/it's here/poco");
        let plan = write_slurm(
            &ab,
            &out,
            &SlurmOverrides {
                cpus_per_task: Some(8),
                time: Some("01:00:00".into()),
                ..SlurmOverrides::default()
            },
            poco,
        )
        .unwrap();
        assert_eq!((plan.prep_tasks, plan.cells), (2, 8));
        let cells = std::fs::read_to_string(&plan.cells_script).unwrap();
        for line in [
            "#SBATCH --job-name=poco-my-grid-cell",
            "#SBATCH --array=0-7",
            "#SBATCH --cpus-per-task=8",
            "#SBATCH --mem=16G",
            "#SBATCH --time=01:00:00",
            "#SBATCH --partition=cpu",
            "#SBATCH --account=lab",
            "#SBATCH --qos=long",
            "#SBATCH --requeue",
            "#SBATCH --signal=B:TERM@120",
            "export RAYON_NUM_THREADS=\"${SLURM_CPUS_PER_TASK:-8}\"",
        ] {
            assert!(cells.lines().any(|l| l == line), "no `{line}` in\n{cells}");
        }
        // The binary's path is quoted for the shell, quote included; the paths are absolute.
        assert!(
            cells.contains("exec '/opt/it'\\''s here/poco' ablate --config '/"),
            "{cells}"
        );
        assert!(cells.contains("--cell \"$SLURM_ARRAY_TASK_ID\""));
        let prep = std::fs::read_to_string(&plan.prep_script).unwrap();
        assert!(
            prep.contains("#SBATCH --array=0-1")
                && prep.contains("--prep \"$SLURM_ARRAY_TASK_ID\"")
        );
        assert!(prep.contains("#SBATCH --time=04:00:00"), "{prep}");
        let submit = std::fs::read_to_string(&plan.submit_script).unwrap();
        assert!(submit.contains("--dependency=afterok:"), "{submit}");
        // The grid records its file for --status / --collect.
        let back = load_grid(&out, None).unwrap();
        assert_eq!(back.cells(), ab.cells());
    }

    #[test]
    fn bad_slurm_settings_are_refused_by_key() {
        let dir = crate::testing::TempDir::new("cluster-bad");
        for (extra, key) in [
            ("[slurm]\ncpus_per_task = 0\n", "slurm.cpus_per_task"),
            ("[slurm]\nmem = \"8 G\"\n", "slurm.mem"),
            ("[slurm]\npartition = \"a'b\"\n", "slurm.partition"),
            ("[slurm]\nextra = [\"qos=x\"]\n", "slurm.extra[0]"),
            ("[slurm]\nnodes = 2\n", "nodes"),
        ] {
            for name in ["a.toml", "b.toml"] {
                std::fs::write(
                    dir.path().join(name),
                    "[tactile]\nencoder = \"none\"\n[fusion]\nkind = \"none\"\n",
                )
                .unwrap();
            }
            let text = format!(
                "name = \"g\"\ntasks = [\"plug-insert\"]\nseeds = [0]\n[data]\nepisodes = 1\n\
                 [eval]\nepisodes = 1\n{extra}\n[[variant]]\nlabel = \"A\"\nconfig = \"a.toml\"\n"
            );
            let err = Ablation::from_text(&dir.path().join("g.toml"), text)
                .unwrap_err()
                .to_string();
            assert!(err.contains(key), "{extra}: {err}");
        }
    }

    #[test]
    fn status_reads_records_states_and_locks() {
        let dir = crate::testing::TempDir::new("cluster-status");
        let ab = grid(dir.path(), "");
        let out = dir.path().join("out");
        let cells = ab.cells();
        // Cell 0 finished; cell 1's process failed; cell 2's stopped without a word; cell 3
        // was interrupted; cell 4 is held by a live process (this one); the rest never ran.
        let c0 = &cells[0];
        write_json(
            &cell_file(&out, &c0.variant_id, &c0.task, c0.seed),
            &super::super::CellRecord {
                variant: c0.variant_id.clone(),
                label: c0.label.clone(),
                task: c0.task.clone(),
                seed: c0.seed,
                run_dir: out.join("runs"),
                epochs: 1,
                evaluations: Vec::new(),
                complete: true,
            },
        )
        .unwrap();
        write_state(&out, "cell-1", "failed", Some("no space left".into())).unwrap();
        write_state(&out, "cell-2", "running", None).unwrap();
        write_state(&out, "cell-3", "interrupted", None).unwrap();
        let _held = lock(&cell_lock_path(&out, &cells[4]), false, "cell 4").unwrap();
        let rows = status(&ab, &out).unwrap();
        let states: Vec<CellState> = rows.iter().map(|r| r.state).collect();
        use CellState::*;
        assert_eq!(
            states,
            [
                Done, Failed, Failed, Pending, Running, Pending, Pending, Pending
            ]
        );
        assert_eq!(rows[1].detail, "no space left");
        assert!(rows[2].detail.contains("stopped without finishing"));
        assert!(rows[5].log.ends_with("logs/cell-5.log"));
        let md = status_markdown(&rows);
        assert!(
            md.contains("1 done, 1 running, 2 failed, 4 pending of 8 cells"),
            "{md}"
        );
    }

    #[test]
    fn a_cell_another_process_runs_is_refused_and_indices_are_checked() {
        let dir = crate::testing::TempDir::new("cluster-lock");
        let ab = grid(dir.path(), "");
        let out = dir.path().join("out");
        let options = AblateOptions {
            config: ab.file.clone(),
            out: out.clone(),
            table_only: false,
            progress: crate::progress::ProgressMode::Silent,
            interrupt: None,
        };
        let cells = ab.cells();
        // Held through a second open file description, as another process would hold it.
        let _other = lock(&cell_lock_path(&out, &cells[2]), false, "cell 2").unwrap();
        let err = run_cell(&ab, &options, 2).unwrap_err().to_string();
        assert!(
            err.contains("cell 2 (B on plug-insert, seed 3) is being run by another process"),
            "{err}"
        );
        let err = run_cell(&ab, &options, 8).unwrap_err().to_string();
        assert!(err.contains("outside 0..8"), "{err}");
        let err = run_prep(&ab, &options, 2).unwrap_err().to_string();
        assert!(err.contains("outside 0..2"), "{err}");
    }

    #[test]
    fn the_local_grid_refuses_a_cell_a_job_runs() {
        let dir = crate::testing::TempDir::new("cluster-local");
        let ab = grid(dir.path(), "");
        let out = dir.path().join("out");
        let cells = ab.cells();
        let _job = lock(&cell_lock_path(&out, &cells[0]), false, "cell 0").unwrap();
        let err = super::super::ablate(&AblateOptions {
            config: ab.file.clone(),
            out: out.clone(),
            table_only: false,
            progress: crate::progress::ProgressMode::Silent,
            interrupt: None,
        })
        .unwrap_err()
        .to_string();
        assert!(
            err.contains("cell 0 (A on plug-insert, seed 3) is being run by another process"),
            "{err}"
        );
        // Nothing of the cell was written.
        assert!(!out.join("runs").exists());
    }
}
