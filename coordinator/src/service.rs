//! The coordinator's async shell: the gRPC service over the synchronous [`Scheduler`] and the store.
//!
//! Every request takes the state lock, lets the scheduler decide, queues the resulting state changes
//! with the store's writer while still holding the lock (so the store sees changes in the order they
//! happened), releases the lock and answers only once the changes are committed. A result acknowledged
//! to a worker has therefore reached the write-ahead log: it survives a `kill -9` of the coordinator.
//! If the store ever fails to commit, the coordinator stops serving (its memory would be ahead of its
//! database); restarting it resumes from what was committed.

use std::collections::HashSet;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::{Context, Result};
use sqlx::SqlitePool;
use subtle::ConstantTimeEq;
use tokio::sync::watch;
use wvbi_core::seeds::milli;
use wvbi_proto::tonic::{self, Request, Response, Status};
use wvbi_proto::v1 as pb;

use crate::scheduler::{CriticalSpeed, JobKey, JobState, Millis, Policy, Scheduler, StateKind};
use crate::store::{
    self, now_ms, CriticalRow, JobUpdate, Loaded, ResultRow, StoredMax, WorkerRow, WriteSet, Writer,
};

/// What the coordinator knows about a worker in this run.
#[derive(Debug, Clone)]
pub struct WorkerInfo {
    pub name: String,
    pub last_seen: Millis,
    /// The worker was told the campaign is complete.
    pub told_complete: bool,
}

/// The campaign state behind the lock.
pub struct Farm {
    pub sched: Scheduler,
    pub loaded: Loaded,
    /// Job id of (chain, rung): `job_ids[chain * speeds + rung]`.
    job_ids: Vec<u32>,
    /// Wind-record group id of (group angle mdeg, U_3s mm/s).
    group_of: std::collections::HashMap<(i64, i64), u32>,
    pub workers: std::collections::HashMap<u64, WorkerInfo>,
    next_worker: u64,
    pub policy: Policy,
    /// Results accepted in this run, with the time, for the rate in `status`.
    pub accepted: u64,
}

impl Farm {
    /// Builds the state from a loaded store.
    pub fn new(loaded: Loaded, policy: Policy) -> Farm {
        let mut group_of = std::collections::HashMap::new();
        let wind_group: Vec<u32> = loaded
            .scenarios
            .iter()
            .map(|s| {
                let k = (s.row.wind_group_mdeg, milli(s.row.u3s));
                let n = group_of.len() as u32;
                *group_of.entry(k).or_insert(n)
            })
            .collect();
        let speeds = loaded.speeds.len() as u16;
        let chains: Vec<(u32, u64)> = loaded.chains.iter().map(|c| (c.0, c.1)).collect();
        let mut job_ids = vec![0u32; chains.len() * speeds as usize];
        for (i, &(chain, rung)) in loaded.jobs.iter().enumerate() {
            job_ids[chain as usize * speeds as usize + rung as usize] = i as u32 + 1;
        }
        let known = loaded
            .known
            .iter()
            .filter_map(|(id, state, attempts, err, eta)| {
                let (chain, rung) = *loaded.jobs.get(*id as usize - 1)?;
                let k = JobKey { chain, speed: rung };
                let st = match (StateKind::try_from(state.as_str()), eta) {
                    (Ok(StateKind::Done), Some(e)) => JobState::Done { eta_g: *e },
                    (Ok(StateKind::Done), None) => JobState::Done { eta_g: 0.0 },
                    (Ok(StateKind::Failed), _) => JobState::Failed {
                        attempts: *attempts,
                        error: err.clone().unwrap_or_default(),
                    },
                    _ => JobState::Ready {
                        attempts: *attempts,
                    },
                };
                Some((k, st))
            });
        let known: Vec<(JobKey, JobState)> = known.collect();
        let mut sched = Scheduler::restore(policy, wind_group, speeds, &chains, known);
        // Journal only what differs from the store.
        let n = speeds as usize;
        let db_state = |k: &JobKey| -> u8 {
            let id = job_ids[k.chain as usize * n + k.speed as usize] as usize;
            loaded
                .job_states
                .get(id.wrapping_sub(1))
                .copied()
                .unwrap_or(u8::MAX)
        };
        let code = |st: Option<&JobState>| st.map_or(0, |st| st.kind().code());
        {
            let (jobs, chains_changed) = sched.drain_changes();
            let keep: HashSet<JobKey> = jobs
                .into_iter()
                .filter(|k| code(sched.state(*k)) != db_state(k))
                .collect();
            let chains_keep: Vec<u32> = chains_changed
                .into_iter()
                .filter(|c| {
                    let now = sched.critical_speed(*c);
                    let stored = loaded.critical.get(c);
                    match (now, stored) {
                        (None, None) => false,
                        (Some(_), None) | (None, Some(_)) => true,
                        (Some(CriticalSpeed::Censored), Some((_, censored))) => !censored,
                        (Some(CriticalSpeed::Found(r)), Some((v, censored))) => {
                            let m_s = r.map_or(0.0, |r| loaded.speeds[r as usize].1.m_s);
                            *censored || m_s.to_bits() != v.to_bits()
                        }
                    }
                })
                .collect();
            // Put the changes the store does not hold back in the journal.
            sched.journal(keep.into_iter(), chains_keep.into_iter());
        }
        let next_worker = loaded.max_worker_id + 1;
        Farm {
            sched,
            loaded,
            job_ids,
            group_of,
            workers: Default::default(),
            next_worker,
            policy,
            accepted: 0,
        }
    }

