//! How the SQLite store opens a file: what a file must be to be read or served, opened read-only for
//! readers, and the checkpoint policy of the write-ahead log.
//!
//! Rules (`docs/store.md`, "Opening"):
//! - a reader (`status`, `results`, `failed`, `backup`, `simulate --job`, `report`) opens the file
//!   read-only (`SQLITE_OPEN_READONLY`) and never creates a schema, applies a migration or leaves a
//!   file behind; a database no coordinator is writing is opened `immutable` when it is still in WAL
//!   mode without its log (closed by an older wvbi), so that a read-only directory works;
//! - a file is a campaign database only if it is an SQLite file whose `_sqlx_migrations` are a prefix of
//!   this build's migrations with the same checksums; anything else is refused, naming the file, before
//!   anything is opened for writing: a directory, an empty file (for readers), a text file, another
//!   application's SQLite file (also for `run` and `serve`, which create the schema only in a missing or
//!   empty file, or an SQLite file without tables);
//! - a database of an older schema is read through a migrated copy in a temporary directory (the file
//!   itself is not touched);
//! - a coordinator closing the database leaves it in rollback-journal mode (checkpointed, no `-wal` or
//!   `-shm`), so that readers need nothing but the file.

use std::path::{Path, PathBuf};
use std::time::Duration;

use sqlx::sqlite::{SqliteConnectOptions, SqlitePoolOptions};
use sqlx::{ConnectOptions, SqlitePool};

use super::sqlite::MIGRATOR;
use super::StoreError;

/// What a path holds, from its metadata and first 100 bytes (nothing is opened for writing).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum FileKind {
    Missing,
    Directory,
    Empty,
    NotSqlite,
    /// An SQLite 3 file; `wal`: its header says WAL mode.
    Sqlite {
        wal: bool,
    },
}

/// Reads what `path` is.
pub(super) fn file_kind(path: &Path) -> Result<FileKind, StoreError> {
    let meta = match std::fs::metadata(path) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(FileKind::Missing),
        Err(source) => {
            return Err(StoreError::Io {
                path: path.to_path_buf(),
                what: "cannot read",
                source,
            })
        }
    };
    if meta.is_dir() {
        return Ok(FileKind::Directory);
    }
    if meta.len() == 0 {
        return Ok(FileKind::Empty);
    }
    let mut head = [0u8; 100];
    let n = {
        use std::io::Read;
        let mut f = std::fs::File::open(path).map_err(|source| StoreError::Io {
            path: path.to_path_buf(),
            what: "cannot read",
            source,
        })?;
        let mut n = 0;
        while n < head.len() {
            match f.read(&mut head[n..]) {
                Ok(0) => break,
                Ok(k) => n += k,
                Err(source) => {
                    return Err(StoreError::Io {
                        path: path.to_path_buf(),
                        what: "cannot read",
                        source,
                    })
                }
            }
        }
        n
    };
    if n < head.len() || &head[..16] != b"SQLite format 3\0" {
        return Ok(FileKind::NotSqlite);
    }
    // Bytes 18 and 19: file format write and read versions, 2 in WAL mode.
    Ok(FileKind::Sqlite {
        wal: head[18] == 2 || head[19] == 2,
    })
}

/// A file beside the database: `<db><suffix>`.
pub(super) fn beside(db: &Path, suffix: &str) -> PathBuf {
    PathBuf::from(format!("{}{suffix}", db.display()))
}

/// Whether a coordinator holds `<db>.lock` now (the lock file is only opened for reading).
fn coordinator_running(db: &Path) -> bool {
    let Ok(f) = std::fs::File::open(beside(db, ".lock")) else {
        return false;
    };
    match f.try_lock_shared() {
        Ok(()) => {
            let _ = f.unlock();
            false
        }
        Err(_) => true,
    }
}

fn not_campaign(path: &Path, why: impl Into<String>) -> StoreError {
    StoreError::NotCampaign {
        path: path.to_path_buf(),
        why: why.into(),
    }
}

