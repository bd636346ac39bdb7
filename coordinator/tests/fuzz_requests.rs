//! Property-based fuzzing of the coordinator's request validation (docs/testing.md, "Fuzzed inputs"):
//! the gRPC service object in-process (no network), over a memory store, on the own-bridge example
//! campaign, driven with sequences of register, lease, heartbeat, report, release and fetch requests
//! whose fields take arbitrary values: unknown, zero and huge ids, malformed and oversized instance
//! ids, names and solver versions, NaN, infinite, huge and negative numbers, empty and long vectors,
//! and valid results with one field broken.
//!
//! Properties: no handler panics; every refused call has a documented status code and a message that
//! names the field or the id at fault; a report accounts for every result and failure it carries,
//! each refusal naming its job; no result that breaks the campaign's result rules is stored; and the
//! service still serves an honest worker afterwards.
//!
//! Cases: a few hundred by default (CI); `PROPTEST_CASES=20000 cargo test --release -p
//! wvbi-coordinator --test fuzz_requests` for a long run.

// Test helpers: a failure here is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;
use std::sync::{Arc, Mutex};

use proptest::prelude::*;
use proptest::test_runner::Config;
use tokio::sync::watch;
use wvbi_coordinator::service::{self, Farm, Service, Shared};
use wvbi_coordinator::store::{CampaignStore, Filter, MemoryStore, WriteSet};
use wvbi_core::result_rules::{Reported, ResultRules};
use wvbi_core::solver::{AccidentMode, Maxima, Maximum};
use wvbi_core::CampaignSources;
use wvbi_proto::tonic::{Code, Request, Status};
use wvbi_proto::v1 as pb;
use wvbi_proto::Coordinator;

/// `default` cases, or `PROPTEST_CASES` when set. Failures are not persisted to files: each one found
/// is turned into a named unit test.
fn config(default: u32) -> Config {
    let mut c = Config::default();
    if std::env::var_os("PROPTEST_CASES").is_none() {
        c.cases = default;
    }
    c.failure_persistence = None;
    c
}

// ------------------------------------------------------------------------------------------------
// The service in-process

/// The own-bridge example: one scenario, 3 records, 4 speeds (12 jobs).
fn sources() -> CampaignSources {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/own-bridge/campaign.toml");
    CampaignSources::load(&p).expect("the own-bridge example loads")
}

/// What the service is built from, once per test binary.
struct Fixture {
    src: CampaignSources,
    campaign: wvbi_core::Campaign,
    rules: ResultRules,
}

fn fixture() -> &'static Fixture {
    static F: std::sync::OnceLock<Fixture> = std::sync::OnceLock::new();
    F.get_or_init(|| {
        let src = sources();
        let campaign = service::validate(&src).expect("valid campaign");
        let rules = service::result_rules(&campaign).expect("rules");
        Fixture {
            src,
            campaign,
            rules,
        }
    })
}

/// A fresh service over a fresh memory store, as `CoordinatorBuilder::start` builds it (without the
/// router: the handlers are called directly).
async fn fresh_service() -> (Service, Arc<MemoryStore>) {
    let f = fixture();
    let store = Arc::new(MemoryStore::new());
    let loaded = service::prepare(&*store, &f.src, &f.campaign, false)
        .await
        .expect("prepare")
        .loaded;
    let (hash, bundle) = (loaded.hash.clone(), loaded.sources.to_bundle());
    let plan = service::adaptive_plan(&f.campaign, &loaded);
    let mut farm = Farm::with_adaptive(
        loaded,
        service::policy_of(&f.campaign),
        f.campaign.spec.solver.assess,
        plan,
    );
    farm.rules = Some(f.rules.clone());
    let mut w = WriteSet::default();
    farm.drain(&mut w);
    let finished = farm.sched.finished();
    store.commit(w).await.expect("commit");
    let shared = Arc::new(Shared {
        farm: Mutex::new(farm),
        store: store.clone(),
        hash,
        bundle,
        campaign_name: f.campaign.spec.name.clone(),
        solver_version: wvbi_core::SOLVER_VERSION.to_string(),
        finished: watch::channel(finished).0,
        broken: watch::channel(None).0,
        metrics: Default::default(),
    });
    (Service { shared }, store)
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime")
}