    fn speeds(&self) -> usize {
        self.loaded.speeds.len()
    }

    /// The job id of a scheduler key.
    pub fn job_id(&self, k: JobKey) -> u64 {
        self.job_ids[k.chain as usize * self.speeds() + k.speed as usize] as u64
    }

    /// The scheduler key of a job id.
    pub fn key(&self, id: u64) -> Option<JobKey> {
        let (chain, speed) = *self.loaded.jobs.get((id as usize).checked_sub(1)?)?;
        Some(JobKey { chain, speed })
    }

    /// The state changes since the last call, as store writes.
    pub fn drain(&mut self, w: &mut WriteSet) {
        let (mut jobs, chains) = self.sched.drain_changes();
        // A job's current state is what is written, so each job once is enough.
        jobs.sort_unstable();
        jobs.dedup();
        w.jobs.reserve(jobs.len());
        for k in jobs {
            let id = self.job_id(k);
            let (attempts, owner, deadline_ms, error) = match self.sched.state(k) {
                Some(JobState::Ready { attempts }) => (Some(*attempts), None, None, None),
                Some(JobState::Leased {
                    worker,
                    attempt,
                    deadline,
                }) => (Some(*attempt), Some(*worker), Some(*deadline), None),
                Some(JobState::Failed { attempts, error }) => {
                    (Some(*attempts), None, None, Some(error.clone()))
                }
                // Waiting, done, skipped: the stored attempt count stays.
                _ => (None, None, None, None),
            };
            let state = self
                .sched
                .state(k)
                .map_or(StateKind::Waiting, JobState::kind);
            let u = JobUpdate {
                id,
                state: state.as_str(),
                attempts,
                owner,
                deadline_ms,
                error,
            };
            w.jobs.push(u);
        }
        for chain in chains {
            let sp = &self.loaded.speeds;
            let value = self.sched.critical_speed(chain).map(|c| match c {
                CriticalSpeed::Found(Some(r)) => (
                    sp[r as usize].1.m_s,
                    sp[r as usize].1.kmh,
                    false,
                    sp.get(r as usize + 1).map(|s| s.1.kmh),
                ),
                CriticalSpeed::Found(None) => (0.0, 0.0, false, sp.first().map(|s| s.1.kmh)),
                CriticalSpeed::Censored => {
                    let top = sp[sp.len() - 1].1;
                    (top.m_s, top.kmh, true, None)
                }
            });
            w.critical.push(CriticalRow {
                chain_id: chain as u64 + 1,
                value,
            });
        }
    }

