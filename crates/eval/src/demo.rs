//! `poco demo`: the whole research loop on embedded defaults, in minutes — scripted-expert
//! demonstrations on `plug-insert`, the in-hand pose estimator, PoCoDP3 and the DP3 baseline
//! (the CPU-tiny configs of `configs/demo/`, compiled in), closed-loop evaluation of both on
//! held-out seeds, and a comparison table (success with its 95 % Wilson interval, latency).
//!
//! ```text
//! OUT/budget.json            the budget this folder was made with
//! OUT/configs/*.toml         the two embedded configs (with the budget's epochs)
//! OUT/demos.mcap             demonstrations (seeds from 0)
//! OUT/pose/                  pose estimator + contact gate (`poco train-pose`)
//! OUT/runs/pocodp3, runs/dp3 training runs; each eval/ holds its evaluation report
//! OUT/demo.md, demo.json     the comparison
//! ```
//!
//! Beside the two policies it trains, the demo evaluates the trained models shipped in the
//! repository's `models/` (`--models DIR`; the plug-insert PoCoDP3, DP3 and PoCoDP3 w/o
//! PoseEst trained for an hour each, docs/reproducing.md) on the same held-out seeds, so the
//! table shows what longer training reaches next to what the demo's minutes do. Their
//! evaluation reports go to `OUT/shipped/NAME/`, never into `models/`.
//!
//! Like `poco ablate`, it continues where it stopped: finished pieces are kept, an interrupted
//! training resumes from its checkpoint. A folder made with another budget is refused.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::collect::{CollectOptions, SensorSizes, collect};
use crate::config::PolicyConfig;
use crate::error::{EvalError, Result};
use crate::evaluate::{DEFAULT_EVAL_SEED, EvalOptions, EvalReport, default_workers, evaluate};
use crate::policy::{CONFIG_FILE, WeightsChoice, write_atomic};
use crate::progress::ProgressMode;
use crate::train::{SUMMARY_FILE, TrainOptions, TrainOutcome, train};
use crate::train_pose::{POSE_REPORT_FILE, train_pose};

/// The embedded PoCoDP3 config (`configs/demo/pocodp3.toml`).
pub const POCODP3_TOML: &str = include_str!("../../../configs/demo/pocodp3.toml");
/// The embedded DP3 config (`configs/demo/dp3.toml`).
pub const DP3_TOML: &str = include_str!("../../../configs/demo/dp3.toml");
/// The task of the demo.
pub const DEMO_TASK: &str = "plug-insert";

/// How much work the demo does.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct DemoBudget {
    /// Successful demonstrations.
    pub demos: usize,
    /// Pose-estimator epochs.
    pub pose_epochs: usize,
    /// Policy epochs (both policies).
    pub policy_epochs: usize,
    /// Evaluation episodes per policy.
    pub eval_episodes: usize,
    /// Override of the task's step limit during evaluation (`None`: the task's 200).
    pub eval_max_steps: Option<usize>,
}

impl DemoBudget {
    /// The default budget: 8 min 18 s measured on two cores (see docs/reproducing.md).
    pub fn full() -> Self {
        Self {
            demos: 40,
            pose_epochs: 10,
            policy_epochs: 16,
            eval_episodes: 10,
            eval_max_steps: None,
        }
    }

    /// `--quick`: every stage runs, on a budget of about a minute; the numbers mean nothing.
    pub fn quick() -> Self {
        Self {
            demos: 2,
            pose_epochs: 1,
            policy_epochs: 1,
            eval_episodes: 1,
            eval_max_steps: Some(24),
        }
    }
}

/// What `poco demo` does.
#[derive(Clone, Debug)]
pub struct DemoOptions {
    /// Output folder.
    pub out: PathBuf,
    /// Budget.
    pub budget: DemoBudget,
    /// Rollout worker threads.
    pub workers: usize,
    /// Progress output.
    pub progress: ProgressMode,
    /// Set by a Ctrl-C handler.
    pub interrupt: Option<Arc<AtomicBool>>,
    /// Folder of shipped trained runs to evaluate beside the demo's own (`None`: none).
    pub shipped: Option<PathBuf>,
}

/// The shipped models' folder, relative to the working directory (the repository root when run
/// with `cargo run`).
pub const SHIPPED_MODELS: &str = "models";

