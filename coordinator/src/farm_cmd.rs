//! The farm's commands: `run`, `serve`, `status`, `results`, `failed`, `retry`, `backup`, the replay form
//! of `simulate`, and `bench farm`.

use std::io::Write;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use sqlx::{Row, SqlitePool};
use wvbi_coordinator::service::{self, Running, Tls};
use wvbi_coordinator::store::{self, Applied};
use wvbi_core::CampaignSources;

fn runtime() -> Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("cannot start the async runtime")
}

/// Reads a campaign and everything it refers to, validating it (nothing is written on error).
fn load_sources(file: &Path) -> Result<(CampaignSources, String)> {
    let src = CampaignSources::load(file)?;
    let c = src.build()?;
    store::expand(&c).map_err(|e| anyhow::anyhow!("{}: {e:#}", file.display()))?;
    Ok((src, c.spec.name))
}

fn describe(applied: &Applied, db: &Path) {
    match applied {
        Applied::Created => eprintln!("{}: new campaign database", db.display()),
        Applied::Unchanged => eprintln!("{}: resuming", db.display()),
        Applied::Extended(what) => eprintln!(
            "{}: campaign extended ({}); every result is kept",
            db.display(),
            what.join(", ")
        ),
    }
}

/// A random token: 32 bytes from the operating system's generator (through `rand`'s ThreadRng, a
/// CSPRNG seeded from it), as hex.
fn random_token() -> String {
    use rand::RngCore;
    let mut b = [0u8; 32];
    rand::rng().fill_bytes(&mut b);
    wvbi_core::config::hex(&b)
}

/// Counts of the scheduler: (waiting, ready, leased, done, skipped, failed).
fn counts(r: &Running) -> [usize; 6] {
    r.shared
        .farm
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .sched
        .counts()
}

/// `wvbi run FILE [--db DB] [--workers N]`.
pub fn run(file: &Path, db: Option<PathBuf>, workers: Option<usize>, quiet: bool) -> Result<()> {
    let (src, name) = load_sources(file)?;
    let db = db.unwrap_or_else(|| store::default_db(&name));
    let threads = workers
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .max(1);
    let rt = runtime()?;
    rt.block_on(async move {
        let (pool, applied, loaded, policy) = service::prepare(&db, &src).await?;
        describe(&applied, &db);
        let token = random_token();
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
        let running = service::start(
            &db,
            pool.clone(),
            loaded,
            policy,
            token.clone(),
            listener,
            None,
        )
        .await?;
        let addr = running.addr;
        let c0 = counts(&running);
        if c0[0] + c0[1] + c0[2] == 0 {
            running.stop().await?;
            eprintln!("nothing left to run: {} results, {} failed", c0[3], c0[5]);
            summary(&pool, &db).await?;
            return Ok(());
        }
        let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
        let cfg = wvbi_worker::Config {
            coordinator: format!("http://{addr}"),
            token,
            ca_pem: None,
            threads,
            cache_mb: 2048,
            name: "local".into(),
            mode: wvbi_worker::Mode::Solver,
            lease_batch: 0,
            give_up_after: None,
        };
        let mut worker = tokio::spawn(wvbi_worker::run(cfg, stop_rx));
        // The worker's outcome, when it ended before the campaign did (a fatal error).
        let mut worker_ended = None;
        let t0 = Instant::now();
        let done0 = c0[3] + c0[5];
        let bar = if quiet {
            indicatif::ProgressBar::hidden()
        } else {
            indicatif::ProgressBar::new(0)
        };
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{elapsed_precise} [{bar:40}] {pos}/{len} jobs ({per_sec}, ETA {eta}) {msg}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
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
                running.stop().await?;
                match worker_ended {
                    Some(Ok(Err(e))) => bail!("the local worker stopped: {e}; run again to resume"),
                    Some(Err(e)) => bail!("the local worker panicked: {e}; run again to resume"),
                    _ => bail!(
                        "the local worker stopped before the campaign was complete; run again to resume"
                    ),
                }
            }
            let c = counts(&running);
            let total = c[0] + c[1] + c[2] + c[3] + c[5];
            bar.set_length((total - done0) as u64);
            bar.set_position((c[3] + c[5] - done0) as u64);
            bar.set_message(if c[5] > 0 {
                format!("{} failed", c[5])
            } else {
                String::new()
            });
            if let Some(e) = running.shared.broken.borrow().clone() {
                bar.abandon();
                let _ = stop_tx.send(true);
                bail!("the store failed: {e}; run again to resume from what was committed");
            }
            if interrupted || *finished.borrow() {
                break;
            }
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
        running.stop().await?;
        match w {
            Ok(Ok(Ok(_))) => {}
            Ok(Ok(Err(e))) => bail!("the local worker stopped: {e}"),
            Ok(Err(e)) => bail!("the local worker panicked: {e}"),
            Err(_) => eprintln!("the local worker did not stop within 120 s"),
        }
        let c = counts_from_db(&pool).await?;
        eprintln!(
            "{} in {:.1} s: {} results, {} failed",
            if interrupted {
                "interrupted (run again to resume)"
            } else {
                "campaign complete"
            },
            t0.elapsed().as_secs_f64(),
            c.get("done").copied().unwrap_or(0),
            c.get("failed").copied().unwrap_or(0),
        );
        summary(&pool, &db).await?;
        // Closing the last connection checkpoints the write-ahead log into the database file.
        pool.close().await;
        Ok(())
    })
}

