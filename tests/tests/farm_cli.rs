//! End-to-end tests of the campaign farm with real processes on loopback: `wvbi run` (complete, resume,
//! extend, refuse), `wvbi serve` with two `wvbi-worker` processes where a worker and the coordinator are
//! `kill -9`'d, a wrong token, a malformed campaign, and the query commands.

// Test helpers: a failure here is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use common::{
    assert_same_as_reference, ok, physics_rows, reference_run, run_in, serve, serve_with,
    tiny_campaign, tiny_matrix, wait_exit, wait_for, worker, wvbi, wvbi_worker,
};

fn status(dir: &Path, db: &str) -> serde_json::Value {
    let s = ok(&run_in(dir, &["status", "--db", db, "--json"]));
    serde_json::from_str(&s).expect("status JSON")
}

fn done(dir: &Path, db: &str) -> i64 {
    status(dir, db)["jobs"]["done"].as_i64().unwrap_or(0)
}

#[test]
fn run_completes_resumes_extends_and_refuses_changes() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let dir = tmp.path();
    let campaign = tiny_campaign(dir, "tiny", &tiny_matrix(3));
    let c = campaign.to_str().expect("utf-8 path");
    let out = run_in(
        dir,
        &["run", c, "--db", "a.sqlite", "--workers", "2", "--quiet"],
    );
    ok(&out);
    let st = status(dir, "a.sqlite");
    let j = &st["jobs"];
    assert_eq!(
        j["waiting"].as_i64().unwrap()
            + j["ready"].as_i64().unwrap()
            + j["leased"].as_i64().unwrap(),
        0
    );
    assert_eq!(j["failed"], 0);
    let n_done = j["done"].as_i64().unwrap();
    assert_eq!(
        n_done + j["skipped"].as_i64().unwrap(),
        2 * 3 * 7,
        "every job is done or skipped"
    );
    let csv = ok(&run_in(dir, &["results", "--db", "a.sqlite", "--csv"]));
    let rows = physics_rows(&csv);
    assert_eq!(rows.len() as i64, n_done, "results lists every result once");
    // V_c per record: every ladder decided, consistent with the η of its rungs.
    let vc: serde_json::Value = serde_json::from_str(&ok(&run_in(
        dir,
        &["results", "--db", "a.sqlite", "--vc", "--json"],
    )))
    .expect("json");
    let vc = vc.as_array().expect("array");
    assert_eq!(vc.len(), 6);
    let all: serde_json::Value = serde_json::from_str(&ok(&run_in(
        dir,
        &["results", "--db", "a.sqlite", "--json"],
    )))
    .expect("json");
    for v in vc {
        let rungs: Vec<&serde_json::Value> = all
            .as_array()
            .unwrap()
            .iter()
            .filter(|r| r["beta_deg"] == v["beta_deg"] && r["record"] == v["record"])
            .collect();
        let first_accident = rungs
            .iter()
            .filter(|r| r["eta_g"].as_f64().unwrap() >= 1.0)
            .map(|r| r["speed_kmh"].as_f64().unwrap())
            .fold(f64::INFINITY, f64::min);
        let highest_safe_below = rungs
            .iter()
            .filter(|r| r["speed_kmh"].as_f64().unwrap() < first_accident)
            .map(|r| r["speed_kmh"].as_f64().unwrap())
            .fold(0.0, f64::max);
        assert_eq!(v["vc_kmh"].as_f64().unwrap(), highest_safe_below, "{v}");
        assert_eq!(v["censored"] == 1, first_accident.is_infinite(), "{v}");
        // The ladder stopped at the first accident: no rung above it ran.
        assert!(rungs
            .iter()
            .all(|r| r["speed_kmh"].as_f64().unwrap() <= first_accident));
    }

    // Filters pick one scenario.
    let lane4 = ok(&run_in(
        dir,
        &[
            "results", "--db", "a.sqlite", "--beta", "110", "--lane", "4", "--gust", "28.16",
            "--csv",
        ],
    ));
    let n4 = lane4.lines().count() - 1;
    assert!(n4 > 0 && n4 < rows.len());
    assert!(
        lane4
            .lines()
            .skip(1)
            .all(|l| l.contains(",110.0,4,28.16,vehicle1,")),
        "{lane4}"
    );

    // Again: nothing is redone and nothing changes.
    let out = run_in(dir, &["run", c, "--db", "a.sqlite", "--quiet"]);
    ok(&out);
    assert!(String::from_utf8_lossy(&out.stderr).contains("nothing left to run"));
    assert_eq!(
        ok(&run_in(dir, &["results", "--db", "a.sqlite", "--csv"])),
        csv
    );

    // Replay a stored job with its time histories: the same numbers, bit for bit.
    let first_job = csv
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .next()
        .unwrap()
        .to_string();
    let out = ok(&run_in(
        dir,
        &[
            "simulate", "--db", "a.sqlite", "--job", &first_job, "--out", "h.csv",
        ],
    ));
    assert!(
        out.contains("identical to the stored result, bit for bit"),
        "{out}"
    );
    let hist = std::fs::read_to_string(dir.join("h.csv")).expect("history");
    assert!(hist.lines().next().unwrap().starts_with("t,"));
    assert!(hist.lines().count() > 100);

    // A consistent copy, also of a live database.
    ok(&run_in(
        dir,
        &["backup", "--db", "a.sqlite", "--out", "b.sqlite"],
    ));
    assert_eq!(
        ok(&run_in(dir, &["results", "--db", "b.sqlite", "--csv"])),
        csv
    );

    // Adding records extends the campaign and keeps every result.
    tiny_campaign(dir, "tiny", &tiny_matrix(4));
    let out = run_in(dir, &["run", c, "--db", "a.sqlite", "--quiet"]);
    ok(&out);
    assert!(String::from_utf8_lossy(&out.stderr).contains("campaign extended (records 3 → 4)"));
    let rows4 = physics_rows(&ok(&run_in(dir, &["results", "--db", "a.sqlite", "--csv"])));
    assert!(rows4.len() > rows.len());
    for (k, v) in &rows {
        assert_eq!(rows4.get(k), Some(v), "result {k} kept unchanged");
    }

    // Any other change is refused with the list of what changed, and writes nothing.
    let text = std::fs::read_to_string(&campaign).unwrap();
    std::fs::write(
        &campaign,
        text.replace("seed = 20260101", "seed = 7")
            .replace("gusts_m_s = [28.16]", "gusts_m_s = [22.21]"),
    )
    .unwrap();
    let before = ok(&run_in(dir, &["results", "--db", "a.sqlite", "--csv"]));
    let out = run_in(dir, &["run", c, "--db", "a.sqlite", "--quiet"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("seed: 20260101 → 7"), "{err}");
    assert!(err.contains("matrix.gusts_m_s: 28.16 removed"), "{err}");
    assert_eq!(
        ok(&run_in(dir, &["results", "--db", "a.sqlite", "--csv"])),
        before
    );
}