/// Refuses what cannot be a campaign database to read.
fn readable_kind(path: &Path) -> Result<bool, StoreError> {
    match file_kind(path)? {
        FileKind::Missing => Err(StoreError::NoDatabase(path.to_path_buf())),
        FileKind::Directory => Err(not_campaign(path, "it is a directory")),
        FileKind::Empty => Err(not_campaign(path, "it is an empty file")),
        FileKind::NotSqlite => Err(not_campaign(path, "it is not an SQLite database")),
        FileKind::Sqlite { wal } => Ok(wal),
    }
}

/// Read-only connection options; `immutable`: the file cannot change while it is open.
fn read_only_options(path: &Path, immutable: bool) -> SqliteConnectOptions {
    SqliteConnectOptions::new()
        .filename(path)
        .read_only(true)
        .immutable(immutable)
        .create_if_missing(false)
        .busy_timeout(Duration::from_secs(30))
        .pragma("cache_size", "-1024")
        .log_statements(log::LevelFilter::Off)
}

/// A read-only pool on an existing file that is an SQLite database (not yet known to be a campaign's).
pub(super) async fn read_only_pool(path: &Path) -> Result<SqlitePool, StoreError> {
    let wal = readable_kind(path)?;
    // In WAL mode without a log and with no coordinator on it, nobody is writing: read it as it is,
    // without creating `-wal` and `-shm` (which a read-only directory would refuse anyway).
    let immutable = wal && !beside(path, "-wal").exists() && !coordinator_running(path);
    SqlitePoolOptions::new()
        .max_connections(2)
        .connect_with(read_only_options(path, immutable))
        .await
        .map_err(|source| StoreError::Open {
            path: path.to_path_buf(),
            source,
        })
}

/// Where a database's schema stands against this build's migrations.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Schema {
    /// No table at all: an SQLite file nothing was written into.
    Blank,
    /// Every migration of this build applied.
    Current,
    /// A prefix of them (`applied` of `known`).
    Older { applied: usize, known: usize },
}

/// Checks that the database behind `pool` is a wvbi campaign database: its applied migrations are
/// this build's, with the same checksums.
pub(super) async fn schema(pool: &SqlitePool, path: &Path) -> Result<Schema, StoreError> {
    let open = |source| StoreError::Open {
        path: path.to_path_buf(),
        source,
    };
    let tables: Vec<String> = sqlx::query_scalar(
        "SELECT name FROM sqlite_master WHERE type = 'table' AND name NOT LIKE 'sqlite_%' ORDER BY name",
    )
    .fetch_all(pool)
    .await
    .map_err(|e| match e {
        // "file is not a database" and the like: a damaged or encrypted file.
        sqlx::Error::Database(d) => not_campaign(path, format!("SQLite cannot read it: {}", d.message())),
        e => open(e),
    })?;
    if tables.is_empty() {
        return Ok(Schema::Blank);
    }
    if !tables.iter().any(|t| t == "_sqlx_migrations") {
        let mut names = tables
            .iter()
            .take(5)
            .cloned()
            .collect::<Vec<_>>()
            .join(", ");
        if tables.len() > 5 {
            names.push_str(", …");
        }
        return Err(not_campaign(
            path,
            format!("an SQLite database of another application (tables {names})"),
        ));
    }
    let applied: Vec<(i64, Vec<u8>)> = sqlx::query_as(
        "SELECT version, checksum FROM _sqlx_migrations WHERE success ORDER BY version",
    )
    .fetch_all(pool)
    .await
    .map_err(open)?;
    let known: Vec<_> = MIGRATOR
        .iter()
        .filter(|m| m.migration_type.is_up_migration())
        .collect();
    for (i, (version, checksum)) in applied.iter().enumerate() {
        let Some(m) = known.get(i).filter(|m| m.version == *version) else {
            return Err(StoreError::SchemaMismatch {
                path: path.to_path_buf(),
                why: format!(
                    "it has migration {version}, which this wvbi does not know (a newer wvbi wrote it?)"
                ),
            });
        };
        if m.checksum.as_ref() != checksum.as_slice() {
            return Err(StoreError::SchemaMismatch {
                path: path.to_path_buf(),
                why: format!("its migration {version} differs from this wvbi's"),
            });
        }
    }
    if applied.len() == known.len() {
        Ok(Schema::Current)
    } else {
        Ok(Schema::Older {
            applied: applied.len(),
            known: known.len(),
        })
    }
}

