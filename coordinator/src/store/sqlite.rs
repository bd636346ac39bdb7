//! The SQLite store: WAL mode through sqlx, the schema by `migrations/` (applied at start-up and refused if
//! an applied migration changed). Queries are checked at run time (no `query!` macros), so a fresh clone
//! builds with no database. The schema is documented for users in `docs/store.md`.
//!
//! Durability: `journal_mode = WAL`, `synchronous = NORMAL`: a committed transaction survives a crash of
//! the process (`kill -9`). Writes go through one connection in [`Writer`] (`sqlite_writer.rs`), which
//! commits whatever has queued up in one transaction (group commit), so that many small reports cost one
//! commit.

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{ConnectOptions, Connection, QueryBuilder, Row, SqliteConnection, SqlitePool};
use wvbi_core::config::{Campaign, CampaignSources};
use wvbi_core::seeds::{road_record_seed, wind_record_seed};

use super::sqlite_open;
use super::writer::Writer;
use super::*;
use crate::metrics::Histogram;

/// The embedded migrations (`migrations/` at the workspace root).
pub static MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("../migrations");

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

/// Connection options of a writer. `cache_kib`: SQLite's page cache per connection. `wal`: put the
/// database in WAL mode (a coordinator); otherwise its journal mode is left as it is.
fn options(path: &Path, create: bool, cache_kib: u32, wal: bool) -> SqliteConnectOptions {
    let o = SqliteConnectOptions::new()
        .filename(path)
        .create_if_missing(create)
        .synchronous(SqliteSynchronous::Normal)
        .busy_timeout(Duration::from_secs(30))
        .foreign_keys(true)
        .pragma("cache_size", format!("-{cache_kib}"))
        // The writer sets its own threshold from the database's size (`sqlite_open::wal_pages`); the
        // pool's rare writes (the campaign, statistics) use the largest, and truncate the log to it.
        .pragma(
            "wal_autocheckpoint",
            sqlite_open::wal_pages(i64::MAX).to_string(),
        )
        .pragma(
            "journal_size_limit",
            (sqlite_open::wal_pages(i64::MAX) * 4096).to_string(),
        )
        .log_statements(log::LevelFilter::Off);
    if wal {
        o.journal_mode(SqliteJournalMode::Wal)
    } else {
        o
    }
}

/// Takes the coordinator's exclusive lock on a database: an OS lock on `<db>.lock`, released when the
/// process ends however it ends, so that two coordinators never serve the same campaign at once.
fn lock(db: &Path) -> Result<std::fs::File, StoreError> {
    let path = PathBuf::from(format!("{}.lock", db.display()));
    let f = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .map_err(|source| StoreError::Io {
            path: path.clone(),
            what: "cannot open",
            source,
        })?;
    match f.try_lock() {
        Ok(()) => Ok(f),
        Err(std::fs::TryLockError::WouldBlock) => Err(StoreError::Locked(db.to_path_buf())),
        Err(std::fs::TryLockError::Error(source)) => Err(StoreError::Io {
            path,
            what: "cannot lock",
            source,
        }),
    }
}

/// A campaign store in one SQLite file.
pub struct SqliteStore {
    path: PathBuf,
    pool: SqlitePool,
    writer: Mutex<Option<Writer>>,
    writer_task: tokio::sync::Mutex<Option<tokio::task::JoinHandle<()>>>,
    /// The coordinator's exclusive lock on the database, held until the store is closed or dropped.
    lock: Mutex<Option<std::fs::File>>,
    /// A coordinator's store: left in rollback-journal mode when closed.
    coordinator: bool,
    /// A reader of a database of an older schema reads a migrated copy kept here.
    _copy: Option<tempfile::TempDir>,
    /// How long the writer's transactions took.
    commits: Arc<Histogram>,
}

