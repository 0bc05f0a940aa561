//! `poco demo --quick` runs every stage of the demo (collect, pose estimator, PoCoDP3 and DP3,
//! evaluation) on its smoke budget and writes its JSON report and comparison table; a second
//! run in the same folder reuses the finished pieces.

use std::process::Command;

#[test]
fn quick_demo_writes_its_report_and_table() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("demo");
    let out = Command::new(env!("CARGO_BIN_EXE_poco"))
        .args(["demo", "--quick", "--json", "--out"])
        .arg(&dir)
        .output()
        .expect("run poco demo");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "poco demo --quick failed: {stderr}");
    let report: serde_json::Value =
        serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("stdout is not JSON: {e}"));
    assert_eq!(report["task"], "plug-insert");
    assert_eq!(report["interrupted"], false);
    let rows = report["rows"].as_array().expect("rows");
    let names: Vec<&str> = rows.iter().map(|r| r["policy"].as_str().unwrap()).collect();
    assert_eq!(names, ["pocodp3-tiny", "dp3-tiny"]);
    for r in rows {
        assert_eq!(r["episodes"], 1);
        assert!(r["total_ms"].as_f64().unwrap() > 0.0, "{r}");
    }
    let json_file = dir.join("demo.json");
    let on_disk: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json_file).unwrap()).unwrap();
    assert_eq!(on_disk, report);
    let table = std::fs::read_to_string(dir.join("demo.md")).unwrap();
    assert!(
        table.contains("| pocodp3-tiny |") && table.contains("| dp3-tiny |"),
        "{table}"
    );
    // Progress was visible (plain lines on a non-terminal stderr).
    assert!(
        stderr.contains("collect") && stderr.contains("eval"),
        "{stderr}"
    );

    // Rerun: everything is reused, so no stage trains again.
    let again = Command::new(env!("CARGO_BIN_EXE_poco"))
        .args(["demo", "--quick", "--json", "--out"])
        .arg(&dir)
        .output()
        .expect("rerun poco demo");
    assert!(
        again.status.success(),
        "{}",
        String::from_utf8_lossy(&again.stderr)
    );
    let second: serde_json::Value = serde_json::from_slice(&again.stdout).unwrap();
    assert_eq!(second["times"]["train_pocodp3_s"], 0.0);
    assert_eq!(second["times"]["collect_s"], 0.0);
    assert_eq!(
        second["rows"][0]["successes"],
        report["rows"][0]["successes"]
    );
}
