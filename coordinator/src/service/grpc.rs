//! The gRPC adapter: each handler unwraps its request, lets the scheduler decide under the state lock,
//! queues the resulting writes in order, and answers once they are committed. Errors become gRPC
//! statuses in one place ([`ServiceError`]'s `From` impl).

use std::collections::HashSet;
use std::sync::Arc;

use subtle::ConstantTimeEq;
use wvbi_core::solver::AssessWindow;
use wvbi_proto::tonic::{self, Request, Response, Status};
use wvbi_proto::v1 as pb;

use super::farm::WorkerInfo;
use super::version::{check_result, check_worker};
use super::{ServiceError, Shared};
use crate::scheduler::{JobKey, JobState, ReportOutcome};
use crate::store::{now_ms, Governing, ResultRow, StoredMax, WorkerRow, WorkerSeen, WriteSet};

/// The gRPC service.
#[derive(Clone)]
pub struct Service {
    pub shared: Arc<Shared>,
}

/// A reported maximum: `Err` when any of its numbers is not finite.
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

fn governing(mode: u32) -> Governing {
    match mode {
        0 => Governing::Overturning,
        1 => Governing::SideSlip,
        _ => Governing::Yawing,
    }
}

impl Service {
    /// Accepts or refuses one reported result; accepted ones are added to `w`. A result must carry
    /// the solver version its worker registered with (which is the coordinator's). The ladder follows
    /// the reading the campaign assesses (`solver.assess`); a result with a whole-crossing η_G but
    /// no deck one (from a worker older than the deck reading) is refused.
    fn report_one(
        f: &mut super::Farm,
        worker_id: u64,
        x: &pb::JobResult,
        w: &mut WriteSet,
    ) -> Result<bool, ()> {
        let k = f.key(x.job_id).ok_or(())?;
        let registered = f.workers.get(&worker_id).map(|w| w.solver_version.as_str());
        if let Err(e) = check_result(x.job_id, &x.solver_version, registered.unwrap_or_default()) {
            tracing::warn!(worker = worker_id, "result rejected: {e}");
            return Err(());
        }
        let (eta, governing) = reading([&x.eta_o, &x.eta_s, &x.eta_y, &x.eta_g], x.governing_mode)?;
        let (deck_eta, deck_governing) = reading(
            [&x.deck_eta_o, &x.deck_eta_s, &x.deck_eta_y, &x.deck_eta_g],
            x.deck_governing_mode,
        )?;
        if eta[3].is_some() && deck_eta[3].is_none() {
            return Err(());
        }
        let assessed = match f.assess {
            AssessWindow::Deck => deck_eta[3],
            AssessWindow::Crossing => eta[3],
        };
        let assessed_mode = match f.assess {
            AssessWindow::Deck => deck_governing,
            AssessWindow::Crossing => governing,
        };
        // The mode is known before the ladder decides, so a V_c decided by this result carries it.
        if !matches!(f.sched.state(k), Some(JobState::Done { .. })) {
            f.set_mode(k, assessed_mode);
        }
        match f.sched.complete(k, assessed.map_or(0.0, |m| m.value)) {
            ReportOutcome::Accepted => {
                let ch = f.loaded.chains[k.chain as usize];
                w.results.push(ResultRow {
                    job_id: x.job_id,
                    attempt: x.attempt,
                    eta,
                    governing,
                    deck_eta,
                    deck_governing,
                    steps: x.steps,
                    solver_version: x.solver_version.clone(),
                    worker_id,
                    wall_time_ms: x.wall_time_ms,
                    wind_seed: ch.wind_seed,
                    road_seed: ch.road_seed,
                });
                Ok(true)
            }
            ReportOutcome::Duplicate => Ok(false),
            ReportOutcome::Unknown => Err(()),
        }
    }
}

/// One reading of a result: [η_o, η_s, η_y, η_G] and the mode of η_G.
type Reading = ([Option<StoredMax>; 4], Option<Governing>);

/// One reading of a reported result: `Err` when a number is not finite or the mode is unknown.
fn reading(m: [&Option<pb::Maximum>; 4], mode: u32) -> Result<Reading, ()> {
    if mode > 2 {
        return Err(());
    }
    let [o, s, y, g] = m.map(max_of);
    let eta = [o?, s?, y?, g?];
    Ok((eta, eta[3].map(|_| governing(mode))))
}

#[tonic::async_trait]
impl wvbi_proto::Coordinator for Service {
    #[tracing::instrument(skip_all)]
    async fn register(
        &self,
        req: Request<pb::RegisterRequest>,
    ) -> Result<Response<pb::RegisterResponse>, Status> {
        let r = req.into_inner();
        let s = &self.shared;
        if let Err(e) = check_worker(&r.solver_version, &s.solver_version) {
            tracing::warn!(worker = %r.worker_name, host = %r.hostname, "worker refused: {e}");
            return Err(ServiceError::from(e).into());
        }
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
                    solver_version: r.solver_version.clone(),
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

    #[tracing::instrument(skip_all)]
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
            let leases = f.sched.lease(r.worker_id, now_ms(), max, &held);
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

    #[tracing::instrument(skip_all)]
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
                seen: vec![WorkerSeen {
                    id: r.worker_id,
                    at_ms: now_ms(),
                    results: 0,
                }],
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

    #[tracing::instrument(skip_all)]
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
                match Service::report_one(&mut f, r.worker_id, x, &mut w) {
                    Ok(true) => accepted += 1,
                    Ok(false) => duplicates += 1,
                    Err(()) => rejected.push(x.job_id),
                }
            }
            for x in &r.failures {
                let leased_now = |k: JobKey| matches!(f.sched.state(k), Some(JobState::Leased { attempt, .. }) if *attempt == x.attempt);
                match f.key(x.job_id) {
                    Some(k) if leased_now(k) => {
                        f.sched.fail(k, x.attempt, x.error.clone(), x.retryable);
                        accepted += 1;
                    }
                    _ => rejected.push(x.job_id),
                }
            }
            f.accepted += accepted as u64;
            w.seen.push(WorkerSeen {
                id: r.worker_id,
                at_ms: now_ms(),
                results: w.results.len() as u64,
            });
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

    #[tracing::instrument(skip_all)]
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
            return Err(ServiceError::InvalidArgument(format!(
                "content_hash `{h}`: expected 64 lowercase hex digits"
            ))
            .into());
        }
        let s = &self.shared;
        if h != s.hash {
            return Err(ServiceError::NoSuchAsset(h).into());
        }
        Ok(Response::new(pb::FetchAssetResponse {
            content_hash: h,
            name: s.campaign_name.clone(),
            media_type: "application/vnd.wvbi.campaign-bundle+json".into(),
            data: s.bundle.clone().into_bytes(),
        }))
    }

    #[tracing::instrument(skip_all)]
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