impl SqliteStore {
    /// [`CampaignStore::critical_speeds`], of only the scenarios with at most `max` decided critical
    /// speeds when `max` is given (chosen in the same statement, so from the same snapshot).
    async fn critical_rows(
        &self,
        f: &Filter,
        max: Option<usize>,
    ) -> Result<Vec<CriticalRecord>, StoreError> {
        let sc = self.scenario_ids(f).await?;
        type Row = (
            i64,
            i64,
            f64,
            f64,
            bool,
            Option<f64>,
            Option<f64>,
            Option<String>,
        );
        let rows: Vec<Row> = sqlx::query_as(
            "SELECT c.scenario_id, c.record, v.vc_kmh, v.vc_m_s, v.censored, v.first_accident_kmh, v.vc_speed, \
             v.governing FROM critical_speeds v JOIN chains c ON c.id = v.chain_id \
             WHERE ?1 IS NULL OR c.scenario_id IN (SELECT c2.scenario_id FROM critical_speeds v2 \
             JOIN chains c2 ON c2.id = v2.chain_id GROUP BY c2.scenario_id HAVING count(*) <= ?1) \
             ORDER BY c.scenario_id, c.record",
        )
        .bind(max.map(|m| m.min(i64::MAX as usize) as i64))
        .fetch_all(&self.pool)
        .await?;
        // With a solver version: the chains with a result of another version are left out.
        let mixed: HashSet<(i64, i64)> = match &f.solver_version {
            None => HashSet::new(),
            Some(v) => sqlx::query_as(
                "SELECT DISTINCT c.scenario_id, c.record FROM results r JOIN jobs j ON j.id = r.job_id \
                 JOIN chains c ON c.id = j.chain_id WHERE r.solver_version <> ?",
            )
            .bind(v)
            .fetch_all(&self.pool)
            .await?
            .into_iter()
            .collect(),
        };
        let mut out = Vec::with_capacity(rows.len());
        for (s, record, kmh, m_s, censored, first, speed, mode) in rows {
            let Some((_, key)) = sc.get(&s) else { continue };
            if mixed.contains(&(s, record)) {
                continue;
            }
            let record = record as u64;
            if f.record.is_some_and(|x| x != record) {
                continue;
            }
            out.push(CriticalRecord {
                scenario: key.clone(),
                record,
                value: CriticalValue {
                    m_s,
                    kmh,
                    speed,
                    censored,
                    first_accident_kmh: first,
                    governing: mode.as_deref().map(Governing::parse).transpose()?,
                },
            });
        }
        Ok(out)
    }

    /// Opens the database a coordinator serves from: refuses a file that is not a campaign database
    /// (a directory, a text file, another application's SQLite file) before creating anything, takes
    /// its exclusive lock, creates the file if it does not exist, applies the migrations and starts the
    /// writer.
    pub async fn open_coordinator(path: &Path) -> Result<SqliteStore, StoreError> {
        sqlite_open::check_servable(path).await?;
        let lock = lock(path)?;
        Self::open_inner(path, true, Some(lock), None).await
    }

    /// Opens an existing campaign database to leave a request in it (`wvbi retry`): it must exist and
    /// be a campaign database; an older schema is migrated (this is a writer).
    pub async fn open_existing(path: &Path) -> Result<SqliteStore, StoreError> {
        let pool = sqlite_open::read_only_pool(path).await?;
        let schema = sqlite_open::schema(&pool, path).await;
        pool.close().await;
        if schema? == sqlite_open::Schema::Blank {
            return Err(StoreError::NotCampaign {
                path: path.to_path_buf(),
                why: "it holds no tables".into(),
            });
        }
        Self::open_inner(path, false, None, None).await
    }

    /// Opens an existing campaign database read-only, for queries (`status`, `results`, `failed`,
    /// `backup`, `simulate --job`, `report`): nothing is written, created or migrated, and it works in
    /// a read-only directory. A database of an older schema is read through a migrated copy in a
    /// temporary directory. Writes through this store fail.
    pub async fn open_reader(path: &Path) -> Result<SqliteStore, StoreError> {
        let pool = sqlite_open::read_only_pool(path).await?;
        let schema = match sqlite_open::schema(&pool, path).await {
            Ok(s) => s,
            Err(e) => {
                pool.close().await;
                return Err(e);
            }
        };
        match schema {
            sqlite_open::Schema::Current => Ok(SqliteStore {
                path: path.to_path_buf(),
                pool,
                writer: Mutex::new(None),
                writer_task: tokio::sync::Mutex::new(None),
                lock: Mutex::new(None),
                coordinator: false,
                _copy: None,
                commits: Arc::new(Histogram::new(crate::metrics::COMMIT_BUCKETS)),
            }),
            sqlite_open::Schema::Blank => {
                pool.close().await;
                Err(StoreError::NotCampaign {
                    path: path.to_path_buf(),
                    why: "it holds no tables".into(),
                })
            }
            sqlite_open::Schema::Older { applied, known } => {
                tracing::info!(
                    "{}: schema of an older wvbi ({applied} of {known} migrations); reading a migrated copy",
                    path.display()
                );
                let dir = tempfile::tempdir().map_err(|source| StoreError::Io {
                    path: std::env::temp_dir(),
                    what: "cannot create a temporary directory",
                    source,
                })?;
                let copy = dir.path().join("copy.wvbi.sqlite");
                let r = sqlx::query("VACUUM INTO ?")
                    .bind(copy.display().to_string())
                    .execute(&pool)
                    .await;
                pool.close().await;
                r?;
                let mut s = Self::open_inner(&copy, false, None, Some(dir)).await?;
                s.path = path.to_path_buf();
                Ok(s)
            }
        }
    }

