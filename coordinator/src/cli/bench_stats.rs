//! `wvbi bench stats`: the cost of the bootstrap tables of paper §4.1 (Eq. 7, Table 2; docs/physics.md
//! §8) at the paper's full size, and of `wvbi results --stats` on a finished campaign database.
//!
//! The campaign is the embedded `examples/paper.toml` (120 scenarios × 100 records, 13 speeds) with
//! synthetic ladders instead of simulations: each record's V_c is drawn deterministically from a
//! normal distribution around 90 km/h and put on the ladder (a draw below the lowest speed is V_c = 0,
//! one above the top speed is censored there), and three scenarios are unsafe at every speed.
//!
//! (a) the rows of `--stats` (B = 1000, N_r = 1 … 100, fits, records needed; no figures) computed from
//! those samples in memory on one thread; (b) a finished SQLite store of that campaign (jobs done or
//! skipped, results, V_c) whose curves a coordinator stores when it starts and stops, then
//! `wvbi results --stats` as the command runs it — open the database, read, build the rows, render the
//! table — from the stored curves, and for comparison with every curve computed now.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use rand::RngCore;
use wvbi_coordinator::service::{self, CoordinatorBuilder};
use wvbi_coordinator::store::{
    self, CampaignStore, CriticalRecord, CriticalRow, CriticalValue, Filter, Governing, JobUpdate,
    Loaded, ResultRow, ScenarioKey, SpeedRow, StateKind, StoredMax, WorkerRow, WriteSet,
};
use wvbi_core::stats::RecordsRule;
use wvbi_core::CampaignSources;

use super::output::{render, Format};
use super::stats::{StatsOptions, StatsTable};

/// The seed of the synthetic V_c draws.
const SYNTHETIC_SEED: u64 = 0x5747_4249_5354_4154;

/// Where a synthetic ladder ends.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Ladder {
    /// The lowest speed fails: V_c = 0.
    Zero,
    /// V_c is rung k; rung k + 1 fails.
    Rung(usize),
    /// No speed fails: V_c is the top speed, censored.
    Censored,
}

/// The synthetic ladder of record `record` of scenario index `scenario` on `speeds` (ascending).
fn synthetic(scenario: usize, record: u64, speeds: &[SpeedRow]) -> Ladder {
    // Three scenarios unsafe at every speed.
    if scenario % 40 == 39 {
        return Ladder::Zero;
    }
    const SCALE: f64 = 1.0 / (1u64 << 53) as f64;
    let mut rng = wvbi_core::seeds::stream(SYNTHETIC_SEED, ((scenario as u64) << 32) | record);
    let mut u = || ((rng.next_u64() >> 11) as f64 + 0.5) * SCALE;
    let (a, b) = (u(), u());
    let z = (-2.0 * a.ln()).sqrt() * (2.0 * std::f64::consts::PI * b).cos();
    let v = 90.0 + 20.0 * z;
    match speeds.iter().rposition(|s| s.kmh <= v) {
        None => Ladder::Zero,
        Some(k) if k + 1 == speeds.len() => Ladder::Censored,
        Some(k) => Ladder::Rung(k),
    }
}

/// V_c of a ladder, as the coordinator stores it.
fn critical_value(l: Ladder, speeds: &[SpeedRow]) -> CriticalValue {
    match l {
        Ladder::Zero => CriticalValue {
            m_s: 0.0,
            kmh: 0.0,
            speed: Some(0.0),
            censored: false,
            first_accident_kmh: speeds.first().map(|s| s.kmh),
            governing: Some(Governing::Yawing),
        },
        Ladder::Rung(k) => CriticalValue {
            m_s: speeds[k].m_s,
            kmh: speeds[k].kmh,
            speed: Some(speeds[k].value),
            censored: false,
            first_accident_kmh: speeds.get(k + 1).map(|s| s.kmh),
            governing: Some(Governing::Yawing),
        },
        Ladder::Censored => {
            let top = speeds[speeds.len() - 1];
            CriticalValue {
                m_s: top.m_s,
                kmh: top.kmh,
                speed: Some(top.value),
                censored: true,
                first_accident_kmh: None,
                governing: None,
            }
        }
    }
}

