//! The research loop through the `poco` binary, on a tiny budget: collect demonstrations and
//! pose data in simulation, train the pose estimator, train a policy, stop, resume — and bad
//! input (damaged MCAP, unknown config keys, a checkpoint from another config) giving a clear
//! error and a non-zero exit, never a panic.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use poco_data::EpisodeWriter;
use poco_eval::testing::{TempDir, sane_episode};

fn poco() -> Command {
    Command::new(env!("CARGO_BIN_EXE_poco"))
}

fn run(args: &[&str]) -> Output {
    let out = poco().args(args).output().expect("run poco");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !stderr.contains("panicked"),
        "poco {args:?} panicked: {stderr}"
    );
    out
}

fn run_ok(args: &[&str]) -> String {
    let out = run(args);
    assert!(
        out.status.success(),
        "poco {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).to_string()
}

/// Runs and expects failure; returns stderr.
fn run_err(args: &[&str]) -> String {
    let out = run(args);
    assert!(!out.status.success(), "poco {args:?} should have failed");
    String::from_utf8_lossy(&out.stderr).to_string()
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// DP3 in miniature on 8-point clouds: trains in well under a second per epoch.
const TINY_DP3: &str = r#"
name = "tiny-dp3"
[point_cloud]
points = 8
out_dim = 16
widths = [8, 16]
[tactile]
encoder = "none"
[fusion]
kind = "none"
[state]
hidden = 16
out_dim = 16
[denoiser]
down_dims = [16, 32]
kernel_size = 3
step_embed_dim = 16
[generator]
kind = "ddim"
[generator.objective]
prediction = "sample"
[training]
batch_size = 8
epochs = 2
warmup_steps = 3
val_fraction = 0.3
val_every = 1
checkpoint_every = 1
"#;

/// Options of a silent, fresh, unsharded-by-default training run of `config` on `data` into
/// `out`; tests override what they vary with struct-update syntax.
fn train_options(
    config: Option<poco_eval::PolicyConfig>,
    data: &Path,
    out: &Path,
) -> poco_eval::train::TrainOptions {
    poco_eval::train::TrainOptions {
        config,
        data: data.to_path_buf(),
        pose: None,
        out: out.to_path_buf(),
        resume: false,
        epochs: None,
        stop_after: None,
        progress: poco_eval::progress::ProgressMode::Silent,
        interrupt: None,
        shards: None,
        inject_nonfinite_loss: Vec::new(),
    }
}

fn write_config(dir: &Path, name: &str, text: &str) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, text).expect("write config");
    path
}

fn write_sane_episodes(path: &Path, count: u64, len: usize, points: usize) {
    let mut writer = EpisodeWriter::create(path).expect("create");
    for seed in 0..count {
        writer
            .write_episode(&sane_episode(seed, len, points))
            .expect("write");
    }
    writer.finish().expect("finish");
}

/// A scratch directory holding four 24-step sane episodes (`demo.mcap`, 8 points) and the
/// parsed [`TINY_DP3`] config: the set-up of most training tests here.
fn tiny_dp3_setup(name: &str) -> (TempDir, PathBuf, poco_eval::PolicyConfig) {
    let dir = TempDir::new(name);
    let data = dir.path().join("demo.mcap");
    write_sane_episodes(&data, 4, 24, 8);
    let config = poco_eval::PolicyConfig::from_toml_str(TINY_DP3).unwrap();
    (dir, data, config)
}

fn checkpoint_files(run: &Path) -> Vec<(String, Vec<u8>)> {
    let latest = std::fs::read_to_string(run.join("checkpoints/latest")).expect("latest");
    let dir = run.join("checkpoints").join(latest.trim());
    let mut out = Vec::new();
    for name in [
        "weights.safetensors",
        "ema.safetensors",
        "optimizer.safetensors",
    ] {
        out.push((
            name.to_string(),
            std::fs::read(dir.join(name)).expect("read checkpoint"),
        ));
    }
    out
}

