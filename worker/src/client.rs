//! The worker's network side: register, fetch the campaign, lease batches of jobs, run them on a
//! thread pool (never on the async runtime), report results in batches, keep leases alive with
//! heartbeats, reconnect with capped backoff, and on shutdown hand back the jobs it has not started.
//!
//! Rules (the protocol is documented in `proto/wvbi.proto`):
//! - a rejected token (`UNAUTHENTICATED`) ends the worker at once: it is never retried;
//! - so does a refusal (`FAILED_PRECONDITION`, `INVALID_ARGUMENT`), for example of a worker whose solver
//!   version is not the coordinator's (`worker solver version X, coordinator Y: …`);
//! - `UNAVAILABLE` and other transport errors are retried with a backoff doubling from 100 ms to 5 s;
//! - `NOT_FOUND` (the coordinator restarted and does not know the worker) makes it register again with
//!   the same instance id, so it gets its worker id back: the results it is holding are reported, and
//!   the jobs it is running kept by heartbeats, under the id whose leases they were.

use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use tokio::sync::{mpsc, watch};
use wvbi_core::result_rules::ResultRules;
use wvbi_core::solver::{AccidentMode, JobResult};
use wvbi_proto::tonic::metadata::MetadataValue;
use wvbi_proto::tonic::transport::{Certificate, Channel, ClientTlsConfig, Endpoint};
use wvbi_proto::tonic::{Code, Request, Status};
use wvbi_proto::v1 as pb;
use wvbi_proto::CoordinatorClient;

use crate::exec::{Executor, JobError, WorkJob};
use crate::WorkerError;

/// How the worker computes results.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// The W-VBI solver.
    Solver,
    /// Answers every job at once with a fixed safe result, without running anything. It exists only for
    /// `wvbi bench farm`, which measures the coordinator; such results must never be mixed with real ones.
    BenchNoOp,
}

impl Mode {
    /// The solver version the worker registers with and its results carry: `wvbi_core::SOLVER_VERSION`,
    /// or in the no-op mode that version with the suffix `+bench-noop`, which only the coordinator of
    /// `wvbi bench farm` accepts (so that no-op results never reach a real campaign).
    pub fn solver_version(self) -> String {
        match self {
            Mode::Solver => wvbi_core::SOLVER_VERSION.to_string(),
            Mode::BenchNoOp => format!("{}+bench-noop", wvbi_core::SOLVER_VERSION),
        }
    }
}

/// Worker settings.
#[derive(Debug, Clone)]
pub struct Config {
    /// `http://host:port` or `https://host:port`.
    pub coordinator: String,
    pub token: String,
    /// PEM of the CA that signed the coordinator's certificate (https only; the system roots are not used).
    pub ca_pem: Option<Vec<u8>>,
    pub threads: usize,
    pub cache_mb: u64,
    pub name: String,
    pub mode: Mode,
    /// Jobs leased per request; 0: twice the thread count.
    pub lease_batch: usize,
    /// Give up when the coordinator has been unreachable this long (`None`: never).
    pub give_up_after: Option<Duration>,
}

/// Why the worker stopped.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Exit {
    /// The campaign is complete.
    Complete,
    /// Shutdown was requested; leases not started were handed back.
    Stopped,
}

/// A worker error that ends it: retrying cannot fix it.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Fatal {
    /// The coordinator refused the token (the coordinator's message).
    #[error("the coordinator refused the token: {0}")]
    Unauthenticated(String),
    /// The coordinator stayed unreachable for the configured time (address, duration and cause).
    #[error("the coordinator is unreachable: {0}")]
    Unreachable(String),
    /// The coordinator refused a request as invalid or out of place (its message).
    #[error("the coordinator refused: {0}")]
    Refused(String),
    /// The coordinator address is not a valid URL.
    #[error("--coordinator {url}: {message}")]
    Endpoint { url: String, message: String },
    #[error("invalid TLS settings: {0}")]
    Tls(String),
    #[error("--ca given but --coordinator {url} is not https://")]
    CaWithoutHttps { url: String },
    #[error("the token must be printable ASCII")]
    TokenNotAscii,
    #[error("campaign asset is not UTF-8")]
    AssetNotUtf8,
    /// The campaign asset is not a campaign bundle.
    #[error(transparent)]
    Bundle(wvbi_core::ConfigError),
    #[error("the campaign asset does not match its hash")]
    AssetHash,
    /// The campaign or its modal model cannot be built.
    #[error(transparent)]
    Campaign(#[from] WorkerError),
    /// The thread building the campaign did not finish (it panicked or was cancelled).
    #[error("building the campaign stopped: {0}")]
    Build(String),
}

