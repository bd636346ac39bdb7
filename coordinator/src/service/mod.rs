//! The coordinator's async shell: the gRPC service over the synchronous [`Scheduler`] and a
//! [`CampaignStore`].
//!
//! Every request takes the state lock, lets the scheduler decide, queues the resulting state changes
//! with the store while still holding the lock (so the store sees changes in the order they happened),
//! releases the lock and answers only once the changes are committed. A result acknowledged to a worker
//! has therefore reached the store's durable log: it survives a `kill -9` of the coordinator. If the
//! store ever fails to commit, the coordinator stops serving (its memory would be ahead of its
//! database); restarting it resumes from what was committed.
//!
//! - `farm.rs`: the state behind the lock and its translation into store writes;
//! - `grpc.rs`: the protocol handlers and the token check;
//! - `error.rs`: the service's errors and their mapping to gRPC status codes;
//! - `version.rs`: the solver-version rule (which databases, workers and results a coordinator takes);
//! - `statistics.rs`: keeps the stored bootstrap curves of the scenarios' V_c current;
//! - `metrics.rs`: the counters the requests bump and the Prometheus endpoint
//!   (`--metrics-listen`).
//!
//! [`Scheduler`]: crate::scheduler::Scheduler

mod error;
mod farm;
mod grpc;
pub mod metrics;
mod ready_age;
pub mod statistics;
pub mod version;

use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::sync::watch;
use wvbi_core::config::{Campaign, CampaignSources};
use wvbi_proto::tonic::{self, Status};

pub use error::ServiceError;
pub use farm::{Farm, WorkerInfo};
pub use grpc::{Auth, Service, STATUS_FORMAT};
pub use version::{SolverChange, SolverVersionError};

use crate::scheduler::{Millis, Policy};
use crate::store::{self, Applied, CampaignStore, CommitFuture, Loaded, WriteSet};

/// The service state shared by every request.
pub struct Shared {
    pub farm: Mutex<Farm>,
    pub store: Arc<dyn CampaignStore>,
    pub hash: String,
    pub bundle: String,
    pub campaign_name: String,
    /// The solver version this coordinator serves: workers and results must carry it.
    pub solver_version: String,
    /// Turns true when nothing is left to run.
    pub finished: watch::Sender<bool>,
    /// Turns to the error when the store failed: the coordinator must stop.
    pub broken: watch::Sender<Option<String>>,
    /// The counters of this run (`wvbi_*_total` metrics).
    pub metrics: Arc<metrics::Metrics>,
}

impl Shared {
    /// The state a coordinator serves: the scheduler rebuilt from what the store holds (`loaded`, of
    /// the built `campaign`), with what the restore changed (void leases of a previous run,
    /// re-derived rungs) committed to `store` before anything is served. Results are checked against
    /// `rules` (`None` only in tests of the service's shell). [`CoordinatorBuilder::start`] serves
    /// the state it returns; a simulation of the farm calls it for each restart of the coordinator.
    pub async fn restore(
        store: Arc<dyn CampaignStore>,
        loaded: Loaded,
        policy: Policy,
        campaign: &Campaign,
        rules: Option<wvbi_core::result_rules::ResultRules>,
        solver_version: String,
    ) -> Result<Arc<Shared>, ServiceError> {
        let hash = loaded.hash.clone();
        let bundle = loaded.sources.to_bundle();
        let campaign_name = campaign.spec.name.clone();
        let plan = adaptive_plan(campaign, &loaded);
        let mut farm = Farm::with_adaptive(loaded, policy, campaign.spec.solver.assess, plan);
        farm.rules = rules;
        let mut w = WriteSet::default();
        farm.drain(&mut w);
        let finished = farm.sched.finished();
        store.commit(w).await?;
        Ok(Arc::new(Shared {
            farm: Mutex::new(farm),
            store,
            hash,
            bundle,
            campaign_name,
            solver_version,
            finished: watch::channel(finished).0,
            broken: watch::channel(None).0,
            metrics: Default::default(),
        }))
    }

    /// The state lock (a panic while holding it leaves the state as it was at the panic).
    pub fn lock(&self) -> std::sync::MutexGuard<'_, Farm> {
        self.farm.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Queues the farm's changes (call with the lock held) and returns the commit to await.
    fn queue(&self, farm: &mut Farm, mut w: WriteSet) -> CommitFuture {
        farm.drain(&mut w);
        let finished = farm.sched.finished();
        if *self.finished.borrow() != finished {
            self.finished.send_replace(finished);
        }
        self.store.commit_queued(w)
    }

