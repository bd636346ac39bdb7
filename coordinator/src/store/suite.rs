//! The test suite every [`CampaignStore`] must pass (quickwit's metastore test-suite habit): each check is
//! an async function over `&dyn CampaignStore`, and [`store_test_suite!`] turns them into tests for one
//! implementation. A new store is proven by one more macro line at the bottom of this file.

use wvbi_core::config::{Campaign, CampaignSources};
use wvbi_core::seeds::{road_record_seed, wind_record_seed};

use super::*;

/// The embedded paper campaign with a small matrix: Lane 1 at 70° and Lane 4 at 110°, one gust, vehicle 1,
/// three speeds (20, 30, 40 mph), `records` records, ladders stopped at the first accident.
pub(super) fn sources(records: u64) -> CampaignSources {
    let mut src = CampaignSources::embedded_paper();
    let head = src
        .campaign_text
        .split("[matrix]")
        .next()
        .unwrap_or_default()
        .to_string();
    src.campaign_text = format!(
        "{head}[matrix]\ncases = [{{ lane = 1, beta_deg = [70] }}, {{ lane = 4, beta_deg = [110] }}]\n\
         gusts_m_s = [28.16]\nvehicles = [\"vehicle1\"]\n\
         speeds = {{ from = 20, to = 40, step = 10, unit = \"mph\" }}\nrecords = {records}\n\n\
         [policy]\nstop_at_first_accident = true\nlease_s = 1\nmax_attempts = 3\n"
    );
    src
}

fn campaign(src: &CampaignSources) -> Campaign {
    src.build().expect("the test campaign builds")
}

async fn applied(s: &dyn CampaignStore, records: u64) -> (CampaignSources, Campaign) {
    let src = sources(records);
    let c = campaign(&src);
    s.apply_campaign(&src, &c).await.expect("apply");
    (src, c)
}

fn max(value: f64) -> Option<StoredMax> {
    Some(StoredMax {
        value,
        t_s: 12.5,
        x_m: 101.25,
    })
}

fn result(job_id: u64, eta_g: f64, worker_id: u64) -> ResultRow {
    ResultRow {
        job_id,
        attempt: 1,
        eta: [max(0.25), max(0.5), max(eta_g), max(eta_g)],
        governing: Some(Governing::Yawing),
        // The deck reading: a smaller η_y, and η_s governs.
        deck_eta: [
            max(0.25),
            max(0.5),
            max(eta_g / 4.0),
            max(0.5f64.max(eta_g / 4.0)),
        ],
        deck_governing: Some(if eta_g / 4.0 > 0.5 {
            Governing::Yawing
        } else {
            Governing::SideSlip
        }),
        steps: 7101,
        solver_version: "test".into(),
        worker_id,
        wall_time_ms: 30,
        wind_seed: u64::MAX - 1,
        road_seed: 1 << 63,
    }
}

fn update(id: u64, status: StateKind) -> JobUpdate {
    JobUpdate {
        id,
        status,
        attempts: Some(1),
        owner: None,
        deadline_ms: None,
        error: None,
    }
}

fn worker(id: u64) -> WorkerRow {
    WorkerRow {
        id,
        name: format!("w{id}"),
        hostname: "host".into(),
        threads: 2,
        cache_mb: 512,
        solver_version: "test".into(),
        cpu_features: "avx2".into(),
        instance_id: Some(format!("instance-of-w{id}")),
        credential: "shared".into(),
    }
}

