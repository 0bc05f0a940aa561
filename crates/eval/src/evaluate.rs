//! `poco eval`: closed-loop evaluation of a trained run in poco-sim — success rate with a 95 %
//! Wilson interval, episode lengths, and the inference latency per action chunk split into the
//! encoders and the denoising loop (median and p95).
//!
//! ## Seeds
//!
//! Episode `k` of an evaluation starting at `--seed S` resets the simulator with seed `S + k`.
//! Training data uses low seeds (`poco collect` starts at 0, attempt `k` uses seed `k`; pose data
//! starts at 1 000 000), so evaluations start at [`DEFAULT_EVAL_SEED`] = 100 000: held-out
//! initialisations for any demonstration set of fewer than 100 000 attempts. `poco demo` and
//! `poco ablate` follow the same convention.
//!
//! ## Files
//!
//! The report goes into `RUN/eval/` as `<label>.json` and `<label>.md`, where the label names
//! the checkpoint, the sampling steps, the first seed and the episode count
//! (`step-0000001200_steps-5_seed-100000_n-50`), so evaluations of other checkpoints or step
//! counts sit side by side; an evaluation on another task than the run's (`--task`) adds
//! `_task-NAME` after the checkpoint.

use std::path::{Path, PathBuf};
use std::time::Instant;

use poco_diffusion::{GeneratorConfig, TimestepSpacing};
use serde::{Deserialize, Serialize};

use crate::error::{EvalError, Result};
use crate::policy::{Policy, WeightsChoice, latest_checkpoint, write_atomic};
use crate::progress::{Progress, ProgressMode};
use crate::rollout::{Agent, EpisodeOutcome, PolicyAgent, run_rollouts};
use crate::stats::{Interval, LatencyStats, quantile, wilson_interval};

/// The first evaluation seed unless told otherwise (see the module docs).
pub const DEFAULT_EVAL_SEED: u64 = 100_000;
/// The folder of evaluation reports inside a run.
pub const EVAL_DIR: &str = "eval";

/// What to evaluate.
#[derive(Clone, Debug)]
pub struct EvalOptions {
    /// The run directory (`poco train --out DIR`).
    pub run_dir: PathBuf,
    /// Episodes (environment initialisations).
    pub episodes: usize,
    /// Seed of the first episode; episode `k` uses `seed + k`.
    pub seed: u64,
    /// Sampling steps (default: the config's).
    pub steps: Option<usize>,
    /// Task (default: the config's).
    pub task: Option<String>,
    /// Worker threads (episodes in parallel; results are identical to one worker).
    pub workers: usize,
    /// EMA (default) or live weights.
    pub weights: WeightsChoice,
    /// The checkpoint to evaluate (`step-…`; default `None`: the newest).
    pub checkpoint: Option<String>,
    /// Override of the task's step limit (tests, quick looks).
    pub max_steps: Option<usize>,
    /// Actions executed per chunk (default: the config's `horizon.action_steps`; any Ta with
    /// `1 ≤ Ta ≤ H − To + 1` runs a trained policy, the receding horizon being an execution
    /// choice).
    pub action_steps: Option<usize>,
    /// Temporal ensembling with this weight decay `m` (a chunk every step, the executed action
    /// the weighted mean of every chunk's prediction for it; [`crate::rollout::TemporalEnsemble`]);
    /// `None` executes Ta actions per chunk.
    pub temporal_ensemble: Option<f32>,
    /// The DDIM / DDPM timestep grid (`leading` or `trailing`; default: the config's); refused
    /// for generators without a grid ([`Policy::set_timestep_spacing`]).
    pub spacing: Option<TimestepSpacing>,
    /// Run the inference U-Net on bfloat16 weights ([`Policy::set_bf16_unet`]; default f32).
    pub bf16_unet: bool,
    /// Write the JSON and Markdown reports into `RUN/eval/`.
    pub write: bool,
    /// Progress output.
    pub progress: ProgressMode,
}

impl EvalOptions {
    /// `episodes` episodes of `run_dir` from [`DEFAULT_EVAL_SEED`], config defaults, two
    /// workers, EMA weights, reports written, progress shown.
    pub fn new(run_dir: impl Into<PathBuf>, episodes: usize) -> Self {
        Self {
            run_dir: run_dir.into(),
            episodes,
            seed: DEFAULT_EVAL_SEED,
            steps: None,
            task: None,
            workers: default_workers(),
            weights: WeightsChoice::Ema,
            checkpoint: None,
            max_steps: None,
            action_steps: None,
            temporal_ensemble: None,
            spacing: None,
            bf16_unet: false,
            write: true,
            progress: ProgressMode::Auto,
        }
    }
}

