//! `poco robot info | fk | ik`: the kinematics tools from the shell, with text and JSON output
//! and a one-line reason with exit status 1 on failure.

use std::path::PathBuf;
use std::process::{Command, Output};

use serde_json::Value;

fn poco(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_poco"))
        .args(args)
        .output()
        .expect("run poco")
}

fn json(out: &Output) -> Value {
    assert!(
        out.status.success(),
        "poco failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("valid JSON on stdout")
}

fn numbers(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}

/// Exit status 1 and exactly one line on stderr containing `needle`.
fn assert_fails_with(out: &Output, needle: &str) {
    assert_eq!(out.status.code(), Some(1), "status {:?}", out.status);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim_end().lines().count(), 1, "not one line: {err}");
    assert!(
        err.to_lowercase().contains(&needle.to_lowercase()),
        "'{needle}' not in: {err}"
    );
}

/// Writes `text` to `dir/name.urdf`.
fn temp_urdf(dir: &tempfile::TempDir, name: &str, text: &str) -> PathBuf {
    let path = dir.path().join(format!("{name}.urdf"));
    std::fs::write(&path, text).expect("write temp URDF");
    path
}

#[test]
fn info_lists_links_joints_and_limits() {
    let out = poco(&["robot", "info"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for word in [
        "shoulder_pan_joint",
        "elbow_joint",
        "left_finger_joint",
        "left_tactile_pad",
        "tcp",
        "3.1416",
        "8 degrees of freedom",
    ] {
        assert!(text.contains(word), "'{word}' missing from:\n{text}");
    }
    let v = json(&poco(&["robot", "info", "--json"]));
    assert_eq!(v["dof"], 8);
    assert_eq!(v["base_frame"], "base_link");
    let elbow = v["joints"]
        .as_array()
        .unwrap()
        .iter()
        .find(|j| j["name"] == "elbow_joint")
        .unwrap();
    assert_eq!(elbow["type"], "revolute");
    assert!((elbow["upper"].as_f64().unwrap() - std::f64::consts::PI).abs() < 1e-12);
    assert!((elbow["velocity"].as_f64().unwrap() - std::f64::consts::PI).abs() < 1e-12);
}

#[test]
fn fk_prints_the_hand_worked_upright_pose() {
    // q = (0, -π/2, 0, 0, π/2, 0) written to 4 decimals: tool0 at (d5, d4, d1 - a2 - a3 + d6).
    let v = json(&poco(&[
        "robot",
        "fk",
        "--joints",
        "0,-1.5708,0,0,1.5708,0",
        "--link",
        "tool0",
        "--json",
    ]));
    let p = numbers(&v["pose"]["position"]);
    let want = [0.09465, 0.10915, 0.988709];
    for k in 0..3 {
        assert!((p[k] - want[k]).abs() < 1e-5, "{p:?} vs {want:?}");
    }
    assert_eq!(v["frame"], "base_link");
    assert_eq!(numbers(&v["pose"]["quaternion_xyzw"]).len(), 4);
    assert_eq!(numbers(&v["joints"]).len(), 8, "fingers filled in");
    // Text output and the default link (tcp).
    let out = poco(&["robot", "fk", "--joints", "0,-1.5708,0,0,1.5708,0"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.starts_with("tcp in base_link") && text.contains("rotation vector"),
        "{text}"
    );
}

#[test]
fn ik_solves_a_target_that_fk_reproduces() {
    let v = json(&poco(&[
        "robot",
        "ik",
        "--target",
        "0.4,0.1,0.3,3.1416,0,0",
        "--json",
    ]));
    assert!(v["position_error"].as_f64().unwrap() <= 1e-4);
    assert!(v["rotation_error"].as_f64().unwrap() <= 1e-3);
    let q: Vec<String> = numbers(&v["joints"])
        .iter()
        .map(|x| format!("{x:.12}"))
        .collect();
    let check = json(&poco(&["robot", "fk", "--joints", &q.join(","), "--json"]));
    let p = numbers(&check["pose"]["position"]);
    for (k, want) in [0.4, 0.1, 0.3].iter().enumerate() {
        assert!((p[k] - want).abs() < 2e-4, "{p:?}");
    }
}

#[test]
fn ik_failures_exit_1_with_one_line() {
    assert_fails_with(
        &poco(&["robot", "ik", "--target", "2,0,0.5,0,0,0"]),
        "unreachable",
    );
    assert_fails_with(&poco(&["robot", "ik", "--target", "0.4,0.1"]), "--target");
    assert_fails_with(
        &poco(&["robot", "ik", "--target", "0.4,0.1,0.3,x,0,0"]),
        "entry 4",
    );
    assert_fails_with(
        &poco(&[
            "robot",
            "ik",
            "--target",
            "0.4,0.1,0.3,3.14,0,0",
            "--seed",
            "0,0,9,0,0,0",
        ]),
        "elbow_joint",
    );
}

#[test]
fn fk_input_errors_exit_1_with_one_line() {
    assert_fails_with(&poco(&["robot", "fk", "--joints", "0,0,0"]), "--joints");
    assert_fails_with(
        &poco(&["robot", "fk", "--joints", "0,0,0,0,0,nan"]),
        "not finite",
    );
    assert_fails_with(
        &poco(&["robot", "fk", "--joints", "0,0,0,0,0,0", "--link", "hand"]),
        "hand",
    );
    // A finger joint 5 m open (its limit is 0.0425 m) is no pose of this robot.
    let out = poco(&["robot", "fk", "--joints", "0,0,0,0,0,0,5,0"]);
    assert_fails_with(&out, "outside its limits");
    assert_fails_with(&out, "0.0425");
}

#[test]
fn another_urdf_can_be_loaded_and_bad_ones_are_clear_errors() {
    let dir = tempfile::tempdir().expect("temp dir");
    let planar = temp_urdf(
        &dir,
        "planar",
        r#"<robot name="planar"><link name="base"/><link name="l1"/><link name="tip"/>
        <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
          <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
        <joint name="j2" type="fixed"><parent link="l1"/><child link="tip"/><origin xyz="1 0 0"/></joint>
        </robot>"#,
    );
    let path = planar.to_str().unwrap();
    let v = json(&poco(&[
        "robot",
        "fk",
        "--urdf",
        path,
        "--joints",
        "1.5707963267948966",
        "--link",
        "tip",
        "--json",
    ]));
    let p = numbers(&v["pose"]["position"]);
    assert!(p[0].abs() < 1e-12 && (p[1] - 1.0).abs() < 1e-12, "{p:?}");
    assert_fails_with(
        &poco(&["robot", "fk", "--urdf", path, "--joints", "0"]),
        "--link",
    );
    let v = json(&poco(&["robot", "info", "--urdf", path, "--json"]));
    assert_eq!(v["dof"], 1);

    let broken = temp_urdf(
        &dir,
        "broken",
        r#"<robot name="b"><link name="a"/><joint name="j" type="fixed"><parent link="missing"/><child link="a"/></joint></robot>"#,
    );
    assert_fails_with(
        &poco(&["robot", "info", "--urdf", broken.to_str().unwrap()]),
        "missing",
    );
    let garbage = temp_urdf(&dir, "garbage", "this is not xml");
    assert_fails_with(
        &poco(&["robot", "info", "--urdf", garbage.to_str().unwrap()]),
        "malformed URDF",
    );
    assert_fails_with(
        &poco(&["robot", "info", "--urdf", "/nonexistent/x.urdf"]),
        "/nonexistent/x.urdf",
    );
}