/// A new campaign is created once, recognised unchanged after, and extended by more records; its rows
/// follow the matrix, with seeds that are pure functions of the values.
pub(super) async fn creates_recognises_and_extends(s: &dyn CampaignStore) {
    let src = sources(2);
    let c = campaign(&src);
    assert!(matches!(s.load().await, Err(StoreError::NoCampaign)));
    assert_eq!(
        s.apply_campaign(&src, &c).await.ok(),
        Some(Applied::Created)
    );
    assert_eq!(
        s.apply_campaign(&src, &c).await.ok(),
        Some(Applied::Unchanged)
    );
    let l = s.load().await.expect("load");
    assert_eq!(l.hash, src.content_hash());
    assert_eq!(l.scenarios.len(), 2);
    assert_eq!(l.chains.len(), 4);
    assert_eq!(l.speeds.len(), 3);
    assert_eq!(l.unit, "mph");
    assert_eq!(l.jobs.len(), 12);
    let values: Vec<f64> = l.speeds.iter().map(|s| s.1.value).collect();
    assert_eq!(values, [20.0, 30.0, 40.0]);
    // Chains in (scenario, record) order; jobs in (chain, rung) order; the lowest rung ready.
    assert_eq!(l.jobs[0], (0, 0));
    assert_eq!(l.jobs[4], (1, 1));
    let counts = s.state_counts().await.expect("counts");
    assert_eq!((counts.ready, counts.waiting, counts.open()), (4, 8, 12));
    for ch in &l.chains {
        let sc = &l.scenarios[ch.scenario as usize].row;
        assert_eq!(
            sc.wind_group_mdeg, 110_000,
            "70° in Lane 1 shares 110°'s records"
        );
        assert_eq!(
            ch.wind_seed,
            wind_record_seed(c.spec.seed, 110.0, 28.16, ch.record)
        );
        assert_eq!(
            ch.road_seed,
            road_record_seed(c.spec.seed, ch.record, sc.track_mm as f64 / 1000.0)
        );
    }
    let more = sources(3);
    let applied = s
        .apply_campaign(&more, &campaign(&more))
        .await
        .expect("extend");
    assert_eq!(applied, Applied::Extended(vec!["records 2 → 3".into()]));
    let l = s.load().await.expect("load");
    assert_eq!((l.chains.len(), l.jobs.len()), (6, 18));
    assert_eq!(l.chains[4].record, 2);
    assert_eq!(l.scenarios[1].records, 3);
    assert_eq!(s.decided().await.expect("decided").chains, 6);
}

/// A change that would alter computed results is refused with its list, and nothing is written.
pub(super) async fn refuses_changes_and_writes_nothing(s: &dyn CampaignStore) {
    let (src, _) = applied(s, 2).await;
    let mut bad = src.clone();
    bad.campaign_text = bad.campaign_text.replace("seed = 20260101", "seed = 7");
    let err = s
        .apply_campaign(&bad, &campaign(&bad))
        .await
        .expect_err("a new seed is refused");
    let StoreError::CampaignChanged { changes, .. } = &err else {
        panic!("{err}")
    };
    assert_eq!(changes, &["seed: 20260101 → 7".to_string()]);
    assert_eq!(
        s.latest_spec().await.expect("spec").map(|x| x.0),
        Some(src.content_hash())
    );
    assert_eq!(s.load().await.expect("load").jobs.len(), 12);
}

