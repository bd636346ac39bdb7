//! End-to-end tests of what a running coordinator tells operators (docs/observability.md): the
//! Prometheus endpoint of `wvbi serve --metrics-listen`, scraped over raw HTTP/1.1 and checked against
//! `wvbi status --db`; `wvbi status --coordinator`, which must print what `--db` prints; and
//! `--log-format json` of `serve` and `wvbi-worker`, every stderr line one JSON object.

// Test helpers: a failure here is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Read, Write};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use common::{ok, run_in, tiny_campaign, tiny_matrix, wait_exit, wait_for, wvbi, wvbi_worker};

const TOKEN: &str = "metrics-e2e-token-0123";

fn sigterm(child: &Child) {
    let pid = child.id().to_string();
    assert!(Command::new("kill")
        .args(["-TERM", &pid])
        .status()
        .unwrap()
        .success());
}

fn status_json(dir: &Path, args: &[&str]) -> serde_json::Value {
    let mut a = vec!["status", "--json"];
    a.extend_from_slice(args);
    serde_json::from_str(&ok(&run_in(dir, &a))).expect("status JSON")
}

/// One HTTP/1.1 GET on loopback: (status line, headers lowercased, body).
fn http_get(addr: &str, path: &str) -> (String, BTreeMap<String, String>, String) {
    let mut s = std::net::TcpStream::connect(addr).expect("connect to the metrics address");
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    write!(
        s,
        "GET {path} HTTP/1.1\r\nHost: {addr}\r\nAccept: text/plain\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut raw = String::new();
    s.read_to_string(&mut raw).expect("a whole response");
    let (head, body) = raw.split_once("\r\n\r\n").expect("head and body");
    let mut lines = head.split("\r\n");
    let status = lines.next().unwrap().to_string();
    let headers = lines
        .map(|l| {
            let (k, v) = l.split_once(':').expect("header line");
            (k.trim().to_ascii_lowercase(), v.trim().to_string())
        })
        .collect::<BTreeMap<_, _>>();
    assert_eq!(
        headers
            .get("content-length")
            .map(|v| v.parse::<usize>().unwrap()),
        Some(body.len()),
        "Content-Length is the body's"
    );
    (status, headers, body.to_string())
}

/// A parsed exposition: each sample (`name{labels}` as written) and its value, and each family's type.
struct Scrape {
    samples: BTreeMap<String, f64>,
    types: BTreeMap<String, String>,
}

impl Scrape {
    fn get(&self, series: &str) -> f64 {
        *self
            .samples
            .get(series)
            .unwrap_or_else(|| panic!("no series {series} in {:?}", self.samples.keys()))
    }
}

fn is_name(s: &str) -> bool {
    !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == ':')
        && !s.starts_with(|c: char| c.is_ascii_digit())
}

/// Parses the text format strictly: every line is `# HELP name text`, `# TYPE name kind` (before
/// the family's samples, once) or `name{label="value",…} number`, each sample of a typed family.
fn parse(text: &str) -> Scrape {
    assert!(text.ends_with('\n'), "the exposition ends with a line feed");
    let mut samples = BTreeMap::new();
    let mut types = BTreeMap::new();
    let mut helped = std::collections::BTreeSet::new();
    for line in text.lines() {
        if let Some(rest) = line.strip_prefix("# HELP ") {
            let (name, help) = rest.split_once(' ').expect("HELP name text");
            assert!(is_name(name) && !help.is_empty(), "bad HELP line `{line}`");
            assert!(helped.insert(name.to_string()), "HELP twice: `{line}`");
            continue;
        }
        if let Some(rest) = line.strip_prefix("# TYPE ") {
            let (name, kind) = rest.split_once(' ').expect("TYPE name kind");
            assert!(is_name(name), "bad TYPE line `{line}`");
            assert!(
                ["counter", "gauge", "histogram"].contains(&kind),
                "`{line}`"
            );
            assert!(
                types.insert(name.to_string(), kind.to_string()).is_none(),
                "TYPE twice: `{line}`"
            );
            continue;
        }
        assert!(!line.starts_with('#'), "unknown comment `{line}`");
        let (series, value) = line.rsplit_once(' ').expect("series value");
        let value: f64 = match value {
            "+Inf" => f64::INFINITY,
            "-Inf" => f64::NEG_INFINITY,
            v => v
                .parse()
                .unwrap_or_else(|_| panic!("bad value in `{line}`")),
        };
        let name = series.split('{').next().unwrap();
        assert!(is_name(name), "bad metric name in `{line}`");
        assert!(name.starts_with("wvbi_"), "`{line}` lacks the wvbi_ prefix");
        if let Some(labels) = series.strip_prefix(name) {
            if !labels.is_empty() {
                let inner = labels
                    .strip_prefix('{')
                    .and_then(|l| l.strip_suffix('}'))
                    .unwrap_or_else(|| panic!("bad labels in `{line}`"));
                for pair in inner.split(',') {
                    let (k, v) = pair.split_once('=').expect("label=value");
                    assert!(is_name(k), "bad label name in `{line}`");
                    assert!(
                        v.len() >= 2 && v.starts_with('"') && v.ends_with('"'),
                        "unquoted label value in `{line}`"
                    );
                }
            }
        }
        let family = ["_bucket", "_sum", "_count"]
            .iter()
            .find_map(|s| {
                name.strip_suffix(s)
                    .filter(|f| types.get(*f).is_some_and(|t| t == "histogram"))
            })
            .unwrap_or(name);
        assert!(
            types.contains_key(family) && helped.contains(family),
            "sample `{line}` before its family's HELP and TYPE"
        );
        assert!(
            samples.insert(series.to_string(), value).is_none(),
            "series twice: `{line}`"
        );
    }
    Scrape { samples, types }
}

