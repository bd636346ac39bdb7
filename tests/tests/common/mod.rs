//! Shared helpers of the end-to-end tests: the workspace root and the `wvbi` binary.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

/// The workspace root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root")
        .to_path_buf()
}

/// Path of the `wvbi` binary of the same profile as this test, built on first use.
pub fn wvbi() -> &'static Path {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| {
        let exe = std::env::current_exe().expect("test executable path");
        let profile_dir = exe
            .parent()
            .and_then(Path::parent)
            .expect("target/<profile>")
            .to_path_buf();
        let release = profile_dir.file_name().is_some_and(|n| n == "release");
        let mut cmd = Command::new(env!("CARGO"));
        cmd.args(["build", "-q", "-p", "wvbi-coordinator", "--bin", "wvbi"])
            .current_dir(root());
        if release {
            cmd.arg("--release");
        }
        let status = cmd.status().expect("cargo runs");
        assert!(status.success(), "building wvbi failed");
        profile_dir.join("wvbi")
    })
}

pub fn run(args: &[&str]) -> std::process::Output {
    Command::new(wvbi())
        .args(args)
        .current_dir(root())
        .output()
        .expect("wvbi runs")
}
