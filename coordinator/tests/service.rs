//! The coordinator's gRPC service on loopback, driven by a hand-written client: authentication, the
//! lease, report, heartbeat and release rules, parked failures with `wvbi failed` / `wvbi retry
//! --failed`, health, assets, and what survives a restart.

// Test helpers: a failure here is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::time::Duration;

use sqlx::Row;
use std::sync::Arc;

use wvbi_coordinator::service::{self, CoordinatorBuilder};
use wvbi_coordinator::store::{CampaignStore, Filter, MemoryStore, SqliteStore};
use wvbi_core::CampaignSources;
use wvbi_proto::tonic::transport::Channel;
use wvbi_proto::tonic::{Code, Request};
use wvbi_proto::v1 as pb;
use wvbi_proto::CoordinatorClient;

const TOKEN: &str = "test-token";

/// The paper campaign with a small matrix: Lane 4 at 110°, one gust, vehicle 1, three speeds, two
/// records; one-second leases, three attempts.
fn sources() -> CampaignSources {
    let mut src = CampaignSources::embedded_paper();
    let head = src
        .campaign_text
        .split("[matrix]")
        .next()
        .unwrap()
        .to_string();
    src.campaign_text = format!(
        "{head}[matrix]\ncases = [{{ lane = 4, beta_deg = [110] }}]\ngusts_m_s = [28.16]\n\
         vehicles = [\"vehicle1\"]\nspeeds = {{ from = 20, to = 40, step = 10, unit = \"mph\" }}\n\
         records = 2\n\n[policy]\nstop_at_first_accident = true\nlease_s = 1\nmax_attempts = 3\n"
    );
    src
}

fn req<T>(msg: T, token: &str) -> Request<T> {
    let mut r = Request::new(msg);
    r.metadata_mut()
        .insert("authorization", format!("Bearer {token}").parse().unwrap());
    r
}

/// The test campaign's result rules.
fn rules() -> &'static wvbi_core::result_rules::ResultRules {
    static RULES: std::sync::OnceLock<wvbi_core::result_rules::ResultRules> =
        std::sync::OnceLock::new();
    RULES.get_or_init(|| service::result_rules(&service::validate(&sources()).unwrap()).unwrap())
}

/// A result that passes the result rules, whose deck reading (the one the test campaign assesses)
/// is η_G = `eta_g`, governed by side-slip; over the whole crossing it is 1 higher and governed by
/// yawing, as if a gust hit the vehicle in the run-out.
fn result(job: &pb::Job, eta_g: f64) -> pb::JobResult {
    let m = |value: f64, x_m: f64| {
        Some(pb::Maximum {
            value,
            time_s: 1.5,
            x_m,
        })
    };
    let (d, c) = (eta_g, eta_g + 1.0);
    let steps = rules().plausible(4, job.speed_m_s).map_or(0, |p| p.steps);
    pb::JobResult {
        job_id: job.job_id,
        attempt: job.attempt,
        eta_o: m(c - 0.2, 1300.0),
        eta_s: m(c - 0.1, 1300.0),
        eta_y: m(c, 1300.0),
        eta_g: m(c, 1300.0),
        governing_mode: 2,
        wall_time_ms: 5,
        solver_version: wvbi_core::SOLVER_VERSION.into(),
        steps,
        deck_eta_o: m(d - 0.2, 100.0),
        deck_eta_s: m(d, 100.0),
        deck_eta_y: m(d - 0.1, 100.0),
        deck_eta_g: m(d, 100.0),
        deck_governing_mode: 1,
    }
}

async fn register(c: &mut CoordinatorClient<Channel>) -> u64 {
    register_with(c, TOKEN).await
}

async fn register_with(c: &mut CoordinatorClient<Channel>, token: &str) -> u64 {
    c.register(req(
        pb::RegisterRequest {
            worker_name: "t".into(),
            threads: 1,
            solver_version: wvbi_core::SOLVER_VERSION.into(),
            ..Default::default()
        },
        token,
    ))
    .await
    .unwrap()
    .into_inner()
    .worker_id
}

async fn lease(c: &mut CoordinatorClient<Channel>, worker: u64, n: u32) -> Vec<pb::Job> {
    lease_with(c, TOKEN, worker, n).await
}

async fn lease_with(
    c: &mut CoordinatorClient<Channel>,
    token: &str,
    worker: u64,
    n: u32,
) -> Vec<pb::Job> {
    c.lease_jobs(req(
        pb::LeaseRequest {
            worker_id: worker,
            max_jobs: n,
            held_wind_records: vec![],
        },
        token,
    ))
    .await
    .unwrap()
    .into_inner()
    .jobs
}

async fn report(
    c: &mut CoordinatorClient<Channel>,
    worker: u64,
    results: Vec<pb::JobResult>,
    failures: Vec<pb::JobFailure>,
) -> pb::ReportResponse {
    c.report_results(req(
        pb::ReportRequest {
            worker_id: worker,
            results,
            failures,
        },
        TOKEN,
    ))
    .await
    .unwrap()
    .into_inner()
}

