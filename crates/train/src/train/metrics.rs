//! Training records in the run directory: `metrics.jsonl` (one JSON object per epoch),
//! `loss.png` and `summary.json`.

use std::io::Write;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{EvalError, Result};
use crate::plot::loss_curve_png;
use crate::policy::write_atomic;

/// The metrics file of a run.
pub const METRICS_FILE: &str = "metrics.jsonl";
/// The loss curve of a run.
pub const PLOT_FILE: &str = "loss.png";
/// The summary of the last training invocation.
pub const SUMMARY_FILE: &str = "summary.json";

/// One line of `metrics.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpochMetrics {
    /// Epochs completed (1 for the first).
    pub epoch: usize,
    /// Optimiser steps taken.
    pub step: u64,
    /// Mean training loss over the epoch's batches.
    pub train_loss: Option<f32>,
    /// Validation loss, on epochs that compute it.
    pub val_loss: Option<f32>,
    /// Learning rate of the epoch's last step.
    pub lr: f64,
    /// Wall time of the epoch, seconds.
    pub epoch_s: f64,
    /// Training wall time so far (all invocations), seconds.
    pub elapsed_s: f64,
    /// Training windows per second during the epoch.
    pub samples_per_s: f64,
    /// Batches of the epoch skipped for a non-finite loss or gradient
    /// (`training.skip_nonfinite_batches`); absent while zero.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub skipped_batches: u64,
}

fn is_zero(v: &u64) -> bool {
    *v == 0
}

/// Starts an empty metrics file.
pub(crate) fn reset(run_dir: &Path) -> Result<()> {
    write_atomic(&run_dir.join(METRICS_FILE), b"")
}

/// Appends one line.
pub(crate) fn append(run_dir: &Path, line: &EpochMetrics) -> Result<()> {
    let path = run_dir.join(METRICS_FILE);
    let text =
        serde_json::to_string(line).map_err(|e| EvalError::checkpoint(&path, e.to_string()))?;
    let mut file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .map_err(|e| EvalError::io(&path, "open", e))?;
    writeln!(file, "{text}").map_err(|e| EvalError::io(&path, "append to", e))
}

/// Reads every line of a run's metrics.
pub fn read_metrics(run_dir: &Path) -> Result<Vec<EpochMetrics>> {
    let path = run_dir.join(METRICS_FILE);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(EvalError::io(&path, "read", e)),
    };
    // An append cut short by a kill leaves a last line without its newline: that record was
    // never complete, so it is dropped (a resume rewrites it); any other bad line is an error.
    let torn = !text.is_empty() && !text.ends_with('\n');
    let lines: Vec<&str> = text.lines().collect();
    let mut out = Vec::with_capacity(lines.len());
    for (i, l) in lines.iter().enumerate() {
        if l.trim().is_empty() {
            continue;
        }
        match serde_json::from_str(l) {
            Ok(m) => out.push(m),
            Err(_) if torn && i + 1 == lines.len() => {}
            Err(e) => {
                return Err(EvalError::checkpoint(
                    &path,
                    format!("line {} is not a metrics record: {e}", i + 1),
                ));
            }
        }
    }
    Ok(out)
}

/// Keeps the lines of epochs up to `epochs` (a resumed run repeats what came after its
/// checkpoint) and returns them.
pub(crate) fn truncate(run_dir: &Path, epochs: usize) -> Result<Vec<EpochMetrics>> {
    let kept: Vec<EpochMetrics> = read_metrics(run_dir)?
        .into_iter()
        .filter(|m| m.epoch <= epochs)
        .collect();
    let mut text = String::new();
    for m in &kept {
        let line = serde_json::to_string(m)
            .map_err(|e| EvalError::checkpoint(run_dir.join(METRICS_FILE), e.to_string()))?;
        text.push_str(&line);
        text.push('\n');
    }
    write_atomic(&run_dir.join(METRICS_FILE), text.as_bytes())?;
    Ok(kept)
}

/// Draws the loss curve (training loss per epoch, validation where computed).
pub(crate) fn plot(run_dir: &Path, history: &[EpochMetrics], name: &str) -> Result<()> {
    let train: Vec<(f64, f64)> = history
        .iter()
        .filter_map(|m| m.train_loss.map(|l| (m.epoch as f64, f64::from(l))))
        .collect();
    let val: Vec<(f64, f64)> = history
        .iter()
        .filter_map(|m| m.val_loss.map(|l| (m.epoch as f64, f64::from(l))))
        .collect();
    let title = format!("{name}: training loss");
    loss_curve_png(&run_dir.join(PLOT_FILE), &title, &train, Some(&val))
}

/// Writes `summary.json`.
pub(crate) fn write_summary(run_dir: &Path, summary: &impl Serialize) -> Result<()> {
    let path = run_dir.join(SUMMARY_FILE);
    let text = serde_json::to_string_pretty(summary)
        .map_err(|e| EvalError::checkpoint(&path, e.to_string()))?;
    write_atomic(&path, text.as_bytes())
}