/// What a worker did, for logs and tests.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Stats {
    pub results: u64,
    pub failures: u64,
    pub released: u64,
    pub rejected: u64,
}

/// Builds the channel to the coordinator (connected lazily: the first call connects, and a dropped
/// connection is re-established by later calls).
pub fn channel(cfg: &Config) -> Result<Channel, Fatal> {
    channel_to(&cfg.coordinator, cfg.ca_pem.as_deref())
}

/// [`channel`] to the coordinator at `url` (`http://` or `https://host:port`), trusting the CA
/// certificate `ca_pem` (https only) beside the system's roots; `wvbi status --coordinator` uses it.
pub fn channel_to(url: &str, ca_pem: Option<&[u8]>) -> Result<Channel, Fatal> {
    let mut ep = Endpoint::from_shared(url.to_string())
        .map_err(|e| Fatal::Endpoint {
            url: url.to_string(),
            message: e.to_string(),
        })?
        .connect_timeout(Duration::from_secs(5))
        .tcp_nodelay(true)
        .http2_keep_alive_interval(Duration::from_secs(30));
    if url.starts_with("https://") {
        let mut tls = ClientTlsConfig::new();
        if let Some(ca) = ca_pem {
            tls = tls.ca_certificate(Certificate::from_pem(ca));
        }
        ep = ep.tls_config(tls).map_err(|e| Fatal::Tls(e.to_string()))?;
    } else if ca_pem.is_some() {
        return Err(Fatal::CaWithoutHttps {
            url: url.to_string(),
        });
    }
    Ok(ep.connect_lazy())
}

/// The `authorization` value that presents `token` (`Bearer <token>`).
pub fn bearer(token: &str) -> Result<MetadataValue<wvbi_proto::tonic::metadata::Ascii>, Fatal> {
    format!("{}{}", wvbi_proto::BEARER_PREFIX, token)
        .parse()
        .map_err(|_| Fatal::TokenNotAscii)
}

struct Client {
    inner: CoordinatorClient<Channel>,
    auth: MetadataValue<wvbi_proto::tonic::metadata::Ascii>,
}

impl Client {
    fn req<T>(&self, msg: T) -> Request<T> {
        let mut r = Request::new(msg);
        r.metadata_mut()
            .insert(wvbi_proto::AUTHORIZATION_METADATA_KEY, self.auth.clone());
        r.set_timeout(Duration::from_secs(60));
        r
    }
}

/// The backoff after `failures` consecutive transport failures: 100 ms doubling, capped at 5 s.
pub fn backoff(failures: u32) -> Duration {
    Duration::from_millis((100u64 << failures.min(6)).min(5000))
}

/// How long a stopping worker (SIGTERM, SIGINT) waits for the jobs it is running, and for each answer
/// of the coordinator, before it exits anyway (what it has not reported is run again elsewhere).
pub const STOP_GRACE: Duration = Duration::from_secs(5);

/// The stop request and, once it came, the deadline by which the worker exits.
struct Stopping {
    rx: watch::Receiver<bool>,
    deadline: Option<Instant>,
}

impl Stopping {
    /// Whether a stop was requested (the grace period starts at the first call that sees it).
    fn now(&mut self) -> bool {
        if self.deadline.is_none() && *self.rx.borrow() {
            self.deadline = Some(Instant::now() + STOP_GRACE);
        }
        self.deadline.is_some()
    }

    /// Whether the grace period is over.
    fn overdue(&mut self) -> bool {
        self.now() && self.deadline.is_some_and(|d| Instant::now() >= d)
    }

    /// Resolves at the next thing a waiting worker must react to: the stop request, or once stopping,
    /// the end of the grace period.
    async fn next_event(&mut self) {
        loop {
            if self.now() {
                if let Some(d) = self.deadline {
                    tokio::time::sleep_until(d.into()).await;
                }
                return;
            }
            if self.rx.changed().await.is_err() {
                // The sender is gone: no stop can come any more.
                std::future::pending::<()>().await;
            }
            if *self.rx.borrow() {
                return;
            }
        }
    }