impl DemoOptions {
    /// The demo into `out` with `budget`, default workers and progress.
    pub fn new(out: impl Into<PathBuf>, budget: DemoBudget) -> Self {
        Self {
            out: out.into(),
            budget,
            workers: default_workers(),
            progress: ProgressMode::Auto,
            interrupt: None,
            shipped: None,
        }
    }
}

/// The trained runs under `dir` (each a directory with a `run.json`), sorted by name.
pub fn shipped_runs(dir: &Path) -> Vec<PathBuf> {
    let mut runs: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|entries| {
            entries
                .flatten()
                .map(|e| e.path())
                .filter(|p| p.join(crate::policy::RUN_FILE).is_file())
                .collect()
        })
        .unwrap_or_default();
    runs.sort();
    runs
}

/// One policy's line of the comparison.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DemoRow {
    /// Policy name.
    pub policy: String,
    /// Its run directory.
    pub run_dir: PathBuf,
    /// Generator and steps.
    pub sampler: String,
    /// Successes.
    pub successes: usize,
    /// Episodes.
    pub episodes: usize,
    /// Success rate.
    pub success_rate: f64,
    /// 95 % Wilson interval `[low, high]`.
    pub success_ci95: [f64; 2],
    /// Mean episode length, steps.
    pub mean_length: f64,
    /// Median latency per chunk: encoders, ms.
    pub encode_ms: f64,
    /// Median latency per chunk: denoising, ms.
    pub denoise_ms: f64,
    /// Median latency per chunk, ms.
    pub total_ms: f64,
    /// p95 latency per chunk, ms.
    pub total_p95_ms: f64,
    /// Final training loss.
    pub final_train_loss: Option<f32>,
    /// Training windows per second.
    pub train_samples_per_s: f64,
    /// The evaluation report.
    pub report: PathBuf,
    /// Whether the policy is a shipped model (`models/`) rather than one the demo trained.
    #[serde(default)]
    pub shipped: bool,
}

/// Wall time of each stage, seconds (stages skipped on a rerun count 0).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DemoTimes {
    /// Collecting demonstrations.
    pub collect_s: f64,
    /// Training the pose estimator.
    pub pose_s: f64,
    /// Training PoCoDP3.
    pub train_pocodp3_s: f64,
    /// Training DP3.
    pub train_dp3_s: f64,
    /// Evaluating both.
    pub eval_s: f64,
    /// Everything.
    pub total_s: f64,
}

/// The result of `poco demo` (`demo.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DemoReport {
    /// poco version.
    pub poco_version: String,
    /// Output folder.
    pub out: PathBuf,
    /// Task.
    pub task: String,
    /// Budget.
    pub budget: DemoBudget,
    /// Demonstrations file.
    pub demos: PathBuf,
    /// Demonstration attempts that failed (dropped).
    pub demo_failures: usize,
    /// Pose-estimator directory.
    pub pose_dir: PathBuf,
    /// Pose-estimator mean error, mm and degrees.
    pub pose_error_mm_deg: [f64; 2],
    /// Evaluation seeds `[first, last]`.
    pub eval_seeds: [u64; 2],
    /// PoCoDP3 and DP3.
    pub rows: Vec<DemoRow>,
    /// Stage times.
    pub times: DemoTimes,
    /// Every file worth opening.
    pub files: Vec<PathBuf>,
    /// Whether the run stopped early (interrupt); rerun the same command to continue.
    pub interrupted: bool,
}

/// The embedded configs with the budget's epochs.
pub fn demo_configs(budget: &DemoBudget) -> Result<[PolicyConfig; 2]> {
    let parse = |text: &str, name: &str| -> Result<PolicyConfig> {
        let mut c = PolicyConfig::from_toml_str(text)
            .map_err(|e| e.in_file(Path::new(&format!("configs/demo/{name}.toml"))))?;
        c.training.epochs = budget.policy_epochs;
        c.training.checkpoint_every = c.training.checkpoint_every.min(budget.policy_epochs);
        c.pose_training.epochs = budget.pose_epochs;
        c.pose_training.checkpoint_every = c.pose_training.checkpoint_every.min(budget.pose_epochs);
        c.validate()?;
        Ok(c)
    };
    Ok([parse(POCODP3_TOML, "pocodp3")?, parse(DP3_TOML, "dp3")?])
}

fn say(options: &DemoOptions, line: &str) {
    if options.progress == ProgressMode::Auto {
        eprintln!("{line}");
    }
}

fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Option<T> {
    serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let json = serde_json::to_string_pretty(value)
        .map_err(|e| EvalError::checkpoint(path, e.to_string()))?;
    write_atomic(path, json.as_bytes())
}