/// Worker threads by default: the machine's parallelism, at most 2 (the inference kernels use
/// the rest).
pub fn default_workers() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get().min(2))
        .unwrap_or(1)
}

/// Episode lengths in control steps.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LengthStats {
    /// Mean over all episodes.
    pub mean: f64,
    /// Median over all episodes.
    pub median: f64,
    /// Mean over the successful episodes (`None` without success).
    pub mean_success: Option<f64>,
    /// Longest episode.
    pub max: usize,
}

impl LengthStats {
    /// The lengths of `outcomes`; `None` when empty.
    pub fn of(outcomes: &[EpisodeOutcome]) -> Option<Self> {
        let all: Vec<f64> = outcomes.iter().map(|o| o.steps as f64).collect();
        let ok: Vec<f64> = outcomes
            .iter()
            .filter(|o| o.success)
            .map(|o| o.steps as f64)
            .collect();
        Some(Self {
            mean: all.iter().sum::<f64>() / all.len().max(1) as f64,
            median: quantile(&all, 0.5)?,
            mean_success: (!ok.is_empty()).then(|| ok.iter().sum::<f64>() / ok.len() as f64),
            max: outcomes.iter().map(|o| o.steps).max()?,
        })
    }
}

/// Inference latency per action chunk.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LatencyReport {
    /// Action chunks sampled.
    pub chunks: usize,
    /// Observation extraction, frozen pose estimator, encoders and fusion.
    pub encode: LatencyStats,
    /// The sampler's denoiser calls.
    pub denoise: LatencyStats,
    /// Both (per chunk).
    pub total: LatencyStats,
}

impl LatencyReport {
    /// The latencies of every plan of `outcomes`; `None` when no plan was timed (expert).
    pub fn of(outcomes: &[EpisodeOutcome]) -> Option<Self> {
        let encode: Vec<f64> = outcomes
            .iter()
            .flat_map(|o| o.encode_s.iter().copied())
            .collect();
        let denoise: Vec<f64> = outcomes
            .iter()
            .flat_map(|o| o.denoise_s.iter().copied())
            .collect();
        let total: Vec<f64> = encode.iter().zip(&denoise).map(|(a, b)| a + b).collect();
        Some(Self {
            chunks: total.len(),
            encode: LatencyStats::from_seconds(&encode)?,
            denoise: LatencyStats::from_seconds(&denoise)?,
            total: LatencyStats::from_seconds(&total)?,
        })
    }
}

/// One row of the per-episode table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRow {
    /// Environment seed.
    pub seed: u64,
    /// Success.
    pub success: bool,
    /// Control steps.
    pub steps: usize,
    /// Action chunks.
    pub chunks: usize,
    /// Mean `α_pose` (contact attention), if any.
    pub mean_attention_pose: Option<f64>,
    /// Why a fault ended the episode as a failure ([`crate::rollout::EpisodeOutcome::fault`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fault: Option<String>,
}

/// The result of `poco eval` (also written as JSON).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    /// poco version.
    pub poco_version: String,
    /// Config name.
    pub name: String,
    /// Run directory.
    pub run_dir: PathBuf,
    /// Checkpoint evaluated (directory name inside `checkpoints/`).
    pub checkpoint: String,
    /// Its optimiser step, when the name carries it.
    pub checkpoint_step: Option<u64>,
    /// `"ema"` or `"live"`.
    pub weights: String,
    /// Task.
    pub task: String,
    /// Whether the task differs from the run's config (`--task`); such reports carry
    /// `_task-NAME` in their file names, so they do not replace the config task's report.
    #[serde(default)]
    pub task_overridden: bool,
    /// Sampling steps used.
    pub sampling_steps: usize,
    /// Actions executed per chunk (Ta).
    #[serde(default)]
    pub action_steps: usize,
    /// Whether Ta was set for this evaluation (`--action-steps`) rather than read from the
    /// config; such reports carry `_ta-N` in their file names.
    #[serde(default)]
    pub action_steps_overridden: bool,
    /// Temporal-ensemble weight decay `m` when the evaluation ensembled chunks
    /// (`--temporal-ensemble`; one chunk per control step, file names carry `_te-M`).
    #[serde(default)]
    pub temporal_ensemble: Option<f32>,
    /// The timestep grid DDIM / DDPM sampled on (`None` for generators without one); reports
    /// of the `trailing` grid carry `_trailing` in their file names.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub timestep_spacing: Option<TimestepSpacing>,
    /// Whether the U-Net ran on bfloat16 weights (`--unet-weights bf16`); such reports carry
    /// `_bf16` in their file names.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub bf16_unet: bool,
    /// Generator kind (`reference_guided`, `ddim`, …).
    pub generator: String,
    /// Seeds `[first, last]`.
    pub seeds: [u64; 2],
    /// Episodes.
    pub episodes: usize,
    /// Successful episodes.
    pub successes: usize,
    /// `successes / episodes`.
    pub success_rate: f64,
    /// 95 % Wilson score interval of the success rate.
    pub success_ci95: Interval,
    /// Episode lengths.
    pub episode_length: LengthStats,
    /// Inference latency per chunk.
    pub latency: LatencyReport,
    /// Mean `α_pose` over every chunk of every episode (contact attention).
    pub mean_attention_pose: Option<f64>,
    /// Episodes a fault ended as failures (invalid policy actions, untrackable targets,
    /// physics blow-ups; each episode's reason is in `per_episode`).
    #[serde(default)]
    pub faults: usize,
    /// Worker threads.
    pub workers: usize,
    /// Wall time, seconds.
    pub wall_s: f64,
    /// Every episode.
    pub per_episode: Vec<EpisodeRow>,
    /// The JSON and Markdown files written (empty when not written).
    pub files: Vec<PathBuf>,
}

