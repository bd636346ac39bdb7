//! What can go wrong in a store. Messages name the database file where one is involved.

use std::path::PathBuf;

/// A store error.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StoreError {
    /// The database file does not exist and may not be created.
    #[error("{}: no such database (run `wvbi run` or `wvbi serve` on a campaign first, or give --db)", .0.display())]
    NoDatabase(PathBuf),
    /// The database cannot be opened.
    #[error("{}: cannot open the database: {source}", path.display())]
    Open {
        path: PathBuf,
        #[source]
        source: sqlx::Error,
    },
    /// The database's schema does not match this build's migrations.
    #[error("{}: the database's schema does not match this wvbi's migrations: {source}", path.display())]
    Schema {
        path: PathBuf,
        #[source]
        source: sqlx::migrate::MigrateError,
    },
    /// The file is not a wvbi campaign database (nothing was changed).
    #[error("{}: not a wvbi campaign database: {why}; nothing was changed", path.display())]
    NotCampaign { path: PathBuf, why: String },
    /// The database's applied migrations are not this build's (nothing was changed).
    #[error("{}: the database's schema does not match this wvbi's migrations: {why}; nothing was changed", path.display())]
    SchemaMismatch { path: PathBuf, why: String },
    /// The disk of the database is full (SQLite's SQLITE_FULL after a checkpoint and a second try).
    #[error(
        "{}: the disk is full: the database is {} KiB and its write-ahead log grows to {} KiB between \
         checkpoints, so {} needs at least {} KiB free (plus the database's growth, about 0.5 KiB per \
         result still to come); {}; nothing committed is lost: free some space and run again to resume",
        db.display(), db_bytes / 1024, wal_limit_bytes / 1024, dir.display(), (wal_limit_bytes + 65536) / 1024,
        if *checkpointed { "the log was checkpointed into the database" } else { "the log could not be checkpointed (the database could not grow)" }
    )]
    DiskFull {
        db: PathBuf,
        dir: PathBuf,
        db_bytes: u64,
        wal_limit_bytes: u64,
        checkpointed: bool,
    },
    /// Another coordinator holds the database.
    #[error("{}: another coordinator (`wvbi run` or `wvbi serve`) is running on this database", .0.display())]
    Locked(PathBuf),
    /// A file beside the database cannot be read or written.
    #[error("{}: {what}: {source}", path.display())]
    Io {
        path: PathBuf,
        what: &'static str,
        #[source]
        source: std::io::Error,
    },
    /// The database holds no campaign yet.
    #[error("the database holds no campaign")]
    NoCampaign,
    /// The campaign cannot be expanded into jobs.
    #[error("{campaign}: {reason}")]
    Campaign { campaign: String, reason: String },
    /// The new campaign differs from the stored one in ways that would change results.
    #[error(
        "{campaign}: the campaign differs from the one in the database in ways that would change results \
         already computed; only records, angles, gusts, vehicles and speeds may be added. Changes:\n  {}",
        changes.join("\n  ")
    )]
    CampaignChanged {
        campaign: String,
        changes: Vec<String>,
    },
    /// A stored campaign file cannot be read back.
    #[error("{0}")]
    Config(#[from] wvbi_core::ConfigError),
    /// A job id that does not exist.
    #[error("--job {id}: no such job (ids 1 to {jobs})")]
    NoSuchJob { id: u64, jobs: u64 },
    /// The stored data break the store's own rules (the database was edited by hand).
    #[error("the database is inconsistent: {0}; was it edited by hand?")]
    Corrupt(String),
    /// A job state name the store does not know.
    #[error("the database is inconsistent: {0}; was it edited by hand?")]
    UnknownState(#[from] crate::scheduler::UnknownState),
    /// The writer failed before and stopped committing.
    #[error("the store writer has stopped: {0}")]
    WriterStopped(String),
    /// A query failed.
    #[error("database: {0}")]
    Sqlx(#[from] sqlx::Error),
}
