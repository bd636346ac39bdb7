//! The fault suite (docs/testing.md, "Fault suite"; the last full run is in docs/farm.md): one served
//! campaign with several workers, random `kill -9`s of the coordinator and of workers and SIGSTOPped
//! workers, each restarted or continued; then completion. The results must be identical to an
//! uninterrupted run on every physics column, the database sound (`wvbi verify`: `PRAGMA
//! integrity_check` ok, no foreign-key violation, results and job states agree), no job stored twice,
//! and a poison job (made to fail on every attempt by the test-only fault injection,
//! `WVBI_FAULT_FAIL_JOBS`) parked with its error after the attempt cap while the rest finishes.
//!
//! `fault_suite_short` runs in CI (a small campaign, a few faults). The full suite is ignored by
//! default: `cargo test --release -p wvbi-tests --test fault_suite -- --ignored fault_suite`. Both draw
//! their faults from a seed (`WVBI_FAULT_SEED=N` to choose it); the timing of the processes is not
//! reproducible, so a seed reproduces the sequence of faults, not the exact interleaving.

// Test helpers: a failure here is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::{
    assert_same_as_reference, ok, physics_rows, run_in, tiny_campaign, wvbi, wvbi_worker, Serve,
};

/// The poison job: lane 1 at β = 70°, record 1, the lowest rung (20 mph), which every ladder runs.
const POISON: &str = "beta=70,record=1,speed=8.9408";
const TOKEN: &str = "fault-suite-token";

/// What one run of the suite does.
struct Plan {
    /// Records per case of the campaign (two cases, a seven-rung ladder each).
    records: u64,
    /// Faults to inject (fewer when the campaign completes first).
    faults: usize,
    /// Worker processes.
    workers: usize,
    /// The seed of the fault sequence, unless `WVBI_FAULT_SEED` is set.
    seed: u64,
}

/// xorshift64*: the fault sequence from a seed, without a dependency.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
}

/// The suite's matrix: the end-to-end tests' two cases with short leases, so that a stopped worker's
/// leases expire within seconds.
fn matrix(records: u64) -> String {
    format!(
        "cases = [{{ lane = 1, beta_deg = [70] }}, {{ lane = 4, beta_deg = [110] }}]\n\
         gusts_m_s = [28.16]\nvehicles = [\"vehicle1\"]\n\
         speeds = {{ from = 20, to = 80, step = 10, unit = \"mph\" }}\nrecords = {records}\n\n\
         [policy]\nstop_at_first_accident = true\nlease_s = 4\nmax_attempts = 3\n"
    )
}

fn status(dir: &Path, db: &str) -> serde_json::Value {
    serde_json::from_str(&ok(&run_in(dir, &["status", "--db", db, "--json"]))).expect("status JSON")
}

fn done(dir: &Path, db: &str) -> i64 {
    status(dir, db)["jobs"]["done"].as_i64().unwrap_or(0)
}

fn serve(dir: &Path, campaign: &Path, listen: &str) -> Serve {
    common::serve(dir, campaign, "farm.sqlite", listen, TOKEN)
}

/// A worker with the poison job switched on.
fn worker(dir: &Path, addr: &str) -> Child {
    Command::new(wvbi_worker())
        .args(["--coordinator", &format!("http://{addr}"), "--token", TOKEN])
        .args([
            "--threads",
            "1",
            "--cache-mb",
            "256",
            "--give-up-after",
            "10",
        ])
        .env("WVBI_FAULT_FAIL_JOBS", POISON)
        .current_dir(dir)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("wvbi-worker starts")
}

fn signal(pid: u32, sig: &str) {
    let st = Command::new("kill")
        .args([sig, &pid.to_string()])
        .status()
        .expect("kill runs");
    assert!(st.success(), "kill {sig} {pid}");
}

