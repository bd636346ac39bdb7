//! `wvbi retry --failed` and `wvbi backup`: the two commands that ask something of a database.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Result;
use wvbi_coordinator::store::CampaignStore;

use super::db::{find_db, open, open_for_request, runtime};

/// Put jobs parked as failed back in the queue (the running coordinator, or the next one to start,
/// picks the request up).
#[derive(clap::Args)]
pub struct RetryArgs {
    /// Retry every failed job (required: the only kind of retry there is).
    #[arg(long, required = true)]
    pub failed: bool,
    /// The campaign database (default: the only *.wvbi.sqlite in the current directory).
    #[arg(long)]
    pub db: Option<PathBuf>,
}

/// A consistent copy of a campaign database, also while a coordinator runs on it.
#[derive(clap::Args)]
pub struct BackupArgs {
    /// The campaign database (default: the only *.wvbi.sqlite in the current directory).
    #[arg(long)]
    pub db: Option<PathBuf>,
    /// The copy to write (a new file).
    #[arg(long)]
    pub out: PathBuf,
}

/// `wvbi retry --failed`: asks the coordinator (running now, or at its next start) to put parked jobs
/// back in the queue, and waits up to 3 s for a running one to answer.
pub fn retry(a: RetryArgs) -> Result<()> {
    let db = find_db(a.db)?;
    runtime()?.block_on(async move {
        let store = open_for_request(&db).await?;
        let Some(req) = store.request_retry_failed().await? else {
            outln!("no failed jobs");
            store.close().await;
            return Ok(());
        };
        for _ in 0..15 {
            tokio::time::sleep(Duration::from_millis(200)).await;
            if let Some(o) = store.request_outcome(req.id).await? {
                outln!("the running coordinator put them back: {o}");
                store.close().await;
                return Ok(());
            }
        }
        outln!(
            "{} failed jobs will go back in the queue when a coordinator next runs on {} \
             (`wvbi run` or `wvbi serve`)",
            req.failed,
            db.display()
        );
        store.close().await;
        Ok(())
    })
}

/// `wvbi backup`.
pub fn backup(a: BackupArgs) -> Result<()> {
    let db = find_db(a.db)?;
    runtime()?.block_on(async move {
        let store = open(&db).await?;
        store.backup(&a.out).await?;
        outln!("wrote {}", a.out.display());
        store.close().await;
        Ok(())
    })
}