    /// Resolves once the grace period is over (never before a stop is requested).
    async fn expired(&mut self) {
        while !self.overdue() {
            self.next_event().await;
        }
    }

    /// Sleeps `d`, or less when a stop is requested or its grace period ends.
    async fn pause(&mut self, d: Duration) {
        tokio::select! {
            _ = tokio::time::sleep(d) => {}
            _ = self.next_event() => {}
        }
    }
}

/// A call to the coordinator that gives up when a stopping worker's grace period ends.
async fn bounded<T>(
    stop: &mut Stopping,
    call: impl std::future::Future<Output = Result<T, Status>>,
) -> Result<T, Status> {
    tokio::select! {
        r = call => r,
        _ = stop.expired() => Err(Status::deadline_exceeded("stopping: no answer within the grace period")),
    }
}

/// Closes the solver pool's queue when the worker returns, however it returns: jobs not started are
/// dropped and idle solver threads end.
struct ClosePool(Arc<Queue>);

impl Drop for ClosePool {
    fn drop(&mut self) {
        let mut q = self.0.jobs.lock().unwrap_or_else(|e| e.into_inner());
        q.0.clear();
        q.1 = true;
        drop(q);
        self.0.ready.notify_all();
    }
}

/// A stopping worker that cannot reach the coordinator, or whose grace period ended, exits: what it
/// has not reported is lost only in that those jobs are run again once their leases expire.
fn stopped_anyway(stats: Stats, unreported: usize, why: &str) -> Result<(Exit, Stats), Fatal> {
    if unreported > 0 {
        tracing::warn!(
            "stopping without reporting {unreported} jobs ({why}); they will be run again"
        );
    }
    Ok((Exit::Stopped, stats))
}

enum CallError {
    Fatal(Fatal),
    Unknown,
    Retry(Status),
}

/// A status with the transport error behind it (connection refused, TLS handshake, DNS...).
fn cause(s: &Status) -> String {
    let mut out = s.message().to_string();
    let mut src = std::error::Error::source(s);
    while let Some(e) = src {
        let m = e.to_string();
        if !out.contains(&m) {
            out.push_str(": ");
            out.push_str(&m);
        }
        src = e.source();
    }
    out
}

fn classify(s: Status) -> CallError {
    match s.code() {
        Code::Unauthenticated | Code::PermissionDenied => {
            CallError::Fatal(Fatal::Unauthenticated(s.message().to_string()))
        }
        Code::NotFound => CallError::Unknown,
        Code::FailedPrecondition | Code::InvalidArgument => {
            CallError::Fatal(Fatal::Refused(s.message().to_string()))
        }
        _ => CallError::Retry(s),
    }
}

/// The thread pool's queue: jobs not yet started, so that they can be handed back.
struct Queue {
    jobs: Mutex<(VecDeque<pb::Job>, bool)>,
    ready: Condvar,
}

type Done = (pb::Job, Result<JobResult, JobError>, u64);

fn start_pool(
    exec: Arc<Executor>,
    threads: usize,
    queue: Arc<Queue>,
    done: mpsc::UnboundedSender<Done>,
) -> Vec<std::thread::JoinHandle<()>> {
    (0..threads)
        .map(|i| {
            let (exec, queue, done) = (exec.clone(), queue.clone(), done.clone());
            std::thread::Builder::new()
                .name(format!("wvbi-solver-{i}"))
                .spawn(move || loop {
                    let job = {
                        let mut q = queue.jobs.lock().unwrap_or_else(|e| e.into_inner());
                        loop {
                            if let Some(j) = q.0.pop_front() {
                                break Some(j);
                            }
                            if q.1 {
                                break None;
                            }
                            q = queue.ready.wait(q).unwrap_or_else(|e| e.into_inner());
                        }
                    };
                    let Some(job) = job else { return };
                    let t0 = Instant::now();
                    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                        to_work_job(&job).and_then(|w| exec.run(&w))
                    }))
                    .unwrap_or_else(|p| {
                        let msg = p
                            .downcast_ref::<&str>()
                            .map(|s| s.to_string())
                            .or_else(|| p.downcast_ref::<String>().cloned())
                            .unwrap_or_else(|| "panic".into());
                        Err(JobError::Panic { message: msg })
                    });
                    let ms = t0.elapsed().as_millis() as u64;
                    if done.send((job, r, ms)).is_err() {
                        return;
                    }
                })
                .unwrap_or_else(|e| panic!("cannot start a solver thread: {e}"))
        })
        .collect()
}

