//! What the coordinator tells Prometheus (`wvbi serve --metrics-listen ADDR`, docs/observability.md):
//! the counters the requests bump ([`Metrics`]: atomics, and a map under its own lock for the rare
//! refusals), the gauges read from the scheduler at each scrape ([`exposition`], one short hold of
//! the state lock), and a minimal HTTP/1.1 server that answers `GET /metrics` ([`serve`]).

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::sync::watch;

use super::Shared;
use crate::metrics::{Exposition, Histogram, Kind, COMMIT_BUCKETS, CONTENT_TYPE};
use crate::scheduler::StateKind;

/// Workers seen within this long count as active (`wvbi_workers_active`), ms.
pub const ACTIVE_MS: i64 = 60_000;

/// The counters of a running coordinator, since it started.
#[derive(Debug, Default)]
pub struct Metrics {
    /// Results committed to the store.
    results_stored: AtomicU64,
    /// Results reported again after one was stored (counted, not stored).
    duplicates: AtomicU64,
    /// Job failures accepted from the lease holder.
    failures: AtomicU64,
    /// Refused calls, results and failures, by reason.
    refusals: Mutex<BTreeMap<&'static str, u64>>,
}

/// Why a whole call was refused (the reasons of single results and failures are the service's and
/// `wvbi_core::result_rules`'s own: `not_holder`, `steps`, …).
pub mod reason {
    /// A missing or wrong bearer token.
    pub const TOKEN: &str = "token";
    /// A worker of another solver version than the coordinator's, at registration.
    pub const WORKER_SOLVER_VERSION: &str = "worker_solver_version";
    /// A malformed instance id.
    pub const INSTANCE_ID: &str = "instance_id";
    /// An instance id or worker id used with another credential than it registered with.
    pub const CREDENTIAL: &str = "credential";
    /// A worker id the coordinator does not know (it must register again).
    pub const UNKNOWN_WORKER: &str = "unknown_worker";
    /// A content hash that is not 64 lowercase hex digits.
    pub const CONTENT_HASH: &str = "content_hash";
    /// A content hash of no asset of this campaign.
    pub const NO_SUCH_ASSET: &str = "no_such_asset";
}

impl Metrics {
    /// Counts `n` results committed to the store.
    pub fn stored(&self, n: u64) {
        self.results_stored.fetch_add(n, Ordering::Relaxed);
    }

    /// Counts `n` duplicate results.
    pub fn duplicates(&self, n: u64) {
        self.duplicates.fetch_add(n, Ordering::Relaxed);
    }

    /// Counts `n` accepted job failures.
    pub fn failures(&self, n: u64) {
        self.failures.fetch_add(n, Ordering::Relaxed);
    }

    /// Counts one refusal for `reason` (a short, stable label).
    pub fn refused(&self, reason: &'static str) {
        let mut m = self.refusals.lock().unwrap_or_else(|e| e.into_inner());
        *m.entry(reason).or_default() += 1;
    }

    /// Refusals by reason so far.
    pub fn refusals(&self) -> Vec<(&'static str, u64)> {
        let m = self.refusals.lock().unwrap_or_else(|e| e.into_inner());
        m.iter().map(|(k, v)| (*k, *v)).collect()
    }
}

/// What a scrape reads under the state lock.
struct Gauges {
    counts: crate::store::StateCounts,
    held: usize,
    finished: bool,
    registered: usize,
    active: usize,
    queue_age_s: f64,
    leases_expired: u64,
}

fn gauges(shared: &Shared) -> Gauges {
    let mut f = shared.lock();
    let now = f.now();
    let queue_age_s = f
        .oldest_ready()
        .map_or(0.0, |t| (now - t).max(0) as f64 / 1000.0);
    Gauges {
        counts: f.sched.counts(),
        held: f.sched.held_jobs(),
        finished: f.sched.finished(),
        registered: f.workers.len(),
        active: f
            .workers
            .values()
            .filter(|w| now - w.last_seen <= ACTIVE_MS)
            .count(),
        queue_age_s,
        leases_expired: f.sched.leases_expired(),
    }
}

