//! The gRPC adapter: each handler unwraps its request, lets the scheduler decide under the state lock,
//! queues the resulting writes in order, and answers once they are committed. Errors become gRPC
//! statuses in one place ([`ServiceError`]'s `From` impl).

use std::collections::HashSet;
use std::sync::Arc;

use subtle::ConstantTimeEq;
use wvbi_core::solver::AssessWindow;
use wvbi_proto::tonic::{self, Code, Request, Response, Status};
use wvbi_proto::v1 as pb;

use super::farm::WorkerInfo;
use super::metrics::{reason, Metrics};
use super::version::{check_result, check_worker};
use super::{ServiceError, Shared};
use crate::scheduler::{JobKey, JobState, ReportOutcome};
use crate::store::{Governing, ResultRow, StoredMax, WorkerRow, WorkerSeen, WriteSet};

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

/// Why one result or failure of a report was refused.
#[derive(Debug)]
struct Refused {
    code: Code,
    /// A short reason, for counting.
    reason: &'static str,
    message: String,
}

fn invalid(reason: &'static str, message: String) -> Refused {
    Refused {
        code: Code::InvalidArgument,
        reason,
        message,
    }
}

fn precondition(reason: &'static str, message: String) -> Refused {
    Refused {
        code: Code::FailedPrecondition,
        reason,
        message,
    }
}

/// A reported maximum in the solver's terms (the result rules check its numbers).
fn solver_max(m: &Option<pb::Maximum>) -> Option<wvbi_core::solver::Maximum> {
    m.map(|m| wvbi_core::solver::Maximum {
        value: m.value,
        time_s: m.time_s,
        x_m: m.x_m,
    })
}

/// A reported reading in the solver's terms.
fn solver_reading(m: [&Option<pb::Maximum>; 4], mode: u32) -> wvbi_core::solver::Maxima {
    use wvbi_core::solver::AccidentMode;
    let [o, s, y, g] = m.map(solver_max);
    wvbi_core::solver::Maxima {
        eta_o: o,
        eta_s: s,
        eta_y: y,
        eta_g: g,
        governing: g.map(|_| match mode {
            0 => AccidentMode::Overturning,
            1 => AccidentMode::SideSlip,
            _ => AccidentMode::Yawing,
        }),
    }
}

