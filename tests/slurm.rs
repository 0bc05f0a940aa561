//! `poco ablate --slurm` against a real Slurm: a one-node cluster on loopback
//! (`scripts/slurm-local.sh`: Debian's slurm-wlm, munge, slurmctld and slurmd, installed if
//! missing). A 4-cell grid (DP3 and PoCoDP3 × 2 training seeds; the prep array collects the
//! demonstrations and trains PoCoDP3's pose estimator) is submitted as job arrays; one cell is
//! sent SIGTERM while it trains (it checkpoints and exits) and requeued (it resumes); the
//! collected table, every cell's evaluations and every run's final weights must equal a local
//! `poco ablate` of the same grid at the same thread count, byte for byte.
//!
//! Skipped, with a message, only where the Slurm packages cannot be installed (the script's
//! exit status 3: not root, or no apt-get) — unless `POCO_REQUIRE_SLURM=1`, which makes that a
//! failure too. Uses the fixed ports 6817/6818: not for a machine that runs its own Slurm.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

const CLUSTER_DIR: &str = "/tmp/poco-slurm";

fn slurm(program: &str, args: &[&str]) -> Output {
    Command::new(program)
        .args(args)
        .env("SLURM_CONF", format!("{CLUSTER_DIR}/slurm.conf"))
        .output()
        .unwrap_or_else(|e| panic!("{program}: {e}"))
}

fn poco(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_poco"))
        .args(args)
        .env("SLURM_CONF", format!("{CLUSTER_DIR}/slurm.conf"))
        .env("RAYON_NUM_THREADS", "1")
        .output()
        .expect("run poco")
}