#[test]
fn stop_and_resume_gives_the_weights_of_a_straight_run_bit_for_bit() {
    let dir = TempDir::new("e2e-resume");
    let data = dir.path().join("demo.mcap");
    write_sane_episodes(&data, 4, 24, 8);
    let config = write_config(dir.path(), "tiny.toml", TINY_DP3);
    let straight = dir.path().join("straight");
    let resumed = dir.path().join("resumed");
    let common = ["train", "--config", s(&config), "--data", s(&data)];
    run_ok(&[&common[..], &["--out", s(&straight)]].concat());
    run_ok(&[&common[..], &["--out", s(&resumed), "--stop-after", "1"]].concat());
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(resumed.join("summary.json")).unwrap())
            .unwrap();
    assert_eq!(summary["outcome"], "stopped");
    assert_eq!(summary["epochs"][0], 1);
    // Resume without --config: the run's own.
    let out = run_ok(&[
        "train",
        "--data",
        s(&data),
        "--out",
        s(&resumed),
        "--resume",
        "--json",
    ]);
    let summary: serde_json::Value = serde_json::from_str(&out).expect("summary JSON");
    assert_eq!(summary["outcome"], "finished");
    assert_eq!(summary["epochs"][0], 2);
    for ((name, a), (_, b)) in checkpoint_files(&straight)
        .iter()
        .zip(checkpoint_files(&resumed))
    {
        assert!(
            *a == b,
            "{name} differs between the straight and the resumed run"
        );
    }
    // Metrics: one line per epoch, loss curve and summary written.
    let metrics = std::fs::read_to_string(resumed.join("metrics.jsonl")).unwrap();
    assert_eq!(metrics.lines().count(), 2, "{metrics}");
    for line in metrics.lines() {
        let m: serde_json::Value = serde_json::from_str(line).unwrap();
        for key in ["epoch", "step", "train_loss", "val_loss", "lr", "elapsed_s"] {
            assert!(m.get(key).is_some(), "metrics line lacks {key}: {line}");
        }
    }
    let png = std::fs::read(resumed.join("loss.png")).unwrap();
    assert_eq!(&png[..4], b"\x89PNG");
}

#[test]
fn collect_train_pose_train_and_resume_in_simulation() {
    let dir = TempDir::new("e2e-sim");
    let demos = dir.path().join("plug.mcap");
    let poses = dir.path().join("pose.mcap");
    let out = run_ok(&[
        "collect",
        "--task",
        "plug-insert",
        "--episodes",
        "2",
        "--out",
        s(&demos),
        "--points",
        "32",
        "--tactile-size",
        "16",
        "--no-cameras",
        "--json",
    ]);
    let report: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(report["kept"], 2, "{out}");
    let out = run_ok(&["inspect", s(&demos), "--json"]);
    let summary: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(
        summary["episodes"].as_array().map(|e| e.len()),
        Some(2),
        "{out}"
    );
    run_ok(&[
        "collect-pose",
        "--task",
        "plug-insert",
        "--sequences",
        "2",
        "--seconds",
        "4",
        "--out",
        s(&poses),
        "--tactile-size",
        "16",
    ]);
    let tiny = r#"
name = "tiny-pocodp3"
[point_cloud]
points = 32
out_dim = 16
widths = [8, 16]
[tactile]
image_size = 16
resnet_width = 8
feature_dim = 16
marker_widths = [8, 16]
pose_head_hidden = 16
[state]
hidden = 16
out_dim = 16
[denoiser]
down_dims = [16, 32]
kernel_size = 3
step_embed_dim = 16
[training]
batch_size = 16
epochs = 2
warmup_steps = 2
val_fraction = 0.0
checkpoint_every = 1
[pose_training]
batch_size = 16
epochs = 1
val_fraction = 0.0
"#;
    let config = write_config(dir.path(), "tiny.toml", tiny);
    let pose_dir = dir.path().join("pose");
    let out = run_ok(&[
        "train-pose",
        "--data",
        s(&poses),
        "--out",
        s(&pose_dir),
        "--config",
        s(&config),
        "--json",
    ]);
    let report: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!(
        report["errors"]["translation_mm_mean"].as_f64().is_some(),
        "{out}"
    );
    assert!(
        report["errors"]["rotation_deg_mean"].as_f64().is_some(),
        "{out}"
    );
    let run_dir = dir.path().join("run");
    run_ok(&[
        "train",
        "--config",
        s(&config),
        "--data",
        s(&demos),
        "--pose",
        s(&pose_dir),
        "--out",
        s(&run_dir),
        "--stop-after",
        "1",
    ]);
    assert!(run_dir.join("pose/pose_estimator.safetensors").is_file());
    let out = run_ok(&[
        "train",
        "--data",
        s(&demos),
        "--out",
        s(&run_dir),
        "--resume",
        "--json",
    ]);
    let summary: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(summary["outcome"], "finished");
    for key in [
        "final_train_loss",
        "samples_per_second",
        "parameters",
        "checkpoint",
        "steps",
    ] {
        assert!(summary.get(key).is_some(), "summary lacks {key}: {out}");
    }
    // The run loads for inference (EMA weights) and predicts a chunk from a recorded step.
    let mut policy = poco_eval::Policy::load(&run_dir).expect("load the run");
    let episode = poco_data::EpisodeReader::open(&demos)
        .unwrap()
        .next()
        .unwrap()
        .unwrap();
    let history = [episode.steps[0].observation.clone()];
    let p = policy
        .predict(&history, None, &mut poco_tensor::Rng::new(0))
        .expect("predict");
    assert_eq!(p.executed.len(), 8);
    assert!(
        p.executed
            .iter()
            .all(|a| a.to_vector().iter().all(|v| v.is_finite()))
    );
}

