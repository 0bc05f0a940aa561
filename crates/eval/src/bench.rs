//! `poco bench`: batch-1 inference latency of policies built from configs, per sampler step
//! count — the encoders (observation extraction, frozen pose estimator, point-cloud, tactile and
//! state encoders, fusion) and the denoising loop timed separately, as `poco eval` reports them
//! inside rollouts, but without the simulator in the loop.
//!
//! Each configuration is built with freshly initialised weights (latency does not depend on the
//! values; dual-branch configs get an untrained pose estimator of their architecture) and fed a
//! real observation: the simulator renders one at the config's sensor sizes (task reset, seed 0)
//! before timing starts. Every timed call is one [`Policy::predict`] on a two-step history, the
//! packed inference U-Net included; `warmup` calls are discarded first.

use std::path::PathBuf;

use poco_data::{ACTION_DIM, Observation, STATE_DIM};
use poco_sim::{Env, SimEnv};
use poco_tensor::Rng;
use serde::{Deserialize, Serialize};

use crate::collect::env_config_for;
use crate::config::PolicyConfig;
use crate::dataset::{AffineNormalizer, InputSpec, Normalizer};
use crate::error::{EvalError, Result};
use crate::policy::{ParameterCounts, Policy};
use crate::progress::{Progress, ProgressMode};
use crate::stats::LatencyStats;
use poco_tactile::PoseFrontEnd;

/// What to time.
#[derive(Clone, Debug)]
pub struct BenchOptions {
    /// Configurations with a label each (usually the file).
    pub configs: Vec<(String, PolicyConfig)>,
    /// Sampler step counts; empty: each config's own.
    pub steps: Vec<usize>,
    /// Timed calls per (config, steps).
    pub repeat: usize,
    /// Untimed calls first.
    pub warmup: usize,
    /// Run the inference U-Net on bfloat16 weights ([`Policy::set_bf16_unet`]).
    pub bf16_unet: bool,
    /// Progress output.
    pub progress: ProgressMode,
}

/// One row: a configuration at one step count.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BenchRow {
    /// The label (config file).
    pub label: String,
    /// Config name.
    pub name: String,
    /// Generator kind.
    pub generator: String,
    /// Sampling steps.
    pub steps: usize,
    /// U-Net `down_dims`.
    pub down_dims: Vec<usize>,
    /// Parameter counts.
    pub parameters: Parameters,
    /// Encoders per chunk.
    pub encode: LatencyStats,
    /// Denoising per chunk (all steps).
    pub denoise: LatencyStats,
    /// Both.
    pub total: LatencyStats,
    /// Median denoising time per step, ms.
    pub per_step_ms: f64,
    /// Whether the U-Net ran on bfloat16 weights.
    #[serde(default)]
    pub bf16_unet: bool,
}

/// Parameter counts of a benchmarked policy.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Parameters {
    /// Trainable elements of the encoders and fusion.
    pub encoder: usize,
    /// Elements of the U-Net(s).
    pub denoiser: usize,
    /// Elements of the frozen pose estimator.
    pub frozen_pose_estimator: usize,
}

impl From<ParameterCounts> for Parameters {
    fn from(p: ParameterCounts) -> Self {
        Self {
            encoder: p.encoder,
            denoiser: p.denoiser,
            frozen_pose_estimator: p.frozen_pose_estimator,
        }
    }
}

/// The result of `poco bench`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BenchReport {
    /// poco version.
    pub poco_version: String,
    /// Threads the kernels may use (rayon's pool).
    pub threads: usize,
    /// Timed calls per row.
    pub repeat: usize,
    /// Every row.
    pub rows: Vec<BenchRow>,
}

/// A normaliser whose ranges cover poco-sim's workspace (so an untrained policy's actions stay
/// near the table): positions x ∈ [0.35, 0.55], y ∈ [−0.2, 0.2], z ∈ [0, 0.3] m, the 6-D
/// rotation in [−1, 1], the gripper in [0, 1]; the same for the state; points in the workspace.
pub fn workspace_normalizer(points: bool) -> Normalizer {
    let limits = |n: usize| {
        let mut lo = vec![-1.0f32; n];
        let mut hi = vec![1.0f32; n];
        lo[..3].copy_from_slice(&[0.35, -0.2, 0.0]);
        hi[..3].copy_from_slice(&[0.55, 0.2, 0.3]);
        lo[n - 1] = 0.0;
        AffineNormalizer::from_limits(lo, hi)
    };
    Normalizer {
        action: limits(ACTION_DIM),
        state: limits(STATE_DIM),
        points: points
            .then(|| AffineNormalizer::from_limits(vec![0.2, -0.3, -0.05], vec![0.7, 0.3, 0.3])),
    }
}

