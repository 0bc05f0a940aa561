//! `poco import zarr` end to end: a store written by the Python `zarr` package in DP3's layout
//! (bench/interop/write_dp3_zarr.py) is imported, `poco inspect` shows it, and `poco train`
//! trains a DP3 config on it; malformed input exits non-zero with the array named.
//!
//! Python comes from `poco_data::testing::interop_python` (docs/data.md, "Interop tests"): a
//! missing interpreter or package fails the test; only `POCO_SKIP_INTEROP=1` skips it.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn poco(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_poco"))
        .args(args)
        .output()
        .expect("run poco")
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

fn python() -> Option<PathBuf> {
    poco_data::testing::interop_python(&["zarr", "numcodecs", "numpy"])
        .unwrap_or_else(|e| panic!("{e}"))
}

fn write_store(python: &Path, store: &Path, args: &[&str]) {
    let script =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../bench/interop/write_dp3_zarr.py");
    let out = Command::new(python)
        .arg(&script)
        .arg(store)
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// DP3's tiny shape: 8-point clouds, point cloud + state, no touch (as tests/pipeline.rs).
const TINY_DP3: &str = r#"
name = "tiny-dp3-imported"
[point_cloud]
encoder = "dp3"
points = 8
out_dim = 16
widths = [8, 16]
[tactile]
encoder = "none"
[fusion]
kind = "none"
[state]
encoder = "mlp"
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
val_fraction = 0.0
checkpoint_every = 1
"#;

const MAPPING: &str = r#"
[episode]
task = "metaworld-fixture"
control_rate_hz = 10.0

[state]
array = "data/state"
position = { columns = [0, 1, 2] }
rotation = { columns = [3, 4, 5, 6], representation = "quaternion_xyzw" }
gripper = { column = 7 }

[action]
array = "data/action"
position = { columns = [0, 1, 2] }
gripper = { column = 3 }
"#;

#[test]
fn import_inspect_and_train_dp3_on_its_own_format() {
    let Some(python) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let store = dir.path().join("metaworld.zarr");
    write_store(
        &python,
        &store,
        &["--episodes", "20,24,18", "--points", "8"],
    );
    let mapping = dir.path().join("mapping.toml");
    std::fs::write(&mapping, MAPPING).unwrap();
    let data = dir.path().join("imported.mcap");
    let out = poco(&[
        "import",
        "zarr",
        s(&store),
        "--mapping",
        s(&mapping),
        "--out",
        s(&data),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("3 episodes, 62 steps"), "{stdout}");
    assert!(
        stdout.contains("data/point_cloud") && stdout.contains("blosc"),
        "{stdout}"
    );

    let out = poco(&["inspect", s(&data)]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains("3 episodes (3 successful), 62 steps"),
        "{text}"
    );
    assert!(text.contains("8 points x (x, y, z) f32"), "{text}");
    assert!(
        text.contains("placeholder: the source has no touch"),
        "{text}"
    );
    assert!(text.contains("metaworld-fixture"), "{text}");

    let config = dir.path().join("tiny.toml");
    std::fs::write(&config, TINY_DP3).unwrap();
    let run = dir.path().join("run");
    let out = poco(&[
        "train",
        "--config",
        s(&config),
        "--data",
        s(&data),
        "--out",
        s(&run),
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(summary["outcome"], "finished");
    assert!(summary["steps"][0].as_u64().unwrap() > 0, "{summary}");
    let loss = summary["final_train_loss"].as_f64().unwrap();
    assert!(loss.is_finite(), "{summary}");
}

#[test]
fn bad_input_exits_non_zero_naming_the_array_and_writes_nothing() {
    let Some(python) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let store = dir.path().join("nan.zarr");
    write_store(&python, &store, &["--defect", "nan-state"]);
    let mapping = dir.path().join("mapping.toml");
    std::fs::write(&mapping, MAPPING).unwrap();
    let data = dir.path().join("imported.mcap");
    let out = poco(&[
        "import",
        "zarr",
        s(&store),
        "--mapping",
        s(&mapping),
        "--out",
        s(&data),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("data/state: episode 1 step 2: column 1 is NaN"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    assert!(!data.exists());

    std::fs::write(&mapping, MAPPING.replace("[state]", "[state]\nscale = 2.0")).unwrap();
    let out = poco(&[
        "import",
        "zarr",
        s(&store),
        "--mapping",
        s(&mapping),
        "--out",
        s(&data),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("mapping.toml") && err.contains("unknown field `scale`"),
        "{err}"
    );
}

const BAG_MAPPING: &str = r#"
[episode]
task = "bag"
control_rate_hz = 10.0

[split]
mode = "gap"
gap_s = 1.0

[state]
pose = "/robot/ee_pose"
gripper = { topic = "/joint_states", joint = "finger_joint" }

[action]
pose = "/robot/ee_target"
gripper = { topic = "/gripper/command", index = 0 }

[point_cloud]
topic = "/camera/points"
points = 32

[rgb_front]
topic = "/camera/image"

[wrench]
topic = "/ft_sensor"

[tactile]
gel_width_mm = 11.0
gel_height_mm = 11.0
left_image = "/tactile/left/image"
left_markers = "/tactile/left/markers"
right_image = "/tactile/right/image"
right_markers = "/tactile/right/markers"
"#;

#[test]
fn import_rosbag2_prints_the_sync_report_and_refuses_a_missing_topic() {
    let Some(python) = poco_data::testing::interop_python(&["rosbags.rosbag2", "numpy"])
        .unwrap_or_else(|e| panic!("{e}"))
    else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let script =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../bench/interop/write_rosbag2.py");
    let bag = dir.path().join("demo_bag");
    let out = Command::new(&python)
        .arg(&script)
        .args(["--synthetic", "2:5"])
        .arg(&bag)
        .args([
            "--cloud-points",
            "64",
            "--camera",
            "8x6",
            "--gel",
            "8x6",
            "--wrench",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mapping = dir.path().join("bag.toml");
    std::fs::write(&mapping, BAG_MAPPING).unwrap();
    let data = dir.path().join("bag.mcap");
    let out = poco(&[
        "import",
        "rosbag2",
        s(&bag),
        "--mapping",
        s(&mapping),
        "--out",
        s(&data),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("2 episodes, 10 steps"), "{stdout}");
    assert!(
        stdout.contains("/camera/points") && stdout.contains("out-of-tolerance"),
        "{stdout}"
    );
    assert!(
        stdout.contains("/ft_sensor") && stdout.contains("geometry_msgs/msg/WrenchStamped"),
        "{stdout}"
    );
    let out = poco(&["inspect", s(&data)]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("32 points x (x, y, z) f32"), "{text}");
    assert!(text.contains("11x11 markers"), "{text}");
    assert!(
        text.lines().any(|l| l.starts_with("/robot/wrench")
            && l.contains("poco.Wrench")
            && l.contains(" 10 ")),
        "{text}"
    );

    std::fs::write(
        &mapping,
        BAG_MAPPING.replace("/camera/image", "/camera/color"),
    )
    .unwrap();
    let out = poco(&[
        "import",
        "rosbag2",
        s(&bag),
        "--mapping",
        s(&mapping),
        "--out",
        s(&data),
        "--overwrite",
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("/camera/color: episode 0 of this bag has no message on this topic"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
}