#[test]
fn kill9_of_a_worker_and_of_the_coordinator_loses_and_repeats_nothing() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let dir = tmp.path();
    let campaign = tiny_campaign(dir, "tiny", &tiny_matrix(8));
    let c = campaign.to_str().unwrap();
    // The reference: one uninterrupted local run.
    let (reference, ref_vc) = reference_run(dir, c, "ref.sqlite");
    assert!(reference.len() >= 30, "{} results", reference.len());

    let token = "e2e-secret-token";
    let mut s = serve(dir, &campaign, "farm.sqlite", "127.0.0.1:0", token);
    let addr = s.addr.clone();
    let mut w1 = worker(dir, &addr, token);
    let mut w2 = worker(dir, &addr, token);
    wait_for("5 results", 120, || done(dir, "farm.sqlite") >= 5);
    w1.kill().expect("kill -9 worker 1");
    let _ = w1.wait();
    wait_for("12 results", 120, || done(dir, "farm.sqlite") >= 12);
    s.child.kill().expect("kill -9 the coordinator");
    let _ = s.child.wait();
    let at_kill = done(dir, "farm.sqlite");
    assert!(
        (at_kill as usize) < reference.len(),
        "the coordinator was killed mid-run ({at_kill} of {})",
        reference.len()
    );
    // Worker 2 keeps retrying; the coordinator comes back on the same address with a new worker.
    std::thread::sleep(Duration::from_millis(500));
    let mut s = serve(dir, &campaign, "farm.sqlite", &addr, token);
    let mut w3 = worker(dir, &addr, token);
    let st = wait_exit(&mut s.child, 240);
    assert!(st.success(), "serve exits 0 once the campaign is complete");
    assert!(wait_exit(&mut w2, 60).success());
    assert!(wait_exit(&mut w3, 60).success());

    assert_same_as_reference(dir, "farm.sqlite", &reference, &ref_vc);
    let st = status(dir, "farm.sqlite");
    assert_eq!(st["jobs"]["failed"], 0);
    // One worker row per worker process: w2 registered again after the coordinator's restart with its
    // instance id and got its id back.
    assert_eq!(st["workers"].as_array().unwrap().len(), 3, "{st}");
}