    /// The protocol message of a leased job.
    pub fn job_message(&self, k: JobKey, attempt: u32) -> pb::Job {
        let (sc, record, ws, rs) = self.loaded.chains[k.chain as usize];
        let s = &self.loaded.scenarios[sc as usize].row;
        let speed = self.loaded.speeds[k.speed as usize].1;
        pb::Job {
            job_id: self.job_id(k),
            attempt,
            scenario: Some(pb::Scenario {
                beta_deg: s.beta_deg,
                lane: s.lane,
                u3s: s.u3s,
                vehicle: s.vehicle.clone(),
            }),
            record,
            speed_kmh: speed.kmh,
            speed_m_s: speed.m_s,
            wind_record: Some(pb::WindRecordKey {
                group_angle_mdeg: s.wind_group_mdeg,
                u3s_mm_s: milli(s.u3s),
                record,
            }),
            wind_seed: ws,
            road_seed: rs,
            track_distance_mm: s.track_mm,
        }
    }
}

impl Farm {
    /// Whether every worker seen within `recent_ms` has been told that the campaign is complete.
    pub fn workers_told(&self, now: Millis, recent_ms: Millis) -> bool {
        self.workers
            .values()
            .all(|w| w.told_complete || now - w.last_seen > recent_ms)
    }
}

/// The service state shared by every request.
pub struct Shared {
    pub farm: Mutex<Farm>,
    pub writer: Writer,
    pub token: String,
    pub pool: SqlitePool,
    pub hash: String,
    pub bundle: String,
    pub campaign_name: String,
    /// Turns true when nothing is left to run.
    pub finished: watch::Sender<bool>,
    /// Turns true when the store failed: the coordinator must stop.
    pub broken: watch::Sender<Option<String>>,
}

impl Shared {
    fn lock(&self) -> std::sync::MutexGuard<'_, Farm> {
        self.farm.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Queues the farm's changes (call with the lock held) and returns the commit to await.
    fn queue(
        &self,
        farm: &mut Farm,
        mut w: WriteSet,
    ) -> impl std::future::Future<Output = Result<()>> {
        farm.drain(&mut w);
        let finished = farm.sched.finished();
        if *self.finished.borrow() != finished {
            self.finished.send_replace(finished);
        }
        self.writer.commit_queued(w)
    }

    async fn committed(
        &self,
        fut: impl std::future::Future<Output = Result<()>>,
    ) -> Result<(), Status> {
        fut.await.map_err(|e| {
            let msg = format!("{e:#}");
            self.broken.send_replace(Some(msg.clone()));
            Status::unavailable(format!("the coordinator's store failed: {msg}"))
        })
    }

    /// Returns expired leases to the queue (run periodically).
    pub async fn tick(&self) -> Result<(), Status> {
        let fut = {
            let mut f = self.lock();
            f.sched.expire(now_ms());
            self.queue(&mut f, WriteSet::default())
        };
        self.committed(fut).await
    }

    /// Handles the requests other processes left in the store (`wvbi retry --failed`).
    pub async fn handle_requests(&self) -> Result<(), Status> {
        let reqs = store::open_requests(&self.pool)
            .await
            .map_err(|e| Status::unavailable(e.to_string()))?;
        if reqs.is_empty() {
            return Ok(());
        }
        let fut = {
            let mut f = self.lock();
            let mut w = WriteSet::default();
            for (id, kind) in reqs {
                let outcome = match kind.as_str() {
                    "retry_failed" => format!("{} jobs back in the queue", f.sched.retry_failed()),
                    other => format!("unknown request `{other}`"),
                };
                tracing::info!("request {id} ({kind}): {outcome}");
                w.requests_done.push((id, outcome));
            }
            self.queue(&mut f, w)
        };
        self.committed(fut).await
    }