    async fn open_inner(
        path: &Path,
        create: bool,
        lock: Option<std::fs::File>,
        copy: Option<tempfile::TempDir>,
    ) -> Result<SqliteStore, StoreError> {
        let open_err = |source| StoreError::Open {
            path: path.to_path_buf(),
            source,
        };
        let coordinator = lock.is_some();
        // Putting a database into WAL mode needs a moment alone with it, which the busy timeout does
        // not wait for: retry while a reader has it open.
        let mut tries = 0;
        let pool = loop {
            match SqlitePoolOptions::new()
                .max_connections(2)
                .connect_with(options(path, create, 1024, coordinator))
                .await
            {
                Err(sqlx::Error::Database(d))
                    if tries < 50 && d.code().is_some_and(|c| c == "5" || c == "6") =>
                {
                    tries += 1;
                    tokio::time::sleep(Duration::from_millis(100)).await;
                }
                r => break r.map_err(open_err)?,
            }
        };
        MIGRATOR
            .run(&pool)
            .await
            .map_err(|source| StoreError::Schema {
                path: path.to_path_buf(),
                source,
            })?;
        let conn = SqliteConnection::connect_with(&options(path, false, 1024, coordinator))
            .await
            .map_err(open_err)?;
        let commits = Arc::new(Histogram::new(crate::metrics::COMMIT_BUCKETS));
        let (writer, task) = Writer::start(conn, path.to_path_buf(), commits.clone());
        Ok(SqliteStore {
            path: path.to_path_buf(),
            pool,
            writer: Mutex::new(Some(writer)),
            writer_task: tokio::sync::Mutex::new(Some(task)),
            lock: Mutex::new(lock),
            coordinator,
            _copy: copy,
            commits,
        })
    }

    /// The database file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The connection pool, for tests that look at the tables themselves.
    pub fn pool(&self) -> &SqlitePool {
        &self.pool
    }

    fn writer(&self) -> Option<Writer> {
        self.writer
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
    }

    async fn scenario_keys(&self) -> Result<HashMap<i64, (ScenarioRow, ScenarioKey)>, StoreError> {
        let rows = sqlx::query(
            "SELECT id, beta_deg, lane, u3s_m_s, vehicle, wind_group_mdeg, mirrored, track_mm FROM scenarios",
        )
        .fetch_all(&self.pool)
        .await?;
        Ok(rows
            .iter()
            .map(|r| {
                let row = scenario_row(r, 1);
                let key = ScenarioKey::new(r.get(0), &row);
                (key.scenario_id, (row, key))
            })
            .collect())
    }

    /// Ids of the scenarios a filter covers (the record is filtered by the caller).
    async fn scenario_ids(
        &self,
        f: &Filter,
    ) -> Result<HashMap<i64, (ScenarioRow, ScenarioKey)>, StoreError> {
        let mut all = self.scenario_keys().await?;
        all.retain(|_, (row, _)| {
            Filter {
                record: None,
                ..f.clone()
            }
            .matches(row, 0)
        });
        Ok(all)
    }
}

/// A scenario row from seven columns starting at `at`: β, lane, U_3s, vehicle, wind group (mdeg),
/// mirrored, track (mm).
pub(super) fn scenario_row(r: &sqlx::sqlite::SqliteRow, at: usize) -> ScenarioRow {
    ScenarioRow {
        beta_deg: r.get(at),
        lane: r.get::<i64, _>(at + 1) as u32,
        u3s: r.get(at + 2),
        vehicle: r.get(at + 3),
        wind_group_mdeg: r.get(at + 4),
        mirrored: r.get(at + 5),
        track_mm: r.get(at + 6),
    }
}

fn stored_max(r: &sqlx::sqlite::SqliteRow, i: usize) -> Option<StoredMax> {
    let v: Option<f64> = r.get(i);
    v.map(|value| StoredMax {
        value,
        t_s: r.get::<Option<f64>, _>(i + 1).unwrap_or(f64::NAN),
        x_m: r.get::<Option<f64>, _>(i + 2).unwrap_or(f64::NAN),
    })
}