/// The text `GET /metrics` answers with.
pub fn exposition(shared: &Shared) -> String {
    let g = gauges(shared);
    let m = &shared.metrics;
    let mut e = Exposition::default();
    e.single(
        "wvbi_up",
        Kind::Gauge,
        "1 while the coordinator serves.",
        1.0,
    );
    e.family(
        "wvbi_build_info",
        Kind::Gauge,
        "The coordinator's build: its version and the solver version it serves (always 1).",
    );
    e.sample(
        "wvbi_build_info",
        &[
            ("version", env!("CARGO_PKG_VERSION")),
            ("solver_version", &shared.solver_version),
            ("campaign", &shared.campaign_name),
        ],
        1.0,
    );
    e.family(
        "wvbi_jobs",
        Kind::Gauge,
        "Jobs by scheduler state (failed: parked after their attempts or a non-retryable failure).",
    );
    for k in StateKind::ALL {
        e.sample(
            "wvbi_jobs",
            &[("state", k.as_str())],
            g.counts.get(k) as f64,
        );
    }
    e.single(
        "wvbi_jobs_held",
        Kind::Gauge,
        "Waiting jobs an adaptive records design holds back (counted in wvbi_jobs{state=\"waiting\"}).",
        g.held as f64,
    );
    e.single(
        "wvbi_campaign_complete",
        Kind::Gauge,
        "1 once no job is ready or leased.",
        if g.finished { 1.0 } else { 0.0 },
    );
    e.single(
        "wvbi_results_stored_total",
        Kind::Counter,
        "Results committed to the store by this coordinator since it started.",
        m.results_stored.load(Ordering::Relaxed) as f64,
    );
    e.single(
        "wvbi_results_duplicate_total",
        Kind::Counter,
        "Results reported again after one was stored (not stored again).",
        m.duplicates.load(Ordering::Relaxed) as f64,
    );
    e.single(
        "wvbi_job_failures_total",
        Kind::Counter,
        "Job failures reported by their lease holders and accepted.",
        m.failures.load(Ordering::Relaxed) as f64,
    );
    e.family(
        "wvbi_refusals_total",
        Kind::Counter,
        "Refused calls, results and failures, by reason.",
    );
    for (r, n) in m.refusals() {
        e.sample("wvbi_refusals_total", &[("reason", r)], n as f64);
    }
    e.single(
        "wvbi_lease_expiries_total",
        Kind::Counter,
        "Leases that expired before their worker reported (the job went back to the queue or was parked).",
        g.leases_expired as f64,
    );
    e.single(
        "wvbi_workers_registered",
        Kind::Gauge,
        "Workers registered with this coordinator since it started.",
        g.registered as f64,
    );
    e.single(
        "wvbi_workers_active",
        Kind::Gauge,
        "Registered workers seen within the last minute.",
        g.active as f64,
    );
    e.single(
        "wvbi_ready_queue_age_seconds",
        Kind::Gauge,
        "How long the job that has been ready longest has waited for a lease (0 when none is ready).",
        g.queue_age_s,
    );
    let commits = shared
        .store
        .commit_latency()
        .unwrap_or_else(|| Arc::new(Histogram::new(COMMIT_BUCKETS)));
    e.histogram(
        "wvbi_store_commit_seconds",
        "Duration of the store writer's transactions (each commits every write set queued meanwhile).",
        &commits.snapshot(),
    );
    e.finish()
}

/// The most a request head may take before it is answered 431.
const MAX_HEAD: usize = 8 * 1024;

/// How long a client may take to send its request head.
const READ_TIMEOUT: Duration = Duration::from_secs(5);

/// Serves `GET /metrics` on `listener` until `stop` turns true: one request per connection, answered
/// and closed; 404 for another path, 405 for another method.
pub async fn serve(
    listener: tokio::net::TcpListener,
    shared: Arc<Shared>,
    mut stop: watch::Receiver<bool>,
) {
    loop {
        tokio::select! {
            c = listener.accept() => {
                let Ok((conn, _)) = c else { continue };
                let shared = shared.clone();
                tokio::spawn(async move {
                    if let Err(e) = answer(conn, &shared).await {
                        tracing::debug!("metrics request: {e}");
                    }
                });
            }
            _ = stop.wait_for(|v| *v) => break,
        }
    }
}

/// Reads one request head and answers it.
async fn answer(mut conn: tokio::net::TcpStream, shared: &Shared) -> std::io::Result<()> {
    let mut head = Vec::with_capacity(512);
    let mut buf = [0u8; 1024];
    let complete = tokio::time::timeout(READ_TIMEOUT, async {
        while !head.windows(4).any(|w| w == b"\r\n\r\n") && head.len() <= MAX_HEAD {
            let n = conn.read(&mut buf).await?;
            if n == 0 {
                break;
            }
            head.extend_from_slice(&buf[..n]);
        }
        Ok::<bool, std::io::Error>(head.windows(4).any(|w| w == b"\r\n\r\n"))
    })
    .await
    .map_err(|_| std::io::Error::new(std::io::ErrorKind::TimedOut, "request head timed out"))??;
    let (status, body) = if !complete && head.len() > MAX_HEAD {
        ("431 Request Header Fields Too Large", String::new())
    } else {
        route(&head, shared)
    };
    let content_type = if status.starts_with("200") {
        CONTENT_TYPE
    } else {
        "text/plain; charset=utf-8"
    };
    let mut out = format!(
        "HTTP/1.1 {status}\r\nContent-Type: {content_type}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
        body.len()
    )
    .into_bytes();
    if !head.starts_with(b"HEAD ") {
        out.extend_from_slice(body.as_bytes());
    }
    conn.write_all(&out).await?;
    conn.shutdown().await
}

/// The status line and body for a request head.
fn route(head: &[u8], shared: &Shared) -> (&'static str, String) {
    let line = head.split(|b| *b == b'\r').next().unwrap_or_default();
    let mut parts = line.split(|b| *b == b' ');
    let (method, target) = (parts.next().unwrap_or_default(), parts.next());
    let path = target.map(|t| t.split(|b| *b == b'?').next().unwrap_or_default());
    match (method, path) {
        (b"GET" | b"HEAD", Some(b"/metrics")) => ("200 OK", exposition(shared)),
        (b"GET" | b"HEAD", Some(_)) => ("404 Not Found", "not found: try /metrics\n".into()),
        (_, Some(_)) => (
            "405 Method Not Allowed",
            "only GET /metrics is served\n".into(),
        ),
        _ => ("400 Bad Request", "bad request\n".into()),
    }
}
