//! A command whose stdout is closed early (`wvbi plan FILE | head -c1`) ends quietly: status 0, no panic.

// Test helpers: a failure here is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::io::Read;
use std::process::{Command, Stdio};

/// Runs `wvbi ARGS` with stdout a pipe whose reading end is closed before the command writes.
fn closed_stdout(args: &[&str]) -> (std::process::ExitStatus, String) {
    let mut child = Command::new(common::wvbi())
        .args(args)
        .current_dir(common::root())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("wvbi starts");
    drop(child.stdout.take());
    let mut stderr = String::new();
    if let Some(mut e) = child.stderr.take() {
        e.read_to_string(&mut stderr).expect("stderr");
    }
    (child.wait().expect("wvbi ends"), stderr)
}

#[test]
fn plan_with_a_closed_stdout_exits_quietly() {
    for args in [
        &["plan", "examples/quick.toml"][..],
        &["plan", "examples/quick.toml", "--json"][..],
        &["--help"][..],
    ] {
        let (status, stderr) = closed_stdout(args);
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
        assert!(status.success(), "{args:?}: {status}, stderr: {stderr}");
    }
}
