//! The campaign store: SQLite in WAL mode through sqlx (DESIGN.md §3), schema by `migrations/`, applied
//! at start-up and refused if an applied migration changed. Queries are checked at run time (no
//! `query!` macros), so a fresh clone builds with no database. The schema is documented for users in
//! `docs/store.md`.
//!
//! Durability: `journal_mode = WAL`, `synchronous = NORMAL`: a committed transaction survives a crash of
//! the process (`kill -9`); the coordinator answers a worker only after the transaction holding its
//! report committed. Writes go through one connection in [`Writer`], which commits whatever has queued
//! up in one transaction (group commit), so that many small reports cost one commit.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{bail, Context, Result};
use futures_util::TryStreamExt;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{ConnectOptions, Connection, QueryBuilder, Row, SqliteConnection, SqlitePool};
use tokio::sync::{mpsc, oneshot};
use wvbi_core::config::matrix::MatrixSpec;
use wvbi_core::config::{Campaign, CampaignSources};
use wvbi_core::seeds::{milli, road_record_seed, wind_record_seed};
use wvbi_core::wind::WindGroup;

/// The embedded migrations (`migrations/` at the workspace root).
pub static MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("../migrations");

/// Milliseconds since the Unix epoch.
pub fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as i64)
        .unwrap_or(0)
}

/// The default database of a campaign: `<name>.wvbi.sqlite` in the current directory.
pub fn default_db(campaign_name: &str) -> PathBuf {
    let safe: String = campaign_name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.' {
                c
            } else {
                '_'
            }
        })
        .collect();
    PathBuf::from(format!("{safe}.wvbi.sqlite"))
}

/// Connection options. `cache_kib`: SQLite's page cache per connection.
fn options(path: &Path, create: bool, cache_kib: u32) -> SqliteConnectOptions {
    SqliteConnectOptions::new()
        .filename(path)
        .create_if_missing(create)
        .journal_mode(SqliteJournalMode::Wal)
        .synchronous(SqliteSynchronous::Normal)
        .busy_timeout(Duration::from_secs(30))
        .foreign_keys(true)
        .pragma("cache_size", format!("-{cache_kib}"))
        // Checkpoint the WAL every ~16 MiB rather than 4 MiB: job rows updated twice (leased, then
        // done) between checkpoints are copied into the database once.
        .pragma("wal_autocheckpoint", "4000")
        .log_statements(log::LevelFilter::Off)
}

/// Opens a store, applying the migrations. `create`: make the file if it does not exist.
pub async fn open(path: &Path, create: bool) -> Result<SqlitePool> {
    if !create && !path.exists() {
        bail!(
            "{}: no such database (run `wvbi run` or `wvbi serve` on a campaign first, or give --db)",
            path.display()
        );
    }
    let pool = SqlitePoolOptions::new()
        .max_connections(2)
        .connect_with(options(path, create, 1024))
        .await
        .with_context(|| format!("{}: cannot open the database", path.display()))?;
    MIGRATOR.run(&pool).await.with_context(|| {
        format!(
            "{}: the database's schema does not match this wvbi's migrations",
            path.display()
        )
    })?;
    Ok(pool)
}

/// Takes the coordinator's exclusive lock on a database: an OS lock on `<db>.lock`, released when the
/// process ends however it ends, so that two coordinators never serve the same campaign at once.
pub fn lock(db: &Path) -> Result<std::fs::File> {
    let path = PathBuf::from(format!("{}.lock", db.display()));
    let f = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .with_context(|| format!("{}: cannot open", path.display()))?;
    match f.try_lock() {
        Ok(()) => Ok(f),
        Err(std::fs::TryLockError::WouldBlock) => bail!(
            "{}: another coordinator (`wvbi run` or `wvbi serve`) is running on this database",
            db.display()
        ),
        Err(std::fs::TryLockError::Error(e)) => {
            Err(e).with_context(|| format!("{}: cannot lock", path.display()))
        }
    }
}

/// Opens a second connection for the writer.
pub async fn writer_connection(path: &Path) -> Result<SqliteConnection> {
    SqliteConnection::connect_with(&options(path, false, 1024))
        .await
        .with_context(|| format!("{}: cannot open the database", path.display()))
}

/// A scenario as expanded from the campaign (one cell of the matrix).
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioRow {
    pub beta_deg: f64,
    pub lane: u32,
    pub u3s: f64,
    pub vehicle: String,
    pub wind_group_mdeg: i64,
    pub mirrored: bool,
    pub track_mm: i64,
}

/// A rung of the speed ladder.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpeedRow {
    pub value: f64,
    pub m_s: f64,
    pub kmh: f64,
}

fn unit_name(m: &MatrixSpec) -> &'static str {
    match m.speeds.unit {
        wvbi_core::config::matrix::SpeedUnit::Mph => "mph",
        wvbi_core::config::matrix::SpeedUnit::Kmh => "kmh",
        wvbi_core::config::matrix::SpeedUnit::MS => "m_s",
    }
}

