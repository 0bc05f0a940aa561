//! `poco collect`, `poco collect-pose`, `poco inspect`: demonstrations and pose data from the
//! simulator, and what is inside a file. Thin over poco-eval's `collect` module and poco-data.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use poco_eval::PolicyConfig;
use poco_eval::collect::{
    ActionNoiseSpec, CollectOptions, CollectPoseOptions, EXPERT_NAMES, SensorSizes, collect,
    collect_pose,
};
use poco_eval::progress::ProgressMode;

/// Record scripted-expert demonstrations in simulation.
#[derive(Args, Debug)]
pub struct CollectArgs {
    /// Task: plug-insert, wrench-hang, nut-square, threading or toothbrush-insert.
    #[arg(long)]
    task: String,
    /// Successful episodes to record (failed ones are dropped and counted).
    #[arg(long)]
    episodes: usize,
    /// Output MCAP file.
    #[arg(long, value_name = "FILE.mcap")]
    out: PathBuf,
    /// First seed; attempt k uses seed + k.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Expert: `scripted` (measures the in-hand pose) or `scripted-nominal` (assumes the nominal
    /// grasp; a baseline that fails where the offset matters).
    #[arg(long, default_value = "scripted")]
    expert: String,
    /// Record the sensor sizes these policy configs read (repeatable; they must agree).
    #[arg(long, value_name = "FILE")]
    config: Vec<PathBuf>,
    /// Points per cloud (default 512, or the configs').
    #[arg(long)]
    points: Option<usize>,
    /// Tactile image size in pixels (default 84, or the configs').
    #[arg(long)]
    tactile_size: Option<usize>,
    /// RGB image size of the front and wrist cameras (default 84; with --config only when a
    /// config reads images).
    #[arg(long)]
    camera_size: Option<usize>,
    /// Record no RGB images.
    #[arg(long, conflicts_with = "camera_size")]
    no_cameras: bool,
    /// Give up after this many attempts (default 3 × episodes).
    #[arg(long, value_parser = crate::at_least_one)]
    max_attempts: Option<usize>,
    /// DART-style demonstrations: execute each command with a correlated TCP offset of this
    /// standard deviation per axis (millimetres) and record the expert's clean command.
    #[arg(long, value_name = "MM")]
    action_noise_mm: Option<f32>,
    /// Correlation time of that offset, in control steps.
    #[arg(long, default_value_t = 5.0, requires = "action_noise_mm")]
    noise_correlation: f32,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

/// The sizes from `--config` files (they must agree), before explicit overrides.
fn sizes_from_configs(paths: &[PathBuf]) -> Result<SensorSizes> {
    let mut sizes = SensorSizes::default();
    let mut cameras: Option<usize> = None;
    let mut first: Option<(PathBuf, SensorSizes)> = None;
    for path in paths {
        let config = PolicyConfig::from_file(path)?;
        let s = SensorSizes::for_config(&config);
        if let Some(c) = s.camera_size {
            if cameras.is_some_and(|k| k != c) {
                bail!(
                    "{}: camera size {c} disagrees with another --config",
                    path.display()
                );
            }
            cameras = Some(c);
        }
        match &first {
            None => first = Some((path.clone(), s.clone())),
            Some((p0, s0)) => {
                if s0.points != s.points || s0.tactile_size != s.tactile_size {
                    bail!(
                        "{} reads {} points and {}px tactile images, {} reads {} and {}px: \
                         record them separately",
                        p0.display(),
                        s0.points,
                        s0.tactile_size,
                        path.display(),
                        s.points,
                        s.tactile_size
                    );
                }
            }
        }
    }
    if let Some((_, s)) = first {
        sizes.points = s.points;
        sizes.tactile_size = s.tactile_size;
        sizes.camera_size = cameras;
    }
    Ok(sizes)
}

/// Runs `poco collect`.
pub fn run_collect(args: CollectArgs) -> Result<()> {
    if !EXPERT_NAMES.contains(&args.expert.as_str()) {
        bail!(
            "--expert: unknown expert `{}`; allowed: {}",
            args.expert,
            EXPERT_NAMES.join(", ")
        );
    }
    if args.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let mut sizes = sizes_from_configs(&args.config)?;
    if let Some(p) = args.points {
        sizes.points = p;
    }
    if let Some(t) = args.tactile_size {
        sizes.tactile_size = t;
    }
    if let Some(c) = args.camera_size {
        sizes.camera_size = Some(c);
    }
    if args.no_cameras {
        sizes.camera_size = None;
    }
    let options = CollectOptions {
        task: args.task.clone(),
        episodes: args.episodes,
        seed: args.seed,
        expert: args.expert.clone(),
        sizes,
        max_attempts: args.max_attempts.unwrap_or(3 * args.episodes),
        out: args.out.clone(),
        action_noise: args.action_noise_mm.map(|mm| ActionNoiseSpec {
            position_std: mm / 1000.0,
            correlation_steps: args.noise_correlation,
        }),
    };
    let report = collect(&options, ProgressMode::Auto)
        .with_context(|| format!("poco collect --task {}", args.task))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!(
            "{}: {} episodes ({} steps) of {} by `{}`, {} failed and dropped{}; {:.1} MB in {:.1} s",
            report.file.display(),
            report.kept,
            report.steps,
            report.task,
            report.expert,
            report.failed,
            if report.failed > 0 {
                // The first few; `--json` lists them all.
                let shown: Vec<String> = report
                    .failed_seeds
                    .iter()
                    .take(12)
                    .map(u64::to_string)
                    .collect();
                let more = report.failed_seeds.len().saturating_sub(shown.len());
                format!(
                    " (seeds {}{})",
                    shown.join(", "),
                    if more > 0 {
                        format!(" and {more} more")
                    } else {
                        String::new()
                    }
                )
            } else {
                String::new()
            },
            report.bytes as f64 / 1e6,
            report.seconds
        );
        if report.kept < args.episodes {
            eprintln!(
                "warning: only {} of {} episodes succeeded within {} attempts",
                report.kept, args.episodes, options.max_attempts
            );
        }
    }
    Ok(())
}