#[test]
fn truncated_and_bit_flipped_mcap_are_clear_errors() {
    let dir = TempDir::new("e2e-damaged");
    let good = dir.path().join("good.mcap");
    write_sane_episodes(&good, 3, 20, 8);
    let bytes = std::fs::read(&good).unwrap();
    let config = write_config(dir.path(), "tiny.toml", TINY_DP3);

    let truncated = dir.path().join("truncated.mcap");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    let flipped = dir.path().join("flipped.mcap");
    let mut damaged = bytes.clone();
    let at = damaged.len() / 3;
    damaged[at] ^= 0x5a;
    std::fs::write(&flipped, &damaged).unwrap();

    for file in [&truncated, &flipped] {
        let e = run_err(&["inspect", s(file)]);
        assert!(e.contains(s(file)), "the message names the file: {e}");
        let run_dir = dir.path().join("never");
        let e = run_err(&[
            "train",
            "--config",
            s(&config),
            "--data",
            s(file),
            "--out",
            s(&run_dir),
        ]);
        assert!(e.contains(s(file)), "the message names the file: {e}");
        assert!(
            !run_dir.join("run.json").exists(),
            "no run started on bad data"
        );
    }
    let e = run_err(&["inspect", s(&dir.path().join("missing.mcap"))]);
    assert!(e.contains("missing.mcap"), "{e}");
}

#[test]
fn unknown_config_key_fails_before_any_work() {
    let dir = TempDir::new("e2e-config");
    let data = dir.path().join("demo.mcap");
    write_sane_episodes(&data, 2, 20, 8);
    let bad = write_config(
        dir.path(),
        "bad.toml",
        &TINY_DP3.replace("[training]\n", "[training]\nlearning_rate = 0.1\n"),
    );
    let run_dir = dir.path().join("run");
    let e = run_err(&[
        "train",
        "--config",
        s(&bad),
        "--data",
        s(&data),
        "--out",
        s(&run_dir),
    ]);
    assert!(e.contains("training.learning_rate"), "{e}");
    assert!(e.contains("bad.toml"), "{e}");
    assert!(!run_dir.exists(), "nothing written");
    let nan = write_config(
        dir.path(),
        "nan.toml",
        &TINY_DP3.replace("[training]\n", "[training]\nlr = nan\n"),
    );
    let e = run_err(&[
        "train",
        "--config",
        s(&nan),
        "--data",
        s(&data),
        "--out",
        s(&run_dir),
    ]);
    assert!(e.contains("training.lr"), "{e}");
}

#[test]
fn checkpoint_from_another_config_is_refused() {
    let dir = TempDir::new("e2e-other-config");
    let data = dir.path().join("demo.mcap");
    write_sane_episodes(&data, 3, 20, 8);
    let config = write_config(dir.path(), "tiny.toml", TINY_DP3);
    let run_dir = dir.path().join("run");
    run_ok(&[
        "train",
        "--config",
        s(&config),
        "--data",
        s(&data),
        "--out",
        s(&run_dir),
        "--stop-after",
        "1",
    ]);
    let other = write_config(
        dir.path(),
        "other.toml",
        &TINY_DP3.replace("down_dims = [16, 32]", "down_dims = [16, 32, 64]"),
    );
    let e = run_err(&[
        "train",
        "--config",
        s(&other),
        "--data",
        s(&data),
        "--out",
        s(&run_dir),
        "--resume",
    ]);
    assert!(e.contains("another config"), "{e}");
    assert!(e.contains("denoiser"), "names the differing section: {e}");
    // Starting a new run over an existing one is refused too.
    let e = run_err(&[
        "train",
        "--config",
        s(&config),
        "--data",
        s(&data),
        "--out",
        s(&run_dir),
    ]);
    assert!(e.contains("--resume"), "{e}");
    // A checkpoint whose tensors belong to another architecture is refused by name and shape.
    let latest = std::fs::read_to_string(run_dir.join("checkpoints/latest")).unwrap();
    let ckpt = run_dir.join("checkpoints").join(latest.trim());
    let other_run = dir.path().join("other-run");
    run_ok(&[
        "train",
        "--config",
        s(&other),
        "--data",
        s(&data),
        "--out",
        s(&other_run),
        "--stop-after",
        "1",
    ]);
    let latest = std::fs::read_to_string(other_run.join("checkpoints/latest")).unwrap();
    let other_ckpt = other_run.join("checkpoints").join(latest.trim());
    std::fs::copy(
        other_ckpt.join("ema.safetensors"),
        ckpt.join("ema.safetensors"),
    )
    .unwrap();
    let e = match poco_eval::Policy::load(&run_dir) {
        Ok(_) => panic!("a foreign checkpoint loaded"),
        Err(e) => e.to_string(),
    };
    // The checkpoint's checksums catch the swapped file first ...
    assert!(
        e.contains("ema.safetensors") && e.contains("checksum"),
        "{e}"
    );
    // ... and without them (checkpoints written before them) its names and shapes do.
    std::fs::remove_file(ckpt.join("checksums.json")).unwrap();
    let e = match poco_eval::Policy::load(&run_dir) {
        Ok(_) => panic!("a foreign checkpoint loaded"),
        Err(e) => e.to_string(),
    };
    assert!(e.contains("does not fit this policy"), "{e}");
}