#[test]
fn a_wrong_token_is_refused_and_leases_nothing() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let dir = tmp.path();
    let campaign = tiny_campaign(dir, "tiny", &tiny_matrix(2));
    // Without --token, serve generates one into <db>.token (owner-only) on first start.
    let mut child = Command::new(wvbi())
        .arg("serve")
        .arg(&campaign)
        .args(["--listen", "127.0.0.1:0", "--db", "t.sqlite"])
        .current_dir(dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("serve starts");
    let mut addr = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut addr)
        .unwrap();
    let addr = addr.trim().to_string();
    let token_file = dir.join("t.sqlite.token");
    let meta = std::fs::metadata(&token_file).expect("token file generated");
    use std::os::unix::fs::PermissionsExt;
    assert_eq!(meta.permissions().mode() & 0o777, 0o600);
    let token = std::fs::read_to_string(&token_file).unwrap();
    assert_eq!(token.trim().len(), 64);

    // A second coordinator on the same database is refused while this one runs.
    let out = run_in(
        dir,
        &[
            "run",
            campaign.to_str().unwrap(),
            "--db",
            "t.sqlite",
            "--quiet",
        ],
    );
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("another coordinator"));

    let mut w = worker(dir, &addr, "wrong-token");
    let code = wait_exit(&mut w, 30);
    assert_eq!(
        code.code(),
        Some(3),
        "a rejected token ends the worker with status 3"
    );
    let st = status(dir, "t.sqlite");
    assert_eq!(st["jobs"]["leased"], 0);
    assert_eq!(st["jobs"]["done"], 0);
    assert_eq!(st["workers"].as_array().unwrap().len(), 0, "{st}");

    // The right token, from the file. SIGTERM: the worker hands back what it has not started and
    // finishes the rest, so nothing stays leased until the lease would expire (20 s here).
    let start = || {
        Command::new(wvbi_worker())
            .args(["--coordinator", &format!("http://{addr}"), "--token-file"])
            .arg(&token_file)
            .args(["--threads", "2"])
            .current_dir(dir)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap()
    };
    let mut w = start();
    wait_for("a first result", 120, || done(dir, "t.sqlite") >= 1);
    let pid = w.id().to_string();
    assert!(Command::new("kill")
        .args(["-TERM", &pid])
        .status()
        .unwrap()
        .success());
    assert!(
        wait_exit(&mut w, 30).success(),
        "SIGTERM ends the worker cleanly"
    );
    let st = status(dir, "t.sqlite");
    assert_eq!(st["jobs"]["leased"], 0, "{st}");
    assert_eq!(st["complete"], false);
    // Another worker completes the campaign; serve then exits by itself.
    let mut w = start();
    assert!(wait_exit(&mut w, 120).success());
    assert!(wait_exit(&mut child, 60).success());
    assert_eq!(status(dir, "t.sqlite")["complete"], true);

    // SIGTERM stops a coordinator cleanly (here one on a complete campaign, started again).
    let mut s = serve(dir, &campaign, "t.sqlite", "127.0.0.1:0", token.trim());
    let pid = s.child.id().to_string();
    assert!(Command::new("kill")
        .args(["-TERM", &pid])
        .status()
        .unwrap()
        .success());
    assert!(wait_exit(&mut s.child, 30).success());
}