fn wait_exit(child: &mut Child, timeout: Duration) -> Option<std::process::ExitStatus> {
    let t0 = Instant::now();
    loop {
        if let Some(s) = child.try_wait().expect("try_wait") {
            return Some(s);
        }
        if t0.elapsed() > timeout {
            return None;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Every process of the run, killed when the test ends however it ends.
struct Procs {
    serve: Option<Serve>,
    workers: Vec<Child>,
}

impl Drop for Procs {
    fn drop(&mut self) {
        let all = self
            .serve
            .iter_mut()
            .map(|s| &mut s.child)
            .chain(self.workers.iter_mut());
        for c in all {
            let _ = Command::new("kill")
                .args(["-CONT", &c.id().to_string()])
                .stderr(Stdio::null())
                .status();
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn run_suite(plan: &Plan) {
    let seed = std::env::var("WVBI_FAULT_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(plan.seed);
    eprintln!(
        "fault suite: seed {seed} (WVBI_FAULT_SEED={seed} repeats the fault sequence), {} faults, {} workers, {} records",
        plan.faults, plan.workers, plan.records
    );
    let mut rng = Rng(seed.max(1));
    let tmp = tempfile::tempdir().expect("tempdir");
    let dir = tmp.path();
    let campaign = tiny_campaign(dir, "faults", &matrix(plan.records));
    let c = campaign.to_str().unwrap();

    // The reference: one uninterrupted local run with the same poison job.
    let out = Command::new(wvbi())
        .args(["run", c, "--db", "ref.sqlite", "--workers", "2", "--quiet"])
        .env("WVBI_FAULT_FAIL_JOBS", POISON)
        .current_dir(dir)
        .output()
        .expect("wvbi run");
    ok(&out);
    let reference = physics_rows(&ok(&run_in(
        dir,
        &["results", "--db", "ref.sqlite", "--csv"],
    )));
    let ref_vc = ok(&run_in(
        dir,
        &["results", "--db", "ref.sqlite", "--vc", "--csv"],
    ));
    let ref_status = status(dir, "ref.sqlite");
    assert_eq!(
        ref_status["jobs"]["failed"], 1,
        "the poison job is parked: {ref_status}"
    );
    let total = ref_status["jobs"]["done"].as_i64().unwrap();
    assert_eq!(total as usize, reference.len());

    eprintln!(
        "fault suite: the uninterrupted run stored {total} results and parked the poison job"
    );
    let t0 = Instant::now();
    let s = serve(dir, &campaign, "127.0.0.1:0");
    let addr = s.addr.clone();
    let mut p = Procs {
        serve: Some(s),
        workers: (0..plan.workers).map(|_| worker(dir, &addr)).collect(),
    };
    let mut log: Vec<String> = Vec::new();
    let mut last = 0i64;
    for _ in 0..plan.faults {
        // Let the campaign move on by one or two results (bounded), unless it completes.
        let want = last + 1 + rng.below(2) as i64;
        let t = Instant::now();
        let complete = loop {
            let d = done(dir, "farm.sqlite");
            if d >= want || d >= total {
                last = d;
                break d >= total;
            }
            assert!(
                t.elapsed() < Duration::from_secs(180),
                "no progress to {want} results within 180 s (at {d}); faults so far: {log:?}"
            );
            std::thread::sleep(Duration::from_millis(100));
        };
        if complete {
            break;
        }
        let at = format!(
            "{:.1} s, {last}/{total} results",
            t0.elapsed().as_secs_f64()
        );
        match rng.below(3) {
            0 => {
                let s = p.serve.as_mut().expect("serving");
                s.child.kill().expect("kill -9 the coordinator");
                let _ = s.child.wait();
                std::thread::sleep(Duration::from_millis(rng.below(1000)));
                p.serve = Some(serve(dir, &campaign, &addr));
                log.push(format!("{at}: kill -9 coordinator, restarted"));
            }
            1 => {
                let i = rng.below(plan.workers as u64) as usize;
                p.workers[i].kill().expect("kill -9 a worker");
                let _ = p.workers[i].wait();
                p.workers[i] = worker(dir, &addr);
                log.push(format!("{at}: kill -9 worker {i}, restarted"));
            }
            _ => {
                let i = rng.below(plan.workers as u64) as usize;
                let pid = p.workers[i].id();
                let ms = 500 + rng.below(6000);
                signal(pid, "-STOP");
                std::thread::sleep(Duration::from_millis(ms));
                signal(pid, "-CONT");
                log.push(format!("{at}: SIGSTOP worker {i} for {ms} ms, continued"));
            }
        }
    }
    for l in &log {
        eprintln!("fault: {l}");
    }
    let serve_exit = wait_exit(
        &mut p.serve.as_mut().expect("serving").child,
        Duration::from_secs(300),
    );
    assert!(
        serve_exit.is_some_and(|s| s.success()),
        "serve exits 0 once the campaign is complete ({serve_exit:?}); faults: {log:?}"
    );
    // A worker is told the campaign is complete and exits 0, unless the coordinator had stopped
    // lingering for it (it was stopped longer than a lease when the campaign completed): it then gives
    // up on the vanished coordinator after `--give-up-after` with status 4.
    let mut told = 0;
    for (i, w) in p.workers.iter_mut().enumerate() {
        let st = wait_exit(w, Duration::from_secs(60));
        let code = st.and_then(|s| s.code());
        assert!(
            matches!(code, Some(0 | 4)),
            "worker {i} exits 0 or 4: {st:?}"
        );
        told += usize::from(code == Some(0));
    }
    assert!(
        told >= 1,
        "a running worker is told the campaign is complete"
    );
    eprintln!(
        "fault suite: {} faults, complete after {:.1} s",
        log.len(),
        t0.elapsed().as_secs_f64()
    );

    assert_same_as_reference(dir, "farm.sqlite", &reference, &ref_vc);
    let st = status(dir, "farm.sqlite");
    assert_eq!(
        st["jobs"]["failed"], 1,
        "only the poison job is parked: {st}"
    );
    assert_eq!(st["jobs"]["done"], total, "{st}");
    let failed = ok(&run_in(dir, &["failed", "--db", "farm.sqlite"]));
    // Parked after its three attempts with the injected error, reported by the last attempt or (when
    // the last ended by a lease expiry: a worker killed or stopped while it held the job) by an earlier
    // one. A coordinator restarted since that report no longer knows it: then only the expiry shows.
    let row = failed.lines().nth(1).unwrap_or_default();
    let cols: Vec<&str> = row.split_whitespace().collect();
    assert_eq!(cols.get(8), Some(&"3"), "parked after 3 attempts: {failed}");
    assert!(
        row.contains("fault injection: this job is made to fail")
            || row.trim_end().ends_with("lease expired"),
        "the parked job keeps its error: {failed}"
    );
    eprintln!("fault suite: parked: {row}");
    let v: serde_json::Value = serde_json::from_str(&ok(&run_in(
        dir,
        &["verify", "--db", "farm.sqlite", "--json"],
    )))
    .expect("verify JSON");
    assert_eq!(v["integrity_check"], serde_json::json!(["ok"]), "{v}");
    assert_eq!(v["problems"], serde_json::json!([]), "{v}");
    assert_eq!(v["results"], total, "{v}");
}

#[test]
fn fault_suite_short() {
    run_suite(&Plan {
        records: 12,
        faults: 5,
        workers: 2,
        seed: 11,
    });
}

/// The full suite: `cargo test --release -p wvbi-tests --test fault_suite -- --ignored fault_suite`.
#[test]
#[ignore = "the full fault suite takes minutes; run it with --ignored"]
fn fault_suite() {
    run_suite(&Plan {
        records: 60,
        faults: 20,
        workers: 3,
        seed: 16,
    });
}
