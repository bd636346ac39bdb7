//! End-to-end tests of signals and arguments: `wvbi-worker` ends within seconds on SIGTERM or SIGINT
//! whatever it is doing (running jobs, retrying a coordinator that is down or stopped), and `serve` and
//! `run` refuse bad arguments before they create any file. Every process binds 127.0.0.1 only and is
//! killed at the end.

// Test helpers: a failure here is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::{listing, run_in, tiny_campaign, tiny_matrix, wvbi};

const TOKEN: &str = "signals-test-token-0123456789";

/// Kills the child at drop (a failed assertion leaves no process behind).
struct Proc(Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn signal(p: &Proc, sig: &str) {
    assert!(Command::new("kill")
        .args([&format!("-{sig}"), &p.0.id().to_string()])
        .status()
        .unwrap()
        .success());
}

/// Waits for the process to exit, at most `limit`; returns its status and how long it took.
fn exit_within(p: &mut Proc, limit: Duration) -> (std::process::ExitStatus, Duration) {
    let t0 = Instant::now();
    loop {
        if let Some(s) = p.0.try_wait().unwrap() {
            return (s, t0.elapsed());
        }
        assert!(
            t0.elapsed() < limit,
            "the process did not exit within {limit:?}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn serve(dir: &Path, campaign: &Path, db: &str, listen: &str) -> (Proc, String) {
    let mut child = Command::new(wvbi())
        .arg("serve")
        .arg(campaign)
        .args(["--listen", listen, "--db", db, "--token", TOKEN])
        .current_dir(dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let addr = line.trim().to_string();
    assert!(addr.starts_with("127.0.0.1:"), "{addr}");
    (Proc(child), addr)
}

fn worker(dir: &Path, addr: &str) -> Proc {
    Proc(common::worker(dir, addr, TOKEN))
}

fn status(dir: &Path, db: &str) -> serde_json::Value {
    let o = run_in(dir, &["status", "--db", db, "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

fn wait_for(what: &str, mut cond: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !cond() {
        assert!(t0.elapsed() < Duration::from_secs(120), "timed out: {what}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// A free loopback port nothing listens on.
fn dead_port() -> String {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    l.local_addr().unwrap().to_string()
}

#[test]
fn the_worker_ends_on_sigterm_or_sigint_within_seconds_in_every_state() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let campaign = tiny_campaign(dir, "tiny", &tiny_matrix(8));
    let few = Duration::from_secs(8);

    // Never registered: the coordinator is not there.
    let mut w = worker(dir, &dead_port());
    std::thread::sleep(Duration::from_millis(800));
    signal(&w, "INT");
    let (st, took) = exit_within(&mut w, few);
    assert!(st.success(), "{st:?}");
    eprintln!("unreachable at registration: exited {took:?} after SIGINT");

    // Running jobs with the coordinator up: it hands back what it has not started and exits.
    let (mut s, addr) = serve(dir, &campaign, "f.sqlite", "127.0.0.1:0");
    let mut w = worker(dir, &addr);
    wait_for("a first result", || {
        status(dir, "f.sqlite")["jobs"]["done"].as_i64() >= Some(1)
    });
    signal(&w, "TERM");
    let (st, took) = exit_within(&mut w, few);
    assert!(st.success(), "{st:?}");
    eprintln!("running jobs: exited {took:?} after SIGTERM");
    assert_eq!(
        status(dir, "f.sqlite")["jobs"]["leased"],
        0,
        "nothing stays leased"
    );

    // Jobs in flight, then the coordinator goes away (kill -9): the worker keeps retrying until it is
    // told to stop, then exits at once (before, it retried for 100 s through every SIGTERM).
    let mut w = worker(dir, &addr);
    let done0 = status(dir, "f.sqlite")["jobs"]["done"].as_i64().unwrap();
    wait_for("another result", || {
        status(dir, "f.sqlite")["jobs"]["done"].as_i64() > Some(done0)
    });
    s.0.kill().unwrap();
    s.0.wait().unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    assert!(
        w.0.try_wait().unwrap().is_none(),
        "the worker waits for the coordinator"
    );
    signal(&w, "TERM");
    let (st, took) = exit_within(&mut w, few);
    assert!(st.success(), "{st:?}");
    eprintln!("coordinator down: exited {took:?} after SIGTERM");

    // The coordinator is stopped (SIGSTOP: calls hang rather than fail): the worker gives up on its
    // answer at the end of its grace period.
    let (s, addr) = serve(dir, &campaign, "f.sqlite", &addr);
    let mut w = worker(dir, &addr);
    let done0 = status(dir, "f.sqlite")["jobs"]["done"].as_i64().unwrap();
    wait_for("a result after the restart", || {
        status(dir, "f.sqlite")["jobs"]["done"].as_i64() > Some(done0)
    });
    signal(&s, "STOP");
    std::thread::sleep(Duration::from_millis(500));
    signal(&w, "TERM");
    let (st, took) = exit_within(&mut w, few);
    signal(&s, "CONT");
    assert!(st.success(), "{st:?}");
    eprintln!("coordinator stopped: exited {took:?} after SIGTERM");
}

#[test]
fn serve_and_run_refuse_bad_arguments_before_creating_any_file() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let campaign = tiny_campaign(dir, "tiny", &tiny_matrix(1));
    let c = campaign.to_str().unwrap();
    std::fs::write(dir.join("empty-token"), "\n").unwrap();
    std::fs::write(dir.join("short-token"), "sixteen-minus-1\n").unwrap();
    std::fs::create_dir(dir.join("adir")).unwrap();
    let held = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let busy = held.local_addr().unwrap().to_string();
    let metrics_busy = format!("--metrics-listen {busy}: cannot bind");
    let before = listing(dir);
    let serve = |extra: &[&str]| {
        let mut a = vec!["serve", c, "--db", "s.sqlite"];
        a.extend_from_slice(extra);
        a.iter().map(|s| s.to_string()).collect::<Vec<_>>()
    };
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            serve(&["--listen", "127.0.0.1:0", "--token", ""]),
            "the token is empty",
        ),
        (
            serve(&["--listen", "127.0.0.1:0", "--token", "x"]),
            "at least 16",
        ),
        (
            serve(&["--listen", "127.0.0.1:0", "--token-file", "short-token"]),
            "at least 16",
        ),
        (
            serve(&["--listen", "127.0.0.1:0", "--token-file", "empty-token"]),
            "empty",
        ),
        (
            serve(&["--listen", "127.0.0.1:0", "--token-file", "missing"]),
            "missing: cannot read",
        ),
        (
            serve(&["--listen", "nowhere", "--token", TOKEN]),
            "--listen nowhere",
        ),
        (serve(&["--listen", &busy, "--token", TOKEN]), "cannot bind"),
        (
            serve(&[
                "--listen",
                "127.0.0.1:0",
                "--metrics-listen",
                "localhost",
                "--token",
                TOKEN,
            ]),
            "--metrics-listen localhost: expected IP:PORT",
        ),
        (
            serve(&[
                "--listen",
                "127.0.0.1:0",
                "--metrics-listen",
                &busy,
                "--token",
                TOKEN,
            ]),
            metrics_busy.as_str(),
        ),
        (
            serve(&["--listen", "127.0.0.1:0", "--log-format", "xml"]),
            "[possible values: text, json]",
        ),
        (
            vec![
                "serve",
                c,
                "--db",
                "adir",
                "--listen",
                "127.0.0.1:0",
                "--token",
                TOKEN,
            ]
            .into_iter()
            .map(String::from)
            .collect(),
            "adir: not a wvbi campaign database",
        ),
        (
            vec!["run", c, "--db", "adir", "--quiet"]
                .into_iter()
                .map(String::from)
                .collect(),
            "adir: not a wvbi campaign database",
        ),
    ];
    for (args, says) in cases {
        let a: Vec<&str> = args.iter().map(|s| s.as_str()).collect();
        let o = run_in(dir, &a);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{a:?} succeeded");
        assert!(err.contains(says), "{a:?}: `{says}` not in: {err}");
        assert_eq!(listing(dir), before, "{a:?} left a file behind");
        assert!(
            listing(&dir.join("adir")).is_empty(),
            "{a:?} wrote into adir"
        );
    }
}