#[test]
fn interruption_mid_epoch_then_resume_gives_the_weights_of_a_straight_run() {
    use std::sync::Arc;
    use std::sync::atomic::AtomicBool;

    use poco_eval::train::{TrainOptions, TrainOutcome, train};

    let (dir, data, config) = tiny_dp3_setup("e2e-interrupt");
    // Unsharded and data-parallel (2 shards) runs both resume bit for bit.
    for shards in [1, 2] {
        let options = |out: &Path, resume: bool, interrupt: Option<Arc<AtomicBool>>| TrainOptions {
            resume,
            interrupt,
            shards: Some(shards),
            inject_nonfinite_loss: Vec::new(),
            ..train_options(Some(config.clone()), &data, out)
        };
        let straight = dir.path().join(format!("straight-{shards}"));
        train(&options(&straight, false, None)).unwrap();
        // A flag already set stops after the first optimiser step, in the middle of epoch 1.
        let resumed = dir.path().join(format!("resumed-{shards}"));
        let flag = Arc::new(AtomicBool::new(true));
        let first = train(&options(&resumed, false, Some(flag))).unwrap();
        assert_eq!(first.outcome, TrainOutcome::Interrupted);
        assert_eq!(first.steps[0], 1);
        assert_eq!(first.epochs[0], 0, "interrupted inside the first epoch");
        let rest = train(&options(&resumed, true, None)).unwrap();
        assert_eq!(rest.outcome, TrainOutcome::Finished);
        for ((name, a), (_, b)) in checkpoint_files(&straight)
            .iter()
            .zip(checkpoint_files(&resumed))
        {
            assert!(
                *a == b,
                "{name} differs after a mid-epoch interruption and resume ({shards} shards)"
            );
        }
        assert_eq!(rest.shards, shards);
    }
}

#[test]
fn an_interruption_after_an_epochs_last_batch_checkpoints_the_whole_epoch() {
    use std::sync::Arc;
    use std::sync::atomic::AtomicBool;

    use poco_eval::train::{TrainOptions, TrainOutcome, train};

    let dir = TempDir::new("e2e-interrupt-last");
    let data = dir.path().join("demo.mcap");
    write_sane_episodes(&data, 4, 24, 8);
    // One batch per epoch: the first step is also the epoch's last.
    let config = poco_eval::PolicyConfig::from_toml_str(
        &TINY_DP3.replace("batch_size = 8", "batch_size = 4096"),
    )
    .unwrap();
    let options = |out: &Path, resume: bool, interrupt: Option<Arc<AtomicBool>>| TrainOptions {
        resume,
        interrupt,
        ..train_options(Some(config.clone()), &data, out)
    };
    let straight = dir.path().join("straight");
    train(&options(&straight, false, None)).unwrap();
    let resumed = dir.path().join("resumed");
    let first = train(&options(
        &resumed,
        false,
        Some(Arc::new(AtomicBool::new(true))),
    ))
    .unwrap();
    assert_eq!(first.outcome, TrainOutcome::Interrupted);
    assert_eq!(
        (first.steps[0], first.epochs[0]),
        (1, 1),
        "the epoch is complete"
    );
    let rest = train(&options(&resumed, true, None)).unwrap();
    assert_eq!(rest.outcome, TrainOutcome::Finished);
    assert_eq!(rest.steps[0], 2, "the resume trained the second epoch");
    for ((name, a), (_, b)) in checkpoint_files(&straight)
        .iter()
        .zip(checkpoint_files(&resumed))
    {
        assert!(*a == b, "{name} differs after an end-of-epoch interruption");
    }
}

#[test]
fn a_run_directory_in_use_is_refused_and_a_refused_new_run_leaves_nothing() {
    use poco_eval::train::{RunLock, train};

    let (dir, data, config) = tiny_dp3_setup("e2e-lock");
    let options =
        |out: &Path, config: Option<poco_eval::PolicyConfig>| train_options(config, &data, out);
    let run = dir.path().join("run");
    let held = RunLock::acquire(&run).unwrap();
    let err = train(&options(&run, Some(config.clone())))
        .unwrap_err()
        .to_string();
    assert!(err.contains("in use by another poco process"), "{err}");
    assert!(!run.join("run.json").exists(), "nothing was written");
    drop(held);
    train(&options(&run, Some(config))).unwrap();
    // A new run refused for its config does not leave an empty directory behind.
    let refused = dir.path().join("refused");
    assert!(train(&options(&refused, None)).is_err());
    assert!(!refused.exists());
}

#[cfg(unix)]
#[test]
fn ctrl_c_writes_a_checkpoint_and_exits_130() {
    interrupt_by_signal("INT");
}

/// SIGTERM is what `timeout`, Docker and Slurm send: it saves like Ctrl-C.
#[cfg(unix)]
#[test]
fn sigterm_writes_a_checkpoint_and_exits_130() {
    interrupt_by_signal("TERM");
}