/// Record the pose estimator's data set (grasps, shaking, re-grasps).
#[derive(Args, Debug)]
pub struct CollectPoseArgs {
    /// Task (and so object): plug-insert, wrench-hang, nut-square, threading or
    /// toothbrush-insert.
    #[arg(long)]
    task: String,
    /// Sequences (grasps) to record.
    #[arg(long)]
    sequences: usize,
    /// Output MCAP file.
    #[arg(long, value_name = "FILE.mcap")]
    out: PathBuf,
    /// First seed.
    #[arg(long, default_value_t = 1_000_000)]
    seed: u64,
    /// Tactile image size in pixels (default 84, or the config's).
    #[arg(long)]
    tactile_size: Option<usize>,
    /// Take the tactile image size from this policy config.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Simulated seconds per grasp (paper: 10).
    #[arg(long, default_value_t = 10.0)]
    seconds: f32,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

/// Runs `poco collect-pose`.
pub fn run_collect_pose(args: CollectPoseArgs) -> Result<()> {
    let mut size = 84;
    if let Some(path) = &args.config {
        size = PolicyConfig::from_file(path)?.tactile.image_size;
    }
    if let Some(s) = args.tactile_size {
        size = s;
    }
    let report = collect_pose(
        &CollectPoseOptions {
            task: args.task.clone(),
            sequences: args.sequences,
            seed: args.seed,
            tactile_size: size,
            seconds_per_grasp: args.seconds,
            out: args.out.clone(),
        },
        ProgressMode::Auto,
    )
    .with_context(|| format!("poco collect-pose --task {}", args.task))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!(
            "{}: {} sequences, {} samples ({} with both fingers in contact); {:.1} MB in {:.1} s",
            report.file.display(),
            report.sequences,
            report.samples,
            report.in_contact,
            report.bytes as f64 / 1e6,
            report.seconds
        );
    }
    Ok(())
}

/// Show what is inside a poco MCAP file: episodes, steps, channels, shapes, success.
#[derive(Args, Debug)]
pub struct InspectArgs {
    /// The file.
    file: PathBuf,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

/// Runs `poco inspect`.
pub fn run_inspect(args: InspectArgs) -> Result<()> {
    let summary = poco_data::inspect(&args.file)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        println!("{summary}");
    }
    Ok(())
}