/// The scenarios and speeds of a campaign's matrix, in expansion order.
pub fn expand(c: &Campaign) -> Result<(Vec<ScenarioRow>, Vec<SpeedRow>, u64, &'static str)> {
    let Some(m) = &c.spec.matrix else {
        bail!(
            "{}: the campaign has no [matrix]; `wvbi run` and `wvbi serve` need one",
            c.spec.name
        );
    };
    let mut out = Vec::new();
    for s in wvbi_core::plan::scenarios(c) {
        let g = WindGroup::of(s.beta_deg, &c.spec.wind);
        let v = c.vehicle(&s.vehicle)?;
        out.push(ScenarioRow {
            beta_deg: s.beta_deg,
            lane: s.lane,
            u3s: s.u3s,
            wind_group_mdeg: milli(g.angle_deg),
            mirrored: g.mirrored,
            track_mm: milli(v.model.track_distance),
            vehicle: s.vehicle,
        });
    }
    use crate::scheduler::{MAX_RECORDS, MAX_SCENARIOS, MAX_SPEEDS};
    if out.len() >= MAX_SCENARIOS
        || m.speeds.values().len() >= MAX_SPEEDS
        || m.records >= MAX_RECORDS
    {
        bail!(
            "{}: [matrix] is too large: {} scenarios, {} speeds, {} records (allowed: fewer than {MAX_SCENARIOS}, \
             {MAX_SPEEDS} and {MAX_RECORDS})",
            c.spec.name,
            out.len(),
            m.speeds.values().len(),
            m.records
        );
    }
    let speeds = m
        .speeds
        .values()
        .into_iter()
        .zip(m.speeds.values_m_s())
        .map(|(value, m_s)| SpeedRow {
            value,
            m_s,
            kmh: m_s * 3.6,
        })
        .collect();
    Ok((out, speeds, m.records, unit_name(m)))
}

/// What applying a campaign to a store did.
#[derive(Debug, Clone, PartialEq)]
pub enum Applied {
    Created,
    Unchanged,
    /// The campaign was extended; the list says how.
    Extended(Vec<String>),
}

fn toml_diff(path: &str, a: &toml::Value, b: &toml::Value, out: &mut Vec<String>) {
    match (a, b) {
        (toml::Value::Table(x), toml::Value::Table(y)) => {
            let keys: std::collections::BTreeSet<&String> = x.keys().chain(y.keys()).collect();
            for k in keys {
                let p = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                match (x.get(k), y.get(k)) {
                    (Some(u), Some(v)) => toml_diff(&p, u, v, out),
                    (Some(_), None) => out.push(format!("{p}: removed")),
                    (None, Some(_)) => out.push(format!("{p}: added")),
                    (None, None) => {}
                }
            }
        }
        _ if a != b => out.push(format!("{path}: {a} → {b}")),
        _ => {}
    }
}

fn parse_toml(name: &str, text: &str) -> Result<toml::Value> {
    toml::from_str(text).with_context(|| format!("{name}: not valid TOML"))
}