#[async_trait::async_trait]
impl CampaignStore for SqliteStore {
    async fn apply_campaign(
        &self,
        src: &CampaignSources,
        campaign: &Campaign,
    ) -> Result<Applied, StoreError> {
        let hash = src.content_hash();
        let ex = expand(campaign)?;
        let old = self.latest_spec().await?;
        let outcome = match &old {
            Some((h, _)) if *h == hash => return Ok(Applied::Unchanged),
            Some((_, o)) => Applied::Extended(compare(o, src)?),
            None => Applied::Created,
        };
        let mut tx = self.pool.begin().await?;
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
        for s in &ex.scenarios {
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
            .bind(ex.records as i64)
            .execute(&mut *tx)
            .await?;
        }
        for sp in &ex.speeds {
            sqlx::query(
                "INSERT INTO speeds (value, unit, m_s, kmh) VALUES (?, ?, ?, ?) ON CONFLICT (unit, value) DO NOTHING",
            )
            .bind(sp.value)
            .bind(ex.unit)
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
        let sc_rows: Vec<(i64, f64, i64, i64)> = sqlx::query_as(
            "SELECT id, u3s_m_s, wind_group_mdeg, track_mm FROM scenarios ORDER BY id",
        )
        .fetch_all(&mut *tx)
        .await?;
        let seed = campaign.spec.seed;
        let mut new_chains = Vec::new();
        for (id, u3s, g_mdeg, track_mm) in &sc_rows {
            for r in 0..ex.records as i64 {
                if !existing.contains(&(*id, r)) {
                    let ws = wind_record_seed(seed, *g_mdeg as f64 / 1000.0, *u3s, r as u64);
                    let rs = road_record_seed(seed, r as u64, *track_mm as f64 / 1000.0);
                    new_chains.push((*id, r, ws as i64, rs as i64));
                }
            }
        }
        for chunk in new_chains.chunks(5000) {
            let mut q = QueryBuilder::new(
                "INSERT INTO chains (scenario_id, record, wind_seed, road_seed) ",
            );
            q.push_values(chunk, |mut b, c| {
                b.push_bind(c.0)
                    .push_bind(c.1)
                    .push_bind(c.2)
                    .push_bind(c.3);
            });
            q.build().execute(&mut *tx).await?;
        }
        // Jobs: the cross product of chains and speeds. Their first state is what the scheduler will
        // derive (the lowest rung ready when ladders stop at the first accident, every rung otherwise),
        // so that starting the coordinator rewrites nothing.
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

    async fn latest_spec(&self) -> Result<Option<(String, CampaignSources)>, StoreError> {
        let row =
            sqlx::query("SELECT hash, bundle FROM campaign_specs ORDER BY version DESC LIMIT 1")
                .fetch_optional(&self.pool)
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

    async fn load(&self) -> Result<Loaded, StoreError> {
        super::sqlite_load::load(self).await
    }

    fn commit_queued(&self, w: WriteSet) -> CommitFuture {
        match self.writer() {
            Some(writer) => Box::pin(writer.commit_queued(w)),
            None => {
                Box::pin(async { Err(StoreError::WriterStopped("the store is closed".into())) })
            }
        }
    }

    fn commit_latency(&self) -> Option<Arc<Histogram>> {
        Some(self.commits.clone())
    }

    fn database_path(&self) -> Option<&Path> {
        Some(&self.path)
    }

    async fn sync(&self) -> Result<(), StoreError> {
        match self.writer() {
            Some(writer) => writer.barrier().await,
            None => Ok(()),
        }
    }

    async fn open_requests(&self) -> Result<Vec<StoreRequest>, StoreError> {
        let rows: Vec<(i64, String, Option<String>)> = sqlx::query_as(
            "SELECT id, kind, argument FROM requests WHERE done_ms IS NULL ORDER BY id",
        )
        .fetch_all(&self.pool)
        .await?;
        Ok(rows
            .into_iter()
            .map(|(id, kind, argument)| StoreRequest {
                id,
                kind: RequestKind::parse(&kind, argument.as_deref()),
            })
            .collect())
    }

    async fn request_supersede(
        &self,
        credential: &str,
    ) -> Result<Option<SupersedeRequest>, StoreError> {
        let n: i64 = sqlx::query_scalar(
            "SELECT count(*) FROM results r JOIN workers w ON w.id = r.worker_id \
             WHERE w.credential = ?",
        )
        .bind(credential)
        .fetch_one(&self.pool)
        .await?;
        if n == 0 {
            return Ok(None);
        }
        let kind = RequestKind::SupersedeCredential(credential.to_string());
        let id: i64 = sqlx::query_scalar(
            "INSERT INTO requests (kind, argument, created_ms) VALUES (?, ?, ?) RETURNING id",
        )
        .bind(kind.as_str())
        .bind(credential)
        .bind(now_ms())
        .fetch_one(&self.pool)
        .await?;
        Ok(Some(SupersedeRequest {
            id,
            results: n as u64,
        }))
    }

    async fn results_under_credential(&self, credential: &str) -> Result<Vec<u64>, StoreError> {
        let ids: Vec<i64> = sqlx::query_scalar(
            "SELECT r.job_id FROM results r JOIN workers w ON w.id = r.worker_id \
             WHERE w.credential = ? ORDER BY r.job_id",
        )
        .bind(credential)
        .fetch_all(&self.pool)
        .await?;
        Ok(ids.into_iter().map(|i| i as u64).collect())
    }

    async fn request_retry_failed(&self) -> Result<Option<RetryRequest>, StoreError> {
        let n: i64 = sqlx::query_scalar("SELECT count(*) FROM jobs WHERE state = 'failed'")
            .fetch_one(&self.pool)
            .await?;
        if n == 0 {
            return Ok(None);
        }
        let id: i64 = sqlx::query_scalar(
            "INSERT INTO requests (kind, created_ms) VALUES (?, ?) RETURNING id",
        )
        .bind(RequestKind::RetryFailed.as_str())
        .bind(now_ms())
        .fetch_one(&self.pool)
        .await?;
        Ok(Some(RetryRequest {
            id,
            failed: n as u64,
        }))
    }

    async fn request_outcome(&self, id: i64) -> Result<Option<String>, StoreError> {
        Ok(
            sqlx::query_scalar("SELECT outcome FROM requests WHERE id = ? AND done_ms IS NOT NULL")
                .bind(id)
                .fetch_optional(&self.pool)
                .await?,
        )
    }

    async fn state_counts(&self) -> Result<StateCounts, StoreError> {
        let rows: Vec<(String, i64)> =
            sqlx::query_as("SELECT state, count(*) FROM jobs GROUP BY state")
                .fetch_all(&self.pool)
                .await?;
        let mut c = StateCounts::default();
        for (s, n) in rows {
            c.add(StateKind::try_from(s.as_str())?, n as usize);
        }
        Ok(c)
    }

    async fn status(&self, now: i64) -> Result<Status, StoreError> {
        super::sqlite_load::status(self, now).await
    }

    async fn decided(&self) -> Result<Decided, StoreError> {
        let (chains, decided): (i64, i64) = sqlx::query_as(
            "SELECT (SELECT count(*) FROM chains), (SELECT count(*) FROM critical_speeds)",
        )
        .fetch_one(&self.pool)
        .await?;
        Ok(Decided {
            chains: chains as u64,
            decided: decided as u64,
        })
    }

    async fn solver_versions(&self) -> Result<Vec<VersionCount>, StoreError> {
        let rows: Vec<(String, i64)> = sqlx::query_as(
            "SELECT solver_version, count(*) FROM results GROUP BY solver_version ORDER BY solver_version",
        )
        .fetch_all(&self.pool)
        .await?;
        Ok(rows
            .into_iter()
            .map(|(solver_version, n)| VersionCount {
                solver_version,
                results: n as u64,
            })
            .collect())
    }

    async fn results(&self, f: &Filter) -> Result<Vec<ResultRecord>, StoreError> {
        let sc = self.scenario_ids(f).await?;
        let rows = sqlx::query(
            "SELECT j.id, c.scenario_id, c.record, sp.value, sp.unit, sp.kmh, \
             r.eta_o, r.eta_o_t_s, r.eta_o_x_m, r.eta_s, r.eta_s_t_s, r.eta_s_x_m, r.eta_y, r.eta_y_t_s, \
             r.eta_y_x_m, r.eta_g, r.eta_g_t_s, r.eta_g_x_m, r.governing, r.steps, r.attempt, r.worker_id, \
             r.wall_time_ms, r.solver_version, r.wind_seed, r.road_seed, \
             r.deck_eta_o, r.deck_eta_o_t_s, r.deck_eta_o_x_m, r.deck_eta_s, r.deck_eta_s_t_s, \
             r.deck_eta_s_x_m, r.deck_eta_y, r.deck_eta_y_t_s, r.deck_eta_y_x_m, r.deck_eta_g, \
             r.deck_eta_g_t_s, r.deck_eta_g_x_m, r.deck_governing, w.credential \
             FROM results r JOIN jobs j ON j.id = r.job_id JOIN chains c ON c.id = j.chain_id \
             JOIN speeds sp ON sp.id = j.speed_id LEFT JOIN workers w ON w.id = r.worker_id \
             ORDER BY c.scenario_id, c.record, sp.value",
        )
        .fetch_all(&self.pool)
        .await?;
        let mut out = Vec::new();
        for r in &rows {
            let Some((_, key)) = sc.get(&r.get::<i64, _>(1)) else {
                continue;
            };
            let record = r.get::<i64, _>(2) as u64;
            if f.record.is_some_and(|x| x != record)
                || !f.matches_version(r.get(23))
                || !f.matches_credential(r.get::<Option<&str>, _>(39))
            {
                continue;
            }
            let mode = |i: usize| {
                r.get::<Option<String>, _>(i)
                    .map(|g| Governing::parse(&g))
                    .transpose()
            };
            let (governing, deck_governing) = (mode(18)?, mode(38)?);
            let job_id = r.get::<i64, _>(0) as u64;
            out.push(ResultRecord {
                job_id,
                scenario: key.clone(),
                record,
                speed: r.get(3),
                speed_unit: r.get(4),
                speed_kmh: r.get(5),
                result: ResultRow {
                    job_id,
                    attempt: r.get::<i64, _>(20) as u32,
                    eta: [
                        stored_max(r, 6),
                        stored_max(r, 9),
                        stored_max(r, 12),
                        stored_max(r, 15),
                    ],
                    governing,
                    deck_eta: [
                        stored_max(r, 26),
                        stored_max(r, 29),
                        stored_max(r, 32),
                        stored_max(r, 35),
                    ],
                    deck_governing,
                    steps: r.get::<i64, _>(19) as u64,
                    solver_version: r.get(23),
                    worker_id: r.get::<i64, _>(21) as u64,
                    wall_time_ms: r.get::<i64, _>(22) as u64,
                    // Seeds are unsigned 64-bit; the store keeps their two's-complement bits.
                    wind_seed: r.get::<i64, _>(24) as u64,
                    road_seed: r.get::<i64, _>(25) as u64,
                },
            });
        }
        Ok(out)
    }

    async fn critical_speeds(&self, f: &Filter) -> Result<Vec<CriticalRecord>, StoreError> {
        self.critical_rows(f, None).await
    }

    async fn critical_speeds_up_to(&self, max: usize) -> Result<Vec<CriticalRecord>, StoreError> {
        self.critical_rows(&Filter::default(), Some(max)).await
    }

    async fn failed(&self) -> Result<Vec<FailedJob>, StoreError> {
        let sc = self.scenario_keys().await?;
        let rows: Vec<(i64, i64, i64, f64, String, i64, Option<String>)> = sqlx::query_as(
            "SELECT j.id, c.scenario_id, c.record, sp.value, sp.unit, j.attempts, j.last_error \
             FROM jobs j JOIN chains c ON c.id = j.chain_id JOIN speeds sp ON sp.id = j.speed_id \
             WHERE j.state = 'failed' ORDER BY j.id",
        )
        .fetch_all(&self.pool)
        .await?;
        rows.into_iter()
            .map(|(id, s, record, speed, unit, attempts, error)| {
                let (_, key) = sc
                    .get(&s)
                    .ok_or_else(|| StoreError::Corrupt(format!("job {id}: no scenario {s}")))?;
                Ok(FailedJob {
                    job_id: id as u64,
                    scenario: key.clone(),
                    record: record as u64,
                    speed,
                    speed_unit: unit,
                    attempts: attempts as u32,
                    error,
                })
            })
            .collect()
    }

    async fn job_for_replay(&self, id: u64) -> Result<ReplayJob, StoreError> {
        let (_, sources) = self.latest_spec().await?.ok_or(StoreError::NoCampaign)?;
        let row = sqlx::query(
            "SELECT s.beta_deg, s.lane, s.u3s_m_s, s.vehicle, s.wind_group_mdeg, s.mirrored, s.track_mm, \
             c.record, sp.m_s, c.wind_seed, c.road_seed, r.job_id, \
             r.eta_o, r.eta_o_t_s, r.eta_o_x_m, r.eta_s, r.eta_s_t_s, r.eta_s_x_m, \
             r.eta_y, r.eta_y_t_s, r.eta_y_x_m, r.eta_g, r.eta_g_t_s, r.eta_g_x_m, \
             r.deck_eta_o, r.deck_eta_o_t_s, r.deck_eta_o_x_m, r.deck_eta_s, r.deck_eta_s_t_s, \
             r.deck_eta_s_x_m, r.deck_eta_y, r.deck_eta_y_t_s, r.deck_eta_y_x_m, r.deck_eta_g, \
             r.deck_eta_g_t_s, r.deck_eta_g_x_m \
             FROM jobs j JOIN chains c ON c.id = j.chain_id \
             JOIN scenarios s ON s.id = c.scenario_id JOIN speeds sp ON sp.id = j.speed_id \
             LEFT JOIN results r ON r.job_id = j.id WHERE j.id = ?",
        )
        .bind(id as i64)
        .fetch_optional(&self.pool)
        .await?;
        let Some(r) = row else {
            let n: i64 = sqlx::query_scalar("SELECT count(*) FROM jobs")
                .fetch_one(&self.pool)
                .await?;
            return Err(StoreError::NoSuchJob { id, jobs: n as u64 });
        };
        let has_result = r.get::<Option<i64>, _>(11).is_some();
        Ok(ReplayJob {
            sources,
            scenario: scenario_row(&r, 0),
            record: r.get::<i64, _>(7) as u64,
            speed_m_s: r.get(8),
            wind_seed: r.get::<i64, _>(9) as u64,
            road_seed: r.get::<i64, _>(10) as u64,
            stored: has_result.then(|| {
                [
                    stored_max(&r, 12),
                    stored_max(&r, 15),
                    stored_max(&r, 18),
                    stored_max(&r, 21),
                ]
            }),
            stored_deck: has_result.then(|| {
                [
                    stored_max(&r, 24),
                    stored_max(&r, 27),
                    stored_max(&r, 30),
                    stored_max(&r, 33),
                ]
            }),
        })
    }

    async fn backup(&self, out: &Path) -> Result<(), StoreError> {
        if out.exists() {
            return Err(StoreError::Io {
                path: out.to_path_buf(),
                what: "exists; choose a new file",
                source: std::io::Error::from(std::io::ErrorKind::AlreadyExists),
            });
        }
        let tmp = out.with_extension("partial");
        let _ = std::fs::remove_file(&tmp);
        sqlx::query("VACUUM INTO ?")
            .bind(tmp.display().to_string())
            .execute(&self.pool)
            .await?;
        std::fs::rename(&tmp, out).map_err(|source| StoreError::Io {
            path: out.to_path_buf(),
            what: "cannot write",
            source,
        })?;
        Ok(())
    }

    async fn close(&self) {
        // Dropping the last writer handle ends the writer task once it has committed what was queued.
        drop(self.writer.lock().unwrap_or_else(|e| e.into_inner()).take());
        if let Some(task) = self.writer_task.lock().await.take() {
            let _ = task.await;
        }
        close_pool(&self.pool).await;
        if self.coordinator {
            sqlite_open::leave_in_rollback_mode(&self.path).await;
        }
        drop(self.lock.lock().unwrap_or_else(|e| e.into_inner()).take());
    }

    async fn ladder_states(&self, f: &Filter) -> Result<Vec<JobStateRecord>, StoreError> {
        let sc = self.scenario_ids(f).await?;
        let rows: Vec<(i64, i64, i64, f64, String, f64, String)> = sqlx::query_as(
            "SELECT j.id, c.scenario_id, c.record, sp.value, sp.unit, sp.kmh, j.state \
             FROM jobs j JOIN chains c ON c.id = j.chain_id JOIN speeds sp ON sp.id = j.speed_id \
             ORDER BY c.scenario_id, c.record, sp.value",
        )
        .fetch_all(&self.pool)
        .await?;
        let mut out = Vec::new();
        for (id, s, record, speed, unit, kmh, state) in rows {
            let Some((_, key)) = sc.get(&s) else {
                continue;
            };
            let record = record as u64;
            if f.record.is_some_and(|x| x != record) {
                continue;
            }
            out.push(JobStateRecord {
                job_id: id as u64,
                scenario: key.clone(),
                record,
                speed,
                speed_unit: unit,
                speed_kmh: kmh,
                state: StateKind::try_from(state.as_str())?,
            });
        }
        Ok(out)
    }

    async fn commit_statistics(
        &self,
        put: &[ScenarioStatistics],
        remove: &[i64],
    ) -> Result<(), StoreError> {
        if put.is_empty() && remove.is_empty() {
            return Ok(());
        }
        // On a pool connection, not the writer's: SQLite serialises the two writers (busy timeout),
        // and a failure here cannot stop the writer.
        let mut tx = self.pool.begin().await?;
        for id in remove {
            sqlx::query("DELETE FROM scenario_statistics WHERE scenario_id = ?")
                .bind(id)
                .execute(&mut *tx)
                .await?;
        }
        for s in put {
            let f = &s.fingerprint;
            sqlx::query(
                "INSERT INTO scenario_statistics (scenario_id, records, sample_sha256, replicates, seed, \
                 method_version, format_version, curve, computed_ms) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?) \
                 ON CONFLICT (scenario_id) DO UPDATE SET records = excluded.records, \
                 sample_sha256 = excluded.sample_sha256, replicates = excluded.replicates, \
                 seed = excluded.seed, method_version = excluded.method_version, \
                 format_version = excluded.format_version, curve = excluded.curve, \
                 computed_ms = excluded.computed_ms",
            )
            .bind(s.scenario_id)
            .bind(f.records as i64)
            .bind(&f.sample_sha256)
            .bind(i64::from(f.replicates))
            // Seeds are unsigned 64-bit; the store keeps their two's-complement bits.
            .bind(f.seed as i64)
            .bind(i64::from(f.method_version))
            .bind(i64::from(f.format_version))
            .bind(ScenarioStatistics::encode_points(&s.points))
            .bind(s.computed_ms)
            .execute(&mut *tx)
            .await?;
        }
        tx.commit().await?;
        Ok(())
    }

    async fn statistics(&self, f: &Filter) -> Result<Vec<ScenarioStatistics>, StoreError> {
        let sc = self.scenario_ids(f).await?;
        let rows = sqlx::query(
            "SELECT scenario_id, records, sample_sha256, replicates, seed, method_version, \
             format_version, curve, computed_ms FROM scenario_statistics WHERE format_version = ? \
             ORDER BY scenario_id",
        )
        .bind(i64::from(CURVE_FORMAT))
        .fetch_all(&self.pool)
        .await?;
        let mut out = Vec::new();
        for r in &rows {
            let scenario_id: i64 = r.get(0);
            if !sc.contains_key(&scenario_id) {
                continue;
            }
            let records = r.get::<i64, _>(1) as u64;
            let points = ScenarioStatistics::decode_points(scenario_id, r.get(7), records)?;
            out.push(ScenarioStatistics {
                scenario_id,
                fingerprint: SampleFingerprint {
                    records,
                    sample_sha256: r.get(2),
                    replicates: r.get::<i64, _>(3) as u32,
                    seed: r.get::<i64, _>(4) as u64,
                    method_version: r.get::<i64, _>(5) as u32,
                    format_version: r.get::<i64, _>(6) as u32,
                },
                points,
                computed_ms: r.get(8),
            });
        }
        Ok(out)
    }
}

/// Closes every connection of a pool. Closing the last connection checkpoints the write-ahead log
/// into the database file. A connection returned to the pool while it was closing can be left idle in
/// it (sqlx closes the idle ones it finds before waiting for the others): close again until none is
/// left (at most 2 s).
pub(super) async fn close_pool(pool: &SqlitePool) {
    pool.close().await;
    for _ in 0..200 {
        if pool.size() == 0 {
            break;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
        pool.close().await;
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]

    use super::*;

    /// A database of the first schema (0001 only) with one result is read by this build through a
    /// migrated copy: the deck columns are empty, the stored maxima keep their meaning (the whole
    /// crossing), and the file itself is not changed (readers never write).
    #[tokio::test]
    async fn a_first_schema_database_gains_empty_deck_columns() {
        let dir = tempfile::tempdir().unwrap();
        let first = dir.path().join("first");
        std::fs::create_dir(&first).unwrap();
        std::fs::write(
            first.join("0001_campaign_store.sql"),
            include_str!("../../../migrations/0001_campaign_store.sql"),
        )
        .unwrap();
        let db = dir.path().join("old.wvbi.sqlite");
        let pool = SqlitePoolOptions::new()
            .connect_with(options(&db, true, 1024, true))
            .await
            .unwrap();
        sqlx::migrate::Migrator::new(first.as_path())
            .await
            .unwrap()
            .run(&pool)
            .await
            .unwrap();
        for sql in [
            "INSERT INTO scenarios VALUES (1, 110.0, 4, 28.16, 'vehicle1', 110000, 0, 2200, 1)",
            "INSERT INTO chains VALUES (1, 1, 0, 7, 9)",
            "INSERT INTO speeds VALUES (1, 50.0, 'mph', 22.352, 80.4672)",
            "INSERT INTO jobs (id, chain_id, speed_id, state, attempts) VALUES (1, 1, 1, 'done', 1)",
            "INSERT INTO results VALUES (1, 1, 0.6, 33.6, 502.3, 0.7, 27.9, 374.0, 1.01, 33.8, 505.0, \
             1.01, 33.8, 505.0, 'yawing', 7101, '1', 1, 20, 7, 9, 0)",
        ] {
            sqlx::query(sql).execute(&pool).await.unwrap();
        }
        // The database as an old wvbi leaves it: in WAL mode, everything checkpointed, no file beside
        // it. (A closed pool sometimes leaves its `-wal` and `-shm` behind for a while, and a reader
        // that finds a `-wal` must read through it; so the test reads a copy of the main file.)
        sqlx::query("PRAGMA wal_checkpoint(TRUNCATE)")
            .execute(&pool)
            .await
            .unwrap();
        close_pool(&pool).await;
        let written = db;
        let dir = tempfile::tempdir().unwrap();
        let db = dir.path().join("old.wvbi.sqlite");
        std::fs::copy(&written, &db).unwrap();
        let bytes = std::fs::read(&db).unwrap();

        let s = SqliteStore::open_reader(&db).await.unwrap();
        let rs = s.results(&Filter::default()).await.unwrap();
        assert_eq!(rs.len(), 1);
        let r = &rs[0].result;
        assert_eq!(r.eta[3].map(|m| m.value), Some(1.01));
        assert_eq!(r.governing, Some(Governing::Yawing));
        assert_eq!((r.deck_eta, r.deck_governing), ([None; 4], None));
        let view: (f64, Option<f64>) =
            sqlx::query_as("SELECT eta_g, deck_eta_g FROM job_results WHERE job_id = 1")
                .fetch_one(s.pool())
                .await
                .unwrap();
        assert_eq!(view, (1.01, None));
        s.close().await;
        assert_eq!(std::fs::read(&db).unwrap(), bytes, "the file is unchanged");
        let beside: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with("old.wvbi.sqlite"))
            .collect();
        assert_eq!(beside, ["old.wvbi.sqlite"], "no file left beside it");
    }
}