/// What a coordinator may do with `path` (checked before its lock or any file is created): create
/// the campaign in a missing or empty file or a blank SQLite file, or serve a campaign database.
pub(super) async fn check_servable(path: &Path) -> Result<(), StoreError> {
    match file_kind(path)? {
        FileKind::Missing | FileKind::Empty => Ok(()),
        FileKind::Directory => Err(not_campaign(path, "it is a directory")),
        FileKind::NotSqlite => Err(not_campaign(path, "it is not an SQLite database")),
        FileKind::Sqlite { .. } => {
            let pool = read_only_pool(path).await?;
            let s = schema(&pool, path).await;
            pool.close().await;
            s.map(|_| ())
        }
    }
}

/// Leaves a database the coordinator has closed in rollback-journal mode: checkpointed, without
/// `-wal` and `-shm`, so that readers need only the file (also in a read-only directory). Not
/// possible while another process has it open; then it stays in WAL mode, which readers handle too.
pub(super) async fn leave_in_rollback_mode(path: &Path) {
    let opts = SqliteConnectOptions::new()
        .filename(path)
        .create_if_missing(false)
        .busy_timeout(Duration::from_secs(1))
        .log_statements(log::LevelFilter::Off);
    // The switch needs the database alone, which the busy timeout does not wait for (and SQLite
    // answers the mode it stayed in rather than an error): a connection of this process may take a
    // moment to let go.
    let mut last = String::new();
    for _ in 0..40 {
        match sqlx::Connection::connect_with(&opts).await {
            Ok(c) => {
                let mut c: sqlx::SqliteConnection = c;
                let mode: Result<String, _> = sqlx::query_scalar("PRAGMA journal_mode = DELETE")
                    .fetch_one(&mut c)
                    .await;
                let _ = sqlx::Connection::close(c).await;
                match mode {
                    Ok(m) if m.eq_ignore_ascii_case("delete") => return,
                    Ok(m) => last = format!("SQLite kept journal mode {m}"),
                    Err(e) => last = e.to_string(),
                }
            }
            Err(e) => last = e.to_string(),
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    tracing::info!(
        "{}: left in WAL mode (another process has it open?): {last}",
        path.display()
    );
}

/// The write-ahead log's checkpoint threshold for a database of `db_pages` pages: half the database,
/// at least 256 pages (1 MiB of 4 KiB pages) and at most 4096 (16 MiB). The log is truncated back to
/// this size after each checkpoint (`journal_size_limit`), so the disk needs the database, up to half
/// of it again (at least 1 MiB) and one group commit beyond. (A quarter cost `bench farm` about a
/// fifth of its throughput; `docs/store.md`.)
pub(super) fn wal_pages(db_pages: i64) -> i64 {
    (db_pages / 2).clamp(256, 4096)
}

/// Whether an error is SQLite's "database or disk is full" (SQLITE_FULL, 13).
pub(super) fn is_disk_full(e: &StoreError) -> bool {
    match e {
        StoreError::Sqlx(sqlx::Error::Database(d)) => {
            d.code().is_some_and(|c| c == "13") || d.message().contains("disk is full")
        }
        StoreError::Sqlx(sqlx::Error::Io(io)) => io.raw_os_error() == Some(28),
        _ => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_wal_threshold_is_half_the_database_within_1_and_16_mib() {
        assert_eq!(wal_pages(0), 256);
        assert_eq!(wal_pages(4000), 2000);
        assert_eq!(wal_pages(1 << 20), 4096);
    }
}