/// Compares a stored campaign with a new one: `Ok(changes)` lists what the new one adds (records,
/// angles, gusts, vehicles, speeds, policy); any other difference is an error that lists them all.
pub fn compare(old: &CampaignSources, new: &CampaignSources) -> Result<Vec<String>> {
    let mut refused = Vec::new();
    let mut a = parse_toml("stored campaign", &old.campaign_text)?;
    let mut b = parse_toml(&new.campaign_name, &new.campaign_text)?;
    let take = |v: &mut toml::Value, k: &str| v.as_table_mut().and_then(|t| t.remove(k));
    let (ma, mb) = (take(&mut a, "matrix"), take(&mut b, "matrix"));
    let (pa, pb) = (take(&mut a, "policy"), take(&mut b, "policy"));
    // Vehicles may be added; a stored one must stay exactly as it was.
    let (va, vb) = (take(&mut a, "vehicles"), take(&mut b, "vehicles"));
    let named = |v: &Option<toml::Value>| -> BTreeMap<String, toml::Value> {
        v.as_ref()
            .and_then(|v| v.as_array())
            .into_iter()
            .flatten()
            .filter_map(|e| {
                let name = e.get("name")?.as_str()?.to_string();
                Some((name, e.clone()))
            })
            .collect()
    };
    let (na, nb) = (named(&va), named(&vb));
    let mut added = Vec::new();
    for (name, entry) in &na {
        match nb.get(name) {
            None => refused.push(format!("vehicles: {name} removed")),
            Some(e) => toml_diff(&format!("vehicles.{name}"), entry, e, &mut refused),
        }
    }
    for name in nb.keys().filter(|n| !na.contains_key(*n)) {
        added.push(format!("vehicle entry {name}"));
    }
    toml_diff("", &a, &b, &mut refused);
    let ba = parse_toml("stored bridge", &old.bridge_text)?;
    let bb = parse_toml(&new.bridge_name, &new.bridge_text)?;
    let mut bridge = Vec::new();
    toml_diff("", &ba, &bb, &mut bridge);
    refused.extend(bridge.into_iter().map(|d| format!("bridge file: {d}")));
    let ta: BTreeMap<&String, &String> = old.tables.iter().map(|(n, t)| (n, t)).collect();
    let tb: BTreeMap<&String, &String> = new.tables.iter().map(|(n, t)| (n, t)).collect();
    for (n, t) in &ta {
        let Some(u) = tb.get(n) else { continue };
        if u == t {
            continue;
        }
        // TOML files are compared by value (comments and layout do not matter), others by text.
        let same = n.ends_with(".toml")
            && matches!(
                (toml::from_str::<toml::Value>(t), toml::from_str::<toml::Value>(u)),
                (Ok(x), Ok(y)) if x == y
            );
        if !same {
            refused.push(format!("file {n}: contents changed"));
        }
    }
    let parse_m = |v: Option<toml::Value>, what: &str| -> Result<Option<MatrixSpec>> {
        v.map(|v| {
            v.try_into::<MatrixSpec>()
                .with_context(|| format!("{what}: [matrix]"))
        })
        .transpose()
    };
    match (
        parse_m(ma, "stored campaign")?,
        parse_m(mb, &new.campaign_name)?,
    ) {
        (Some(x), Some(y)) => {
            for case in &x.cases {
                for &beta in &case.beta_deg {
                    let kept = y.cases.iter().any(|c| {
                        c.lane == case.lane && c.beta_deg.iter().any(|&b| milli(b) == milli(beta))
                    });
                    if !kept {
                        refused.push(format!(
                            "matrix.cases: lane {} β = {beta}° removed",
                            case.lane
                        ));
                    }
                }
            }
            for case in &y.cases {
                for &beta in &case.beta_deg {
                    if !x.cases.iter().any(|c| {
                        c.lane == case.lane && c.beta_deg.iter().any(|&b| milli(b) == milli(beta))
                    }) {
                        added.push(format!("lane {} β = {beta}°", case.lane));
                    }
                }
            }
            for g in &x.gusts_m_s {
                if !y.gusts_m_s.iter().any(|h| milli(*h) == milli(*g)) {
                    refused.push(format!("matrix.gusts_m_s: {g} removed"));
                }
            }
            for g in &y.gusts_m_s {
                if !x.gusts_m_s.iter().any(|h| milli(*h) == milli(*g)) {
                    added.push(format!("gust U_3s = {g} m/s"));
                }
            }
            for v in &x.vehicles {
                if !y.vehicles.contains(v) {
                    refused.push(format!("matrix.vehicles: {v} removed"));
                }
            }
            for v in &y.vehicles {
                if !x.vehicles.contains(v) {
                    added.push(format!("vehicle {v}"));
                }
            }
            if x.speeds.unit != y.speeds.unit {
                refused.push(format!(
                    "matrix.speeds.unit: {} → {}",
                    unit_name(&x),
                    unit_name(&y)
                ));
            } else {
                let ys: Vec<i64> = y.speeds.values().into_iter().map(milli).collect();
                let xs: Vec<i64> = x.speeds.values().into_iter().map(milli).collect();
                for v in x.speeds.values() {
                    if !ys.contains(&milli(v)) {
                        refused.push(format!("matrix.speeds: {v} {} removed", unit_name(&x)));
                    }
                }
                for v in y.speeds.values() {
                    if !xs.contains(&milli(v)) {
                        added.push(format!("speed {v} {}", unit_name(&y)));
                    }
                }
            }
            if y.records < x.records {
                refused.push(format!(
                    "matrix.records: {} → {} (records can only be added)",
                    x.records, y.records
                ));
            } else if y.records > x.records {
                added.push(format!("records {} → {}", x.records, y.records));
            }
        }
        (None, None) => {}
        _ => refused.push("matrix: added or removed".into()),
    }
    if pa != pb {
        added.push("policy changed (it changes no result)".into());
    }
    if !refused.is_empty() {
        bail!(
            "{}: the campaign differs from the one in the database in ways that would change results \
             already computed; only records, angles, gusts, vehicles and speeds may be added. Changes:\n  {}",
            new.campaign_name,
            refused.join("\n  ")
        );
    }
    Ok(added)
}

/// Reads the latest applied campaign, if any.
pub async fn latest_spec(pool: &SqlitePool) -> Result<Option<(String, CampaignSources)>> {
    let row = sqlx::query("SELECT hash, bundle FROM campaign_specs ORDER BY version DESC LIMIT 1")
        .fetch_optional(pool)
        .await?;
    match row {
        None => Ok(None),
        Some(r) => {
            let hash: String = r.get(0);
            let bundle: String = r.get(1);
            Ok(Some((hash, CampaignSources::from_bundle(&bundle)?)))
        }
    }
}

