//! `wvbi serve FILE --listen ADDR`: serve a campaign to workers over gRPC.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use wvbi_coordinator::credentials::Credentials;
use wvbi_coordinator::service::{self, CoordinatorBuilder, Tls};
use wvbi_coordinator::store::{default_db, CampaignStore, SqliteStore};
use wvbi_coordinator::token::{serve_token, token_path};

use wvbi_worker::logging::LogFormat;
use wvbi_worker::note;

use super::db::runtime;
use super::run::{describe, load_sources};

/// Serve a campaign to workers over gRPC. The first line on stdout is the bound address (and with
/// `--metrics-listen`, the second the metrics address).
#[derive(clap::Args)]
pub struct ServeArgs {
    /// The campaign file (TOML).
    pub file: PathBuf,
    /// IP:PORT to listen on (port 0: any free port).
    #[arg(long)]
    pub listen: String,
    /// IP:PORT to serve Prometheus metrics on, plain HTTP `GET /metrics` (port 0: any free port; the
    /// bound address is the second line on stdout). Metrics carry no token or result, so any address
    /// is allowed (docs/observability.md).
    #[arg(long, value_name = "ADDR")]
    pub metrics_listen: Option<String>,
    /// The campaign database (default: <campaign name>.wvbi.sqlite in the current directory).
    #[arg(long)]
    pub db: Option<PathBuf>,
    /// The token workers must present, at least 16 bytes (default: read from, or generated into,
    /// <db>.token).
    #[arg(long, conflicts_with = "token_file")]
    pub token: Option<String>,
    /// A file whose first line is the token.
    #[arg(long)]
    pub token_file: Option<PathBuf>,
    /// Per-worker credentials accepted beside the shared token: one `NAME TOKEN` per line (names of
    /// 0-9A-Za-z._-, tokens of at least 16 bytes; `#` comments). Re-read on SIGHUP: a removed name is
    /// refused from then on. Workers record the name they registered with (docs/farm.md).
    #[arg(long)]
    pub tokens_file: Option<PathBuf>,
    /// PEM certificate chain for TLS.
    #[arg(long, requires = "tls_key")]
    pub tls_cert: Option<PathBuf>,
    /// PEM private key for TLS.
    #[arg(long, requires = "tls_cert")]
    pub tls_key: Option<PathBuf>,
    /// Allow a non-loopback address without TLS (the token and results travel in clear text).
    #[arg(long)]
    pub insecure: bool,
    /// Once the campaign is complete, keep serving until every recently seen worker has been
    /// told, at most this long, s.
    #[arg(long, default_value_t = 30.0)]
    pub linger: f64,
    /// Continue a campaign whose stored results came from another solver version (new results are
    /// marked with this build's; see docs/solver.md, "Solver version").
    #[arg(long)]
    pub accept_solver_change: bool,
    /// How stderr is written: `text` lines, or `json`, one JSON object per line (docs/observability.md).
    #[arg(long, value_enum, default_value = "text")]
    pub log_format: LogFormat,
}

fn read_file(p: &Path, what: &str) -> Result<Vec<u8>> {
    std::fs::read(p).with_context(|| format!("{what} {}: cannot read", p.display()))
}

use wvbi_coordinator::credentials::MIN_TOKEN_BYTES;

/// The token of `serve` when one is given (`--token`, `--token-file`) or kept in `<db>.token`, read
/// and checked (not empty, at least [`MIN_TOKEN_BYTES`]); `None`: one is to be generated.
fn given_token(a: &ServeArgs, db: &Path) -> Result<Option<String>> {
    let kept = token_path(db);
    let (what, token): (String, Result<String>) = match (&a.token, &a.token_file) {
        (None, None) if !kept.exists() => return Ok(None),
        (None, None) => (
            kept.display().to_string(),
            wvbi_worker::read_token(None, Some(&kept)).map_err(Into::into),
        ),
        (Some(t), None) => (
            "--token".to_string(),
            wvbi_worker::read_token(Some(t), None).map_err(|e| anyhow::anyhow!("--token: {e}")),
        ),
        (_, Some(f)) => (
            format!("--token-file {}", f.display()),
            wvbi_worker::read_token(None, Some(f)).map_err(Into::into),
        ),
    };
    let token = token?;
    if token.len() < MIN_TOKEN_BYTES {
        bail!(
            "{what}: the token is {} bytes; serve needs at least {MIN_TOKEN_BYTES} (without a token, \
             serve generates a 256-bit one into {})",
            token.len(),
            kept.display()
        );
    }
    Ok(Some(token))
}

/// SIGHUP: re-reads `--tokens-file` and puts its credentials in force at once; a file that no longer
/// reads keeps the credentials in force (and says so).
fn reread_credentials(file: Option<&Path>, auth: &service::Auth) {
    let Some(f) = file else {
        note!("SIGHUP: no --tokens-file to re-read");
        return;
    };
    match Credentials::read(f) {
        Ok(c) => {
            auth.replace_named(&c);
            note!(
                "SIGHUP: re-read {}; credentials in force: {}",
                f.display(),
                auth.names().join(", ")
            );
        }
        Err(e) => note!(
            "SIGHUP: {e}; the credentials in force stay: {}",
            auth.names().join(", ")
        ),
    }
}

