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

#[test]
fn analyze_compares_the_shipped_samplers_on_held_out_observations() {
    use poco_eval::analyze::{AnalyzeOptions, analyze};

    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("held-out.mcap");
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_poco"))
        .args([
            "collect",
            "--task",
            "plug-insert",
            "--episodes",
            "1",
            "--seed",
            "7000",
        ])
        .arg("--out")
        .arg(&data)
        .arg("--config")
        .arg(models_dir().join("pocodp3-plug-insert/config.toml"))
        .output()
        .unwrap();
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    let options = |out: &str| AnalyzeOptions {
        runs: vec![
            models_dir().join("pocodp3-plug-insert"),
            models_dir().join("dp3-plug-insert"),
        ],
        data: data.clone(),
        out: dir.path().join(out),
        observations: 3,
        samples: 6,
        few_steps: vec![1, 2, 1000],
        seed: 4,
        progress: ProgressMode::Silent,
    };
    let report = analyze(&options("a")).unwrap();
    assert_eq!(report.observations.len(), 3);
    let generators: Vec<_> = report.runs.iter().map(|r| r.generator.as_str()).collect();
    assert_eq!(generators, ["reference_guided", "ddim"]);
    for r in &report.runs {
        // One entry per visited state; the last state is the returned chunk itself.
        assert_eq!(r.directionality.len(), r.steps + 1, "{}", r.name);
        let last = r.directionality.last().unwrap();
        assert_eq!(last.distance_to_final, 0.0);
        assert!(last.cosine_to_final.is_none());
        for d in &r.directionality[..r.steps] {
            let c = d.cosine_to_final.unwrap();
            assert!((-1.0..=1.0).contains(&c), "{}: cosine {c}", r.name);
            assert!(d.distance_to_final > 0.0 && d.distance_to_demo > 0.0);
        }
        // The starting noise is far from both chunks; the sampler ends close to the demo.
        assert!(r.directionality[0].distance_to_demo > last.distance_to_demo);
        // Few-step paths: one per count, 1000 capped at the generator's training steps.
        let counts: Vec<usize> = r.few_step_paths.iter().map(|p| p.steps).collect();
        assert_eq!(counts[..2], [1, 2]);
        assert!(counts[2] <= 100, "{counts:?}");
        for p in &r.few_step_paths {
            assert_eq!(p.xy.len(), r.demo_path.len());
        }
        assert_eq!(r.diversity.samples, 6);
        assert_eq!(r.diversity.end_points.len(), 6);
        assert!(r.diversity.mean_pairwise_chunk_distance > 0.0);
    }
    for file in [
        "analysis.json",
        "analysis.md",
        "directionality.png",
        "cosines.png",
        "few_step_paths.png",
        "diversity.png",
    ] {
        let path = dir.path().join("a").join(file);
        assert!(
            std::fs::metadata(&path)
                .map(|m| m.len() > 500)
                .unwrap_or(false),
            "{}",
            path.display()
        );
    }
    // Same seed, same numbers.
    let again = analyze(&options("b")).unwrap();
    assert_eq!(again, report);
    assert_eq!(
        std::fs::read(dir.path().join("a/analysis.json")).unwrap(),
        std::fs::read(dir.path().join("b/analysis.json")).unwrap()
    );
}