fn generator_kind(policy: &Policy) -> String {
    policy.config().generator.kind().to_string()
}

/// The optimiser step in a checkpoint directory name (`step-0000001200` → 1200).
pub fn checkpoint_step(name: &str) -> Option<u64> {
    name.strip_prefix("step-")?.parse().ok()
}

/// Evaluates the newest checkpoint of a run (see the module docs).
pub fn evaluate(options: &EvalOptions) -> Result<EvalReport> {
    let started = Instant::now();
    if options.episodes == 0 {
        return Err(EvalError::Input {
            what: "--episodes",
            message: "must be at least 1".into(),
        });
    }
    if options.steps == Some(0) {
        return Err(EvalError::Input {
            what: "--steps",
            message: "must be at least 1".into(),
        });
    }
    if options.max_steps == Some(0) {
        return Err(EvalError::Input {
            what: "--max-steps",
            message: "must be at least 1".into(),
        });
    }
    let run_dir = &options.run_dir;
    let chosen = options.checkpoint.clone();
    let mut policy = Policy::load_checkpoint(run_dir, chosen.as_deref(), options.weights)?;
    let execution = |policy: &mut Policy| -> Result<()> {
        if let Some(ta) = options.action_steps {
            // An explicit Ta means the receding horizon, whatever the config ensembles.
            policy.set_action_steps(ta)?;
            policy.set_temporal_ensemble(None)?;
        }
        if let Some(m) = options.temporal_ensemble {
            policy.set_temporal_ensemble(Some(m))?;
        }
        if let Some(spacing) = options.spacing {
            policy.set_timestep_spacing(spacing)?;
        }
        policy.set_bf16_unet(options.bf16_unet);
        Ok(())
    };
    execution(&mut policy)?;
    let ensemble = policy.config().horizon.temporal_ensemble;
    let checkpoint = match &chosen {
        Some(name) => crate::policy::named_checkpoint(run_dir, name)?,
        None => latest_checkpoint(run_dir)?,
    }
    .file_name()
    .map(|n| n.to_string_lossy().to_string())
    .unwrap_or_default();
    let config = policy.config().clone();
    let task = options.task.clone().unwrap_or_else(|| config.task.clone());
    let mut env_config = policy.env_config();
    env_config.max_steps = options.max_steps;
    let sampling_steps = options.steps.unwrap_or_else(|| config.sampling_steps());
    let generator = generator_kind(&policy);
    let timestep_spacing = match &config.generator {
        GeneratorConfig::Ddim(c) => Some(c.spacing),
        GeneratorConfig::Ddpm(c) => Some(c.spacing),
        _ => None,
    };
    drop(policy);
    let seeds: Vec<u64> = (0..options.episodes as u64)
        .map(|k| options.seed.checked_add(k))
        .collect::<Option<_>>()
        .ok_or_else(|| EvalError::Input {
            what: "--seed",
            message: "seed + episodes overflows u64".into(),
        })?;
    let weights = options.weights;
    let steps = options.steps;
    let factory = move || -> Result<Box<dyn Agent>> {
        let mut policy = Policy::load_checkpoint(run_dir, chosen.as_deref(), weights)?;
        execution(&mut policy)?;
        Ok(Box::new(PolicyAgent::new(policy, steps)))
    };
    let mut progress = Progress::new(
        options.progress,
        &format!("eval {}", config.name),
        options.episodes as u64,
    );
    let mut successes = 0usize;
    let outcomes = run_rollouts(
        &task,
        &env_config,
        &seeds,
        options.workers,
        &factory,
        &mut |done, outcome| {
            successes += usize::from(outcome.success);
            progress.set(
                done as u64,
                &format!(
                    "{successes}/{done} succeeded (seed {} {} in {} steps)",
                    outcome.seed,
                    if outcome.success { "ok" } else { "failed" },
                    outcome.steps
                ),
            );
        },
    )?;
    let report = build_report(
        ReportContext {
            name: config.name.clone(),
            run_dir: run_dir.clone(),
            checkpoint,
            weights: options.weights,
            task_overridden: task != config.task,
            task,
            sampling_steps,
            action_steps: config.horizon.action_steps,
            action_steps_overridden: options.action_steps.is_some(),
            temporal_ensemble: ensemble,
            timestep_spacing,
            bf16_unet: options.bf16_unet,
            generator,
            workers: options.workers,
            wall_s: started.elapsed().as_secs_f64(),
        },
        &outcomes,
    )?;
    progress.finish(&format!(
        "{}/{} succeeded ({:.0} %, 95 % CI {:.0}–{:.0} %)",
        report.successes,
        report.episodes,
        100.0 * report.success_rate,
        100.0 * report.success_ci95.low,
        100.0 * report.success_ci95.high
    ));
    if options.write {
        write_report(report)
    } else {
        Ok(report)
    }
}

