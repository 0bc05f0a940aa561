//! The files are readable by the standard Python `mcap` package (bench/mcap_interop.py), and
//! what it decodes matches poco's reader bit for bit.
//!
//! Python comes from `poco_data::testing::interop_python` (docs/data.md, "Interop tests"):
//! `POCO_PYTHON`, else the venv `scripts/interop-venv.sh` creates. Missing Python or packages
//! fail the test; only `POCO_SKIP_INTEROP=1` skips it.

mod common;

use std::path::PathBuf;
use std::process::Command;

use common::{read_all, write_episodes};
use poco_data::testing::{SyntheticSpec, interop_python, synthetic_episode_with};
use poco_data::{TactileImageEncoding, WriterOptions, inspect, topics};

fn run_script(python: &std::path::Path, file: &std::path::Path) -> serde_json::Value {
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../bench/mcap_interop.py");
    let out = Command::new(python)
        .arg(&script)
        .arg(file)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{} failed:\n{}",
        script.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn f32s(v: &serde_json::Value) -> Vec<f32> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap() as f32)
        .collect()
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn python_mcap_reads_the_file_and_decodes_the_same_values() {
    let Some(python) =
        interop_python(&["mcap.reader", "zstandard"]).unwrap_or_else(|e| panic!("{e}"))
    else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    for (name, encoding, wrench) in [
        ("rgb8.mcap", TactileImageEncoding::Rgb8, false),
        ("f32.mcap", TactileImageEncoding::Float32, false),
        ("wrench.mcap", TactileImageEncoding::Rgb8, true),
    ] {
        let path = dir.path().join(name);
        let spec = SyntheticSpec {
            wrench,
            ..SyntheticSpec::default()
        };
        let episodes: Vec<_> = (0..3)
            .map(|s| synthetic_episode_with(&spec, s, 3 + s as usize))
            .collect();
        let options = WriterOptions {
            tactile_encoding: encoding,
            ..WriterOptions::default()
        };
        write_episodes(&path, &episodes, options);
        let report = run_script(&python, &path);
        let summary = inspect(&path).unwrap();
        let ours = read_all(&path).unwrap();

        assert_eq!(report["metadata"]["poco"]["format"], "poco-episodes");
        assert_eq!(
            report["metadata"]["poco"]["tactile_image_encoding"],
            encoding.name()
        );
        for c in &summary.channels {
            assert_eq!(report["messages"][&c.topic], c.messages, "{}", c.topic);
            assert_eq!(report["schemas"][&c.topic]["schema"], c.schema.as_str());
            assert_eq!(report["schemas"][&c.topic]["message_encoding"], "json");
        }
        let py_episodes = report["episodes"].as_array().unwrap();
        assert_eq!(py_episodes.len(), ours.len());
        for (p, e) in py_episodes.iter().zip(&ours) {
            assert_eq!(p["seed"], e.meta.seed);
            assert_eq!(p["success"], e.meta.success);
            assert_eq!(p["step_count"], e.steps.len());
            assert_eq!(p["task"], e.meta.task.as_str());
        }
        let first = &report["first_step"];
        let obs = &ours[0].steps[0].observation;

        let points = &first[topics::POINTS];
        assert_eq!(points["stride"], 24);
        let values = f32s(&points["values"]);
        let expected: Vec<f32> = obs
            .point_cloud
            .points
            .iter()
            .zip(obs.point_cloud.colors.as_ref().unwrap())
            .flat_map(|(p, c)| p.iter().chain(c).copied())
            .collect();
        assert_eq!(bits(&values), bits(&expected));

        let image = &first[topics::TACTILE_LEFT_IMAGE];
        let (w, h) = (obs.tactile.left.image.width, obs.tactile.left.image.height);
        assert_eq!(
            (image["width"].as_u64(), image["height"].as_u64()),
            (Some(w as u64), Some(h as u64))
        );
        let py: Vec<f32> = match encoding {
            TactileImageEncoding::Rgb8 => image["values"]
                .as_array()
                .unwrap()
                .iter()
                .map(|q| q.as_u64().unwrap() as f32 / 255.0)
                .collect(),
            TactileImageEncoding::Float32 => f32s(&image["values"]),
        };
        // Python sees interleaved pixels; poco's image is channel-major.
        let plane = w * h;
        let interleaved: Vec<f32> = (0..plane)
            .flat_map(|i| (0..3).map(move |c| c * plane + i))
            .map(|k| obs.tactile.left.image.data[k])
            .collect();
        assert_eq!(bits(&py), bits(&interleaved));

        let markers = &first[topics::TACTILE_LEFT_MARKERS];
        let current: Vec<f32> = obs
            .tactile
            .left
            .markers
            .current
            .iter()
            .flatten()
            .copied()
            .collect();
        assert_eq!(bits(&f32s(&markers["current"])), bits(&current));

        let state = &first[topics::ROBOT_STATE];
        assert_eq!(
            bits(&f32s(&state["ee_position"])),
            bits(&obs.state.ee_position)
        );
        assert_eq!(
            state["time_s"].as_f64().unwrap().to_bits(),
            obs.time_s.to_bits()
        );

        let py_wrench = first.get(topics::WRENCH);
        match &obs.wrench {
            Some(w) => {
                let py_wrench = py_wrench.expect("Python sees the wrench channel");
                assert_eq!(py_wrench["frame_id"], "base_link");
                assert_eq!(bits(&f32s(&py_wrench["force"])), bits(&w.force));
                assert_eq!(bits(&f32s(&py_wrench["torque"])), bits(&w.torque));
            }
            None => assert!(py_wrench.is_none(), "{name}: {py_wrench:?}"),
        }
    }
}
