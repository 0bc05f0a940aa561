//! The `poco` binary starts and describes itself.

use std::process::Command;

fn poco() -> Command {
    Command::new(env!("CARGO_BIN_EXE_poco"))
}

#[test]
fn help_lists_the_program_and_exits_zero() {
    let out = poco().arg("--help").output().expect("run poco --help");
    assert!(out.status.success(), "poco --help failed: {out:?}");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("visual-tactile"), "help text: {text}");
}

#[test]
fn unknown_subcommand_is_an_error() {
    let out = poco().arg("no-such-command").output().expect("run poco");
    assert!(!out.status.success());
}

#[test]
fn render_writes_a_png_of_the_documented_size_and_refuses_bad_input() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let out = dir.join("frame.png");
    let run = poco()
        .args([
            "render",
            "--task",
            "plug-insert",
            "--seed",
            "1",
            "--step",
            "3",
        ])
        .arg("--out")
        .arg(&out)
        .output()
        .expect("run poco render");
    assert!(run.status.success(), "{run:?}");
    let bytes = std::fs::read(&out).expect("the picture exists");
    // PNG signature, then the IHDR chunk's width and height (big-endian).
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    let width = u32::from_be_bytes(bytes[16..20].try_into().unwrap());
    let height = u32::from_be_bytes(bytes[20..24].try_into().unwrap());
    assert_eq!((width, height), (1104, 830));
    // No temporary file is left beside it.
    let names: Vec<_> = std::fs::read_dir(dir).unwrap().collect();
    assert_eq!(names.len(), 1, "{names:?}");

    for (args, names_what) in [
        (vec!["--task", "no-such-task"], "no-such-task"),
        (
            vec!["--task", "plug-insert", "--expert", "psychic"],
            "psychic",
        ),
    ] {
        let bad = poco()
            .arg("render")
            .args(&args)
            .arg("--out")
            .arg(dir.join("bad.png"))
            .output()
            .expect("run poco render");
        assert!(!bad.status.success());
        let stderr = String::from_utf8_lossy(&bad.stderr);
        assert!(stderr.contains(names_what), "{stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
        assert!(!dir.join("bad.png").exists());
    }
    // Into a directory that does not exist: one clear line, not the drawing library's dump.
    let missing = dir.join("no-such-dir").join("x.png");
    let bad = poco()
        .args(["render", "--task", "plug-insert", "--out"])
        .arg(&missing)
        .output()
        .expect("run poco render");
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success(), "{stderr}");
    assert!(
        stderr.contains("does not exist")
            && stderr.contains("no-such-dir")
            && !stderr.contains("Os {"),
        "{stderr}"
    );
}

/// Runs `poco ARGS`, expects a non-zero exit without a panic, and returns stderr.
fn refused(args: &[&str]) -> String {
    let out = poco().args(args).output().expect("run poco");
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(!out.status.success(), "{args:?} was accepted: {stderr}");
    assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    stderr
}

#[test]
fn zero_counts_wrapping_seeds_and_directory_outputs_are_refused_by_name() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let out = dir.join("demos.mcap");
    let out = out.to_str().unwrap();
    let run = dir.join("run");
    let run = run.to_str().unwrap();
    let dir_out = dir.display();
    for (args, names) in [
        (
            format!("eval --run {run} --workers 0"),
            vec!["--workers", "at least 1"],
        ),
        (
            format!("train --data {out} --out {run} --stop-after 0"),
            vec!["--stop-after", "at least 1"],
        ),
        (
            format!("collect --task plug-insert --episodes 2 --out {out} --max-attempts 0"),
            vec!["--max-attempts", "at least 1"],
        ),
        (
            format!("collect --task plug-insert --episodes 5 --out {out} --max-attempts 3"),
            vec!["--max-attempts", "3 attempts cannot record 5 episodes"],
        ),
        (
            format!(
                "collect --task plug-insert --episodes 1 --out {out} --seed {}",
                u64::MAX
            ),
            vec!["--seed", "passes the largest seed"],
        ),
        (
            format!(
                "collect-pose --task plug-insert --sequences 2 --out {out} --seed {}",
                u64::MAX
            ),
            vec!["--seed", "passes the largest seed"],
        ),
        (
            format!("collect --task plug-insert --episodes 1 --out {dir_out}"),
            vec!["--out", "is a directory"],
        ),
    ] {
        // The scratch paths hold no spaces, so splitting on whitespace gives the arguments.
        let args: Vec<&str> = args.split_whitespace().collect();
        let stderr = refused(&args);
        for name in names {
            assert!(stderr.contains(name), "{args:?}: {stderr}");
        }
    }
    assert!(!std::path::Path::new(out).exists(), "nothing was recorded");
}

#[test]
fn an_os_error_is_printed_once() {
    let stderr = refused(&["inspect", "/nonexistent-poco-file.mcap"]);
    assert!(stderr.contains("/nonexistent-poco-file.mcap"), "{stderr}");
    assert_eq!(stderr.matches("os error 2").count(), 1, "{stderr}");
}

#[test]
fn an_unknown_timestep_spacing_is_refused_with_the_choices() {
    let stderr = refused(&[
        "eval",
        "--run",
        "models/dp3-plug-insert",
        "--spacing",
        "sideways",
    ]);
    assert!(
        stderr.contains("sideways") && stderr.contains("leading") && stderr.contains("trailing"),
        "{stderr}"
    );
}
