//! `wvbi run FILE`: the coordinator and a local worker on this machine, with a progress bar.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Result};
use wvbi_coordinator::service::{self, CoordinatorBuilder, Prepared, Running};
use wvbi_coordinator::store::{default_db, Applied, CampaignStore, SqliteStore};
use wvbi_coordinator::token::random_token;
use wvbi_core::CampaignSources;

use wvbi_worker::logging::LogFormat;
use wvbi_worker::note;

use super::db::runtime;

/// Run a whole campaign on this machine: the coordinator and a local worker, a progress bar with
/// ETA. Running it again on the same database resumes; nothing finished is redone.
#[derive(clap::Args)]
pub struct RunArgs {
    /// The campaign file (TOML).
    pub file: PathBuf,
    /// The campaign database (default: <campaign name>.wvbi.sqlite in the current directory).
    #[arg(long)]
    pub db: Option<PathBuf>,
    /// Jobs the local worker runs at once, one solver thread each (default: all cores). There is one
    /// local worker, inside this process; more machines join a campaign through `wvbi serve` and
    /// `wvbi-worker`. Results do not depend on it.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub workers: Option<u64>,
    /// Bound of the local worker's memory for wind records, their deck loads and road records, MiB
    /// (records in use by running jobs count; docs/farm.md, "Memory"). Results do not depend on it.
    #[arg(long, value_name = "MIB", default_value_t = 2048, value_parser = clap::value_parser!(u64).range(64..))]
    pub cache_mb: u64,
    /// No progress: neither the bar nor the log lines.
    #[arg(long)]
    pub quiet: bool,
    /// When stderr is not a terminal (a batch job, nohup, a pipe): write a progress line (jobs
    /// done/expected, rate over the last minute, ETA) every this many seconds, and one when the run
    /// ends. On a terminal a progress bar is drawn instead.
    #[arg(long, value_name = "SECONDS", default_value_t = 30, value_parser = clap::value_parser!(u64).range(1..))]
    pub progress_every: u64,
    /// Continue a campaign whose stored results came from another solver version (new results are
    /// marked with this build's; see docs/solver.md, "Solver version").
    #[arg(long)]
    pub accept_solver_change: bool,
    /// How stderr is written: `text` lines, or `json`, one JSON object per line and progress lines
    /// instead of a bar (docs/observability.md).
    #[arg(long, value_enum, default_value = "text")]
    pub log_format: LogFormat,
}

/// Reads a campaign and everything it refers to, validates it and runs the checks of `wvbi check`
/// (nothing is written on error: no database is opened before this returns).
pub fn load_sources(file: &Path) -> Result<(CampaignSources, wvbi_core::Campaign)> {
    // Errors of the files name their file; the campaign's name is added only to the others.
    let (src, c) = super::check::load(file)?;
    super::check::preflight(&src, &c)?;
    service::validate(&src).map_err(|e| anyhow::anyhow!("{}: {e}", file.display()))?;
    Ok((src, c))
}

/// Says what applying the campaign did, and warns of an accepted solver change.
pub fn describe(prepared: &Prepared, db: &Path) {
    if let Some(change) = &prepared.solver_change {
        wvbi_worker::warning!("{}: {change}", db.display());
    }
    match &prepared.applied {
        Applied::Created => note!("{}: new campaign database", db.display()),
        Applied::Unchanged => note!("{}: resuming", db.display()),
        Applied::Extended(what) => note!(
            "{}: campaign extended ({}); every result is kept",
            db.display(),
            what.join(", ")
        ),
    }
}

/// The closing line of `run` and `serve`.
pub async fn summary(store: &dyn CampaignStore, db: &Path) -> Result<()> {
    let d = store.decided().await?;
    note!(
        "V_c decided for {} of {} (scenario, record) ladders; see `wvbi results --db {} --vc`",
        d.decided,
        d.chains,
        db.display()
    );
    let s = store.status(wvbi_coordinator::store::now_ms()).await?;
    let adaptive: Vec<_> = s
        .scenarios
        .iter()
        .filter_map(|sc| sc.adaptive.as_ref())
        .collect();
    if !adaptive.is_empty() {
        let released: u64 = adaptive.iter().map(|a| a.released).sum();
        let max: u64 = adaptive.iter().map(|a| a.max_records).sum();
        let flagged = adaptive
            .iter()
            .filter(|a| a.stage == "capped_at_max")
            .count();
        note!(
            "adaptive records: {released} of {max} released ({} held back, never run); {flagged} scenarios \
             need more than max (flagged); per scenario: `wvbi status --db {}`",
            max - released.min(max),
            db.display()
        );
    }
    Ok(())
}