    fn known_worker(f: &mut Farm, id: u64) -> Result<(), Status> {
        match f.workers.get_mut(&id) {
            Some(w) => {
                w.last_seen = now_ms();
                Ok(())
            }
            None => Err(Status::not_found(format!(
                "unknown worker {id}: register again"
            ))),
        }
    }
}

/// The gRPC service.
#[derive(Clone)]
pub struct Service {
    pub shared: Arc<Shared>,
}

fn max_of(m: &Option<pb::Maximum>) -> Result<Option<StoredMax>, ()> {
    match m {
        None => Ok(None),
        Some(m) if m.value.is_finite() && m.time_s.is_finite() && m.x_m.is_finite() => {
            Ok(Some(StoredMax {
                value: m.value,
                t_s: m.time_s,
                x_m: m.x_m,
            }))
        }
        Some(_) => Err(()),
    }
}

#[tonic::async_trait]
impl wvbi_proto::Coordinator for Service {
    async fn register(
        &self,
        req: Request<pb::RegisterRequest>,
    ) -> Result<Response<pb::RegisterResponse>, Status> {
        let r = req.into_inner();
        let s = &self.shared;
        let (id, lease_s, fut) = {
            let mut f = s.lock();
            let id = f.next_worker;
            f.next_worker += 1;
            let name = if r.worker_name.is_empty() {
                format!("worker-{id}")
            } else {
                r.worker_name.clone()
            };
            f.workers.insert(
                id,
                WorkerInfo {
                    name: name.clone(),
                    last_seen: now_ms(),
                    told_complete: false,
                },
            );
            let w = WriteSet {
                workers: vec![WorkerRow {
                    id,
                    name,
                    hostname: r.hostname,
                    threads: r.threads,
                    cache_mb: r.cache_mb,
                    solver_version: r.solver_version,
                    cpu_features: r.cpu_features.join(","),
                }],
                ..Default::default()
            };
            let lease_s = (f.policy.lease_ms / 1000).max(1) as u32;
            (id, lease_s, s.queue(&mut f, w))
        };
        s.committed(fut).await?;
        tracing::info!(worker = id, "worker registered");
        Ok(Response::new(pb::RegisterResponse {
            worker_id: id,
            campaign_id: s.campaign_name.clone(),
            campaign_hash: s.hash.clone(),
            lease_seconds: lease_s,
            heartbeat_seconds: (lease_s / 4).clamp(1, 60),
        }))
    }

    async fn lease_jobs(
        &self,
        req: Request<pb::LeaseRequest>,
    ) -> Result<Response<pb::LeaseResponse>, Status> {
        let r = req.into_inner();
        let s = &self.shared;
        let (resp, fut) = {
            let mut f = s.lock();
            Shared::known_worker(&mut f, r.worker_id)?;
            let held: HashSet<(u32, u64)> = r
                .held_wind_records
                .iter()
                .filter_map(|k| {
                    f.group_of
                        .get(&(k.group_angle_mdeg, k.u3s_mm_s))
                        .map(|g| (*g, k.record))
                })
                .collect();
            let max = if r.max_jobs == 0 {
                16
            } else {
                r.max_jobs.min(10_000) as usize
            };
            let now = now_ms();
            let leases = f.sched.lease(r.worker_id, now, max, &held);
            let jobs: Vec<pb::Job> = leases
                .iter()
                .map(|l| f.job_message(l.job, l.attempt))
                .collect();
            let complete = jobs.is_empty() && f.sched.finished();
            if complete {
                if let Some(w) = f.workers.get_mut(&r.worker_id) {
                    w.told_complete = true;
                }
            }
            let resp = pb::LeaseResponse {
                lease_deadline_unix_ms: leases.first().map_or(0, |l| l.deadline),
                retry_after_ms: if jobs.is_empty() && !complete { 250 } else { 0 },
                campaign_complete: complete,
                jobs,
            };
            (resp, s.queue(&mut f, WriteSet::default()))
        };
        s.committed(fut).await?;
        Ok(Response::new(resp))
    }