/// η_G of rung `rung` of a ladder, `None` when the rung is skipped.
fn rung_eta(l: Ladder, rung: usize) -> Option<f64> {
    let first_accident = match l {
        Ladder::Zero => 0,
        Ladder::Rung(k) => k + 1,
        Ladder::Censored => usize::MAX,
    };
    match rung.cmp(&first_accident) {
        std::cmp::Ordering::Less => Some(0.5),
        std::cmp::Ordering::Equal => Some(1.25),
        std::cmp::Ordering::Greater => None,
    }
}

fn result_row(job_id: u64, eta_g: f64, wind_seed: u64, road_seed: u64) -> ResultRow {
    let m = Some(StoredMax {
        value: eta_g,
        t_s: 40.0,
        x_m: 350.0,
    });
    ResultRow {
        job_id,
        attempt: 1,
        eta: [m; 4],
        governing: Some(Governing::Overturning),
        deck_eta: [m; 4],
        deck_governing: Some(Governing::Overturning),
        steps: 10_000,
        solver_version: wvbi_core::SOLVER_VERSION.into(),
        worker_id: 1,
        wall_time_ms: 20,
        wind_seed,
        road_seed,
    }
}

/// The decided V_c of the synthetic campaign, as `critical_speeds` returns them (scenario, record).
fn synthetic_records(ex: &store::Expanded) -> Vec<CriticalRecord> {
    let mut out = Vec::new();
    for (i, row) in ex.scenarios.iter().enumerate() {
        let key = ScenarioKey::new(i as i64 + 1, row);
        for r in 0..ex.records {
            out.push(CriticalRecord {
                scenario: key.clone(),
                record: r,
                value: critical_value(synthetic(i, r, &ex.speeds), &ex.speeds),
            });
        }
    }
    out
}

/// Writes the synthetic campaign's finished ladders into `store`: (jobs, results) written.
async fn write_ladders(store: &dyn CampaignStore, l: &Loaded) -> Result<(usize, usize)> {
    let speeds: Vec<SpeedRow> = l.speeds.iter().map(|s| s.1).collect();
    let ladders: Vec<Ladder> = l
        .chains
        .iter()
        .map(|c| synthetic(c.scenario as usize, c.record, &speeds))
        .collect();
    let mut commits = Vec::new();
    let mut w = WriteSet {
        workers: vec![WorkerRow {
            id: 1,
            name: "bench".into(),
            hostname: "localhost".into(),
            threads: 1,
            cache_mb: 0,
            solver_version: wvbi_core::SOLVER_VERSION.into(),
            cpu_features: String::new(),
            instance_id: None,
            credential: "shared".into(),
        }],
        ..Default::default()
    };
    let (mut jobs, mut results) = (0, 0);
    for (i, &(chain, rung)) in l.jobs.iter().enumerate() {
        let id = i as u64 + 1;
        let c = &l.chains[chain as usize];
        let eta = rung_eta(ladders[chain as usize], rung as usize);
        w.jobs.push(JobUpdate {
            id,
            status: if eta.is_some() {
                StateKind::Done
            } else {
                StateKind::Skipped
            },
            attempts: Some(u32::from(eta.is_some())),
            owner: None,
            deadline_ms: None,
            error: None,
        });
        if let Some(e) = eta {
            w.results.push(result_row(id, e, c.wind_seed, c.road_seed));
        }
        if w.jobs.len() >= 20_000 {
            jobs += w.jobs.len();
            results += w.results.len();
            commits.push(store.commit_queued(std::mem::take(&mut w)));
        }
    }
    w.critical = ladders
        .iter()
        .enumerate()
        .map(|(c, &ladder)| CriticalRow {
            chain_id: c as u64 + 1,
            value: Some(critical_value(ladder, &speeds)),
        })
        .collect();
    jobs += w.jobs.len();
    results += w.results.len();
    commits.push(store.commit_queued(w));
    for c in commits {
        c.await?;
    }
    Ok((jobs, results))
}