#[cfg(unix)]
fn interrupt_by_signal(signal: &str) {
    let dir = TempDir::new(&format!("e2e-sig{signal}"));
    let data = dir.path().join("demo.mcap");
    write_sane_episodes(&data, 4, 24, 8);
    let config = write_config(
        dir.path(),
        "long.toml",
        &TINY_DP3.replace("epochs = 2", "epochs = 100000"),
    );
    let run_dir = dir.path().join("run");
    let child = poco()
        .args([
            "train",
            "--config",
            s(&config),
            "--data",
            s(&data),
            "--out",
            s(&run_dir),
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("spawn poco train");
    // Wait for the first epoch's metrics line, then interrupt.
    let metrics = run_dir.join("metrics.jsonl");
    let started = std::time::Instant::now();
    while std::fs::read_to_string(&metrics).map_or(true, |t| t.is_empty()) {
        assert!(
            started.elapsed().as_secs() < 120,
            "training never finished an epoch"
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let status = Command::new("kill")
        .args([&format!("-{signal}"), &child.id().to_string()])
        .status()
        .expect("run kill");
    assert!(status.success());
    let out = child.wait_with_output().expect("wait");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(
        stderr.contains("--resume"),
        "tells how to continue: {stderr}"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run_dir.join("summary.json")).unwrap())
            .unwrap();
    assert_eq!(summary["outcome"], "interrupted");
    let out = run_ok(&[
        "train",
        "--data",
        s(&data),
        "--out",
        s(&run_dir),
        "--resume",
        "--stop-after",
        "1",
        "--json",
    ]);
    let resumed: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!(resumed["steps"][0].as_u64() > summary["steps"][0].as_u64());
}

#[test]
fn resume_refuses_another_config_or_data_and_records_an_extension() {
    use poco_eval::train::{TrainOptions, TrainOutcome, train};

    let (dir, data, config) = tiny_dp3_setup("e2e-resume-changes");
    let run = dir.path().join("run");
    train(&train_options(Some(config.clone()), &data, &run)).unwrap();
    let resume = |config: Option<poco_eval::PolicyConfig>, data: &Path| TrainOptions {
        resume: true,
        ..train_options(config, data, &run)
    };
    // Another learning rate would silently change the run.
    let mut other = config.clone();
    other.training.lr *= 10.0;
    let e = train(&resume(Some(other), &data)).unwrap_err().to_string();
    assert!(e.contains("training.lr") && e.contains("--epochs"), "{e}");
    // Other demonstrations too (a copy at another path is another file as far as the run knows).
    let copy = dir.path().join("copy.mcap");
    std::fs::copy(&data, &copy).unwrap();
    let e = train(&resume(Some(config.clone()), &copy))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("copy.mcap") && e.contains("was trained on"),
        "{e}"
    );
    // The same config resumes (a finished run has nothing left to do) ...
    let same = train(&resume(Some(config.clone()), &data)).unwrap();
    assert_eq!(same.outcome, TrainOutcome::Finished);
    // ... and `--epochs` extends the run, recorded in its config.toml.
    let longer = train(&TrainOptions {
        epochs: Some(3),
        ..resume(None, &data)
    })
    .unwrap();
    assert_eq!(longer.epochs[1], 3);
    let saved = poco_eval::PolicyConfig::from_file(run.join("config.toml")).unwrap();
    assert_eq!(saved.training.epochs, 3);
}

#[test]
fn a_run_without_a_checkpoint_starts_over_on_resume_and_dead_writers_temporaries_are_swept() {
    use poco_eval::train::train;

    let (dir, data, config) = tiny_dp3_setup("e2e-restart");
    let straight = dir.path().join("straight");
    train(&train_options(Some(config.clone()), &data, &straight)).unwrap();
    // A run killed before its first checkpoint: config.toml and run.json, no checkpoint, and
    // what a process killed mid-save leaves (a staged checkpoint directory, a staged file).
    let run = dir.path().join("run");
    train(&train_options(Some(config.clone()), &data, &run)).unwrap();
    for entry in std::fs::read_dir(run.join("checkpoints")).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            std::fs::remove_dir_all(&path).unwrap();
        } else {
            std::fs::remove_file(&path).unwrap();
        }
    }
    let mut child = std::process::Command::new("true").spawn().unwrap();
    let dead = child.id();
    child.wait().unwrap();
    let staged = run
        .join("checkpoints")
        .join(format!(".step-0000000004.tmp-{dead}"));
    std::fs::create_dir_all(&staged).unwrap();
    std::fs::write(staged.join("weights.safetensors"), b"half").unwrap();
    let staged_file = run.join(format!("config.toml.tmp-{dead}"));
    std::fs::write(&staged_file, b"half").unwrap();
    // A new run into it says what to do; `--resume` starts it over.
    let e = train(&train_options(Some(config.clone()), &data, &run))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("before its first checkpoint") && e.contains("--resume"),
        "{e}"
    );
    let again = train(&poco_eval::train::TrainOptions {
        resume: true,
        ..train_options(None, &data, &run)
    })
    .unwrap();
    assert_eq!(again.outcome, poco_eval::train::TrainOutcome::Finished);
    assert!(!staged.exists() && !staged_file.exists());
    for ((name, a), (_, b)) in checkpoint_files(&straight)
        .iter()
        .zip(checkpoint_files(&run))
    {
        assert!(
            *a == b,
            "{name}: the restarted run differs from a straight one"
        );
    }
}