/// `wvbi status` JSON without what depends on the moment it is read (the rate, the ETA and how long
/// ago each worker was seen).
fn timeless(mut s: serde_json::Value) -> serde_json::Value {
    let o = s.as_object_mut().unwrap();
    o.remove("results_per_s_last_minute");
    o.remove("eta_s");
    for w in o["workers"].as_array_mut().unwrap() {
        w.as_object_mut().unwrap().remove("last_seen_s_ago");
    }
    s
}

/// `wvbi status` text without the rate line and the workers' "last seen" times.
fn timeless_text(t: &str) -> String {
    t.lines()
        .filter(|l| !l.trim_start().starts_with("rate:"))
        .map(|l| l.split(", last seen").next().unwrap())
        .collect::<Vec<_>>()
        .join("\n")
}

/// Every line of a JSON log is one object with a timestamp, a level and a message; the messages.
fn json_log(file: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(file).unwrap();
    assert!(!text.trim().is_empty(), "{} is empty", file.display());
    text.lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l)
                .unwrap_or_else(|e| panic!("{}: not JSON ({e}): `{l}`", file.display()));
            assert!(v["timestamp"].is_string(), "`{l}`");
            assert!(
                ["TRACE", "DEBUG", "INFO", "WARN", "ERROR"].contains(&v["level"].as_str().unwrap()),
                "`{l}`"
            );
            v["message"].as_str().expect("a message").to_string()
        })
        .collect()
}