    /// Waits for a queued commit; a failure marks the coordinator broken.
    async fn committed(&self, fut: CommitFuture) -> Result<(), Status> {
        fut.await.map_err(|e| {
            self.broken.send_replace(Some(e.to_string()));
            Status::from(ServiceError::Store(e))
        })
    }

    /// Returns expired leases to the queue (run periodically).
    pub async fn tick(&self) -> Result<(), Status> {
        let fut = {
            let mut f = self.lock();
            let now = f.now();
            f.sched.expire(now);
            self.queue(&mut f, WriteSet::default())
        };
        self.committed(fut).await
    }

    /// Handles the requests other processes left in the store (`wvbi retry --failed`, `wvbi retry
    /// --from-worker`).
    pub async fn handle_requests(&self) -> Result<(), Status> {
        let reqs = self
            .store
            .open_requests()
            .await
            .map_err(ServiceError::Store)?;
        if reqs.is_empty() {
            return Ok(());
        }
        // Which stored results each credential sent, read before the lock: results committed later
        // (also ones accepted but not yet committed) are not superseded by this request.
        let mut under = std::collections::HashMap::new();
        for r in &reqs {
            if let store::RequestKind::SupersedeCredential(c) = &r.kind {
                let jobs = self
                    .store
                    .results_under_credential(c)
                    .await
                    .map_err(ServiceError::Store)?;
                under.insert(r.id, jobs);
            }
        }
        let fut = {
            let mut f = self.lock();
            let now = f.now();
            let mut w = WriteSet::default();
            for r in reqs {
                let outcome = match &r.kind {
                    store::RequestKind::RetryFailed => {
                        format!("{} jobs back in the queue", f.sched.retry_failed())
                    }
                    store::RequestKind::SupersedeCredential(c) => {
                        let jobs = under.remove(&r.id).unwrap_or_default();
                        supersede(&mut f, &mut w, r.id, c, &jobs, now)
                    }
                    store::RequestKind::Unknown(other) => format!("unknown request `{other}`"),
                };
                tracing::info!("request {} ({}): {outcome}", r.id, r.kind.as_str());
                w.requests_done.push((r.id, outcome));
            }
            self.queue(&mut f, w)
        };
        self.committed(fut).await
    }

    /// The worker a call names must be registered, under the call's credential (a refusal is
    /// counted).
    fn known_worker(&self, f: &mut Farm, id: u64, credential: &str) -> Result<(), Status> {
        let now = f.now();
        match f.workers.get_mut(&id) {
            Some(w) if w.credential == credential => {
                w.last_seen = now;
                Ok(())
            }
            Some(w) => {
                self.metrics.refused(metrics::reason::CREDENTIAL);
                Err(ServiceError::PermissionDenied(format!(
                    "worker {id} registered with credential `{}`, not `{credential}`",
                    w.credential
                ))
                .into())
            }
            None => {
                self.metrics.refused(metrics::reason::UNKNOWN_WORKER);
                Err(ServiceError::UnknownWorker(id).into())
            }
        }
    }

    /// Whether every worker seen within `recent_ms` has been told the campaign is complete.
    pub fn workers_told(&self, recent_ms: Millis) -> bool {
        let f = self.lock();
        f.workers_told(f.now(), recent_ms)
    }

    /// Jobs by state, as the scheduler holds them now.
    pub fn counts(&self) -> store::StateCounts {
        self.lock().sched.counts()
    }

    /// Jobs an adaptive design holds back now (counted as waiting in [`Shared::counts`]; they do not
    /// run unless the estimates release them).
    pub fn held_jobs(&self) -> usize {
        self.lock().sched.held_jobs()
    }
}

/// TLS files for `serve`.
pub struct Tls {
    pub cert_pem: Vec<u8>,
    pub key_pem: Vec<u8>,
}

/// A started coordinator.
pub struct Running {
    pub addr: SocketAddr,
    pub shared: Arc<Shared>,
    server: tokio::task::JoinHandle<Result<(), ServiceError>>,
    ticks: tokio::task::JoinHandle<()>,
    statistics: tokio::task::JoinHandle<statistics::StatisticsKeeper>,
    /// The Prometheus endpoint, when one was asked for.
    metrics: Option<tokio::task::JoinHandle<()>>,
    /// Where the Prometheus endpoint listens (`GET /metrics`), when one was asked for.
    pub metrics_addr: Option<SocketAddr>,
    shutdown: watch::Sender<bool>,
    /// The credentials the server accepts (replace the named ones on SIGHUP).
    pub auth: Auth,
}