impl Service {
    /// Accepts or refuses one reported result; accepted ones are added to `w`. A result must carry
    /// the solver version its worker registered with (which is the coordinator's), pass the campaign's
    /// result rules ([`wvbi_core::result_rules`]), and come from the job's current lease holder or,
    /// late, from a worker whose earlier lease of it ended without a result. The ladder follows the
    /// reading the campaign assesses (`solver.assess`). `Ok(false)`: a duplicate.
    fn report_one(
        f: &mut super::Farm,
        worker_id: u64,
        x: &pb::JobResult,
        w: &mut WriteSet,
    ) -> Result<bool, Refused> {
        let id = x.job_id;
        let k = f.key(id).ok_or_else(|| {
            invalid(
                "unknown_job",
                format!("job {id} is not a job of this campaign"),
            )
        })?;
        let registered = f.workers.get(&worker_id).map(|w| w.solver_version.as_str());
        if let Err(e) = check_result(id, &x.solver_version, registered.unwrap_or_default()) {
            return Err(invalid("solver_version", e.to_string()));
        }
        for (what, mode) in [
            ("governing_mode", x.governing_mode),
            ("deck_governing_mode", x.deck_governing_mode),
        ] {
            if mode > 2 {
                return Err(invalid(
                    "mode",
                    format!("job {id}: {what} = {mode}; allowed: 0 (overturning), 1 (side-slip), 2 (yawing)"),
                ));
            }
        }
        let crossing = [&x.eta_o, &x.eta_s, &x.eta_y, &x.eta_g];
        let deck = [&x.deck_eta_o, &x.deck_eta_s, &x.deck_eta_y, &x.deck_eta_g];
        if let Some(rules) = &f.rules {
            let (lane, speed) = f.lane_and_speed(k);
            let rep = wvbi_core::result_rules::Reported {
                crossing: solver_reading(crossing, x.governing_mode),
                deck: solver_reading(deck, x.deck_governing_mode),
                steps: x.steps,
            };
            rules
                .check(lane, speed, &rep)
                .map_err(|e| invalid(e.reason, format!("job {id}: {e}")))?;
        }
        let not_finite = || invalid("not_finite", format!("job {id}: a maximum is not finite"));
        let (eta, governing) = reading(crossing, x.governing_mode).map_err(|()| not_finite())?;
        let (deck_eta, deck_governing) =
            reading(deck, x.deck_governing_mode).map_err(|()| not_finite())?;
        if eta[3].is_some() && deck_eta[3].is_none() {
            return Err(invalid(
                "missing",
                format!("job {id}: deck η_G is missing (a worker older than the deck reading)"),
            ));
        }
        match f.sched.state(k) {
            Some(JobState::Done { .. }) => return Ok(false),
            Some(JobState::Waiting | JobState::Skipped) | None => {
                return Err(precondition(
                    "not_released",
                    format!("job {id} was never released by its ladder: no worker can have run it"),
                ))
            }
            Some(JobState::Leased { worker, .. }) if !f.sched.may_report(k, worker_id) => {
                return Err(precondition(
                    "not_holder",
                    format!("job {id} is leased to worker {worker}, which is not worker {worker_id}, and worker {worker_id} never held it"),
                ))
            }
            _ if !f.sched.may_report(k, worker_id) => {
                return Err(precondition(
                    "not_holder",
                    format!("job {id} was never leased to worker {worker_id}"),
                ))
            }
            _ => {}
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
        f.set_mode(k, assessed_mode);
        match f.sched.complete(k, assessed.map_or(0.0, |m| m.value)) {
            ReportOutcome::Accepted => {
                let ch = f.loaded.chains[k.chain as usize];
                w.results.push(ResultRow {
                    job_id: id,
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
            ReportOutcome::Unknown => Err(precondition(
                "not_released",
                format!("job {id} was never released by its ladder"),
            )),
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
        let cred = credential(&req);
        let r = req.into_inner();
        let s = &self.shared;
        if let Err(e) = check_worker(&r.solver_version, &s.solver_version) {
            tracing::warn!(worker = %r.worker_name, host = %r.hostname, "worker refused: {e}");
            s.metrics.refused(reason::WORKER_SOLVER_VERSION);
            return Err(ServiceError::from(e).into());
        }
        let instance = instance_id(&r.instance_id).inspect_err(|_| {
            s.metrics.refused(reason::INSTANCE_ID);
        })?;
        let (id, lease_s, fut) = {
            let mut f = s.lock();
            let now = f.now();
            let known = instance.as_ref().and_then(|i| f.instances.get(i).cloned());
            let id = match known {
                Some((id, c)) if c == cred => id,
                Some((_, c)) => {
                    s.metrics.refused(reason::CREDENTIAL);
                    return Err(ServiceError::PermissionDenied(format!(
                        "instance_id `{}` registered with credential `{c}`, not `{cred}`",
                        r.instance_id
                    ))
                    .into());
                }
                None => {
                    let id = f.next_worker;
                    f.next_worker += 1;
                    id
                }
            };
            if let Some(i) = &instance {
                f.instances.insert(i.clone(), (id, cred.clone()));
            }
            let name = if r.worker_name.is_empty() {
                format!("worker-{id}")
            } else {
                r.worker_name.clone()
            };
            f.workers.insert(
                id,
                WorkerInfo {
                    name: name.clone(),
                    instance_id: instance.clone(),
                    credential: cred.clone(),
                    solver_version: r.solver_version.clone(),
                    last_seen: now,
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
                    instance_id: instance,
                    credential: cred,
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
        let cred = credential(&req);
        let r = req.into_inner();
        let s = &self.shared;
        let (resp, fut) = {
            let mut f = s.lock();
            let now = f.now();
            s.known_worker(&mut f, r.worker_id, &cred)?;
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

    #[tracing::instrument(skip_all)]
    async fn heartbeat(
        &self,
        req: Request<pb::HeartbeatRequest>,
    ) -> Result<Response<pb::HeartbeatResponse>, Status> {
        let cred = credential(&req);
        let r = req.into_inner();
        let s = &self.shared;
        let (resp, fut) = {
            let mut f = s.lock();
            let now = f.now();
            s.known_worker(&mut f, r.worker_id, &cred)?;
            let mut keys = Vec::with_capacity(r.job_ids.len());
            let mut cancelled = Vec::new();
            for id in &r.job_ids {
                match f.key(*id) {
                    Some(k) => keys.push(k),
                    None => cancelled.push(*id),
                }
            }
            let (deadline, gone) = f.sched.heartbeat(r.worker_id, now, &keys);
            cancelled.extend(gone.into_iter().map(|k| f.job_id(k)));
            let w = WriteSet {
                seen: vec![WorkerSeen {
                    id: r.worker_id,
                    at_ms: now,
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
        let cred = credential(&req);
        let r = req.into_inner();
        let s = &self.shared;
        let (resp, stored, failures, fut) = {
            let mut f = s.lock();
            s.known_worker(&mut f, r.worker_id, &cred)?;
            let mut w = WriteSet::default();
            let (mut accepted, mut duplicates, mut failures) = (0u32, 0u32, 0u64);
            let mut refused: Vec<(u64, Refused)> = Vec::new();
            for x in &r.results {
                match Service::report_one(&mut f, r.worker_id, x, &mut w) {
                    Ok(true) => accepted += 1,
                    Ok(false) => duplicates += 1,
                    Err(e) => refused.push((x.job_id, e)),
                }
            }
            for x in &r.failures {
                match f.key(x.job_id) {
                    Some(k) if f.sched.holds(k, r.worker_id, x.attempt) => {
                        f.sched
                            .fail(k, r.worker_id, x.attempt, x.error.clone(), x.retryable);
                        accepted += 1;
                        failures += 1;
                    }
                    Some(_) => refused.push((
                        x.job_id,
                        precondition(
                            "failure_not_holder",
                            format!(
                                "job {}: worker {} does not hold its attempt {}",
                                x.job_id, r.worker_id, x.attempt
                            ),
                        ),
                    )),
                    None => refused.push((
                        x.job_id,
                        invalid(
                            "unknown_job",
                            format!("job {} is not a job of this campaign", x.job_id),
                        ),
                    )),
                }
            }
            for (_, e) in &refused {
                s.metrics.refused(e.reason);
                tracing::warn!(
                    worker = r.worker_id,
                    reason = e.reason,
                    "refused: {}",
                    e.message
                );
            }
            let rejected: Vec<u64> = refused.iter().map(|(id, _)| *id).collect();
            let refusals = refused
                .into_iter()
                .map(|(job_id, e)| pb::Refusal {
                    job_id,
                    code: e.code as u32,
                    reason: e.message,
                })
                .collect();
            f.accepted += accepted as u64;
            w.seen.push(WorkerSeen {
                id: r.worker_id,
                at_ms: f.now(),
                results: w.results.len() as u64,
            });
            let stored = w.results.len() as u64;
            let resp = pb::ReportResponse {
                accepted,
                duplicates,
                rejected_job_ids: rejected,
                refusals,
            };
            (resp, stored, failures, s.queue(&mut f, w))
        };
        s.committed(fut).await?;
        s.metrics.stored(stored);
        s.metrics.duplicates(resp.duplicates as u64);
        s.metrics.failures(failures);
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
            // Shown cut, like an instance id: the status message travels in a header.
            self.shared.metrics.refused(reason::CONTENT_HASH);
            return Err(ServiceError::InvalidArgument(format!(
                "content_hash `{}`: expected 64 lowercase hex digits",
                h.chars().take(80).collect::<String>()
            ))
            .into());
        }
        let s = &self.shared;
        if h != s.hash {
            s.metrics.refused(reason::NO_SUCH_ASSET);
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
        let cred = credential(&req);
        let r = req.into_inner();
        let s = &self.shared;
        let (n, fut) = {
            let mut f = s.lock();
            s.known_worker(&mut f, r.worker_id, &cred)?;
            let keys: Vec<JobKey> = r.job_ids.iter().filter_map(|id| f.key(*id)).collect();
            let n = f.sched.release(r.worker_id, &keys);
            (n, s.queue(&mut f, WriteSet::default()))
        };
        s.committed(fut).await?;
        Ok(Response::new(pb::ReleaseResponse { released: n as u32 }))
    }

    #[tracing::instrument(skip_all)]
    async fn status(
        &self,
        _req: Request<pb::StatusRequest>,
    ) -> Result<Response<pb::StatusReply>, Status> {
        let s = &self.shared;
        let now = s.lock().now();
        let st = s.store.status(now).await.map_err(ServiceError::Store)?;
        let status_json = serde_json::to_string(&st)
            .map_err(|e| ServiceError::Server(format!("the status does not serialise: {e}")))?;
        Ok(Response::new(pb::StatusReply {
            format: STATUS_FORMAT,
            status_json,
            database: s
                .store
                .database_path()
                .map(|p| p.display().to_string())
                .unwrap_or_default(),
        }))
    }
}

/// The layout of [`pb::StatusReply::status_json`]: the JSON of [`crate::store::Status`] as `wvbi
/// status --json` prints it. Raise it when a field changes meaning or goes away (added fields keep it).
pub const STATUS_FORMAT: u32 = 1;

/// The name of the credential a call was authenticated with, put in the request's extensions by
/// [`Auth`].
#[derive(Debug, Clone)]
pub struct Credential(pub String);

/// The name of the campaign's shared token as a credential.
pub const SHARED_CREDENTIAL: &str = crate::credentials::SHARED;

/// The credential of an authenticated call (the shared one when [`Auth`] did not name one, as in
/// tests that call the service directly).
fn credential<T>(req: &Request<T>) -> String {
    req.extensions()
        .get::<Credential>()
        .map_or_else(|| SHARED_CREDENTIAL.to_string(), |c| c.0.clone())
}

/// A registration's instance id: `None` when empty; 16 to 64 characters of `[0-9A-Za-z_-]`.
fn instance_id(s: &str) -> Result<Option<String>, ServiceError> {
    if s.is_empty() {
        return Ok(None);
    }
    let ok = (16..=64).contains(&s.len())
        && s.bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_');
    if ok {
        Ok(Some(s.to_string()))
    } else {
        Err(ServiceError::InvalidArgument(format!(
            "instance_id `{}`: expected 16 to 64 characters of 0-9, A-Z, a-z, `-` and `_`",
            s.chars().take(80).collect::<String>()
        )))
    }
}

/// Checks the bearer token of every call in constant time against the shared token and the named
/// credentials, and tells the handlers which one it was ([`Credential`]). Clones share the set, so
/// [`Auth::replace_named`] (SIGHUP) applies to the running server at once.
#[derive(Clone)]
pub struct Auth {
    expected: Arc<std::sync::RwLock<Vec<Expected>>>,
    /// Where a refused token is counted ([`Auth::counting`]).
    metrics: Option<Arc<Metrics>>,
}

/// A credential's name and the `authorization` value that presents it.
type Expected = (String, Vec<u8>);

fn bearer(token: &str) -> Vec<u8> {
    format!("{}{}", wvbi_proto::BEARER_PREFIX, token).into_bytes()
}

impl Auth {
    /// The shared token only (an empty one accepts no call).
    pub fn new(token: &str) -> Self {
        Self::with_named(token, &crate::credentials::Credentials::default())
    }

    /// The shared token (none when empty) and named credentials.
    pub fn with_named(token: &str, named: &crate::credentials::Credentials) -> Self {
        let auth = Auth {
            expected: Default::default(),
            metrics: None,
        };
        let mut v = Vec::new();
        if !token.is_empty() {
            v.push((SHARED_CREDENTIAL.to_string(), bearer(token)));
        }
        *auth.expected.write().unwrap_or_else(|e| e.into_inner()) = v;
        auth.replace_named(named);
        auth
    }

    /// Counts every refused token in `metrics` (reason `token`).
    pub fn counting(mut self, metrics: Arc<Metrics>) -> Self {
        self.metrics = Some(metrics);
        self
    }

    /// Replaces the named credentials (the shared token stays): a removed name is refused from the
    /// next call on.
    pub fn replace_named(&self, named: &crate::credentials::Credentials) {
        let mut v = self.expected.write().unwrap_or_else(|e| e.into_inner());
        v.retain(|(n, _)| n == SHARED_CREDENTIAL);
        v.extend(named.named.iter().map(|(n, t)| (n.clone(), bearer(t))));
    }

    /// The names of the credentials accepted now.
    pub fn names(&self) -> Vec<String> {
        let v = self.expected.read().unwrap_or_else(|e| e.into_inner());
        v.iter().map(|(n, _)| n.clone()).collect()
    }
}

impl tonic::service::Interceptor for Auth {
    fn call(&mut self, req: Request<()>) -> Result<Request<()>, Status> {
        let got = req
            .metadata()
            .get(wvbi_proto::AUTHORIZATION_METADATA_KEY)
            .map(|v| v.as_bytes())
            .unwrap_or(b"");
        // Length is not secret; the comparison of equal-length values is constant-time, and every
        // credential is compared.
        let matched = {
            let v = self.expected.read().unwrap_or_else(|e| e.into_inner());
            let mut matched = None;
            for (name, want) in v.iter() {
                if got.len() == want.len() && bool::from(got.ct_eq(want)) {
                    matched = Some(name.clone());
                }
            }
            matched
        };
        if let Some(name) = matched {
            let mut req = req;
            req.extensions_mut().insert(Credential(name));
            Ok(req)
        } else {
            if let Some(m) = &self.metrics {
                m.refused(reason::TOKEN);
            }
            Err(Status::unauthenticated("missing or wrong bearer token"))
        }
    }
}