fn honest_register() -> pb::RegisterRequest {
    pb::RegisterRequest {
        worker_name: "honest".into(),
        hostname: "localhost".into(),
        threads: 2,
        cache_mb: 64,
        solver_version: wvbi_core::SOLVER_VERSION.into(),
        cpu_features: vec!["avx2".into()],
        instance_id: "0123456789abcdef0123456789abcdef".into(),
    }
}

/// A result that passes the rules for a leased job, with these η's (crossing and deck).
fn honest_result(job: &pb::Job, crossing: [f64; 3], deck: [f64; 3]) -> pb::JobResult {
    let lane = job.scenario.as_ref().map_or(0, |s| s.lane);
    let r = fixture()
        .rules
        .answer(lane, job.speed_m_s, crossing, deck)
        .expect("a lane of the bridge");
    to_message(job.job_id, job.attempt, &r)
}

fn mode(m: Option<AccidentMode>) -> u32 {
    match m {
        Some(AccidentMode::Overturning) | None => 0,
        Some(AccidentMode::SideSlip) => 1,
        Some(AccidentMode::Yawing) => 2,
    }
}

fn to_message(job_id: u64, attempt: u32, r: &Reported) -> pb::JobResult {
    let m = |x: Option<Maximum>| {
        x.map(|x| pb::Maximum {
            value: x.value,
            time_s: x.time_s,
            x_m: x.x_m,
        })
    };
    pb::JobResult {
        job_id,
        attempt,
        eta_o: m(r.crossing.eta_o),
        eta_s: m(r.crossing.eta_s),
        eta_y: m(r.crossing.eta_y),
        eta_g: m(r.crossing.eta_g),
        governing_mode: mode(r.crossing.governing),
        wall_time_ms: 5,
        solver_version: wvbi_core::SOLVER_VERSION.into(),
        steps: r.steps,
        deck_eta_o: m(r.deck.eta_o),
        deck_eta_s: m(r.deck.eta_s),
        deck_eta_y: m(r.deck.eta_y),
        deck_eta_g: m(r.deck.eta_g),
        deck_governing_mode: mode(r.deck.governing),
    }
}

/// A reported result in the rules' terms, as the service reads it.
fn reported(x: &pb::JobResult) -> Reported {
    let m = |v: &Option<pb::Maximum>| {
        v.map(|v| Maximum {
            value: v.value,
            time_s: v.time_s,
            x_m: v.x_m,
        })
    };
    let reading = |o, s, y, g: &Option<pb::Maximum>, mode: u32| Maxima {
        eta_o: m(o),
        eta_s: m(s),
        eta_y: m(y),
        eta_g: m(g),
        governing: g.map(|_| match mode {
            0 => AccidentMode::Overturning,
            1 => AccidentMode::SideSlip,
            _ => AccidentMode::Yawing,
        }),
    };
    Reported {
        crossing: reading(&x.eta_o, &x.eta_s, &x.eta_y, &x.eta_g, x.governing_mode),
        deck: reading(
            &x.deck_eta_o,
            &x.deck_eta_s,
            &x.deck_eta_y,
            &x.deck_eta_g,
            x.deck_governing_mode,
        ),
        steps: x.steps,
    }
}

// ------------------------------------------------------------------------------------------------
// Arbitrary requests

/// Numbers that break results: not finite, huge, negative, tiny, at and past the bound.
fn float() -> impl Strategy<Value = f64> {
    prop_oneof![
        3 => prop::sample::select(vec![
            f64::NAN,
            -f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            0.0,
            -0.0,
            1e308,
            -1e308,
            f64::MAX,
            f64::MIN,
            f64::MIN_POSITIVE,
            5e-324,
            -5e-324,
            1e3,
            1_000.000_000_1,
            -1e3,
            -1.0,
            0.5,
            1.0,
            2.0,
            40.0,
            1e9,
        ]),
        1 => any::<f64>(),
        1 => -10.0..50.0f64,
    ]
}

/// Strings: empty, short, unicode, control characters, long and oversized.
fn string() -> impl Strategy<Value = String> {
    prop_oneof![
        2 => Just(String::new()),
        3 => "[ -~]{1,24}",
        2 => any::<String>().prop_map(|s| s.chars().take(64).collect()),
        1 => "[\0-\x1f\u{7f}\u{202e}\u{feff}]{1,8}",
        1 => (1..70_000usize, any::<char>()).prop_map(|(n, c)| std::iter::repeat_n(c, n).collect()),
        1 => (1usize..(1 << 20)).prop_map(|n| "x".repeat(n)),
    ]
}

