//! Test support for evaluation: a run directory holding an untrained policy, so rollouts, reports
//! and their determinism are tested without training one.

use std::path::{Path, PathBuf};

use poco_tensor::optim::{AdamW, AdamWConfig};

use crate::bench::workspace_normalizer;
use crate::config::PolicyConfig;
use crate::dataset::InputSpec;
use crate::error::Result;
use crate::policy::{CheckpointParts, CheckpointState, Policy, save_checkpoint};
use poco_tactile::PoseFrontEnd;

/// [`crate::testing::tiny_config`] with 16×16 tactile images (the SSIM contact gate needs at
/// least its 11-pixel window; the tiny default is 8) and `extra` appended.
pub fn tiny_with_touch(extra: &str) -> PolicyConfig {
    crate::testing::tiny_config(&format!(
        "{extra}\n[tactile]\nimage_size = 16\nresnet_width = 8\nfeature_dim = 16\n\
         marker_widths = [8, 16]\npose_head_hidden = 16\n"
    ))
}

/// Writes a run directory for `config` with freshly initialised weights and one checkpoint
/// (`step-0000000000`), for sensors of poco-sim's default geometry at the config's tactile
/// resolution; dual-branch configs get an untrained pose estimator. Returns the run directory.
pub fn untrained_run(config: &PolicyConfig, dir: &Path) -> Result<PathBuf> {
    let sensor = poco_sim::tactile::TactileConfig::default()
        .with_resolution(config.tactile.image_size)
        .spec();
    let spec = InputSpec::new(config, &sensor);
    let pose = if config.needs_pose_front_end() {
        let pose_dir = dir.join("pose-untrained");
        std::fs::create_dir_all(&pose_dir)
            .map_err(|e| crate::EvalError::io(&pose_dir, "create", e))?;
        crate::testing::untrained_pose_dir(config, &pose_dir, 7)?;
        Some(PoseFrontEnd::load(&pose_dir)?)
    } else {
        None
    };
    let normalizer = workspace_normalizer(spec.points.is_some());
    let policy = Policy::new(config.clone(), spec, normalizer, pose)?;
    let run = dir.join("run");
    policy.write_run(&run, Path::new("untrained.mcap"))?;
    let optimizer = AdamW::new(policy.store().trainable(), AdamWConfig::default())?;
    save_checkpoint(
        &run,
        &CheckpointParts {
            policy: &policy,
            ema: None,
            optimizer: &optimizer,
            state: &CheckpointState {
                epoch: 0,
                batch_in_epoch: 0,
                step: 0,
                rng: ([1, 2, 3, 4], None),
                elapsed_s: 0.0,
                train_loss: None,
                val_loss: None,
                skipped_batches: 0,
            },
        },
    )?;
    Ok(run)
}