/// Converts a leased job for the executor.
pub fn to_work_job(j: &pb::Job) -> Result<WorkJob, JobError> {
    let sc = j
        .scenario
        .as_ref()
        .ok_or(JobError::NoScenario { job_id: j.job_id })?;
    Ok(WorkJob {
        scenario: wvbi_core::job::Scenario {
            beta_deg: sc.beta_deg,
            lane: sc.lane,
            u3s: sc.u3s,
            vehicle: sc.vehicle.clone(),
        },
        record: j.record,
        speed_m_s: j.speed_m_s,
        wind_seed: j.wind_seed,
        road_seed: j.road_seed,
    })
}

fn pb_max(m: Option<wvbi_core::solver::Maximum>) -> Option<pb::Maximum> {
    m.map(|m| pb::Maximum {
        value: m.value,
        time_s: m.time_s,
        x_m: m.x_m,
    })
}

fn pb_mode(m: Option<AccidentMode>) -> u32 {
    match m {
        Some(AccidentMode::Overturning) | None => 0,
        Some(AccidentMode::SideSlip) => 1,
        Some(AccidentMode::Yawing) => 2,
    }
}

/// A solver result as the protocol carries it: the whole crossing's maxima in fields 3–7, the
/// deck's in 11–15.
pub fn to_pb_result(job: &pb::Job, r: &JobResult, wall_ms: u64) -> pb::JobResult {
    let (c, d) = (&r.crossing, &r.deck);
    pb::JobResult {
        job_id: job.job_id,
        attempt: job.attempt,
        eta_o: pb_max(c.eta_o),
        eta_s: pb_max(c.eta_s),
        eta_y: pb_max(c.eta_y),
        eta_g: pb_max(c.eta_g),
        governing_mode: pb_mode(c.governing),
        wall_time_ms: wall_ms,
        solver_version: Mode::Solver.solver_version(),
        steps: r.steps as u64,
        deck_eta_o: pb_max(d.eta_o),
        deck_eta_s: pb_max(d.eta_s),
        deck_eta_y: pb_max(d.eta_y),
        deck_eta_g: pb_max(d.eta_g),
        deck_governing_mode: pb_mode(d.governing),
    }
}

/// The result rules of a campaign, for the no-op mode's answers.
fn noop_rules_of(sources: &wvbi_core::CampaignSources) -> Result<ResultRules, Fatal> {
    let c = sources.build().map_err(WorkerError::from)?;
    let modal = wvbi_core::job::campaign_modal_model(&c).map_err(WorkerError::from)?;
    Ok(ResultRules::of(&c, &modal))
}

/// The no-op mode's answer to a job: a result that passes the campaign's result rules
/// ([`ResultRules::plausible`]), so that `wvbi bench farm` measures the coordinator's checks too.
fn noop_result(job: &pb::Job, rules: Option<&ResultRules>) -> pb::JobResult {
    let lane = job.scenario.as_ref().map_or(0, |s| s.lane);
    let none = wvbi_core::result_rules::Reported {
        crossing: wvbi_core::solver::Maxima::NONE,
        deck: wvbi_core::solver::Maxima::NONE,
        steps: 0,
    };
    let r = rules
        .and_then(|r| r.plausible(lane, job.speed_m_s))
        .unwrap_or(none);
    result_message(job, &r, Mode::BenchNoOp.solver_version())
}

/// The protocol message of a result in the solver's terms (wall time 0), for the no-op mode and for
/// hand-written clients in tests.
pub fn result_message(
    job: &pb::Job,
    r: &wvbi_core::result_rules::Reported,
    solver_version: String,
) -> pb::JobResult {
    let (c, d) = (r.crossing, r.deck);
    pb::JobResult {
        job_id: job.job_id,
        attempt: job.attempt,
        eta_o: pb_max(c.eta_o),
        eta_s: pb_max(c.eta_s),
        eta_y: pb_max(c.eta_y),
        eta_g: pb_max(c.eta_g),
        governing_mode: pb_mode(c.governing),
        wall_time_ms: 0,
        solver_version,
        steps: r.steps,
        deck_eta_o: pb_max(d.eta_o),
        deck_eta_s: pb_max(d.eta_s),
        deck_eta_y: pb_max(d.eta_y),
        deck_eta_g: pb_max(d.eta_g),
        deck_governing_mode: pb_mode(d.governing),
    }
}