/// Instance ids: valid ones, and ones just outside the rule (length, characters).
fn instance_id() -> impl Strategy<Value = String> {
    prop_oneof![
        2 => Just(String::new()),
        3 => "[0-9A-Za-z_-]{16,64}",
        2 => "[0-9A-Za-z_-]{1,15}",
        2 => "[0-9A-Za-z_-]{65,200}",
        2 => "[0-9a-f]{8}[ .:/é\0]{1,4}[0-9a-f]{8}",
        1 => string(),
    ]
}

fn solver_version() -> impl Strategy<Value = String> {
    prop_oneof![
        6 => Just(wvbi_core::SOLVER_VERSION.to_string()),
        1 => Just(format!("{}+bench-noop", wvbi_core::SOLVER_VERSION)),
        1 => Just(format!(" {}", wvbi_core::SOLVER_VERSION)),
        2 => string(),
    ]
}

/// An id: one the service knows (the `k`-th known, taken modulo their number at run time) or any.
#[derive(Debug, Clone, Copy)]
enum Id {
    Known(usize),
    Raw(u64),
}

fn id() -> impl Strategy<Value = Id> {
    prop_oneof![
        4 => (0..64usize).prop_map(Id::Known),
        1 => prop::sample::select(vec![0, 1, 2, 12, 13, u32::MAX as u64, u64::MAX - 1, u64::MAX])
            .prop_map(Id::Raw),
        1 => any::<u64>().prop_map(Id::Raw),
    ]
}

fn ids(max: usize) -> impl Strategy<Value = Vec<Id>> {
    prop_oneof![
        4 => prop::collection::vec(id(), 0..max),
        1 => (0..5000usize).prop_map(|n| (0..n).map(|i| Id::Known(i % 64)).collect()),
    ]
}

fn maximum() -> impl Strategy<Value = Option<pb::Maximum>> {
    prop_oneof![
        1 => Just(None),
        4 => (float(), float(), float()).prop_map(|(value, time_s, x_m)| Some(pb::Maximum { value, time_s, x_m })),
    ]
}

fn governing_mode() -> impl Strategy<Value = u32> {
    prop_oneof![4 => 0..3u32, 1 => Just(3u32), 1 => any::<u32>()]
}

/// A result whose every field is arbitrary (the job id resolved later).
#[derive(Debug, Clone)]
struct AnyResult {
    job: Id,
    result: pb::JobResult,
}

fn any_result() -> impl Strategy<Value = AnyResult> {
    (
        id(),
        any::<u32>(),
        [maximum(), maximum(), maximum(), maximum()],
        [maximum(), maximum(), maximum(), maximum()],
        (governing_mode(), governing_mode()),
        (any::<u64>(), prop_oneof![Just(0u64), any::<u64>()]),
        solver_version(),
    )
        .prop_map(
            |(job, attempt, c, d, (gm, dgm), (wall, steps), sv)| AnyResult {
                job,
                result: pb::JobResult {
                    job_id: 0,
                    attempt,
                    eta_o: c[0],
                    eta_s: c[1],
                    eta_y: c[2],
                    eta_g: c[3],
                    governing_mode: gm,
                    wall_time_ms: wall,
                    solver_version: sv,
                    steps,
                    deck_eta_o: d[0],
                    deck_eta_s: d[1],
                    deck_eta_y: d[2],
                    deck_eta_g: d[3],
                    deck_governing_mode: dgm,
                },
            },
        )
}

/// One field of an honest result broken.
#[derive(Debug, Clone)]
enum Break {
    JobId(Id),
    Attempt(u32),
    /// Maximum `which` (0–7: η_o, η_s, η_y, η_G over the crossing, then over the deck), part 0–2
    /// (value, time, position), set to the number.
    Number(usize, usize, f64),
    Missing(usize),
    Governing(u32),
    DeckGoverning(u32),
    Steps(u64),
    StepsOffBy(i8),
    SolverVersion(String),
    Nothing,
}

fn breaks() -> impl Strategy<Value = Break> {
    prop_oneof![
        1 => id().prop_map(Break::JobId),
        1 => any::<u32>().prop_map(Break::Attempt),
        6 => (0..8usize, 0..3usize, float()).prop_map(|(w, p, v)| Break::Number(w, p, v)),
        1 => (0..8usize).prop_map(Break::Missing),
        1 => governing_mode().prop_map(Break::Governing),
        1 => governing_mode().prop_map(Break::DeckGoverning),
        1 => any::<u64>().prop_map(Break::Steps),
        1 => any::<i8>().prop_map(Break::StepsOffBy),
        1 => solver_version().prop_map(Break::SolverVersion),
        6 => Just(Break::Nothing),
    ]
}