/// What a report needs besides the outcomes.
struct ReportContext {
    name: String,
    run_dir: PathBuf,
    checkpoint: String,
    weights: WeightsChoice,
    task: String,
    task_overridden: bool,
    sampling_steps: usize,
    action_steps: usize,
    action_steps_overridden: bool,
    temporal_ensemble: Option<f32>,
    timestep_spacing: Option<TimestepSpacing>,
    bf16_unet: bool,
    generator: String,
    workers: usize,
    wall_s: f64,
}

fn build_report(ctx: ReportContext, outcomes: &[EpisodeOutcome]) -> Result<EvalReport> {
    let none = |what: &str| EvalError::Input {
        what: "evaluation",
        message: format!("no {what} to summarise"),
    };
    let episodes = outcomes.len();
    let successes = outcomes.iter().filter(|o| o.success).count();
    let attention: Vec<f64> = outcomes
        .iter()
        .filter_map(|o| o.mean_attention_pose)
        .collect();
    let chunks: usize = outcomes.iter().map(|o| o.encode_s.len()).sum();
    let weighted: f64 = outcomes
        .iter()
        .filter_map(|o| o.mean_attention_pose.map(|a| a * o.encode_s.len() as f64))
        .sum();
    Ok(EvalReport {
        poco_version: env!("CARGO_PKG_VERSION").to_string(),
        name: ctx.name,
        run_dir: ctx.run_dir,
        checkpoint_step: checkpoint_step(&ctx.checkpoint),
        checkpoint: ctx.checkpoint,
        weights: match ctx.weights {
            WeightsChoice::Ema => "ema".into(),
            WeightsChoice::Live => "live".into(),
        },
        task: ctx.task,
        task_overridden: ctx.task_overridden,
        sampling_steps: ctx.sampling_steps,
        action_steps: ctx.action_steps,
        action_steps_overridden: ctx.action_steps_overridden,
        temporal_ensemble: ctx.temporal_ensemble,
        timestep_spacing: ctx.timestep_spacing,
        bf16_unet: ctx.bf16_unet,
        generator: ctx.generator,
        seeds: [
            outcomes.first().map_or(0, |o| o.seed),
            outcomes.last().map_or(0, |o| o.seed),
        ],
        episodes,
        successes,
        success_rate: successes as f64 / episodes.max(1) as f64,
        success_ci95: wilson_interval(successes, episodes, 0.95).ok_or_else(|| none("episode"))?,
        episode_length: LengthStats::of(outcomes).ok_or_else(|| none("episode"))?,
        latency: LatencyReport::of(outcomes).ok_or_else(|| none("timed chunk"))?,
        mean_attention_pose: (!attention.is_empty() && chunks > 0)
            .then(|| weighted / chunks as f64),
        faults: outcomes.iter().filter(|o| o.fault.is_some()).count(),
        workers: ctx.workers,
        wall_s: ctx.wall_s,
        per_episode: outcomes
            .iter()
            .map(|o| EpisodeRow {
                seed: o.seed,
                success: o.success,
                steps: o.steps,
                chunks: o.plans,
                mean_attention_pose: o.mean_attention_pose,
                fault: o.fault.clone(),
            })
            .collect(),
        files: Vec::new(),
    })
}