/// Write sets: job states, one result per job (the first stays), V_c written and withdrawn, workers
/// and their counts; the typed reads return what was written, bit for bit.
pub(super) async fn writes_and_reads_back(s: &dyn CampaignStore) {
    applied(s, 2).await;
    let mut w = WriteSet {
        workers: vec![worker(1)],
        ..Default::default()
    };
    w.jobs.push(JobUpdate {
        owner: Some(1),
        deadline_ms: Some(5_000),
        ..update(1, StateKind::Leased)
    });
    w.jobs.push(update(4, StateKind::Done));
    w.jobs.push(update(5, StateKind::Ready));
    w.jobs.push(JobUpdate {
        attempts: Some(3),
        error: Some("solver: not positive definite".into()),
        ..update(7, StateKind::Failed)
    });
    w.results.push(result(4, 0.75, 1));
    w.critical.push(CriticalRow {
        chain_id: 2,
        value: Some(CriticalValue {
            m_s: 0.0,
            kmh: 0.0,
            speed: Some(0.0),
            censored: false,
            first_accident_kmh: Some(32.18688),
            governing: Some(Governing::Yawing),
        }),
    });
    w.critical.push(CriticalRow {
        chain_id: 3,
        value: Some(CriticalValue {
            m_s: 17.8816,
            kmh: 64.37376,
            speed: Some(40.0),
            censored: true,
            first_accident_kmh: None,
            governing: None,
        }),
    });
    w.seen.push(WorkerSeen {
        id: 1,
        at_ms: now_ms(),
        results: 1,
    });
    s.commit(w).await.expect("commit");
    // A second result for the same job, and a withdrawn V_c.
    // The worker registers again (same instance, same id): its row is updated, not duplicated.
    let again = WriteSet {
        workers: vec![WorkerRow {
            threads: 8,
            ..worker(1)
        }],
        results: vec![result(4, 9.0, 2)],
        critical: vec![CriticalRow {
            chain_id: 3,
            value: None,
        }],
        ..Default::default()
    };
    s.commit(again).await.expect("commit");

    let l = s.load().await.expect("load");
    assert_eq!(l.job_states[0], StateKind::Leased);
    assert_eq!(l.job_states[3], StateKind::Done);
    assert_eq!(l.job_states[6], StateKind::Failed);
    assert_eq!(l.critical.len(), 1);
    assert_eq!(
        l.critical.get(&1),
        Some(&(0.0, false, Some(Governing::Yawing)))
    );
    let vc = s.critical_speeds(&Filter::default()).await.expect("V_c");
    assert_eq!(vc.len(), 1);
    assert_eq!(
        (vc[0].value.speed, vc[0].value.governing),
        (Some(0.0), Some(Governing::Yawing))
    );
    // The scenarios with at most `max` decided V_c: all of them, or none of the one with one.
    assert_eq!(s.critical_speeds_up_to(1).await.expect("V_c"), vc);
    assert_eq!(s.critical_speeds_up_to(0).await.expect("V_c"), []);
    assert_eq!(l.max_worker_id, 1);
    assert_eq!(
        l.workers,
        [KnownWorker {
            id: 1,
            instance_id: "instance-of-w1".into(),
            credential: "shared".into(),
        }]
    );
    assert_eq!(
        l.known.iter().find(|k| k.id == 1).map(|k| k.lease_owner),
        Some(Some(1)),
        "a leased job's owner is loaded"
    );
    let known: Vec<_> = l
        .known
        .iter()
        .map(|k| (k.id, k.status, k.attempts, k.eta_g, k.deck_eta_g))
        .collect();
    assert_eq!(
        known,
        [
            (1, StateKind::Leased, 1, None, None),
            (4, StateKind::Done, 1, Some(0.75), Some(0.5)),
            (5, StateKind::Ready, 1, None, None),
            (7, StateKind::Failed, 3, None, None),
        ]
    );
    // The scheduler is fed the reading the campaign assesses.
    use wvbi_core::solver::AssessWindow;
    assert_eq!(l.known[1].assessed_eta_g(AssessWindow::Deck), Some(0.5));
    assert_eq!(
        l.known[1].assessed_eta_g(AssessWindow::Crossing),
        Some(0.75)
    );
    assert_eq!(
        l.known[3].last_error.as_deref(),
        Some("solver: not positive definite")
    );

    let rs = s.results(&Filter::default()).await.expect("results");
    assert_eq!(rs.len(), 1);
    let r = &rs[0];
    assert_eq!(
        r.result,
        result(4, 0.75, 1),
        "the first result stays, bit for bit"
    );
    assert_eq!((r.record, r.speed, r.speed_unit.as_str()), (1, 20.0, "mph"));
    assert_eq!((r.scenario.beta_deg, r.scenario.lane), (70.0, 1));
    let vc = s.critical_speeds(&Filter::default()).await.expect("V_c");
    assert_eq!(vc.len(), 1);
    assert_eq!(
        (vc[0].record, vc[0].value.first_accident_kmh),
        (1, Some(32.18688))
    );
    let failed = s.failed().await.expect("failed");
    assert_eq!(failed.len(), 1);
    assert_eq!(
        (failed[0].job_id, failed[0].attempts, failed[0].speed),
        (7, 3, 20.0)
    );
    assert_eq!(failed[0].scenario.lane, 4);

    let st = s.status(now_ms()).await.expect("status");
    assert_eq!(
        (
            st.jobs.done,
            st.jobs.leased,
            st.jobs.failed,
            st.jobs.ready,
            st.jobs.waiting
        ),
        (1, 1, 1, 2, 7)
    );
    assert!(!st.complete);
    assert_eq!(st.scenarios.len(), 2);
    assert_eq!(
        (
            st.scenarios[0].jobs_done,
            st.scenarios[0].records_decided,
            st.scenarios[1].jobs_failed
        ),
        (1, 1, 1)
    );
    assert_eq!((st.workers.len(), st.workers[0].results), (1, 1));
    assert!(st.results_per_s_last_minute > 0.0 && st.eta_s.is_some());
    assert_eq!((st.scenarios[0].adaptive.clone(), st.jobs_held), (None, 0));
    // An adaptive scenario's state: its held records' jobs are counted apart.
    let row = AdaptiveRow {
        scenario_id: 1,
        released: 1,
        evaluated: 1,
        mean_vc_kmh: Some(64.0),
        w95_normalised: Some(0.2),
        need: Some(3),
        target_w95: 0.15,
        max_records: st.scenarios[0].records,
        stage: "growing".into(),
    };
    s.commit(WriteSet {
        adaptive: vec![row.clone()],
        ..Default::default()
    })
    .await
    .expect("commit");
    let st = s.status(now_ms()).await.expect("status");
    assert_eq!(st.scenarios[0].adaptive.as_ref(), Some(&row));
    let held = (st.scenarios[0].records - 1) * l.speeds.len() as u64;
    assert_eq!((st.scenarios[0].jobs_held, st.jobs_held), (held, held));
    assert_eq!(st.scenarios[1].adaptive, None);
    assert_eq!(
        s.decided().await.expect("decided"),
        Decided {
            chains: 4,
            decided: 1
        }
    );
}

