//! `wvbi verify`: whether a campaign database is sound (SQLite's integrity and foreign-key checks and
//! the farm's cross-table invariants; docs/store.md, "Verifying a database").

use std::path::PathBuf;

use anyhow::{bail, Result};

use wvbi_coordinator::store::CampaignStore;

use super::db::{find_db, open, runtime};

/// Check a campaign database: SQLite's integrity and foreign-key checks, and that results, job states
/// and critical speeds agree. Exit status 1 when a problem is found. Reads only, also while a
/// coordinator runs on it.
#[derive(clap::Args)]
pub struct VerifyArgs {
    /// The campaign database (default: the only *.wvbi.sqlite in the current directory).
    #[arg(long)]
    pub db: Option<PathBuf>,
    /// Print what was checked as one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// `wvbi verify`.
pub fn verify(a: VerifyArgs) -> Result<()> {
    let db = find_db(a.db)?;
    runtime()?.block_on(async move {
        let store = open(&db).await?;
        let v = store.verify().await;
        store.close().await;
        let v = v?;
        let problems = v.problems();
        if a.json {
            let mut j = serde_json::to_value(&v)?;
            j["problems"] = serde_json::to_value(&problems)?;
            outln!("{}", serde_json::to_string(&j)?);
        } else {
            outln!(
                "{}: {} jobs, {} results, {} critical speeds; integrity_check {}, {} foreign-key violations",
                db.display(),
                v.jobs,
                v.results,
                v.critical_speeds,
                v.integrity_check.join("; "),
                v.foreign_key_violations
            );
        }
        if !problems.is_empty() {
            bail!("{}: {}", db.display(), problems.join("; "));
        }
        if !a.json {
            outln!("sound: no problem found");
        }
        Ok(())
    })
}