impl Running {
    /// Stops serving, waits for the server, brings the stored scenario statistics up to date and waits
    /// for the store to commit what was queued (the store stays open for the caller's last reads; close
    /// it after).
    pub async fn stop(self) -> Result<(), ServiceError> {
        self.shutdown.send_replace(true);
        let r = self
            .server
            .await
            .map_err(|e| ServiceError::Server(e.to_string()))?;
        let _ = self.ticks.await;
        if let Some(m) = self.metrics {
            let _ = m.await;
        }
        statistics::last_pass(self.statistics).await;
        self.shared.store.sync().await?;
        r
    }
}

/// The scheduler settings of a campaign.
pub fn policy_of(campaign: &Campaign) -> Policy {
    let p = &campaign.spec.policy;
    Policy {
        stop_at_first_accident: p.stop_at_first_accident,
        lease_ms: (p.lease_s * 1000.0).round() as i64,
        max_attempts: p.max_attempts.max(1),
        lease_order: p.lease_order,
    }
}

/// The scheduler's form of a campaign's adaptive records design, if it has one: the ladder's speeds as
/// the store keeps V_c (km/h) and each stored scenario's bootstrap seed (the one `wvbi results --stats`
/// uses, so that the estimates and the query agree).
pub fn adaptive_plan(
    campaign: &Campaign,
    loaded: &Loaded,
) -> Option<crate::scheduler::AdaptivePlan> {
    let rule = *campaign.spec.matrix.as_ref()?.records.adaptive()?;
    Some(crate::scheduler::AdaptivePlan {
        rule,
        speeds_kmh: loaded.speeds.iter().map(|s| s.1.kmh).collect(),
        seeds: loaded
            .scenarios
            .iter()
            .map(|s| {
                let r = &s.row;
                wvbi_core::seeds::scenario_seed(
                    campaign.spec.seed,
                    r.beta_deg,
                    r.lane,
                    r.u3s,
                    &r.vehicle,
                )
            })
            .collect(),
        replicates: wvbi_core::stats::BootstrapOptions::default().replicates,
    })
}

/// Checks everything a coordinator needs of a campaign before any store is opened or created, so that a
/// bad campaign writes nothing: it builds, its matrix expands, its modal model builds (workers build it
/// from the same files).
pub fn validate(src: &CampaignSources) -> Result<Campaign, ServiceError> {
    let campaign = src
        .build()
        .map_err(|e| ServiceError::Campaign(e.to_string()))?;
    store::expand(&campaign)?;
    wvbi_core::job::campaign_modal_model(&campaign)
        .map_err(|e| ServiceError::Campaign(e.to_string()))?;
    Ok(campaign)
}

/// The rules every reported result of `campaign` must pass (they need the modal model's girders).
pub fn result_rules(
    campaign: &Campaign,
) -> Result<wvbi_core::result_rules::ResultRules, ServiceError> {
    let modal = wvbi_core::job::campaign_modal_model(campaign)
        .map_err(|e| ServiceError::Campaign(e.to_string()))?;
    Ok(wvbi_core::result_rules::ResultRules::of(campaign, &modal))
}

/// A store ready to serve.
#[derive(Debug)]
pub struct Prepared {
    /// What applying the campaign did.
    pub applied: Applied,
    pub loaded: Loaded,
    /// Stored results of another solver version, accepted by `accept_solver_change` (warn with it).
    pub solver_change: Option<SolverChange>,
}

/// Checks the solver versions of the stored results against this build's
/// ([`version::check_resume`]), then applies a validated campaign to the store and loads it. A refused
/// solver change writes nothing.
pub async fn prepare(
    store: &dyn CampaignStore,
    src: &CampaignSources,
    campaign: &Campaign,
    accept_solver_change: bool,
) -> Result<Prepared, ServiceError> {
    let stored = store.solver_versions().await?;
    let solver_change =
        version::check_resume(&stored, wvbi_core::SOLVER_VERSION, accept_solver_change)?;
    let applied = store.apply_campaign(src, campaign).await?;
    let loaded = store.load().await?;
    Ok(Prepared {
        applied,
        loaded,
        solver_change,
    })
}

