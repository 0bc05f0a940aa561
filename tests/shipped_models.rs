//! The trained models shipped under `models/` load on a fresh clone and drive the simulator:
//! each one's config, normaliser, EMA weights (and, for PoCoDP3, its pose estimator and contact
//! gate) are read, and a short closed-loop rollout on a held-out seed runs through `poco eval`'s
//! code path. Not a success assertion — docs/reproducing.md has the measured success rates.

use std::path::PathBuf;

use poco_eval::evaluate::{EvalOptions, evaluate};
use poco_eval::policy::Policy;
use poco_eval::progress::ProgressMode;

/// The models docs/reproducing.md reports; each must be present.
const MODELS: [&str; 3] = [
    "pocodp3-plug-insert",
    "dp3-plug-insert",
    "wo-poseest-plug-insert",
];

fn models_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../models")
}

#[test]
fn every_shipped_model_loads_and_runs_a_short_rollout() {
    for name in MODELS {
        let run = models_dir().join(name);
        assert!(run.is_dir(), "{} is missing", run.display());
        let policy = Policy::load(&run).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(policy.config().task, "plug-insert", "{name}");
        drop(policy);
        let report = evaluate(&EvalOptions {
            seed: 100_000,
            workers: 1,
            max_steps: Some(12),
            write: false,
            progress: ProgressMode::Silent,
            ..EvalOptions::new(&run, 1)
        })
        .unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(report.episodes, 1, "{name}");
        assert_eq!(report.per_episode.len(), 1, "{name}");
        let steps = report.per_episode[0].steps;
        assert!((1..=12).contains(&steps), "{name}: {steps} steps");
        assert!(
            report.per_episode[0].chunks >= 1,
            "{name}: no chunk planned"
        );
        assert!(
            report.latency.total.median_ms > 0.0,
            "{name}: no chunk was timed"
        );
    }
}

#[test]
fn the_shipped_pose_estimator_travels_with_pocodp3() {
    let run = models_dir().join("pocodp3-plug-insert");
    assert!(
        run.join("pose")
            .join("pose_estimator.safetensors")
            .is_file()
    );
    assert!(run.join("pose").join("contact_gate.safetensors").is_file());
}
