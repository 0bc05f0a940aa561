//! `poco import zarr` against stores written by the Python `zarr` package in DP3's layout
//! (bench/interop/write_dp3_zarr.py): field-by-field comparison, units and frames, bad input.
//!
//! Python comes from `poco_data::testing::interop_python` (docs/data.md, "Interop tests"): a
//! missing interpreter or package fails the test; only `POCO_SKIP_INTEROP=1` skips it.

use std::path::{Path, PathBuf};
use std::process::Command;

use poco_data::EpisodeReader;
use poco_data::testing::interop_python;
use poco_import::ImportError;
use poco_import::zarr::{ZarrImportOptions, ZarrMapping, import_zarr};

const MODULES: &[&str] = &["zarr", "numcodecs", "numpy"];

fn python() -> Option<PathBuf> {
    interop_python(MODULES).unwrap_or_else(|e| panic!("{e}"))
}

/// Runs the fixture script; returns the values JSON when `values` is set.
fn write_store(
    python: &Path,
    dir: &Path,
    name: &str,
    args: &[&str],
) -> (PathBuf, serde_json::Value) {
    let script =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../bench/interop/write_dp3_zarr.py");
    let store = dir.join(name);
    let values = dir.join(format!("{name}.json"));
    // Malformed stores (NaN values) have no JSON dump.
    let dump = !args.contains(&"--defect");
    let mut command = Command::new(python);
    command.arg(&script).arg(&store).args(args);
    if dump {
        command.arg("--values").arg(&values);
    }
    let out = command.output().unwrap();
    assert!(
        out.status.success(),
        "{} failed:\n{}",
        script.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    if !dump {
        return (store, serde_json::Value::Null);
    }
    let json = serde_json::from_slice(&std::fs::read(&values).unwrap()).unwrap();
    (store, json)
}

const MAPPING: &str = r#"
[episode]
task = "dp3-fixture"
expert = "dp3-script"
control_rate_hz = 10.0
first_seed = 100

[point_cloud]
colors = true
color_scale = 0.00392156862745098  # 1/255

[state]
array = "data/state"
position = { columns = [0, 1, 2] }
rotation = { columns = [3, 4, 5, 6], representation = "quaternion_xyzw" }
gripper = { column = 7, scale = 0.1 }

[action]
array = "data/action"
position = { columns = [0, 1, 2] }
gripper = { column = 3 }

[rgb_front]
array = "data/img"
"#;

fn mapping(text: &str) -> ZarrMapping {
    ZarrMapping::from_toml(text, "mapping.toml").unwrap()
}

fn import(
    store: &Path,
    out: &Path,
    mapping: ZarrMapping,
) -> poco_import::Result<poco_import::zarr::ZarrImportReport> {
    import_zarr(&ZarrImportOptions {
        store: store.to_path_buf(),
        mapping,
        out: out.to_path_buf(),
        overwrite: false,
    })
}

fn rows(v: &serde_json::Value) -> Vec<Vec<f64>> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|r| {
            r.as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect()
        })
        .collect()
}