fn ok(out: &Output, what: &str) -> String {
    assert!(
        out.status.success(),
        "{what} failed ({}):\n{}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn wait_for(what: &str, limit: Duration, mut done: impl FnMut() -> bool) {
    let start = Instant::now();
    while !done() {
        assert!(start.elapsed() < limit, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_default()
}

/// Every file of every run's last checkpoint, relative path → bytes.
fn final_weights(out: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files = Vec::new();
    for run in ["dp3", "pocodp3"] {
        for seed in [0, 1] {
            let dir = out.join(format!("runs/{run}/plug-insert/seed-{seed}/checkpoints"));
            let mut steps: Vec<_> = std::fs::read_dir(&dir)
                .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
                .map(|e| e.unwrap().path())
                .collect();
            steps.sort();
            let last = steps.last().expect("a checkpoint");
            for name in [
                "ema.safetensors",
                "weights.safetensors",
                "optimizer.safetensors",
            ] {
                let rel = last
                    .join(name)
                    .strip_prefix(out)
                    .unwrap()
                    .display()
                    .to_string();
                files.push((rel, std::fs::read(last.join(name)).unwrap()));
            }
        }
    }
    files
}

/// A cell record's evaluations without paths and timings.
fn evaluations(out: &Path) -> Vec<(String, Vec<serde_json::Value>)> {
    let mut cells = Vec::new();
    let mut files: Vec<_> = std::fs::read_dir(out.join("cells"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .collect();
    files.sort();
    for f in files {
        let record: serde_json::Value = serde_json::from_str(&read(&f)).unwrap();
        assert_eq!(record["complete"], true, "{}", f.display());
        let evals = record["evaluations"]
            .as_array()
            .unwrap()
            .iter()
            .map(|e| {
                serde_json::json!([
                    e["epoch"],
                    e["checkpoint"],
                    e["steps"],
                    e["successes"],
                    e["episodes"],
                    e["mean_length"]
                ])
            })
            .collect();
        cells.push((f.file_name().unwrap().to_string_lossy().into_owned(), evals));
    }
    cells
}

/// The table's success figures (inference times are measured, so they differ).
fn successes(table: &serde_json::Value) -> Vec<String> {
    let mut out = Vec::new();
    for row in table["rows"].as_array().expect("rows") {
        for r in row["tasks"].as_array().expect("tasks") {
            out.push(format!(
                "{} {} {} {} {} {}",
                row["label"],
                r["task"],
                r["best"],
                r["averaged"],
                r["pooled_successes"],
                r["per_seed"]
            ));
        }
    }
    out
}

#[test]
fn slurm_job_arrays_give_the_local_results_through_a_kill_and_requeue() {
    let start = Command::new("bash")
        .arg(repo().join("scripts/slurm-local.sh"))
        .args(["start", CLUSTER_DIR])
        .output()
        .expect("run scripts/slurm-local.sh");
    if start.status.code() == Some(3) && std::env::var("POCO_REQUIRE_SLURM").as_deref() != Ok("1") {
        eprintln!(
            "note: skipping the Slurm integration test: {}",
            String::from_utf8_lossy(&start.stderr).trim()
        );
        return;
    }
    ok(&start, "scripts/slurm-local.sh start");

    let tmp = tempfile::Builder::new()
        .prefix("poco-slurm-test")
        .tempdir_in("/tmp")
        .unwrap();
    let dir = tmp.path();
    for c in ["dp3.toml", "pocodp3.toml"] {
        std::fs::copy(repo().join("configs/demo").join(c), dir.join(c)).unwrap();
    }
    let grid = dir.join("grid.toml");
    std::fs::write(
        &grid,
        r#"name = "slurm smoke"
tasks = ["plug-insert"]
seeds = [0, 1]

[data]
episodes = 3

[pose]
epochs = 1

[training]
epochs = 24

[eval]
episodes = 1
max_steps = 20
workers = 1

[slurm]
cpus_per_task = 1
mem = "1G"
time = "00:30:00"
prep_time = "00:30:00"

[[variant]]
label = "DP3"
config = "dp3.toml"

[[variant]]
label = "PoCoDP3"
config = "pocodp3.toml"
"#,
    )
    .unwrap();
    let grid_arg = grid.to_str().unwrap();
    let local = dir.join("local");
    let cluster = dir.join("cluster");

    // The local run, beside the cluster's (one thread each, as the jobs run).
    let local_run = Command::new(env!("CARGO_BIN_EXE_poco"))
        .args(["ablate", "--json", "--config", grid_arg, "--out"])
        .arg(&local)
        .env("RAYON_NUM_THREADS", "1")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start the local poco ablate");

    let submitted = poco(&[
        "ablate",
        "--config",
        grid_arg,
        "--out",
        cluster.to_str().unwrap(),
        "--slurm",
        "--submit",
        "--json",
    ]);
    let plan: serde_json::Value =
        serde_json::from_str(&ok(&submitted, "poco ablate --slurm --submit")).unwrap();
    let cells_job = plan["jobs"]["cells"]
        .as_str()
        .expect("cells job id")
        .to_string();
    let script = read(&cluster.join("slurm/cells.sbatch"));
    assert!(
        script.contains("#SBATCH --array=0-3")
            && script.contains("#SBATCH --cpus-per-task=1")
            && script.contains("#SBATCH --mem=1G")
            && script.contains("--cell \"$SLURM_ARRAY_TASK_ID\""),
        "{script}"
    );

    // Cell 0 (DP3, seed 0): SIGTERM while it trains, then requeue.
    let log0 = cluster.join("logs/cell-0.log");
    wait_for("cell 0 to train", Duration::from_secs(300), || {
        read(&log0).contains("train: ")
    });
    let task0 = format!("{cells_job}_0");
    // scancel's exit status is not a guide (it returns 229 after delivering the signal to a
    // batch shell here): the cell's log says whether the signal arrived.
    let cancel = slurm("scancel", &["--batch", "--signal=TERM", &task0]);
    eprintln!("scancel --batch --signal=TERM {task0}: {}", cancel.status);
    wait_for("cell 0 to stop", Duration::from_secs(120), || {
        read(&log0).contains("cell 0: ")
    });
    assert!(
        read(&log0).contains("interrupted after a checkpoint"),
        "cell 0 finished before the signal:\n{}",
        read(&log0)
    );
    let status: serde_json::Value = serde_json::from_str(&ok(
        &poco(&["ablate", "--status", cluster.to_str().unwrap(), "--json"]),
        "poco ablate --status",
    ))
    .unwrap();
    assert_ne!(status[0]["state"], "done", "{status}");
    wait_for("cell 0 to leave the queue", Duration::from_secs(60), || {
        !String::from_utf8_lossy(&slurm("squeue", &["-h", "-r", "-j", &task0]).stdout)
            .contains(&task0)
    });
    ok(&slurm("scontrol", &["requeue", &task0]), "scontrol requeue");
    // A requeued job waits before it may start again; let it start now.
    ok(
        &slurm(
            "scontrol",
            &["update", &format!("JobId={task0}"), "StartTime=now"],
        ),
        "scontrol update StartTime",
    );
    wait_for("the cells to finish", Duration::from_secs(900), || {
        slurm("squeue", &["-h", "-j", &cells_job]).stdout.is_empty()
    });
    let log = read(&log0);
    assert!(
        log.contains("(restart 1)") && log.contains("cell 0: complete"),
        "cell 0 did not run again to completion:\n{log}"
    );

    let collected: serde_json::Value = serde_json::from_str(&ok(
        &poco(&["ablate", "--collect", cluster.to_str().unwrap(), "--json"]),
        "poco ablate --collect",
    ))
    .unwrap();
    assert_eq!(collected["missing"], serde_json::json!([]), "{collected}");
    let local_table: serde_json::Value = serde_json::from_str(&ok(
        &local_run.wait_with_output().expect("local poco ablate"),
        "local poco ablate",
    ))
    .unwrap();
    assert_eq!(successes(&collected["table"]), successes(&local_table));
    assert_eq!(evaluations(&cluster), evaluations(&local));
    let (a, b) = (final_weights(&cluster), final_weights(&local));
    assert_eq!(a.len(), 12);
    for ((name, x), (_, y)) in a.iter().zip(&b) {
        assert!(x == y, "{name} differs between the Slurm and the local run");
    }
}