#[test]
fn a_malformed_campaign_is_refused_and_writes_nothing() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let dir = tmp.path();
    let campaign = tiny_campaign(
        dir,
        "bad",
        &tiny_matrix(2).replace("vehicles = [\"vehicle1\"]", "vehicles = [\"vehicle9\"]"),
    );
    let c = campaign.to_str().unwrap();
    for args in [
        vec!["run", c, "--db", "x.sqlite"],
        vec!["serve", c, "--listen", "127.0.0.1:0", "--db", "x.sqlite"],
    ] {
        let out = run_in(dir, &args);
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("vehicle9"), "{err}");
        assert!(!dir.join("x.sqlite").exists(), "nothing written");
    }
    let bad = tiny_campaign(
        dir,
        "bad2",
        &tiny_matrix(2).replace("records = 2", "records = -1"),
    );
    let out = run_in(dir, &["run", bad.to_str().unwrap(), "--db", "y.sqlite"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("bad2.toml") && err.contains("records"),
        "{err}"
    );
    assert!(!dir.join("y.sqlite").exists());
    // A modal model the workers could not build is refused up front too.
    std::fs::write(dir.join("bad.json"), "{\"format\": \"nope\"}").unwrap();
    let m = tiny_campaign(dir, "badmodal", &tiny_matrix(1));
    let text = std::fs::read_to_string(&m).unwrap();
    let line = text
        .lines()
        .find(|l| l.starts_with("# modal_model"))
        .expect("the example names the modal_model setting")
        .to_string();
    let bad_json = dir.join("bad.json");
    std::fs::write(
        &m,
        text.replace(&line, &format!("modal_model = \"{}\"", bad_json.display())),
    )
    .unwrap();
    let out = run_in(dir, &["run", m.to_str().unwrap(), "--db", "m.sqlite"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("bad.json"));
    assert!(!dir.join("m.sqlite").exists());
    // A non-loopback address needs TLS or --insecure.
    let good = tiny_campaign(dir, "good", &tiny_matrix(1));
    let out = run_in(
        dir,
        &[
            "serve",
            good.to_str().unwrap(),
            "--listen",
            "0.0.0.0:0",
            "--db",
            "z.sqlite",
        ],
    );
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--insecure"));
    assert!(!dir.join("z.sqlite").exists());
    // Queries on a database that does not exist say so and create nothing.
    let out = run_in(dir, &["status", "--db", "none.sqlite"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("no such database"));
    assert!(!dir.join("none.sqlite").exists());
}

/// `serve --tokens-file`: each worker presents its own credential; SIGHUP after a name is removed
/// refuses it from then on; `wvbi results --worker NAME` lists what that credential sent. A tokens file
/// with a short token is refused before any file is written.
#[test]
fn per_worker_credentials_are_recorded_listed_and_revocable() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let dir = tmp.path();
    let campaign = tiny_campaign(dir, "tiny", &tiny_matrix(2));
    let tokens = dir.join("workers.tokens");
    let (alpha, beta) = ("alpha-token-0123456789", "beta-token-0123456789");
    std::fs::write(&tokens, "short abc\n").unwrap();
    let shared = "shared-token-0123456789";
    let out = run_in(
        dir,
        &[
            "serve",
            campaign.to_str().unwrap(),
            "--listen",
            "127.0.0.1:0",
            "--db",
            "c.sqlite",
            "--token",
            shared,
            "--tokens-file",
            tokens.to_str().unwrap(),
        ],
    );
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("workers.tokens:1: the token of `short` must be at least 16 bytes"),
        "{err}"
    );
    assert!(
        !dir.join("c.sqlite").exists(),
        "nothing written before refusing"
    );

    std::fs::write(
        &tokens,
        format!("# per worker\nalpha {alpha}\nbeta {beta}\n"),
    )
    .unwrap();
    let mut s = serve_with(
        dir,
        &campaign,
        "c.sqlite",
        "127.0.0.1:0",
        shared,
        &["--tokens-file", tokens.to_str().unwrap()],
    );
    // Beta is revoked: its line removed, then SIGHUP.
    std::fs::write(&tokens, format!("alpha {alpha}\n")).unwrap();
    let pid = s.child.id().to_string();
    assert!(Command::new("kill")
        .args(["-HUP", &pid])
        .status()
        .unwrap()
        .success());
    std::thread::sleep(Duration::from_secs(1));
    let mut w = worker(dir, &s.addr, beta);
    assert_eq!(
        wait_exit(&mut w, 30).code(),
        Some(3),
        "a revoked credential ends the worker as a rejected token does"
    );
    assert_eq!(done(dir, "c.sqlite"), 0);
    // Alpha runs the campaign; serve exits once it is complete.
    let mut w = worker(dir, &s.addr, alpha);
    assert!(wait_exit(&mut s.child, 240).success());
    assert!(wait_exit(&mut w, 60).success());
    let all = ok(&run_in(dir, &["results", "--db", "c.sqlite", "--csv"]));
    let mine = ok(&run_in(
        dir,
        &["results", "--db", "c.sqlite", "--csv", "--worker", "alpha"],
    ));
    assert!(all.lines().count() > 1);
    assert_eq!(mine, all, "alpha sent every result");
    for other in ["beta", "shared"] {
        let out = run_in(
            dir,
            &["results", "--db", "c.sqlite", "--csv", "--worker", other],
        );
        assert_eq!(out.status.code(), Some(1), "--worker {other}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains(&format!("no results match --worker {other}")),
            "{err}"
        );
    }

    // `retry --from-worker`: beta sent nothing, so there is nothing to supersede and nothing is asked.
    let out = run_in(dir, &["retry", "--from-worker", "beta", "--db", "c.sqlite"]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("no stored result was sent under credential `beta`"),
        "{err}"
    );
    // Alpha's results can no longer be trusted: supersede them, revoke alpha, let beta run them again.
    let n = all.lines().count() - 1;
    let vc = |dir: &Path| {
        ok(&run_in(
            dir,
            &["results", "--db", "c.sqlite", "--vc", "--csv"],
        ))
    };
    let vc_before = vc(dir);
    let stats_before = ok(&run_in(dir, &["results", "--db", "c.sqlite", "--stats"]));
    let asked = ok(&run_in(
        dir,
        &["retry", "--from-worker", "alpha", "--db", "c.sqlite"],
    ));
    assert!(
        asked.contains(&format!(
            "{n} results sent under credential `alpha` will be superseded and run again when a \
             coordinator next runs"
        )),
        "{asked}"
    );
    std::fs::write(&tokens, format!("beta {beta}\n")).unwrap();
    let mut s = serve_with(
        dir,
        &campaign,
        "c.sqlite",
        "127.0.0.1:0",
        shared,
        &["--tokens-file", tokens.to_str().unwrap()],
    );
    let mut w = worker(dir, &s.addr, beta);
    assert!(wait_exit(&mut s.child, 240).success());
    assert!(wait_exit(&mut w, 60).success());
    let after = ok(&run_in(dir, &["results", "--db", "c.sqlite", "--csv"]));
    let theirs = ok(&run_in(
        dir,
        &["results", "--db", "c.sqlite", "--csv", "--worker", "beta"],
    ));
    assert_eq!(theirs, after, "beta sent every current result");
    assert_eq!(
        physics_rows(&after),
        physics_rows(&all),
        "the same jobs ran again to the same values"
    );
    assert_eq!(vc(dir), vc_before, "the V_c sets follow the new results");
    assert_eq!(
        ok(&run_in(dir, &["results", "--db", "c.sqlite", "--stats"])),
        stats_before
    );
    let out = run_in(
        dir,
        &["results", "--db", "c.sqlite", "--csv", "--worker", "alpha"],
    );
    assert_eq!(out.status.code(), Some(1), "alpha has no current result");
    let st = status(dir, "c.sqlite");
    assert_eq!(st["superseded_results"].as_u64(), Some(n as u64), "{st}");
    let text = ok(&run_in(dir, &["status", "--db", "c.sqlite"]));
    assert!(
        text.contains(&format!("superseded results: {n}")) && text.contains("credential beta"),
        "{text}"
    );
}
