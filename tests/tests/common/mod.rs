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

/// The workspace's binaries (`wvbi`, `wvbi-worker`) with the profile of this test: their folder,
/// `target/<profile>`, after one `cargo build --workspace --tests --bins` per `cargo test` run.
///
/// Under `cargo test --workspace` that build finds everything fresh: it asks for the same units as
/// the test run (the same packages, targets and so the same unified features). A narrower build
/// (`-p wvbi-coordinator --bin wvbi`) resolves other features for shared dependencies and rebuilds
/// them, minutes on two cores. Run alone (`cargo test -p wvbi-tests`) it builds what the workspace's
/// tests need once. Checking that everything is fresh still takes seconds, so the first test binary
/// of a `cargo test` run leaves a stamp named after that cargo process (its id and start time, from
/// `/proc`) and the others skip the build.
fn binaries() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let exe = std::env::current_exe().expect("test executable path");
        let profile_dir = exe
            .parent()
            .and_then(Path::parent)
            .expect("target/<profile>")
            .to_path_buf();
        let stamp = cargo_run_id().map(|id| profile_dir.join(format!(".wvbi-tests-built-{id}")));
        if stamp.as_ref().is_some_and(|s| s.exists()) {
            return profile_dir;
        }
        let release = profile_dir.file_name().is_some_and(|n| n == "release");
        let mut cmd = Command::new(env!("CARGO"));
        cmd.args(["build", "-q", "--workspace", "--tests", "--bins"])
            .current_dir(root());
        if release {
            cmd.arg("--release");
        }
        // Cargo gives this test process the variables of its package (CARGO_MANIFEST_DIR,
        // CARGO_PKG_*, …). The cargo that built the workspace did not have them, and a dependency's
        // build script that watches one (ring's: `rerun-if-env-changed=CARGO_MANIFEST_DIR`) would
        // make this build rerun it and rebuild everything above it.
        for (key, _) in std::env::vars_os() {
            let k = key.to_string_lossy();
            if k.starts_with("CARGO_PKG_")
                || k.starts_with("CARGO_MANIFEST_")
                || k.starts_with("CARGO_BIN_")
                || k.starts_with("CARGO_CRATE_")
                || k == "CARGO_PRIMARY_PACKAGE"
                || k == "CARGO_TARGET_TMPDIR"
                || k == "OUT_DIR"
            {
                cmd.env_remove(&key);
            }
        }
        let status = cmd.status().expect("cargo runs");
        assert!(status.success(), "building the workspace's binaries failed");
        if let Some(stamp) = stamp {
            // Stamps of earlier runs go; a failed write only costs the next binary a build check.
            if let Ok(entries) = std::fs::read_dir(&profile_dir) {
                for e in entries.flatten() {
                    if e.file_name()
                        .to_string_lossy()
                        .starts_with(".wvbi-tests-built-")
                    {
                        let _ = std::fs::remove_file(e.path());
                    }
                }
            }
            let _ = std::fs::write(&stamp, b"");
        }
        profile_dir
    })
}

/// The `cargo test` run this test process belongs to: its parent's process id and start time (in
/// clock ticks since boot, field 22 of `/proc/PID/stat`), so that a reused process id is another
/// run. `None` off Linux or when the parent is not cargo.
fn cargo_run_id() -> Option<String> {
    let ppid = std::os::unix::process::parent_id();
    let comm = std::fs::read_to_string(format!("/proc/{ppid}/comm")).ok()?;
    if comm.trim() != "cargo" {
        return None;
    }
    let stat = std::fs::read_to_string(format!("/proc/{ppid}/stat")).ok()?;
    // The command name (field 2) is in parentheses and may hold spaces: count from after it.
    let after = stat.rsplit_once(')')?.1;
    let start = after.split_whitespace().nth(19)?;
    Some(format!("{ppid}-{start}"))
}

/// Path of the `wvbi` binary of the same profile as this test, built on first use.
pub fn wvbi() -> &'static Path {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| binaries().join("wvbi"))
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
    BIN.get_or_init(|| binaries().join("wvbi-worker"))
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

