//! The SQLite store's two large reads: everything a coordinator needs to resume ([`load`]) and where a
//! campaign stands ([`status`]).

use std::collections::HashMap;

use futures_util::TryStreamExt;
use sqlx::Row;

use super::*;

fn not_dense(what: &str, id: i64, i: usize) -> StoreError {
    StoreError::Corrupt(format!(
        "{what} ids are not dense (id {id} at position {i})"
    ))
}

async fn scenarios(s: &SqliteStore) -> Result<Vec<StoredScenario>, StoreError> {
    let rows = sqlx::query(
        "SELECT id, beta_deg, lane, u3s_m_s, vehicle, wind_group_mdeg, mirrored, track_mm, records \
         FROM scenarios ORDER BY id",
    )
    .fetch_all(s.pool())
    .await?;
    let mut out = Vec::new();
    for (i, r) in rows.iter().enumerate() {
        let id: i64 = r.get(0);
        if id != i as i64 + 1 {
            return Err(not_dense("scenario", id, i));
        }
        out.push(StoredScenario {
            id,
            row: super::sqlite::scenario_row(r, 1),
            records: r.get::<i64, _>(8) as u64,
        });
    }
    Ok(out)
}

async fn chains(s: &SqliteStore) -> Result<Vec<ChainRow>, StoreError> {
    let mut chains = Vec::new();
    let mut rows = sqlx::query_as::<_, (i64, i64, i64, i64, i64)>(
        "SELECT id, scenario_id, record, wind_seed, road_seed FROM chains ORDER BY id",
    )
    .fetch(s.pool());
    while let Some((id, sc, r, ws, rs)) = rows.try_next().await? {
        let i = chains.len();
        if id != i as i64 + 1 {
            return Err(not_dense("chain", id, i));
        }
        chains.push(ChainRow {
            scenario: (sc - 1) as u32,
            record: r as u64,
            wind_seed: ws as u64,
            road_seed: rs as u64,
        });
    }
    Ok(chains)
}

/// Jobs by id − 1 as (chain index, rung), with their stored states.
async fn jobs(
    s: &SqliteStore,
    rung: &HashMap<i64, u16>,
) -> Result<(Vec<(u32, u16)>, Vec<StateKind>), StoreError> {
    let n_jobs: i64 = sqlx::query_scalar("SELECT count(*) FROM jobs")
        .fetch_one(s.pool())
        .await?;
    let mut jobs = Vec::with_capacity(n_jobs as usize);
    let mut job_states = Vec::with_capacity(n_jobs as usize);
    let mut rows = sqlx::query_as::<_, (i64, i64, i64, String)>(
        "SELECT id, chain_id, speed_id, state FROM jobs ORDER BY id",
    )
    .fetch(s.pool());
    while let Some((id, chain, speed, state)) = rows.try_next().await? {
        let i = jobs.len();
        if id != i as i64 + 1 {
            return Err(not_dense("job", id, i));
        }
        let Some(&r) = rung.get(&speed) else {
            return Err(StoreError::Corrupt(format!(
                "job {id} refers to speed {speed}, which does not exist"
            )));
        };
        jobs.push(((chain - 1) as u32, r));
        job_states.push(StateKind::try_from(state.as_str())?);
    }
    Ok((jobs, job_states))
}

/// Everything the coordinator needs to resume.
pub(super) async fn load(s: &SqliteStore) -> Result<Loaded, StoreError> {
    let Some((hash, sources)) = s.latest_spec().await? else {
        return Err(StoreError::NoCampaign);
    };
    let scenarios = scenarios(s).await?;
    let chains = chains(s).await?;
    let rows: Vec<(i64, f64, String, f64, f64)> =
        sqlx::query_as("SELECT id, value, unit, m_s, kmh FROM speeds ORDER BY value")
            .fetch_all(s.pool())
            .await?;
    let unit = rows.first().map(|r| r.2.clone()).unwrap_or_default();
    let speeds: Vec<(i64, SpeedRow)> = rows
        .into_iter()
        .map(|(id, value, _, m_s, kmh)| (id, SpeedRow { value, m_s, kmh }))
        .collect();
    let rung: HashMap<i64, u16> = speeds
        .iter()
        .enumerate()
        .map(|(i, (id, _))| (*id, i as u16))
        .collect();
    let (jobs, job_states) = jobs(s, &rung).await?;
    let mut critical = HashMap::new();
    {
        let mut rows = sqlx::query_as::<_, (i64, f64, bool, Option<String>)>(
            "SELECT chain_id, vc_m_s, censored, governing FROM critical_speeds",
        )
        .fetch(s.pool());
        while let Some((chain, v, censored, mode)) = rows.try_next().await? {
            let mode = mode.as_deref().map(Governing::parse).transpose()?;
            critical.insert((chain - 1) as u32, (v, censored, mode));
        }
    }
    let rows = sqlx::query(
        "SELECT j.id, j.state, j.attempts, j.last_error, r.eta_g, r.deck_eta_g, r.governing, r.deck_governing, j.lease_owner FROM jobs j \
         LEFT JOIN results r ON r.job_id = j.id WHERE j.attempts > 0 OR j.lease_owner IS NOT NULL OR j.state IN ('done', 'failed')",
    )
    .fetch_all(s.pool())
    .await?;
    let known = rows
        .iter()
        .map(|r| {
            Ok(KnownJob {
                id: r.get::<i64, _>(0) as u64,
                status: StateKind::try_from(r.get::<String, _>(1).as_str())?,
                attempts: r.get::<i64, _>(2) as u32,
                last_error: r.get(3),
                eta_g: r.get(4),
                deck_eta_g: r.get(5),
                governing: r
                    .get::<Option<String>, _>(6)
                    .as_deref()
                    .map(Governing::parse)
                    .transpose()?,
                deck_governing: r
                    .get::<Option<String>, _>(7)
                    .as_deref()
                    .map(Governing::parse)
                    .transpose()?,
                lease_owner: r.get::<Option<i64>, _>(8).map(|o| o as u64),
            })
        })
        .collect::<Result<Vec<_>, StoreError>>()?;
    let workers = sqlx::query_as::<_, (i64, String, String)>(
        "SELECT id, instance_id, credential FROM workers WHERE instance_id IS NOT NULL ORDER BY id",
    )
    .fetch_all(s.pool())
    .await?
    .into_iter()
    .map(|(id, instance_id, credential)| KnownWorker {
        id: id as u64,
        instance_id,
        credential,
    })
    .collect();
    let max_worker_id: i64 = sqlx::query_scalar("SELECT coalesce(max(id), 0) FROM workers")
        .fetch_one(s.pool())
        .await?;
    Ok(Loaded {
        sources,
        hash,
        scenarios,
        chains,
        speeds,
        unit,
        jobs,
        job_states,
        critical,
        known,
        max_worker_id: max_worker_id as u64,
        workers,
    })
}