/// The file label of a report (see the module docs).
pub fn report_label(report: &EvalReport) -> String {
    format!(
        "{}{}_steps-{}{}{}{}_seed-{}_n-{}{}{}",
        report.checkpoint,
        if report.task_overridden {
            format!("_task-{}", report.task)
        } else {
            String::new()
        },
        report.sampling_steps,
        if report.timestep_spacing == Some(TimestepSpacing::Trailing) {
            "_trailing"
        } else {
            ""
        },
        if report.action_steps_overridden {
            format!("_ta-{}", report.action_steps)
        } else {
            String::new()
        },
        match report.temporal_ensemble {
            Some(m) => format!("_te-{m}"),
            None => String::new(),
        },
        report.seeds[0],
        report.episodes,
        if report.weights == "ema" { "" } else { "_live" },
        if report.bf16_unet { "_bf16" } else { "" }
    )
}

/// Writes `report` as JSON and Markdown into `RUN/eval/` and returns it with `files` set.
pub fn write_report(mut report: EvalReport) -> Result<EvalReport> {
    let dir = report.run_dir.join(EVAL_DIR);
    std::fs::create_dir_all(&dir).map_err(|e| EvalError::io(&dir, "create", e))?;
    let label = report_label(&report);
    let json_path = dir.join(format!("{label}.json"));
    let md_path = dir.join(format!("{label}.md"));
    report.files = vec![json_path.clone(), md_path.clone()];
    let json = serde_json::to_string_pretty(&report)
        .map_err(|e| EvalError::checkpoint(&json_path, e.to_string()))?;
    write_atomic(&json_path, json.as_bytes())?;
    write_atomic(&md_path, markdown(&report).as_bytes())?;
    Ok(report)
}

/// Reads a report written by [`write_report`].
pub fn read_report(path: &Path) -> Result<EvalReport> {
    let text = std::fs::read_to_string(path).map_err(|e| EvalError::io(path, "read", e))?;
    serde_json::from_str(&text)
        .map_err(|e| EvalError::checkpoint(path, format!("not an evaluation report: {e}")))
}

fn ms(v: f64) -> String {
    if v >= 100.0 {
        format!("{v:.0}")
    } else {
        format!("{v:.1}")
    }
}

