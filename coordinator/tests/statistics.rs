//! The scenario statistics a coordinator keeps (paper §4.1, Eq. 7; docs/physics.md §8): a campaign run
//! to its end over loopback gRPC leaves, once the coordinator stopped, each scenario's bootstrap curve
//! in the store, bit for bit the one computed from the stored V_c now; a restarted coordinator with the
//! same samples recomputes nothing, and one whose campaign gained a decided record recomputes its
//! scenario.

// Test helpers: a failure here is a test failure.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use wvbi_coordinator::service::statistics::{bootstrap_seed, scenario_samples};
use wvbi_coordinator::service::{self, CoordinatorBuilder};
use wvbi_coordinator::store::{
    CampaignStore, Filter, SampleFingerprint, ScenarioStatistics, SqliteStore,
};
use wvbi_core::stats::{bootstrap, BootstrapOptions};
use wvbi_core::CampaignSources;
use wvbi_proto::tonic::Request;
use wvbi_proto::v1 as pb;
use wvbi_proto::CoordinatorClient;

const TOKEN: &str = "test-token";

/// The paper campaign with one scenario (Lane 4 at 110°, one gust, vehicle 1), three speeds (20, 30,
/// 40 mph) and `records` records, ladders stopped at the first accident.
fn sources(records: u64) -> CampaignSources {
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
         records = {records}\n\n[policy]\nstop_at_first_accident = true\nlease_s = 30\nmax_attempts = 3\n"
    );
    src
}

fn req<T>(msg: T) -> Request<T> {
    let mut r = Request::new(msg);
    r.metadata_mut()
        .insert("authorization", format!("Bearer {TOKEN}").parse().unwrap());
    r
}

/// η_G of a job: record 0 never fails (V_c censored at 40 mph), record 1 fails at once (V_c = 0),
/// records 2 and 4 fail at 40 mph, record 3 at 30 mph.
fn eta_g(job: &pb::Job) -> f64 {
    let fails_from_kmh = match job.record {
        0 => f64::INFINITY,
        1 => 0.0,
        3 => 45.0,
        _ => 60.0,
    };
    if job.speed_kmh >= fails_from_kmh {
        1.5
    } else {
        0.4
    }
}

/// A result that passes the result rules with η_G = `eta_g(job)` in both readings, governed by
/// side-slip.
fn result(job: &pb::Job, rules: &wvbi_core::result_rules::ResultRules) -> pb::JobResult {
    let v = eta_g(job);
    let lane = job.scenario.as_ref().unwrap().lane;
    let r = rules
        .answer(
            lane,
            job.speed_m_s,
            [v - 0.2, v, v - 0.1],
            [v - 0.2, v, v - 0.1],
        )
        .unwrap();
    wvbi_worker::result_message(job, &r, wvbi_core::SOLVER_VERSION.into())
}

/// A coordinator on `db` with the campaign of `records` records, run to its end by a hand-written
/// worker and stopped; returns the campaign seed.
async fn run_to_the_end(db: &Path, records: u64) -> u64 {
    let src = sources(records);
    let campaign = service::validate(&src).unwrap();
    let rules = service::result_rules(&campaign).unwrap();
    let store = Arc::new(SqliteStore::open_coordinator(db).await.unwrap());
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
    let mut c = CoordinatorClient::connect(format!("http://{}", running.addr))
        .await
        .unwrap();
    let worker = c
        .register(req(pb::RegisterRequest {
            worker_name: "t".into(),
            threads: 1,
            solver_version: wvbi_core::SOLVER_VERSION.into(),
            ..Default::default()
        }))
        .await
        .unwrap()
        .into_inner()
        .worker_id;
    for _ in 0..100 {
        if *running.shared.finished.borrow() {
            break;
        }
        let jobs = c
            .lease_jobs(req(pb::LeaseRequest {
                worker_id: worker,
                max_jobs: 10,
                held_wind_records: vec![],
            }))
            .await
            .unwrap()
            .into_inner()
            .jobs;
        if jobs.is_empty() {
            tokio::time::sleep(Duration::from_millis(20)).await;
            continue;
        }
        c.report_results(req(pb::ReportRequest {
            worker_id: worker,
            results: jobs.iter().map(|j| result(j, &rules)).collect(),
            failures: vec![],
        }))
        .await
        .unwrap();
    }
    assert!(
        *running.shared.finished.borrow(),
        "the campaign did not finish"
    );
    running.stop().await.unwrap();
    store.close().await;
    campaign.spec.seed
}

/// The stored curves, checked bit for bit against the bootstrap computed now from the stored V_c.
async fn stored_as_computed_now(db: &Path, seed: u64) -> Vec<ScenarioStatistics> {
    let store = SqliteStore::open_existing(db).await.unwrap();
    let samples = scenario_samples(&store.critical_speeds(&Filter::default()).await.unwrap());
    let stored = store.statistics(&Filter::default()).await.unwrap();
    store.close().await;
    assert_eq!(stored.len(), samples.len());
    for (st, sa) in stored.iter().zip(&samples) {
        let bseed = bootstrap_seed(seed, &sa.key);
        let now = bootstrap(&sa.vc_kmh, bseed, &BootstrapOptions::default()).unwrap();
        assert_eq!(st.scenario_id, sa.key.scenario_id);
        assert_eq!(
            st.fingerprint,
            SampleFingerprint::of(&sa.vc_kmh, bseed, 1000)
        );
        assert_eq!(
            ScenarioStatistics::encode_points(&st.points),
            ScenarioStatistics::encode_points(&now.points)
        );
        assert_eq!(st.curve(), now);
    }
    stored
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_finished_run_leaves_its_curves_and_a_restart_recomputes_only_what_changed() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("t.wvbi.sqlite");
    let seed = run_to_the_end(&db, 4).await;
    let first = stored_as_computed_now(&db, seed).await;
    assert_eq!(first.len(), 1);
    // Censored at the top, zero, 30 and 20 mph.
    assert_eq!(first[0].fingerprint.records, 4);

    // Restarted on the same samples: nothing is recomputed (the curve keeps when it was computed).
    tokio::time::sleep(Duration::from_millis(20)).await;
    run_to_the_end(&db, 4).await;
    let again = stored_as_computed_now(&db, seed).await;
    assert_eq!(again, first);

    // The campaign extended by a record, run to its end: the scenario's curve is computed again.
    run_to_the_end(&db, 5).await;
    let extended = stored_as_computed_now(&db, seed).await;
    assert_eq!(extended[0].fingerprint.records, 5);
    assert!(extended[0].computed_ms > first[0].computed_ms);
}
