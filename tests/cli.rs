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