/// Filters select by scenario values and record.
pub(super) async fn filters_select(s: &dyn CampaignStore) {
    applied(s, 2).await;
    let w = WriteSet {
        jobs: (1..=12).map(|id| update(id, StateKind::Done)).collect(),
        results: (1..=12).map(|id| result(id, 0.5, 1)).collect(),
        workers: vec![worker(1)],
        ..Default::default()
    };
    s.commit(w).await.expect("commit");
    let count = |f: Filter| async move { s.results(&f).await.expect("results").len() };
    assert_eq!(count(Filter::default()).await, 12);
    let lane4 = Filter {
        lane: Some(4),
        ..Default::default()
    };
    assert_eq!(count(lane4.clone()).await, 6);
    let beta = Filter {
        beta: Some(110.0),
        record: Some(1),
        ..Default::default()
    };
    assert_eq!(count(beta).await, 3);
    let none = Filter {
        gust: Some(28.2),
        ..Default::default()
    };
    assert_eq!(count(none).await, 0);
    // Ordered by scenario, record, speed.
    let rs = s.results(&lane4).await.expect("results");
    let order: Vec<(u64, f64)> = rs.iter().map(|r| (r.record, r.speed)).collect();
    assert_eq!(
        order,
        [
            (0, 20.0),
            (0, 30.0),
            (0, 40.0),
            (1, 20.0),
            (1, 30.0),
            (1, 40.0)
        ]
    );
    assert!(rs.iter().all(|r| r.scenario.beta_deg == 110.0));
}

