//! `wvbi retry --failed`, `wvbi retry --from-worker NAME` and `wvbi backup`: the commands that ask
//! something of a database.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Result;
use wvbi_coordinator::store::CampaignStore;

use super::db::{find_db, open, open_for_request, runtime};

/// Run jobs again: those parked as failed (`--failed`), or those whose results a worker sent under a
/// credential that can no longer be trusted (`--from-worker NAME`). The running coordinator, or the
/// next one to start, picks the request up.
#[derive(clap::Args)]
#[command(group(clap::ArgGroup::new("what").required(true).args(["failed", "from_worker"])))]
pub struct RetryArgs {
    /// Retry every failed job.
    #[arg(long)]
    pub failed: bool,
    /// Supersede every stored result sent by workers registered with credential NAME (a name of
    /// `serve --tokens-file`, or `shared` for the campaign's token): the results move to the
    /// database's audit table `superseded_results` (kept, never deleted), their jobs run again, each
    /// affected ladder reopens from its lowest superseded rung, and V_c and the statistics follow.
    /// Revoke the credential first (remove it from the tokens file and send `serve` SIGHUP).
    #[arg(long, value_name = "NAME")]
    pub from_worker: Option<String>,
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

/// `wvbi retry`: asks the coordinator (running now, or at its next start) to put parked jobs back in
/// the queue or to supersede a credential's results, and waits up to 3 s for a running one to answer.
pub fn retry(a: RetryArgs) -> Result<()> {
    let db = find_db(a.db)?;
    runtime()?.block_on(async move {
        let store = open_for_request(&db).await?;
        let (id, what, done) = match &a.from_worker {
            Some(name) => {
                let Some(req) = store.request_supersede(name).await? else {
                    store.close().await;
                    anyhow::bail!(
                        "{}: no stored result was sent under credential `{name}` (`shared` is the \
                         campaign's token; other names come from serve --tokens-file; `wvbi results \
                         --worker NAME` lists what a credential sent)",
                        db.display()
                    );
                };
                (
                    req.id,
                    format!(
                        "{} results sent under credential `{name}` will be superseded and run again",
                        req.results
                    ),
                    "the running coordinator superseded them",
                )
            }
            None => {
                let Some(req) = store.request_retry_failed().await? else {
                    outln!("no failed jobs");
                    store.close().await;
                    return Ok(());
                };
                (
                    req.id,
                    format!("{} failed jobs will go back in the queue", req.failed),
                    "the running coordinator put them back",
                )
            }
        };
        for _ in 0..15 {
            tokio::time::sleep(Duration::from_millis(200)).await;
            if let Some(o) = store.request_outcome(id).await? {
                outln!("{done}: {o}");
                store.close().await;
                return Ok(());
            }
        }
        outln!(
            "{what} when a coordinator next runs on {} (`wvbi run` or `wvbi serve`)",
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
