//! The SQLite store's single writer: one connection that commits queued write sets in one transaction
//! each time it wakes (group commit), so that many small reports cost one commit.

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::Arc;

use sqlx::{Connection, QueryBuilder, SqliteConnection};
use tokio::sync::{mpsc, oneshot};

use super::{now_ms, sqlite_open, StoreError, WriteSet};
use crate::metrics::Histogram;

type Ack = oneshot::Sender<Result<(), String>>;

/// A handle on the writer task; the task ends when every handle is dropped.
#[derive(Clone)]
pub(super) struct Writer {
    tx: mpsc::UnboundedSender<(WriteSet, Ack)>,
}

/// Write sets committed together at most.
const GROUP: usize = 256;

impl Writer {
    /// Starts the writer task on `conn`, a connection to the database `db`.
    /// Each committed transaction's duration goes to `commits`.
    pub(super) fn start(
        mut conn: SqliteConnection,
        db: PathBuf,
        commits: Arc<Histogram>,
    ) -> (Writer, tokio::task::JoinHandle<()>) {
        let (tx, mut rx) = mpsc::unbounded_channel::<(WriteSet, Ack)>();
        let handle = tokio::spawn(async move {
            // Once a commit failed, memory is ahead of the database: refuse everything after it.
            let mut failed: Option<String> = None;
            let mut wal = WalPolicy::default();
            wal.update(&mut conn).await;
            while let Some(first) = rx.recv().await {
                let mut batch = vec![first];
                while batch.len() < GROUP {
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
                let t0 = std::time::Instant::now();
                let mut res = commit_batch(&mut conn, &batch).await;
                if res.as_ref().is_err_and(sqlite_open::is_disk_full) {
                    // The batch was rolled back. Move the log into the database and truncate it, which
                    // frees its space, and try once more.
                    let ck = execute(&mut conn, "PRAGMA wal_checkpoint(TRUNCATE)".into()).await;
                    tracing::warn!(
                        "{}: the disk is full; checkpointed the write-ahead log ({}) and trying again",
                        db.display(),
                        if ck.is_ok() { "done" } else { "incomplete" }
                    );
                    res = commit_batch(&mut conn, &batch).await;
                    if res.as_ref().is_err_and(sqlite_open::is_disk_full) {
                        res = Err(wal.disk_full(&db, ck.is_ok()));
                    }
                }
                if res.is_ok() {
                    commits.observe(t0.elapsed());
                    wal.committed(&mut conn).await;
                }
                let res = res.map_err(|e| e.to_string());
                if let Err(e) = &res {
                    tracing::error!("store write failed: {e}");
                    failed = Some(e.clone());
                }
                for (_, ack) in batch {
                    let _ = ack.send(res.clone());
                }
            }
            let _ = conn.close().await;
        });
        (Writer { tx }, handle)
    }

    /// Resolves once everything queued before it is committed (an empty set through the queue).
    pub(super) async fn barrier(&self) -> Result<(), StoreError> {
        let (ack, done) = oneshot::channel();
        self.tx
            .send((WriteSet::default(), ack))
            .map_err(|_| StoreError::WriterStopped("the writer task ended".into()))?;
        done.await
            .map_err(|_| StoreError::WriterStopped("the writer task ended".into()))?
            .map_err(StoreError::WriterStopped)
    }

    /// Queues a write set now (so that sets queued under a lock keep their order) and returns a future
    /// that resolves once it is committed.
    pub(super) fn commit_queued(
        &self,
        w: WriteSet,
    ) -> impl std::future::Future<Output = Result<(), StoreError>> + Send + 'static {
        let stopped = || StoreError::WriterStopped("the writer task ended".into());
        let done = if w.is_empty() {
            None
        } else {
            let (ack, done) = oneshot::channel();
            Some(self.tx.send((w, ack)).ok().map(|_| done))
        };
        async move {
            match done {
                None => Ok(()),
                Some(None) => Err(stopped()),
                Some(Some(done)) => done
                    .await
                    .map_err(|_| stopped())?
                    .map_err(StoreError::WriterStopped),
            }
        }
    }
}

/// A boxed future of the writer's helpers (boxed so that the writer task's future stays `Send` for
/// every lifetime, which sqlx's executors otherwise fail to prove).
type Boxed<'a, T> = std::pin::Pin<Box<dyn std::future::Future<Output = T> + Send + 'a>>;

/// Commits a batch of write sets in one transaction (rolled back whole on error).
fn commit_batch<'a>(
    conn: &'a mut SqliteConnection,
    batch: &'a [(WriteSet, Ack)],
) -> Boxed<'a, Result<(), StoreError>> {
    Box::pin(async move {
        let now = now_ms();
        let mut t = conn.begin().await?;
        for (w, _) in batch {
            write_set(&mut t, w, now).await?;
        }
        t.commit().await?;
        Ok(())
    })
}

/// Runs one statement without parameters.
fn execute<'a>(conn: &'a mut SqliteConnection, sql: String) -> Boxed<'a, Result<(), StoreError>> {
    Box::pin(async move {
        sqlx::query(&sql).execute(&mut *conn).await?;
        Ok(())
    })
}