/// `wvbi serve`.
pub fn serve(a: ServeArgs) -> Result<()> {
    let addr: SocketAddr = a.listen.parse().with_context(|| {
        format!(
            "--listen {}: expected IP:PORT (e.g. 127.0.0.1:50051 or 0.0.0.0:50051)",
            a.listen
        )
    })?;
    let metrics_addr: Option<SocketAddr> = match &a.metrics_listen {
        Some(m) => Some(m.parse().with_context(|| {
            format!("--metrics-listen {m}: expected IP:PORT (e.g. 127.0.0.1:9464 or 0.0.0.0:9464)")
        })?),
        None => None,
    };
    let tls = match (&a.tls_cert, &a.tls_key) {
        (Some(c), Some(k)) => Some(Tls {
            cert_pem: read_file(c, "--tls-cert")?,
            key_pem: read_file(k, "--tls-key")?,
        }),
        (None, None) => None,
        _ => bail!("--tls-cert and --tls-key go together"),
    };
    if tls.is_none() && !addr.ip().is_loopback() && !a.insecure {
        bail!(
            "--listen {addr}: a non-loopback address without TLS sends the token and results in clear \
             text; give --tls-cert and --tls-key, or --insecure to accept that"
        );
    }
    let linger = Duration::from_secs_f64(a.linger.max(0.0));
    let (src, campaign) = load_sources(&a.file)?;
    let db =
        a.db.clone()
            .unwrap_or_else(|| default_db(&campaign.spec.name));
    // Every argument is checked before a file is created: the token given or kept (the database is
    // checked by the store before it takes its lock), the address by binding it.
    let kept = given_token(&a, &db)?;
    let named = match &a.tokens_file {
        Some(f) => Credentials::read(f)?,
        None => Credentials::default(),
    };
    runtime()?.block_on(async move {
        // The handlers go in before the address line is printed: a script that signals serve as soon as
        // it has read the address must find them installed (else SIGTERM's default action kills it).
        use tokio::signal::unix::{signal, SignalKind};
        let mut term = signal(SignalKind::terminate())?;
        let mut int = signal(SignalKind::interrupt())?;
        let mut hup = signal(SignalKind::hangup())?;
        let listener = tokio::net::TcpListener::bind(addr)
            .await
            .with_context(|| format!("--listen {addr}: cannot bind"))?;
        let metrics_listener = match metrics_addr {
            Some(m) => Some(
                tokio::net::TcpListener::bind(m)
                    .await
                    .with_context(|| format!("--metrics-listen {m}: cannot bind"))?,
            ),
            None => None,
        };
        let store = Arc::new(SqliteStore::open_coordinator(&db).await?);
        let prepared = service::prepare(&*store, &src, &campaign, a.accept_solver_change).await?;
        describe(&prepared, &db);
        let policy = service::policy_of(&campaign);
        let token = match kept {
            Some(t) => t,
            None => {
                let (token, generated) = serve_token(None, None, &db)?;
                if let Some(p) = generated {
                    note!(
                        "generated a token in {} (give it to workers with --token-file)",
                        p.display()
                    );
                }
                token
            }
        };
        let running = CoordinatorBuilder::new(store.clone(), prepared.loaded, policy)
            .token(token)
            .credentials(named)
            .tls(tls)
            .metrics(metrics_listener)
            .start(listener)
            .await?;
        {
            // The address line is the contract with scripts: a failure to write it is an error.
            use std::io::Write;
            let mut out = std::io::stdout().lock();
            writeln!(out, "{}", running.addr)?;
            if let Some(m) = running.metrics_addr {
                writeln!(out, "{m}")?;
            }
            out.flush()?;
        }
        note!("serving {} on {}", campaign.spec.name, running.addr);
        if let Some(m) = running.metrics_addr {
            note!("metrics on http://{m}/metrics");
        }
        let mut finished = running.shared.finished.subscribe();
        let mut broken = running.shared.broken.subscribe();
        let reason = loop {
            tokio::select! {
                _ = finished.wait_for(|v| *v) => break "complete",
                _ = broken.changed() => break "store failed",
                _ = term.recv() => break "terminated",
                _ = int.recv() => break "interrupted",
                _ = hup.recv() => reread_credentials(a.tokens_file.as_deref(), &running.auth),
            }
        };
        if reason == "complete" {
            // Let the workers learn that the campaign is complete before the server goes away: wait
            // until every worker seen in the last lease period has been told, at most --linger.
            let t0 = Instant::now();
            while t0.elapsed() < linger && !running.shared.workers_told(policy.lease_ms) {
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        }
        let broken_msg = running.shared.broken.borrow().clone();
        running.stop().await?;
        let c = store.state_counts().await?;
        note!("{reason}: {} results, {} failed", c.done, c.failed);
        store.close().await;
        if let Some(e) = broken_msg {
            bail!("the store failed: {e}; run again to resume from what was committed");
        }
        Ok(())
    })
}
