//! The `poco` binary starts and describes itself.

use std::path::{Path, PathBuf};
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

#[test]
fn an_unknown_unet_weight_type_is_refused_with_the_choices() {
    for command in ["eval", "bench"] {
        let mut args = vec![command];
        if command == "eval" {
            args.extend(["--run", "models/dp3-plug-insert"]);
        }
        args.extend(["--unet-weights", "fp8"]);
        let stderr = refused(&args);
        assert!(
            stderr.contains("fp8") && stderr.contains("f32") && stderr.contains("bf16"),
            "{command}: {stderr}"
        );
    }
}

/// The frames of a GIF file: its image descriptors, counted by walking the block structure.
fn gif_frames(bytes: &[u8]) -> usize {
    assert_eq!(&bytes[..6], b"GIF89a");
    let flags = bytes[10];
    let mut i = 13;
    if flags & 0x80 != 0 {
        i += 3 << ((flags & 7) + 1);
    }
    let skip_sub_blocks = |mut i: usize| {
        while bytes[i] != 0 {
            i += bytes[i] as usize + 1;
        }
        i + 1
    };
    let mut frames = 0;
    loop {
        match bytes[i] {
            0x21 => i = skip_sub_blocks(i + 2),
            0x2c => {
                frames += 1;
                let local = bytes[i + 9];
                i += 10;
                if local & 0x80 != 0 {
                    i += 3 << ((local & 7) + 1);
                }
                i = skip_sub_blocks(i + 1);
            }
            0x3b => return frames,
            other => panic!("unexpected GIF block {other:#x} at {i}"),
        }
    }
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), &target).unwrap();
        }
    }
}

#[test]
fn render_episode_writes_the_evaluated_rollout_as_a_gif() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let models = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../models");
    // A copy of the shipped run: `poco eval` writes its report into the run's eval/, and a test
    // must not change the repository's files.
    let copy = tempfile::tempdir().unwrap();
    let run = copy.path().join("dp3-plug-insert");
    copy_dir(&models.join("dp3-plug-insert"), &run);
    // The policy's episode: the same steps and outcome as `poco eval` gives this seed.
    let out = dir.join("policy.gif");
    let render = poco()
        .args([
            "render",
            "--episode",
            "--seed",
            "100003",
            "--every",
            "40",
            "--run",
        ])
        .arg(&run)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(render.status.success(), "{render:?}");
    let said = String::from_utf8_lossy(&render.stdout).to_string();
    let eval = poco()
        .args([
            "eval",
            "--episodes",
            "1",
            "--workers",
            "1",
            "--seed",
            "100003",
            "--json",
            "--run",
        ])
        .arg(&run)
        .output()
        .unwrap();
    assert!(eval.status.success(), "{eval:?}");
    let report: serde_json::Value = serde_json::from_slice(&eval.stdout).unwrap();
    let episode = &report["per_episode"][0];
    let steps = episode["steps"].as_u64().unwrap() as usize;
    let verdict = if episode["success"].as_bool().unwrap() {
        "success"
    } else {
        "failure"
    };
    assert!(
        said.contains(&format!("{verdict} after {steps} steps")),
        "{said}"
    );
    // A frame after the reset, every 40th step and the last.
    let expected = 1 + steps / 40 + usize::from(!steps.is_multiple_of(40));
    assert!(
        said.contains(&format!("({expected} frames of 1104×830 px)")),
        "{said}"
    );
    assert_eq!(gif_frames(&std::fs::read(&out).unwrap()), expected);
    // The expert's episode without a run; only the animation is left in the folder.
    let out = dir.join("expert.gif");
    let render = poco()
        .args([
            "render",
            "--episode",
            "--task",
            "plug-insert",
            "--seed",
            "2",
            "--every",
            "25",
        ])
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(render.status.success(), "{render:?}");
    assert!(String::from_utf8_lossy(&render.stdout).contains("expert: measured — success"));
    let mut names: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    names.sort();
    assert_eq!(names, ["expert.gif", "policy.gif"]);
    // A GIF is asked for by name, and --run needs --episode.
    let wrong = poco()
        .args(["render", "--episode", "--task", "plug-insert", "--out"])
        .arg(dir.join("x.png"))
        .output()
        .unwrap();
    assert!(!wrong.status.success());
    assert!(String::from_utf8_lossy(&wrong.stderr).contains("must end in .gif with --episode"));
    let wrong = poco()
        .args(["render", "--task", "plug-insert", "--run"])
        .arg(&run)
        .arg("--out")
        .arg(dir.join("x.png"))
        .output()
        .unwrap();
    assert!(!wrong.status.success());
}