/// η_o, η_s, η_y over the crossing and over the deck, the deck's not above the crossing's (as the
/// solver gives them).
fn eta() -> impl Strategy<Value = ([f64; 3], [f64; 3])> {
    (
        [-2.0..2.0f64, 0.0..3.0f64, 0.0..3.0f64],
        [0.0..1.0f64, 0.0..1.0f64, 0.0..1.0f64],
    )
        .prop_map(|(c, d)| (c, [c[0] - d[0], c[1] * d[1], c[2] * d[2]]))
}

/// One request.
#[derive(Debug, Clone)]
enum Op {
    Register(pb::RegisterRequest),
    Lease {
        worker: Id,
        max_jobs: u32,
        held: Vec<(i64, i64, u64)>,
    },
    Heartbeat {
        worker: Id,
        jobs: Vec<Id>,
    },
    Report {
        worker: Id,
        results: Vec<AnyResult>,
        failures: Vec<(Id, u32, String, bool)>,
    },
    /// An honest result of the `job`-th leased job, with one field broken.
    ReportBroken {
        worker: Id,
        job: usize,
        crossing: [f64; 3],
        deck: [f64; 3],
        broken: Break,
    },
    Release {
        worker: Id,
        jobs: Vec<Id>,
    },
    Fetch(String),
}

fn register_request() -> impl Strategy<Value = pb::RegisterRequest> {
    (
        string(),
        string(),
        any::<u32>(),
        any::<u64>(),
        solver_version(),
        prop_oneof![
            3 => prop::collection::vec(string(), 0..4),
            1 => (0..20_000usize).prop_map(|n| vec!["avx2".to_string(); n]),
        ],
        instance_id(),
    )
        .prop_map(
            |(
                worker_name,
                hostname,
                threads,
                cache_mb,
                solver_version,
                cpu_features,
                instance_id,
            )| {
                pb::RegisterRequest {
                    worker_name,
                    hostname,
                    threads,
                    cache_mb,
                    solver_version,
                    cpu_features,
                    instance_id,
                }
            },
        )
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        2 => register_request().prop_map(Op::Register),
        2 => (
            id(),
            prop_oneof![Just(0u32), 1..20u32, any::<u32>()],
            prop::collection::vec((any::<i64>(), any::<i64>(), any::<u64>()), 0..8)
        )
            .prop_map(|(worker, max_jobs, held)| Op::Lease { worker, max_jobs, held }),
        1 => (id(), ids(20)).prop_map(|(worker, jobs)| Op::Heartbeat { worker, jobs }),
        2 => (
            id(),
            prop::collection::vec(any_result(), 0..6),
            prop::collection::vec((id(), any::<u32>(), string(), any::<bool>()), 0..3),
        )
            .prop_map(|(worker, results, failures)| Op::Report { worker, results, failures }),
        5 => (id(), 0..64usize, eta(), breaks()).prop_map(|(worker, job, (crossing, deck), broken)| {
            Op::ReportBroken { worker, job, crossing, deck, broken }
        }),
        1 => (id(), ids(20)).prop_map(|(worker, jobs)| Op::Release { worker, jobs }),
        1 => prop_oneof![
            "[0-9a-f]{64}",
            "[0-9A-F]{64}",
            "[0-9a-f]{0,63}",
            "[0-9a-f]{65,100}",
            string(),
        ]
        .prop_map(Op::Fetch),
    ]
}

// ------------------------------------------------------------------------------------------------
// Running a sequence

/// Counts of what the requests met, printed with `WVBI_FUZZ_STATS=1` (to see that the sequences
/// reach acceptance as well as refusal).
static STATS: [std::sync::atomic::AtomicU64; 4] =
    [const { std::sync::atomic::AtomicU64::new(0) }; 4];
const CALLS_OK: usize = 0;
const CALLS_REFUSED: usize = 1;
const RESULTS_ACCEPTED: usize = 2;
const RESULTS_REFUSED: usize = 3;

fn count(what: usize, n: u64) {
    STATS[what].fetch_add(n, std::sync::atomic::Ordering::Relaxed);
}