    async fn heartbeat(
        &self,
        req: Request<pb::HeartbeatRequest>,
    ) -> Result<Response<pb::HeartbeatResponse>, Status> {
        let r = req.into_inner();
        let s = &self.shared;
        let (resp, fut) = {
            let mut f = s.lock();
            Shared::known_worker(&mut f, r.worker_id)?;
            let mut keys = Vec::with_capacity(r.job_ids.len());
            let mut cancelled = Vec::new();
            for id in &r.job_ids {
                match f.key(*id) {
                    Some(k) => keys.push(k),
                    None => cancelled.push(*id),
                }
            }
            let (deadline, gone) = f.sched.heartbeat(r.worker_id, now_ms(), &keys);
            cancelled.extend(gone.into_iter().map(|k| f.job_id(k)));
            let w = WriteSet {
                seen: vec![(r.worker_id, now_ms(), 0)],
                ..Default::default()
            };
            let resp = pb::HeartbeatResponse {
                lease_deadline_unix_ms: deadline,
                cancelled_job_ids: cancelled,
            };
            (resp, s.queue(&mut f, w))
        };
        s.committed(fut).await?;
        Ok(Response::new(resp))
    }

    async fn report_results(
        &self,
        req: Request<pb::ReportRequest>,
    ) -> Result<Response<pb::ReportResponse>, Status> {
        let r = req.into_inner();
        let s = &self.shared;
        let (resp, fut) = {
            let mut f = s.lock();
            Shared::known_worker(&mut f, r.worker_id)?;
            let mut w = WriteSet::default();
            let (mut accepted, mut duplicates, mut rejected) = (0u32, 0u32, Vec::new());
            for x in &r.results {
                let Some(k) = f.key(x.job_id) else {
                    rejected.push(x.job_id);
                    continue;
                };
                let maxima = [
                    max_of(&x.eta_o),
                    max_of(&x.eta_s),
                    max_of(&x.eta_y),
                    max_of(&x.eta_g),
                ];
                if maxima.iter().any(|m| m.is_err()) || x.governing_mode > 2 {
                    rejected.push(x.job_id);
                    continue;
                }
                let eta: [Option<StoredMax>; 4] = maxima.map(|m| m.ok().flatten());
                let eta_g = eta[3].map_or(0.0, |m| m.value);
                match f.sched.complete(k, eta_g) {
                    crate::scheduler::ReportOutcome::Accepted => {
                        accepted += 1;
                        let (_, _, ws, rs) = f.loaded.chains[k.chain as usize];
                        w.results.push(ResultRow {
                            job_id: x.job_id,
                            attempt: x.attempt,
                            eta,
                            governing: eta[3].map(|_| match x.governing_mode {
                                0 => "overturning",
                                1 => "side_slip",
                                _ => "yawing",
                            }),
                            steps: x.steps,
                            solver_version: x.solver_version.clone(),
                            worker_id: r.worker_id,
                            wall_time_ms: x.wall_time_ms,
                            wind_seed: ws,
                            road_seed: rs,
                        });
                    }
                    crate::scheduler::ReportOutcome::Duplicate => duplicates += 1,
                    crate::scheduler::ReportOutcome::Unknown => rejected.push(x.job_id),
                }
            }
            for x in &r.failures {
                match f.key(x.job_id) {
                    Some(k) => match f.sched.state(k) {
                        Some(JobState::Leased { attempt, .. }) if *attempt == x.attempt => {
                            f.sched.fail(k, x.attempt, x.error.clone(), x.retryable);
                            accepted += 1;
                        }
                        _ => rejected.push(x.job_id),
                    },
                    None => rejected.push(x.job_id),
                }
            }
            f.accepted += accepted as u64;
            w.seen.push((r.worker_id, now_ms(), w.results.len() as u64));
            let resp = pb::ReportResponse {
                accepted,
                duplicates,
                rejected_job_ids: rejected,
            };
            (resp, s.queue(&mut f, w))
        };
        s.committed(fut).await?;
        Ok(Response::new(resp))
    }

