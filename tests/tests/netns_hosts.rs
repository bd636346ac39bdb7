//! End-to-end test of the farm across hosts: the coordinator and two workers each in a network
//! namespace of their own, joined by veth links to a bridge in the coordinator's namespace, with TLS
//! on (a self-signed certificate for the coordinator's address). Worker 1's link is cut mid-run: the
//! campaign goes on on worker 2, which runs worker 1's expired leases again; the link comes back while
//! there is work left, worker 1 rejoins and reports new results; the campaign ends with every result
//! identical to an uninterrupted local run. Needs root (CAP_NET_ADMIN) and `ip`; elsewhere it passes
//! and says `skipped: needs CAP_NET_ADMIN (<reason>)` on stderr. Nothing is bound or routed outside the
//! namespaces it creates, and they are deleted at the end, also when an assertion fails.

// Test helpers: a failure here is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::{
    assert_same_as_reference, ok, reference_run, run_in, tiny_campaign, tiny_matrix, wvbi,
    wvbi_worker,
};

const TOKEN: &str = "netns-test-token-0123456789";
/// The coordinator's address on the bridge in its namespace; the workers are .2 and .3.
const COORDINATOR_IP: &str = "10.213.0.1";
/// The lease of the test campaign, s: short, so that the leases of the cut worker expire quickly.
const LEASE_S: u64 = 2;

/// (worker id, attempt) of every row of `wvbi results --csv`.
fn who_and_attempt(csv: &str) -> Vec<(u64, u32)> {
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).expect(name);
    let (w, a) = (col("worker_id"), col("attempt"));
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[w].parse().unwrap(), f[a].parse().unwrap())
        })
        .collect()
}

/// Writes `skipped: needs CAP_NET_ADMIN (why)` to the process's stderr itself, which the test harness
/// does not capture, so that a CI log shows it.
fn skip(why: &str) {
    let mut e = std::io::stderr();
    let _ = writeln!(e, "netns_hosts: skipped: needs CAP_NET_ADMIN ({why})");
    let _ = e.flush();
}

/// Runs `ip ARGS`; the error is its stderr.
fn ip(args: &[&str]) -> Result<(), String> {
    match Command::new("ip").args(args).output() {
        Ok(o) if o.status.success() => Ok(()),
        Ok(o) => Err(format!(
            "ip {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&o.stderr).trim()
        )),
        Err(e) => Err(format!("ip: {e}")),
    }
}

/// `ip ARGS`, which must succeed once the namespaces exist.
fn ip_ok(args: &[&str]) {
    if let Err(e) = ip(args) {
        panic!("{e}");
    }
}

/// Whether this process runs as root (effective uid 0).
fn is_root() -> bool {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("Uid:"))
                .and_then(|l| l.split_whitespace().nth(2).map(|u| u == "0"))
        })
        .unwrap_or(false)
}

/// The namespaces of this run and the processes started in them, with their logs. At drop, whatever
/// happened: every process is killed, then the namespaces are deleted (with them their veths and the
/// bridge). When the test failed, the logs' tails are shown.
struct Hosts {
    /// Namespace names: the coordinator's, worker 1's, worker 2's.
    c: String,
    w1: String,
    w2: String,
    created: Vec<String>,
    children: Vec<(String, Child)>,
    logs: PathBuf,
}

impl Drop for Hosts {
    fn drop(&mut self) {
        for (_, c) in &mut self.children {
            let _ = c.kill();
            let _ = c.wait();
        }
        for ns in self.created.iter().rev() {
            let _ = ip(&["netns", "del", ns]);
        }
        if std::thread::panicking() {
            for (name, _) in &self.children {
                let log = std::fs::read_to_string(self.logs.join(format!("{name}.log")))
                    .unwrap_or_default();
                let tail: Vec<&str> = log.lines().rev().take(30).collect();
                let mut e = std::io::stderr();
                let _ = writeln!(e, "--- last lines of {name}'s stderr ---");
                for l in tail.iter().rev() {
                    let _ = writeln!(e, "{l}");
                }
            }
        }
    }
}