#[test]
fn imports_dp3_layout_field_by_field() {
    let Some(python) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let (store, values) = write_store(&python, dir.path(), "dp3.zarr", &[]);
    let out = dir.path().join("imported.mcap");
    let report = import(&store, &out, mapping(MAPPING)).unwrap();
    assert_eq!(report.episodes, 3);
    assert_eq!(report.steps, 15);
    let compressors: Vec<&str> = report
        .arrays
        .iter()
        .map(|a| a.compressor.as_str())
        .collect();
    assert_eq!(
        compressors,
        ["blosc/zstd", "blosc/zstd", "blosc/lz4", "blosc/lz4", "zstd"],
        "episode ends, points, state, action, img as the script writes them"
    );
    assert!(
        report
            .notes
            .iter()
            .any(|n| n.contains("data/state: columns 8 not imported")),
        "{:?}",
        report.notes
    );
    assert!(
        report
            .notes
            .iter()
            .any(|n| n == "action.rotation not mapped: constant")
    );

    let episodes: Vec<_> = EpisodeReader::open(&out)
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    let ends: Vec<usize> = values["episode_ends"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap() as usize)
        .collect();
    assert_eq!(ends, [5, 12, 15]);
    assert_eq!(
        episodes.iter().map(|e| e.steps.len()).collect::<Vec<_>>(),
        [5, 7, 3]
    );

    let state = rows(&values["state"]);
    let action = rows(&values["action"]);
    let clouds = values["point_cloud"].as_array().unwrap();
    let images = values["img"].as_array().unwrap();
    let mut global = 0;
    for (e, episode) in episodes.iter().enumerate() {
        let m = &episode.meta;
        assert_eq!(
            (m.task.as_str(), m.expert.as_str(), m.seed, m.success),
            ("dp3-fixture", "dp3-script", 100 + e as u64, true)
        );
        assert_eq!(m.sensors.num_points, 16);
        assert!(m.sensors.point_colors);
        let res = m.sensors.rgb_front.unwrap();
        assert_eq!((res.width, res.height), (10, 8));
        assert!(m.sensors.rgb_wrist.is_none());
        assert_eq!(m.extra["tactile"], "placeholder");
        assert_eq!(m.extra["imported_from"], "dp3.zarr");
        for (i, step) in episode.steps.iter().enumerate() {
            let o = &step.observation;
            assert_eq!(o.time_s, i as f64 * 0.1);
            // Points: float64 in the store, f32 in poco (rounded once).
            let cloud = rows(&clouds[global]);
            for (k, p) in cloud.iter().enumerate() {
                let xyz = [p[0] as f32, p[1] as f32, p[2] as f32];
                assert_eq!(
                    o.point_cloud.points[k], xyz,
                    "episode {e} step {i} point {k}"
                );
                let rgb = o.point_cloud.colors.as_ref().unwrap()[k];
                for c in 0..3 {
                    assert_eq!(rgb[c], (p[3 + c] * (1.0 / 255.0)) as f32);
                }
            }
            // State: float32 in the store: bit-exact where copied.
            let s = &state[global];
            assert_eq!(o.state.ee_position, [s[0] as f32, s[1] as f32, s[2] as f32]);
            assert_eq!(o.state.gripper_opening, (s[7] * 0.1) as f32);
            let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                s[6], s[3], s[4], s[5],
            ));
            let expected = q.to_rotation_matrix();
            let r = o.state.ee_rotation_6d;
            for (got, want) in r.iter().zip([
                expected[(0, 0)],
                expected[(1, 0)],
                expected[(2, 0)],
                expected[(0, 1)],
                expected[(1, 1)],
                expected[(2, 1)],
            ]) {
                assert!((f64::from(*got) - want).abs() < 1e-6, "{r:?}");
            }
            let a = &action[global];
            assert_eq!(
                step.action.ee_position,
                [a[0] as f32, a[1] as f32, a[2] as f32]
            );
            assert_eq!(step.action.gripper, a[3] as f32);
            assert_eq!(step.action.ee_rotation_6d, [1.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
            // Image: uint8 [H, W, 3], same bytes.
            let img: Vec<u8> = images[global]
                .as_array()
                .unwrap()
                .iter()
                .flat_map(|row| {
                    row.as_array().unwrap().iter().flat_map(|px| {
                        px.as_array()
                            .unwrap()
                            .iter()
                            .map(|v| v.as_u64().unwrap() as u8)
                    })
                })
                .collect();
            assert_eq!(o.rgb_front.as_ref().unwrap().data, img);
            // Placeholder touch.
            assert!(o.tactile.left.image.data.iter().all(|&v| v == 0.0));
            assert_eq!(
                o.tactile.left.markers.current,
                o.tactile.left.markers.reference
            );
            global += 1;
        }
    }
    assert_eq!(global, 15);

    // Deterministic: the same store and mapping give the same bytes.
    let again = dir.path().join("again.mcap");
    import(&store, &again, mapping(MAPPING)).unwrap();
    assert_eq!(std::fs::read(&out).unwrap(), std::fs::read(&again).unwrap());

    // An existing output is refused unless overwriting.
    let err = import(&store, &out, mapping(MAPPING)).unwrap_err();
    assert!(err.to_string().contains("--overwrite"), "{err}");
}

#[test]
fn units_and_frame_are_applied() {
    let Some(python) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let (store, values) = write_store(&python, dir.path(), "mm.zarr", &["--episodes", "4"]);
    // Stored in millimetres in a camera frame rotated 90° about z and 1 m up from the base.
    let text = r#"
[episode]
task = "frame"
control_rate_hz = 5.0

[frame]
translation = [0.0, 0.0, 1.0]
rotation_xyzw = [0.0, 0.0, 0.7071067811865476, 0.7071067811865476]

[point_cloud]
scale = 0.001

[state]
array = "data/state"
position = { columns = [0, 1, 2], scale = 0.001 }

[action]
array = "data/action"
position = { columns = [0, 1, 2], scale = 0.001 }
rotation = { columns = [3, 4, 5, 6, 7, 8], representation = "rotation_6d" }
"#;
    // data/action has 4 columns: the 6-D rotation cannot be read.
    let err = import(&store, &dir.path().join("x.mcap"), mapping(text)).unwrap_err();
    assert!(
        err.to_string()
            .contains("data/action: action maps column 4, the array has 4 columns"),
        "{err}"
    );
    assert!(!dir.path().join("x.mcap").exists());

    let text = text.replace(
        "\nrotation = { columns = [3, 4, 5, 6, 7, 8], representation = \"rotation_6d\" }",
        "",
    );
    let out = dir.path().join("frame.mcap");
    import(&store, &out, mapping(&text)).unwrap();
    let episodes: Vec<_> = EpisodeReader::open(&out)
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap();
    let s = rows(&values["state"]);
    let clouds = values["point_cloud"].as_array().unwrap();
    let step = &episodes[0].steps[2];
    assert_eq!(step.observation.time_s, 0.4);
    // Rz(90°): (x, y, z) → (−y, x, z); then + (0, 0, 1).
    let want = [-s[2][1] * 0.001, s[2][0] * 0.001, s[2][2] * 0.001 + 1.0];
    for (got, want) in step.observation.state.ee_position.iter().zip(want) {
        assert!((f64::from(*got) - want).abs() < 1e-6);
    }
    let p = rows(&clouds[2])[5].clone();
    let got = step.observation.point_cloud.points[5];
    let want = [-p[1] * 0.001, p[0] * 0.001, p[2] * 0.001 + 1.0];
    for (g, w) in got.iter().zip(want) {
        assert!((f64::from(*g) - w).abs() < 1e-6);
    }
    assert!(step.observation.point_cloud.colors.is_none());
    // The unmapped rotation is the frame's own rotation (identity in the input frame).
    let r = step.observation.state.ee_rotation_6d;
    for (g, w) in r.iter().zip([0.0, 1.0, 0.0, -1.0, 0.0, 0.0]) {
        assert!((f64::from(*g) - w).abs() < 1e-6, "{r:?}");
    }
}