/// What the run knows: worker ids the service gave out, jobs it leased (with the leasing worker).
struct State {
    workers: Vec<u64>,
    jobs: Vec<(u64, pb::Job)>,
    job_ids: Vec<u64>,
}

impl State {
    fn worker(&self, i: Id) -> u64 {
        match i {
            Id::Known(k) => self.workers[k % self.workers.len()],
            Id::Raw(v) => v,
        }
    }

    fn job(&self, i: Id) -> u64 {
        match i {
            Id::Known(k) => self.job_ids[k % self.job_ids.len()],
            Id::Raw(v) => v,
        }
    }
}

/// A refused call: a documented code, and a message that names what is at fault, without echoing an
/// oversized field.
fn refused(what: &str, s: &Status, names: &[&str]) -> Result<(), TestCaseError> {
    count(CALLS_REFUSED, 1);
    let documented = [
        Code::InvalidArgument,
        Code::NotFound,
        Code::FailedPrecondition,
        Code::PermissionDenied,
    ];
    prop_assert!(
        documented.contains(&s.code()),
        "{what}: undocumented status {s:?}"
    );
    prop_assert!(!s.message().trim().is_empty(), "{what}: no message: {s:?}");
    prop_assert!(
        s.message().len() <= 2000,
        "{what}: a {}-byte message: {}…",
        s.message().len(),
        s.message().chars().take(200).collect::<String>()
    );
    prop_assert!(
        names.iter().any(|n| s.message().contains(n)),
        "{what}: the message names none of {names:?}: {}",
        s.message()
    );
    Ok(())
}

/// The message of an unknown worker names it; of a foreign credential, the worker.
fn worker_refused(what: &str, s: &Status, worker: u64) -> Result<(), TestCaseError> {
    refused(what, s, &[&format!("worker {worker}")])?;
    prop_assert!(
        matches!(s.code(), Code::NotFound | Code::PermissionDenied),
        "{what}: {s:?}"
    );
    Ok(())
}

