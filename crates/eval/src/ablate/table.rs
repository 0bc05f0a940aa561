//! The ablation's tables: Table I (inference time and success per task, one row per variant)
//! and the sampling-step sweep (Fig. 7a), from the cell records.
//!
//! Per task and variant, each training seed contributes the average success over its evaluated
//! checkpoints (the paper's protocol: 50 initialisations × 10 checkpoints × 3 seeds) and,
//! separately, its best checkpoint's success (optimistic: the maximum of noisy estimates). Both
//! are summarised over seeds as mean ± the 95 % Student-t half-width; with a single seed there is
//! no spread over seeds, and the 95 % Wilson interval of the pooled episodes is shown instead.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::{Ablation, CellRecord, write_json};
use crate::charts::{Bar, BarSeries, StepSeries, grouped_bars_png, steps_chart_png};
use crate::error::{EvalError, Result};
use crate::policy::write_atomic;
use crate::stats::{Interval, MeanCi, mean_ci, quantile, wilson_interval};

/// Success of one variant on one task.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TaskResult {
    /// Task.
    pub task: String,
    /// Seeds with a complete cell.
    pub seeds_complete: usize,
    /// Seeds planned.
    pub seeds_planned: usize,
    /// Over seeds of the per-seed average over checkpoints.
    pub averaged: Option<MeanCi>,
    /// Over seeds of the per-seed best checkpoint.
    pub best: Option<MeanCi>,
    /// Every episode of every checkpoint and seed pooled: successes.
    pub pooled_successes: usize,
    /// Pooled episodes.
    pub pooled_episodes: usize,
    /// 95 % Wilson interval of the pooled rate.
    pub pooled_ci95: Option<Interval>,
    /// Per complete seed: (seed, average over checkpoints, best checkpoint).
    pub per_seed: Vec<(u64, f64, f64)>,
}

/// One row of Table I.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MethodRow {
    /// Label.
    pub label: String,
    /// Identifier.
    pub id: String,
    /// Config file.
    pub config: PathBuf,
    /// Generator kind.
    pub generator: String,
    /// Its own sampling steps.
    pub steps: usize,
    /// Median over cells of the final checkpoint's median latency per chunk, seconds.
    pub inference_s: Option<f64>,
    /// Same, encoders only.
    pub encode_s: Option<f64>,
    /// Same, denoising only.
    pub denoise_s: Option<f64>,
    /// Per task, in the ablation's order.
    pub tasks: Vec<TaskResult>,
}

/// One point of the sampling-step sweep: a variant on a task at a step count, final checkpoint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepsPoint {
    /// Variant label.
    pub label: String,
    /// Task.
    pub task: String,
    /// Sampling steps.
    pub steps: usize,
    /// Over seeds.
    pub success: MeanCi,
    /// Pooled Wilson interval.
    pub pooled_ci95: Option<Interval>,
    /// Median latency per chunk over seeds, seconds.
    pub latency_s: f64,
}

/// Everything the tables show.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AblationTable {
    /// Ablation name.
    pub name: String,
    /// Its description.
    pub description: String,
    /// Tasks (columns).
    pub tasks: Vec<String>,
    /// Training seeds.
    pub seeds: Vec<u64>,
    /// Episodes per evaluation.
    pub episodes: usize,
    /// First evaluation seed.
    pub eval_seed: u64,
    /// Checkpoints per run.
    pub checkpoints: usize,
    /// Rows.
    pub rows: Vec<MethodRow>,
    /// The sweep (empty without one).
    pub steps: Vec<StepsPoint>,
}

fn generator_kind(config: &crate::PolicyConfig) -> String {
    config.generator.kind().to_string()
}

fn median(values: &[f64]) -> Option<f64> {
    quantile(values, 0.5)
}