impl Hosts {
    /// Creates the three namespaces and their links: a bridge `br0` with the coordinator's address in
    /// C, and for each worker a veth pair from the bridge to that worker's `eth0`. `Err`: the first
    /// namespace cannot be created (no `ip`, not allowed).
    fn create(logs: &Path) -> Result<Hosts, String> {
        let stamp = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.subsec_nanos() % 1_000_000)
            .unwrap_or(0);
        let base = format!("wvbi-test-{}-{stamp}", std::process::id());
        let mut h = Hosts {
            c: format!("{base}-c"),
            w1: format!("{base}-w1"),
            w2: format!("{base}-w2"),
            created: Vec::new(),
            children: Vec::new(),
            logs: logs.to_path_buf(),
        };
        ip(&["netns", "add", &h.c])?;
        h.created.push(h.c.clone());
        for ns in [h.w1.clone(), h.w2.clone()] {
            ip_ok(&["netns", "add", &ns]);
            h.created.push(ns);
        }
        let c = h.c.clone();
        ip_ok(&["-n", &c, "link", "set", "lo", "up"]);
        ip_ok(&["-n", &c, "link", "add", "br0", "type", "bridge"]);
        ip_ok(&[
            "-n",
            &c,
            "addr",
            "add",
            &format!("{COORDINATOR_IP}/24"),
            "dev",
            "br0",
        ]);
        ip_ok(&["-n", &c, "link", "set", "br0", "up"]);
        for (i, ns) in [h.w1.clone(), h.w2.clone()].iter().enumerate() {
            // Created inside C with its peer moved straight into the worker's namespace: no interface
            // ever exists in the host's namespace.
            let port = format!("to-w{}", i + 1);
            ip_ok(&[
                "-n", &c, "link", "add", &port, "type", "veth", "peer", "name", "eth0", "netns", ns,
            ]);
            ip_ok(&["-n", &c, "link", "set", &port, "master", "br0"]);
            ip_ok(&["-n", &c, "link", "set", &port, "up"]);
            ip_ok(&["-n", ns, "link", "set", "lo", "up"]);
            ip_ok(&[
                "-n",
                ns,
                "addr",
                "add",
                &format!("10.213.0.{}/24", i + 2),
                "dev",
                "eth0",
            ]);
            ip_ok(&["-n", ns, "link", "set", "eth0", "up"]);
        }
        Ok(h)
    }

    /// Starts `bin ARGS` in namespace `ns` (`ip netns exec` execs it, so the child is the binary),
    /// stderr to `<name>.log`; returns its index.
    fn spawn(&mut self, name: &str, ns: &str, bin: &Path, args: &[&str], dir: &Path) -> usize {
        let log = std::fs::File::create(self.logs.join(format!("{name}.log"))).unwrap();
        let child = Command::new("ip")
            .args(["netns", "exec", ns])
            .arg(bin)
            .args(args)
            .current_dir(dir)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(log)
            .spawn()
            .expect("ip netns exec starts");
        self.children.push((name.to_string(), child));
        self.children.len() - 1
    }

    /// Waits for process `i` to exit, at most `timeout_s`.
    fn wait_exit(&mut self, i: usize, timeout_s: u64) -> std::process::ExitStatus {
        let (name, child) = &mut self.children[i];
        let t0 = Instant::now();
        loop {
            if let Some(s) = child.try_wait().expect("try_wait") {
                return s;
            }
            assert!(
                t0.elapsed() < Duration::from_secs(timeout_s),
                "{name} did not exit within {timeout_s} s"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

fn status(dir: &Path, db: &str) -> serde_json::Value {
    serde_json::from_str(&ok(&run_in(dir, &["status", "--db", db, "--json"]))).expect("status JSON")
}

/// The results counted for the worker named `name` in `status`, and its id (0, 0 before it registered).
fn worker_results(st: &serde_json::Value, name: &str) -> (u64, u64) {
    st["workers"]
        .as_array()
        .and_then(|ws| ws.iter().find(|w| w["name"] == name))
        .map(|w| (w["id"].as_u64().unwrap(), w["results"].as_u64().unwrap()))
        .unwrap_or((0, 0))
}

/// Polls `status` until `cond` holds, at most `timeout_s`; returns the status that satisfied it.
fn wait_status(
    dir: &Path,
    db: &str,
    what: &str,
    timeout_s: u64,
    mut cond: impl FnMut(&serde_json::Value) -> bool,
) -> serde_json::Value {
    let t0 = Instant::now();
    loop {
        let st = status(dir, db);
        if cond(&st) {
            return st;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(timeout_s),
            "timed out after {timeout_s} s waiting for {what}; status: {st}"
        );
        std::thread::sleep(Duration::from_millis(200));
    }
}

#[test]
fn workers_in_their_own_network_namespaces_survive_a_cut_link_over_tls() {
    let t_start = Instant::now();
    if !is_root() {
        return skip("not root");
    }
    let tmp = tempfile::tempdir().expect("tempdir");
    let dir = tmp.path();
    let mut hosts = match Hosts::create(dir) {
        Ok(h) => h,
        Err(e) => return skip(&e),
    };
    // Enough work that worker 2 alone cannot finish it while worker 1 reconnects (TCP backs off for
    // seconds after a cut; on an idle machine worker 2 ran the rest of 12 records first).
    let records = 24;
    let matrix = tiny_matrix(records).replace("lease_s = 20", &format!("lease_s = {LEASE_S}"));
    let campaign = tiny_campaign(dir, "tiny", &matrix);
    let c = campaign.to_str().unwrap();

    // The reference: one uninterrupted local run (no namespaces).
    let (reference, ref_vc) = reference_run(dir, c, "ref.sqlite");
    let t_reference = t_start.elapsed();

    // A self-signed certificate for the coordinator's address; the workers trust it as their CA.
    let cert = rcgen::generate_simple_self_signed(vec![COORDINATOR_IP.to_string()]).unwrap();
    std::fs::write(dir.join("cert.pem"), cert.cert.pem()).unwrap();
    std::fs::write(dir.join("key.pem"), cert.key_pair.serialize_pem()).unwrap();

    // The coordinator in C, on its bridge address only, with TLS.
    let listen = format!("{COORDINATOR_IP}:0");
    let c_ns = hosts.c.clone();
    let serve = hosts.spawn(
        "serve",
        &c_ns,
        wvbi(),
        &[
            "serve",
            c,
            "--listen",
            &listen,
            "--db",
            "farm.sqlite",
            "--token",
            TOKEN,
            "--tls-cert",
            "cert.pem",
            "--tls-key",
            "key.pem",
        ],
        dir,
    );
    let mut line = String::new();
    BufReader::new(hosts.children[serve].1.stdout.take().unwrap())
        .read_line(&mut line)
        .expect("serve prints its address");
    let addr = line.trim().to_string();
    assert!(
        addr.starts_with(&format!("{COORDINATOR_IP}:")) && !addr.ends_with(":0"),
        "first line is the bound address, got `{addr}`"
    );
    let url = format!("https://{addr}");
    let (w1_ns, w2_ns) = (hosts.w1.clone(), hosts.w2.clone());
    let mut start_worker = |name: &str, ns: &str| {
        hosts.spawn(
            name,
            ns,
            wvbi_worker(),
            &[
                "--coordinator",
                &url,
                "--token",
                TOKEN,
                "--ca",
                "cert.pem",
                "--name",
                name,
                "--threads",
                "1",
                "--cache-mb",
                "256",
            ],
            dir,
        )
    };
    let w1 = start_worker("w1", &w1_ns);
    let w2 = start_worker("w2", &w2_ns);

    // Both workers report over their links.
    let st = wait_status(dir, "farm.sqlite", "results from both workers", 60, |st| {
        worker_results(st, "w1").1 >= 2 && worker_results(st, "w2").1 >= 2
    });
    let (w1_id, _) = worker_results(&st, "w1");
    let (w2_id, _) = worker_results(&st, "w2");

    // Cut worker 1's link, inside its namespace.
    ip_ok(&["-n", &w1_ns, "link", "set", "eth0", "down"]);
    let at_cut = status(dir, "farm.sqlite");
    let (_, w2_at_cut) = worker_results(&at_cut, "w2");
    // The campaign goes on on worker 2, which runs a job again whose lease was worker 1's and expired
    // (its result carries a second attempt).
    let t0 = Instant::now();
    loop {
        let csv = ok(&run_in(dir, &["results", "--db", "farm.sqlite", "--csv"]));
        if who_and_attempt(&csv)
            .iter()
            .any(|&(w, a)| w == w2_id && a >= 2)
        {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "worker 2 ran none of worker 1's expired leases within 60 s"
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    // Worker 1 reports nothing while cut (its count now is final: whatever it sent before the cut
    // was committed long ago), and worker 2 goes on: two more results.
    let during = status(dir, "farm.sqlite");
    let (_, w1_during) = worker_results(&during, "w1");
    let (_, w2_during) = worker_results(&during, "w2");
    assert!(w2_during > w2_at_cut, "worker 2 went on after the cut");
    let during = wait_status(dir, "farm.sqlite", "2 more results of worker 2", 60, |st| {
        worker_results(st, "w2").1 >= w2_during + 2
    });
    assert_eq!(
        worker_results(&during, "w1").1,
        w1_during,
        "worker 1 reports nothing while cut"
    );
    assert_eq!(during["complete"], false, "work is left for worker 1");
    let t_cut = t0.elapsed();

    // The link comes back while the campaign runs: worker 1 rejoins and reports more results than the
    // two jobs it held when it was cut (so it leased new work after rejoining).
    ip_ok(&["-n", &w1_ns, "link", "set", "eth0", "up"]);
    let t0 = Instant::now();
    let back = wait_status(dir, "farm.sqlite", "worker 1 to report again", 60, |st| {
        worker_results(st, "w1").1 >= w1_during + 3
    });
    let t_rejoin = t0.elapsed();
    assert_eq!(
        worker_results(&back, "w1").0,
        w1_id,
        "worker 1 kept its worker id"
    );

    // The end: serve exits 0 once complete, so do both workers.
    let st = hosts.wait_exit(serve, 120);
    assert!(st.success(), "serve exits 0 once the campaign is complete");
    assert!(hosts.wait_exit(w1, 60).success(), "worker 1 exits 0");
    assert!(hosts.wait_exit(w2, 60).success(), "worker 2 exits 0");

    let csv = assert_same_as_reference(dir, "farm.sqlite", &reference, &ref_vc);
    let st = status(dir, "farm.sqlite");
    assert_eq!(st["complete"], true);
    assert_eq!(st["jobs"]["failed"], 0, "{st}");
    assert_eq!(st["workers"].as_array().unwrap().len(), 2, "{st}");
    let by_worker = who_and_attempt(&csv);
    let w1_final = by_worker.iter().filter(|&&(w, _)| w == w1_id).count() as u64;
    assert!(
        w1_final > w1_during,
        "worker 1 has results from after the restore"
    );
    let mut e = std::io::stderr();
    let _ = writeln!(
        e,
        "netns_hosts: {} results (w1 {w1_final}, {w1_during} of them before the cut; w2 {}); reference run {:.1} s, cut {:.1} s, rejoin \
         {:.1} s after the restore, total {:.1} s",
        by_worker.len(),
        by_worker.len() as u64 - w1_final,
        t_reference.as_secs_f64(),
        t_cut.as_secs_f64(),
        t_rejoin.as_secs_f64(),
        t_start.elapsed().as_secs_f64()
    );
}