/// Applies a campaign to the store: creates it, recognises it unchanged, extends it, or refuses it (with
/// the list of changes) and writes nothing. Runs in one transaction.
pub async fn apply_campaign(
    pool: &SqlitePool,
    src: &CampaignSources,
    campaign: &Campaign,
) -> Result<Applied> {
    let hash = src.content_hash();
    let (scenarios, speeds, records, unit) = expand(campaign)?;
    let old = latest_spec(pool).await?;
    let outcome = match &old {
        Some((h, _)) if *h == hash => return Ok(Applied::Unchanged),
        Some((_, o)) => Applied::Extended(compare(o, src)?),
        None => Applied::Created,
    };
    let mut tx = pool.begin().await?;
    sqlx::query(
        "INSERT INTO campaign_specs (name, hash, bundle, applied_ms) VALUES (?, ?, ?, ?) \
         ON CONFLICT (hash) DO UPDATE SET applied_ms = excluded.applied_ms",
    )
    .bind(&campaign.spec.name)
    .bind(&hash)
    .bind(src.to_bundle())
    .bind(now_ms())
    .execute(&mut *tx)
    .await?;
    for s in &scenarios {
        sqlx::query(
            "INSERT INTO scenarios (beta_deg, lane, u3s_m_s, vehicle, wind_group_mdeg, mirrored, track_mm, records) \
             VALUES (?, ?, ?, ?, ?, ?, ?, ?) \
             ON CONFLICT (lane, beta_deg, u3s_m_s, vehicle) DO UPDATE SET records = max(records, excluded.records)",
        )
        .bind(s.beta_deg)
        .bind(s.lane as i64)
        .bind(s.u3s)
        .bind(&s.vehicle)
        .bind(s.wind_group_mdeg)
        .bind(s.mirrored)
        .bind(s.track_mm)
        .bind(records as i64)
        .execute(&mut *tx)
        .await?;
    }
    for sp in &speeds {
        sqlx::query(
            "INSERT INTO speeds (value, unit, m_s, kmh) VALUES (?, ?, ?, ?) ON CONFLICT (unit, value) DO NOTHING",
        )
        .bind(sp.value)
        .bind(unit)
        .bind(sp.m_s)
        .bind(sp.kmh)
        .execute(&mut *tx)
        .await?;
    }
    // New chains: every (scenario, record) below the quota that has none yet, in record order.
    let existing: Vec<(i64, i64)> = sqlx::query_as("SELECT scenario_id, record FROM chains")
        .fetch_all(&mut *tx)
        .await?;
    let existing: std::collections::HashSet<(i64, i64)> = existing.into_iter().collect();
    let sc_rows: Vec<(i64, f64, f64, i64, i64)> = sqlx::query_as(
        "SELECT id, beta_deg, u3s_m_s, wind_group_mdeg, track_mm FROM scenarios ORDER BY id",
    )
    .fetch_all(&mut *tx)
    .await?;
    let seed = campaign.spec.seed;
    let mut new_chains = Vec::new();
    for (id, _beta, u3s, g_mdeg, track_mm) in &sc_rows {
        for r in 0..records as i64 {
            if !existing.contains(&(*id, r)) {
                let ws = wind_record_seed(seed, *g_mdeg as f64 / 1000.0, *u3s, r as u64);
                let rs = road_record_seed(seed, r as u64, *track_mm as f64 / 1000.0);
                new_chains.push((*id, r, ws as i64, rs as i64));
            }
        }
    }
    for chunk in new_chains.chunks(5000) {
        let mut q =
            QueryBuilder::new("INSERT INTO chains (scenario_id, record, wind_seed, road_seed) ");
        q.push_values(chunk, |mut b, c| {
            b.push_bind(c.0)
                .push_bind(c.1)
                .push_bind(c.2)
                .push_bind(c.3);
        });
        q.build().execute(&mut *tx).await?;
    }
    // Jobs: the cross product of chains and speeds. Their first state is what the scheduler will
    // derive (the lowest rung ready when ladders stop at the first accident, every rung otherwise), so
    // that starting the coordinator rewrites nothing.
    sqlx::query(
        "INSERT INTO jobs (chain_id, speed_id, state, updated_ms) \
         SELECT c.id, s.id, CASE WHEN ?2 OR s.value = (SELECT min(value) FROM speeds) THEN 'ready' ELSE 'waiting' END, ?1 \
         FROM chains c CROSS JOIN speeds s \
         WHERE NOT EXISTS (SELECT 1 FROM jobs j WHERE j.chain_id = c.id AND j.speed_id = s.id)",
    )
    .bind(now_ms())
    .bind(!campaign.spec.policy.stop_at_first_accident)
    .execute(&mut *tx)
    .await?;
    tx.commit().await?;
    Ok(outcome)
}

/// The campaign as the store holds it, for the scheduler and the service.
pub struct Loaded {
    pub sources: CampaignSources,
    pub hash: String,
    /// Scenario rows by id − 1.
    pub scenarios: Vec<StoredScenario>,
    /// Per chain id − 1: (scenario index, record, wind seed, road seed).
    pub chains: Vec<(u32, u64, u64, u64)>,
    /// Speeds ascending: (speed id, row).
    pub speeds: Vec<(i64, SpeedRow)>,
    pub unit: String,
    /// Per job id − 1: (chain index, rung).
    pub jobs: Vec<(u32, u16)>,
    /// Per job id − 1: the stored state, as [`state_code`] gives it.
    pub job_states: Vec<u8>,
    /// Stored V_c by chain index: (V_c m/s, censored).
    pub critical: HashMap<u32, (f64, bool)>,
    /// Jobs whose state matters for a restart.
    pub known: Vec<KnownJob>,
    pub max_worker_id: u64,
    /// The coordinator's exclusive lock on the database (see [`lock`]), held while it serves.
    pub lock: Option<std::fs::File>,
}