async fn run(ops: Vec<Op>) -> Result<(), TestCaseError> {
    let (svc, store) = fresh_service().await;
    let rules = &fixture().rules;
    let all_jobs: Vec<u64> = (1..=12).collect();
    let mut st = State {
        workers: Vec::new(),
        jobs: Vec::new(),
        job_ids: all_jobs,
    };
    // An honest worker with the first rungs leased.
    let honest = svc
        .register(Request::new(honest_register()))
        .await
        .expect("honest register")
        .into_inner();
    st.workers.push(honest.worker_id);
    let leased = svc
        .lease_jobs(Request::new(pb::LeaseRequest {
            worker_id: honest.worker_id,
            max_jobs: 16,
            held_wind_records: vec![],
        }))
        .await
        .expect("honest lease")
        .into_inner();
    prop_assert!(!leased.jobs.is_empty());
    st.jobs
        .extend(leased.jobs.into_iter().map(|j| (honest.worker_id, j)));

    for op in ops {
        match op {
            Op::Register(r) => {
                let sent = r.clone();
                match svc.register(Request::new(r)).await {
                    Ok(resp) => {
                        let resp = resp.into_inner();
                        prop_assert!(resp.worker_id != 0);
                        prop_assert_eq!(&sent.solver_version, wvbi_core::SOLVER_VERSION);
                        prop_assert!(
                            sent.instance_id.is_empty()
                                || ((16..=64).contains(&sent.instance_id.len())
                                    && sent.instance_id.bytes().all(|b| b.is_ascii_alphanumeric()
                                        || b == b'-'
                                        || b == b'_')),
                            "instance id {:?} accepted",
                            sent.instance_id
                        );
                        prop_assert!(
                            resp.heartbeat_seconds >= 1
                                && resp.heartbeat_seconds <= resp.lease_seconds
                        );
                        st.workers.push(resp.worker_id);
                    }
                    Err(s) => refused("register", &s, &["instance_id", "solver version"])?,
                }
            }
            Op::Lease {
                worker,
                max_jobs,
                held,
            } => {
                let w = st.worker(worker);
                let req = pb::LeaseRequest {
                    worker_id: w,
                    max_jobs,
                    held_wind_records: held
                        .into_iter()
                        .map(|(a, u, r)| pb::WindRecordKey {
                            group_angle_mdeg: a,
                            u3s_mm_s: u,
                            record: r,
                        })
                        .collect(),
                };
                match svc.lease_jobs(Request::new(req)).await {
                    Ok(resp) => {
                        let resp = resp.into_inner();
                        let cap = if max_jobs == 0 { 16 } else { max_jobs as usize };
                        prop_assert!(resp.jobs.len() <= cap);
                        for j in resp.jobs {
                            prop_assert!((1..=12).contains(&j.job_id) && j.attempt >= 1);
                            st.jobs.push((w, j));
                        }
                    }
                    Err(s) => worker_refused("lease", &s, w)?,
                }
            }
            Op::Heartbeat { worker, jobs } => {
                let w = st.worker(worker);
                let job_ids: Vec<u64> = jobs.iter().map(|j| st.job(*j)).collect();
                match svc
                    .heartbeat(Request::new(pb::HeartbeatRequest {
                        worker_id: w,
                        job_ids: job_ids.clone(),
                    }))
                    .await
                {
                    Ok(resp) => {
                        let resp = resp.into_inner();
                        prop_assert!(resp.cancelled_job_ids.iter().all(|c| job_ids.contains(c)));
                    }
                    Err(s) => worker_refused("heartbeat", &s, w)?,
                }
            }
            Op::Report {
                worker,
                results,
                failures,
            } => {
                let w = st.worker(worker);
                let results: Vec<pb::JobResult> = results
                    .into_iter()
                    .map(|r| pb::JobResult {
                        job_id: st.job(r.job),
                        ..r.result
                    })
                    .collect();
                let failures: Vec<pb::JobFailure> = failures
                    .into_iter()
                    .map(|(j, attempt, error, retryable)| pb::JobFailure {
                        job_id: st.job(j),
                        attempt,
                        error,
                        retryable,
                    })
                    .collect();
                report(&svc, rules, &st, w, results, failures).await?;
            }
            Op::ReportBroken {
                worker,
                job,
                crossing,
                deck,
                broken,
            } => {
                let (holder, j) = st.jobs[job % st.jobs.len()].clone();
                let w = match worker {
                    Id::Known(k) if k % 2 == 0 => holder,
                    other => st.worker(other),
                };
                let mut r = honest_result(&j, crossing, deck);
                apply_break(&mut r, &broken, &st);
                report(&svc, rules, &st, w, vec![r], vec![]).await?;
            }
            Op::Release { worker, jobs } => {
                let w = st.worker(worker);
                let job_ids: Vec<u64> = jobs.iter().map(|j| st.job(*j)).collect();
                match svc
                    .release_jobs(Request::new(pb::ReleaseRequest {
                        worker_id: w,
                        job_ids: job_ids.clone(),
                    }))
                    .await
                {
                    Ok(resp) => prop_assert!(resp.into_inner().released as usize <= job_ids.len()),
                    Err(s) => worker_refused("release", &s, w)?,
                }
            }
            Op::Fetch(h) => {
                let hash = fixture().src.content_hash();
                match svc
                    .fetch_asset(Request::new(pb::FetchAssetRequest {
                        content_hash: h.clone(),
                    }))
                    .await
                {
                    Ok(resp) => prop_assert_eq!(resp.into_inner().content_hash, hash),
                    Err(s) => {
                        prop_assert!(h != hash);
                        refused("fetch", &s, &["content_hash", "no asset with hash"])?;
                    }
                }
            }
        }
    }

    // Nothing the store holds breaks the result rules.
    for r in store.results(&Filter::default()).await.expect("results") {
        let j = &r.result;
        let eta = |m: Option<wvbi_coordinator::store::StoredMax>| {
            m.map(|m| Maximum {
                value: m.value,
                time_s: m.t_s,
                x_m: m.x_m,
            })
        };
        let mode = |g: Option<wvbi_coordinator::store::Governing>| {
            g.map(|g| match g {
                wvbi_coordinator::store::Governing::Overturning => AccidentMode::Overturning,
                wvbi_coordinator::store::Governing::SideSlip => AccidentMode::SideSlip,
                wvbi_coordinator::store::Governing::Yawing => AccidentMode::Yawing,
            })
        };
        let reading = |e: [Option<wvbi_coordinator::store::StoredMax>; 4], g| Maxima {
            eta_o: eta(e[0]),
            eta_s: eta(e[1]),
            eta_y: eta(e[2]),
            eta_g: eta(e[3]),
            governing: mode(g),
        };
        let rep = Reported {
            crossing: reading(j.eta, j.governing),
            deck: reading(j.deck_eta, j.deck_governing),
            steps: j.steps,
        };
        let speed = r.speed_kmh / 3.6;
        let lane = r.scenario.lane;
        // The stored speed in km/h is rounded; the steps rule is checked at the job's own speed.
        let at = st
            .jobs
            .iter()
            .find(|(_, x)| x.job_id == r.job_id)
            .map_or(speed, |(_, x)| x.speed_m_s);
        prop_assert!(
            rules.check(lane, at, &rep).is_ok(),
            "stored result of job {} breaks the rules: {:?}",
            r.job_id,
            rules.check(lane, at, &rep)
        );
        prop_assert_eq!(&j.solver_version, wvbi_core::SOLVER_VERSION);
    }
    // The service still serves: not broken, and an honest worker is heard.
    prop_assert!(svc.shared.broken.borrow().is_none());
    let again = svc
        .register(Request::new(honest_register()))
        .await
        .map_err(|s| TestCaseError::fail(format!("honest register refused: {s:?}")))?
        .into_inner();
    svc.lease_jobs(Request::new(pb::LeaseRequest {
        worker_id: again.worker_id,
        max_jobs: 4,
        held_wind_records: vec![],
    }))
    .await
    .map_err(|s| TestCaseError::fail(format!("honest lease refused: {s:?}")))?;
    Ok(())
}