/// Aggregates the cell records (see the module docs).
pub fn build_table(ablation: &Ablation, cells: &[CellRecord]) -> AblationTable {
    let c = &ablation.config;
    let mut rows = Vec::new();
    let mut steps_points = Vec::new();
    for v in &ablation.variants {
        let default_steps = v.config.sampling_steps();
        let last_epoch = ablation
            .checkpoint_epochs(v)
            .last()
            .copied()
            .unwrap_or(v.config.training.epochs);
        let mine: Vec<&CellRecord> = cells.iter().filter(|r| r.variant == v.id).collect();
        let finals: Vec<&super::CellEval> = mine
            .iter()
            .filter(|r| r.complete)
            .flat_map(|r| r.evaluations.iter())
            .filter(|e| e.default_steps && e.epoch == last_epoch)
            .collect();
        let lat = |f: fn(&super::CellEval) -> f64| {
            median(&finals.iter().map(|e| f(e)).collect::<Vec<_>>())
        };
        let mut tasks = Vec::new();
        for task in &c.tasks {
            let complete: Vec<&&CellRecord> = mine
                .iter()
                .filter(|r| &r.task == task && r.complete)
                .collect();
            let mut per_seed = Vec::new();
            let (mut successes, mut episodes) = (0usize, 0usize);
            for r in &complete {
                let evals: Vec<_> = r.evaluations.iter().filter(|e| e.default_steps).collect();
                if evals.is_empty() {
                    continue;
                }
                let rates: Vec<f64> = evals.iter().map(|e| e.success_rate).collect();
                let average = rates.iter().sum::<f64>() / rates.len() as f64;
                let best = rates.iter().copied().fold(0.0, f64::max);
                successes += evals.iter().map(|e| e.successes).sum::<usize>();
                episodes += evals.iter().map(|e| e.episodes).sum::<usize>();
                per_seed.push((r.seed, average, best));
            }
            let averages: Vec<f64> = per_seed.iter().map(|p| p.1).collect();
            let bests: Vec<f64> = per_seed.iter().map(|p| p.2).collect();
            tasks.push(TaskResult {
                task: task.clone(),
                seeds_complete: per_seed.len(),
                seeds_planned: c.seeds.len(),
                averaged: mean_ci(&averages),
                best: mean_ci(&bests),
                pooled_successes: successes,
                pooled_episodes: episodes,
                pooled_ci95: wilson_interval(successes, episodes, 0.95),
                per_seed,
            });
            // The sweep on this task.
            let sweep = ablation.final_steps(v);
            if sweep.len() > 1 {
                for &k in &sweep {
                    let evals: Vec<&super::CellEval> = complete
                        .iter()
                        .flat_map(|r| r.evaluations.iter())
                        .filter(|e| e.epoch == last_epoch && e.steps == k)
                        .collect();
                    let rates: Vec<f64> = evals.iter().map(|e| e.success_rate).collect();
                    let Some(success) = mean_ci(&rates) else {
                        continue;
                    };
                    let s: usize = evals.iter().map(|e| e.successes).sum();
                    let n: usize = evals.iter().map(|e| e.episodes).sum();
                    steps_points.push(StepsPoint {
                        label: v.variant.label.clone(),
                        task: task.clone(),
                        steps: k,
                        success,
                        pooled_ci95: wilson_interval(s, n, 0.95),
                        latency_s: median(&evals.iter().map(|e| e.latency_s).collect::<Vec<_>>())
                            .unwrap_or(f64::NAN),
                    });
                }
            }
        }
        rows.push(MethodRow {
            label: v.variant.label.clone(),
            id: v.id.clone(),
            config: v.config_file.clone(),
            generator: generator_kind(&v.config),
            steps: default_steps,
            inference_s: lat(|e| e.latency_s),
            encode_s: lat(|e| e.encode_s),
            denoise_s: lat(|e| e.denoise_s),
            tasks,
        });
    }
    steps_points.sort_by(|a, b| {
        (a.label.as_str(), a.task.as_str(), a.steps).cmp(&(
            b.label.as_str(),
            b.task.as_str(),
            b.steps,
        ))
    });
    AblationTable {
        name: c.name.clone(),
        description: c.description.clone(),
        tasks: c.tasks.clone(),
        seeds: c.seeds.clone(),
        episodes: c.eval.episodes,
        eval_seed: c.eval.seed,
        checkpoints: c.eval.checkpoints,
        rows,
        steps: steps_points,
    }
}