/// What the comparison keeps of a training run.
#[derive(Clone, Debug)]
struct Trained {
    final_train_loss: Option<f32>,
    samples_per_second: f64,
}

/// The run's `summary.json` when it says training finished.
fn finished_run(run: &Path) -> Option<Trained> {
    let v: serde_json::Value = read_json(&run.join(SUMMARY_FILE))?;
    if v.get("outcome")?.as_str()? != "finished" {
        return None;
    }
    Some(Trained {
        final_train_loss: v.get("final_train_loss")?.as_f64().map(|l| l as f32),
        samples_per_second: v.get("samples_per_second")?.as_f64()?,
    })
}

/// Trains (or finishes training) one policy; `None` when interrupted.
fn train_policy(
    options: &DemoOptions,
    config: &PolicyConfig,
    demos: &Path,
    pose: Option<&Path>,
    run: &Path,
) -> Result<Option<(Trained, f64)>> {
    if let Some(done) = finished_run(run) {
        return Ok(Some((done, 0.0)));
    }
    let resume = run.join(CONFIG_FILE).is_file() && crate::train::has_checkpoint(run);
    if run.exists() && !resume {
        // A run that never reached its first checkpoint: start it again.
        std::fs::remove_dir_all(run).map_err(|e| EvalError::io(run, "remove", e))?;
    }
    say(
        options,
        &format!(
            "training {} ({} epochs{}) → {}",
            config.name,
            config.training.epochs,
            if resume { ", resuming" } else { "" },
            run.display()
        ),
    );
    let started = Instant::now();
    let summary = train(&TrainOptions {
        config: Some(config.clone()),
        data: demos.to_path_buf(),
        pose: pose.map(Path::to_path_buf),
        out: run.to_path_buf(),
        resume,
        epochs: None,
        stop_after: None,
        progress: options.progress,
        interrupt: options.interrupt.clone(),
        shards: None,
        inject_nonfinite_loss: Vec::new(),
    })?;
    if summary.outcome == TrainOutcome::Interrupted {
        return Ok(None);
    }
    Ok(Some((
        Trained {
            final_train_loss: summary.final_train_loss,
            samples_per_second: summary.samples_per_second,
        },
        started.elapsed().as_secs_f64(),
    )))
}

/// Evaluates `run` on the demo's held-out seeds (EMA weights, the budget's episodes and step
/// limit); `write` puts the reports into the run's own `eval/`.
fn evaluate_on_demo_seeds(options: &DemoOptions, run: &Path, write: bool) -> Result<EvalReport> {
    evaluate(&EvalOptions {
        run_dir: run.to_path_buf(),
        episodes: options.budget.eval_episodes,
        seed: DEFAULT_EVAL_SEED,
        steps: None,
        task: Some(DEMO_TASK.into()),
        workers: options.workers,
        weights: WeightsChoice::Ema,
        checkpoint: None,
        max_steps: options.budget.eval_max_steps,
        action_steps: None,
        temporal_ensemble: None,
        spacing: None,
        bf16_unet: false,
        write,
        progress: options.progress,
    })
}

fn row(report: &EvalReport, trained: &Trained) -> DemoRow {
    let l = &report.latency;
    DemoRow {
        policy: report.name.clone(),
        run_dir: report.run_dir.clone(),
        sampler: format!("{} × {}", report.generator, report.sampling_steps),
        successes: report.successes,
        episodes: report.episodes,
        success_rate: report.success_rate,
        success_ci95: [report.success_ci95.low, report.success_ci95.high],
        mean_length: report.episode_length.mean,
        encode_ms: l.encode.median_ms,
        denoise_ms: l.denoise.median_ms,
        total_ms: l.total.median_ms,
        total_p95_ms: l.total.p95_ms,
        final_train_loss: trained.final_train_loss,
        train_samples_per_s: trained.samples_per_second,
        report: report.files.first().cloned().unwrap_or_default(),
        shipped: false,
    }
}

