//! `wvbi-worker`: a stateless worker of a wvbi campaign.
//!
//! ```text
//! wvbi-worker --coordinator URL (--token T | --token-file F) [--ca PEM] [--threads N] [--cache-mb M]
//! ```
//!
//! Exit status: 0 when the campaign is complete or after SIGTERM/SIGINT, in every state within a few
//! seconds (jobs not started are handed back; running ones finish and are reported if they do within
//! `STOP_GRACE`, 5 s, and otherwise handed back too; a coordinator that cannot be reached is not waited
//! for, and a second signal, 0.3 s or more after the first, ends the worker at once: what it did not
//! report is run again); 3 when the coordinator refuses the token; 4 when the coordinator stayed
//! unreachable for `--give-up-after` seconds; 1 on any other error that retrying cannot fix (among
//! them a coordinator of another solver version, which refuses the worker). A coordinator that is down
//! is retried with capped backoff.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use wvbi_worker::logging::LogFormat;
use wvbi_worker::{Config, Exit, Fatal, Mode};

/// A signal this soon after the first one is taken as the same stop request delivered twice.
const SECOND_SIGNAL_AFTER: std::time::Duration = std::time::Duration::from_millis(300);

#[derive(Parser, Debug)]
#[command(
    name = "wvbi-worker",
    version,
    about = "A stateless worker of a wvbi campaign"
)]
struct Args {
    /// The coordinator, `http://host:port` or `https://host:port`.
    #[arg(long)]
    coordinator: String,
    /// The campaign's token.
    #[arg(long, conflicts_with = "token_file")]
    token: Option<String>,
    /// A file whose first line is the campaign's token.
    #[arg(long)]
    token_file: Option<PathBuf>,
    /// PEM file of the CA that signed the coordinator's certificate (https only).
    #[arg(long)]
    ca: Option<PathBuf>,
    /// Solver threads (jobs run at once); default: the machine's cores.
    #[arg(long)]
    threads: Option<usize>,
    /// Bound of the wind-record and road caches, MiB.
    #[arg(long, default_value_t = 2048)]
    cache_mb: u64,
    /// Name shown in `wvbi status`; default: host name and process id.
    #[arg(long)]
    name: Option<String>,
    /// Exit (status 4) when the coordinator has been unreachable this long, s (default: keep trying).
    #[arg(long)]
    give_up_after: Option<f64>,
    /// How stderr is written: `text` lines, or `json`, one JSON object per line (docs/observability.md).
    #[arg(long, value_enum, default_value = "text")]
    log_format: LogFormat,
}

fn main() -> ExitCode {
    // Freed wind records go back to the OS (see wvbi_malloc).
    wvbi_malloc::keep_large_blocks_mapped();
    let a = Args::parse();
    wvbi_worker::logging::init(a.log_format, "warn,wvbi_worker=info");
    let token = match wvbi_worker::read_token(a.token.as_deref(), a.token_file.as_deref()) {
        Ok(t) => t,
        Err(e) => {
            wvbi_worker::error!("{e}");
            return ExitCode::from(2);
        }
    };
    let ca_pem = match &a.ca {
        Some(p) => match std::fs::read(p) {
            Ok(b) => Some(b),
            Err(e) => {
                wvbi_worker::error!("--ca {}: {e}", p.display());
                return ExitCode::from(2);
            }
        },
        None => None,
    };
    let threads = a.threads.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });
    let host = wvbi_worker::client::hostname();
    let cfg = Config {
        coordinator: a.coordinator,
        token,
        ca_pem,
        threads,
        cache_mb: a.cache_mb,
        name: a
            .name
            .unwrap_or_else(|| format!("{host}-{}", std::process::id())),
        mode: Mode::Solver,
        lease_batch: 0,
        give_up_after: a.give_up_after.map(std::time::Duration::from_secs_f64),
    };
    let rt = match tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            wvbi_worker::error!("cannot start the runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    rt.block_on(async move {
        let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
        // Installed before any work starts, so that an early signal finds the handlers.
        use tokio::signal::unix::{signal, SignalKind};
        let (mut term, mut int) = match (
            signal(SignalKind::terminate()),
            signal(SignalKind::interrupt()),
        ) {
            (Ok(t), Ok(i)) => (t, i),
            (Err(e), _) | (_, Err(e)) => {
                wvbi_worker::error!("cannot install the signal handlers: {e}");
                return ExitCode::FAILURE;
            }
        };
        tokio::spawn(async move {
            tokio::select! {
                _ = term.recv() => {}
                _ = int.recv() => {}
            }
            let first = std::time::Instant::now();
            tracing::info!(
                "stopping: handing back jobs not started, finishing the others (at most {} s)",
                wvbi_worker::client::STOP_GRACE.as_secs()
            );
            let _ = stop_tx.send(true);
            // A second signal ends the worker at once (its unreported jobs are run again elsewhere).
            // One that comes within SECOND_SIGNAL_AFTER of the first is the same request delivered twice
            // (coreutils `timeout` signals the child and then its whole process group) and is ignored.
            loop {
                tokio::select! {
                    _ = term.recv() => {}
                    _ = int.recv() => {}
                }
                if first.elapsed() >= SECOND_SIGNAL_AFTER {
                    break;
                }
            }
            wvbi_worker::note!("stopped at once (second signal)");
            std::process::exit(0);
        });
        match wvbi_worker::run(cfg, stop_rx).await {
            Ok((exit, stats)) => {
                wvbi_worker::note!(
                    "{}: {} results, {} failures, {} handed back, {} rejected",
                    match exit {
                        Exit::Complete => "campaign complete",
                        Exit::Stopped => "stopped",
                    },
                    stats.results,
                    stats.failures,
                    stats.released,
                    stats.rejected
                );
                ExitCode::SUCCESS
            }
            Err(e @ Fatal::Unauthenticated(_)) => {
                wvbi_worker::error!("{e}");
                ExitCode::from(3)
            }
            Err(e @ Fatal::Unreachable(_)) => {
                wvbi_worker::error!("{e}");
                ExitCode::from(4)
            }
            Err(e) => {
                wvbi_worker::error!("{e}");
                ExitCode::FAILURE
            }
        }
    })
}