/// `mean ± half` over seeds, or `rate [low, high]` (Wilson, pooled) with one seed, annotated
/// with the seeds done when some are missing.
fn cell_text(t: &TaskResult, best: bool) -> String {
    let summary = if best { &t.best } else { &t.averaged };
    let Some(m) = summary else {
        return "–".into();
    };
    let mut text = match (m.ci95_half, t.pooled_ci95) {
        (Some(h), _) => format!("{:.2} ± {:.2}", m.mean, h),
        (None, Some(ci)) if !best => format!("{:.2} [{:.2}, {:.2}]", m.mean, ci.low, ci.high),
        _ => format!("{:.2}", m.mean),
    };
    if t.seeds_complete < t.seeds_planned {
        text.push_str(&format!(
            " ({}/{} seeds)",
            t.seeds_complete, t.seeds_planned
        ));
    }
    text
}

fn secs(v: Option<f64>) -> String {
    v.map_or("–".into(), |s| format!("{s:.3}"))
}

/// Table I as Markdown (averaged over checkpoints; with several checkpoints, also the best
/// checkpoint), and the latency split.
pub fn table_markdown(t: &AblationTable) -> String {
    let header = |title: &str| {
        let mut h = format!("| {title} | Inference time (s) |");
        for task in &t.tasks {
            h.push_str(&format!(" {task} |"));
        }
        h.push_str("\n| --- | --- |");
        for _ in &t.tasks {
            h.push_str(" --- |");
        }
        h.push('\n');
        h
    };
    let mut out = format!("# {}\n\n", t.name);
    if !t.description.is_empty() {
        out.push_str(&format!("{}\n\n", t.description.trim()));
    }
    out.push_str(&format!(
        "Success rate over {} episode(s) per evaluation (seeds {}…), {} checkpoint(s) per run, \
         {} training seed(s) {:?}. With several seeds: mean ± 95 % Student-t half-width over \
         seeds; with one seed: the rate and the 95 % Wilson interval of its episodes. Inference \
         time: median latency per action chunk at batch 1 on this CPU (encoders + all denoising \
         steps), median over the runs' final checkpoints.\n\n",
        t.episodes,
        t.eval_seed,
        t.checkpoints,
        t.seeds.len(),
        t.seeds
    ));
    let averaged_title = if t.checkpoints > 1 {
        "Method (average over checkpoints)"
    } else {
        "Method"
    };
    out.push_str(&header(averaged_title));
    for r in &t.rows {
        out.push_str(&format!("| {} | {} |", r.label, secs(r.inference_s)));
        for task in &r.tasks {
            out.push_str(&format!(" {} |", cell_text(task, false)));
        }
        out.push('\n');
    }
    if t.checkpoints > 1 {
        out.push('\n');
        out.push_str(&header("Method (best checkpoint)"));
        for r in &t.rows {
            out.push_str(&format!("| {} | {} |", r.label, secs(r.inference_s)));
            for task in &r.tasks {
                out.push_str(&format!(" {} |", cell_text(task, true)));
            }
            out.push('\n');
        }
    }
    out.push_str(
        "\n| Method | generator | steps | encoders (s) | denoising (s) | total (s) |\n\
         | --- | --- | --- | --- | --- | --- |\n",
    );
    for r in &t.rows {
        out.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} |\n",
            r.label,
            r.generator,
            r.steps,
            secs(r.encode_s),
            secs(r.denoise_s),
            secs(r.inference_s)
        ));
    }
    out
}