/// How `run` shows its progress.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Progress {
    /// Nothing (`--quiet`, `wvbi bench campaign`).
    Quiet,
    /// A bar on a terminal.
    Bar,
    /// A log line every so many seconds, and one at the end.
    Lines { every_s: u64 },
}

impl Progress {
    /// The bar when stderr is a terminal (and the log is not JSON), log lines every `every_s` seconds
    /// otherwise.
    pub fn of(quiet: bool, every_s: u64) -> Progress {
        if quiet {
            Progress::Quiet
        } else if std::io::IsTerminal::is_terminal(&std::io::stderr())
            && !wvbi_worker::logging::json()
        {
            Progress::Bar
        } else {
            Progress::Lines { every_s }
        }
    }
}

fn progress_bar(progress: Progress) -> indicatif::ProgressBar {
    let bar = if progress == Progress::Bar {
        indicatif::ProgressBar::new(0)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} jobs, expected ({per_sec}, ETA {eta}) {msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    bar
}

/// `wvbi run`.
pub fn run(a: RunArgs) -> Result<()> {
    let (src, campaign) = load_sources(&a.file)?;
    let db = a.db.unwrap_or_else(|| default_db(&campaign.spec.name));
    let threads = a
        .workers
        .map_or_else(
            || std::thread::available_parallelism().map_or(1, |n| n.get()),
            |n| n as usize,
        )
        .max(1);
    run_sources(
        &src,
        &campaign,
        &db,
        Local {
            threads,
            cache_mb: a.cache_mb,
        },
        Progress::of(a.quiet, a.progress_every),
        a.accept_solver_change,
    )
}

/// The local worker of `wvbi run`: solver threads and cache bound, MiB.
#[derive(Debug, Clone, Copy)]
pub struct Local {
    pub threads: usize,
    pub cache_mb: u64,
}

/// Runs a validated campaign into `db` with a local worker (what `wvbi run` does after reading its
/// file; `wvbi bench campaign` runs it too).
pub fn run_sources(
    src: &CampaignSources,
    campaign: &wvbi_core::Campaign,
    db: &Path,
    local: Local,
    progress: Progress,
    accept_solver_change: bool,
) -> Result<()> {
    let db = db.to_path_buf();
    let plan = wvbi_core::plan::plan(campaign);
    runtime()?.block_on(async move {
        let store = Arc::new(SqliteStore::open_coordinator(&db).await?);
        let prepared = service::prepare(&*store, src, campaign, accept_solver_change).await?;
        describe(&prepared, &db);
        let token = random_token();
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
        let running =
            CoordinatorBuilder::new(store.clone(), prepared.loaded, service::policy_of(campaign))
                .token(token.clone())
                .start(listener)
                .await?;
        let c0 = running.shared.counts();
        if c0.open() == 0 {
            running.stop().await?;
            note!(
                "nothing left to run: {} results, {} failed",
                c0.done,
                c0.failed
            );
            summary(&*store, &db).await?;
            store.close().await;
            return Ok(());
        }
        let outcome = drive(&running, token, local, progress, &plan).await;
        running.stop().await?;
        let (interrupted, elapsed) = outcome?;
        let c = store.state_counts().await?;
        note!(
            "{} in {:.1} s: {} results, {} failed",
            if interrupted {
                "interrupted (run again to resume)"
            } else {
                "campaign complete"
            },
            elapsed,
            c.done,
            c.failed,
        );
        summary(&*store, &db).await?;
        store.close().await;
        Ok(())
    })
}

/// Runs the local worker against `running` until the campaign is complete or the user interrupts it:
/// `(interrupted, seconds)`.
async fn drive(
    running: &Running,
    token: String,
    local: Local,
    progress: Progress,
    plan: &wvbi_core::plan::Plan,
) -> Result<(bool, f64)> {
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let cfg = wvbi_worker::Config {
        coordinator: format!("http://{}", running.addr),
        token,
        ca_pem: None,
        threads: local.threads,
        cache_mb: local.cache_mb,
        name: "local".into(),
        mode: wvbi_worker::Mode::Solver,
        lease_batch: 0,
        give_up_after: None,
    };
    let mut worker = tokio::spawn(wvbi_worker::run(cfg, stop_rx));
    // The worker's outcome, when it ended before the campaign did (a fatal error).
    let mut worker_ended = None;
    let t0 = Instant::now();
    let c0 = running.shared.counts();
    let done0 = c0.finished();
    let bar = progress_bar(progress);
    let expected = super::progress::Expected::new(plan, c0);
    let mut rate = super::progress::Rate::new(t0, c0.finished());
    let mut last_line = t0;
    let mut finished = running.shared.finished.subscribe();
    let mut broken = running.shared.broken.subscribe();
    let mut tick = tokio::time::interval(Duration::from_millis(200));
    let mut interrupted = false;
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
    loop {
        tokio::select! {
            _ = tick.tick() => {}
            _ = finished.wait_for(|v| *v) => {}
            _ = broken.changed() => {}
            _ = tokio::signal::ctrl_c() => { interrupted = true; }
            _ = term.recv() => { interrupted = true; }
            w = &mut worker, if worker_ended.is_none() => { worker_ended = Some(w); }
        }
        if worker_ended.is_some() && !*finished.borrow() {
            bar.abandon();
            match worker_ended {
                Some(Ok(Err(e))) => bail!("the local worker stopped: {e}; run again to resume"),
                Some(Err(e)) => bail!("the local worker panicked: {e}; run again to resume"),
                _ => bail!(
                    "the local worker stopped before the campaign was complete; run again to resume"
                ),
            }
        }
        let c = running.shared.counts();
        // Records an adaptive design holds back are not work to do (until it releases them).
        let held = running.shared.held_jobs();
        let total = (expected.total(c, held) as usize).max(c.finished());
        bar.set_length((total - done0) as u64);
        bar.set_position((c.finished() - done0) as u64);
        bar.set_message(if c.failed > 0 {
            format!("{} failed", c.failed)
        } else {
            String::new()
        });
        if let Some(e) = running.shared.broken.borrow().clone() {
            bar.abandon();
            let _ = stop_tx.send(true);
            bail!("the store failed: {e}; run again to resume from what was committed");
        }
        if let Progress::Lines { every_s } = progress {
            let now = Instant::now();
            let r = rate.update(now, c.finished());
            if now.duration_since(last_line).as_secs() >= every_s {
                last_line = now;
                note!(
                    "{}",
                    super::progress::log_line(c.finished() as u64, total as u64, r, c.failed)
                );
            }
        }
        if interrupted || *finished.borrow() {
            break;
        }
    }
    if let Progress::Lines { .. } = progress {
        let c = running.shared.counts();
        let ran = c.finished() - done0;
        let s = t0.elapsed().as_secs_f64();
        note!(
            "progress: {} {}/{} jobs in {s:.1} s ({:.2} jobs/s)",
            if interrupted { "stopped at" } else { "done" },
            c.finished(),
            (expected.total(c, running.shared.held_jobs()) as usize).max(c.finished()),
            ran as f64 / s.max(1e-9),
        );
    }
    if interrupted {
        bar.abandon_with_message("interrupted");
        let _ = stop_tx.send(true);
    } else {
        bar.finish();
    }
    let w = match worker_ended {
        Some(w) => Ok(w),
        None => tokio::time::timeout(Duration::from_secs(120), worker).await,
    };
    match w {
        Ok(Ok(Ok(_))) => {}
        Ok(Ok(Err(e))) => bail!("the local worker stopped: {e}"),
        Ok(Err(e)) => bail!("the local worker panicked: {e}"),
        Err(_) => note!("the local worker did not stop within 120 s"),
    }
    Ok((interrupted, t0.elapsed().as_secs_f64()))
}