/// Results are counted per solver version; a version filter selects results, and critical speeds of
/// chains whose every result is of that version.
pub(super) async fn counts_and_filters_solver_versions(s: &dyn CampaignStore) {
    applied(s, 2).await;
    assert_eq!(s.solver_versions().await.expect("versions"), []);
    let of = |id: u64, v: &str| ResultRow {
        solver_version: v.into(),
        ..result(id, 0.5, 1)
    };
    let vc = |chain_id: u64| CriticalRow {
        chain_id,
        value: Some(CriticalValue {
            m_s: 17.8816,
            kmh: 64.37376,
            speed: Some(40.0),
            censored: true,
            first_accident_kmh: None,
            governing: None,
        }),
    };
    // Chain 1 (jobs 1-3) mixes two versions; chain 2 (jobs 4-6) is all of version 1.
    s.commit(WriteSet {
        jobs: (1..=6).map(|id| update(id, StateKind::Done)).collect(),
        results: vec![
            of(1, "0.9"),
            of(2, "0.9"),
            of(3, "1"),
            of(4, "1"),
            of(5, "1"),
            of(6, "1"),
        ],
        critical: vec![vc(1), vc(2)],
        workers: vec![worker(1)],
        ..Default::default()
    })
    .await
    .expect("commit");
    let expected = vec![
        VersionCount {
            solver_version: "0.9".into(),
            results: 2,
        },
        VersionCount {
            solver_version: "1".into(),
            results: 4,
        },
    ];
    assert_eq!(s.solver_versions().await.expect("versions"), expected);
    assert_eq!(
        s.status(now_ms()).await.expect("status").solver_versions,
        expected
    );
    let version = |v: &str| Filter {
        solver_version: Some(v.into()),
        ..Default::default()
    };
    let jobs = |rs: Vec<ResultRecord>| rs.iter().map(|r| r.job_id).collect::<Vec<_>>();
    assert_eq!(
        jobs(s.results(&version("0.9")).await.expect("results")),
        [1, 2]
    );
    assert_eq!(
        jobs(s.results(&version("1")).await.expect("results")),
        [3, 4, 5, 6]
    );
    assert!(s.results(&version("2")).await.expect("results").is_empty());
    let with_lane = Filter {
        lane: Some(1),
        ..version("1")
    };
    assert_eq!(
        jobs(s.results(&with_lane).await.expect("results")),
        [3, 4, 5, 6]
    );
    let records = |rs: Vec<CriticalRecord>| rs.iter().map(|r| r.record).collect::<Vec<_>>();
    assert_eq!(
        records(s.critical_speeds(&Filter::default()).await.expect("V_c")),
        [0, 1]
    );
    assert_eq!(
        records(s.critical_speeds(&version("1")).await.expect("V_c")),
        [1],
        "the mixed chain is left out"
    );
    assert!(s
        .critical_speeds(&version("0.9"))
        .await
        .expect("V_c")
        .is_empty());
}

/// Requests: recorded only when there is something to retry, listed until handled, then answered.
pub(super) async fn requests_round_trip(s: &dyn CampaignStore) {
    applied(s, 2).await;
    assert_eq!(s.request_retry_failed().await.expect("request"), None);
    s.commit(WriteSet {
        jobs: vec![update(1, StateKind::Failed), update(2, StateKind::Failed)],
        ..Default::default()
    })
    .await
    .expect("commit");
    let r = s
        .request_retry_failed()
        .await
        .expect("request")
        .expect("two failed jobs");
    assert_eq!(r.failed, 2);
    let open = s.open_requests().await.expect("open");
    assert_eq!(open.len(), 1);
    assert_eq!(
        (open[0].id, &open[0].kind),
        (r.id, &RequestKind::RetryFailed)
    );
    assert_eq!(s.request_outcome(r.id).await.expect("outcome"), None);
    s.commit(WriteSet {
        requests_done: vec![(r.id, "2 jobs back in the queue".into())],
        ..Default::default()
    })
    .await
    .expect("commit");
    assert!(s.open_requests().await.expect("open").is_empty());
    assert_eq!(
        s.request_outcome(r.id).await.expect("outcome").as_deref(),
        Some("2 jobs back in the queue")
    );
}