/// Rows of `wvbi results --csv` keyed by (β, lane, gust, vehicle, record, speed), with the columns that
/// must not depend on who computed a result or when (η maxima with where and when, mode, steps, seeds).
pub fn physics_rows(csv: &str) -> std::collections::BTreeMap<String, String> {
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).expect(name);
    let key_cols: Vec<usize> = ["beta_deg", "lane", "u3s_m_s", "vehicle", "record", "speed"]
        .iter()
        .map(|c| col(c))
        .collect();
    let skip: Vec<usize> = ["job_id", "attempt", "worker_id", "wall_time_ms"]
        .iter()
        .map(|c| col(c))
        .collect();
    let mut out = std::collections::BTreeMap::new();
    for l in lines {
        let f: Vec<&str> = l.split(',').collect();
        assert_eq!(f.len(), header.len(), "row `{l}`");
        let key: Vec<&str> = key_cols.iter().map(|&i| f[i]).collect();
        let val: Vec<&str> = (0..f.len())
            .filter(|i| !skip.contains(i) && !key_cols.contains(i))
            .map(|i| f[i])
            .collect();
        let prev = out.insert(key.join(","), val.join(","));
        assert!(prev.is_none(), "a job appears twice: {l}");
    }
    out
}

/// The reference of the farm tests: one uninterrupted local `wvbi run` of `campaign` (two solver
/// threads) into `db` in `dir`; returns its [`physics_rows`] and its `results --vc --csv`.
pub fn reference_run(
    dir: &Path,
    campaign: &str,
    db: &str,
) -> (std::collections::BTreeMap<String, String>, String) {
    ok(&run_in(
        dir,
        &["run", campaign, "--db", db, "--workers", "2", "--quiet"],
    ));
    let rows = physics_rows(&ok(&run_in(dir, &["results", "--db", db, "--csv"])));
    let vc = ok(&run_in(dir, &["results", "--db", db, "--vc", "--csv"]));
    (rows, vc)
}

/// Asserts that database `db` in `dir` holds exactly the results of the reference (the same jobs, each
/// with the same [`physics_rows`] columns) and the same V_c CSV; returns its `results --csv`.
pub fn assert_same_as_reference(
    dir: &Path,
    db: &str,
    reference: &std::collections::BTreeMap<String, String>,
    ref_vc: &str,
) -> String {
    let csv = ok(&run_in(dir, &["results", "--db", db, "--csv"]));
    let got = physics_rows(&csv);
    assert_eq!(got.len(), reference.len(), "none missing, none extra");
    for (k, v) in reference {
        assert_eq!(
            got.get(k),
            Some(v),
            "job {k}: identical η to the uninterrupted run"
        );
    }
    assert_eq!(
        ok(&run_in(dir, &["results", "--db", db, "--vc", "--csv"])),
        ref_vc
    );
    csv
}

/// A `wvbi serve` process and the address it printed.
pub struct Serve {
    pub child: std::process::Child,
    pub addr: String,
}

/// `wvbi serve CAMPAIGN --listen LISTEN --db DB --token TOKEN` in `dir`, its stderr discarded; waits for
/// the bound address it prints first.
pub fn serve(dir: &Path, campaign: &Path, db: &str, listen: &str, token: &str) -> Serve {
    serve_with(dir, campaign, db, listen, token, &[])
}

/// [`serve`] with more arguments.
pub fn serve_with(
    dir: &Path,
    campaign: &Path,
    db: &str,
    listen: &str,
    token: &str,
    extra: &[&str],
) -> Serve {
    let mut child = Command::new(wvbi())
        .args(["serve"])
        .arg(campaign)
        .args(["--listen", listen, "--db", db, "--token", token])
        .args(extra)
        .current_dir(dir)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("wvbi serve starts");
    use std::io::BufRead;
    let mut line = String::new();
    std::io::BufReader::new(child.stdout.take().expect("stdout"))
        .read_line(&mut line)
        .expect("serve prints its address");
    let addr = line.trim().to_string();
    assert!(
        addr.starts_with("127.0.0.1:") && !addr.ends_with(":0"),
        "first line is the bound address, got `{addr}`"
    );
    Serve { child, addr }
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