/// Maximum `w` of a result (0–7: η_o, η_s, η_y, η_G over the crossing, then over the deck).
fn max(r: &mut pb::JobResult, w: usize) -> &mut Option<pb::Maximum> {
    match w {
        0 => &mut r.eta_o,
        1 => &mut r.eta_s,
        2 => &mut r.eta_y,
        3 => &mut r.eta_g,
        4 => &mut r.deck_eta_o,
        5 => &mut r.deck_eta_s,
        6 => &mut r.deck_eta_y,
        _ => &mut r.deck_eta_g,
    }
}

fn apply_break(r: &mut pb::JobResult, b: &Break, st: &State) {
    match b {
        Break::JobId(i) => r.job_id = st.job(*i),
        Break::Attempt(a) => r.attempt = *a,
        Break::Number(w, p, v) => {
            if let Some(m) = max(r, *w) {
                match p {
                    0 => m.value = *v,
                    1 => m.time_s = *v,
                    _ => m.x_m = *v,
                }
            }
        }
        Break::Missing(w) => *max(r, *w) = None,
        Break::Governing(g) => r.governing_mode = *g,
        Break::DeckGoverning(g) => r.deck_governing_mode = *g,
        Break::Steps(s) => r.steps = *s,
        Break::StepsOffBy(d) => r.steps = r.steps.wrapping_add_signed(i64::from(*d)),
        Break::SolverVersion(v) => r.solver_version = v.clone(),
        Break::Nothing => {}
    }
}