/// The comparison as Markdown.
pub fn markdown(r: &DemoReport) -> String {
    let mut out = format!(
        "# poco demo: PoCoDP3 vs DP3 on `{}`\n\n\
         {} demonstrations, pose estimator {} epochs ({:.1} mm / {:.1}° mean error), policies \
         {} epochs, {} evaluation episodes each (seeds {}–{}, held out from the demonstrations). \
         Total {:.0} s.\n\n\
         | policy | sampler | success | 95 % CI (Wilson) | mean length | encoders (ms) | \
         denoising (ms) | latency median / p95 (ms) |\n\
         | --- | --- | --- | --- | --- | --- | --- | --- |\n",
        r.task,
        r.budget.demos,
        r.budget.pose_epochs,
        r.pose_error_mm_deg[0],
        r.pose_error_mm_deg[1],
        r.budget.policy_epochs,
        r.budget.eval_episodes,
        r.eval_seeds[0],
        r.eval_seeds[1],
        r.times.total_s
    );
    for row in &r.rows {
        out.push_str(&format!(
            "| {} | {} | {}/{} = {:.2} | [{:.2}, {:.2}] | {:.0} | {:.1} | {:.1} | {:.1} / {:.1} |\n",
            if row.shipped {
                format!("{} (shipped)", row.policy)
            } else {
                row.policy.clone()
            },
            row.sampler,
            row.successes,
            row.episodes,
            row.success_rate,
            row.success_ci95[0],
            row.success_ci95[1],
            row.mean_length,
            row.encode_ms,
            row.denoise_ms,
            row.total_ms,
            row.total_p95_ms
        ));
    }
    let t = &r.times;
    out.push_str(&format!(
        "\nStage times (s): collect {:.0}, pose estimator {:.0}, train PoCoDP3 {:.0}, train DP3 \
         {:.0}, evaluate {:.0}.\n\nFiles:\n\n",
        t.collect_s, t.pose_s, t.train_pocodp3_s, t.train_dp3_s, t.eval_s
    ));
    for f in &r.files {
        out.push_str(&format!("- {}\n", f.display()));
    }
    out
}