    async fn fetch_asset(
        &self,
        req: Request<pb::FetchAssetRequest>,
    ) -> Result<Response<pb::FetchAssetResponse>, Status> {
        let h = req.into_inner().content_hash;
        if h.len() != 64
            || !h
                .bytes()
                .all(|b| b.is_ascii_hexdigit() && !b.is_ascii_uppercase())
        {
            return Err(Status::invalid_argument(format!(
                "content_hash `{h}`: expected 64 lowercase hex digits"
            )));
        }
        let s = &self.shared;
        if h != s.hash {
            return Err(Status::not_found(format!("no asset with hash {h}")));
        }
        Ok(Response::new(pb::FetchAssetResponse {
            content_hash: h,
            name: s.campaign_name.clone(),
            media_type: "application/vnd.wvbi.campaign-bundle+json".into(),
            data: s.bundle.clone().into_bytes(),
        }))
    }

    async fn release_jobs(
        &self,
        req: Request<pb::ReleaseRequest>,
    ) -> Result<Response<pb::ReleaseResponse>, Status> {
        let r = req.into_inner();
        let s = &self.shared;
        let (n, fut) = {
            let mut f = s.lock();
            Shared::known_worker(&mut f, r.worker_id)?;
            let keys: Vec<JobKey> = r.job_ids.iter().filter_map(|id| f.key(*id)).collect();
            let n = f.sched.release(r.worker_id, &keys);
            (n, s.queue(&mut f, WriteSet::default()))
        };
        s.committed(fut).await?;
        Ok(Response::new(pb::ReleaseResponse { released: n as u32 }))
    }
}

/// Checks the bearer token of every call in constant time.
#[derive(Clone)]
pub struct Auth {
    expected: Arc<Vec<u8>>,
}

impl Auth {
    pub fn new(token: &str) -> Self {
        Auth {
            expected: Arc::new(format!("{}{}", wvbi_proto::BEARER_PREFIX, token).into_bytes()),
        }
    }
}

