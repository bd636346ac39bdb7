//! Shared helpers of the end-to-end tests: the workspace root and the `wvbi` binary.
#![allow(dead_code)]
// Test helpers: a failure here is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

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

/// Builds binary `bin` of package `package` with the profile of this test and returns its path.
fn build(package: &str, bin: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let profile_dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target/<profile>")
        .to_path_buf();
    let release = profile_dir.file_name().is_some_and(|n| n == "release");
    let mut cmd = Command::new(env!("CARGO"));
    cmd.args(["build", "-q", "-p", package, "--bin", bin])
        .current_dir(root());
    if release {
        cmd.arg("--release");
    }
    let status = cmd.status().expect("cargo runs");
    assert!(status.success(), "building {bin} failed");
    profile_dir.join(bin)
}

/// Path of the `wvbi` binary of the same profile as this test, built on first use.
pub fn wvbi() -> &'static Path {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| build("wvbi-coordinator", "wvbi"))
}

pub fn run(args: &[&str]) -> std::process::Output {
    Command::new(wvbi())
        .args(args)
        .current_dir(root())
        .output()
        .expect("wvbi runs")
}

/// Runs the own-bridge example campaign (`examples/own-bridge/campaign.toml`) into the database `db`,
/// quietly.
pub fn run_own_bridge(db: &str) -> std::process::Output {
    run(&[
        "run",
        "examples/own-bridge/campaign.toml",
        "--db",
        db,
        "--quiet",
    ])
}

/// Path of the `wvbi-worker` binary of the same profile as this test, built on first use.
pub fn wvbi_worker() -> &'static Path {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| build("wvbi-worker", "wvbi-worker"))
}

/// Runs `wvbi` in `dir`.
pub fn run_in(dir: &Path, args: &[&str]) -> std::process::Output {
    Command::new(wvbi())
        .args(args)
        .current_dir(dir)
        .output()
        .expect("wvbi runs")
}

/// Writes a small campaign of the paper's shape into `dir` (the example bridge and vehicles, by absolute
/// path) with the given `[matrix]` body, and returns its path.
pub fn tiny_campaign(dir: &Path, name: &str, matrix: &str) -> PathBuf {
    let ex = root().join("examples");
    let text = std::fs::read_to_string(ex.join("quick.toml")).expect("examples/quick.toml");
    let head = text.split("[matrix]").next().expect("matrix section");
    let head = head
        .replace("name = \"quick\"", &format!("name = \"{name}\""))
        .replace(
            "bridge = \"orwell.toml\"",
            &format!("bridge = \"{}\"", ex.join("orwell.toml").display()),
        )
        .replace(
            "file = \"vehicles/",
            &format!("file = \"{}/vehicles/", ex.display()),
        );
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, format!("{head}[matrix]\n{matrix}")).expect("write campaign");
    path
}

/// The matrix of the end-to-end farm tests: Lane 1 at 70° and Lane 4 at 110° (one shared wind group),
/// one gust, one vehicle, a seven-rung ladder stopped at the first accident, `records` records.
pub fn tiny_matrix(records: u64) -> String {
    format!(
        "cases = [{{ lane = 1, beta_deg = [70] }}, {{ lane = 4, beta_deg = [110] }}]\n\
         gusts_m_s = [28.16]\nvehicles = [\"vehicle1\"]\n\
         speeds = {{ from = 20, to = 80, step = 10, unit = \"mph\" }}\nrecords = {records}\n\n\
         [policy]\nstop_at_first_accident = true\nlease_s = 20\nmax_attempts = 3\n"
    )
}

/// The stdout of a command that must succeed (else the test fails, showing both streams).
pub fn ok(out: &std::process::Output) -> String {
    assert!(
        out.status.success(),
        "command failed ({:?}):\nstdout:\n{}\nstderr:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The names in a directory, sorted.
pub fn listing(d: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(d)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    v.sort();
    v
}

/// A `wvbi-worker` process (one solver thread, 256 MiB cache) on the coordinator at `addr`, started in
/// `dir`, its output discarded.
pub fn worker(dir: &Path, addr: &str, token: &str) -> std::process::Child {
    Command::new(wvbi_worker())
        .args(["--coordinator", &format!("http://{addr}"), "--token", token])
        .args(["--threads", "1", "--cache-mb", "256"])
        .current_dir(dir)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("wvbi-worker starts")
}

/// Waits (bounded) until `cond` holds, polling every 100 ms; fails the test after `timeout_s`.
pub fn wait_for(what: &str, timeout_s: u64, mut cond: impl FnMut() -> bool) {
    let t0 = std::time::Instant::now();
    while !cond() {
        assert!(
            t0.elapsed() < std::time::Duration::from_secs(timeout_s),
            "timed out after {timeout_s} s waiting for {what}"
        );
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
}

/// Waits (bounded) for `child` to exit; kills it and fails the test after `timeout_s`.
pub fn wait_exit(child: &mut std::process::Child, timeout_s: u64) -> std::process::ExitStatus {
    let t0 = std::time::Instant::now();
    loop {
        if let Some(s) = child.try_wait().expect("try_wait") {
            return s;
        }
        if t0.elapsed() > std::time::Duration::from_secs(timeout_s) {
            let _ = child.kill();
            panic!("process did not exit within {timeout_s} s");
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
}