/// The database's page count and page size.
fn db_pages(conn: &mut SqliteConnection) -> Boxed<'_, Result<(i64, i64), StoreError>> {
    Box::pin(async move {
        Ok(sqlx::query_as(
            "SELECT (SELECT page_count FROM pragma_page_count()), (SELECT page_size FROM pragma_page_size())",
        )
        .fetch_one(&mut *conn)
        .await?)
    })
}

/// The writer's checkpoint threshold, kept at [`sqlite_open::wal_pages`] of the database's size: read
/// again every `RECHECK` commits (the database grows slowly), set only when it changes.
#[derive(Default)]
struct WalPolicy {
    pages: i64,
    page_size: i64,
    commits: u32,
}

impl WalPolicy {
    const RECHECK: u32 = 256;

    async fn committed(&mut self, conn: &mut SqliteConnection) {
        self.commits += 1;
        if self.commits.is_multiple_of(Self::RECHECK) {
            self.update(conn).await;
        }
    }

    async fn update(&mut self, conn: &mut SqliteConnection) {
        let Ok((count, page_size)) = db_pages(conn).await else {
            return;
        };
        let pages = sqlite_open::wal_pages(count);
        if pages == self.pages {
            return;
        }
        let set = async {
            execute(conn, format!("PRAGMA wal_autocheckpoint = {pages}")).await?;
            execute(
                conn,
                format!("PRAGMA journal_size_limit = {}", pages * page_size),
            )
            .await
        };
        if set.await.is_ok() {
            (self.pages, self.page_size) = (pages, page_size);
        }
    }

    /// The error of a disk still full after a checkpoint: where, and how much room the store needs.
    fn disk_full(&self, db: &std::path::Path, checkpointed: bool) -> StoreError {
        let dir = match db.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        StoreError::DiskFull {
            db: db.to_path_buf(),
            dir,
            db_bytes: std::fs::metadata(db).map_or(0, |m| m.len()),
            wal_limit_bytes: (self.pages * self.page_size.max(512)) as u64,
            checkpointed,
        }
    }
}

/// Rows per multi-row result insert.
const RESULT_CHUNK: usize = 64;

