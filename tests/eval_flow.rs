//! End to end through the `poco` binary on a tiny budget: collect 2 episodes → train the pose
//! estimator → train a tiny PoCoDP3 for one epoch → stop → resume → evaluate 1 episode → the
//! results JSON has the expected fields; then the evaluation's bad inputs (missing run, a run
//! whose config was swapped, zero steps) fail with a clear message and a non-zero exit, never a
//! panic.

use std::path::Path;
use std::process::{Command, Output};

fn poco(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_poco"))
        .args(args)
        .output()
        .expect("run poco")
}

fn ok(args: &[&str]) -> String {
    let out = poco(args);
    assert!(
        out.status.success(),
        "poco {args:?} failed: {}\n{}",
        String::from_utf8_lossy(&out.stderr),
        String::from_utf8_lossy(&out.stdout)
    );
    String::from_utf8_lossy(&out.stdout).to_string()
}

/// Fails with status 1 and a one-line `error:` message, no panic.
fn fails(args: &[&str]) -> String {
    let out = poco(args);
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(out.status.code(), Some(1), "poco {args:?}: {stderr}");
    assert!(stderr.contains("error:"), "poco {args:?}: {stderr}");
    assert!(
        !stderr.contains("panicked"),
        "poco {args:?} panicked: {stderr}"
    );
    stderr
}

/// A temporary folder, removed on drop, with paths in it as the strings the command line takes.
struct Scratch(tempfile::TempDir);

impl Scratch {
    fn new() -> Self {
        Self(tempfile::tempdir().expect("create scratch dir"))
    }
    fn path(&self, name: &str) -> String {
        self.0.path().join(name).display().to_string()
    }
}

/// PoCoDP3 in miniature: 32 points, 16×16 tactile images, ResNet width 8, U-Net [16, 32].
const TINY: &str = r#"
name = "tiny-e2e"
task = "plug-insert"
[point_cloud]
points = 32
out_dim = 16
widths = [8, 16]
[tactile]
encoder = "dual_branch"
image_size = 16
resnet_width = 8
feature_dim = 16
marker_widths = [8, 16]
pose_head_hidden = 16
[state]
hidden = 16
out_dim = 16
[fusion]
kind = "contact_attention"
[denoiser]
down_dims = [16, 32]
kernel_size = 3
step_embed_dim = 16
[generator]
kind = "reference_guided"
[sampling]
steps = 2
[training]
batch_size = 32
epochs = 2
warmup_steps = 2
val_fraction = 0.0
[pose_training]
batch_size = 32
epochs = 1
val_fraction = 0.0
sample_stride = 4
"#;

fn json(text: &str) -> serde_json::Value {
    serde_json::from_str(text).unwrap_or_else(|e| panic!("not JSON ({e}): {text}"))
}

#[test]
fn collect_train_resume_evaluate_writes_a_complete_report() {
    let dir = Scratch::new();
    let config = dir.path("tiny.toml");
    std::fs::write(&config, TINY).unwrap();
    let data = dir.path("demos.mcap");
    let pose = dir.path("pose");
    let run = dir.path("run");
    ok(&[
        "collect",
        "--task",
        "plug-insert",
        "--episodes",
        "2",
        "--out",
        &data,
        "--config",
        &config,
    ]);
    ok(&[
        "train-pose",
        "--data",
        &data,
        "--out",
        &pose,
        "--config",
        &config,
    ]);
    // One epoch, stop with a checkpoint, then resume the second.
    ok(&[
        "train",
        "--config",
        &config,
        "--data",
        &data,
        "--pose",
        &pose,
        "--out",
        &run,
        "--stop-after",
        "1",
    ]);
    let summary = json(&ok(&[
        "train", "--data", &data, "--out", &run, "--resume", "--json",
    ]));
    assert_eq!(summary["outcome"], "finished", "{summary}");
    assert_eq!(summary["epochs"][0], 2, "{summary}");

    let report = json(&ok(&[
        "eval",
        "--run",
        &run,
        "--episodes",
        "1",
        "--seed",
        "100000",
        "--max-steps",
        "16",
        "--json",
    ]));
    assert_eq!(report["episodes"], 1);
    assert_eq!(report["seeds"][0], 100000);
    assert_eq!(report["task"], "plug-insert");
    assert_eq!(report["sampling_steps"], 2);
    assert_eq!(report["generator"], "reference_guided");
    assert_eq!(report["weights"], "ema");
    let rate = report["success_rate"].as_f64().unwrap();
    let (lo, hi) = (
        report["success_ci95"]["low"].as_f64().unwrap(),
        report["success_ci95"]["high"].as_f64().unwrap(),
    );
    assert!(
        (0.0..=1.0).contains(&rate) && lo <= rate && rate <= hi,
        "{report}"
    );
    // 16 steps at Ta = 8: two chunks, each timed in the encoders and the denoiser.
    assert_eq!(report["latency"]["chunks"], 2, "{report}");
    for part in ["encode", "denoise", "total"] {
        let median = report["latency"][part]["median_ms"].as_f64().unwrap();
        let p95 = report["latency"][part]["p95_ms"].as_f64().unwrap();
        assert!(median > 0.0 && p95 >= median, "{part}: {report}");
    }
    assert!(report["mean_attention_pose"].is_number(), "{report}");
    assert_eq!(report["per_episode"].as_array().unwrap().len(), 1);
    let files = report["files"].as_array().unwrap();
    assert_eq!(files.len(), 2);
    for f in files {
        assert!(Path::new(f.as_str().unwrap()).is_file(), "{f}");
    }

    // The same seed again gives the same episode.
    let again = json(&ok(&[
        "eval",
        "--run",
        &run,
        "--episodes",
        "1",
        "--seed",
        "100000",
        "--max-steps",
        "16",
        "--json",
        "--workers",
        "1",
    ]));
    assert_eq!(again["per_episode"], report["per_episode"]);

    // Bad inputs: zero steps, a missing run, a run whose config was swapped for another.
    let msg = fails(&["eval", "--run", &run, "--episodes", "1", "--steps", "0"]);
    assert!(msg.contains("--steps"), "{msg}");
    let msg = fails(&["eval", "--run", &dir.path("no-such-run"), "--episodes", "1"]);
    assert!(msg.contains("no-such-run"), "{msg}");
    let swapped = std::fs::read_to_string(Path::new(&run).join("config.toml"))
        .unwrap()
        .replace("down_dims = [16, 32]", "down_dims = [24, 48]");
    std::fs::write(Path::new(&run).join("config.toml"), swapped).unwrap();
    let msg = fails(&["eval", "--run", &run, "--episodes", "1"]);
    assert!(
        msg.contains("another config") && msg.contains("denoiser"),
        "{msg}"
    );
}

#[test]
fn ablation_file_with_an_unknown_key_fails_before_any_work() {
    let dir = Scratch::new();
    let file = dir.path("bad.toml");
    std::fs::write(
        &file,
        "name = \"x\"\ntasks = [\"plug-insert\"]\nseeds = [0]\n[data]\nepisodes = 1\n\
         [eval]\nepisodes = 1\nepisode_count = 3\n[[variant]]\nlabel = \"a\"\nconfig = \"a.toml\"\n",
    )
    .unwrap();
    let out = dir.path("out");
    let msg = fails(&["ablate", "--config", &file, "--out", &out]);
    assert!(msg.contains("episode_count"), "{msg}");
    assert!(
        !Path::new(&out).exists(),
        "nothing is written before the file is valid"
    );
}
