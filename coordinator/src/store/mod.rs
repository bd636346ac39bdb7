//! The campaign store: everything a campaign has computed, behind one trait, [`CampaignStore`].
//!
//! The coordinator's service writes the scheduler's changes through it and the command line reads
//! typed records from it; neither knows which database is behind it. Two implementations:
//! - [`SqliteStore`] (`sqlite.rs`): SQLite in WAL mode through sqlx, the schema in `migrations/`,
//!   one writer connection with group commit; the production store (documented in `docs/store.md`);
//! - [`MemoryStore`] (`memory.rs`): the same rules in memory, for the scheduler and service tests, and
//!   the proof that the seam holds.
//!
//! Both pass one shared test suite (`suite.rs`, [`store_test_suite!`]): a new store is a new module
//! plus one line invoking that macro. The pure campaign rules (expanding a matrix into rows, comparing a
//! stored campaign with a new one) live in `campaign.rs` and are shared by every store.

mod campaign;
mod error;
mod memory;
mod sqlite;
mod sqlite_load;
mod sqlite_open;
mod statistics;
#[cfg(test)]
mod suite;
mod types;
mod verify;
mod writer;

use std::collections::HashMap;
use std::future::Future;
use std::path::Path;
use std::pin::Pin;

pub use campaign::{compare, expand, Expanded};
pub use error::StoreError;
pub use memory::MemoryStore;
pub use sqlite::{default_db, SqliteStore};
pub use statistics::{sample_sha256, SampleFingerprint, ScenarioStatistics, CURVE_FORMAT};
pub use types::*;
pub use verify::Verification;
use wvbi_core::config::{Campaign, CampaignSources};

/// A commit that was queued; it resolves once the write set is durable.
pub type CommitFuture = Pin<Box<dyn Future<Output = Result<(), StoreError>> + Send + 'static>>;

/// Milliseconds since the Unix epoch.
pub fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as i64)
        .unwrap_or(0)
}