fn insert_results_sql(rows: usize) -> String {
    let row = format!("({})", vec!["?"; 35].join(", "));
    format!(
        "INSERT INTO results ({RESULT_COLUMNS}) VALUES {} ON CONFLICT (job_id) DO NOTHING",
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

async fn write_workers(
    conn: &mut SqliteConnection,
    w: &WriteSet,
    now: i64,
) -> Result<(), StoreError> {
    for chunk in w.workers.chunks(1000) {
        let mut q = QueryBuilder::new(
            "INSERT INTO workers (id, name, hostname, threads, cache_mb, solver_version, cpu_features, instance_id, credential, registered_ms, last_seen_ms) ",
        );
        q.push_values(chunk, |mut b, r| {
            b.push_bind(r.id as i64)
                .push_bind(&r.name)
                .push_bind(&r.hostname)
                .push_bind(r.threads as i64)
                .push_bind(r.cache_mb as i64)
                .push_bind(&r.solver_version)
                .push_bind(&r.cpu_features)
                .push_bind(&r.instance_id)
                .push_bind(&r.credential)
                .push_bind(now)
                .push_bind(now);
        });
        // A worker registering again under its instance's id: its row is updated.
        q.push(
            " ON CONFLICT (id) DO UPDATE SET name = excluded.name, hostname = excluded.hostname, \
             threads = excluded.threads, cache_mb = excluded.cache_mb, \
             solver_version = excluded.solver_version, cpu_features = excluded.cpu_features, \
             last_seen_ms = excluded.last_seen_ms",
        );
        q.build().execute(&mut *conn).await?;
    }
    Ok(())
}

/// Job updates go in groups that share everything but the id (a lease batch shares its owner,
/// deadline and usually its attempt; every result of a report is `done`): one statement per group,
/// with the ids as a JSON array of integers joined by rowid.
async fn write_jobs(conn: &mut SqliteConnection, w: &WriteSet, now: i64) -> Result<(), StoreError> {
    let mut groups: HashMap<UpdateShape, Vec<u64>> = HashMap::new();
    for u in &w.jobs {
        groups
            .entry((
                u.status.as_str(),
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
        let ids = serde_json::to_string(&ids)
            .map_err(|e| StoreError::Corrupt(format!("job ids: {e}")))?;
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
        .bind(ids)
        .execute(&mut *conn)
        .await?;
    }
    Ok(())
}

/// Floats go as bound parameters (exact). Rows go in statements of RESULT_CHUNK rows, then of 8, then
/// one by one: three statement texts, each prepared once and cached by the connection.
async fn write_results(
    conn: &mut SqliteConnection,
    w: &WriteSet,
    now: i64,
) -> Result<(), StoreError> {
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
                .bind(r.governing.map(|g| g.as_str()))
                .bind(r.steps as i64)
                .bind(r.solver_version.clone())
                .bind(r.worker_id as i64)
                .bind(r.wall_time_ms as i64)
                .bind(r.wind_seed as i64)
                .bind(r.road_seed as i64)
                .bind(now);
            for m in &r.deck_eta {
                q = q
                    .bind(m.map(|m| m.value))
                    .bind(m.map(|m| m.t_s))
                    .bind(m.map(|m| m.x_m));
            }
            q = q.bind(r.deck_governing.map(|g| g.as_str()));
        }
        q.execute(&mut *conn).await?;
    }
    Ok(())
}

/// The columns `results` and `superseded_results` share.
const RESULT_COLUMNS: &str =
    "job_id, attempt, eta_o, eta_o_t_s, eta_o_x_m, eta_s, eta_s_t_s, eta_s_x_m, \
     eta_y, eta_y_t_s, eta_y_x_m, eta_g, eta_g_t_s, eta_g_x_m, governing, steps, solver_version, \
     worker_id, wall_time_ms, wind_seed, road_seed, reported_ms, \
     deck_eta_o, deck_eta_o_t_s, deck_eta_o_x_m, deck_eta_s, deck_eta_s_t_s, deck_eta_s_x_m, \
     deck_eta_y, deck_eta_y_t_s, deck_eta_y_x_m, deck_eta_g, deck_eta_g_t_s, deck_eta_g_x_m, \
     deck_governing";

/// Moves superseded results into the audit table (copied whole, then removed from `results`).
async fn write_superseded(
    conn: &mut SqliteConnection,
    w: &WriteSet,
    now: i64,
) -> Result<(), StoreError> {
    if w.superseded.is_empty() {
        return Ok(());
    }
    let copy = format!(
        "INSERT INTO superseded_results (request_id, credential, superseded_ms, {RESULT_COLUMNS}) \
         SELECT ?, ?, ?, {RESULT_COLUMNS} FROM results WHERE job_id = ?"
    );
    for x in &w.superseded {
        sqlx::query(&copy)
            .bind(x.request_id)
            .bind(&x.credential)
            .bind(now)
            .bind(x.job_id as i64)
            .execute(&mut *conn)
            .await?;
        sqlx::query("DELETE FROM results WHERE job_id = ?")
            .bind(x.job_id as i64)
            .execute(&mut *conn)
            .await?;
    }
    Ok(())
}

async fn write_set(conn: &mut SqliteConnection, w: &WriteSet, now: i64) -> Result<(), StoreError> {
    write_superseded(conn, w, now).await?;
    write_workers(conn, w, now).await?;
    write_jobs(conn, w, now).await?;
    write_results(conn, w, now).await?;
    for c in &w.critical {
        match c.value {
            Some(v) => {
                sqlx::query(
                    "INSERT INTO critical_speeds (chain_id, vc_m_s, vc_kmh, censored, first_accident_kmh, decided_ms, \
                     vc_speed, governing) VALUES (?, ?, ?, ?, ?, ?, ?, ?) ON CONFLICT (chain_id) DO UPDATE SET \
                     vc_m_s = excluded.vc_m_s, vc_kmh = excluded.vc_kmh, censored = excluded.censored, \
                     first_accident_kmh = excluded.first_accident_kmh, decided_ms = excluded.decided_ms, \
                     vc_speed = excluded.vc_speed, governing = excluded.governing",
                )
                .bind(c.chain_id as i64)
                .bind(v.m_s)
                .bind(v.kmh)
                .bind(v.censored)
                .bind(v.first_accident_kmh)
                .bind(now)
                .bind(v.speed)
                .bind(v.governing.map(|g| g.as_str()))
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
    for a in &w.adaptive {
        sqlx::query(
            "INSERT INTO adaptive_scenarios (scenario_id, released, evaluated, mean_vc_kmh, w95_normalised, need, \
             target_w95, max_records, stage, updated_ms) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?) \
             ON CONFLICT (scenario_id) DO UPDATE SET released = excluded.released, evaluated = excluded.evaluated, \
             mean_vc_kmh = excluded.mean_vc_kmh, w95_normalised = excluded.w95_normalised, need = excluded.need, \
             target_w95 = excluded.target_w95, max_records = excluded.max_records, stage = excluded.stage, \
             updated_ms = excluded.updated_ms",
        )
        .bind(a.scenario_id)
        .bind(a.released as i64)
        .bind(a.evaluated as i64)
        .bind(a.mean_vc_kmh)
        .bind(a.w95_normalised)
        .bind(a.need.map(|n| n.min(i64::MAX as u64) as i64))
        .bind(a.target_w95)
        .bind(a.max_records as i64)
        .bind(&a.stage)
        .bind(now)
        .execute(&mut *conn)
        .await?;
    }
    for s in &w.seen {
        sqlx::query("UPDATE workers SET last_seen_ms = ?, results = results + ? WHERE id = ?")
            .bind(s.at_ms)
            .bind(s.results as i64)
            .bind(s.id as i64)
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
