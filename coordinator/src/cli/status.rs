//! `wvbi status`: where a campaign stands.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Result;
use wvbi_coordinator::store::{now_ms, CampaignStore, Status};

use super::db::{find_db, open, runtime};
use super::output::bytes;

/// Where a campaign stands: jobs by state, per-scenario progress, workers, rate and ETA.
#[derive(clap::Args)]
pub struct StatusArgs {
    /// The campaign database (default: the only *.wvbi.sqlite in the current directory).
    #[arg(long)]
    pub db: Option<PathBuf>,
    /// Print again every 2 s until the campaign is complete.
    #[arg(long)]
    pub watch: bool,
    /// One JSON object per report.
    #[arg(long)]
    pub json: bool,
}

/// `wvbi status`.
pub fn status(a: StatusArgs) -> Result<()> {
    let db = find_db(a.db)?;
    runtime()?.block_on(async move {
        let store = open(&db).await?;
        loop {
            let s = store.status(now_ms()).await?;
            if a.json {
                outln!("{}", serde_json::to_string(&s)?);
            } else {
                bytes(text(&db, &s).as_bytes());
            }
            if !a.watch || s.complete {
                store.close().await;
                return Ok(());
            }
            tokio::select! {
                _ = tokio::time::sleep(Duration::from_secs(2)) => {}
                _ = tokio::signal::ctrl_c() => { store.close().await; return Ok(()) },
            }
        }
    })
}

/// The status as people read it.
fn text(db: &Path, s: &Status) -> String {
    let mut o = String::new();
    macro_rules! p {
        ($($t:tt)*) => {{
            o.push_str(&format!($($t)*));
            o.push('\n');
        }};
    }
    let j = &s.jobs;
    p!("{} ({})", s.campaign, db.display());
    p!(
        "  jobs: {} done, {} leased, {} ready, {} waiting, {} skipped, {} failed",
        j.done,
        j.leased,
        j.ready,
        j.waiting,
        j.skipped,
        j.failed
    );
    let rate = s.results_per_s_last_minute;
    if s.complete {
        p!("  complete");
    } else {
        match s.eta_s {
            Some(eta) => p!(
                "  rate: {rate:.2} results/s over the last minute; ETA ≤ {eta:.0} s (counting rungs a ladder may skip)"
            ),
            None => p!("  rate: no results in the last minute"),
        }
    }
    p!(
        "  {:>7} {:>4} {:>7} {:<12} {:>15} {:>9} {:>5} {:>6}",
        "β (°)",
        "lane",
        "U3s",
        "vehicle",
        "records decided",
        "jobs done",
        "open",
        "failed"
    );
    for sc in &s.scenarios {
        p!(
            "  {:>7} {:>4} {:>7} {:<12} {:>15} {:>9} {:>5} {:>6}",
            serde_json::json!(sc.beta_deg).to_string(),
            sc.lane,
            serde_json::json!(sc.u3s_m_s).to_string(),
            sc.vehicle,
            format!("{}/{}", sc.records_decided, sc.records),
            sc.jobs_done,
            sc.jobs_open,
            sc.jobs_failed
        );
    }
    if s.solver_versions.len() > 1 {
        let v: Vec<String> = s
            .solver_versions
            .iter()
            .map(|c| format!("{}: {} results", c.solver_version, c.results))
            .collect();
        p!(
            "  solver versions: {} (the campaign mixes solvers; `wvbi results --solver-version V` selects one)",
            v.join(", ")
        );
    }
    p!("  workers: {}", s.workers.len());
    for w in &s.workers {
        p!(
            "    #{} {} on {} ({} threads, {}): {} results, last seen {:.0} s ago",
            w.id,
            w.name,
            w.hostname,
            w.threads,
            w.solver_version,
            w.results,
            w.last_seen_s_ago
        );
    }
    o
}