/// The code of a stored state ([`crate::scheduler::StateKind`], the one mapping of names to states); a
/// name the scheduler does not know counts as waiting.
pub fn state_code(s: &str) -> u8 {
    use crate::scheduler::StateKind;
    StateKind::try_from(s).map_or(0, StateKind::code)
}

/// A job whose state matters for a restart: (job id, state, attempts, last error, η_G).
pub type KnownJob = (u64, String, u32, Option<String>, Option<f64>);

/// A stored scenario.
#[derive(Debug, Clone)]
pub struct StoredScenario {
    pub id: i64,
    pub row: ScenarioRow,
    pub records: u64,
}

/// Loads everything the coordinator needs to resume.
pub async fn load(pool: &SqlitePool) -> Result<Loaded> {
    let Some((hash, sources)) = latest_spec(pool).await? else {
        bail!("the database holds no campaign");
    };
    let rows = sqlx::query(
        "SELECT id, beta_deg, lane, u3s_m_s, vehicle, wind_group_mdeg, mirrored, track_mm, records \
         FROM scenarios ORDER BY id",
    )
    .fetch_all(pool)
    .await?;
    let mut scenarios = Vec::new();
    for (i, r) in rows.iter().enumerate() {
        let id: i64 = r.get(0);
        if id != i as i64 + 1 {
            bail!("scenario ids are not dense (id {id} at position {i}); the database was edited");
        }
        scenarios.push(StoredScenario {
            id,
            row: ScenarioRow {
                beta_deg: r.get(1),
                lane: r.get::<i64, _>(2) as u32,
                u3s: r.get(3),
                vehicle: r.get(4),
                wind_group_mdeg: r.get(5),
                mirrored: r.get(6),
                track_mm: r.get(7),
            },
            records: r.get::<i64, _>(8) as u64,
        });
    }
    let mut chains = Vec::new();
    {
        let mut rows = sqlx::query_as::<_, (i64, i64, i64, i64, i64)>(
            "SELECT id, scenario_id, record, wind_seed, road_seed FROM chains ORDER BY id",
        )
        .fetch(pool);
        while let Some((id, sc, r, ws, rs)) = rows.try_next().await? {
            let i = chains.len();
            if id != i as i64 + 1 {
                bail!("chain ids are not dense (id {id} at position {i}); the database was edited");
            }
            chains.push(((sc - 1) as u32, r as u64, ws as u64, rs as u64));
        }
    }
    let rows: Vec<(i64, f64, String, f64, f64)> =
        sqlx::query_as("SELECT id, value, unit, m_s, kmh FROM speeds ORDER BY value")
            .fetch_all(pool)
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
    let n_jobs: i64 = sqlx::query_scalar("SELECT count(*) FROM jobs")
        .fetch_one(pool)
        .await?;
    let mut jobs = Vec::with_capacity(n_jobs as usize);
    let mut job_states = Vec::with_capacity(n_jobs as usize);
    {
        let mut rows = sqlx::query_as::<_, (i64, i64, i64, String)>(
            "SELECT id, chain_id, speed_id, state FROM jobs ORDER BY id",
        )
        .fetch(pool);
        while let Some((id, chain, speed, state)) = rows.try_next().await? {
            let i = jobs.len();
            if id != i as i64 + 1 {
                bail!("job ids are not dense (id {id} at position {i}); the database was edited");
            }
            let Some(&r) = rung.get(&speed) else {
                bail!("job {id} refers to speed {speed}, which does not exist; the database was edited");
            };
            jobs.push(((chain - 1) as u32, r));
            job_states.push(state_code(&state));
        }
    }
    let mut critical = HashMap::new();
    {
        let mut rows = sqlx::query_as::<_, (i64, f64, bool)>(
            "SELECT chain_id, vc_m_s, censored FROM critical_speeds",
        )
        .fetch(pool);
        while let Some((chain, v, censored)) = rows.try_next().await? {
            critical.insert((chain - 1) as u32, (v, censored));
        }
    }
    let rows = sqlx::query(
        "SELECT j.id, j.state, j.attempts, j.last_error, r.eta_g FROM jobs j \
         LEFT JOIN results r ON r.job_id = j.id WHERE j.attempts > 0 OR j.state IN ('done', 'failed')",
    )
    .fetch_all(pool)
    .await?;
    let known = rows
        .iter()
        .map(|r| {
            (
                r.get::<i64, _>(0) as u64,
                r.get::<String, _>(1),
                r.get::<i64, _>(2) as u32,
                r.get::<Option<String>, _>(3),
                r.get::<Option<f64>, _>(4),
            )
        })
        .collect();
    let max_worker_id: i64 = sqlx::query_scalar("SELECT coalesce(max(id), 0) FROM workers")
        .fetch_one(pool)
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
        lock: None,
    })
}

/// One job's new state, for the store.
#[derive(Debug, Clone, serde::Serialize)]
pub struct JobUpdate {
    pub id: u64,
    pub state: &'static str,
    /// `None`: keep the stored count.
    pub attempts: Option<u32>,
    pub owner: Option<u64>,
    pub deadline_ms: Option<i64>,
    pub error: Option<String>,
}