/// Superseding a credential's results: the request is recorded only when the credential sent a
/// stored result; the write moves exactly those results out of `results` (counted in the status), and
/// the job can then take a new result.
pub(super) async fn supersedes_a_credentials_results(s: &dyn CampaignStore) {
    applied(s, 2).await;
    let mut w2 = worker(2);
    w2.credential = "mallory".into();
    w2.instance_id = Some("instance-of-w2".into());
    s.commit(WriteSet {
        workers: vec![worker(1), w2],
        jobs: (1..=3).map(|id| update(id, StateKind::Done)).collect(),
        results: vec![result(1, 0.5, 1), result(2, 0.7, 2), result(3, 1.5, 2)],
        ..Default::default()
    })
    .await
    .expect("commit");
    assert_eq!(s.request_supersede("nobody").await.expect("request"), None);
    assert_eq!(
        s.results_under_credential("mallory").await.expect("under"),
        [2, 3]
    );
    assert_eq!(
        s.results_under_credential("shared").await.expect("under"),
        [1]
    );
    let r = s
        .request_supersede("mallory")
        .await
        .expect("request")
        .expect("mallory sent two");
    assert_eq!(r.results, 2);
    let open = s.open_requests().await.expect("open");
    assert_eq!(
        open.iter()
            .map(|o| (o.id, o.kind.clone()))
            .collect::<Vec<_>>(),
        [(r.id, RequestKind::SupersedeCredential("mallory".into()))]
    );
    let superseded = |job_id| SupersededResult {
        job_id,
        request_id: r.id,
        credential: "mallory".into(),
    };
    s.commit(WriteSet {
        superseded: vec![superseded(2), superseded(3)],
        jobs: vec![update(2, StateKind::Ready), update(3, StateKind::Waiting)],
        requests_done: vec![(r.id, "2 superseded".into())],
        ..Default::default()
    })
    .await
    .expect("commit");
    let jobs = |rows: Vec<ResultRecord>| rows.iter().map(|r| r.job_id).collect::<Vec<_>>();
    assert_eq!(
        jobs(s.results(&Filter::default()).await.expect("results")),
        [1]
    );
    assert!(s
        .results_under_credential("mallory")
        .await
        .expect("under")
        .is_empty());
    let st = s.status(now_ms()).await.expect("status");
    assert_eq!(st.superseded_results, 2);
    let creds: Vec<&str> = st.workers.iter().map(|w| w.credential.as_str()).collect();
    assert_eq!(creds, ["shared", "mallory"]);
    // Job 2 runs again under an honest worker; its new result is the job's result.
    s.commit(WriteSet {
        jobs: vec![update(2, StateKind::Done)],
        results: vec![result(2, 0.6, 1)],
        ..Default::default()
    })
    .await
    .expect("commit");
    let rows = s.results(&Filter::default()).await.expect("results");
    assert_eq!(jobs(rows.clone()), [1, 2]);
    assert_eq!(rows[1].result.worker_id, 1);
    assert_eq!(
        s.status(now_ms()).await.expect("status").superseded_results,
        2
    );
}

/// A job to replay carries its scenario, seeds, speed and, once it has one, its stored result.
pub(super) async fn replays_a_job(s: &dyn CampaignStore) {
    let (src, _) = applied(s, 2).await;
    let l = s.load().await.expect("load");
    let j = s.job_for_replay(5).await.expect("job 5");
    assert_eq!(j.sources.content_hash(), src.content_hash());
    let (chain, rung) = l.jobs[4];
    let ch = l.chains[chain as usize];
    assert_eq!(
        (j.record, j.wind_seed, j.road_seed),
        (ch.record, ch.wind_seed, ch.road_seed)
    );
    assert_eq!(
        j.speed_m_s.to_bits(),
        l.speeds[rung as usize].1.m_s.to_bits()
    );
    assert_eq!(j.scenario, l.scenarios[ch.scenario as usize].row);
    assert!(j.stored.is_none());
    s.commit(WriteSet {
        jobs: vec![update(5, StateKind::Done)],
        results: vec![result(5, 1.25, 1)],
        workers: vec![worker(1)],
        ..Default::default()
    })
    .await
    .expect("commit");
    let j = s.job_for_replay(5).await.expect("job 5");
    assert_eq!(j.stored.map(|m| m[3]), Some(max(1.25)));
    assert_eq!(j.stored_deck.map(|m| m[2]), Some(max(1.25 / 4.0)));
    assert!(matches!(
        s.job_for_replay(99).await,
        Err(StoreError::NoSuchJob { id: 99, jobs: 12 })
    ));
}