/// A fresh instance id: 128 random bits as 32 hex digits.
pub fn new_instance_id() -> String {
    use rand::RngCore;
    let mut b = [0u8; 16];
    rand::rng().fill_bytes(&mut b);
    wvbi_core::config::hex(&b)
}

/// The host name as the kernel reports it.
pub fn hostname() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|s| s.trim().to_string())
        .unwrap_or_else(|_| "unknown".into())
}

/// CPU features the FFT kernels may use on this machine.
pub fn cpu_features() -> Vec<String> {
    let mut v = Vec::new();
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx") {
            v.push("avx".to_string());
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            v.push("avx2".to_string());
        }
        if std::arch::is_x86_feature_detected!("fma") {
            v.push("fma".to_string());
        }
        if std::arch::is_x86_feature_detected!("sse4.1") {
            v.push("sse4.1".to_string());
        }
    }
    #[cfg(target_arch = "aarch64")]
    v.push("neon".to_string());
    v
}

/// Runs a worker until the campaign is complete, `stop` turns true, or a fatal error.
pub async fn run(cfg: Config, stop: watch::Receiver<bool>) -> Result<(Exit, Stats), Fatal> {
    let mut stop = Stopping {
        rx: stop,
        deadline: None,
    };
    let auth = bearer(&cfg.token)?;
    let client = Client {
        inner: CoordinatorClient::new(channel(&cfg)?),
        auth,
    };
    let threads = cfg.threads.max(1);
    let batch = if cfg.lease_batch == 0 {
        threads * 2
    } else {
        cfg.lease_batch
    };
    let mut stats = Stats::default();
    let mut failures = 0u32;
    let mut exec: Option<(String, Arc<Executor>)> = None;
    // The no-op mode's answers: results that pass the campaign's result rules.
    let mut noop_rules: Option<(String, Arc<ResultRules>)> = None;
    // This process's identity: the same worker id at every registration, so that after a restart of
    // the coordinator the leases it is still running stay its own.
    let instance_id = new_instance_id();
    let queue = Arc::new(Queue {
        jobs: Mutex::new((VecDeque::new(), false)),
        ready: Condvar::new(),
    });
    let _close_pool = ClosePool(queue.clone());
    let (done_tx, mut done_rx) = mpsc::unbounded_channel::<Done>();
    let mut pool: Vec<std::thread::JoinHandle<()>> = Vec::new();
    // Jobs leased and not yet reported: job id → attempt.
    let mut in_flight: HashMap<u64, u32> = HashMap::new();
    let mut pending_results: Vec<pb::JobResult> = Vec::new();
    let mut pending_failures: Vec<pb::JobFailure> = Vec::new();
    let mut cancelled: std::collections::HashSet<u64> = Default::default();
    // Since when the coordinator has been unreachable.
    let mut down_since: Option<Instant> = None;

    'register: loop {
        if stop.now() && (in_flight.is_empty() || stop.overdue()) {
            return stopped_anyway(stats, in_flight.len(), "the grace period ended");
        }
        // Register.
        let mut inner = client.inner.clone();
        let reg = bounded(
            &mut stop,
            inner.register(client.req(pb::RegisterRequest {
                worker_name: cfg.name.clone(),
                hostname: hostname(),
                threads: threads as u32,
                cache_mb: cfg.cache_mb,
                solver_version: cfg.mode.solver_version(),
                cpu_features: cpu_features(),
                instance_id: instance_id.clone(),
            })),
        )
        .await;
        let reg = match reg {
            Ok(r) => {
                failures = 0;
                down_since = None;
                r.into_inner()
            }
            Err(s) => match classify(s) {
                CallError::Fatal(f) => return Err(f),
                CallError::Unknown => {
                    failures += 1;
                    stop.pause(backoff(failures)).await;
                    continue 'register;
                }
                CallError::Retry(s) if stop.now() => {
                    return stopped_anyway(stats, in_flight.len(), &cause(&s));
                }
                CallError::Retry(s) => {
                    failures += 1;
                    if let (Some(limit), Some(since)) = (cfg.give_up_after, down_since) {
                        if since.elapsed() >= limit {
                            return Err(Fatal::Unreachable(format!(
                                "{} for {:.0} s: {}",
                                cfg.coordinator,
                                since.elapsed().as_secs_f64(),
                                cause(&s)
                            )));
                        }
                    }
                    down_since.get_or_insert_with(Instant::now);
                    tracing::warn!(
                        "coordinator {} unavailable ({}); retrying in {:?}",
                        cfg.coordinator,
                        cause(&s),
                        backoff(failures)
                    );
                    stop.pause(backoff(failures)).await;
                    continue 'register;
                }
            },
        };
        let worker_id = reg.worker_id;
        tracing::info!(worker_id, campaign = %reg.campaign_id, "registered");
        let have = match cfg.mode {
            Mode::Solver => exec.as_ref().map(|e| &e.0),
            Mode::BenchNoOp => noop_rules.as_ref().map(|e| &e.0),
        };
        if have != Some(&reg.campaign_hash) {
            let mut inner = client.inner.clone();
            let asset = bounded(
                &mut stop,
                inner.fetch_asset(client.req(pb::FetchAssetRequest {
                    content_hash: reg.campaign_hash.clone(),
                })),
            )
            .await;
            let asset = match asset {
                Ok(a) => a.into_inner(),
                Err(s) => match classify(s) {
                    CallError::Fatal(f) => return Err(f),
                    _ if stop.now() => {
                        return stopped_anyway(stats, in_flight.len(), "stopping");
                    }
                    _ => {
                        failures += 1;
                        stop.pause(backoff(failures)).await;
                        continue 'register;
                    }
                },
            };
            let text = String::from_utf8(asset.data).map_err(|_| Fatal::AssetNotUtf8)?;
            let sources = wvbi_core::CampaignSources::from_bundle(&text).map_err(Fatal::Bundle)?;
            if sources.content_hash() != reg.campaign_hash {
                return Err(Fatal::AssetHash);
            }
            if cfg.mode == Mode::BenchNoOp {
                let rules = tokio::task::spawn_blocking(move || noop_rules_of(&sources))
                    .await
                    .map_err(|e| Fatal::Build(e.to_string()))??;
                noop_rules = Some((reg.campaign_hash.clone(), Arc::new(rules)));
            } else {
                let cache = (cfg.cache_mb as usize) << 20;
                let build = tokio::task::spawn_blocking(move || Executor::new(&sources, cache));
                let e = tokio::select! {
                    e = build => e.map_err(|e| Fatal::Build(e.to_string()))??,
                    // Nothing is leased yet: a stop during the build ends the worker at once.
                    _ = stop.next_event() => return stopped_anyway(stats, in_flight.len(), "stopping"),
                };
                let e = Arc::new(e);
                // A new campaign: a new pool.
                {
                    let mut q = queue.jobs.lock().unwrap_or_else(|e| e.into_inner());
                    q.1 = true;
                }
                queue.ready.notify_all();
                for h in pool.drain(..) {
                    let _ = h.join();
                }
                queue.jobs.lock().unwrap_or_else(|e| e.into_inner()).1 = false;
                pool = start_pool(e.clone(), threads, queue.clone(), done_tx.clone());
                exec = Some((reg.campaign_hash.clone(), e));
            }
        }
        let heartbeat_every = Duration::from_secs(reg.heartbeat_seconds.max(1) as u64);
        let mut last_heartbeat = Instant::now();
        let mut next_lease = Instant::now();
        let mut complete = false;

        loop {
            let stopping = stop.now();
            // Hand back what has not started.
            if stopping {
                let unstarted: Vec<pb::Job> = {
                    let mut q = queue.jobs.lock().unwrap_or_else(|e| e.into_inner());
                    q.0.drain(..).collect()
                };
                if !unstarted.is_empty() {
                    let ids: Vec<u64> = unstarted.iter().map(|j| j.job_id).collect();
                    for id in &ids {
                        in_flight.remove(id);
                    }
                    let mut inner = client.inner.clone();
                    match bounded(
                        &mut stop,
                        inner.release_jobs(client.req(pb::ReleaseRequest {
                            worker_id,
                            job_ids: ids.clone(),
                        })),
                    )
                    .await
                    {
                        Ok(r) => stats.released += r.into_inner().released as u64,
                        Err(s) => {
                            tracing::warn!(
                                "release failed ({}); the leases will expire",
                                cause(&s)
                            );
                            if !matches!(classify(s), CallError::Unknown) {
                                return stopped_anyway(stats, in_flight.len(), "stopping");
                            }
                        }
                    }
                }
                // Running jobs that did not finish within the grace period are handed back too (a
                // solver thread cannot be interrupted; its result is dropped) and the worker exits.
                if stop.overdue() {
                    let ids: Vec<u64> = in_flight.keys().copied().collect();
                    if !ids.is_empty() {
                        let mut inner = client.inner.clone();
                        let release = inner.release_jobs(client.req(pb::ReleaseRequest {
                            worker_id,
                            job_ids: ids,
                        }));
                        if let Ok(Ok(r)) =
                            tokio::time::timeout(Duration::from_secs(1), release).await
                        {
                            stats.released += r.into_inner().released as u64;
                        }
                    }
                    return stopped_anyway(
                        stats,
                        in_flight.len(),
                        "still running at the end of the grace period",
                    );
                }
            }
            // Lease more while there is room.
            if !stopping && !complete && in_flight.len() < batch && Instant::now() >= next_lease {
                let held = exec
                    .as_ref()
                    .map(|(_, e)| e.held_wind_records())
                    .unwrap_or_default()
                    .into_iter()
                    .map(|(g, u, r)| pb::WindRecordKey {
                        group_angle_mdeg: g,
                        u3s_mm_s: u,
                        record: r,
                    })
                    .collect();
                let want = batch - in_flight.len();
                let mut inner = client.inner.clone();
                match bounded(
                    &mut stop,
                    inner.lease_jobs(client.req(pb::LeaseRequest {
                        worker_id,
                        max_jobs: want as u32,
                        held_wind_records: held,
                    })),
                )
                .await
                {
                    Ok(r) => {
                        failures = 0;
                        let r = r.into_inner();
                        if r.jobs.is_empty() {
                            complete = r.campaign_complete;
                            next_lease = Instant::now()
                                + Duration::from_millis(r.retry_after_ms.clamp(20, 5000) as u64);
                        }
                        for j in r.jobs {
                            in_flight.insert(j.job_id, j.attempt);
                            match cfg.mode {
                                Mode::BenchNoOp => {
                                    let rules = noop_rules.as_ref().map(|r| r.1.as_ref());
                                    pending_results.push(noop_result(&j, rules))
                                }
                                Mode::Solver => {
                                    let mut q =
                                        queue.jobs.lock().unwrap_or_else(|e| e.into_inner());
                                    q.0.push_back(j);
                                    drop(q);
                                    queue.ready.notify_one();
                                }
                            }
                        }
                    }
                    Err(s) => match classify(s) {
                        CallError::Fatal(f) => return Err(f),
                        CallError::Unknown => continue 'register,
                        CallError::Retry(s) => {
                            failures += 1;
                            tracing::warn!("lease failed ({}); retrying", cause(&s));
                            next_lease = Instant::now() + backoff(failures);
                            if failures > 3 {
                                // Down for a while: register again (a restarted coordinator does not
                                // know this worker), which also applies --give-up-after.
                                continue 'register;
                            }
                        }
                    },
                }
            }
            if complete && in_flight.is_empty() && pending_results.is_empty() {
                return Ok((Exit::Complete, stats));
            }
            if stopping && in_flight.is_empty() && pending_results.is_empty() {
                return Ok((Exit::Stopped, stats));
            }
            // Collect finished jobs: wait a little for the first, then take what is there.
            let wait = if pending_results.is_empty() && pending_failures.is_empty() {
                if in_flight.len() < batch && !complete && !stopping {
                    next_lease
                        .saturating_duration_since(Instant::now())
                        .min(Duration::from_millis(200))
                } else {
                    Duration::from_millis(200)
                }
            } else {
                Duration::ZERO
            };
            if !wait.is_zero() {
                tokio::select! {
                    d = done_rx.recv() => if let Some(d) = d { absorb(d, &mut pending_results, &mut pending_failures, &mut cancelled, &mut in_flight) },
                    _ = tokio::time::sleep(wait) => {}
                    _ = stop.next_event() => {}
                }
            }
            while let Ok(d) = done_rx.try_recv() {
                absorb(
                    d,
                    &mut pending_results,
                    &mut pending_failures,
                    &mut cancelled,
                    &mut in_flight,
                );
            }
            // Report.
            if !pending_results.is_empty() || !pending_failures.is_empty() {
                let req = pb::ReportRequest {
                    worker_id,
                    results: pending_results.clone(),
                    failures: pending_failures.clone(),
                };
                let mut inner = client.inner.clone();
                match bounded(&mut stop, inner.report_results(client.req(req))).await {
                    Ok(r) => {
                        failures = 0;
                        let r = r.into_inner();
                        stats.rejected += r.rejected_job_ids.len() as u64;
                        stats.results += pending_results.len() as u64;
                        stats.failures += pending_failures.len() as u64;
                        for x in &pending_results {
                            in_flight.remove(&x.job_id);
                        }
                        for x in &pending_failures {
                            in_flight.remove(&x.job_id);
                        }
                        pending_results.clear();
                        pending_failures.clear();
                    }
                    Err(s) => match classify(s) {
                        CallError::Fatal(f) => return Err(f),
                        CallError::Unknown => continue 'register,
                        CallError::Retry(s) if stop.now() => {
                            return stopped_anyway(stats, in_flight.len(), &cause(&s));
                        }
                        CallError::Retry(s) => {
                            failures += 1;
                            tracing::warn!("report failed ({}); retrying", cause(&s));
                            stop.pause(backoff(failures)).await;
                            if failures > 3 {
                                continue 'register;
                            }
                        }
                    },
                }
            }
            // Heartbeat.
            if !in_flight.is_empty() && last_heartbeat.elapsed() >= heartbeat_every {
                last_heartbeat = Instant::now();
                let ids: Vec<u64> = in_flight.keys().copied().collect();
                let mut inner = client.inner.clone();
                match bounded(
                    &mut stop,
                    inner.heartbeat(client.req(pb::HeartbeatRequest {
                        worker_id,
                        job_ids: ids,
                    })),
                )
                .await
                {
                    Ok(r) => {
                        for id in r.into_inner().cancelled_job_ids {
                            // A cancelled job still running finishes, but is not reported.
                            in_flight.remove(&id);
                            cancelled.insert(id);
                            let mut q = queue.jobs.lock().unwrap_or_else(|e| e.into_inner());
                            q.0.retain(|j| j.job_id != id);
                        }
                    }
                    Err(s) => match classify(s) {
                        CallError::Fatal(f) => return Err(f),
                        CallError::Unknown => continue 'register,
                        CallError::Retry(_) => {}
                    },
                }
            }
        }
    }
}