/// Where the campaign stands at `now`.
pub(super) async fn status(s: &SqliteStore, now: i64) -> Result<Status, StoreError> {
    let jobs = s.state_counts().await?;
    let (campaign, hash): (String, String) =
        sqlx::query_as("SELECT name, hash FROM campaign_specs ORDER BY version DESC LIMIT 1")
            .fetch_optional(s.pool())
            .await?
            .ok_or(StoreError::NoCampaign)?;
    let recent: i64 = sqlx::query_scalar("SELECT count(*) FROM results WHERE reported_ms >= ?")
        .bind(now - 60_000)
        .fetch_one(s.pool())
        .await?;
    let rate = recent as f64 / 60.0;
    let rows = sqlx::query(
        "SELECT s.id, s.beta_deg, s.lane, s.u3s_m_s, s.vehicle, s.records, \
           (SELECT count(*) FROM critical_speeds v JOIN chains c ON c.id = v.chain_id WHERE c.scenario_id = s.id), \
           (SELECT count(*) FROM jobs j JOIN chains c ON c.id = j.chain_id WHERE c.scenario_id = s.id AND j.state = 'done'), \
           (SELECT count(*) FROM jobs j JOIN chains c ON c.id = j.chain_id WHERE c.scenario_id = s.id AND j.state IN ('waiting','ready','leased')), \
           (SELECT count(*) FROM jobs j JOIN chains c ON c.id = j.chain_id WHERE c.scenario_id = s.id AND j.state = 'failed'), \
           a.released, a.evaluated, a.mean_vc_kmh, a.w95_normalised, a.need, a.target_w95, a.max_records, a.stage, \
           (SELECT count(*) FROM speeds) \
         FROM scenarios s LEFT JOIN adaptive_scenarios a ON a.scenario_id = s.id ORDER BY s.id",
    )
    .fetch_all(s.pool())
    .await?;
    let scenarios = rows
        .iter()
        .map(|r| ScenarioStatus {
            id: r.get(0),
            beta_deg: r.get(1),
            lane: r.get::<i64, _>(2) as u32,
            u3s_m_s: r.get(3),
            vehicle: r.get(4),
            records: r.get::<i64, _>(5) as u64,
            records_decided: r.get::<i64, _>(6) as u64,
            jobs_done: r.get::<i64, _>(7) as u64,
            jobs_open: r.get::<i64, _>(8) as u64,
            jobs_failed: r.get::<i64, _>(9) as u64,
            adaptive: r.get::<Option<i64>, _>(10).map(|released| AdaptiveRow {
                scenario_id: r.get(0),
                released: released as u64,
                evaluated: r.get::<i64, _>(11) as u64,
                mean_vc_kmh: r.get(12),
                w95_normalised: r.get(13),
                need: r.get::<Option<i64>, _>(14).map(|n| n as u64),
                target_w95: r.get(15),
                max_records: r.get::<i64, _>(16) as u64,
                stage: r.get(17),
            }),
            jobs_held: r.get::<Option<i64>, _>(10).map_or(0, |released| {
                let records = r.get::<i64, _>(5);
                (records - released).max(0) as u64 * r.get::<i64, _>(18) as u64
            }),
        })
        .collect();
    let rows = sqlx::query(
        "SELECT id, name, hostname, threads, solver_version, last_seen_ms, results, credential FROM workers \
         ORDER BY id",
    )
    .fetch_all(s.pool())
    .await?;
    let workers = rows
        .iter()
        .map(|r| WorkerStatus {
            id: r.get::<i64, _>(0) as u64,
            name: r.get(1),
            hostname: r.get(2),
            threads: r.get::<i64, _>(3) as u32,
            solver_version: r.get(4),
            last_seen_s_ago: (now - r.get::<i64, _>(5)) as f64 / 1000.0,
            results: r.get::<i64, _>(6) as u64,
            credential: r.get(7),
        })
        .collect();
    let versions = s.solver_versions().await?;
    let superseded: i64 = sqlx::query_scalar("SELECT count(*) FROM superseded_results")
        .fetch_one(s.pool())
        .await?;
    let mut status = Status::new(campaign, hash, jobs, rate, scenarios, workers, versions);
    status.superseded_results = superseded as u64;
    Ok(status)
}