/// Runs the demo (see the module docs).
pub fn demo(options: &DemoOptions) -> Result<DemoReport> {
    let started = Instant::now();
    let out = &options.out;
    let budget = &options.budget;
    let [pocodp3, dp3] = demo_configs(budget)?;
    std::fs::create_dir_all(out.join("configs")).map_err(|e| EvalError::io(out, "create", e))?;
    let budget_file = out.join("budget.json");
    match read_json::<DemoBudget>(&budget_file) {
        Some(previous) if &previous != budget => {
            return Err(EvalError::checkpoint(
                out,
                format!(
                    "was made with another budget ({previous:?}); use another --out or remove it"
                ),
            ));
        }
        _ => write_json(&budget_file, budget)?,
    }
    for c in [&pocodp3, &dp3] {
        let path = out.join("configs").join(format!("{}.toml", c.name));
        write_atomic(&path, c.to_toml_string()?.as_bytes())?;
    }
    let mut times = DemoTimes::default();
    let interrupted = |options: &DemoOptions| {
        options
            .interrupt
            .as_ref()
            .is_some_and(|f| f.load(std::sync::atomic::Ordering::SeqCst))
    };

    // 1. Demonstrations (sensor sizes of the configs: 128 points, 32 px tactile, no cameras).
    let demos = out.join("demos.mcap");
    let collect_file = out.join("collect.json");
    let mut demo_failures = read_json::<serde_json::Value>(&collect_file)
        .and_then(|v| v.get("failed").and_then(|f| f.as_u64()))
        .unwrap_or(0) as usize;
    if !demos.is_file() {
        say(
            options,
            &format!(
                "collecting {} demonstrations on {DEMO_TASK} → {}",
                budget.demos,
                demos.display()
            ),
        );
        let t = Instant::now();
        let report = collect(
            &CollectOptions {
                task: DEMO_TASK.into(),
                episodes: budget.demos,
                seed: 0,
                expert: "scripted".into(),
                sizes: SensorSizes::for_config(&pocodp3),
                max_attempts: 3 * budget.demos,
                out: demos.clone(),
                action_noise: None,
            },
            options.progress,
        )?;
        demo_failures = report.failed;
        write_json(&collect_file, &report)?;
        times.collect_s = t.elapsed().as_secs_f64();
    }

    // 2. Pose estimator, from the demonstrations' in-contact steps.
    let pose_dir = out.join("pose");
    let pose_report_file = pose_dir.join(POSE_REPORT_FILE);
    let pose_error = match read_json::<serde_json::Value>(&pose_report_file) {
        Some(r) => {
            let get = |k: &str| r["errors"][k].as_f64().unwrap_or(f64::NAN);
            [get("translation_mm_mean"), get("rotation_deg_mean")]
        }
        None => {
            say(
                options,
                &format!("training the pose estimator → {}", pose_dir.display()),
            );
            let t = Instant::now();
            let r = train_pose(&pocodp3, &demos, &pose_dir, options.progress)?;
            times.pose_s = t.elapsed().as_secs_f64();
            [r.errors.translation_mm_mean, r.errors.rotation_deg_mean]
        }
    };

    // 3. Both policies.
    let mut summaries = Vec::new();
    let mut was_interrupted = false;
    for (config, pose, name) in [
        (&pocodp3, Some(pose_dir.as_path()), "pocodp3"),
        (&dp3, None, "dp3"),
    ] {
        let run = out.join("runs").join(name);
        match train_policy(options, config, &demos, pose, &run)? {
            Some((trained, seconds)) => {
                if name == "pocodp3" {
                    times.train_pocodp3_s = seconds;
                } else {
                    times.train_dp3_s = seconds;
                }
                summaries.push((run, config.name.clone(), trained));
            }
            None => {
                was_interrupted = true;
                break;
            }
        }
    }

    // 4. Evaluation on held-out seeds.
    let mut rows = Vec::new();
    let mut files = vec![demos.clone(), pose_dir.clone()];
    let eval_started = Instant::now();
    if !was_interrupted {
        for (run, name, trained) in &summaries {
            if interrupted(options) {
                was_interrupted = true;
                break;
            }
            say(
                options,
                &format!(
                    "evaluating {} on {} held-out seeds from {DEFAULT_EVAL_SEED}",
                    name, budget.eval_episodes
                ),
            );
            let report = evaluate_on_demo_seeds(options, run, true)?;
            files.push(run.clone());
            files.extend(report.files.iter().cloned());
            rows.push(row(&report, trained));
        }
    }
    // 5. The shipped models, on the same seeds (their reports under OUT/shipped/).
    if !was_interrupted && let Some(dir) = &options.shipped {
        for model in shipped_runs(dir) {
            if interrupted(options) {
                was_interrupted = true;
                break;
            }
            let name = model
                .file_name()
                .map(|n| n.to_string_lossy().to_string())
                .unwrap_or_default();
            say(
                options,
                &format!(
                    "evaluating the shipped model {} on {} held-out seeds from {DEFAULT_EVAL_SEED}",
                    model.display(),
                    budget.eval_episodes
                ),
            );
            let report = evaluate_on_demo_seeds(options, &model, false)?;
            let target = out.join("shipped").join(&name);
            std::fs::create_dir_all(&target).map_err(|e| EvalError::io(&target, "create", e))?;
            let json = target.join("eval.json");
            write_json(&json, &report)?;
            let trained = finished_run(&model).unwrap_or(Trained {
                final_train_loss: None,
                samples_per_second: 0.0,
            });
            let mut r = row(&report, &trained);
            r.report = json.clone();
            r.shipped = true;
            files.push(json);
            rows.push(r);
        }
    }
    times.eval_s = eval_started.elapsed().as_secs_f64();
    times.total_s = started.elapsed().as_secs_f64();
    let mut report = DemoReport {
        poco_version: env!("CARGO_PKG_VERSION").to_string(),
        out: out.clone(),
        task: DEMO_TASK.into(),
        budget: budget.clone(),
        demos,
        demo_failures,
        pose_dir,
        pose_error_mm_deg: pose_error,
        eval_seeds: [
            DEFAULT_EVAL_SEED,
            DEFAULT_EVAL_SEED + budget.eval_episodes.saturating_sub(1) as u64,
        ],
        rows,
        times,
        files,
        interrupted: was_interrupted,
    };
    let md = out.join("demo.md");
    let json = out.join("demo.json");
    report.files.push(md.clone());
    report.files.push(json.clone());
    write_atomic(&md, markdown(&report).as_bytes())?;
    write_json(&json, &report)?;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_configs_parse_and_share_the_sensor_sizes() {
        let [p, d] = demo_configs(&DemoBudget::full()).unwrap();
        assert_eq!(p.training.epochs, DemoBudget::full().policy_epochs);
        assert_eq!(p.sampling_steps(), 5);
        assert_eq!(d.sampling_steps(), 15);
        let (sp, sd) = (SensorSizes::for_config(&p), SensorSizes::for_config(&d));
        assert_eq!(sp.points, sd.points);
        assert_eq!(sp.camera_size, None);
        let [q, _] = demo_configs(&DemoBudget::quick()).unwrap();
        assert_eq!(q.training.checkpoint_every, 1);
    }
}