fn absorb(
    (job, r, ms): Done,
    results: &mut Vec<pb::JobResult>,
    failures: &mut Vec<pb::JobFailure>,
    cancelled: &mut std::collections::HashSet<u64>,
    in_flight: &mut HashMap<u64, u32>,
) {
    if cancelled.remove(&job.job_id) || !in_flight.contains_key(&job.job_id) {
        return;
    }
    match r {
        Ok(r) => results.push(to_pb_result(&job, &r, ms)),
        Err(e) => failures.push(pb::JobFailure {
            job_id: job.job_id,
            attempt: job.attempt,
            error: e.to_string(),
            retryable: e.retryable(),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_job_without_scenario_is_refused_by_id() {
        let j = pb::Job {
            job_id: 42,
            ..Default::default()
        };
        let e = to_work_job(&j).expect_err("no scenario");
        assert_eq!(e.to_string(), "job 42: no scenario");
        assert!(!e.retryable());
    }

    #[test]
    fn fatal_errors_keep_their_texts() {
        assert_eq!(
            Fatal::Refused("campaign hash differs".into()).to_string(),
            "the coordinator refused: campaign hash differs"
        );
        assert_eq!(
            Fatal::CaWithoutHttps {
                url: "http://h:1".into()
            }
            .to_string(),
            "--ca given but --coordinator http://h:1 is not https://"
        );
        let cfg = Config {
            coordinator: "not a url".into(),
            token: "t".into(),
            ca_pem: None,
            threads: 1,
            cache_mb: 1,
            name: "n".into(),
            mode: Mode::BenchNoOp,
            lease_batch: 0,
            give_up_after: None,
        };
        let e = channel(&cfg).expect_err("bad url");
        assert!(matches!(e, Fatal::Endpoint { .. }), "{e:?}");
        assert!(
            e.to_string().starts_with("--coordinator not a url: "),
            "{e}"
        );
    }
}