#[test]
fn kill_9_at_random_moments_then_resume_always_ends_with_the_straight_runs_weights() {
    let dir = TempDir::new("e2e-kill9");
    let data = dir.path().join("demo.mcap");
    write_sane_episodes(&data, 4, 24, 8);
    let config = write_config(
        dir.path(),
        "six.toml",
        &TINY_DP3.replace("epochs = 2", "epochs = 6"),
    );
    let train_args = |out: &Path| -> Vec<String> {
        [
            "train",
            "--config",
            s(&config),
            "--data",
            s(&data),
            "--out",
            s(out),
            "--resume",
        ]
        .iter()
        .map(|a| a.to_string())
        .collect()
    };
    // The uninterrupted run, timed: kills land anywhere in 0 … 1.3× its wall time.
    let straight = dir.path().join("straight");
    let started = std::time::Instant::now();
    let args = train_args(&straight);
    run_ok(&args.iter().map(String::as_str).collect::<Vec<_>>());
    let span_us = (started.elapsed().as_micros() as u64 * 13 / 10).max(1);
    let mut state = 0x5eed_u64;
    let mut next = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        state >> 33
    };
    let (mut kills, mut cycles) = (0usize, 0usize);
    while kills < 20 {
        let run = dir.path().join(format!("killed-{cycles}"));
        let mut attempts = 0;
        loop {
            attempts += 1;
            assert!(attempts < 200, "cycle {cycles} never finished");
            let mut child = poco()
                .args(train_args(&run))
                .stdout(std::process::Stdio::null())
                .stderr(std::process::Stdio::piped())
                .spawn()
                .expect("spawn poco train");
            std::thread::sleep(std::time::Duration::from_micros(next() % span_us));
            if child.try_wait().expect("try_wait").is_none() {
                child.kill().expect("kill -9");
                child.wait().expect("reap");
                kills += 1;
                continue;
            }
            let out = child.wait_with_output().expect("wait");
            let stderr = String::from_utf8_lossy(&out.stderr);
            assert!(
                out.status.success() && !stderr.contains("panicked"),
                "after {kills} kills, `train --resume` failed: {stderr}"
            );
            break;
        }
        for ((name, a), (_, b)) in checkpoint_files(&straight)
            .iter()
            .zip(checkpoint_files(&run))
        {
            assert!(*a == b, "{name} differs after kills in cycle {cycles}");
        }
        // Nothing a killed save staged is left behind.
        let staged: Vec<_> = std::fs::read_dir(run.join("checkpoints"))
            .unwrap()
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().to_string())
            .filter(|n| n.contains(".tmp"))
            .collect();
        assert!(staged.is_empty(), "{staged:?}");
        cycles += 1;
    }
    println!("{kills} kills over {cycles} runs, every one resumed to the straight run's weights");
}

#[test]
fn a_diverging_run_stops_naming_the_step_and_batch_and_writes_no_bad_checkpoint() {
    use poco_eval::train::train;

    let dir = TempDir::new("e2e-diverge");
    let data = dir.path().join("demo.mcap");
    write_sane_episodes(&data, 4, 24, 8);
    // A learning rate of 1e30 blows the weights up within the first epoch: training stops
    // with the step and the offending batch's episodes, before any checkpoint of bad weights.
    let mut wild = poco_eval::PolicyConfig::from_toml_str(TINY_DP3).unwrap();
    wild.training.lr = 1e30;
    wild.training.warmup_steps = 0;
    let run = dir.path().join("wild");
    let e = train(&train_options(Some(wild), &data, &run))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("training diverged at epoch 0, step")
            && e.contains("recorded with seeds")
            && e.contains("last checkpoint is the last good state"),
        "{e}"
    );
    assert!(!run.join("checkpoints/latest").exists());
}