/// A stored η maximum.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StoredMax {
    pub value: f64,
    pub t_s: f64,
    pub x_m: f64,
}

/// One result, for the store.
#[derive(Debug, Clone)]
pub struct ResultRow {
    pub job_id: u64,
    pub attempt: u32,
    pub eta: [Option<StoredMax>; 4],
    pub governing: Option<&'static str>,
    pub steps: u64,
    pub solver_version: String,
    pub worker_id: u64,
    pub wall_time_ms: u64,
    pub wind_seed: u64,
    pub road_seed: u64,
}

/// A chain's V_c, for the store (`None`: undecided again, after an extension).
#[derive(Debug, Clone, Copy)]
pub struct CriticalRow {
    pub chain_id: u64,
    pub value: Option<(f64, f64, bool, Option<f64>)>,
}

/// A registered worker.
#[derive(Debug, Clone)]
pub struct WorkerRow {
    pub id: u64,
    pub name: String,
    pub hostname: String,
    pub threads: u32,
    pub cache_mb: u64,
    pub solver_version: String,
    pub cpu_features: String,
}

/// Writes that go into one transaction.
#[derive(Debug, Default)]
pub struct WriteSet {
    pub jobs: Vec<JobUpdate>,
    pub results: Vec<ResultRow>,
    pub critical: Vec<CriticalRow>,
    pub workers: Vec<WorkerRow>,
    /// (worker id, last seen, results added).
    pub seen: Vec<(u64, i64, u64)>,
    /// Requests handled: (id, outcome).
    pub requests_done: Vec<(i64, String)>,
}

impl WriteSet {
    pub fn is_empty(&self) -> bool {
        self.jobs.is_empty()
            && self.results.is_empty()
            && self.critical.is_empty()
            && self.workers.is_empty()
            && self.seen.is_empty()
            && self.requests_done.is_empty()
    }
}

/// Rows per multi-row result insert.
const RESULT_CHUNK: usize = 64;

fn insert_results_sql(rows: usize) -> String {
    let row = format!("({})", vec!["?"; 22].join(", "));
    format!(
        "INSERT INTO results (job_id, attempt, eta_o, eta_o_t_s, eta_o_x_m, eta_s, eta_s_t_s, eta_s_x_m, \
         eta_y, eta_y_t_s, eta_y_x_m, eta_g, eta_g_t_s, eta_g_x_m, governing, steps, solver_version, \
         worker_id, wall_time_ms, wind_seed, road_seed, reported_ms) VALUES {} ON CONFLICT (job_id) DO NOTHING",
        vec![row; rows].join(", ")
    )
}

static INSERT_RESULT_1: std::sync::LazyLock<String> =
    std::sync::LazyLock::new(|| insert_results_sql(1));
static INSERT_RESULT_8: std::sync::LazyLock<String> =
    std::sync::LazyLock::new(|| insert_results_sql(8));
static INSERT_RESULT_CHUNK: std::sync::LazyLock<String> =
    std::sync::LazyLock::new(|| insert_results_sql(RESULT_CHUNK));

/// What the jobs of one grouped update share: (state, attempts, owner, deadline, error).
type UpdateShape<'a> = (
    &'a str,
    Option<u32>,
    Option<u64>,
    Option<i64>,
    Option<&'a str>,
);