#[test]
fn metrics_and_status_over_grpc_tell_what_the_database_holds() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let dir = tmp.path();
    let campaign = tiny_campaign(dir, "tiny", &tiny_matrix(2));
    let serve_log = dir.join("serve.log");
    let mut serve = Command::new(wvbi())
        .arg("serve")
        .arg(&campaign)
        .args(["--listen", "127.0.0.1:0", "--metrics-listen", "127.0.0.1:0"])
        .args(["--db", "m.sqlite", "--token", TOKEN, "--log-format", "json"])
        .current_dir(dir)
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(&serve_log).unwrap())
        .spawn()
        .expect("wvbi serve starts");
    let mut out = BufReader::new(serve.stdout.take().unwrap());
    let (mut addr, mut maddr) = (String::new(), String::new());
    out.read_line(&mut addr).unwrap();
    out.read_line(&mut maddr).unwrap();
    let (addr, maddr) = (addr.trim().to_string(), maddr.trim().to_string());
    for a in [&addr, &maddr] {
        assert!(
            a.starts_with("127.0.0.1:") && !a.ends_with(":0"),
            "the first two lines are the bound addresses, got `{a}`"
        );
    }
    assert_ne!(addr, maddr);
    let url = format!("http://{addr}");

    // Before any worker: nothing done, nothing refused, the first rungs ready.
    let (status, headers, body) = http_get(&maddr, "/metrics");
    assert_eq!(status, "HTTP/1.1 200 OK");
    assert_eq!(
        headers.get("content-type").map(String::as_str),
        Some("text/plain; version=0.0.4")
    );
    let m = parse(&body);
    assert_eq!(m.get("wvbi_up"), 1.0);
    assert_eq!(m.get("wvbi_jobs{state=\"done\"}"), 0.0);
    assert_eq!(
        m.get("wvbi_jobs{state=\"ready\"}"),
        4.0,
        "2 cases × 2 records"
    );
    assert_eq!(m.get("wvbi_results_stored_total"), 0.0);
    assert_eq!(m.get("wvbi_workers_registered"), 0.0);
    assert!(!m
        .samples
        .keys()
        .any(|k| k.starts_with("wvbi_refusals_total{")));
    let (status, _, _) = http_get(&maddr, "/other");
    assert_eq!(status, "HTTP/1.1 404 Not Found");

    // A wrong token is refused, says so, and is counted.
    let o = run_in(
        dir,
        &[
            "status",
            "--coordinator",
            &url,
            "--token",
            "not-the-campaign-token",
        ],
    );
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains(&format!(
            "--coordinator {url}: the coordinator refused the token"
        )),
        "{err}"
    );
    let o = run_in(dir, &["status", "--coordinator", &url, "--db", "m.sqlite"]);
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("cannot be used with"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );

    // A worker (JSON log) runs part of the campaign and is stopped: it hands back what it holds.
    let worker_log = dir.join("worker.log");
    let mut w = Command::new(wvbi_worker())
        .args(["--coordinator", &url, "--token", TOKEN])
        .args([
            "--threads",
            "1",
            "--cache-mb",
            "256",
            "--log-format",
            "json",
        ])
        .current_dir(dir)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&worker_log).unwrap())
        .spawn()
        .expect("wvbi-worker starts");
    wait_for("3 results", 180, || {
        status_json(dir, &["--db", "m.sqlite"])["jobs"]["done"]
            .as_u64()
            .unwrap()
            >= 3
    });
    sigterm(&w);
    assert!(wait_exit(&mut w, 30).success(), "SIGTERM ends the worker");

    let db = status_json(dir, &["--db", "m.sqlite"]);
    let (status, _, body) = http_get(&maddr, "/metrics");
    assert_eq!(status, "HTTP/1.1 200 OK");
    let m = parse(&body);
    let done = db["jobs"]["done"].as_u64().unwrap();
    assert!(done >= 3, "{db}");
    for state in ["waiting", "ready", "leased", "done", "skipped", "failed"] {
        assert_eq!(
            m.get(&format!("wvbi_jobs{{state=\"{state}\"}}")),
            db["jobs"][state].as_u64().unwrap() as f64,
            "jobs {state}: metrics against `wvbi status --db`"
        );
    }
    assert_eq!(m.get("wvbi_jobs{state=\"leased\"}"), 0.0, "handed back");
    assert_eq!(m.get("wvbi_results_stored_total"), done as f64);
    assert_eq!(m.get("wvbi_results_duplicate_total"), 0.0);
    assert_eq!(m.get("wvbi_job_failures_total"), 0.0);
    assert_eq!(m.get("wvbi_lease_expiries_total"), 0.0);
    assert_eq!(m.get("wvbi_refusals_total{reason=\"token\"}"), 1.0);
    assert_eq!(
        m.samples
            .keys()
            .filter(|k| k.starts_with("wvbi_refusals_total{"))
            .count(),
        1,
        "no other refusal"
    );
    assert_eq!(m.get("wvbi_workers_registered"), 1.0);
    assert_eq!(m.get("wvbi_workers_active"), 1.0, "seen within the minute");
    assert_eq!(m.get("wvbi_campaign_complete"), 0.0);
    let ready = m.get("wvbi_jobs{state=\"ready\"}");
    let age = m.get("wvbi_ready_queue_age_seconds");
    assert!(ready > 0.0 && age > 0.0, "ready {ready}, queue age {age}");
    // The store committed at least the worker's registration and each report; buckets are
    // cumulative and end with the count.
    assert_eq!(m.types["wvbi_store_commit_seconds"], "histogram");
    let count = m.get("wvbi_store_commit_seconds_count");
    assert!(count >= 2.0, "{count} commits");
    assert_eq!(
        m.get("wvbi_store_commit_seconds_bucket{le=\"+Inf\"}"),
        count
    );
    let buckets: Vec<f64> = m
        .samples
        .iter()
        .filter(|(k, _)| k.starts_with("wvbi_store_commit_seconds_bucket"))
        .map(|(_, v)| *v)
        .collect();
    assert_eq!(buckets.len(), 14);
    assert!(m.get("wvbi_store_commit_seconds_sum") > 0.0);
    assert!(
        m.samples
            .keys()
            .any(|k| k.starts_with("wvbi_build_info{") && k.contains("solver_version=\"")),
        "build info names the solver version"
    );

    // The status from the coordinator is the database's, in JSON and as text.
    let remote = status_json(dir, &["--coordinator", &url, "--token", TOKEN]);
    assert_eq!(timeless(remote), timeless(db.clone()));
    std::fs::write(dir.join("token"), format!("{TOKEN}\n")).unwrap();
    let text_remote = ok(&run_in(
        dir,
        &["status", "--coordinator", &url, "--token-file", "token"],
    ));
    let text_db = ok(&run_in(dir, &["status", "--db", "m.sqlite"]));
    assert!(
        text_remote.starts_with("tiny (m.sqlite)\n"),
        "{text_remote}"
    );
    assert_eq!(timeless_text(&text_remote), timeless_text(&text_db));

    // The status calls with the right token were not refused.
    let m = parse(&http_get(&maddr, "/metrics").2);
    assert_eq!(m.get("wvbi_refusals_total{reason=\"token\"}"), 1.0);

    sigterm(&serve);
    assert!(wait_exit(&mut serve, 30).success(), "SIGTERM ends serve");

    // Both logs are JSON lines, with what happened in them.
    let serve_msgs = json_log(&serve_log);
    assert!(
        serve_msgs.iter().any(|m| m.starts_with("serving tiny on ")),
        "{serve_msgs:?}"
    );
    assert!(
        serve_msgs.iter().any(|m| m == "worker registered"),
        "{serve_msgs:?}"
    );
    let worker_msgs = json_log(&worker_log);
    assert!(
        worker_msgs.iter().any(|m| m == "registered"),
        "{worker_msgs:?}"
    );
    assert!(
        worker_msgs.iter().any(|m| m.starts_with("stopped: ")),
        "{worker_msgs:?}"
    );
}