async fn summary(pool: &SqlitePool, db: &Path) -> Result<()> {
    let (chains, decided): (i64, i64) = sqlx::query_as(
        "SELECT (SELECT count(*) FROM chains), (SELECT count(*) FROM critical_speeds)",
    )
    .fetch_one(pool)
    .await?;
    eprintln!(
        "V_c decided for {decided} of {chains} (scenario, record) ladders; see `wvbi results --db {} --vc`",
        db.display()
    );
    Ok(())
}

async fn counts_from_db(pool: &SqlitePool) -> Result<std::collections::BTreeMap<String, i64>> {
    let rows: Vec<(String, i64)> =
        sqlx::query_as("SELECT state, count(*) FROM jobs GROUP BY state")
            .fetch_all(pool)
            .await?;
    Ok(rows.into_iter().collect())
}

/// Options of `serve`.
pub struct ServeArgs {
    pub file: PathBuf,
    pub listen: String,
    pub db: Option<PathBuf>,
    pub token: Option<String>,
    pub token_file: Option<PathBuf>,
    pub tls_cert: Option<PathBuf>,
    pub tls_key: Option<PathBuf>,
    pub insecure: bool,
    /// Once complete, how long to keep serving at most so that every worker learns it, s.
    pub linger_s: f64,
}

fn read_file(p: &Path, what: &str) -> Result<Vec<u8>> {
    std::fs::read(p).with_context(|| format!("{what} {}: cannot read", p.display()))
}

/// The serve token: given, read from a file, or generated into `<db>.token` on first start.
fn serve_token(a: &ServeArgs, db: &Path) -> Result<String> {
    if a.token.is_some() || a.token_file.is_some() {
        return wvbi_worker::read_token(a.token.as_deref(), a.token_file.as_deref())
            .map_err(anyhow::Error::msg);
    }
    let path = PathBuf::from(format!("{}.token", db.display()));
    if path.exists() {
        return wvbi_worker::read_token(None, Some(&path)).map_err(anyhow::Error::msg);
    }
    let t = random_token();
    let tmp = path.with_extension("token.partial");
    {
        use std::os::unix::fs::OpenOptionsExt;
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(true)
            .mode(0o600)
            .open(&tmp)
            .with_context(|| format!("{}: cannot write", tmp.display()))?;
        writeln!(f, "{t}")?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, &path)?;
    eprintln!(
        "generated a token in {} (give it to workers with --token-file)",
        path.display()
    );
    Ok(t)
}