/// Sends a report and checks its accounting: every result and failure is accepted, a duplicate or
/// refused with a reason that names its job; a result that breaks the rules is refused.
async fn report(
    svc: &Service,
    rules: &ResultRules,
    st: &State,
    worker: u64,
    results: Vec<pb::JobResult>,
    failures: Vec<pb::JobFailure>,
) -> Result<(), TestCaseError> {
    let sent = (results.clone(), failures.len());
    let resp = svc
        .report_results(Request::new(pb::ReportRequest {
            worker_id: worker,
            results,
            failures,
        }))
        .await;
    let resp = match resp {
        Ok(r) => r.into_inner(),
        Err(s) => return worker_refused("report", &s, worker),
    };
    count(CALLS_OK, 1);
    count(RESULTS_ACCEPTED, u64::from(resp.accepted));
    count(RESULTS_REFUSED, resp.rejected_job_ids.len() as u64);
    let total = sent.0.len() + sent.1;
    prop_assert_eq!(
        resp.accepted as usize + resp.duplicates as usize + resp.rejected_job_ids.len(),
        total,
        "{:?}",
        resp
    );
    prop_assert_eq!(resp.refusals.len(), resp.rejected_job_ids.len());
    for (id, r) in resp.rejected_job_ids.iter().zip(&resp.refusals) {
        prop_assert_eq!(*id, r.job_id);
        prop_assert!(
            r.code == Code::InvalidArgument as u32 || r.code == Code::FailedPrecondition as u32,
            "{r:?}"
        );
        prop_assert!(
            r.reason.contains(&format!("job {id}")),
            "the refusal does not name job {id}: {}",
            r.reason
        );
        prop_assert!(
            r.reason.len() <= 2000,
            "a {}-byte refusal: {}…",
            r.reason.len(),
            r.reason.chars().take(200).collect::<String>()
        );
    }
    // A result that breaks the rules is never counted as accepted: its job is refused (as often as
    // such results of it were sent).
    for x in &sent.0 {
        let Some((_, j)) = st.jobs.iter().find(|(_, j)| j.job_id == x.job_id) else {
            continue;
        };
        let lane = j.scenario.as_ref().map_or(0, |s| s.lane);
        let bad = rules.check(lane, j.speed_m_s, &reported(x)).is_err()
            || x.governing_mode > 2
            || x.deck_governing_mode > 2
            || x.solver_version != wvbi_core::SOLVER_VERSION;
        if bad {
            let sent_bad = sent.0.iter().filter(|y| y.job_id == x.job_id).count();
            let n_refused = resp
                .rejected_job_ids
                .iter()
                .filter(|r| **r == x.job_id)
                .count();
            prop_assert!(
                n_refused >= 1 && n_refused <= sent_bad + sent.1,
                "a result of job {} that breaks the rules was not refused: {:?}",
                x.job_id,
                resp
            );
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(config(1000))]

    /// Sequences of arbitrary requests against one service.
    #[test]
    fn arbitrary_request_sequences(ops in prop::collection::vec(op(), 1..12)) {
        runtime().block_on(run(ops))?;
    }
}

/// Prints the counts after the sequences (run alone, after them: `--test-threads 1`).
#[test]
fn zz_print_stats() {
    if std::env::var_os("WVBI_FUZZ_STATS").is_some() {
        let v: Vec<u64> = STATS
            .iter()
            .map(|a| a.load(std::sync::atomic::Ordering::Relaxed))
            .collect();
        eprintln!(
            "calls answered {} (reports), refused {}; results and failures accepted {}, refused {}",
            v[CALLS_OK], v[CALLS_REFUSED], v[RESULTS_ACCEPTED], v[RESULTS_REFUSED]
        );
    }
}

// ------------------------------------------------------------------------------------------------
// Cases the fuzzing found, kept as plain tests (each failed before its fix)

/// An oversized solver version or content hash was echoed whole into the refusal: a 1 MiB field made
/// a 1 MiB status message (which travels in an HTTP/2 header).
#[test]
fn found_oversized_fields_echoed_in_refusals() {
    runtime().block_on(async {
        let (svc, _) = fresh_service().await;
        let e = svc
            .register(Request::new(pb::RegisterRequest {
                solver_version: "\u{80}".repeat(1 << 19),
                ..honest_register()
            }))
            .await
            .expect_err("another solver version");
        assert_eq!(e.code(), Code::FailedPrecondition);
        assert!(
            e.message().starts_with("worker solver version \\u{80}"),
            "{}",
            e.message()
        );
        assert!(e.message().len() < 1000, "{} bytes", e.message().len());
        let e = svc
            .fetch_asset(Request::new(pb::FetchAssetRequest {
                content_hash: " ".repeat(1 << 20),
            }))
            .await
            .expect_err("not a hash");
        assert_eq!(e.code(), Code::InvalidArgument);
        assert!(e.message().starts_with("content_hash `"), "{}", e.message());
        assert!(e.message().len() < 200, "{} bytes", e.message().len());
        // A result's version, in a refusal.
        let w = svc
            .register(Request::new(honest_register()))
            .await
            .unwrap()
            .into_inner()
            .worker_id;
        let jobs = svc
            .lease_jobs(Request::new(pb::LeaseRequest {
                worker_id: w,
                max_jobs: 1,
                held_wind_records: vec![],
            }))
            .await
            .unwrap()
            .into_inner()
            .jobs;
        let mut r = honest_result(&jobs[0], [0.1, 0.2, 0.3], [0.1, 0.2, 0.3]);
        r.solver_version = "7".repeat(1 << 20);
        let resp = svc
            .report_results(Request::new(pb::ReportRequest {
                worker_id: w,
                results: vec![r],
                failures: vec![],
            }))
            .await
            .unwrap()
            .into_inner();
        assert_eq!(resp.rejected_job_ids, vec![jobs[0].job_id]);
        let reason = &resp.refusals[0].reason;
        assert!(reason.len() < 400, "{} bytes", reason.len());
        assert!(
            reason.contains(&format!("job {}", jobs[0].job_id)),
            "{reason}"
        );
    });
}