/// Every job of the matching chains with its state, by scenario, record and speed; the solver version
/// does not filter states.
pub(super) async fn lists_ladder_states(s: &dyn CampaignStore) {
    assert!(s
        .ladder_states(&Filter::default())
        .await
        .expect("states")
        .is_empty());
    applied(s, 2).await;
    s.commit(WriteSet {
        jobs: vec![
            update(1, StateKind::Done),
            update(2, StateKind::Done),
            update(3, StateKind::Skipped),
            update(4, StateKind::Leased),
            update(10, StateKind::Failed),
        ],
        results: vec![result(1, 0.5, 1), result(2, 1.5, 1)],
        workers: vec![worker(1)],
        ..Default::default()
    })
    .await
    .expect("commit");
    let all = s.ladder_states(&Filter::default()).await.expect("states");
    assert_eq!(all.len(), 12);
    let rows: Vec<(u64, i64, u64, f64, StateKind)> = all
        .iter()
        .map(|r| (r.job_id, r.scenario.scenario_id, r.record, r.speed, r.state))
        .collect();
    use StateKind::*;
    assert_eq!(
        rows[..6],
        [
            (1, 1, 0, 20.0, Done),
            (2, 1, 0, 30.0, Done),
            (3, 1, 0, 40.0, Skipped),
            (4, 1, 1, 20.0, Leased),
            (5, 1, 1, 30.0, Waiting),
            (6, 1, 1, 40.0, Waiting),
        ]
    );
    for r in &all {
        assert_eq!(r.speed_unit, "mph");
        assert!((r.speed_kmh - r.speed * 1.609344).abs() < 1e-9, "{r:?}");
    }
    let lane4 = Filter {
        lane: Some(4),
        record: Some(1),
        solver_version: Some("not a version".into()),
        ..Default::default()
    };
    let rows: Vec<(u64, f64, StateKind)> = s
        .ladder_states(&lane4)
        .await
        .expect("states")
        .iter()
        .map(|r| (r.job_id, r.speed, r.state))
        .collect();
    assert_eq!(
        rows,
        [(10, 20.0, Failed), (11, 30.0, Waiting), (12, 40.0, Waiting)]
    );
    let first = &s.ladder_states(&lane4).await.expect("states")[0];
    assert_eq!(
        (first.scenario.beta_deg, first.scenario.lane, first.record),
        (110.0, 4, 1)
    );
}

/// Turns the checks above into `#[tokio::test]`s for one store; `$make` is an async expression giving
/// `(store, guard)`, the guard kept alive for the test (e.g. a temporary directory).
macro_rules! store_test_suite {
    ($name:ident, $make:expr) => {
        mod $name {
            #[allow(unused_imports)]
            use super::*;
            store_test_suite!(@tests $make;
                creates_recognises_and_extends,
                refuses_changes_and_writes_nothing,
                writes_and_reads_back,
                filters_select,
                counts_and_filters_solver_versions,
                requests_round_trip,
                supersedes_a_credentials_results,
                replays_a_job,
                lists_ladder_states,
                statistics_round_trip);
        }
    };
    (@tests $make:expr; $($t:ident),*) => {
        $(
            #[tokio::test]
            async fn $t() {
                let (store, _guard) = $make;
                super::$t(&*store).await;
                store.close().await;
            }
        )*
    };
}

store_test_suite!(sqlite, {
    let dir = tempfile::tempdir().expect("temp dir");
    let s = SqliteStore::open_coordinator(&dir.path().join("t.wvbi.sqlite"))
        .await
        .expect("open");
    (Box::new(s) as Box<dyn CampaignStore>, Some(dir))
});

store_test_suite!(memory, {
    (
        Box::new(MemoryStore::new()) as Box<dyn CampaignStore>,
        None::<tempfile::TempDir>,
    )
});