/// Builds and starts a coordinator.
pub struct CoordinatorBuilder {
    store: Arc<dyn CampaignStore>,
    loaded: Loaded,
    policy: Policy,
    token: String,
    named: crate::credentials::Credentials,
    tls: Option<Tls>,
    solver_version: String,
    metrics: Option<tokio::net::TcpListener>,
}

impl CoordinatorBuilder {
    /// A coordinator over `store`, whose campaign is `loaded`, with the campaign's `policy`.
    pub fn new(store: Arc<dyn CampaignStore>, loaded: Loaded, policy: Policy) -> Self {
        CoordinatorBuilder {
            store,
            loaded,
            policy,
            token: String::new(),
            named: Default::default(),
            tls: None,
            solver_version: wvbi_core::SOLVER_VERSION.to_string(),
            metrics: None,
        }
    }

    /// The solver version workers must register with (default: this build's
    /// `wvbi_core::SOLVER_VERSION`; `wvbi bench farm` serves its no-op workers' version).
    pub fn solver_version(mut self, v: impl Into<String>) -> Self {
        self.solver_version = v.into();
        self
    }

    /// The bearer token every call must carry.
    pub fn token(mut self, token: impl Into<String>) -> Self {
        self.token = token.into();
        self
    }

    /// Named per-worker credentials accepted beside the shared token (`--tokens-file`).
    pub fn credentials(mut self, named: crate::credentials::Credentials) -> Self {
        self.named = named;
        self
    }

    /// Serve TLS with this certificate and key.
    pub fn tls(mut self, tls: Option<Tls>) -> Self {
        self.tls = tls;
        self
    }

    /// Serve the Prometheus metrics (`GET /metrics`, plain HTTP) on this listener.
    pub fn metrics(mut self, listener: Option<tokio::net::TcpListener>) -> Self {
        self.metrics = listener;
        self
    }

    /// Restores the scheduler, persists what the restore changed, and serves on `listener`.
    pub async fn start(self, listener: tokio::net::TcpListener) -> Result<Running, ServiceError> {
        let CoordinatorBuilder {
            store,
            loaded,
            policy,
            token,
            named,
            tls,
            solver_version,
            metrics: metrics_listener,
        } = self;
        let campaign = loaded
            .sources
            .build()
            .map_err(|e| ServiceError::Campaign(e.to_string()))?;
        let keeper = statistics::StatisticsKeeper::new(store.clone(), campaign.spec.seed);
        let rules = result_rules(&campaign)?;
        let shared = Shared::restore(
            store,
            loaded,
            policy,
            &campaign,
            Some(rules),
            solver_version,
        )
        .await?;
        let addr = listener
            .local_addr()
            .map_err(|e| transport("listener address", e))?;
        let (shutdown_tx, shutdown_rx) = watch::channel(false);
        let auth = Auth::with_named(&token, &named).counting(shared.metrics.clone());
        let router = router(&shared, auth.clone(), tls).await?;
        shared
            .handle_requests()
            .await
            .map_err(|e| ServiceError::Server(e.message().to_string()))?;
        let ticks = spawn_ticks(shared.clone(), shutdown_rx.clone());
        let statistics = statistics::spawn(keeper, shutdown_rx.clone());
        let metrics_addr = match &metrics_listener {
            Some(l) => Some(
                l.local_addr()
                    .map_err(|e| transport("metrics listener address", e))?,
            ),
            None => None,
        };
        let metrics = metrics_listener
            .map(|l| tokio::spawn(metrics::serve(l, shared.clone(), shutdown_rx.clone())));
        let server = tokio::spawn(serve(router, listener, shutdown_rx));
        Ok(Running {
            addr,
            shared,
            server,
            ticks,
            statistics,
            metrics,
            metrics_addr,
            shutdown: shutdown_tx,
            auth,
        })
    }
}

fn transport(
    what: &'static str,
    e: impl std::error::Error + Send + Sync + 'static,
) -> ServiceError {
    ServiceError::Transport {
        what,
        source: Box::new(e),
    }
}