fn generator_kind(config: &PolicyConfig) -> String {
    config.generator.kind().to_string()
}

/// A policy of `config` with fresh weights and two observations of the simulator at its sensor
/// sizes. The pose estimator (dual branch) is written to `scratch`.
pub fn bench_policy(
    config: &PolicyConfig,
    scratch: &std::path::Path,
) -> Result<(Policy, Vec<Observation>)> {
    let env_config = env_config_for(config);
    let sensor = env_config.tactile.spec();
    let spec = InputSpec::new(config, &sensor);
    let pose = if config.needs_pose_front_end() {
        std::fs::create_dir_all(scratch).map_err(|e| EvalError::io(scratch, "create", e))?;
        crate::testing::untrained_pose_dir(config, scratch, config.seed)?;
        Some(PoseFrontEnd::load(scratch)?)
    } else {
        None
    };
    let policy = Policy::new(
        config.clone(),
        spec.clone(),
        workspace_normalizer(spec.points.is_some()),
        pose,
    )?;
    let mut env = SimEnv::new(&config.task, env_config)?;
    let first = env.reset(0)?;
    let hold = poco_data::Action {
        ee_position: first.state.ee_position,
        ee_rotation_6d: first.state.ee_rotation_6d,
        gripper: 0.0,
    };
    let (second, _) = env.step(&hold)?;
    Ok((policy, vec![first, second]))
}

/// Times every configuration at every step count (see the module docs).
pub fn bench(options: &BenchOptions) -> Result<BenchReport> {
    if options.repeat == 0 {
        return Err(EvalError::Input {
            what: "--repeat",
            message: "must be at least 1".into(),
        });
    }
    if options.steps.contains(&0) {
        return Err(EvalError::Input {
            what: "--steps",
            message: "must be at least 1".into(),
        });
    }
    let per_config = options.steps.len().max(1);
    let mut progress = Progress::new(
        options.progress,
        "bench",
        (options.configs.len() * per_config * (options.repeat + options.warmup)) as u64,
    );
    let mut rows = Vec::new();
    let mut done = 0u64;
    for (label, config) in &options.configs {
        let scratch = crate::testing::TempDir::new("bench-pose");
        let (mut policy, history) = bench_policy(config, &scratch.path().join("pose"))?;
        policy.set_bf16_unet(options.bf16_unet);
        policy.prepare_inference()?;
        let step_counts = if options.steps.is_empty() {
            vec![config.sampling_steps()]
        } else {
            options.steps.clone()
        };
        for steps in step_counts {
            let mut rng = Rng::with_stream(config.seed, steps as u64);
            let (mut encode, mut denoise) = (Vec::new(), Vec::new());
            for call in 0..options.warmup + options.repeat {
                let p = policy.predict(&history, Some(steps), &mut rng)?;
                if call >= options.warmup {
                    encode.push(p.timing.encode_s);
                    denoise.push(p.timing.denoise_s);
                }
                done += 1;
                progress.set(done, &format!("{label} steps {steps}"));
            }
            let total: Vec<f64> = encode.iter().zip(&denoise).map(|(a, b)| a + b).collect();
            let stats = |v: &[f64]| {
                LatencyStats::from_seconds(v).ok_or_else(|| EvalError::Input {
                    what: "bench",
                    message: "a timing was not a number".into(),
                })
            };
            let denoise_stats = stats(&denoise)?;
            rows.push(BenchRow {
                label: label.clone(),
                name: config.name.clone(),
                generator: generator_kind(config),
                steps,
                down_dims: config.denoiser.down_dims.clone(),
                parameters: policy.parameter_counts().into(),
                encode: stats(&encode)?,
                per_step_ms: denoise_stats.median_ms / steps as f64,
                denoise: denoise_stats,
                total: stats(&total)?,
                bf16_unet: options.bf16_unet,
            });
        }
    }
    progress.finish(&format!("{} rows", rows.len()));
    Ok(BenchReport {
        poco_version: env!("CARGO_PKG_VERSION").to_string(),
        threads: rayon_threads(),
        repeat: options.repeat,
        rows,
    })
}

