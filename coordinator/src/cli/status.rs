//! `wvbi status`: where a campaign stands.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use wvbi_coordinator::service::STATUS_FORMAT;
use wvbi_coordinator::store::{now_ms, AdaptiveRow, CampaignStore, Status};

use super::db::{find_db, open, runtime};
use super::output::bytes;

/// Where a campaign stands: jobs by state, per-scenario progress, workers, rate and ETA.
#[derive(clap::Args)]
#[command(group(clap::ArgGroup::new("source").args(["db", "coordinator"])))]
pub struct StatusArgs {
    /// The campaign database (default: the only *.wvbi.sqlite in the current directory). Not with
    /// --coordinator.
    #[arg(long)]
    pub db: Option<PathBuf>,
    /// Ask the running coordinator at this URL (`http://host:port` or `https://host:port`, as
    /// workers are given it) instead of reading the database; needs the campaign's token. Not with
    /// --db.
    #[arg(long, value_name = "URL")]
    pub coordinator: Option<String>,
    /// The campaign's token (with --coordinator).
    #[arg(long, requires = "coordinator", conflicts_with = "token_file")]
    pub token: Option<String>,
    /// A file whose first line is the campaign's token (with --coordinator).
    #[arg(long, requires = "coordinator")]
    pub token_file: Option<PathBuf>,
    /// PEM file of the CA that signed the coordinator's certificate (with an https:// --coordinator).
    #[arg(long, requires = "coordinator")]
    pub ca: Option<PathBuf>,
    /// Print again every 2 s until the campaign is complete.
    #[arg(long)]
    pub watch: bool,
    /// One JSON object per report.
    #[arg(long)]
    pub json: bool,
}

/// Where `status` reads the campaign from.
enum Source {
    Db(PathBuf),
    Coordinator(Box<Remote>),
}

/// A running coordinator and how to ask it (`--coordinator`).
struct Remote {
    url: String,
    client: wvbi_proto::CoordinatorClient<wvbi_proto::tonic::transport::Channel>,
    auth: wvbi_proto::tonic::metadata::MetadataValue<wvbi_proto::tonic::metadata::Ascii>,
}

impl Source {
    /// The source the arguments name; the token and CA file are read here.
    fn of(a: &StatusArgs) -> Result<Source> {
        let Some(url) = &a.coordinator else {
            return Ok(Source::Db(find_db(a.db.clone())?));
        };
        if a.token.is_none() && a.token_file.is_none() {
            bail!("--coordinator {url}: give the campaign's token with --token or --token-file");
        }
        let token = wvbi_worker::read_token(a.token.as_deref(), a.token_file.as_deref())
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let ca = match &a.ca {
            Some(p) => Some(
                std::fs::read(p).with_context(|| format!("--ca {}: cannot read", p.display()))?,
            ),
            None => None,
        };
        let channel = wvbi_worker::client::channel_to(url, ca.as_deref())?;
        Ok(Source::Coordinator(Box::new(Remote {
            url: url.clone(),
            client: wvbi_proto::CoordinatorClient::new(channel),
            auth: wvbi_worker::client::bearer(&token)?,
        })))
    }

    /// The status now, with the database it is of (as the coordinator was given it, when asked).
    async fn read(&mut self) -> Result<(String, Status)> {
        match self {
            Source::Db(db) => {
                // Opened for each report: a reader keeps no file open between them (a coordinator
                // starting meanwhile may change the database's journal mode).
                let store = open(db).await?;
                let s = store.status(now_ms()).await;
                store.close().await;
                Ok((db.display().to_string(), s?))
            }
            Source::Coordinator(r) => r.status().await,
        }
    }
}

impl Remote {
    /// Asks the coordinator (`Status` call, docs/observability.md).
    async fn status(&mut self) -> Result<(String, Status)> {
        use wvbi_proto::tonic::Code;
        let mut req = wvbi_proto::tonic::Request::new(wvbi_proto::StatusRequest {});
        req.metadata_mut()
            .insert(wvbi_proto::AUTHORIZATION_METADATA_KEY, self.auth.clone());
        req.set_timeout(Duration::from_secs(30));
        let url = &self.url;
        let reply = match self.client.status(req).await {
            Ok(r) => r.into_inner(),
            Err(e) if e.code() == Code::Unauthenticated => bail!(
                "--coordinator {url}: the coordinator refused the token ({}); give the campaign's \
                 token with --token or --token-file",
                e.message()
            ),
            Err(e) if e.code() == Code::Unimplemented => bail!(
                "--coordinator {url}: this coordinator does not answer status requests (a wvbi \
                 older than this one); read its database with --db"
            ),
            Err(e) if e.code() == Code::Unavailable => {
                bail!(
                    "--coordinator {url}: cannot reach the coordinator: {}",
                    e.message()
                )
            }
            Err(e) => bail!("--coordinator {url}: {}: {}", e.code(), e.message()),
        };
        if reply.format != STATUS_FORMAT {
            bail!(
                "--coordinator {url}: the coordinator sends status layout {}, this wvbi reads layout \
                 {STATUS_FORMAT}; use the coordinator's version of wvbi",
                reply.format
            );
        }
        let s: Status = serde_json::from_str(&reply.status_json).with_context(|| {
            format!("--coordinator {url}: the coordinator's status is not the JSON of layout {STATUS_FORMAT}")
        })?;
        let db = if reply.database.is_empty() {
            url.clone()
        } else {
            reply.database
        };
        Ok((db, s))
    }
}

/// `wvbi status`.
pub fn status(a: StatusArgs) -> Result<()> {
    runtime()?.block_on(async move {
        let mut source = Source::of(&a)?;
        loop {
            let (db, s) = source.read().await?;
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

/// The status as people read it (`db`: the database it is of).
fn text(db: &str, s: &Status) -> String {
    let mut o = String::new();
    macro_rules! p {
        ($($t:tt)*) => {{
            o.push_str(&format!($($t)*));
            o.push('\n');
        }};
    }
    let j = &s.jobs;
    p!("{} ({db})", s.campaign);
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
