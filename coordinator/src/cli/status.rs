//! `wvbi status`: where a campaign stands.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Result;
use wvbi_coordinator::store::{now_ms, AdaptiveRow, CampaignStore, Status};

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
        loop {
            // Opened for each report: a reader keeps no file open between them (a coordinator starting
            // meanwhile may change the database's journal mode).
            let store = open(&db).await?;
            let s = store.status(now_ms()).await;
            store.close().await;
            let s = s?;
            if a.json {
                outln!("{}", serde_json::to_string(&s)?);
            } else {
                bytes(text(&db, &s).as_bytes());
            }
            if !a.watch || s.complete {
                return Ok(());
            }
            tokio::select! {
                _ = tokio::time::sleep(Duration::from_secs(2)) => {}
                _ = tokio::signal::ctrl_c() => return Ok(()),
            }
        }
    })
}

/// An adaptive scenario's stage as people read it.
fn stage_text(a: &AdaptiveRow) -> String {
    match a.stage.as_str() {
        "pilot" => "pilot running".into(),
        "growing" => format!("growing: needs {}", a.need.unwrap_or(a.released)),
        "unsafe_at_every_speed" => "stopped: unsafe at every speed (mean V_c 0)".into(),
        "under_target" => "stopped at the pilot: under target".into(),
        "reached_need" => format!("done: needed {}", a.need.unwrap_or(a.released)),
        "capped_at_max" => format!(
            "FLAGGED: needs {} > max {}",
            a.need.unwrap_or(a.released),
            a.max_records
        ),
        other => other.into(),
    }
}

/// Records and simulations an adaptive campaign saves against the fixed-N design (every scenario
/// running `max` records). Records not run have no ladder: their simulations are estimated with the
/// scenario's decided ladders' mean length, and said to be an estimate.
fn saving_line(s: &Status) -> String {
    let (mut released, mut max, mut saved_jobs) = (0u64, 0u64, 0.0f64);
    let mut settled = true;
    for sc in &s.scenarios {
        let Some(a) = &sc.adaptive else { continue };
        released += a.released;
        max += a.max_records;
        settled &= !matches!(a.stage.as_str(), "pilot" | "growing");
        if sc.records_decided > 0 {
            let per_record = sc.jobs_done as f64 / sc.records_decided as f64;
            saved_jobs += a.max_records.saturating_sub(a.released) as f64 * per_record;
        }
    }
    let share = if max > 0 {
        100.0 * (max - released.min(max)) as f64 / max as f64
    } else {
        0.0
    };
    format!(
        "  adaptive: {released} of {max} records released ({share:.0} % fewer than the fixed-N design); \
         ≈ {saved_jobs:.0} simulations saved (the records not run at their scenario's mean ladder length){}",
        if settled { "" } else { "; so far" }
    )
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
    let held = if s.jobs_held > 0 {
        format!(
            " ({} of them held back by the adaptive design)",
            s.jobs_held
        )
    } else {
        String::new()
    };
    p!(
        "  jobs: {} done, {} leased, {} ready, {} waiting{held}, {} skipped, {} failed",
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
    let adaptive = s.scenarios.iter().any(|sc| sc.adaptive.is_some());
    let extra = if adaptive {
        format!(
            " {:>8} {:>10} {:>11} {}",
            "released", "mean Vc", "Ŵ95/target", "stage"
        )
    } else {
        String::new()
    };
    p!(
        "  {:>7} {:>4} {:>7} {:<12} {:>15} {:>9} {:>5} {:>6}{extra}",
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
        let extra = match &sc.adaptive {
            Some(a) => format!(
                " {:>8} {:>10} {:>11} {}",
                format!("{}/{}", a.released, a.max_records),
                a.mean_vc_kmh.map_or("–".into(), |m| format!("{m:.1} km/h")),
                match a.w95_normalised {
                    Some(w) => format!("{w:.3}/{}", a.target_w95),
                    None => format!("–/{}", a.target_w95),
                },
                stage_text(a)
            ),
            None => String::new(),
        };
        p!(
            "  {:>7} {:>4} {:>7} {:<12} {:>15} {:>9} {:>5} {:>6}{extra}",
            serde_json::json!(sc.beta_deg).to_string(),
            sc.lane,
            serde_json::json!(sc.u3s_m_s).to_string(),
            sc.vehicle,
            format!("{}/{}", sc.records_decided, sc.records),
            sc.jobs_done,
            sc.jobs_open - sc.jobs_held.min(sc.jobs_open),
            sc.jobs_failed
        );
    }
    if adaptive {
        p!("{}", saving_line(s));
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
    if s.superseded_results > 0 {
        p!(
            "  superseded results: {} (by `wvbi retry --from-worker`; kept in the table superseded_results)",
            s.superseded_results
        );
    }
    p!("  workers: {}", s.workers.len());
    for w in &s.workers {
        p!(
            "    #{} {} on {} ({}, credential {}, solver version {}): {}, last seen {:.0} s ago",
            w.id,
            w.name,
            w.hostname,
            super::progress::count(w.threads as u64, "thread", "threads"),
            w.credential,
            w.solver_version,
            super::progress::count(w.results, "result", "results"),
            w.last_seen_s_ago
        );
    }
    o
}