impl tonic::service::Interceptor for Auth {
    fn call(&mut self, req: Request<()>) -> Result<Request<()>, Status> {
        let got = req
            .metadata()
            .get(wvbi_proto::AUTHORIZATION_METADATA_KEY)
            .map(|v| v.as_bytes())
            .unwrap_or(b"");
        // Length is not secret; the comparison of equal-length values is constant-time.
        if got.len() == self.expected.len() && bool::from(got.ct_eq(&self.expected)) {
            Ok(req)
        } else {
            Err(Status::unauthenticated("missing or wrong bearer token"))
        }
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
    pub server: tokio::task::JoinHandle<Result<()>>,
    shutdown: watch::Sender<bool>,
    writer_task: tokio::task::JoinHandle<()>,
    _lock: Option<std::fs::File>,
}

impl Running {
    /// Stops serving, waits for the server and for the writer to commit what was queued.
    pub async fn stop(self) -> Result<()> {
        self.shutdown.send_replace(true);
        let r = self.server.await.context("server task")?;
        drop(self.shared);
        let _ = self.writer_task.await;
        r
    }
}

/// Opens (or creates) a store for a campaign, applies the campaign and loads it.
pub async fn prepare(
    db: &std::path::Path,
    src: &wvbi_core::CampaignSources,
) -> Result<(SqlitePool, store::Applied, Loaded, Policy)> {
    // Validate everything before the database file is created, so a bad campaign writes nothing.
    let campaign = src.build()?;
    store::expand(&campaign)?;
    // The modal model too (workers build it from the same files), so a bad one is refused here.
    wvbi_core::job::campaign_modal_model(&campaign).map_err(anyhow::Error::msg)?;
    let lock = store::lock(db)?;
    let pool = store::open(db, true).await?;
    let applied = store::apply_campaign(&pool, src, &campaign).await?;
    let mut loaded = store::load(&pool).await?;
    loaded.lock = Some(lock);
    let p = &campaign.spec.policy;
    let policy = Policy {
        stop_at_first_accident: p.stop_at_first_accident,
        lease_ms: (p.lease_s * 1000.0).round() as i64,
        max_attempts: p.max_attempts.max(1),
        lease_order: p.lease_order,
    };
    Ok((pool, applied, loaded, policy))
}

/// Starts the coordinator on `listener` over an applied store.
pub async fn start(
    db: &std::path::Path,
    pool: SqlitePool,
    loaded: Loaded,
    policy: Policy,
    token: String,
    listener: tokio::net::TcpListener,
    tls: Option<Tls>,
) -> Result<Running> {
    let mut loaded = loaded;
    let lock = loaded.lock.take();
    let conn = store::writer_connection(db).await?;
    let (writer, writer_task) = Writer::start(conn);
    let hash = loaded.hash.clone();
    let bundle = loaded.sources.to_bundle();
    let campaign_name = loaded
        .sources
        .build()
        .map(|c| c.spec.name)
        .unwrap_or_default();
    let mut farm = Farm::new(loaded, policy);
    // Persist what the restore changed (void leases of a previous run, re-derived rungs).
    let mut w = WriteSet::default();
    farm.drain(&mut w);
    let finished = farm.sched.finished();
    writer.commit(w).await?;
    let (finished_tx, _) = watch::channel(finished);
    let (broken_tx, _) = watch::channel(None);
    let shared = Arc::new(Shared {
        farm: Mutex::new(farm),
        writer,
        token: token.clone(),
        pool,
        hash,
        bundle,
        campaign_name,
        finished: finished_tx,
        broken: broken_tx,
    });
    let addr = listener.local_addr()?;
    let (shutdown_tx, mut shutdown_rx) = watch::channel(false);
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
        .context("reflection service")?;
    let mut builder = tonic::transport::Server::builder()
        .tcp_nodelay(true)
        .http2_keepalive_interval(Some(Duration::from_secs(30)));
    if let Some(t) = tls {
        let id = tonic::transport::Identity::from_pem(t.cert_pem, t.key_pem);
        builder = builder
            .tls_config(tonic::transport::ServerTlsConfig::new().identity(id))
            .context("TLS certificate or key")?;
    }
    let router = builder
        .add_service(health)
        .add_service(reflection)
        .add_service(wvbi_proto::CoordinatorServer::with_interceptor(
            svc,
            Auth::new(&token),
        ));
    shared
        .handle_requests()
        .await
        .map_err(|e| anyhow::anyhow!("{}", e.message()))?;
    let tick_shared = shared.clone();
    let mut tick_stop = shutdown_rx.clone();
    tokio::spawn(async move {
        let mut iv = tokio::time::interval(Duration::from_millis(500));
        let mut n = 0u64;
        loop {
            tokio::select! {
                _ = iv.tick() => {
                    n += 1;
                    if tick_shared.tick().await.is_err() { break; }
                    if n.is_multiple_of(2) && tick_shared.handle_requests().await.is_err() { break; }
                }
                _ = tick_stop.changed() => break,
            }
        }
    });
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
    let server = tokio::spawn(async move {
        router
            .serve_with_incoming_shutdown(incoming, async move {
                let _ = shutdown_rx.wait_for(|v| *v).await;
            })
            .await
            .context("gRPC server")
    });
    Ok(Running {
        addr,
        shared,
        server,
        shutdown: shutdown_tx,
        writer_task,
        _lock: lock,
    })
}