/// `wvbi results --stats` as the command runs it, from opening the database to the rendered table;
/// `stored`: with the coordinator's stored curves, else every curve computed now.
async fn query(db: &Path, o: StatsOptions, stored: bool) -> Result<(StatsTable, String)> {
    let store = super::db::open(db).await?;
    let table = if stored {
        super::results::stats_answer(&store, db, &Filter::default(), o).await?
    } else {
        let campaign = super::results::stored_campaign(&store)
            .await?
            .context("no campaign stored")?;
        let vc = store.critical_speeds(&Filter::default()).await?;
        super::stats::stats_rows_using(&vc, campaign.spec.seed, o, &[])?
    };
    let mut out = render(&table.columns, &table.rows, Format::Table);
    out.push_str(&super::stats::method_line_with(o, table.sources));
    store.close().await;
    Ok((table, out))
}

/// Median, min and max.
fn spread(mut v: Vec<f64>) -> (f64, f64, f64) {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        return (f64::NAN, f64::NAN, f64::NAN);
    }
    let med = if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    };
    (med, v[0], v[n - 1])
}

/// Writes the synthetic finished paper campaign into the new database `db` (its V_c are `records`,
/// checked) and lets a coordinator start and stop on it, so its statistics keeper stores the curves.
/// Returns the jobs and results written and the seconds the two steps took.
pub(super) async fn paper_database(
    db: &Path,
    records: &[CriticalRecord],
) -> Result<(usize, usize, f64, f64)> {
    let src = CampaignSources::embedded_paper();
    let campaign = src.build()?;
    let ex = store::expand(&campaign)?;
    let t = Instant::now();
    let store = Arc::new(store::SqliteStore::open_coordinator(db).await?);
    let loaded = service::prepare(&*store, &src, &campaign, false)
        .await?
        .loaded;
    let (jobs, results) = write_ladders(&*store, &loaded).await?;
    let build_s = t.elapsed().as_secs_f64();
    if store.critical_speeds(&Filter::default()).await? != records {
        bail!("the store's V_c are not the synthetic ones");
    }
    let t = Instant::now();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
    let running = CoordinatorBuilder::new(
        store.clone(),
        store.load().await?,
        service::policy_of(&campaign),
    )
    .start(listener)
    .await?;
    running.stop().await?;
    let fill_s = t.elapsed().as_secs_f64();
    let stored_curves = store.statistics(&Filter::default()).await?.len();
    store.close().await;
    if stored_curves != ex.scenarios.len() {
        bail!(
            "the coordinator stored {stored_curves} curves for {} scenarios",
            ex.scenarios.len()
        );
    }
    Ok((jobs, results, build_s, fill_s))
}

/// The synthetic V_c of the embedded paper campaign (see the module's opening).
pub(super) fn paper_records() -> Result<Vec<CriticalRecord>> {
    let campaign = CampaignSources::embedded_paper().build()?;
    Ok(synthetic_records(&store::expand(&campaign)?))
}