/// The report as Markdown: a summary table, the latency split and every episode.
pub fn markdown(r: &EvalReport) -> String {
    let l = &r.latency;
    let mut out = format!(
        "# Evaluation of `{}` on `{}`\n\n\
         Run `{}`, checkpoint `{}` ({} weights), {} sampling with {} steps{}, {}; seeds {}–{}; \
         {} worker(s), {:.1} s.\n\n\
         | episodes | success | 95 % CI (Wilson) | mean length | mean length (successes) |\n\
         | --- | --- | --- | --- | --- |\n\
         | {} | {}/{} = {:.2} | [{:.2}, {:.2}] | {:.1} | {} |\n\n\
         Inference latency per action chunk ({} chunks, batch 1):\n\n\
         | part | median (ms) | p95 (ms) | mean (ms) |\n| --- | --- | --- | --- |\n\
         | encoders | {} | {} | {} |\n| denoising | {} | {} | {} |\n| total | {} | {} | {} |\n",
        r.name,
        r.task,
        r.run_dir.display(),
        r.checkpoint,
        r.weights,
        r.generator,
        r.sampling_steps,
        match r.timestep_spacing {
            Some(TimestepSpacing::Leading) => " (leading grid)",
            Some(TimestepSpacing::Trailing) => " (trailing grid)",
            None => "",
        },
        match r.temporal_ensemble {
            Some(m) => format!("a chunk every step, temporally ensembled (weight decay m = {m})"),
            None => format!("{} actions executed per chunk", r.action_steps),
        },
        r.seeds[0],
        r.seeds[1],
        r.workers,
        r.wall_s,
        r.episodes,
        r.successes,
        r.episodes,
        r.success_rate,
        r.success_ci95.low,
        r.success_ci95.high,
        r.episode_length.mean,
        r.episode_length
            .mean_success
            .map_or("–".into(), |m| format!("{m:.1}")),
        l.chunks,
        ms(l.encode.median_ms),
        ms(l.encode.p95_ms),
        ms(l.encode.mean_ms),
        ms(l.denoise.median_ms),
        ms(l.denoise.p95_ms),
        ms(l.denoise.mean_ms),
        ms(l.total.median_ms),
        ms(l.total.p95_ms),
        ms(l.total.mean_ms),
    );
    if let Some(a) = r.mean_attention_pose {
        out.push_str(&format!(
            "\nMean contact-attention weight on the pose token α_pose: {a:.3}.\n"
        ));
    }
    if r.faults > 0 {
        out.push_str(&format!(
            "\n{} episode(s) ended early by a fault (an action the simulator refuses, a target the \
             arm cannot track, diverged physics), counted as failures:\n\n",
            r.faults
        ));
        for e in r.per_episode.iter().filter(|e| e.fault.is_some()) {
            out.push_str(&format!(
                "- seed {}: {}\n",
                e.seed,
                e.fault.as_deref().unwrap_or_default()
            ));
        }
    }
    out.push_str("\n| seed | success | steps | chunks |\n| --- | --- | --- | --- |\n");
    for e in &r.per_episode {
        out.push_str(&format!(
            "| {} | {} | {} | {} |\n",
            e.seed,
            if e.success {
                "yes"
            } else if e.fault.is_some() {
                "no (fault)"
            } else {
                "no"
            },
            e.steps,
            e.chunks
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn outcome(seed: u64, success: bool, steps: usize, timings: &[(f64, f64)]) -> EpisodeOutcome {
        EpisodeOutcome {
            seed,
            success,
            steps,
            plans: timings.len(),
            encode_s: timings.iter().map(|t| t.0).collect(),
            denoise_s: timings.iter().map(|t| t.1).collect(),
            mean_attention_pose: None,
            wall_s: 0.0,
            fault: None,
        }
    }

    fn context() -> ReportContext {
        ReportContext {
            name: "x".into(),
            run_dir: PathBuf::from("/tmp/run"),
            checkpoint: "step-0000000042".into(),
            weights: WeightsChoice::Ema,
            task: "plug-insert".into(),
            task_overridden: false,
            sampling_steps: 5,
            action_steps: 8,
            action_steps_overridden: false,
            temporal_ensemble: None,
            timestep_spacing: None,
            bf16_unet: false,
            generator: "reference_guided".into(),
            workers: 1,
            wall_s: 1.0,
        }
    }

    #[test]
    fn faults_are_counted_and_listed_with_their_reasons() {
        let mut faulted = outcome(12, false, 3, &[(0.01, 0.02)]);
        faulted.fault = Some("step 3: physics diverged: non-finite body state at step 3".into());
        let outcomes = [outcome(10, true, 80, &[(0.01, 0.02)]), faulted];
        let r = build_report(context(), &outcomes).unwrap();
        assert_eq!((r.faults, r.successes), (1, 1));
        assert_eq!(
            r.per_episode[1].fault.as_deref(),
            outcomes[1].fault.as_deref()
        );
        let md = markdown(&r);
        assert!(md.contains("1 episode(s) ended early by a fault"), "{md}");
        assert!(md.contains("- seed 12: step 3: physics diverged"), "{md}");
        assert!(md.contains("| 12 | no (fault) | 3 | 1 |"), "{md}");
        // Reports written before faults were recorded still read.
        let mut v = serde_json::to_value(&r).unwrap();
        v.as_object_mut().unwrap().remove("faults");
        let back: EvalReport = serde_json::from_value(v).unwrap();
        assert_eq!(back.faults, 0);
    }

    #[test]
    fn report_counts_successes_lengths_and_splits_latency() {
        let outcomes = [
            outcome(10, true, 80, &[(0.010, 0.020), (0.012, 0.022)]),
            outcome(11, false, 200, &[(0.014, 0.030)]),
        ];
        let r = build_report(context(), &outcomes).unwrap();
        assert_eq!((r.episodes, r.successes), (2, 1));
        assert_eq!(r.success_rate, 0.5);
        assert_eq!(r.seeds, [10, 11]);
        assert_eq!(r.checkpoint_step, Some(42));
        let ci = wilson_interval(1, 2, 0.95).unwrap();
        assert_eq!(r.success_ci95, ci);
        assert_eq!(r.episode_length.mean, 140.0);
        assert_eq!(r.episode_length.mean_success, Some(80.0));
        assert_eq!(r.episode_length.max, 200);
        assert_eq!(r.latency.chunks, 3);
        assert!((r.latency.encode.median_ms - 12.0).abs() < 1e-9);
        assert!((r.latency.denoise.median_ms - 22.0).abs() < 1e-9);
        assert!((r.latency.total.median_ms - 34.0).abs() < 1e-9);
        let md = markdown(&r);
        assert!(md.contains("| 2 | 1/2 = 0.50 |"), "{md}");
        assert_eq!(report_label(&r), "step-0000000042_steps-5_seed-10_n-2");
    }

    #[test]
    fn report_without_timed_chunks_is_an_error() {
        let err = build_report(context(), &[outcome(0, true, 3, &[])]).unwrap_err();
        assert!(err.to_string().contains("timed chunk"), "{err}");
    }

    /// An untrained tiny PoCoDP3 (dual branch, contact attention, reference-guided) run.
    fn tiny_run(dir: &Path) -> PathBuf {
        let config = crate::eval_testing::tiny_with_touch("[sampling]\nsteps = 2\n");
        crate::eval_testing::untrained_run(&config, dir).unwrap()
    }

    fn quick(run: &Path, workers: usize) -> EvalOptions {
        EvalOptions {
            seed: 500,
            workers,
            max_steps: Some(10),
            write: false,
            progress: ProgressMode::Silent,
            ..EvalOptions::new(run, 2)
        }
    }

    #[test]
    fn evaluation_of_a_policy_is_identical_with_one_or_two_workers() {
        let dir = crate::testing::TempDir::new("eval-workers");
        let run = tiny_run(dir.path());
        // Everything but the wall-clock measurements.
        let strip = |r: EvalReport| {
            (
                r.per_episode,
                r.successes,
                r.episode_length,
                r.mean_attention_pose,
                r.latency.chunks,
            )
        };
        let one = evaluate(&quick(&run, 1)).unwrap();
        assert_eq!(one.episodes, 2);
        assert_eq!(one.seeds, [500, 501]);
        assert_eq!(one.sampling_steps, 2);
        assert_eq!(one.generator, "reference_guided");
        // 10 steps at Ta = 8 per chunk: 2 chunks per episode.
        assert_eq!(one.latency.chunks, 4);
        assert!(
            one.mean_attention_pose.is_some(),
            "contact attention is logged"
        );
        let two = evaluate(&quick(&run, 2)).unwrap();
        assert_eq!(strip(one), strip(two));
    }

    #[test]
    fn steps_override_and_report_files_are_honoured() {
        let dir = crate::testing::TempDir::new("eval-files");
        let run = tiny_run(dir.path());
        let mut options = quick(&run, 1);
        options.steps = Some(3);
        options.episodes = 1;
        options.write = true;
        let report = evaluate(&options).unwrap();
        assert_eq!(report.sampling_steps, 3);
        assert_eq!(report.files.len(), 2);
        let back = read_report(&report.files[0]).unwrap();
        assert_eq!(back, report);
        let md = std::fs::read_to_string(&report.files[1]).unwrap();
        assert!(
            md.contains("reference_guided sampling with 3 steps"),
            "{md}"
        );
        assert!(report.files[0].ends_with("eval/step-0000000000_steps-3_seed-500_n-1.json"));
    }

    #[test]
    fn action_steps_override_changes_the_chunks_and_the_label() {
        let dir = crate::testing::TempDir::new("eval-ta");
        let run = tiny_run(dir.path());
        let mut options = quick(&run, 1);
        options.episodes = 1;
        // 10 steps: 2 chunks at the config's Ta = 8, 4 at Ta = 3, 1 at Ta = 15.
        let default = evaluate(&options).unwrap();
        assert_eq!((default.action_steps, default.latency.chunks), (8, 2));
        assert!(!default.action_steps_overridden);
        for (ta, chunks) in [(3, 4), (15, 1)] {
            options.action_steps = Some(ta);
            let r = evaluate(&options).unwrap();
            assert_eq!((r.action_steps, r.latency.chunks), (ta, chunks));
            assert_eq!(
                report_label(&r),
                format!("step-0000000000_steps-2_ta-{ta}_seed-500_n-1")
            );
            assert!(markdown(&r).contains(&format!("{ta} actions executed per chunk")));
        }
        // H = 16, To = 2: at most 15 actions per chunk, at least 1.
        for bad in [0, 16] {
            options.action_steps = Some(bad);
            let err = evaluate(&options).unwrap_err().to_string();
            assert!(err.contains("action_steps"), "{err}");
        }
    }

    #[test]
    fn temporal_ensemble_samples_a_chunk_every_step_and_labels_the_report() {
        let dir = crate::testing::TempDir::new("eval-te");
        let run = tiny_run(dir.path());
        let mut options = quick(&run, 1);
        options.episodes = 1;
        options.temporal_ensemble = Some(0.01);
        // 10 steps, one chunk each.
        let r = evaluate(&options).unwrap();
        assert_eq!(r.latency.chunks, 10);
        assert_eq!(r.temporal_ensemble, Some(0.01));
        assert_eq!(
            report_label(&r),
            "step-0000000000_steps-2_te-0.01_seed-500_n-1"
        );
        // On another task than the run's, the label says so (and does not replace this one).
        let mut other = options.clone();
        other.task = Some("threading".into());
        other.max_steps = Some(3);
        let t = evaluate(&other).unwrap();
        assert!(t.task_overridden && t.task == "threading");
        assert_eq!(
            report_label(&t),
            "step-0000000000_task-threading_steps-2_te-0.01_seed-500_n-1"
        );
        assert!(markdown(&r).contains("temporally ensembled (weight decay m = 0.01)"));
        // An explicit Ta is the receding horizon again.
        options.temporal_ensemble = None;
        options.action_steps = Some(5);
        let r = evaluate(&options).unwrap();
        assert_eq!((r.latency.chunks, r.temporal_ensemble), (2, None));
        options.action_steps = None;
        options.temporal_ensemble = Some(-1.0);
        let err = evaluate(&options).unwrap_err().to_string();
        assert!(err.contains("temporal_ensemble"), "{err}");
    }

    #[test]
    fn trailing_spacing_is_applied_labelled_and_refused_without_a_grid() {
        let dir = crate::testing::TempDir::new("eval-spacing");
        let config = crate::eval_testing::tiny_with_touch(
            "[generator]\nkind = \"ddim\"\n[generator.objective]\nprediction = \"epsilon\"\n\
             [sampling]\nsteps = 3\n",
        );
        let run = crate::eval_testing::untrained_run(&config, dir.path()).unwrap();
        let mut options = quick(&run, 1);
        options.episodes = 1;
        let leading = evaluate(&options).unwrap();
        assert_eq!(leading.timestep_spacing, Some(TimestepSpacing::Leading));
        assert_eq!(
            report_label(&leading),
            "step-0000000000_steps-3_seed-500_n-1"
        );
        assert!(markdown(&leading).contains("ddim sampling with 3 steps (leading grid)"));
        options.spacing = Some(TimestepSpacing::Trailing);
        let trailing = evaluate(&options).unwrap();
        assert_eq!(trailing.timestep_spacing, Some(TimestepSpacing::Trailing));
        assert_eq!(
            report_label(&trailing),
            "step-0000000000_steps-3_trailing_seed-500_n-1"
        );
        assert!(markdown(&trailing).contains("(trailing grid)"));
        // The grids differ (T = 100, S = 3: leading 66, 33, 0; trailing 99, 66, 32), so an
        // untrained policy's actions differ too and its rollouts take other paths.
        let grid = |policy: &Policy| {
            let c = match &policy.config().generator {
                GeneratorConfig::Ddim(c) => *c,
                other => panic!("{other:?}"),
            };
            poco_diffusion::ddim_timesteps(c.objective.num_train_steps, 3, c.spacing).unwrap()
        };
        let mut policy = Policy::load_checkpoint(&run, None, WeightsChoice::Ema).unwrap();
        assert_eq!(grid(&policy), vec![66, 33, 0]);
        policy
            .set_timestep_spacing(TimestepSpacing::Trailing)
            .unwrap();
        assert_eq!(grid(&policy), vec![99, 66, 32]);
        // Reference-guided sampling has no such grid.
        let other = tiny_run(&dir.path().join("ref"));
        let mut options = quick(&other, 1);
        options.spacing = Some(TimestepSpacing::Trailing);
        let err = evaluate(&options).unwrap_err().to_string();
        assert!(
            err.contains("generator.spacing") && err.contains("reference_guided"),
            "{err}"
        );
    }

    #[test]
    fn bf16_unet_is_applied_and_labelled() {
        let dir = crate::testing::TempDir::new("eval-bf16");
        let run = tiny_run(dir.path());
        let mut options = quick(&run, 1);
        options.episodes = 1;
        let exact = evaluate(&options).unwrap();
        assert!(!exact.bf16_unet);
        options.bf16_unet = true;
        let bf16 = evaluate(&options).unwrap();
        assert!(bf16.bf16_unet);
        assert_eq!(
            report_label(&bf16),
            "step-0000000000_steps-2_seed-500_n-1_bf16"
        );
        // The policy's predictions move by the weights' rounding only.
        let mut policy = Policy::load_checkpoint(&run, None, WeightsChoice::Ema).unwrap();
        use poco_sim::Env;
        let mut env = poco_sim::SimEnv::new(&policy.config().task, policy.env_config()).unwrap();
        let history = vec![env.reset(500).unwrap()];
        let predict = |policy: &mut Policy| {
            policy
                .predict(&history, None, &mut poco_tensor::Rng::new(3))
                .unwrap()
                .chunk
                .iter()
                .flat_map(|a| a.ee_position)
                .collect::<Vec<f32>>()
        };
        let a = predict(&mut policy);
        policy.set_bf16_unet(true);
        assert!(policy.bf16_unet());
        let b = predict(&mut policy);
        let worst = a
            .iter()
            .zip(&b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max);
        assert!(
            worst > 0.0 && worst < 0.05,
            "bf16 moved an action by {worst} m"
        );
    }

    #[test]
    fn missing_run_directory_is_a_clear_error() {
        let dir = crate::testing::TempDir::new("eval-missing");
        let mut options = EvalOptions::new(dir.path().join("nothing"), 1);
        options.progress = ProgressMode::Silent;
        let err = evaluate(&options).unwrap_err().to_string();
        assert!(
            err.contains("nothing") && err.contains("config.toml"),
            "{err}"
        );
        options.episodes = 0;
        assert!(
            evaluate(&options)
                .unwrap_err()
                .to_string()
                .contains("--episodes")
        );
    }
}