#[test]
fn a_tampered_state_json_is_refused_on_resume() {
    use poco_eval::train::{TrainOptions, train};

    let (dir, data, config) = tiny_dp3_setup("e2e-state");
    let run = dir.path().join("run");
    train(&TrainOptions {
        stop_after: Some(1),
        ..train_options(Some(config), &data, &run)
    })
    .unwrap();
    let latest = std::fs::read_to_string(run.join("checkpoints/latest")).unwrap();
    let state_file = run
        .join("checkpoints")
        .join(latest.trim())
        .join("state.json");
    let original = std::fs::read_to_string(&state_file).unwrap();
    let mut state: serde_json::Value = serde_json::from_str(&original).unwrap();
    let resume = || {
        train(&TrainOptions {
            resume: true,
            ..train_options(None, &data, &run)
        })
    };
    // An epoch count that the step does not match (a hand-edited 1e15): the checkpoint's
    // checksum catches the edit ...
    state["epoch"] = serde_json::json!(1_000_000_000_000_000u64);
    std::fs::write(&state_file, state.to_string()).unwrap();
    let e = resume().unwrap_err().to_string();
    assert!(e.contains("state.json") && e.contains("checksum"), "{e}");
    // ... and without checksums (checkpoints written before them) the counters do.
    std::fs::remove_file(state_file.with_file_name("checksums.json")).unwrap();
    let e = resume().unwrap_err().to_string();
    assert!(
        e.contains("state.json") && e.contains("do not fit this run"),
        "{e}"
    );
    // More epochs done than planned: consistent counters, but beyond the plan.
    let mut state: serde_json::Value = serde_json::from_str(&original).unwrap();
    let per_epoch = state["step"].as_u64().unwrap();
    state["epoch"] = serde_json::json!(5);
    state["step"] = serde_json::json!(5 * per_epoch);
    std::fs::write(&state_file, state.to_string()).unwrap();
    let e = resume().unwrap_err().to_string();
    assert!(e.contains("more than the 2 planned"), "{e}");
    // The untouched state resumes.
    std::fs::write(&state_file, &original).unwrap();
    resume().unwrap();
}

#[test]
fn a_damaged_newest_checkpoint_is_refused_by_eval_and_resume_falls_back_to_an_older_one() {
    use poco_eval::train::{TrainOptions, train};

    let dir = TempDir::new("e2e-damaged");
    let data = dir.path().join("demo.mcap");
    write_sane_episodes(&data, 4, 24, 8);
    let config =
        poco_eval::PolicyConfig::from_toml_str(&TINY_DP3.replace("epochs = 2", "epochs = 4"))
            .unwrap();
    let straight = dir.path().join("straight");
    train(&train_options(Some(config.clone()), &data, &straight)).unwrap();
    // Only the newest `keep_last` (2) and the best by validation loss are kept.
    let kept = std::fs::read_dir(straight.join("checkpoints"))
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .file_name()
                .to_string_lossy()
                .starts_with("step-")
        })
        .count();
    assert!((2..=3).contains(&kept), "{kept} checkpoints kept");
    // Three epochs, then one byte of the newest checkpoint's weights flipped.
    let run = dir.path().join("run");
    train(&TrainOptions {
        stop_after: Some(3),
        ..train_options(Some(config.clone()), &data, &run)
    })
    .unwrap();
    let latest = std::fs::read_to_string(run.join("checkpoints/latest")).unwrap();
    let weights = run
        .join("checkpoints")
        .join(latest.trim())
        .join("weights.safetensors");
    let mut bytes = std::fs::read(&weights).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 0x40;
    std::fs::write(&weights, &bytes).unwrap();
    let e = poco_eval::Policy::load_with(&run, poco_eval::policy::WeightsChoice::Live)
        .err()
        .expect("a damaged checkpoint is refused")
        .to_string();
    assert!(
        e.contains("weights.safetensors") && e.contains("checksum"),
        "{e}"
    );
    // Resume continues from the kept checkpoint before it and ends where a straight run ends.
    let rest = train(&TrainOptions {
        resume: true,
        ..train_options(None, &data, &run)
    })
    .unwrap();
    assert_eq!(rest.outcome, poco_eval::train::TrainOutcome::Finished);
    for ((name, a), (_, b)) in checkpoint_files(&straight)
        .iter()
        .zip(checkpoint_files(&run))
    {
        assert!(*a == b, "{name} differs after the fallback");
    }
}

/// A tmpfs of `bytes` mounted at `dir` for the life of the guard (needs the right to mount:
/// root in a container; `None` where mounting is not possible).
struct SmallDisk(PathBuf);