/// `wvbi bench stats`: `repeats` runs of each timing (the median is reported); `keep_db`: build the
/// database there (a new file) and leave it.
pub fn bench_stats(repeats: usize, keep_db: Option<PathBuf>, json: bool) -> Result<()> {
    let src = CampaignSources::embedded_paper();
    let campaign = src.build()?;
    let ex = store::expand(&campaign)?;
    let o = StatsOptions {
        replicates: service::statistics::REPLICATES,
        target_w95: wvbi_core::stats::DEFAULT_TARGET_WIDTH,
        rule: RecordsRule::Eq9,
        curve: false,
    };
    let seed = campaign.spec.seed;

    // (a) The tables in memory, on one thread.
    let records = synthetic_records(&ex);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
    let mut tables = Vec::new();
    let mut reference = None;
    for _ in 0..repeats {
        let t = Instant::now();
        let rows = pool.install(|| super::stats::stats_rows(&records, seed, o))?;
        tables.push(t.elapsed().as_secs_f64());
        reference = Some(rows);
    }
    let reference = reference.context("no repeat")?;
    let (tables_s, tables_min, tables_max) = spread(tables);

    // (b) A finished store.
    let dir = tempfile::tempdir()?;
    let db = match keep_db {
        Some(p) if p.exists() => bail!("{}: exists; give a new file", p.display()),
        Some(p) => p,
        None => dir.path().join("paper.wvbi.sqlite"),
    };
    let rt = super::db::runtime()?;
    let (jobs, results, build_s, fill_s) = rt.block_on(paper_database(&db, &records))?;
    // paper_database checks that the coordinator stored one curve per scenario.
    let stored_curves = ex.scenarios.len();
    let (mut from_store, mut now) = (Vec::new(), Vec::new());
    let mut outputs = Vec::new();
    for _ in 0..repeats {
        for (stored, times) in [(true, &mut from_store), (false, &mut now)] {
            let t = Instant::now();
            let (table, text) = rt.block_on(query(&db, o, stored))?;
            times.push(t.elapsed().as_secs_f64());
            if table.rows != reference.1 || table.columns != reference.0 {
                bail!("the rows of the database query differ from those computed in memory");
            }
            outputs.push((stored, table.sources, text));
        }
    }
    let (store_s, store_min, store_max) = spread(from_store);
    let (now_s, now_min, now_max) = spread(now);
    let sources = outputs
        .iter()
        .find(|x| x.0)
        .map(|x| x.1)
        .unwrap_or_default();
    let censored = records.iter().filter(|r| r.value.censored).count();
    let zeros = records.iter().filter(|r| r.value.kmh == 0.0).count();
    let threads = rayon::current_num_threads();
    let out = serde_json::json!({
        "scenarios": ex.scenarios.len(),
        "records": ex.records,
        "replicates": o.replicates,
        "censored_records": censored,
        "zero_records": zeros,
        "repeats": repeats,
        "tables_one_thread_s": tables_s,
        "tables_one_thread_min_s": tables_min,
        "tables_one_thread_max_s": tables_max,
        "results_stats_stored_ms": store_s * 1e3,
        "results_stats_stored_min_ms": store_min * 1e3,
        "results_stats_stored_max_ms": store_max * 1e3,
        "results_stats_stored_curves": sources.stored,
        "results_stats_computed_ms": now_s * 1e3,
        "results_stats_computed_min_ms": now_min * 1e3,
        "results_stats_computed_max_ms": now_max * 1e3,
        "results_stats_computed_threads": threads,
        "store_jobs": jobs,
        "store_results": results,
        "store_build_s": build_s,
        "coordinator_fill_s": fill_s,
    });
    if json {
        outln!("{out}");
        return Ok(());
    }
    outln!(
        "wvbi bench stats — Table 2 of a synthetic campaign of the paper's size: {} scenarios × {} records \
         ({censored} V_c censored at the top, {zeros} zero), B = {}, N_r = 1…{}",
        ex.scenarios.len(),
        ex.records,
        o.replicates,
        ex.records
    );
    outln!(
        "  bootstrap tables in memory, one thread           {:>8.3} s   ({:.3}–{:.3}; issue target: ≤ 2 s)",
        tables_s,
        tables_min,
        tables_max
    );
    outln!(
        "  results --stats from the stored curves ({:>3}/{})  {:>8.1} ms  ({:.1}–{:.1}; issue target: ≤ 200 ms)",
        sources.stored,
        ex.scenarios.len(),
        store_s * 1e3,
        store_min * 1e3,
        store_max * 1e3
    );
    outln!(
        "  results --stats computing every curve, {} thread{}  {:>8.1} ms  ({:.1}–{:.1})",
        threads,
        if threads == 1 { " " } else { "s" },
        now_s * 1e3,
        now_min * 1e3,
        now_max * 1e3
    );
    outln!(
        "  medians of {repeats} runs (min–max); `results --stats` timed from opening the database to the \
         rendered table; the rows of all three are the same (checked); this machine's speed varies \
         with load"
    );
    outln!(
        "  (not timed above) store of {jobs} jobs and {results} results built in {build_s:.1} s; a \
         coordinator's start and stop stored the {stored_curves} curves in {fill_s:.2} s"
    );
    Ok(())
}