/// The gRPC router: health, reflection and the coordinator behind the token check.
async fn router(
    shared: &Arc<Shared>,
    auth: Auth,
    tls: Option<Tls>,
) -> Result<tonic::transport::server::Router, ServiceError> {
    let svc = Service {
        shared: shared.clone(),
    };
    let (health_reporter, health) = tonic_health::server::health_reporter();
    health_reporter
        .set_serving::<wvbi_proto::CoordinatorServer<Service>>()
        .await;
    let reflection = tonic_reflection::server::Builder::configure()
        .register_encoded_file_descriptor_set(wvbi_proto::FILE_DESCRIPTOR_SET)
        .build_v1()
        .map_err(|e| transport("reflection service", e))?;
    let mut builder = tonic::transport::Server::builder()
        .tcp_nodelay(true)
        .http2_keepalive_interval(Some(Duration::from_secs(30)));
    if let Some(t) = tls {
        let id = tonic::transport::Identity::from_pem(t.cert_pem, t.key_pem);
        builder = builder
            .tls_config(tonic::transport::ServerTlsConfig::new().identity(id))
            .map_err(|e| transport("TLS certificate or key", e))?;
    }
    Ok(builder
        .add_service(health)
        .add_service(reflection)
        .add_service(wvbi_proto::CoordinatorServer::with_interceptor(svc, auth)))
}

/// Lease expiry every 0.5 s, requests from other processes every second.
fn spawn_ticks(
    shared: Arc<Shared>,
    mut stop: watch::Receiver<bool>,
) -> tokio::task::JoinHandle<()> {
    tokio::spawn(async move {
        let mut iv = tokio::time::interval(Duration::from_millis(500));
        let mut n = 0u64;
        loop {
            tokio::select! {
                _ = iv.tick() => {
                    n += 1;
                    if shared.tick().await.is_err() { break; }
                    if n.is_multiple_of(2) && shared.handle_requests().await.is_err() { break; }
                }
                _ = stop.changed() => break,
            }
        }
    })
}

async fn serve(
    router: tonic::transport::server::Router,
    listener: tokio::net::TcpListener,
    mut shutdown: watch::Receiver<bool>,
) -> Result<(), ServiceError> {
    // Accepted connections get TCP_NODELAY (the builder's setting applies only to listeners it binds
    // itself): without it, Nagle's algorithm and delayed ACKs add ~20-40 ms to every small response.
    let incoming = futures_util::StreamExt::map(
        tokio_stream::wrappers::TcpListenerStream::new(listener),
        |conn| {
            if let Ok(c) = &conn {
                let _ = c.set_nodelay(true);
            }
            conn
        },
    );
    router
        .serve_with_incoming_shutdown(incoming, async move {
            let _ = shutdown.wait_for(|v| *v).await;
        })
        .await
        .map_err(|e| transport("gRPC server", e))
}

/// Supersedes the stored results of `jobs` (those a worker registered with `credential` sent; request
/// `request`): moves them to the audit table, runs the jobs again and reopens their ladders
/// (docs/farm.md, "Superseding a worker's results"). Returns the request's outcome.
fn supersede(
    f: &mut Farm,
    w: &mut WriteSet,
    request: i64,
    credential: &str,
    jobs: &[u64],
    now: Millis,
) -> String {
    use crate::scheduler::{JobKey, JobState, StateKind};
    let keys: Vec<(u64, JobKey)> = jobs
        .iter()
        .filter_map(|&id| Some((id, f.key(id)?)))
        .filter(|(_, k)| f.sched.state(*k).as_ref().map(JobState::kind) == Some(StateKind::Done))
        .collect();
    let reopened = f
        .sched
        .supersede(&keys.iter().map(|(_, k)| *k).collect::<Vec<_>>());
    for &(id, k) in &keys {
        f.set_mode(k, None);
        w.superseded.push(store::SupersededResult {
            job_id: id,
            request_id: request,
            credential: credential.to_string(),
        });
    }
    // Workers under the credential that were seen within a minute can still send results.
    let mut live: Vec<u64> = f
        .workers
        .iter()
        .filter(|(_, i)| i.credential == credential && now - i.last_seen < 60_000)
        .map(|(id, _)| *id)
        .collect();
    live.sort_unstable();
    let mut out = format!(
        "{} results sent under credential `{credential}` superseded (kept in superseded_results), \
         {} ladders reopened",
        keys.len(),
        reopened.len()
    );
    if !live.is_empty() {
        let ids: Vec<String> = live.iter().map(u64::to_string).collect();
        out.push_str(&format!(
            "; workers {} of this credential are still connected: remove `{credential}` from \
             --tokens-file and send the coordinator SIGHUP, or they can send more",
            ids.join(", ")
        ));
    }
    out
}