fn rayon_threads() -> usize {
    std::env::var("RAYON_NUM_THREADS")
        .ok()
        .and_then(|v| v.parse().ok())
        .filter(|&n: &usize| n > 0)
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
}

/// The report as a Markdown table.
pub fn markdown(report: &BenchReport) -> String {
    let mut out = format!(
        "Batch-1 inference latency per action chunk, {} timed calls per row, {} thread(s).\n\n\
         | config | generator | steps | U-Net down_dims | parameters (encoders + U-Net) | \
         encoders median / p95 (ms) | denoising median / p95 (ms) | per step (ms) | total median / p95 (ms) |\n\
         | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n",
        report.repeat, report.threads
    );
    for r in &report.rows {
        out.push_str(&format!(
            "| {} | {} | {} | {:?}{} | {:.2} M + {:.2} M | {:.1} / {:.1} | {:.1} / {:.1} | {:.2} | {:.1} / {:.1} |\n",
            r.label,
            r.generator,
            r.steps,
            r.down_dims,
            if r.bf16_unet { ", bf16 weights" } else { "" },
            (r.parameters.encoder + r.parameters.frozen_pose_estimator) as f64 / 1e6,
            r.parameters.denoiser as f64 / 1e6,
            r.encode.median_ms,
            r.encode.p95_ms,
            r.denoise.median_ms,
            r.denoise.p95_ms,
            r.per_step_ms,
            r.total.median_ms,
            r.total.p95_ms
        ));
    }
    out
}

/// The `.toml` files directly inside `dir`, sorted.
pub fn toml_files(dir: &std::path::Path) -> Result<Vec<PathBuf>> {
    let entries = std::fs::read_dir(dir).map_err(|e| EvalError::io(dir, "list", e))?;
    let mut out: Vec<PathBuf> = entries
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    out.sort();
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bench_times_each_config_at_each_step_count() {
        let dual = crate::eval_testing::tiny_with_touch("");
        let plain = crate::testing::tiny_config(
            "[tactile]\nencoder = \"none\"\n[fusion]\nkind = \"none\"\n[generator]\nkind = \"ddim\"\n",
        );
        let report = bench(&BenchOptions {
            configs: vec![("dual".into(), dual), ("plain".into(), plain)],
            steps: vec![1, 3],
            repeat: 2,
            warmup: 1,
            bf16_unet: false,
            progress: ProgressMode::Silent,
        })
        .unwrap();
        assert_eq!(report.rows.len(), 4);
        assert!(report.rows.iter().all(|r| !r.bf16_unet));
        let labels: Vec<(&str, usize)> = report
            .rows
            .iter()
            .map(|r| (r.label.as_str(), r.steps))
            .collect();
        assert_eq!(
            labels,
            [("dual", 1), ("dual", 3), ("plain", 1), ("plain", 3)]
        );
        assert!(report.rows[0].parameters.frozen_pose_estimator > 0);
        assert_eq!(report.rows[2].parameters.frozen_pose_estimator, 0);
        assert_eq!(report.rows[2].generator, "ddim");
        for r in &report.rows {
            assert_eq!(r.total.count, 2);
            assert!(r.total.median_ms > 0.0 && r.total.median_ms.is_finite());
        }
        let md = markdown(&report);
        assert_eq!(md.matches("| dual |").count(), 2, "{md}");
    }

    #[test]
    fn zero_steps_or_repeats_are_rejected() {
        let options = BenchOptions {
            configs: vec![],
            steps: vec![0],
            repeat: 1,
            warmup: 0,
            bf16_unet: false,
            progress: ProgressMode::Silent,
        };
        assert!(bench(&options).unwrap_err().to_string().contains("--steps"));
        let options = BenchOptions {
            steps: vec![],
            repeat: 0,
            ..options
        };
        assert!(
            bench(&options)
                .unwrap_err()
                .to_string()
                .contains("--repeat")
        );
    }
}