/// The sampling-step sweep as Markdown (empty without a sweep).
pub fn steps_markdown(t: &AblationTable) -> String {
    if t.steps.is_empty() {
        return String::new();
    }
    let mut out = format!(
        "# {}: success against sampling steps (final checkpoint)\n\n\
         | Method | task | steps | success | 95 % CI | inference time (s) |\n\
         | --- | --- | --- | --- | --- | --- |\n",
        t.name
    );
    for p in &t.steps {
        let ci = match (p.success.ci95_half, p.pooled_ci95) {
            (Some(h), _) => format!("± {h:.2} (seeds)"),
            (None, Some(ci)) => format!("[{:.2}, {:.2}] (Wilson)", ci.low, ci.high),
            _ => "–".into(),
        };
        out.push_str(&format!(
            "| {} | {} | {} | {:.2} | {} | {:.3} |\n",
            p.label, p.task, p.steps, p.success.mean, ci, p.latency_s
        ));
    }
    out
}

/// Writes `table.{md,json,png}` (and `steps.{md,json,png}` with a sweep) into `out`.
pub fn write_tables(out: &Path, t: &AblationTable) -> Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    let md = out.join("table.md");
    write_atomic(&md, table_markdown(t).as_bytes())?;
    files.push(md);
    let json = out.join("table.json");
    write_json(&json, t)?;
    files.push(json);
    let png = out.join("table.png");
    let series: Vec<BarSeries<'_>> = t
        .rows
        .iter()
        .map(|r| BarSeries {
            label: &r.label,
            bars: r
                .tasks
                .iter()
                .map(|task| {
                    let m = task.averaged?;
                    let interval = match (m.ci95_half, task.pooled_ci95) {
                        (Some(h), _) => Some([m.mean - h, m.mean + h]),
                        (None, Some(ci)) => Some([ci.low, ci.high]),
                        _ => None,
                    };
                    Some(Bar {
                        value: m.mean,
                        interval,
                    })
                })
                .collect(),
        })
        .collect();
    grouped_bars_png(&png, &t.name, "success rate", &t.tasks, &series).map_err(|e| {
        EvalError::Input {
            what: "table chart",
            message: e.to_string(),
        }
    })?;
    files.push(png);
    if !t.steps.is_empty() {
        let md = out.join("steps.md");
        write_atomic(&md, steps_markdown(t).as_bytes())?;
        files.push(md);
        let json = out.join("steps.json");
        write_json(&json, &t.steps)?;
        files.push(json);
        let mut keys: Vec<(String, String)> = t
            .steps
            .iter()
            .map(|p| (p.label.clone(), p.task.clone()))
            .collect();
        keys.dedup();
        let labels: Vec<String> = keys
            .iter()
            .map(|(l, task)| {
                if t.tasks.len() > 1 {
                    format!("{l} – {task}")
                } else {
                    l.clone()
                }
            })
            .collect();
        let series: Vec<StepSeries<'_>> = keys
            .iter()
            .zip(&labels)
            .map(|((l, task), label)| StepSeries {
                label,
                points: t
                    .steps
                    .iter()
                    .filter(|p| &p.label == l && &p.task == task)
                    .map(|p| (p.steps as f64, p.success.mean))
                    .collect(),
            })
            .collect();
        let png = out.join("steps.png");
        steps_chart_png(
            &png,
            &format!("{}: success vs sampling steps", t.name),
            &series,
        )?;
        files.push(png);
    }
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::super::{Ablation, CellEval, CellRecord};
    use super::*;

    fn eval(epoch: usize, steps: usize, default_steps: bool, successes: usize) -> CellEval {
        CellEval {
            epoch,
            checkpoint: format!("step-{epoch:010}"),
            steps,
            default_steps,
            successes,
            episodes: 10,
            success_rate: successes as f64 / 10.0,
            success_ci95: wilson_interval(successes, 10, 0.95).unwrap(),
            latency_s: 0.05 * steps as f64,
            encode_s: 0.01,
            denoise_s: 0.04,
            mean_length: 100.0,
            report: PathBuf::new(),
        }
    }

    fn ablation(dir: &Path) -> Ablation {
        std::fs::write(
            dir.join("v.toml"),
            "[training]\nepochs = 4\n[tactile]\nencoder = \"none\"\n[fusion]\nkind = \"none\"\n",
        )
        .unwrap();
        let text = "name = \"t\"\ntasks = [\"plug-insert\"]\nseeds = [0, 1]\n[data]\nepisodes = 2\n\
                    [eval]\nepisodes = 10\ncheckpoints = 2\nsteps = [2]\n\
                    [[variant]]\nlabel = \"V\"\nconfig = \"v.toml\"\n";
        Ablation::from_text(&dir.join("a.toml"), text.to_string()).unwrap()
    }

    fn record(seed: u64, evaluations: Vec<CellEval>) -> CellRecord {
        CellRecord {
            variant: "v".into(),
            label: "V".into(),
            task: "plug-insert".into(),
            seed,
            run_dir: PathBuf::new(),
            epochs: 4,
            evaluations,
            complete: true,
        }
    }

    #[test]
    fn table_averages_checkpoints_per_seed_and_reports_the_best_separately() {
        let dir = crate::testing::TempDir::new("table");
        let ab = ablation(dir.path());
        // Seed 0: 4/10 at epoch 2, 6/10 at epoch 4 (steps 5, the default) and 3/10 with 2 steps.
        // Seed 1: 8/10 and 6/10.
        let cells = [
            record(
                0,
                vec![
                    eval(2, 5, true, 4),
                    eval(4, 5, true, 6),
                    eval(4, 2, false, 3),
                ],
            ),
            record(
                1,
                vec![
                    eval(2, 5, true, 8),
                    eval(4, 5, true, 6),
                    eval(4, 2, false, 5),
                ],
            ),
        ];
        let t = build_table(&ab, &cells);
        let task = &t.rows[0].tasks[0];
        assert_eq!(task.per_seed, vec![(0, 0.5, 0.6), (1, 0.7, 0.8)]);
        let avg = task.averaged.unwrap();
        assert!((avg.mean - 0.6).abs() < 1e-12);
        // s = √0.02 = 0.141421, half = 12.706 · s / √2 = 1.2706.
        assert!((avg.ci95_half.unwrap() - 1.2706).abs() < 1e-4);
        assert!((task.best.unwrap().mean - 0.7).abs() < 1e-12);
        assert_eq!((task.pooled_successes, task.pooled_episodes), (24, 40));
        // Latency: the final checkpoint at default steps, median over seeds.
        assert!((t.rows[0].inference_s.unwrap() - 0.25).abs() < 1e-12);
        // The sweep: steps 5 (default) and 2 at the final epoch.
        let sweep: Vec<(usize, f64)> = t.steps.iter().map(|p| (p.steps, p.success.mean)).collect();
        assert_eq!(sweep.len(), 2);
        assert!((sweep[0].1 - 0.4).abs() < 1e-12 && sweep[0].0 == 2);
        assert!((sweep[1].1 - 0.6).abs() < 1e-12 && sweep[1].0 == 5);
        let md = table_markdown(&t);
        assert!(md.contains("| V | 0.250 | 0.60 ± 1.27 |"), "{md}");
        assert!(md.contains("best checkpoint"), "{md}");
        let files = write_tables(dir.path(), &t).unwrap();
        assert_eq!(files.len(), 6);
        let back: AblationTable =
            serde_json::from_str(&std::fs::read_to_string(dir.path().join("table.json")).unwrap())
                .unwrap();
        assert_eq!(back, t);
    }

    #[test]
    fn incomplete_cells_are_left_out_and_flagged() {
        let dir = crate::testing::TempDir::new("table-missing");
        let ab = ablation(dir.path());
        let mut partial = record(1, vec![eval(2, 5, true, 8)]);
        partial.complete = false;
        let t = build_table(
            &ab,
            &[
                record(0, vec![eval(2, 5, true, 4), eval(4, 5, true, 6)]),
                partial,
            ],
        );
        let task = &t.rows[0].tasks[0];
        assert_eq!((task.seeds_complete, task.seeds_planned), (1, 2));
        let md = table_markdown(&t);
        // One seed: the Wilson interval of its 20 episodes (10/20).
        assert!(md.contains("0.50 [0.30, 0.70] (1/2 seeds)"), "{md}");
    }
}