async fn write_set(conn: &mut SqliteConnection, w: &WriteSet, now: i64) -> Result<()> {
    for chunk in w.workers.chunks(1000) {
        let mut q = QueryBuilder::new(
            "INSERT INTO workers (id, name, hostname, threads, cache_mb, solver_version, cpu_features, registered_ms, last_seen_ms) ",
        );
        q.push_values(chunk, |mut b, r| {
            b.push_bind(r.id as i64)
                .push_bind(&r.name)
                .push_bind(&r.hostname)
                .push_bind(r.threads as i64)
                .push_bind(r.cache_mb as i64)
                .push_bind(&r.solver_version)
                .push_bind(&r.cpu_features)
                .push_bind(now)
                .push_bind(now);
        });
        q.build().execute(&mut *conn).await?;
    }
    // Job updates go in groups that share everything but the id (a lease batch shares its owner,
    // deadline and usually its attempt; every result of a report is `done`): one statement per group,
    // with the ids as a JSON array of integers joined by rowid.
    let mut groups: HashMap<UpdateShape, Vec<u64>> = HashMap::new();
    for u in &w.jobs {
        groups
            .entry((
                u.state,
                u.attempts,
                u.owner,
                u.deadline_ms,
                u.error.as_deref(),
            ))
            .or_default()
            .push(u.id);
    }
    let mut groups: Vec<_> = groups.into_iter().collect();
    groups.sort_unstable_by_key(|g| g.1[0]);
    for ((state, attempts, owner, deadline, error), ids) in groups {
        sqlx::query(
            "UPDATE jobs SET state = ?1, attempts = coalesce(?2, attempts), lease_owner = ?3, \
             lease_deadline_ms = ?4, last_error = coalesce(?5, last_error), updated_ms = ?6 \
             FROM json_each(?7) AS u WHERE jobs.id = u.value",
        )
        .bind(state)
        .bind(attempts.map(|a| a as i64))
        .bind(owner.map(|o| o as i64))
        .bind(deadline)
        .bind(error)
        .bind(now)
        .bind(serde_json::to_string(&ids)?)
        .execute(&mut *conn)
        .await?;
    }
    // Floats go as bound parameters (exact). Rows go in statements of RESULT_CHUNK rows, then of 8,
    // then one by one: three statement texts, each prepared once and cached by the connection.
    let mut rest = &w.results[..];
    while !rest.is_empty() {
        let (n, sql): (usize, &str) = if rest.len() >= RESULT_CHUNK {
            (RESULT_CHUNK, &INSERT_RESULT_CHUNK)
        } else if rest.len() >= 8 {
            (8, &INSERT_RESULT_8)
        } else {
            (1, &INSERT_RESULT_1)
        };
        let (chunk, tail) = rest.split_at(n);
        rest = tail;
        let mut q = sqlx::query(sql);
        for r in chunk {
            q = q.bind(r.job_id as i64).bind(r.attempt as i64);
            for m in &r.eta {
                q = q
                    .bind(m.map(|m| m.value))
                    .bind(m.map(|m| m.t_s))
                    .bind(m.map(|m| m.x_m));
            }
            q = q
                .bind(r.governing)
                .bind(r.steps as i64)
                .bind(r.solver_version.clone())
                .bind(r.worker_id as i64)
                .bind(r.wall_time_ms as i64)
                .bind(r.wind_seed as i64)
                .bind(r.road_seed as i64)
                .bind(now);
        }
        q.execute(&mut *conn).await?;
    }
    for c in &w.critical {
        match c.value {
            Some((m_s, kmh, censored, first)) => {
                sqlx::query(
                    "INSERT INTO critical_speeds (chain_id, vc_m_s, vc_kmh, censored, first_accident_kmh, decided_ms) \
                     VALUES (?, ?, ?, ?, ?, ?) ON CONFLICT (chain_id) DO UPDATE SET vc_m_s = excluded.vc_m_s, \
                     vc_kmh = excluded.vc_kmh, censored = excluded.censored, \
                     first_accident_kmh = excluded.first_accident_kmh, decided_ms = excluded.decided_ms",
                )
                .bind(c.chain_id as i64)
                .bind(m_s)
                .bind(kmh)
                .bind(censored)
                .bind(first)
                .bind(now)
                .execute(&mut *conn)
                .await?;
            }
            None => {
                sqlx::query("DELETE FROM critical_speeds WHERE chain_id = ?")
                    .bind(c.chain_id as i64)
                    .execute(&mut *conn)
                    .await?;
            }
        }
    }
    for (id, seen, n) in &w.seen {
        sqlx::query("UPDATE workers SET last_seen_ms = ?, results = results + ? WHERE id = ?")
            .bind(seen)
            .bind(*n as i64)
            .bind(*id as i64)
            .execute(&mut *conn)
            .await?;
    }
    for (id, outcome) in &w.requests_done {
        sqlx::query("UPDATE requests SET done_ms = ?, outcome = ? WHERE id = ?")
            .bind(now)
            .bind(outcome)
            .bind(id)
            .execute(&mut *conn)
            .await?;
    }
    Ok(())
}

/// Requests not yet handled: (id, kind).
pub async fn open_requests(pool: &SqlitePool) -> Result<Vec<(i64, String)>> {
    Ok(
        sqlx::query_as("SELECT id, kind FROM requests WHERE done_ms IS NULL ORDER BY id")
            .fetch_all(pool)
            .await?,
    )
}

type Ack = oneshot::Sender<Result<(), String>>;

/// The single writer: commits queued write sets in one transaction each time it wakes (group commit).
#[derive(Clone)]
pub struct Writer {
    tx: mpsc::UnboundedSender<(WriteSet, Ack)>,
}

impl Writer {
    /// Starts the writer task on `conn`; it ends when every [`Writer`] handle is dropped.
    pub fn start(mut conn: SqliteConnection) -> (Writer, tokio::task::JoinHandle<()>) {
        let (tx, mut rx) = mpsc::unbounded_channel::<(WriteSet, Ack)>();
        let handle = tokio::spawn(async move {
            let mut failed: Option<String> = None;
            while let Some(first) = rx.recv().await {
                let mut batch = vec![first];
                while batch.len() < 256 {
                    match rx.try_recv() {
                        Ok(x) => batch.push(x),
                        Err(_) => break,
                    }
                }
                if let Some(e) = &failed {
                    for (_, ack) in batch {
                        let _ = ack.send(Err(e.clone()));
                    }
                    continue;
                }
                let now = now_ms();
                let res: Result<()> = async {
                    let mut t = conn.begin().await?;
                    for (w, _) in &batch {
                        write_set(&mut t, w, now).await?;
                    }
                    t.commit().await?;
                    Ok(())
                }
                .await;
                let res = res.map_err(|e| format!("{e:#}"));
                if let Err(e) = &res {
                    tracing::error!("store write failed: {e}");
                    failed = Some(e.clone());
                }
                for (_, ack) in batch {
                    let _ = ack.send(res.clone());
                }
            }
        });
        (Writer { tx }, handle)
    }