/// A coordinator on `db` with the test campaign, serving workers of `solver_version`, and its store.
async fn start_with(
    db: &std::path::Path,
    tls: Option<service::Tls>,
    solver_version: &str,
) -> (service::Running, Arc<SqliteStore>) {
    let src = sources();
    let campaign = service::validate(&src).unwrap();
    let store = Arc::new(SqliteStore::open_coordinator(db).await.unwrap());
    let loaded = service::prepare(&*store, &src, &campaign, false)
        .await
        .unwrap()
        .loaded;
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let running = CoordinatorBuilder::new(store.clone(), loaded, service::policy_of(&campaign))
        .token(TOKEN)
        .tls(tls)
        .solver_version(solver_version)
        .start(listener)
        .await
        .unwrap();
    (running, store)
}

async fn start(db: &std::path::Path) -> (service::Running, Arc<SqliteStore>) {
    start_with(db, None, wvbi_core::SOLVER_VERSION).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn protocol_rules_failures_and_restart() {
    let tmp = tempfile::tempdir().unwrap();
    let db = tmp.path().join("s.sqlite");
    let (running, store) = start(&db).await;
    let url = format!("http://{}", running.addr);
    let mut c = CoordinatorClient::connect(url.clone()).await.unwrap();

    // No token, or a wrong one: refused before anything happens.
    let e = c
        .register(Request::new(pb::RegisterRequest::default()))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::Unauthenticated);
    let e = c
        .register(req(pb::RegisterRequest::default(), "nope"))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::Unauthenticated);
    // An unknown worker must register.
    let e = c
        .lease_jobs(req(
            pb::LeaseRequest {
                worker_id: 99,
                ..Default::default()
            },
            TOKEN,
        ))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::NotFound);

    let w1 = register(&mut c).await;
    let w2 = register(&mut c).await;
    assert_ne!(w1, w2);
    // The lowest rung of each of the two ladders is ready; the rest wait for a safe result.
    let jobs = lease(&mut c, w1, 10).await;
    assert_eq!(jobs.len(), 2);
    assert!(jobs.iter().all(|j| j.attempt == 1 && j.speed_kmh < 33.0));
    assert_eq!(jobs[0].speed_m_s, 20.0 * 0.447_04);
    let (a, b) = (&jobs[0], &jobs[1]);

    // A result is stored once however often it is reported.
    let r = report(&mut c, w1, vec![result(a, 0.4)], vec![]).await;
    assert_eq!((r.accepted, r.duplicates), (1, 0));
    let r = report(&mut c, w1, vec![result(a, 0.4)], vec![]).await;
    assert_eq!((r.accepted, r.duplicates), (0, 1));
    // Malformed results and unknown jobs are rejected.
    let mut bad = result(b, f64::NAN);
    bad.eta_g = Some(pb::Maximum {
        value: f64::NAN,
        time_s: 0.0,
        x_m: 0.0,
    });
    let mut unknown = result(b, 0.1);
    unknown.job_id = 9999;
    // A result without the deck reading comes from an older worker.
    let mut no_deck = result(b, 0.1);
    no_deck.deck_eta_g = None;
    let r = report(&mut c, w1, vec![bad, unknown, no_deck], vec![]).await;
    assert_eq!(r.rejected_job_ids, vec![b.job_id, 9999, b.job_id]);

    // A non-retryable failure parks the job with its error.
    let r = report(
        &mut c,
        w1,
        vec![],
        vec![pb::JobFailure {
            job_id: b.job_id,
            attempt: b.attempt,
            error: "solver diverged (test)".into(),
            retryable: false,
        }],
    )
    .await;
    assert_eq!(r.accepted, 1);

    // The safe result released the next rung of a's ladder: safe over the deck, which the campaign
    // assesses, though not over the whole crossing.
    let next = lease(&mut c, w1, 10).await;
    assert_eq!(next.len(), 1);
    assert!(next[0].speed_kmh > 40.0 && next[0].record == a.record);
    // Heartbeat: a finished job and another worker's job are cancelled; its own lease is extended.
    let hb = c
        .heartbeat(req(
            pb::HeartbeatRequest {
                worker_id: w2,
                job_ids: vec![next[0].job_id, a.job_id],
            },
            TOKEN,
        ))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(hb.cancelled_job_ids, vec![next[0].job_id, a.job_id]);
    // A release makes the job ready again at once; the next lease is a new attempt.
    let rel = c
        .release_jobs(req(
            pb::ReleaseRequest {
                worker_id: w1,
                job_ids: vec![next[0].job_id],
            },
            TOKEN,
        ))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(rel.released, 1);
    let again = lease(&mut c, w2, 10).await;
    assert_eq!((again[0].job_id, again[0].attempt), (next[0].job_id, 2));
    // The lease expires after one second and goes to another worker; the late report of the first is
    // accepted (no result yet) and the second one's is a duplicate.
    tokio::time::sleep(Duration::from_millis(1700)).await;
    let third = lease(&mut c, w1, 10).await;
    assert_eq!((third[0].job_id, third[0].attempt), (next[0].job_id, 3));
    let r = report(&mut c, w2, vec![result(&again[0], 0.9)], vec![]).await;
    assert_eq!(r.accepted, 1);
    let r = report(&mut c, w1, vec![result(&third[0], 0.9)], vec![]).await;
    assert_eq!(r.duplicates, 1);

    // Assets by content hash.
    let e = c
        .fetch_asset(req(
            pb::FetchAssetRequest {
                content_hash: "xyz".into(),
            },
            TOKEN,
        ))
        .await
        .unwrap_err();
    assert_eq!(e.code(), Code::InvalidArgument);
    let hash = sources().content_hash();
    let asset = c
        .fetch_asset(req(
            pb::FetchAssetRequest {
                content_hash: hash.clone(),
            },
            TOKEN,
        ))
        .await
        .unwrap()
        .into_inner();
    let back = CampaignSources::from_bundle(std::str::from_utf8(&asset.data).unwrap()).unwrap();
    assert_eq!(back.content_hash(), hash);

    // grpc.health.v1 answers for the service (no token needed).
    let mut health = tonic_health::pb::health_client::HealthClient::new(
        Channel::from_shared(url.clone())
            .unwrap()
            .connect()
            .await
            .unwrap(),
    );
    let h = health
        .check(tonic_health::pb::HealthCheckRequest {
            service: wvbi_proto::SERVICE_NAME.into(),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        h.status(),
        tonic_health::pb::health_check_response::ServingStatus::Serving
    );

    // Server reflection lists the service.
    use tonic_reflection::pb::v1::server_reflection_client::ServerReflectionClient;
    use tonic_reflection::pb::v1::server_reflection_request::MessageRequest;
    use tonic_reflection::pb::v1::server_reflection_response::MessageResponse;
    let mut refl = ServerReflectionClient::new(
        Channel::from_shared(url.clone())
            .unwrap()
            .connect()
            .await
            .unwrap(),
    );
    let list = tonic_reflection::pb::v1::ServerReflectionRequest {
        host: String::new(),
        message_request: Some(MessageRequest::ListServices(String::new())),
    };
    let mut replies = refl
        .server_reflection_info(tokio_stream::iter(vec![list]))
        .await
        .unwrap()
        .into_inner();
    match replies.message().await.unwrap().unwrap().message_response {
        Some(MessageResponse::ListServicesResponse(l)) => assert!(
            l.service.iter().any(|s| s.name == wvbi_proto::SERVICE_NAME),
            "{l:?}"
        ),
        other => panic!("unexpected reflection reply {other:?}"),
    }

    // `wvbi failed` lists the parked job with its error; `wvbi retry --failed` hands the request to
    // the running coordinator, which puts it back in the queue.
    let wvbi = env!("CARGO_BIN_EXE_wvbi");
    let out = std::process::Command::new(wvbi)
        .args(["failed", "--db"])
        .arg(&db)
        .args(["--csv"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.lines().count() == 2 && text.contains("solver diverged (test)"),
        "{text}"
    );
    assert!(text.contains(&format!("\n{},", b.job_id)), "{text}");
    let out = std::process::Command::new(wvbi)
        .args(["retry", "--failed", "--db"])
        .arg(&db)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("put them back: 1 jobs"), "{text}");
    let back = lease(&mut c, w1, 10).await;
    assert!(back.iter().any(|j| j.job_id == b.job_id), "{back:?}");

    // Everything acknowledged survives a restart; the leases of the old run are void.
    running.stop().await.unwrap();
    store.close().await;
    let (running, store) = start(&db).await;
    let reader = SqliteStore::open_existing(&db).await.unwrap();
    let pool = reader.pool();
    let n: i64 = sqlx::query_scalar("SELECT count(*) FROM results")
        .fetch_one(pool)
        .await
        .unwrap();
    assert_eq!(n, 2);
    let row = sqlx::query(
        "SELECT eta_g, eta_g_t_s, governing, worker_id, deck_eta_g, deck_eta_g_x_m, deck_governing \
         FROM results WHERE job_id = ?",
    )
    .bind(a.job_id as i64)
    .fetch_one(pool)
    .await
    .unwrap();
    assert_eq!(row.get::<f64, _>(0), 1.4);
    assert_eq!(row.get::<f64, _>(1), 1.5);
    assert_eq!(row.get::<String, _>(2), "yawing");
    assert_eq!(row.get::<i64, _>(3), w1 as i64);
    assert_eq!(row.get::<f64, _>(4), 0.4);
    assert_eq!(row.get::<f64, _>(5), 100.0);
    assert_eq!(row.get::<String, _>(6), "side_slip");
    let leased: i64 = sqlx::query_scalar("SELECT count(*) FROM jobs WHERE state = 'leased'")
        .fetch_one(pool)
        .await
        .unwrap();
    assert_eq!(leased, 0, "void leases were persisted as ready at start-up");
    let mut c = CoordinatorClient::connect(format!("http://{}", running.addr))
        .await
        .unwrap();
    let w3 = register(&mut c).await;
    assert!(w3 > w2, "worker ids are never reused");
    let jobs = lease(&mut c, w3, 10).await;
    assert!(jobs.iter().any(|j| j.job_id == b.job_id));
    // The restored ladders follow the deck reading too: a's 30 mph result (0.9 over the deck, 1.9
    // over the crossing) was safe, so its 40 mph rung is open.
    assert!(
        jobs.iter()
            .any(|j| j.record == a.record && j.speed_kmh > 60.0),
        "{jobs:?}"
    );
    running.stop().await.unwrap();

    // A database whose applied migration differs from this build's is refused.
    sqlx::query("UPDATE _sqlx_migrations SET checksum = x'00'")
        .execute(pool)
        .await
        .unwrap();
    store.close().await;
    reader.close().await;
    let err = SqliteStore::open_existing(&db).await.err().unwrap();
    assert!(format!("{err:#}").contains("migrations"), "{err:#}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tls_serves_a_worker_that_trusts_the_ca_and_refuses_plain_text() {
    let cert = rcgen::generate_simple_self_signed(vec!["127.0.0.1".to_string()]).unwrap();
    let cert_pem = cert.cert.pem();
    let tls = service::Tls {
        cert_pem: cert_pem.clone().into_bytes(),
        key_pem: cert.key_pair.serialize_pem().into_bytes(),
    };
    // Over the in-memory store: the service does not depend on which store is behind it.
    let src = sources();
    let campaign = service::validate(&src).unwrap();
    let store = Arc::new(MemoryStore::new());
    let loaded = service::prepare(&*store, &src, &campaign, false)
        .await
        .unwrap()
        .loaded;
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let running = CoordinatorBuilder::new(store.clone(), loaded, service::policy_of(&campaign))
        .token(TOKEN)
        .tls(Some(tls))
        .solver_version(wvbi_worker::Mode::BenchNoOp.solver_version())
        .start(listener)
        .await
        .unwrap();
    let port = running.addr.port();
    // Plain text against a TLS server fails.
    let plain = CoordinatorClient::connect(format!("http://127.0.0.1:{port}")).await;
    if let Ok(mut c) = plain {
        assert!(c
            .register(req(pb::RegisterRequest::default(), TOKEN))
            .await
            .is_err());
    }
    // A worker that trusts the certificate completes the campaign over TLS (no-op results).
    let cfg = wvbi_worker::Config {
        coordinator: format!("https://127.0.0.1:{port}"),
        token: TOKEN.into(),
        ca_pem: Some(cert_pem.into_bytes()),
        threads: 1,
        cache_mb: 0,
        name: "tls".into(),
        mode: wvbi_worker::Mode::BenchNoOp,
        lease_batch: 4,
        give_up_after: Some(Duration::from_secs(10)),
    };
    let (_stop, rx) = tokio::sync::watch::channel(false);
    let (exit, stats) = tokio::time::timeout(Duration::from_secs(60), wvbi_worker::run(cfg, rx))
        .await
        .expect("the worker finishes")
        .expect("no fatal error");
    assert_eq!(exit, wvbi_worker::Exit::Complete);
    // Two ladders of three rungs, all safe (η = 0.5): six results, V_c censored at the top speed.
    assert_eq!(stats.results, 6);
    let vc: Vec<(f64, bool)> = store
        .critical_speeds(&Filter::default())
        .await
        .unwrap()
        .iter()
        .map(|r| (r.value.kmh, r.value.censored))
        .collect();
    assert_eq!(vc.len(), 2);
    assert!(vc
        .iter()
        .all(|(v, c)| *c && (*v - 40.0 * 0.447_04 * 3.6).abs() < 1e-12));
    running.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_replay_that_differs_from_the_stored_result_fails() {
    let tmp = tempfile::tempdir().unwrap();
    let db = tmp.path().join("replay.sqlite");
    let noop = wvbi_worker::Mode::BenchNoOp.solver_version();
    let (running, store) = start_with(&db, None, &noop).await;
    // The no-op worker reports made-up maxima (η = 0.5), which a real replay cannot reproduce.
    let cfg = wvbi_worker::Config {
        coordinator: format!("http://{}", running.addr),
        token: TOKEN.into(),
        ca_pem: None,
        threads: 1,
        cache_mb: 0,
        name: "noop".into(),
        mode: wvbi_worker::Mode::BenchNoOp,
        lease_batch: 4,
        give_up_after: Some(Duration::from_secs(10)),
    };
    let (_stop, rx) = tokio::sync::watch::channel(false);
    tokio::time::timeout(Duration::from_secs(60), wvbi_worker::run(cfg, rx))
        .await
        .expect("the worker finishes")
        .expect("no fatal error");
    running.stop().await.unwrap();
    store.close().await;
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_wvbi"))
        .args(["simulate", "--db"])
        .arg(&db)
        .args(["--job", "1"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "stderr: {stderr}");
    assert!(
        stderr.contains("DIFFERS from the stored result"),
        "{stderr}"
    );
}

/// A coordinator over an in-memory store with the test campaign (this build's solver version).
async fn start_memory() -> (service::Running, Arc<MemoryStore>) {
    let src = sources();
    let campaign = service::validate(&src).unwrap();
    let store = Arc::new(MemoryStore::new());
    let loaded = service::prepare(&*store, &src, &campaign, false)
        .await
        .unwrap()
        .loaded;
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let running = CoordinatorBuilder::new(store.clone(), loaded, service::policy_of(&campaign))
        .token(TOKEN)
        .start(listener)
        .await
        .unwrap();
    (running, store)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_worker_of_another_solver_version_is_refused_and_stops() {
    let (running, store) = start_memory().await;
    let url = format!("http://{}", running.addr);
    let mut c = CoordinatorClient::connect(url.clone()).await.unwrap();
    let ours = wvbi_core::SOLVER_VERSION;
    for theirs in ["0.9", "", "1+bench-noop"] {
        let e = c
            .register(req(
                pb::RegisterRequest {
                    worker_name: "old".into(),
                    solver_version: theirs.into(),
                    ..Default::default()
                },
                TOKEN,
            ))
            .await
            .unwrap_err();
        assert_eq!(e.code(), Code::FailedPrecondition, "{e:?}");
        let shown = if theirs.is_empty() { "(none)" } else { theirs };
        assert!(
            e.message().starts_with(&format!(
                "worker solver version {shown}, coordinator {ours}: "
            )),
            "{}",
            e.message()
        );
    }
    // A refused worker is not registered.
    assert!(store.status(0).await.unwrap().workers.is_empty());
    // The worker treats the refusal as fatal: it stops at once instead of retrying.
    let cfg = wvbi_worker::Config {
        coordinator: url,
        token: TOKEN.into(),
        ca_pem: None,
        threads: 1,
        cache_mb: 0,
        name: "noop".into(),
        mode: wvbi_worker::Mode::BenchNoOp,
        lease_batch: 4,
        give_up_after: None,
    };
    let (_stop, rx) = tokio::sync::watch::channel(false);
    let e = tokio::time::timeout(Duration::from_secs(10), wvbi_worker::run(cfg, rx))
        .await
        .expect("the worker stops at once")
        .expect_err("refused");
    assert!(
        matches!(&e, wvbi_worker::Fatal::Refused(m)
            if m.starts_with(&format!("worker solver version {ours}+bench-noop, coordinator {ours}: "))),
        "{e:?}"
    );
    assert_eq!(store.state_counts().await.unwrap().done, 0);
    running.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_result_of_another_solver_version_than_its_worker_is_rejected() {
    let (running, store) = start_memory().await;
    let mut c = CoordinatorClient::connect(format!("http://{}", running.addr))
        .await
        .unwrap();
    let w = register(&mut c).await;
    let jobs = lease(&mut c, w, 10).await;
    assert_eq!(jobs.len(), 2);
    let mut other = result(&jobs[0], 0.4);
    other.solver_version = "0.9".into();
    let r = report(&mut c, w, vec![other, result(&jobs[1], 0.4)], vec![]).await;
    assert_eq!((r.accepted, r.rejected_job_ids), (1, vec![jobs[0].job_id]));
    let stored = store.results(&Filter::default()).await.unwrap();
    assert_eq!(stored.len(), 1);
    assert_eq!(stored[0].job_id, jobs[1].job_id);
    assert_eq!(stored[0].result.solver_version, wvbi_core::SOLVER_VERSION);
    // The job stays leased: the same result with the right version is taken.
    let r = report(&mut c, w, vec![result(&jobs[0], 0.4)], vec![]).await;
    assert_eq!(r.accepted, 1);
    running.stop().await.unwrap();
}

#[tokio::test]
async fn resuming_results_of_another_solver_version_needs_consent_and_writes_nothing_before() {
    let src = sources();
    let campaign = service::validate(&src).unwrap();
    let store = MemoryStore::new();
    service::prepare(&store, &src, &campaign, false)
        .await
        .unwrap();
    let old = wvbi_coordinator::store::ResultRow {
        job_id: 1,
        attempt: 1,
        eta: [None; 4],
        governing: None,
        deck_eta: [None; 4],
        deck_governing: None,
        steps: 1,
        solver_version: "0.9".into(),
        worker_id: 1,
        wall_time_ms: 1,
        wind_seed: 0,
        road_seed: 0,
    };
    store
        .commit(wvbi_coordinator::store::WriteSet {
            results: vec![old],
            ..Default::default()
        })
        .await
        .unwrap();
    // An extended campaign on it: refused before the extension is applied.
    let mut more = src.clone();
    more.campaign_text = more.campaign_text.replace("records = 2", "records = 3");
    let more_campaign = service::validate(&more).unwrap();
    let e = service::prepare(&store, &more, &more_campaign, false)
        .await
        .unwrap_err();
    assert!(
        matches!(
            &e,
            service::ServiceError::SolverVersion(service::SolverVersionError::StoredResults(_))
        ),
        "{e:?}"
    );
    let msg = e.to_string();
    assert!(
        msg.contains(&format!(
            "1 result of solver version 0.9; this coordinator's solver version is {}",
            wvbi_core::SOLVER_VERSION
        )) && msg.contains("--accept-solver-change"),
        "{msg}"
    );
    assert_eq!(
        store.load().await.unwrap().chains.len(),
        2,
        "nothing applied"
    );
    // With consent: applied, and the change is reported for the warning.
    let p = service::prepare(&store, &more, &more_campaign, true)
        .await
        .unwrap();
    assert_eq!(p.loaded.chains.len(), 3);
    let change = p.solver_change.expect("the change to warn of");
    assert_eq!(change.stored.len(), 1);
    assert_eq!(change.stored[0].solver_version, "0.9");
}

async fn register_as(c: &mut CoordinatorClient<Channel>, instance: &str) -> Result<u64, Code> {
    c.register(req(
        pb::RegisterRequest {
            worker_name: "t".into(),
            threads: 1,
            solver_version: wvbi_core::SOLVER_VERSION.into(),
            instance_id: instance.into(),
            ..Default::default()
        },
        TOKEN,
    ))
    .await
    .map(|r| r.into_inner().worker_id)
    .map_err(|e| e.code())
}

async fn heartbeat(c: &mut CoordinatorClient<Channel>, worker: u64, jobs: &[u64]) -> Vec<u64> {
    c.heartbeat(req(
        pb::HeartbeatRequest {
            worker_id: worker,
            job_ids: jobs.to_vec(),
        },
        TOKEN,
    ))
    .await
    .unwrap()
    .into_inner()
    .cancelled_job_ids
}

/// Ids of the jobs stored in `state`.
async fn stored_jobs(db: &std::path::Path, state: &str) -> Vec<(u64, u32, Option<i64>)> {
    let reader = SqliteStore::open_existing(db).await.unwrap();
    let rows: Vec<(i64, i64, Option<i64>)> =
        sqlx::query_as("SELECT id, attempts, lease_owner FROM jobs WHERE state = ? ORDER BY id")
            .bind(state)
            .fetch_all(reader.pool())
            .await
            .unwrap();
    reader.close().await;
    rows.into_iter()
        .map(|(id, a, o)| (id as u64, a as u32, o))
        .collect()
}

/// A holder of the token can neither adopt jobs it was never leased, nor report results of jobs it does
/// not hold, nor report results no honest worker sends: each is refused with its code and reason,
/// counted, and nothing is stored.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_worker_can_adopt_and_report_only_what_it_was_given() {
    let tmp = tempfile::tempdir().unwrap();
    let db = tmp.path().join("s.sqlite");
    let (running, store) = start(&db).await;
    let mut c = CoordinatorClient::connect(format!("http://{}", running.addr))
        .await
        .unwrap();
    let (w1, w2) = (register(&mut c).await, register(&mut c).await);
    // A heartbeat naming every job id adopts none of them (before: the ready ones were leased to it).
    let all: Vec<u64> = (1..=6).collect();
    assert_eq!(heartbeat(&mut c, w2, &all).await, all);
    assert_eq!(stored_jobs(&db, "leased").await, vec![]);
    let jobs = lease(&mut c, w1, 10).await;
    assert_eq!(jobs.len(), 2);
    assert!(jobs.iter().all(|j| j.attempt == 1), "{jobs:?}");
    let (a, b) = (&jobs[0], &jobs[1]);

    // A result for a job leased to another worker.
    let r = report(&mut c, w2, vec![result(a, 0.4)], vec![]).await;
    assert_eq!(r.rejected_job_ids, vec![a.job_id]);
    assert_eq!(r.refusals[0].code, Code::FailedPrecondition as u32);
    assert!(
        r.refusals[0]
            .reason
            .contains(&format!("leased to worker {w1}")),
        "{:?}",
        r.refusals
    );
    // Results no honest worker sends, each refused with the rule it breaks.
    let negative = {
        let mut x = result(b, 0.4);
        x.deck_eta_s.as_mut().unwrap().value = -0.5;
        x
    };
    let huge = {
        let mut x = result(b, 0.4);
        for m in [
            &mut x.eta_y,
            &mut x.eta_g,
            &mut x.deck_eta_s,
            &mut x.deck_eta_g,
        ] {
            m.as_mut().unwrap().value = 1e300;
        }
        x
    };
    // No maxima at all (stored with NULL η and treated as safe, before).
    let empty = pb::JobResult {
        job_id: b.job_id,
        attempt: b.attempt,
        solver_version: wvbi_core::SOLVER_VERSION.into(),
        steps: result(b, 0.4).steps,
        ..Default::default()
    };
    let wrong_steps = pb::JobResult {
        steps: result(b, 0.4).steps + 1,
        ..result(b, 0.4)
    };
    let outside = {
        let mut x = result(b, 0.4);
        x.deck_eta_o.as_mut().unwrap().time_s = 1e6;
        x
    };
    let r = report(
        &mut c,
        w1,
        vec![negative, huge, empty, wrong_steps, outside],
        vec![],
    )
    .await;
    assert_eq!(r.accepted, 0);
    assert_eq!(r.rejected_job_ids, vec![b.job_id; 5]);
    let reasons: Vec<(u32, &str)> = r
        .refusals
        .iter()
        .map(|x| (x.code, x.reason.as_str()))
        .collect();
    assert!(reasons
        .iter()
        .all(|(code, _)| *code == Code::InvalidArgument as u32));
    for (got, want) in reasons.iter().zip([
        "deck η_s = -0.5: must be ≥ 0",
        "crossing η_y = 1e300: |η| must be at most 1000",
        "crossing η_o is missing",
        "a crossing of lane 4 at",
        "deck η_o at t = 1000000 s: the crossing runs from 0 to",
    ]) {
        assert!(got.1.contains(want), "{got:?} should say {want:?}");
    }
    // A failure of a job leased to another worker is refused too.
    let r = report(
        &mut c,
        w2,
        vec![],
        vec![pb::JobFailure {
            job_id: b.job_id,
            attempt: b.attempt,
            error: "not mine".into(),
            retryable: false,
        }],
    )
    .await;
    assert_eq!(r.refusals[0].code, Code::FailedPrecondition as u32);
    // The honest result of a is accepted; the rung it releases is ready but leased to nobody, and a
    // result for it is refused.
    let r = report(&mut c, w1, vec![result(a, 0.4)], vec![]).await;
    assert_eq!(r.accepted, 1);
    let ready = stored_jobs(&db, "ready").await;
    assert_eq!(ready.len(), 1);
    let unleased = pb::Job {
        job_id: ready[0].0,
        attempt: 1,
        speed_m_s: 30.0 * 0.447_04,
        ..a.clone()
    };
    let r = report(&mut c, w1, vec![result(&unleased, 0.4)], vec![]).await;
    assert_eq!(r.refusals[0].code, Code::FailedPrecondition as u32);
    assert!(r.refusals[0].reason.contains("never leased to worker"));
    {
        let counted = running.shared.metrics.refusals();
        let n = |k: &str| counted.iter().find(|(r, _)| *r == k).map_or(0, |(_, n)| *n);
        assert_eq!(
            [
                n("not_holder"),
                n("negative"),
                n("out_of_bound"),
                n("missing"),
                n("steps"),
                n("time"),
                n("failure_not_holder")
            ],
            [2, 1, 1, 1, 1, 1, 1]
        );
    }
    running.stop().await.unwrap();
    store.close().await;
    let reader = SqliteStore::open_existing(&db).await.unwrap();
    let stored: Vec<i64> = sqlx::query_scalar("SELECT job_id FROM results")
        .fetch_all(reader.pool())
        .await
        .unwrap();
    assert_eq!(
        stored,
        vec![a.job_id as i64],
        "only the honest result is stored"
    );
    reader.close().await;
}

/// A worker presenting the same instance id keeps its worker id across re-registrations and restarts
/// of the coordinator, and with it the jobs it was running; a lease voided by a restart is not an
/// attempt; another worker cannot take those jobs by a heartbeat.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_worker_keeps_its_identity_and_its_jobs_across_restarts() {
    let tmp = tempfile::tempdir().unwrap();
    let db = tmp.path().join("s.sqlite");
    let (mut running, mut store) = start(&db).await;
    let mut c = CoordinatorClient::connect(format!("http://{}", running.addr))
        .await
        .unwrap();
    let (me, other) = ("worker-instance-0001", "worker-instance-0002");
    let w1 = register_as(&mut c, me).await.unwrap();
    assert_eq!(
        register_as(&mut c, me).await,
        Ok(w1),
        "same instance, same id"
    );
    let w2 = register_as(&mut c, other).await.unwrap();
    assert_ne!(w1, w2);
    for bad in ["short", "has space in it 0123", &"x".repeat(65)] {
        assert_eq!(register_as(&mut c, bad).await, Err(Code::InvalidArgument));
    }
    let jobs = lease(&mut c, w1, 10).await;
    assert_eq!(jobs.len(), 2);
    let (a, b) = (&jobs[0], &jobs[1]);
    // Three restarts of the coordinator while w1 runs both jobs.
    for _ in 0..3 {
        running.stop().await.unwrap();
        store.close().await;
        (running, store) = start(&db).await;
        c = CoordinatorClient::connect(format!("http://{}", running.addr))
            .await
            .unwrap();
        assert_eq!(register_as(&mut c, me).await, Ok(w1));
    }
    // The voided leases are stored ready, with their holder and without counting an attempt.
    assert_eq!(
        stored_jobs(&db, "ready").await,
        vec![
            (a.job_id, 0, Some(w1 as i64)),
            (b.job_id, 0, Some(w1 as i64))
        ]
    );
    // w2 cannot take them by a heartbeat; w1 takes back the one it still runs, under attempt 1.
    assert_eq!(register_as(&mut c, other).await, Ok(w2));
    assert_eq!(heartbeat(&mut c, w2, &[a.job_id]).await, vec![a.job_id]);
    assert_eq!(heartbeat(&mut c, w1, &[a.job_id]).await, Vec::<u64>::new());
    assert_eq!(
        stored_jobs(&db, "leased").await,
        vec![(a.job_id, 1, Some(w1 as i64))]
    );
    // The other job goes to w2 as attempt 1: three voided leases did not use up its attempts.
    let got = lease(&mut c, w2, 10).await;
    assert_eq!(
        got.iter()
            .map(|j| (j.job_id, j.attempt))
            .collect::<Vec<_>>(),
        vec![(b.job_id, 1)]
    );
    // w1's result of a is accepted; its late result of b too (its lease of b ended without one).
    let r = report(&mut c, w1, vec![result(a, 0.4), result(b, 0.4)], vec![]).await;
    assert_eq!((r.accepted, r.rejected_job_ids.len()), (2, 0), "{r:?}");
    running.stop().await.unwrap();
    store.close().await;
}

/// `wvbi retry --from-worker` on a running coordinator: the results a credential sent (here false
/// ones: a false safe rung and a false accident) move to the audit table, their ladders reopen from the
/// superseded rung, and the V_c set follows the honest results that replace them.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_running_coordinator_supersedes_a_credentials_results_and_reopens_their_ladders() {
    const MALLORY: &str = "mallory-token-0123456789";
    let tmp = tempfile::tempdir().unwrap();
    let db = tmp.path().join("s.wvbi.sqlite");
    let src = sources();
    let campaign = service::validate(&src).unwrap();
    let store = Arc::new(SqliteStore::open_coordinator(&db).await.unwrap());
    let loaded = service::prepare(&*store, &src, &campaign, false)
        .await
        .unwrap()
        .loaded;
    let named = wvbi_coordinator::credentials::Credentials::parse(
        std::path::Path::new("t.tokens"),
        &format!("mallory {MALLORY}\n"),
    )
    .unwrap();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let running = CoordinatorBuilder::new(store.clone(), loaded, service::policy_of(&campaign))
        .token(TOKEN)
        .credentials(named)
        .start(listener)
        .await
        .unwrap();
    let mut c = CoordinatorClient::connect(format!("http://{}", running.addr))
        .await
        .unwrap();
    let mallory = register_with(&mut c, MALLORY).await;
    let honest = register(&mut c).await;
    // Mallory takes rung 0 of both records: record 0 is really an accident (η_G = 1.5), record 1 is
    // really safe (0.3); it reports the opposite.
    let jobs = lease_with(&mut c, MALLORY, mallory, 10).await;
    assert_eq!(jobs.len(), 2);
    let truth = |j: &pb::Job| match (j.record, j.speed_kmh.round() as i64) {
        (0, 32) => 1.5,
        (0, _) => 0.4,
        (_, 32) => 0.3,
        (_, 48) => 0.6,
        _ => 1.2,
    };
    let lies: Vec<pb::JobResult> = jobs
        .iter()
        .map(|j| result(j, if j.record == 0 { 0.2 } else { 1.4 }))
        .collect();
    let mut m = c.clone();
    let r = m
        .report_results(req(
            pb::ReportRequest {
                worker_id: mallory,
                results: lies,
                failures: vec![],
            },
            MALLORY,
        ))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(r.accepted, 2, "{r:?}");
    // The honest worker climbs record 0 past the false safe rung; record 1 stopped at the false
    // accident.
    loop {
        let jobs = lease(&mut c, honest, 10).await;
        if jobs.is_empty() {
            break;
        }
        let rs = jobs.iter().map(|j| result(j, truth(j))).collect();
        report(&mut c, honest, rs, vec![]).await;
    }
    let vc = |store: Arc<SqliteStore>| async move {
        store.sync().await.unwrap();
        let rows: Vec<(i64, f64, bool)> = sqlx::query_as(
            "SELECT c.record, v.vc_speed, v.censored FROM critical_speeds v \
             JOIN chains c ON c.id = v.chain_id ORDER BY c.record",
        )
        .fetch_all(store.pool())
        .await
        .unwrap();
        rows
    };
    assert_eq!(
        vc(store.clone()).await,
        [(0, 40.0, true), (1, 0.0, false)],
        "the lies decide both ladders"
    );

    let out = std::process::Command::new(env!("CARGO_BIN_EXE_wvbi"))
        .args(["retry", "--from-worker", "mallory", "--db"])
        .arg(&db)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains(
            "the running coordinator superseded them: 2 results sent under credential `mallory` \
             superseded (kept in superseded_results), 2 ladders reopened; workers"
        ) && text.contains("are still connected"),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(
        vc(store.clone()).await,
        [],
        "both ladders are undecided again"
    );
    // The honest worker runs the superseded rungs and what the reopened ladder of record 1 needs.
    let mut ran = Vec::new();
    loop {
        let jobs = lease(&mut c, honest, 10).await;
        if jobs.is_empty() {
            break;
        }
        ran.extend(
            jobs.iter()
                .map(|j| (j.record, j.speed_kmh.round() as i64, j.attempt)),
        );
        let rs = jobs.iter().map(|j| result(j, truth(j))).collect();
        report(&mut c, honest, rs, vec![]).await;
    }
    ran.sort_unstable();
    assert_eq!(ran, [(0, 32, 1), (1, 32, 1), (1, 48, 1), (1, 64, 1)]);
    assert_eq!(
        vc(store.clone()).await,
        [(0, 0.0, false), (1, 30.0, false)],
        "V_c from the honest results"
    );
    let pool = store.pool();
    let audit: Vec<(i64, f64, String)> = sqlx::query_as(
        "SELECT s.job_id, s.deck_eta_g, s.credential FROM superseded_results s ORDER BY s.job_id",
    )
    .fetch_all(pool)
    .await
    .unwrap();
    assert_eq!(audit.len(), 2);
    assert!(audit.iter().all(|a| a.2 == "mallory"));
    let mut lied: Vec<f64> = audit.iter().map(|a| a.1).collect();
    lied.sort_by(f64::total_cmp);
    assert_eq!(lied, [0.2, 1.4], "the audit keeps what was sent");
    let from: Vec<(i64,)> = sqlx::query_as("SELECT DISTINCT worker_id FROM results")
        .fetch_all(pool)
        .await
        .unwrap();
    assert_eq!(
        from,
        [(honest as i64,)],
        "every current result is the honest one"
    );
    running.stop().await.unwrap();
    store.close().await;
}