/// Stored bootstrap curves come back bit for bit, by filter, replaced per scenario and removed; one of
/// an unknown scenario is refused with nothing written.
pub(super) async fn statistics_round_trip(s: &dyn CampaignStore) {
    use wvbi_core::stats::{bootstrap, BootstrapOptions};
    applied(s, 2).await;
    assert!(s
        .statistics(&Filter::default())
        .await
        .expect("statistics")
        .is_empty());
    let curve = |id: i64, vc: &[f64]| {
        let c = bootstrap(vc, 100 + id as u64, &BootstrapOptions::default()).expect("bootstrap");
        ScenarioStatistics::new(id, vc, &c, 1_000 + id).expect("a full curve")
    };
    // Scenario 1 (Lane 1): unsafe at every speed (no Ŵ95); scenario 2 (Lane 4): a spread sample.
    let one = curve(1, &[0.0, 0.0]);
    let two = curve(2, &[64.37376, 48.28032, 64.37376]);
    assert!(one.points.iter().all(|p| p.w95_normalised.is_none()));
    s.commit_statistics(&[one.clone(), two.clone()], &[])
        .await
        .expect("commit");
    let bits = |v: &[ScenarioStatistics]| {
        v.iter()
            .map(|x| {
                (
                    x.scenario_id,
                    x.fingerprint.clone(),
                    ScenarioStatistics::encode_points(&x.points),
                    x.computed_ms,
                )
            })
            .collect::<Vec<_>>()
    };
    let all = s.statistics(&Filter::default()).await.expect("statistics");
    assert_eq!(bits(&all), bits(&[one.clone(), two.clone()]));
    assert_eq!(all, [one, two.clone()]);
    let lane4 = Filter {
        lane: Some(4),
        record: Some(7),
        ..Default::default()
    };
    assert_eq!(s.statistics(&lane4).await.expect("statistics"), [two]);
    // A new sample replaces the scenario's curve; removing leaves the others.
    let two_b = curve(2, &[64.37376, 48.28032, 64.37376, 32.18688]);
    s.commit_statistics(std::slice::from_ref(&two_b), &[1])
        .await
        .expect("commit");
    let only = s.statistics(&Filter::default()).await.expect("statistics");
    assert_eq!(only, std::slice::from_ref(&two_b));
    assert!(s
        .commit_statistics(&[curve(3, &[1.0])], &[2])
        .await
        .is_err());
    assert_eq!(
        s.statistics(&Filter::default()).await.expect("statistics"),
        [two_b]
    );
}

/// `SqliteStore::verify` finds a sound database sound and names each broken invariant.
#[tokio::test]
async fn verify_finds_a_sound_database_sound_and_names_each_broken_invariant() {
    let dir = tempfile::tempdir().expect("temp dir");
    let s = SqliteStore::open_coordinator(&dir.path().join("v.wvbi.sqlite"))
        .await
        .expect("open");
    applied(&s, 2).await;
    let mut w = WriteSet {
        workers: vec![worker(1)],
        ..Default::default()
    };
    w.jobs.push(update(4, StateKind::Done));
    w.results.push(result(4, 0.75, 1));
    s.commit(w).await.expect("commit");
    let v = s.verify().await.expect("verify");
    assert_eq!(v.integrity_check, ["ok"]);
    assert_eq!(v.problems(), Vec::<String>::new());
    assert_eq!((v.results, v.critical_speeds), (1, 0));
    assert!(v.jobs > 5, "{v:?}");

    // Job 4 back to ready with its result kept, job 5 done without one, and a V_c for chain 1 whose
    // jobs all wait.
    for sql in [
        "UPDATE jobs SET state = 'ready' WHERE id = 4",
        "UPDATE jobs SET state = 'done' WHERE id = 5",
    ] {
        sqlx::query(sql).execute(s.pool()).await.expect(sql);
    }
    let w = WriteSet {
        critical: vec![CriticalRow {
            chain_id: 1,
            value: Some(CriticalValue {
                m_s: 8.9408,
                kmh: 32.18688,
                speed: Some(20.0),
                censored: false,
                first_accident_kmh: Some(48.28032),
                governing: Some(Governing::Overturning),
            }),
        }],
        ..Default::default()
    };
    s.commit(w).await.expect("commit");
    let v = s.verify().await.expect("verify");
    assert_eq!(
        (
            v.done_without_result,
            v.result_of_unfinished_job,
            v.vc_of_undecided_chain,
            v.foreign_key_violations
        ),
        (1, 1, 1, 0),
        "{v:?}"
    );
    assert_eq!(
        v.problems(),
        [
            "1 job is marked done but has no result",
            "1 result belongs to a job not marked done",
            "1 critical speed belongs to a chain with jobs still to run (the next start of the \
             coordinator clears it)",
        ]
    );
    s.close().await;
}