    /// Queues a write set and waits until it is committed.
    pub async fn commit(&self, w: WriteSet) -> Result<()> {
        self.commit_queued(w).await
    }

    /// Queues a write set now (so that sets queued under a lock keep their order) and returns a future
    /// that resolves once it is committed.
    pub fn commit_queued(&self, w: WriteSet) -> impl std::future::Future<Output = Result<()>> {
        let done = if w.is_empty() {
            None
        } else {
            let (ack, done) = oneshot::channel();
            Some(self.tx.send((w, ack)).ok().map(|_| done))
        };
        async move {
            match done {
                None => Ok(()),
                Some(None) => Err(anyhow::anyhow!("the store writer has stopped")),
                Some(Some(done)) => done
                    .await
                    .map_err(|_| anyhow::anyhow!("the store writer has stopped"))?
                    .map_err(anyhow::Error::msg),
            }
        }
    }
}

/// A consistent copy of a (possibly live) database: `VACUUM INTO` a temporary file beside `out`, then
/// renamed into place.
pub async fn backup(pool: &SqlitePool, out: &Path) -> Result<()> {
    if out.exists() {
        bail!("{}: exists; choose a new file", out.display());
    }
    let tmp = out.with_extension("partial");
    let _ = std::fs::remove_file(&tmp);
    sqlx::query("VACUUM INTO ?")
        .bind(tmp.display().to_string())
        .execute(pool)
        .await
        .with_context(|| format!("{}: backup failed", out.display()))?;
    std::fs::rename(&tmp, out).with_context(|| format!("{}: cannot write", out.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper() -> CampaignSources {
        CampaignSources::embedded_paper()
    }

    #[test]
    fn same_contents_from_another_directory_hash_alike() {
        let a = paper();
        let mut b = paper();
        b.campaign_name = "/elsewhere/paper.toml".into();
        b.bridge_name = "/elsewhere/orwell.toml".into();
        assert_eq!(a.content_hash(), b.content_hash());
        b.campaign_text.push_str("\n# a comment\n");
        assert_ne!(a.content_hash(), b.content_hash());
        // A comment changes the hash but not the campaign: comparing finds nothing to refuse.
        assert_eq!(compare(&a, &b).unwrap(), Vec::<String>::new());
    }

    #[test]
    fn additions_extend_and_other_changes_are_listed() {
        let old = paper();
        let mut new = paper();
        new.campaign_text = new
            .campaign_text
            .replace("records = 100", "records = 120")
            .replace(
                "gusts_m_s = [16.83, 22.21, 28.16, 34.13, 39.27]",
                "gusts_m_s = [16.83, 22.21, 28.16, 34.13, 39.27, 45.0]",
            )
            .replace(
                "[matrix]",
                "[[vehicles]]\nname = \"vehicle3\"\nfile = \"vehicles/vehicle1.toml\"\n\n[matrix]",
            );
        let added = compare(&old, &new).unwrap();
        assert!(
            added.contains(&"records 100 → 120".to_string()),
            "{added:?}"
        );
        assert!(
            added.contains(&"gust U_3s = 45 m/s".to_string()),
            "{added:?}"
        );
        assert!(
            added.contains(&"vehicle entry vehicle3".to_string()),
            "{added:?}"
        );

        let mut bad = paper();
        bad.campaign_text = bad
            .campaign_text
            .replace("seed = 20260101", "seed = 1")
            .replace("records = 100", "records = 50")
            .replace(
                "vehicles = [\"vehicle1\", \"vehicle2\"]",
                "vehicles = [\"vehicle1\"]",
            );
        bad.bridge_text = format!("surveyed = 2026\n{}", bad.bridge_text);
        let err = compare(&old, &bad).unwrap_err().to_string();
        assert!(err.contains("seed: 20260101 → 1"), "{err}");
        assert!(err.contains("matrix.records: 100 → 50"), "{err}");
        assert!(err.contains("matrix.vehicles: vehicle2 removed"), "{err}");
        assert!(err.contains("bridge file: surveyed: added"), "{err}");
        // A changed table file is named.
        let mut t = paper();
        t.tables[0].1.push_str("\n# changed\n");
        let mut t2 = t.clone();
        t2.tables[0].1 = t2.tables[0].1.replace("# changed", "mass_kg_extra = 1");
        let err = compare(&t, &t2).unwrap_err().to_string();
        assert!(
            err.contains(&format!("file {}: contents changed", t.tables[0].0)),
            "{err}"
        );
    }

    #[test]
    fn a_lease_order_is_a_policy_change() {
        let old = paper();
        let mut new = paper();
        new.campaign_text = new.campaign_text.replacen(
            "max_attempts = 3",
            "max_attempts = 3\nlease_order = \"records-first\"",
            1,
        );
        assert_ne!(new.campaign_text, old.campaign_text);
        assert_eq!(
            compare(&old, &new).unwrap(),
            vec!["policy changed (it changes no result)".to_string()]
        );
        // Naming the default changes nothing the scheduler sees.
        assert_eq!(
            new.build().unwrap().spec.policy,
            old.build().unwrap().spec.policy
        );
    }
}