impl SmallDisk {
    fn mount(dir: &Path, bytes: u64) -> Option<SmallDisk> {
        std::fs::create_dir_all(dir).ok()?;
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={bytes}"), "tmpfs"])
            .arg(dir)
            .stderr(std::process::Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        ok.then(|| SmallDisk(dir.to_path_buf()))
    }
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

/// Bytes of every file under `dir`.
fn bytes_under(dir: &Path) -> u64 {
    std::fs::read_dir(dir)
        .map(|entries| {
            entries
                .flatten()
                .map(|e| {
                    let p = e.path();
                    if p.is_dir() {
                        bytes_under(&p)
                    } else {
                        e.metadata().map_or(0, |m| m.len())
                    }
                })
                .sum()
        })
        .unwrap_or(0)
}

#[test]
fn a_full_disk_fails_the_save_clearly_and_leaves_the_previous_checkpoint_intact() {
    use poco_eval::train::{TrainOptions, train};

    let (dir, data, config) = tiny_dp3_setup("e2e-full-disk");
    // How much one epoch's run takes, measured on the ordinary disk.
    let probe = dir.path().join("probe");
    let one_epoch = |out: &Path| TrainOptions {
        stop_after: Some(1),
        ..train_options(Some(config.clone()), &data, out)
    };
    train(&one_epoch(&probe)).unwrap();
    let used = bytes_under(&probe);
    // A disk with room for that and a third more: the next checkpoint cannot be written.
    let mount_point = dir.path().join("small");
    let Some(_disk) = SmallDisk::mount(&mount_point, used + used / 3) else {
        println!("skipped: this machine does not allow mounting a tmpfs");
        return;
    };
    let run = mount_point.join("run");
    train(&one_epoch(&run)).unwrap();
    let before = checkpoint_files(&run);
    let e = train(&TrainOptions {
        resume: true,
        ..train_options(None, &data, &run)
    })
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("No space left") && e.contains(run.to_str().unwrap()),
        "{e}"
    );
    // The newest complete checkpoint is the one before, byte for byte, and still loads.
    assert!(checkpoint_files(&run) == before);
    poco_eval::Policy::load(&run).unwrap();
}

#[test]
fn non_finite_batches_are_skipped_and_counted_up_to_the_limit() {
    use poco_eval::train::{TrainOptions, TrainOutcome, train};

    let (dir, data, config) = tiny_dp3_setup("e2e-skip");
    let with_limit = |limit: u64| {
        let mut c = config.clone();
        c.training.skip_nonfinite_batches = limit;
        c
    };
    // Two poisoned steps, two skips allowed: the run finishes every planned step and counts
    // both skips in the summary, the metrics and the checkpoint state.
    let run = dir.path().join("skip2");
    let summary = train(&TrainOptions {
        inject_nonfinite_loss: vec![1, 3],
        ..train_options(Some(with_limit(2)), &data, &run)
    })
    .unwrap();
    assert_eq!(summary.outcome, TrainOutcome::Finished);
    assert_eq!(summary.steps[0], summary.steps[1]);
    assert_eq!(summary.skipped_batches, 2);
    let metrics = std::fs::read_to_string(run.join("metrics.jsonl")).unwrap();
    let per_epoch: u64 = metrics
        .lines()
        .map(|l| {
            let row: serde_json::Value = serde_json::from_str(l).unwrap();
            row.get("skipped_batches")
                .map_or(0, |v| v.as_u64().unwrap())
        })
        .sum();
    assert_eq!(per_epoch, 2);
    let latest = std::fs::read_to_string(run.join("checkpoints/latest")).unwrap();
    let state: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(
            run.join("checkpoints")
                .join(latest.trim())
                .join("state.json"),
        )
        .unwrap(),
    )
    .unwrap();
    assert_eq!(state["skipped_batches"], 2);

    // The same poisoned steps with one skip allowed: the second one stops the run, naming the
    // step and the limit; with the default (no skips) the first one does.
    for (limit, step) in [(1, 3), (0, 1)] {
        let run = dir.path().join(format!("skip-limit-{limit}"));
        let e = train(&TrainOptions {
            inject_nonfinite_loss: vec![1, 3],
            ..train_options(Some(with_limit(limit)), &data, &run)
        })
        .unwrap_err()
        .to_string();
        assert!(e.contains(&format!("step {step}: loss is NaN")), "{e}");
        assert_eq!(
            e.contains("after skipping 1 batches, the limit of training.skip_nonfinite_batches"),
            limit == 1,
            "{e}"
        );
    }

    // A skipped batch applies nothing: with every step poisoned (and skipped), neither the
    // weights nor their moving average move — the EMA still equals the weights it started
    // from, bit for bit (any update would separate the two).
    let planned = summary.steps[1];
    let skipped = dir.path().join("skip-all");
    let all = train(&TrainOptions {
        inject_nonfinite_loss: (0..planned).collect(),
        ..train_options(Some(with_limit(planned)), &data, &skipped)
    })
    .unwrap();
    assert_eq!(all.skipped_batches, planned);
    assert_eq!(all.final_train_loss, None);
    // The tensors the two files share (the EMA keeps the trainable parameters), by name.
    let differing = |run: &Path| {
        let latest = std::fs::read_to_string(run.join("checkpoints/latest")).unwrap();
        let dir = run.join("checkpoints").join(latest.trim());
        let weights = poco_tensor::load_tensors(dir.join("weights.safetensors")).unwrap();
        let ema = poco_tensor::load_tensors(dir.join("ema.safetensors")).unwrap();
        let mut shared = 0;
        let mut differ = Vec::new();
        for (name, w) in &weights {
            if let Some((_, e)) = ema.iter().find(|(n, _)| n == name) {
                shared += 1;
                if !w.bit_eq(e) {
                    differ.push(name.clone());
                }
            }
        }
        assert!(shared > 0, "no tensor of {} in both files", dir.display());
        differ
    };
    let moved = differing(&skipped);
    assert!(moved.is_empty(), "weights and EMA differ in {moved:?}");
    assert!(
        !differing(&run).is_empty(),
        "a run that updates moves its EMA apart"
    );
}
