//! What the database commands share: the async runtime, which database a command means, opening it.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use wvbi_coordinator::store::SqliteStore;

/// The runtime of the farm commands.
pub fn runtime() -> Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("cannot start the async runtime")
}

/// The database to query: `--db`, or the only `*.wvbi.sqlite` in the current directory.
pub fn find_db(db: Option<PathBuf>) -> Result<PathBuf> {
    if let Some(d) = db {
        return Ok(d);
    }
    let mut found: Vec<PathBuf> = std::fs::read_dir(".")?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.to_string_lossy().ends_with(".wvbi.sqlite"))
        .collect();
    found.sort();
    match found.len() {
        1 => Ok(found.remove(0)),
        0 => bail!("no *.wvbi.sqlite database in the current directory; give --db"),
        _ => bail!(
            "several databases here ({}); choose one with --db",
            found
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// Opens an existing campaign database read-only (the queries: nothing is written, created or
/// migrated; a file that is not a campaign database is refused, naming it).
pub async fn open(db: &Path) -> Result<SqliteStore> {
    Ok(SqliteStore::open_reader(db).await?)
}

/// Opens an existing campaign database to leave a request in it (`wvbi retry`).
pub async fn open_for_request(db: &Path) -> Result<SqliteStore> {
    Ok(SqliteStore::open_existing(db).await?)
}