/// A campaign store: the campaign's definition, its jobs and their states, results, V_c per chain,
/// workers and requests from other processes.
///
/// Writes come in [`WriteSet`]s; one set is applied atomically. [`commit_queued`](Self::commit_queued)
/// fixes the order of sets at the call (the service calls it under its state lock) and returns a future
/// that resolves once the set is durable, so that a worker is answered only after its report is.
#[async_trait::async_trait]
pub trait CampaignStore: Send + Sync + 'static {
    /// Creates the campaign, recognises it unchanged, extends it, or refuses it with the list of
    /// changes ([`StoreError::CampaignChanged`]) and writes nothing. Atomic.
    async fn apply_campaign(
        &self,
        src: &CampaignSources,
        campaign: &Campaign,
    ) -> Result<Applied, StoreError>;

    /// The latest applied campaign (its content hash and files), if any.
    async fn latest_spec(&self) -> Result<Option<(String, CampaignSources)>, StoreError>;

    /// Everything the coordinator needs to resume.
    async fn load(&self) -> Result<Loaded, StoreError>;

    /// Queues a write set now; the future resolves once it is committed.
    fn commit_queued(&self, w: WriteSet) -> CommitFuture;

    /// Waits until every write set queued before this call is committed.
    async fn sync(&self) -> Result<(), StoreError>;

    /// How long the store's commits took, if it measures them (the SQLite store's writer does; the
    /// `wvbi_store_commit_seconds` metric).
    fn commit_latency(&self) -> Option<std::sync::Arc<crate::metrics::Histogram>> {
        None
    }

    /// The store's database file, if it has one (the first line of `wvbi status` names it).
    fn database_path(&self) -> Option<&Path> {
        None
    }

    /// Queues a write set and waits until it is committed.
    async fn commit(&self, w: WriteSet) -> Result<(), StoreError> {
        self.commit_queued(w).await
    }

    /// Requests other processes left for the coordinator (`wvbi retry --failed`), not yet handled.
    async fn open_requests(&self) -> Result<Vec<StoreRequest>, StoreError>;

    /// Records a request to put every failed job back in the queue. `None`: no job is failed.
    async fn request_retry_failed(&self) -> Result<Option<RetryRequest>, StoreError>;

    /// Records a request to supersede every stored result sent under `credential` (`wvbi retry
    /// --from-worker`). `None`: no stored result was sent under it.
    async fn request_supersede(
        &self,
        credential: &str,
    ) -> Result<Option<SupersedeRequest>, StoreError>;

    /// The jobs whose stored result was sent by a worker registered with `credential`, by id.
    async fn results_under_credential(&self, credential: &str) -> Result<Vec<u64>, StoreError>;

    /// The outcome of a request, once a coordinator handled it.
    async fn request_outcome(&self, id: i64) -> Result<Option<String>, StoreError>;

    /// Jobs by state.
    async fn state_counts(&self) -> Result<StateCounts, StoreError>;

    /// Where the campaign stands at `now_ms`: jobs by state, per-scenario progress, workers, rate.
    async fn status(&self, now_ms: i64) -> Result<Status, StoreError>;

    /// Ladder chains, and how many of them have a decided V_c.
    async fn decided(&self) -> Result<Decided, StoreError>;

    /// Stored results per solver version, ordered by version (empty: no result yet).
    async fn solver_versions(&self) -> Result<Vec<VersionCount>, StoreError>;

    /// Stored results matching the filter, by scenario, record and speed.
    async fn results(&self, f: &Filter) -> Result<Vec<ResultRecord>, StoreError>;

    /// Decided critical speeds matching the filter, by scenario and record.
    async fn critical_speeds(&self, f: &Filter) -> Result<Vec<CriticalRecord>, StoreError>;

    /// Every decided critical speed of the scenarios that have at most `max` of them, by scenario and
    /// record: those of [`CampaignStore::critical_speeds`] with no filter, less the larger scenarios'
    /// (which the statistics keeper leaves out, so that it need not read them).
    async fn critical_speeds_up_to(&self, max: usize) -> Result<Vec<CriticalRecord>, StoreError> {
        let mut all = self.critical_speeds(&Filter::default()).await?;
        let mut count: HashMap<i64, usize> = HashMap::new();
        for r in &all {
            *count.entry(r.scenario.scenario_id).or_default() += 1;
        }
        all.retain(|r| count[&r.scenario.scenario_id] <= max);
        Ok(all)
    }

    /// Jobs parked as failed, by id.
    async fn failed(&self) -> Result<Vec<FailedJob>, StoreError>;

    /// A job with what it takes to run it again, and its stored maxima if it has a result.
    async fn job_for_replay(&self, id: u64) -> Result<ReplayJob, StoreError>;

    /// Writes a consistent copy of the store to `out` (a new file), also while a coordinator runs.
    async fn backup(&self, out: &Path) -> Result<(), StoreError>;

    /// Waits for queued writes to be committed and closes the store.
    async fn close(&self);

    /// The state of every job of the chains matching the filter (scenario values and record; a job's
    /// state has no solver version, so `solver_version` is not applied), by scenario, record and speed.
    async fn ladder_states(&self, f: &Filter) -> Result<Vec<JobStateRecord>, StoreError>;
    /// Stores scenarios' bootstrap curves (replacing a scenario's previous one) and removes those of
    /// the scenarios in `remove`, in one transaction, beside the write sets (not through their
    /// queue: a failure here leaves the campaign's own writes untouched). A curve of a scenario that
    /// does not exist is refused and nothing is written.
    async fn commit_statistics(
        &self,
        put: &[ScenarioStatistics],
        remove: &[i64],
    ) -> Result<(), StoreError>;

    /// The stored bootstrap curves of the scenarios the filter covers (its record and solver version
    /// are not looked at: a curve is of a scenario's whole decided sample), by scenario id. Curves of
    /// another layout than this build's [`CURVE_FORMAT`] are left out.
    async fn statistics(&self, f: &Filter) -> Result<Vec<ScenarioStatistics>, StoreError>;
}
