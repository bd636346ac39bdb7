//! `wvbi verify`: whether a campaign database is sound after whatever happened to it (a crash, a full
//! disk, a killed coordinator): SQLite's own checks and the farm's invariants between its tables
//! (docs/store.md, "Verifying a database").

use serde::Serialize;

use super::{SqliteStore, StoreError};

/// What [`SqliteStore::verify`] found. The database is sound when [`Verification::problems`] is empty.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Verification {
    /// The rows of `PRAGMA integrity_check`: `["ok"]` for a sound file.
    pub integrity_check: Vec<String>,
    /// Rows of `PRAGMA foreign_key_check`: references to a row that does not exist.
    pub foreign_key_violations: u64,
    /// Jobs marked done that have no result.
    pub done_without_result: u64,
    /// Results whose job is not marked done.
    pub result_of_unfinished_job: u64,
    /// Critical speeds (V_c) of a chain with a job still to run (waiting, ready or leased).
    pub vc_of_undecided_chain: u64,
    /// Jobs, results and critical speeds counted.
    pub jobs: u64,
    pub results: u64,
    pub critical_speeds: u64,
}

impl Verification {
    /// Each problem found, as a sentence; empty when the database is sound.
    pub fn problems(&self) -> Vec<String> {
        let mut out = Vec::new();
        if self.integrity_check != ["ok"] {
            out.push(format!(
                "PRAGMA integrity_check: {}",
                self.integrity_check.join("; ")
            ));
        }
        for (n, one, many) in [
            (
                self.foreign_key_violations,
                "row refers to a row that does not exist (PRAGMA foreign_key_check)",
                "rows refer to a row that does not exist (PRAGMA foreign_key_check)",
            ),
            (
                self.done_without_result,
                "job is marked done but has no result",
                "jobs are marked done but have no result",
            ),
            (
                self.result_of_unfinished_job,
                "result belongs to a job not marked done",
                "results belong to jobs not marked done",
            ),
            (
                self.vc_of_undecided_chain,
                "critical speed belongs to a chain with jobs still to run (the next start of the coordinator clears it)",
                "critical speeds belong to chains with jobs still to run (the next start of the coordinator clears them)",
            ),
        ] {
            match n {
                0 => {}
                1 => out.push(format!("1 {one}")),
                _ => out.push(format!("{n} {many}")),
            }
        }
        out
    }
}

impl SqliteStore {
    /// Runs SQLite's integrity and foreign-key checks and the farm's cross-table invariants. Reads
    /// only; works on a reader store.
    pub async fn verify(&self) -> Result<Verification, StoreError> {
        let pool = self.pool();
        let integrity_check: Vec<String> = sqlx::query_scalar("PRAGMA integrity_check")
            .fetch_all(pool)
            .await?;
        let foreign_key_violations = sqlx::query("PRAGMA foreign_key_check")
            .fetch_all(pool)
            .await?
            .len() as u64;
        let count = |sql: &'static str| async move {
            let n: i64 = sqlx::query_scalar(sql).fetch_one(pool).await?;
            Ok::<u64, StoreError>(n.max(0) as u64)
        };
        Ok(Verification {
            integrity_check,
            foreign_key_violations,
            done_without_result: count(
                "SELECT COUNT(*) FROM jobs j WHERE j.state = 'done' \
                 AND NOT EXISTS (SELECT 1 FROM results r WHERE r.job_id = j.id)",
            )
            .await?,
            result_of_unfinished_job: count(
                "SELECT COUNT(*) FROM results r JOIN jobs j ON j.id = r.job_id WHERE j.state <> 'done'",
            )
            .await?,
            vc_of_undecided_chain: count(
                "SELECT COUNT(*) FROM critical_speeds c WHERE EXISTS (SELECT 1 FROM jobs j \
                 WHERE j.chain_id = c.chain_id AND j.state IN ('waiting', 'ready', 'leased'))",
            )
            .await?,
            jobs: count("SELECT COUNT(*) FROM jobs").await?,
            results: count("SELECT COUNT(*) FROM results").await?,
            critical_speeds: count("SELECT COUNT(*) FROM critical_speeds").await?,
        })
    }
}