/// `wvbi serve FILE --listen ADDR ...`.
pub fn serve(a: ServeArgs) -> Result<()> {
    let addr: SocketAddr = a.listen.parse().with_context(|| {
        format!(
            "--listen {}: expected IP:PORT (e.g. 127.0.0.1:50051 or 0.0.0.0:50051)",
            a.listen
        )
    })?;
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
    let (src, name) = load_sources(&a.file)?;
    let db = a.db.clone().unwrap_or_else(|| store::default_db(&name));
    let rt = runtime()?;
    rt.block_on(async move {
        let (pool, applied, loaded, policy) = service::prepare(&db, &src).await?;
        describe(&applied, &db);
        let policy_lease_s = policy.lease_ms as f64 / 1000.0;
        let token = serve_token(&a, &db)?;
        let listener = tokio::net::TcpListener::bind(addr)
            .await
            .with_context(|| format!("--listen {addr}: cannot bind"))?;
        let running =
            service::start(&db, pool.clone(), loaded, policy, token, listener, tls).await?;
        {
            let mut out = std::io::stdout().lock();
            writeln!(out, "{}", running.addr)?;
            out.flush()?;
        }
        eprintln!("serving {} on {}", name, running.addr);
        let mut finished = running.shared.finished.subscribe();
        let mut broken = running.shared.broken.subscribe();
        let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
        let reason = tokio::select! {
            _ = finished.wait_for(|v| *v) => "complete",
            _ = broken.changed() => "store failed",
            _ = term.recv() => "terminated",
            _ = tokio::signal::ctrl_c() => "interrupted",
        };
        if reason == "complete" {
            // Let the workers learn that the campaign is complete before the server goes away: wait
            // until every worker seen in the last lease period has been told, at most --linger.
            let t0 = Instant::now();
            let lease_ms = (policy_lease_s * 1000.0) as i64;
            while t0.elapsed() < Duration::from_secs_f64(a.linger_s) {
                let told = running
                    .shared
                    .farm
                    .lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .workers_told(store::now_ms(), lease_ms);
                if told {
                    break;
                }
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        }
        let broken_msg = running.shared.broken.borrow().clone();
        running.stop().await?;
        let c = counts_from_db(&pool).await?;
        eprintln!(
            "{reason}: {} results, {} failed",
            c.get("done").copied().unwrap_or(0),
            c.get("failed").copied().unwrap_or(0)
        );
        pool.close().await;
        if let Some(e) = broken_msg {
            bail!("the store failed: {e}; run again to resume from what was committed");
        }
        Ok(())
    })
}

/// The database to query: `--db`, or the only `*.wvbi.sqlite` in the current directory.
pub fn find_db(db: Option<PathBuf>) -> Result<PathBuf> {
    if let Some(d) = db {
        return Ok(d);
    }
    let mut found: Vec<PathBuf> = std::fs::read_dir(".")?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.to_string_lossy().ends_with(".wvbi.sqlite"))
        .collect();
    found.sort();
    match found.len() {
        1 => Ok(found.remove(0)),
        0 => bail!("no *.wvbi.sqlite database in the current directory; give --db"),
        _ => bail!(
            "several databases here ({}); choose one with --db",
            found
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

async fn open_existing(db: &Path) -> Result<SqlitePool> {
    store::open(db, false).await
}

/// `wvbi status`.
pub fn status(db: Option<PathBuf>, watch: bool, json: bool) -> Result<()> {
    let db = find_db(db)?;
    let rt = runtime()?;
    rt.block_on(async move {
        let pool = open_existing(&db).await?;
        loop {
            let s = status_json(&pool).await?;
            if json {
                println!("{}", serde_json::to_string(&s)?);
            } else {
                print_status(&db, &s)?;
            }
            let open = s["jobs"]["waiting"].as_i64().unwrap_or(0)
                + s["jobs"]["ready"].as_i64().unwrap_or(0)
                + s["jobs"]["leased"].as_i64().unwrap_or(0);
            if !watch || open == 0 {
                return Ok(());
            }
            tokio::select! {
                _ = tokio::time::sleep(Duration::from_secs(2)) => {}
                _ = tokio::signal::ctrl_c() => return Ok(()),
            }
        }
    })
}

async fn status_json(pool: &SqlitePool) -> Result<serde_json::Value> {
    let c = counts_from_db(pool).await?;
    let get = |k: &str| c.get(k).copied().unwrap_or(0);
    let (name, hash): (String, String) =
        sqlx::query_as("SELECT name, hash FROM campaign_specs ORDER BY version DESC LIMIT 1")
            .fetch_one(pool)
            .await?;
    let now = store::now_ms();
    let recent: i64 = sqlx::query_scalar("SELECT count(*) FROM results WHERE reported_ms >= ?")
        .bind(now - 60_000)
        .fetch_one(pool)
        .await?;
    let rate = recent as f64 / 60.0;
    let open = get("waiting") + get("ready") + get("leased");
    let scenarios = sqlx::query(
        "SELECT s.id, s.beta_deg, s.lane, s.u3s_m_s, s.vehicle, s.records, \
           (SELECT count(*) FROM critical_speeds v JOIN chains c ON c.id = v.chain_id WHERE c.scenario_id = s.id), \
           (SELECT count(*) FROM jobs j JOIN chains c ON c.id = j.chain_id WHERE c.scenario_id = s.id AND j.state = 'done'), \
           (SELECT count(*) FROM jobs j JOIN chains c ON c.id = j.chain_id WHERE c.scenario_id = s.id AND j.state IN ('waiting','ready','leased')), \
           (SELECT count(*) FROM jobs j JOIN chains c ON c.id = j.chain_id WHERE c.scenario_id = s.id AND j.state = 'failed') \
         FROM scenarios s ORDER BY s.id",
    )
    .fetch_all(pool)
    .await?;
    let scenarios: Vec<serde_json::Value> = scenarios
        .iter()
        .map(|r| {
            serde_json::json!({
                "id": r.get::<i64, _>(0), "beta_deg": r.get::<f64, _>(1), "lane": r.get::<i64, _>(2),
                "u3s_m_s": r.get::<f64, _>(3), "vehicle": r.get::<String, _>(4),
                "records": r.get::<i64, _>(5), "records_decided": r.get::<i64, _>(6),
                "jobs_done": r.get::<i64, _>(7), "jobs_open": r.get::<i64, _>(8), "jobs_failed": r.get::<i64, _>(9),
            })
        })
        .collect();
    let workers = sqlx::query(
        "SELECT id, name, hostname, threads, solver_version, last_seen_ms, results FROM workers ORDER BY id",
    )
    .fetch_all(pool)
    .await?;
    let workers: Vec<serde_json::Value> = workers
        .iter()
        .map(|r| {
            let seen: i64 = r.get(5);
            serde_json::json!({
                "id": r.get::<i64, _>(0), "name": r.get::<String, _>(1), "hostname": r.get::<String, _>(2),
                "threads": r.get::<i64, _>(3), "solver_version": r.get::<String, _>(4),
                "last_seen_s_ago": (now - seen) as f64 / 1000.0, "results": r.get::<i64, _>(6),
            })
        })
        .collect();
    Ok(serde_json::json!({
        "campaign": name, "hash": hash, "complete": open == 0,
        "jobs": {"waiting": get("waiting"), "ready": get("ready"), "leased": get("leased"),
                 "done": get("done"), "skipped": get("skipped"), "failed": get("failed")},
        "results_per_s_last_minute": rate,
        // Open jobs include rungs that a ladder may yet skip, so this is an upper bound.
        "eta_s": if rate > 0.0 { serde_json::json!(open as f64 / rate) } else { serde_json::Value::Null },
        "scenarios": scenarios,
        "workers": workers,
    }))
}

fn print_status(db: &Path, s: &serde_json::Value) -> Result<()> {
    let mut o = String::new();
    macro_rules! p {
        ($($t:tt)*) => {{
            o.push_str(&format!($($t)*));
            o.push('\n');
        }};
    }
    let j = &s["jobs"];
    p!(
        "{} ({})",
        s["campaign"].as_str().unwrap_or(""),
        db.display()
    );
    p!(
        "  jobs: {} done, {} leased, {} ready, {} waiting, {} skipped, {} failed",
        j["done"],
        j["leased"],
        j["ready"],
        j["waiting"],
        j["skipped"],
        j["failed"]
    );
    let rate = s["results_per_s_last_minute"].as_f64().unwrap_or(0.0);
    if s["complete"] == true {
        p!("  complete");
    } else {
        match s["eta_s"].as_f64() {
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
    for sc in s["scenarios"].as_array().into_iter().flatten() {
        p!(
            "  {:>7} {:>4} {:>7} {:<12} {:>15} {:>9} {:>5} {:>6}",
            sc["beta_deg"].to_string(),
            sc["lane"].to_string(),
            sc["u3s_m_s"].to_string(),
            sc["vehicle"].as_str().unwrap_or(""),
            format!("{}/{}", sc["records_decided"], sc["records"]),
            sc["jobs_done"].to_string(),
            sc["jobs_open"].to_string(),
            sc["jobs_failed"].to_string()
        );
    }
    let workers = s["workers"].as_array().cloned().unwrap_or_default();
    p!("  workers: {}", workers.len());
    for w in workers {
        p!(
            "    #{} {} on {} ({} threads, {}): {} results, last seen {:.0} s ago",
            w["id"],
            w["name"].as_str().unwrap_or(""),
            w["hostname"].as_str().unwrap_or(""),
            w["threads"],
            w["solver_version"].as_str().unwrap_or(""),
            w["results"],
            w["last_seen_s_ago"].as_f64().unwrap_or(0.0)
        );
    }
    std::io::stdout().lock().write_all(o.as_bytes())?;
    Ok(())
}

/// Filters of `results`.
#[derive(Default)]
pub struct Filter {
    pub beta: Option<f64>,
    pub lane: Option<u32>,
    pub gust: Option<f64>,
    pub vehicle: Option<String>,
    pub record: Option<u64>,
}

/// Output formats.
#[derive(Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Table,
    Csv,
    Json,
}

fn where_clause(f: &Filter) -> (String, Vec<String>) {
    let mut w = vec!["1 = 1".to_string()];
    let mut binds = Vec::new();
    if let Some(b) = f.beta {
        w.push("abs(s.beta_deg - ?) < 1e-6".into());
        binds.push(b.to_string());
    }
    if let Some(l) = f.lane {
        w.push("s.lane = ?".into());
        binds.push(l.to_string());
    }
    if let Some(g) = f.gust {
        w.push("abs(s.u3s_m_s - ?) < 1e-6".into());
        binds.push(g.to_string());
    }
    if let Some(v) = &f.vehicle {
        w.push("s.vehicle = ?".into());
        binds.push(v.clone());
    }
    if let Some(r) = f.record {
        w.push("c.record = ?".into());
        binds.push(r.to_string());
    }
    (w.join(" AND "), binds)
}

fn cell(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::Null => String::new(),
        serde_json::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

fn emit(columns: &[&str], rows: Vec<Vec<serde_json::Value>>, format: Format) -> Result<()> {
    let mut out = std::io::BufWriter::new(std::io::stdout().lock());
    match format {
        Format::Json => {
            let arr: Vec<serde_json::Value> = rows
                .into_iter()
                .map(|r| {
                    serde_json::Value::Object(
                        columns
                            .iter()
                            .map(|c| c.to_string())
                            .zip(r)
                            .collect::<serde_json::Map<_, _>>(),
                    )
                })
                .collect();
            serde_json::to_writer(&mut out, &arr)?;
            writeln!(out)?;
        }
        Format::Csv => {
            writeln!(out, "{}", columns.join(","))?;
            for r in rows {
                let cells: Vec<String> = r.iter().map(cell).collect();
                writeln!(out, "{}", cells.join(","))?;
            }
        }
        Format::Table => {
            let cells: Vec<Vec<String>> = rows
                .iter()
                .map(|r| {
                    r.iter()
                        .map(|v| match v {
                            serde_json::Value::Number(n) if n.is_f64() => {
                                format!("{:.4}", n.as_f64().unwrap_or(0.0))
                            }
                            other => cell(other),
                        })
                        .collect()
                })
                .collect();
            let mut width: Vec<usize> = columns.iter().map(|c| c.len()).collect();
            for r in &cells {
                for (i, c) in r.iter().enumerate() {
                    width[i] = width[i].max(c.chars().count());
                }
            }
            let line = |r: Vec<String>| -> String {
                r.iter()
                    .enumerate()
                    .map(|(i, c)| format!("{c:>w$}", w = width[i]))
                    .collect::<Vec<_>>()
                    .join("  ")
            };
            writeln!(
                out,
                "{}",
                line(columns.iter().map(|c| c.to_string()).collect())
            )?;
            let n = cells.len();
            for r in cells {
                writeln!(out, "{}", line(r))?;
            }
            writeln!(out, "({n} rows)")?;
        }
    }
    out.flush()?;
    Ok(())
}

fn json_of(r: &sqlx::sqlite::SqliteRow, i: usize) -> serde_json::Value {
    use sqlx::{TypeInfo, ValueRef};
    let Ok(raw) = r.try_get_raw(i) else {
        return serde_json::Value::Null;
    };
    if raw.is_null() {
        return serde_json::Value::Null;
    }
    match raw.type_info().name() {
        "INTEGER" => serde_json::json!(r.get::<i64, _>(i)),
        "REAL" => serde_json::json!(r.get::<f64, _>(i)),
        _ => serde_json::json!(r.get::<String, _>(i)),
    }
}

/// `wvbi results`.
pub fn results(db: Option<PathBuf>, f: Filter, vc: bool, format: Format) -> Result<()> {
    let db = find_db(db)?;
    let rt = runtime()?;
    rt.block_on(async move {
        let pool = open_existing(&db).await?;
        let (w, binds) = where_clause(&f);
        let (columns, sql): (Vec<&str>, String) = if vc {
            (
                vec![
                    "scenario_id", "beta_deg", "lane", "u3s_m_s", "vehicle", "record", "vc_kmh",
                    "vc_m_s", "censored", "first_accident_kmh",
                ],
                format!(
                    "SELECT s.id, s.beta_deg, s.lane, s.u3s_m_s, s.vehicle, c.record, v.vc_kmh, v.vc_m_s, \
                     v.censored, v.first_accident_kmh FROM critical_speeds v JOIN chains c ON c.id = v.chain_id \
                     JOIN scenarios s ON s.id = c.scenario_id WHERE {w} ORDER BY s.id, c.record"
                ),
            )
        } else {
            (
                vec![
                    "job_id", "beta_deg", "lane", "u3s_m_s", "vehicle", "record", "speed", "speed_unit",
                    "speed_kmh", "eta_o", "eta_o_t_s", "eta_o_x_m", "eta_s", "eta_s_t_s", "eta_s_x_m",
                    "eta_y", "eta_y_t_s", "eta_y_x_m", "eta_g", "eta_g_t_s", "eta_g_x_m", "governing",
                    "steps", "attempt", "worker_id", "wall_time_ms", "solver_version", "wind_seed",
                    "road_seed",
                ],
                format!(
                    "SELECT j.id, s.beta_deg, s.lane, s.u3s_m_s, s.vehicle, c.record, sp.value, sp.unit, sp.kmh, \
                     r.eta_o, r.eta_o_t_s, r.eta_o_x_m, r.eta_s, r.eta_s_t_s, r.eta_s_x_m, r.eta_y, r.eta_y_t_s, \
                     r.eta_y_x_m, r.eta_g, r.eta_g_t_s, r.eta_g_x_m, r.governing, r.steps, r.attempt, r.worker_id, \
                     r.wall_time_ms, r.solver_version, r.wind_seed, r.road_seed \
                     FROM results r JOIN jobs j ON j.id = r.job_id JOIN chains c ON c.id = j.chain_id \
                     JOIN scenarios s ON s.id = c.scenario_id JOIN speeds sp ON sp.id = j.speed_id \
                     WHERE {w} ORDER BY s.id, c.record, sp.value"
                ),
            )
        };
        let mut q = sqlx::query(&sql);
        for b in &binds {
            q = q.bind(b);
        }
        let rows = q.fetch_all(&pool).await?;
        let seed_cols: Vec<usize> = columns
            .iter()
            .enumerate()
            .filter(|(_, c)| c.ends_with("_seed"))
            .map(|(i, _)| i)
            .collect();
        let rows: Vec<Vec<serde_json::Value>> = rows
            .iter()
            .map(|r| {
                (0..columns.len())
                    .map(|i| {
                        let v = json_of(r, i);
                        // Seeds are unsigned 64-bit; the store keeps their two's-complement bits.
                        if seed_cols.contains(&i) {
                            v.as_i64().map_or(v, |s| serde_json::json!(s as u64))
                        } else {
                            v
                        }
                    })
                    .collect()
            })
            .collect();
        emit(&columns, rows, format)
    })
}

/// `wvbi failed`.
pub fn failed(db: Option<PathBuf>, format: Format) -> Result<()> {
    let db = find_db(db)?;
    let rt = runtime()?;
    rt.block_on(async move {
        let pool = open_existing(&db).await?;
        let rows = sqlx::query(
            "SELECT j.id, s.beta_deg, s.lane, s.u3s_m_s, s.vehicle, c.record, sp.value, sp.unit, j.attempts, \
             j.last_error FROM jobs j JOIN chains c ON c.id = j.chain_id JOIN scenarios s ON s.id = c.scenario_id \
             JOIN speeds sp ON sp.id = j.speed_id WHERE j.state = 'failed' ORDER BY j.id",
        )
        .fetch_all(&pool)
        .await?;
        let columns = [
            "job_id", "beta_deg", "lane", "u3s_m_s", "vehicle", "record", "speed", "speed_unit",
            "attempts", "error",
        ];
        let rows = rows
            .iter()
            .map(|r| (0..columns.len()).map(|i| json_of(r, i)).collect())
            .collect();
        emit(&columns, rows, format)
    })
}

/// `wvbi retry --failed`: asks the coordinator (running now, or at its next start) to put parked jobs
/// back in the queue.
pub fn retry(db: Option<PathBuf>) -> Result<()> {
    let db = find_db(db)?;
    let rt = runtime()?;
    rt.block_on(async move {
        let pool = open_existing(&db).await?;
        let n: i64 = sqlx::query_scalar("SELECT count(*) FROM jobs WHERE state = 'failed'")
            .fetch_one(&pool)
            .await?;
        if n == 0 {
            println!("no failed jobs");
            return Ok(());
        }
        let id: i64 = sqlx::query_scalar(
            "INSERT INTO requests (kind, created_ms) VALUES ('retry_failed', ?) RETURNING id",
        )
        .bind(store::now_ms())
        .fetch_one(&pool)
        .await?;
        for _ in 0..15 {
            tokio::time::sleep(Duration::from_millis(200)).await;
            let done: Option<String> = sqlx::query_scalar(
                "SELECT outcome FROM requests WHERE id = ? AND done_ms IS NOT NULL",
            )
            .bind(id)
            .fetch_optional(&pool)
            .await?;
            if let Some(o) = done {
                println!("the running coordinator put them back: {o}");
                return Ok(());
            }
        }
        println!(
            "{n} failed jobs will go back in the queue when a coordinator next runs on {} \
             (`wvbi run` or `wvbi serve`)",
            db.display()
        );
        Ok(())
    })
}

/// `wvbi backup`.
pub fn backup(db: Option<PathBuf>, out: &Path) -> Result<()> {
    let db = find_db(db)?;
    let rt = runtime()?;
    rt.block_on(async move {
        let pool = open_existing(&db).await?;
        store::backup(&pool, out).await?;
        println!("wrote {}", out.display());
        Ok(())
    })
}

/// `wvbi simulate --db DB --job ID --out HIST.csv`: replays a stored job with its time histories.
pub fn replay(
    db: Option<PathBuf>,
    job: u64,
    out: Option<&Path>,
    summary_json: Option<&Path>,
) -> Result<()> {
    let db = find_db(db)?;
    let rt = runtime()?;
    let (sources, wj, stored) = rt.block_on(async {
        let pool = open_existing(&db).await?;
        let (_, sources) = store::latest_spec(&pool)
            .await?
            .context("the database holds no campaign")?;
        let row = sqlx::query(
            "SELECT s.beta_deg, s.lane, s.u3s_m_s, s.vehicle, c.record, sp.m_s, c.wind_seed, c.road_seed, \
             r.eta_g, r.eta_o, r.eta_s, r.eta_y FROM jobs j JOIN chains c ON c.id = j.chain_id \
             JOIN scenarios s ON s.id = c.scenario_id JOIN speeds sp ON sp.id = j.speed_id \
             LEFT JOIN results r ON r.job_id = j.id WHERE j.id = ?",
        )
        .bind(job as i64)
        .fetch_optional(&pool)
        .await?;
        let Some(r) = row else {
            let n: i64 = sqlx::query_scalar("SELECT count(*) FROM jobs").fetch_one(&pool).await?;
            bail!("--job {job}: no such job (ids 1 to {n})");
        };
        let wj = wvbi_worker::WorkJob {
            scenario: wvbi_core::job::Scenario {
                beta_deg: r.get(0),
                lane: r.get::<i64, _>(1) as u32,
                u3s: r.get(2),
                vehicle: r.get(3),
            },
            record: r.get::<i64, _>(4) as u64,
            speed_m_s: r.get(5),
            wind_seed: r.get::<i64, _>(6) as u64,
            road_seed: r.get::<i64, _>(7) as u64,
        };
        let stored: [Option<f64>; 4] = [r.get(8), r.get(9), r.get(10), r.get(11)];
        Ok((sources, wj, stored))
    })?;
    let exec = wvbi_worker::Executor::new(&sources, 1 << 30).map_err(anyhow::Error::msg)?;
    let mut h = wvbi_core::solver::History::default();
    let t0 = Instant::now();
    let r = exec
        .run_with_history(&wj, &[], Some(&mut h))
        .map_err(|e| anyhow::anyhow!("job {job}: {e}"))?;
    let wall = t0.elapsed().as_secs_f64();
    if let Some(out) = out {
        crate::simulate::write_history(out, &h)?;
        println!("wrote {}", out.display());
    }
    let got = [
        r.eta_g.map(|m| m.value),
        r.eta_o.map(|m| m.value),
        r.eta_s.map(|m| m.value),
        r.eta_y.map(|m| m.value),
    ];
    let sc = &wj.scenario;
    println!(
        "job {job}: β = {}°, lane {}, U_3s = {} m/s, {}, record {}, {:.2} km/h: η_G = {}",
        sc.beta_deg,
        sc.lane,
        sc.u3s,
        sc.vehicle,
        wj.record,
        wj.speed_m_s * 3.6,
        got[0].map_or("-".into(), |v| format!("{v:.6}"))
    );
    match stored {
        [None, ..] => println!("  the job has no stored result yet"),
        s if s.iter().zip(&got).all(|(a, b)| a.map(f64::to_bits) == b.map(f64::to_bits)) => {
            println!("  identical to the stored result, bit for bit")
        }
        s => println!(
            "  DIFFERS from the stored result (stored η_G {:?}, now {:?}): another build or CPU features?",
            s[0], got[0]
        ),
    }
    if let Some(p) = summary_json {
        crate::npy::write_json(p, &crate::simulate::summary(&r, &h, wall))?;
    }
    Ok(())
}

/// The bench worker (a child process of `wvbi bench farm`): a worker in the no-op mode.
pub fn bench_worker(coordinator: String, token: String, batch: usize) -> Result<()> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    rt.block_on(async move {
        let (_tx, rx) = tokio::sync::watch::channel(false);
        let cfg = wvbi_worker::Config {
            coordinator,
            token,
            ca_pem: None,
            threads: 1,
            cache_mb: 0,
            name: "bench".into(),
            mode: wvbi_worker::Mode::BenchNoOp,
            lease_batch: batch,
            give_up_after: Some(Duration::from_secs(30)),
        };
        wvbi_worker::run(cfg, rx)
            .await
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        Ok(())
    })
}

/// CPU time of this process (user + system), s, from /proc/self/stat.
fn cpu_seconds() -> f64 {
    let Ok(s) = std::fs::read_to_string("/proc/self/stat") else {
        return f64::NAN;
    };
    // Fields after the command name (which is in parentheses and may contain spaces).
    let rest = s.rsplit_once(')').map_or("", |x| x.1);
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| {
        f.get(i)
            .and_then(|v| v.parse::<f64>().ok())
            .unwrap_or(f64::NAN)
    };
    // utime and stime are fields 14 and 15 of stat, i.e. 11 and 12 after the state field.
    (ticks(11) + ticks(12)) / 100.0
}

/// Peak resident set of this process, MiB.
fn peak_rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|v| v.parse::<f64>().ok())
        })
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

/// `wvbi bench farm`: the coordinator's throughput, CPU per job and memory on a campaign of `jobs`
/// jobs, with `workers` worker processes in the no-op mode over loopback gRPC, every result durably
/// committed.
pub fn bench_farm(jobs: u64, workers: usize, batch: usize, json: bool) -> Result<()> {
    let dir = tempfile::tempdir()?;
    let db = dir.path().join("bench.wvbi.sqlite");
    // The paper campaign with one scenario, ten speeds and as many records as it takes; every rung runs.
    let mut src = CampaignSources::embedded_paper();
    let mut v: toml::Value = toml::from_str(&src.campaign_text)?;
    let records = jobs.div_ceil(10);
    let t = v.as_table_mut().context("campaign")?;
    t.insert(
        "matrix".into(),
        toml::Value::try_from(serde_json::json!({
            "cases": [{"lane": 4, "beta_deg": [110.0]}], "gusts_m_s": [28.16], "vehicles": ["vehicle1"],
            "speeds": {"from": 20.0, "to": 65.0, "step": 5.0, "unit": "mph"}, "records": records,
        }))?,
    );
    t.insert(
        "policy".into(),
        toml::Value::try_from(serde_json::json!({
            "stop_at_first_accident": false, "lease_s": 300.0, "max_attempts": 3
        }))?,
    );
    src.campaign_text = toml::to_string(&v)?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()?;
    let exe = std::env::current_exe()?;
    rt.block_on(async move {
        let t_setup = Instant::now();
        let (pool, _, loaded, policy) = service::prepare(&db, &src).await?;
        let total = loaded.jobs.len() as u64;
        let token = random_token();
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
        let running = service::start(&db, pool.clone(), loaded, policy, token.clone(), listener, None).await?;
        let setup_s = t_setup.elapsed().as_secs_f64();
        let url = format!("http://{}", running.addr);
        let cpu0 = cpu_seconds();
        let t0 = Instant::now();
        let mut children = Vec::new();
        for _ in 0..workers.max(1) {
            children.push(
                tokio::process::Command::new(&exe)
                    .args(["bench-worker", "--coordinator", &url, "--token", &token])
                    .args(["--batch", &batch.to_string()])
                    .stdout(std::process::Stdio::null())
                    .kill_on_drop(true)
                    .spawn()
                    .context("cannot start a bench worker")?,
            );
        }
        let mut finished = running.shared.finished.subscribe();
        tokio::time::timeout(Duration::from_secs(600), finished.wait_for(|v| *v))
            .await
            .context("the benchmark did not finish within 600 s")??;
        // Everything queued before this point is committed once this commit is.
        running
            .shared
            .writer
            .commit(store::WriteSet {
                seen: vec![(0, store::now_ms(), 0)],
                ..Default::default()
            })
            .await?;
        let wall = t0.elapsed().as_secs_f64();
        let cpu = cpu_seconds() - cpu0;
        for mut c in children {
            let _ = tokio::time::timeout(Duration::from_secs(10), c.wait()).await;
        }
        running.stop().await?;
        let stored: i64 = sqlx::query_scalar("SELECT count(*) FROM results")
            .fetch_one(&pool)
            .await?;
        if stored as u64 != total {
            bail!("{stored} results stored for {total} jobs");
        }
        let out = serde_json::json!({
            "jobs": total,
            "workers": workers,
            "lease_batch": batch,
            "jobs_per_s": total as f64 / wall,
            "wall_s": wall,
            "coordinator_cpu_us_per_job": cpu * 1e6 / total as f64,
            "coordinator_peak_rss_mb": peak_rss_mb(),
            "setup_s": setup_s,
        });
        if json {
            println!("{out}");
        } else {
            println!(
                "bench farm: {total} jobs, {workers} no-op worker processes over loopback gRPC, lease batch {batch}"
            );
            println!(
                "  {:.0} jobs/s end to end (every result committed), {:.2} s",
                total as f64 / wall,
                wall
            );
            println!(
                "  coordinator CPU {:.1} µs per job; peak RSS {:.1} MiB (setup {:.2} s, not timed)",
                cpu * 1e6 / total as f64,
                peak_rss_mb(),
                setup_s
            );
        }
        Ok(())
    })
}