#[test]
fn malformed_stores_are_refused_by_name_and_nothing_is_written() {
    let Some(python) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let cases: [(&str, &str); 8] = [
        (
            "nan-state",
            "data/state: episode 1 step 2: column 1 is NaN (not finite)",
        ),
        (
            "ends-not-increasing",
            "meta/episode_ends: entry 1 is 5, not greater than the previous end 5",
        ),
        (
            "ends-past-n",
            "meta/episode_ends: entry 2 is 20, past the 15 steps",
        ),
        (
            "ends-short",
            "meta/episode_ends: the last episode ends at 12 but the data arrays have 15 steps",
        ),
        (
            "length-mismatch",
            "data/action: has 14 steps, data/point_cloud has 15",
        ),
        (
            "action-int",
            "data/action: action must be a float array [N, D], got dtype <i4",
        ),
        (
            "points-2d",
            "data/point_cloud: must be a float array [N, P, 6] (x, y, z, r, g, b), got dtype <f8 shape [15, 16]",
        ),
        (
            "img-float",
            "data/img: rgb_front must be a uint8 array [N, H, W, 3], got dtype <f4",
        ),
    ];
    for (defect, needle) in cases {
        let (store, _) = write_store(
            &python,
            dir.path(),
            &format!("{defect}.zarr"),
            &["--defect", defect],
        );
        let out = dir.path().join(format!("{defect}.mcap"));
        let err = import(&store, &out, mapping(MAPPING)).unwrap_err();
        assert!(
            matches!(err, ImportError::Input { .. }),
            "{defect}: {err:?}"
        );
        let text = err.to_string();
        assert!(text.contains(needle), "{defect}: {text}");
        assert!(
            text.contains(&format!("{defect}.zarr")),
            "{defect}: names the store: {text}"
        );
        assert!(!out.exists(), "{defect}: nothing written");
        let leftovers: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().contains(".partial"))
            .collect();
        assert!(
            leftovers.is_empty(),
            "{defect}: temporary file left: {leftovers:?}"
        );
    }
    // A missing array, and a store that is not there.
    let (store, _) = write_store(&python, dir.path(), "ok.zarr", &[]);
    let err = import(
        &store,
        &dir.path().join("m.mcap"),
        mapping(&MAPPING.replace("data/img", "data/camera")),
    )
    .unwrap_err();
    assert!(
        err.to_string().contains("data/camera: is not in the store"),
        "{err}"
    );
    let err = import(
        &dir.path().join("nope.zarr"),
        &dir.path().join("n.mcap"),
        mapping(MAPPING),
    )
    .unwrap_err();
    assert!(err.to_string().contains("not a directory"), "{err}");
}

#[test]
fn mapping_errors_name_the_key() {
    // No Python needed: the mapping alone.
    let unknown = MAPPING.replace("first_seed = 100", "first_seed = 100\nsucces = true");
    let err = ZarrMapping::from_toml(&unknown, "m.toml")
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("m.toml") && err.contains("unknown field `succes`"),
        "{err}"
    );
    let err = ZarrMapping::from_toml(&MAPPING.replace("[action]", "[actions]"), "m.toml")
        .unwrap_err()
        .to_string();
    assert!(err.contains("actions"), "{err}");
    let bad_rot = MAPPING.replace(
        "columns = [3, 4, 5, 6], representation",
        "columns = [3, 4, 5], representation",
    );
    let err = ZarrMapping::from_toml(&bad_rot, "m.toml")
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("state.rotation: QuaternionXyzw needs 4 columns, got 3"),
        "{err}"
    );
    let no_action = "[episode]\ntask = \"t\"\ncontrol_rate_hz = 10.0\n[state]\narray = \"data/state\"\n[action]\narray = \"data/action\"\n";
    let err = ZarrMapping::from_toml(no_action, "m.toml")
        .unwrap_err()
        .to_string();
    assert!(err.contains("action maps no field"), "{err}");
    let err = ZarrMapping::from_toml(
        &MAPPING.replace("control_rate_hz = 10.0", "control_rate_hz = 0.0"),
        "m.toml",
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("episode.control_rate_hz must be positive"),
        "{err}"
    );
}
